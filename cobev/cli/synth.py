"""``cobev synth``: write the built-in synthetic scenes as an INTERACTION-format data root."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "synth",
        help="generate synthetic scenes as an INTERACTION-format data root",
        description=(
            "Generate the synthetic scenes (vehicles that follow lanes, keep distance and yield; "
            "trucks and parked vehicles that occlude; crossing pedestrians) and write them in the "
            "INTERACTION v1.0 layout (maps/<scene>.osm_xy, recorded_trackfiles/<scene>/...). "
            "Every other command reads the result with --data DIR. Seeded and deterministic."
        ),
    )
    p.add_argument("--out", type=Path, required=True, help="output data root (must not exist or be empty)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--duration-s", type=float, default=120.0, help="seconds of traffic per scene (default 120)")
    p.add_argument("--scenes", nargs="+", default=None, metavar="NAME",
                   help="scenes to generate (default all: SYN_Intersection SYN_Roundabout SYN_Merge)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from cobev.cli.common import out_entries
    from cobev.data.synthetic import SCENES, write_synthetic_root

    scenes = tuple(args.scenes or SCENES)
    unknown = sorted(set(scenes) - set(SCENES))
    if unknown:
        raise ValueError(f"--scenes: unknown {unknown}; choose from {list(SCENES)}")
    out = Path(args.out)
    if out.exists() and out_entries(out):
        raise FileExistsError(f"--out {out} exists and is not empty")
    write_synthetic_root(out, seed=args.seed, duration_s=args.duration_s, scenes=scenes)
    print(f"wrote {len(scenes)} synthetic scenes to {out}")
    return 0
