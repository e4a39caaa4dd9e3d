"""Eq. (1) and (3): the forecaster's output ``Forecast`` (P, M) and its masks, numpy only.

What every consumer of a forecast reads (``cobev.planning``, ``cobev.pipeline``, the
dashboard) without importing torch: the learned forecaster (``model.py``) and the non-learned
ones (``cv.py``, the truth forecaster) all return this type.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cobev.classes import NUM_CLASSES


@dataclass(frozen=True)
class Forecast:
    """One agent's forecast, in its grid at t = 0 (docs/conventions.md).

    Attributes:
        P: (T, 4, H, W) float32 softmax confidences over the classes (Eq. 1), summing to 1.
        M: (T, H, W) uint8 argmax class (Eq. 3).
    """

    P: np.ndarray
    M: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.P.ndim != 4 or self.P.shape[1] != NUM_CLASSES:
            raise ValueError(f"Forecast.P must be (T, 4, H, W), got {self.P.shape}")
        if self.M is None:
            object.__setattr__(self, "M", semantic_masks(self.P))
        if self.M.shape != self.P.shape[:1] + self.P.shape[2:]:
            raise ValueError(f"Forecast.M {self.M.shape} does not match P {self.P.shape}")

    @property
    def horizon(self) -> int:
        return int(self.P.shape[0])


def semantic_masks(P: np.ndarray) -> np.ndarray:
    """Eq. (3): M^{1:T+} = argmax_C P^{1:T+}; (..., 4, H, W) -> (..., H, W) uint8.

    Ties go to the lower class, as ``np.argmax``.
    """
    P = np.asarray(P)
    best = P[..., 0, :, :].copy()
    out = np.zeros(best.shape, dtype=np.uint8)
    for c in range(1, P.shape[-3]):
        better = P[..., c, :, :] > best
        np.maximum(best, P[..., c, :, :], out=best)
        out[better] = c
    return out


def ground_truth_forecast(future: np.ndarray) -> Forecast:
    """A Forecast that is the true future: one-hot P of (T, H, W) uint8 future observations.

    Used for the oracle rows of Table 1 (ranking with the true future).
    """
    future = np.asarray(future, dtype=np.uint8)
    if future.ndim != 3 or future.max(initial=0) >= NUM_CLASSES:
        raise ValueError(f"future must be (T, H, W) classes, got {future.shape}")
    P = np.eye(NUM_CLASSES, dtype=np.float32)[future]  # Shape: (T, H, W, 4)
    return Forecast(np.ascontiguousarray(P.transpose(0, 3, 1, 2)), future.copy())


__all__ = ["Forecast", "ground_truth_forecast", "semantic_masks"]
