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
