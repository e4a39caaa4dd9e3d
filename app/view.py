"""The drawing side of one client (mixed into :class:`cobev_app.controller.ClientApp`): redraw the
scene for the session's state, frame the camera, keep one gizmo per placed agent, and refresh
the results panel off the event-to-scene path."""

from __future__ import annotations

import functools
import logging
import threading
import time

import numpy as np
import viser
from viser import _messages

from cobev.geometry import box_corners
from cobev_app import draw
from cobev_app.camera import TopDown, Viewport, fit_top_down
from cobev_app.glb import keeper_glbs, quads_glb
from cobev_app.layers import BOX_HEIGHT_M, Layers, close, yaw_wxyz
from cobev_app.state import played_view

log = logging.getLogger("cobev.app")

#: Vertical field of view assumed before the browser reports its camera.
CAMERA_FOV_RAD = 0.9
#: The first framing is repeated after this long (the browser's first report can win).
REFRAME_S = 1.5
#: Camera reports within this long after a pose was sent are its echo, not a user move.
ECHO_S = 0.4
#: The results panel waits for this long without a new edit (a drag) before it recomputes.
PANEL_DEBOUNCE_S = 0.15


class SceneView:
    """Redraw, camera and gizmo methods of ``ClientApp`` (needs ``session``, ``client``,
    ``layers``, ``panels``, ``lock``, ``timings``, ``follow_ego``, ``rays_all``, ``_gizmos``,
    ``_keepers``, ``_plan``, ``_played_last``, ``user_camera``, ``selected``, ``on_select_at`` and the results-panel
    worker's ``_panel_cond``, ``_panel_dirty``, ``_panel_stamp``, ``_busy``, ``_idle_since``)."""

    # ------------------------------------------------------------------ results panel
    def _refresh_panels(self, what: str = "all") -> None:
        if self.panels is None:
            return
        if what != "result":
            self.panels.refresh(what)
            return
        # The results panel needs every mode (ego* forecasts once more): do it off the
        # event-to-scene path, once the edits pause, in a worker that coalesces bursts.
        with self._panel_cond:
            self._panel_dirty = True
            self._panel_stamp = time.monotonic()
            self._panel_cond.notify()
            if self._panel_worker is None:
                self._panel_worker = threading.Thread(target=self._panel_loop, daemon=True)
                self._panel_worker.start()

    def _action_begins(self) -> None:
        with self._panel_cond:
            self._busy += 1

    def _action_ends(self) -> None:
        with self._panel_cond:
            self._busy -= 1
            self._idle_since = time.monotonic()

    def _paused(self) -> bool:
        """No action running or waiting, none for ``PANEL_DEBOUNCE_S``, and no refresh asked
        for within it: a drag's edits come back to back, and a refresh taken between two of
        them (it holds the lock for 100-200 ms) would delay the next."""
        with self._panel_cond:
            last = max(self._panel_stamp, self._idle_since)
            return self._busy == 0 and time.monotonic() - last >= PANEL_DEBOUNCE_S

    def _panel_loop(self) -> None:
        while self.panels is not None:
            with self._panel_cond:
                while not self._panel_dirty:
                    self._panel_cond.wait(timeout=1.0)
                    if self.panels is None:
                        return
            while not self._paused():
                if self.panels is None:
                    return
                time.sleep(PANEL_DEBOUNCE_S / 3)
            with self._panel_cond:
                self._panel_dirty = False
            try:
                with self.lock:
                    if self.panels is not None:
                        self.panels.refresh("result")
                        self.sync_url()  # the address bar follows every edit
            except Exception as exc:  # noqa: BLE001 - keep the worker alive
                log.warning("results panel refresh failed: %s", exc)

    def flush_panels(self, timeout_s: float = 10.0) -> None:
        """Wait until a pending results-panel refresh has run (tests)."""
        t0 = time.monotonic()
        while self._panel_dirty and time.monotonic() - t0 < timeout_s:
            time.sleep(0.01)
        with self.lock:
            pass

    # ------------------------------------------------------------------ drawing
    def redraw(self, what: str = "all", moved: bool = True) -> None:
        """Redraw the scene for the session's state: ``all`` (a new scenario: every layer and
        the camera), ``result`` (an edit) or ``frame`` (a time step). Layers whose content did
        not change are not re-sent (``Layers.changed``).

        ``moved``: for ``result``, whether the edit changed what the simulator sees (an agent
        added, moved or removed): then what it alone decides is sent first
        (``_redraw_scene_first``). A communicator or mode change leaves the scene as it is and
        sends one window."""
        t0 = time.perf_counter()
        s = self.session
        with s.lock:
            view = s.frame_view()
            if what == "result" and moved and self.layers is not None:
                self._redraw_scene_first(self._played(view, None))
                self.timings["scene"] = time.perf_counter() - t0
            result = s.result(all_modes=False)
            view = self._played(view, result)
            show = set(view.sensors) if self.rays_all else {s.scenario0.ego, *result.links}
            self._shown_links = tuple(result.links)
            with self.client.atomic():
                if what == "all" or self.layers is None:
                    self._reset_layers()
                draw.frame(self.layers, view, s, show, self._attached(view))
                draw.result(self.layers, result, s, view.t)
                draw.links(self.layers, view, result, s)
                draw.labels(self.layers, view, result, s, getattr(self, "selected", None))
                if what != "frame":
                    self._sync_gizmos()
                self._sync_gizmo_boxes(view)
                if what == "all":
                    self._follow_xy = None
                    self.frame_camera("ego")
                if self.follow_ego and s.scenario0.ego in view.agent_index:
                    self._follow(view.xy[list(view.agent_index).index(s.scenario0.ego)])
                if what != "all":  # "all" framed the ego, which set the reset view too
                    self._put_reset_view(self._fit("ego"))
        # Send the window now: viser otherwise holds a finished window up to a frame
        # (1/60 s) before it sends it (nested in a caller's atomic block, the caller flushes).
        self.client.flush()
        self.timings[what] = time.perf_counter() - t0
        if what != "frame":
            self._refresh_panels("result")

    def _played(self, view, result):
        """The view with the ego on the chosen plan in the planning window
        (:func:`cobev_app.state.played_view`); ``result`` None: the last plan drawn (an edit's
        first window, before the pipeline has decided again). One played view per (view,
        plan), so an unchanged frame is not re-sent."""
        if result is not None:
            best = int(result.ranking[0])
            self._plan = (result.candidates_world[best], best)
        plan = self._plan
        if view.t < 1 or plan is None:
            return view
        key = (id(view), plan[1])
        last = self._played_last
        if last is not None and last[0] == key and last[1] is view:
            return last[2]
        out = played_view(view, self.session.scenario0.ego, plan[0])
        self._played_last = (key, view, out)
        return out

    def _redraw_scene_first(self, view) -> None:
        """An edit's first window, sent before the pipeline runs: what the simulator alone
        decides (boxes, outlines, rays, the shadows of the ego and of the supporters linked so
        far, the gizmos). The forecasts, scores and plan follow when the pipeline is done (on
        2 CPU cores the CNN for the agents that see a dragged occluder takes most of the
        redraw; the shadow it casts need not wait for it)."""
        s = self.session
        linked = getattr(self, "_shown_links", ())
        show = set(view.sensors) if self.rays_all else {s.scenario0.ego, *linked}
        with self.client.atomic():
            draw.frame(self.layers, view, s, show, self._attached(view))
            self._sync_gizmos()
            self._sync_gizmo_boxes(view)
        self.client.flush()

    def _keep_programs(self) -> None:
        """The client's program keepers (``cobev_app.glb.keeper_glbs``), added once: they
        outlive every scenario's layers."""
        if self._keepers:
            return
        for name, data in keeper_glbs().items():
            self._keepers.append(self.client.scene.add_glb(
                f"/keep/{name}", data, cast_shadow=False, receive_shadow=False))

    def _reset_layers(self) -> None:
        self._keep_programs()
        s = self.session
        visible = self.layers.visible if self.layers is not None else None
        if self.layers is not None:
            for h in list(self.layers.handles.values()):
                h.remove()
        xmin, ymin, xmax, ymax = s.roadmap.bounds
        origin = np.round([(xmin + xmax) / 2, (ymin + ymax) / 2])
        self.layers = Layers(self.client.scene, origin)
        if visible:
            self.layers.visible.update(visible)
        self.layers.draw_map(s.roadmap.boundaries)

    def _on_agent_click(self, event) -> None:
        """A click on the canvas: the agent where the click's ray meets the boxes' top face is
        selected (nothing near: the selection is cleared)."""
        if event.ray_origin is None or event.ray_direction is None or self.layers is None:
            return
        o, d = np.asarray(event.ray_origin, float), np.asarray(event.ray_direction, float)
        if abs(d[2]) < 1e-9:
            return
        k = (BOX_HEIGHT_M - o[2]) / d[2]  # the boxes' top face
        hit = self.layers.origin + (o + k * d)[:2]
        self.on_select_at(float(hit[0]), float(hit[1]))

    # ------------------------------------------------------------------ camera
    def framing_points(self, what: str = "ego") -> np.ndarray:
        """World points a preset frames: ``ego`` = the ego now, the ends of its candidates and
        its communicators (switched on); ``scene`` = the map's bounds."""
        s = self.session
        if what == "scene":
            xmin, ymin, xmax, ymax = s.roadmap.bounds
            return np.array([[xmin, ymin], [xmax, ymax]], dtype=float)
        sc, frame = s.scenario0, s.scenario0.frame0 + s.t
        rec = s.recording
        pts = []
        for a in (sc.ego, *s.state.comm):
            st = rec.state_at(a, int(frame))
            st = st if st is not None else rec.state_at(a, int(sc.frame0))
            if st is not None:
                pts.append(st[:2])
        pts += list(s.result(all_modes=False).candidates_world[:, -1, :2])
        return np.asarray(pts, dtype=float)

    def viewport(self) -> Viewport:
        """The browser's canvas as last reported (a 1400 x 900 guess before the first report)."""
        cam = self.client.camera
        try:
            w, h = float(cam.image_width), float(cam.image_height)
        except (AssertionError, AttributeError):
            w = h = 0.0
        return Viewport(w if w > 0 else 1400.0, h if h > 0 else 900.0)

    def frame_camera(self, what: str = "ego") -> TopDown:
        """Top-down view of a preset (``ego`` or ``scene``), fitted beside the panels; the
        user's own camera moves count again only from now on."""
        with self.lock:
            cam = self._fit(what)
            self._framing = what
            self._put_camera(cam)
            self._put_reset_view(cam if what == "ego" else self._fit("ego"))
        if not getattr(self, "_framed", False):
            # The browser's first camera report can land after this and overwrite it: frame
            # once more unless the user has moved the camera by then.
            self._framed = True
            timer = threading.Timer(REFRAME_S, self._reframe)
            timer.daemon = True
            timer.start()
        return cam

    def _fit(self, what: str) -> TopDown:
        """The top-down pose of a preset for the browser's canvas (``fit_top_down``)."""
        pts = self.layers.local(self.framing_points(what))
        return fit_top_down(pts, self.viewport(), self._fov())

    def _put_reset_view(self, cam: TopDown) -> None:
        """Make viser's "Reset View" button (its control panel) frame ``cam`` for this client:
        the ``initial`` camera messages ``server.initial_camera`` broadcasts, sent to this
        client only (viser 1.1.1 has no per-client API for them); they move no camera, only
        the pose "Reset View" returns to. Not re-sent while the pose stays within 0.5 m."""
        look = (float(cam.look_at[0]), float(cam.look_at[1]), 0.0)
        pos = tuple(float(v) for v in cam.position)
        last = getattr(self, "_reset_sent", None)
        if last is not None and close(last, pos + look, 0.5):
            return
        conn = self.client._websock_connection
        for msg in (
            _messages.SetCameraUpDirectionMessage((0.0, 1.0, 0.0), initial=True),
            _messages.SetCameraPositionMessage(pos, initial=True),
            _messages.SetCameraLookAtMessage(look, initial=True),
        ):
            conn.queue_message(_initial_slot(msg))
        self._reset_sent = pos + look

    def _reframe(self) -> None:
        try:
            with self.lock:
                if getattr(self, "closed", False) or self.user_camera or self.layers is None:
                    return
                self.frame_camera(getattr(self, "_framing", "ego"))
        except Exception:  # noqa: BLE001 - the client may have left meanwhile
            log.debug("re-framing a closed client skipped")

    def _fov(self) -> float:
        try:
            return float(self.client.camera.fov)
        except (AssertionError, AttributeError):  # no camera reported yet
            return CAMERA_FOV_RAD

    def _put_camera(self, cam: TopDown) -> None:
        """Send a top-down pose: position first (viser moves the look-at point with it), then
        the look-at point, so the view ends straight down, north up."""
        c = self.client.camera
        look = (float(cam.look_at[0]), float(cam.look_at[1]), 0.0)
        c.up_direction = (0.0, 1.0, 0.0)
        c.position = tuple(float(v) for v in cam.position)
        c.look_at = look
        self._cam_sent = (np.array(cam.position), np.array(look), time.monotonic())
        self.user_camera = False

    def _on_camera(self, camera) -> None:
        """A camera report from the browser: the user moved the view unless it is the echo of
        the pose last sent; the candidates' ribbons keep their width in pixels."""
        self._rescale_ribbons(camera)
        sent = getattr(self, "_cam_sent", None)
        if sent is None:
            return
        pos, look, t = sent
        if time.monotonic() - t < ECHO_S:
            return
        moved = np.linalg.norm(np.asarray(camera.position) - pos) > 0.5 or (
            np.linalg.norm(np.asarray(camera.look_at) - look) > 0.5
        )
        if moved:
            self.user_camera = True

    def _rescale_ribbons(self, camera) -> None:
        """Tell the layers the camera's scale at the ground (pixels per metre at the look-at
        distance); they redraw the ribbons when it moved enough (``Layers.set_px_per_m``)."""
        layers = self.layers
        try:
            dist = float(np.linalg.norm(np.asarray(camera.position) - np.asarray(camera.look_at)))
            px = float(camera.image_height) / (2.0 * dist * np.tan(float(camera.fov) / 2.0))
        except (AssertionError, AttributeError, TypeError, ValueError, ZeroDivisionError):
            return
        if layers is None or not np.isfinite(px) or not layers.needs_rescale(px):
            if layers is not None and np.isfinite(px) and px > 0:
                layers.px_per_m = px
            return
        # Off viser's message thread (a redraw may hold the session lock; blocking here would
        # hold back every later camera report), coalesced to the latest scale.
        with self._rescale_cond:
            self._rescale_px = px
            if self._rescale_busy:
                return
            self._rescale_busy = True
        threading.Thread(target=self._rescale_loop, daemon=True).start()

    def _rescale_loop(self) -> None:
        while True:
            with self._rescale_cond:
                px, self._rescale_px = self._rescale_px, None
                if px is None:
                    self._rescale_busy = False
                    return
            try:
                # The app's lock first, as every action takes it (then the window, then the
                # session: the order the actions nest them in).
                with self.lock, self.client.atomic(), self.session.lock:
                    layers = self.layers
                    changed = layers is not None and layers.set_px_per_m(px)
                if changed:
                    self.client.flush()
            except Exception:  # noqa: BLE001 - the client may have left meanwhile
                log.debug("ribbon rescale skipped")

    def _follow(self, ego_xy) -> None:
        """Keep the ego where it is on screen: move the camera by the ego's displacement
        (the user's zoom is kept)."""
        p = self.layers.local(np.asarray(ego_xy, dtype=float))
        last = getattr(self, "_follow_xy", None)
        self._follow_xy = p
        if last is None:
            return
        d = p - last
        if not np.any(np.abs(d) > 1e-6):
            return
        c = self.client.camera
        pos = np.asarray(c.position, dtype=float) + [d[0], d[1], 0.0]
        look = np.asarray(c.look_at, dtype=float) + [d[0], d[1], 0.0]
        c.position = tuple(pos)
        c.look_at = tuple(look)
        self._cam_sent = (pos, look, time.monotonic())

    def _attached(self, view) -> frozenset[int]:
        """Agent indices of the placed agents in the view (each gets a gizmo in this redraw,
        ``_sync_gizmos``, and its box rides on it)."""
        n0 = self.session.base.num_agents
        placed = range(n0, n0 + len(self.session.state.placed))
        return frozenset(placed) & frozenset(view.agent_index.tolist())

    def _sync_gizmo_boxes(self, view) -> None:
        """Each placed agent's box at the view's time as a child of its gizmo, in the
        gizmo's frame: during a drag the browser moves it with the gizmo in the same frame,
        before the server has redrawn anything (the track moves rigidly with its frame0
        pose, ``Placed.moved``, so the box lands where the server will put it)."""
        s, layers = self.session, self.layers
        colors = draw.agent_colors(view, s)
        where = {int(a): k for k, a in enumerate(view.agent_index)}
        for i, g in self._gizmos.items():
            k = where.get(s.base.num_agents + i)
            data = None
            if k is not None:
                pose0 = s.state.placed[i].pose_at(s.scenario0.frame0)
                yaw0 = pose0[2]
                c, sn = np.cos(yaw0), np.sin(yaw0)
                d = layers.local(view.xy[k]) - layers.local(pose0[:2])
                rel = np.array([c * d[0] + sn * d[1], -sn * d[0] + c * d[1]])
                corners = box_corners(rel, np.array(view.yaw[k] - yaw0), view.length[k],
                                      view.width[k])
                z = BOX_HEIGHT_M - float(g.position[2])  # the boxes' top, in the gizmo frame
                tops = np.concatenate([corners, np.full((4, 1), z)], axis=-1)[None]
                data = quads_glb(tops, colors[k : k + 1])
            layers.attach(f"{g.name}/box", "agents", data)

    def _drop_gizmo(self, i: int) -> None:
        """Remove placed agent ``i``'s gizmo and the box riding on it."""
        g = self._gizmos.pop(i)
        if self.layers is not None and f"{g.name}/box" in self.layers.handles:
            self.layers.forget(f"{g.name}/box").remove()
        g.remove()

    def _sync_gizmos(self) -> None:
        """One transform control per placed agent, at its frame0 pose."""
        s = self.session
        placed = s.state.placed
        for i in [i for i in self._gizmos if i >= len(placed)]:
            self._drop_gizmo(i)
        for i, p in enumerate(placed):
            pose = p.pose_at(s.scenario0.frame0)
            pos = np.zeros(3)
            pos[:2] = self.layers.local(pose[:2])
            pos[2] = 2.0
            if i not in self._gizmos:
                g: viser.TransformControlsHandle = self.client.scene.add_transform_controls(
                    f"/edit/gizmo_{i}",
                    scale=4.0,
                    active_axes=(True, True, False),
                    disable_sliders=True,
                    depth_test=False,
                    position=pos,
                    wxyz=yaw_wxyz(pose[2]),
                )
                g.on_update(functools.partial(self._on_gizmo_event, i))
                self._gizmos[i] = g
            else:  # only when it differs: an echo would fight the user's drag
                g = self._gizmos[i]
                if not close(g.position, pos, 1e-4):
                    g.position = pos
                if not close(g.wxyz, yaw_wxyz(pose[2]), 1e-6):
                    g.wxyz = yaw_wxyz(pose[2])

    def _on_gizmo_event(self, index: int, event) -> None:
        g = event.target
        if getattr(event, "phase", "update") == "start":
            self.session.begin_edit()
            return
        w, _, _, z = (float(v) for v in g.wxyz)
        x, y = self.layers.origin + np.asarray(g.position[:2], dtype=float)
        self.on_drag_placed(index, float(x), float(y), 2.0 * np.arctan2(z, w))


