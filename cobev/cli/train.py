"""``cobev train``: train the occupancy forecaster Phi and report held-out metrics.

Three validation modes:

- default: a held-out split by time blocks of the same recordings (``split_held_out``); without
  ``--data`` this is the recipe of the shipped synthetic-only ``assets/forecaster.pt``, with
  it every location is trained on (the weights to use; the numbers are same-place numbers);
- ``--holdout-scene NAME ...``: those whole locations (scenes) are never trained on and are
  the validation set;
- ``--lolo``: leave-one-location-out, one model per scene of the ``--data`` roots, each
  trained on every other location (and the synthetic scenes) and validated on the one left
  out: ``DIR/<scene>/forecaster.pt``, the layout ``python -m cobev.forecast.heldout
  --lolo-weights DIR`` scores.

Weights go only under ``--out``. Weights trained on real recordings must stay outside the
repository (the data's terms): an ``--out`` inside this source checkout that git does not
ignore is refused when ``--data`` is given.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

from cobev.cli.common import prepare_out_dir

#: Source ids of location i start at i * this (distinct per recording across locations).
SOURCES_PER_LOCATION = 10_000


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "train", help="train the BEV occupancy forecaster (Eq. 1-3)",
        description=(
            "Build samples (aligned observations -> true future observations) from scenarios, "
            "cache them in DIR, train with class-weighted cross-entropy and write "
            "DIR/forecaster.pt, DIR/checkpoint.pt and DIR/metrics.json (per-class IoU, pixel "
            "accuracy, mean class accuracy on the held-out set). Trains on synthetic scenes "
            "generated with training seeds (1000, 1001, ...), which the evaluation root (seed 0) "
            "never shares, mixed with every --data root. Validation: time blocks (default), "
            "whole locations (--holdout-scene) or one model per left-out location (--lolo)."
        ),
    )
    p.add_argument("--data", type=Path, nargs="+", action="extend", default=None, metavar="ROOT",
                   help="INTERACTION-format data roots to train on besides the synthetic scenes "
                        "(v1.0 or v1.2 layout; repeatable)")
    p.add_argument("--scene", nargs="*", default=None, metavar="NAME", help="scenes of --data (default: all)")
    p.add_argument("--holdout-scene", nargs="+", action="extend", default=None, metavar="NAME",
                   help="validate on these whole locations (scenes of --data or synthetic presets), "
                        "never trained on")
    p.add_argument("--lolo", action="store_true",
                   help="leave-one-location-out: one model per scene of --data in DIR/<scene>/")
    p.add_argument("--synthetic-seeds", type=int, default=4, metavar="K",
                   help="synthetic training seeds 1000..1000+K-1 (0: none; default 4)")
    p.add_argument("--duration-s", type=float, default=120.0, help="length of each synthetic recording")
    p.add_argument("--scenarios-per-recording", type=int, default=60, metavar="N",
                   help="seeded sample of scenario windows per recording (default 60)")
    p.add_argument("--gt-vision-share", type=float, default=0.25, metavar="X",
                   help="share of samples observed with ground-truth vision (no occlusion), inputs and "
                        "targets alike, so one model also serves ego* (default 0.25)")
    p.add_argument("--prior", choices=("ctrv", "none"), default="ctrv",
                   help="motion prior the net reads and corrects (default ctrv: constant speed and "
                        "turn rate extrapolation of its own input frames; none: the first model)")
    p.add_argument("--target", choices=("seen", "observation"), default="seen",
                   help="what the net learns to forecast (default seen: the truth forecaster's "
                        "future of every agent observed; observation: the future observations)")
    p.add_argument("--twins-per-recording", type=int, default=10, metavar="N",
                   help="also learn from N constructive twins per recording (an occluder and a "
                        "pedestrian walking out of its shadow onto the ego's path; default 10)")
    p.add_argument("--epochs", type=int, default=6, help="passes over the training split (default 6)")
    p.add_argument("--class-weight-power", type=float, default=0.0, metavar="X",
                   help="cross-entropy class weights = frequency^-X (default 0: plain cross-entropy, "
                        "so argmax and P stay calibrated on top of the motion prior; 0.5 weighs the "
                        "rare OCCUPIED up, which the first model needed and which over-predicts it)")
    p.add_argument("--batch-size", type=int, default=8, help="samples per step (default 8)")
    p.add_argument("--lr", type=float, default=3e-3, help="Adam learning rate, cosine-decayed (default 3e-3)")
    p.add_argument("--val-fraction", type=float, default=0.15,
                   help="share of samples held out by time block, default mode only (default 0.15)")
    p.add_argument("--time-limit-s", type=float, default=960.0,
                   help="stop each model's training after this long (default 16 min, so build + fit "
                        "stay within 20 min)")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    p.add_argument("--seed", type=int, default=0, help="seeds sampling, initialisation and shuffling (default 0)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output directory: forecaster.pt, checkpoint.pt, samples*.npz (cache), metrics.json")
    p.add_argument("--force", action="store_true", help="overwrite files in a non-empty DIR")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(run=run)
    return p


def inside_checkout_unignored(path: Path) -> bool:
    """True when ``path`` lies in this package's git checkout and git does not ignore it."""
    repo = Path(__file__).resolve().parents[2]
    target = Path(path).resolve()
    if not (repo / ".git").exists() or not target.is_relative_to(repo):
        return False
    try:
        probe = target / "forecaster.pt"
        res = subprocess.run(["git", "-C", str(repo), "check-ignore", "-q", str(probe)],
                             capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return True
    return res.returncode != 0


def _check(args) -> None:
    if args.epochs < 1 or not 0 < args.val_fraction < 1:
        raise ValueError("--epochs must be >= 1 and --val-fraction in (0, 1)")
    if not 0.0 <= args.gt_vision_share <= 1.0:
        raise ValueError("--gt-vision-share must be in [0, 1]")
    if args.synthetic_seeds < 0 or args.twins_per_recording < 0:
        raise ValueError("--synthetic-seeds and --twins-per-recording must be >= 0")
    if args.lolo and not args.data:
        raise ValueError("--lolo needs --data (its scenes are the locations left out in turn)")
    if args.lolo and args.holdout_scene:
        raise ValueError("--lolo and --holdout-scene exclude each other")
    if args.data and inside_checkout_unignored(args.out):
        raise ValueError(f"--out {args.out} is inside the source checkout and not git-ignored: "
                         "weights trained on real recordings must stay outside the repository")


def run(args) -> int:
    _check(args)
    out = prepare_out_dir(args.out, args.force, "train")
    if not args.data and not args.holdout_scene:
        return _run_time_blocks(args, out)
    return _run_locations(args, out)


def _fit_and_save(args, train, val, out: Path, meta: dict) -> dict:
    from cobev.forecast import save_forecaster
    from cobev.forecast.train import FitConfig, fit, fit_config_dict, write_report

    cfg = _model_config(args)
    fcfg = FitConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                     class_weight_power=args.class_weight_power,
                     time_limit_s=args.time_limit_s, num_threads=args.threads,
                     progress=not args.quiet)
    out.mkdir(parents=True, exist_ok=True)
    res = fit(train, val, cfg, fcfg, checkpoint_dir=out)
    meta = {**meta, "num_train": len(train), "num_val": len(val), "seconds_fit": res.seconds,
            "fit": fit_config_dict(fcfg), **res.metrics}
    save_forecaster(out / "forecaster.pt", res.model, cfg, meta)
    write_report(res, out, {k: v for k, v in meta.items() if k != "fit"})
    return {k: v for k, v in meta.items() if k != "fit"}


