"""Hostile pages and many pages: the dashboard's door (Origin check + per-run token), a real
Chromium page from another origin, eight sessions on one server, a killed client, a bad root at
start-up and a bad recording found in the background."""

from __future__ import annotations

import gc
import http.server
import socket
import threading
import time
import weakref
from pathlib import Path

import pytest
import viser
from conftest import TOKEN
from test_app_scene import TEST_SETTINGS, ego_entry, free_port, road_catalog
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from cobev.cli.main import main
from cobev_app.server import Dashboard
from cobev_app.testing.headless import HeadlessClient

CHROMIUM = Path("/usr/bin/chromium")
#: DESIGN.md section 10 (never --disable-software-rasterizer: WebGL needs SwiftShader).
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
    "--enable-unsafe-swiftshader",
]
PROTOCOL = [f"viser-v{viser.__version__}"]


def ws(port: int, path: str = "/", **headers):
    return connect(f"ws://127.0.0.1:{port}{path}", subprotocols=PROTOCOL, open_timeout=10,
                   additional_headers=headers or None)


def test_websocket_needs_own_origin_and_token(guarded):
    port = guarded.port
    own = f"http://127.0.0.1:{port}"
    for path, headers, reason in (
        ("/", {"Origin": own}, "no valid token"),
        (f"/?token={TOKEN}x", {"Origin": own}, "no valid token"),
        (f"/?token={TOKEN}", {"Origin": "http://127.0.0.1:1"}, "is not the served host"),
        (f"/?token={TOKEN}", {"Origin": "http://evil.example"}, "is not the served host"),
        ("/", {"Origin": own, "Cookie": f"cobev-token-{port}=wrong"}, "no valid token"),
    ):
        n = len(guarded.door.refused)
        with pytest.raises(InvalidStatus) as exc:
            ws(port, path, **headers)
        assert exc.value.response.status_code == 403
        assert reason in guarded.door.refused[n][0]
    before = guarded.door.accepted
    ws(port, f"/?token={TOKEN}", Origin=own).close()
    ws(port, "/", Origin=own, Cookie=f"a=b; cobev-token-{port}={TOKEN}").close()
    assert guarded.door.accepted == before + 2


def test_page_without_token_gets_a_403_page_and_with_it_a_cookie(guarded):
    import urllib.error
    import urllib.request

    base = f"http://127.0.0.1:{guarded.port}/"
    with pytest.raises(urllib.error.HTTPError) as exc:
        urllib.request.urlopen(base, timeout=10)
    assert exc.value.code == 403 and b"token" in exc.value.read()
    with urllib.request.urlopen(f"{base}?token={TOKEN}", timeout=10) as resp:
        cookie = resp.headers["Set-Cookie"]
        assert b"<html" in resp.read(4096).lower()
    assert cookie.startswith(f"cobev-token-{guarded.port}={TOKEN};")
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie


def test_without_a_token_only_loopback_hosts_are_served():
    with pytest.raises(ValueError, match="only with a token"):
        Dashboard(road_catalog(), host="0.0.0.0", port=free_port(), token=None)
    d = Dashboard(road_catalog(), port=free_port(), settings=TEST_SETTINGS, build_gui=False)
    try:
        sock = socket.create_connection(("127.0.0.1", d.port))
        with pytest.raises(InvalidStatus):  # a DNS-rebound name pointing at 127.0.0.1
            connect(f"ws://attacker.example:{d.port}/", sock=sock, subprotocols=PROTOCOL,
                    additional_headers={"Origin": f"http://attacker.example:{d.port}"})
        assert "is not this machine" in d.door.refused[-1][0]
        ws(d.port, "/").close()  # a non-browser client (no Origin) on loopback
    finally:
        d.stop()


class _Foreign(http.server.SimpleHTTPRequestHandler):
    """Serves viser's own client page and an attack page, from another origin."""

    target_port = 0

    def do_GET(self):  # noqa: N802 - http.server's name
        if self.path.startswith("/attack"):
            body = (
                "<!doctype html><script>window.result = 'pending';"
                f"const s = new WebSocket('ws://127.0.0.1:{self.target_port}/', "
                f"['{PROTOCOL[0]}']);"
                "s.onopen = () => { window.result = 'open'; };"
                "s.onclose = (e) => { if (window.result !== 'open') window.result = "
                "'closed ' + e.code; };</script>"
            ).encode()
        else:
            body = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_bytes()
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args):
        pass


