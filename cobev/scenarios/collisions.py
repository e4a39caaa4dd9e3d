"""Oriented-box overlap (separating axis theorem) of the ego's candidate boxes against every
other agent's true box, vectorised over candidates x steps x agents (DESIGN.md section 4:
"a candidate collides at step t if the ego's box at that pose overlaps another agent's true box
at frame t").

Touching boxes (a separation of exactly 0 on every axis) count as overlapping: the test is
``|d . u| <= r_a + r_b`` on all four axes, conservative for safety.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobev.data.recording import Recording


def obb_overlap(
    xy_a: np.ndarray, yaw_a: np.ndarray, length_a: np.ndarray, width_a: np.ndarray,
    xy_b: np.ndarray, yaw_b: np.ndarray, length_b: np.ndarray, width_b: np.ndarray,
) -> np.ndarray:
    """Do oriented boxes a and b overlap? All arguments broadcast against each other.

    Args:
        xy_a, xy_b: (..., 2) world-frame centres, metres.
        yaw_a, yaw_b: (...,) headings, radians.
        length_a, width_a, length_b, width_b: (...,) extents along / across the heading, metres.

    Returns:
        (...,) bool, True where the boxes overlap or touch.

    The four separating axes are the two boxes' heading and lateral axes. With
    rel = yaw_b - yaw_a, the half-extent of b projected on a's heading axis is
    hl_b |cos rel| + hw_b |sin rel|, and so on.
    """
    hla, hwa = 0.5 * np.asarray(length_a), 0.5 * np.asarray(width_a)
    hlb, hwb = 0.5 * np.asarray(length_b), 0.5 * np.asarray(width_b)
    d = np.asarray(xy_b, dtype=np.float64) - np.asarray(xy_a, dtype=np.float64)  # Shape: (..., 2)
    dx, dy = d[..., 0], d[..., 1]
    ca, sa = np.cos(yaw_a), np.sin(yaw_a)
    cb, sb = np.cos(yaw_b), np.sin(yaw_b)
    rel = np.asarray(yaw_b) - np.asarray(yaw_a)
    cr, sr = np.abs(np.cos(rel)), np.abs(np.sin(rel))
    eps = 1e-9
    ok = np.abs(dx * ca + dy * sa) <= hla + hlb * cr + hwb * sr + eps
    ok &= np.abs(-dx * sa + dy * ca) <= hwa + hlb * sr + hwb * cr + eps
    ok &= np.abs(dx * cb + dy * sb) <= hlb + hla * cr + hwa * sr + eps
    ok &= np.abs(-dx * sb + dy * cb) <= hwb + hla * sr + hwa * cr + eps
    return ok


@dataclass(frozen=True, eq=False)
class CollisionResult:
    """Which candidates hit which agents at which planning step.

    Attributes:
        agents: (K,) int64 agent indices tested (present at >= 1 planning frame, near enough to
            be reachable, the ego excluded), sorted.
        hits: (N, T, K) bool, candidate n overlaps agent k's true box at planning step t
            (an agent absent at that frame never overlaps).
    """

    agents: np.ndarray
    hits: np.ndarray

    @property
    def collides(self) -> np.ndarray:
        """(N, K) bool: candidate n overlaps agent k at some step."""
        return self.hits.any(axis=1)

    @property
    def first_step(self) -> np.ndarray:
        """(N, K) int: first planning step index (0-based, t = step + 1) of overlap, -1 if none."""
        first = np.argmax(self.hits, axis=1)
        return np.where(self.collides, first, -1)

    @property
    def candidate_collides(self) -> np.ndarray:
        """(N,) bool: candidate n overlaps any agent at some step."""
        return self.hits.any(axis=(1, 2))

    def colliders(self) -> np.ndarray:
        """(J,) agent indices that at least one candidate overlaps."""
        return self.agents[self.collides.any(axis=0)]


def plan_boxes(recording: Recording, frames: np.ndarray, exclude: int | None):
    """Dense true boxes of the agents present at any of ``frames``.

    Returns:
        agents (K,) int64, state (K, T, 5) float64 (NaN where absent), present (K, T) bool.
    """
    frames = np.asarray(frames, dtype=np.int64)
    idx_list, row_list, col_list = [], [], []
    for j, f in enumerate(frames):
        rows = recording.rows_at(int(f))
        idx_list.append(recording.agent_index[rows])
        row_list.append(np.arange(rows.start, rows.stop))
        col_list.append(np.full(rows.stop - rows.start, j))
    idx = np.concatenate(idx_list)
    rows = np.concatenate(row_list)
    cols = np.concatenate(col_list)
    keep = idx != (-1 if exclude is None else exclude)
    idx, rows, cols = idx[keep], rows[keep], cols[keep]
    agents, inv = np.unique(idx, return_inverse=True)
    state = np.full((len(agents), len(frames), 5), np.nan)
    present = np.zeros((len(agents), len(frames)), dtype=bool)
    state[inv, cols] = recording.state[rows]
    present[inv, cols] = True
    return agents, state, present


def candidate_collisions(
    candidates_world: np.ndarray,
    ego_length: float,
    ego_width: float,
    recording: Recording,
    plan_frames: np.ndarray,
    exclude: int | None = None,
) -> CollisionResult:
    """Overlap of the ego's box at every candidate pose with every agent's true box.

    Args:
        candidates_world: (N, T, 3) world-frame candidate poses (x, y, yaw), step t at
            ``plan_frames[t]``; build them with ``geometry.transform_poses(se2_matrix(*ego_pose),
            candidates_ego)``.
        ego_length, ego_width: the ego's box, metres.
        recording: the recording holding the other agents' true boxes.
        plan_frames: (T,) frame ids of the planning steps.
        exclude: agent index never tested (the ego itself).

    Returns:
        A ``CollisionResult`` over the agents that can be reached at all (a bounding-circle
        prefilter drops agents farther than any candidate box could be).
    """
    cand = np.asarray(candidates_world, dtype=np.float64)
    num_n, num_t = cand.shape[:2]
    if len(plan_frames) != num_t:
        raise ValueError(f"{num_t} candidate steps but {len(plan_frames)} planning frames")
    agents, state, present = plan_boxes(recording, plan_frames, exclude)
    length, width = recording.length[agents], recording.width[agents]
    # Prefilter: an agent whose centre is farther from every candidate centre than the sum of
    # the half-diagonals at every step cannot overlap.
    r_ego = 0.5 * np.hypot(ego_length, ego_width)
    r_ag = 0.5 * np.hypot(length, width)  # Shape: (K,)
    centre = cand[:, :, :2].mean(axis=0)  # Shape: (T, 2)
    spread = np.linalg.norm(cand[:, :, :2] - centre, axis=-1).max(axis=0)  # Shape: (T,)
    dist = np.linalg.norm(np.nan_to_num(state[:, :, :2], nan=np.inf) - centre, axis=-1)  # (K, T)
    near = ((dist <= spread + r_ego + r_ag[:, None]) & present).any(axis=1)
    agents, state, present = agents[near], state[near], present[near]
    length, width = length[near], width[near]
    hits = np.zeros((num_n, num_t, len(agents)), dtype=bool)
    if len(agents):
        # Shape: (N, T, K) after broadcasting (N, T, 1) against (1, T, K) laid out as (K, T).
        ov = obb_overlap(
            cand[:, :, None, :2], cand[:, :, None, 2], ego_length, ego_width,
            np.nan_to_num(state[:, :, :2], nan=1e12).transpose(1, 0, 2)[None],
            np.nan_to_num(state[:, :, 2], nan=0.0).T[None],
            length[None, None, :], width[None, None, :],
        )
        hits = ov & present.T[None]
    return CollisionResult(agents=agents, hits=hits)
