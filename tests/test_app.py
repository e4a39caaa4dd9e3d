"""Browser-free dashboard tests: a real ViserServer on a free port, clients that speak viser's
websocket protocol (cobev_app.testing.headless), and the same named callbacks the GUI widgets call."""

from __future__ import annotations

import io
import json
import time
import zipfile

import numpy as np
import pytest
from test_app_progressive import wait_until
from test_app_scene import FRAME0, TEST_SETTINGS, ego_entry, free_port, road_catalog

from cobev.classes import BevClass
from cobev_app.server import Dashboard
from cobev_app.testing.headless import HeadlessClient


@pytest.fixture(scope="module")
def dash():
    d = Dashboard(road_catalog(), port=free_port(), settings=TEST_SETTINGS)
    yield d
    d.stop()


def shadow_cells(app) -> int:
    ob = app.session.frame_view().observations[0]
    return int((ob.classes == BevClass.SHADOW).sum())


def test_scene_has_one_node_per_layer(client_app):
    _, app = client_app
    assert "/forecast/0" not in app.layers.handles  # hidden by default: not drawn
    app.on_layer("forecast", True)
    app.on_layer("sdf", True)
    names = set(app.layers.handles)
    for node in (
        "/map/borders",
        "/map/markings",
        "/agents/boxes",
        "/agents/unseen",
        "/rays/all",
        "/shadow/0",
        "/forecast/0",
        "/sdf/0",
        "/candidates/all",
        "/labels/0",
    ):
        assert node in names
    assert app.errors == []
    assert app.panels.results.content.count("|") > 20  # the results table is filled
    assert "P1" in app.panels.results.content  # the hidden pedestrian is reported unseen


def _dist_to_polyline(p: np.ndarray, line: np.ndarray) -> float:
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))


def test_map_polylines_are_simplified_within_tolerance():
    from cobev_app.render.style import simplify_polyline

    t = np.linspace(0, np.pi / 2, 200)  # a 20 m radius quarter circle, then 30 m straight
    arc = np.stack([20 * np.cos(t), 20 * np.sin(t)], axis=1)
    line = np.stack([np.zeros(100), np.linspace(20, 50, 100)], axis=1)
    pts = np.concatenate([arc, line[1:]]) + 1000.0
    out = simplify_polyline(pts, 0.02)
    assert len(out) < len(pts) / 5
    assert np.array_equal(out[0], pts[0]) and np.array_equal(out[-1], pts[-1])
    assert max(_dist_to_polyline(p, out) for p in pts) <= 0.02 + 1e-9
    assert len(simplify_polyline(pts, 0.0)) == len(pts)


def test_rasters_composite_into_one_cropped_north_up_image():
    from cobev_app.render.style import composite_rgba

    img = np.zeros((40, 20, 4), np.uint8)  # 40 rows (agent y) x 20 columns (agent x), 0.5 m
    img[0:2, 18:20] = (200, 0, 0, 100)  # the agent's front-left corner (+x, +y)
    size = (20.0, 10.0)
    out, (x0, y0, x1, y1) = composite_rgba([img], [np.array([100.0, 50.0, 0.0])], size)
    assert out.shape == (2, 2, 4) and (out[..., 3] == 100).all() and (out[..., 0] == 200).all()
    assert np.allclose([x0, y0, x1, y1], [104.0, 59.0, 105.0, 60.0])
    # Heading +90 deg: the agent's +x points north, its +y west: the corner is north-west.
    out, (x0, y0, x1, y1) = composite_rgba([img], [np.array([100.0, 50.0, np.pi / 2])], size)
    assert np.allclose([x0, y0, x1, y1], [90.0, 54.0, 91.0, 55.0], atol=1e-6)
    # A second raster over the first: alpha adds up ("over"), colours mix, nothing else shown.
    other = np.zeros_like(img)
    other[0:2, 18:20] = (0, 0, 200, 100)
    out, _ = composite_rgba([img, other], [np.array([100.0, 50.0, 0.0])] * 2, size)
    a = 100 / 255
    assert np.allclose(out[..., 3], 255 * (a + a * (1 - a)), atol=1)
    assert (out[..., 2] > out[..., 0]).all() and (out[..., 0] > 0).all()
    assert composite_rgba([np.zeros_like(img)], [np.zeros(3)], size) is None


