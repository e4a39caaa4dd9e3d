"""Overcome, part 1: the occupancy forecaster Phi (paper Eq. 1-3). See README.md."""

from cobev.forecast.cv import CV_VARIANTS, CvConfig, cv_forecast
from cobev.forecast.io import DEFAULT_WEIGHTS, load_forecaster, load_metadata, save_forecaster
from cobev.forecast.model import (
    Forecast,
    ForecastConfig,
    ForecastNet,
    forecast,
    ground_truth_forecast,
    num_parameters,
    one_hot_inputs,
    semantic_masks,
)

__all__ = [
    "CV_VARIANTS", "CvConfig", "DEFAULT_WEIGHTS", "Forecast", "ForecastConfig", "ForecastNet",
    "cv_forecast", "forecast", "ground_truth_forecast", "load_forecaster", "load_metadata", "num_parameters",
    "one_hot_inputs", "save_forecaster", "semantic_masks",
]
