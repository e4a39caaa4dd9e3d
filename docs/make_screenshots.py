"""Screenshots of the dashboard from a real browser run: docs/screenshots/*.png.

The dashboard is started on the built-in synthetic root (no real data) and driven through its
own GUI in Debian's headless Chromium (SwiftShader WebGL, the flags of
``cobev_app.testing.headless``), as ``tests/test_browser.py`` does:

- ``planning_window.png``: a scenario where the ego alone collides and the uncertainty-aware
  mode, linked to a supporter, is safe (the playlist class "ego hits, uncertainty safe,
  talks"),
  at +1.0 s: the ego's box on the fused plan, the compare view (Talk tab, "Compare with a second
  mode") drawing the ego-only plan and its collision;
- ``compare_view.png``: the same compare view at t = 0, both plans drawn, both outcomes
  labelled;
- ``playlist.png``: the scenario list filtered by that outcome class, the playlist's dropdown
  open with every class's count;
- ``paper_full_size.png``: the Paper tab's full-size window (Table 1 and Figure 4; the window
  made as tall as the modal, 1280 x about 1440, so neither scrolls out of sight).

For the first two the rays layer is switched off (Layers tab) and the camera panned and zoomed
with the mouse onto the ego, both plans and the agent the ego alone hits. Run from the
repository root (about 1.5 minutes on two cores; the outcome classes of the whole index and a
small live Table 1 are computed in the background)::

    python docs/make_screenshots.py [--out docs/screenshots] [--table-scenarios 6]
"""

from __future__ import annotations

import argparse
import socket
import sys
import time
from pathlib import Path

VIEW = (1280, 800)
FUSED = "uncertainty"
STORY_CLASS = "story"  # cobev_app.model.playlist.CLASSES: ego collides, the fused mode is safe
#: (scene, frame0, ego) of the built-in root's scenario the first two pictures prefer.
PREFERRED = ("SYN_Merge", 300, "33")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_until(pred, timeout_s: float = 60.0, what: str = "condition") -> None:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(0.1)


def node_js(name: str) -> str:
    return f"() => window.__viserMutable?.nodeRefFromName?.[{name!r}] !== undefined"


def close_notifications(page) -> None:
    for close in page.locator(".mantine-Notification-closeButton").all():
        try:
            close.click(force=True, timeout=2_000)
        except Exception:  # noqa: BLE001 - a notification that left by itself
            pass


def settle(page, app) -> None:
    """Nothing left to draw: the results panel refreshed and the canvas still."""
    from cobev_app.testing.headless import wait_still

    app.flush_panels(30.0)
    time.sleep(0.5)
    wait_still(page, quiet_s=0.8, timeout_s=60.0)


def shot(page, out: Path, name: str) -> None:
    path = out / name
    page.screenshot(path=str(path))
    print(f"wrote {path}", flush=True)


def is_story(session) -> bool:
    """The ego alone collides, the fused mode is safe and links to a supporter (the playlist
    class "ego hits, uncertainty safe, talks")."""
    from cobev_app.model.results import decision

    fused = decision(session, FUSED)
    return fused.links > 0 and fused.safe and not decision(session, "ego").safe


def story_entry(dash):
    """The scenario of the first two pictures: :data:`PREFERRED` (a straight road, the two
    plans apart along it) when it is of the class "ego hits, the fused mode safe, talks",
    else the row of that class whose two chosen plans end farthest apart."""
    import numpy as np

    from cobev_app.model.results import compared_plans
    from cobev_app.model.session import Session

    s = Session(dash.catalog, dash.settings)
    rows = dash.catalog.entries()
    preferred = [e for e in rows if (e.scene, e.frame0, e.ego_id) == PREFERRED]
    for e in preferred:
        s.load(e)
        if is_story(s):
            return e
    best, gap = None, -1.0
    for e in rows:
        try:
            s.load(e)
        except ValueError:  # a row that does not open
            continue
        if is_story(s):
            blue, orange = compared_plans(s)
            d = float(np.linalg.norm(blue.poses[-1, :2] - orange.poses[-1, :2]))
            if d > gap:
                best, gap = e, d
    if best is None:
        raise RuntimeError("no scenario where the ego alone collides and the fused mode is safe")
    return best


def drag(page, a, b, button: str = "right") -> None:
    """A mouse drag on the canvas (the right button pans viser's camera)."""
    page.mouse.move(*a)
    page.mouse.down(button=button)
    for i in range(1, 13):
        page.mouse.move(a[0] + (b[0] - a[0]) * i / 12, a[1] + (b[1] - a[1]) * i / 12)
        time.sleep(0.03)
    page.mouse.up(button=button)
    time.sleep(0.8)


