"""Results that know where they came from, and writes that never destroy: identify resume
fingerprints, torn rows, Ctrl-C, the --force rule, outputs vs inputs, a full disk, zip roots,
the dashboard's export and its index cache."""

from __future__ import annotations

import io
import json
import os
import resource
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_mining import _tiny_root

from cobev.cli.main import main
from cobev.scenarios import mining

IDENTIFY = ["identify", "--workers", "1", "--no-progress"]


def _index(out: Path) -> str:
    return (out / "criticality.csv").read_text()


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_resume_refuses_another_seed_or_changed_data(tmp_path, make_recording, capsys):
    root = _tiny_root(tmp_path / "root", make_recording)
    out, fresh = tmp_path / "out", tmp_path / "fresh"
    assert main([*IDENTIFY, "--data", str(root), "--out", str(out)]) == 0
    first = _index(out)
    assert main([*IDENTIFY, "--data", str(root), "--out", str(out)]) == 0  # same inputs: resumes
    assert _index(out) == first
    capsys.readouterr()
    assert main([*IDENTIFY, "--data", str(root), "--out", str(out), "--seed", "7"]) == 2
    err = capsys.readouterr().err
    assert "holds rows of another run (config" in err and "seed=0" in err and "seed=7" in err
    assert _index(out) == first  # refused: untouched
    assert main([*IDENTIFY, "--data", str(root), "--out", str(out), "--seed", "7", "--force"]) == 0
    assert main([*IDENTIFY, "--data", str(root), "--out", str(fresh), "--seed", "7"]) == 0
    assert _index(out) == _index(fresh)  # a fresh start, not a merge
    # The same folder name, other data (a car moved by 1 m): refused, naming the file.
    veh = root / "recorded_trackfiles" / "ROAD" / "vehicle_tracks_000.csv"
    lines = veh.read_text().splitlines(keepends=True)
    cells = lines[1].split(",")
    cells[4] = repr(float(cells[4]) + 1.0)  # x of the first row
    lines[1] = ",".join(cells)
    veh.write_text("".join(lines))
    capsys.readouterr()
    assert main([*IDENTIFY, "--data", str(root), "--out", str(fresh), "--seed", "7"]) == 2
    assert "data changed: recorded_trackfiles/ROAD/vehicle_tracks_000.csv" in capsys.readouterr().err


def test_torn_rows_are_dropped_and_redone(tmp_path, make_recording):
    root = _tiny_root(tmp_path / "root", make_recording)
    out = tmp_path / "out"
    cfg = mining.MiningConfig(max_windows=6)
    mining.mine(root, out, cfg=cfg, workers=1, progress=False)
    whole = _index(out)
    lines = whole.splitlines(keepends=True)
    assert len(lines) >= 4
    unseen = lines[0].split(",").index("n_collide_unseen")
    for torn in (
        "".join(lines[:-1]) + lines[-1].rstrip("\n"),  # the last field lost its newline
        "".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2],  # cut mid-row
        "".join(lines[:2]) + ",".join(  # a count that is not a number, mid-file
            ("x1" if i == unseen else f) for i, f in enumerate(lines[2].split(","))) + "".join(lines[3:]),
    ):
        (out / "criticality.csv").write_text(torn)
        assert len(mining.read_index(out / "criticality.csv")) == len(lines) - 2
        mining.mine(root, out, cfg=cfg, workers=1, progress=False)
        assert _index(out) == whole


def test_ctrl_c_keeps_every_finished_row(tmp_path, make_recording, monkeypatch, capsys):
    root = _tiny_root(tmp_path / "root", make_recording)
    whole_out, out = tmp_path / "whole", tmp_path / "out"
    args = [*IDENTIFY, "--data", str(root), "--max-windows", "5"]
    assert main(args + ["--out", str(whole_out)]) == 0
    real, calls = mining.identify, []

    def interrupted(*a, **k):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(mining, "identify", interrupted)
    capsys.readouterr()
    assert main(args + ["--out", str(out)]) == 130
    assert "interrupted; 3 finished rows kept" in capsys.readouterr().err
    kept = mining.read_index(out / "criticality.csv")
    whole = mining.read_index(whole_out / "criticality.csv")
    assert len(kept) == 3 and all(r in whole for r in kept)
    assert (out / "histogram.csv").is_file()
    monkeypatch.setattr(mining, "identify", real)
    assert main(args + ["--out", str(out)]) == 0  # resumes the rest
    assert _index(out) == _index(whole_out)


