"""Twins per occluder family (``cobev.scenarios.twins.make_twin``) on eligible windows of each
location: success, failure reasons and cost per window.

Eligible windows (Table 1's twins): the ego drives >= 2 m/s at t = 0 and has a supporter. Per
location, a seeded sample of ``--windows`` eligible windows (stride 1 s, supporters with seed 0)
drawn from all its recordings; both families run on the same windows with base seed 0 (the
twin ``cobev identify --augment`` / ``cobev evaluate`` / the dashboard build). Locations: the
real ones under ../shared/interaction/DR-v1_0 when present (read in place), else the built-in
synthetic root. Cost: this process's CPU milliseconds per window (the figure to read on a
shared, loaded machine) and the wall clock.

Usage: ``python benchmarks/bench_twins.py [--windows N] [--workers K] [--scene NAME ...]``.
Writes benchmarks/results/twins.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import Counter
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared" / "interaction" / "DR-v1_0"
FAMILIES = ("crossing", "parallel")


def _eligible(root, scene: str, n: int):
    """(recordings by name, a seeded sample of ``n`` eligible scenarios of the location)."""
    from cobev.scenarios.windows import WindowConfig, make_scenarios, scenario_rng

    recs, pool = {}, []
    for name in root.recordings(scene):
        rec = root.load(scene, name)
        recs[name] = rec
        for sc in make_scenarios(rec, WindowConfig(stride_frames=10), seed=0):
            if sc.comm and np.hypot(*rec.state_at(sc.ego, sc.frame0)[3:5]) >= 2.0:
                pool.append(sc)
    order = scenario_rng(0, (scene,), "bench-twins").permutation(len(pool))
    return recs, [pool[i] for i in order[:n]]


def lead_within(rec, sc, reach_m: float = 20.0) -> bool:
    """A vehicle ahead of the ego in its lane (centre within 2.5 m of its heading line, 1 ..
    ``reach_m`` ahead) at t = 0: no gap for a vehicle to cross in front of the ego."""
    b = rec.boxes_at(int(sc.frame0))
    p = rec.state_at(sc.ego, int(sc.frame0))
    e = np.array([np.cos(p[2]), np.sin(p[2])])
    rel = b.xy - p[:2]
    x, y = rel @ e, rel @ np.array([-e[1], e[0]])
    return bool(np.any((x > 1.0) & (x < reach_m) & (np.abs(y) < 2.5)))


def run_location(job) -> dict:
    """Both families on one location's sample (one worker process)."""
    root_path, scene, n = job
    from cobev.data import DataRoot
    from cobev.scenarios.augment import AugmentationError
    from cobev.scenarios.twins import make_twin

    root = DataRoot(root_path)
    roadmap = root.map(scene)
    recs, items = _eligible(root, scene, n)
    lead = [lead_within(recs[sc.recording], sc) for sc in items]
    out = {"scene": scene, "windows": len(items), "pool_recordings": len(recs),
           "with_lead": int(sum(lead))}
    for family in FAMILIES:
        ok, ok_free, cpu, wall, why, paths = 0, 0, [], [], Counter(), Counter()
        for sc, led in zip(items, lead, strict=True):
            rec = recs[sc.recording]
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                aug = make_twin(rec, roadmap, sc, family, seed=0)
                ok += 1
                ok_free += not led
                paths[f"{aug.parameters.get('occluder_path', 'beside')} {aug.occluder_type}"] += 1
            except AugmentationError as err:
                why[err.constraint or "other"] += 1
            cpu.append(1000 * (time.process_time() - c0))
            wall.append(1000 * (time.perf_counter() - t0))
        out[family] = {
            "succeeded": ok, "success_pct": 100.0 * ok / max(1, len(items)),
            "succeeded_no_lead": ok_free,
            "cpu_median_ms": float(np.median(cpu)) if cpu else 0.0,
            "cpu_mean_ms": float(np.mean(cpu)) if cpu else 0.0,
            "wall_median_ms": float(np.median(wall)) if wall else 0.0,
            "failures": dict(why.most_common()), "occluders": dict(paths.most_common()),
        }
    print(json.dumps(out), flush=True)
    return out


def _markdown(res: dict) -> str:
    lines = [
        f"# Twins per occluder family (1-min load {res['load_1min']:.1f}, "
        f"{res['windows_per_location']} eligible windows per location)", "",
        "Eligible: the ego drives >= 2 m/s at t = 0 and has a supporter; base seed 0 (the twin "
        "`cobev identify --augment`, `cobev evaluate` and the dashboard build). Cost: CPU ms per "
        "window, median / mean (wall median). Command: `python benchmarks/bench_twins.py "
        f"--windows {res['windows_per_location']}`.", "",
        "| location | windows | crossing | crossing ms | parallel | parallel ms | windows with a "
        "lead <= 20 m | crossing without a lead |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in res["locations"]:
        cells = []
        for f in FAMILIES:
            x = r[f]
            cells += [f"{x['succeeded']}/{r['windows']} ({x['success_pct']:.0f}%)",
                      f"{x['cpu_median_ms']:.1f} / {x['cpu_mean_ms']:.1f} "
                      f"({x['wall_median_ms']:.1f})"]
        free = r["windows"] - r["with_lead"]
        x = r["crossing"]
        cells += [f"{r['with_lead']}", f"{x['succeeded_no_lead']}/{free} "
                  f"({100.0 * x['succeeded_no_lead'] / max(1, free):.0f}%)"]
        lines.append(f"| {r['scene']} | {r['windows']} | " + " | ".join(cells) + " |")
    lines += ["", "Failure reasons (``AugmentationError.constraint``: ``geometry:<test>`` = the "
              "geometric test that left no placement, ``check:<name>`` = the re-simulated "
              "check the tried placements failed) and the occluders built:", ""]
    for r in res["locations"]:
        for f in FAMILIES:
            x = r[f]
            fail = ", ".join(f"{k} {v}" for k, v in x["failures"].items()) or "none"
            occ = ", ".join(f"{k} {v}" for k, v in x["occluders"].items()) or "none"
            lines.append(f"- {r['scene']}, {f}: failures: {fail}; occluders: {occ}")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--windows", type=int, default=100, help="eligible windows per location")
    ap.add_argument("--workers", type=int, default=2, help="locations run in parallel")
    ap.add_argument("--scene", nargs="*", default=None, help="locations (default: all)")
    args = ap.parse_args()
    from cobev.data import DataRoot, default_data_root

    root_path = SHARED if SHARED.is_dir() else Path(default_data_root())
    scenes = args.scene or DataRoot(root_path).scenes()
    jobs = [(str(root_path), s, args.windows) for s in scenes]
    if args.workers > 1 and len(jobs) > 1:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(min(args.workers, len(jobs))) as pool:
            locs = pool.map(run_location, jobs, chunksize=1)
    else:
        locs = [run_location(j) for j in jobs]
    res = {"load_1min": os.getloadavg()[0], "root": str(root_path),
           "windows_per_location": args.windows, "locations": locs}
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    (out / "twins.json").write_text(json.dumps(res, indent=2))
    text = _markdown(res)
    (out / "twins.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
