"""Real-browser tests of the dashboard features of issues 22 and 23 (their browser-free side:
``tests/test_app_features.py``), through the dashboard's own GUI in headless Chromium:

- the Edit tab's CommonRoad button downloads a zip that commonroad-io reads back with one
  dynamic obstacle per agent run of the window;
- the time slider marks the instant the chosen plan first collides, naming whom it hits;
- the compare view draws the second mode's chosen plan in orange on the canvas beside the
  blue one, each labelled with its outcome;
- the playlist's outcome classes, each with its count, filter the scenario list;
- issue 23's screenshot pass: the compare plan's collision on the time slider, labels that
  never overlap, the chosen plan kept when the candidates are hidden, a gizmo only for the
  agent being edited, and the compare view and the list's filters in the shared link.

One browser and one dashboard (the story scene and the two-lane road of ``test_browser``)
serve the module. Skipped when /usr/bin/chromium or playwright is missing.
"""

from __future__ import annotations

from io import BytesIO

import numpy as np
import pytest
from test_app_features import obstacle_runs, read_commonroad
from test_app_scene import TEST_SETTINGS, free_port
from test_browser import (
    CHROMIUM,
    STORY,
    VIEW,
    demo_catalog,
    node_js,
    open_page,
    settle,
    wait_until,
)

from cobev_app.render.camera import Viewport
from cobev_app.testing.headless import launch_chromium, project

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def demo():
    """(dashboard, page, app) shared by the module, on the story scenario."""
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install -y chromium)")
    sync_api = pytest.importorskip("playwright.sync_api")
    from cobev_app.server import Dashboard

    dash = Dashboard(demo_catalog(), port=free_port(), settings=TEST_SETTINGS)
    with sync_api.sync_playwright() as p:
        browser, page = launch_chromium(p, *VIEW)
        try:
            app = open_page(page, dash)
            yield dash, page, app
        finally:
            browser.close()
            dash.stop()


def story(dash):
    return next(e for e in dash.catalog.entries()
                if (e.scene, e.frame0, e.ego_id) == (STORY, 30, "1"))


def test_the_commonroad_button_downloads_a_scenario_commonroad_reads(demo, tmp_path):
    pytest.importorskip("commonroad")
    dash, page, app = demo
    app.on_load(story(dash))
    page.get_by_role("tab", name="Edit").click()
    page.get_by_role("button", name="Download CommonRoad scenario (.zip)").click()
    name = "TEST_Story+000+30+1.commonroad.zip"
    link = page.get_by_role("button", name=name)  # viser's download notification
    with page.expect_download(timeout=60_000) as dl:
        link.click(timeout=60_000)
    assert dl.value.suggested_filename == name
    path = tmp_path / name
    dl.value.save_as(path)
    scenario, problems, side = read_commonroad(path.read_bytes(), tmp_path / "x")
    runs = obstacle_runs(app.session)
    assert len(scenario.dynamic_obstacles) == sum(runs.values()) and "P1" in runs
    assert len(problems.planning_problem_dict) == 1 and side["kind"] == "natural"
    assert app.errors == []
    page.get_by_role("tab", name="Scenario").click()


def test_the_time_slider_marks_when_the_chosen_plan_collides(demo):
    """The ego alone hits P1 (never seen): "✕ P1" under the slider and the words beside it;
    the fused plan is safe: the mark goes."""
    dash, page, app = demo
    app.on_load(story(dash))
    page.get_by_role("tab", name="Scenario").click()
    app.on_mode("ego")
    app.flush_panels()
    marks = page.locator(".mantine-Slider-markLabel")
    wait_until(lambda: any("\u2715 P1" in t for t in marks.all_inner_texts()),
               what="the collision mark")
    page.get_by_text("collides at +1.0 s with P1 (never seen)").wait_for(timeout=20_000)
    app.on_mode("uncertainty")
    app.flush_panels()
    wait_until(lambda: not any("\u2715" in t for t in marks.all_inner_texts()),
               what="the mark gone")
    page.get_by_text("safe through +1.0 s").wait_for(timeout=20_000)
    assert app.errors == []


