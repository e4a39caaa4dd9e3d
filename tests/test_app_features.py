"""Dashboard features of issues 22 and 23, browser-free (their browser side:
``tests/test_browser_features.py``):

- the CommonRoad download (``cobev_app.model.export.commonroad_zip``): the window with its
  placed agents reads back with commonroad-io with one obstacle per agent run; its name is
  cobev's encoded window stem (an opened twin's, an edited window's with ``+edited``); the
  button is disabled with the install command when the ``[commonroad]`` extra is missing;
- commonroad-crime's measures in ``criticality.csv``: validated per row (a bad value skipped
  with the notice naming file, line and column), carried on the entry, told in the scenario
  details and filterable with counts;
- the collision instant of the chosen plan on the timeline, the compare view's two plans, and
  the playlist of outcome classes with counts and pages (none left out).
"""

from __future__ import annotations

import csv
import io
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_app_export import story_session
from test_app_scene import TEST_SETTINGS, free_port
from test_browser import STORY, demo_catalog, story_source

from cobev.pipeline import MODES
from cobev_app.model.catalog import Catalog
from cobev_app.model.playlist import (
    ALL,
    CLASSES,
    ListFilter,
    OutcomeIndex,
    class_label,
    counted,
    outcome_class,
    pages,
    uncounted,
)
from cobev_app.model.results import decision


def story_entry(cat):
    return next(e for e in cat.entries() if (e.scene, e.frame0, e.ego_id) == (STORY, 30, "1"))


def obstacle_runs(session) -> dict[str, int]:
    """Track id -> runs of consecutive frames it is present in the window (the ego left
    out): one CommonRoad dynamic obstacle each."""
    rec, sc = session.recording, session.scenario
    _, present = rec.window(sc.frames)
    out = {}
    for a in range(rec.num_agents):
        p = present[a].astype(int)
        runs = int(np.sum(np.diff(np.concatenate([[0], p])) == 1))
        if a != sc.ego and runs:
            out[str(rec.track_ids[a])] = runs
    return out


def read_commonroad(data: bytes, tmp_path: Path):
    """(scenario, planning problems, sidecar) of a downloaded zip, read with commonroad-io."""
    import json

    from commonroad.common.file_reader import CommonRoadFileReader

    zf = zipfile.ZipFile(io.BytesIO(data))
    zf.extractall(tmp_path)
    (xml,) = [n for n in zf.namelist() if n.endswith(".xml") and "/" not in n]
    (side,) = [n for n in zf.namelist() if n.endswith(".cobev.json")]
    scenario, problems = CommonRoadFileReader(str(tmp_path / xml)).open()
    return scenario, problems, json.loads((tmp_path / side).read_text())


# ------------------------------------------------------------------ CommonRoad download
def test_commonroad_zip_holds_the_edited_window_and_reads_back(tmp_path):
    pytest.importorskip("commonroad")
    from cobev_app.model.export import commonroad_zip

    s = story_session()
    s.add_occluder()
    s.add_pedestrian()
    data, name = commonroad_zip(s)
    assert name == "TEST_Story+000+30+1+edited.commonroad.zip"
    scenario, problems, side = read_commonroad(data, tmp_path)
    want = obstacle_runs(s)
    assert {"A1", "PA1"} <= set(want)
    assert len(scenario.dynamic_obstacles) == sum(want.values())
    assert sorted(o["track_id"] for o in side["obstacles"].values()) == sorted(
        t for t, n in want.items() for _ in range(n))
    assert side["twin"]["occluder_id"] == "A1" and side["twin"]["pedestrian_id"] == "PA1"
    assert len(problems.planning_problem_dict) == 1
    assert side["supporters"] == list(s.scenario.comm_ids)


