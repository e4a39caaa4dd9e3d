"""Hostile data the dashboard reads besides the tracks: bad rows of a results folder's
``criticality.csv`` (skipped, named by file and line; no page waits on a dead index) and
exported scenarios whose ``augmentation.json`` or ``scenario.json`` hold NaN, out-of-range
numbers, wrong types or ids that are not ids (refused at start-up with one line naming the file
and the field)."""

from __future__ import annotations

import csv
import io
import json
import re
import zipfile
from pathlib import Path

import pytest
from test_app_export import story_session
from test_app_scene import TEST_SETTINGS, free_port, road_catalog

from cobev.data import DataError
from cobev.scenarios.identify import identify
from cobev.scenarios.windows import make_scenario
from cobev_app.model.catalog import Catalog
from cobev_app.model.export import scenario_zip
from cobev_app.server import Dashboard, check_roots


def _road_row() -> dict:
    """The identify row of the road's ego 1 at frame0 40 (a real, opening row)."""
    cat = road_catalog()
    e = next(e for e in cat.entries() if e.ego_id == "1" and e.frame0 == 40)
    rec = cat.load(0, e.scene, e.recording)
    sc = make_scenario(rec, e.frame0, rec.index_of(e.ego_id), cat.window, cat.seed)
    return identify(rec, sc).to_row()


