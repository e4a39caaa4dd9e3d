"""The ego footprint in an agent's grid, computed once per pose pair, and the scores (Eq. 5-10).

Part of ``cobev.pipeline`` (see its docstring).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobev.classes import BevClass
from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.forecast import Forecast
from cobev.pipeline.types import (
    TOP_K,
)
from cobev.planning import (
    D_MAX_M,
    EXTRACTION_STRATEGIES,
    ScoreTable,
    candidates_in_agent_frame,
    footprint_cells,
)
from cobev.planning.extract import score_table
from cobev.scenarios.candidates import CandidateConfig, make_candidates
from cobev.scenarios.windows import Scenario


@dataclass(frozen=True, eq=False)
class FootprintPlan:
    """The ego's footprint cells at every candidate pose in one agent's grid (Eq. 5 + the cells
    under the box, ``cobev.planning.footprint_cells``), as flat gather indices.

    Attributes:
        inside: (N, T, K) bool, cell centre inside the box.
        on_grid: (N, T, K) bool, the cell exists in the grid.
        flat: (N, T, K) int64 index into a (T, H, W) raster, raveled (off-grid cells clipped).
        flat_p: (N, T, K) int64 index of class 0 into a (T, C, H, W) probability tensor.
        all_on_grid: every cell is on the grid (no fill needed).
    """

    inside: np.ndarray
    on_grid: np.ndarray
    flat: np.ndarray
    flat_p: np.ndarray
    all_on_grid: bool


def footprint_plan(
    candidates_ego: np.ndarray,
    ego_pose_world: np.ndarray,
    agent_pose_world: np.ndarray,
    sim: SimConfig,
    ego_length: float,
    ego_width: float,
    num_classes: int = 4,
) -> FootprintPlan:
    """Where the ego's candidates fall in agent a's grid (Eq. 5), once per pair of poses."""
    poses = candidates_in_agent_frame(candidates_ego, ego_pose_world, agent_pose_world)
    fp = footprint_cells(poses, sim.grid, ego_length, ego_width)
    h, w = sim.grid.size
    t = np.arange(poses.shape[1])[None, :, None]
    r = np.clip(fp.rows, 0, h - 1)
    c = np.clip(fp.cols, 0, w - 1)
    flat = (t * h + r) * w + c
    flat_p = (t * num_classes * h + r) * w + c
    return FootprintPlan(fp.inside, fp.on_grid, flat, flat_p, bool(fp.on_grid.all()))


def _take(values: np.ndarray, idx: np.ndarray, fp: FootprintPlan, fill: float) -> np.ndarray:
    vals = np.take(values.reshape(-1), idx)
    return vals if fp.all_on_grid else np.where(fp.on_grid, vals, fill)


def footprint_scores(
    fc: Forecast,
    sdf_maps: np.ndarray,
    fp: FootprintPlan,
    strategy: str = "min",
    d_max_m: float = D_MAX_M,
) -> ScoreTable:
    """Eq. (6)-(10) from a precomputed footprint: the same numbers as
    ``cobev.planning.score_candidates`` (tests/test_app_pipeline.py checks it), without
    re-placing the footprint."""
    reduce = EXTRACTION_STRATEGIES.get_named(strategy)
    hw = int(np.prod(fc.M.shape[1:]))
    C = reduce(_take(sdf_maps, fp.flat, fp, d_max_m), fp.inside)
    m_vals = _take(fc.M, fp.flat, fp, float(BevClass.OUT_OF_RANGE))
    p_occ = _take(fc.P, fp.flat_p + BevClass.OCCUPIED * hw, fp, 0.0)
    p_sh = _take(fc.P, fp.flat_p + BevClass.SHADOW * hw, fp, 0.0)
    return score_table(C, m_vals, p_occ, p_sh, fp.inside)


def candidates_ego(recording: Recording, scenario: Scenario, cfg: CandidateConfig) -> np.ndarray:
    """(N, T, 3) the ego's candidates in its frame at t = 0 (from its speed there)."""
    st = recording.state_at(scenario.ego, scenario.frame0)
    if st is None:
        raise ValueError(f"ego {scenario.ego_id} is absent at frame {scenario.frame0}")
    return make_candidates(float(np.hypot(st[3], st[4])), cfg)


def topk_collision(colliding: np.ndarray, ranking: np.ndarray, ks=TOP_K) -> dict[int, float]:
    """k -> share of the k best-ranked candidates that collide (DESIGN.md section 4)."""
    return {int(k): float(np.mean(colliding[ranking[:k]])) for k in ks}
