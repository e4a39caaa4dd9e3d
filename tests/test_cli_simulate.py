"""`cobev simulate` end to end on the real roundabout recording (read in place)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cobev.classes import BevClass
from cobev.cli.main import main


@pytest.fixture(scope="module")
def sim_out(interaction_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    rc = main([
        "simulate", "--data", str(interaction_root / "DR-v1_0"), "--scene", "DR_DEU_Roundabout_OF",
        "--frame", "136", "--out", str(out), "--force",
    ])
    assert rc == 0
    return out


def test_summary_matches_scans(sim_out):
    summary = json.loads((sim_out / "summary.json").read_text())
    assert summary["frame"] == 136
    assert summary["lidar"] == {"range_m": 40.0, "num_rays": 720}
    assert summary["grid"] == {"shape": [160, 160], "resolution_m": 0.5}
    # The busiest frame of the recording holds 9 vehicles.
    assert len(summary["agents"]) == 9
    for tid, agent in summary["agents"].items():
        data = np.load(sim_out / agent["scan"])
        assert data["bev"].shape == (160, 160) and data["bev"].dtype == np.uint8
        assert data["angles_rad"].shape == data["ranges_m"].shape == data["hit_ids"].shape == (720,)
        hit = data["hit_ids"] != ""
        # A ray hits something exactly when its range is finite, and what it hits is listed visible.
        assert np.array_equal(hit, np.isfinite(data["ranges_m"]))
        assert set(data["hit_ids"][hit]) == set(agent["visible_ids"])
        assert tid not in agent["visible_ids"]
        # The sensor maps to the grid centre; the cells at the corners are beyond 40 m.
        m = np.array(agent["cell_from_world"])
        row, col, _ = m @ np.array([*agent["sensor"], 1.0])
        assert row == pytest.approx(80.0) and col == pytest.approx(80.0)
        assert data["bev"][0, 0] == BevClass.OUT_OF_RANGE
        assert np.all(data["ranges_m"][hit] <= 40.0)
    assert (sim_out / "frame.png").stat().st_size > 20_000


def test_simulate_rejects_frame_outside_recording(interaction_root, tmp_path, capsys):
    rc = main([
        "simulate", "--data", str(interaction_root / "DR-v1_0"), "--scene", "DR_DEU_Roundabout_OF",
        "--frame", "999999", "--out", str(tmp_path / "o"),
    ])
    assert rc == 2
    err = capsys.readouterr().err
    assert "frame 999999 is outside recording DR_DEU_Roundabout_OF/000" in err
    assert not (tmp_path / "o").exists()


def test_simulate_rejects_unknown_track(interaction_root, tmp_path, capsys):
    rc = main([
        "simulate", "--data", str(interaction_root / "DR-v1_0"), "--scene", "DR_DEU_Roundabout_OF",
        "--frame", "136", "--agents", "3,nope", "--out", str(tmp_path / "o"),
    ])
    assert rc == 2
    assert "track id 'nope' is not in recording" in capsys.readouterr().err


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "root"
    assert main(["synth", "--out", str(root), "--duration-s", "20"]) == 0
    return root


@pytest.mark.parametrize("scene", ["SYN_Intersection", "SYN_Roundabout", "SYN_Merge"])
def test_simulate_each_synthetic_scene(synth_root, scene, tmp_path):
    out = tmp_path / scene
    assert main(["simulate", "--data", str(synth_root), "--scene", scene, "--frame", "150",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["agents"], scene
    classes = set()
    for agent in summary["agents"].values():
        bev = np.load(out / agent["scan"])["bev"]
        classes |= set(np.unique(bev).tolist())
    # Busy synthetic traffic: every class occurs in some agent's raster.
    assert classes == {0, 1, 2, 3}
    assert (out / "frame.png").is_file()


def test_simulate_reports_malformed_csv_with_file_and_line(synth_root, tmp_path, capsys):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(synth_root, bad)
    csv = bad / "recorded_trackfiles" / "SYN_Merge" / "vehicle_tracks_000.csv"
    lines = csv.read_text().splitlines()
    fields = lines[4].split(",")
    fields[4] = "north"  # x of the 4th data row
    lines[4] = ",".join(fields)
    csv.write_text("\n".join(lines) + "\n")
    rc = main(["simulate", "--data", str(bad), "--scene", "SYN_Merge", "--frame", "5",
               "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "vehicle_tracks_000.csv" in err and "line 5" in err and "'x'" in err
