"""Real-browser tests: Debian chromium (headless, SwiftShader WebGL) driven by playwright,
through the dashboard's own GUI.

One browser and one dashboard serve the whole module (module-scoped fixture). The catalog holds
two hand-made scenes: the story scene of ``conftest._hidden_pedestrian_tracks`` (a truck hides a
pedestrian who steps into the ego's lane; a parked car sees it: the blind ego's plan hits the
pedestrian, fusion avoids it) and the two-lane road of ``test_app_scene``. Checked: the opening
scenario is chosen by outcome and framed (the ego's pixels inside the part of the canvas the
panels leave free, after every load), the outcome banner and the legend on the canvas, the
guided sequence, filters that never desynchronise the dropdown, numeric edits, click-to-select,
undo / redo, follow-ego and the framing presets, and the URL that restores the view.

Skipped when /usr/bin/chromium or playwright is missing.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from conftest import _hidden_pedestrian_tracks, _recording_from_tracks
from test_app_scene import TEST_SETTINGS, free_port, road_catalog

from cobev.data import LaneBoundary, Lanelet, RoadMap
from cobev.pipeline import MODE_LABELS
from cobev_app.model.catalog import Catalog, InMemorySource
from cobev_app.render.camera import Viewport
from cobev_app.render.style import BOX_HEIGHT_M
from cobev_app.testing import headless
from cobev_app.testing.headless import launch_chromium, probed_page, project, wait_still

pytestmark = pytest.mark.browser
#: Debian chromium and the flags that work headless (imported by other browser tests).
CHROMIUM = Path(headless.CHROMIUM)
CHROMIUM_FLAGS = list(headless.CHROMIUM_FLAGS)
STORY = "TEST_Story"
VIEW = (1400, 900)


def node_js(name: str) -> str:
    return f"() => window.__viserMutable?.nodeRefFromName?.[{name!r}] !== undefined"


def wait_until(pred, timeout_s: float = 20.0, what: str = "condition") -> None:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(0.05)


def story_source() -> InMemorySource:
    rec = _recording_from_tracks(_hidden_pedestrian_tracks(), scene=STORY)
    xs = np.array([-40.0, 60.0])

    def line(y: float) -> np.ndarray:
        return np.stack([xs, np.full(2, y)], axis=1)

    rm = RoadMap(
        STORY,
        (
            LaneBoundary("1", "curbstone", "low", line(-3.5)),
            LaneBoundary("2", "line_thin", "dashed", line(1.75)),
            LaneBoundary("3", "curbstone", "low", line(7.0)),
        ),
        # The second lanelet holds the parked truck and car, so the scene is also a valid data
        # root once exported (the map must cover the vehicles' tracks).
        (Lanelet("10", "road", line(1.75), line(-3.5)), Lanelet("11", "road", line(10.0), line(1.75))),
    )
    return InMemorySource({STORY: (rm, {"000": rec})}, name="story")


def demo_catalog() -> Catalog:
    return Catalog([story_source(), road_catalog().sources[0]])


@pytest.fixture(scope="module")
def demo():
    """(dashboard, browser, page, app) shared by the module, on the opening scenario."""
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install -y chromium)")
    sync_api = pytest.importorskip("playwright.sync_api")
    from cobev_app.server import Dashboard

    # Table 1 computed in the background on the index's first critical scenario (Paper tab).
    dash = Dashboard(demo_catalog(), port=free_port(), settings=TEST_SETTINGS, table_scenarios=1)
    with sync_api.sync_playwright() as p:
        browser, page = launch_chromium(p, *VIEW)
        try:
            app = open_page(page, dash)
            yield dash, browser, page, app
        finally:
            browser.close()
            dash.stop()


def open_page(page, dash, query: str = ""):
    known = set(dash.apps)
    page.goto(f"http://127.0.0.1:{dash.port}/{query}")
    page.wait_for_function(node_js("/candidates/all"), timeout=60_000)
    app = dash.wait_for_new_app(known, timeout_s=60)
    wait_until(lambda: app.session.entry is not None and app.ready, what="a loaded scenario")
    # The "software WebGL" notice of headless chromium (force: no wait for a still frame,
    # many seconds under SwiftShader on a busy machine).
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click(force=True)
    return app


def camera_at_rest(app, quiet_s: float = 0.6) -> np.ndarray:
    """The camera's look-at point once the browser's reports stop changing (the orbit
    controls ease out after the mouse is released)."""
    last, t0 = np.asarray(app.client.camera.look_at).copy(), time.monotonic()
    while True:
        time.sleep(quiet_s)
        now = np.asarray(app.client.camera.look_at).copy()
        if np.allclose(now, last, atol=1e-3) or time.monotonic() - t0 > 20:
            return now
        last = now


def settle(page, app) -> None:
    app.flush_panels()
    time.sleep(0.3)
    wait_still(page, quiet_s=0.6)


def ego_pixels(page, app) -> tuple[np.ndarray, np.ndarray]:
    """Where the browser's own camera draws a 5 x 3 grid of points inside the ego's box, and
    the colour of the screen there (one screenshot)."""
    from io import BytesIO

    from PIL import Image

    s = app.session
    view = s.frame_view()
    k = list(view.agent_index).index(s.scenario0.ego)
    c, sn = np.cos(view.yaw[k]), np.sin(view.yaw[k])
    pts = []
    for u in np.linspace(-0.4, 0.4, 5):
        for v in (-0.3, 0.0, 0.3):
            lx, ly = u * view.length[k], v * view.width[k]
            xy = view.xy[k] + [c * lx - sn * ly, sn * lx + c * ly]
            p = app.layers.local(xy)
            pts.append(project(page, (p[0], p[1], BOX_HEIGHT_M)))
    pts = np.asarray(pts)
    img = np.asarray(Image.open(BytesIO(page.screenshot())).convert("RGB")).astype(int)
    h, w = img.shape[:2]
    ij = np.clip(np.round(pts).astype(int), 0, [w - 1, h - 1])
    return pts, img[ij[:, 1], ij[:, 0]]


def assert_ego_framed(page, app) -> None:
    settle(page, app)
    pts, rgb = ego_pixels(page, app)
    x0, y0, x1, y1 = Viewport(*VIEW).free
    inside = (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)
    assert inside.all(), f"ego drawn at {pts.mean(axis=0).round()}, outside the free area"
    # ... and clear of the panels as the browser lays them out: below the story panel's last
    # row (its "Frame ego" button) and left of the control panel (its "Scenario" tab).
    story = page.get_by_role("button", name="Frame ego").bounding_box()
    control = page.get_by_role("tab", name="Scenario").bounding_box()
    assert pts[:, 1].min() > story["y"] + story["height"], (pts, story)
    assert pts[:, 0].max() < control["x"], (pts, control)
    # The ego's box is red (ROLE_COLORS["ego"], unlit): red well above green and blue (the
    # background, lanes and shadows are white or grey); candidates and labels cover some.
    red = (rgb[:, 0] > 150) & (rgb[:, 0] - rgb[:, 1] > 30) & (rgb[:, 0] - rgb[:, 2] > 30)
    assert red.sum() >= 4, rgb


def test_opening_is_chosen_by_outcome_framed_and_told(demo):
    _, _, page, app = demo
    e = app.session.entry
    assert (e.scene, e.frame0, e.ego_id) == (STORY, 30, "1")  # the story scene, not road #1
    assert_ego_framed(page, app)
    page.wait_for_function(
        "() => document.body.innerText.includes('collides with P1 (never seen) after 1.0 s')",
        timeout=30_000,
    )
    badges = page.locator("span[data-mode]")
    safe = {b.get_attribute("data-mode"): b.get_attribute("data-safe") for b in badges.all()}
    # The braking ego (ego+brake) stops short of the pedestrian it never saw: safe too.
    assert safe == {"ego": "0", "naive": "1", "selective": "1", "uncertainty": "1", "ego*": "1",
                    "brake": "1"}
    text = page.inner_text("body")
    assert "TEST\\_Story" not in text and "TEST_Story/000 · frame 30 · ego 1" in text
    assert "never seen by the ego: 1 agent(s) in the window; within 30 m: P1" in text


def test_legend_on_the_canvas_names_every_colour(demo):
    _, _, page, app = demo
    page.get_by_role("tab", name="Legend").click()
    legend = page.get_by_text("thick blue: the chosen plan")
    legend.wait_for(timeout=10_000)
    box = legend.bounding_box()
    assert box["x"] + box["width"] < VIEW[0] - 400  # over the canvas, not in the side panel
    text = page.inner_text("body")
    for phrase in ("ego (the car that plans)", "ring: never seen by the ego", "ego's shadow",
                   "dark outline: the 10 best", "red X at the end: collides", "worst", "best"):
        assert phrase in text, phrase
    app.on_layer("sdf", True)  # switching a raster on adds its scale
    page.get_by_text("Costmap: signed distance to OCCUPIED").wait_for(timeout=10_000)
    app.on_layer("sdf", False)
    page.get_by_role("tab", name="Story").click()


def test_shadow_raster_is_drawn_where_the_cells_are(demo):
    """The shadow layer alone on the canvas: a pixel is tinted exactly where the raster (row 0 =
    its +y: north for a composite, ``cobev_app.render.style.composite_rgba``) has a shadow cell, in the
    cell's colour blended over the page (its cells drawn as flat quads, ``cobev_app.render.glb``: a
    quad misplaced, mirrored, facing down or tone-mapped shows here)."""
    from io import BytesIO

    from PIL import Image

    from cobev_app.render.style import DEFAULT_HIDDEN, LAYERS

    _, _, page, app = demo
    try:
        for layer in LAYERS:
            app.on_layer(layer, layer == "shadow")
        settle(page, app)
        h = app.layers.handles["/shadow/0"]
        img, pos, (height_m, width_m) = app.layers.rasters["/shadow/0"]
        cx, cy = pos[:2]
        yaw = 2 * np.arctan2(h.wxyz[3], h.wxyz[0])  # a lone raster keeps its agent's heading
        rows, cols = img.shape[:2]
        colour_err = []
        shot = np.asarray(Image.open(BytesIO(page.screenshot())).convert("RGB")).astype(int)
        x0, y0, x1, y1 = Viewport(*VIEW).free
        agree = disagree = 0
        rng = np.random.default_rng(0)
        for r, c in zip(rng.integers(0, rows, 600), rng.integers(0, cols, 600), strict=True):
            lx = (c + 0.5) * width_m / cols - width_m / 2
            ly = height_m / 2 - (r + 0.5) * height_m / rows
            x = cx + np.cos(yaw) * lx - np.sin(yaw) * ly
            y = cy + np.sin(yaw) * lx + np.cos(yaw) * ly
            px, py = project(page, (x, y, 0.0))
            if x0 + 2 <= px < x1 - 2 and y0 + 2 <= py < y1 - 2:
                tinted = shot[int(py), int(px)].sum() < 3 * 245
                agree += tinted == (img[r, c, 3] > 0)
                disagree += tinted != (img[r, c, 3] > 0)
                if tinted and img[r, c, 3] > 0:  # the cell's colour over the white page
                    a = img[r, c, 3] / 255
                    want = a * img[r, c, :3] + (1 - a) * 255
                    colour_err.append(np.abs(shot[int(py), int(px)] - want).max())
        assert agree >= 30 and disagree <= 0.05 * (agree + disagree), (agree, disagree)
        # Away from cell edges (the rare sample on a lane line aside) every colour is exact.
        assert np.median(colour_err) <= 2 and np.mean(np.array(colour_err) <= 3) > 0.9
    finally:
        for layer in LAYERS:
            app.on_layer(layer, layer not in DEFAULT_HIDDEN)
    assert app.errors == []


def test_agent_boxes_show_their_role_colours_exactly(demo):
    """Inside each box (its rear-left quarter, off the label, the heading tick and the plans)
    the canvas shows the box's colour byte for byte: the flat tops are unlit and their vertex
    colours undo the canvas's tone mapping (``cobev_app.render.glb.tone_unmap``)."""
    from io import BytesIO

    from PIL import Image

    _, _, page, app = demo
    settle(page, app)
    xy, yaw, length, width, colors = app.layers.boxes
    shot = np.asarray(Image.open(BytesIO(page.screenshot())).convert("RGB")).astype(int)
    x0, y0, x1, y1 = Viewport(*VIEW).free
    errs = []
    for p, a, ln, wd, col in zip(xy, yaw, length, width, colors, strict=True):
        local = np.array([-0.3 * ln, 0.2 * wd])
        q = p + [np.cos(a) * local[0] - np.sin(a) * local[1],
                 np.sin(a) * local[0] + np.cos(a) * local[1]]
        px, py = project(page, (*app.layers.local(q), 0.3))
        if x0 + 2 <= px < x1 - 2 and y0 + 2 <= py < y1 - 2:
            errs.append(np.abs(shot[int(py), int(px)] - col).max())
    assert len(errs) >= 3, errs
    assert np.mean(np.array(errs) <= 2) >= 0.6, errs


