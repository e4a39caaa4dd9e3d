"""``run_scenario``: forecast, score, select, fuse and rank for one scenario (Eq. 1-17).

Part of ``cobev.pipeline`` (see its docstring). ``cobev evaluate`` and the dashboard both call
it: the dashboard reads the modes (``ScenarioResult.outcomes``), Table 1 the registered methods
(``ScenarioResult.methods``, ``cobev.pipeline.methods``).
"""

from __future__ import annotations

import weakref
import zlib
from collections.abc import Sequence

import numpy as np

from cobev.data.recording import Recording
from cobev.data.roadmap import RoadMap
from cobev.forecast.types import Forecast
from cobev.geometry import se2_matrix, transform_poses
from cobev.pipeline.cache import StageCache, _NoCache
from cobev.pipeline.forecasts import ForecastRequest, agent_forecasts, resolve_forecaster
from cobev.pipeline.methods import METHODS, MODE_METHODS, PlanInputs, decide_all
from cobev.pipeline.scoring import candidates_ego, footprint_plan, footprint_scores, topk_collision
from cobev.pipeline.types import MODES, AgentForecast, ModeOutcome, PipelineSettings, ScenarioResult
from cobev.planning import ScoreTable, brake_first_tie_order, reach_table, seeded_tie_order
from cobev.planning import concern as concern_of
from cobev.scenarios.identify import scenario_collisions
from cobev.scenarios.windows import Scenario
from cobev.sensing import seen_in_window


def scenario_rng(seed: int, key: tuple, stream: str) -> np.random.Generator:
    """A generator fixed by ``seed``, a scenario ``key`` and a stream name (``"noise"``,
    ``"methods"``): the same in every run, whatever else is computed."""
    words = [int(seed) & 0xFFFFFFFF, zlib.crc32(stream.encode())]
    words += [zlib.crc32(str(k).encode()) for k in key]
    return np.random.default_rng(np.random.SeedSequence(words))


def _shift(af: AgentForecast, lag: int) -> tuple[Forecast, np.ndarray]:
    """The ego's step t read from forecast step min(t + lag, T) (latency compensation)."""
    fc = af.forecast
    if lag == 0:
        return fc, af.sdf
    idx = np.minimum(np.arange(fc.horizon) + lag, fc.horizon - 1)
    return Forecast(fc.P[idx], fc.M[idx]), af.sdf[idx]


