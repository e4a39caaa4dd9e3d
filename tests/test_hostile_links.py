"""Links, client values and the door (issue 26): nothing a link or a client sends sticks the
page, poisons the session or widens the dashboard.

Browser-free: crafted ``?view=`` links decoded (and served through a client that answers the
page's localStorage as a browser would), crafted widget values sent over viser's websocket, a
DNS-rebinding ``Host`` with a valid token, an oversized ``histogram.png``, and Ctrl-C on
``cobev evaluate --workers 2`` in a real subprocess. One real-browser test: a bad link in the
address bar gives a notification and an opened scenario (never "loading..."), and the token
leaves the address bar.
"""

from __future__ import annotations

import base64
import json
import logging
import math
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
import zlib
from pathlib import Path

import numpy as np
import pytest
import viser
from conftest import TOKEN
from test_app_progressive import wait_until
from test_app_scene import FRAME0, OX, OY, SCENE, TEST_SETTINGS, ego_entry, free_port, road_catalog
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from cobev_app.controller import ClientApp
from cobev_app.model import link as link_mod
from cobev_app.model.catalog import Catalog
from cobev_app.model.link import LinkState, decode_link, encode_link
from cobev_app.server import Dashboard
from cobev_app.testing import headless
from cobev_app.testing.headless import HeadlessClient

PROTOCOL = [f"viser-v{viser.__version__}"]

# ---------------------------------------------------------------------------------- helpers


def _doc(**changes) -> dict:
    """A well-formed link document of ego 1 at frame0 40 of the road scene, changed."""
    doc = {"v": 1, "sc": [SCENE, "000", FRAME0, "1"], "t": 0,
           "m": ["uncertainty", "more_concerned", "min"], "c": [], "p": []}
    doc.update(changes)
    return doc


def _occluder(tid: str = "A1", **kw) -> list:
    """A placed occluder row 8 m ahead of the ego, over the scenario window (40 frames)."""
    row = {"kind": "occluder", "tid": tid, "origin": "manual", "f0": FRAME0 - 29,
           "size": [10.0, 2.5],
           "flat": [int((OX + 8.0) * 100), int((OY + 2.75) * 100), 0] * 40}
    row.update(kw)
    return [row["kind"], row["tid"], row["origin"], row["f0"], row["size"], row["flat"]]


def _text(doc) -> str:
    raw = zlib.compress(json.dumps(doc, separators=(",", ":")).encode(), 9)
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


NAN3 = [float("nan"), 0, 0] * 40

CRAFTED = {
    "frame0 a list": (_doc(sc=[SCENE, "000", [1022], "1"]), "frame0"),
    "frame0 Infinity": (_doc(sc=[SCENE, "000", math.inf, "1"]), "frame0"),
    "frame0 1e20": (_doc(sc=[SCENE, "000", 1e20, "1"]), "frame0"),
    "placed frame 1e20": (_doc(p=[_occluder(f0=1e20)]), "first frame"),
    "placed frame 10**20": (_doc(p=[_occluder(f0=10**20)]), "first frame"),
    "time 10**20": (_doc(t=10**20), "time"),
    "unknown mode": (_doc(m=["evil", "more_concerned", "min"]), "unknown mode"),
    "unknown rule": (_doc(m=["naive", "evil", "min"]), "unknown selection"),
    "ego its own communicator": (_doc(c=["1"]), "own supporter"),
    "communicator twice": (_doc(c=["3", "3"]), "twice"),
    "duplicate placed id": (_doc(p=[_occluder("A1"), _occluder("A1")]), "A1 named twice"),
    "placed with the ego's id": (_doc(p=[_occluder("1")]), "ego's id"),
    "placed id markup": (_doc(p=[_occluder("<b>x</b>")]), "holds characters other than"),
    "size NaN": (_doc(p=[_occluder(size=[math.nan, 2.5])]), "size"),
    "size 1e308": (_doc(p=[_occluder(size=[1e308, 2.5])]), "size"),
    "pose NaN": (_doc(p=[_occluder(flat=NAN3)]), "poses"),
    "pose 1e308": (_doc(p=[_occluder(flat=[1e308, 0, 0] * 40)]), "poses"),
    "version true": (_doc(v=True), "version"),
}