def test_candidate_ribbons_keep_their_width_in_pixels_when_zooming(demo):
    """The candidates are flat ribbons in metres (``cobev_app.render.glb``); zooming with the mouse
    wheel reports a new camera, and the ribbons are redrawn at the new scale: the scale they
    were drawn at stays within 1.3 x of the camera's (the nominal pixel widths)."""
    _, _, page, app = demo
    settle(page, app)
    layers = app.layers
    wait_until(lambda: layers._drawn_px_per_m == layers.px_per_m or
               max(layers._drawn_px_per_m / layers.px_per_m,
                   layers.px_per_m / layers._drawn_px_per_m) <= 1.3, what="a drawn scale")
    before = layers.px_per_m
    x0, y0, x1, y1 = Viewport(*VIEW).free
    page.mouse.move((x0 + x1) / 2, (y0 + y1) / 2)
    for _ in range(6):
        page.mouse.wheel(0, -300)  # zoom in
        time.sleep(0.2)
    wait_until(lambda: layers.px_per_m > 1.5 * before, what="the zoomed camera reported")
    wait_until(lambda: max(layers._drawn_px_per_m / layers.px_per_m,
                           layers.px_per_m / layers._drawn_px_per_m) <= 1.3,
               what="the ribbons redrawn at the new scale")
    assert layers._drawn_px_per_m > 1.3 * before
    app.on_frame("ego")
    assert app.errors == []


