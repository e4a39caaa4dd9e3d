"""The exported scenario round trip, browser-free: a session's edits exported as a zip data
root (``cobev_app.model.export.scenario_zip``), the zip opened as ``cobev serve --data X.zip`` opens it
(``resolve_data`` unpacks it into the cache, ``check_roots`` checks it), and the reopened session
compared with the one that exported it: the same scenario, ego, supporters switched on, mode,
added agents (an added occluder stays an added agent, never a supporter candidate) and the same
top plan and collisions in every fusion mode.

The scene is the story scene of the browser tests (a truck hides a pedestrian; a parked car
sees it), whose pedestrian track sits between vehicle tracks: the exported CSVs reorder the
agents (vehicles first), so this also checks that nothing depends on the agent order."""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import replace

import numpy as np
import pytest
from test_app_scene import TEST_SETTINGS, free_port
from test_browser import STORY, story_source

from cobev.cli.common import resolve_data
from cobev.data import DataError
from cobev.pipeline import MODES
from cobev_app.model.catalog import Catalog
from cobev_app.model.export import scenario_zip
from cobev_app.model.reopen import read_pinned, without_tracks
from cobev_app.model.results import decision
from cobev_app.model.session import Session
from cobev_app.server import check_roots


def story_session() -> Session:
    cat = Catalog([story_source()])
    s = Session(cat, TEST_SETTINGS)
    s.load(next(e for e in cat.entries() if (e.scene, e.frame0, e.ego_id) == (STORY, 30, "1")))
    return s


def outcomes(s: Session) -> dict:
    """Per mode: the top candidate, what it hits (track ids), links and bytes on the channel."""
    out = {}
    for m in MODES:
        d = decision(s, m)
        out[m] = (d.candidate, d.hits, d.hit_unseen, d.links, d.bytes)
    return out


def reopen_zip(data: bytes, name: str, tmp_path, monkeypatch) -> Session:
    """The zip as ``cobev serve --data X.zip`` opens it, and a session on its opening row."""
    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    z = tmp_path / name
    z.write_bytes(data)
    roots = check_roots([resolve_data(z)])
    cat = Catalog(roots)
    (entry,) = cat.entries()  # a pinned root lists its one scenario
    s = Session(cat, TEST_SETTINGS)
    s.load(entry)
    return s


def test_exported_zip_reopens_as_the_selected_scenario(tmp_path, monkeypatch):
    s = story_session()
    occ = s.add_occluder()
    ped = s.add_pedestrian()
    car3 = s.base.index_of("3")
    s.set_comm(car3, car3 not in s.state.comm)  # switch the parked car's supporter state
    s.set_mode("selective")
    s.set_time(-7)
    want = outcomes(s)
    comm_ids = s.scenario.comm_ids
    data, name = scenario_zip(s)
    members = zipfile.ZipFile(io.BytesIO(data)).namelist()
    assert any(m.endswith("/scenario.json") for m in members)

    s2 = reopen_zip(data, name, tmp_path, monkeypatch)
    e = s2.entry
    assert (e.scene, e.recording, e.frame0, e.ego_id) == (STORY, "000", 30, "1")
    assert s2.scenario.comm_ids == comm_ids and s2.state.mode == "selective" and s2.t == -7
    assert [(p.track_id, p.kind, p.origin) for p in s2.state.placed] == [
        (occ.track_id, "occluder", "manual"), (ped.track_id, "pedestrian", "manual")]
    for a, b in zip(s.state.placed, s2.state.placed, strict=True):
        assert np.array_equal(a.frames, b.frames) and np.allclose(a.poses, b.poses, atol=1e-9)
    # The added tracks are not data: no supporter candidate, not in the base recording.
    assert occ.track_id not in s2.base.track_ids.tolist()
    assert occ.track_id not in {str(s2.base.track_ids[a]) for a in s2.comm_choices}
    assert {occ.track_id, ped.track_id} <= set(s2.recording.track_ids.tolist())
    assert outcomes(s2) == want
    # Every mode once more, with the modes' own settings switched (same top plans).
    s.set_mode("uncertainty")
    s2.set_mode("uncertainty")
    assert outcomes(s2) == outcomes(s)