@pytest.mark.browser
def test_a_page_from_another_origin_is_refused_in_a_real_browser(guarded, tmp_path):
    """The user opened the dashboard (so the browser holds its token cookie), then visits a page
    on another origin that loads viser's client pointed at the dashboard's websocket."""
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not installed")
    sync_api = pytest.importorskip("playwright.sync_api")
    _Foreign.target_port = guarded.port
    foreign = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Foreign)
    threading.Thread(target=foreign.serve_forever, daemon=True).start()
    fport = foreign.server_address[1]
    try:
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
            page = browser.new_page()
            known = set(guarded.apps)
            page.goto(f"http://127.0.0.1:{guarded.port}/?token={TOKEN}")
            page.wait_for_function(
                "() => !document.body.innerText.includes('Connecting...')", timeout=60_000)
            guarded.wait_for_new_app(known, timeout_s=60)  # the real page connected
            accepted, refused = guarded.door.accepted, len(guarded.door.refused)
            known = set(guarded.apps)
            evil = browser.new_page()  # same browser: the token cookie is there
            evil.goto(f"http://127.0.0.1:{fport}/?websocket=ws://127.0.0.1:{guarded.port}")
            t0 = time.monotonic()
            while len(guarded.door.refused) == refused and time.monotonic() - t0 < 60:
                time.sleep(0.1)
            time.sleep(1.0)
            assert "Connecting" in evil.inner_text("body")  # viser's client never got in
            shot = tmp_path / "foreign.png"
            evil.screenshot(path=str(shot))
            evil.goto(f"http://127.0.0.1:{fport}/attack")
            evil.wait_for_function("() => window.result !== 'pending'", timeout=30_000)
            assert evil.evaluate("window.result").startswith("closed")
            time.sleep(2.0)
            browser.close()
        assert guarded.door.accepted == accepted
        reasons = [r for r in guarded.door.refused[refused:] if "is not the served host" in r[0]]
        assert len(reasons) >= 2 and all(r[1] == f"http://127.0.0.1:{fport}" for r in reasons)
        assert set(guarded.apps) - known == set()
    finally:
        foreign.shutdown()


def test_eight_sessions_keep_their_own_state_and_a_killed_client_hurts_nobody():
    d = Dashboard(road_catalog(), port=free_port(), settings=TEST_SETTINGS)
    clients, apps = [], []
    modes = ("ego", "naive", "selective", "uncertainty", "ego*", "naive", "ego", "selective")
    try:
        for _ in range(8):
            known = {a.client.client_id for a in apps}
            clients.append(HeadlessClient(d.port))
            apps.append(d.wait_for_new_app(known, timeout_s=60))
        for k, app in enumerate(apps):
            app.on_load(ego_entry(d.catalog))
            app.on_mode(modes[k])
            app.on_time(-k)
            if k % 2:
                app.on_add_occluder()
        for k, app in enumerate(apps):
            assert app.session.state.mode == modes[k]
            assert app.session.t == -k
            assert len(app.session.state.placed) == k % 2
            assert app.errors == []
        for k, c in enumerate(clients):  # gizmos went only to the clients that placed one
            if k % 2:
                c.wait_for(lambda r: r.name == "/edit/gizmo_0", since=0.0, timeout_s=30)
            else:
                t = time.perf_counter()
                apps[k].on_time(-k - 1)  # a later message: whatever was sent before has arrived
                c.node_received("/agents/boxes", since=t, timeout_s=30)
                assert "/edit/gizmo_0" not in {r.name for r in c.received}
        clients[3].ws.socket.close()  # killed: no close handshake
        time.sleep(1.0)
        apps[4].on_time(2)
        assert apps[4].session.t == 2 and apps[4].errors == []
        known = {a.client.client_id for a in apps}
        late = HeadlessClient(d.port)
        clients.append(late)
        assert d.wait_for_new_app(known, timeout_s=60).session is not None
        # Nothing keeps a session once its browser has left (GUI callbacks, gizmo handlers,
        # worker threads and the server's client table included): every app and session is
        # garbage within moments.
        gone = [(weakref.ref(a), weakref.ref(a.session)) for a in apps]
        del app, apps
        for c in clients:
            c.close()
        wait_for = time.monotonic() + 30
        while d.apps and time.monotonic() < wait_for:
            time.sleep(0.1)
        assert d.apps == {}
        alive = lambda: [(a() is not None, s() is not None) for a, s in gone]  # noqa: E731
        until = time.monotonic() + 5  # the per-client panel worker exits on close
        while gc.collect() is not None and any(map(any, alive())) and time.monotonic() < until:
            time.sleep(0.05)
        assert alive() == [(False, False)] * 8
    finally:
        for c in clients:
            c.close()
        d.stop()


