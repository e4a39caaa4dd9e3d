"""Hostile weights and tampered caches (issue 24).

Weights: every hostile checkpoint is built at test time (``torch.save`` in ``tmp_path``) from the
shipped ``assets/forecaster.pt`` and must be refused by the one validating loader
(``cobev.forecast.io.load_forecaster``) with one ``DataError`` line naming the file and the
first thing wrong; through the CLI (``cobev evaluate --weights / --lolo-weights``, ``cobev serve
--weights``, ``python -m cobev.forecast.heldout --weights``) that is exit 2, one error line, no
traceback. Caches: the built-in synthetic root and the dashboard's index cache carry a content
fingerprint written last; tampered after writing, each is rebuilt (the answer as before) and a
warning says so.
"""

from __future__ import annotations

import functools
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from cobev.data.errors import DataError, DataWarning
from cobev.forecast import io as fio
from cobev.forecast.io import DEFAULT_WEIGHTS, load_forecaster

SCENE = "SYN_Merge"


def shipped() -> dict:
    """A fresh copy of the shipped checkpoint's payload."""
    return torch.load(DEFAULT_WEIGHTS, map_location="cpu", weights_only=True)


def _floats(p: dict, fn) -> dict:
    p["state_dict"] = {k: fn(v) if v.is_floating_point() else v for k, v in p["state_dict"].items()}
    return p


def _set(p: dict, where: str, key, value) -> dict:
    (p if where == "top" else p[where])[key] = value
    return p


def _drop(p: dict, key: str) -> dict:
    del p["state_dict"][key]
    return p


def _one_inf(p: dict) -> dict:
    p["state_dict"]["dec1.0.weight"].view(-1)[7] = math.inf
    return p


def _neg_var(p: dict) -> dict:
    p["state_dict"]["enc2.1.running_var"][3] = -1.0
    return p


#: name -> (edit of the shipped payload, or raw bytes; pattern of the refusal).
HOSTILE = {
    "extra-key": (lambda p: _set(p, "state_dict", "extra.weight", torch.zeros(3)),
                  r"unexpected tensor 'extra\.weight'"),
    "missing-key": (lambda p: _drop(p, "head.bias"), r"no tensor 'head\.bias'"),
    "wrong-shape": (lambda p: _set(p, "state_dict", "head.weight", torch.zeros(41, 16, 1, 1)),
                    r"'head\.weight'\] has shape \(41, 16, 1, 1\).*needs \(40, 16, 1, 1\)"),
    "other-horizon": (lambda p: _set(p, "config", "horizon", 5), r"has shape .*horizon 5"),
    "other-channels": (lambda p: _set(p, "config", "channels", [8, 16, 32]),
                       r"has shape .*channels \[8, 16, 32\]"),
    "other-input-frames": (lambda p: _set(p, "config", "input_frames", [-10, 0]),
                           r"has shape .*2 input frames"),
    "config-string": (lambda p: _set(p, "top", "config", "horizon=10"),
                      r"config must be a dict, got str"),
    "config-int": (lambda p: _set(p, "top", "config", 7), r"config must be a dict, got int"),
    "config-field-string": (lambda p: _set(p, "config", "horizon", "10"),
                            r"config horizon must be an integer"),
    "config-unknown-field": (lambda p: _set(p, "config", "depth", 9), r"unknown field 'depth'"),
    "huge-channels": (lambda p: _set(p, "config", "channels", [100_000] * 3),
                      r"config channels value 100000 is outside \[1, 1024\]"),
    "too-many-parameters": (lambda p: _set(p, "config", "channels", [1000] * 3),
                            r"ask for [\d,]+ parameters, more than"),
    "all-nan": (lambda p: _floats(p, lambda t: torch.full_like(t, math.nan)),
                r"non-finite value\(s\) \(NaN or inf\)"),
    "one-inf": (_one_inf, r"'dec1\.0\.weight'\] holds 1 non-finite"),
    "float64": (lambda p: _floats(p, lambda t: t.double()), r"dtype torch\.float64, expected"),
    "negative-variance": (_neg_var, r"'enc2\.1\.running_var'\] holds a negative variance"),
    "state-dict-a-list": (lambda p: _set(p, "top", "state_dict", [1, 2]),
                          r"state_dict must be a dict of tensors, got list"),
    "not-a-checkpoint": (b"not a checkpoint\n", r"not a loadable weights file"),
    "empty-file": (b"", r"not a loadable weights file"),
    "plain-list": ([1, 2, 3], r"not a cobev-forecaster-v1 file"),
}


