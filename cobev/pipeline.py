"""The whole "overcome" pipeline for one scenario, shared by the CLI and the dashboard.

``run_scenario(recording, roadmap, scenario, settings) -> ScenarioResult``: each agent (the ego
and the scenario's supporters) forecasts its future BEV classes (Eq. 1-3), turns the OCCUPIED
forecast into SDF costmaps (Eq. 4), scores the ego's candidates moved into its frame (Eq. 5-10)
and broadcasts its concern (Eq. 11); the ego selects whom to talk to and fuses (Eq. 12-17).
The result holds the ranking of the chosen mode, the per-agent concerns, links and bytes, and the
top-k collision outcome of every mode side by side (ground-truth collisions of the candidates).

Built only from the public functions of ``cobev.sensing``, ``cobev.scenarios``,
``cobev.forecast`` and ``cobev.planning``. Every stage is pure; an optional :class:`StageCache`
memoises stage outputs by their inputs (the dashboard keeps one per session so that a mode switch
re-runs only the fusion, and a time scrub nothing at all).
"""

from __future__ import annotations

import functools
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field

import numpy as np

from cobev.classes import BevClass
from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.data.roadmap import RoadMap
from cobev.forecast import Forecast, forecast, ground_truth_forecast, load_forecaster
from cobev.geometry import se2_matrix, transform_poses
from cobev.planning import D_MAX_M, ScoreTable, plan, score_candidates, sdf
from cobev.planning import concern as concern_of
from cobev.scenarios.candidates import CandidateConfig, make_candidates
from cobev.scenarios.identify import scenario_collisions
from cobev.scenarios.windows import Scenario
from cobev.sensing import future_observations, observation_sequence

#: The dashboard's modes: the fusion registry's plus ground-truth vision (ego*, Table 1).
MODES = ("ego", "naive", "selective", "uncertainty", "ego*")
MODE_LABELS = {
    "ego": "ego only",
    "naive": "naive (ego + all)",
    "selective": "selective (ego + concern)",
    "uncertainty": "uncertainty-aware",
    "ego*": "ground-truth vision (ego*)",
}
TOP_K = (1, 10)


@dataclass(frozen=True)
class PipelineSettings:
    """Everything ``run_scenario`` needs besides the data.

    Attributes:
        sim: lidar and grid.
        candidates: the ego's candidate set.
        mode: one of ``MODES``; the ranking the result reports as chosen.
        selection: name in ``cobev.planning.SELECTION_RULES``.
        extraction: name in ``cobev.planning.EXTRACTION_STRATEGIES``.
        forecaster: ``"cnn"`` (the trained weights), ``"oracle"`` (the true future observations,
            one-hot) or ``"auto"`` (the CNN when its weights load, else the oracle).
        weights: path of the forecaster weights ("" = the shipped default).
        d_max_m: SDF clip.
        all_modes: also compute every mode's outcome (``ScenarioResult.outcomes``).
    """

    sim: SimConfig = SimConfig()
    candidates: CandidateConfig = CandidateConfig()
    mode: str = "uncertainty"
    selection: str = "more_concerned"
    extraction: str = "min"
    forecaster: str = "auto"
    weights: str = ""
    d_max_m: float = D_MAX_M
    all_modes: bool = True

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"unknown mode {self.mode!r}; modes: {', '.join(MODES)}")
        if self.forecaster not in ("auto", "cnn", "oracle"):
            raise ValueError(f"forecaster must be auto, cnn or oracle, got {self.forecaster!r}")


@dataclass(frozen=True, eq=False)
class AgentForecast:
    """One agent's forecast and costmaps, in its grid at t = 0.

    Attributes:
        agent: agent index in the recording.
        pose: (3,) world pose of the agent (its grid) at ``frame0``.
        forecast: P (T, 4, H, W) and M (T, H, W).
        sdf: (T, H, W) float32 metres (Eq. 4).
        source: ``"cnn"`` or ``"oracle"``.
    """

    agent: int
    pose: np.ndarray
    forecast: Forecast
    sdf: np.ndarray
    source: str


