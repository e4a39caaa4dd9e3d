"""The paper's identical local set of N = 64 trajectory candidates ("Trajectory Generation").

Each candidate is a constant (linear, angular) acceleration pair on a grid inside the limits,
rolled out as a unicycle from the ego's current speed (initial yaw rate 0) over the planning
steps, speed clamped at 0. Poses are (x, y, yaw) in the ego's frame at t = 0 (origin at the box
centre, +x along the heading; docs/conventions.md).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CandidateConfig:
    """Grid and limits of the candidate set.

    Defaults and their reasons:

    - Linear acceleration in [-6, +3] m/s^2. -6 m/s^2 is a firm emergency stop (AEB systems
      brake at about 5-8 m/s^2; dry-asphalt friction allows about 8-9), so every candidate stays
      within what a car can do, while comfortable braking (-1..-3) is well covered; +3 m/s^2 is a
      brisk passenger-car acceleration (0-100 km/h in about 9 s); trucks rarely exceed it.
    - Angular acceleration in [-0.6, +0.6] rad/s^2 from yaw rate 0: after 1 s the yaw rate is at
      most 0.6 rad/s and the heading has turned at most 0.3 rad (17 degrees). At 14 m/s
      (50 km/h, urban) the final lateral acceleration v * omega is at most 8.4 m/s^2, about the
      friction limit, so a sharp urban swerve is the extreme; at roundabout speeds (5-8 m/s) it is
      3-5 m/s^2, an ordinary turn.
    - The grid includes 0 on both axes (``include_zero``): the constant-velocity straight
      candidate is in the set. The remaining ``n - 1`` values split between the negative and the
      positive side in proportion to their lengths, evenly spaced out to the limit, so the
      linear axis is (-6, -4.8, -3.6, -2.4, -1.2, 0, 1.5, 3) and the angular axis
      (-0.6, -0.45, -0.3, -0.15, 0, 0.2, 0.4, 0.6).
    - A stopped unicycle does not turn (yaw rate applies only while the speed is > 0): cars do
      not rotate in place.

    Attributes:
        num_linear: grid values of linear acceleration.
        num_angular: grid values of angular acceleration.
        linear_accel_mps2: (min, max) linear acceleration, m/s^2.
        angular_accel_radps2: (min, max) angular acceleration, rad/s^2.
        include_zero: put 0 on both grid axes (when inside the limits).
        dt_s: planning step, seconds (10 Hz).
        steps: planning steps (1 s).
        substeps: integration substeps per planning step (trapezoid rule).
    """

    num_linear: int = 8
    num_angular: int = 8
    linear_accel_mps2: tuple[float, float] = (-6.0, 3.0)
    angular_accel_radps2: tuple[float, float] = (-0.6, 0.6)
    include_zero: bool = True
    dt_s: float = 0.1
    steps: int = 10
    substeps: int = 10

    def __post_init__(self) -> None:
        if self.num_linear < 1 or self.num_angular < 1 or self.steps < 1 or self.substeps < 1:
            raise ValueError(f"CandidateConfig counts must be >= 1, got {self}")
        for name in ("linear_accel_mps2", "angular_accel_radps2"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"CandidateConfig.{name} must be (min, max), got {(lo, hi)}")
        if not self.dt_s > 0:
            raise ValueError(f"CandidateConfig.dt_s must be > 0, got {self.dt_s}")

    @property
    def num_candidates(self) -> int:
        return self.num_linear * self.num_angular

    def linear_grid(self) -> np.ndarray:
        """(num_linear,) linear accelerations, m/s^2."""
        return accel_grid(*self.linear_accel_mps2, self.num_linear, self.include_zero)

    def angular_grid(self) -> np.ndarray:
        """(num_angular,) angular accelerations, rad/s^2."""
        return accel_grid(*self.angular_accel_radps2, self.num_angular, self.include_zero)

    def accelerations(self) -> np.ndarray:
        """(N, 2) (linear, angular) pair of each candidate; candidate i = (i // num_angular, i % num_angular)."""
        lin, ang = np.meshgrid(self.linear_grid(), self.angular_grid(), indexing="ij")
        return np.stack([lin.ravel(), ang.ravel()], axis=1)


_CAND = CandidateConfig()


def accel_grid(lo: float, hi: float, n: int, include_zero: bool) -> np.ndarray:
    """(n,) sorted grid over [lo, hi]; with ``include_zero`` and lo < 0 < hi it contains 0.

    The n - 1 non-zero values split between the sides in proportion to their lengths (at least
    one each), evenly spaced out to the limits.
    """
    if n == 1:
        return np.array([0.0 if include_zero and lo <= 0 <= hi else 0.5 * (lo + hi)])
    if not (include_zero and lo < 0 < hi) or n < 3:
        return np.linspace(lo, hi, n)
    k_neg = int(np.clip(np.floor((n - 1) * (-lo) / (hi - lo) + 0.5), 1, n - 2))
    k_pos = n - 1 - k_neg
    neg = lo * np.arange(k_neg, 0, -1) / k_neg
    pos = hi * np.arange(1, k_pos + 1) / k_pos
    return np.concatenate([neg, [0.0], pos])


def rollout(speed_mps: float, accelerations: np.ndarray, dt_s: float, steps: int, substeps: int) -> np.ndarray:
    """Unicycle rollout of constant (linear, angular) accelerations from (0, 0, 0), yaw rate 0.

    Args:
        speed_mps: initial speed (>= 0; negative values are clamped to 0).
        accelerations: (N, 2) (linear m/s^2, angular rad/s^2).
        dt_s, steps, substeps: step length, number of output steps, integration substeps.

    Returns:
        (N, steps, 3) poses (x, y, yaw) at t = dt, 2 dt, ..., steps * dt, ego frame.
    """
    h = dt_s / substeps
    t = np.arange(steps * substeps + 1) * h  # Shape: (K,)
    a = accelerations[:, 0:1]
    alpha = accelerations[:, 1:2]
    v0 = max(float(speed_mps), 0.0)
    v = np.maximum(v0 + a * t, 0.0)  # Shape: (N, K)
    omega = np.where(v > 0, alpha * t, 0.0)  # a stopped unicycle does not turn
    yaw = _cumtrapz(omega, h)
    x = _cumtrapz(v * np.cos(yaw), h)
    y = _cumtrapz(v * np.sin(yaw), h)
    out = np.stack([x, y, yaw], axis=-1)[:, substeps::substeps]
    return out


def _cumtrapz(f: np.ndarray, h: float) -> np.ndarray:
    """Cumulative trapezoid integral along the last axis, starting at 0."""
    out = np.zeros_like(f)
    out[..., 1:] = np.cumsum(0.5 * h * (f[..., 1:] + f[..., :-1]), axis=-1)
    return out


def make_candidates(speed_mps: float, cfg: CandidateConfig = _CAND) -> np.ndarray:
    """The candidate set for an ego moving at ``speed_mps``.

    Returns:
        (N, steps, 3) = (64, 10, 3) by default: (x m, y m, yaw rad) of the ego's box centre at
        t = 1..steps in the ego's frame at t = 0; identical for every agent with that speed.
    """
    return _candidates(float(speed_mps), cfg).copy()


@functools.lru_cache(maxsize=256)
def _candidates(speed_mps: float, cfg: CandidateConfig) -> np.ndarray:
    """:func:`make_candidates`, computed once per (speed, config): a window's re-simulated
    checks ask for the same ego's set once per placement tried."""
    out = rollout(speed_mps, cfg.accelerations(), cfg.dt_s, cfg.steps, cfg.substeps)
    out.flags.writeable = False
    return out
