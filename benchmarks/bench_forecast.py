"""Forecast inference time per agent on this CPU (bar: <= 15 ms, DESIGN.md section 7).

Run: python benchmarks/bench_forecast.py [--weights assets/forecaster.pt] [--threads 2]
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

from cobev.forecast import ForecastNet, forecast, load_forecaster, num_parameters


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--weights", default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--n", type=int, default=50)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = load_forecaster(args.weights)[0] if args.weights else ForecastNet()
    cfg = model.cfg
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 4, (cfg.num_inputs, *cfg.grid), dtype=np.uint8)
    batch = rng.integers(0, 4, (4, cfg.num_inputs, *cfg.grid), dtype=np.uint8)
    model.eval()
    xt = torch.from_numpy(obs[None])
    with torch.inference_mode():
        net_ms = median_ms(lambda: model(xt), args.n)
    one_ms = median_ms(lambda: forecast(model, obs), args.n)
    four_ms = median_ms(lambda: forecast(model, batch), max(5, args.n // 4))
    mach = (f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
            f"{torch.get_num_threads()} threads; load average before the run {os.getloadavg()[0]:.2f} "
            "(the machine is shared, so a load above 0 slows these numbers)")
    res = {
        "machine": mach, "weights": args.weights or "random init (same cost as trained weights)", "parameters": num_parameters(model),
        "net_forward_ms": net_ms, "forecast_one_agent_ms": one_ms, "forecast_per_agent_batch4_ms": four_ms / 4,
        "bar_ms": 15.0,
    }
    md = [
        "# forecast: inference per agent", "", f"Machine: {mach}", "",
        f"ForecastNet, {num_parameters(model)} parameters, grid {cfg.grid}, inputs t = {cfg.input_frames}, "
        f"horizon {cfg.horizon}. Medians of {args.n} runs.", "",
        "| what | time | bar |", "| --- | --- | --- |",
        f"| net forward, 1 agent | {net_ms:.2f} ms | - |",
        f"| forecast() incl. one-hot, softmax, argmax, 1 agent | {one_ms:.2f} ms | 15 ms ({one_ms / 15:.2f} of bar) |",
        f"| forecast() batch of 4 agents, per agent | {four_ms / 4:.2f} ms | 15 ms |",
    ]
    out = Path(__file__).resolve().parent / "results"
    out.mkdir(exist_ok=True)
    (out / "forecast.json").write_text(json.dumps(res, indent=2))
    (out / "forecast.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