def run_scenario(
    recording: Recording,
    roadmap: RoadMap | None,
    scenario: Scenario,
    settings: PipelineSettings = PipelineSettings(),
    cache: StageCache | None = None,
    methods: Sequence[tuple[str, int]] = (),
) -> ScenarioResult:
    """Forecast, score, select, fuse and rank for one scenario (module docstring).

    Args:
        recording: the (possibly augmented) recording.
        roadmap: the scene's map (not needed by the current stages; kept so map-aware stages
            can join without changing callers).
        scenario: ego, available supporters (``scenario.comm``) and window.
        settings: modes, rules, forecaster, pose noise, latency, seed.
        cache: optional memo shared between calls (outputs are identical with or without).
        methods: Table 1 rows to decide as well, keys of ``cobev.pipeline.METHODS``.
    """
    del roadmap
    cache = cache if cache is not None else _NoCache()
    sc, cfg, ego = scenario, settings, scenario.ego
    key = (sc.scene, sc.recording, int(sc.frame0), sc.ego_id)
    wanted = [METHODS.get_named(tuple(m)) for m in methods]
    col = cache.get(
        ("collide", recording, ego, int(sc.frame0), cfg.candidates),
        lambda: scenario_collisions(recording, sc, cfg.candidates),
    )
    colliding = col.candidate_collides
    ego_st = recording.state_at(ego, sc.frame0)
    ckey = ("cands", float(np.hypot(ego_st[3], ego_st[4])), cfg.candidates)
    cands = cache.get(ckey, lambda: candidates_ego(recording, sc, cfg.candidates))
    size = (float(recording.length[ego]), float(recording.width[ego]))

    source, lag = resolve_forecaster(cfg), cfg.latency_frames
    own = {a: ForecastRequest(a, False, source, 0 if a == ego else lag) for a in (ego, *sc.comm)}
    gt_req = ForecastRequest(ego, True, source, 0)
    oracle_req = ForecastRequest(ego, True, "truth", 0)
    need_gt = cfg.all_modes or cfg.mode == "ego*" or any(m.needs == "gt_vision" for m in wanted)
    need_oracle = any(m.needs == "oracle" for m in wanted)
    need_caution = any(m.needs == "caution" for m in wanted)
    requests = [*own.values()] + [gt_req] * need_gt + [oracle_req] * need_oracle
    afs = agent_forecasts(recording, sc, list(dict.fromkeys(requests)), cfg, cache)
    ego_pose = afs[own[ego]].pose

    # The ego pose each supporter receives: exact, or with the settings' noise.
    recv = {ego: ego_pose}
    noise_rng = scenario_rng(cfg.seed, key, "noise")
    scale = np.array([cfg.pose_noise_m, cfg.pose_noise_m, np.deg2rad(cfg.pose_noise_deg)])
    for a in sc.comm:
        noisy = cfg.pose_noise_m > 0 or cfg.pose_noise_deg > 0
        recv[a] = ego_pose + (noise_rng.normal(0.0, 1.0, 3) * scale if noisy else 0.0)

    def table_of(req: ForecastRequest) -> ScoreTable:
        af = afs[req]
        pose_in = recv[req.agent] if req.agent in recv else ego_pose
        fkey = ("footprint", pose_in.tobytes(), af.pose.tobytes(), ckey, size, cfg.sim)
        fp = cache.get(fkey, lambda: footprint_plan(cands, pose_in, af.pose, cfg.sim, *size))
        # Keyed by the forecast object's id; the entry holds a weak reference to it (so a
        # recycled id never matches, and a table never keeps a 5 MB forecast alive).
        tkey = ("table", id(af), fkey, req.lag, cfg.extraction, cfg.d_max_m)
        hit = cache.peek(tkey)
        if hit is None or hit[0]() is not af:
            fc, d = _shift(af, req.lag)
            hit = (weakref.ref(af), footprint_scores(fc, d, fp, cfg.extraction, cfg.d_max_m))
            cache.put(tkey, hit)
        return hit[1]

    tables = {a: table_of(r) for a, r in own.items()}

    def caution_table() -> ScoreTable:
        # The ego's candidates on its own forecast with SHADOW grown by a pedestrian's reach
        # counted as OCCUPIED (planning.caution.reach_table): one extra SDF, no forecast.
        af = afs[own[ego]]
        fkey = ("footprint", ego_pose.tobytes(), af.pose.tobytes(), ckey, size, cfg.sim)
        fp = cache.get(fkey, lambda: footprint_plan(cands, ego_pose, af.pose, cfg.sim, *size))
        return reach_table(af.forecast, fp, cfg.sim.grid.resolution_m, cfg.extraction, cfg.d_max_m)

    inputs = PlanInputs(
        ego=tables[ego],
        supporters=tuple(tables[a] for a in sc.comm),
        gt_vision=table_of(gt_req) if need_gt else None,
        oracle=table_of(oracle_req) if need_oracle else None,
        caution=caution_table() if need_caution else None,
        rule=cfg.selection,
        # One tie order per scenario, shared by every method (fusion.prioritize).
        # "expected" ranks by the seeded order too (its metric takes the expectation over ties).
        tie_order=(seeded_tie_order(key, len(cands), cfg.seed)
                   if cfg.tie_rule in ("seeded", "expected")
                   else brake_first_tie_order(cfg.candidates.accelerations())),
        rng=scenario_rng(cfg.seed, key, "methods"),
        candidates=cands,
        forecasts=(afs[own[ego]], *(afs[own[a]] for a in sc.comm)),
        key=key,
        seed=int(cfg.seed),
    )
    mode_keys = {m: MODE_METHODS[m](len(sc.comm)) for m in MODES}
    asked = [m.key for m in wanted]
    asked += [mode_keys[m] for m in (MODES if cfg.all_modes else (cfg.mode,))]
    decisions = decide_all(list(dict.fromkeys(asked)), inputs)
    chosen = decisions[mode_keys[cfg.mode]]
    outcomes = {}
    for mode in MODES if cfg.all_modes else (cfg.mode,):
        d = decisions[mode_keys[mode]]
        outcomes[mode] = ModeOutcome(mode, topk_collision(colliding, d.ranking), len(d.links),
                                     d.bytes)
    forecasts = {a: afs[r] for a, r in own.items()}
    if need_gt:
        forecasts[-1] = afs[gt_req]
        tables[-1] = inputs.gt_vision
    links = tuple(sc.comm[i] for i in chosen.links)
    concerns = {a: concern_of(tables[a]) for a in (ego, *sc.comm)}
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
        methods={m.key: decisions[m.key] for m in wanted},
        collisions=col,
        unseen=ego_unseen(recording, sc, cfg.sim.lidar, cache),
    )


def ego_unseen(recording: Recording, scenario: Scenario, lidar, cache=None) -> np.ndarray:
    """(A,) bool: the agents the ego's lidar hit at none of its observation frames, the ego
    itself False (DESIGN.md section 4, "never seen"; ``ScenarioResult.unseen``): the complement
    of ``cobev.sensing.seen_in_window``, the one ``"seen"`` stage the truth forecaster and the
    evaluation share, so a cache computes it once; the dashboard asks it for a frame before the
    pipeline has run."""
    seen = seen_in_window(recording, scenario.ego, int(scenario.frame0),
                          len(scenario.obs_frames), lidar, cache)
    out = ~seen
    out[scenario.ego] = False
    return out


def _to_world(cands: np.ndarray, pose: np.ndarray) -> np.ndarray:
    return transform_poses(se2_matrix(*pose), cands)