def test_the_compare_view_draws_both_plans_with_their_outcomes(demo):
    """Talk tab, "Compare with a second mode": the ego alone's chosen plan is drawn orange on
    the canvas (pixels along it, away from the blue plan and the crosses), its box outlined
    at +0.5 s, and both outcomes are labelled."""
    from PIL import Image

    from cobev_app.model.results import decision
    from cobev_app.render.style import COMPARE_COLOR

    dash, page, app = demo
    app.on_load(story(dash))
    page.get_by_role("tab", name="Talk").click()
    page.get_by_label("Compare with a second mode").check()
    wait_until(lambda: app.layers is not None and app.layers.visible["compare"],
               what="the compare view")
    for i in (0, 1):  # each plan's outcome labelled on the canvas ...
        page.wait_for_function(node_js(f"/compare/label_{i}"), timeout=30_000)
    # ... and in words beside the checkbox
    page.get_by_text("ego only (orange): candidate").wait_for(timeout=30_000)
    text = page.inner_text("body")
    assert "collides with P1 (never seen) after 1.0 s" in text
    assert "uncertainty-aware (blue): candidate" in text
    s = app.session
    alone = decision(s, "ego")
    plan = s.result(all_modes=False, mode="ego").candidates_world[alone.candidate, :, :2]
    res = s.result(all_modes=False)
    ends = res.candidates_world[res.colliding, -1, :2]
    settle(page, app)
    shot = np.asarray(Image.open(BytesIO(page.screenshot())).convert("RGB")).astype(int)
    start = res.forecasts[s.scenario0.ego].pose[:2]
    pts = np.concatenate([start[None], plan])
    # The orange band is wider than the blue plan it runs beneath (here the fused plan brakes
    # on the same line): beside the plan's centre line, off the blue, the pixels are orange.
    hits = checked = 0
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        xy = (a + b) / 2
        if len(ends) and np.min(np.linalg.norm(ends - xy, axis=1)) < 1.5:
            continue  # a red X there
        pa = np.array(project(page, (*app.layers.local(a), 0.5)))
        pb = np.array(project(page, (*app.layers.local(b), 0.5)))
        c = (pa + pb) / 2
        normal = np.array([-(pb - pa)[1], (pb - pa)[0]]) / max(np.linalg.norm(pb - pa), 1e-9)
        for side in (-1, 1):
            px, py = np.round(c + side * 5.0 * normal).astype(int)
            checked += 1
            hits += int(np.abs(shot[py, px] - COMPARE_COLOR).max() <= 40)
    assert checked >= 4 and hits >= 0.6 * checked, (hits, checked)
    page.get_by_label("Compare with a second mode").uncheck()
    wait_until(lambda: not app.layers.visible["compare"], what="the view off")
    assert app.errors == []
    page.get_by_role("tab", name="Scenario").click()


def test_the_playlist_filters_by_outcome_with_counts(demo):
    """"ego collides, uncertainty-aware safe, has communicators": the classes are computed
    in the background, the option's count is the number of rows the list then shows."""
    dash, page, app = demo
    app.on_load(story(dash))
    page.get_by_role("tab", name="Scenario").click()
    page.get_by_label("Playlist", exact=True).click()
    page.get_by_role("option", name="ego hits, uncertainty safe, talks").click()
    wait_until(lambda: app.outcomes.job.finished, timeout_s=300, what="the outcome classes")
    tab = app.panels.scenarios
    total = len(dash.catalog.entries())
    wait_until(lambda: f"{total} of {total} classified" in str(tab.scenario.hint),
               what="the list")
    picked = page.get_by_label("Playlist", exact=True)
    wait_until(lambda: picked.input_value() == str(tab.playlist.value), what="the count shown")
    n = int(str(tab.playlist.value).rsplit("(", 1)[1].rstrip(")"))
    assert n >= 1 and len(tab.rows()) == n and story(dash) in tab.rows()
    # The short label fits its field (issue 23: the long one was cut off) ...
    assert picked.evaluate("el => el.scrollWidth <= el.clientWidth"), picked.input_value()
    # ... and the details say the open scenario's place in the filtered list.
    place = tab.rows().index(story(dash)) + 1
    page.get_by_text(f"#{place} of {n} matching (rank 1 of {total})").wait_for(timeout=20_000)
    page.get_by_label("Scenario", exact=True).click()
    options = page.get_by_role("option").all_inner_texts()
    assert len(options) == n and all("TEST_Story" in o or "TEST_Road" in o for o in options)
    page.keyboard.press("Escape")
    page.get_by_label("Playlist", exact=True).click()
    page.get_by_role("option", name="all outcomes").click()
    wait_until(lambda: tab.filter.outcome == "all", what="the playlist off")
    assert app.errors == []