def _long_root(path, make_recording, seconds: int = 30):
    """A v1.0 root 'ROAD': five cars driving east on the two-lane road for ``seconds`` (30 s: over
    a thousand windows, a dozen tasks), so that a real `cobev identify` is still
    mining when interrupted."""
    from test_augment import _road

    from cobev.data.writer import write_map, write_recording

    f = np.arange(1, 10 * seconds + 1)
    t = f * 0.1
    tracks = [{"id": str(10 + i), "type": "car", "length": 4.5, "width": 1.9, "frames": f,
               "state": np.stack([-100 + 12 * i + 6 * t, 0 * t, 0 * t, 6 + 0 * t, 0 * t], axis=1)}
              for i in range(5)]
    write_recording(make_recording(tracks, scene="ROAD"), path)
    (path / "maps").mkdir(exist_ok=True)
    write_map(_road(), path / "maps" / "ROAD.osm_xy")
    return path


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_on_a_real_process_pool(tmp_path, make_recording):
    """SIGINT to a real `cobev identify --workers 2` (its process group, as a terminal's
    Ctrl-C): exit 130, the finished rows are kept, and the resume gives the uninterrupted file."""
    import time

    # The signal must reach a process that is still mining: when a machine is fast enough to
    # finish the root before the first rows are seen, the same test runs on a longer root.
    # No --augment: the pool and its interruption are the same without twins, and a resume
    # with twins is checked in process (tests/test_mining.py); with them this test cost 40-80 s.
    for seconds in (30, 90, 240, 600):
        root = _long_root(tmp_path / f"root{seconds}", make_recording, seconds)
        out, whole = tmp_path / f"out{seconds}", tmp_path / f"whole{seconds}"
        cmd = [sys.executable, "-m", "cobev.cli.main", "identify", "--data", str(root),
               "--workers", "2", "--no-progress", "--stride", "1", "--no-crime"]
        # SIGINT as a terminal delivers it: the child starts with the default handler even
        # when an earlier test (e.g. one that started Ray) left this process ignoring SIGINT,
        # which a child would inherit (Python then installs no KeyboardInterrupt at all).
        proc = subprocess.Popen(cmd + ["--out", str(out)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True,
                                preexec_fn=_default_sigint)
        index = out / "criticality.csv"
        t0 = time.monotonic()
        # Interrupt as soon as the first finished rows are in the file (header + rows).
        while time.monotonic() - t0 < 120 and proc.poll() is None and not (
                index.is_file() and len(index.read_text().splitlines()) > 2):
            time.sleep(0.02)
        if proc.poll() is None:
            break
        proc.communicate(timeout=120)
    else:
        raise AssertionError("identify finished every root before it could be interrupted")
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "finished rows kept" in err
    rows = mining.read_index(index)
    assert rows
    assert all(mining._complete(r) for r in rows)
    assert subprocess.run(cmd + ["--out", str(out)], capture_output=True, timeout=300).returncode == 0
    assert subprocess.run(cmd + ["--out", str(whole)], capture_output=True, timeout=300).returncode == 0
    assert _index(out) == _index(whole)


def test_force_clears_only_what_the_command_wrote(tmp_path, make_recording, capsys):
    root = _tiny_root(tmp_path / "root", make_recording)
    out = tmp_path / "sim"
    sim = ["simulate", "--data", str(root), "--scene", "ROAD", "--frame", "30", "--out", str(out)]
    assert main(sim) == 0
    assert {p.name for p in out.glob("*.npz")} == {"1.npz", "2.npz", "3.npz", "5.npz"}
    (out / "notes.txt").write_text("mine")
    assert main(sim) == 2 and "earlier `cobev simulate` output" in capsys.readouterr().err
    assert main(sim + ["--agents", "3", "--force"]) == 0
    assert {p.name for p in out.glob("*.npz")} == {"3.npz"}  # no stale scans
    assert list(json.loads((out / "summary.json").read_text())["agents"]) == ["3"]
    assert (out / "notes.txt").read_text() == "mine"
    # identify does not write over a folder it did not write (a user's histogram).
    user = tmp_path / "user"
    user.mkdir()
    (user / "histogram.png").write_bytes(b"my figure")
    assert main([*IDENTIFY, "--data", str(root), "--out", str(user)]) == 2
    assert "holds no earlier `cobev identify` output" in capsys.readouterr().err
    assert (user / "histogram.png").read_bytes() == b"my figure"


def test_no_output_into_or_around_an_input(tmp_path, make_recording, capsys):
    root = _tiny_root(tmp_path / "root", make_recording)
    before = _files(root)
    aug = ["augment", "--data", str(root), "--scene", "ROAD", "--frame0", "50", "--target", "1"]
    for out, why in ((root, "is or contains the input"), (tmp_path, "is or contains the input"),
                     (root / "maps", "inside the data folders"),
                     (root / "recorded_trackfiles" / "ROAD" / "x", "inside the data folders")):
        for cmd in (aug, [*IDENTIFY, "--data", str(root)],
                    ["evaluate", "--data", str(root), "--max-scenarios", "1"]):
            assert main(cmd + ["--out", str(out), "--force"]) == 2
            assert why in capsys.readouterr().err
    assert _files(root) == before


def _limited(limit: int):
    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def test_a_full_disk_leaves_the_old_output(tmp_path, make_recording):
    """A file-size limit (RLIMIT_FSIZE) stands in for a full disk: the write of frame.png fails.
    One error line, exit 2, and --out holds the earlier complete output, byte for byte."""
    root = _tiny_root(tmp_path / "root", make_recording)
    out = tmp_path / "sim"
    base = [sys.executable, "-m", "cobev.cli.main", "simulate", "--data", str(root), "--scene",
            "ROAD", "--frame", "30", "--out", str(out)]
    assert subprocess.run(base, capture_output=True, timeout=300).returncode == 0
    before = _files(out)
    proc = subprocess.run(base + ["--frame", "31", "--force"], capture_output=True, text=True,
                          timeout=300, preexec_fn=_limited(40_000))
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and "error: File too large" in proc.stderr
    assert _files(out) == before and not list(out.glob(".cobev-stage-*"))
    # identify: the index grows row by row; a failed append leaves complete rows to resume.
    idx_out, whole = tmp_path / "idx", tmp_path / "whole"
    cmd = [sys.executable, "-m", "cobev.cli.main", "identify", "--data", str(root), "--workers",
           "1", "--no-progress", "--stride", "1", "--no-crime"]
    proc = subprocess.run(cmd + ["--out", str(idx_out)], capture_output=True, text=True,
                          timeout=300, preexec_fn=_limited(3_000))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert subprocess.run(cmd + ["--out", str(idx_out)], capture_output=True, timeout=300).returncode == 0
    assert subprocess.run(cmd + ["--out", str(whole)], capture_output=True, timeout=300).returncode == 0
    assert _index(idx_out) == _index(whole)


def _zip(path: Path, members: dict[str, bytes], links: dict[str, str] = ()) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
        for name, target in dict(links).items():
            info = zipfile.ZipInfo(name)
            info.external_attr = (0o120777 << 16)
            zf.writestr(info, target)
    return path


def test_data_accepts_an_exported_zip_and_refuses_hostile_members(tmp_path, make_recording,
                                                                  monkeypatch, capsys):
    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    root = _tiny_root(tmp_path / "root", make_recording)
    members = {f"ROAD_export/{k}": v for k, v in _files(root).items()}
    good = _zip(tmp_path / "good.zip", members)
    out = tmp_path / "sim"
    assert main(["simulate", "--data", str(good), "--scene", "ROAD", "--frame", "30",
                 "--out", str(out)]) == 0
    direct = tmp_path / "direct"
    assert main(["simulate", "--data", str(root), "--scene", "ROAD", "--frame", "30",
                 "--out", str(direct)]) == 0
    assert _files(out)["summary.json"] == _files(direct)["summary.json"]
    assert list((tmp_path / "cache" / "zip-roots").iterdir())  # unpacked in the cache only
    for name, bad, links in (
        ("dotdot", {**members, "ROAD_export/../../evil.txt": b"x"}, {}),
        ("absolute", {**members, "/tmp/cobev-evil.txt": b"x"}, {}),
        ("link", members, {"ROAD_export/maps/evil": "/etc/passwd"}),
    ):
        z = _zip(tmp_path / f"{name}.zip", bad, links)
        capsys.readouterr()
        assert main(["simulate", "--data", str(z), "--scene", "ROAD", "--frame", "30",
                     "--out", str(tmp_path / f"o-{name}")]) == 2
        err = capsys.readouterr().err
        assert f"{name}.zip, column" in err and "refused" in err
    assert not list(tmp_path.rglob("evil*")) and not Path("/tmp/cobev-evil.txt").exists()


def test_export_encodes_data_derived_names(tmp_path, monkeypatch):
    from test_app_scene import TEST_SETTINGS, road_map, road_recording

    from cobev.data import Recording
    from cobev.data.archive import unpack_root
    from cobev.data.root import DataRoot
    from cobev_app.model.catalog import Catalog, InMemorySource
    from cobev_app.model.export import scenario_zip
    from cobev_app.model.session import Session

    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    rec = road_recording()
    # Ids are never paths (``cobev.data.names.id_problem``): a path-like id is refused outright.
    ids = np.array(["../../../escaped" if t == "1" else t for t in rec.track_ids], dtype=object)
    with pytest.raises(ValueError, match="characters other than"):
        Recording.from_rows("s", "r", ids, rec.agent_types, rec.length, rec.width,
                            rec.is_pedestrian, rec.frame_ids, rec.agent_index, rec.state)
    # Scene and recording names still may be anything: the export encodes them.
    hostile = Recording.from_rows("../../scene", "../rec", rec.track_ids, rec.agent_types,
                                  rec.length, rec.width, rec.is_pedestrian, rec.frame_ids,
                                  rec.agent_index, rec.state)
    catalog = Catalog([InMemorySource({"../../scene": (road_map(), {"../rec": hostile})})])
    entry = next(e for e in catalog.entries() if e.ego_id == "1")
    s = Session(catalog, TEST_SETTINGS)
    s.load(entry)
    data, name = scenario_zip(s)
    assert "/" not in name and name.startswith("%2E%2E%2F%2E%2E%2Fscene_%2E%2E%2Frec_f")
    names = zipfile.ZipFile(io.BytesIO(data)).namelist()
    assert all(not n.startswith("/") and ".." not in Path(n).parts for n in names)
    assert {Path(n).parts[0] for n in names} == {name[:-4]}
    assert not list(Path("/tmp").glob("scene*")) and not (tmp_path.parent / "rec").exists()
    z = tmp_path / name
    z.write_bytes(data)
    back = DataRoot(unpack_root(z))
    (scene,) = back.scenes()
    assert scene == "%2E%2E%2F%2E%2E%2Fscene"
    loaded = back.load(scene, back.recordings(scene)[0])
    assert loaded.track_ids.tolist() == rec.track_ids.tolist()


def test_index_cache_follows_the_data_in_place(tmp_path, make_recording, monkeypatch):
    from cobev.scenarios.windows import WindowConfig
    from cobev_app.model import index as idx

    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    root = _tiny_root(tmp_path / "root", make_recording)
    cfg = idx.quick_config(WindowConfig(), 0, 2)
    a = idx.quick_index_dir(root, cfg)
    assert idx.quick_index_dir(root, cfg) == a
    veh = root / "recorded_trackfiles" / "ROAD" / "vehicle_tracks_000.csv"
    lines = veh.read_text().splitlines(keepends=True)
    lines[1] = lines[1].replace(",10.0,", ",10.5,", 1)  # a speed changed in place
    assert lines[1] != veh.read_text().splitlines(keepends=True)[1]
    veh.write_text("".join(lines))
    assert idx.quick_index_dir(root, cfg) != a
