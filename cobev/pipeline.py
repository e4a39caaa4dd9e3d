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

from __future__ import annotations

import functools
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field

import numpy as np

from cobev.classes import BevClass
from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.data.roadmap import RoadMap
from cobev.forecast import Forecast, forecast, ground_truth_forecast, load_forecaster
from cobev.geometry import se2_matrix, transform_poses
from cobev.planning import (
    D_MAX_M,
    EXTRACTION_STRATEGIES,
    ScoreTable,
    candidates_in_agent_frame,
    footprint_cells,
    plan,
    sdf,
    seeded_tie_order,
)
from cobev.planning import concern as concern_of
from cobev.planning.extract import score_table
from cobev.scenarios.candidates import CandidateConfig, make_candidates
from cobev.scenarios.identify import scenario_collisions
from cobev.scenarios.windows import Scenario
from cobev.sensing import BevObservation, LidarScan, observe_boxes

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


#: Entries a StageCache keeps per stage (forecasts hold ~4 MB each; frames 26 kB).
STAGE_LIMITS = {
    "forecast": 40,
    "result": 24,
    "table": 400,
    "footprint": 64,
    "obsframe": 4096,
    "frame": 256,
    "collide": 32,
}


class StageCache:
    """A thread-safe LRU memo of stage outputs, one LRU per stage.

    Keys are tuples whose first item names the stage (``"forecast"``, ``"table"``, ...); each
    stage keeps at most ``limits[stage]`` entries (``maxsize`` for stages not listed), so the big
    outputs (forecasts) cannot crowd out the small ones nor grow without bound.
    """

    def __init__(self, maxsize: int = 512, limits: dict[str, int] | None = None) -> None:
        self.maxsize = maxsize
        self.limits = dict(STAGE_LIMITS if limits is None else limits)
        self._data: dict[object, OrderedDict] = {}
        self._lock = threading.Lock()

    def _lru(self, key: Hashable) -> OrderedDict:
        stage = key[0] if isinstance(key, tuple) and key and isinstance(key[0], str) else None
        return self._data.setdefault(stage, OrderedDict())

    def peek(self, key: Hashable, default=None):
        """The cached value of ``key`` (made most recent), or ``default``."""
        with self._lock:
            lru = self._lru(key)
            if key in lru:
                lru.move_to_end(key)
                return lru[key]
        return default

    def put(self, key: Hashable, value) -> None:
        with self._lock:
            lru = self._lru(key)
            lru[key] = value
            stage = key[0] if isinstance(key, tuple) and key else None
            limit = self.limits.get(stage, self.maxsize) if isinstance(stage, str) else self.maxsize
            while len(lru) > limit:
                lru.popitem(last=False)

    def get(self, key: Hashable, compute: Callable[[], object]):
        missing = object()
        value = self.peek(key, missing)
        if value is missing:
            value = compute()
            self.put(key, value)
        return value

    def __len__(self) -> int:
        with self._lock:
            return sum(len(v) for v in self._data.values())

    def clear(self) -> None:
        with self._lock:
            self._data.clear()


class _NoCache(StageCache):
    def peek(self, key, default=None):
        return default

    def put(self, key, value) -> None:
        return None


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
    ignore: tuple[int, ...] = (),
) -> bytes:
    """The boxes at ``frame`` that can change what a lidar at ``sensor_xy`` senses, as bytes.

    A box whose centre is farther than ``range_m`` + half its diagonal from the sensor has no
    point within range: no ray reaches it, it casts no shadow in range and is never drawn
    (docs/conventions.md, Lidar and Classes). Two scenes with equal keys give equal rasters.
    """
    b = recording.boxes_at(int(frame))
    d = np.hypot(b.xy[:, 0] - sensor_xy[0], b.xy[:, 1] - sensor_xy[1])
    near = d <= range_m + 0.5 * np.hypot(b.length, b.width) + 1e-6
    if ignore:
        near &= ~np.isin(b.agent_index, np.asarray(ignore, dtype=np.int64))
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
    ignore: tuple[int, ...] = (),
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
        tuple(ignore),
        sim,
        scene_key(recording, frame, sensor_pose, sim.lidar.range_m, tuple(ignore)),
    )

    def compute():
        boxes = recording.boxes_at(int(frame))
        if ignore:
            boxes = boxes.select(~np.isin(boxes.agent_index, np.asarray(ignore, np.int64)))
        return observe_boxes(
            boxes, sensor_pose, sim, agent, grid_pose=gp, ground_truth=ground_truth
        )

    return (cache if cache is not None else _NoCache()).get(key, compute)


def _forecast_inputs(recording, sc: Scenario, agent: int, gt: bool, source: str, settings, cache):
    """(frame keys, lazy raster list) of one agent's forecaster input (CNN) or target (oracle)."""
    sim = settings.sim
    ignore = () if agent == sc.ego else (sc.ego,)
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
        scene_observation(recording, agent, f, sim, p, g, gt, ignore, cache)[1].classes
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
    A supporter removes the ego (whose pose it received) from the scene it scores for it.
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
@dataclass(frozen=True, eq=False)
class FootprintPlan:
    """The ego's footprint cells at every candidate pose in one agent's grid (Eq. 5 + the cells
    under the box, ``cobev.planning.footprint_cells``), as flat gather indices.

    Attributes:
        inside: (N, T, K) bool, cell centre inside the box.
        on_grid: (N, T, K) bool, the cell exists in the grid.
        flat: (N, T, K) int64 index into a (T, H, W) raster, raveled (off-grid cells clipped).
        flat_p: (N, T, K) int64 index of class 0 into a (T, C, H, W) probability tensor.
        all_on_grid: every cell is on the grid (no fill needed).
    """

    inside: np.ndarray
    on_grid: np.ndarray
    flat: np.ndarray
    flat_p: np.ndarray
    all_on_grid: bool


