"""``cobev evaluate``: Table 1 over communication-critical scenarios."""

from __future__ import annotations

import argparse
from pathlib import Path

from cobev.cli.augment import add_occluder_option
from cobev.cli.common import Staged, add_data_option, input_paths, open_root, prepare_out_dir
from cobev.planning import TIE_RULES

#: The collection flags and their defaults: ``--scenarios`` refuses any other value.
COLLECT_DEFAULTS = {"scene": None, "max_scenarios": None, "max_per_recording": 200,
                    "augment_per_recording": 60, "occluder": "both", "stride_frames": 10,
                    "originals": True}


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
    p.add_argument("--lolo-weights", type=Path, default=None, metavar="DIR",
                   help="leave-one-location-out weights: each location (scene) is forecast by "
                        "DIR/<scene>/forecaster.pt, the model trained without it (`cobev train "
                        "--lolo --out DIR`); every evaluated scene must have one")
    p.add_argument("--max-scenarios", type=int, default=None, metavar="N",
                   help="at most N critical scenarios per location (scene), spread over its "
                        "recordings (default: all found)")
    p.add_argument("--max-per-recording", type=int, default=COLLECT_DEFAULTS["max_per_recording"], metavar="N",
                   help="at most N identified critical scenarios per recording, seeded sample (default 200)")
    p.add_argument("--augment-per-recording", type=int,
                   default=COLLECT_DEFAULTS["augment_per_recording"], metavar="N",
                   help="eligible non-critical windows per recording (moving ego, at least one "
                        "supporter) given a constructive augmentation (default 60; 0: identified "
                        "scenarios only)")
    add_occluder_option(p, both=True)
    p.add_argument("--no-originals", dest="originals", action="store_false",
                   help="do not also score each twin's window as recorded (Table 1's kind "
                        "'original': no hidden danger, so progress there is what caution costs)")
    p.add_argument("--stride-frames", type=int, default=COLLECT_DEFAULTS["stride_frames"], help="frames between scenario windows (default 10 = 1 s)")
    p.add_argument("--seed", type=int, default=0,
                   help="seeds scenario sampling, augmentation, random baselines and noise (default 0)")
    p.add_argument("--strategy", default="min", help="costmap extraction: min, max or avg")
    p.add_argument("--rule", default="more_concerned", help="selection rule: more_concerned or argmax")
    p.add_argument("--pose-noise-m", type=float, default=0.0, metavar="X",
                   help="std of the noise on the broadcast ego position, per axis (OpenCOOD: 0.2)")
    p.add_argument("--pose-noise-deg", type=float, default=None,
                   help="std of the yaw noise (default: equal to --pose-noise-m in degrees, OpenCOOD 0.2)")
    p.add_argument("--tie-rule", choices=TIE_RULES, default="expected",
                   help="order of equal fused scores: expected (the default: top-k is the exact "
                        "expectation over all orders of tied candidates), seeded (a random "
                        "permutation per scenario) or brake-first (the slowest candidate first)")
    p.add_argument("--latency-ms", type=float, default=0.0, metavar="T", help="age of supporters' data (OpenCOOD: 100)")
    p.add_argument("--forecaster", choices=("cnn", "cv", "truth"), default="cnn",
                   help="cnn: the model (--weights); cv: constant-velocity extrapolation of each "
                        "agent's own observations; truth: every agent's true future observation "
                        "(a diagnostic separating forecast quality from selection and fusion)")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="parallel jobs, one recording each (default 1; outputs do not depend on it)")
    p.add_argument("--engine", choices=("process", "ray"), default="process",
                   help="process pool or Ray for --workers (identical outputs)")
    p.add_argument("--method", action="append", default=[], metavar="MODULE:ATTR[:NAME[:N_COM]]",
                   help="add a Table 1 row (and dashboard mode) from your own code: ATTR of "
                        "MODULE is a function PlanInputs -> Decision or a cobev Method; NAME "
                        "names the row (default: the function's name), N_COM the "
                        "communicators it assumes, 0..3 (default: its n_com attribute, else "
                        "3); repeatable; docs/methods.md")
    p.add_argument("--no-plugins", action="store_true",
                   help="do not load the methods of installed packages' 'cobev.methods' entry "
                        "points (loaded by default)")
    p.add_argument("--scenarios", type=Path, default=None, metavar="FILE",
                   help="score exactly the scenarios of FILE (a scenario_set.json that an "
                        "earlier evaluate wrote), in its order, instead of collecting them; the "
                        "data root must hold the same files; the tables are byte-identical to "
                        "that run's given the same method flags")
    p.add_argument("--title", default="", help="title of table.md and the plot")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output directory: table.csv, table.md, table.png, figure4.*, "
                        "criticality.csv, scenarios.json and scenario_set.json (the frozen "
                        "set of the scored scenarios, for --scenarios)")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty DIR, replacing what an earlier evaluate wrote")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(run=run)
    return p


