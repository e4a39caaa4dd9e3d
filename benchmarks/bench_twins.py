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


def crossing_traffic(rec, sc) -> bool:
    """Some recorded vehicle, at any time of the recording, stands where the crossing family
    puts its occluder at t = 0: ahead of the ego within the planning window's reach, beside its
    path, heading across it and away (``twins._occluder_poses``' lane tests). Where none ever
    does, a crossing occluder there is a vehicle no driver of this place drove."""
    from cobev.scenarios.twins import CrossingConfig

    x_cfg = CrossingConfig()
    fr, st = rec.track(sc.ego)
    pos = np.searchsorted(fr, np.asarray(sc.frames))
    n_obs = len(sc.obs_frames)
    ego = st[pos]
    L, W = float(rec.length[sc.ego]), float(rec.width[sc.ego])
    p0 = ego[n_obs - 1]
    e0 = np.array([np.cos(p0[2]), np.sin(p0[2])])
    n0 = np.array([-e0[1], e0[0]])
    ks = [k for k in x_cfg.conflict_steps if 1 <= k <= len(sc.frames) - n_obs]
    x_max = 0.5 * L + max(float(np.linalg.norm(ego[n_obs - 1 + k, :2] - p0[:2])) for k in ks)
    rel = rec.state[:, :2] - p0[:2]
    x, y = rel @ e0, rel @ n0
    phi = np.angle(np.exp(1j * (rec.state[:, 2] - p0[2])))
    veh = ~rec.is_pedestrian[rec.agent_index] & (rec.agent_index != sc.ego)
    hit = (veh & (x > 0.5 * L) & (x < x_max) & (np.abs(y) > 0.5 * W + 0.5)
           & (np.abs(y) < x_cfg.lane_search_m)
           & (np.abs(np.sin(phi)) >= np.sin(np.deg2rad(x_cfg.min_angle_deg)))
           & (np.sign(np.sin(phi)) == np.sign(y)))
    return bool(hit.any())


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
    traffic = [crossing_traffic(recs[sc.recording], sc) for sc in items]
    out = {"scene": scene, "windows": len(items), "pool_recordings": len(recs),
           "with_lead": int(sum(lead)), "with_crossing_traffic": int(sum(traffic))}
    for family in FAMILIES:
        ok, ok_free, ok_traffic, cpu, wall, why, paths = 0, 0, 0, [], [], Counter(), Counter()
        for sc, led, crossed in zip(items, lead, traffic, strict=True):
            rec = recs[sc.recording]
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                aug = make_twin(rec, roadmap, sc, family, seed=0)
                ok += 1
                ok_free += not led
                ok_traffic += crossed
                paths[f"{aug.parameters.get('occluder_path', 'beside')} {aug.occluder_type}"] += 1
            except AugmentationError as err:
                why[err.constraint or "other"] += 1
            cpu.append(1000 * (time.process_time() - c0))
            wall.append(1000 * (time.perf_counter() - t0))
        out[family] = {
            "succeeded": ok, "success_pct": 100.0 * ok / max(1, len(items)),
            "succeeded_no_lead": ok_free, "succeeded_with_crossing_traffic": ok_traffic,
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
        "lead <= 20 m | crossing without a lead | windows where recorded traffic crosses ahead "
        "| crossing there |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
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
        tr = r["with_crossing_traffic"]
        cells += [f"{tr}", f"{x['succeeded_with_crossing_traffic']}/{tr} "
                  f"({100.0 * x['succeeded_with_crossing_traffic'] / max(1, tr):.0f}%)"]
        lines.append(f"| {r['scene']} | {r['windows']} | " + " | ".join(cells) + " |")
    lines += ["", "Recorded traffic crosses ahead: some vehicle of the recording, at any time, "
              "stands where the crossing family puts its occluder at t = 0 (ahead within the "
              "planning window's reach, beside the path, heading across it and away). Crossing "
              "succeeds no more often there than elsewhere, so the lack of such traffic is not "
              "what stops the family; the occluder's way blocked by a recorded vehicle during "
              "the observation (``geometry:occluder_clear``, often the ego's own lead) is.",
              "", "Failure reasons (``AugmentationError.constraint``: ``geometry:<test>`` = the "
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
