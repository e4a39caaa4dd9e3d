"""The whole "overcome" pipeline for one scenario, shared by the CLI and the dashboard.

``run_scenario(recording, roadmap, scenario, settings) -> ScenarioResult``: each agent (the ego
and the scenario's supporters) forecasts its future BEV classes (Eq. 1-3), turns the OCCUPIED
forecast into SDF costmaps (Eq. 4), scores the ego's candidates moved into its frame (Eq. 5-10)
and broadcasts its concern (Eq. 11); the ego selects whom to talk to and fuses (Eq. 12-17).
The result holds the ranking of the chosen mode, the per-agent concerns, links and bytes, and the
top-k collision outcome of every mode side by side (ground-truth collisions of the candidates).

Built only from the public functions of ``cobev.sensing``, ``cobev.scenarios``,
``cobev.forecast`` and ``cobev.planning``. Every stage is pure; an optional :class:`StageCache`
memoises stage outputs by the *values* they depend on, so an edit re-runs only what it touched:

- one observation frame of one agent is keyed by the boxes that can reach its lidar (centre
  within range + half the box diagonal; sensing/README): an occluder dragged far from an agent
  at a frame leaves that frame's raster cached;
- a forecast is keyed by its input frames; the forecasts to (re)compute in one call run as one
  batched forward pass of the CNN;
- the ego's footprint in an agent's grid (Eq. 5 + the cells under the box) depends only on the
  two poses and the candidate set, so it is computed once and reused across every drag, toggle
  and mode switch; the scores (Eq. 6-10) gather from it;
- a mode switch re-runs only selection and fusion, a time scrub nothing at all.
"""

from cobev.pipeline.cache import STAGE_LIMITS, StageCache
from cobev.pipeline.forecasts import (
    ForecastRequest,
    agent_forecast,
    agent_forecasts,
    resolve_forecaster,
    scene_key,
    scene_observation,
)
from cobev.pipeline.methods import METHODS, MODE_METHODS, Decision, Method, PlanInputs
from cobev.pipeline.run import ego_unseen, run_scenario, scenario_rng
from cobev.pipeline.scoring import (
    FootprintPlan,
    candidates_ego,
    footprint_plan,
    footprint_scores,
    topk_collision,
)
from cobev.pipeline.types import (
    MODE_LABELS,
    MODES,
    TOP_K,
    AgentForecast,
    ModeOutcome,
    PipelineSettings,
    ScenarioResult,
)

__all__ = [
    "AgentForecast",
    "Decision",
    "FootprintPlan",
    "ForecastRequest",
    "METHODS",
    "MODE_METHODS",
    "Method",
    "PlanInputs",
    "scenario_rng",
    "MODES",
    "MODE_LABELS",
    "ModeOutcome",
    "PipelineSettings",
    "STAGE_LIMITS",
    "ScenarioResult",
    "StageCache",
    "TOP_K",
    "agent_forecast",
    "agent_forecasts",
    "candidates_ego",
    "ego_unseen",
    "footprint_plan",
    "footprint_scores",
    "resolve_forecaster",
    "run_scenario",
    "scene_key",
    "scene_observation",
    "topk_collision",
]