def write_hostile(name: str, path: Path) -> Path:
    edit, _ = HOSTILE[name]
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(edit, bytes):
        path.write_bytes(edit)
    elif isinstance(edit, list):
        torch.save(edit, path)
    else:
        torch.save(edit(shipped()), path)
    return path


def assert_refused(exc: BaseException, path: Path, pattern: str) -> None:
    import re

    msg = str(exc)
    assert isinstance(exc, DataError), f"{type(exc).__name__}: {msg}"
    assert "\n" not in msg and msg.startswith(f"{path}: "), msg
    assert re.search(pattern, msg), msg


@pytest.mark.parametrize("name", list(HOSTILE))
def test_hostile_checkpoint_is_refused_in_one_line(name, tmp_path, monkeypatch):
    built = []
    real = fio.ForecastNet

    def spy(cfg):  # every model built must be on the meta device (nothing allocated)
        built.append(str(torch.get_default_device()))
        return real(cfg)

    monkeypatch.setattr(fio, "ForecastNet", spy)
    path = write_hostile(name, tmp_path / f"{name}.pt")
    with pytest.raises(Exception) as err:  # noqa: PT011 - its type is asserted below
        load_forecaster(path)
    assert_refused(err.value, path, HOSTILE[name][1])
    assert all(d == "meta" for d in built), built  # refused before any real model was allocated
    with pytest.raises(DataError, match=r"^" + str(path).replace(".", r"\.")):
        fio.load_metadata(path)


def test_the_shipped_weights_pass_and_are_checked_too(tmp_path, monkeypatch):
    model, cfg = load_forecaster()
    assert cfg.horizon == 10
    # The default path goes through the same check: NaN weights in its place are refused.
    bad = write_hostile("all-nan", tmp_path / "assets" / "forecaster.pt")
    monkeypatch.setattr(fio, "DEFAULT_WEIGHTS", bad)
    with pytest.raises(DataError, match="non-finite"):
        load_forecaster()
    # ... and the pipeline's "auto" forecaster falls back to the truth instead of using them.
    from cobev.pipeline import PipelineSettings
    from cobev.pipeline.forecasts import resolve_forecaster

    nan = write_hostile("all-nan", tmp_path / "nan-auto.pt")
    assert resolve_forecaster(PipelineSettings(forecaster="auto", weights=str(nan))) == "truth"
    monkeypatch.undo()
    assert fio.pipeline_mismatch(cfg) is None  # the shipped model serves the pipeline
    load_forecaster(None, for_pipeline=True)


def test_file_size_is_bounded_before_reading(tmp_path, monkeypatch):
    path = tmp_path / "big.pt"
    torch.save(shipped(), path)
    monkeypatch.setattr(fio, "MAX_FILE_BYTES", 1000, raising=False)

    def no_read(*a, **k):
        raise AssertionError("torch.load called on a file over the size bound")

    monkeypatch.setattr(fio.torch, "load", no_read)
    with pytest.raises(DataError) as err:
        load_forecaster(path)
    assert_refused(err.value, path, r"[\d,]+ bytes, more than the 1,000")


def test_a_self_consistent_model_of_another_horizon_is_refused_by_the_pipeline(tmp_path):
    from cobev.forecast import ForecastConfig, ForecastNet, save_forecaster

    path = save_forecaster(tmp_path / "h3.pt", ForecastNet(ForecastConfig(prior="ctrv", horizon=3)))
    load_forecaster(path)  # a valid forecaster in itself
    with pytest.raises(DataError) as err:
        load_forecaster(path, for_pipeline=True)
    assert_refused(err.value, path, r"forecasts 3 steps, the pipeline plans 10")


