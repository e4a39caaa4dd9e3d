"""``cobev identify``: mine communication-critical scenarios over a data root (Figure 4)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cobev.cli.augment import add_occluder_option
from cobev.cli.common import add_data_option


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "identify",
        help="mine communication-critical scenarios over a data root (index + Figure 4)",
        description=(
            "Cut every recording into windows (3 s observed + 1 s planned, 10 Hz), give each "
            "eligible vehicle the 64 trajectory candidates, and count the candidates colliding "
            "with agents it never saw. Writes DIR/criticality.csv (one row per window), "
            "DIR/histogram.csv and DIR/histogram.png. A rerun into the same DIR resumes only when "
            "the inputs' fingerprint (data files, config, seed, code version; recorded in "
            "DIR/.cobev-identify.json) matches, else it is refused; Ctrl-C keeps every finished "
            "row. With --augment every window also gets its augmented twin (adversarial "
            "occluder + pedestrian)."
        ),
    )
    add_data_option(p)
    p.add_argument("--scene", nargs="+", action="extend", default=None, metavar="NAME",
                   help="scene(s) to mine (default: every scene of the root)")
    p.add_argument("--augment", action="store_true",
                   help="also mine each window's augmented twin (the ego is the target)")
    add_occluder_option(p)
    p.add_argument("--max-windows", type=int, default=None, metavar="N",
                   help="at most N windows per recording, evenly spaced (default: all)")
    p.add_argument("--seed", type=int, default=0, help="seed of supporter choice and augmentation")
    p.add_argument("--stride", type=int, default=10, metavar="FRAMES",
                   help="frames between windows (default 10 = 1 s)")
    p.add_argument("--workers", type=int, default=None, metavar="K",
                   help="local worker processes (default: os.cpu_count()); with --engine ray and "
                        "no --address, the CPUs of the local Ray instance")
    p.add_argument("--engine", choices=("process", "ray"), default="process",
                   help="local process pool (default) or Ray")
    p.add_argument("--address", default=None, metavar="A",
                   help="Ray cluster address (e.g. auto or ray://host:10001); default: local")
    p.add_argument("--no-crime", action="store_true",
                   help="leave the commonroad-crime criticality columns empty (by default the "
                        "critical rows get them when the [crime] extra is installed)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--force", action="store_true",
                   help="start afresh in a non-empty DIR: clear what an earlier identify wrote "
                        "there (rows of other inputs are never resumed)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from cobev.cli.common import check_out_vs_inputs, input_paths, open_root, out_entries
    from cobev.scenarios.histogram import histogram_counts, share_positive
    from cobev.scenarios.mining import MANIFEST, MiningConfig, mine, read_index
    from cobev.scenarios.windows import WindowConfig

    if args.max_windows is not None and args.max_windows < 1:
        raise ValueError(f"--max-windows must be >= 1, got {args.max_windows}")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.address and args.engine != "ray":
        raise ValueError("--address needs --engine ray")
    if args.stride < 1:
        raise ValueError(f"--stride must be >= 1, got {args.stride}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} exists and is not a directory")
    root = open_root(args.data)
    check_out_vs_inputs(out, input_paths(args) + [root.path])
    resumable = (out / MANIFEST).is_file()
    if out.is_dir() and out_entries(out) and not resumable and not args.force:
        raise FileExistsError(f"--out {out} is not empty and holds no earlier `cobev identify` "
                              "output to resume; pass --force to write there anyway")
    cfg = MiningConfig(window=WindowConfig(stride_frames=args.stride), seed=args.seed,
                       augment=args.augment, max_windows=args.max_windows,
                       occluder=args.occluder, crime=not args.no_crime)
    index = mine(root.path, out, args.scene, cfg, workers=args.workers, engine=args.engine,
                 address=args.address, progress=not args.no_progress, force=args.force)
    counts = histogram_counts(read_index(index))
    so, sa = share_positive(counts)
    print(f"wrote {index} ({int(counts[:, 0].sum())} original, {int(counts[:, 1].sum())} "
          f"augmented rows); share n_collide_unseen > 0: original {100 * so:.2f}%"
          + (f", augmented {100 * sa:.2f}%" if counts[:, 1].sum() else ""))
    return 0
