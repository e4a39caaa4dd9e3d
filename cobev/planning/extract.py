"""Eq. (5)-(10): distributed costmap extraction of the ego's candidates on one agent's forecast.

Footprint projection. The ego's box (``ego_length`` along the pose heading, ``ego_width``
across) is placed at each candidate pose in the agent's grid; the pixels "under the footprint"
are the cells whose **centres lie inside the closed box** (exact test, vectorised: a fixed
square window of cells around each pose is tested at once). A box too small to contain any cell
centre falls back to the one cell containing the pose. Cells of the footprint that fall off the
agent's grid are unknown: their SDF is ``+d_max`` (free as far as the agent knows), their M is
OUT_OF_RANGE and their P is one-hot OUT_OF_RANGE (so they add nothing to f_o, p_o, f_s, p_s).

Contact. Collisions are exact box overlaps, so the default ``[.]_min`` (Eq. 6) is evaluated on
the continuous footprint, not only at the cell centres under it: with D the SDF of Eq. (4)
extended between cell centres as ``D(p) = |p - o*| - res/2`` (o* the nearest OCCUPIED cell
centre; equal to Eq. 4 at every free cell centre), ``C = min over the box of D``, which is the
exact signed distance from the ego's box to the nearest OCCUPIED cell centre minus half a cell
(negative, by the penetration depth, when a centre lies inside the box). It is computed from a
window of cells around each pose that reaches ``CONTACT_MARGIN_M`` beyond the box; where no
OCCUPIED centre lies that close, the cell-centre minimum is used (both exceed the margin less
half a cell there, so the order near obstacles never depends on the fallback). Guarantee, with a
perfect forecast whose OCCUPIED cells are the centres inside the true boxes (boxes at least 1 m
across): a box that overlaps an agent scores below ``0.78 - res/2`` m and a box whose clearance to
every agent exceeds ``c`` scores above ``c - res/2``, so every candidate with more than 0.78 m of
clearance ranks above every colliding one; 0.78 m is the farthest a point of such a box can be
from the nearest cell centre inside it on 0.5 m cells (benchmarks/bench_contact.py measures the
ordering against the cell-centre reading, ``min_cells``). The cell-centre reading of Eq. (6)
(``min_cells``, ``max``, ``avg``) reduces the footprint cells of one pose to a value.

Strategies live in ``EXTRACTION_STRATEGIES`` by name; each maps :class:`FootprintValues` of
one forecast to (N, T) values C.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobev.classes import BevClass
from cobev.config import GridConfig
from cobev.forecast.types import Forecast
from cobev.geometry import agent_from_world, se2_matrix, transform_poses
from cobev.planning.costmap import D_MAX_M
from cobev.planning.registry import Registry

EXTRACTION_STRATEGIES = Registry("extraction strategy")

#: How far beyond the ego's box the exact contact distance is computed, metres.
CONTACT_MARGIN_M = 1.0


@dataclass(frozen=True)
class FootprintValues:
    """What one forecast holds under the ego's footprint at every candidate pose.

    Attributes:
        sdf: (N, T, K) float SDF (Eq. 4) at the window cells (``+d_max`` off the grid).
        inside: (N, T, K) bool, the window cell's centre lies inside the box.
        occupied: (N, T, K) bool, the window cell is OCCUPIED (False off the grid).
        clearance: (N, T, K) float32 signed distance from the cell centre to the box, metres
            (negative inside).
        half_cell_m: half the grid resolution.
    """

    sdf: np.ndarray
    inside: np.ndarray
    occupied: np.ndarray
    clearance: np.ndarray
    half_cell_m: float


def _reduce_cells(reduce):
    return lambda v: reduce(v.sdf, v.inside)


def extract_min(values: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Eq. (6) ``[.]_min`` over cell centres: the smallest value under the footprint."""
    return np.where(inside, values, np.inf).min(axis=-1)


