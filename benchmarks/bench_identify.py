"""Identify timing: per window, per agent-frame visibility, the whole-release extrapolation, and
process-pool vs Ray scaling (DESIGN.md section 7: <= 20 ms per window; whole INTERACTION release
<= 30 min on 2 cores).

Writes benchmarks/results/identify.{json,md}. Run: python benchmarks/bench_identify.py
(the real roundabout is read in place from ../shared/interaction when present).
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from cobev.config import SimConfig
from cobev.data.root import DataRoot, default_data_root
from cobev.scenarios import MiningConfig, WindowConfig, identify, make_scenarios, mine
from cobev.sensing import seen_during

HERE = Path(__file__).resolve().parent
REAL = HERE.parents[1] / "shared" / "interaction" / "DR-v1_0"
#: Official size of the INTERACTION release (its summary): hours of recordings, vehicles.
RELEASE_HOURS, RELEASE_VEHICLES = 16.5, 40054


def per_window(rec, scs, lazy: bool) -> tuple[float, float]:
    """(mean ms, p95 ms) of identify over the scenarios."""
    for s in scs[:5]:
        identify(rec, s, lazy=lazy)
    times = []
    for s in scs:
        t0 = time.perf_counter()
        identify(rec, s, lazy=lazy)
        times.append(time.perf_counter() - t0)
    t = np.array(times) * 1e3
    return float(t.mean()), float(np.percentile(t, 95))


def agent_frame_us(rec, scs, n: int = 100) -> tuple[float, float]:
    """(us per agent-frame of visibility, mean agents present per frame)."""
    lidar = SimConfig().lidar
    pick = scs[:: max(1, len(scs) // n)][:n]
    t0 = time.perf_counter()
    for s in pick:
        seen_during(rec, s.ego, s.obs_frames, lidar)
    dt = time.perf_counter() - t0
    agents = np.mean([len(rec.boxes_at(int(s.frame0))) for s in pick])
    return dt / (len(pick) * 30) * 1e6, float(agents)


def scene_numbers(root: DataRoot, scene: str) -> dict:
    rec = root.load(scene, root.recordings(scene)[0])
    scs = make_scenarios(rec, WindowConfig(), seed=0)
    lazy_mean, lazy_p95 = per_window(rec, scs, True)
    eager_mean, eager_p95 = per_window(rec, scs[:: max(1, len(scs) // 400)], False)
    us, agents = agent_frame_us(rec, scs)
    duration_s = (rec.frame_range[1] - rec.frame_range[0] + 1) / 10
    vehicles = int((~rec.is_pedestrian).sum())
    return {
        "scene": scene, "duration_s": duration_s, "vehicles": vehicles, "windows": len(scs),
        "windows_per_vehicle": len(scs) / vehicles,
        "egos_per_window_start": len(scs) / max(1, len(set(s.frame0 for s in scs))),
        "mean_supporters": float(np.mean([len(s.comm) for s in scs])),
        "agents_per_frame": agents,
        "identify_ms_mean": lazy_mean, "identify_ms_p95": lazy_p95,
        "identify_eager_ms_mean": eager_mean, "identify_eager_ms_p95": eager_p95,
        "visibility_us_per_agent_frame": us,
    }


def _warm(root_path: str, scene: str) -> None:
    from cobev.scenarios.mining import _load

    time.sleep(0.5)
    _load(str(Path(root_path).resolve()), scene, DataRoot(root_path).recordings(scene)[0])


def scaling(root_path: Path, scene: str, max_windows: int) -> dict:
    """Wall time of mining the same windows (with augmented twins) on 1 and 2 workers."""
    cfg = MiningConfig(augment=True, max_windows=max_windows, chunk=20)
    out: dict = {"scene": scene, "windows": max_windows, "augment": True}
    for engine in ("process", "ray"):
        if engine == "ray":
            try:
                import ray
            except ImportError:
                out["ray"] = "not installed"
                continue
        for workers in (1, 2):
            if engine == "ray":
                t0 = time.perf_counter()
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
                # Warm the workers (process start, imports, recording load) outside the timing,
                # as a long-running cluster would be.
                warm = ray.remote(_warm)
                ray.get([warm.remote(str(root_path), scene) for _ in range(2 * workers)])
                out[f"ray_init_s_{workers}"] = time.perf_counter() - t0
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                mine(root_path, tmp, [scene], cfg, workers=workers, engine=engine,
                     progress=False)
                out[f"{engine}_s_{workers}"] = time.perf_counter() - t0
            if engine == "ray":
                ray.shutdown()
        out[f"{engine}_speedup_2"] = out[f"{engine}_s_1"] / out[f"{engine}_s_2"]
    return out


def main() -> None:
    results: dict = {"machine": f"{platform.processor() or platform.machine()}, "
                                f"{os.cpu_count()} cores, Python {platform.python_version()}",
               "load_average_at_start": list(os.getloadavg())}
    syn = DataRoot(default_data_root())
    scenes = [scene_numbers(syn, s) for s in syn.scenes()]
    if REAL.is_dir():
        scenes.append(scene_numbers(DataRoot(REAL), "DR_DEU_Roundabout_OF"))
    results["scenes"] = scenes
    ref = scenes[-1]  # the real roundabout when present
    wpv = ref["windows_per_vehicle"]
    windows = RELEASE_VEHICLES * wpv
    cores = 2
    results["extrapolation"] = {
        "formula": "T = V * w * t / c, V = vehicles in the release, w = windows per vehicle "
                   "(eligible 4 s windows at 1 s stride, measured on the reference scene), "
                   "t = identify time per window, c = cores",
        "reference_scene": ref["scene"],
        "V": RELEASE_VEHICLES, "w": wpv, "windows": windows, "cores": cores,
        "avg_vehicles_per_window_start": windows / (RELEASE_HOURS * 3600),
        "t_ms_typical": ref["identify_ms_mean"], "t_ms_eager": ref["identify_eager_ms_mean"],
        "minutes_typical": windows * ref["identify_ms_mean"] / 1e3 / cores / 60,
        "minutes_eager": windows * ref["identify_eager_ms_mean"] / 1e3 / cores / 60,
        "minutes_eager_w20": RELEASE_VEHICLES * 20 * ref["identify_eager_ms_mean"] / 1e3 / cores / 60,
    }
    densest(results)
    root_path = REAL if REAL.is_dir() else Path(default_data_root())
    scene = "DR_DEU_Roundabout_OF" if REAL.is_dir() else syn.scenes()[0]
    results["scaling"] = scaling(root_path, scene, 240)
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "identify.json").write_text(json.dumps(results, indent=1))
    (HERE / "results" / "identify.md").write_text(markdown(results))
    print(markdown(results))


def densest(results: dict) -> None:
    """Add the estimate with the slowest scene's eager time (the dense synthetic scenes)."""
    e = results["extrapolation"]
    worst = max(results["scenes"], key=lambda s: s["identify_eager_ms_mean"])
    e["t_ms_eager_densest"] = worst["identify_eager_ms_mean"]
    e["densest_scene"] = worst["scene"]
    e["minutes_eager_densest"] = e["windows"] * worst["identify_eager_ms_mean"] / 1e3 / e["cores"] / 60