def run(args) -> int:
    import torch

    from cobev.evaluation import CollectConfig
    from cobev.evaluation.run import run_evaluation
    from cobev.evaluation.scenario_set import load_scenario_set
    from cobev.forecast import load_forecaster
    from cobev.pipeline import PipelineSettings
    from cobev.pipeline.plugins import MethodSpec, load_for_cli
    from cobev.planning import EXTRACTION_STRATEGIES, SELECTION_RULES

    EXTRACTION_STRATEGIES.get_named(args.strategy)
    SELECTION_RULES.get_named(args.rule)
    if args.max_scenarios is not None and args.max_scenarios < 1:
        raise ValueError("--max-scenarios must be >= 1")
    if args.workers < 1:
        raise ValueError("--workers must be >= 1")
    # Rows from outside first: a bad --method is one error line, nothing written.
    specs = [MethodSpec.parse(text) for text in args.method]
    load_for_cli(specs, not args.no_plugins, "evaluate")
    frozen = None
    if args.scenarios is not None:
        given = [f"--{k.replace('_', '-')}" for k, v in COLLECT_DEFAULTS.items()
                 if getattr(args, k) != v]
        if given:
            raise ValueError(f"--scenarios {args.scenarios} fixes the scenarios; "
                             f"{', '.join(given)} cannot change them (drop {given[0]})")
        frozen = load_scenario_set(args.scenarios)
    torch.set_num_threads(2)
    out = prepare_out_dir(args.out, args.force, "evaluate", input_paths(args))
    root = open_root(args.data)
    if frozen is not None:
        frozen.check_root(root, args.scenarios)
    weights = "" if args.weights is None else str(args.weights)
    by_scene = None
    if args.lolo_weights is not None:
        if args.weights is not None or args.forecaster != "cnn":
            raise ValueError("--lolo-weights is for --forecaster cnn and replaces --weights")
        by_scene = {}
        for scene in (frozen.scenes if frozen is not None else args.scene or root.scenes()):
            path = args.lolo_weights / scene / "forecaster.pt"
            if not path.is_file():
                raise ValueError(f"--lolo-weights {args.lolo_weights}: no {scene}/forecaster.pt "
                                 f"(the model trained with {scene} left out)")
            load_forecaster(path, for_pipeline=True)
            by_scene[scene] = str(path)
    elif args.forecaster == "cnn":
        load_forecaster(args.weights, for_pipeline=True)  # fail early, naming the file
    deg = args.pose_noise_m if args.pose_noise_deg is None else args.pose_noise_deg
    settings = PipelineSettings(
        extraction=args.strategy, selection=args.rule, forecaster=args.forecaster,
        weights=weights, pose_noise_m=args.pose_noise_m, pose_noise_deg=deg,
        latency_ms=args.latency_ms, seed=args.seed, all_modes=False, tie_rule=args.tie_rule,
    )
    ccfg = CollectConfig(stride_frames=args.stride_frames, max_per_recording=args.max_per_recording,
                         augment_per_recording=args.augment_per_recording,
                         max_scenarios=None, seed=args.seed, occluder=args.occluder,
                         originals=args.originals)
    # Written into a staging folder and moved into place together (cobev.cli.common.Staged):
    # a failure or Ctrl-C leaves --out as it was; --force replaces what evaluate wrote there.
    try:
        with Staged(out, "evaluate") as stage:
            rows = run_evaluation(root, args.scene, settings, ccfg, stage.dir, args.title,
                                  progress=not args.quiet, workers=args.workers,
                                  engine=args.engine, max_per_location=args.max_scenarios,
                                  weights_by_scene=by_scene, methods=specs,
                                  entry_points=not args.no_plugins, scenario_set=frozen,
                                  scenario_set_path=args.scenarios or "")
            stage.commit()
    except KeyboardInterrupt:  # main prints it: exit 130, one line, no worker tracebacks
        raise KeyboardInterrupt(f"{out} is as it was; rerun the same command to "
                                "evaluate again") from None
    print((out / "table.md").read_text())
    print((out / "figure4.md").read_text())
    return 0 if rows else 1
