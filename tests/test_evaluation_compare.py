"""Side-by-side comparison of evaluate runs."""

from __future__ import annotations

import csv

import pytest

from cobev.evaluation.compare import compare_markdown, main, read_table
from cobev.evaluation.table1 import COLUMNS


def _write(path, rows):
    path.mkdir()
    with open(path / "table.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for method, n_com, top1, top10, links in rows:
            w.writerow([method, n_com, top1, 100, top10, 100, links, 0, top1 - 1, top1 + 1, 0, 0, 0, 0, 12])


def test_compare_puts_runs_beside_the_paper(tmp_path, capsys):
    _write(tmp_path / "a", [("ego", 0, 20.0, 30.0, 0.0), ("ego+concern", 2, 10.0, 25.0, 1.5)])
    md = compare_markdown([("a", read_table(tmp_path / "a"))],
                          rows=[("ego", 0), ("ego+concern", 2), ("oracle", 0)])
    lines = md.splitlines()
    assert lines[2] == "| ego | 0 | 5.8 / 14.3 / 0.00 | 20.0 (19.0-21.0) / 30.0 / 0.00 |"
    assert lines[3] == "| ego+concern | 2 | 3.6 / 7.8 / 1.35 | 10.0 (9.0-11.0) / 25.0 / 1.50 |"
    assert lines[4] == "| oracle | 0 | - | - |"
    assert "Scenarios per run: a: 12." in md
    assert main([f"a={tmp_path / 'a'}"]) == 0 and "| ego | 0 |" in capsys.readouterr().out


def test_missing_table_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no table.csv"):
        read_table(tmp_path)
