"""Options and helpers shared by the subcommands."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_data_option(parser: argparse.ArgumentParser, multiple: bool = False) -> None:
    """``--data ROOT``: an INTERACTION-format data root (default: the built-in synthetic root)."""
    parser.add_argument(
        "--data",
        type=Path,
        action="append" if multiple else "store",
        default=None,
        metavar="ROOT",
        help=(
            "INTERACTION-format data root (v1.0 'recorded_trackfiles' + 'maps', or v1.2 "
            "'train|val' + 'maps'); default: the built-in synthetic root, generated on first use"
            + (" (repeatable)" if multiple else "")
        ),
    )


def open_root(path: Path | None):
    """The DataRoot at ``path``, or the built-in synthetic root when ``path`` is None."""
    from cobev.data.root import DataRoot, default_data_root

    return DataRoot(path if path is not None else default_data_root())


def prepare_out_dir(out: Path, force: bool) -> Path:
    """Create ``out``; refuse to reuse a non-empty one unless ``force``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} exists and is not a directory")
    if out.exists() and any(out.iterdir()) and not force:
        raise FileExistsError(f"--out {out} is not empty; pass --force to overwrite its files")
    out.mkdir(parents=True, exist_ok=True)
    return out