def test_updates_link_no_shader_and_the_probe_sees_them(demo):
    """Time steps and a mode switch replace the shadow, rays and boxes
    (new glTF nodes) without linking a shader program: the program keepers
    (``cobev_app.render.glb.keeper_glbs``) hold every variant, where a replaced shadow, the only
    blended mesh, used to free its program and compile it again. The latency probe
    (``cobev_app.testing.headless.PROBE_JS``) reports each update's first changed frame, and reads
    nothing back while the page draws nothing."""
    from cobev_app.testing.headless import first_changed_pixels

    _, _, page, app = demo
    settle(page, app)
    links = "() => window.__cobevCanvas().__cobevGL.__cobevLinks"
    before = page.evaluate(links)
    mode = app.session.state.mode
    actions = [lambda: app.on_step_time(-1),
               lambda: app.on_mode("ego" if mode != "ego" else "naive"),
               lambda: app.on_step_time(1)]
    stamp = "() => { window.__cobevInput = performance.now(); }"  # no trusted input here
    for act in actions:
        r = first_changed_pixels(page, lambda act=act: (page.evaluate(stamp), act()))
        assert 0 < r["pixels_ms"] < 10_000, r
        settle(page, app)
    app.on_mode(mode)
    settle(page, app)
    assert page.evaluate(links) == before
    # Nothing is lit: no environment map to pay for (``ClientApp``).
    assert page.evaluate("() => window.__viserMutable.scene.environment") is None
    # Armed on a still page: the watcher reads back only frames that drew something (the
    # heartbeat's, about one a second), not every animation frame (60 a second).
    page.evaluate("() => window.__cobevArm(null, 1)")
    grabs = page.evaluate("() => window.__cobevGrabs")
    time.sleep(2.0)
    assert page.evaluate("() => window.__cobevGrabs") - grabs <= 4
    assert app.errors == []