def test_crafted_links_are_refused_naming_the_field():
    """Old code: TypeError / OverflowError past decode_link's ValueError (so the following
    thread died), or no error at all (NaN, 1e308, unknown names, duplicate ids let through)."""
    for case, (doc, word) in CRAFTED.items():
        with pytest.raises(ValueError, match=word):
            decode_link(_text(doc))
        assert case  # named in the failure report by pytest's locals


def test_oversized_and_inflating_links_are_refused_with_the_stated_bound():
    big = "A" * (link_mod.MAX_LINK_CHARS + 1)
    with pytest.raises(ValueError, match=f"over the {link_mod.MAX_LINK_CHARS}"):
        decode_link(big)
    bomb = base64.urlsafe_b64encode(zlib.compress(b" " * (4 << 20), 9)).decode()
    assert len(bomb) < link_mod.MAX_LINK_CHARS
    with pytest.raises(ValueError, match="inflates past"):
        decode_link(bomb)


def test_the_dashboards_own_links_decode_to_what_they_encode(client_app):
    _, app = client_app
    app.on_add_occluder()
    app.on_add_pedestrian()
    app.on_mode("naive")
    app.on_time(3)
    state = app.address.link_state()
    back = decode_link(encode_link(state))
    assert (back.scene, back.recording, back.frame0, back.ego_id, back.t, back.mode) == (
        state.scene, state.recording, state.frame0, state.ego_id, 3, "naive")
    assert back.comm_ids == state.comm_ids
    assert [p.track_id for p in back.placed] == [p.track_id for p in state.placed]
    for a, b in zip(back.placed, state.placed, strict=True):
        np.testing.assert_allclose(a.poses, b.poses, atol=0.01)
    assert app.errors == []


# ---------------------------------------------------------------- through the served page

NOTES: list[tuple[float, str, str]] = []  # (arrival, title, body) of every notification


@pytest.fixture(autouse=True)
def _record_notifications(monkeypatch):
    real = headless.decode_bundle

    def recording(data):
        out = real(data)
        now = time.perf_counter()
        for m in out:
            if m.get("type") == "NotificationShowMessage":
                props = m.get("props") or {}
                NOTES.append((now, str(props.get("title")), str(props.get("body"))))
        return out

    monkeypatch.setattr(headless, "decode_bundle", recording)


def notes_since(t: float, timeout_s: float = 10.0, title: str | None = None) -> list:
    def got():
        return [n for n in NOTES if n[0] >= t and (title is None or n[1] == title)]

    wait_until(lambda: got(), timeout_s, f"a notification {title or ''}")
    return got()


class LinkClient(HeadlessClient):
    """A client whose page URL holds ``query`` (answered from localStorage as a browser does)."""

    def __init__(self, port: int, query: str) -> None:
        self.query = query
        super().__init__(port)

    def _answer_storage(self, m: dict) -> None:
        import msgspec

        self.ws.send(msgspec.msgpack.encode({
            "type": "LocalStorageGetItemResponseMessage", "value": self.query, "error": None,
            "request_uuid": m.get("request_uuid", "")}))


@pytest.fixture(scope="module")
def dash():
    d = Dashboard(road_catalog(), port=free_port(), settings=TEST_SETTINGS)
    d.catalog.entries()
    yield d
    d.stop()


def _open_with(dash, query: str):
    known = set(dash.apps)
    t = time.perf_counter()
    c = LinkClient(dash.port, query)
    return c, dash.wait_for_new_app(known, timeout_s=30), t


def test_a_valid_link_restores_its_view(dash):
    entry = ego_entry(dash.catalog)
    link = LinkState(SCENE, "000", FRAME0, "1", 3, "naive", "argmax", "min",
                     tuple(entry.comm_ids[:1]), ())
    c, app, _ = _open_with(dash, "?view=" + encode_link(link))
    try:
        wait_until(lambda: app.session.state.mode == "naive", 15, "the link's mode")
        assert app.session.t == 3 and app.session.state.selection == "argmax"
        assert app.errors == []
    finally:
        c.close()