def zoom_on(page, app, pts, box, pad_m: float = 3.0) -> None:
    """Pan and zoom with the mouse, as a user would, until the world points ``pts`` (and
    ``pad_m`` around them: the boxes about them) fill the canvas rectangle ``box`` (x0, y0,
    x1, y1 CSS pixels): pan their centre to the canvas's centre (the wheel zooms about it),
    wheel until they fit, pan them into ``box``."""
    import numpy as np

    from cobev_app.testing.headless import project

    lo, hi = pts.min(axis=0) - pad_m, pts.max(axis=0) + pad_m
    corners = np.array([lo, hi, [lo[0], hi[1]], [hi[0], lo[1]]])
    centre = (lo + hi) / 2

    def px(xy):
        return project(page, (*app.layers.local(xy), 0.0))

    def fill() -> float:  # > 1: larger than the box
        q = np.array([px(c) for c in corners])
        w, h = q.max(axis=0) - q.min(axis=0)
        return max(w / (box[2] - box[0]), h / (box[3] - box[1]))

    mid = (VIEW[0] / 2, VIEW[1] / 2)
    drag(page, px(centre), mid)
    page.mouse.move(*mid)
    for _ in range(60):
        f = fill()
        if 0.85 <= f <= 1.0:
            break
        page.mouse.wheel(0, -60 if f < 0.85 else 60)
        time.sleep(0.35)
    time.sleep(0.8)
    drag(page, px(centre), ((box[0] + box[2]) / 2, (box[1] + box[3]) / 2))
    page.mouse.move(VIEW[0] / 2, VIEW[1] - 3)  # no tooltip, no hover


def story_points(app):
    """World points the first two pictures frame: the ego now, both chosen plans, and where
    the agent the ego alone hits walks in the window."""
    import numpy as np

    from cobev_app.model.results import compared_plans, decision

    s = app.session
    view = s.frame_view(0)
    ego = list(view.agent_index).index(s.scenario0.ego)
    blue, orange = compared_plans(s)
    pts = [view.xy[ego][None], blue.poses[:, :2], orange.poses[:, :2]]
    ids = list(s.recording.track_ids)
    for tid in decision(s, "ego").hits:
        a = ids.index(tid)
        for t in range(0, 11):
            st = s.recording.state_at(a, int(s.scenario0.frame0 + t))
            if st is not None:
                pts.append(np.asarray(st[:2])[None])
    return np.concatenate(pts)