#: Render one frame after the page went still and compare its whole drawing buffer with the
#: one kept by the previous call (``keep``: this frame becomes the reference). Returns the
#: number of differing pixels, or -1 for the first call.
SAME_FRAME_JS = r"""async (keep) => {
  const gl = window.__cobevCanvas().__cobevGL, m = window.__viserMutable;
  const draws = gl.__cobevDraws;
  m.requestRender();
  await new Promise((res) => { const t = () => (gl.__cobevDraws > draws ? res()
                                                 : requestAnimationFrame(t));
                               requestAnimationFrame(t); });
  await new Promise((res) => requestAnimationFrame(res));
  const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight, px = new Uint8Array(w * h * 4);
  gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);
  gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
  const ref = window.__cobevRef;
  if (keep) window.__cobevRef = px;
  if (!ref) return -1;
  const a = new Uint32Array(px.buffer), b = new Uint32Array(ref.buffer);
  let n = 0; for (let i = 0; i < a.length; i++) if (a[i] !== b[i]) n++;
  return n;
}"""


def test_software_gl_script_drops_multisampling_and_the_idle_background_quad(demo):
    """Under SwiftShader the page's script (``cobev_app.gui.page``) creates the canvas without
    multisampling and skips viser's background quad while it has no image, and the skip
    changes no pixel: the same frame with and without it is identical. ``?gl=stock`` leaves
    viser's canvas as it is."""
    dash, browser, page, app = demo
    gl = page.evaluate("() => window.__cobevGL")
    assert gl["software"] is True and gl["active"] is True, gl
    assert "swiftshader" in gl["renderer"].lower()
    attrs = "() => window.__cobevCanvas().__cobevGL.getContextAttributes()"
    assert page.evaluate(attrs)["antialias"] is False
    settle(page, app)
    skipped = "() => window.__cobevGL.skipped"
    page.evaluate("() => { window.__cobevGL.skip = false; }")
    wait_still(page, quiet_s=0.6)
    n0 = page.evaluate(skipped)
    assert page.evaluate(SAME_FRAME_JS, True) in (-1, 0)  # the reference: the quad drawn
    assert page.evaluate(skipped) == n0
    page.evaluate("() => { window.__cobevGL.skip = true; }")
    wait_still(page, quiet_s=0.6)
    assert page.evaluate(SAME_FRAME_JS, False) == 0  # the quad skipped: the same pixels
    assert page.evaluate(skipped) > n0
    page.evaluate("() => { window.__cobevRef = undefined; }")

    stock = probed_page(browser, *VIEW)
    try:
        open_page(stock, dash, "?gl=stock")
        gl = stock.evaluate("() => window.__cobevGL")
        assert gl["active"] is False and gl["software"] is None and gl["skipped"] == 0, gl
        assert stock.evaluate(attrs)["antialias"] is True
    finally:
        stock.close()
    assert app.errors == []


def test_guided_sequence_steps_from_blind_ego_to_fused_plan(demo):
    _, _, page, app = demo
    page.get_by_role("button", name="1 Blind ego").click()
    wait_until(lambda: app.session.state.mode == "ego", what="step 1")
    page.get_by_text("Alone, its best plan (blue) collides with P1").wait_for(timeout=10_000)
    page.get_by_role("button", name="Next step").click()
    page.get_by_text("its concern w (Eq. 11)").wait_for(timeout=10_000)
    assert app.rays_all and not app.layers.visible["candidates"]
    page.get_by_role("button", name="Next step").click()
    page.get_by_text("exchanges candidate scores with").wait_for(timeout=10_000)
    assert app.session.state.mode == "uncertainty" and app.layers.visible["links"]
    assert len(app.session.result(all_modes=False).links) >= 1
    page.get_by_role("button", name="Next step").click()
    page.get_by_text("the ego's best plan is safe; alone, its best plan collides with P1").wait_for(
        timeout=10_000
    )
    assert app.layers.visible["candidates"] and app.errors == []
    # Keys 1-4, as the tour's hint says (they did nothing).
    page.mouse.click(700, 850)  # the canvas has the focus, not a text field
    page.keyboard.press("1")
    wait_until(lambda: app.panels.story.step == 0 and app.session.state.mode == "ego",
               what="key 1")
    page.keyboard.press("3")
    wait_until(lambda: app.panels.story.step == 2, what="key 3")
    assert app.errors == []


