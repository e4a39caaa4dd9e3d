"""What the dashboard adds to viser's page: a script, first in ``<head>``, for software WebGL.

Without a GPU the browser renders WebGL on the CPU (Chromium's SwiftShader, Mesa's llvmpipe).
There, two costs of viser's stock canvas dominate a frame and neither is reachable from Python
(measured in ``benchmarks/bench_browser.py`` and diagnostic pages, Chromium 150, 1400 x 900):

- **Multisampling.** viser's canvas asks for an antialiased context (react-three-fiber's
  default); resolving the samples made a frame of the opening scene 217 instead of 133 ms.
- **The background quad.** viser draws a full-screen quad every frame for its background image;
  without one (``enabled`` false) its fragment shader discards every fragment, so it changes no
  pixel and no depth, yet shades the whole canvas: 133 instead of 92 ms a frame (after the
  multisampling was gone, in the next A/B run).

:data:`SOFTWARE_GL_JS` wraps ``HTMLCanvasElement.getContext``. At the first WebGL context it
asks the renderer's name (``WEBGL_debug_renderer_info``, on a throwaway context); when that is a
software rasteriser, every WebGL context of the page is created without multisampling, and the
background quad's draw calls are skipped while its ``enabled`` uniform is false (it is then
pixel-for-pixel a no-op; the program is recognised by its shader source, and with any other
source nothing is skipped). On a hardware renderer the script changes nothing. ``?gl=stock`` in
the page URL turns it off (e.g. for antialiased screenshots); ``window.__cobevGL`` says what it
found and did (``renderer``, ``software``, ``active``, ``skipped`` draws; ``skip`` false stops
skipping, for a test that compares pixels).

This does not fork viser's front end: the page is viser's own ``index.html`` as served, with
one ``<script>`` inserted (:func:`inject`), by the dashboard's request hook in
:mod:`cobev_app.server`.
"""

from __future__ import annotations

import gzip
import logging

log = logging.getLogger("cobev.app")

SOFTWARE_GL_JS = r"""
(() => {
  // skip: the background quad's draws are skipped (a test turns it off to compare pixels).
  const GL = window.__cobevGL =
    { renderer: null, software: null, active: false, skip: true, skipped: 0 };
  if (/(^|[?&])gl=stock(&|$)/.test(window.location.search.slice(1))) return;
  const getContext = HTMLCanvasElement.prototype.getContext;
  const SOFTWARE = /swiftshader|llvmpipe|softpipe|software|basic render/i;
  const detect = () => {
    try {
      const c = document.createElement("canvas");
      const g = getContext.call(c, "webgl2") || getContext.call(c, "webgl");
      if (!g) return false;
      const info = g.getExtension("WEBGL_debug_renderer_info");
      GL.renderer = String(g.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : g.RENDERER));
      const lose = g.getExtension("WEBGL_lose_context");
      if (lose) lose.loseContext();
      return SOFTWARE.test(GL.renderer);
    } catch (e) {
      return false;
    }
  };
  // viser's background quad: its fragment shader (App.tsx, BackgroundImage) discards every
  // fragment while the bool uniform `enabled` is false. Its draws are skipped then.
  const BACKGROUND = [/uniform\s+bool\s+enabled\s*;/, /readDepth\s*\(\s*sampler2D\s+depthMap/,
                      /if\s*\(\s*!\s*enabled\s*\)\s*\{\s*discard\s*;/];
  const skipBackground = (gl) => {
    const shaders = new WeakSet(), programs = new WeakMap(), enabled = new WeakMap();
    let current = null;
    const wrap = (name, f) => {
      const orig = gl[name];
      if (orig) gl[name] = function () { return f(orig, arguments); };
    };
    wrap("shaderSource", (orig, a) => {
      if (BACKGROUND.every((re) => re.test(a[1]))) shaders.add(a[0]);
      return orig.apply(gl, a);
    });
    wrap("attachShader", (orig, a) => {
      if (shaders.has(a[1])) programs.set(a[0], { enabled: false });
      return orig.apply(gl, a);
    });
    wrap("getUniformLocation", (orig, a) => {
      const loc = orig.apply(gl, a);
      const st = programs.get(a[0]);
      if (st && loc && a[1] === "enabled") enabled.set(loc, st);
      return loc;
    });
    wrap("uniform1i", (orig, a) => {
      const st = a[0] && enabled.get(a[0]);
      if (st) st.enabled = !!a[1];
      return orig.apply(gl, a);
    });
    wrap("useProgram", (orig, a) => {
      current = (a[0] && programs.get(a[0])) || null;
      return orig.apply(gl, a);
    });
    for (const d of ["drawArrays", "drawElements", "drawArraysInstanced",
                     "drawElementsInstanced", "drawRangeElements"]) {
      wrap(d, (orig, a) => {
        if (GL.skip && current && !current.enabled) { GL.skipped++; return undefined; }
        return orig.apply(gl, a);
      });
    }
  };
  HTMLCanvasElement.prototype.getContext = function (type, attrs) {
    if (type !== "webgl2" && type !== "webgl") return getContext.call(this, type, attrs);
    if (GL.software === null) GL.software = detect();
    if (!GL.software) return getContext.call(this, type, attrs);
    const gl = getContext.call(this, type, Object.assign({}, attrs || {}, { antialias: false }));
    if (gl && !gl.__cobevSoftwareGL) {
      gl.__cobevSoftwareGL = true;
      skipBackground(gl);
      GL.active = true;
    }
    return gl;
  };
})();
"""

