"""A browser stand-in for tests and benchmarks: a websocket client that speaks just enough of
viser's protocol to become a connected client. It reports a camera, decodes the metadata of every
message the server sends (type, scene node name, GUI uuid and label; binary buffers skipped), and
can send what a browser sends when a user edits a widget or drags a gizmo. No rendering.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import msgspec
import viser
import zstandard
from websockets.sync.client import connect


@dataclass(frozen=True)
class Received:
    """One message from the server: arrival time (``time.perf_counter``), type, node name or
    GUI uuid, owner stamp, the GUI label when it has one, and the text content a GUI element
    is created or updated with (markdown, HTML; "" for others)."""

    time: float
    type: str
    name: str
    owner: str
    label: str
    content: str = ""


def decode_bundle(data: bytes) -> list[dict]:
    """The message dicts of one websocket frame (viser's zstd + msgpack wire format)."""
    inner_len = int.from_bytes(data[0:8], "little")
    comp_len = int.from_bytes(data[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(
        data[16 : 16 + comp_len], max_output_size=inner_len
    )
    return list(msgspec.msgpack.decode(inner).get("messages", ()))


class HeadlessClient:
    """Connect to a viser server on ``127.0.0.1:port`` as one client.

    Attributes:
        messages: number of messages received so far.
        bytes: their total size.
    """

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        self.ws = connect(
            f"ws://{host}:{port}",
            subprotocols=[f"viser-v{viser.__version__}"],
            max_size=None,
            open_timeout=10,
        )
        self.messages = 0
        self.bytes = 0
        self.received: list[Received] = []
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()
        self.send_camera()

    def send_camera(self, position=(0.0, -0.01, 100.0), look_at=(0.0, 0.0, 0.0)) -> None:
        """Report a top-down camera (the server counts a client as connected after this)."""
        self.ws.send(
            msgspec.msgpack.encode(
                {
                    "type": "ViewerCameraMessage",
                    "wxyz": (1.0, 0.0, 0.0, 0.0),
                    "position": position,
                    "fov": 1.0,
                    "near": 0.01,
                    "far": 1000.0,
                    "image_height": 720,
                    "image_width": 1280,
                    "look_at": look_at,
                    "up_direction": (0.0, 1.0, 0.0),
                }
            )
        )

    def _drain(self) -> None:
        try:
            while True:
                msg = self.ws.recv()
                now = time.perf_counter()
                rows = []
                for m in decode_bundle(msg):
                    if m.get("type") == "LocalStorageGetItemRequestMessage":
                        self._answer_storage(m)
                    props = m.get("props") if isinstance(m.get("props"), dict) else {}
                    updates = m.get("updates") if isinstance(m.get("updates"), dict) else {}
                    content = next((d[k] for d in (props, updates) for k in ("content", "_markdown")
                                    if k in d), "")
                    rows.append(
                        Received(
                            now,
                            str(m.get("type", "")),
                            str(m.get("name") or m.get("uuid") or ""),
                            str(m.get("owner", "")),
                            str(props.get("label", "")),
                            content if isinstance(content, str) else "",
                        )
                    )
                with self._cond:
                    self.messages += 1
                    self.bytes += len(msg)
                    self.received += rows
                    del self.received[:-20000]
                    self._cond.notify_all()
        except Exception:  # noqa: BLE001 - the connection closed
            return

    def _answer_storage(self, m: dict) -> None:
        """What a browser with empty localStorage answers (the page URL has no link)."""
        reply = {
            "type": "LocalStorageGetItemResponseMessage",
            "value": None,
            "error": None,
            "request_uuid": m.get("request_uuid", ""),
        }
        self.ws.send(msgspec.msgpack.encode(reply))

    def wait_for(self, pred, since: float, timeout_s: float = 10.0) -> Received:
        """The first message received after ``since`` that satisfies ``pred``."""
        deadline = time.perf_counter() + timeout_s
        with self._cond:
            while True:
                for r in self.received:
                    if r.time >= since and pred(r):
                        return r
                left = deadline - time.perf_counter()
                if left <= 0:
                    raise TimeoutError("no matching message from the server")
                self._cond.wait(left)

    def node_received(self, name: str, since: float, timeout_s: float = 10.0) -> float:
        """Arrival time of the next message about scene node ``name`` after ``since``."""
        return self.wait_for(
            lambda r: r.name == name and "Gui" not in r.type, since, timeout_s
        ).time

    def gui_uuid(self, label: str) -> str:
        """uuid of the GUI element with ``label`` (the latest one created)."""
        with self._cond:
            for r in reversed(self.received):
                if r.label == label and r.type.startswith("Gui"):
                    return r.name
        raise KeyError(f"no GUI element labelled {label!r}")

    def set_gui(self, label: str, value) -> float:
        """Send what a browser sends when the user sets a widget's value; returns the send time."""
        msg = {
            "type": "GuiUpdateMessage",
            "uuid": self.gui_uuid(label),
            "updates": {"value": value},
        }
        t = time.perf_counter()
        self.ws.send(msgspec.msgpack.encode(msg))
        return t

    def drag(self, name: str, position, wxyz, owner: str) -> float:
        """Send a gizmo pose update (as during a drag); returns the send time."""
        msg = {
            "type": "TransformControlsUpdateMessage",
            "name": name,
            "wxyz": tuple(float(v) for v in wxyz),
            "position": tuple(float(v) for v in position),
            "owner": owner,
        }
        t = time.perf_counter()
        self.ws.send(msgspec.msgpack.encode(msg))
        return t

    def close(self) -> None:
        self.ws.close()
        self._thread.join(timeout=5)


# ---------------------------------------------------------------------- real browser probes
#: Debian chromium, headless with SwiftShader WebGL (DESIGN.md section 10; never
#: --disable-software-rasterizer: WebGL needs SwiftShader).
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--enable-unsafe-swiftshader",
)

#: Page instrumentation, installed before viser's own scripts (``page.add_init_script``):
#: the WebGL canvas keeps its drawing buffer (so it can be read back between frames) and counts
#: its draw calls, trusted input events are time-stamped, and ``__cobevArm`` watches the
#: animation frames for the first one whose pixels differ from a snapshot taken when armed (the
#: whole drawing buffer, read back only after a frame drew something).
PROBE_JS = r"""
(() => {
  // Every WebGL context keeps its drawing buffer (viser asks for it too) and counts its draw
  // calls: the watcher reads the canvas back only after something was drawn into it.
  const DRAWS = ["drawArrays", "drawElements", "drawArraysInstanced", "drawElementsInstanced",
                 "drawRangeElements", "clear"];
  const getContext = HTMLCanvasElement.prototype.getContext;
  HTMLCanvasElement.prototype.getContext = function (type, attrs) {
    if (type !== "webgl2" && type !== "webgl") return getContext.call(this, type, attrs);
    attrs = Object.assign({}, attrs || {}, { preserveDrawingBuffer: true });
    const gl = getContext.call(this, type, attrs);
    if (gl && gl.__cobevDraws === undefined) {
      gl.__cobevDraws = 0;
      for (const f of DRAWS) {
        const orig = gl[f];
        if (orig) gl[f] = function () { gl.__cobevDraws++; return orig.apply(gl, arguments); };
      }
      gl.__cobevLinks = 0;  // shader programs linked (a test: updates compile none)
      const link = gl.linkProgram;
      gl.linkProgram = function (p) { gl.__cobevLinks++; return link.call(gl, p); };
      this.__cobevGL = gl;
    }
    return gl;
  };
  window.__cobevInput = 0;
  for (const ev of ["pointerdown", "keydown", "pointermove"])
    window.addEventListener(ev, (e) => { if (e.isTrusted) window.__cobevInput = performance.now(); }, true);
  const sceneCanvas = () =>
    (window.__viserMutable && window.__viserMutable.canvas) ||
    [...document.querySelectorAll("canvas")].sort(
      (a, b) => b.clientWidth * b.clientHeight - a.clientWidth * a.clientHeight)[0];
  window.__cobevCanvas = sceneCanvas;
  // The whole drawing buffer, straight from the WebGL context (rows bottom-up), into st.bytes.
  // A 2D-canvas copy (drawImage + getImageData) cost the page's main thread 30-70 ms a frame on
  // software WebGL, and ran every animation frame whether or not anything was drawn: the probe
  // delayed the very frames it timed.
  const grab = (st) => {
    const gl = st.gl;
    const read = gl.getParameter(gl.READ_FRAMEBUFFER_BINDING);
    const pack = gl.getParameter(gl.PIXEL_PACK_BUFFER_BINDING);
    if (read !== null) gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);
    if (pack !== null) gl.bindBuffer(gl.PIXEL_PACK_BUFFER, null);
    gl.readPixels(0, 0, st.w, st.h, gl.RGBA, gl.UNSIGNED_BYTE, st.bytes);
    if (read !== null) gl.bindFramebuffer(gl.READ_FRAMEBUFFER, read);
    if (pack !== null) gl.bindBuffer(gl.PIXEL_PACK_BUFFER, pack);
    st.draws = gl.__cobevDraws;
    window.__cobevGrabs++;
    return new Uint32Array(st.bytes.buffer);
  };
  // mask: null, or [cx, cy, r] in CSS pixels: changes inside the disc are ignored. mask2 (or
  // null): a second, larger disc, watched in the same frames (__cobevChanged2); with sat, also
  // the first frame whose pixels changed outside mask2 *to* a saturated colour (max - min
  // channel >= sat, seen over the white page: the canvas is transparent), __cobevChanged3.
  // minPixels: changed pixels that count as a change, in CSS pixels at half resolution (the
  // unit of earlier releases of this probe; 4 device pixels each at a pixel ratio of 1).
  // Only the latest armed watcher runs: an earlier one (its snapshot stale) stops at its next
  // frame, so watchers never pile up nor report against an old snapshot.
  window.__cobevGen = 0;
  window.__cobevGrabs = 0;  // read-backs so far
  window.__cobevArm = (mask, minPixels, mask2, sat) => {
    const gen = ++window.__cobevGen;
    const src = sceneCanvas();
    const gl = src.__cobevGL;
    const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
    const scale = w / Math.max(1, src.clientWidth);  // device pixels per CSS pixel
    const st = { gl, w, h, bytes: new Uint8Array(w * h * 4), draws: 0 };
    const base = grab(st).slice();
    const least = Math.max(1, Math.round((minPixels || 20) * 4 * scale * scale));
    const m = mask ? mask.map((v) => v * scale) : null;
    const m2 = mask2 ? mask2.map((v) => v * scale) : null;
    const inside = (d, x, y) => d && (x - d[0]) ** 2 + (y - d[1]) ** 2 < d[2] ** 2;
    window.__cobevChanged = null;
    window.__cobevChanged2 = null;
    window.__cobevChanged3 = null;
    const vivid = (p) => {  // saturation of an RGBA pixel (little-endian uint32) over white
      const a = (p >>> 24) / 255, over = (c) => a * c + (1 - a) * 255;
      const r = over(p & 255), g = over((p >>> 8) & 255), b = over((p >>> 16) & 255);
      return Math.max(r, g, b) - Math.min(r, g, b);
    };
    window.__cobevLastChange = null;
    const armed = performance.now();
    const tick = () => {
      if (gen !== window.__cobevGen || performance.now() - armed > 15000) return;
      if (gl.__cobevDraws === st.draws) { requestAnimationFrame(tick); return; }  // nothing new
      const cur = grab(st);
      let n = 0, n2 = 0, n3 = 0;
      for (let i = 0; i < cur.length; i++) {
        if (cur[i] === base[i]) continue;
        const x = i % w, y = h - 1 - ((i / w) | 0);  // rows are bottom-up
        if (!inside(m, x, y)) n++;
        if (m2 && !inside(m2, x, y)) {
          n2++;
          if (sat && vivid(cur[i]) >= sat) n3++;
        }
      }
      const now = performance.now();
      if (n >= least) {
        if (window.__cobevChanged === null) window.__cobevChanged = now;
        window.__cobevLastChange = now;
      }
      if (m2 && n2 >= least && window.__cobevChanged2 === null)
        window.__cobevChanged2 = now;
      if (sat && n3 >= least && window.__cobevChanged3 === null)
        window.__cobevChanged3 = now;
      const waiting = window.__cobevChanged === null || (m2 && window.__cobevChanged2 === null)
        || (sat && window.__cobevChanged3 === null);
      if (waiting || now - window.__cobevChanged < 3000)
        requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
    return armed;
  };
  // Scene point (viser world frame) -> CSS pixels of the canvas, through the rendered camera.
  // viser's world (z up) sits under a root rotation in three.js (y up): a top-level node with
  // an identity pose (``ref``, default the candidates) carries that transform.
  window.__cobevProject = (x, y, z, ref) => {
    const m = window.__viserMutable;
    const cam = m.camera;
    cam.updateMatrixWorld();
    const r0 = m.nodeRefFromName[ref || "/candidates/all"];
    const obj = r0 && r0.current !== undefined ? r0.current : r0;
    const v = new cam.position.constructor(x, y, z);
    if (obj && obj.matrixWorld) { obj.updateWorldMatrix(true, false); v.applyMatrix4(obj.matrixWorld); }
    v.project(cam);
    const r = sceneCanvas().getBoundingClientRect();
    return [r.left + (v.x + 1) / 2 * r.width, r.top + (1 - v.y) / 2 * r.height, v.z];
  };
})();
"""


def probed_page(browser, width: int = 1400, height: int = 900):
    """A new page of ``browser`` with :data:`PROBE_JS` installed before any page script."""
    page = browser.new_page(viewport={"width": width, "height": height})
    page.add_init_script(PROBE_JS)
    return page


def launch_chromium(playwright, width: int = 1400, height: int = 900):
    """(browser, page) of Debian's headless chromium with :data:`PROBE_JS` installed."""
    browser = playwright.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_FLAGS))
    return browser, probed_page(browser, width, height)