def test_filters_never_desynchronise_the_dropdown(demo):
    _, _, page, app = demo
    page.get_by_role("tab", name="Scenario").click()
    story = app.session.entry
    page.get_by_label("Scene", exact=True).click()
    page.get_by_role("option", name="TEST_Road").click()
    wait_until(lambda: str(app.panels.scenarios.scene.value) == "TEST_Road", what="the scene filter")
    # The dropdown still names what is loaded (the story scene, outside the filter).
    wait_until(lambda: story.label in str(app.panels.scenarios.scenario.value), what="dropdown in sync")
    assert app.session.entry == story
    page.get_by_label("Scenario", exact=True).click()
    road = next(o for o in page.get_by_role("option").all() if "TEST_Road" in o.inner_text())
    label = road.inner_text()
    road.click()
    wait_until(lambda: app.session.entry.scene == "TEST_Road", what="the picked scenario")
    assert str(app.panels.scenarios.scenario.value).split() == label.split()
    assert_ego_framed(page, app)
    page.get_by_role("button", name="Next critical").click()
    wait_until(lambda: app.session.entry.label.split() != label.split()[1:], what="next")
    assert app.session.entry.scene == "TEST_Road"  # next within the filter
    assert_ego_framed(page, app)
    page.get_by_label("Scene", exact=True).click()
    page.get_by_role("option", name="all").click()
    wait_until(lambda: str(app.panels.scenarios.scene.value) == "all", what="the filter reset")
    app.on_load(story)
    assert_ego_framed(page, app)


def test_numeric_edits_select_undo_and_redo(demo):
    _, _, page, app = demo
    s = app.session
    page.get_by_role("tab", name="Edit").click()
    page.get_by_role("button", name="Add occluder").click()
    page.get_by_role("button", name="Add occluder").click()
    wait_until(lambda: len(s.state.placed) == 2, what="two added occluders")
    from cobev.scenarios.collisions import obb_overlap

    boxes = s.recording.boxes_at(s.scenario0.frame0)
    for p in s.state.placed:  # spawned apart: 1 m clear of every other box, each other included
        pose, k = p.pose_at(s.scenario0.frame0), s.recording.index_of(p.track_id)
        others = boxes.agent_index != k
        assert not obb_overlap(pose[:2], pose[2], p.size[0] + 2, p.size[1] + 2,
                               boxes.xy[others], boxes.yaw[others], boxes.length[others],
                               boxes.width[others]).any()
    # The agent just added is the one selected (it named the agent selected before).
    wait_until(lambda: "selected: A2" in [h.text for n, h in app.layers.handles.items()
                                           if n.startswith("/labels/")], what="label")
    x0 = float(s.state.placed[1].pose_at(s.scenario0.frame0)[0])
    field = page.get_by_label("x (m)")
    field.fill(f"{x0 + 3.5:.2f}")
    field.press("Enter")
    wait_until(lambda: abs(s.state.placed[1].pose_at(s.scenario0.frame0)[0] - (x0 + 3.5)) < 0.01,
               what="the typed x")
    yaw = page.get_by_label("yaw (deg)")
    yaw.fill("30")
    yaw.press("Enter")
    wait_until(lambda: abs(s.state.placed[1].pose_at(s.scenario0.frame0)[2] - np.pi / 6) < 1e-3,
               what="the typed yaw")
    page.get_by_role("button", name="Undo").click()
    wait_until(lambda: abs(s.state.placed[1].pose_at(s.scenario0.frame0)[2]) < 1e-6, what="undo")
    page.get_by_role("button", name="Redo").click()
    wait_until(lambda: abs(s.state.placed[1].pose_at(s.scenario0.frame0)[2] - np.pi / 6) < 1e-3,
               what="redo")
    # Click the parked car 3 on the canvas: id, role, speed and whether the ego saw it.
    settle(page, app)
    car = s.recording.index_of("3")
    p = app.layers.local(s.recording.state_at(car, s.scenario0.frame0 + s.t)[:2])
    page.mouse.click(*project(page, (p[0] - 1.2, p[1], BOX_HEIGHT_M)))
    page.get_by_text("selected 3").wait_for(timeout=10_000)
    text = page.inner_text("body")
    assert "0.0 m/s" in text and "seen by the ego: yes" in text
    for _ in range(2):
        app.on_remove_placed(0)
    assert app.errors == []


