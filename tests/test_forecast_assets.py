"""The shipped weights (assets/forecaster.pt): safe load, documented config and shapes."""

import numpy as np
import pytest
import torch

from cobev.classes import NUM_CLASSES
from cobev.forecast import DEFAULT_WEIGHTS, Forecast, ForecastConfig, forecast, load_forecaster
from cobev.forecast.io import FORMAT, load_metadata

pytestmark = pytest.mark.skipif(not DEFAULT_WEIGHTS.is_file(), reason="assets/forecaster.pt not shipped")


def test_default_path_is_assets():
    assert DEFAULT_WEIGHTS.parent.name == "assets" and DEFAULT_WEIGHTS.name == "forecaster.pt"
    assert DEFAULT_WEIGHTS.stat().st_size < 5 * 2**20  # a few MB at most


def test_shipped_weights_load_weights_only_and_forecast():
    payload = torch.load(DEFAULT_WEIGHTS, map_location="cpu", weights_only=True)
    assert payload["format"] == FORMAT
    model, cfg = load_forecaster()  # default path
    # The documented config: t = -20..0 step 5, T = 10, 160 x 160, reading the ctrv prior.
    assert cfg == ForecastConfig(prior="ctrv")
    assert not model.training
    obs = np.zeros((30, *cfg.grid), dtype=np.uint8)
    obs[:, 70:74, 90:98] = 1  # a parked car beside the agent
    obs[:, :, :8] = NUM_CLASSES - 1  # OUT_OF_RANGE
    fc = forecast(model, obs)
    assert isinstance(fc, Forecast)
    assert fc.P.shape == (cfg.horizon, NUM_CLASSES, *cfg.grid) and fc.P.dtype == np.float32
    assert fc.M.shape == (cfg.horizon, *cfg.grid) and fc.M.dtype == np.uint8
    np.testing.assert_allclose(fc.P.sum(axis=1), 1.0, atol=1e-4)


def test_shipped_metadata_says_synthetic():
    meta = load_metadata(DEFAULT_WEIGHTS)
    assert "synthetic" in meta["data"] and "heldout_scenes" not in meta
    assert meta["num_train"] > 0
