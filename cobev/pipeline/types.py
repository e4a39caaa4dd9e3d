"""Value types of the pipeline: modes, settings, per-agent forecasts and the scenario result.

Part of ``cobev.pipeline`` (see its docstring).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cobev.config import SimConfig
from cobev.forecast.types import Forecast
from cobev.planning import (
    D_MAX_M,
    TIE_RULES,
    ScoreTable,
)
from cobev.scenarios.candidates import CandidateConfig
from cobev.scenarios.collisions import CollisionResult
from cobev.scenarios.windows import Scenario

#: The dashboard's modes: the fusion registry's plus ground-truth vision (ego*, Table 1) and the
#: single-agent control that brakes among near-ties (``ego+brake``, Table 1), then
#: one per method from outside the package, appended in place when they are loaded
#: (``cobev.pipeline.plugins.load_methods``; with ``MODE_LABELS`` and
#: ``cobev.pipeline.methods.MODE_METHODS``), so whoever holds this list sees them.
MODES: list[str] = ["ego", "naive", "selective", "uncertainty", "ego*", "brake"]
MODE_LABELS = {
    "ego": "ego only",
    "naive": "naive (ego + all)",
    "selective": "selective (ego + concern)",
    "uncertainty": "uncertainty-aware",
    "ego*": "ground-truth vision (ego*)",
    "brake": "ego only, braking among near-ties (ego+brake)",
}
TOP_K = (1, 10)
#: Forecaster names ``PipelineSettings.forecaster`` accepts.
FORECASTERS = ("auto", "cnn", "cv", "truth", "oracle")


@dataclass(frozen=True)
class PipelineSettings:
    """Everything ``run_scenario`` needs besides the data.

    Attributes:
        sim: lidar and grid.
        candidates: the ego's candidate set.
        mode: one of ``MODES``; the ranking the result reports as chosen.
        selection: name in ``cobev.planning.SELECTION_RULES``.
        extraction: name in ``cobev.planning.EXTRACTION_STRATEGIES``.
        forecaster: ``"cnn"`` (the trained weights), ``"cv"`` (constant-velocity extrapolation
            of the agent's own observations), ``"truth"`` (a perfect forecast of what
            each agent observed: the true future occupancy of every agent it saw, the shadow
            the scene casts from its t = 0 pose, nothing of agents it never saw; one-hot; a
            diagnostic separating forecast quality from selection and fusion) or ``"auto"`` (the CNN when its weights load, else the truth); ``"oracle"``
            is accepted as an old name of ``"truth"``.
        weights: path of the forecaster weights ("" = the shipped default).
        d_max_m: SDF clip.
        all_modes: also compute every mode's outcome (``ScenarioResult.outcomes``).
        pose_noise_m, pose_noise_deg: std of the Gaussian noise on the ego pose each supporter
            receives (per axis; OpenCOOD uses 0.2 m and 0.2 degree).
        latency_ms: age of the supporters' data: ``L = round(latency_ms / 100)`` frames; a
            supporter's observations end at ``frame0 - L``, its grid is its pose then, and the
            ego's step t is scored on its forecast step ``min(t + L, T)``.
        seed: seeds the neutral tie order, the random baselines and the pose noise (per
            scenario, order independent).
        tie_rule: how equal fused scores are ordered (``cobev.planning.TIE_RULES``):
            ``"expected"`` (the default): rankings use the neutral seeded order (the dashboard
            keeps a concrete ranking) and Table 1's top-k is the exact expectation over all
            orders of tied candidates (``cobev.evaluation.metrics``); ``"seeded"``, a random
            permutation per scenario, scored as it falls; or ``"brake-first"``, the slowest
            candidate first (``brake_first_tie_order``).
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
    pose_noise_m: float = 0.0
    pose_noise_deg: float = 0.0
    latency_ms: float = 0.0
    seed: int = 0
    tie_rule: str = "expected"

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"unknown mode {self.mode!r}; modes: {', '.join(MODES)}")
        if self.forecaster not in FORECASTERS:
            raise ValueError(
                f"forecaster must be one of {', '.join(FORECASTERS)}, got {self.forecaster!r}"
            )
        if self.tie_rule not in TIE_RULES:
            raise ValueError(f"tie_rule must be one of {', '.join(TIE_RULES)}, got {self.tie_rule!r}")
        for name in ("pose_noise_m", "pose_noise_deg", "latency_ms"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @property
    def latency_frames(self) -> int:
        return int(round(self.latency_ms / 100.0))


@dataclass(frozen=True, eq=False)
class AgentForecast:
    """One agent's forecast and costmaps, in its grid at t = 0.

    Attributes:
        agent: agent index in the recording.
        pose: (3,) world pose of the agent (its grid) at ``frame0``.
        forecast: P (T, 4, H, W) and M (T, H, W).
        sdf: (T, H, W) float32 metres (Eq. 4).
        source: ``"cnn"``, ``"cv"`` or ``"truth"``.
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
        methods: (method, n_com) -> ``cobev.pipeline.methods.Decision`` of the Table 1 rows
            asked for (``run_scenario(..., methods=...)``).
        collisions: what ``colliding`` is read from: which candidate hits which agent at which
            planning step (``cobev.scenarios.collisions.CollisionResult``; None only for a
            result built by hand).
        unseen: (A,) bool over the recording's agents, those the ego's lidar hit at none of its
            observation frames (the ego itself False): "never seen", the identify step's
            criticality (``cobev.pipeline.ego_unseen``); None only for a result built by hand.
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
    methods: dict = field(default_factory=dict)
    collisions: CollisionResult | None = None
    unseen: np.ndarray | None = None

    @property
    def key(self) -> tuple:
        sc = self.scenario
        return (sc.scene, sc.recording, int(sc.frame0), sc.ego_id)
