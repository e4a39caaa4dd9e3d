"""``cobev augment``: add an adversarial occluder and pedestrian to one target's window."""

from __future__ import annotations

import argparse
from pathlib import Path

from cobev.cli.common import add_data_option


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "augment",
        help="add an adversarial occluder + pedestrian around one target (paper 'Augment')",
        description=(
            "Place, by geometry, a pedestrian on the target's recorded path during the planning "
            "window (walking towards it from 1.5 s before t = 0) and a truck (or van) beside "
            "the path that hides it from the target's lidar through the observation window "
            "(--blocks supporter: from one of its supporters too); checked by one "
            "re-simulation, or an error saying which constraint left no placement. Writes "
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
                   help="orders the placements that pass the geometric tests (default 0)")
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
    from cobev.scenarios.adversary import generate_augmentation
    from cobev.scenarios.augment import write_augmented_root

    root = open_root(args.data)
    if args.scene not in root.scenes():
        raise ValueError(f"unknown scene {args.scene!r}; scenes: {root.scenes()}")
    name = resolve_recording(root, args.scene, str(args.recording))
    recording = root.load(args.scene, name)
    roadmap = root.map(args.scene)
    aug = generate_augmentation(recording, roadmap, args.target, args.frame0, seed=args.seed,
                                blocks=args.blocks)
    out = prepare_out_dir(args.out, args.force, "augment", input_paths(args) + [root.path])
    with Staged(out, "augment") as stage:
        write_augmented_root(recording, roadmap, aug, stage.dir)
        stage.commit()
    path = out / "augmentation.json"
    hits = int(aug.checks.get("n_candidates_hit_pedestrian", 0))
    print(f"wrote {path}: occluder {aug.occluder_id} and pedestrian {aug.pedestrian_id} around "
          f"target {aug.target_id} at frame0 {aug.frame0} (placement {aug.attempts} tried); pedestrian "
          f"unseen by the target, {hits} of its candidates hit it; data root: {out}")
    return 0
