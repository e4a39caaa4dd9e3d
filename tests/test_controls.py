"""The single-agent controls of Table 1: ``ego+uncertainty`` (Eq. 15 over the ego alone) and
``ego+caution`` (SHADOW grown by a pedestrian's 1 s reach counts as OCCUPIED; the footprint-only
reading ``caution_scores`` is kept as a named alternative), hand-worked."""

import numpy as np
import pytest

from cobev.classes import BevClass
from cobev.config import GridConfig
from cobev.forecast import ground_truth_forecast
from cobev.pipeline.methods import CONTROLS, METHODS, PlanInputs
from cobev.planning import (
    PEDESTRIAN_REACH_M,
    ScoreTable,
    caution_scores,
    footprint_scores,
    plan,
    plan_footprint,
    reach_obstacles,
    reach_table,
    sdf,
    uncertainty_weight,
)

GRID = GridConfig(size=(40, 40), resolution_m=0.5)  # 20 m x 20 m, the ego at the centre
D_MAX = 5.0


def _inputs(ego, supporters=(), caution=None):
    n = ego.num_candidates
    return PlanInputs(ego, tuple(supporters), None, None, "more_concerned", np.arange(n),
                      np.random.default_rng(0), caution)


def _decide(name, x):
    return METHODS.get_named((name, 0)).decide(x)


def _cells(x0, x1, y0, y1):
    """Rows and columns of the cells with centres in x in [x0, x1], y in [y0, y1] (agent frame)."""
    h, w = GRID.size
    r = GRID.resolution_m
    return slice(int(0.5 * h - y1 / r), int(0.5 * h - y0 / r)), slice(int(0.5 * w + x0 / r),
                                                                    int(0.5 * w + x1 / r))


def _plans():
    """Candidate 0 brakes (4 m/s at -4 m/s^2, ends 2 m ahead), candidate 1 keeps 8 m/s."""
    t = np.arange(1, 11)[:, None] * 0.1
    brake = np.concatenate([4.0 * t - 2.0 * t**2, 0 * t, 0 * t], 1)
    drive = np.concatenate([8.0 * t, 0 * t, 0 * t], 1)
    return plan_footprint(np.stack([brake, drive]), GRID, 4.5, 1.8)


def _tables(future):
    """(the ego's ScoreTable, its table on the reach costmap) of a (T, H, W) true future."""
    fc = ground_truth_forecast(future)
    fp = _plans()
    d = sdf(fc.M == BevClass.OCCUPIED, GRID.resolution_m, D_MAX)
    return (footprint_scores(fc, d, fp, "min", D_MAX),
            reach_table(fc, fp, GRID.resolution_m, "min", D_MAX))


def _scene(shadow: bool):
    """A car stopped 3.5-5 m behind the ego (every step); optionally a SHADOW patch across the
    lane 6-9 m ahead, beyond the braking plan's reach (``_plans``: brake, drive)."""
    future = np.zeros((10, *GRID.size), np.uint8)
    future[(slice(None), *_cells(-5.0, -3.5, -1.0, 1.0))] = BevClass.OCCUPIED
    if shadow:
        future[(slice(None), *_cells(6.0, 9.0, -2.0, 2.0))] = BevClass.SHADOW
    return _tables(future)


def test_the_controls_are_registered_rows():
    for key in (("ego+uncertainty", 0), ("ego+caution", 0), ("ego+brake", 0)):
        assert key in METHODS and key in CONTROLS
    assert CONTROLS == (("ego", 0), ("ego+uncertainty", 0), ("ego+caution", 0), ("ego+brake", 0))


def _straight(speed_mps, accel_mps2):
    """(T, 3) poses straight ahead at 10 Hz for 1 s, speed clamped at zero."""
    t = np.arange(1, 11) * 0.1
    v = np.maximum(speed_mps + accel_mps2 * t, 0.0)
    x = np.cumsum(v * 0.1)
    return np.stack([x, 0 * x, 0 * x], 1)


def test_ego_brake_takes_the_hardest_braking_plan_within_a_tenth_of_a_metre():
    # Three plans from 6 m/s: keep speed (best score 5.0), brake at -2 (4.95, in the band),
    # brake at -6 (4.8, out of the band). The ego's plain ranking drives on; +brake takes the
    # -2 plan, the hardest braking one within 0.1 m of the best; the -6 plan stays last.
    cands = np.stack([_straight(6.0, 0.0), _straight(6.0, -2.0), _straight(6.0, -6.0)])
    C = np.array([[5.0] * 10, [4.95] * 10, [4.8] * 10], np.float32)
    z = np.zeros(3, np.float32)
    ego = ScoreTable(C, z, z, z, z)
    x = PlanInputs(ego, (), None, None, "more_concerned", np.arange(3),
                   np.random.default_rng(0), None, candidates=cands)
    assert _decide("ego", x).ranking.tolist() == [0, 1, 2]
    d = _decide("ego+brake", x)
    assert d.ranking.tolist() == [1, 0, 2] and d.links == () and d.bytes == 0
    assert d.scores[1] > d.scores[0] > d.scores[2] == pytest.approx(4.8)
    with pytest.raises(ValueError, match="candidates"):
        _decide("ego+brake", _inputs(ego))


