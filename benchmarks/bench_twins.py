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


def recorded_shadow(rec, sc) -> tuple[bool, bool]:
    """(a recorded vehicle crosses the ego's view ahead, a pedestrian could hide behind the
    recorded traffic): the first when some vehicle of the recording, present throughout the
    window, meets the ego's forward sight line (``twins.forward_sight_lines``) at some observed
    frame heading across the ego by ``min_angle_deg`` or more, and is off the ego's path in
    the planning window (``twins._track_tests``); the second when, beside such a vehicle, one of
    the crossing family's pedestrian walks (``twins._pedestrians``, waiting, 1.5 s or 0 s
    approach) is hidden from the ego at every observed frame by the recorded boxes (every
    corner's sight line crosses some agent's box, the ego's own excluded). The crossing
    family could use such a vehicle as its occluder and add only the pedestrian."""
    from cobev.geometry import box_corners
    from cobev.scenarios.constructive import segments_hit_box, window_recording
    from cobev.scenarios.twins import (
        DT_S,
        CrossingConfig,
        _pedestrian_tracks,
        _pedestrians,
        _track_tests,
        forward_sight_lines,
    )

    x_cfg = CrossingConfig()
    frames = np.asarray(sc.frames)
    n_obs, F = len(sc.obs_frames), len(frames)
    local = window_recording(rec, int(frames[0]), int(frames[-1]))
    ego = local.index_of(sc.ego_id)
    ego_states = local.track(ego)[1]
    size = (float(local.length[ego]), float(local.width[ego]))
    ids, n_rows = np.unique(local.agent_index, return_counts=True)
    cand = ids[(n_rows == F) & ~local.is_pedestrian[ids] & (ids != ego)]
    if not len(cand):
        return False, False
    occ = np.stack([local.track(int(a))[1] for a in cand])
    hl, hw = 0.5 * local.length[cand], 0.5 * local.width[cand]
    keep, _ = _track_tests(occ, hl, hw, ego_states, size, n_obs, None, x_cfg)
    src, dst = forward_sight_lines(ego_states, n_obs, size[0])
    o = occ[keep, :n_obs]
    meet = segments_hit_box(src[None], dst[None], o[..., :2], o[..., 2], hl[keep, None],
                            hw[keep, None])
    across = np.abs(np.sin(o[..., 2] - ego_states[None, :n_obs, 2])) >= np.sin(
        np.deg2rad(x_cfg.min_angle_deg))
    crossers = keep[(meet & across).any(axis=1)]
    if not len(crossers):
        return False, False
    t = np.arange(-(n_obs - 1), F - n_obs + 1) * DT_S
    reach = float(np.hypot(local.length, local.width).max())
    for pk in _pedestrians(ego_states, n_obs, F - n_obs, size, 1.0, x_cfg).values():
        for approach in x_cfg.approach_s:
            n = len(pk["k"])
            ped = _pedestrian_tracks(pk, np.repeat(occ[crossers[:1]], n, 0), t, n_obs,
                                     np.full(n, approach), np.zeros(n, bool))
            ok = np.ones(n, bool)
            for j in range(n_obs - 1, -1, -1):
                live = np.flatnonzero(ok)
                if not len(live):
                    break
                rows = local.rows_at(int(frames[j]))
                ag, st = local.agent_index[rows], local.state[rows]
                c = box_corners(ped[live, j, :2], ped[live, j, 2], 1.0, 1.0)
                lo = np.minimum(c.reshape(-1, 2).min(0), ego_states[j, :2]) - reach
                hi = np.maximum(c.reshape(-1, 2).max(0), ego_states[j, :2]) + reach
                sel = (ag != ego) & np.all((st[:, :2] >= lo) & (st[:, :2] <= hi), axis=1)
                b = st[sel]
                hit = segments_hit_box(ego_states[j, :2], c[:, :, None], b[:, :2], b[:, 2],
                                       0.5 * local.length[ag[sel]], 0.5 * local.width[ag[sel]])
                ok[live] = hit.any(axis=2).all(axis=1)
            if ok.any():
                return True, True
    return True, False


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
    shadow = [recorded_shadow(recs[sc.recording], sc) for sc in items]
    out = {"scene": scene, "windows": len(items), "pool_recordings": len(recs),
           "with_lead": int(sum(lead)), "with_crossing_traffic": int(sum(traffic)),
           "with_recorded_crosser": int(sum(a for a, _ in shadow)),
           "with_recorded_shadow": int(sum(b for _, b in shadow))}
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
        "| crossing there | windows where a recorded vehicle crosses the view | of those, a "
        "pedestrian hidden by the recorded traffic |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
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
        cells += [f"{r['with_recorded_crosser']}", f"{r['with_recorded_shadow']}"]
        lines.append(f"| {r['scene']} | {r['windows']} | " + " | ".join(cells) + " |")
    lines += ["", "Recorded traffic crosses ahead: some vehicle of the recording, at any time, "
              "stands where the crossing family puts its occluder at t = 0 (ahead within the "
              "planning window's reach, beside the path, heading across it and away). Crossing "
              "succeeds no more often there than elsewhere, so the lack of such traffic is not "
              "what stops the family; the occluder's way blocked by a recorded vehicle during "
              "the observation (``geometry:occluder_clear``, often the ego's own lead) is.",
              "", "A recorded vehicle crosses the view: one present throughout the window meets "
              "the ego's forward sight line at some observed frame heading across it (>= 30 "
              "degrees) and is off the ego's path in the planning window, the vehicle the "
              "crossing family could take from the recording and add only a pedestrian to. A "
              "pedestrian hidden by the recorded traffic: one of the family's pedestrian walks "
              "(waiting, 1.5 s or 0 s approach) is behind some recorded box on every sight line "
              "from the ego at every observed frame (an upper bound: its shadow need not be that "
              "vehicle's). Where that count is near zero, a recorded occluder cannot rescue the "
              "windows the added one fails on.",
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