def extract_max(values: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Eq. (6) ``[.]_max``: the largest value under the footprint."""
    return np.where(inside, values, -np.inf).max(axis=-1)


def extract_avg(values: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Eq. (6)-(10) ``[.]_avg``: the mean over the footprint cells."""
    return (values * inside).sum(axis=-1) / inside.sum(axis=-1)


@EXTRACTION_STRATEGIES.register("min")
def extract_min_contact(v: FootprintValues) -> np.ndarray:
    """Eq. (6) ``[.]_min`` on the continuous footprint (module docstring, Contact)."""
    exact = np.where(v.occupied, v.clearance, np.inf).min(axis=-1) - v.half_cell_m
    return np.where(np.isfinite(exact), exact, extract_min(v.sdf, v.inside))


EXTRACTION_STRATEGIES.register("min_cells")(_reduce_cells(extract_min))
EXTRACTION_STRATEGIES.register("max")(_reduce_cells(extract_max))
EXTRACTION_STRATEGIES.register("avg")(_reduce_cells(extract_avg))


def candidates_in_agent_frame(
    candidates_ego: np.ndarray, ego_pose_world: np.ndarray, agent_pose_world: np.ndarray
) -> np.ndarray:
    """Eq. (5): S_{a,i}^t = R_a^e S_{e,i}^t, the ego's candidates in agent a's frame.

    Args:
        candidates_ego: (N, T, 3) poses (x, y, yaw) in the ego frame at t = 0.
        ego_pose_world: (3,) the pose the ego broadcasts.
        agent_pose_world: (3,) agent a's own pose at t = 0 (its grid's frame).

    Returns:
        (N, T, 3) poses in agent a's frame.
    """
    r_ae = agent_from_world(np.asarray(agent_pose_world, float)) @ se2_matrix(*ego_pose_world)
    return transform_poses(r_ae, candidates_ego)


@dataclass(frozen=True)
class Footprint:
    """Cells under and around the ego's box at each pose, in one agent's grid.

    Attributes:
        rows, cols: (..., K) int cell indices of a window of K cells per pose (may be off-grid).
        inside: (..., K) bool, cell centre inside the box.
        on_grid: (..., K) bool, the cell exists in the grid.
        clearance: (..., K) float32 signed distance from the cell centre to the box, metres
            (negative inside); the window reaches ``margin_m`` beyond the box.
    """

    rows: np.ndarray
    cols: np.ndarray
    inside: np.ndarray
    on_grid: np.ndarray
    clearance: np.ndarray


def footprint_cells(
    poses_agent: np.ndarray, grid: GridConfig, length_m: float, width_m: float,
    margin_m: float = CONTACT_MARGIN_M,
) -> Footprint:
    """The cells whose centres lie inside the (length x width) box at each pose (..., 3), in a
    window that also holds every cell centre within ``margin_m`` of the box."""
    poses = np.asarray(poses_agent, dtype=np.float64)
    res = grid.resolution_m
    rows_n, cols_n = grid.size
    half_diag = 0.5 * float(np.hypot(length_m, width_m))
    k = int(np.ceil((half_diag + margin_m) / res)) + 1
    off = np.arange(-k, k + 1)
    # Shape: (K,) window offsets.
    dr, dc = (a.ravel() for a in np.meshgrid(off, off, indexing="ij"))
    # Continuous cell coordinates of the pose centre (conventions: col ~ +x, row ~ -y).
    row_c = 0.5 * rows_n - poses[..., 1] / res
    col_c = 0.5 * cols_n + poses[..., 0] / res
    r0 = np.floor(row_c).astype(np.int64)
    c0 = np.floor(col_c).astype(np.int64)
    rows = r0[..., None] + dr  # Shape: (..., K)
    cols = c0[..., None] + dc
    # Agent-frame centres of the window cells, relative to the pose.
    dx = (cols + 0.5 - 0.5 * cols_n) * res - poses[..., 0, None]
    dy = (0.5 * rows_n - rows - 0.5) * res - poses[..., 1, None]
    cy, sy = np.cos(poses[..., 2])[..., None], np.sin(poses[..., 2])[..., None]
    along = cy * dx + sy * dy
    across = -sy * dx + cy * dy
    eps = 1e-9
    ex = np.abs(along) - 0.5 * length_m  # Shape: (..., K) beyond the box along / across
    ey = np.abs(across) - 0.5 * width_m
    inside = (ex <= eps) & (ey <= eps)
    outside_d = np.hypot(np.maximum(ex, 0.0), np.maximum(ey, 0.0))
    clearance = np.where(inside, np.maximum(ex, ey), outside_d).astype(np.float32)
    centre = (dr == 0) & (dc == 0)
    empty = ~inside.any(axis=-1, keepdims=True)
    inside = inside | (empty & centre)
    on_grid = (rows >= 0) & (rows < rows_n) & (cols >= 0) & (cols < cols_n)
    return Footprint(rows, cols, inside, on_grid, clearance)


def footprint_occupied_max(m_occ_avg: np.ndarray) -> np.ndarray:
    """Eq. (7): f_o = max_t (M^t[S^t]_avg), M = occupied; (N, T) -> (N,)."""
    return m_occ_avg.max(axis=-1)


def footprint_occupied_confidence(p_occ_avg: np.ndarray) -> np.ndarray:
    """Eq. (8): p_o = sum_t P_occupied^t[S^t]_avg; (N, T) -> (N,)."""
    return p_occ_avg.sum(axis=-1)


def footprint_shadow_sum(m_shadow_avg: np.ndarray) -> np.ndarray:
    """Eq. (9): f_s = sum_t (M^t[S^t]_avg), M = shadow; (N, T) -> (N,)."""
    return m_shadow_avg.sum(axis=-1)


def footprint_shadow_confidence(p_shadow_avg: np.ndarray) -> np.ndarray:
    """Eq. (10): p_s = sum_t P_shadow^t[S^t]_avg; (N, T) -> (N,)."""
    return p_shadow_avg.sum(axis=-1)


@dataclass(frozen=True)
class ScoreTable:
    """One agent's scores of the ego's N candidates over T steps.

    Attributes:
        C: (N, T) float32 costmap values C^t (Eq. 6), metres, higher = safer.
        f_o: (N,) float32 Eq. (7), in [0, 1].
        p_o: (N,) float32 Eq. (8), in [0, T].
        f_s: (N,) float32 Eq. (9), in [0, T].
        p_s: (N,) float32 Eq. (10), in [0, T].
    """

    C: np.ndarray
    f_o: np.ndarray
    p_o: np.ndarray
    f_s: np.ndarray
    p_s: np.ndarray

    def __post_init__(self) -> None:
        n = self.C.shape[0]
        if self.C.ndim != 2 or any(getattr(self, k).shape != (n,) for k in ("f_o", "p_o", "f_s", "p_s")):
            raise ValueError("ScoreTable wants C (N, T) and f_o, p_o, f_s, p_s (N,)")

    @property
    def num_candidates(self) -> int:
        return int(self.C.shape[0])

    def min_score(self) -> np.ndarray:
        """(N,) min_t C^t_i, the per-candidate score that Eq. (13)-(15) sum."""
        return self.C.min(axis=1)


@dataclass(frozen=True, eq=False)
class FootprintPlan:
    """The ego's footprint window at every candidate pose in one agent's grid (Eq. 5 + the cells
    under and around the box), as flat gather indices; it depends only on the two poses, the
    candidates and the box, so it is computed once and reused for every forecast.

    Attributes:
        inside: (N, T, K) bool, cell centre inside the box.
        on_grid: (N, T, K) bool, the cell exists in the grid.
        flat: (N, T, K) int64 index into a (T, H, W) raster, raveled (off-grid cells clipped).
        clearance: (N, T, K) float32 signed distance from each cell centre to the box, metres.
        num_cells: H * W.
        half_cell_m: half the grid resolution.
        all_on_grid: every cell is on the grid (no fill needed).
    """

    inside: np.ndarray
    on_grid: np.ndarray
    flat: np.ndarray
    clearance: np.ndarray
    num_cells: int
    half_cell_m: float
    all_on_grid: bool


def plan_footprint(
    poses_agent: np.ndarray, grid: GridConfig, ego_length: float, ego_width: float
) -> FootprintPlan:
    """:class:`FootprintPlan` of candidate poses (N, T, 3) already in the agent's frame."""
    poses = np.asarray(poses_agent, dtype=np.float64)
    fp = footprint_cells(poses, grid, ego_length, ego_width)
    h, w = grid.size
    t = np.arange(poses.shape[1])[None, :, None]
    flat = (t * h + np.clip(fp.rows, 0, h - 1)) * w + np.clip(fp.cols, 0, w - 1)
    return FootprintPlan(fp.inside, fp.on_grid, flat, fp.clearance, h * w,
                         0.5 * grid.resolution_m, bool(fp.on_grid.all()))


def _take(values: np.ndarray, idx: np.ndarray, fp: FootprintPlan, fill) -> np.ndarray:
    vals = np.take(values.reshape(-1), idx)
    return vals if fp.all_on_grid else np.where(fp.on_grid, vals, fill)


def footprint_scores(
    fc: Forecast, sdf_maps: np.ndarray, fp: FootprintPlan, strategy: str = "min",
    d_max_m: float = D_MAX_M,
) -> ScoreTable:
    """Eq. (6)-(10) of one forecast from a precomputed :class:`FootprintPlan`."""
    T = fc.horizon
    if fp.flat.ndim != 3 or fp.flat.shape[1] != T:
        raise ValueError(f"footprint for {fp.flat.shape[1:2]} steps, forecast has {T}")
    if sdf_maps.shape != fc.M.shape:
        raise ValueError(f"sdf {sdf_maps.shape} does not match forecast {fc.M.shape}")
    reduce = EXTRACTION_STRATEGIES.get_named(strategy)
    m_vals = _take(fc.M, fp.flat, fp, np.uint8(BevClass.OUT_OF_RANGE))
    values = FootprintValues(
        sdf=_take(sdf_maps, fp.flat, fp, np.float32(d_max_m)), inside=fp.inside,
        occupied=m_vals == BevClass.OCCUPIED, clearance=fp.clearance, half_cell_m=fp.half_cell_m,
    )
    C = np.clip(reduce(values), -d_max_m, d_max_m)
    # Class c of step t sits at (t * C + c) * H * W + cell in the (T, C, H, W) tensor.
    nc = fc.P.shape[1]
    t_off = (np.arange(T) * (nc - 1) * fp.num_cells)[None, :, None]
    base = fp.flat + t_off
    p_occ = _take(fc.P, base + BevClass.OCCUPIED * fp.num_cells, fp, np.float32(0.0))
    p_sh = _take(fc.P, base + BevClass.SHADOW * fp.num_cells, fp, np.float32(0.0))
    return score_table(C, m_vals, p_occ, p_sh, fp.inside)


def extract_scores(
    fc: Forecast, sdf_maps: np.ndarray, poses_agent: np.ndarray, grid: GridConfig,
    ego_length: float, ego_width: float, strategy: str = "min", d_max_m: float = D_MAX_M,
) -> ScoreTable:
    """Eq. (6)-(10) on candidate poses (N, T, 3) already in the agent's frame."""
    poses = np.asarray(poses_agent, dtype=np.float64)
    T = fc.horizon
    if poses.ndim != 3 or poses.shape[1] != T or poses.shape[2] != 3:
        raise ValueError(f"candidate poses must be (N, {T}, 3), got {poses.shape}")
    fp = plan_footprint(poses, grid, ego_length, ego_width)
    return footprint_scores(fc, sdf_maps, fp, strategy, d_max_m)


def score_table(
    C: np.ndarray, m_vals: np.ndarray, p_occ: np.ndarray, p_sh: np.ndarray, inside: np.ndarray
) -> ScoreTable:
    """Eq. (7)-(10) from the values under each footprint, plus the extracted C (Eq. 6).

    Args:
        C: (N, T) extracted costmap values.
        m_vals: (N, T, K) argmax classes under the footprint samples; p_occ, p_sh: the same
            positions' OCCUPIED and SHADOW confidences; inside: (N, T, K) which samples count.
    """
    # The class averages are counts over the footprint: a float64 sum of 0/1 terms is an
    # exact integer in any order, so counting the cells gives the very ``extract_avg`` values
    # without the float copies of the masks; the cell count is shared by the four averages.
    n_in = inside.sum(axis=-1)
    m_occ = np.count_nonzero((m_vals == BevClass.OCCUPIED) & inside, axis=-1) / n_in
    m_sh = np.count_nonzero((m_vals == BevClass.SHADOW) & inside, axis=-1) / n_in
    f32 = np.float32
    return ScoreTable(
        C=C.astype(f32),
        f_o=footprint_occupied_max(m_occ).astype(f32),
        p_o=footprint_occupied_confidence((p_occ * inside).sum(axis=-1) / n_in).astype(f32),
        f_s=footprint_shadow_sum(m_sh).astype(f32),
        p_s=footprint_shadow_confidence((p_sh * inside).sum(axis=-1) / n_in).astype(f32),
    )


def score_candidates(
    fc: Forecast, sdf_maps: np.ndarray, candidates_ego: np.ndarray, ego_pose_world: np.ndarray,
    agent_pose_world: np.ndarray, grid: GridConfig, ego_length: float, ego_width: float,
    strategy: str = "min", d_max_m: float = D_MAX_M,
) -> ScoreTable:
    """Eq. (5)-(10): what agent a computes for the ego's candidates from the broadcast pose.

    Args:
        fc: agent a's forecast (its grid at t = 0).
        sdf_maps: (T, H, W) float32 SDF of ``fc.M == OCCUPIED`` (Eq. 4).
        candidates_ego: (N, T, 3) ego-frame candidates.
        ego_pose_world, agent_pose_world: (3,) world poses at t = 0 (equal for the ego itself).
        grid: the grid of ``fc``.
        ego_length, ego_width: the ego's box, metres.
        strategy: name in ``EXTRACTION_STRATEGIES``.
        d_max_m: the SDF clip; value of off-grid cells.
    """
    poses = candidates_in_agent_frame(candidates_ego, ego_pose_world, agent_pose_world)
    return extract_scores(fc, sdf_maps, poses, grid, ego_length, ego_width, strategy, d_max_m)
