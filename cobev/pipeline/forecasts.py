"""Observation and forecast stages (Eq. 1-4) of each agent, cached per frame and per input.

Part of ``cobev.pipeline`` (see its docstring).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from cobev.classes import BevClass
from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.forecast import (
    Forecast,
    ForecastConfig,
    forecast,
    ground_truth_forecast,
    load_forecaster,
)
from cobev.forecast.cv import CvConfig, cv_forecast
from cobev.pipeline.cache import StageCache, _NoCache
from cobev.pipeline.types import (
    AgentForecast,
    PipelineSettings,
)
from cobev.planning import (
    sdf,
)
from cobev.scenarios.windows import Scenario
from cobev.sensing import BevObservation, LidarScan, observe_boxes, seen_during


@functools.lru_cache(maxsize=4)
def _load_model(weights: str):
    return load_forecaster(weights or None)


def resolve_forecaster(settings: PipelineSettings) -> str:
    """``"cnn"``, ``"cv"`` or ``"truth"``: what ``settings.forecaster`` means on this machine
    (``auto``: the CNN when its weights load, else the truth; ``oracle`` is an old name of
    ``truth``)."""
    if settings.forecaster == "oracle":
        return "truth"
    if settings.forecaster != "auto":
        return settings.forecaster
    try:
        _load_model(settings.weights)
    except ValueError:
        return "truth"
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

    return (cache if cache is not None else _NoCache()).get(key, compute)


class ForecastRequest(NamedTuple):
    """One forecast the pipeline needs.

    Attributes:
        agent: agent index in the recording.
        ground_truth: observe with no occlusion (ego*, oracle).
        source: ``"cnn"``, ``"cv"`` or ``"truth"`` (true future observations, one-hot).
        lag: frames of latency: the agent's data ends ``lag`` frames before ``frame0``.
    """

    agent: int
    ground_truth: bool = False
    source: str = "truth"
    lag: int = 0


def _input_offsets(source: str, settings: PipelineSettings) -> tuple[int, ...]:
    if source == "cnn":
        return _load_model(settings.weights)[1].input_frames
    return ForecastConfig().input_frames  # cv reads the frames the shipped CNN reads


def _t0(recording: Recording, sc: Scenario, lag: int) -> int:
    return max(int(sc.frame0) - int(lag), int(recording.frame_range[0]))


def _state(recording: Recording, agent: int, frame: int) -> np.ndarray:
    st = recording.state_at(agent, int(frame))
    if st is None:
        raise ValueError(
            f"agent {agent} (track {recording.track_ids[agent]}) is not present at frame "
            f"{int(frame)} of {recording.scene}/{recording.name}"
        )
    return st


def _forecast_inputs(recording, sc: Scenario, req: ForecastRequest, settings, cache,
                     offsets: Sequence[int] | None = None):
    """One agent's rasters: the forecaster input (cnn, cv) or the true future (truth).

    ``offsets`` overrides the input frames (relative to t = 0) of cnn / cv.
    """
    sim = settings.sim
    body = () if req.agent == sc.ego else (sc.ego,)
    t0 = _t0(recording, sc, req.lag)
    if req.source in ("cnn", "cv"):
        first = int(recording.frame_range[0])
        offsets = _input_offsets(req.source, settings) if offsets is None else offsets
        frames = [max(t0 + int(o), first) for o in offsets]
        poses = [_state(recording, req.agent, f)[:3] for f in frames]
        jobs = [(f, p, poses[-1]) for f, p in zip(frames, poses, strict=True)]
        unknown: tuple[int, ...] = ()
        draw_all = False
    else:
        pose = _state(recording, req.agent, t0)[:3]
        jobs = [(t0 + k, pose, None) for k in range(1, len(sc.plan_frames) + 1)]
        unknown = () if req.ground_truth else _never_seen(recording, sc, req, settings, cache)
        draw_all = True
    return [
        scene_observation(recording, req.agent, f, sim, p, g, req.ground_truth, body, cache,
                          unknown, draw_all)[1].classes
        for f, p, g in jobs
    ]


def _never_seen(recording, sc: Scenario, req: ForecastRequest, settings, cache) -> tuple[int, ...]:
    """Agents that ``req.agent`` saw at none of its observation frames (ending ``lag`` early).

    The truth forecaster is a perfect forecaster of what the agent observed: the true future
    occupancy of every agent it has seen (OCCUPIED wherever it goes, also behind an occluder),
    the SHADOW the scene casts from its t = 0 pose, and nothing of the agents it never saw (no
    forecaster can predict an agent it has no evidence of). Without this, the true future
    observation would reveal a hidden pedestrian the moment it steps out of the shadow (the
    blind ego would "see" it), and would lose a pedestrian a supporter saw once it walks behind
    the ego.
    """
    t0 = _t0(recording, sc, req.lag)
    first = int(recording.frame_range[0])
    frames = np.arange(max(t0 - len(sc.obs_frames) + 1, first), t0 + 1)
    key = ("seen", recording, int(req.agent), int(frames[0]), int(frames[-1]),
           settings.sim.lidar)
    seen = cache.get(key, lambda: seen_during(recording, req.agent, frames, settings.sim.lidar))
    return tuple(int(a) for a in np.flatnonzero(~seen) if a != req.agent)


def agent_forecasts(
    recording: Recording,
    scenario: Scenario,
    requests: Sequence[ForecastRequest],
    settings: PipelineSettings,
    cache: StageCache | None = None,
) -> dict[ForecastRequest, AgentForecast]:
    """Eq. (1)-(4) for several requests at once: one batched CNN forward pass over those whose
    input frames changed since they were last forecast (all of them without a cache).

    ``ground_truth`` observes with no occlusion (ego*). The truth forecaster returns the true
    future observations from the agent's t = 0 pose (DESIGN.md section 4, forecast target).
    A supporter observes with the ego as a planner body (``cobev.sensing.observe``): the ego
    blocks its rays, but the ego's own cells are not an obstacle to the ego's candidates.
    """
    cache = cache if cache is not None else _NoCache()
    out: dict[ForecastRequest, AgentForecast] = {}
    todo = []
    for req in requests:
        req = ForecastRequest(*req)
        seq = _forecast_inputs(recording, scenario, req, settings, cache)
        pose = _state(recording, req.agent, _t0(recording, scenario, req.lag))[:3].copy()
        key = ("forecast", req, settings.weights, settings.sim, settings.d_max_m,
               pose.tobytes(), tuple(id(s) for s in seq))
        hit = cache.peek(key)
        if hit is not None and all(a is b for a, b in zip(hit[1], seq, strict=True)):
            out[req] = hit[0]
        else:
            todo.append((req, key, seq, pose))
    if not todo:
        return out
    fcs: dict[int, Forecast] = {}
    # One batch per source (and, for cv, per vision: ground-truth inputs cast no shadow).
    for source, gt in {(t[0].source, t[0].ground_truth and t[0].source == "cv") for t in todo}:
        idx = [i for i, t in enumerate(todo)
               if t[0].source == source and (t[0].ground_truth and source == "cv") == gt]
        batch = np.stack([np.stack(todo[i][2]) for i in idx])
        if source == "cnn":
            got = forecast(_load_model(settings.weights)[0], batch)
        elif source == "cv":
            offsets = np.asarray(_input_offsets("cv", settings))
            got = cv_forecast(batch, offsets, len(scenario.plan_frames),
                              settings.sim.grid.resolution_m, CvConfig(cast_shadows=not gt))
        else:
            got = [ground_truth_forecast(b) for b in batch]
        fcs.update(zip(idx, got, strict=True))
    for i, (req, key, seq, pose) in enumerate(todo):
        fc = fcs[i]
        d = sdf(fc.M == BevClass.OCCUPIED, settings.sim.grid.resolution_m, settings.d_max_m)
        af = AgentForecast(req.agent, pose, fc, d, req.source)
        cache.put(key, (af, seq))  # the rasters are kept so their ids stay unique while cached
        out[req] = af
    return out


def agent_forecast(
    recording: Recording,
    scenario: Scenario,
    agent: int,
    settings: PipelineSettings,
    ground_truth: bool = False,
) -> AgentForecast:
    """Eq. (1)-(4) for one agent with the settings' forecaster (see :func:`agent_forecasts`)."""
    req = ForecastRequest(agent, ground_truth, resolve_forecaster(settings))
    return agent_forecasts(recording, scenario, [req], settings)[req]


# ---------------------------------------------------------------------------------- scoring