def test_an_opened_twin_is_exported_as_the_twin(tmp_path, monkeypatch):
    """A twin row opens with its regenerated occluder and pedestrian: the download is the
    window ``cobev export commonroad --twin`` writes (``+twin-<family>``); moved, it is an
    edited window."""
    pytest.importorskip("commonroad")
    from cobev_app.model.export import applied_twin, commonroad_zip

    s = story_session()
    twin = s.placements.adversarial(s.state, s.recording, s.scenario, 0)[1]
    entry = s.entry.__class__(**{**s.entry.__dict__, "twin": True, "augmented": True,
                                 "family": "crossing"})
    monkeypatch.setattr(s.catalog, "twin", lambda e: twin if e.twin else None)
    s.load(entry)
    assert applied_twin(s) is twin
    data, name = commonroad_zip(s)
    assert name == "TEST_Story+000+30+1+twin-crossing.commonroad.zip"
    scenario, _, side = read_commonroad(data, tmp_path / "twin")
    assert side["kind"] == "twin-crossing" and side["twin"]["family"] == "crossing"
    assert len(scenario.dynamic_obstacles) == sum(obstacle_runs(s).values())
    s.move_placed(0, *(s.state.placed[0].pose_at(30) + [1.0, 0.0, 0.0]))
    assert applied_twin(s) is None and commonroad_zip(s)[1].endswith("+edited.commonroad.zip")


def test_download_names_are_one_safe_file_name():
    from cobev_app.model.export import safe_download_name

    assert safe_download_name("DR_%2Fx+0+3+a.b.commonroad.zip")
    for bad in ("../x.zip", ".hidden.zip", "a/b.zip", "a\\b.zip", "a\nb.zip", "", "x" * 201,
                "a..b.zip"):
        with pytest.raises(ValueError):
            safe_download_name(bad)


def test_the_commonroad_button_is_disabled_without_the_extra(monkeypatch):
    """No ``[commonroad]`` extra: the button is disabled, its hint the install command; the
    callback (a stale page) says the same as a notification, the page lives on."""
    from cobev.export import extras
    from cobev_app.server import Dashboard
    from cobev_app.testing.headless import HeadlessClient

    monkeypatch.setattr(extras, "missing_modules", lambda extra: ["commonroad"])
    cat = Catalog([story_source()])
    d = Dashboard(cat, port=free_port(), settings=TEST_SETTINGS)
    c = HeadlessClient(d.port)
    try:
        (app,) = d.wait_for_clients(1, timeout_s=120)
        button = app.panels.edit.commonroad
        assert button.disabled and 'pip install -e ".[commonroad]"' in button.hint
        told = []
        app.notify = lambda title, body, color=None: told.append(body)
        app.on_load(story_entry(cat))
        assert app.on_export_commonroad() is None
        assert "needs the optional [commonroad] extra" in told[-1]
    finally:
        c.close()
        d.stop()


