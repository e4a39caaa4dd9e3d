"""Held-out metrics of a forecaster beside trivial baselines (the model card's numbers).

Baselines, so that a pixel accuracy means something (EMPTY and OUT_OF_RANGE dominate the grid):

- ``persist``: every future step is the last observation (t = 0) copied;
- ``persist_static``: the same with OCCUPIED cells turned EMPTY (nothing moves in, nothing
  stays: a lower bound on what OCCUPIED IoU is worth).

Run as ``python -m cobev.forecast.heldout --out FILE.json [--weights W] [--data ROOT ...]``:
without ``--data`` it scores the built-in synthetic root (seed 0, never trained on); each
``--data`` root is scored too (evaluation only, nothing is trained).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from cobev.classes import NUM_CLASSES, BevClass
from cobev.forecast.dataset import ForecastSamples
from cobev.forecast.metrics import SegMetrics, confusion
from cobev.forecast.model import ForecastNet

BASELINES = ("persist", "persist_static")


def baseline_prediction(name: str, x: np.ndarray, horizon: int) -> np.ndarray:
    """(B, F, H, W) inputs -> (B, T, H, W) uint8 prediction of baseline ``name``."""
    last = np.asarray(x)[:, -1]
    if name == "persist_static":
        last = np.where(last == BevClass.OCCUPIED, np.uint8(BevClass.EMPTY), last).astype(np.uint8)
    elif name != "persist":
        raise KeyError(f"unknown baseline {name!r}; choose one of {BASELINES}")
    return np.repeat(last[:, None], horizon, axis=1)


def confusions(model: ForecastNet | None, samples: ForecastSamples, batch_size: int = 16) -> dict:
    """{"model" (when given), *BASELINES: (T, C, C) per-step confusion matrices}."""
    t = samples.y.shape[1]
    out = {k: np.zeros((t, NUM_CLASSES, NUM_CLASSES), np.int64)
           for k in ((("model",) if model is not None else ()) + BASELINES)}
    if model is not None:
        model.eval()
    for i in range(0, len(samples), batch_size):
        x, y = samples.x[i : i + batch_size], samples.y[i : i + batch_size]
        preds = {b: baseline_prediction(b, x, t) for b in BASELINES}
        if model is not None:
            with torch.inference_mode():
                logits = model(torch.from_numpy(np.ascontiguousarray(x)))
            preds["model"] = logits.permute(0, 1, 3, 4, 2).argmax(-1).numpy()
        for k, p in preds.items():
            for s in range(t):
                out[k][s] += confusion(p[:, s], y[:, s])
    return out


def report(cms: dict) -> dict:
    """Metrics over all steps, and at the last step, for each predictor."""
    res = {}
    for k, cm in cms.items():
        res[k] = {"all_steps": SegMetrics.from_confusion(cm.sum(0)).as_dict(),
                  "last_step": SegMetrics.from_confusion(cm[-1]).as_dict()}
    some = next(iter(cms.values())).sum(axis=(0, 2)).astype(np.float64)
    res["class_share"] = {c.name.lower(): float(some[c] / some.sum()) for c in BevClass}
    return res


def _samples(root, scenarios_per_recording: int, cfg, seed: int) -> ForecastSamples:
    from cobev.forecast.build import BuildConfig, root_recordings, samples_from_recordings

    return samples_from_recordings(
        root_recordings(root), cfg, BuildConfig(scenarios_per_recording=scenarios_per_recording, seed=seed)
    )


def main(argv: list[str] | None = None) -> int:
    from cobev.data.root import DataRoot, default_data_root
    from cobev.forecast.io import load_forecaster

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", type=Path, default=None)
    p.add_argument("--data", type=Path, action="append", default=None,
                   help="extra data roots to score (evaluation only)")
    p.add_argument("--samples", type=Path, action="append", default=None,
                   help="NAME=FILE.npz cached samples to score as well (e.g. the training run's val split)")
    p.add_argument("--scenarios-per-recording", type=int, default=60)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    torch.set_num_threads(2)
    model, cfg = load_forecaster(args.weights)
    sets: dict[str, ForecastSamples] = {}
    for spec in args.samples or []:
        name, _, path = str(spec).partition("=")
        sets[name] = ForecastSamples.load(path)
    roots = [("synthetic_seed0", default_data_root())] + [(str(d), d) for d in args.data or []]
    out = {"weights": str(args.weights or "default"), "sets": {}}
    for name, path in roots:
        t0 = time.perf_counter()
        sets[name] = _samples(DataRoot(path), args.scenarios_per_recording, cfg, args.seed)
        print(f"{name}: {len(sets[name])} samples built in {time.perf_counter() - t0:.0f} s", flush=True)
    for name, s in sets.items():
        out["sets"][name] = {"num_samples": len(s), **report(confusions(model, s))}
        m = out["sets"][name]
        print(f"{name}: model pixel acc {m['model']['all_steps']['pixel_accuracy']:.4f}, "
              f"persist {m['persist']['all_steps']['pixel_accuracy']:.4f}", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
