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

from cobev.forecast import ForecastConfig, ForecastNet, forecast, load_forecaster, num_parameters
from cobev.forecast.prior import prior_masks


def _inputs(cfg) -> np.ndarray:
    from cobev.config import SimConfig
    from cobev.data.synthetic import generate_scene
    from cobev.forecast.dataset import scenario_samples
    from cobev.scenarios.windows import WindowConfig, make_scenarios

    rec, _ = generate_scene("SYN_Intersection", seed=1000, duration_s=30.0)
    scen = make_scenarios(rec, WindowConfig(stride_frames=40), seed=0)[:6]
    return scenario_samples(rec, scen, cfg, SimConfig(), 0, target="observation").x


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--weights", default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--n", type=int, default=50)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = load_forecaster(args.weights)[0] if args.weights else ForecastNet(ForecastConfig(prior="ctrv"))
    cfg = model.cfg
    # Real rasters (the motion prior's cost depends on how many agents are in view): the ego
    # and communicators of scenarios of a synthetic training-seed scene.
    samples = _inputs(cfg)
    obs = samples[0]
    batch = samples[:4]
    model.eval()
    xt = torch.from_numpy(obs[None])
    prior = torch.from_numpy(prior_masks(obs[None], cfg)) if cfg.prior != "none" else None
    with torch.inference_mode():
        net_ms = median_ms(lambda: model(xt, prior), args.n)
    prior_ms = median_ms(lambda: prior_masks(obs[None], cfg), args.n) if cfg.prior != "none" else 0.0
    one_ms = median_ms(lambda: forecast(model, obs), args.n)
    four_ms = median_ms(lambda: forecast(model, batch), max(5, args.n // 4))
    every_ms = [median_ms(lambda o=o: forecast(model, o), 5) for o in samples]
    mach = (f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
            f"{torch.get_num_threads()} threads; load average before the run {os.getloadavg()[0]:.2f} "
            "(the machine is shared, so a load above 0 slows these numbers)")
    res = {
        "machine": mach, "weights": args.weights or "random init (same cost as trained weights)", "parameters": num_parameters(model),
        "prior": cfg.prior, "net_forward_ms": net_ms, "prior_ms": prior_ms,
        "forecast_one_agent_ms": one_ms, "forecast_per_agent_batch4_ms": four_ms / 4,
        "forecast_over_agents_ms": {"n": len(every_ms), "median": float(np.median(every_ms)),
                                    "max": float(np.max(every_ms))},
        "bar_ms": 15.0,
    }
    md = [
        "# forecast: inference per agent", "", f"Machine: {mach}", "",
        f"ForecastNet, {num_parameters(model)} parameters, grid {cfg.grid}, inputs t = {cfg.input_frames}, "
        f"horizon {cfg.horizon}, motion prior {cfg.prior}. Inputs: real rasters of {len(samples)} "
        "agents (ego and communicators of SYN_Intersection seed 1000 scenarios). Medians of "
        f"{args.n} runs.", "",
        "| what | time | bar |", "| --- | --- | --- |",
        f"| net forward, 1 agent (prior given) | {net_ms:.2f} ms | - |",
        f"| motion prior (ctrv), 1 agent | {prior_ms:.2f} ms | - |",
        f"| forecast() incl. prior, one-hot, softmax, argmax, 1 agent | {one_ms:.2f} ms | 15 ms ({one_ms / 15:.2f} of bar) |",
        f"| forecast() batch of 4 agents, per agent | {four_ms / 4:.2f} ms | 15 ms |",
        f"| forecast(), 1 agent, median / max over the {len(every_ms)} agents | "
        f"{np.median(every_ms):.2f} / {np.max(every_ms):.2f} ms | 15 ms |",
    ]
    out = Path(__file__).resolve().parent / "results"
    out.mkdir(exist_ok=True)
    (out / "forecast.json").write_text(json.dumps(res, indent=2))
    (out / "forecast.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
