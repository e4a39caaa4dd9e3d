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