def test_reopened_twin_keeps_the_adversarial_origin(tmp_path, monkeypatch):
    s = story_session()
    s.add_occluder()
    p = replace(s.state.placed[0], origin="adversarial")
    s._push(replace(s.state, placed=(p,)))
    data, name = scenario_zip(s)
    s2 = reopen_zip(data, name, tmp_path, monkeypatch)
    assert [(q.track_id, q.origin) for q in s2.state.placed] == [(p.track_id, "adversarial")]


def test_a_bad_scenario_file_is_refused_at_start_up(tmp_path):
    s = story_session()
    data, _ = scenario_zip(s)
    zipfile.ZipFile(io.BytesIO(data)).extractall(tmp_path)
    (root,) = [d for d in tmp_path.iterdir() if d.is_dir()]
    meta = json.loads((root / "scenario.json").read_text())
    assert read_pinned(root).key == (STORY, "000", 30, "1")
    (root / "scenario.json").write_text(json.dumps({**meta, "recording": "999"}))
    with pytest.raises(DataError, match="does not hold"):
        check_roots([root])
    (root / "scenario.json").write_text(json.dumps({**meta, "frame0": "30"}))
    with pytest.raises(DataError, match="'frame0' must be int"):
        check_roots([root])


def test_without_tracks_keeps_the_others_in_order():
    rec = story_source().load(STORY, "000")
    out = without_tracks(rec, {"P1"})
    assert out.track_ids.tolist() == [t for t in rec.track_ids.tolist() if t != "P1"]
    k = out.index_of("3")
    assert np.array_equal(out.track(k)[1], rec.track(rec.index_of("3"))[1])
    assert without_tracks(rec, {"nope"}) is rec


def test_tour_words_keep_id_case_and_say_why_nobody_talks():
    """Step 1 keeps ids as they are ("P1", was "p1" from str.capitalize); step 4 with every
    communicator switched off says so ("the ego's best plan is collides with A1" before)."""
    from cobev_app.model.story import step_markdown

    s = story_session()
    blind = step_markdown(s, 0)
    assert "P1" in blind and "p1" not in blind
    for a in list(s.state.comm):
        s.set_comm(a, False)
    fused = step_markdown(s, 3)
    assert "no supporter is switched on" in fused and "is collides" not in fused
    assert "weighted by its own uncertainty (Eq. 15)" in fused


def test_the_chosen_plan_plays_out_in_the_planning_window(tmp_path):
    """At +1.0 s the ego's box is where the selected mode's chosen plan ends (it replayed the
    recorded track: the "safe" car drove into the pedestrian), its recorded box is drawn too,
    washed out; the ego-only plan's box overlaps the pedestrian it hits, the fused one's not."""
    from cobev.scenarios.collisions import obb_overlap
    from cobev_app.render.style import RECORDED_EGO_COLOR
    from cobev_app.server import Dashboard
    from cobev_app.testing.headless import HeadlessClient

    cat = Catalog([story_source()])
    entry = next(e for e in cat.entries() if (e.scene, e.frame0, e.ego_id) == (STORY, 30, "1"))
    d = Dashboard(cat, port=free_port(), settings=TEST_SETTINGS, build_gui=False)
    c = HeadlessClient(d.port)
    try:
        (app,) = d.wait_for_clients(1, timeout_s=120)
        app.on_load(entry)
        rec = app.session.recording
        ped = rec.index_of("P1")
        hit = {}
        for mode in ("ego", "uncertainty"):
            app.on_mode(mode)
            app.on_time(10)
            res = app.session.result(all_modes=False)
            end = res.candidates_world[int(res.ranking[0]), -1]
            xy, yaw, length, width, colors = app.layers.boxes
            assert tuple(colors[0]) == RECORDED_EGO_COLOR  # the recorded ego, first
            recorded = rec.state_at(app.session.scenario0.ego, entry.frame0 + 10)
            assert np.allclose(xy[0], recorded[:2])
            i = 1 + list(app.session.frame_view().agent_index).index(app.session.scenario0.ego)
            assert np.allclose(xy[i], end[:2]) and np.isclose(yaw[i], end[2])
            p = 1 + list(app.session.frame_view().agent_index).index(ped)
            hit[mode] = bool(obb_overlap(xy[i], yaw[i], length[i], width[i],
                                         xy[p], yaw[p], length[p], width[p]))
            app.on_time(0)
            assert len(app.layers.boxes[0]) == len(app.session.frame_view().agent_index)
        assert hit == {"ego": True, "uncertainty": False}
        assert app.errors == []
    finally:
        c.close()
        d.stop()