def footprint_plan(
    candidates_ego: np.ndarray,
    ego_pose_world: np.ndarray,
    agent_pose_world: np.ndarray,
    sim: SimConfig,
    ego_length: float,
    ego_width: float,
    num_classes: int = 4,
) -> FootprintPlan:
    """Where the ego's candidates fall in agent a's grid (Eq. 5), once per pair of poses."""
    poses = candidates_in_agent_frame(candidates_ego, ego_pose_world, agent_pose_world)
    fp = footprint_cells(poses, sim.grid, ego_length, ego_width)
    h, w = sim.grid.size
    t = np.arange(poses.shape[1])[None, :, None]
    r = np.clip(fp.rows, 0, h - 1)
    c = np.clip(fp.cols, 0, w - 1)
    flat = (t * h + r) * w + c
    flat_p = (t * num_classes * h + r) * w + c
    return FootprintPlan(fp.inside, fp.on_grid, flat, flat_p, bool(fp.on_grid.all()))


def _take(values: np.ndarray, idx: np.ndarray, fp: FootprintPlan, fill: float) -> np.ndarray:
    vals = np.take(values.reshape(-1), idx)
    return vals if fp.all_on_grid else np.where(fp.on_grid, vals, fill)


def footprint_scores(
    fc: Forecast,
    sdf_maps: np.ndarray,
    fp: FootprintPlan,
    strategy: str = "min",
    d_max_m: float = D_MAX_M,
) -> ScoreTable:
    """Eq. (6)-(10) from a precomputed footprint: the same numbers as
    ``cobev.planning.score_candidates`` (tests/test_app_pipeline.py checks it), without
    re-placing the footprint."""
    reduce = EXTRACTION_STRATEGIES.get_named(strategy)
    hw = int(np.prod(fc.M.shape[1:]))
    C = reduce(_take(sdf_maps, fp.flat, fp, d_max_m), fp.inside)
    m_vals = _take(fc.M, fp.flat, fp, float(BevClass.OUT_OF_RANGE))
    p_occ = _take(fc.P, fp.flat_p + BevClass.OCCUPIED * hw, fp, 0.0)
    p_sh = _take(fc.P, fp.flat_p + BevClass.SHADOW * hw, fp, 0.0)
    return score_table(C, m_vals, p_occ, p_sh, fp.inside)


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
    cache = cache if cache is not None else _NoCache()
    sc, cfg, ego = scenario, settings, scenario.ego
    agents = (ego, *sc.comm)
    col = cache.get(
        ("collide", recording, ego, int(sc.frame0), cfg.candidates),
        lambda: scenario_collisions(recording, sc, cfg.candidates),
    )
    colliding = col.candidate_collides
    ego_st = recording.state_at(ego, sc.frame0)
    ckey = ("cands", float(np.hypot(ego_st[3], ego_st[4])), cfg.candidates)
    cands = cache.get(ckey, lambda: candidates_ego(recording, sc, cfg.candidates))
    size = (float(recording.length[ego]), float(recording.width[ego]))
    gt_needed = cfg.all_modes or cfg.mode == "ego*"
    requests = [(a, False) for a in agents] + ([(ego, True)] if gt_needed else [])
    afs = agent_forecasts(recording, sc, requests, cfg, cache)
    ego_pose = afs[(ego, False)].pose

    def table_of(a: int, gt: bool = False) -> ScoreTable:
        af = afs[(a, gt)]
        fkey = ("footprint", ego_pose.tobytes(), af.pose.tobytes(), ckey, size, cfg.sim)
        fp = cache.get(fkey, lambda: footprint_plan(cands, ego_pose, af.pose, cfg.sim, *size))
        # Keyed by the forecast object; the entry keeps it, so a recycled id never matches.
        tkey = ("table", id(af), fkey, cfg.extraction, cfg.d_max_m)
        hit = cache.peek(tkey)
        if hit is None or hit[0] is not af:
            hit = (af, footprint_scores(af.forecast, af.sdf, fp, cfg.extraction, cfg.d_max_m))
            cache.put(tkey, hit)
        return hit[1]

    forecasts = {a: afs[(a, False)] for a in agents}
    tables = {a: table_of(a) for a in agents}
    supporters = [tables[a] for a in sc.comm]

    # The same neutral tie order as ``cobev evaluate`` for this scenario (fusion.prioritize).
    ties = seeded_tie_order((sc.scene, sc.recording, int(sc.frame0), sc.ego_id), len(cands))

    def decide(mode: str):
        if mode == "ego*":
            return plan(table_of(ego, True), [], "ego", cfg.selection, tie_order=ties)
        return plan(tables[ego], supporters, mode, cfg.selection, tie_order=ties)

    chosen = decide(cfg.mode)
    outcomes = {}
    for mode in MODES if cfg.all_modes else (cfg.mode,):
        p = chosen if mode == cfg.mode else decide(mode)
        outcomes[mode] = ModeOutcome(
            mode, topk_collision(colliding, p.ranking), len(p.links), p.bytes
        )
    if gt_needed:
        forecasts[-1] = afs[(ego, True)]
        tables[-1] = table_of(ego, True)
    links = () if cfg.mode == "ego*" else tuple(sc.comm[i] for i in chosen.links)
    concerns = {a: concern_of(tables[a]) for a in agents}
    return ScenarioResult(
        scenario=sc,
        mode=cfg.mode,
        candidates_world=cache.get(
            ("cworld", ego_pose.tobytes(), ckey), lambda: _to_world(cands, ego_pose)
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
