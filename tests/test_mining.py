"""Mining a data root: index, resume, histogram, process pool vs serial vs Ray, and the CLI."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from cobev.scenarios import MiningConfig, mine
from cobev.scenarios.mining import COLUMNS, read_index


def _tiny_root(path, make_recording):
    """A v1.0 root 'ROAD' with one recording: an ego, a car ahead, a pedestrian hidden behind a
    parked truck (the hand-built scene of test_identify, on the two-lane road of test_augment)."""
    from conftest import _hidden_pedestrian_tracks
    from test_augment import _road

    from cobev.data.writer import write_map, write_recording

    tracks = _hidden_pedestrian_tracks(truck=True, supporter=True)
    f = tracks[0]["frames"]
    t = (f - 30) * 0.1
    tracks.append({"id": "5", "type": "car", "length": 4.5, "width": 2.0, "frames": f,
                   "state": np.stack([-20 + 9 * t, 0 * t, 0 * t, 9 + 0 * t, 0 * t], axis=1)})
    rec = make_recording(tracks, scene="ROAD")
    write_recording(rec, path)
    (path / "maps").mkdir(exist_ok=True)
    write_map(_road(), path / "maps" / "ROAD.osm_xy")
    return path


def _text(p):
    return (p / "criticality.csv").read_text()


def test_mine_serial_equals_pool_and_resumes(tmp_path, make_recording):
    root = _tiny_root(tmp_path / "root", make_recording)
    cfg = MiningConfig(augment=True, chunk=2)
    a = mine(root, tmp_path / "a", cfg=cfg, workers=1, progress=False)
    mine(root, tmp_path / "b", cfg=cfg, workers=2, progress=False)
    assert _text(tmp_path / "a") == _text(tmp_path / "b")
    rows = read_index(a)
    assert list(rows[0]) == list(COLUMNS)
    orig = [r for r in rows if r["augmented"] == "0"]
    twin = [r for r in rows if r["augmented"] == "1"]
    assert len(orig) == len(twin) > 0
    assert any(r["unseen_collider_ids"] == "P1" for r in orig)
    assert any(r["aug_ok"] == "1" and "PA" in r["unseen_collider_ids"] for r in twin)
    # Resume: drop rows (and tear the last line), rerun, get the same file.
    lines = _text(tmp_path / "a").splitlines(keepends=True)
    (tmp_path / "a" / "criticality.csv").write_text("".join(lines[:4]) + lines[4][:10])
    mine(root, tmp_path / "a", cfg=cfg, workers=1, progress=False)
    assert _text(tmp_path / "a") == _text(tmp_path / "b")
    # Histogram: 0..64, counts match the index.
    with open(tmp_path / "a" / "histogram.csv") as fh:
        hist = list(csv.DictReader(fh))
    assert [int(h["n_collide_unseen"]) for h in hist] == list(range(65))
    assert sum(int(h["count_original"]) for h in hist) == len(orig)
    assert sum(int(h["count_augmented"]) for h in hist) == len(twin)
    assert (tmp_path / "a" / "histogram.png").stat().st_size > 1000


def test_max_windows_and_scene_subset(tmp_path, make_recording):
    root = _tiny_root(tmp_path / "root", make_recording)
    idx = mine(root, tmp_path / "o", ["ROAD"], MiningConfig(max_windows=2), workers=1,
               progress=False)
    assert len(read_index(idx)) == 2
    with pytest.raises(ValueError, match="unknown scene"):
        mine(root, tmp_path / "o", ["NOPE"], workers=1, progress=False)


@pytest.mark.slow
def test_ray_engine_gives_identical_results(tmp_path, make_recording):
    pytest.importorskip("ray")
    root = _tiny_root(tmp_path / "root", make_recording)
    cfg = MiningConfig(augment=True, chunk=2)
    mine(root, tmp_path / "p", cfg=cfg, workers=1, progress=False)
    mine(root, tmp_path / "r", cfg=cfg, workers=2, engine="ray", progress=False)
    assert _text(tmp_path / "p") == _text(tmp_path / "r")


def test_cli_identify_and_augment(tmp_path, make_recording, capsys):
    from cobev.cli.main import main

    root = _tiny_root(tmp_path / "root", make_recording)
    out = tmp_path / "idx"
    assert main(["identify", "--data", str(root), "--out", str(out), "--max-windows", "3",
                 "--workers", "1", "--no-progress", "--augment"]) == 0
    assert (out / "criticality.csv").is_file() and (out / "histogram.png").is_file()
    assert main(["identify", "--data", str(root), "--scene", "NOPE", "--out", str(out)]) == 2
    assert "unknown scene" in capsys.readouterr().err
    assert main(["identify", "--data", str(root), "--out", str(out), "--max-windows", "0"]) == 2
    assert main(["identify", "--data", str(root), "--out", str(out), "--address", "x"]) == 2

    aug = tmp_path / "aug"
    base = ["augment", "--data", str(root), "--scene", "ROAD", "--out", str(aug)]
    assert main(base + ["--frame0", "30", "--target", "99"]) == 2
    assert "'99'" in capsys.readouterr().err
    assert main(base + ["--frame0", "59", "--target", "1"]) == 2
    assert "outside recording" in capsys.readouterr().err
    assert main(base + ["--frame0", "30", "--target", "P1"]) == 2
    assert main(base + ["--frame0", "50", "--target", "1", "--seed", "0"]) == 0
    assert (aug / "augmentation.json").is_file()
    import json

    assert json.loads((aug / "augmentation.json").read_text())["parameters"]["family"] == \
        "crossing"
    par = tmp_path / "aug_parallel"
    assert main(["augment", "--data", str(root), "--scene", "ROAD", "--out", str(par),
                 "--frame0", "50", "--target", "1", "--occluder", "parallel"]) == 0
    assert json.loads((par / "augmentation.json").read_text())["parameters"]["family"] == \
        "parallel"
    # The output is a data root every command reads.
    again = tmp_path / "idx2"
    assert main(["identify", "--data", str(aug), "--out", str(again), "--workers", "1",
                 "--no-progress"]) == 0
    rows = read_index(again / "criticality.csv")
    assert any("PA1" in r["unseen_collider_ids"] for r in rows if r["frame0"] == "50")


def test_cli_parsers_build_standalone():
    import argparse

    from cobev.cli import augment, identify

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    identify.add_parser(sub)
    augment.add_parser(sub)
    a = parser.parse_args(["identify", "--scene", "A", "B", "--engine", "ray", "--out", "d"])
    assert a.scene == ["A", "B"] and a.engine == "ray" and a.run is identify.run
    b = parser.parse_args(["augment", "--scene", "S", "--frame0", "5", "--target", "3",
                           "--out", "d"])
    assert b.recording == "0" and b.seed == 0 and b.occluder == "crossing"
    c = parser.parse_args(["identify", "--augment", "--occluder", "parallel", "--out", "d"])
    assert c.occluder == "parallel"
    with pytest.raises(SystemExit):
        parser.parse_args(["identify", "--occluder", "diagonal", "--out", "d"])
    with pytest.raises(ValueError, match="occluder"):
        MiningConfig(occluder="diagonal")
