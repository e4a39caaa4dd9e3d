"""Eq. (5)-(17) on one hand-worked example: a 3 x 3 grid, two agents, two candidates.

Grid: 1 m cells, 3 x 3, so cell (r, c) has its centre at agent-frame (x, y) = (c - 1, 1 - r).
Ego box 2 m x 1 m: at pose (0.5, 0, 0) it covers the centres of cells (1, 1) and (1, 2).
T = 2 steps; both candidates stand still:
  cand 0 at ego-frame (0.5, 0, 0)  -> ego cells (1, 1), (1, 2)
  cand 1 at ego-frame (-0.5, 1, 0) -> ego cells (0, 0), (0, 1)
Supporter B sits 1 m ahead of the ego facing it: world ego (10, 5, 0), B (11, 5, pi), so an
ego-frame (x, y) is B-frame (1 - x, -y):
  cand 0 -> (0.5, 0)  -> B cells (1, 1), (1, 2)
  cand 1 -> (1.5, -1) -> B cells (2, 2) and (2, 3), which is off B's grid.
"""

import numpy as np
import pytest

from cobev.config import GridConfig
from cobev.forecast import Forecast
from cobev.planning import (
    candidates_in_agent_frame,
    concern,
    plan,
    prioritize,
    score_candidates,
    sdf,
    uncertainty_weight,
)

GRID = GridConfig(size=(3, 3), resolution_m=1.0)
EGO_POSE = np.array([10.0, 5.0, 0.0])
B_POSE = np.array([11.0, 5.0, np.pi])
CANDS = np.array([[[0.5, 0.0, 0.0]] * 2, [[-0.5, 1.0, 0.0]] * 2])  # (N=2, T=2, 3)
S5, S2 = np.sqrt(5) - 0.5, np.sqrt(2) - 0.5  # SDF values at distances sqrt(5), sqrt(2)


def _forecast(cells: dict) -> Forecast:
    """P empty everywhere except {(t, r, c): [p_empty, p_occ, p_shadow, p_oor]}."""
    P = np.zeros((2, 4, 3, 3), np.float32)
    P[:, 0] = 1.0
    for (t, r, c), p in cells.items():
        P[t, :, r, c] = p
    return Forecast(P)


# Ego: (1, 2) occupied at both steps (P_occ 0.6 then 0.55); (0, 1) shadow at t = 2 (P_sh 0.6).
EGO_FC = _forecast({(0, 1, 2): [0.4, 0.6, 0, 0], (1, 1, 2): [0.45, 0.55, 0, 0], (1, 0, 1): [0.4, 0, 0.6, 0]})
# B: (2, 2) shadow at t = 1 (P_occ 0.2, P_sh 0.6), occupied at t = 2 (P_occ 0.98).
B_FC = _forecast({(0, 2, 2): [0.2, 0.2, 0.6, 0], (1, 2, 2): [0.02, 0.98, 0, 0]})


def _tables(strategy="min_cells"):
    out = []
    for fc, pose in ((EGO_FC, EGO_POSE), (B_FC, B_POSE)):
        d = sdf(fc.M == 1, 1.0, 10.0)
        out.append(score_candidates(fc, d, CANDS, EGO_POSE, pose, GRID, 2.0, 1.0, strategy))
    return out


