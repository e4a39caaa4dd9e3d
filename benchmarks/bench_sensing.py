"""Benchmark CoBEV-Sim: raster + scan and visibility-only, per agent-frame.

Side by side in one run, on (a) a busy synthetic scene (40+ agents) and (b) the busiest frame
of the real INTERACTION roundabout recording DR_DEU_Roundabout_OF/000:

- ours: ``cobev.sensing`` (fast exact interval + slab caster, depth-buffer raster).
- brute force: ``cast_scan_bruteforce`` (every ray against every box edge) and
  ``raster_bruteforce`` (every cell centre against every edge) -- the test oracles.
- Open3D ``RaycastingScene`` (Embree): boxes extruded to 3D triangle meshes, horizontal rays at
  the same ray count; for the raster peer it also casts the ``shadow_bins`` depth-buffer rays
  and the same numpy classification is applied. Its hit distances are checked against ours.

Writes benchmarks/results/sensing.json and sensing.md. Run: ``python benchmarks/bench_sensing.py``.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from cobev.classes import BevClass
from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.geometry import box_corners
from cobev.sensing import (
    cast_scan,
    cast_scan_bruteforce,
    observe,
    raster_bruteforce,
    visibility,
)
from cobev.sensing.raster import cell_geometry, rasterise_boxes

ROUNDABOUT = Path(__file__).resolve().parents[1].parent / "shared/interaction/DR-v1_0"
OUT = Path(__file__).resolve().parent / "results"
BARS = {"raster_scan_ms": 0.5, "visibility_us": 50.0}


# ---------------------------------------------------------------- scenes
def busy_scene(seed: int = 0) -> tuple[Recording, int, str]:
    """The busiest frame (most agents present) over the synthetic presets, 120 s each."""
    from cobev.data.synthetic import SCENES, generate_scene

    best = None
    for name in SCENES:
        rec, _ = generate_scene(name, seed, 120.0)
        counts = np.bincount(rec.frame_ids)
        f = int(np.argmax(counts))
        if best is None or counts[f] > best[2]:
            best = (rec, f, int(counts[f]), name)
    rec, frame, count, name = best
    return rec, frame, f"{name}/000 (synthetic, seed {seed}), busiest frame {frame}"


def roundabout() -> tuple[Recording, int, str]:
    try:
        from cobev.data.root import DataRoot

        rec = DataRoot(ROUNDABOUT).load("DR_DEU_Roundabout_OF", "000", check_map=False)
        how = "cobev.data.root.DataRoot"
    except ImportError:
        import pandas as pd

        df = pd.read_csv(
            ROUNDABOUT / "recorded_trackfiles/DR_DEU_Roundabout_OF/vehicle_tracks_000.csv"
        )
        ids = sorted(df.track_id.unique())
        first = df.groupby("track_id").first()
        rec = Recording.from_rows(
            "DR_DEU_Roundabout_OF",
            "000",
            np.array(ids).astype(str),
            first.agent_type.values,
            first.length.values,
            first.width.values,
            np.zeros(len(ids), bool),
            df.frame_id.values,
            df.track_id.map({t: i for i, t in enumerate(ids)}).values,
            df[["x", "y", "psi_rad", "vx", "vy"]].values,
        )
        how = "pandas"
    counts = np.bincount(rec.frame_ids)
    f = int(np.argmax(counts))
    return rec, f, f"DR_DEU_Roundabout_OF/000 via {how}, busiest frame {f}"


# ---------------------------------------------------------------- Open3D peer
def open3d_scene(boxes):
    """One triangle mesh of all boxes (z in [-1, 1]), re-centred on the boxes' mean so that
    Embree's float32 keeps millimetres (world values are near 1000 m)."""
    import open3d as o3d

    centre = boxes.xy.mean(axis=0)
    corners = box_corners(boxes.xy - centre, boxes.yaw, boxes.length, boxes.width)  # (K, 4, 2)
    k = len(boxes)
    v = np.concatenate([np.dstack([corners, np.full((k, 4, 1), z)]) for z in (-1.0, 1.0)], axis=1)
    # Shape: (12, 3) triangles of one box: bottom 0-3, top 4-7.
    tri = np.array(
        [
            [0, 2, 1],
            [0, 3, 2],
            [4, 5, 6],
            [4, 6, 7],
            [0, 1, 5],
            [0, 5, 4],
            [1, 2, 6],
            [1, 6, 5],
            [2, 3, 7],
            [2, 7, 6],
            [3, 0, 4],
            [3, 4, 7],
        ]
    )
    faces = (tri[None] + 8 * np.arange(k)[:, None, None]).reshape(-1, 3)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(v.reshape(-1, 3).astype(np.float32)),
        o3d.core.Tensor(faces.astype(np.uint32)),
    )
    return scene