def test_bad_root_at_start_up_is_one_line_and_exit_2(tmp_path, capsys):
    (tmp_path / "maps").mkdir()
    (tmp_path / "recorded_trackfiles" / "S").mkdir(parents=True)
    (tmp_path / "recorded_trackfiles" / "S" / "vehicle_tracks_000.csv").write_text("x\n")
    (tmp_path / "maps" / "S.osm_xy").write_text("<osm_xy><node id='1' x='1' y='1'/>")
    assert main(["serve", "--data", str(tmp_path), "--port", "0"]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "S.osm_xy, line 1: broken XML" in lines[0], err
    assert main(["serve", "--data", str(tmp_path / "nope"), "--port", "0"]) == 2


def test_bad_recording_in_the_background_is_skipped_and_notified(tmp_path, monkeypatch):
    """Two recordings; one has a NaN: the index holds the other, every browser is told."""
    from test_hostile_cases import VEH, build_base, set_cell

    from cobev_app.model import index as idx
    from cobev_app.model.catalog import Catalog

    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    root = build_base(tmp_path / "root")
    good = root / VEH
    bad = good.with_name("vehicle_tracks_001.csv")
    bad.write_text(good.read_text())
    (good.parent / "pedestrian_tracks_000.csv").unlink()
    set_cell(str(bad.relative_to(root)), "x", "NaN")(root)
    d = Dashboard(Catalog([root], quick_windows=1), port=free_port(), settings=TEST_SETTINGS)
    c = None
    try:
        c = HeadlessClient(d.port)
        d.index_thread.join(timeout=300)
        rows = d.catalog.snapshot()
        assert rows and {e.recording for e in rows} == {"000"}
        assert [t for t, _ in d.notices] == ["Skipped recording DR_DEU_Roundabout_OF/001"]
        assert "vehicle_tracks_001.csv, line" in d.notices[0][1] and "column 'x'" in d.notices[0][1]
        msg = c.wait_for(lambda r: r.type == "NotificationShowMessage", since=0.0, timeout_s=30)
        assert msg is not None
        late = HeadlessClient(d.port)  # a browser that connects later is told too
        late.wait_for(lambda r: r.type == "NotificationShowMessage", since=0.0, timeout_s=30)
        late.close()
        cached = idx.skipped_recordings(root, d.catalog)
        assert [r for r, _ in cached] == ["DR_DEU_Roundabout_OF/001"]
    finally:
        if c is not None:
            c.close()
        d.stop()


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise AssertionError("no VmRSS in /proc/self/status")


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
def test_release_memory_hands_the_freed_heap_back():
    """What a closed session leaves: a heap of freed blocks pinned by a few live ones, which
    glibc keeps (RSS stays up) until ``release_memory`` trims it."""
    from cobev_app.server import release_memory

    blocks = [bytes(4000) + k.to_bytes(4, "little") for k in range(60_000)]  # ~240 MB
    pinned = blocks[::64]  # one live block every 256 KB: free() alone cannot shrink the heap
    del blocks
    gc.collect()
    before = _rss_mb()
    assert release_memory() is True
    after = _rss_mb()
    assert before - after > 120, (before, after)
    assert len(pinned) == 938


def test_start_up_prints_only_the_url_that_opens_the_page(tmp_path, capsys, make_recording):
    """One line, with the token: viser's own banner (the URL without the token, which only
    gets a 403) was printed first."""
    from test_mining import _tiny_root

    from cobev_app.server import serve

    root = _tiny_root(tmp_path / "root", make_recording)
    capsys.readouterr()
    dash = serve([root], port=free_port(), block=False, table_scenarios=0)
    try:
        out = capsys.readouterr().out
        lines = [ln for ln in out.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("cobev dashboard on http://127.0.0.1:"), out
        assert f":{dash.port}/?token=" in lines[0] and "viser" not in out
    finally:
        dash.stop()