def panel_top(page) -> float:
    """The bottom of the story panel (its "Frame ego" button row)."""
    b = page.get_by_role("button", name="Frame ego").bounding_box()
    return b["y"] + b["height"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/screenshots"))
    parser.add_argument("--table-scenarios", type=int, default=6,
                        help="critical scenarios the live Table 1 is computed on")
    args = parser.parse_args(argv)

    import torch
    from playwright.sync_api import sync_playwright

    from cobev.data import default_data_root
    from cobev_app.model import index as idx
    from cobev_app.model.catalog import Catalog
    from cobev_app.model.playlist import class_label
    from cobev_app.server import Dashboard
    from cobev_app.testing.headless import CHROMIUM, launch_chromium

    if not Path(CHROMIUM).exists():
        print(f"{CHROMIUM} not installed (apt-get install -y chromium)", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    catalog = Catalog([default_data_root()], quick_windows=idx.QUICK_WINDOWS)
    catalog.entries()
    dash = Dashboard(catalog, port=free_port(), table_scenarios=args.table_scenarios)
    try:
        with sync_playwright() as p:
            browser, page = launch_chromium(p, *VIEW)
            try:
                run(dash, page, out, class_label)
            finally:
                browser.close()
    finally:
        dash.stop()
    return 0


def run(dash, page, out: Path, class_label) -> None:
    from cobev.pipeline import MODE_LABELS

    t0 = time.monotonic()
    page.goto(f"http://127.0.0.1:{dash.port}/")
    page.wait_for_function(node_js("/candidates/all"), timeout=120_000)
    app = dash.wait_for_new_app(set(), timeout_s=120)
    wait_until(lambda: app.session.entry == app.opening(), 300, "the opening scenario")
    close_notifications(page)

    # --- the compare view at t = 0, then the planning window at +1.0 s
    entry = story_entry(dash)
    print(f"scenario: {entry.label}", flush=True)
    if app.session.entry != entry:
        app.on_load(entry)  # as the Scenario tab's list does
    settle(page, app)
    # The rays (the sensors' scan lines) off: the plans are the subject here.
    page.get_by_role("tab", name="Layers").click()
    page.get_by_label("rays", exact=True).uncheck()
    wait_until(lambda: not app.layers.visible["rays"], what="the rays off")
    page.get_by_role("tab", name="Talk").click()
    mode = page.get_by_label("Fusion mode", exact=True)
    if mode.input_value() != MODE_LABELS[FUSED]:
        mode.click()
        page.get_by_role("option", name=MODE_LABELS[FUSED], exact=True).click()
    wait_until(lambda: app.session.state.mode == FUSED, what="the fused mode")
    page.get_by_label("Compare with a second mode").check()
    wait_until(lambda: app.layers.visible["compare"], what="the compare view")
    for i in (0, 1):  # both plans' outcome labels on the canvas
        page.wait_for_function(node_js(f"/compare/label_{i}"), timeout=60_000)
    page.get_by_text(f"{MODE_LABELS['ego']} (orange): candidate").wait_for(timeout=60_000)
    settle(page, app)
    # Frame both plans and the agent the ego alone hits, left in the free canvas (the
    # labels run to the right of the plans' ends).
    top = panel_top(page)
    zoom_on(page, app, story_points(app), (30, top + 60, 560, VIEW[1] - 40))
    settle(page, app)
    shot(page, out, "compare_view.png")

    # K steps time one frame (the dashboard's hotkey): ten frames to +1.0 s.
    page.get_by_role("tab", name="Scenario").click()
    page.mouse.click(VIEW[0] / 2, 5)  # the page, not an input, has the focus
    for _ in range(10):
        page.keyboard.press("k")
        time.sleep(0.2)
    wait_until(lambda: app.session.t == 10, what="t = +1.0 s")
    page.wait_for_function("() => document.body.innerText.includes('t = +1.0 s')",
                           timeout=30_000)
    page.mouse.move(VIEW[0] / 2, VIEW[1] - 3)
    settle(page, app)
    shot(page, out, "planning_window.png")

    # --- the playlist: the scenario list filtered by outcome class, every class counted
    page.get_by_role("tab", name="Layers").click()
    page.get_by_label("rays", exact=True).check()
    page.get_by_role("tab", name="Scenario").click()
    page.get_by_role("button", name="Frame ego").click()
    page.get_by_label("Playlist", exact=True).click()
    story = class_label(STORY_CLASS, FUSED)
    page.get_by_role("option", name=story).click()
    wait_until(lambda: dash.outcomes.job.finished, 900, "the outcome classes")
    tab = app.panels.scenarios
    total = len(dash.catalog.entries())
    wait_until(lambda: f"{total} of {total} classified" in str(tab.scenario.hint), 60, "the list")
    picked = page.get_by_label("Playlist", exact=True)
    wait_until(lambda: picked.input_value() == str(tab.playlist.value), 60, "the count shown")
    settle(page, app)
    picked.click()
    page.get_by_role("option", name="all outcomes").wait_for(timeout=10_000)
    page.mouse.move(VIEW[0] / 2, VIEW[1] - 3)  # no hover tooltip over the tabs
    time.sleep(0.5)
    shot(page, out, "playlist.png")
    page.keyboard.press("Escape")

    # --- the Paper tab's full-size window: Table 1 and Figure 4
    if dash.table1 is not None:
        wait_until(lambda: dash.table1.job.finished, 900, "the live Table 1")
    page.get_by_role("tab", name="Paper").click()
    page.get_by_role("button", name="Open Table 1 and Figure 4 full size").click()
    dialog = page.get_by_role("dialog")
    dialog.wait_for(timeout=30_000)
    dialog.locator("img").first.wait_for(timeout=30_000)
    # A window tall enough for the whole modal (Table 1 above Figure 4, no scrolling).
    need = page.evaluate("() => document.querySelector('.mantine-Modal-content').scrollHeight")
    page.set_viewport_size({"width": VIEW[0], "height": min(1600, int(need) + 90)})
    time.sleep(1.5)
    shot(page, out, "paper_full_size.png")
    page.set_viewport_size({"width": VIEW[0], "height": VIEW[1]})
    print(f"done in {time.monotonic() - t0:.0f} s; errors: {app.errors}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
