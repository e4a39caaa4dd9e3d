"""What one agent sees around a scenario's t = 0: the forecaster's inputs and the truth
forecaster's future, one raster per frame, each memoised by the scene that can reach its lidar.

The one implementation shared by the pipeline (``cobev.pipeline.forecasts``: what the
forecasters read and what the truth forecaster returns) and the forecaster's training set
(``cobev.forecast.dataset``, target ``"seen"``), so the net learns on exactly the rasters it
meets in Table 1.

- :func:`forecast_inputs`: frames ``t0 + offset`` (clamped at the recording's first frame),
  the sensor at the agent's pose at each, the grid at its pose at the last (t = 0).
- :func:`seen_future`: frames ``t0 + 1 .. t0 + horizon``, sensor and grid held at the t = 0
  pose, every agent the observer saw during its observation window drawn OCCUPIED wherever
  it goes (also behind an occluder), the SHADOW the scene casts, and nothing of the agents it
  never saw (:func:`never_seen`, from :func:`seen_in_window`, the ``"seen"`` stage).
- :func:`scene_observation`: one such raster (and scan), keyed by :func:`scene_key`.

``body`` names planner bodies (``cobev.sensing.observe``): a supporter scoring the ego's
candidates observes with ``body=(ego,)``. ``cache`` is any memo with ``get(key, compute)``
(``cobev.pipeline.StageCache``); None computes every raster. Keys name their stage first
(``"obsframe"``, ``"seen"``), so a ``StageCache`` bounds each stage on its own.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from typing import Any, Protocol

import numpy as np

from cobev.config import LidarConfig, SimConfig
from cobev.data.recording import Recording
from cobev.sensing.observe import agent_pose
from cobev.sensing.raster import observe_boxes
from cobev.sensing.types import BevObservation, LidarScan
from cobev.sensing.visibility import seen_during


class Memo(Protocol):
    """A memo of computed values by key (``cobev.pipeline.StageCache`` is one)."""

    def get(self, key: Hashable, compute: Callable[[], Any]) -> Any: ...


def _memo(cache: Memo | None, key: Hashable, compute: Callable[[], Any]) -> Any:
    return compute() if cache is None else cache.get(key, compute)


def scene_key(
    recording: Recording,
    frame: int,
    sensor_xy: np.ndarray,
    range_m: float,
) -> bytes:
    """The boxes at ``frame`` that can change what a lidar at ``sensor_xy`` senses, as bytes.

    A box whose centre is farther than ``range_m`` + half its diagonal from the sensor has no
    point within range: no ray reaches it, it casts no shadow in range and is never drawn
    (docs/conventions.md, Lidar and Classes). Two scenes with equal keys give equal rasters.
    """
    b = recording.boxes_at(int(frame))
    d = np.hypot(b.xy[:, 0] - sensor_xy[0], b.xy[:, 1] - sensor_xy[1])
    near = d <= range_m + 0.5 * np.hypot(b.length, b.width) + 1e-6
    cols = (b.agent_index[near].astype(np.float64), b.xy[near, 0], b.xy[near, 1], b.yaw[near])
    return np.stack([*cols, b.length[near], b.width[near]], axis=1).tobytes()


def scene_observation(
    recording: Recording,
    agent: int,
    frame: int,
    sim: SimConfig,
    sensor_pose: np.ndarray | None = None,
    grid_pose: np.ndarray | None = None,
    ground_truth: bool = False,
    body: tuple[int, ...] = (),
    cache: Memo | None = None,
    unknown: tuple[int, ...] = (),
    draw_all: bool = False,
) -> tuple[LidarScan, BevObservation]:
    """``agent``'s scan and raster of the scene at ``frame`` (``cobev.sensing.observe_boxes``),
    memoised by :func:`scene_key`.

    ``sensor_pose`` defaults to the agent's pose at ``frame``, ``grid_pose`` to the sensor pose.
    ``unknown`` agents are left out of the scene (the truth forecaster's agents the observer
    never saw); ``draw_all`` draws every remaining box OCCUPIED, hidden or not.
    ``observation_sequence`` = sensor at each frame, grid at the last; ``future_observations``
    = sensor and grid at ``frame0``, scene at each planning frame (cobev.sensing.observe).

    Raises:
        ValueError: ``frame`` is outside the recording, or the agent is absent there and no
            ``sensor_pose`` is given.
    """
    recording.check_frame(int(frame))
    if sensor_pose is None:
        sensor_pose = agent_pose(recording, agent, int(frame))
    sensor_pose = np.asarray(sensor_pose, dtype=np.float64)
    gp = None if grid_pose is None else np.asarray(grid_pose, dtype=np.float64)
    if gp is not None and np.array_equal(gp, sensor_pose):
        gp = None  # the same raster as the default grid: share one cache entry
    key = (
        "obsframe",
        int(agent),
        sensor_pose.tobytes(),
        None if gp is None else gp.tobytes(),
        bool(ground_truth),
        tuple(body),
        tuple(unknown),
        bool(draw_all),
        sim,
        scene_key(recording, frame, sensor_pose, sim.lidar.range_m),
    )

    def compute():
        boxes = recording.boxes_at(int(frame))
        if unknown:
            boxes = boxes.select(~np.isin(boxes.agent_index, np.asarray(unknown, np.int64)))
        return observe_boxes(
            boxes, sensor_pose, sim, agent, grid_pose=gp, ground_truth=ground_truth,
            body=tuple(body), draw_all=draw_all,
        )

    return _memo(cache, key, compute)


def forecast_inputs(
    recording: Recording,
    agent: int,
    t0: int,
    offsets: Sequence[int],
    sim: SimConfig,
    ground_truth: bool = False,
    body: tuple[int, ...] = (),
    cache: Memo | None = None,
) -> list[np.ndarray]:
    """The forecaster's input rasters of ``agent`` at t = ``t0``, one per offset.

    Frame ``t0 + offset`` (clamped at the recording's first frame) observed from the agent's
    pose then, rasterised in the grid of its pose at the last offset's frame (``t0`` when the
    offsets end at 0, as ``ForecastConfig.input_frames`` do).

    Returns:
        One (H, W) uint8 BevClass raster per offset; with a ``cache``, the cached arrays
        themselves (read them, do not write them).

    Raises:
        ValueError: the agent is absent at one of the frames.
    """
    first = int(recording.frame_range[0])
    frames = [max(int(t0) + int(o), first) for o in offsets]
    poses = [agent_pose(recording, agent, f) for f in frames]
    return [
        scene_observation(recording, agent, f, sim, p, poses[-1], ground_truth, body,
                          cache)[1].classes
        for f, p in zip(frames, poses, strict=True)
    ]


def seen_in_window(
    recording: Recording, agent: int, t0: int, window: int, lidar: LidarConfig,
    cache: Memo | None = None,
) -> np.ndarray:
    """(A,) bool: agents ``agent``'s lidar hit at at least one of the ``window`` frames ending
    at ``t0`` (clamped at the recording's first frame): ``seen_during`` of a scenario's
    observation window, memoised as the ``"seen"`` stage. With a ``cache``, the cached array
    itself (read it, do not write it).

    Raises:
        ValueError: ``agent`` is absent at one of the frames.
    """
    t0 = int(t0)
    first = int(recording.frame_range[0])
    frames = np.arange(max(t0 - int(window) + 1, first), t0 + 1)
    key = ("seen", recording, int(agent), int(frames[0]), int(frames[-1]), lidar)
    return _memo(cache, key, lambda: seen_during(recording, agent, frames, lidar))


def never_seen(
    recording: Recording, agent: int, t0: int, window: int, lidar: LidarConfig,
    cache: Memo | None = None,
) -> tuple[int, ...]:
    """Agents that ``agent``'s lidar hit at none of the ``window`` frames ending at ``t0``
    (:func:`seen_in_window`), ``agent`` itself left out.

    The truth forecaster is a perfect forecaster of what the agent observed: the true future
    occupancy of every agent it has seen (OCCUPIED wherever it goes, also behind an occluder),
    the SHADOW the scene casts from its t = 0 pose, and nothing of the agents it never saw (no
    forecaster can predict an agent it has no evidence of). Without this, the true future
    observation would reveal a hidden pedestrian the moment it steps out of the shadow (the
    blind ego would "see" it), and would lose a pedestrian a supporter saw once it walks behind
    the ego.
    """
    seen = seen_in_window(recording, agent, t0, window, lidar, cache)
    return tuple(int(a) for a in np.flatnonzero(~seen) if a != agent)


def seen_future(
    recording: Recording,
    agent: int,
    t0: int,
    horizon: int,
    window: int,
    sim: SimConfig,
    ground_truth: bool = False,
    body: tuple[int, ...] = (),
    cache: Memo | None = None,
) -> list[np.ndarray]:
    """The truth forecaster's future of ``agent`` at t = ``t0``: frames ``t0 + 1 .. t0 +
    horizon`` seen from its pose at ``t0`` (sensor and grid held there), every box drawn
    OCCUPIED except those of the agents it never saw during the ``window`` frames ending at
    ``t0`` (:func:`never_seen`; with ``ground_truth`` every agent is known).

    Returns:
        ``horizon`` (H, W) uint8 BevClass rasters; with a ``cache``, the cached arrays.

    Raises:
        ValueError: the agent is absent at ``t0`` or a frame is outside the recording.
    """
    t0 = int(t0)
    pose = agent_pose(recording, agent, t0)
    unknown = () if ground_truth else never_seen(recording, agent, t0, window, sim.lidar, cache)
    return [
        scene_observation(recording, agent, t0 + k, sim, pose, None, ground_truth, body, cache,
                          unknown, True)[1].classes
        for k in range(1, int(horizon) + 1)
    ]


__all__ = [
    "Memo", "forecast_inputs", "never_seen", "scene_key", "scene_observation", "seen_future",
    "seen_in_window",
]