@pytest.mark.parametrize("doc, title, word", [
    (_doc(sc=[SCENE, "000", [1022], "1"]), "Link not restored", "frame0"),  # thread died
    (_doc(sc=[SCENE, "000", 1e20, "1"]), "Link not restored", "frame0"),
    (_doc(c=["99"]), "Link not restored", "99 not in the scenario"),  # dropped silently
    (_doc(c=["1"]), "Link not restored", "own supporter"),
    (_doc(m=["evil", "more_concerned", "min"]), "Link not restored", "unknown mode"),
    (_doc(p=[_occluder("3")]), "Link not restored", "3 is already a track"),
    (_doc(p=[_occluder(flat=[int(OX * 100) + 10**8, 0, 0] * 40)]), "Link not restored",
     "m from the ego"),
    (_doc(p=[_occluder(flat=NAN3)]), "Link not restored", "poses"),
], ids=["frame0-list", "frame0-1e20", "unknown-comm", "ego-comm", "unknown-mode", "placed-id",
        "placed-far", "placed-nan"])
def test_a_crafted_link_opens_a_scenario_and_says_what_was_refused(dash, doc, title, word):
    """Old code: the page stayed "loading..." (the following thread died: no scenario ever
    opened) or the link was dropped without a word."""
    c, app, t = _open_with(dash, "?view=" + _text(doc))
    try:
        bodies = [b for _, _, b in notes_since(t, title=title)]
        assert any(word in b for b in bodies), bodies
        assert app.session.entry is not None  # a scenario is open: not "loading..."
        assert all(np.isfinite(p.poses).all() for p in app.session.state.placed)
        app.on_add_occluder()
        assert app.on_undo() is None and app.errors == []  # the session works, Undo included
        assert app.session.state.placed == ()
    finally:
        c.close()


def test_a_link_over_the_bound_gets_the_page_and_a_notification(dash):
    """Old code: a request line over websockets' 8 KiB gave an empty response."""
    view = "A" * (link_mod.MAX_LINK_CHARS + 100)
    with urllib.request.urlopen(f"http://127.0.0.1:{dash.port}/?view={view}", timeout=10) as r:
        assert r.status == 200 and b"<html" in r.read(4096).lower()
    c, app, t = _open_with(dash, "?view=" + view)
    try:
        bodies = [b for _, _, b in notes_since(t, title="Link not restored")]
        assert any(f"over the {link_mod.MAX_LINK_CHARS}" in b for b in bodies), bodies
    finally:
        c.close()


def test_a_view_too_large_for_a_link_leaves_no_view_and_says_so(client_app, monkeypatch):
    _, app = client_app
    sent, told = [], []
    monkeypatch.setattr(app.address, "run_js", sent.append)
    monkeypatch.setattr(app.address, "notify", lambda title, body, color=None: told.append(title))
    app.address.sync_url()
    assert 'q.set("view"' in sent[-1] and "q.delete('token')" in sent[-1]
    monkeypatch.setattr(link_mod, "MAX_LINK_CHARS", 20)
    app.address.sync_url()
    assert 'q.delete("view")' in sent[-1] and told == ["View too large for a link"]


def test_a_failing_link_step_never_kills_the_following_thread(dash, monkeypatch):
    """Old code: an exception in apply_link ended ``_follow_index`` with no word."""
    def broken(self, link):
        raise KeyError("boom")

    monkeypatch.setattr(ClientApp, "apply_link", broken)
    link = LinkState(SCENE, "000", FRAME0, "1", 0, "ego", "more_concerned", "min", (), ())
    c, app, t = _open_with(dash, "?view=" + encode_link(link))
    try:
        bodies = [b for _, _, b in notes_since(t, title="Link not restored")]
        assert any("boom" in b for b in bodies)
        assert app.session.entry is not None
    finally:
        c.close()


# ------------------------------------------------------------------------ client values


def _pose(app):
    return app.session.state.placed[0].pose_at(FRAME0).copy()


