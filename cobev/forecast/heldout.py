"""Held-out metrics of forecasters beside non-learned baselines (the model card's numbers).

Predictors, so that a pixel accuracy or an IoU means something (EMPTY and OUT_OF_RANGE
dominate the grid):

- ``persist``: every future step is the last observation (t = 0) copied;
- ``persist_static``: the same with OCCUPIED cells turned EMPTY (nothing moves in, nothing
  stays: a lower bound on what OCCUPIED IoU is worth);
- ``cv`` / ``ctrv``: constant-velocity (and constant-turn-rate) extrapolation of the agent's
  own frames (``cobev.forecast.cv``);
- ``cnn``: the forecaster given by ``--weights`` (default: the shipped synthetic-only one);
  ``cnn_lolo``: per location, the weights in ``--lolo-weights DIR/<location>/forecaster.pt``,
  trained with that location left out (``cobev train --holdout-scene``).

Run as ``python -m cobev.forecast.heldout --out FILE.json [--weights W] [--data ROOT ...]
[--by-location] [--lolo-weights DIR]``: without ``--data`` it scores the built-in synthetic
root (seed 0, never trained on); each ``--data`` root is scored too (evaluation only, nothing
is trained), with ``--by-location`` one set per scene plus the pool of them, and a table of
OCCUPIED IoU at the 1 s step and over all steps is printed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from cobev.classes import NUM_CLASSES, BevClass
from cobev.forecast.cv import CV_VARIANTS, cv_forecast
from cobev.forecast.dataset import ForecastSamples
from cobev.forecast.metrics import SegMetrics, confusion, occupied_iou
from cobev.forecast.model import ForecastConfig, ForecastNet

BASELINES = ("persist", "persist_static")
#: Every non-learned predictor ``predict`` knows.
PREDICTORS = BASELINES + tuple(CV_VARIANTS)
#: The forecast step that is 1 s ahead at 10 Hz (index into the T axis).
STEP_1S = 9


def baseline_prediction(name: str, x: np.ndarray, horizon: int) -> np.ndarray:
    """(B, F, H, W) inputs -> (B, T, H, W) uint8 prediction of baseline ``name``."""
    last = np.asarray(x)[:, -1]
    if name == "persist_static":
        last = np.where(last == BevClass.OCCUPIED, np.uint8(BevClass.EMPTY), last).astype(np.uint8)
    elif name != "persist":
        raise KeyError(f"unknown baseline {name!r}; choose one of {BASELINES}")
    return np.repeat(last[:, None], horizon, axis=1)


def predict(name: str, x: np.ndarray, horizon: int, frame_offsets, resolution_m: float = 0.5
            ) -> np.ndarray:
    """(B, F, H, W) inputs at ``frame_offsets`` -> (B, T, H, W) uint8 masks of a predictor."""
    if name in CV_VARIANTS:
        fcs = cv_forecast(np.asarray(x), np.asarray(frame_offsets), horizon, resolution_m,
                          CV_VARIANTS[name])
        return np.stack([f.M for f in fcs])
    if name not in BASELINES:
        raise KeyError(f"unknown predictor {name!r}; choose one of {PREDICTORS}")
    return baseline_prediction(name, x, horizon)


def confusions(
    models: ForecastNet | dict[str, ForecastNet] | None, samples: ForecastSamples,
    batch_size: int = 16, predictors: tuple[str, ...] = BASELINES, frame_offsets=None,
    resolution_m: float = 0.5,
) -> dict:
    """{name: (T, C, C) per-step confusion matrices} for each predictor and model.

    Args:
        models: a net (scored as ``"cnn"``), several by name, or None.
        samples: inputs and targets.
        predictors: non-learned predictors to score (``PREDICTORS``).
        frame_offsets: (F,) frame of each input (needed by ``cv`` / ``ctrv``); default the
            first model's ``input_frames``.
        resolution_m: metres per cell (``cv`` / ``ctrv``).
    """
    if isinstance(models, ForecastNet):
        models = {"cnn": models}
    models = models or {}
    if frame_offsets is None and models:
        frame_offsets = next(iter(models.values())).cfg.input_frames
    t = samples.y.shape[1]
    out = {k: np.zeros((t, NUM_CLASSES, NUM_CLASSES), np.int64) for k in (*predictors, *models)}
    for m in models.values():
        m.eval()
    for i in range(0, len(samples), batch_size):
        x, y = samples.x[i : i + batch_size], samples.y[i : i + batch_size]
        preds = {b: predict(b, x, t, frame_offsets, resolution_m) for b in predictors}
        for name, m in models.items():
            with torch.inference_mode():
                logits = m(torch.from_numpy(np.ascontiguousarray(x)))
            preds[name] = logits.permute(0, 1, 3, 4, 2).argmax(-1).numpy()
        for k, p in preds.items():
            for s in range(t):
                out[k][s] += confusion(p[:, s], y[:, s])
    return out


def report(cms: dict) -> dict:
    """Metrics over all steps, at the last step and at 1 s, for each predictor."""
    res = {}
    for k, cm in cms.items():
        res[k] = {"all_steps": SegMetrics.from_confusion(cm.sum(0)).as_dict(),
                  "last_step": SegMetrics.from_confusion(cm[-1]).as_dict()}
        if cm.shape[0] > STEP_1S:
            res[k]["step_1s"] = SegMetrics.from_confusion(cm[STEP_1S]).as_dict()
    some = next(iter(cms.values())).sum(axis=(0, 2)).astype(np.float64)
    res["class_share"] = {c.name.lower(): float(some[c] / some.sum()) for c in BevClass}
    return res


def occupied_table(sets: dict[str, dict], names: list[str]) -> str:
    """Markdown table of OCCUPIED IoU at 1 s / over all steps, one row per set.

    Args:
        sets: {set name: {"num_samples": n, "confusions": {predictor: (T, C, C)}}}.
        names: predictor columns, in order (a set without one shows "-").
    """
    head = "| set | samples | " + " | ".join(f"{n}: 1 s / all" for n in names) + " |"
    lines = [head, "| --- | --- | " + " | ".join("---" for _ in names) + " |"]
    for set_name, entry in sets.items():
        cells = []
        for n in names:
            cm = entry["confusions"].get(n)
            if cm is None:
                cells.append("-")
                continue
            step = min(STEP_1S, cm.shape[0] - 1)
            cells.append(f"{occupied_iou(cm[step]):.3f} / {occupied_iou(cm.sum(0)):.3f}")
        lines.append(f"| {set_name} | {entry['num_samples']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _samples(recordings, scenarios_per_recording: int, cfg, seed: int, target: str = "seen"
             ) -> ForecastSamples:
    from cobev.forecast.build import BuildConfig, samples_from_recordings

    bcfg = BuildConfig(scenarios_per_recording=scenarios_per_recording, seed=seed, target=target)
    return samples_from_recordings(recordings, cfg, bcfg, progress=False)


def _subset_frames(samples: ForecastSamples, have: tuple[int, ...], want: tuple[int, ...]):
    idx = [have.index(f) for f in want]
    return ForecastSamples(samples.x[:, idx], samples.y, samples.source, samples.frame0)


def score_set(samples: ForecastSamples, frames: tuple[int, ...], models: dict,
              predictors: tuple[str, ...], cv_frames: tuple[int, ...]) -> dict:
    """{predictor: (T, C, C)}: each model on its own input frames, baselines on ``cv_frames``."""
    cms = confusions(None, _subset_frames(samples, frames, cv_frames), predictors=predictors,
                     frame_offsets=cv_frames)
    for name, m in models.items():
        sub = _subset_frames(samples, frames, m.cfg.input_frames)
        cms.update(confusions({name: m}, sub, predictors=()))
    return cms


def _sets(args, default_root):
    """(set name, recordings iterator factory, is one location of a --by-location root)."""
    from cobev.data.root import DataRoot
    from cobev.forecast.build import root_recordings

    if not args.no_synthetic:
        root = DataRoot(default_root)
        yield "synthetic_seed0", (lambda r=root: root_recordings(r)), None
    for d in args.data or []:
        root = DataRoot(d)
        if args.by_location:
            for scene in args.scenes or root.scenes():
                yield scene, (lambda r=root, sc=scene: root_recordings(r, [sc])), scene
        else:
            yield str(d), (lambda r=root: root_recordings(r, args.scenes)), None


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    from cobev.data.root import default_data_root
    from cobev.forecast.io import load_forecaster

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", type=Path, default=None,
                   help="forecaster scored as 'cnn' (default: the shipped assets/forecaster.pt)")
    p.add_argument("--lolo-weights", type=Path, default=None, metavar="DIR",
                   help="score DIR/<location>/forecaster.pt as 'cnn_lolo' on that location "
                        "(weights trained with it left out); needs --by-location")
    p.add_argument("--data", type=Path, action="append", default=None,
                   help="extra data roots to score (evaluation only)")
    p.add_argument("--by-location", action="store_true",
                   help="score each scene of each --data root on its own, and their pool")
    p.add_argument("--scenes", nargs="*", default=None, metavar="NAME",
                   help="only these scenes of the --data roots (default: all)")
    p.add_argument("--no-synthetic", action="store_true", help="skip the built-in synthetic root")
    p.add_argument("--samples", type=Path, action="append", default=None,
                   help="NAME=FILE.npz cached samples to score as well (e.g. the training run's val "
                        "split; inputs at the --weights model's frames)")
    p.add_argument("--predictors", nargs="*", default=list(PREDICTORS), choices=PREDICTORS)
    p.add_argument("--target", choices=("seen", "observation"), default="seen",
                   help="what forecasts are scored against (cobev.forecast.dataset): seen = the "
                        "truth forecaster's future of every agent observed (default), "
                        "observation = the future observations from the t = 0 pose")
    p.add_argument("--scenarios-per-recording", type=int, default=60)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, required=True, help="FILE.json (a FILE.md table beside it)")
    args = p.parse_args(argv)
    if args.lolo_weights is not None and not args.by_location:
        p.error("--lolo-weights needs --by-location")
    torch.set_num_threads(args.threads)
    model, cfg = load_forecaster(args.weights)
    cv_frames = cfg.input_frames
    predictors = tuple(args.predictors)
    results: dict[str, dict] = {}
    for spec in args.samples or []:
        name, _, path = str(spec).partition("=")
        s = ForecastSamples.load(path)
        results[name] = {"num_samples": len(s),
                         "confusions": score_set(s, cfg.input_frames, {"cnn": model}, predictors,
                                                 cv_frames)}
    pooled: dict[str, np.ndarray] = {}
    n_pooled = 0
    for name, recordings, scene in _sets(args, default_data_root()):
        models = {"cnn": model}
        lolo = args.lolo_weights / str(scene) / "forecaster.pt" if args.lolo_weights else None
        if lolo is not None and lolo.is_file():
            models["cnn_lolo"] = load_forecaster(lolo)[0]
        frames = tuple(sorted(set(cv_frames).union(*(m.cfg.input_frames for m in models.values()))))
        t0 = time.perf_counter()
        s = _samples(recordings(), args.scenarios_per_recording,
                     ForecastConfig(input_frames=frames, horizon=cfg.horizon, grid=cfg.grid),
                     args.seed, args.target)
        cms = score_set(s, frames, models, predictors, cv_frames)
        results[name] = {"num_samples": len(s), "confusions": cms}
        print(f"{name}: {len(s)} samples scored in {time.perf_counter() - t0:.0f} s", flush=True)
        if scene is not None:
            n_pooled += len(s)
            for k, v in cms.items():
                pooled[k] = pooled.get(k, 0) + v
        del s
    if pooled:
        results["pooled locations"] = {"num_samples": n_pooled, "confusions": pooled}
    # persist_static has no OCCUPIED by construction: it stays in the JSON, not in the table.
    names = [n for n in predictors if n != "persist_static"] + ["cnn"]
    names += ["cnn_lolo"] if args.lolo_weights else []
    table = occupied_table(results, names)
    out = {"weights": str(args.weights or "default"), "lolo_weights": str(args.lolo_weights),
           "cv_frames": list(cv_frames), "scenarios_per_recording": args.scenarios_per_recording,
           "target": args.target,
           "seed": args.seed,
           "sets": {k: {"num_samples": v["num_samples"], **report(v["confusions"])}
                    for k, v in results.items()}}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    _write_atomic(args.out, json.dumps(out, indent=2))
    _write_atomic(args.out.with_suffix(".md"),
                  f"OCCUPIED IoU at the 1 s step / over all steps (target: {args.target})\n\n"
                  + table + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    try:
        raise SystemExit(main())
    except (ValueError, OSError) as exc:  # bad weights or data (DataError): one line, exit 2
        print(f"cobev.forecast.heldout: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