def _initial_slot(msg):
    """``msg`` (an ``initial`` camera message) in a buffer slot of its own.

    viser's message buffer keeps only the latest pending message per redundancy key, and the
    camera messages' key is their class name, initial or not: the reset-view pose queued after
    a live camera move (``_put_camera``, the same redraw) replaced it, and the browser's camera
    never moved (a newly loaded scenario then showed wherever the camera was, its ego under the
    panels or off the canvas). The key is cached on the message (``_cached_redundancy_key``,
    not a wire field); the initial pose gets its own."""
    object.__setattr__(msg, "_cached_redundancy_key", f"{type(msg).__name__}-initial")
    assert msg.redundancy_key().endswith("-initial")
    return msg


#: A click farther than this from every agent's box selects nothing.
PICK_RADIUS_M = 2.0


def pick_agent(view, xy: np.ndarray) -> int | None:
    """The agent whose box (at the view's frame) contains ``xy`` (the smallest when boxes
    overlap), else the one whose centre is nearest within ``PICK_RADIUS_M``; None otherwise."""
    if len(view.agent_index) == 0:
        return None
    d = np.asarray(xy, dtype=float) - view.xy  # Shape: (K, 2)
    c, s = np.cos(view.yaw), np.sin(view.yaw)
    along, across = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    inside = (np.abs(along) <= view.length / 2) & (np.abs(across) <= view.width / 2)
    if inside.any():
        k = np.flatnonzero(inside)[np.argmin((view.length * view.width)[inside])]
        return int(view.agent_index[k])
    dist = np.hypot(d[:, 0], d[:, 1])
    k = int(np.argmin(dist))
    return int(view.agent_index[k]) if dist[k] <= PICK_RADIUS_M else None