def _model_config(args):
    from cobev.forecast import ForecastConfig

    return ForecastConfig(prior=args.prior)


def _build_config(args):
    from cobev.forecast.build import BuildConfig

    return BuildConfig(scenarios_per_recording=args.scenarios_per_recording,
                       gt_vision_share=args.gt_vision_share, seed=args.seed, target=args.target,
                       twins_per_recording=args.twins_per_recording)


def _run_time_blocks(args, out: Path) -> int:
    """The shipped model's recipe: synthetic training seeds, time-block held-out split."""
    import time

    from cobev.forecast.build import samples_from_recordings, synthetic_recordings
    from cobev.forecast.dataset import split_held_out

    if args.synthetic_seeds < 1:
        raise ValueError("--synthetic-seeds must be >= 1 without --data")
    cache = out / "samples.npz"
    t0 = time.perf_counter()
    if cache.is_file():
        samples = _cached(cache, _model_config(args))
        source = f"cached {cache}"
    else:
        bcfg = _build_config(args)
        recs = synthetic_recordings(range(1000, 1000 + args.synthetic_seeds), args.duration_s)
        source = f"synthetic presets, seeds 1000..{999 + args.synthetic_seeds}, {args.duration_s} s each"
        samples = samples_from_recordings(recs, _model_config(args), bcfg, progress=not args.quiet)
        samples = samples.with_prior(_model_config(args))
        samples.save(cache)
    t_build = time.perf_counter() - t0
    tr, va = split_held_out(samples.source, samples.frame0, args.val_fraction, args.seed)
    meta = _fit_and_save(args, samples.subset(tr), samples.subset(va), out,
                         {"data": source, "validation": "time blocks", "seconds_build": t_build})
    print(json.dumps(meta, indent=2, default=float))
    return 0