def test_training_checkpoints_load_back_through_the_check(tmp_path):
    """What ``cobev train`` writes (forecaster.pt, checkpoint.pt: ``save_forecaster``) passes the
    loader; a damaged one does not (there is no resume reading checkpoint.pt back today)."""
    from cobev.forecast import ForecastConfig, ForecastNet, save_forecaster

    cfg = ForecastConfig(input_frames=(-4, -2, 0), horizon=3, grid=(32, 32), channels=(8, 16, 16))
    path = save_forecaster(tmp_path / "checkpoint.pt", ForecastNet(cfg), metadata={"epoch": 0})
    assert load_forecaster(path)[1] == cfg and fio.load_metadata(path) == {"epoch": 0}
    p = torch.load(path, weights_only=True)
    p["state_dict"]["head.bias"][0] = math.nan
    torch.save(p, path)
    with pytest.raises(DataError, match="'head.bias'.*non-finite"):
        load_forecaster(path)


# ---------------------------------------------------------------------------------- the CLI
@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory) -> Path:
    """One short synthetic scene (the CLI refuses bad weights before any scenario is run)."""
    from cobev.data.synthetic import write_synthetic_root

    return write_synthetic_root(tmp_path_factory.mktemp("tiny") / "root", seed=0, duration_s=8.0,
                                scenes=(SCENE,))


def cli(argv: list[str], capsys) -> tuple[int, str]:
    from cobev.cli.main import main

    capsys.readouterr()
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out + cap.err


def assert_cli_refused(rc: int, text: str, cmd: str, path: Path, pattern: str) -> None:
    import re

    errors = [ln for ln in text.splitlines() if f"cobev {cmd}: error:" in ln]
    assert rc == 2 and "Traceback" not in text, text
    assert len(errors) == 1 and str(path) in errors[0] and re.search(pattern, errors[0]), text


@pytest.mark.parametrize("name", ["all-nan", "extra-key", "config-string", "huge-channels",
                                  "other-horizon"])