def test_generate_adversarial_adds_an_occluder_and_a_pedestrian(demo):
    """The Edit tab's button on the story scene (the constructive generator finds a pair)."""
    _, _, page, app = demo
    s = app.session
    page.get_by_role("tab", name="Edit").click()
    page.get_by_role("button", name="Generate adversarial augmentation").click(force=True)
    wait_until(lambda: len(s.state.placed) == 2, what="the generated pair")
    assert [(p.kind, p.origin) for p in s.state.placed] == [("occluder", "adversarial"),
                                                           ("pedestrian", "adversarial")]
    occ, ped = (p.track_id for p in s.state.placed)
    page.get_by_text(f"added occluder {occ} hiding pedestrian {ped}").wait_for(timeout=10_000)
    added = page.get_by_label("Added agents", exact=True)
    wait_until(lambda: added.input_value() == f"{ped} (pedestrian, adversarial)",
               what="the pair listed")
    wait_until(lambda: {f"{occ} (added occluder)", f"{ped} (added pedestrian)"} <= {
        h.text for n, h in app.layers.handles.items() if n.startswith("/labels/")},
        what="the pair labelled on the canvas")
    page.get_by_role("button", name="Undo").click(force=True)
    wait_until(lambda: s.state.placed == (), what="undo")
    assert app.errors == []


