"""Augmentation per eligible window: the constructive generator beside the rejection sampler it
replaced (``cobev.scenarios.adversary.sample_augmentation``), on the built-in synthetic scenes and
on the real OF roundabout when ../shared is present. Eligible: the ego drives >= 2 m/s and has at
least one supporter. Writes benchmarks/results/augment.{json,md}.

Usage: ``python benchmarks/bench_augment.py [--windows N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from cobev.data import DataRoot, default_data_root
from cobev.scenarios.adversary import sample_augmentation
from cobev.scenarios.augment import AugmentationError
from cobev.scenarios.constructive import construct_augmentation, twin_seed
from cobev.scenarios.windows import WindowConfig, make_scenarios

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared" / "interaction" / "DR-v1_0"


def _eligible(rec, n, seed=0):
    scs = make_scenarios(rec, WindowConfig(stride_frames=10), seed=seed)
    order = np.random.default_rng(seed).permutation(len(scs))
    out = [scs[i] for i in order
           if scs[i].comm and np.hypot(*rec.state_at(scs[i].ego, scs[i].frame0)[3:5]) >= 2.0]
    return out[:n]


def _run(fn, items):
    """Success and time per window: wall clock and this process's CPU time (the CPU figure is
    the one to read on a shared, loaded machine)."""
    ok, wall, cpu = 0, [], []
    for sc in items:
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            fn(sc)
            ok += 1
        except AugmentationError:
            pass
        wall.append(1000 * (time.perf_counter() - t0))
        cpu.append(1000 * (time.process_time() - c0))
    return {"windows": len(items), "succeeded": ok, "success_pct": 100.0 * ok / max(1, len(items)),
            "median_ms": float(np.median(wall)), "mean_ms": float(np.mean(wall)),
            "cpu_median_ms": float(np.median(cpu)), "cpu_mean_ms": float(np.mean(cpu))}


def _seed(sc) -> int:
    return twin_seed(0, sc.scene, sc.recording, int(sc.frame0), sc.ego_id)


def _both(rec, rm, items):
    """(constructive, sampler) results on the same windows with the same twin seeds."""
    con = _run(lambda sc: construct_augmentation(rec, rm, sc, "ego", _seed(sc)), items)
    sam = _run(lambda sc: sample_augmentation(rec, rm, sc.ego_id, sc.frame0, _seed(sc)), items)
    return con, sam


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--windows", type=int, default=30, help="eligible windows per scene")
    args = ap.parse_args()
    sources = [(DataRoot(default_data_root()), s) for s in ("SYN_Intersection", "SYN_Roundabout",
                                                            "SYN_Merge")]
    if SHARED.is_dir():
        real = DataRoot(SHARED)
        sources += [(real, s) for s in real.scenes()]
    res = {"load_1min": os.getloadavg()[0], "scenes": {}}
    for root, scene in sources:
        rec, rm = root.load(scene, root.recordings(scene)[0]), root.map(scene)
        con, sam = _both(rec, rm, _eligible(rec, args.windows))
        res["scenes"][scene] = {"constructive": con, "sampler": sam,
                                "speedup": sam["cpu_mean_ms"] / con["cpu_mean_ms"]}
        print(scene, json.dumps(res["scenes"][scene]), flush=True)
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    (out / "augment.json").write_text(json.dumps(res, indent=2))
    lines = [f"# Augmentation per eligible window (1-min load {res['load_1min']:.1f})", "",
             "Per eligible window (ego >= 2 m/s with a supporter): success, then median CPU ms "
             "(wall ms).", "",
             "| scene | constructive | rejection sampler | mean CPU speed-up |",
             "| --- | --- | --- | --- |"]
    for s, r in res["scenes"].items():
        c, m = r["constructive"], r["sampler"]
        lines.append(f"| {s} | {c['succeeded']}/{c['windows']} ({c['success_pct']:.0f}%), "
                     f"{c['cpu_median_ms']:.1f} ({c['median_ms']:.1f}) | {m['succeeded']}/"
                     f"{m['windows']} ({m['success_pct']:.0f}%), {m['cpu_median_ms']:.1f} "
                     f"({m['median_ms']:.1f}) | x{r['speedup']:.1f} |")
    (out / "augment.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