def write_index(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
        w.writeheader()
        w.writerows(rows)


def test_bad_index_rows_are_skipped_and_named_and_the_page_opens(tmp_path):
    """A results folder's index: the good row opens; a ghost ego (ranked first, found when
    the opening tries it), a frame that is no number, an id with markup and an unknown
    recording are each skipped with a notice naming criticality.csv and the line."""
    from cobev_app.testing.headless import HeadlessClient

    good = _road_row()
    rows = [
        {**good, "ego_id": "ghost", "n_collide_unseen": 64},  # line 2
        {**good, "frame0": "abc"},  # line 3
        good,  # line 4
        {**good, "ego_id": "<b>x</b>"},  # line 5
        {**good, "recording": "999"},  # line 6
        {**good, "n_collide": "-1"},  # line 7
        {**good, "augmented": 1, "occluder": "evil"},  # line 8
    ]
    res = tmp_path / "results"
    res.mkdir()
    write_index(res / "criticality.csv", rows)
    cat = Catalog(road_catalog().sources, results=[res])
    d = Dashboard(cat, port=free_port(), settings=TEST_SETTINGS)
    c = None
    try:
        c = HeadlessClient(d.port)
        (app,) = d.wait_for_clients(1, timeout_s=120)
        assert (app.session.entry.ego_id, app.session.entry.frame0) == ("1", 40)
        assert [(e.ego_id, e.frame0) for e in cat.snapshot()] == [("1", 40)]
        bodies = {title: body for title, body in d.notices}
        where = str(res / "criticality.csv")
        for line, column, what in ((3, "frame0", "'abc' is not a whole number"),
                                   (5, "ego_id", "characters other than"),
                                   (6, "recording", "'999' is not in scene"),
                                   (7, "n_collide", "-1 is outside"),
                                   (8, "occluder", "'evil' is not an occluder family")):
            body = bodies[f"Skipped index row criticality.csv, line {line}"]
            assert body.startswith(f"{where}, line {line}, column '{column}': "), body
            assert what in body, body
        (ghost,) = [b for t, b in d.notices if t.startswith("Skipped scenario") and "ghost" in t]
        assert ghost.startswith(f"{where}, line 2: ") and "ghost" in ghost
        # Every browser is told (viser notifications), the page is not stuck.
        c.wait_for(lambda r: r.type == "NotificationShowMessage", since=0.0, timeout_s=30)
        assert app.errors == []
    finally:
        if c is not None:
            c.close()
        d.stop()


def test_an_index_source_that_fails_still_completes_the_index(tmp_path, monkeypatch):
    """A source whose index raises: the others are indexed, the index completes (``ready``),
    the failure is a notice."""
    cat = Catalog(road_catalog().sources + road_catalog().sources)

    def broken(i, src, progress):
        if i == 1:
            raise OSError("disk on fire")
        return [(i, sc, rec) for sc in src.scenes() for rec in src.recordings(sc)]

    monkeypatch.setattr(cat, "_build_source", broken)
    rows = cat.entries()
    assert cat.ready and rows and {e.source for e in rows} == {0}
    assert [t for t, _ in cat.notices] == ["Skipped data source in memory"]
    assert cat.notices[0][1] == "disk on fire"


def exported_root(tmp_path: Path) -> Path:
    s = story_session()
    s.add_occluder()
    s.add_pedestrian()
    data, _ = scenario_zip(s)
    zipfile.ZipFile(io.BytesIO(data)).extractall(tmp_path / "x")
    (root,) = [p for p in (tmp_path / "x").iterdir() if p.is_dir()]
    return root


def _rows(value):
    """A pedestrian state of ``value`` rows for every frame of the augmentation ``d``."""
    return lambda d: [list(value)] * len(d["pedestrian_frames"])


#: (name, field, new value or function of the augmentation, pattern of the message).
AUG_CASES = [
    ("occluder-size-nan", "occluder_size", [float("nan"), 2.5], r"occluder_size\[0\].*got nan"),
    ("occluder-size-text", "occluder_size", ["big", 2.5], r"occluder_size\[0\].*number"),
    ("occluder-size-three", "occluder_size", [1, 2, 3], r"occluder_size must be \(length"),
    ("pedestrian-size-huge", "pedestrian_size_m", 1e308, r"pedestrian_size_m .*0\.1\.\.5"),
    ("frame0-negative", "frame0", -3, r"frame0 .*0\.\.1e\+08"),
    ("state-inf", "pedestrian_state", _rows([1e400, 0, 0, 0, 0]), r"NaN or inf"),
    ("state-far", "pedestrian_state", _rows([1e9, 0, 0, 0, 0]), r"outside the accepted range"),
    ("id-markup", "pedestrian_id", "<img src=x onerror=alert(1)>", r"characters other than"),
    ("kind-unknown", "kind", "evil", r"kind must be"),
]


def _augmentations(root: Path) -> tuple[Path, dict, list[dict]]:
    path = root / "augmentation.json"
    doc = json.loads(path.read_text())
    return path, doc, (doc["augmentations"] if "augmentations" in doc else [doc])


@pytest.mark.parametrize("name,key,value,pattern", AUG_CASES, ids=[c[0] for c in AUG_CASES])
def test_a_bad_augmentation_file_is_refused_at_start_up(tmp_path, name, key, value, pattern):
    root = exported_root(tmp_path)
    path, doc, items = _augmentations(root)
    who = "pedestrian_id" if key.startswith("pedestrian") else "occluder_id"
    target = next(d for d in items if d.get(who))
    target[key] = value(target) if callable(value) else value
    path.write_text(json.dumps(doc))  # NaN and inf as JSON's NaN / Infinity
    with pytest.raises(DataError) as exc:
        check_roots([root])
    msg = str(exc.value)
    assert msg.startswith(f"{path}: not a readable augmentation file"), msg
    assert "\n" not in msg and re.search(pattern, msg), msg


def test_the_issue_case_through_the_zip(tmp_path, monkeypatch):
    """``cobev serve --data X.zip`` on an export whose occluder size is NaN: exit 2 with one
    line (was: the server started and every page was blank)."""
    from cobev.cli.main import main

    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    root = exported_root(tmp_path)
    path, doc, items = _augmentations(root)
    next(d for d in items if d.get("occluder_id"))["occluder_size"] = [float("nan"), 2.5]
    path.write_text(json.dumps(doc))
    z = tmp_path / "hostile.zip"
    with zipfile.ZipFile(z, "w") as zf:
        for p in sorted(root.rglob("*")):
            if p.is_file():
                zf.write(p, p.relative_to(root.parent).as_posix())
    import cobev_app.server

    monkeypatch.setattr(cobev_app.server, "_block", lambda dash: None)  # a regression: rc 0
    rc = main(["serve", "--data", str(z), "--port", "0"])
    assert rc == 2


SCENARIO_CASES = [
    ("t-huge", {"t": 10**9}, r"field 't' is 1000000000, outside -29\.\.10"),
    ("frame0-nan", {"frame0": float("nan")}, r"field 'frame0' must be int"),
    ("mode-unknown", {"mode": "evil"}, r"field 'mode' is 'evil', not one of"),
    ("rule-unknown", {"selection": "all"}, r"field 'selection' is 'all'"),
    ("ego-markup", {"ego_id": "<b>1</b>"}, r"ego_id '<b>1</b>' holds characters other than"),
    ("ego-own-comm", {"comm_ids": ["1"]}, r"the ego 1 is listed as its own communicator"),
    ("placed-twice", "twice", r"is listed twice"),
]


@pytest.mark.parametrize("name,change,pattern", SCENARIO_CASES, ids=[c[0] for c in SCENARIO_CASES])
def test_a_bad_scenario_file_is_refused_at_start_up(tmp_path, name, change, pattern):
    root = exported_root(tmp_path)
    path = root / "scenario.json"
    doc = json.loads(path.read_text())
    if change == "twice":
        doc["placed"] = doc["placed"] + doc["placed"][:1]
    else:
        doc.update(change)
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError) as exc:
        check_roots([root])
    assert str(exc.value).startswith(f"{path}, column "), str(exc.value)
    assert re.search(pattern, str(exc.value)), str(exc.value)


