"""``cobev evaluate`` end to end: collect critical scenarios, score every method, write tables."""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

from cobev.evaluation.collect import CollectConfig, collect
from cobev.evaluation.scenario import EvalConfig, evaluate_scenario, model_forecaster
from cobev.evaluation.table1 import aggregate, markdown, plot, write_csv


def run_evaluation(root, scenes, model, ecfg: EvalConfig, ccfg: CollectConfig, out: Path,
                   title: str = "", progress: bool = True) -> list:
    """Evaluate and write ``table.csv``, ``table.md``, ``table.png``, ``scenarios.json``."""
    t0 = time.perf_counter()
    crit = collect(root, scenes, ccfg, ecfg.sim, progress=progress)
    t_collect = time.perf_counter() - t0
    fc = model_forecaster(model)
    results = []
    for i, cs in enumerate(crit):
        results.append(evaluate_scenario(cs.recording, cs.scenario, fc, model.cfg, ecfg))
        if progress and (i + 1) % 25 == 0:
            print(f"  evaluated {i + 1}/{len(crit)}", flush=True)
    rows = aggregate(results, seed=ecfg.seed, horizon=model.cfg.horizon, grid=ecfg.sim.grid.size)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "table.csv")
    n_aug = sum(c.kind == "augmented" for c in crit)
    settings = (f"forecaster {ecfg.forecaster}, strategy {ecfg.strategy}, rule {ecfg.rule}, pose noise {ecfg.pose_noise_m} m / "
                f"{ecfg.pose_noise_deg} deg, latency {ecfg.latency_ms} ms, seed {ecfg.seed}")
    head = (f"# Table 1{': ' + title if title else ''}\n\n{len(crit)} communication-critical scenarios "
            f"({len(crit) - n_aug} identified, {n_aug} augmented); {settings}.")
    (out / "table.md").write_text(markdown(rows, head) if rows else head + "\n\nNo scenarios.\n")
    if rows:
        plot(rows, out / "table.png", title or "Table 1")
    meta = {
        "scenarios": [
            {"key": list(map(str, r.key)), "kind": c.kind, "n_collide_unseen": c.n_collide_unseen,
             "num_supporters": r.num_supporters, "n_colliding_candidates": int(r.collides.sum())}
            for c, r in zip(crit, results, strict=True)
        ],
        "eval_config": {k: v for k, v in asdict(ecfg).items() if k != "sim"},
        "collect_config": asdict(ccfg),
        "seconds_collect": t_collect,
        "seconds_total": time.perf_counter() - t0,
    }
    (out / "scenarios.json").write_text(json.dumps(meta, indent=2, default=str))
    return rows
