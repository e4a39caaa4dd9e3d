"""Batched visibility for scenario mining: which agents does each sensor's lidar hit?

An agent is *seen* at a frame if at least one ray hits its box first (DESIGN.md section 4);
it is *unseen* in a window if it is seen at no frame of it. Many scans are cast in one
vectorised call: every (scan, box) pair is flattened and goes through the interval machinery of
``cobev.sensing.lidar``; the nearest hit per (scan, ray) is found with ``np.minimum.at``.
"""

from __future__ import annotations

import numpy as np

from cobev.config import LidarConfig
from cobev.data.recording import Recording
from cobev.sensing.lidar import make_pairs, nearest_per_ray, ray_ranges


def _visible_matrix(
    sensors: np.ndarray,
    exclude: np.ndarray,
    query: np.ndarray,
    agent: np.ndarray,
    box_state: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    num_agents: int,
    lidar: LidarConfig,
) -> np.ndarray:
    """(Q, A) bool: agent a is hit first by >= 1 ray of scan q.

    Args:
        sensors: (Q, 3) world-frame sensor poses; exclude: (Q,) agent index of each sensor.
        query: (P,) scan of each candidate pair; agent: (P,) agent index of its box.
        box_state: (P, >=3) world (x, y, yaw, ...) of the box; length, width: (P,) metres.
    """
    num_q, n = len(sensors), lidar.num_rays
    own = agent != exclude[query]
    query, agent = query[own], agent[own]
    pairs = make_pairs(
        query,
        agent,
        sensors[query],
        box_state[own, :2],
        box_state[own, 2],
        length[own],
        width[own],
        lidar.range_m,
    )
    p, k, rng = ray_ranges(pairs, n, 0.0, lidar.range_m)
    key = pairs.query[p] * n + k  # Shape: (M,) one key per (scan, ray)
    _, best_agent = nearest_per_ray(num_q * n, key, rng, pairs.agent[p])
    hit_keys = np.flatnonzero(best_agent >= 0)
    out = np.zeros((num_q, num_agents), dtype=bool)
    out[hit_keys // n, best_agent[hit_keys]] = True
    return out


def visibility(
    recording: Recording, sensors: np.ndarray, frame: int, lidar: LidarConfig
) -> np.ndarray:
    """Which agents each sensor sees at one frame, all sensors in one vectorised call.

    Args:
        recording: the recording.
        sensors: (S,) agent indices of the sensing agents; each must be present at ``frame``.
        frame: frame id.
        lidar: the lidar model.

    Returns:
        (S, A) bool, A = ``recording.num_agents``: True where a ray of sensor s hits agent a first.

    Raises:
        ValueError: a sensor is absent at ``frame`` (or the frame is outside the recording).
    """
    recording.check_frame(frame)
    sensors = np.atleast_1d(np.asarray(sensors, dtype=np.int64))
    boxes = recording.boxes_at(frame)
    pos = np.searchsorted(boxes.agent_index, sensors)
    pos = np.minimum(pos, max(len(boxes) - 1, 0))
    if len(boxes) == 0 or np.any(boxes.agent_index[pos] != sensors):
        missing = sensors if len(boxes) == 0 else sensors[boxes.agent_index[pos] != sensors]
        raise ValueError(
            f"agents {missing.tolist()} are not present at frame {frame} of "
            f"{recording.scene}/{recording.name}"
        )
    num_s, num_b = len(sensors), len(boxes)
    sensor_poses = boxes.poses()[pos]  # Shape: (S, 3)
    query = np.repeat(np.arange(num_s), num_b)  # Shape: (S*B,)
    box = np.tile(np.arange(num_b), num_s)
    state = np.concatenate([boxes.xy, boxes.yaw[:, None]], axis=1)[box]
    return _visible_matrix(
        sensor_poses,
        sensors,
        query,
        boxes.agent_index[box],
        state,
        boxes.length[box],
        boxes.width[box],
        recording.num_agents,
        lidar,
    )


def seen_during(
    recording: Recording, agent: int, frames: np.ndarray, lidar: LidarConfig
) -> np.ndarray:
    """(A,) bool: agents that ``agent``'s lidar hits at at least one of ``frames``.

    All frames are cast in one vectorised call (scan j = frame j, sensor at the agent's pose then).

    Raises:
        ValueError: ``agent`` is absent at one of ``frames``.
    """
    frames = np.atleast_1d(np.asarray(frames, dtype=np.int64))
    # Every frame's rows at once (the recording's frame pointer), in frame order.
    f0, f1 = recording.frame_range
    inside = (frames >= f0) & (frames <= f1)
    fi = np.where(inside, frames - f0, 0)
    start = recording._frame_ptr[fi]
    count = np.where(inside, recording._frame_ptr[fi + 1] - start, 0)
    query = np.repeat(np.arange(len(frames)), count)
    rows = np.repeat(start - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
    mine = np.flatnonzero(recording.agent_index[rows] == agent)
    where = np.full(len(frames), -1)
    at, first = np.unique(query[mine], return_index=True)
    where[at] = rows[mine[first]]  # the agent's row at each frame where it is present
    bad = np.flatnonzero(~inside | (where < 0))
    if len(bad):  # the first offending frame, as a frame-by-frame check would report it
        f = int(frames[bad[0]])
        recording.check_frame(f)
        raise ValueError(
            f"agent {agent} (track {recording.track_ids[agent]}) is not present at frame "
            f"{f} of {recording.scene}/{recording.name}"
        )
    sensors = recording.state[where, :3]
    ag = recording.agent_index[rows]
    vis = _visible_matrix(
        sensors,
        np.full(len(frames), agent, dtype=np.int64),
        query,
        ag,
        recording.state[rows],
        recording.length[ag],
        recording.width[ag],
        recording.num_agents,
        lidar,
    )
    return vis.any(axis=0)