# ------------------------------------------------------------------ issue 23's screenshot pass
def marks_texts(page) -> list[str]:
    return page.locator(".mantine-Slider-markLabel").all_inner_texts()


def test_the_slider_marks_the_compare_plans_collision_in_orange(demo):
    """Uncertainty-aware on screen is safe; with the compare view on (the ego alone, orange)
    the slider marks when that plan hits P1, told apart: "orange ✕ P1"."""
    dash, page, app = demo
    app.on_load(story(dash))
    app.on_mode("uncertainty")
    page.get_by_role("tab", name="Talk").click()
    page.get_by_label("Compare with a second mode").check()
    wait_until(lambda: any("orange \u2715 P1" in t for t in marks_texts(page)),
               what="the compare plan's mark")
    assert not any(t.startswith("\u2715") or " \u2715" in t.replace("orange \u2715", "")
                   for t in marks_texts(page))  # the blue plan is safe: no mark of its own
    page.get_by_role("tab", name="Scenario").click()  # the words under the slider
    page.get_by_text("Compare plan (ego only, orange): collides at +1.0 s").wait_for(
        timeout=20_000)
    boxes = [b for b in (el.bounding_box() for el in
                         page.locator(".mantine-Slider-markLabel").all()
                         if el.inner_text().strip()) if b]
    assert len(boxes) == 3, boxes  # "-3 s", "0", "orange ✕ P1" (in place of "+1 s")
    boxes.sort(key=lambda b: b["x"])
    for a, b in zip(boxes[:-1], boxes[1:], strict=True):  # no mark's words run into the next one's
        assert a["x"] + a["width"] <= b["x"] + 0.5, (a, b)
    page.get_by_role("tab", name="Talk").click()
    page.get_by_label("Compare with a second mode").uncheck()
    wait_until(lambda: not any("\u2715" in t for t in marks_texts(page)), what="mark gone")
    page.get_by_role("tab", name="Scenario").click()
    assert app.errors == []


#: viser's label font (``LABEL_FONT_STACK`` of its client), measured at the 16 px atlas its
#: 9.6 px labels are drawn from (``LabelRenderer``: font_screen_scale 0.8 of a 12 px em).
LABEL_FONT = ('16px -apple-system, BlinkMacSystemFont, "Segoe UI", "Roboto", '
              '"Helvetica Neue", Arial, sans-serif')