def test_nan_and_far_poses_from_a_client_are_refused_and_undo_still_works(client_app):
    """Old code: NaN entered the session (every later action failed, Undo included); the
    number box's 1308 for 1e308 was applied."""
    c, app = client_app
    app.on_add_occluder()
    c.wait_for(lambda r: r.label == "x (m)", since=0.0)
    before = _pose(app)
    for label, value in (("x (m)", float("nan")), ("y (m)", float("inf")),
                         ("x (m)", 1308.0), ("yaw (deg)", 1308.0), ("x (m)", None),
                         ("x (m)", "1e308")):
        t = c.set_gui(label, value)
        notes_since(t)
        time.sleep(0.1)
        assert np.array_equal(_pose(app), before), (label, value)
    assert all("m from the ego" in e for e in app.errors)  # 1308: refused, by the callback
    app.errors.clear()
    for move in (app.on_move_placed, app.on_drag_placed):
        move(0, math.nan, before[1], 0.0)
        move(0, before[0], before[1], math.inf)
        move(0, before[0] + 1e308, before[1], 0.0)
    assert np.array_equal(_pose(app), before)
    assert len(app.errors) == 6 and all(("finite" in e or "m from the ego" in e)
                                        for e in app.errors), app.errors
    app.errors.clear()
    t = c.set_gui("x (m)", float(before[0] + 2.0))  # a good value still moves it
    wait_until(lambda: _pose(app)[0] == pytest.approx(before[0] + 2.0), 10, "the move")
    app.on_undo()
    assert np.array_equal(_pose(app), before)
    app.on_undo()
    assert app.session.state.placed == () and app.errors == []
    app.on_time(1)
    assert app.session.t == 1 and app.errors == []


#: (widget, value a crafted client sends) of every refused kind.
WRONG_VALUES = [
    ("Fusion mode", "evil"), ("Fusion mode", 5), ("Fusion mode", None),
    ("Time t (frames)", "abc"), ("Time t (frames)", None), ("Time t (frames)", 1e308),
    ("Time t (frames)", float("nan")), ("Supporters switched on", "x"),
    ("Seed", None), ("Seed", float("nan")), ("Playback speed", "evil"),
    ("Selection rule", 7), ("Play (P)", "yes"),
]


def test_client_values_of_the_wrong_kind_are_refused_with_a_notification(client_app, caplog):
    """Old code: a KeyError in a panels.py lambda, or a ValueError / TypeError in viser's own
    conversion; the user learned nothing."""
    c, app = client_app
    caplog.set_level(logging.WARNING)
    for label, value in WRONG_VALUES:
        c.wait_for(lambda r, label=label: r.label == label, since=0.0)
        state, t0 = app.session.state, app.session.t
        t = c.set_gui(label, value)
        bodies = [b for _, title, b in notes_since(t, title="Value refused")]
        assert any(b.startswith(label) for b in bodies), (label, value, bodies)
        assert app.session.state == state and app.session.t == t0, (label, value)
    assert not [r for r in caplog.records if r.exc_info], "a traceback was logged"
    assert app.errors == []
    t = c.set_gui("Fusion mode", "naive (ego + all)")  # a right value still works
    wait_until(lambda: app.session.state.mode == "naive", 10, "the mode")


def test_out_of_range_whole_numbers_from_a_caller_are_refused(client_app):
    _, app = client_app
    t0 = app.session.t
    for bad in (1e308, math.nan, 99, "3", None, 2.5):
        app.on_time(bad)
    assert app.session.t == t0 and len(app.errors) == 6
    assert app.on_generate_adversarial(-1) is None and "seed" in app.errors[-1]


# ----------------------------------------------------------------------------- the door


def _rebound_ws(port: int, host: str, path: str = "/", **headers):
    sock = socket.create_connection(("127.0.0.1", port))
    return connect(f"ws://{host}:{port}{path}", sock=sock, subprotocols=PROTOCOL,
                   open_timeout=10, additional_headers=headers or None)


def _get(port: int, host_header: str, path: str = "/", cookie: str | None = None):
    req = urllib.request.Request(f"http://127.0.0.1:{port}{path}", headers={"Host": host_header})
    if cookie:
        req.add_header("Cookie", cookie)
    try:
        with urllib.request.urlopen(req, timeout=10) as resp:
            return resp.status
    except urllib.error.HTTPError as exc:
        return exc.code


