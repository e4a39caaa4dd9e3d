"""Overcome, part 1: the occupancy forecaster Phi (paper Eq. 1-3). See README.md.

The numpy-only parts (``Forecast`` and its masks, ``types.py``; the constant-velocity
forecasters, ``cv.py``; the motion prior, ``prior.py``) import without torch. The net and its
weights (``model.py``, ``io.py``) need torch and are imported on first use of one of their
names, so ``from cobev.forecast import Forecast`` (``cobev.planning`` does) never loads torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from cobev.forecast.cv import CV_VARIANTS, CvConfig, cv_forecast
from cobev.forecast.prior import PRIORS, prior_masks, prior_tag
from cobev.forecast.types import Forecast, ground_truth_forecast, semantic_masks

if TYPE_CHECKING:
    from cobev.forecast.io import DEFAULT_WEIGHTS, load_forecaster, load_metadata, save_forecaster
    from cobev.forecast.model import (
        ForecastConfig,
        ForecastNet,
        forecast,
        num_parameters,
        one_hot_inputs,
    )

#: Names that need torch: name -> the module that defines it (imported on first use).
_TORCH_NAMES = {
    "DEFAULT_WEIGHTS": "cobev.forecast.io",
    "load_forecaster": "cobev.forecast.io",
    "load_metadata": "cobev.forecast.io",
    "save_forecaster": "cobev.forecast.io",
    "ForecastConfig": "cobev.forecast.model",
    "ForecastNet": "cobev.forecast.model",
    "forecast": "cobev.forecast.model",
    "num_parameters": "cobev.forecast.model",
    "one_hot_inputs": "cobev.forecast.model",
}


def __getattr__(name: str):
    module = _TORCH_NAMES.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_TORCH_NAMES))


__all__ = [
    "CV_VARIANTS", "CvConfig", "DEFAULT_WEIGHTS", "Forecast", "ForecastConfig", "ForecastNet",
    "PRIORS", "cv_forecast", "forecast", "ground_truth_forecast", "load_forecaster",
    "load_metadata", "num_parameters", "one_hot_inputs", "prior_masks", "prior_tag",
    "save_forecaster", "semantic_masks",
]