@pytest.mark.parametrize("colours", [1, 7, 300])
def test_composite_matches_a_cell_by_cell_reference(colours):
    """Every cell of the composite is the "over" of what each raster holds under the cell's
    centre, on rotated rasters with one, a few (the palette scan) and many (the sort) colours;
    cells whose centre lies within 1e-6 of a raster pixel's edge are skipped (either side is
    right)."""
    from cobev_app.render.style import composite_rgba

    rng = np.random.default_rng(colours)
    size, (h, w) = (12.0, 9.0), (24, 18)
    images, poses = [], []
    for _ in range(3):
        palette = rng.integers(0, 256, (colours, 4)).astype(np.uint8)
        palette[:, 3] = rng.integers(1, 256, colours)
        img = np.zeros((h, w, 4), np.uint8)
        hit = rng.random((h, w)) < 0.6
        img[hit] = palette[rng.integers(0, colours, int(hit.sum()))]
        images.append(img)
        poses.append(np.array([*rng.normal(0, 2, 2), rng.uniform(-np.pi, np.pi)]))
    out, (x0, y0, x1, y1) = composite_rgba(images, poses, size)
    rows, cols = out.shape[:2]
    res = (x1 - x0) / cols
    assert np.isclose((y1 - y0) / rows, res)
    checked = 0
    for i in range(rows):
        for j in range(cols):
            x, y = x0 + (j + 0.5) * res, y1 - (i + 0.5) * res
            acc, ambiguous = np.zeros(4, np.float32), False
            for img, (px, py, yaw) in zip(images, poses, strict=True):
                c, s = np.cos(yaw), np.sin(yaw)
                u = (c * (x - px) + s * (y - py)) / (size[1] / w) + w / 2
                v = h / 2 - (-s * (x - px) + c * (y - py)) / (size[0] / h)
                ambiguous |= min(abs(u - round(u)), abs(v - round(v))) < 1e-6
                r, q = int(np.floor(v)), int(np.floor(u))
                if 0 <= r < h and 0 <= q < w and img[r, q, 3]:
                    pix = img[r, q].astype(np.float32)
                    a = pix[3:4] / 255.0
                    acc[:3] = pix[:3] * a + acc[:3] * (1 - a)
                    acc[3:] = a + acc[3:] * (1 - a)
            if ambiguous:
                continue
            want = np.zeros(4, np.uint8)
            if acc[3] > 0:
                acc[:3] /= acc[3:]
                acc[3] *= 255.0
                want = np.round(acc).clip(0, 255).astype(np.uint8)
            assert (out[i, j] == want).all(), (i, j, out[i, j], want)
            checked += 1
    assert checked > 0.99 * rows * cols and (out[..., 3] > 0).mean() > 0.3


def test_occluder_on_line_of_sight_changes_shadow_and_ranking(client_app):
    _, app = client_app
    app.on_mode("ego")
    app.on_add_occluder()
    s = app.session
    far = s.recording.state_at(s.scenario0.ego, FRAME0)[:2] + [-35.0, 12.0]
    app.on_move_placed(0, far[0], far[1], 0.0)
    shadow0, rank0 = shadow_cells(app), s.result(all_modes=False).ranking.copy()
    ego_xy = s.recording.state_at(s.scenario0.ego, FRAME0)[:2]
    # Between the ego and car 3 (12 m ahead in the other lane), along the line of sight.
    app.on_move_placed(0, ego_xy[0] + 7.0, ego_xy[1] + 1.8, 0.25)
    assert shadow_cells(app) > shadow0 + 50
    rank1 = s.result(all_modes=False).ranking
    assert not np.array_equal(rank0, rank1)
    car3 = s.recording.index_of("3")
    assert not s.frame_view().scans[0].hit_index.tolist().count(car3)  # car 3 now hidden
    assert app.errors == []
    # Undo brings the previous placement back, and its ranking.
    assert app.session.undo()
    assert np.array_equal(s.result(all_modes=False).ranking, rank0)


