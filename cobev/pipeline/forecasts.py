"""Observation and forecast stages (Eq. 1-4) of each agent, cached per frame and per input.

Part of ``cobev.pipeline`` (see its docstring).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from cobev.classes import BevClass
from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.forecast import forecast, ground_truth_forecast, load_forecaster
from cobev.pipeline.cache import StageCache, _NoCache
from cobev.pipeline.types import (
    AgentForecast,
    PipelineSettings,
)
from cobev.planning import (
    sdf,
)
from cobev.scenarios.windows import Scenario
from cobev.sensing import BevObservation, LidarScan, observe_boxes


@functools.lru_cache(maxsize=4)
def _load_model(weights: str):
    return load_forecaster(weights or None)


def resolve_forecaster(settings: PipelineSettings) -> str:
    """``"cnn"`` or ``"oracle"``: what ``settings.forecaster`` means on this machine."""
    if settings.forecaster != "auto":
        return settings.forecaster
    try:
        _load_model(settings.weights)
    except ValueError:
        return "oracle"
    return "cnn"


# ---------------------------------------------------------------------------------- sensing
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
    cache: StageCache | None = None,
) -> tuple[LidarScan, BevObservation]:
    """``agent``'s scan and raster of the scene at ``frame`` (``cobev.sensing.observe_boxes``),
    memoised by :func:`scene_key`.

    ``sensor_pose`` defaults to the agent's pose at ``frame``, ``grid_pose`` to the sensor pose.
    ``observation_sequence`` = sensor at each frame, grid at the last; ``future_observations``
    = sensor and grid at ``frame0``, scene at each planning frame (cobev.sensing.observe).
    """
    recording.check_frame(int(frame))
    if sensor_pose is None:
        st = recording.state_at(agent, int(frame))
        if st is None:
            raise ValueError(
                f"agent {agent} (track {recording.track_ids[agent]}) is not present at frame "
                f"{int(frame)} of {recording.scene}/{recording.name}"
            )
        sensor_pose = st[:3]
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
        sim,
        scene_key(recording, frame, sensor_pose, sim.lidar.range_m),
    )

    def compute():
        return observe_boxes(
            recording.boxes_at(int(frame)), sensor_pose, sim, agent, grid_pose=gp,
            ground_truth=ground_truth, body=tuple(body),
        )

    return (cache if cache is not None else _NoCache()).get(key, compute)


def _forecast_inputs(recording, sc: Scenario, agent: int, gt: bool, source: str, settings, cache):
    """(frame keys, lazy raster list) of one agent's forecaster input (CNN) or target (oracle)."""
    sim = settings.sim
    body = () if agent == sc.ego else (sc.ego,)
    if source == "cnn":
        _, fcfg = _load_model(settings.weights)
        frames = np.asarray(sc.obs_frames)[fcfg.obs_indices(len(sc.obs_frames))]
        poses = []
        for f in frames:
            st = recording.state_at(agent, int(f))
            if st is None:
                raise ValueError(f"agent {agent} is not present at frame {int(f)}")
            poses.append(st[:3])
        grid = poses[-1]
        jobs = [(int(f), p, grid) for f, p in zip(frames, poses, strict=True)]
    else:
        st = recording.state_at(agent, int(sc.frame0))
        if st is None:
            raise ValueError(f"agent {agent} is not present at frame {int(sc.frame0)}")
        jobs = [(int(f), st[:3], None) for f in np.asarray(sc.plan_frames)]
    return [
        scene_observation(recording, agent, f, sim, p, g, gt, body, cache)[1].classes
        for f, p, g in jobs
    ]


def agent_forecasts(
    recording: Recording,
    scenario: Scenario,
    requests: Sequence[tuple[int, bool]],
    settings: PipelineSettings,
    cache: StageCache | None = None,
) -> dict[tuple[int, bool], AgentForecast]:
    """Eq. (1)-(4) for several (agent, ground_truth) at once: one batched CNN forward pass over
    those whose input frames changed since they were last forecast (all of them without a cache).

    ``ground_truth`` observes with no occlusion (ego*). The oracle forecaster returns the true
    future observations from the agent's t = 0 pose (DESIGN.md section 4, forecast target).
    A supporter observes with the ego as a planner body (``cobev.sensing.observe``): the ego
    blocks its rays, but the ego's own cells are not an obstacle to the ego's candidates.
    """
    cache = cache if cache is not None else _NoCache()
    source = resolve_forecaster(settings)
    out: dict[tuple[int, bool], AgentForecast] = {}
    todo = []
    for agent, gt in requests:
        seq = _forecast_inputs(recording, scenario, agent, gt, source, settings, cache)
        pose = recording.state_at(agent, scenario.frame0)[:3].copy()
        key = (
            "forecast",
            source,
            settings.weights,
            int(agent),
            bool(gt),
            settings.sim,
            settings.d_max_m,
            pose.tobytes(),
            tuple(id(s) for s in seq),
        )
        hit = cache.peek(key)
        if hit is not None and all(a is b for a, b in zip(hit[1], seq, strict=True)):
            out[(agent, gt)] = hit[0]
        else:
            todo.append((agent, gt, key, seq, pose))
    if not todo:
        return out
    if source == "cnn":
        model, _ = _load_model(settings.weights)
        fcs = forecast(model, np.stack([np.stack(t[3]) for t in todo]))
    else:
        fcs = [ground_truth_forecast(np.stack(t[3])) for t in todo]
    for (agent, gt, key, seq, pose), fc in zip(todo, fcs, strict=True):
        d = sdf(fc.M == BevClass.OCCUPIED, settings.sim.grid.resolution_m, settings.d_max_m)
        af = AgentForecast(agent, pose, fc, d, source)
        cache.put(key, (af, seq))  # the rasters are kept so their ids stay unique while cached
        out[(agent, gt)] = af
    return out


def agent_forecast(
    recording: Recording,
    scenario: Scenario,
    agent: int,
    settings: PipelineSettings,
    ground_truth: bool = False,
) -> AgentForecast:
    """Eq. (1)-(4) for one agent (see :func:`agent_forecasts`)."""
    return agent_forecasts(recording, scenario, [(agent, ground_truth)], settings)[
        (agent, ground_truth)
    ]


# ---------------------------------------------------------------------------------- scoring