# ------------------------------------------------------------------ criticality measures
def write_index(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
        w.writeheader()
        w.writerows(rows)


def crime(dce="", ttce="", dce_agent="", ttc="", ttc_agent="", note="") -> dict:
    return {"crime_dce_m": dce, "crime_ttce_s": ttce, "crime_dce_agent": dce_agent,
            "crime_ttc_s": ttc, "crime_ttc_agent": ttc_agent, "crime_note": note}


def story_row(frame0: int, **kw) -> dict:
    return {"scene": STORY, "recording": "000", "frame0": frame0, "ego_id": "1",
            "comm_ids": "2;3", "n_candidates": 64, "n_collide": 20, "n_collide_unseen": 10,
            "n_resolvable": 1, **kw}


GOOD = [  # lines 2-5
    story_row(30, **crime("0.400", "0.300", "P1", "1.500", "3")),
    story_row(31, **crime("2.000", "0.900", "3", "inf", "")),
    story_row(32, **crime(note="not computed: not a critical window (n_collide_unseen = 0)")),
    story_row(33, **crime("inf", "inf", "", "inf", "")),
]
BAD = [  # lines 6-13: (row, column, words of the notice)
    (story_row(34, **crime("abc", "0.3", "P1", "inf")), "crime_dce_m", "'abc' is not a number"),
    (story_row(35, **crime("-1", "0.3", "P1", "inf")), "crime_dce_m", "'-1' is negative"),
    (story_row(36, **crime("nan", "0.3", "P1", "inf")), "crime_dce_m", "NaN is not a measure"),
    (story_row(37, **crime("1.0", "0.3", "P1", "2.0", "")), "crime_ttc_agent", "is empty"),
    (story_row(38, **crime("1.0", "0.3", "P1", "inf", "P1")), "crime_ttc_agent",
     "names agent 'P1' but crime_ttc_s is inf"),
    (story_row(39, **crime("1.0", "0.3", "<b>x", "inf")), "crime_dce_agent",
     "characters other than"),
    (story_row(40, **crime("1.0", "", "P1", "inf")), "crime_ttce_s",
     "is empty, and crime_note gives no reason"),
    (story_row(41, **crime("1.0", "0.3", "P1", "inf", note="failed")), "crime_dce_m",
     "given, but crime_note says the measures were not computed"),
]


def crime_catalog(tmp_path: Path) -> tuple[Catalog, Path]:
    res = tmp_path / "results"
    res.mkdir()
    write_index(res / "criticality.csv", GOOD + [row for row, *_ in BAD])
    return Catalog([story_source()], results=[res]), res / "criticality.csv"


def test_crime_columns_are_validated_carried_and_a_bad_one_named(tmp_path):
    cat, path = crime_catalog(tmp_path)
    rows = {e.frame0: e for e in cat.entries()}
    assert sorted(rows) == [30, 31, 32, 33]
    m = rows[30].crime
    assert (m.dce_m, m.ttce_s, m.dce_agent, m.ttc_s, m.ttc_agent, m.note) == (
        0.4, 0.3, "P1", 1.5, "3", "")
    assert math.isinf(rows[31].crime.ttc_s) and rows[31].crime.ttc_agent == ""
    assert not rows[32].crime.computed and rows[32].crime.note.startswith("not computed")
    assert math.isinf(rows[33].crime.dce_m)
    bodies = dict(cat.notices)
    for line, (_, column, words) in enumerate(BAD, start=6):
        body = bodies[f"Skipped index row criticality.csv, line {line}"]
        assert body.startswith(f"{path}, line {line}, column '{column}': "), body
        assert words in body, body
    # An index without the columns: no measures, not an error.
    plain = tmp_path / "plain"
    plain.mkdir()
    write_index(plain / "criticality.csv", [story_row(30)])
    (e,) = Catalog([story_source()], results=[plain]).entries()
    assert e.crime is None


def test_measure_filters_count_every_choice(tmp_path):
    cat, _ = crime_catalog(tmp_path)
    rows = cat.entries()
    f = ListFilter()
    counts = f.counts(rows, {})
    assert counts["dce"] == {None: 4, 0.0: 0, 0.5: 1, 1.0: 1, 2.0: 2, 5.0: 2}
    assert counts["ttc"] == {None: 4, 1.0: 0, 2.0: 1, 3.0: 1, 5.0: 1, math.inf: 1}
    assert [e.frame0 for e in ListFilter(dce_max_m=2.0).rows(rows, {})] == [30, 31]
    assert [e.frame0 for e in ListFilter(ttc_max_s=math.inf).rows(rows, {})] == [30]
    # With the closest-encounter filter on, the time-to-collision counts follow it.
    assert ListFilter(dce_max_m=0.5).counts(rows, {})["ttc"][math.inf] == 1
    assert uncounted(counted("<= 1 m", 12)) == "<= 1 m" and uncounted("any") == "any"


def test_measures_are_told_in_the_details_and_filter_the_list(tmp_path):
    """Through the Scenario tab as a browser drives it: the options carry their counts, a
    choice filters the dropdown and its hint, the details of the open scenario name its
    measures (ids escaped)."""
    from cobev_app.server import Dashboard
    from cobev_app.testing.headless import HeadlessClient

    cat, _ = crime_catalog(tmp_path)
    d = Dashboard(cat, port=free_port(), settings=TEST_SETTINGS)
    c = HeadlessClient(d.port)
    try:
        (app,) = d.wait_for_clients(1, timeout_s=120)
        tab = app.panels.scenarios
        app.on_load(next(e for e in cat.entries() if e.frame0 == 30))
        tab.refresh_list()
        assert counted("<= 0.5 m", 1) in tab.dce.options
        assert counted("finite", 1) in tab.ttc.options
        details = tab.details.content
        assert "closest encounter **0.40 m** with P1 after 0.30 s" in details
        assert "time to collision **1.50 s** with 3" in details
        c.set_gui("Closest encounter", counted("<= 2 m", 2))
        wait(lambda: tab.filter.dce_max_m == 2.0)
        assert sorted(e.frame0 for e in tab.shown) == [30, 31]
        assert tab.scenario.hint.startswith("2 of 4 scenarios pass the filters")
        c.set_gui("Time to collision", "finite (7)")  # a stale count still names the choice
        wait(lambda: tab.filter.ttc_max_s == math.inf)
        assert [e.frame0 for e in tab.shown] == [30]
        app.on_load(next(e for e in cat.entries() if e.frame0 == 32))
        assert "Criticality measures not computed: not computed" in tab.details.content
        assert app.errors == []
    finally:
        c.close()
        d.stop()


def wait(pred, timeout_s: float = 20.0) -> None:
    import time

    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout_s, "timed out"
        time.sleep(0.05)


# ------------------------------------------------------------------ timeline, compare, playlist
def test_the_collision_instant_is_marked_on_the_time_slider():
    """The ego alone hits P1 (never seen) in the planning window: the slider carries a mark at
    that frame naming P1 and the words say when; the fused plan is safe: no mark."""
    from cobev.scenarios.identify import scenario_collisions
    from cobev_app.server import Dashboard
    from cobev_app.testing.headless import HeadlessClient

    cat = Catalog([story_source()])
    d = Dashboard(cat, port=free_port(), settings=TEST_SETTINGS)
    c = HeadlessClient(d.port)
    try:
        (app,) = d.wait_for_clients(1, timeout_s=120)
        tab = app.panels.scenarios
        app.on_load(story_entry(cat))
        app.on_mode("ego")
        app.flush_panels()
        s = app.session
        best = int(s.result(all_modes=False).ranking[0])
        col = scenario_collisions(s.recording, s.scenario)
        p1 = list(col.agents).index(s.recording.index_of("P1"))
        t_hit = int(col.first_step[best, p1]) + 1  # frames after t = 0
        marks = {m.value: m.label for m in tab.time._marks}
        assert "\u2715 P1" in marks[float(t_hit)]
        assert f"collides at +{t_hit / 10:.1f} s with P1 (never seen)" in tab.collision.content
        app.on_mode("uncertainty")
        app.flush_panels()
        assert [m.label for m in tab.time._marks] == ["-3 s", "0", "+1 s"]
        assert "safe through +1.0 s" in tab.collision.content
        assert app.errors == []
    finally:
        c.close()
        d.stop()


def test_the_compare_view_draws_the_second_plan_with_both_outcomes():
    from cobev_app.render.style import COMPARE_COLOR
    from cobev_app.server import Dashboard
    from cobev_app.testing.headless import HeadlessClient

    cat = Catalog([story_source()])
    d = Dashboard(cat, port=free_port(), settings=TEST_SETTINGS)
    c = HeadlessClient(d.port)
    try:
        (app,) = d.wait_for_clients(1, timeout_s=120)
        app.on_load(story_entry(cat))
        assert not app.layers.visible["compare"]
        app.on_compare(True)
        s, layers = app.session, app.layers
        alone, fused = decision(s, "ego"), decision(s, "uncertainty")
        assert alone.candidate != fused.candidate
        texts = sorted(layers.handles[n].text for n in layers.handles if "/compare/label_" in n)
        assert texts == ["ego only (orange): collides with P1 (never seen) after 1.0 s",
                         "uncertainty-aware (blue): safe"]
        segs, _, colors, _ = layers.compare[1]
        plan = s.result(all_modes=False, mode="ego").candidates_world[alone.candidate]
        assert np.allclose(segs[:, 1], plan[:, :2]) and tuple(colors[0]) == COMPARE_COLOR
        assert app.panels.talk.compare.value and app.panels.layers.boxes["compare"].value
        app.on_time(5)  # the ego's box on the second plan at +0.5 s
        box = layers.handles["/compare/box"].points[:4, :, :2] + layers.origin
        assert np.allclose(box.reshape(-1, 2).mean(axis=0), plan[4, :2], atol=1e-3)
        # The ego alone on screen: the second mode is the paper's.
        app.on_mode("ego")
        texts = sorted(layers.handles[n].text for n in layers.handles if "/compare/label_" in n)
        assert texts[0].startswith("ego only (blue)") and texts[1].startswith(
            "uncertainty-aware (orange)")
        app.on_compare(False)
        assert not layers.handles["/compare/plan"].visible
        assert app.errors == []
    finally:
        c.close()
        d.stop()


def test_the_playlist_classifies_every_scenario_and_counts_each_class():
    """Every row is classified as a dashboard session opens it, by the same top plans as the
    badges; the counts add up; the story scene is the class the demo wants."""
    cat = demo_catalog()
    rows = cat.entries()
    out = OutcomeIndex(cat, TEST_SETTINGS).start()
    assert out.job.wait_finished(300) and out.job.error == ""
    got = out.snapshot()
    assert set(got) | out.skipped == set(rows)
    from cobev_app.model.session import Session

    s = Session(cat, TEST_SETTINGS)
    for e in rows[:6]:
        s.load(e)
        assert got[e].collides == tuple((m, not decision(s, m).safe) for m in MODES)
        assert got[e].links == tuple((m, decision(s, m).links) for m in MODES)
    for mode in ("uncertainty", "naive", "ego"):
        counts = ListFilter(mode=mode).counts(rows, got)["outcome"]
        assert sum(counts[k] for k in CLASSES) == counts[ALL] == len(rows)
    assert outcome_class(got[story_entry(cat)], "uncertainty") == "story"
    assert class_label("story", "ego") == "ego hits, uncertainty safe, talks"


def test_has_communicators_means_the_mode_links_to_one():
    """Issue 23: "has communicators" counts the scenarios where the selected mode actually
    talks (links > 0), not those with seeded supporters. The story scene at frame 40 has two
    seeded supporters (2, 3), both plans collide, and the uncertainty-aware mode links to
    neither (nor does selective); naive links to both: "no links" for the first two, "both
    collide" for naive. At frame 30 the fused mode links to one and is safe: the story."""
    from cobev_app.model.playlist import classify
    from cobev_app.model.session import Session

    cat = Catalog([story_source()])
    s = Session(cat, TEST_SETTINGS)
    f40 = next(e for e in cat.entries() if (e.frame0, e.ego_id) == (40, "1"))
    o = classify(s, f40)
    assert s.state.comm and f40.comm_ids == ("2", "3")  # seeded supporters, switched on
    assert dict(o.links)["uncertainty"] == 0 and dict(o.links)["naive"] == 2
    assert o.hits("ego") and o.hits("uncertainty")
    assert outcome_class(o, "uncertainty") == "no_comm"
    assert outcome_class(o, "selective") == "no_comm"
    assert outcome_class(o, "naive") == "both_collide"
    story = classify(s, story_entry(cat))
    assert dict(story.links)["uncertainty"] == 1
    assert outcome_class(story, "uncertainty") == "story"
    # Long-form words in the details, the short form in the dropdown.
    assert class_label("no_comm", "uncertainty") == "uncertainty: no links"
    assert len(class_label("both_collide", "selective")) <= 34


def test_a_long_list_is_paged_not_cut():
    assert pages(0, 300) == ["0 of 0"]
    assert pages(301, 300) == ["1-300 of 301", "301-301 of 301"]
    assert pages(1440, 300)[-1] == "1201-1440 of 1440"


def test_the_list_pages_through_every_match(monkeypatch):
    """More matches than a page: a "List page" dropdown, and every row is on some page."""
    from cobev_app.gui import tabs
    from cobev_app.server import Dashboard
    from cobev_app.testing.headless import HeadlessClient

    monkeypatch.setattr(tabs, "MAX_LIST", 4)
    cat = demo_catalog()
    rows = cat.entries()
    d = Dashboard(cat, port=free_port(), settings=TEST_SETTINGS)
    c = HeadlessClient(d.port)
    try:
        (app,) = d.wait_for_clients(1, timeout_s=120)
        wait(lambda: app.session.entry is not None)
        tab = app.panels.scenarios
        tab.refresh_list()
        assert tab.page.visible and list(tab.page.options) == pages(len(rows), 4)
        assert f"{len(rows)} of {len(rows)} scenarios pass the filters; page 1 of" in (
            tab.scenario.hint)
        seen = set()
        for i, label in enumerate(tab.page.options):
            c.set_gui("List page", label)
            page = set(cat.snapshot()[4 * i:4 * i + 4])
            wait(lambda page=page: set(tab.shown) - {app.session.entry} == page - {
                app.session.entry})
            seen |= set(tab.shown)
        assert seen == set(rows)
        assert app.errors == []
    finally:
        c.close()
        d.stop()
