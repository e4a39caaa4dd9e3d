"""Real-browser tests of the dashboard features of issues 22 and 23 (their browser-free side:
``tests/test_app_features.py``), through the dashboard's own GUI in headless Chromium:

- the Edit tab's CommonRoad button downloads a zip that commonroad-io reads back with one
  dynamic obstacle per agent run of the window;
- the time slider marks the instant the chosen plan first collides, naming whom it hits;
- the compare view draws the second mode's chosen plan in orange on the canvas beside the
  blue one, each labelled with its outcome;
- the playlist's outcome classes, each with its count, filter the scenario list.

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
    page.get_by_role("option", name="ego collides, uncertainty-aware safe, has communicators"
                     ).click()
    wait_until(lambda: app.outcomes.finished, timeout_s=300, what="the outcome classes")
    tab = app.panels.scenarios
    total = len(dash.catalog.entries())
    wait_until(lambda: f"{total} of {total} classified" in str(tab.scenario.hint),
               what="the list")
    picked = page.get_by_label("Playlist", exact=True)
    wait_until(lambda: picked.input_value() == str(tab.playlist.value), what="the count shown")
    n = int(str(tab.playlist.value).rsplit("(", 1)[1].rstrip(")"))
    assert n >= 1 and len(tab.rows()) == n and story(dash) in tab.rows()
    page.get_by_label("Scenario", exact=True).click()
    options = page.get_by_role("option").all_inner_texts()
    assert len(options) == n and all("TEST_Story" in o or "TEST_Road" in o for o in options)
    page.keyboard.press("Escape")
    page.get_by_label("Playlist", exact=True).click()
    page.get_by_role("option", name="all outcomes").click()
    wait_until(lambda: tab.filter.outcome == "all", what="the playlist off")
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
        return bool(d) and np.allclose(d[1], values) and np.allclose(d[3], values[0])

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
