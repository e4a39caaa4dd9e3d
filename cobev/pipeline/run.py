"""``run_scenario``: forecast, score, select, fuse and rank for one scenario (Eq. 1-17).

Part of ``cobev.pipeline`` (see its docstring).
"""

from __future__ import annotations

import numpy as np

from cobev.data.recording import Recording
from cobev.data.roadmap import RoadMap
from cobev.geometry import se2_matrix, transform_poses
from cobev.pipeline.cache import StageCache, _NoCache
from cobev.pipeline.forecasts import (
    agent_forecasts,
)
from cobev.pipeline.scoring import (
    candidates_ego,
    footprint_plan,
    footprint_scores,
    topk_collision,
)
from cobev.pipeline.types import (
    MODES,
    ModeOutcome,
    PipelineSettings,
    ScenarioResult,
)
from cobev.planning import (
    ScoreTable,
    plan,
    seeded_tie_order,
)
from cobev.planning import concern as concern_of
from cobev.scenarios.identify import scenario_collisions
from cobev.scenarios.windows import Scenario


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