def first_changed_pixels(
    page, act, mask=None, timeout_s: float = 15.0, mask2=None, sat: float | None = None
) -> dict:
    """Arm the pixel watcher, run ``act()`` (a real input through playwright), and return the
    milliseconds from the input event to the first frame with changed pixels (``pixels_ms``)
    and to the last change seen within 1 s of it (``settled_ms``). ``mask``: [x, y, r] CSS
    pixels whose changes are ignored (a gizmo the browser moves by itself); ``mask2``: a
    second disc, watched in the same frames: ``pixels2_ms`` is the first change outside it,
    and with ``sat`` ``pixels3_ms`` the first change outside it to a colour at least that
    saturated (max - min channel, over the white page), or None when none came within 3 s
    of the others (the action changed no such pixel)."""
    page.evaluate("([m, m2, s]) => window.__cobevArm(m, 20, m2, s)", [mask, mask2, sat])
    act()
    done = ["window.__cobevChanged !== null"]
    if mask2 is not None:
        done.append("window.__cobevChanged2 !== null")
    page.wait_for_function(f"() => {' && '.join(done)}", timeout=timeout_s * 1000)
    if mask2 is not None and sat:
        try:
            page.wait_for_function("() => window.__cobevChanged3 !== null", timeout=3000)
        except Exception:  # noqa: BLE001 - playwright's TimeoutError: nothing that saturated
            pass
    time.sleep(1.0)
    t_in, t_px, t_last, t_px2, t_px3 = page.evaluate(
        "() => [window.__cobevInput, window.__cobevChanged, window.__cobevLastChange,"
        " window.__cobevChanged2, window.__cobevChanged3]"
    )
    out = {"pixels_ms": t_px - t_in, "settled_ms": t_last - t_in}
    if mask2 is not None:
        out["pixels2_ms"] = t_px2 - t_in
        if sat:
            out["pixels3_ms"] = None if t_px3 is None else t_px3 - t_in
    return out


def wait_still(page, quiet_s: float = 0.8, timeout_s: float = 20.0) -> None:
    """Wait until the canvas has not changed for ``quiet_s`` (nothing left to render)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        page.evaluate("() => window.__cobevArm(null, 1)")
        time.sleep(quiet_s)
        if page.evaluate("() => window.__cobevChanged === null"):
            return
    raise TimeoutError(f"the canvas kept changing for {timeout_s} s")


def project(page, xyz) -> tuple[float, float]:
    """CSS pixel of a scene point (viser's scene frame) through the browser's own camera."""
    x, y, _ = page.evaluate("([p]) => window.__cobevProject(p[0], p[1], p[2])", [list(xyz)])
    return float(x), float(y)