def test_real_gui_messages_switch_mode_and_toggle_communicator(client_app):
    c, app = client_app
    # Only changed nodes are re-sent (the candidates may look the same in both modes), so the
    # server's state is what is awaited, not a scene message.
    c.set_gui("Fusion mode", "naive (ego + all)")
    wait_until(lambda: app.session.state.mode == "naive", 10, "the mode switch")
    agent = app.session.comm_choices[0]
    label = f"vehicle {app.session.base.track_ids[agent]}"
    on = agent in app.session.state.comm
    c.set_gui(label, not on)
    wait_until(lambda: (agent in app.session.state.comm) is (not on), 10, "the toggle")
    assert len(app.session.result().links) == len(app.session.state.comm)  # naive links all
    t = c.set_gui("Time t (frames)", 5)
    c.node_received("/agents/boxes", t)
    assert app.session.t == 5
    assert app.errors == []


def test_gizmo_drag_message_moves_the_occluder(client_app):
    c, app = client_app
    app.on_add_occluder()
    gizmo = c.wait_for(lambda r: r.type == "TransformControlsMessage", since=0.0)
    before = app.session.state.placed[0].pose_at(FRAME0).copy()
    pos = np.asarray(app.canvas.gizmos[0].position) + [2.0, 0.0, 0.0]
    yaw = 0.3
    t = c.drag(gizmo.name, pos, (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)), gizmo.owner)
    c.node_received("/agents/outline", t)  # the moved occluder's outline, updated in place
    after = app.session.state.placed[0].pose_at(FRAME0)
    # Its box rides on the gizmo (the browser moved it already): a rigid move re-sends none.
    assert "/edit/gizmo_0/box" in app.layers.handles
    time.sleep(0.3)
    assert not [r for r in c.received if r.time >= t and r.name == "/edit/gizmo_0/box"]
    assert after[0] == pytest.approx(before[0] + 2.0, abs=1e-3)
    assert after[2] == pytest.approx(yaw, abs=1e-3)


def assert_same_result(got, ref) -> None:
    """Two pipeline results hold the same numbers: plan, scores, links, outcomes, every
    agent's forecast, costmap and score table (values, NaN where NaN)."""
    eq = np.testing.assert_array_equal
    for field in ("ranking", "scores", "colliding", "candidates_world", "unseen"):
        eq(getattr(got, field), getattr(ref, field), err_msg=field)
    assert got.links == ref.links and got.bytes == ref.bytes and got.mode == ref.mode
    assert got.outcomes == ref.outcomes and got.concern == ref.concern
    assert sorted(got.forecasts) == sorted(ref.forecasts) and sorted(got.tables) == sorted(
        ref.tables)
    for a, af in got.forecasts.items():
        bf = ref.forecasts[a]
        for name, u, v in (("pose", af.pose, bf.pose), ("P", af.forecast.P, bf.forecast.P),
                           ("M", af.forecast.M, bf.forecast.M), ("sdf", af.sdf, bf.sdf)):
            eq(u, v, err_msg=f"agent {a}: {name}")
    for a, table in got.tables.items():
        for name in ("C", "f_o", "p_o", "f_s", "p_s"):
            eq(getattr(table, name), getattr(ref.tables[a], name), err_msg=f"table {a}: {name}")