def test_evaluate_weights_exit_2(name, tiny_root, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    path = write_hostile(name, tmp_path / f"{name}.pt")
    rc, text = cli(["evaluate", "--data", str(tiny_root), "--weights", str(path), "--out",
                    str(tmp_path / "out"), "--max-scenarios", "1", "--augment-per-recording", "0",
                    "--quiet"], capsys)
    assert_cli_refused(rc, text, "evaluate", path, HOSTILE[name][1])


def test_evaluate_weights_of_another_horizon_exit_2(tiny_root, tmp_path, capsys, monkeypatch):
    from cobev.forecast import ForecastConfig, ForecastNet, save_forecaster

    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    path = save_forecaster(tmp_path / "h3.pt", ForecastNet(ForecastConfig(prior="ctrv", horizon=3)))
    rc, text = cli(["evaluate", "--data", str(tiny_root), "--weights", str(path), "--out",
                    str(tmp_path / "out"), "--max-scenarios", "1", "--quiet"], capsys)
    assert_cli_refused(rc, text, "evaluate", path, r"forecasts 3 steps, the pipeline plans 10")


@pytest.mark.parametrize("name", ["all-nan", "wrong-shape"])
def test_evaluate_lolo_weights_exit_2(name, tiny_root, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    path = write_hostile(name, tmp_path / "lolo" / SCENE / "forecaster.pt")
    rc, text = cli(["evaluate", "--data", str(tiny_root), "--lolo-weights", str(tmp_path / "lolo"),
                    "--out", str(tmp_path / "out"), "--max-scenarios", "1",
                    "--augment-per-recording", "0", "--quiet"], capsys)
    assert_cli_refused(rc, text, "evaluate", path, HOSTILE[name][1])


@pytest.mark.parametrize("name", ["all-nan", "config-int"])
def test_serve_weights_exit_2(name, tiny_root, tmp_path, capsys, monkeypatch):
    from cobev_app import server

    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(server, "_block", lambda dash: None)  # never wait for Ctrl-C
    path = write_hostile(name, tmp_path / f"{name}.pt")
    rc, text = cli(["serve", "--data", str(tiny_root), "--port", "0", "--weights", str(path)],
                   capsys)
    assert_cli_refused(rc, text, "serve", path, HOSTILE[name][1])
    assert "cobev dashboard on" not in text  # refused before anything was bound


def test_heldout_weights_exit_2(tmp_path):
    path = write_hostile("all-nan", tmp_path / "nan.pt")
    env = {**os.environ, "COBEV_CACHE": str(tmp_path / "cache")}
    proc = subprocess.run(
        [sys.executable, "-m", "cobev.forecast.heldout", "--weights", str(path), "--no-synthetic",
         "--out", str(tmp_path / "out.json")],
        capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 2 and "Traceback" not in text, text
    errors = [ln for ln in text.splitlines() if "error:" in ln]
    assert len(errors) == 1 and str(path) in errors[0] and "non-finite" in errors[0], text
    assert not (tmp_path / "out.json").exists()


# ----------------------------------------------------------------------------------- caches
def _digests(root: Path) -> dict[str, str]:
    """{relative path: sha256} of the data files under ``root`` (the stamp left out)."""
    import hashlib

    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and not p.name.startswith(".cobev-")}


def test_tampered_synthetic_root_is_regenerated(tmp_path, monkeypatch):
    import warnings

    import cobev.data.synthetic as synth
    from cobev.data.root import default_data_root

    monkeypatch.setenv("COBEV_CACHE", str(tmp_path))
    # One short scene instead of the three full ones: the fingerprint is what is under test.
    monkeypatch.setattr(synth, "write_synthetic_root", functools.partial(
        synth.write_synthetic_root, duration_s=10.0, scenes=("SYN_Merge", "SYN_Roundabout")))
    root = default_data_root()
    good = _digests(root)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an untouched root is reused silently
        assert default_data_root() == root
    tracks = root / "recorded_trackfiles"
    veh = tracks / "SYN_Merge" / "vehicle_tracks_000.csv"
    lines = veh.read_text().splitlines(keepends=True)
    veh.write_text("".join(lines[:-40]))  # rows dropped: the simulation would see less
    (tracks / "SYN_Roundabout" / "pedestrian_tracks_000.csv").unlink(missing_ok=True)
    (root / "maps" / "SYN_Extra.osm_xy").write_text("<osm/>")
    with pytest.warns(DataWarning, match="synthetic root") as rec:
        assert default_data_root() == root
    message = str(rec[0].message)
    assert "changed since it was written: recorded_trackfiles/SYN_Merge/vehicle_tracks_000.csv" \
        in message and "maps/SYN_Extra.osm_xy" in message and "rebuilding it" in message
    assert _digests(root) == good  # regenerated: the same root as before, byte for byte
    # A root written before fingerprints existed (no stamp) is regenerated once too.
    (root / ".cobev-content.json").unlink()
    with pytest.warns(DataWarning, match="no content fingerprint"):
        default_data_root()
    assert _digests(root) == good


def test_tampered_index_cache_is_mined_again(tiny_root, tmp_path, monkeypatch, caplog):
    from cobev_app.model import index as idx
    from cobev_app.model.catalog import Catalog

    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    first = Catalog([tiny_root], quick_windows=2).entries()
    assert first
    cached = next((tmp_path / "cache" / "dashboard-index").glob("*/criticality.csv"))
    good = cached.read_bytes()
    caplog.clear()
    assert Catalog([tiny_root], quick_windows=2).entries() == first  # read back, no warning
    assert not [r for r in caplog.records if "cached scenario index" in r.getMessage()]
    lines = good.decode().splitlines(keepends=True)
    cached.write_text("".join(lines[:-1]))  # a row removed after it was written
    caplog.clear()
    again = Catalog([tiny_root], quick_windows=2).entries()
    assert again == first  # mined again: the right answer
    assert cached.read_bytes() == good
    said = [r.getMessage() for r in caplog.records if "cached scenario index" in r.getMessage()]
    assert len(said) == 1 and "changed since it was written: criticality.csv" in said[0] \
        and "mining it again" in said[0], said
    assert idx.quick_index_dir(tiny_root, idx.quick_config(Catalog([tiny_root]).window, 0, 2)) \
        == cached.parent
