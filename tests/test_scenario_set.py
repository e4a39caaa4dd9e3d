"""Frozen scenario sets (issue 22): ``cobev evaluate`` writes ``scenario_set.json``;
``--scenarios FILE`` scores exactly those scenarios and writes byte-identical tables (on a
process pool too), and refuses, naming the file and what differs, a changed root, a malformed
file, a twin that no longer rebuilds as recorded and a window that does not fit; the committed
sets of the built-in root replay on this checkout."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from cobev.cli.main import main
from cobev.data import DataRoot, default_data_root
from cobev.data.errors import DataError
from cobev.evaluation.scenario_set import (
    FILE_NAME,
    SetEntry,
    load_scenario_set,
    replay_recording,
    scenario_of,
)

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "docs" / "results" / "scenario_sets"
SMALL = ["--scene", "SYN_Merge", "SYN_Intersection", "--max-scenarios", "2", "--stride-frames",
         "80", "--max-per-recording", "0", "--augment-per-recording", "2"]
RUN = ["--forecaster", "truth", "--no-plugins", "--quiet"]


def _files(out: Path) -> dict[str, bytes]:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and not p.name.startswith(".")}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "out"
    assert main(["evaluate", *SMALL, *RUN, "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def replayed(exported, tmp_path_factory):
    out = tmp_path_factory.mktemp("replay") / "out"
    assert main(["evaluate", "--scenarios", str(exported / FILE_NAME), *RUN, "--workers", "2",
                 "--out", str(out)]) == 0
    return out


def _set(exported) -> dict:
    return json.loads((exported / FILE_NAME).read_text())


def test_the_set_names_every_scored_scenario(exported):
    doc = _set(exported)
    assert doc["format"] == "cobev-scenario-set-v1" and doc["scenes"] == ["SYN_Merge",
                                                                          "SYN_Intersection"]
    index = (exported / "criticality.csv").read_text().splitlines()[1:]
    assert len(doc["scenarios"]) == len(index) > 0
    twinned = set()
    for e, line in zip(doc["scenarios"], index, strict=True):
        scene, rec, f0, ego, aug, comm, *_, occluder = line.split(",")
        assert (e["scene"], e["recording"], str(e["frame0"]), e["ego"]) == (scene, rec, f0, ego)
        assert ";".join(e["supporters"]) == comm
        if e["kind"] == "original":  # a twin's window as recorded, after its twins
            assert aug == "0" and e["twin"] is None and e["n_collide_unseen"] == 0
            assert (scene, rec, f0, ego) in twinned
            continue
        assert e["kind"] == f"twin-{occluder}" and aug == "1"
        assert e["twin"]["family"] == occluder and e["twin"]["base_seed"] == 0
        assert e["twin"]["scored_as"] == f"{rec}+aug-{occluder}"
        twinned.add((scene, rec, f0, ego))
        assert sorted(e["data"]) == [f"maps/{scene}.osm_xy",
                                     f"recorded_trackfiles/{scene}/pedestrian_tracks_{rec}.csv",
                                     f"recorded_trackfiles/{scene}/vehicle_tracks_{rec}.csv"]
    assert {e["kind"] for e in doc["scenarios"]} == {"twin-crossing", "twin-parallel",
                                                     "original"}
    # The Figure 4 counts of the collection that drew it.
    fig4 = (exported / "figure4.csv").read_text().splitlines()
    merge = next(r for r in fig4 if r.startswith("SYN_Merge,")).split(",")
    assert doc["collection"]["SYN_Merge"]["windows"] == int(merge[1])


def test_a_replay_writes_byte_identical_tables(exported, replayed):
    a, b = _files(exported), _files(replayed)
    assert set(a) == set(b)
    assert {"table.csv", "table.md", "table.png", "SYN_Merge/table.csv", "criticality.csv",
            "figure4.md", FILE_NAME} <= set(a)
    differ = sorted(k for k in a if a[k] != b[k])
    assert differ == ["scenarios.json"]  # only the run's own record (timing, source of the set)
    meta = json.loads(b["scenarios.json"])
    assert meta["scenario_set"] == str(exported / FILE_NAME)


def test_a_changed_root_is_refused_naming_the_file(exported, tmp_path, capsys):
    root = tmp_path / "root"
    shutil.copytree(default_data_root(), root)
    # An untouched copy elsewhere has the same files: it replays (checked, not run here).
    load_scenario_set(exported / FILE_NAME).check_root(DataRoot(root), "set")
    track = root / "recorded_trackfiles" / "SYN_Merge" / "vehicle_tracks_000.csv"
    lines = track.read_text().splitlines(keepends=True)
    lines[5] = lines[5].replace(".", "1.", 1) if "." in lines[5] else lines[5] + "\n"
    track.write_text("".join(lines))
    out = tmp_path / "out"
    rc = main(["evaluate", "--scenarios", str(exported / FILE_NAME), "--data", str(root), *RUN,
               "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and str(exported / FILE_NAME) in err
    assert "is not the one this set was drawn from: data changed: " \
           "recorded_trackfiles/SYN_Merge/vehicle_tracks_000.csv" in err
    assert not out.exists()


@pytest.mark.parametrize("edit, field", [
    (lambda d: d.update(format="cobev-scenario-set-v0"), "format: is 'cobev-scenario-set-v0'"),
    (lambda d: d["scenarios"][0].pop("frame0"), "scenarios[0].frame0: missing"),
    (lambda d: d["scenarios"][1].update(frame0=-3), "scenarios[1].frame0: must be a whole number"),
    (lambda d: d["scenarios"][0].update(ego="../x"), "scenarios[0].ego: '../x' holds characters"),
    (lambda d: d["scenarios"][0].update(kind="natural"), "scenarios[0].kind: natural does not "
                                                         "match twin"),
    (lambda d: d["scenarios"][0].update(scene="Elsewhere"), "scenarios[0].scene: 'Elsewhere' is "
                                                            "not one of the set's scenes"),
    (lambda d: d["scenarios"][0]["twin"].update(seed="7"), "scenarios[0].twin.seed: must be a "
                                                           "whole number"),
    (lambda d: d["scenarios"][0]["twin"].update(scored_as="x"), "scenarios[0].twin.scored_as"),
    (lambda d: d["scenarios"][0]["data"].update({"maps/x": "md5:1"}), "scenarios[0].data.maps/x: "
                                                                      "must be 'sha256:'"),
    (lambda d: d["scenarios"].append(dict(d["scenarios"][0])), "the same scenario as "
                                                               "scenarios[0]"),
    (lambda d: d["window"].update(obs_frames=20), "window: 20 observed + 10 planned frames"),
    (lambda d: d["collection"].pop("SYN_Merge"), "collection.SYN_Merge: missing"),
])
def test_a_malformed_set_names_the_field(exported, tmp_path, edit, field):
    doc = _set(exported)
    edit(doc)
    path = tmp_path / "set.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError, match=None) as err:
        load_scenario_set(path)
    assert str(err.value).startswith(f"{path}: ") and field in str(err.value)


def test_not_json_names_the_line(tmp_path, capsys):
    path = tmp_path / "set.json"
    path.write_text('{\n "format": "cobev-scenario-set-v1",\n "scenes": [,]\n}\n')
    rc = main(["evaluate", "--scenarios", str(path), *RUN, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and f"{path}, line 3: not JSON" in err


def test_collection_flags_are_refused_with_a_set(exported, tmp_path, capsys):
    rc = main(["evaluate", "--scenarios", str(exported / FILE_NAME), "--max-per-recording", "5",
               *RUN, "--out", str(tmp_path / "o")])
    assert rc == 2 and "cannot change them (drop --max-per-recording)" in capsys.readouterr().err


@pytest.mark.parametrize("field, value, said", [
    ("parameters", "pedestrian_speed_mps", "parameters.pedestrian_speed_mps"),
    ("tracks", "sha256:" + "0" * 64, "tracks sha256:0000"),
    ("seed", 12345, "seed 12345 -> "),
])
def test_a_twin_that_rebuilds_differently_is_refused(exported, tmp_path, capsys, field, value,
                                                      said):
    doc = _set(exported)
    twin = doc["scenarios"][0]["twin"]
    if field == "parameters":
        twin["parameters"][value] = twin["parameters"][value] + 0.5
    else:
        twin[field] = value
    path = tmp_path / "set.json"
    path.write_text(json.dumps(doc))
    rc = main(["evaluate", "--scenarios", str(path), *RUN, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    e = doc["scenarios"][0]
    assert rc == 2 and f"{path}: {e['scene']}/{e['recording']} frame0 {e['frame0']} ego " \
                       f"{e['ego']}, twin {twin['family']}: the rebuilt twin differs" in err
    assert said in err and "regenerate it" in err
    assert not (tmp_path / "o").exists()


def test_an_identified_window_replays_with_its_recorded_kind_only(hidden_pedestrian):
    """The hand-made hidden-pedestrian window (conftest): the supporter "3" sees the hidden
    pedestrian, so it is natural-resolvable; a set saying otherwise, naming a pedestrian as
    supporter or a window past the recording is refused."""
    from cobev.config import SimConfig
    from cobev.scenarios.identify import identify

    rec = hidden_pedestrian()
    entry = SetEntry("HAND", "000", 30, "1", ("3",), "natural-resolvable", 1,
                     {"x": "sha256:" + "0" * 64})
    sc = scenario_of(rec, entry, "set.json")
    assert (sc.ego, sc.comm, sc.frame0) == (rec.index_of("1"), (rec.index_of("3"),), 30)
    assert sc.obs_frames.tolist() == list(range(1, 31)) and sc.plan_frames.tolist() == list(
        range(31, 41))
    n = identify(rec, sc).n_collide_unseen
    assert n > 0
    ok = SetEntry(**{**entry.__dict__, "n_collide_unseen": n})
    (cs,) = replay_recording(rec, None, [ok], SimConfig(), "set.json")
    assert cs.kind == "identified" and cs.table_kind == "natural-resolvable"
    assert cs.scenario.comm_ids == ("3",) and cs.scenario.ego_id == "1"
    for change, said in (({"kind": "natural"}, "recorded as natural with"),
                         ({"supporters": ("P1",)}, "supporter 'P1' is not a vehicle present"),
                         ({"ego": "9"}, "ego '9' is not a track of the recording"),
                         ({"frame0": 55}, "the window 26..65 leaves the recording")):
        bad = SetEntry(**{**ok.__dict__, **change})
        with pytest.raises(DataError, match=None) as err:
            list(replay_recording(rec, None, [bad], SimConfig(), "set.json"))
        assert str(err.value).startswith("set.json: HAND/000 frame0") and said in str(err.value)


@pytest.mark.parametrize("name", sorted(p.name for p in COMMITTED.glob("*.json")))
def test_the_committed_sets_replay_on_this_checkout(name):
    """Each committed set of the built-in root: its files match this checkout's root, and its
    first scenarios of every scene rebuild as recorded (twins included)."""
    from cobev.config import SimConfig

    frozen = load_scenario_set(COMMITTED / name)
    root = DataRoot(default_data_root())
    frozen.check_root(root, COMMITTED / name)
    assert frozen.entries
    for scene in frozen.scenes:
        first = [e for e in frozen.entries if e.scene == scene][:2]
        for rec in {e.recording for e in first}:
            mine = [e for e in first if e.recording == rec]
            got = list(replay_recording(root.load(scene, rec), root.map(scene), mine,
                                        SimConfig(), COMMITTED / name))
            assert [c.table_kind for c in got] == [e.kind for e in mine]
