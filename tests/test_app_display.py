"""What the dashboard draws and says, browser-free (issue 23's screenshot pass; the browser
side: ``tests/test_browser_features.py``), on the story scene of ``test_browser`` (the ego
alone hits the pedestrian P1 it never saw at +1.0 s; the uncertainty-aware plan, linked to one
supporter, is safe):

- the time slider marks the compare plan's collision too, told apart ("orange ✕ P1");
- labels are placed so that none overlaps another (``style.place_labels``);
- red crosses only on the top-10 candidates of the selected mode, never on all 64;
- hiding the candidates keeps the chosen plan (its own layer, ``plan``);
- a gizmo only for the added agent being edited;
- "Frame ego" frames the ego and its plan(s), not the communicators;
- the playlist's short labels, and the details' place in the filtered list;
- the compare view and the list's filters in the shareable link (``cobev_app.address``).

One dashboard (the story scene and the two-lane road of ``test_app_scene``) and one headless
client (``HeadlessClient``: viser's messages, no rendering)
serve the module.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from test_app_scene import SCENE, TEST_SETTINGS, free_port
from test_browser import STORY, demo_catalog

from cobev_app.model.results import decision


@pytest.fixture(scope="module")
def story_app():
    """(dashboard, client, app) on the story scenario."""
    from cobev_app.server import Dashboard
    from cobev_app.testing.headless import HeadlessClient

    cat = demo_catalog()
    d = Dashboard(cat, port=free_port(), settings=TEST_SETTINGS)
    c = HeadlessClient(d.port)
    try:
        (app,) = d.wait_for_clients(1, timeout_s=120)
        yield d, c, app
    finally:
        c.close()
        d.stop()


def story(cat):
    return next(e for e in cat.entries() if (e.scene, e.frame0, e.ego_id) == (STORY, 30, "1"))


@pytest.fixture
def app(story_app):
    """The story scenario freshly opened, uncertainty-aware on screen, compare view off."""
    from cobev_app.model.playlist import ListFilter

    d, _, app = story_app
    tab = app.panels.scenarios
    tab.filter, tab.scene.value, tab.kind.value = ListFilter(), "all", "all"
    app.on_load(story(d.catalog))
    app.on_mode("uncertainty")
    app.on_compare(False)
    app.flush_panels()
    yield app
    assert app.errors == []


def wait(pred, timeout_s: float = 30.0) -> None:
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout_s, "timed out"
        time.sleep(0.05)


# ------------------------------------------------------------------ 1. the time slider
def test_the_slider_marks_the_compare_plans_collision_apart_from_the_selected(app):
    """Uncertainty-aware on screen is safe: no mark. The compare view on (the ego alone,
    orange) hits P1 at +1.0 s: "orange ✕ P1" in place of the "+1 s" tick's words, and its
    words below; off again, the mark goes."""
    tab = app.panels.scenarios
    assert [m.label for m in tab.time._marks] == ["-3 s", "0", "+1 s"]
    alone = decision(app.session, "ego")
    assert alone.hits == ("P1",) and round(10 * alone.first_s) == 10
    app.on_compare(True)
    app.flush_panels()
    marks = {m.value: m.label for m in tab.time._marks}
    assert marks == {-29.0: "-3 s", 0.0: "0", 10.0: "orange \u2715 P1"}
    assert ("Compare plan (ego only, orange): **collides at +1.0 s with P1 (never seen)**"
            in tab.collision.content)
    assert tab.collision.content.startswith("Chosen plan (uncertainty\\-aware): safe")
    # The ego alone on screen: its own mark "✕ P1", the paper's (orange) plan safe.
    app.on_mode("ego")
    app.flush_panels()
    assert {m.value: m.label for m in tab.time._marks}[10.0] == "\u2715 P1"
    assert "Compare plan (uncertainty\\-aware, orange): safe" in tab.collision.content
    app.on_layer("compare", False)  # the Layers tab's box, no redraw: the mark goes too
    assert [m.label for m in tab.time._marks] == ["-3 s", "0", "\u2715 P1"]


def test_slider_marks_never_run_into_each_other():
    """Worked by hand, ticks at -29, 0 and 10 (``MARK_CLEAR_FRAMES`` = 6): a collision at 8
    takes the words of the "+1 s" tick 2 frames away; a second at 10 joins the first's
    words; one at 2 silences "0"; one 6 frames from another keeps its own words."""
    from cobev_app.gui.tabs import TIME_MARKS, timeline_marks

    ticks = dict(TIME_MARKS)
    assert timeline_marks(ticks, {}) == [(-29, "-3 s"), (0, "0"), (10, "+1 s")]
    assert timeline_marks(ticks, {8: "\u2715 P1"}) == [
        (-29, "-3 s"), (0, "0"), (8, "\u2715 P1"), (10, "")]
    assert timeline_marks(ticks, {8: "\u2715 P1", 10: "orange \u2715 P1"}) == [
        (-29, "-3 s"), (0, "0"), (8, "\u2715 P1 · orange \u2715 P1"), (10, "")]
    assert timeline_marks(ticks, {2: "\u2715 A", 8: "orange \u2715 B"}) == [
        (-29, "-3 s"), (0, ""), (2, "\u2715 A"), (8, "orange \u2715 B"), (10, "")]


# ------------------------------------------------------------------ 2. labels
def test_place_labels_keeps_two_labels_at_one_point_apart():
    """Worked by hand: two labels naming the same point at 10 px/m. The first keeps its place
    (bottom-left corner on the point); the second, whose first place overlaps the first,
    goes below it: its top edge LABEL_GAP_PX under the point."""
    from cobev_app.render.style import LABEL_EM_PX, LABEL_GAP_PX, label_size_px, place_labels

    texts = ["ego 1", "uncertainty-aware (blue): safe"]
    at = place_labels(texts, np.array([[5.0, 5.0], [5.0, 5.0]]), 10.0)
    _, h1 = label_size_px(texts[1])
    assert np.allclose(at[0], [5.0, 5.0])
    assert np.allclose(at[1], [5.0, 5.0 - (h1 + LABEL_GAP_PX) / 10.0])
    # The box sizes: a 9.6 px em, an "e" 0.56 em wide, 1.1 em lines padded by a fifth.
    w, h = label_size_px("ee")
    assert h == pytest.approx(1.2 * 1.1 * LABEL_EM_PX)
    assert w == pytest.approx(2 * 0.56 * LABEL_EM_PX + 0.2 * 1.1 * LABEL_EM_PX)


def label_boxes(layers) -> dict[str, np.ndarray]:
    """Every label's box (x0, y0, x1, y1, world metres) at the scale it was placed for."""
    from cobev_app.render.style import label_size_px

    s = layers.label_px_per_m
    out = {}
    for name, h in layers.handles.items():
        if name.startswith(("/labels/", "/compare/label_")):
            assert h.anchor == "bottom-left"
            x, y = layers.origin + np.asarray(h.position[:2])
            w, ht = label_size_px(h.text)
            out[h.text] = np.array([x, y, x + w / s, y + ht / s])
    return out