def test_no_two_labels_overlap_on_the_canvas(demo):
    """The compare view on the story scene: every label's box as the browser draws it (the
    font's own metrics from Chromium's ``measureText``, scaled from viser's 16 px atlas to its
    9.6 px labels; its bottom-left corner where the browser's camera projects the label's
    point) overlaps no other; and the layout's box estimate is never smaller than the real
    one (``style.label_size_px``)."""
    from cobev_app.render.style import LABEL_EM_PX, Z, label_size_px

    dash, page, app = demo
    app.on_load(story(dash))
    app.on_mode("uncertainty")
    app.on_compare(True)
    app.on_frame("ego")
    settle(page, app)
    layers = app.layers
    wait_until(lambda: not layers.needs_rescale(layers.px_per_m), what="the scale settled")
    handles = [h for n, h in layers.handles.items()
               if n.startswith(("/labels/", "/compare/label_")) and h.visible]
    texts = [h.text for h in handles]
    assert len(texts) >= 5 and "ego 1" in texts, texts
    widths, (ascent, descent) = page.evaluate(
        """([font, texts]) => { const c = document.createElement('canvas').getContext('2d');
        c.font = font; const m = c.measureText('Mgj');
        return [texts.map(t => c.measureText(t).width),
                [m.fontBoundingBoxAscent, m.fontBoundingBoxDescent]]; }""", [LABEL_FONT, texts])
    k = LABEL_EM_PX / 16.0
    line = (ascent + descent) * k
    pad = 0.2 * line
    boxes = []
    for h, w in zip(handles, widths, strict=True):
        assert h.anchor == "bottom-left"
        x, y = project(page, (h.position[0], h.position[1], Z["labels"]))
        est_w, est_h = label_size_px(h.text)
        assert est_w >= w * k + pad and est_h >= line + pad, (h.text, est_w, w * k + pad)
        boxes.append((h.text, (x, y - line - pad, x + w * k + pad, y)))  # y down
    for i, (ta, a) in enumerate(boxes):
        for tb, b in boxes[i + 1:]:
            apart = (a[2] <= b[0] + 0.5 or b[2] <= a[0] + 0.5 or a[3] <= b[1] + 0.5
                     or b[3] <= a[1] + 0.5)
            assert apart, (ta, a, tb, b)
    app.on_compare(False)
    assert app.errors == []


def test_hiding_the_candidates_keeps_the_chosen_plan_on_the_canvas(demo):
    """Layers tab, "candidates" off: the other candidates go, the chosen plan stays blue on
    the canvas along its centre line."""
    from PIL import Image

    from cobev_app.render.style import CHOSEN_COLOR, Z

    dash, page, app = demo
    app.on_load(story(dash))
    app.on_mode("uncertainty")
    page.get_by_role("tab", name="Layers").click()
    page.get_by_label("candidates", exact=True).uncheck()
    wait_until(lambda: not app.layers.visible["candidates"], what="the candidates off")
    try:
        settle(page, app)
        res = app.session.result(all_modes=False)
        plan = res.candidates_world[int(res.ranking[0]), :, :2]
        shot = np.asarray(Image.open(BytesIO(page.screenshot())).convert("RGB")).astype(int)
        hits = checked = 0
        for a, b in zip(plan[2:-1], plan[3:], strict=True):  # clear of the ego's label
            px, py = np.round(project(page, (*app.layers.local((a + b) / 2), Z["plan"]))
                              ).astype(int)
            checked += 1
            hits += int(np.abs(shot[py, px] - CHOSEN_COLOR).max() <= 40)
        assert checked >= 4 and hits >= 0.75 * checked, (hits, checked)
    finally:
        page.get_by_label("candidates", exact=True).check()
        wait_until(lambda: app.layers.visible["candidates"], what="the candidates back")
        page.get_by_role("tab", name="Scenario").click()
    assert app.errors == []


def mounted_js(name: str) -> str:
    """The node is in the browser's scene (an unmounted node's ref stays behind as null)."""
    return f"() => window.__viserMutable?.nodeRefFromName?.[{name!r}] != null"


def test_the_gizmo_is_drawn_only_for_the_agent_being_edited(demo):
    """Edit -> Add occluder: its gizmo; a click on the empty road: none; a click on the
    occluder's box: its gizmo again."""
    from cobev_app.render.style import BOX_HEIGHT_M

    dash, page, app = demo
    app.on_load(story(dash))
    assert not page.evaluate(f"({mounted_js('/edit/gizmo_0')})()")
    page.get_by_role("tab", name="Edit").click()
    page.get_by_role("button", name="Add occluder").click()
    page.wait_for_function(mounted_js("/edit/gizmo_0"), timeout=20_000)
    s = app.session
    pose = s.state.placed[0].pose_at(s.scenario0.frame0)
    settle(page, app)
    empty = app.layers.local(pose[:2] + [-12.0, 0.0])  # behind the ego, nobody within 4 m
    x, y = project(page, (*empty, BOX_HEIGHT_M))
    x0, y0, x1, y1 = Viewport(*VIEW).free
    assert x0 < x < x1 and y0 < y < y1, (x, y)
    page.mouse.click(x, y)
    page.wait_for_function(f"() => !({mounted_js('/edit/gizmo_0')})()", timeout=20_000)
    assert app.canvas.gizmos == {} and app.selected is None
    back = app.layers.local(pose[:2] + [1.5, 0.0])  # on the box, off its centre
    page.mouse.click(*project(page, (*back, BOX_HEIGHT_M)))
    page.wait_for_function(mounted_js("/edit/gizmo_0"), timeout=20_000)
    app.on_remove_placed(0)
    page.get_by_role("tab", name="Scenario").click()
    assert app.errors == []


