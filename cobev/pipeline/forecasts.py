"""Observation and forecast stages (Eq. 1-4) of each agent, cached per frame and per input.

Part of ``cobev.pipeline`` (see its docstring).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from cobev.classes import BevClass
from cobev.data.recording import Recording
from cobev.forecast.cv import CvConfig, cv_forecast
from cobev.forecast.types import Forecast, ground_truth_forecast
from cobev.pipeline.cache import StageCache, _NoCache
from cobev.pipeline.types import (
    AgentForecast,
    PipelineSettings,
)
from cobev.planning import (
    sdf,
)
from cobev.scenarios.windows import Scenario
from cobev.sensing import forecast_inputs, scene_key, scene_observation, seen_future
from cobev.sensing.observe import agent_pose

#: The agent-view stages live in ``cobev.sensing.views``; re-exported here, where the pipeline
#: and the dashboard have always imported them.
__all__ = [
    "ForecastRequest", "agent_forecast", "agent_forecasts", "resolve_forecaster", "scene_key",
    "scene_observation",
]


@functools.lru_cache(maxsize=4)
def _load_model(weights: str):
    from cobev.forecast.io import load_forecaster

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
    from cobev.forecast.model import ForecastConfig

    return ForecastConfig().input_frames  # cv reads the frames the shipped CNN reads


def _t0(recording: Recording, sc: Scenario, lag: int) -> int:
    return max(int(sc.frame0) - int(lag), int(recording.frame_range[0]))


def _forecast_inputs(recording, sc: Scenario, req: ForecastRequest, settings, cache):
    """One agent's rasters: the forecaster input (cnn, cv) or the true future (truth), as
    ``cobev.sensing.views`` builds them: t = 0 is ``lag`` frames before ``frame0``, and a
    supporter observes with the ego as a planner body."""
    body = () if req.agent == sc.ego else (sc.ego,)
    t0 = _t0(recording, sc, req.lag)
    if req.source in ("cnn", "cv"):
        return forecast_inputs(recording, req.agent, t0, _input_offsets(req.source, settings),
                               settings.sim, req.ground_truth, body, cache)
    return seen_future(recording, req.agent, t0, len(sc.plan_frames), len(sc.obs_frames),
                       settings.sim, req.ground_truth, body, cache)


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
        pose = agent_pose(recording, req.agent, _t0(recording, scenario, req.lag))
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
            from cobev.forecast.model import forecast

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
