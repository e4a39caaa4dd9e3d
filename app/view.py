"""The drawing side of one client (mixed into :class:`app.controller.ClientApp`): redraw the
scene for the session's state, frame the camera, keep one gizmo per placed agent, and refresh
the results panel off the event-to-scene path."""

from __future__ import annotations

import functools
import logging
import threading
import time

import numpy as np
import viser

from app import draw
from app.layers import Layers, yaw_wxyz

log = logging.getLogger("cobev.app")

#: Vertical field of view assumed before the browser reports its camera.
CAMERA_FOV_RAD = 0.9
#: Share of the page width the scene gets (the control panel covers the right of the page).
SCENE_SHARE = 0.72
#: The results panel waits for this long without a new edit (a drag) before it recomputes.
PANEL_DEBOUNCE_S = 0.15


class SceneView:
    """Redraw, camera and gizmo methods of ``ClientApp`` (needs ``session``, ``client``,
    ``layers``, ``panels``, ``lock``, ``timings``, ``follow_ego``, ``rays_all``, ``_gizmos``)."""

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

    def _panel_loop(self) -> None:
        while self.panels is not None:
            with self._panel_cond:
                while not self._panel_dirty:
                    self._panel_cond.wait(timeout=1.0)
                    if self.panels is None:
                        return
            while time.monotonic() - self._panel_stamp < PANEL_DEBOUNCE_S:
                time.sleep(PANEL_DEBOUNCE_S / 3)
            with self._panel_cond:
                self._panel_dirty = False
            try:
                with self.lock:
                    if self.panels is not None:
                        self.panels.refresh("result")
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
    def redraw(self, what: str = "all") -> None:
        """Redraw the scene for the session's state: ``all``, ``result`` or ``frame``."""
        t0 = time.perf_counter()
        s = self.session
        with s.lock:
            view = s.frame_view()
            result = s.result(all_modes=False)
            show = set(view.sensors) if self.rays_all else {s.scenario0.ego, *result.links}
            with self.client.atomic():
                if what == "all" or self.layers is None:
                    self._reset_layers(result)
                draw.frame(self.layers, view, s, show)
                draw.result(self.layers, result, s, view.t)
                draw.labels(self.layers, view, result, s)
                if what != "frame":
                    self._sync_gizmos()
                if self.follow_ego and s.scenario0.ego in view.agent_index:
                    self._camera_on(view.xy[list(view.agent_index).index(s.scenario0.ego)])
        self.timings[what] = time.perf_counter() - t0
        if what != "frame":
            self._refresh_panels("result")

    def _reset_layers(self, result=None) -> None:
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
        self.frame_camera(result)

    def frame_camera(self, result=None) -> None:
        """Top-down view of the ego, its communicators and its candidates, left of the panel."""
        s = self.session
        sc, f0 = s.scenario0, s.scenario0.frame0
        pts = [s.base.state_at(a, f0)[:2] for a in (sc.ego, *s.state.comm)]
        if result is not None:
            pts += list(result.candidates_world[:, -1, :2])
        pts = np.asarray(pts)
        lo, hi = pts.min(axis=0) - 10.0, pts.max(axis=0) + 10.0
        centre = 0.5 * (lo + hi)
        aspect = float(getattr(self.client.camera, "aspect", 1.6) or 1.6)
        half_y = max(0.5 * (hi[1] - lo[1]), 0.5 * (hi[0] - lo[0]) / (aspect * SCENE_SHARE), 22.0)
        height = half_y / np.tan(self._fov() / 2)
        # Put the centre in the middle of the uncovered part of the page.
        shift = (1.0 - SCENE_SHARE) / 2 * (2 * half_y * aspect)
        self._cam_target = (centre + [shift, 0.0], height)
        self._camera_on(*self._cam_target)
        if not getattr(self, "_framed", False):
            # The browser's first camera report can land after this and win: frame once more
            # (with whatever scenario is open by then).
            self._framed = True
            timer = threading.Timer(1.5, self._reframe)
            timer.daemon = True
            timer.start()

    def _reframe(self) -> None:
        if self.panels is not None or self.ready:
            try:
                with self.lock:
                    if not getattr(self, "closed", False):
                        self._camera_on(*self._cam_target)
            except Exception:  # noqa: BLE001 - the client may have left meanwhile
                log.debug("re-framing a closed client skipped")

    def _fov(self) -> float:
        try:
            return float(self.client.camera.fov)
        except (AssertionError, AttributeError):  # no camera reported yet
            return CAMERA_FOV_RAD

    def _camera_on(self, xy, height: float | None = None) -> None:
        if xy is None or self.layers is None:
            return
        p = self.layers.local(np.asarray(xy))
        cam = self.client.camera
        h = height if height is not None else max(float(cam.position[2] - cam.look_at[2]), 10.0)
        cam.up_direction = (0.0, 1.0, 0.0)
        cam.look_at = (float(p[0]), float(p[1]), 0.0)
        cam.position = (float(p[0]), float(p[1]) - 0.01, h)

    def _sync_gizmos(self) -> None:
        """One transform control per placed agent, at its frame0 pose."""
        s = self.session
        placed = s.state.placed
        for i in [i for i in self._gizmos if i >= len(placed)]:
            self._gizmos.pop(i).remove()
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
            else:
                self._gizmos[i].position = pos
                self._gizmos[i].wxyz = yaw_wxyz(pose[2])

    def _on_gizmo_event(self, index: int, event) -> None:
        g = event.target
        if getattr(event, "phase", "update") == "start":
            self.session.begin_edit()
            return
        w, _, _, z = (float(v) for v in g.wxyz)
        x, y = self.layers.origin + np.asarray(g.position[:2], dtype=float)
        self.on_drag_placed(index, float(x), float(y), 2.0 * np.arctan2(z, w))