def test_the_shared_link_restores_the_compare_view_and_the_playlist(demo):
    """The compare view (second mode: selective) and the playlist class go into the address
    bar beside the view; the address opened in a new page restores both."""
    from cobev_app.testing.headless import probed_page

    dash, page, app = demo
    app.on_load(story(dash))
    page.get_by_role("tab", name="Talk").click()
    page.get_by_label("Compare with a second mode").check()
    second = page.get_by_label("Second mode", exact=True)
    second.click()
    page.get_by_role("option", name="selective (ego + concern)", exact=True).click()
    wait_until(lambda: app.compare_with == "selective", what="the second mode")
    page.get_by_role("tab", name="Scenario").click()
    page.get_by_label("Playlist", exact=True).click()
    page.get_by_role("option", name="ego hits, uncertainty safe, talks").click()
    wait_until(lambda: "pl=story" in page.evaluate("() => location.href")
               and "cmp=selective" in page.evaluate("() => location.href"), what="the URL")
    url = page.evaluate("() => location.href")
    other = probed_page(page.context.browser, *VIEW)
    try:
        known = set(dash.apps)
        other.goto(url)
        other.wait_for_function(node_js("/compare/plan"), timeout=60_000)
        app2 = dash.wait_for_new_app(known, timeout_s=60)
        wait_until(lambda: app2.layers is not None and app2.layers.visible["compare"]
                   and app2.compare_with == "selective"
                   and app2.panels.scenarios.filter.outcome == "story", timeout_s=60,
                   what="the view restored")
        assert app2.session.entry == story(dash)
        assert other.get_by_label("Playlist", exact=True).input_value().startswith(
            "ego hits, uncertainty safe, talks")
        other.get_by_role("tab", name="Talk").click()
        assert other.get_by_label("Compare with a second mode").is_checked()
        assert other.get_by_label("Second mode", exact=True).input_value() == (
            "selective (ego + concern)")
        assert app2.errors == []
    finally:
        other.close()
    app.on_compare(False, "ego")
    page.get_by_label("Playlist", exact=True).click()
    page.get_by_role("option", name="all outcomes").click()
    wait_until(lambda: app.panels.scenarios.filter.outcome == "all", what="the playlist off")
    assert app.errors == []




