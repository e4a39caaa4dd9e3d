"""``cobev synth``: write the built-in synthetic scenes as an INTERACTION-format data root."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    from cobev.data.synthetic import SCENES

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
    p.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES), metavar="NAME",
                   help=f"scenes to generate (default all: {', '.join(SCENES)})")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from cobev.data.synthetic import write_synthetic_root

    out = Path(args.out)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"--out {out} exists and is not empty")
    write_synthetic_root(out, seed=args.seed, duration_s=args.duration_s, scenes=tuple(args.scenes))
    print(f"wrote {len(args.scenes)} synthetic scenes to {out}")
    return 0
