"""Dashboard latency in a real browser: input event to the first changed pixels.

Debian's headless chromium (SwiftShader WebGL, software rendering) opens the dashboard on the
synthetic root, on the opening scenario it chooses by outcome (shipped CNN forecaster). A probe
installed before viser's scripts (``cobev_app.testing.headless.PROBE_JS``) time-stamps each trusted input
event and watches the animation frames for the first one whose canvas pixels differ from a
snapshot taken just before the input: the whole WebGL drawing buffer, read back with
``readPixels`` and only after a frame drew something (the canvas keeps its drawing buffer, and
the probe counts draw calls; an earlier probe copied the canvas through a 2D canvas on every
animation frame, 30-70 ms of the page's main thread each, and so delayed the frames it timed).
The page runs at a fixed device-pixel ratio of 1 (``?fixedDpr=1``, viser's own switch: no
adaptive resolution changing pixels by itself; the full-resolution cost).

Two page variants, each a fresh page per pass, in alternation in the same run (served, stock,
served, stock with the default two passes): **served**, the dashboard as it serves itself (its
software-WebGL script, :mod:`cobev_app.gui.page`, active: no multisampling, no background quad), and
**stock**, viser's canvas as viser makes it (``?gl=stock``), the peer. This VM's speed moves by
a third within the hour, so only figures of the same run are compared.

Measured through the GUI itself, like a user: fusion-mode switch (dropdown, ego only <->
uncertainty-aware, whose plans differ in the opening scenario), communicator toggle (checkbox),
one time step (the K hotkey), and a drag of the occluder the benchmark adds (the last placed
agent; mouse down on its gizmo's x arrow, moves of about 1 m, each of which recolours about 50
of the 64 candidates in the opening scenario and its fusion mode, uncertainty-aware, which the
mode switches leave as they found it: with the ego alone no such move recolours any). Three
figures per move: ``drag move``, the
first change outside the gizmo's own disc (the browser moves the gizmo, and the occluder's box
that rides on it, by itself: this is the box following the mouse), ``drag redraw``, the
first change outside a disc that also covers the box where it was and where it goes (the
server's first window: an edit sends what the simulator decides, shadows, rays and outlines,
before the pipeline runs), and ``drag plan``, the first frame drawn after the server's plan
window (the pipeline's result: the candidates recoloured) arrived in the page that differs,
outside the gizmo's disc, from the canvas as it was when that window arrived (``PLAN_JS``: the
window is recognised by its ``/candidates/all`` message in viser's message queue; the
candidates lie under the box's disc here, so the first two figures' masks cannot see them).
Beside each: the server side of the same action (``ClientApp.timings``: the redraw; for a drag
the pose's arrival to its first window sent, and to its plan window sent) and the 1-minute
load average. Every action is measured on the opening scenario, except the toggle when the
opening has no communicator to switch (an augmented twin without supporters): then the user
picks, in the Scenario dropdown, the highest-ranked entry that has supporters, the toggles are
measured there, and the opening is picked again. The results name the scenario of each action.

Usage: ``python benchmarks/bench_browser.py [--repeats N] [--passes P]`` (N inputs per action
and page, default 5; P pages per variant, default 2); writes
``benchmarks/results/browser.json`` and ``browser.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from cobev_app.testing.headless import (  # noqa: E402
    first_changed_pixels,
    launch_chromium,
    project,
    wait_still,
)

BAR_MS = 300.0
VIEWPORT = (1400, 900)
#: The scene node whose update is the plan window of an edit (the candidates, recoloured).
PLAN_NODE = "/candidates/all"

#: Arms the plan watcher (``PLAN_JS(name, mask, minPixels)``): the first message about scene
#: node ``name`` that enters viser's message queue after arming is the plan window; at its
#: arrival the canvas is read back (the frame before the window is applied), and then every
#: drawn frame is compared with that snapshot until one differs in at least ``minPixels`` (CSS
#: pixels at half resolution, as ``__cobevArm``) outside the disc ``mask`` ([x, y, r], CSS
#: pixels: the gizmo). ``window.__cobevPlan``: ``arrived`` and ``drawn`` (page clock, ms).
PLAN_JS = r"""([name, mask, minPixels]) => {
  const m = window.__viserMutable, q = m.messageQueue;
  const src = window.__cobevCanvas(), gl = src.__cobevGL;
  const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
  const scale = w / Math.max(1, src.clientWidth);
  const disc = mask.map((v) => v * scale);
  const least = Math.max(1, Math.round(minPixels * 4 * scale * scale));
  const bytes = new Uint8Array(w * h * 4);
  const grab = () => {
    const read = gl.getParameter(gl.READ_FRAMEBUFFER_BINDING);
    const pack = gl.getParameter(gl.PIXEL_PACK_BUFFER_BINDING);
    if (read !== null) gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);
    if (pack !== null) gl.bindBuffer(gl.PIXEL_PACK_BUFFER, null);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, bytes);
    if (read !== null) gl.bindFramebuffer(gl.READ_FRAMEBUFFER, read);
    if (pack !== null) gl.bindBuffer(gl.PIXEL_PACK_BUFFER, pack);
    return new Uint32Array(bytes.buffer);
  };
  const st = { name, arrived: null, drawn: null, base: null, draws: 0 };
  window.__cobevPlan = st;
  const tick = () => {
    if (window.__cobevPlan !== st || performance.now() - st.arrived > 10000) return;
    if (gl.__cobevDraws === st.draws) { requestAnimationFrame(tick); return; }
    st.draws = gl.__cobevDraws;
    const cur = grab();
    let n = 0;
    for (let i = 0; i < cur.length; i++) {
      if (cur[i] === st.base[i]) continue;
      const x = i % w, y = h - 1 - ((i / w) | 0);
      if ((x - disc[0]) ** 2 + (y - disc[1]) ** 2 >= disc[2] ** 2) n++;
    }
    if (n >= least) st.drawn = performance.now();
    else requestAnimationFrame(tick);
  };
  if (!q.__cobevPlanHook) {
    const push = q.push;
    q.push = function (...items) {
      const p = window.__cobevPlan;
      if (p && p.arrived === null && items.some((it) => it && it.name === p.name)) {
        p.arrived = performance.now();
        p.base = grab().slice();
        p.draws = gl.__cobevDraws;
        p.start();
      }
      return push.apply(this, items);
    };
    q.__cobevPlanHook = true;
  }
  st.start = () => requestAnimationFrame(tick);
  return true;
}"""


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def summary(rows: list[dict], key: str = "pixels_ms", server: str = "server_ms") -> dict:
    rows = [r for r in rows if r.get(key) is not None]  # a move that changed no such pixel
    if not rows:
        return {"median_ms": float("nan"), "p90_ms": float("nan"), "max_ms": float("nan"),
                "server_median_ms": None, "settled_median_ms": float("nan"), "n": 0,
                "load_1min": round(os.getloadavg()[0], 2)}
    xs = [r[key] for r in rows]
    srv = [r[server] for r in rows if r.get(server) is not None]
    return {
        "median_ms": round(statistics.median(xs), 1),
        "p90_ms": round(float(np.percentile(xs, 90)), 1),
        "max_ms": round(max(xs), 1),
        "server_median_ms": round(statistics.median(srv), 1) if srv else None,
        "settled_median_ms": round(statistics.median(r["settled_ms"] for r in rows), 1),
        "n": len(xs),
        # the 1-minute load when the inputs were made (median over them)
        "load_1min": round(statistics.median(r.get("load_1min", os.getloadavg()[0])
                                             for r in rows), 2),
    }


def open_dashboard(page, dash, timeout_s: float = 300.0, stock: bool = False):
    """A new page of the dashboard on its opening scenario (``stock``: viser's stock canvas,
    ``?gl=stock``), ready to measure; its :class:`~cobev_app.controller.ClientApp`."""
    known = set(dash.apps)
    page.goto(f"http://127.0.0.1:{dash.port}/?fixedDpr=1" + ("&gl=stock" if stock else ""))
    page.wait_for_function(
        "() => window.__viserMutable?.nodeRefFromName?.['/candidates/all'] !== undefined",
        timeout=timeout_s * 1000,
    )
    app = dash.wait_for_new_app(known, timeout_s=timeout_s)
    t0 = time.monotonic()
    while app.session.entry != app.opening() and time.monotonic() - t0 < timeout_s:
        time.sleep(0.2)
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()  # the "software WebGL" notice
    time.sleep(1.0)
    wait_still(page)
    return app


def mode_switches(page, app, repeats: int) -> list[dict]:
    from cobev.pipeline import MODE_LABELS

    page.get_by_role("tab", name="Talk").click()
    mode0 = app.session.state.mode
    rows = []
    for k in range(repeats):
        mode = "ego" if k % 2 == 0 else "uncertainty"
        page.get_by_label("Fusion mode").click()
        time.sleep(0.3)
        option = page.get_by_role("option", name=MODE_LABELS[mode], exact=True)
        r = first_changed_pixels(page, option.click)
        assert app.session.state.mode == mode, (app.session.state.mode, mode)
        r["server_ms"] = 1000 * app.timings.get("result", float("nan"))
        r["scenario"] = scenario_of(app)
        r["load_1min"] = os.getloadavg()[0]
        rows.append(r)
        wait_still(page)
    if app.session.state.mode != mode0:  # the next actions start from the opening's mode
        page.get_by_label("Fusion mode").click()
        time.sleep(0.3)
        page.get_by_role("option", name=MODE_LABELS[mode0], exact=True).click()
        t0 = time.monotonic()
        while app.session.state.mode != mode0 and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        app.flush_panels()
        wait_still(page)
    return rows


def scenario_of(app) -> list:
    """(scene, recording, frame0, ego, augmented) of the loaded scenario."""
    e = app.session.entry
    return [e.scene, e.recording, e.frame0, e.ego_id, e.augmented]


def pick_scenario(page, app, entry, timeout_s: float = 300.0) -> None:
    """Open ``entry`` through the Scenario dropdown (Scenario tab), like a user."""
    page.get_by_role("tab", name="Scenario").click()
    label = app.panels.scenarios.label(entry)
    page.get_by_label("Scenario", exact=True).click()
    option = page.get_by_role("option", name=label, exact=True)
    option.scroll_into_view_if_needed(timeout=30_000)
    option.click()
    t0 = time.monotonic()
    while not (app.session.entry == entry and app.ready):
        if time.monotonic() - t0 > timeout_s:
            raise TimeoutError(f"picking {label!r} did not load it")
        time.sleep(0.1)
    app.flush_panels()
    time.sleep(1.0)
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click(force=True)  # a notice over the panel would take the clicks
    wait_still(page)


def with_supporters(app):
    """The highest-ranked entry of the Scenario dropdown that has seeded supporters."""
    for e in app.panels.scenarios.shown:
        if e.comm_ids:
            return e
    raise LookupError("no scenario of the index has supporters")


def comm_toggles(page, app, repeats: int) -> list[dict]:
    """Toggle the first communicator checkbox; on a scenario that has one (see the module
    docstring), the opening picked again afterwards."""
    opening = app.session.entry
    if not app.session.comm_choices:
        pick_scenario(page, app, with_supporters(app))
    try:
        return _comm_toggles(page, app, repeats)
    finally:
        if app.session.entry != opening:
            pick_scenario(page, app, opening)


def _comm_toggles(page, app, repeats: int) -> list[dict]:
    page.get_by_role("tab", name="Talk").click()
    s = app.session
    agent = s.comm_choices[0]
    box = page.get_by_label(f"vehicle {s.base.track_ids[agent]}")
    rows = []
    for _ in range(repeats):
        before = agent in s.state.comm
        r = first_changed_pixels(page, box.click)
        assert (agent in s.state.comm) is not before
        r["server_ms"] = 1000 * app.timings.get("result", float("nan"))
        r["scenario"] = scenario_of(app)
        r["load_1min"] = os.getloadavg()[0]
        rows.append(r)
        wait_still(page)
    return rows


def time_steps(page, app, repeats: int) -> list[dict]:
    page.get_by_role("tab", name="Scenario").click()
    page.mouse.click(VIEWPORT[0] // 2, VIEWPORT[1] - 20)  # focus the canvas, off the logo
    rows = []
    for _ in range(repeats):
        t0 = app.session.t
        r = first_changed_pixels(page, lambda: page.keyboard.press("k"))
        assert app.session.t != t0
        r["server_ms"] = 1000 * app.timings.get("frame", float("nan"))
        r["scenario"] = scenario_of(app)
        r["load_1min"] = os.getloadavg()[0]
        rows.append(r)
        wait_still(page)
    return rows


def drags(page, app, repeats: int) -> list[dict]:
    """Add an occluder, press on its gizmo's x arrow, then move about 1 m at a time."""
    app.on_add_occluder()
    app.flush_panels()
    time.sleep(1.0)
    wait_still(page)
    index = len(app.session.state.placed) - 1  # the occluder just added
    g = app.canvas.gizmos[index]
    pos = np.asarray(g.position, dtype=float)
    yaw = 2 * np.arctan2(g.wxyz[3], g.wxyz[0])
    axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    cx, cy = project(page, pos)
    ax, ay = project(page, pos + 0.7 * g.scale * axis)
    ex, ey = project(page, pos + axis)
    step_px = np.array([ex - cx, ey - cy])  # one metre along the arrow
    radius = float(np.hypot(ax - cx, ay - cy)) / 0.7 * 1.2
    # The occluder's box rides on the gizmo (the browser moves it in the gizmo's own frame):
    # a disc over the box where it was and where it goes leaves only the server's redraw.
    px_per_m = float(np.hypot(*step_px))
    size = np.asarray(app.session.state.placed[index].size, float)
    box_radius = (0.5 * float(np.hypot(size[0], size[1])) + 1.0 + 0.5) * px_per_m
    radius2 = max(radius, box_radius)
    page.mouse.move(ax, ay)
    page.mouse.down()
    rows = []
    x, y = ax, ay
    try:
        for k in range(repeats):
            sign = 1.0 if (k // 4) % 2 == 0 else -1.0
            x, y = x + sign * step_px[0], y + sign * step_px[1]
            before = app.session.state.placed[index].pose_at(app.session.scenario0.frame0).copy()
            centre = [float(x - (ax - cx)), float(y - (ay - cy))]
            mask = [*centre, radius]  # the gizmo's disc

            def move(x=x, y=y):
                page.mouse.move(x, y, steps=1)

            page.evaluate(PLAN_JS, [PLAN_NODE, mask, 20])
            r = first_changed_pixels(page, move, mask=mask, timeout_s=10.0,
                                     mask2=[*centre, radius2])
            try:
                page.wait_for_function("() => window.__cobevPlan.drawn !== null", timeout=10_000)
            except Exception:  # noqa: BLE001 - playwright's TimeoutError: recorded as None
                pass
            t_in, plan = page.evaluate("() => [window.__cobevInput, window.__cobevPlan]")
            r["plan_arrived_ms"] = None if plan["arrived"] is None else plan["arrived"] - t_in
            r["pixels3_ms"] = None if plan["drawn"] is None else plan["drawn"] - t_in
            app.plan_worker.settle()  # the server's figures below are this move's
            after = app.session.state.placed[index].pose_at(app.session.scenario0.frame0)
            assert not np.allclose(before, after), "the drag did not move the occluder"
            r["server_scene_ms"] = 1000 * app.timings.get("scene", float("nan"))
            r["server_plan_ms"] = 1000 * app.timings.get("plan", float("nan"))
            r["server_pipeline_ms"] = 1000 * app.timings.get("pipeline", float("nan"))
            r["scenario"] = scenario_of(app)
            r["load_1min"] = os.getloadavg()[0]
            rows.append(r)
            wait_still(page)
    finally:
        page.mouse.up()
    return rows


#: Frame intervals under continuous rendering (``requestRender`` every animation frame).
FRAMES_JS = r"""async (n) => {
  const m = window.__viserMutable; const ts = [];
  await new Promise((res) => {
    const tick = (t) => { ts.push(t); if (ts.length > n) res();
                          else { m.requestRender(); requestAnimationFrame(tick); } };
    m.requestRender(); requestAnimationFrame(tick);
  });
  const d = []; for (let i = 2; i < ts.length; i++) d.push(ts[i] - ts[i - 1]);
  return d;
}"""

#: Layers whose cheap GLB nodes the peer replaces with viser's own node types.
PEER_LAYERS = ("shadow", "rays", "agents", "candidates")


def add_peer_nodes(app) -> list:
    """The opening scene's shadow, rays, boxes and candidates drawn the way the previous
    release drew them, with viser's own node types (a transparent double-sided image node,
    screen-unit line segments, lit batched boxes): the peer of ``frame_costs``."""
    from cobev_app.render.style import (
        BOX_HEIGHT_M,
        CUBE_F,
        CUBE_V,
        LINE_PX_PER_M,
        Z,
        lift,
        yaw_wxyz,
    )

    L, scene, out = app.layers, app.client.scene, []
    img, pos, (h_m, w_m) = L.rasters["/shadow/0"]
    wxyz = L.handles["/shadow/0"].wxyz
    out.append(scene.add_image("/peer/shadow", np.ascontiguousarray(img[::-1]), render_width=w_m,
                               render_height=h_m, format="png", wxyz=wxyz, position=pos,
                               cast_shadow=False, receive_shadow=False))
    segs, cols = L.rays
    out.append(scene.add_line_segments(
        "/peer/rays", lift(L.local(segs), Z["rays"]), np.repeat(cols[:, None], 2, axis=1),
        thickness=1.0, thickness_units="screen"))
    xy, yaw, length, width, colors = L.boxes
    k = len(xy)
    p3 = np.zeros((k, 3), np.float32)
    p3[:, :2] = L.local(xy)
    out.append(scene.add_batched_meshes_simple(
        "/peer/boxes", CUBE_V, CUBE_F, yaw_wxyz(yaw).astype(np.float32), p3,
        batched_scales=np.stack([length, width, np.full(k, BOX_HEIGHT_M)], -1).astype(np.float32),
        batched_colors=colors, flat_shading=True, cast_shadow=False, receive_shadow=False,
        lod="off"))
    for i, (segs, dz, cols, thickness) in enumerate(L.candidates):
        if len(segs):
            out.append(scene.add_line_segments(
                f"/peer/candidates{i}", lift(L.local(segs), Z["candidates"] + dz),
                np.repeat(np.asarray(cols, np.uint8)[:, None], 2, axis=1),
                thickness=max(1.0, round(thickness * LINE_PX_PER_M, 1)),
                thickness_units="screen"))
    return out


def frame_costs(page, app, reps: int = 4, frames: int = 12) -> dict:
    """Median frame interval of the opening scene as drawn (GLB nodes) and with the peer's
    nodes instead (``add_peer_nodes``), interleaved in the same page."""
    rows: dict[str, list[float]] = {"glb": [], "peer": []}
    for _ in range(reps):
        for which in ("glb", "peer"):
            peer = []
            if which == "peer":
                for layer in PEER_LAYERS:
                    app.layers.set_visible(layer, False)
                peer = add_peer_nodes(app)
            time.sleep(1.0)
            rows[which] += page.evaluate(FRAMES_JS, frames)
            for h in peer:
                h.remove()
            for layer in PEER_LAYERS:
                app.layers.set_visible(layer, True)
    glb, peer = statistics.median(rows["glb"]), statistics.median(rows["peer"])
    return {"glb_median_ms": round(glb, 1), "peer_median_ms": round(peer, 1),
            "ratio": round(glb / peer, 2), "n": len(rows["glb"]),
            "load_1min": round(os.getloadavg()[0], 2)}


#: The page variants, measured in alternation in the same run: the dashboard as served (its
#: software-WebGL script active: no multisampling, no background quad) and viser's stock canvas
#: (``?gl=stock``: the script does nothing), the peer.
VARIANTS = ("served", "stock")


def measure_page(p, dash, variant: str, repeats: int) -> dict:
    """Every action on a fresh page of ``variant`` (see :data:`VARIANTS`)."""
    browser, page = launch_chromium(p, *VIEWPORT)
    out: dict = {"results": {}}
    try:
        app = open_dashboard(page, dash, stock=variant == "stock")
        e = app.session.entry
        out["scenario"] = [e.scene, e.recording, e.frame0, e.ego_id, e.augmented]
        out["chromium"] = browser.version
        out["gl"] = page.evaluate("() => window.__cobevGL")
        out["frame"] = frame_costs(page, app)
        print(variant, "frame", out["frame"], flush=True)
        wait_still(page)
        for name, fn in (
            ("mode_switch", mode_switches),
            ("toggle_communicator", comm_toggles),
            ("time_step", time_steps),
            ("drag_move", drags),
        ):
            try:
                rows = fn(page, app, repeats)
            except Exception as exc:  # noqa: BLE001 - recorded, the others still run
                out["results"][name] = {"error": f"{type(exc).__name__}: {exc}"[:300]}
                print(variant, name, "failed:", out["results"][name]["error"], flush=True)
                continue
            out["results"][name] = {"rows": rows, "scenario": rows[0]["scenario"]}
            for what, key, srv in DRAG_FIGURES if name == "drag_move" else ((name, "pixels_ms",
                                                                               "server_ms"),):
                print(variant, what, summary(rows, key, srv), flush=True)
        out["errors"] = list(app.errors)
    finally:
        browser.close()
    return out


#: The drag's three figures, from the same moves: (result name, pixel key, server key). The
#: server's part of a move is its first window (what the drag callback does before it is free
#: for the next pose) and, for the plan, the pose's arrival to its plan window sent.
DRAG_FIGURES = (("drag_move", "pixels_ms", "server_scene_ms"),
                ("drag_redraw", "pixels2_ms", "server_scene_ms"),
                ("drag_plan", "pixels3_ms", "server_plan_ms"))


def combine(passes: list[dict]) -> dict:
    """The passes of one variant pooled: frame medians and action summaries."""
    frames = [q["frame"] for q in passes if "frame" in q]
    res: dict = {}
    drag_server: dict = {}
    for name in passes[0]["results"]:
        parts = [q["results"].get(name, {}) for q in passes]
        errors = [x["error"] for x in parts if "error" in x]
        rows = [r for x in parts for r in x.get("rows", [])]
        if not rows:
            res[name] = {"error": errors[0] if errors else "no rows"}
            continue
        figures = DRAG_FIGURES if name == "drag_move" else ((name, "pixels_ms", "server_ms"),)
        if name == "drag_move":
            drag_server = {k: _median(rows, k) for k in DRAG_SERVER}
            drag_server["n"] = len(rows)
            drag_server["plans_seen"] = sum(r.get("pixels3_ms") is not None for r in rows)
        for what, key, srv in figures:
            res[what] = {"summary": summary(rows, key, srv), "scenario": rows[0]["scenario"],
                         "errors": errors}
            if what == name:
                res[what]["rows"] = rows
    return {
        "frame": {
            "glb_median_ms": round(statistics.median(f["glb_median_ms"] for f in frames), 1),
            "peer_median_ms": round(statistics.median(f["peer_median_ms"] for f in frames), 1),
            "ratio": round(statistics.median(f["ratio"] for f in frames), 2),
            "n": sum(f["n"] for f in frames),
            "load_1min": round(statistics.median(f["load_1min"] for f in frames), 2),
        } if frames else {},
        "results": res,
        "drag_server": drag_server,
        "gl": passes[0].get("gl"),
        "scenario": passes[0].get("scenario"),
        "chromium": passes[0].get("chromium"),
        "errors": [e for q in passes for e in q.get("errors", [])],
    }


#: The server's side of a drag move (``ClientApp.timings``) and the plan window's arrival in
#: the page: medians over the moves.
DRAG_SERVER = ("server_scene_ms", "server_plan_ms", "server_pipeline_ms", "plan_arrived_ms")


def _median(rows: list[dict], key: str) -> float | None:
    xs = [r[key] for r in rows if r.get(key) is not None and np.isfinite(r[key])]
    return round(statistics.median(xs), 1) if xs else None


def main() -> int:
    import torch
    from playwright.sync_api import sync_playwright

    from cobev.data import default_data_root
    from cobev_app.model.catalog import Catalog
    from cobev_app.server import Dashboard

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="inputs per action and page")
    parser.add_argument("--passes", type=int, default=2,
                        help="pages per variant; the variants alternate (served, stock, ...)")
    parser.add_argument("--data", default=None, help="data root (default: the synthetic root)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    root = args.data or str(default_data_root())
    catalog = Catalog([root])
    catalog.entries()
    dash = Dashboard(catalog, port=free_port())
    from bench_app import machine

    out = {"machine": machine(), "load_avg_before": os.getloadavg(), "data": root,
           "viewport": VIEWPORT, "bar_ms": BAR_MS, "repeats": args.repeats,
           "passes": args.passes}
    pages: dict[str, list[dict]] = {v: [] for v in VARIANTS}
    try:
        with sync_playwright() as p:
            for _ in range(args.passes):
                for variant in VARIANTS:
                    pages[variant].append(measure_page(p, dash, variant, args.repeats))
    finally:
        dash.stop()
    out["load_avg_after"] = os.getloadavg()
    out["variants"] = {v: combine(q) for v, q in pages.items()}
    served = out["variants"]["served"]
    out.update(scenario=served["scenario"], chromium=served["chromium"])
    res = HERE / "results"
    res.mkdir(exist_ok=True)
    (res / "browser.json").write_text(json.dumps(out, indent=1))
    (res / "browser.md").write_text(markdown(out))
    print(markdown(out))
    return 0


def _where(v: dict, opening) -> str:
    where = v.get("scenario")
    if not where:
        return "?"
    return "opening" if where == opening else f"{where[0]}/{where[1]} f{where[2]} ego {where[3]}"


def markdown(r: dict) -> str:
    served, stock = r["variants"]["served"], r["variants"]["stock"]
    gl = served.get("gl") or {}
    lines = [
        "# browser: input to first changed pixels, real headless Chromium",
        "",
        f"Machine: {r['machine']}; Chromium {r.get('chromium', '?')} headless, renderer "
        f"{gl.get('renderer', '?')}, viewport {r['viewport'][0]} x {r['viewport'][1]}, "
        f"fixedDpr=1. Load average before/after: "
        f"{', '.join(f'{x:.2f}' for x in r['load_avg_before'])} / "
        f"{', '.join(f'{x:.2f}' for x in r['load_avg_after'])}.",
        f"Data: `{r['data']}`, opening scenario {r.get('scenario')} (scene, recording, frame0, "
        "ego, augmented), shipped CNN forecaster. Pixels: from the trusted input event to the "
        "first animation frame whose canvas differs; server: the redraw of the same action on "
        "the server (pipeline + scene messages queued); for a drag, from the pose's arrival "
        "to its first window sent (move, redraw) or to its plan window sent (plan: the "
        "pipeline runs off the client's lock, the newest pose only).",
        f"Two page variants, {r['passes']} fresh page(s) each, in alternation (served, stock, "
        f"...), {r['repeats']} inputs per action and page: **served**, the dashboard as it "
        "serves itself (its software-WebGL script active: no multisampling, no background "
        "quad, `cobev_app.gui.page`), and **stock**, viser's canvas as viser makes it (`?gl=stock`), "
        "the peer.",
        "",
        "| frame interval, continuous rendering, opening scene | served | stock | n per cell |",
        "| --- | --- | --- | --- |",
    ]
    fs, fk = served.get("frame", {}), stock.get("frame", {})
    nan = float("nan")
    lines += [
        f"| as drawn (unlit GLB nodes: cells, GL lines, flat boxes, ribbons) | "
        f"{fs.get('glb_median_ms', nan):.0f} ms | {fk.get('glb_median_ms', nan):.0f} ms "
        f"(served / stock x{fs.get('glb_median_ms', nan) / fk.get('glb_median_ms', nan):.2f}) "
        f"| {fs.get('n', 0)} |",
        f"| viser's own nodes (image, screen-unit lines, lit boxes), same page, interleaved | "
        f"{fs.get('peer_median_ms', nan):.0f} ms (GLB / own x{fs.get('ratio', nan):.2f}) | "
        f"{fk.get('peer_median_ms', nan):.0f} ms (x{fk.get('ratio', nan):.2f}) | "
        f"{fs.get('n', 0)} |",
        "",
        "| action | served: median | p90 | max | stock: median | served / stock | "
        "server redraw (median, served) | n | load (1 min) | bar (served) | scenario |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, v in served["results"].items():
        label = name.replace("_", " ")
        if "error" in v:
            lines.append(f"| {label} | not measured: {' '.join(v['error'].split())} |"
                         + " |" * 9)
            continue
        s = v["summary"]
        k = stock["results"].get(name, {}).get("summary")
        if s["n"] == 0:
            lines.append(f"| {label} | no such frame in {r['passes'] * r['repeats']} inputs |"
                         + " |" * 9)
            continue
        ok = "ok" if s["median_ms"] <= r["bar_ms"] else "**over**"
        srv = f"{s['server_median_ms']:.1f} ms" if s["server_median_ms"] is not None else "-"
        ks = f"{k['median_ms']:.0f} ms" if k else "-"
        ratio = f"x{s['median_ms'] / k['median_ms']:.2f}" if k and k["n"] else "-"
        ks = ks if k and k["n"] else "-"
        lines.append(
            f"| {label} | {s['median_ms']:.0f} ms | {s['p90_ms']:.0f} ms | {s['max_ms']:.0f} ms "
            f"| {ks} | {ratio} | {srv} | {s['n']} | {s['load_1min']:.2f} | "
            f"<= {r['bar_ms']:.0f} ms {ok} | {_where(v, r.get('scenario'))} |"
        )
    lines += [
        "",
        "| a drag move, medians | first window sent (server) | plan window sent (server) | "
        "pipeline run (server) | plan window in the page | plan drawn | n |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, v in (("served", served), ("stock", stock)):
        d = v.get("drag_server") or {}
        plan = v["results"].get("drag_plan", {}).get("summary", {})

        def f(x):
            return "-" if x is None or not np.isfinite(x) else f"{x:.0f} ms"

        lines.append(
            f"| {name} | {f(d.get('server_scene_ms'))} | {f(d.get('server_plan_ms'))} | "
            f"{f(d.get('server_pipeline_ms'))} | {f(d.get('plan_arrived_ms'))} | "
            f"{f(plan.get('median_ms'))} ({d.get('plans_seen', 0)} of {d.get('n', 0)} moves) "
            f"| {d.get('n', 0)} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