#: The dashboard's one stylesheet rule: the "full size" window (a viser modal, Mantine's 440 px
#: by default, and viser's ``add_modal`` takes no size) is as wide as the screen allows when it
#: holds a table (Table 1 and Figure 4); viser's other modals keep their size.
PAGE_CSS = (".mantine-Modal-content:has(table) "
            "{ flex: 0 0 min(1200px, 94vw) !important; max-width: 94vw !important; }")

_TAG = (b"<script>" + SOFTWARE_GL_JS.encode() + b"</script><style>" + PAGE_CSS.encode()
        + b"</style>")


def inject(html: bytes) -> bytes:
    """``html`` with :data:`SOFTWARE_GL_JS` (then :data:`PAGE_CSS`) first in its ``<head>``.

    Raises:
        ValueError: the page has no ``<head>`` tag (not viser's page).
    """
    at = html.lower().find(b"<head")
    end = html.find(b">", at) if at >= 0 else -1
    if end < 0:
        raise ValueError("the page has no <head> tag")
    return html[: end + 1] + _TAG + html[end + 1:]


#: viser's page body (it serves the same bytes object each time) -> the injected body.
_CACHE: dict[bytes, bytes] = {}


def _is_page(request, response) -> bool:
    path = request.path.partition("?")[0]
    return (path in ("/", "/index.html") and response.status_code == 200
            and response.headers.get("Content-Type", "").startswith("text/html"))


def page_response(request, response):
    """viser's response to ``request`` with :func:`inject` applied when it is the page itself
    (``/`` or ``/index.html``, 200, HTML; gzip kept as it came); any other response unchanged.

    A page that cannot be injected (no ``<head>``, a body that is not gzip as declared) is
    served as viser made it, with a warning in the log: the dashboard still works, at stock
    speed.
    """
    if response is None or not _is_page(request, response):
        return response
    zipped = response.headers.get("Content-Encoding", "") == "gzip"
    key = bytes(response.body)
    body = _CACHE.get(key)
    if body is None:
        try:
            html = gzip.decompress(response.body) if zipped else bytes(response.body)
            page = inject(html)
        except (ValueError, OSError, EOFError) as exc:
            log.warning("viser's page served without the software-WebGL script: %s", exc)
            return response
        body = gzip.compress(page, mtime=0) if zipped else page
        _CACHE[key] = body
    headers = response.headers.copy()
    del headers["Content-Length"]  # websockets' Headers is a multi-dict: replace, not add
    headers["Content-Length"] = str(len(body))
    return type(response)(response.status_code, response.reason_phrase, headers, body)
