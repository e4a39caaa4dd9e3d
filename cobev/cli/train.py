"""``cobev train``: train the occupancy forecaster Phi and report held-out metrics."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cobev.cli.common import add_data_option, open_root, prepare_out_dir


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "train", help="train the BEV occupancy forecaster (Eq. 1-3)",
        description=(
            "Build samples (aligned observations -> true future observations) from scenarios, "
            "cache them as DIR/samples.npz, train with class-weighted cross-entropy and write "
            "DIR/forecaster.pt, DIR/checkpoint.pt and DIR/metrics.json (per-class IoU, pixel "
            "accuracy, mean class accuracy on a held-out time-block split). Without --data, "
            "trains on synthetic scenes generated with training seeds (1000, 1001, ...), which "
            "the evaluation root (seed 0) never shares."
        ),
    )
    add_data_option(p)
    p.add_argument("--scene", nargs="*", default=None, metavar="NAME", help="scenes of --data (default: all)")
    p.add_argument("--synthetic-seeds", type=int, default=4, metavar="K", help="synthetic training seeds 1000..1000+K-1")
    p.add_argument("--duration-s", type=float, default=120.0, help="length of each synthetic recording")
    p.add_argument("--scenarios-per-recording", type=int, default=60, metavar="N",
                   help="seeded sample of scenario windows per recording (default 60)")
    p.add_argument("--gt-vision-share", type=float, default=0.25, metavar="X",
                   help="share of samples observed with ground-truth vision (no occlusion), inputs and "
                        "targets alike, so one model also serves ego* (default 0.25)")
    p.add_argument("--epochs", type=int, default=6, help="passes over the training split (default 6)")
    p.add_argument("--batch-size", type=int, default=8, help="samples per step (default 8)")
    p.add_argument("--lr", type=float, default=3e-3, help="Adam learning rate, cosine-decayed (default 3e-3)")
    p.add_argument("--val-fraction", type=float, default=0.15,
                   help="share of samples held out (by time block) for the metrics (default 0.15)")
    p.add_argument("--time-limit-s", type=float, default=960.0, help="stop training after this long (default 16 min, so build + fit stay within 20 min)")
    p.add_argument("--seed", type=int, default=0, help="seeds sampling, initialisation and shuffling (default 0)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output directory: forecaster.pt, checkpoint.pt, samples.npz (cache), metrics.json")
    p.add_argument("--force", action="store_true", help="overwrite files in a non-empty DIR")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(run=run)
    return p


def run(args) -> int:
    import time

    from cobev.forecast import ForecastConfig, save_forecaster
    from cobev.forecast.build import (
        BuildConfig,
        root_recordings,
        samples_from_recordings,
        synthetic_recordings,
    )
    from cobev.forecast.dataset import ForecastSamples, split_held_out
    from cobev.forecast.train import FitConfig, fit, fit_config_dict, write_report

    if args.epochs < 1 or not 0 < args.val_fraction < 1:
        raise ValueError("--epochs must be >= 1 and --val-fraction in (0, 1)")
    if not 0.0 <= args.gt_vision_share <= 1.0:
        raise ValueError("--gt-vision-share must be in [0, 1]")
    out = prepare_out_dir(args.out, args.force)
    cfg = ForecastConfig()
    cache = out / "samples.npz"
    t0 = time.perf_counter()
    if cache.is_file():
        samples = ForecastSamples.load(cache)
        source = f"cached {cache}"
    else:
        bcfg = BuildConfig(scenarios_per_recording=args.scenarios_per_recording,
                           gt_vision_share=args.gt_vision_share, seed=args.seed)
        if args.data is None:
            recs = synthetic_recordings(range(1000, 1000 + args.synthetic_seeds), args.duration_s)
            source = f"synthetic presets, seeds 1000..{999 + args.synthetic_seeds}, {args.duration_s} s each"
        else:
            recs = root_recordings(open_root(args.data), args.scene)
            source = f"data root {args.data}"
        samples = samples_from_recordings(recs, cfg, bcfg, progress=not args.quiet)
        samples.save(cache)
    t_build = time.perf_counter() - t0
    tr, va = split_held_out(samples.source, samples.frame0, args.val_fraction, args.seed)
    fcfg = FitConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                     time_limit_s=args.time_limit_s, progress=not args.quiet)
    res = fit(samples.subset(tr), samples.subset(va), cfg, fcfg, checkpoint_dir=out)
    meta = {"data": source, "num_train": len(tr), "num_val": len(va), "seconds_build": t_build,
            "seconds_fit": res.seconds, "fit": fit_config_dict(fcfg), **res.metrics}
    save_forecaster(out / "forecaster.pt", res.model, cfg, meta)
    write_report(res, out, {"data": source, "seconds_build": t_build})
    print(json.dumps({k: v for k, v in meta.items() if k != "fit"}, indent=2, default=float))
    return 0