def test_no_two_labels_overlap(app):
    """The compare view on: the ego's label, the supporters', the never-seen pedestrian's and
    the two plans' outcome labels (each at its plan's end) overlap nowhere, at the scale they
    were placed for (1.3 times below the camera's: a zoom out that far keeps them apart).
    Before, each sat on its point: supporter 2's label covered P1's."""
    app.on_compare(True)
    layers = app.layers
    boxes = label_boxes(layers)
    assert {"ego 1", "ego only (orange): collides with P1 (never seen) after 1.0 s",
            "uncertainty-aware (blue): safe"} <= set(boxes)
    items = list(boxes.items())
    for i, (ta, a) in enumerate(items):
        for tb, b in items[i + 1:]:
            apart = a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1]
            assert apart, (ta, a, tb, b)
    assert layers.label_px_per_m == pytest.approx(layers._drawn_px_per_m / 1.3)
    # Each plan's label is by its plan's end (within a few label heights).
    s = app.session
    end = s.result(all_modes=False, mode="ego").candidates_world[
        decision(s, "ego").candidate, -1, :2]
    box = boxes["ego only (orange): collides with P1 (never seen) after 1.0 s"]
    assert abs(box[0] - end[0]) < 1e-6 or abs(box[2] - end[0]) < 1e-6
    assert abs(box[1] - end[1]) < 8 * 13 / layers.label_px_per_m


