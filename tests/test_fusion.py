"""Fusion properties: order invariance over supporters, obstacle ranking, footprint, bytes."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cobev.classes import BevClass
from cobev.config import GridConfig
from cobev.forecast import ground_truth_forecast
from cobev.planning import (
    FUSION_MODES,
    SELECTION_RULES,
    ScoreTable,
    footprint_cells,
    plan,
    raster_bytes,
    score_candidates,
    sdf,
)


def _table(rng, n=5, t=3):
    f = rng.random
    return ScoreTable(
        (f((n, t)) * 4 - 1).astype(np.float32), f(n).astype(np.float32), (f(n) * t).astype(np.float32),
        (f(n) * t).astype(np.float32), (f(n) * t).astype(np.float32),
    )


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 4), st.sampled_from(sorted(FUSION_MODES)),
       st.sampled_from(sorted(SELECTION_RULES)))
def test_fusion_invariant_to_supporter_order(seed, num_sup, mode, rule):
    rng = np.random.default_rng(seed)
    ego = _table(rng)
    sups = [_table(rng) for _ in range(num_sup)]
    perm = rng.permutation(num_sup)
    a = plan(ego, sups, mode, rule)
    b = plan(ego, [sups[i] for i in perm], mode, rule)
    np.testing.assert_allclose(a.scores, b.scores, rtol=1e-12, atol=1e-12)
    assert sorted(int(perm[i]) for i in b.links) == list(a.links)
    assert a.bytes == b.bytes


def test_candidate_through_obstacle_ranks_below_free_one():
    grid = GridConfig(size=(40, 40), resolution_m=0.5)
    # The truth: a parked car 6 m ahead of the ego, in its lane (y = 0), at every future step.
    future = np.zeros((10, 40, 40), np.uint8)
    rows = slice(20 - 2, 20 + 2)  # y in [-1, 1]
    cols = slice(20 + 10, 20 + 14)  # x in [5, 7]
    future[:, rows, cols] = BevClass.OCCUPIED
    fc = ground_truth_forecast(future)
    d = sdf(fc.M == BevClass.OCCUPIED, grid.resolution_m, 5.0)
    t = np.arange(1, 11)[:, None] * 0.8  # 8 m/s
    straight = np.concatenate([t, 0 * t, 0 * t], 1)
    left = np.concatenate([t, 0 * t + 4.0, 0 * t], 1)  # the next lane, 4 m to the left
    cands = np.stack([straight, left])
    pose = np.array([100.0, 50.0, 0.3])
    table = score_candidates(fc, d, cands, pose, pose, grid, 4.5, 1.8, d_max_m=5.0)
    assert table.min_score()[0] < 0 < table.min_score()[1]
    assert table.f_o[0] > 0.4 and table.f_o[1] == 0.0  # the 2 m car covers 4/9 of the 4.5 m box
    for mode in FUSION_MODES:
        assert list(plan(table, [table], mode).ranking) == [1, 0]


def test_footprint_counts_cell_centres_inside():
    grid = GridConfig(size=(20, 20), resolution_m=0.5)
    # A 2 m x 1 m box at a cell corner, axis-aligned: 4 x 2 centres inside.
    fp = footprint_cells(np.array([[0.0, 0.0, 0.0]]), grid, 2.0, 1.0)
    assert fp.inside.sum() == 8 and fp.on_grid.all()
    # Rotated by 90 degrees: the same count.
    fp = footprint_cells(np.array([[0.0, 0.0, np.pi / 2]]), grid, 2.0, 1.0)
    assert fp.inside.sum() == 8
    # A tiny box falls back to the cell holding the pose.
    fp = footprint_cells(np.array([[0.1, 0.1, 0.0]]), grid, 0.1, 0.1)
    assert fp.inside.sum() == 1
    # Far off the grid: every footprint cell is off-grid.
    fp = footprint_cells(np.array([[50.0, 0.0, 0.0]]), grid, 2.0, 1.0)
    assert not (fp.on_grid & fp.inside).any()


def test_off_grid_candidate_is_unknown_free():
    grid = GridConfig(size=(8, 8), resolution_m=1.0)
    fc = ground_truth_forecast(np.full((2, 8, 8), BevClass.OCCUPIED, np.uint8))
    d = sdf(fc.M == BevClass.OCCUPIED, 1.0, 7.0)
    cands = np.array([[[30.0, 0.0, 0.0]] * 2])
    tab = score_candidates(fc, d, cands, np.zeros(3), np.zeros(3), grid, 2.0, 1.0, d_max_m=7.0)
    np.testing.assert_allclose(tab.C, 7.0)
    assert tab.p_o[0] == 0 and tab.f_s[0] == 0


def test_raster_bytes():
    assert raster_bytes(10, 160, 160) == 10 * 160 * 160 * 4 * 2
    assert raster_bytes(10, 160, 160, "uint8") == 256_000
    assert raster_bytes(10, 160, 160, "2bit") == 64_000


def test_normalised_uncertainty_fusion_by_hand():
    f32 = np.float32
    # Ego: candidate 0 min C = 10 (free), candidate 1 min C = 4; u = 1 (no occupancy, no shadow).
    ego = ScoreTable(np.array([[10.0, 12.0], [4.0, 6.0]], f32), np.zeros(2, f32), np.zeros(2, f32),
                     np.zeros(2, f32), np.zeros(2, f32))
    # Supporter sees occupancy on candidate 0: min C = -2, f_o = 1, p_o = 1 -> u = 2 * 2 = 4;
    # candidate 1 free, min C = 10, u = 1.
    sup = ScoreTable(np.array([[-2.0, -1.0], [10.0, 10.0]], f32), np.array([1.0, 0.0], f32),
                     np.array([1.0, 0.0], f32), np.zeros(2, f32), np.zeros(2, f32))
    p = plan(ego, [sup], "uncertainty_norm", selected=[0])
    # F_0 = (1 * 10 + 4 * -2) / (1 + 4) = 0.4;  F_1 = (1 * 4 + 1 * 10) / 2 = 7.
    np.testing.assert_allclose(p.scores, [0.4, 7.0])
    assert list(p.ranking) == [1, 0]
    # Eq. (15) as printed: F_0 = 10 - 8 = 2, F_1 = 14.
    np.testing.assert_allclose(plan(ego, [sup], "uncertainty", selected=[0]).scores, [2.0, 14.0])
    # Alone, the normalised mode is the ego's own min_t C, whatever u is.
    np.testing.assert_allclose(plan(ego, [], "uncertainty_norm").scores, [10.0, 4.0])


def test_ties_follow_the_given_order():
    from cobev.planning import prioritize, seeded_tie_order

    fused = np.array([1.0, 3.0, 1.0, 3.0, 0.0])
    # Default: ties keep candidate order.
    assert list(prioritize(fused)) == [1, 3, 0, 2, 4]
    # With a tie order, equal scores follow their position in it; unequal ones never move.
    assert list(prioritize(fused, np.array([3, 2, 4, 1, 0]))) == [3, 1, 2, 0, 4]
    a, b = seeded_tie_order(("s", "000", 40, "7"), 64), seeded_tie_order(("s", "000", 40, "7"), 64)
    assert np.array_equal(a, b) and sorted(a) == list(range(64))
    assert not np.array_equal(a, seeded_tie_order(("s", "000", 41, "7"), 64))


def test_brake_first_orders_by_braking_then_straightest():
    from cobev.planning import brake_first_tie_order, prioritize
    from cobev.scenarios.candidates import CandidateConfig

    cfg = CandidateConfig(num_linear=3, num_angular=3)  # linear (-6, 0, 3), angular (-0.6, 0, 0.6)
    np.testing.assert_allclose(cfg.accelerations()[[0, 1, 5]], [[-6, -0.6], [-6, 0], [0, 0.6]])
    order = brake_first_tie_order(cfg.accelerations())
    # Hardest braking first; within a row, straight, then the negative steer, then the positive.
    assert list(order) == [1, 0, 2, 4, 3, 5, 7, 6, 8]
    # Only ties move: the better score still wins.
    fused = np.zeros(9)
    fused[8] = 1.0
    assert list(prioritize(fused, order)[:3]) == [8, 1, 0]


def test_pipeline_tie_rule_decides_an_empty_road():
    from dataclasses import replace

    import pytest

    from cobev.data.recording import Recording
    from cobev.pipeline import PipelineSettings, run_scenario
    from cobev.planning import seeded_tie_order
    from cobev.scenarios.windows import WindowConfig, make_scenario

    f = np.arange(1, 41)
    rows = np.stack([np.zeros_like(f), f, 8 * (f - 30) * 0.1, 0 * f, 0 * f, 8 + 0 * f, 0 * f], 1)
    rec = Recording.from_rows("T", "000", ["1"], ["car"], [4.5], [1.8], [False], rows[:, 1],
                              rows[:, 0].astype(int), rows[:, 2:].astype(float))
    sc = make_scenario(rec, 30, 0, WindowConfig(), seed=0)
    # Nothing to see: every candidate scores +d_max, so the tie rule alone ranks them.
    base = PipelineSettings(forecaster="truth", mode="ego", all_modes=False)
    seeded = run_scenario(rec, None, sc, base)
    assert np.all(seeded.scores == seeded.scores[0])
    key = (sc.scene, sc.recording, int(sc.frame0), sc.ego_id)
    assert list(seeded.ranking) == list(seeded_tie_order(key, 64, 0))
    brake = run_scenario(rec, None, sc, replace(base, tie_rule="brake-first"))
    assert int(brake.ranking[0]) == 4  # (-6 m/s^2, 0 rad/s^2): row 0, the zero of the angular axis
    with pytest.raises(ValueError, match="tie_rule must be one of seeded, brake-first"):
        PipelineSettings(tie_rule="index")
