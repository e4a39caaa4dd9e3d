"""The 64 trajectory candidates: shapes, limits, zero speed."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cobev.scenarios import CandidateConfig, make_candidates
from cobev.scenarios.candidates import accel_grid


def _speeds(c, dt):
    """(N, T+1) speeds from finite differences of positions (starting at the origin)."""
    xy = np.concatenate([np.zeros((len(c), 1, 2)), c[:, :, :2]], axis=1)
    return np.linalg.norm(np.diff(xy, axis=1), axis=-1) / dt


def test_shape_and_grid():
    cfg = CandidateConfig()
    c = make_candidates(8.0, cfg)
    assert c.shape == (64, 10, 3)
    assert 0.0 in cfg.linear_grid() and 0.0 in cfg.angular_grid()
    assert cfg.linear_grid().min() == -6.0 and cfg.linear_grid().max() == 3.0
    assert np.allclose(cfg.angular_grid()[[0, -1]], [-0.6, 0.6])
    # The constant-velocity straight candidate is in the set.
    i = int(np.flatnonzero((cfg.accelerations() == 0).all(axis=1))[0])
    assert np.allclose(c[i, :, 0], 8.0 * 0.1 * np.arange(1, 11))
    assert np.allclose(c[i, :, 1:], 0.0)


def test_accelerations_within_limits():
    cfg = CandidateConfig()
    for v0 in (0.0, 2.0, 8.0, 15.0):
        c = make_candidates(v0, cfg)
        v = _speeds(c, cfg.dt_s)  # average speed over each step
        a = np.diff(v, axis=1) / cfg.dt_s
        assert a.min() >= -6.0 * 1.005 and a.max() <= 3.0 * 1.005  # chords < arcs: 0.5% slack
        assert v.min() >= -1e-9
        yaw = np.concatenate([np.zeros((64, 1)), c[:, :, 2]], axis=1)
        rate = np.diff(yaw, axis=1) / cfg.dt_s
        moving = v > 1e-6
        # Yaw rate grows by at most 0.6 rad/s^2 while moving; final rate <= 0.6 rad/s.
        assert np.abs(rate[moving]).max() <= 0.6 + 1e-6
        alpha = np.diff(rate, axis=1) / cfg.dt_s
        never_stops = cfg.accelerations()[:, 0] >= 0
        if v0 > 0:
            assert np.abs(alpha[never_stops]).max() <= 0.6 + 1e-6


def test_zero_speed_never_reverses_or_turns_in_place():
    c = make_candidates(0.0)
    acc = CandidateConfig().accelerations()
    still = acc[:, 0] <= 0
    assert np.allclose(c[still], 0.0)  # braking from rest: stays put, does not rotate
    assert (c[~still, -1, 0] > 0).all()
    assert np.allclose(make_candidates(-3.0), c)  # negative speed clamped to 0


def test_braking_stops_and_holds():
    c = make_candidates(3.0)  # -6 m/s^2 stops after 0.5 s, 0.75 m
    i = 4  # linear -6, angular 0
    assert np.allclose(c[i, 4:, 0], 0.75, atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(lo=st.floats(-10, -0.1), hi=st.floats(0.1, 10), n=st.integers(3, 12))
def test_grid_contains_zero_and_limits(lo, hi, n):
    g = accel_grid(lo, hi, n, True)
    assert len(g) == n and 0.0 in g
    assert g[0] == pytest.approx(lo) and g[-1] == pytest.approx(hi)
    assert np.all(np.diff(g) > 0)