def test_caution_drives_into_near_shadow_below_braking():
    (clear, clear_reach), (shaded, reach) = _scene(False), _scene(True)
    # The car behind is nearer the braking plan: the ego prefers driving on, with or without shadow.
    assert shaded.min_score()[1] > shaded.min_score()[0] > 0
    assert shaded.f_s[0] == 0 and shaded.f_s[1] > 1.0  # only the plan that drives on enters it
    assert list(_decide("ego", _inputs(shaded)).ranking) == [1, 0]
    d = _decide("ego+caution", _inputs(shaded, caution=reach))
    assert list(d.ranking) == [0, 1] and d.links == () and d.bytes == 0
    # The shadow grown by 1.5 m reaches into the driving plan and stops short of the braking one.
    assert d.scores[1] < 0 < d.scores[0]
    # Without the shadow, caution changes nothing.
    assert clear.f_s.max() == 0
    assert list(_decide("ego+caution", _inputs(clear, caution=clear_reach)).ranking) == [1, 0]


def test_caution_without_shadow_is_the_ego():
    """On random futures with OCCUPIED cells and no SHADOW, the reach table is the ego's own
    and ego+caution ranks exactly as ego (the reach table built, not assumed)."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        future = np.where(rng.random((10, *GRID.size)) < 0.02, BevClass.OCCUPIED,
                          BevClass.EMPTY).astype(np.uint8)
        ego, reach = _tables(future)
        np.testing.assert_array_equal(reach.C, ego.C)
        order = rng.permutation(ego.num_candidates)
        x = PlanInputs(ego, (), None, None, "more_concerned", order, rng, reach)
        np.testing.assert_array_equal(_decide("ego+caution", x).ranking, _decide("ego", x).ranking)
        np.testing.assert_array_equal(caution_scores(ego), ego.min_score().astype(np.float64))


def test_caution_orders_shadowed_plans_by_shadow_and_contact():
    C = np.array([[3.0, 2.0], [3.0, 2.0], [3.0, -1.0], [0.5, 0.4]], np.float32)
    f_s = np.array([0.0, 2.0, 1.0, 0.0], np.float32)
    z = np.zeros(4, np.float32)
    got = caution_scores(ScoreTable(C, z, z, f_s, z), lam=0.2)
    np.testing.assert_allclose(got, [2.0, -0.4, -1.0, 0.4])
    with pytest.raises(ValueError):
        caution_scores(ScoreTable(C, z, z, f_s, z), lam=0.0)


def test_ego_uncertainty_is_eq15_over_the_ego_alone():
    rng = np.random.default_rng(5)

    def table():
        n, t = 16, 10
        return ScoreTable((rng.random((n, t)) * 8 - 2).astype(np.float32),
                          rng.random(n).astype(np.float32), (rng.random(n) * t).astype(np.float32),
                          (rng.random(n) * t).astype(np.float32), (rng.random(n) * t).astype(np.float32))

    ego, sups = table(), [table(), table()]
    # Supporters far more concerned than the ego: the control still uses none of them.
    sups = [ScoreTable(s.C, s.f_o, s.p_o + 100.0, s.f_s, s.p_s) for s in sups]
    d = _decide("ego+uncertainty", _inputs(ego, sups))
    assert d.links == () and d.bytes == 0
    want = uncertainty_weight(ego) * ego.min_score()
    np.testing.assert_allclose(d.scores, want, rtol=1e-12)
    # Hand-worked u for one candidate: (1 + f_o)(1 + p_o) / ((1 + f_s)(1 + p_s)).
    u0 = (1 + ego.f_o[0]) * (1 + ego.p_o[0]) / ((1 + ego.f_s[0]) * (1 + ego.p_s[0]))
    assert d.scores[0] == pytest.approx(u0 * ego.C[0].min(), rel=1e-6)
    # The paper's uncertainty-aware fusion with no supporter gives the same decision.
    p = plan(ego, [], "uncertainty", tie_order=np.arange(16))
    np.testing.assert_array_equal(d.ranking, p.ranking)
    assert p.bytes == 0 and p.links == ()
    assert _decide("ego+caution", _inputs(ego, sups, caution=ego)).bytes == 0


def test_reach_obstacles_grow_shadow_by_the_pedestrian_reach():
    M = np.zeros((2, 21, 21), np.uint8)
    M[0, 3, 3] = BevClass.OCCUPIED
    np.testing.assert_array_equal(reach_obstacles(M, 0.5), M == BevClass.OCCUPIED)  # no shadow
    M[1, 10, 10] = BevClass.SHADOW
    got = reach_obstacles(M, 0.5, 1.5)
    r, c = np.nonzero(got[1])
    dist = np.hypot(r - 10, c - 10) * 0.5
    assert dist.max() == pytest.approx(1.5) and got[1].sum() == np.sum(
        np.hypot(*np.meshgrid(np.arange(-10, 11), np.arange(-10, 11))) * 0.5 <= 1.5 + 1e-9)
    assert got[0].sum() == 1 and PEDESTRIAN_REACH_M == 1.5


def test_reach_table_sees_shadow_beside_the_path():
    """A truck's shadow 0.6-3 m beside the lane, 7-9 m ahead: the plan that drives past it never
    enters it (the footprint rule is blind), but passes within the pedestrian's reach."""
    future = np.zeros((10, *GRID.size), np.uint8)
    future[(slice(None), *_cells(7.0, 9.0, 1.5, 4.0))] = BevClass.SHADOW
    ego, reach = _tables(future)
    assert ego.f_s.max() == 0  # no shadow under either footprint
    np.testing.assert_array_equal(caution_scores(ego), ego.min_score())
    s = reach.min_score()
    assert s[1] < 0 < s[0]  # driving past comes within 1.5 m of the shadow, braking does not
    # With no shadow at all the reach costmap is the ego's.
    clear, clear_reach = _tables(np.zeros((10, *GRID.size), np.uint8))
    np.testing.assert_array_equal(clear.C, clear_reach.C)