def markdown(r: dict) -> str:
    load = ", ".join(f"{v:.1f}" for v in r.get("load_average_at_start", []))
    lines = [f"# Identify benchmark\n\nMachine: {r['machine']} (load average at start: {load}; "
             "other jobs on the machine inflate every time here). Bar: <= 20 ms per window.\n",
             "| scene | windows | agents/frame | identify ms (mean, p95) | eager ms (mean, p95) "
             "| visibility us / agent-frame |", "| --- | --- | --- | --- | --- | --- |"]
    for s in r["scenes"]:
        lines.append(
            f"| {s['scene']} | {s['windows']} | {s['agents_per_frame']:.1f} | "
            f"{s['identify_ms_mean']:.2f}, {s['identify_ms_p95']:.2f} | "
            f"{s['identify_eager_ms_mean']:.2f}, {s['identify_eager_ms_p95']:.2f} | "
            f"{s['visibility_us_per_agent_frame']:.1f} |")
    e = r["extrapolation"]
    lines += [
        "", "'identify' computes visibility only when some candidate collides; 'eager' always casts "
        "the ego's and every supporter's 30 observation scans (the worst case).", "",
        "## Whole INTERACTION release", "", f"{e['formula']}.", "",
        f"V = {e['V']}, w = {e['w']:.2f} (measured on {e['reference_scene']}), so "
        f"{e['windows']:.0f} windows (about {e['avg_vehicles_per_window_start']:.1f} eligible "
        f"vehicles per 1 s window start over 16.5 h); c = {e['cores']}.", "",
        f"- typical (t = {e['t_ms_typical']:.2f} ms): {e['minutes_typical']:.1f} min",
        f"- eager (t = {e['t_ms_eager']:.2f} ms): {e['minutes_eager']:.1f} min",
        f"- eager with a pessimistic w = 20: {e['minutes_eager_w20']:.1f} min (bar: 30 min)",
        f"- eager at the densest scene's cost ({e['densest_scene']}, "
        f"t = {e['t_ms_eager_densest']:.2f} ms): {e['minutes_eager_densest']:.1f} min", "",
        "## Scaling (mining with augmented twins, same windows)", "",
    ]
    s = r["scaling"]
    lines.append(f"{s['windows']} windows of {s['scene']} (+ twins).\n")
    lines.append("| engine | 1 worker s | 2 workers s | speed-up |")
    lines.append("| --- | --- | --- | --- |")
    for eng in ("process", "ray"):
        if f"{eng}_s_1" in s:
            lines.append(f"| {eng} | {s[f'{eng}_s_1']:.2f} | {s[f'{eng}_s_2']:.2f} | "
                         f"{s[f'{eng}_speedup_2']:.2f} |")
    if "ray_init_s_2" in s:
        lines.append(f"\nRay start-up and worker warm-up (not in the times above): "
                     f"{s['ray_init_s_2']:.1f} s. The process pool's times include forking and "
                     "each worker loading the recording; with 1 worker it runs in-process. Tasks are "
                     "independent (one recording chunk each, no shared state), so a cluster scales "
                     "near-linearly with its cores until tasks run out (chunk = windows per task).")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
