"""``cobev evaluate``: Table 1 over communication-critical scenarios."""

from __future__ import annotations

import argparse
from pathlib import Path

from cobev.cli.common import add_data_option, open_root, prepare_out_dir


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "evaluate", help="Table 1: top-k collision rates, links and bytes of every method",
        description=(
            "Collect communication-critical scenarios (identified: a candidate hits an agent the "
            "ego never saw; plus augmented twins), run every method of the paper's Table 1 and "
            "write DIR/table.csv, DIR/table.md (beside the paper's numbers) and DIR/table.png."
        ),
    )
    add_data_option(p)
    p.add_argument("--scene", nargs="*", default=None, metavar="NAME", help="scenes (default: all)")
    p.add_argument("--weights", type=Path, default=None, help="forecaster weights (default: assets/forecaster.pt)")
    p.add_argument("--max-scenarios", type=int, default=None, metavar="N",
                   help="stop after N critical scenarios in total (default: all found)")
    p.add_argument("--max-per-recording", type=int, default=200, metavar="N",
                   help="at most N identified critical scenarios per recording, seeded sample (default 200)")
    p.add_argument("--augment-per-recording", type=int, default=400, metavar="N",
                   help="non-critical windows per recording given an augmentation attempt; about "
                        "1 in 8 passes every check (default 400: the committed synthetic table, "
                        "about 90 s; 0: identified scenarios only)")
    p.add_argument("--stride-frames", type=int, default=10, help="frames between scenario windows (default 10 = 1 s)")
    p.add_argument("--seed", type=int, default=0,
                   help="seeds scenario sampling, augmentation, random baselines and noise (default 0)")
    p.add_argument("--strategy", default="min", help="costmap extraction: min, max or avg")
    p.add_argument("--rule", default="more_concerned", help="selection rule: more_concerned or argmax")
    p.add_argument("--pose-noise-m", type=float, default=0.0, metavar="X",
                   help="std of the noise on the broadcast ego position, per axis (OpenCOOD: 0.2)")
    p.add_argument("--pose-noise-deg", type=float, default=None,
                   help="std of the yaw noise (default: equal to --pose-noise-m in degrees, OpenCOOD 0.2)")
    p.add_argument("--latency-ms", type=float, default=0.0, metavar="T", help="age of supporters' data (OpenCOOD: 100)")
    p.add_argument("--forecaster", choices=("cnn", "truth"), default="cnn",
                   help="cnn: the shipped model; truth: every agent's true future observation "
                        "(a diagnostic separating forecast quality from selection and fusion)")
    p.add_argument("--title", default="", help="title of table.md and the plot")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output directory: table.csv, table.md, table.png, scenarios.json")
    p.add_argument("--force", action="store_true", help="overwrite files in a non-empty DIR")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(run=run)
    return p


def run(args) -> int:
    import torch

    from cobev.evaluation import CollectConfig, EvalConfig
    from cobev.evaluation.run import run_evaluation
    from cobev.forecast import load_forecaster
    from cobev.planning import EXTRACTION_STRATEGIES, SELECTION_RULES

    EXTRACTION_STRATEGIES.get_named(args.strategy)
    SELECTION_RULES.get_named(args.rule)
    if args.max_scenarios is not None and args.max_scenarios < 1:
        raise ValueError("--max-scenarios must be >= 1")
    torch.set_num_threads(2)
    out = prepare_out_dir(args.out, args.force)
    root = open_root(args.data)
    model, _ = load_forecaster(args.weights)
    deg = args.pose_noise_m if args.pose_noise_deg is None else args.pose_noise_deg
    ecfg = EvalConfig(strategy=args.strategy, rule=args.rule, pose_noise_m=args.pose_noise_m,
                      pose_noise_deg=deg, latency_ms=args.latency_ms, seed=args.seed,
                      forecaster=args.forecaster)
    ccfg = CollectConfig(stride_frames=args.stride_frames, max_per_recording=args.max_per_recording,
                         augment_per_recording=args.augment_per_recording,
                         max_scenarios=args.max_scenarios, seed=args.seed)
    rows = run_evaluation(root, args.scene, model, ecfg, ccfg, out, args.title, progress=not args.quiet)
    print((out / "table.md").read_text())
    return 0 if rows else 1
