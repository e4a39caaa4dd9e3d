"""`cobev train` with data roots: whole locations held out, leave-one-location-out, guards."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cobev.cli.main import main
from cobev.forecast import load_forecaster, load_metadata
from cobev.forecast.dataset import ForecastSamples

SCENES = ("SYN_Intersection", "SYN_Merge")
QUICK = ["--synthetic-seeds", "0", "--scenarios-per-recording", "2", "--epochs", "1",
         "--batch-size", "4", "--time-limit-s", "2", "--threads", "1", "--quiet"]


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory) -> Path:
    """A two-location INTERACTION-format root (synthetic scenes, seed 7, 8 s each)."""
    from cobev.data.synthetic import write_synthetic_root

    return write_synthetic_root(tmp_path_factory.mktemp("root"), seed=7, duration_s=8.0, scenes=SCENES)


def test_holdout_scene_validates_on_that_location_only(tiny_root, tmp_path):
    out = tmp_path / "run"
    assert main(["train", "--data", str(tiny_root), "--holdout-scene", "SYN_Merge", *QUICK,
                 "--out", str(out)]) == 0
    n = {s: len(ForecastSamples.load(out / f"samples_{s}.npz")) for s in SCENES}
    assert n["SYN_Merge"] > 0 and n["SYN_Intersection"] > 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["heldout_scenes"] == ["SYN_Merge"]
    assert metrics["num_val"] == n["SYN_Merge"] and metrics["num_train"] == n["SYN_Intersection"]
    # The weights load as evaluate / serve --weights do, and say what they were trained on.
    model, cfg = load_forecaster(out / "forecaster.pt")
    assert cfg.horizon == 10
    meta = load_metadata(out / "forecaster.pt")
    assert meta["heldout_scenes"] == ["SYN_Merge"] and meta["locations"] == n
    # Sources are distinct across locations (the time-block split and seeding rely on it).
    a, b = (set(ForecastSamples.load(out / f"samples_{s}.npz").source.tolist()) for s in SCENES)
    assert not a & b


def test_lolo_writes_one_model_per_location(tiny_root, tmp_path):
    out = tmp_path / "lolo"
    assert main(["train", "--data", str(tiny_root), "--lolo", *QUICK, "--out", str(out)]) == 0
    summary = json.loads((out / "lolo.json").read_text())
    assert sorted(summary) == sorted(SCENES)
    for scene in SCENES:
        meta = load_metadata(out / scene / "forecaster.pt")
        assert meta["heldout_scenes"] == [scene]
        other = next(s for s in SCENES if s != scene)
        assert meta["num_train"] == meta["locations"][other]


def test_evaluate_forecasts_each_location_with_the_model_that_never_saw_it(tiny_root, tmp_path,
                                                                          capsys):
    lolo = tmp_path / "lolo"
    assert main(["train", "--data", str(tiny_root), "--lolo", *QUICK, "--twins-per-recording", "0",
                 "--out", str(lolo)]) == 0
    out = tmp_path / "t1"
    common = ["evaluate", "--data", str(tiny_root), "--max-per-recording", "1",
              "--augment-per-recording", "0", "--quiet"]
    main([*common, "--lolo-weights", str(lolo), "--out", str(out)])
    meta = json.loads((out / "scenarios.json").read_text())
    assert meta["weights_by_scene"] == {s: str(lolo / s / "forecaster.pt") for s in SCENES}
    # A location without its left-out model is refused, naming the file it looked for.
    (lolo / "SYN_Merge" / "forecaster.pt").unlink()
    capsys.readouterr()
    assert main([*common, "--lolo-weights", str(lolo), "--out", str(tmp_path / "t2")]) == 2
    assert "SYN_Merge/forecaster.pt" in capsys.readouterr().err
    assert main([*common, "--lolo-weights", str(lolo), "--forecaster", "cv",
                 "--out", str(tmp_path / "t3")]) == 2


def test_train_refuses_bad_requests(tiny_root, tmp_path, capsys):
    cases = [
        (["--lolo"], "--lolo needs --data"),
        (["--data", str(tiny_root), "--holdout-scene", "NOPE"], "NOPE"),
        (["--data", str(tiny_root), "--lolo", "--holdout-scene", "SYN_Merge"], "exclude"),
    ]
    for extra, message in cases:
        out = tmp_path / "x"
        assert main(["train", *extra, *QUICK, "--out", str(out)]) == 2
        assert message in capsys.readouterr().err
    # Weights trained on --data never go into the source checkout (unless git ignores the path).
    repo = Path(__file__).resolve().parents[1]
    inside = repo / "assets" / "real-weights-test"
    assert main(["train", "--data", str(tiny_root), *QUICK, "--out", str(inside)]) == 2
    assert "inside the source checkout" in capsys.readouterr().err
    assert not inside.exists()
