"""State-based extrapolations of the forecaster headroom table (cobev.forecast.headroom):
positions worked out by hand, and a scene where the constant-velocity bound is exact."""

from __future__ import annotations

import numpy as np
import pytest

from cobev.forecast.headroom import extrapolate, extrapolated_recording, sample_confusions


def test_constant_velocity_moves_ten_metres_in_a_second_at_ten_mps():
    out = extrapolate(np.array([1.0, 2.0, 0.3, 6.0, 8.0]), None, "state_cv", 10, 0.5)
    assert out.shape == (10, 5)
    # Along the velocity (0.6, 0.8) at 10 m/s: 1 m per frame; the box's yaw is kept.
    np.testing.assert_allclose(out[9, :2], [1.0 + 6.0, 2.0 + 8.0], atol=1e-9)
    np.testing.assert_allclose(out[4, :2], [1.0 + 3.0, 2.0 + 4.0], atol=1e-9)
    np.testing.assert_allclose(out[:, 2], 0.3)


def test_acceleration_from_the_speed_change_and_a_stop_that_stays():
    back = np.array([0.0, 0.0, 0.0, 11.0, 0.0])  # 11 m/s half a second ago: a = -2 m/s^2
    out = extrapolate(np.array([0.0, 0.0, 0.0, 10.0, 0.0]), back, "state_ca", 10, 0.5)
    assert out[9, 0] == pytest.approx(10.0 * 1.0 - 0.5 * 2.0 * 1.0, abs=1e-6)  # 9 m
    assert out[9, 3] == pytest.approx(8.0, abs=1e-9)
    # 2 m/s now, 5 m/s before: a = -6 m/s^2, stopped after 1/3 s at 2/3 - 3/9 = 1/3 m.
    slow = extrapolate(np.array([0.0, 0.0, 0.0, 2.0, 0.0]), np.array([0, 0, 0, 5.0, 0]),
                       "state_ca", 10, 0.5)
    assert slow[9, 0] == pytest.approx(1.0 / 3.0, abs=1e-3)
    assert slow[9, 3] == 0.0
    # The turn-free model ignores the history's speed change.
    cv = extrapolate(np.array([0.0, 0.0, 0.0, 2.0, 0.0]), np.array([0, 0, 0, 5.0, 0]),
                     "state_cv", 10, 0.5)
    assert cv[9, 0] == pytest.approx(2.0)


def test_turn_rate_from_the_heading_change_follows_the_circle():
    # Heading -0.25 rad half a second ago, 0 now: 0.5 rad/s; at 10 m/s a 20 m radius.
    back = np.array([0.0, 0.0, -0.25, 10.0, 0.0])
    out = extrapolate(np.array([0.0, 0.0, 0.0, 10.0, 0.0]), back, "state_ctrv", 10, 0.5)
    np.testing.assert_allclose(out[9, :2], [20 * np.sin(0.5), 20 * (1 - np.cos(0.5))],
                               atol=1e-3)
    assert out[9, 2] == pytest.approx(0.5, abs=1e-9)
    # A pedestrian does not turn (its yaw is not a heading).
    ped = extrapolate(np.array([0.0, 0.0, 0.0, 1.0, 0.0]), back, "state_ctrv", 10, 0.5,
                      pedestrian=True)
    np.testing.assert_allclose(ped[9, :2], [1.0, 0.0], atol=1e-9)


def test_unknown_model_is_refused():
    with pytest.raises(ValueError, match="state_cv"):
        extrapolate(np.zeros(5), None, "kalman", 10, 0.5)


def _braking_scene(make_recording):
    """Ego "1" parked at the origin facing east; car "2" drives west at 10 m/s and from frame 20
    (t = -1 s) brakes at 2 m/s^2, passing x = 20 at frame 30 (t = 0) at 8 m/s (frames 1..50)."""
    f = np.arange(1, 51)
    t = (f - 30) * 0.1
    v = np.where(t <= -1.0, 10.0, 8.0 - 2.0 * t)
    x = np.where(t <= -1.0, 20.0 + 9.0 - 10.0 * (t + 1.0), 20.0 - (8.0 * t - t ** 2))
    car = np.stack([x, 0 * t, np.full_like(t, np.pi), -v, 0 * t], axis=1)
    ego = np.tile([0.0, 0.0, 0.0, 0.0, 0.0], (len(f), 1))
    return make_recording([
        {"id": "1", "type": "car", "length": 4.0, "width": 2.0, "frames": f, "state": ego},
        {"id": "2", "type": "car", "length": 4.0, "width": 2.0, "frames": f, "state": car},
    ])


def test_extrapolated_recording_replaces_only_the_future_rows(make_recording):
    rec = _braking_scene(make_recording)
    ex = extrapolated_recording(rec, 30, [1], "state_cv", 10)
    fr, st = ex.track(1)
    fr0, st0 = rec.track(1)
    past = fr <= 30
    np.testing.assert_array_equal(st[past], st0[past])
    # Frames 31..40 hold 8 m/s westwards from x = 20; frame 41 on is the recording's again.
    np.testing.assert_allclose(st[fr == 40, 0], [20.0 - 8.0], atol=1e-9)
    np.testing.assert_array_equal(st[fr > 40], st0[fr > 40])
    np.testing.assert_array_equal(ex.track(0)[1], rec.track(0)[1])


def test_acceleration_bound_is_exact_where_constant_velocity_is_not(make_recording):
    from cobev.config import SimConfig
    from cobev.forecast.metrics import occupied_iou
    from cobev.forecast.model import ForecastConfig
    from cobev.scenarios.windows import WindowConfig, make_scenarios

    rec = _braking_scene(make_recording)
    sc = next(s for s in make_scenarios(rec, WindowConfig(stride_frames=1), seed=0)
              if s.frame0 == 30 and rec.track_ids[s.ego] == "1")
    cms = sample_confusions(rec, sc, sc.ego, ForecastConfig(prior="ctrv"), SimConfig())
    # Braking steadily since t = -1 s: 9 m/s half a second ago, 8 now, a = -2 m/s^2, which
    # constant acceleration carries on exactly...
    assert occupied_iou(cms["state_ca"][9]) == pytest.approx(1.0)
    # ...while constant velocity puts the car 1 m too far at 1 s: a 4 m box shifted by 1 m
    # along its length overlaps 3 of 5 m (0.5 m cells).
    assert occupied_iou(cms["state_cv"][9]) == pytest.approx(3.0 / 5.0, abs=0.06)
    assert set(cms) == {"state_cv", "state_ctrv", "state_ca", "state_ctra", "ctrv"}