def test_eq5_candidates_into_supporter_frame():
    s_b = candidates_in_agent_frame(CANDS, EGO_POSE, B_POSE)
    np.testing.assert_allclose(s_b[0, 0, :2], [0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(s_b[1, 1, :2], [1.5, -1.0], atol=1e-12)
    assert np.isclose(abs(s_b[0, 0, 2]), np.pi)


def test_eq6_strategies():
    # Ego SDF (same mask both steps): (1,1) 0.5, (1,2) -0.5, (0,0) sqrt5-.5, (0,1) sqrt2-.5.
    # B SDF: t=1 no occupied -> +10; t=2 (2,2) -0.5, (1,1) sqrt2-.5, (1,2) 0.5, off-grid +10.
    ego, b = _tables("min_cells")
    np.testing.assert_allclose(ego.C, [[-0.5, -0.5], [S2, S2]], atol=1e-5)
    np.testing.assert_allclose(b.C, [[10, 0.5], [10, -0.5]], atol=1e-5)
    # "min" on the continuous footprint: signed distance from the 2 x 1 box to the nearest
    # occupied cell centre, minus half a cell (0.5 m here). Ego cand 0 (box x in [-0.5, 1.5],
    # y in [-0.5, 0.5]) holds the occupied centre (1, 0) 0.5 m inside: -0.5 - 0.5. Ego cand 1
    # (x in [-1.5, 0.5], y in [0.5, 1.5]) misses it by (0.5, 0.5): sqrt(0.5) - 0.5.
    # B at t = 2 (occupied centre (1, -1) in B's frame): cand 0 clears it by 0.5 across
    # (0.5 - 0.5), cand 1 holds it 0.5 inside (-1); t = 1 has no occupied cell: +10.
    ego, b = _tables("min")
    np.testing.assert_allclose(ego.C, [[-1.0, -1.0], [np.sqrt(0.5) - 0.5] * 2], atol=1e-5)
    np.testing.assert_allclose(b.C, [[10, 0.0], [10, -1.0]], atol=1e-5)
    ego, b = _tables("max")
    np.testing.assert_allclose(ego.C, [[0.5, 0.5], [S5, S5]], atol=1e-5)
    np.testing.assert_allclose(b.C, [[10, S2], [10, 10]], atol=1e-5)
    ego, b = _tables("avg")
    np.testing.assert_allclose(ego.C, [[0, 0], [(S5 + S2) / 2] * 2], atol=1e-5)
    np.testing.assert_allclose(b.C, [[10, (S2 + 0.5) / 2], [10, 4.75]], atol=1e-5)


def test_eq7_to_10_uncertainty_terms():
    ego, b = _tables()
    # Ego cand 0: occupied on 1 of 2 cells at both steps -> f_o = 0.5; p_o = 0.6/2 + 0.55/2.
    # Ego cand 1: shadow on 1 of 2 cells at t=2 -> f_s = 0.5, p_s = 0.6/2.
    np.testing.assert_allclose(ego.f_o, [0.5, 0.0])
    np.testing.assert_allclose(ego.p_o, [0.575, 0.0], atol=1e-6)
    np.testing.assert_allclose(ego.f_s, [0.0, 0.5])
    np.testing.assert_allclose(ego.p_s, [0.0, 0.3], atol=1e-6)
    # B cand 1 (cells (2,2) and an off-grid one that counts as OUT_OF_RANGE):
    # t=1 shadow -> f_s 0.5, p_s 0.6/2, p_occ 0.2/2; t=2 occupied -> f_o 0.5, p_occ 0.98/2.
    np.testing.assert_allclose(b.f_o, [0.0, 0.5])
    np.testing.assert_allclose(b.p_o, [0.0, 0.59], atol=1e-6)
    np.testing.assert_allclose(b.f_s, [0.0, 0.5])
    np.testing.assert_allclose(b.p_s, [0.0, 0.3], atol=1e-6)


def test_eq11_12_concern_and_selection():
    ego, b = _tables()
    assert np.isclose(concern(ego), 0.575) and np.isclose(concern(b), 0.59)
    # B (0.59) is more concerned than the ego (0.575): both rules link B.
    for rule in ("argmax", "more_concerned"):
        assert plan(ego, [b], "selective", rule).links == (0,)
    # With a calmer copy of B the ego is the argmax: zero links.
    calm = type(b)(b.C, b.f_o, b.p_o * 0.5, b.f_s, b.p_s)
    assert plan(ego, [calm], "selective", "argmax").links == ()
    assert plan(ego, [calm, b], "selective", "argmax").links == (1,)


def test_eq13_to_17_fusion_and_ranking():
    ego, b = _tables()
    # Eq. 16: u_ego = [(1.5)(1.575)/1, 1/((1.5)(1.3))]; u_b = [1, (1.5)(1.59)/((1.5)(1.3))].
    np.testing.assert_allclose(uncertainty_weight(ego), [2.3625, 1 / 1.95], rtol=1e-6)
    np.testing.assert_allclose(uncertainty_weight(b), [1.0, 1.59 / 1.3], rtol=1e-6)
    p = plan(ego, [b], "ego")
    np.testing.assert_allclose(p.scores, [-0.5, S2], atol=1e-6)
    assert p.links == () and p.bytes == 0
    p = plan(ego, [b], "naive")  # Eq. 13: [-0.5 + 0.5, S2 - 0.5]
    np.testing.assert_allclose(p.scores, [0.0, S2 - 0.5], atol=1e-6)
    assert p.bytes == 16 + 2 * 4  # pose broadcast + 2 scores
    p = plan(ego, [b], "selective")  # Eq. 14 with B selected
    np.testing.assert_allclose(p.scores, [0.0, S2 - 0.5], atol=1e-6)
    assert p.bytes == 16 + 4 + 2 * 4  # + B's concern
    p = plan(ego, [b], "uncertainty")  # Eq. 15
    expected = [2.3625 * -0.5 + 1.0 * 0.5, S2 / 1.95 + 1.59 / 1.3 * -0.5]
    np.testing.assert_allclose(p.scores, expected, rtol=1e-5)
    assert p.bytes == 16 + 4 + 2 * (4 + 4)  # + 2 weights u
    np.testing.assert_array_equal(p.ranking, [1, 0])  # Eq. 17: higher = safer first


def test_prioritize_is_stable():
    np.testing.assert_array_equal(prioritize([1.0, 2.0, 1.0, 2.0]), [1, 3, 0, 2])


def test_unknown_names_fail_clearly():
    ego, b = _tables()
    with pytest.raises(KeyError, match="known"):
        plan(ego, [b], "bogus")
    with pytest.raises(KeyError, match="known"):
        _tables("median")
