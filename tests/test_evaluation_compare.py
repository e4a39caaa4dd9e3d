"""Side-by-side comparison of evaluate runs."""

from __future__ import annotations

import csv

import pytest

from cobev.evaluation.compare import compare_markdown, main, read_table
from cobev.evaluation.table1 import COLUMNS


def _write(path, rows, columns=COLUMNS):
    """table.csv with ``rows`` of (method, n_com, top1, top10, links[, kind])."""
    path.mkdir()
    with open(path / "table.csv", "w", newline="") as f:
        w = csv.DictWriter(f, columns, restval="nan")
        w.writeheader()
        for method, n_com, top1, top10, links, *kind in rows:
            row = {"method": method, "n_com": n_com, "kind": kind[0] if kind else "all",
                   "top1": top1, "top1_rel": 100, "top10": top10, "top10_rel": 100,
                   "links": links, "bytes": 0, "top1_ci_low": top1 - 1, "top1_ci_high": top1 + 1,
                   "n_scenarios": 12}
            w.writerow({k: v for k, v in row.items() if k in columns})


def test_compare_puts_runs_beside_the_paper(tmp_path, capsys):
    _write(tmp_path / "a", [("ego", 0, 20.0, 30.0, 0.0), ("ego+concern", 2, 10.0, 25.0, 1.5),
                            ("ego", 0, 40.0, 50.0, 0.0, "twin-crossing")])
    md = compare_markdown([("a", read_table(tmp_path / "a"))],
                          rows=[("ego", 0), ("ego+concern", 2), ("oracle", 0)])
    lines = md.splitlines()
    assert lines[2] == "| ego | 0 | 5.8 / 14.3 / 0.00 | 20.0 (19.0-21.0) / 30.0 / 0.00 |"
    assert lines[3] == "| ego+concern | 2 | 3.6 / 7.8 / 1.35 | 10.0 (9.0-11.0) / 25.0 / 1.50 |"
    assert lines[4] == "| oracle | 0 | - | - |"
    assert "Scenarios per run: a: 12." in md
    assert main([f"a={tmp_path / 'a'}"]) == 0 and "| ego | 0 |" in capsys.readouterr().out
    # One kind's rows.
    twin = read_table(tmp_path / "a", "twin-crossing")
    assert list(twin) == [("ego", 0)] and twin[("ego", 0)]["top1"] == "40.0"
    assert main([f"a={tmp_path / 'a'}", "--kind", "twin-crossing"]) == 0
    assert "40.0 (39.0-41.0)" in capsys.readouterr().out


def test_a_table_from_before_kinds_reads_as_all(tmp_path):
    old = tuple(c for c in COLUMNS[:16] if c != "kind")  # the 15 columns tables had before
    _write(tmp_path / "old", [("ego", 0, 20.0, 30.0, 0.0)], columns=old)
    assert read_table(tmp_path / "old")[("ego", 0)]["top1"] == "20.0"
    assert read_table(tmp_path / "old", "natural") == {}


def test_missing_table_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no table.csv"):
        read_table(tmp_path)
