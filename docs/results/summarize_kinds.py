"""The per-kind summary of docs/results.md ("Table 1 by kind, with controls and costs"), from
the ``table.csv`` of ``cobev evaluate`` runs.

    python docs/results/summarize_kinds.py docs/results/kinds_real_truth docs/results/kinds_real_cnn ...

For every kind, one row per headline method: top-1 % (95% paired CI), the chosen plan's
progress (m in 1 s) and hard-brake share, and, for the collaborative rows, the difference in
top-1 to the best single-agent control with its paired interval. Then the trade-off: each
method's top-1 on the twins beside its progress and hard braking on the same windows as
recorded (kind ``original``, no hidden danger). Prints markdown.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

KINDS = ("natural", "natural-resolvable", "twin-crossing", "twin-parallel", "original", "all")
METHODS = (("ego", 0), ("ego+uncertainty", 0), ("ego+caution", 0), ("ego+brake", 0),
           ("randTraj", 0), ("ego+all", 3), ("ego+concern", 3), ("ego+concern+uncertainty", 3),
           ("ego+all+brake", 3), ("ego+concern+brake", 3), ("ego*", 0), ("oracle", 0))


def read(run: Path) -> dict:
    with open(run / "table.csv", newline="") as fh:
        return {(r["method"], int(r["n_com"]), r["kind"]): r for r in csv.DictReader(fh)}


def cell(r: dict | None) -> str:
    if r is None:
        return "-"
    text = f"{float(r['top1']):.1f} ({float(r['top1_ci_low']):.1f}-{float(r['top1_ci_high']):.1f})"
    text += f", {float(r['progress_m']):.2f} m, brake {float(r['hard_brake_pct']):.0f}%"
    if r.get("best_control"):
        text += (f"; vs {r['best_control']} {float(r['diff_control']):+.1f} "
                 f"({float(r['diff_control_lo']):+.1f} to {float(r['diff_control_hi']):+.1f})")
    return text


def main(runs: list[str]) -> str:
    tables = {Path(r).name: read(Path(r)) for r in runs}
    out = []
    for kind in KINDS:
        present = [t for t in tables.values() if any(k[2] == kind for k in t)]
        if not present:
            continue
        n = {name: next((r["n_scenarios"] for k, r in t.items() if k[2] == kind), "0")
             for name, t in tables.items()}
        out += [f"### {kind}", "",
                "| method | N_com | " + " | ".join(f"{name} (n={n[name]})" for name in tables) + " |",
                "| --- | --- | " + " | ".join("---" for _ in tables) + " |"]
        for m, c in METHODS:
            out.append(f"| {m} | {c} | " + " | ".join(cell(t.get((m, c, kind)))
                                                     for t in tables.values()) + " |")
        out.append("")
    if any(k[2] == "original" for t in tables.values() for k in t):
        out += ["### safety on the twins against the cost on their originals", "",
                "| method | N_com | " + " | ".join(
                    f"{name}: top-1 crossing / parallel; original: progress, hard brake"
                    for name in tables) + " |",
                "| --- | --- | " + " | ".join("---" for _ in tables) + " |"]
        for m, c in METHODS:
            cells = []
            for t in tables.values():
                tc, tp, og = (t.get((m, c, k)) for k in ("twin-crossing", "twin-parallel",
                                                          "original"))
                cells.append("-" if tc is None or tp is None or og is None else
                             f"{float(tc['top1']):.1f} / {float(tp['top1']):.1f}%; "
                             f"{float(og['progress_m']):.2f} m "
                             f"({float(og['progress_rel']):.0f}% of the driver's), "
                             f"{float(og['hard_brake_pct']):.0f}%")
            out.append(f"| {m} | {c} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    print(main(sys.argv[1:]))