def test_generate_adversarial_uses_the_sessions_supporters_and_says_what_it_did():
    """The generator gets the communicators switched on (it drew its own; a placed agent could
    be one), and the notice says what the new agents do to the decisions (it said "added
    occluder A1 hiding pedestrian PA1" whatever the outcome)."""
    from cobev.scenarios import adversary
    from cobev_app.model.results import PAPER_MODE
    from cobev_app.server import Dashboard
    from cobev_app.testing.headless import HeadlessClient

    cat = Catalog([story_source()])
    entry = next(e for e in cat.entries() if (e.scene, e.frame0, e.ego_id) == (STORY, 30, "1"))
    d = Dashboard(cat, port=free_port(), settings=TEST_SETTINGS, build_gui=False)
    c = HeadlessClient(d.port)
    seen, told = [], []
    real = adversary.generate_augmentation

    def spy(*args, **kwargs):
        seen.append(kwargs.get("scenario"))
        return real(*args, **kwargs)

    try:
        (app,) = d.wait_for_clients(1, timeout_s=120)
        app.on_load(entry)
        app.notify = lambda title, body, color="blue": told.append((title, body))
        adversary.generate_augmentation = spy
        on = app.session.scenario.comm
        assert app.on_generate_adversarial(0) is True  # the story scene has room for one
        assert seen[-1].comm == on
        alone, fused = decision(app.session, "ego"), decision(app.session, PAPER_MODE)
        title, body = told[-1]
        assert title == "Adversarial augmentation" and body.startswith("added occluder A1")
        assert ("stays safe" in body) == alone.safe and body.endswith("is safe.") == fused.safe
        assert f"with {fused.links} link(s)" in body
        # With agents placed, the generator's supporters are still the base communicators.
        app.on_generate_adversarial(1)
        placed = set(range(app.session.base.num_agents, app.session.recording.num_agents))
        assert placed and seen[-1].comm == on and not set(seen[-1].comm) & placed
        assert app.errors == []
    finally:
        adversary.generate_augmentation = real
        c.close()
        d.stop()


def test_a_supporter_keeps_its_colour_when_another_is_switched_off():
    """Box, ray and link colours follow ``Session.color_slot`` (fixed per scenario): they were
    the position among the communicators switched on, so switching one off recoloured the
    others."""
    from cobev_app.render import draw

    s = story_session()
    first, second = s.scenario.comm[:2]
    before = draw.agent_colors(s.frame_view(), s)
    k = list(s.frame_view().agent_index).index(second)
    s.set_comm(first, False)
    after = draw.agent_colors(s.frame_view(), s)
    assert tuple(after[k]) == tuple(before[k]) == draw.sensor_color(s.color_slot(second))
    assert s.color_slot(second) == 2 and s.color_slot(s.scenario0.ego) == 0
    assert tuple(draw.sensor_color(2)) != tuple(draw.sensor_color(1))