def test_drag_sends_first_windows_at_once_and_its_plan_equals_a_fresh_run(client_app, monkeypatch):
    """A drag's poses are applied as they come, each one's first window sent without waiting
    for the pipeline (slowed to 0.5 s a run here, as the CNN is on 2 loaded cores), the runs
    coalesced to the newest pose; the plan drawn at the end is a fresh pipeline run on the
    edited scene: a recording built from scratch, no cache, every number equal."""
    from dataclasses import replace

    from cobev.pipeline import run_scenario
    from cobev.scenarios.augment import apply_augmentation
    from cobev_app.camera_control import REFRAME_S
    from cobev_app.model import session as session_mod

    _, app = client_app
    t_load = time.monotonic()
    app.on_mode("ego")
    app.on_add_occluder()
    app.flush_panels()
    s = app.session
    before = s.result(all_modes=False)
    # The camera frames the ego once more REFRAME_S after the load (under the lock, asking
    # for the result): not during the drag.
    time.sleep(max(0.0, REFRAME_S + 0.2 - (time.monotonic() - t_load)))

    def slow_run(*a, **k):
        time.sleep(0.5)
        return run_scenario(*a, **k)

    monkeypatch.setattr(session_mod, "run_scenario", slow_run)
    # From the spawn spot to the line of sight between the ego and car 3, which it hides
    # (test_occluder_on_line_of_sight_changes_shadow_and_ranking).
    start = s.state.placed[0].pose_at(FRAME0)[:3]
    ego_xy = s.recording.state_at(s.scenario0.ego, FRAME0)[:2]
    end = np.array([ego_xy[0] + 7.0, ego_xy[1] + 1.8, 0.25])
    poses = [tuple(start + (end - start) * k / 5) for k in range(1, 6)]
    t0 = time.monotonic()
    for pose in poses:
        app.on_drag_placed(0, *pose)
        assert s.state.placed[0].pose_at(FRAME0) == pytest.approx(pose)  # applied at once
    took = time.monotonic() - t0
    assert took < 1.0, took  # five runs in line would take 2.5 s
    app.plan_worker.settle()
    monkeypatch.undo()  # the results panel's runs (every mode) at full speed
    app.flush_panels()
    assert app.errors == []
    worker = app.plan_worker
    assert worker.ran < len(poses) and worker.ran + worker.dropped == len(poses)
    sc = s.scenario0
    rec = s.base
    for q in s.state.placed:
        rec = apply_augmentation(rec, q.augmentation(sc.ego_id, sc.frame0))
    ref = run_scenario(rec, s.roadmap, s.scenario, replace(s.settings, all_modes=False))
    assert app.drawn is s.result(all_modes=False)
    assert_same_result(app.drawn, ref)
    assert app.canvas.plan[1] == int(ref.ranking[0])
    assert not np.array_equal(before.scores, ref.scores)  # the drag changed the scores
    assert 0.0 < app.timings["scene"] < app.timings["plan"]


def test_two_sessions_are_isolated(dash):
    known = set(dash.apps)
    c1 = HeadlessClient(dash.port)
    a1 = dash.wait_for_new_app(known)
    c2 = HeadlessClient(dash.port)
    a2 = dash.wait_for_new_app(known | {a1.client.client_id})
    try:
        for a in (a1, a2):
            a.on_load(ego_entry(dash.catalog))
        a1.on_mode("ego*")
        a1.on_add_occluder()
        assert a2.session.state.mode != "ego*"
        assert a2.session.state.placed == ()
        assert a2.session.recording.num_agents == a1.session.base.num_agents
        c1.wait_for(lambda r: r.name == "/edit/gizmo_0", since=0.0)
        a2.on_time(1)  # a later message to c2, so anything sent before it has arrived
        c2.node_received("/agents/boxes", since=0.0)
        assert "/edit/gizmo_0" not in {r.name for r in c2.received}
    finally:
        c1.close()
        c2.close()


def test_failed_action_notifies_and_server_survives(client_app):
    c, app = client_app
    assert app.on_mode("no-such-mode") is None
    assert app.errors and "no-such-mode" in app.errors[-1]
    c.wait_for(lambda r: r.type == "NotificationShowMessage", since=0.0)
    app.on_remove_placed(7)  # nothing there
    app.on_generate_adversarial(0)  # may fail on this tiny road; must not raise either way
    app.on_time(2)
    assert app.session.t == 2


