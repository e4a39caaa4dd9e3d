"""The motion prior the forecaster reads: the ``ctrv`` forecast of its own input frames.

With ``ForecastConfig(prior="ctrv")`` the net (``model.py``) reads, besides its input frames,
the classes of a non-learned forecast of those frames (``cv.py``) as extra input channels and
through its "prior skip" (see ``model.py``). This module computes that prior, numpy only: the
training set caches it once before a fit (``ForecastSamples.with_prior``), and the net computes
it for inputs that come without one.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from cobev.classes import BevClass
from cobev.forecast.cv import CV_VARIANTS, cv_masks

if TYPE_CHECKING:
    from cobev.forecast.model import ForecastConfig

#: Motion priors the net can read (``ForecastConfig.prior``).
PRIORS = ("none", "ctrv")


def prior_masks(x: np.ndarray, cfg: ForecastConfig) -> np.ndarray:
    """(B, F, H, W) uint8 inputs -> (B, T, H, W) uint8 classes of the net's motion prior.

    ``ctrv`` (``cobev.forecast.cv``) of each row. A row without any SHADOW in its last frame
    was observed with ground-truth vision (occluded vision always shadows what it sees): its
    prior casts no shadow either, as its targets hold none.
    """
    if cfg.prior == "none":
        raise ValueError("this forecaster reads no prior")
    x = np.asarray(x, dtype=np.uint8)
    offsets = np.asarray(cfg.input_frames)
    base = CV_VARIANTS[cfg.prior]
    shadowless = replace(base, cast_shadows=False)
    out = np.empty((x.shape[0], cfg.horizon) + x.shape[2:], np.uint8)
    for i, row in enumerate(x):
        vcfg = base if (row[-1] == BevClass.SHADOW).any() else shadowless
        out[i] = cv_masks(row, offsets, cfg.horizon, cfg.resolution_m, vcfg)
    return out


def prior_tag(cfg: ForecastConfig) -> str:
    """What ``prior_masks`` depends on, as text: cached priors computed for another tag are
    stale (``ForecastSamples.with_prior``)."""
    return (f"{cfg.prior}|{cfg.input_frames}|{cfg.horizon}|{cfg.resolution_m}|"
            f"{CV_VARIANTS.get(cfg.prior)!r}")


__all__ = ["PRIORS", "prior_masks", "prior_tag"]