def test_a_rebinding_host_is_refused_even_with_a_valid_token(guarded):
    """Old code: with the token (query or cookie) any Host was served."""
    port = guarded.port
    cookie = f"cobev-token-{port}={TOKEN}"
    evil = f"evil.example:{port}"
    assert _get(port, evil, f"/?token={TOKEN}") == 421
    assert _get(port, evil, "/", cookie=cookie) == 421
    assert _get(port, f"127.0.0.1:{port + 1}", f"/?token={TOKEN}") == 421
    assert _get(port, f"localhost:{port}", f"/?token={TOKEN}") == 200
    assert _get(port, f"127.0.0.1:{port}", "/", cookie=cookie) == 200
    for path, headers in ((f"/?token={TOKEN}", {"Origin": f"http://{evil}"}),
                          ("/", {"Origin": f"http://{evil}", "Cookie": cookie})):
        with pytest.raises(InvalidStatus) as exc:
            _rebound_ws(port, "evil.example", path, **headers)
        assert exc.value.response.status_code == 421
        assert "is not this machine" in guarded.door.refused[-1][0]
    before = guarded.door.accepted
    _rebound_ws(port, "localhost", f"/?token={TOKEN}", Origin=f"http://localhost:{port}").close()
    assert guarded.door.accepted == before + 1


def test_a_wildcard_bind_takes_ip_addresses_and_its_own_name_only():
    from cobev_app.server import Door

    door = Door(TOKEN, "0.0.0.0")
    assert door.host_ok("192.168.1.7:8080", 8080) and door.host_ok("[::1]:8080", 8080)
    assert door.host_ok(f"{socket.gethostname()}:8080", 8080)
    assert not door.host_ok("evil.example:8080", 8080)
    assert not door.host_ok("192.168.1.7:8081", 8080)
    named = Door(TOKEN, "dash.lab.example")
    assert named.host_ok("dash.lab.example:80", 80) and named.host_ok("dash.lab.example", 80)
    assert not named.host_ok("evil.example:80", 80)


# --------------------------------------------------------------------- results files


def _png_header(w: int, h: int) -> bytes:
    ihdr = w.to_bytes(4, "big") + h.to_bytes(4, "big") + bytes([8, 2, 0, 0, 0])
    chunk = b"IHDR" + ihdr
    return (b"\x89PNG\r\n\x1a\n" + len(ihdr).to_bytes(4, "big") + chunk
            + zlib.crc32(chunk).to_bytes(4, "big"))


def _results_catalog(tmp_path: Path) -> Catalog:
    cat = road_catalog()
    return Catalog(cat.sources, results=[tmp_path])


def test_a_huge_png_is_refused_from_its_header_without_decoding(tmp_path, monkeypatch, caplog):
    """Old code: cv2.imread decoded a 20000 x 20000 histogram.png (1.2 GB per page)."""
    import cv2

    from cobev_app.render import figures

    (tmp_path / "histogram.png").write_bytes(_png_header(20000, 20000) + b"\0" * 4096)
    cat = _results_catalog(tmp_path)
    decoded = []
    for name in ("imread", "imdecode"):
        real = getattr(cv2, name)
        monkeypatch.setattr(cv2, name, lambda *a, _r=real, _n=name, **k: decoded.append(_n)
                            or _r(*a, **k))
    caplog.set_level(logging.WARNING, logger="cobev.app")
    assert cat.output_file("histogram.png") is None
    assert figures.figure4_image(cat) is None  # the index is not built: nothing to show yet
    assert decoded == []
    refused = [r for r in caplog.records if getattr(r, "cobev_refused", None)]
    assert refused and "20000 x 20000" in refused[0].cobev_refused[2]
    assert refused[0].cobev_refused[0] == id(cat)
    # A figure within the bounds is shown.
    ok = np.zeros((60, 80, 3), np.uint8)
    ok[:, :, 2] = 255
    assert cv2.imwrite(str(tmp_path / "histogram.png"), ok)
    img = figures.figure4_image(cat)
    assert img.shape == (60, 80, 3) and img[0, 0].tolist() == [255, 0, 0]