def test_generate_adversarial_says_in_one_sentence_why_nothing_fits(client_app, monkeypatch):
    c, app = client_app
    told = []
    monkeypatch.setattr(app, "notify", lambda title, body, color=None: told.append((title, body)))
    app.on_load(next(e for e in app.catalog.entries() if e.ego_id == "4"))  # the parked truck
    assert app.on_generate_adversarial(0) is False and app.errors == []
    assert told == [("No adversarial augmentation", "No adversarial augmentation fits this "
                     "scenario: the ego drives 0.0 m/s at t = 0, below 2.0 m/s, so it has no "
                     "path ahead to hide a pedestrian on.")]
    assert app.session.state.placed == ()
    app.on_load(next(e for e in app.catalog.entries() if e.ego_id == "1"))
    assert app.on_generate_adversarial(0) is True and app.errors == []
    assert [p.kind for p in app.session.state.placed] == ["occluder", "pedestrian"]
    assert told[-1][0] == "Adversarial augmentation"


def test_results_panel_waits_for_back_to_back_edits_to_pause(client_app, monkeypatch):
    """A drag's edits come back to back; the results panel (every mode: 100-200 ms under the
    app's lock with the CNN) is refreshed once they pause, never between two of them, where
    it would delay the next. Each edit here takes over 0.2 s (a slowed pipeline), longer than
    the panel's debounce."""
    _, app = client_app
    app.on_add_occluder()
    app.flush_panels()
    session = app.session
    result = session.result

    def slow_result(*a, **k):
        time.sleep(0.25)
        return result(*a, **k)

    monkeypatch.setattr(session, "result", slow_result)
    refreshes: list[float] = []
    refresh = app.panels.refresh

    def counted(what="all"):
        if what == "result":
            refreshes.append(time.monotonic())
        return refresh(what)

    monkeypatch.setattr(app.panels, "refresh", counted)
    t0 = time.monotonic()
    for k in range(5):
        x, y, yaw = session.state.placed[0].pose_at(session.scenario0.frame0)[:3]
        app.on_move_placed(0, x + 0.3 * (1 if k % 2 else -1), y, yaw)
    t1 = time.monotonic()
    assert t1 - t0 > 5 * 0.25
    wait_until(lambda: refreshes, timeout_s=10, what="the results panel refreshed")
    time.sleep(0.5)
    assert len(refreshes) == 1 and refreshes[0] >= t1, (t0, t1, refreshes)
    assert app.errors == []


def test_time_scrub_moves_boxes_and_keeps_forecast_until_its_step_changes(client_app):
    c, app = client_app
    import time

    app.on_layer("forecast", True)
    t0 = time.perf_counter()
    app.on_time(-5)
    c.node_received("/agents/boxes", t0)  # everything sent before has arrived (FIFO)
    xy_a = app.session.frame_view().xy.copy()
    t = c.set_gui("Time t (frames)", -4)
    c.node_received("/agents/boxes", t)
    assert not np.allclose(app.session.frame_view().xy, xy_a)
    assert not [r for r in c.received if r.time >= t and r.name == "/forecast/0"]
    app.on_time(3)
    assert app.layers._keys["forecast"][1] == 2  # step t = 3 shown