def test_a_click_on_a_candidate_s_line_tells_its_rank_scores_and_collisions(demo):
    """Viser 1.1.1 has no hover on scene nodes: a click on a candidate's line (no agent
    there) picks it, draws it cyan and gives its rank in the selected mode, each agent's
    score and u, the fused score and whom it hits when; a mode switch re-ranks it."""
    from cobev_app.model.candidate_info import candidate_info, hit_phrase, pick_candidate
    from cobev_app.render.style import BOX_HEIGHT_M

    dash, page, app = demo
    app.on_load(story(dash))
    app.on_mode("uncertainty")
    page.get_by_role("tab", name="Talk").click()
    s = app.session
    res, view = s.result(all_modes=False), s.frame_view()
    ends, heading = res.candidates_world[:, -1, :2], res.candidates_world[:, -1, 2]
    clear = np.linalg.norm(ends[:, None] - view.xy[None], axis=-1).min(axis=1) > 3.0
    jitter = [np.array([dx, dy]) for dx in (-0.3, 0, 0.3) for dy in (-0.3, 0, 0.3)]

    def beyond(i):  # 0.4 m past its end, along its last heading
        return ends[i] + 0.4 * np.array([np.cos(heading[i]), np.sin(heading[i])])

    # The lines run 0.3 m apart near their ends: aim past the end of the colliding candidate,
    # away from every agent, whose line stays the nearest over most of 0.3 m around the aim;
    # the line picked is the one nearest where the click's ray met the ground (a few pixels).
    def near(i):
        return [pick_candidate(res, beyond(i) + d) for d in jitter]

    aim = max(np.flatnonzero(res.colliding & clear), key=lambda i: near(i).count(i))
    settle(page, app)
    page.mouse.click(*project(page, (*app.layers.local(beyond(aim)), BOX_HEIGHT_M)))
    wait_until(lambda: app.candidate is not None, what="the clicked candidate")
    cand = app.candidate
    assert cand in near(aim) and res.colliding[cand]
    page.wait_for_function(node_js("/candidates/picked"), timeout=20_000)
    info = candidate_info(s, cand)
    assert info.rank > 1 and info.hits and info.uses_u
    page.get_by_text(f"Candidate {cand}: rank {info.rank} of 64 in uncertainty-aware").wait_for(
        timeout=20_000)
    text = page.inner_text("body")
    for a in info.agents:
        assert f"{a.track_id}\t{a.role}\t{a.score:.2f}\t{a.u:.2f}" in text, a
    assert f"fused score {info.fused:.2f}" in text
    assert "Collides with " + "; ".join(hit_phrase(h, str) for h in info.hits) in text
    handle = app.layers.handles["/candidates/picked"]
    start = res.forecasts[s.scenario0.ego].pose[:2]
    np.testing.assert_allclose(handle.points[0, 0, :2], app.layers.local(start), atol=1e-3)
    np.testing.assert_allclose(handle.points[-1, 1, :2], app.layers.local(ends[cand]), atol=1e-3)
    app.on_mode("naive")
    app.flush_panels()
    naive = candidate_info(s, cand)
    page.get_by_text(f"Candidate {cand}: rank {naive.rank} of 64 in naive (ego + all)").wait_for(
        timeout=20_000)
    picker = page.get_by_label("Candidate", exact=True)
    wait_until(lambda: picker.input_value().startswith(f"#{naive.rank} · candidate {cand} "),
               what="the picker on the candidate")
    app.on_pick_candidate(None)
    assert app.errors == []
    page.get_by_role("tab", name="Scenario").click()


UPLOTS_JS = """() => Object.values(window.__viserTestpoints?.uplots ?? {}).map(t => ({
    title: t.chart.root.querySelector('.u-title')?.textContent ?? '',
    data: t.chart.data.map(a => Array.from(a, v => Number.isNaN(v) ? null : v))}))"""


#: The value a slider of the side panel shows (its thumb's aria-valuenow), by its label.
SLIDER_JS = """(label) => {
    let n = [...document.querySelectorAll('*')].find(
        e => e.childElementCount === 0 && e.textContent.trim() === label);
    while (n && !n.querySelector('[role=slider]')) n = n.parentElement;
    return n?.querySelector('[role=slider]')?.getAttribute('aria-valuenow') ?? null; }"""


def plot(page, title: str) -> list:
    """The data a uPlot chart of the page holds (NaN as None), by its title's start."""
    charts = [c for c in page.evaluate(UPLOTS_JS) if c["title"].startswith(title)]
    return charts[0]["data"] if charts else []