# ------------------------------------------------------------------ 3. crosses
def test_crosses_only_on_the_top10_of_the_selected_mode(app):
    """32 of the 64 candidates collide, 2 of the uncertainty-aware top-10 do: 2 crosses (two
    segments each) at those two candidates' ends, none elsewhere."""
    res = app.session.result(all_modes=False)
    assert res.colliding.sum() == 32
    top = res.ranking[:10]
    crossed = top[res.colliding[top]]
    assert len(crossed) == 2
    cross = app.layers.candidates[-1][0]
    assert len(cross) == 4
    centres = cross.mean(axis=1)  # each segment of an X is centred on its candidate's end
    ends = res.candidates_world[crossed, -1, :2]
    for c in centres:
        assert np.min(np.linalg.norm(ends - c, axis=1)) < 1e-9


# ------------------------------------------------------------------ 4. the chosen plan
def test_hiding_the_candidates_keeps_the_chosen_plans(app):
    app.on_compare(True)
    app.on_layer("candidates", False)
    try:
        layers = app.layers
        assert not layers.handles["/candidates/all"].visible
        assert layers.handles["/plan/chosen"].visible
        assert layers.handles["/compare/plan"].visible
        segs = layers.plan[0][0]  # the blue ribbon runs along the chosen candidate
        res = app.session.result(all_modes=False)
        chosen = res.candidates_world[int(res.ranking[0]), :, :2]
        assert np.allclose(segs[:, 1], chosen)
    finally:
        app.on_layer("candidates", True)


# ------------------------------------------------------------------ 5. gizmos
def test_a_gizmo_only_for_the_added_agent_being_edited(app):
    canvas, layers, s = app.canvas, app.layers, app.session
    assert canvas.gizmos == {}
    app.on_add_occluder()  # the one the fields edit: its gizmo, its box riding on it
    assert set(canvas.gizmos) == {0} and "/edit/gizmo_0/box" in layers.handles
    occ = s.state.placed[0].pose_at(s.scenario0.frame0)
    app.on_select_at(occ[0] + 40.0, occ[1] + 40.0)  # a click on the empty road: no gizmo
    assert canvas.gizmos == {} and "/edit/gizmo_0/box" not in layers.handles
    k = s.base.num_agents  # the occluder's box is drawn with the others now
    assert np.any(np.all(np.isclose(layers.boxes[0], occ[:2]), axis=1)), k
    app.on_select_at(occ[0], occ[1])  # a click on it: its gizmo again
    assert set(canvas.gizmos) == {0}
    app.on_add_pedestrian()  # the new one is edited: one gizmo
    assert set(canvas.gizmos) == {1}
    app.on_edit_placed(0)  # the Edit tab's "Added agents" names the occluder
    assert set(canvas.gizmos) == {0}
    app.on_time(5)  # a time step keeps it
    assert set(canvas.gizmos) == {0}
    app.on_remove_placed(1)
    app.on_remove_placed(0)
    assert canvas.gizmos == {}


# ------------------------------------------------------------------ 6. frame ego
def test_frame_ego_frames_the_ego_and_its_plans_not_the_communicators(app):
    s, cam = app.session, app.camera
    pts = cam.framing_points("ego")
    res = s.result(all_modes=False)
    plan = res.candidates_world[int(res.ranking[0]), :, :2]
    ego = s.recording.state_at(s.scenario0.ego, s.scenario0.frame0)[:2]
    allowed = np.vstack([ego[None], plan])

    def among(p, pool) -> bool:
        return bool(np.min(np.linalg.norm(pool - p, axis=1)) < 1e-9)

    assert all(among(p, allowed) for p in pts)
    for a in s.state.comm:  # the parked truck 2 at (6, 3) and car 3 at (14, 8)
        assert not among(s.recording.state_at(a, s.scenario0.frame0)[:2], pts)
    app.on_compare(True)  # the compare view on: the second plan is framed too
    alone = s.result(all_modes=False, mode="ego").candidates_world[
        decision(s, "ego").candidate, :, :2]
    pts = cam.framing_points("ego")
    assert all(among(p, pts) for p in alone)
    assert all(among(p, np.vstack([allowed, alone])) for p in pts)


