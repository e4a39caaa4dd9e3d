"""viser's page as the dashboard serves it: one script inserted first in ``<head>``
(:mod:`cobev_app.gui.page`), everything else byte for byte viser's ``index.html``, gzip or not.
What the script does in a real browser is checked in ``test_browser.py``."""

from __future__ import annotations

import gzip
import urllib.error
import urllib.request
from pathlib import Path

import pytest
import viser
from test_app_scene import TEST_SETTINGS, free_port, road_catalog
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from cobev_app.gui import page as pg
from cobev_app.server import Dashboard

VISER_PAGE = Path(viser.__file__).parent / "client" / "build" / "index.html"
TAG = (b"<script>" + pg.SOFTWARE_GL_JS.encode() + b"</script><style>" + pg.PAGE_CSS.encode()
       + b"</style>")


def test_inject_puts_the_script_first_in_head():
    html = b'<!doctype html>\n<HTML><Head lang="en"><meta charset="utf-8"><script>x</script>'
    out = pg.inject(html)
    assert out == b'<!doctype html>\n<HTML><Head lang="en">' + TAG + b'<meta charset="utf-8"><script>x</script>'
    with pytest.raises(ValueError, match="no <head> tag"):
        pg.inject(b"<html><body>no head</body></html>")


def _response(body: bytes, **headers) -> Response:
    h = Headers(**{"Content-Type": "text/html; charset=utf-8", "Content-Length": str(len(body)),
                   **headers})
    return Response(200, "OK", h, body)


def test_page_response_injects_only_the_page_and_keeps_its_encoding():
    html = b"<html><head><title>t</title></head><body></body></html>"
    zipped = gzip.compress(html)
    for path in ("/", "/index.html", "/?fixedDpr=1&token=abc"):
        req = Request(path, Headers())
        out = pg.page_response(req, _response(html))
        assert out.body == pg.inject(html)
        assert out.headers.get_all("Content-Length") == [str(len(out.body))]
        out = pg.page_response(req, _response(zipped, **{"Content-Encoding": "gzip"}))
        assert gzip.decompress(out.body) == pg.inject(html)
        assert out.headers.get_all("Content-Length") == [str(len(out.body))]
        assert out.headers["Content-Encoding"] == "gzip"
    # Not the page: another path, another status, another type, no response at all.
    other = _response(html)
    assert pg.page_response(Request("/app.js", Headers()), other) is other
    missing = Response(404, "NOT FOUND", Headers(), b"NOT FOUND")
    assert pg.page_response(Request("/", Headers()), missing) is missing
    js = Response(200, "OK", Headers(**{"Content-Type": "application/javascript"}), b"x")
    assert pg.page_response(Request("/", Headers()), js) is js
    assert pg.page_response(Request("/", Headers()), None) is None
    # A page that cannot take the script is served as it came (stock speed, a log line).
    headless = _response(b"<html><body></body></html>")
    assert pg.page_response(Request("/", Headers()), headless) is headless
    broken = _response(b"not gzip", **{"Content-Encoding": "gzip"})
    assert pg.page_response(Request("/", Headers()), broken) is broken


def test_the_served_page_is_viser_page_with_the_script():
    dash = Dashboard(road_catalog(), port=free_port(), settings=TEST_SETTINGS, build_gui=False)
    try:
        base = f"http://127.0.0.1:{dash.port}/"
        stock = VISER_PAGE.read_bytes()
        for enc in ("identity", "gzip"):
            req = urllib.request.Request(base + "?fixedDpr=1", headers={"Accept-Encoding": enc})
            with urllib.request.urlopen(req, timeout=10) as resp:
                body = resp.read()
                assert int(resp.headers["Content-Length"]) == len(body)
                if enc == "gzip":
                    assert resp.headers["Content-Encoding"] == "gzip"
                    body = gzip.decompress(body)
            assert body.count(TAG) == 1
            assert body.replace(TAG, b"") == stock
            head = body.lower().index(b"<head")
            assert body.index(TAG) == body.index(b">", head) + 1
        with pytest.raises(urllib.error.HTTPError) as exc:
            urllib.request.urlopen(base + "missing.js", timeout=10)
        assert exc.value.code == 404
    finally:
        dash.stop()