def _run_locations(args, out: Path) -> int:
    """Synthetic locations mixed with --data ones; time blocks, ``--holdout-scene`` or ``--lolo``."""
    import time

    from cobev.cli.common import open_root
    from cobev.forecast.build import location_recordings, synthetic_locations
    from cobev.forecast.dataset import ForecastSamples, split_held_out

    t0 = time.perf_counter()
    locations = synthetic_locations(range(1000, 1000 + args.synthetic_seeds), args.duration_s) \
        if args.synthetic_seeds else {}
    real = location_recordings([open_root(d) for d in args.data or []], args.scene)
    if args.scene and (missing := sorted(set(args.scene) - set(real))):
        raise ValueError(f"--scene {missing} not found in --data {[str(d) for d in args.data]}")
    locations.update(real)
    if args.holdout_scene and (missing := sorted(set(args.holdout_scene) - set(locations))):
        raise ValueError(f"--holdout-scene {missing} is not one of the locations {sorted(locations)}")
    samples = _location_samples(args, out, locations)
    t_build = time.perf_counter() - t0
    data = {"data": [str(d) for d in args.data or []], "synthetic_seeds": args.synthetic_seeds,
            "locations": {k: len(v) for k, v in samples.items()}, "seconds_build": t_build}
    if not args.lolo and not args.holdout_scene:
        every = ForecastSamples.concatenate(list(samples.values()))
        tr, va = split_held_out(every.source, every.frame0, args.val_fraction, args.seed)
        meta = _fit_and_save(args, every.subset(tr), every.subset(va), out,
                             {**data, "validation": "time blocks (same locations)"})
        print(json.dumps(meta, indent=2, default=float))
        return 0
    folds = [[s] for s in real] if args.lolo else [list(args.holdout_scene)]
    summary = {}
    for held in folds:
        train = ForecastSamples.concatenate([v for k, v in samples.items() if k not in held])
        val = ForecastSamples.concatenate([samples[k] for k in held])
        if not len(val) or not len(train):
            raise ValueError(f"holding out {held} leaves {len(train)} training and {len(val)} "
                             "validation samples; both must be non-empty")
        fold_out = out / held[0] if args.lolo else out
        if not args.quiet:
            print(f"fold: {held} held out, {len(train)} train / {len(val)} val samples", flush=True)
        summary[",".join(held)] = _fit_and_save(
            args, train, val, fold_out, {**data, "validation": "locations", "heldout_scenes": held})
    if args.lolo:
        (out / "lolo.json").write_text(json.dumps(summary, indent=2, default=float))
    print(json.dumps(summary, indent=2, default=float))
    return 0


def _cached(cache: Path, cfg):
    """Cached samples, their motion prior computed again (and saved) when it is stale: cached
    by another prior, input frames or prior code (``ForecastSamples.prior_of``)."""
    from cobev.forecast.dataset import ForecastSamples

    s = ForecastSamples.load(cache)
    fresh = s.with_prior(cfg)
    if fresh is not s:
        fresh.save(cache)
    return fresh


def _location_samples(args, out: Path, locations: dict) -> dict:
    """{scene: samples}, cached per scene as DIR/samples_<scene>.npz (delete to rebuild)."""
    from cobev.forecast.build import load_location, samples_from_recordings

    bcfg = _build_config(args)
    samples = {}
    for i, (scene, sources) in enumerate(locations.items()):
        cache = out / f"samples_{scene}.npz"
        if cache.is_file():
            s = _cached(cache, _model_config(args))
        else:
            s = samples_from_recordings(load_location(scene, sources), _model_config(args), bcfg,
                                        progress=not args.quiet, first_source=SOURCES_PER_LOCATION * i)
            s = s.with_prior(_model_config(args))  # once per location, not once per fold
            s.save(cache)
        samples[scene] = s
    return samples
