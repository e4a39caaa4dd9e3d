"""Real-browser test: Debian chromium (headless, SwiftShader WebGL) driven by playwright.

Loads the dashboard, waits for the scene, toggles a communicator and switches the fusion mode by
clicking the real controls, checks the server-side state and the scene changed, and keeps a
screenshot. Skipped when /usr/bin/chromium or playwright is missing.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from test_app_scene import TEST_SETTINGS, ego_entry, free_port, road_catalog

CHROMIUM = Path("/usr/bin/chromium")
#: DESIGN.md section 10 (never --disable-software-rasterizer: WebGL needs SwiftShader).
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--enable-unsafe-swiftshader",
]

pytestmark = pytest.mark.browser


def wait_until(pred, timeout_s: float = 20.0, what: str = "condition") -> None:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(0.05)


def node_js(name: str) -> str:
    return f"() => window.__viserMutable?.nodeRefFromName?.[{name!r}] !== undefined"


@pytest.fixture()
def browser_page():
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install -y chromium)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
        try:
            yield browser.new_page(viewport={"width": 1400, "height": 900})
        finally:
            browser.close()


def test_toggle_communicator_and_switch_mode_in_a_real_browser(browser_page, tmp_path):
    from app.server import Dashboard

    page = browser_page
    dash = Dashboard(road_catalog(), port=free_port(), settings=TEST_SETTINGS)
    try:
        page.goto(f"http://127.0.0.1:{dash.port}/")
        page.wait_for_function(
            "() => !document.body.innerText.includes('Connecting...')", timeout=60_000
        )
        page.wait_for_function(node_js("/candidates/all"), timeout=60_000)
        app = dash.wait_for_new_app(set())
        app.on_load(ego_entry(dash.catalog))
        page.wait_for_function("() => document.body.innerText.includes('ego 1,')", timeout=30_000)
        s = app.session
        comm0, handle0 = s.state.comm, app.layers.handles["/candidates/all"]

        page.get_by_role("tab", name="Talk").click()
        agent = s.comm_choices[0]
        page.get_by_label(f"vehicle {s.base.track_ids[agent]}").click()
        wait_until(lambda: s.state.comm != comm0, what="the communicator toggle")
        assert (agent in s.state.comm) is (agent not in comm0)

        page.get_by_label("Fusion mode").click()
        page.get_by_role("option", name="naive (ego + all)").click()
        wait_until(lambda: s.state.mode == "naive", what="the fusion mode switch")
        page.wait_for_function(
            "() => document.body.innerText.includes('naive (ego + all) (on)')", timeout=30_000
        )
        assert app.layers.handles["/candidates/all"] is not handle0  # the candidates were redrawn
        assert len(s.result().links) == len(s.state.comm)
        page.wait_for_function(node_js("/candidates/all"), timeout=10_000)
        assert app.errors == []
        shot = tmp_path / "dashboard.png"
        page.screenshot(path=str(shot))
        assert shot.stat().st_size > 10_000
    finally:
        dash.stop()


def collaboration_case(catalog, settings=None, limit: int = 30):
    """The most critical augmented scenario where the ego alone picks a colliding candidate and
    the default mode (uncertainty-aware fusion) a safe one (else the most critical one)."""
    from app.session import Session

    rows = [e for e in catalog.entries() if e.augmented][:limit] or catalog.entries()[:1]
    s = Session(catalog, settings)
    for e in rows:
        s.load(e)
        out = s.result().outcomes
        if out["ego"].topk_collision[1] > 0 and out[s.state.mode].topk_collision[1] == 0:
            return e
    return rows[0]


def save_screenshot(
    path: str, data_root: str | None = None, width: int = 1600, height: int = 1000
) -> None:
    """Write a real screenshot of the dashboard on the synthetic root (the README's picture):
    a critical augmented scenario where talking changes the ego's choice.

    Usage: ``python tests/test_browser.py docs/screenshot.png [DATA_ROOT]``.
    """
    from playwright.sync_api import sync_playwright

    from app.catalog import Catalog
    from app.server import Dashboard
    from cobev.data import default_data_root

    catalog = Catalog([data_root or default_data_root()])
    entry = collaboration_case(catalog)
    dash = Dashboard(catalog, port=free_port())
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(f"http://127.0.0.1:{dash.port}/")
            page.wait_for_function(node_js("/candidates/all"), timeout=120_000)
            app = dash.wait_for_new_app(set(), timeout_s=60)
            app.on_load(entry)
            page.wait_for_function(
                f"() => document.body.innerText.includes('ego {entry.ego_id},')", timeout=60_000
            )
            page.get_by_role("tab", name="Talk").click()
            for close in page.locator(".mantine-Notification-closeButton").all():
                close.click()  # the "software WebGL" notice of headless chromium
            time.sleep(2.0)
            app.frame_camera(app.session.result(all_modes=False))  # after the client settled
            time.sleep(3.0)
            page.screenshot(path=path)
            browser.close()
    finally:
        dash.stop()
    print(f"{path}: {entry.label}")


if __name__ == "__main__":
    import sys

    save_screenshot(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else None)
