"""Observations of recorded agents: one frame, an aligned observation window, forecast targets.

All three call ``cobev.sensing.raster.observe_boxes``; the agent's own box is never an
occluder and never drawn. ``body`` names planner bodies: a supporter scoring the ego's
candidates observes with ``body=(ego,)``. The ego blocks the supporter's rays like any box
(what lies behind it is SHADOW), but its own cells are EMPTY, since the ego's box is the
planner's own body, not an obstacle on its own candidates (DESIGN.md section 4).
"""

from __future__ import annotations

import numpy as np

from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.sensing.raster import observe_boxes
from cobev.sensing.types import BevObservation, LidarScan


def agent_pose(recording: Recording, agent: int, frame: int) -> np.ndarray:
    """(3,) world pose of ``agent`` at ``frame``.

    Raises:
        ValueError: the frame is outside the recording or the agent is absent there.
    """
    recording.check_frame(int(frame))
    state = recording.state_at(agent, int(frame))
    if state is None:
        raise ValueError(
            f"agent {agent} (track {recording.track_ids[agent]}) is not present at frame "
            f"{int(frame)} of {recording.scene}/{recording.name}"
        )
    return state[:3].copy()


def observe(
    recording: Recording,
    agent: int,
    frame: int,
    cfg: SimConfig,
    ground_truth: bool = False,
    grid_pose: np.ndarray | None = None,
    body: tuple[int, ...] = (),
) -> tuple[LidarScan, BevObservation]:
    """What ``agent`` senses at ``frame``: its scan and BEV raster (grid at its pose by default).

    Raises:
        ValueError: the agent is absent at ``frame``.
    """
    pose = agent_pose(recording, agent, frame)
    return observe_boxes(
        recording.boxes_at(int(frame)),
        pose,
        cfg,
        agent,
        grid_pose=grid_pose,
        ground_truth=ground_truth,
        body=body,
    )


def observation_sequence(
    recording: Recording,
    agent: int,
    frames: np.ndarray,
    cfg: SimConfig,
    ground_truth: bool = False,
    body: tuple[int, ...] = (),
) -> np.ndarray:
    """The forecaster's input: frame j observed from the agent's pose at ``frames[j]``,
    rasterised directly in the grid of its pose at ``frames[-1]`` (aligned, no warping).

    Returns:
        (F, H, W) uint8 BevClass rasters.

    Raises:
        ValueError: the agent is absent at one of ``frames``.
    """
    frames = np.atleast_1d(np.asarray(frames, dtype=np.int64))
    poses = [agent_pose(recording, agent, int(f)) for f in frames]
    out = np.empty((len(frames), *cfg.grid.size), dtype=np.uint8)
    for j, f in enumerate(frames):
        _, obs = observe_boxes(
            recording.boxes_at(int(f)),
            poses[j],
            cfg,
            agent,
            grid_pose=poses[-1],
            ground_truth=ground_truth,
            body=body,
        )
        out[j] = obs.classes
    return out


def future_observations(
    recording: Recording,
    agent: int,
    frame0: int,
    frames: np.ndarray,
    cfg: SimConfig,
    ground_truth: bool = False,
    body: tuple[int, ...] = (),
) -> np.ndarray:
    """The forecast target (DESIGN.md section 4): sensor and grid held at the agent's ``frame0``
    pose, every other agent at its pose at each of ``frames``, the agent's own box excluded.

    Returns:
        (T, H, W) uint8 BevClass rasters.

    Raises:
        ValueError: the agent is absent at ``frame0`` or a frame is outside the recording.
    """
    frames = np.atleast_1d(np.asarray(frames, dtype=np.int64))
    pose = agent_pose(recording, agent, frame0)
    out = np.empty((len(frames), *cfg.grid.size), dtype=np.uint8)
    for j, f in enumerate(frames):
        recording.check_frame(int(f))
        _, obs = observe_boxes(
            recording.boxes_at(int(f)), pose, cfg, agent, ground_truth=ground_truth, body=body
        )
        out[j] = obs.classes
    return out