def test_a_twin_row_names_its_family_and_the_catalog_regenerates_that_one():
    """``cobev evaluate --occluder both`` writes twins of both families into one index: each
    row's ``occluder`` column says which, and the dashboard regenerates that family."""
    from cobev_app.model.catalog import _row_entry

    row = {"scene": "S", "recording": "000", "frame0": "40", "ego_id": "1", "comm_ids": "2;3",
           "n_collide_unseen": "5", "augmented": "1", "aug_ok": "1"}
    assert _row_entry({**row, "occluder": "crossing"}, 0, False).family == "crossing"
    assert _row_entry({**row, "occluder": "parallel"}, 0, False).family == "parallel"
    assert _row_entry(row, 0, False).family == ""  # an older index: the catalog's family
    assert _row_entry({**row, "augmented": "0", "occluder": "crossing"}, 0, False).family == ""
    assert Catalog(road_catalog().sources).occluder == "parallel"
    with pytest.raises(ValueError, match="occluder must be one of"):
        Catalog(road_catalog().sources, occluder="diagonal")


def test_results_files_that_link_out_of_their_folder_are_not_read(tmp_path):
    """A ``table.md`` that is a symbolic link (to any file of the machine) is refused and never
    shown; so is one reached through a linked subfolder (a data root's ``evaluate/``)."""
    from cobev_app.model.catalog import _within
    from cobev_app.render import figures

    secret = tmp_path / "secret.txt"
    secret.write_text("SECRET-CONTENT")
    res = tmp_path / "results"
    res.mkdir()
    (res / "table.md").symlink_to(secret)
    cat = Catalog(road_catalog().sources, results=[res])
    assert cat.output_file("table.md") is None
    assert "SECRET" not in figures.table1_markdown(cat)
    root, elsewhere = tmp_path / "root", tmp_path / "elsewhere"
    root.mkdir()
    elsewhere.mkdir()
    (elsewhere / "table.md").write_text("| a |")
    (root / "evaluate").symlink_to(elsewhere)
    assert not _within(root, root / "evaluate" / "table.md")
    (root / "identify").mkdir()
    (root / "identify" / "table.md").write_text("| a |")
    assert _within(root, root / "identify" / "table.md")