@dataclass(frozen=True)
class ModeOutcome:
    """One mode's decision on one scenario.

    Attributes:
        mode: the mode name.
        topk_collision: k -> share of the k best-ranked candidates that collide (ground truth).
        links: number of communication links used.
        bytes: bytes on the channel.
    """

    mode: str
    topk_collision: dict[int, float]
    links: int
    bytes: int


@dataclass(frozen=True, eq=False)
class ScenarioResult:
    """What the ego decides in one scenario, and how each mode would have fared.

    Attributes:
        scenario: the scenario (its ``comm`` are the available supporters).
        mode: the chosen mode.
        candidates_world: (N, T, 3) world-frame candidate poses.
        colliding: (N,) bool, the candidate overlaps some agent's true box (planning window).
        scores: (N,) float64 fused scores of the chosen mode, higher = safer.
        ranking: (N,) int candidate indices, best first.
        links: agent indices the ego exchanged scores with (chosen mode).
        concern: agent index -> concern w (Eq. 11), ego and every supporter.
        bytes: bytes on the channel (chosen mode).
        forecasts: agent index -> AgentForecast (ego and supporters; key -1: ego*'s, if run).
        tables: agent index -> ScoreTable.
        outcomes: mode -> ModeOutcome (every mode when ``settings.all_modes``).
    """

    scenario: Scenario
    mode: str
    candidates_world: np.ndarray
    colliding: np.ndarray
    scores: np.ndarray
    ranking: np.ndarray
    links: tuple[int, ...]
    concern: dict[int, float]
    bytes: int
    forecasts: dict[int, AgentForecast] = field(default_factory=dict)
    tables: dict[int, ScoreTable] = field(default_factory=dict)
    outcomes: dict[str, ModeOutcome] = field(default_factory=dict)


class StageCache:
    """A thread-safe LRU memo of stage outputs keyed by hashable inputs (recordings by identity)."""

    def __init__(self, maxsize: int = 512) -> None:
        self.maxsize = maxsize
        self._data: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable, compute: Callable[[], object]):
        with self._lock:
            if key in self._data:
                self._data.move_to_end(key)
                return self._data[key]
        value = compute()
        with self._lock:
            self._data[key] = value
            while len(self._data) > self.maxsize:
                self._data.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._data.clear()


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


def agent_forecast(
    recording: Recording,
    scenario: Scenario,
    agent: int,
    settings: PipelineSettings,
    ground_truth: bool = False,
) -> AgentForecast:
    """Eq. (1)-(4) for one agent: forecast from its aligned observations, then the SDF.

    ``ground_truth`` observes with no occlusion (ego*). The oracle forecaster returns the true
    future observations from the agent's t = 0 pose (DESIGN.md section 4, forecast target).
    """
    source = resolve_forecaster(settings)
    sim = settings.sim
    # A supporter removes the ego (whose pose it received) from what it scores for it.
    ignore = () if agent == scenario.ego else (scenario.ego,)
    if source == "cnn":
        model, fcfg = _load_model(settings.weights)
        frames = np.asarray(scenario.obs_frames)[fcfg.obs_indices(len(scenario.obs_frames))]
        seq = observation_sequence(recording, agent, frames, sim, ground_truth, ignore=ignore)
        fc = forecast(model, seq)
    else:
        fut = future_observations(
            recording, agent, scenario.frame0, scenario.plan_frames, sim, ground_truth, ignore=ignore
        )
        fc = ground_truth_forecast(fut)
    d = sdf(fc.M == BevClass.OCCUPIED, sim.grid.resolution_m, settings.d_max_m)
    pose = recording.state_at(agent, scenario.frame0)[:3].copy()
    return AgentForecast(agent, pose, fc, d, source)


def candidates_ego(recording: Recording, scenario: Scenario, cfg: CandidateConfig) -> np.ndarray:
    """(N, T, 3) the ego's candidates in its frame at t = 0 (from its speed there)."""
    st = recording.state_at(scenario.ego, scenario.frame0)
    if st is None:
        raise ValueError(f"ego {scenario.ego_id} is absent at frame {scenario.frame0}")
    return make_candidates(float(np.hypot(st[3], st[4])), cfg)