# ------------------------------------------------------------------ 7. the playlist
def test_the_playlist_labels_are_short_and_the_details_say_the_filtered_place(story_app, app):
    """Every class label is short (at most 34 characters before its count); with the list
    filtered to the two-lane road's scene, the details of its third row say "#3 of K
    matching" and its rank in the whole index; a row the filter leaves out says so."""
    from cobev_app.model.playlist import ALL, CLASSES, class_label

    d, c, _ = story_app
    for mode in ("ego", "naive", "selective", "uncertainty", "ego*", "brake"):
        assert max(len(class_label(k, mode)) for k in (ALL, *CLASSES)) <= 34
    tab = app.panels.scenarios
    tab.refresh_list()
    rows = d.catalog.entries()
    total = len(rows)
    assert tab.details.content.startswith(f"#1 of {total} · ")  # no filter: the rank
    c.set_gui("Scene", SCENE)
    road = [e for e in rows if e.scene == SCENE]
    wait(lambda: tab.rows() == road and len(tab.shown) == len(road) + 1)
    third = road[2]
    app.on_load(third)
    rank = rows.index(third) + 1
    assert rank != 3 and len(road) < total
    assert tab.details.content.startswith(
        f"#3 of {len(road)} matching (rank {rank} of {total}) · ")
    app.on_load(story(d.catalog))  # the story scene: left out by the filter
    assert tab.details.content.startswith(
        f"not among the {len(road)} matching (rank 1 of {total}) · ")
    c.set_gui("Scene", "all")
    wait(lambda: str(tab.scene.value) == "all")


# ------------------------------------------------------------------ 9. the link
def test_the_links_view_extras_round_trip_and_refusals():
    from urllib.parse import parse_qs, urlencode

    from cobev_app.address import ViewExtras, decode_extras, extras_query

    x = ViewExtras(compare="ego", outcome="story", dce_max_m=0.5, ttc_max_s=math.inf,
                   scene="TEST_Story", kind="original")
    q = {k: v for k, v in extras_query(x).items() if v is not None}
    assert q == {"cmp": "ego", "pl": "story", "dce": "0.5", "ttc": "inf",
                 "scene": "TEST_Story", "kind": "original"}
    assert decode_extras(parse_qs(urlencode(q))) == x
    assert extras_query(ViewExtras()) == dict.fromkeys(q)  # the defaults: nothing in the URL
    assert decode_extras({}) == ViewExtras()
    for bad, words in ((("cmp", "fast"), "cmp 'fast' is not a mode"),
                       (("pl", "<b>"), "pl '<b>' is not a playlist class"),
                       (("dce", "0.7"), "dce '0.7' is not one of 0, 0.5, 1, 2, 5"),
                       (("ttc", "nan"), "ttc 'nan' is not one of"),
                       (("kind", "twin"), "kind 'twin' is not one of"),
                       (("scene", "x" * 300), "scene is not a scene name")):
        with pytest.raises(ValueError, match=words):
            decode_extras({bad[0]: [bad[1]]})
    with pytest.raises(ValueError, match="cmp given 2 times"):
        decode_extras({"cmp": ["ego", "naive"]})


def test_the_address_bar_holds_the_compare_view_and_the_filters(app, monkeypatch):
    """What ``sync_url`` writes: the compare view's mode and the playlist class beside
    ``view``; restoring them (``restore_extras``) turns the compare view on and sets the
    filter."""
    from cobev_app.address import ViewExtras, restore_extras, view_extras

    app.on_compare(True, "naive")
    tab = app.panels.scenarios
    assert view_extras(app) == ViewExtras(compare="naive")
    sent = []
    with monkeypatch.context() as m:
        m.setattr(app.address, "run_js", sent.append)  # what would go to the page
        app.address.sync_url()
    assert 'q.set("cmp", "naive");' in sent[-1] and 'q.delete("pl");' in sent[-1]
    app.on_compare(False)
    restore_extras(app, ViewExtras(compare="selective", outcome="story"))
    assert app.layers.visible["compare"] and app.compare_with == "selective"
    assert tab.filter.outcome == "story" and app.panels.talk.compare.value
    assert view_extras(app) == ViewExtras(compare="selective", outcome="story")
    restore_extras(app, ViewExtras())
    assert tab.filter.outcome == "all"
