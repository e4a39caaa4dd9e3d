"""commonroad-crime measures as criticality.csv columns: hand-worked values on a straight lane,
the notes of rows that get none, and mining with and without the extra (never a crash)."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from cobev.data.roadmap import LaneBoundary, Lanelet, RoadMap
from cobev.export import crime as crime_mod
from cobev.export.crime import CRIME_COLUMNS, NOT_CRITICAL, crime_columns
from cobev.scenarios.windows import WindowConfig, make_scenario


def _lane() -> RoadMap:
    left, right = np.array([[-60.0, 1.75], [100.0, 1.75]]), np.array([[-60.0, -1.75], [100.0, -1.75]])
    ways = (LaneBoundary("1", "line_thin", "solid", left),
            LaneBoundary("2", "line_thin", "solid", right))
    return RoadMap("LANE", ways, (Lanelet("10", "road", left, right),))


def _window(make_recording, ego_y: float = 0.0):
    """Ego "1" (4.5 x 2 m) east at 10 m/s along y = ego_y, at x = 0 at frame 30; car "2" (4.5 x
    2 m) stopped at (30, 0), in the ego's lane; car "3" stopped at (80, 0), beyond 40 m."""
    f = np.arange(1, 61)
    t = (f - 30) * 0.1
    still = {"type": "car", "length": 4.5, "width": 2.0, "frames": f}
    rec = make_recording([
        {"id": "1", "type": "car", "length": 4.5, "width": 2.0, "frames": f,
         "state": np.stack([10.0 * t, ego_y + 0 * t, 0 * t, 10 + 0 * t, 0 * t], axis=1)},
        {"id": "2", **still, "state": np.tile([30.0, 0.0, 0.0, 0.0, 0.0], (60, 1))},
        {"id": "3", **still, "state": np.tile([80.0, 0.0, 0.0, 0.0, 0.0], (60, 1))},
    ], scene="LANE")
    return rec, make_scenario(rec, 30, 0, WindowConfig(), 0)


def test_measures_worked_out_by_hand(make_recording):
    """DCE: crime steps t = 0..0.9 s; at 0.9 the ego's front is at 9 + 2.25 = 11.25, the car's
    rear at 30 - 2.25 = 27.75: 16.5 m, reached at TTCE = 0.9 s. TTC: bumper gap 27.75 - 2.25 =
    25.5 m closing at 10 m/s, no acceleration: 2.55 s. Car 3 (80 m away) is not measured."""
    pytest.importorskip("commonroad_crime")
    rec, sc = _window(make_recording)
    m = crime_mod.window_measures(rec, _lane(), sc)
    assert (m.dce_m, m.ttce_s, m.dce_agent) == (16.5, 0.9, "2")
    assert (m.ttc_s, m.ttc_agent) == (2.55, "2")
    assert m.agents == 1
    assert crime_columns(rec, _lane(), sc, critical=True) == {
        "crime_dce_m": "16.500", "crime_ttce_s": "0.900", "crime_dce_agent": "2",
        "crime_ttc_s": "2.550", "crime_ttc_agent": "2", "crime_note": ""}


def test_rows_without_measures_say_why(make_recording):
    pytest.importorskip("commonroad_crime")
    rec, sc = _window(make_recording)
    assert crime_columns(rec, _lane(), sc, critical=False) == {
        **{c: "" for c in CRIME_COLUMNS}, "crime_note": NOT_CRITICAL}
    off, sc_off = _window(make_recording, ego_y=20.0)  # the ego on no lanelet at t = 0
    row = crime_columns(off, _lane(), sc_off, critical=True)
    assert row["crime_dce_m"] == "" and row["crime_note"].startswith("commonroad-crime failed:")


def test_without_the_extra_the_columns_are_empty_with_a_note(make_recording, monkeypatch):
    from cobev.export import extras

    monkeypatch.setitem(extras.MODULES, "crime", ("cobev_no_such_module_for_test",))
    crime_mod.crime_status.cache_clear()
    try:
        rec, sc = _window(make_recording)
        row = crime_columns(rec, _lane(), sc, critical=True)
        assert set(row) == set(CRIME_COLUMNS) and row["crime_dce_m"] == ""
        assert "not installed" in row["crime_note"] and "pip install" in row["crime_note"]
    finally:
        crime_mod.crime_status.cache_clear()


@pytest.mark.parametrize("installed", [True, False])
def test_mining_writes_the_columns(tmp_path, make_recording, monkeypatch, installed):
    """The hand root of test_mining: the pedestrian hidden behind the parked truck makes the
    ego's window at frame0 30 critical, so its row gets the measures and every other row the
    'not critical' note. By hand: the truck's near side (y = 3 - 1.25) is 0.75 m from the ego's
    (y = 1) at every step, the pedestrian's box reaches 0.75 m from the ego's front only at
    t = 0.9 s (x 12 - 11.25): a tie broken by the earlier encounter, the truck at t = 0; no
    agent shares the ego's lane ahead: TTC inf. Without the extra every row says it is not
    installed, and nothing crashes."""
    from test_mining import _tiny_root

    from cobev.export import extras
    from cobev.scenarios import MiningConfig, mine

    if installed:
        pytest.importorskip("commonroad_crime")
    else:
        monkeypatch.setitem(extras.MODULES, "crime", ("cobev_no_such_module_for_test",))
    crime_mod.crime_status.cache_clear()
    try:
        root = _tiny_root(tmp_path / "root", make_recording)
        idx = mine(root, tmp_path / "o", cfg=MiningConfig(crime=True), workers=1, progress=False)
    finally:
        crime_mod.crime_status.cache_clear()
    rows = list(csv.DictReader(io.StringIO(idx.read_text())))
    assert list(rows[0])[-len(CRIME_COLUMNS):] == list(CRIME_COLUMNS)
    (critical,) = [r for r in rows if int(r["n_collide_unseen"]) > 0]
    assert (critical["frame0"], critical["ego_id"]) == ("30", "1")
    measured = {c: critical[c] for c in CRIME_COLUMNS}
    if installed:
        assert measured == {"crime_dce_m": "0.750", "crime_ttce_s": "0.000",
                            "crime_dce_agent": "2", "crime_ttc_s": "inf",
                            "crime_ttc_agent": "", "crime_note": ""}
    else:
        assert measured["crime_dce_m"] == "" and "not installed" in measured["crime_note"]
    for r in rows:
        if r is not critical:
            assert r["crime_dce_m"] == "" and r["crime_ttc_s"] == ""
            assert r["crime_note"] == (NOT_CRITICAL if installed else measured["crime_note"])