def test_follow_ego_keeps_it_framed_and_user_moves_are_kept(demo):
    _, _, page, app = demo
    page.get_by_role("tab", name="Scenario").click()
    page.get_by_label("Follow ego").check()
    wait_until(lambda: app.follow_ego, what="follow ego")
    page.mouse.click(VIEW[0] // 2, VIEW[1] - 20)  # focus the canvas (bottom-left: the viser logo)
    for _ in range(8):  # 0.8 s at 10 m/s: the ego moves 8 m
        page.keyboard.press("k")
    wait_until(lambda: app.session.t == 8, what="eight time steps")
    assert_ego_framed(page, app)
    page.get_by_label("Follow ego").uncheck()
    wait_until(lambda: not app.follow_ego, what="follow off")
    # The user pans the view; a mode switch keeps their camera.
    page.mouse.move(300, 600)
    page.mouse.down(button="right")
    page.mouse.move(100, 600, steps=5)
    page.mouse.up(button="right")
    wait_until(lambda: app.camera.user_camera, what="the user's camera move")
    look = camera_at_rest(app, quiet_s=1.5)
    sent = app.camera.cam_sent[2]
    app.on_mode("naive")
    settle(page, app)
    assert app.camera.cam_sent[2] == sent  # the server sent no camera pose
    assert np.allclose(camera_at_rest(app, quiet_s=1.0), look, atol=0.05)
    page.get_by_role("button", name="Frame ego").click()
    wait_until(lambda: not app.camera.user_camera, what="frame ego")
    assert_ego_framed(page, app)
    app.on_time(0)


def test_reset_view_and_frame_scene_presets(demo):
    """viser's own "Reset View" (its configuration panel) frames the ego, not a fixed view of
    the map centre; "Frame scene" fits the whole map."""
    _, _, page, app = demo
    page.mouse.move(300, 600)  # the user pans the view away
    page.mouse.down(button="right")
    page.mouse.move(60, 300, steps=5)
    page.mouse.up(button="right")
    wait_until(lambda: app.camera.user_camera, what="the user's camera move")
    # The pose "Reset View" returns to is the dashboard's own top-down ego framing as last
    # sent (it is refitted on redraws; the canvas size it was fitted for may differ a little
    # from the one reported since), never the map centre: the ego's pixels are in the canvas.
    sent = np.asarray(app.camera.reset_sent)  # position (3) + look-at (3)

    def arrived() -> bool:
        return np.allclose(np.asarray(app.client.camera.look_at)[:2], sent[3:5], atol=0.6)

    # force: no wait for a still frame (seconds under SwiftShader on a busy machine). A busy
    # page eases the camera back over several slow frames, and may drop a click on a panel
    # that is still opening: up to three tries, each waited for (a Reset View that goes
    # anywhere else never arrives).
    for _ in range(3):
        page.locator("svg.tabler-icon-adjustments").first.click(force=True)
        page.get_by_role("button", name="Reset View").click(force=True)
        page.locator("svg.tabler-icon-arrow-back").first.click(force=True)  # back to the GUI
        t0 = time.monotonic()
        while not arrived() and time.monotonic() - t0 < 15:
            time.sleep(0.2)
        if arrived():
            break
    assert arrived(), (np.asarray(app.client.camera.look_at), sent)
    look = camera_at_rest(app)
    assert np.allclose(look[:2], sent[3:5], atol=0.6), (look, sent)
    assert abs(app.client.camera.position[2] - sent[2]) < 0.05 * sent[2]
    want = app.camera.fit("ego")
    assert np.linalg.norm(sent[3:5] - want.look_at) < 0.25 * want.height_m, (sent, want)
    assert_ego_framed(page, app)
    page.get_by_role("button", name="Frame scene").click(force=True)
    wait_until(lambda: app.camera.framing == "scene", what="frame scene")
    camera_at_rest(app)
    xmin, ymin, xmax, ymax = app.session.roadmap.bounds
    corners = [app.layers.local(np.array([x, y])) for x in (xmin, xmax) for y in (ymin, ymax)]
    px = np.array([project(page, (c[0], c[1], 0.0)) for c in corners])
    x0, y0, x1, y1 = Viewport(*VIEW).free
    assert (px[:, 0] >= x0 - 1).all() and (px[:, 0] <= x1 + 1).all(), px
    assert (px[:, 1] >= y0 - 1).all() and (px[:, 1] <= y1 + 1).all(), px
    app.on_frame("ego")
    assert app.errors == []


def test_url_encodes_the_view_and_restores_it(demo):
    dash, browser, page, app = demo
    s = app.session
    app.on_add_pedestrian()
    app.on_time(4)
    app.on_mode("selective")
    app.on_toggle_comm(s.comm_choices[0], s.comm_choices[0] not in s.state.comm)
    app.flush_panels()
    want = (s.entry, s.t, s.state.mode, s.state.comm)
    pose = s.state.placed[0].pose_at(s.scenario0.frame0).copy()
    wait_until(lambda: "view=" in page.evaluate("() => location.href"), what="the URL")
    time.sleep(0.5)
    url = page.evaluate("() => location.href")
    other = probed_page(browser, *VIEW)
    try:
        known = set(dash.apps)
        other.goto(url)
        other.wait_for_function(node_js("/candidates/all"), timeout=60_000)
        app2 = dash.wait_for_new_app(known, timeout_s=60)
        s2 = app2.session
        wait_until(lambda: (s2.entry, s2.t, s2.state.mode, s2.state.comm) == want, what="restore", timeout_s=60)
        assert np.allclose(s2.state.placed[0].pose_at(s2.scenario0.frame0), pose, atol=0.01)
        other.wait_for_function(
            f"() => document.body.innerText.includes({MODE_LABELS['selective']!r} + ' (on)')",
            timeout=30_000,
        )
        assert app2.errors == []
    finally:
        other.close()


def story_entry(dash):
    return next(e for e in dash.catalog.entries() if (e.scene, e.frame0, e.ego_id) == (STORY, 30, "1"))


def badges(page) -> dict:
    return {b.get_attribute("data-mode"): b.get_attribute("data-safe")
            for b in page.locator("span[data-mode]").all()}


def test_exported_zip_reopens_the_scenario_in_the_browser(demo, tmp_path, monkeypatch):
    """Download the edited scenario with the Edit tab's button, serve the zip as ``cobev serve
    --data X.zip`` does, open it in a second tab: the same scenario, supporters, mode, added
    occluder (an added agent, not a supporter) and the same plan in every mode."""
    from test_app_export import outcomes

    from cobev.cli.common import resolve_data
    from cobev_app.server import Dashboard, check_roots

    dash, browser, page, app = demo
    app.on_load(story_entry(dash))  # as it opened: no edits left by the tests before
    s = app.session
    page.get_by_role("tab", name="Edit").click()
    page.get_by_role("button", name="Add occluder").click()
    wait_until(lambda: len(s.state.placed) == 1, what="the added occluder")
    app.on_mode("naive")
    want = outcomes(s)
    want_badges = {m: str(int(not hits)) for m, (_, hits, *_) in want.items()}
    page.get_by_role("button", name="Download scenario (.zip)").click()
    link = page.get_by_role("button", name="TEST_Story_000_f30_ego1.zip")  # viser's notification
    with page.expect_download(timeout=30_000) as dl:
        link.click(timeout=30_000)
    z = tmp_path / dl.value.suggested_filename
    dl.value.save_as(z)
    assert z.name == "TEST_Story_000_f30_ego1.zip"
    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    dash2 = Dashboard(Catalog(check_roots([resolve_data(z)])), port=free_port(),
                      settings=TEST_SETTINGS)
    page2 = probed_page(browser, *VIEW)
    try:
        page2.bring_to_front()
        app2 = open_page(page2, dash2)
        s2 = app2.session
        e = s2.entry
        assert (e.scene, e.recording, e.frame0, e.ego_id) == (STORY, "000", 30, "1")
        assert s2.scenario.comm_ids == s.scenario.comm_ids and s2.state.mode == "naive"
        occ = s.state.placed[0]
        assert [(p.track_id, p.kind) for p in s2.state.placed] == [(occ.track_id, "occluder")]
        assert np.allclose(s2.state.placed[0].poses, occ.poses)
        assert occ.track_id not in {str(s2.base.track_ids[a]) for a in s2.comm_choices}
        assert outcomes(s2) == want
        page2.wait_for_function(
            "() => document.body.innerText.includes('TEST_Story/000 · frame 30 · ego 1')",
            timeout=30_000)
        wait_until(lambda: badges(page2) == want_badges, what="the same outcome badges")
        page2.get_by_role("tab", name="Edit").click()
        added = page2.get_by_label("Added agents", exact=True)
        wait_until(lambda: added.input_value() == f"{occ.track_id} (occluder, manual)",
                   what="the added occluder listed")
        assert app2.errors == []
    finally:
        page2.close()
        dash2.stop()
        app.on_remove_placed(0)
        app.on_mode("uncertainty")
    assert app.errors == []


def test_paper_tab_shows_the_background_table(demo):
    """Table 1 computed on this data (no ``--results``) is a readable table in the Paper tab."""
    dash, _, page, app = demo
    page.get_by_role("tab", name="Paper").click()
    page.get_by_text("computed on 1 scenario(s) of this root").wait_for(timeout=60_000)
    page.get_by_role("cell", name="ego+all", exact=True).wait_for(timeout=10_000)
    text = page.inner_text("body")
    assert "forecaster truth" in text and "top-1 % (95% CI)" in text
    assert dash.table1.job.error == "" and app.errors == []
    page.get_by_role("tab", name="Scenario").click()


def test_paper_tab_full_size_window_is_wide_and_closes(demo):
    """The Paper tab's "full size" button opens Table 1 and Figure 4 in a window most of the
    page wide (it raised TypeError: viser's add_modal takes no size) and Close closes it."""
    dash, _, page, app = demo
    page.get_by_role("tab", name="Paper").click()
    page.get_by_role("button", name="Open Table 1 and Figure 4 full size").click()
    content = page.locator(".mantine-Modal-content")
    content.get_by_text("top-1 % (95% CI)").wait_for(timeout=60_000)
    box = content.bounding_box()
    assert box is not None and box["width"] >= 0.75 * VIEW[0], box
    content.get_by_role("button", name="Close").click()
    content.wait_for(state="detached", timeout=30_000)
    assert app.errors == []
    page.get_by_role("tab", name="Scenario").click()


def test_dropdown_grows_while_the_loaded_title_stays(demo, tmp_path, monkeypatch):
    """A new root: the first recording's scenarios open while the rest is mined; the rows that
    come later extend the dropdown and the story title on the canvas stays the same."""
    from test_app_progressive import RECORDINGS, hold_after_first, write_story_root

    from cobev_app.server import Dashboard

    _, browser, _, _ = demo
    root = write_story_root(tmp_path / "root")
    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    gate = hold_after_first(monkeypatch)
    cat = Catalog([root], quick_windows=2, first_batch=1)
    dash2 = Dashboard(cat, port=free_port(), settings=TEST_SETTINGS)
    page2 = probed_page(browser, *VIEW)

    def options() -> list[str]:
        page2.get_by_label("Scenario", exact=True).click()
        page2.get_by_role("option").first.wait_for(timeout=10_000)
        names = [o.inner_text() for o in page2.get_by_role("option").all()]
        page2.keyboard.press("Escape")
        return names

    try:
        page2.bring_to_front()
        app2 = open_page(page2, dash2)
        e = app2.session.entry
        title = f"{STORY}/{e.recording} · frame {e.frame0} · ego {e.ego_id}"
        page2.get_by_text(title).first.wait_for(timeout=30_000)
        assert not cat.ready and e.recording == RECORDINGS[0]
        before = options()
        gate.set()
        rows = cat.entries()
        wait_until(lambda: len(app2.panels.scenarios.scenario.options) == len(rows), 30, "the list")
        after = options()
        assert len(after) > len(before)
        assert any(f"/{RECORDINGS[-1]} " in o for o in after)  # the later recordings are listed
        assert app2.session.entry == e and title in page2.inner_text("body")
        assert app2.errors == []
    finally:
        gate.set()
        page2.close()
        dash2.stop()


def save_screenshots(out_dir: str, data_root: str | None = None) -> None:
    """The README's pictures from a real browser run on the synthetic root (or ``data_root``):
    the opening scene as it loads (``screenshot.png``) and the four steps of the guided tour
    (``tour-1.png`` .. ``tour-4.png``).

    Usage: ``python tests/test_browser.py docs [DATA_ROOT]``.
    """
    import torch
    from playwright.sync_api import sync_playwright

    from cobev.data import default_data_root
    from cobev_app.model.story import STEPS
    from cobev_app.server import Dashboard

    torch.set_num_threads(1)
    catalog = Catalog([data_root or default_data_root()])
    catalog.entries()
    dash = Dashboard(catalog, port=free_port())
    out = Path(out_dir)
    try:
        with sync_playwright() as p:
            browser, page = launch_chromium(p, *VIEW)
            app = open_page(page, dash)
            wait_until(lambda: app.session.entry == app.opening(), 300, "the opening scenario")
            settle(page, app)
            page.screenshot(path=str(out / "screenshot.png"))
            for i, step in enumerate(STEPS):
                page.get_by_role("button", name=step.label).click()
                wait_until(lambda i=i: app.panels.story.step == i, what=step.label)
                settle(page, app)
                page.screenshot(path=str(out / f"tour-{i + 1}.png"))
            browser.close()
    finally:
        dash.stop()
    print(f"{out}: {app.session.entry.label}")


if __name__ == "__main__":
    import sys

    save_screenshots(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else None)