def test_an_oversized_table_is_refused_and_the_browsers_told(tmp_path):
    from cobev_app.model.catalog import OUTPUT_MAX_BYTES

    (tmp_path / "table.md").write_text("| a |\n" * (OUTPUT_MAX_BYTES[".md"] // 6 + 10))
    d = Dashboard(_results_catalog(tmp_path), port=free_port(), settings=TEST_SETTINGS,
                  build_gui=False)
    try:
        assert d.catalog.output_file("table.md") is None
        d.catalog.output_file("table.md")  # told once
        assert [t for t, _ in d.notices if t == "table.md not shown"] == ["table.md not shown"]
        assert "over the" in dict(d.notices)["table.md not shown"]
    finally:
        d.stop()


# --------------------------------------------------------------------------- Ctrl-C


def _children(pid: int) -> list[int]:
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if int((p / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(p.name))
            except (OSError, IndexError, ValueError):
                pass
    return out


def _default_sigint() -> None:
    """The child starts with Python's Ctrl-C even when this process ignores SIGINT (an earlier
    test that started Ray leaves it so, and a child would inherit that)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_with_workers_ends_quietly_with_130(tmp_path):
    """Old code: every worker printed a KeyboardInterrupt traceback."""
    out = tmp_path / "ev"
    cmd = [sys.executable, "-m", "cobev.cli.main", "evaluate", "--workers", "2",
           "--forecaster", "cv", "--scene", "SYN_Merge", "--out", str(out)]  # one job: a
    # worker busy in it, the other idle (each printed its own traceback before)
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, env={**os.environ, "PYTHONWARNINGS": "ignore"},
                         preexec_fn=_default_sigint)
    try:
        t0 = time.monotonic()
        while len(_children(p.pid)) < 2 and time.monotonic() - t0 < 30 and p.poll() is None:
            time.sleep(0.1)
        assert p.poll() is None, p.communicate()
        time.sleep(1.5)  # the busy worker is inside its job
        os.killpg(p.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole group
        t1 = time.monotonic()
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert "interrupted" in err and "rerun the same command" in err
    assert time.monotonic() - t1 < 10
    assert not [q for q in out.glob("*") if not q.name.startswith(".")]


# ------------------------------------------------------------------- real browser


@pytest.mark.browser
def test_a_bad_link_in_a_real_page_says_so_opens_a_scenario_and_the_token_leaves(tmp_path):
    """Old code: the page stayed "loading..." with no word (the link's frame0 a list), and the
    address bar kept ``?token=`` in the link a user copies."""
    if not Path(headless.CHROMIUM).exists():
        pytest.skip(f"{headless.CHROMIUM} not installed")
    sync_api = pytest.importorskip("playwright.sync_api")
    d = Dashboard(road_catalog(), port=free_port(), settings=TEST_SETTINGS, token=TOKEN)
    try:
        d.catalog.entries()
        bad = _text(_doc(sc=[SCENE, "000", [1022], "1"]))
        with sync_api.sync_playwright() as p:
            browser, page = headless.launch_chromium(p, 1200, 800)
            page.goto(f"http://127.0.0.1:{d.port}/?token={TOKEN}&view={bad}")
            page.wait_for_function(
                "() => document.body.innerText.includes('Link not restored')", timeout=60_000)
            assert "frame0" in page.inner_text("body")
            page.wait_for_function(  # a scenario opened: its link replaced the bad one
                "() => location.search.includes('view=') && !location.search.includes("
                f"{json.dumps(bad)})", timeout=60_000)
            assert "token" not in page.evaluate("() => location.href")
            assert "loading..." not in page.inner_text("body")
            page.screenshot(path=os.environ.get("COBEV_SHOT", str(tmp_path / "bad-link.png")))
            page.reload()  # the cookie, not the address, carries the key now
            page.wait_for_function(
                "() => !document.body.innerText.includes('Connecting...')", timeout=60_000)
            assert "token needed" not in page.content()
            browser.close()
    finally:
        d.stop()
