"""``cobev augment``: add an adversarial occluder and pedestrian to one target's window."""

from __future__ import annotations

import argparse
from pathlib import Path

from cobev.cli.common import add_data_option


def add_occluder_option(p: argparse.ArgumentParser, both: bool = False) -> None:
    """``--occluder crossing|parallel`` (``both`` too, the default, where ``both``): the twins'
    occluder family (shared by augment, identify and evaluate)."""
    from cobev.scenarios.twins import FAMILIES

    if both:
        p.add_argument("--occluder", choices=(*FAMILIES, "both"), default="both",
                       help="the twins' occluder family: both (default: each eligible window "
                            "gets a twin of each family, reported as the kinds twin-crossing and "
                            "twin-parallel), crossing (a vehicle crossing the ego's view ahead) "
                            "or parallel (a truck beside the ego's path)")
        return
    p.add_argument("--occluder", choices=FAMILIES, default=FAMILIES[0],
                   help="the twin's occluder family: crossing (default; a vehicle crossing the "
                        "ego's view ahead) or parallel (a truck beside the ego's path)")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "augment",
        help="add an adversarial occluder + pedestrian around one target (paper 'Augment')",
        description=(
            "Build the window's augmented twin (the one `cobev identify --augment` and `cobev "
            "evaluate` build with the same --seed): a pedestrian, placed by geometry, meets the "
            "target's recorded path during the planning window, hidden from the target's lidar "
            "through the observation window (--blocks supporter: from one of its supporters "
            "too) by an occluder: --occluder crossing (default), a vehicle whose path crosses "
            "the target's view ahead and has moved on by the planning window, or parallel, a "
            "truck (or van) beside the path. The window needs a moving target (>= 2 m/s) and "
            "one supporter; checked by one re-simulation, or an error saying which constraint "
            "left no placement. Writes "
            "DIR/augmentation.json and makes DIR a v1.0 data root holding the augmented "
            "recording and the map (read it with --data DIR). --out may not be or contain the "
            "input root; all files are written together or not at all."
        ),
    )
    add_data_option(p)
    p.add_argument("--scene", required=True, metavar="NAME", help="scene name")
    p.add_argument("--recording", default="0",
                   help="recording name (e.g. 000) or its index in the scene's list (default 0)")
    p.add_argument("--frame0", type=int, required=True, metavar="F",
                   help="last observed frame of the target's window")
    p.add_argument("--target", required=True, metavar="ID", help="track id of the target vehicle")
    p.add_argument("--seed", type=int, default=0,
                   help="base seed of the window's supporters and of its twin, as in `cobev "
                        "identify --augment --seed` (default 0)")
    add_occluder_option(p)
    p.add_argument("--blocks", choices=("ego", "supporter"), default="ego",
                   help="who the occluder blinds: the target (default), or the target and one "
                        "of its supporters (selection then matters)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty --out, replacing what an earlier augment wrote")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from cobev.cli.common import Staged, input_paths, open_root, prepare_out_dir
    from cobev.cli.simulate import resolve_recording
    from cobev.scenarios.augment import AugmentationError, write_augmented_root
    from cobev.scenarios.checks import target_scenario
    from cobev.scenarios.twins import make_twin
    from cobev.scenarios.windows import WindowConfig, make_scenario

    root = open_root(args.data)
    if args.scene not in root.scenes():
        raise ValueError(f"unknown scene {args.scene!r}; scenes: {root.scenes()}")
    name = resolve_recording(root, args.scene, str(args.recording))
    recording = root.load(args.scene, name)
    roadmap = root.map(args.scene)
    wcfg = WindowConfig()
    target = target_scenario(recording, args.target, args.frame0, wcfg)  # clear request errors
    try:
        scenario = make_scenario(recording, args.frame0, target.ego, wcfg, args.seed)
    except ValueError as err:
        raise AugmentationError(str(err)) from None
    aug = make_twin(recording, roadmap, scenario, args.occluder, seed=args.seed,
                    blocks=args.blocks)
    out = prepare_out_dir(args.out, args.force, "augment", input_paths(args) + [root.path])
    with Staged(out, "augment") as stage:
        write_augmented_root(recording, roadmap, aug, stage.dir)
        stage.commit()
    path = out / "augmentation.json"
    hits = int(aug.checks.get("n_candidates_hit_pedestrian", 0))
    print(f"wrote {path}: {args.occluder} occluder {aug.occluder_id} ({aug.occluder_type}) and "
          f"pedestrian {aug.pedestrian_id} around "
          f"target {aug.target_id} at frame0 {aug.frame0} (placement {aug.attempts} tried); pedestrian "
          f"unseen by the target, {hits} of its candidates hit it; data root: {out}")
    return 0
