"""Several ``cobev evaluate`` runs side by side, beside the paper's Table 1 (Markdown).

Usage: ``python -m cobev.evaluation.compare NAME=DIR [NAME=DIR ...] [--kind KIND]``, each DIR
an ``evaluate --out`` folder holding ``table.csv``. Prints one row per method with, for each run,
top-1 (95% CI) / top-10 / links of one kind of scenario (``table.csv``'s ``kind`` column,
default ``all``; a table written before kinds existed has only ``all`` rows).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from cobev.evaluation.table1 import PAPER

#: Rows beyond the paper's that the comparison shows by default.
EXTRA_ROWS = (("oracle", 0), ("ego+concern+uncertainty-norm", 3), ("ego+all+uncertainty", 3))


def read_table(path: Path, kind: str = "all") -> dict[tuple[str, int], dict]:
    """``table.csv`` of one run, the rows of one ``kind``: (method, n_com) -> row (strings).

    Rows without a ``kind`` (tables written before kinds existed) are ``all`` rows.
    """
    csv_path = Path(path) / "table.csv" if Path(path).is_dir() else Path(path)
    if not csv_path.is_file():
        raise FileNotFoundError(f"{csv_path}: no table.csv (run cobev evaluate --out first)")
    with open(csv_path, newline="") as f:
        return {(r["method"], int(r["n_com"])): r for r in csv.DictReader(f)
                if (r.get("kind") or "all") == kind}


def compare_markdown(runs: list[tuple[str, dict]], rows=None) -> str:
    """A Markdown table: paper's top-1 / top-10 / links beside each run's (with the top-1 CI)."""
    keys = list(rows) if rows is not None else list(PAPER) + list(EXTRA_ROWS)
    head = "| method | N_com | paper: top-1 / top-10 / links | " + " | ".join(
        f"{name}: top-1 (95% CI) / top-10 / links" for name, _ in runs) + " |"
    lines = [head, "| --- | --- | --- | " + " | ".join("---" for _ in runs) + " |"]
    for key in keys:
        p = PAPER.get(key)
        cells = [f"{p[0]:.1f} / {p[2]:.1f} / {p[4]:.2f}" if p else "-"]
        for _, table in runs:
            r = table.get(key)
            cells.append("-" if r is None else (
                f"{float(r['top1']):.1f} ({float(r['top1_ci_low']):.1f}-{float(r['top1_ci_high']):.1f})"
                f" / {float(r['top10']):.1f} / {float(r['links']):.2f}"))
        lines.append(f"| {key[0]} | {key[1]} | " + " | ".join(cells) + " |")
    counts = ", ".join(f"{name}: {next(iter(t.values()))['n_scenarios']}" for name, t in runs if t)
    return "\n".join(lines) + f"\n\nScenarios per run: {counts or 'none'}.\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", metavar="NAME=DIR", help="a run's label and its evaluate --out folder")
    parser.add_argument("--kind", default="all",
                        help="kind of scenario: natural, natural-resolvable, twin-crossing, "
                             "twin-parallel or all (default)")
    args = parser.parse_args(argv)
    runs = []
    for spec in args.runs:
        name, sep, path = spec.partition("=")
        if not sep:
            parser.error(f"{spec!r}: want NAME=DIR")
        try:
            runs.append((name, read_table(Path(path), args.kind)))
        except FileNotFoundError as exc:
            parser.error(str(exc))
    sys.stdout.write(compare_markdown(runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
