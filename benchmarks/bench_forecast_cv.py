"""Constant-velocity forecaster time per agent on real inputs (bar: <= 15 ms, DESIGN.md 7).

Inputs are real observation windows (the CNN's input frames) of agents in scenarios of the
built-in synthetic root and of a real INTERACTION recording read in place; the CNN's
``forecast`` on the same inputs is the peer measured in the same run.

Run: python benchmarks/bench_forecast_cv.py [--data ../shared/interaction/DR-v1_0]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import numpy as np
import torch
from _timing import median_ms  # benchmarks/ is on sys.path when run as a script

from cobev.forecast import CV_VARIANTS, ForecastConfig, cv_forecast, forecast, load_forecaster

HERE = Path(__file__).resolve().parent
DEFAULT_REAL = HERE.parents[1] / "shared" / "interaction" / "DR-v1_0"


def _inputs(root, scene: str, cfg: ForecastConfig, n: int) -> np.ndarray:
    from cobev.data.root import DataRoot
    from cobev.forecast.build import BuildConfig, samples_from_recordings

    r = DataRoot(root)
    rec = r.load(scene, r.recordings(scene)[0])
    s = samples_from_recordings([rec], cfg, BuildConfig(scenarios_per_recording=n), progress=False)
    return s.x


def main() -> None:
    from cobev.data.root import default_data_root

    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=DEFAULT_REAL)
    ap.add_argument("--scene", default="DR_USA_Intersection_MA")
    ap.add_argument("--n", type=int, default=20, help="scenarios per set")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model, cfg = load_forecaster(None)
    offsets = np.asarray(cfg.input_frames)
    sets = {"synthetic SYN_Intersection": _inputs(default_data_root(), "SYN_Intersection", cfg, args.n)}
    if args.data.is_dir():
        sets[f"real {args.scene}"] = _inputs(args.data, args.scene, cfg, args.n)
    mach = (f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, 1 thread; "
            f"load average before the run {os.getloadavg()[0]:.2f}")
    res: dict = {"machine": mach, "bar_ms": 15.0, "sets": {}}
    md = ["# forecast_cv: constant-velocity forecaster per agent", "", f"Machine: {mach}", "",
          "Per agent: median over the set's agents of one `cv_forecast` call (blobs, matching, "
          "10 steps of occupancy and shadow casting, one-hot P), beside the shipped CNN's "
          "`forecast()` on the same input, 1 thread.", "",
          "| inputs | agents | cv | ctrv | CNN (peer) | cv / CNN | bar |",
          "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, x in sets.items():
        per = {}
        for v, vcfg in CV_VARIANTS.items():
            per[v] = float(np.median([
                median_ms(lambda o=o, c=vcfg: cv_forecast(o[None], offsets, cfg.horizon, 0.5, c), 3, 1)
                for o in x]))
        per["cnn"] = float(np.median([median_ms(lambda o=o: forecast(model, o), 3, 1) for o in x]))
        res["sets"][name] = {"agents": len(x), **{f"{k}_ms": v for k, v in per.items()}}
        md.append(f"| {name} | {len(x)} | {per['cv']:.2f} ms | {per['ctrv']:.2f} ms | "
                  f"{per['cnn']:.2f} ms | x{per['cv'] / per['cnn']:.2f} | 15 ms |")
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    (out / "forecast_cv.json").write_text(json.dumps(res, indent=2))
    (out / "forecast_cv.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
