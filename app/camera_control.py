"""The camera of one client: :class:`CameraControl` frames the "Frame ego" / "Frame scene"
presets top-down beside the panels (``cobev_app.render.camera.fit_top_down``), sets the pose
viser's "Reset View" returns to, follows the ego, tells the user's own camera moves from the
echo of a pose it sent, and keeps the candidates' ribbons a constant width in pixels."""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import viser
from viser import _messages

from cobev_app.render.camera import TopDown, Viewport, fit_top_down
from cobev_app.render.layers import close

log = logging.getLogger("cobev.app")

#: Vertical field of view assumed before the browser reports its camera.
CAMERA_FOV_RAD = 0.9
#: The first framing is repeated after this long (the browser's first report can win).
REFRAME_S = 1.5
#: Camera reports within this long after a pose was sent are its echo, not a user move.
ECHO_S = 0.4


class CameraControl:
    """Frames, follows and watches one client's camera.

    Args:
        client: the viser client (its camera).
        session: its ``cobev_app.model.session.Session``.
        canvas: its ``cobev_app.view.Canvas`` (the layers' origin and ribbons).
        lock: the client's lock (a re-framing timer and the ribbon rescale take it, as every
            action does).

    Attributes:
        user_camera: the user moved the camera since the last pose the server sent.
        framing: the preset last framed (``ego`` or ``scene``; a re-framing repeats it).
        framed: the first framing happened (its repeat, ``REFRAME_S`` later, is scheduled).
        reset_sent: position (3) + look-at (3) of the "Reset View" pose last sent, or None.
        cam_sent: (position, look-at, monotonic time) of the camera pose last sent, or None.
        follow_xy: the ego's scene position at the last followed step (None: start again).
        closed: the client left (:meth:`close`): no re-framing.
    """

    def __init__(self, client: viser.ClientHandle, session, canvas, lock) -> None:
        self.client = client
        self.session = session
        self.canvas = canvas
        self.lock = lock
        self.user_camera = False
        self.framing = "ego"
        self.framed = False
        self.reset_sent: tuple[float, ...] | None = None
        self.cam_sent: tuple[np.ndarray, np.ndarray, float] | None = None
        self.follow_xy: np.ndarray | None = None
        self.closed = False
        self._rescale_cond = threading.Lock()  # the ribbons' scale (_rescale_ribbons)
        self._rescale_px: float | None = None
        self._rescale_busy = False
        client.camera.on_update(self._on_camera)

    def close(self) -> None:
        self.closed = True

    def restart_follow(self) -> None:
        """Following starts again from the ego's next position (a new scenario, follow on)."""
        self.follow_xy = None

    def framing_points(self, what: str = "ego") -> np.ndarray:
        """World points a preset frames: ``ego`` = the ego now and at t = 0, and its chosen
        plan (the compare view's plans too while it is on); never the communicators, which may
        be far away (the framing keeps at least ``cobev_app.render.camera.MIN_SPAN_M`` about
        them); ``scene`` = the map's bounds."""
        s = self.session
        if what == "scene":
            xmin, ymin, xmax, ymax = s.roadmap.bounds
            return np.array([[xmin, ymin], [xmax, ymax]], dtype=float)
        sc, rec = s.scenario0, s.recording
        pts = []
        for frame in (sc.frame0 + s.t, sc.frame0):
            st = rec.state_at(sc.ego, int(frame))
            if st is not None:
                pts.append(np.asarray(st[:2], dtype=float))
        plan = self.canvas.plan
        if plan is None:  # nothing drawn yet: the plan the pipeline chooses
            res = s.result(all_modes=False)
            plans = [res.candidates_world[int(res.ranking[0])]]
        else:
            plans = [plan[0]]
        layers = self.canvas.layers
        if layers is not None and layers.visible["compare"]:
            plans += list(self.canvas.compared)
        pts += [p[:, :2] for p in plans]
        return np.vstack([np.asarray(p, dtype=float).reshape(-1, 2) for p in pts])

    def viewport(self) -> Viewport:
        """The browser's canvas as last reported (a 1400 x 900 guess before the first report)."""
        cam = self.client.camera
        try:
            w, h = float(cam.image_width), float(cam.image_height)
        except (AssertionError, AttributeError):
            w = h = 0.0
        return Viewport(w if w > 0 else 1400.0, h if h > 0 else 900.0)

    def frame(self, what: str = "ego") -> TopDown:
        """Top-down view of a preset (``ego`` or ``scene``), fitted beside the panels; the
        user's own camera moves count again only from now on."""
        with self.lock:
            cam = self.fit(what)
            self.framing = what
            self._put_camera(cam)
            self.put_reset_view(cam if what == "ego" else self.fit("ego"))
        if not self.framed:
            # The browser's first camera report can land after this and overwrite it: frame
            # once more unless the user has moved the camera by then.
            self.framed = True
            timer = threading.Timer(REFRAME_S, self._reframe)
            timer.daemon = True
            timer.start()
        return cam

    def fit(self, what: str) -> TopDown:
        """The top-down pose of a preset for the browser's canvas (``fit_top_down``)."""
        pts = self.canvas.layers.local(self.framing_points(what))
        return fit_top_down(pts, self.viewport(), self._fov())

    def put_reset_view(self, cam: TopDown) -> None:
        """Make viser's "Reset View" button (its control panel) frame ``cam`` for this client:
        the ``initial`` camera messages ``server.initial_camera`` broadcasts, sent to this
        client only (viser 1.1.1 has no per-client API for them); they move no camera, only
        the pose "Reset View" returns to. Not re-sent while the pose stays within 0.5 m."""
        look = (float(cam.look_at[0]), float(cam.look_at[1]), 0.0)
        pos = tuple(float(v) for v in cam.position)
        last = self.reset_sent
        if last is not None and close(last, pos + look, 0.5):
            return
        conn = self.client._websock_connection
        for msg in (
            _messages.SetCameraUpDirectionMessage((0.0, 1.0, 0.0), initial=True),
            _messages.SetCameraPositionMessage(pos, initial=True),
            _messages.SetCameraLookAtMessage(look, initial=True),
        ):
            conn.queue_message(_initial_slot(msg))
        self.reset_sent = pos + look

    def _reframe(self) -> None:
        try:
            with self.lock:
                if self.closed or self.user_camera or self.canvas.layers is None:
                    return
                self.frame(self.framing)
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
        self.cam_sent = (np.array(cam.position), np.array(look), time.monotonic())
        self.user_camera = False

    def _on_camera(self, camera) -> None:
        """A camera report from the browser: the user moved the view unless it is the echo of
        the pose last sent; the candidates' ribbons keep their width in pixels."""
        self._rescale_ribbons(camera)
        sent = self.cam_sent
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
        layers = self.canvas.layers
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
                    layers = self.canvas.layers
                    changed = layers is not None and layers.set_px_per_m(px)
                if changed:
                    self.client.flush()
            except Exception:  # noqa: BLE001 - the client may have left meanwhile
                log.debug("ribbon rescale skipped")

    def follow(self, ego_xy) -> None:
        """Keep the ego where it is on screen: move the camera by the ego's displacement
        (the user's zoom is kept)."""
        p = self.canvas.layers.local(np.asarray(ego_xy, dtype=float))
        last = self.follow_xy
        self.follow_xy = p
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
        self.cam_sent = (pos, look, time.monotonic())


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