def open3d_cast(scene, boxes, sensors, num: int, offset: float, range_m: float):
    """Cast ``num`` rays per sensor row (index into boxes), each starting just outside the
    sensor's own box (Embree reports only the first hit; the own box would hide the scene).

    Returns (S, num) ranges (inf = none within range) and (S, num) box row (-1 = none).
    """
    import open3d as o3d

    poses = boxes.poses()[sensors]
    ang = poses[:, 2:3] + (np.arange(num) + offset) * (2 * np.pi / num)  # Shape: (S, num)
    rel = ang - poses[:, 2:3]
    hl, hw = 0.5 * boxes.length[sensors, None], 0.5 * boxes.width[sensors, None]
    with np.errstate(divide="ignore"):
        t0 = np.minimum(hl / np.abs(np.cos(rel)), hw / np.abs(np.sin(rel))) + 1e-3
    d = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=-1)
    o = np.concatenate(
        [
            poses[:, None, :2] - boxes.xy.mean(axis=0) + t0[..., None] * d[..., :2],
            np.zeros(ang.shape + (1,)),
        ],
        axis=-1,
    )
    rays = o3d.core.Tensor(np.concatenate([o, d], axis=-1).reshape(-1, 6).astype(np.float32))
    ans = scene.cast_rays(rays)
    t = ans["t_hit"].numpy().reshape(ang.shape).astype(np.float64) + t0
    prim = ans["primitive_ids"].numpy().reshape(ang.shape).astype(np.int64)
    hit = np.isfinite(t) & (t <= range_m)
    return np.where(hit, t, np.inf), np.where(hit, prim // 12, -1)


# ---------------------------------------------------------------- timing
def timed(fn, reps: int) -> float:
    """Median wall time of ``fn()`` over ``reps`` runs (after one warm-up), seconds."""
    fn()
    out = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return float(np.median(out))


def bench_scene(rec: Recording, frame: int, label: str, cfg: SimConfig, reps: int) -> dict:
    lidar, grid = cfg.lidar, cfg.grid
    boxes = rec.boxes_at(frame)
    agents = boxes.agent_index
    s = len(agents)
    rows = np.arange(s)
    res: dict = {"scene": label, "agents_in_frame": s}

    def ours_raster():
        for a in agents:
            observe(rec, int(a), frame, cfg)

    def ours_scan():
        for i, a in enumerate(agents):
            cast_scan(boxes, boxes.poses()[i], lidar, int(a))

    res["ours_raster_scan_ms"] = timed(ours_raster, reps) / s * 1e3
    res["ours_scan_only_us"] = timed(ours_scan, reps) / s * 1e6
    res["ours_visibility_us"] = timed(lambda: visibility(rec, agents, frame, lidar), reps) / s * 1e6

    def brute_scan():
        for i, a in enumerate(agents):
            cast_scan_bruteforce(boxes, boxes.poses()[i], lidar, int(a)).visible()

    sub = agents[: min(s, 4)]

    def brute_raster():
        for i, a in enumerate(sub):
            cast_scan_bruteforce(boxes, boxes.poses()[i], lidar, int(a))
            raster_bruteforce(boxes, boxes.poses()[i], cfg, int(a))

    res["brute_visibility_us"] = timed(brute_scan, max(1, reps // 4)) / s * 1e6
    res["brute_raster_scan_ms"] = timed(brute_raster, 1) / len(sub) * 1e3

    try:
        import open3d as o3d

        res["open3d_version"] = o3d.__version__

        def o3d_vis():
            scene = open3d_scene(boxes)
            _, hit = open3d_cast(scene, boxes, rows, lidar.num_rays, 0.0, lidar.range_m)
            return [np.unique(agents[h[h >= 0]]) for h in hit]

        def o3d_raster():
            scene = open3d_scene(boxes)
            _, hit = open3d_cast(scene, boxes, rows, lidar.num_rays, 0.0, lidar.range_m)
            depth, _ = open3d_cast(scene, boxes, rows, lidar.shadow_bins, 0.5, lidar.range_m)
            geom = cell_geometry(grid, np.zeros(3), lidar.shadow_bins, lidar.range_m)
            for i in range(s):
                cls = np.where(
                    geom.range_m > depth[i][geom.bin], np.uint8(BevClass.SHADOW), geom.base
                )
                drawn = np.isin(np.arange(s), hit[i][hit[i] >= 0])
                rasterise_boxes(
                    cls,
                    grid,
                    boxes.poses()[drawn],
                    boxes.length[drawn],
                    boxes.width[drawn],
                    boxes.poses()[i],
                )

        res["open3d_visibility_us"] = timed(o3d_vis, reps) / s * 1e6
        res["open3d_raster_scan_ms"] = timed(o3d_raster, reps) / s * 1e3
        res["agreement_open3d"] = agreement_open3d(rec, frame, boxes, rows, cfg)
    except ImportError:
        res["open3d_version"] = None
    res["agreement_bruteforce"] = agreement_brute(boxes, cfg)
    for peer in ("brute", "open3d"):
        for key, unit in (("raster_scan", "ms"), ("visibility", "us")):
            if f"{peer}_{key}_{unit}" in res:
                res[f"ratio_{key}_{peer}_over_ours"] = (
                    res[f"{peer}_{key}_{unit}"] / res[f"ours_{key}_{unit}"]
                )
    res["bar_raster_scan_met"] = res["ours_raster_scan_ms"] <= BARS["raster_scan_ms"]
    res["bar_visibility_met"] = res["ours_visibility_us"] <= BARS["visibility_us"]
    return res


def agreement_open3d(rec, frame, boxes, rows, cfg) -> dict:
    """Compare Open3D's first hits with ours ray for ray (Embree works in float32)."""
    scene = open3d_scene(boxes)
    t3, h3 = open3d_cast(scene, boxes, rows, cfg.lidar.num_rays, 0.0, cfg.lidar.range_m)
    both = same = total = 0
    err = 0.0
    for i, a in enumerate(boxes.agent_index):
        ours = cast_scan(boxes, boxes.poses()[i], cfg.lidar, int(a))
        theirs = np.where(h3[i] >= 0, boxes.agent_index[np.maximum(h3[i], 0)], -1)
        total += len(theirs)
        same += int(np.sum(theirs == ours.hit_index))
        m = (theirs == ours.hit_index) & (theirs >= 0)
        both += int(m.sum())
        if m.any():
            err = max(err, float(np.max(np.abs(t3[i][m] - ours.ranges_m[m]))))
    return {"rays": total, "same_hit_index": same, "hit_by_both": both, "max_abs_range_diff_m": err}


def agreement_brute(boxes, cfg) -> dict:
    same = total = 0
    err = 0.0
    for i, a in enumerate(boxes.agent_index):
        f = cast_scan(boxes, boxes.poses()[i], cfg.lidar, int(a))
        b = cast_scan_bruteforce(boxes, boxes.poses()[i], cfg.lidar, int(a))
        total += len(f.hit_index)
        same += int(np.sum(f.hit_index == b.hit_index))
        m = np.isfinite(b.ranges_m) & (f.hit_index == b.hit_index)
        if m.any():
            err = max(err, float(np.max(np.abs(f.ranges_m[m] - b.ranges_m[m]))))
    return {"rays": total, "same_hit_index": same, "max_abs_range_diff_m": err}


# ---------------------------------------------------------------- report
def machine() -> dict:
    import numpy

    return {
        "platform": platform.platform(),
        "processor": platform.processor() or "unknown",
        "python": sys.version.split()[0],
        "cpu_count": os.cpu_count(),
        "numpy": numpy.__version__,
        "load_average_1min_at_start": os.getloadavg()[0],
    }


def markdown(out: dict) -> str:
    m = out["machine"]
    lines = [
        "# CoBEV-Sim sensing benchmark",
        "",
        f"Machine: `{m['platform']}`, {m['cpu_count']} CPUs, Python {m['python']}, "
        f"numpy {m['numpy']}, 1-min load average {m['load_average_1min_at_start']:.2f} at start "
        "(a second process on the 2 cores roughly doubles every figure, ratios stay). "
        "Produced by `python benchmarks/bench_sensing.py`.",
        f"Config: {out['config']}. Times are medians of repeated runs, per agent-frame "
        "(every agent in the frame is a sensor once). Open3D/Embree uses all cores.",
        "",
        "| scene | agents | what | ours | brute-force numpy | Open3D (Embree) | bar | met |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in out["scenes"]:
        o3v = r.get("open3d_visibility_us")
        o3r = r.get("open3d_raster_scan_ms")
        lines.append(
            f"| {r['scene']} | {r['agents_in_frame']} | raster + scan | "
            f"{r['ours_raster_scan_ms']:.3f} ms | {r['brute_raster_scan_ms']:.1f} ms "
            f"(x{r['ratio_raster_scan_brute_over_ours']:.0f}) | "
            + (f"{o3r:.3f} ms (x{r['ratio_raster_scan_open3d_over_ours']:.2f})" if o3r else "-")
            + f" | <= 0.5 ms | {'yes' if r['bar_raster_scan_met'] else 'NO'} |"
        )
        lines.append(
            f"| | | visibility only | {r['ours_visibility_us']:.1f} us | "
            f"{r['brute_visibility_us']:.0f} us (x{r['ratio_visibility_brute_over_ours']:.0f}) | "
            + (f"{o3v:.1f} us (x{r['ratio_visibility_open3d_over_ours']:.2f})" if o3v else "-")
            + f" | <= 50 us | {'yes' if r['bar_visibility_met'] else 'NO'} |"
        )
        lines.append(f"| | | scan only | {r['ours_scan_only_us']:.1f} us | | | | |")
    lines += ["", "Ratios are peer time / our time (x > 1: we are faster).", "", "Agreement:", ""]
    for r in out["scenes"]:
        b = r["agreement_bruteforce"]
        lines.append(
            f"- {r['scene']}: brute force {b['same_hit_index']}/{b['rays']} rays same "
            f"hit, max range diff {b['max_abs_range_diff_m']:.2e} m."
        )
        if "agreement_open3d" in r:
            a = r["agreement_open3d"]
            lines.append(
                f"  Open3D {a['same_hit_index']}/{a['rays']} rays same hit, max range "
                f"diff {a['max_abs_range_diff_m']:.2e} m over {a['hit_by_both']} rays "
                "hit by both (float32)."
            )
    return "\n".join(lines) + "\n"


def main() -> int:
    cfg = SimConfig()
    reps = int(os.environ.get("BENCH_REPS", "15"))
    host = machine()
    scenes = []
    for rec, frame, label in (busy_scene(), roundabout()):
        print(f"benchmarking {label} ...", flush=True)
        scenes.append(bench_scene(rec, frame, label, cfg, reps))
        print(json.dumps(scenes[-1], indent=1), flush=True)
    out = {
        "machine": host,
        "bars": BARS,
        "scenes": scenes,
        "config": f"{cfg.lidar.num_rays} rays, {cfg.lidar.range_m} m, {cfg.lidar.shadow_bins} "
        f"shadow bins, grid {cfg.grid.size} at {cfg.grid.resolution_m} m",
    }
    OUT.mkdir(parents=True, exist_ok=True)
    for name, text in (("sensing.json", json.dumps(out, indent=2)), ("sensing.md", markdown(out))):
        tmp = OUT / (name + ".tmp")
        tmp.write_text(text)
        tmp.replace(OUT / name)
    print(markdown(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