def test_export_zip_is_a_data_root_and_playback_is_html(client_app, tmp_path):
    _, app = client_app
    app.on_add_occluder()
    app.on_add_pedestrian()
    data = app.on_export_zip()
    zipfile.ZipFile(io.BytesIO(data)).extractall(tmp_path)
    (root,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    from cobev.data import DataRoot

    dr = DataRoot(root)
    rec = dr.load(dr.scenes()[0], dr.recordings(dr.scenes()[0])[0])
    assert {"A1", "PA1"} <= set(rec.track_ids.tolist())
    aug = json.loads((root / "augmentation.json").read_text())
    assert aug["occluder_id"] == "A1" and aug["pedestrian_id"] == "PA1"
    html = app.on_export_playback("html")
    assert b"__VISER_EMBED_DATA__" in html
    assert app.errors == []


def test_cli_serve_parser_defaults_to_localhost():
    import argparse

    from cobev.cli import serve

    parser = argparse.ArgumentParser()
    serve.add_parser(parser.add_subparsers())
    args = parser.parse_args(["serve", "--data", "a", "--data", "b", "--port", "0"])
    assert args.host == "127.0.0.1" and args.port == 0 and [str(p) for p in args.data] == ["a", "b"]


def test_opening_prefers_a_story_told_by_talking_and_skips_loads_it_cannot_use(monkeypatch):
    """choose_opening, its rule alone (pipeline outcomes stubbed per entry): a supporter-less
    twin that tells the story is only the fallback; the first entry with supporters whose fused
    plan is safe with a link wins; once a fallback is known, entries without supporters are not
    loaded (each load runs the forecaster); none telling the story gives the first entry."""
    from types import SimpleNamespace

    from cobev_app.model import story

    # name -> (comm_ids, tells the story, links of the paper's mode)
    rows = {"lone": ((), True, 0), "quiet": ((), False, 0), "sup_no": (("5",), False, 1),
            "sup_unlinked": (("6",), True, 0), "talks": (("7",), True, 2), "later": (("8",), True, 1)}
    loaded = []

    class FakeSession:
        def __init__(self, catalog, settings):
            self.entry = None

        def load(self, e):
            loaded.append(e.name)
            self.entry = e

    class FakeCatalog:
        version = 0

        def __init__(self, names):
            self.rows = [SimpleNamespace(name=n, comm_ids=rows[n][0]) for n in names]

        def snapshot(self):
            return self.rows

        def pinned(self, e):
            return None

    monkeypatch.setattr(story, "Session", FakeSession)
    monkeypatch.setattr(story, "tells_the_story", lambda s: rows[s.entry.name][1])
    monkeypatch.setattr(story, "decision", lambda s, mode: SimpleNamespace(links=rows[s.entry.name][2]))
    cat = FakeCatalog(["lone", "quiet", "sup_no", "sup_unlinked", "talks", "later"])
    assert story.choose_opening(cat, "settings-a").name == "talks"
    assert loaded == ["lone", "sup_no", "sup_unlinked", "talks"]  # "quiet" skipped, stop at "talks"
    loaded.clear()
    assert story.choose_opening(FakeCatalog(["quiet", "lone", "sup_unlinked"]), "b").name == "lone"
    assert loaded == ["quiet", "lone", "sup_unlinked"]
    assert story.choose_opening(FakeCatalog(["quiet", "sup_no"]), "c").name == "quiet"


def test_unchecking_a_communicator_moves_the_count_slider(client_app):
    """The "Supporters switched on" slider follows the checkboxes (it stayed at 3)."""
    _, app = client_app
    on = list(app.session.state.comm)
    assert app.panels.talk.num_comm.value == len(on) >= 2
    app.on_toggle_comm(on[0], False)
    assert app.panels.talk.num_comm.value == len(on) - 1 == len(app.session.state.comm)
    app.on_toggle_comm(on[0], True)
    assert app.panels.talk.num_comm.value == len(on)
    assert app.errors == []


def test_the_scenario_list_says_when_it_is_capped(client_app, monkeypatch):
    """More matching rows than a page of the list: the hint says how many match, the page,
    and that Next critical walks them all (the list was cut at 300 without a word), and it
    does; the "List page" dropdown reaches every row (``test_app_features``)."""
    from cobev_app.gui import tabs as tabs_mod

    _, app = client_app
    matching = app.panels.scenarios.rows()
    assert len(matching) >= 3
    monkeypatch.setattr(tabs_mod, "MAX_LIST", 1)
    app.panels.refresh("list")
    hint = app.panels.scenarios.scenario.hint
    assert hint.startswith(f"{len(matching)} of {len(app.catalog.snapshot())} scenarios pass")
    assert f"page 1 of {len(matching)} (1 a page: List page), Next / Previous critical walk " \
        f"all {len(matching)}" in hint
    seen = set()
    for _ in range(len(matching)):
        app.on_step_critical(+1)
        seen.add(app.session.entry)
    assert seen == set(matching) and app.errors == []
