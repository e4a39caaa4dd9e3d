"""Held-out comparison of persist / cv / ctrv / cnn: metrics by hand, the per-location table."""

import json

import numpy as np
import pytest

from cobev.classes import BevClass
from cobev.forecast import ForecastConfig, ForecastNet, save_forecaster
from cobev.forecast.dataset import ForecastSamples
from cobev.forecast.heldout import confusions, main, occupied_table, predict, report
from cobev.forecast.metrics import occupied_iou

EMP, OCC = int(BevClass.EMPTY), int(BevClass.OCCUPIED)


def test_occupied_iou_worked_by_hand():
    cm = np.zeros((4, 4), np.int64)
    cm[OCC, OCC] = 6  # hits
    cm[OCC, EMP] = 2  # missed OCCUPIED
    cm[EMP, OCC] = 4  # false OCCUPIED
    cm[EMP, EMP] = 100
    assert occupied_iou(cm) == pytest.approx(6 / 12)
    assert np.isnan(occupied_iou(np.eye(4, dtype=np.int64) * (1 - np.eye(4)[OCC])))


def _moving_box_samples() -> ForecastSamples:
    """One 32 x 32 sample: a 2 x 4 box moving one column per frame (inputs t = -2, -1, 0)."""
    def frame(t):
        f = np.zeros((32, 32), np.uint8)
        f[4:6, 8 + t : 12 + t] = OCC
        return f

    x = np.stack([frame(t) for t in (-2, -1, 0)])[None]
    y = np.stack([frame(t) for t in (1, 2, 3, 4)])[None]
    return ForecastSamples(x, y, np.zeros(1, np.int64), np.zeros(1, np.int64))


def test_cv_beats_persist_on_a_moving_box():
    s = _moving_box_samples()
    cv = predict("cv", s.x, 4, [-2, -1, 0])
    np.testing.assert_array_equal(cv == OCC, s.y == OCC)
    cms = confusions(None, s, predictors=("persist", "cv"), frame_offsets=[-2, -1, 0])
    r = report(cms)
    assert r["cv"]["all_steps"]["iou_occupied"] == 1.0
    # persist keeps the box at columns 8-11: at step k it overlaps the truth on 4 - k columns
    # of 4 + k in the union (2 rows each): (6 + 4 + 2 + 0) / (10 + 12 + 14 + 16) = 12 / 52.
    assert occupied_iou(cms["persist"].sum(0)) == pytest.approx((6 + 4 + 2 + 0) / (10 + 12 + 14 + 16))
    assert occupied_iou(cms["persist"][-1]) == 0.0
    table = occupied_table({"toy": {"num_samples": 1, "confusions": cms}}, ["persist", "cv", "cnn"])
    assert "| toy | 1 | 0.000 / 0.231 | 1.000 / 1.000 | - |" in table
    with pytest.raises(KeyError):
        predict("nope", s.x, 1, [-2, -1, 0])


def test_by_location_with_lolo_weights_pools_the_locations(interaction_root, tmp_path):
    root = interaction_root / "DR-v1_0"
    scenes = ["DR_DEU_Roundabout_OF", "DR_USA_Roundabout_EP"]
    save_forecaster(tmp_path / "lolo" / scenes[0] / "forecaster.pt", ForecastNet(ForecastConfig()),
                    ForecastConfig(), {"heldout_scenes": [scenes[0]]})
    out = tmp_path / "ho.json"
    assert main(["--data", str(root), "--by-location", "--scenes", *scenes, "--no-synthetic",
                 "--lolo-weights", str(tmp_path / "lolo"), "--scenarios-per-recording", "2",
                 "--predictors", "persist", "cv", "--out", str(out)]) == 0
    res = json.loads(out.read_text())["sets"]
    assert list(res) == [*scenes, "pooled locations"]
    assert "cnn_lolo" in res[scenes[0]] and "cnn_lolo" not in res[scenes[1]]
    assert res["pooled locations"]["num_samples"] == sum(res[s]["num_samples"] for s in scenes)
    assert res[scenes[0]]["num_samples"] > 0
    md = out.with_suffix(".md").read_text()
    assert "cv: 1 s / all" in md and "cnn_lolo: 1 s / all" in md and "pooled locations" in md
    assert not list(tmp_path.glob("*.tmp"))