def topk_collision(colliding: np.ndarray, ranking: np.ndarray, ks=TOP_K) -> dict[int, float]:
    """k -> share of the k best-ranked candidates that collide (DESIGN.md section 4)."""
    return {int(k): float(np.mean(colliding[ranking[:k]])) for k in ks}


def run_scenario(
    recording: Recording,
    roadmap: RoadMap | None,
    scenario: Scenario,
    settings: PipelineSettings = PipelineSettings(),
    cache: StageCache | None = None,
) -> ScenarioResult:
    """Forecast, score, select, fuse and rank for one scenario (module docstring).

    Args:
        recording: the (possibly augmented) recording.
        roadmap: the scene's map (not needed by the current stages; kept so map-aware stages
            can join without changing callers).
        scenario: ego, available supporters (``scenario.comm``) and window.
        settings: modes, rules, forecaster.
        cache: optional memo shared between calls (outputs are identical with or without).
    """
    del roadmap
    memo = cache.get if cache is not None else (lambda _key, fn: fn())
    sc, cfg, f0 = scenario, settings, int(scenario.frame0)
    ego = sc.ego
    agents = (ego, *sc.comm)
    col = memo(
        ("collide", recording, ego, f0, cfg.candidates),
        lambda: scenario_collisions(recording, sc, cfg.candidates),
    )
    colliding = col.candidate_collides
    cands = memo(
        ("cands", recording, ego, f0, cfg.candidates),
        lambda: candidates_ego(recording, sc, cfg.candidates),
    )

    def fc_of(a: int, gt: bool = False) -> AgentForecast:
        return memo(
            ("forecast", recording, a, f0, gt, cfg.sim, cfg.forecaster, cfg.weights, cfg.d_max_m),
            lambda: agent_forecast(recording, sc, a, cfg, gt),
        )

    def table_of(a: int, gt: bool = False) -> ScoreTable:
        af = fc_of(a, gt)

        def compute() -> ScoreTable:
            return score_candidates(
                af.forecast,
                af.sdf,
                cands,
                fc_of(ego).pose,
                af.pose,
                cfg.sim.grid,
                float(recording.length[ego]),
                float(recording.width[ego]),
                cfg.extraction,
                cfg.d_max_m,
            )

        return memo(
            (
                "table",
                recording,
                a,
                f0,
                gt,
                cfg.sim,
                cfg.forecaster,
                cfg.weights,
                cfg.d_max_m,
                cfg.extraction,
                cfg.candidates,
            ),
            compute,
        )

    forecasts = {a: fc_of(a) for a in agents}
    tables = {a: table_of(a) for a in agents}
    supporters = [tables[a] for a in sc.comm]

    def decide(mode: str):
        if mode == "ego*":
            return plan(table_of(ego, True), [], "ego", cfg.selection)
        return plan(tables[ego], supporters, mode, cfg.selection)

    chosen = decide(cfg.mode)
    outcomes = {}
    for mode in MODES if cfg.all_modes else (cfg.mode,):
        p = chosen if mode == cfg.mode else decide(mode)
        outcomes[mode] = ModeOutcome(
            mode, topk_collision(colliding, p.ranking), len(p.links), p.bytes
        )
    if cfg.all_modes or cfg.mode == "ego*":
        forecasts[-1] = fc_of(ego, True)
        tables[-1] = table_of(ego, True)
    links = () if cfg.mode == "ego*" else tuple(sc.comm[i] for i in chosen.links)
    concerns = {a: concern_of(tables[a]) for a in agents}
    return ScenarioResult(
        scenario=sc,
        mode=cfg.mode,
        candidates_world=memo(
            ("cworld", recording, ego, f0, cfg.candidates),
            lambda: _to_world(cands, forecasts[ego].pose),
        ),
        colliding=colliding,
        scores=chosen.scores,
        ranking=chosen.ranking,
        links=links,
        concern=concerns,
        bytes=chosen.bytes,
        forecasts=forecasts,
        tables=tables,
        outcomes=outcomes,
    )


def _to_world(cands: np.ndarray, pose: np.ndarray) -> np.ndarray:
    return transform_poses(se2_matrix(*pose), cands)