def test_the_talk_plots_follow_supporters_and_mode_and_the_slider_follows_the_boxes(demo):
    """Talk -> Plots: the concern of the ego and each supporter against the threshold (the
    ego's w), the fused scores best first; switching supporter 2 off drops it from the plot,
    moves the "Supporters switched on" slider to 1 and leaves supporter 3's colour alone; a
    mode switch re-sorts the scores."""
    from cobev_app.render import draw

    dash, page, app = demo
    app.on_load(story(dash))
    app.on_mode("uncertainty")
    s = app.session
    page.get_by_role("tab", name="Talk").click()
    page.get_by_text("Plots", exact=True).click()
    ego, (two, three) = s.scenario0.ego, s.state.comm
    res = s.result(all_modes=False)
    want = [res.concern[a] for a in (ego, two, three)]

    def concern_is(values) -> bool:
        d = plot(page, "Concern w per agent")
        return (bool(d) and len(d[1]) == len(values) and np.allclose(d[1], values)
                and np.allclose(d[3], values[0]))  # the old plot until the new one arrives

    wait_until(lambda: concern_is(want), what="the concern plot")
    fused = plot(page, "Fused scores")
    np.testing.assert_allclose(fused[1], res.scores[res.ranking], rtol=1e-6)
    assert fused[3][0] == pytest.approx(res.scores[res.ranking[0]]) and fused[3][1] is None
    slot3 = draw.sensor_color(s.color_slot(three))

    def colour_of_three():  # what the boxes node was drawn with (the browser's colours)
        k = [int(a) for a in s.frame_view().agent_index].index(three)
        return np.asarray(app.layers.boxes[4][k], int)

    assert colour_of_three().tolist() == list(slot3)
    page.get_by_label(f"vehicle {s.base.track_ids[two]}").uncheck()
    wait_until(lambda: s.state.comm == (three,), what="supporter 2 off")
    wait_until(lambda: page.evaluate(SLIDER_JS, "Supporters switched on") == "1",
               what="the slider at 1")
    wait_until(lambda: concern_is([res.concern[ego], res.concern[three]]),
               what="the plot without supporter 2")
    assert colour_of_three().tolist() == list(slot3)  # its colour kept
    app.on_mode("ego")
    app.flush_panels()
    alone = s.result(all_modes=False)
    wait_until(lambda: np.allclose(plot(page, "Fused scores")[1], alone.scores[alone.ranking]),
               what="the ego's scores")
    page.get_by_label(f"vehicle {s.base.track_ids[two]}").check()
    wait_until(lambda: s.state.comm == (two, three), what="supporter 2 back")
    page.get_by_text("Plots", exact=True).click()
    assert app.errors == []
    page.get_by_role("tab", name="Scenario").click()


def test_edit_fields_and_selection_follow_add_click_and_drag(demo):
    """After Add, "selected" names the added pedestrian (it named the agent clicked before);
    the 1 m pedestrian is selected by a click on it; after a drag the x / y fields show the
    dragged pose (they kept the old one)."""
    from cobev_app.render.style import BOX_HEIGHT_M

    dash, page, app = demo
    app.on_load(story(dash))
    s = app.session
    page.get_by_role("tab", name="Edit").click()
    car = s.recording.index_of("3")
    app.on_select_at(*s.recording.state_at(car, s.scenario0.frame0)[:2])
    page.get_by_text("selected 3").wait_for(timeout=10_000)
    page.get_by_role("button", name="Add pedestrian").click()
    wait_until(lambda: len(s.state.placed) == 1, what="the added pedestrian")
    ped = s.state.placed[0]
    page.get_by_text(f"selected {ped.track_id}").wait_for(timeout=10_000)
    app.on_select_at(*s.recording.state_at(car, s.scenario0.frame0)[:2])
    page.get_by_text("selected 3").wait_for(timeout=10_000)
    settle(page, app)
    pose = ped.pose_at(s.scenario0.frame0)
    page.mouse.click(*project(page, (*app.layers.local(pose[:2]), BOX_HEIGHT_M)))
    page.get_by_text(f"selected {ped.track_id}").wait_for(timeout=10_000)
    app.on_drag_placed(0, float(pose[0]) + 2.0, float(pose[1]) - 1.0, float(pose[2]))
    app.flush_panels()
    x, y = page.get_by_label("x (m)"), page.get_by_label("y (m)")
    wait_until(lambda: x.input_value() == f"{pose[0] + 2.0:.2f}".rstrip("0").rstrip("."),
               what="x after the drag")
    assert float(y.input_value()) == pytest.approx(pose[1] - 1.0, abs=0.01)
    app.on_remove_placed(0)
    assert app.errors == []
    page.get_by_role("tab", name="Scenario").click()
