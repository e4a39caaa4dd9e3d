"""One connected browser: its session, its scene layers, its panels, and the named callbacks.

Every user action is a method ``on_*`` here; the GUI widgets call them and so do the tests.
Each is wrapped by :func:`guarded`: an exception becomes a notification for that client and is
logged; the server keeps running. Redraws happen inside ``server.atomic()`` so a client sees one
consistent update.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
import traceback

import numpy as np
import viser

from cobev_app.catalog import Catalog, ScenarioEntry
from cobev_app.edits import no_augmentation_sentence
from cobev_app.layers import LAYERS, Layers
from cobev_app.link import LinkMixin, check_pose
from cobev_app.panels import clock_markdown
from cobev_app.session import T_MAX, T_MIN, Session
from cobev_app.textsafe import md, set_markdown
from cobev_app.view import SceneView, pick_agent

log = logging.getLogger("cobev.app")


#: Actions that do not mean the user took over the view (see ``ClientApp.auto_follow``).
_PASSIVE = ("on_load", "on_layer", "on_export_zip", "on_export_playback", "on_playback_speed")


def guarded(method=None, *, exclusive: bool = True):
    """Run ``method``; on error notify the client and return None (never raise).

    ``exclusive``: hold the app's lock, so one client's actions run one at a time (viser calls
    callbacks from a thread pool).
    """
    if method is None:
        return functools.partial(guarded, exclusive=exclusive)

    @functools.wraps(method)
    def wrapper(self: ClientApp, *args, **kwargs):
        if method.__name__ not in _PASSIVE:
            self.auto_follow = False  # the user took over the opened scenario
        try:
            if not exclusive:
                return method(self, *args, **kwargs)
            self._action_begins()
            try:
                with self.lock:
                    return method(self, *args, **kwargs)
            finally:
                self._action_ends()
        except Exception as exc:  # noqa: BLE001 - the server must survive any user action
            log.warning("action %s failed: %s\n%s", method.__name__, exc, traceback.format_exc())
            self.errors.append(f"{method.__name__}: {exc}")
            self.notify("Action failed", f"{method.__name__}: {exc}", color="red")
            return None

    return wrapper


class ClientApp(SceneView, LinkMixin):
    """The dashboard of one client.

    Args:
        server: the viser server.
        client: the client handle (its own scene and GUI).
        catalog: the shared data catalog.
        build_gui: build the panels (tests may drive a headless app without them).
        settings: ``PipelineSettings`` of the session (default: the pipeline's defaults).
        table1: the dashboard's background Table 1 (``cobev_app.paper.LiveTable1``) that the
            Paper tab shows, or None.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        client: viser.ClientHandle,
        catalog: Catalog,
        build_gui: bool = True,
        settings=None,
        table1=None,
    ) -> None:
        self.server = server
        self.table1 = table1
        self.client = client
        self.catalog = catalog
        self.session = Session(catalog, settings)
        self.layers: Layers | None = None
        self.errors: list[str] = []
        self.lock = threading.RLock()
        self.ready = False
        self._link_too_long = False  # LinkMixin.sync_url: the "too large" notice said once
        self._panel_cond = threading.Condition()
        self._panel_dirty = False
        self._panel_stamp = 0.0
        self._busy = 0  # exclusive actions running or waiting for the lock
        self._idle_since = 0.0  # when the last one ended
        self._panel_worker: threading.Thread | None = None
        self.timings: dict[str, float] = {}
        self.follow_ego = False
        self.rays_all = False
        self.auto_follow = False
        self.playing = False
        self.speed = 1.0
        self.user_camera = False
        self.selected: int | None = None
        self._gizmos: dict[int, viser.TransformControlsHandle] = {}
        self._keepers: list[viser.GlbHandle] = []  # SceneView._keep_programs
        # SceneView._played: the chosen plan last drawn ((T, 3) world poses, candidate) and the
        # last played view ((view id, candidate), view, played view).
        self._plan: tuple[np.ndarray, int] | None = None
        self._played_last: tuple | None = None
        self._drag_pending: dict[int, tuple[float, float, float]] = {}
        self._drag_lock = threading.Lock()
        self._rescale_cond = threading.Lock()  # the ribbons' scale (SceneView._rescale_ribbons)
        self._rescale_px: float | None = None
        self._rescale_busy = False
        self.panels = None
        # Every material of the dashboard is unlit: the environment map lights nothing, yet
        # costs a software-WebGL frame about 17 ms of 150 (identical pixels without it).
        client.scene.configure_environment_map(None)
        client.camera.on_update(self._on_camera)
        client.scene.on_click()(self._on_agent_click)  # anywhere on the canvas
        if build_gui:
            from cobev_app.panels import Panels

            self.panels = Panels(self)

    # ------------------------------------------------------------------ helpers
    def notify(self, title: str, body: str, color: str | None = None) -> None:
        try:
            self.client.add_notification(title, body, auto_close_seconds=8.0, color=color)
        except Exception:  # noqa: BLE001 - a closed connection must not raise again
            log.debug("notification to a closed client dropped")

    # ------------------------------------------------------------------ actions (named callbacks)
    @guarded
    def on_load(self, entry: ScenarioEntry, auto: bool = False) -> None:
        """Open a scenario from the index (``auto``: opened for the user, not by them; kept as
        ``auto_follow`` until the user acts; nothing replaces it while the index grows)."""
        self.auto_follow = bool(auto)
        self.session.load(entry)
        self.selected = None
        self._plan = self._played_last = None  # the last scenario's plan never plays here
        if self.panels is not None:
            self.panels.story.step = None
        for i in list(self._gizmos):
            self._drop_gizmo(i)
        self.redraw("all")
        self._refresh_panels("all")
        self.ready = True
        self.sync_url()

    @guarded
    def on_step_critical(self, step: int) -> None:
        """Open the next (+1) or previous (-1) scenario of the filtered ranked list."""
        rows = self.panels.rows() if self.panels is not None else self.catalog.entries()
        if not rows:
            raise ValueError("no scenario matches the filters")
        cur = self.session.entry
        i = rows.index(cur) if cur in rows else -1
        self.on_load(rows[(i + step) % len(rows)])

    @guarded
    def on_time(self, t: int) -> None:
        """Move to time offset ``t`` (frames from frame0)."""
        self.session.set_time(whole_number("time", t, T_MIN, T_MAX))
        with self.client.atomic():  # the scene, the clock and the URL in one message window
            self.redraw("frame")
            if self.panels is not None:
                set_markdown(self.panels.clock, clock_markdown(
                    self.session.scenario0.frame0, self.session.t
                ))
            self.sync_url()
        self.client.flush()

    @guarded
    def on_step_time(self, step: int) -> None:
        t = self.session.t + step
        if t > T_MAX:
            t = T_MIN
        elif t < T_MIN:
            t = T_MAX
        with self.client.atomic():  # the time slider joins the same window
            self.on_time(t)
            self._refresh_panels("time")
        self.client.flush()

    @guarded
    def on_toggle_comm(self, agent: int, on: bool) -> None:
        self.session.set_comm(agent, on)
        self.redraw("result", moved=False)
        if self.panels is not None:
            self.panels.sync_num_comm()

    @guarded
    def on_num_comm(self, n: int) -> None:
        self.session.set_num_comm(whole_number("number of communicators", n, 0,
                                               len(self.session.comm_choices)))
        self.redraw("result", moved=False)
        self._refresh_panels("comm")

    @guarded
    def on_mode(self, mode: str) -> None:
        self.session.set_mode(mode)
        self.redraw("result", moved=False)

    @guarded
    def on_selection(self, rule: str) -> None:
        self.session.set_selection(rule)
        self.redraw("result", moved=False)

    @guarded
    def on_extraction(self, strategy: str) -> None:
        self.session.set_extraction(strategy)
        self.redraw("result", moved=False)

    @guarded
    def on_layer(self, layer: str, visible: bool) -> None:
        if layer not in LAYERS:
            raise KeyError(f"unknown layer {layer!r}")
        self.layers.set_visible(layer, visible)
        if visible and layer in ("forecast", "sdf", "labels", "links"):
            self.redraw("result", moved=False)  # hidden layers are not kept up to date
        if self.panels is not None:
            self.panels.story.refresh_legend()

    @guarded
    def on_rays_all(self, on: bool) -> None:
        """Rays and shadow of every communicator switched on (default: the ego and the
        communicators it links to)."""
        self.rays_all = bool(on)
        self.redraw("frame")

    @guarded
    def on_add_occluder(self) -> None:
        self.session.add_occluder()
        self.redraw("result")
        self._refresh_panels("edit")

    @guarded
    def on_add_pedestrian(self) -> None:
        self.session.add_pedestrian()
        self.redraw("result")
        self._refresh_panels("edit")

    @guarded
    def on_remove_placed(self, index: int) -> None:
        self.session.remove_placed(index)
        self.redraw("result")
        self._refresh_panels("edit")

    @guarded
    def on_move_placed(self, index: int, x: float, y: float, yaw: float) -> None:
        """Move placed agent ``index`` so its frame0 pose is (x, y, yaw), world frame (refused,
        changing nothing, unless finite and near the ego: ``cobev_app.link.check_pose``)."""
        x, y, yaw = check_pose(self.session, x, y, yaw, what="move")
        self.session.move_placed(whole_number("agent", index, 0,
                                              len(self.session.state.placed) - 1), x, y, yaw)
        self.redraw("result")

    @guarded(exclusive=False)
    def on_drag_placed(self, index: int, x: float, y: float, yaw: float) -> None:
        """A gizmo drag update: coalesced, so only the latest pose of a burst is computed (a
        pose that is not finite or not near the ego is refused before it is queued)."""
        self._drag_pending[index] = check_pose(self.session, x, y, yaw, what="drag")
        while self._drag_pending:
            if not self._drag_lock.acquire(blocking=False):
                return  # the running drag loop picks up the pending pose
            try:
                while self._drag_pending:
                    i, pose = self._drag_pending.popitem()
                    with self.lock:
                        self.session.move_placed(i, *pose, gesture=True)
                        self.redraw("result")
            finally:
                self._drag_lock.release()

    @guarded
    def on_generate_adversarial(self, seed: int = 0) -> bool:
        """An occluder + pedestrian from the constructive generator (``generate_augmentation``);
        when none fits, one sentence says why (``no_augmentation_sentence``). True on success."""
        from cobev.scenarios.augment import AugmentationError

        seed = whole_number("seed", seed, 0, 2**32 - 1)
        try:
            aug = self.session.generate_adversarial(seed)
        except AugmentationError as exc:
            log.info("no adversarial augmentation: %s", exc)
            self.notify("No adversarial augmentation", no_augmentation_sentence(exc),
                        color="yellow")
            return False
        self.redraw("result")
        self._refresh_panels("edit")
        self.notify("Adversarial augmentation", self.augmentation_outcome(aug), color="green")
        return True

    def augmentation_outcome(self, aug) -> str:
        """What the generated occluder and pedestrian do to the decisions, in one sentence
        ("added occluder A2 hiding pedestrian PA2: the ego alone now collides with PA2 (never
        seen) after 0.6 s; uncertainty-aware fusion with 2 links is safe"): the generator checks
        the recorded path, not the ego's plan, so success is not assumed."""
        from cobev.pipeline import MODE_LABELS
        from cobev_app.results import PAPER_MODE, decision, plan_phrase

        alone, fused = decision(self.session, "ego"), decision(self.session, PAPER_MODE)
        head = f"added occluder {aug.occluder_id} hiding pedestrian {aug.pedestrian_id}"
        ego = ("the ego alone stays safe (its plan brakes or steers clear)" if alone.safe
               else f"the ego alone now {plan_phrase(alone)}")
        talk = f" with {fused.links} link(s)" if fused.links else " (no supporter linked)"
        mode = MODE_LABELS[PAPER_MODE]
        return f"{head}: {ego}; {mode}{talk} {'is safe' if fused.safe else plan_phrase(fused)}."

    @guarded
    def on_undo(self) -> None:
        if not self.session.undo():
            self.notify("Undo", "nothing to undo")
            return
        self.redraw("result")
        self._refresh_panels("all")

    @guarded
    def on_redo(self) -> None:
        if not self.session.redo():
            self.notify("Redo", "nothing to redo")
            return
        self.redraw("result")
        self._refresh_panels("all")

    @guarded
    def on_follow_ego(self, on: bool) -> None:
        """Follow the ego: frame it now, then move the camera with it at every time step."""
        self.follow_ego = bool(on)
        if on:
            self.frame_camera("ego")
            self._follow_xy = None
            self.redraw("frame")

    @guarded
    def on_frame(self, what: str = "ego") -> None:
        """The "Frame ego" / "Frame scene" presets (top-down, fitted beside the panels)."""
        if what not in ("ego", "scene"):
            raise ValueError(f"unknown framing {what!r}; ego or scene")
        self.frame_camera(what)

    @guarded
    def on_select_at(self, x: float, y: float) -> None:
        """Select the agent whose box holds the world point (x, y) at the current frame (the
        nearest within 2 m otherwise; nothing when none is that close)."""
        view = self.session.frame_view()
        self.selected = pick_agent(view, np.array([x, y]))
        placed = self.session.state.placed
        n_base = self.session.base.num_agents
        if self.panels is not None and self.selected is not None and self.selected >= n_base:
            tid = str(self.session.recording.track_ids[self.selected])
            opts = [f"{p.track_id} ({p.kind}, {p.origin})" for p in placed]
            hit = [o for o in opts if o.split(" ")[0] == tid]
            if hit:
                self.panels.placed.value = hit[0]
                self._refresh_panels("pose")
        self.redraw("frame")
        self._refresh_panels("select")

    def selection_markdown(self) -> str:
        """Id, role, speed and whether the ego saw the selected agent."""
        a = self.selected
        if a is None:
            return "*nothing selected (click an agent)*"
        s = self.session
        view = s.frame_view()
        where = {int(k): i for i, k in enumerate(view.agent_index)}
        rec = s.recording
        st = rec.state_at(a, view.frame)
        speed = "absent at this frame" if st is None else f"{float(np.hypot(st[3], st[4])):.1f} m/s"
        role = view.roles[where[a]] if a in where else "absent"
        role = {"comm": "communicator (on)", "idle": "could communicate (off)"}.get(role, role)
        seen = "no, never seen in the 3 s observed" if s.unseen()[a] else "yes"
        if a == s.scenario0.ego:
            seen = "- (it is the ego)"
        return (
            f"**selected {md(rec.track_ids[a])}**: {md(role)}, {speed} at frame {view.frame}; "
            f"seen by the ego: {seen}"
        )

    @guarded
    def on_story_step(self, index: int) -> None:
        """Step ``index`` of the guided sequence (``cobev_app.story.STEPS``): its mode, rays and
        layers; the camera stays where it is."""
        from cobev_app.story import STEPS

        step = STEPS[int(index)]
        self.session.set_mode(step.mode)
        self.rays_all = step.rays_all
        for layer, on in step.layers:
            self.layers.set_visible(layer, on)
        if self.panels is not None:
            self.panels.story.step = int(index)
        self.redraw("result")
        self._refresh_panels("layers")
        self._refresh_panels("all")
        self.sync_url()

    @guarded
    def on_playback_speed(self, speed: float) -> None:
        if not 0.05 <= float(speed) <= 10.0:
            raise ValueError(f"playback speed must be within 0.05..10, got {speed}")
        self.speed = float(speed)

    @guarded(exclusive=False)
    def on_play(self, on: bool) -> None:
        """Play the window at 10 Hz in a background thread (looping), or pause."""
        self.playing = bool(on)
        if on and not getattr(self, "_player", None):
            self._player = threading.Thread(target=self._play_loop, daemon=True)
            self._player.start()

    def _play_loop(self) -> None:
        try:
            while self.playing:
                t0 = time.perf_counter()
                self.on_step_time(+1)
                time.sleep(max(0.0, 0.1 / self.speed - (time.perf_counter() - t0)))
        except Exception as exc:  # noqa: BLE001 - a background thread ends with word, not silently
            log.exception("playback stopped")
            self.playing = False
            self.notify("Playback stopped", str(exc), color="red")
        finally:
            self._player = None

    @guarded
    def on_export_zip(self) -> bytes:
        from cobev_app.export import scenario_zip

        data, name = scenario_zip(self.session)
        self.client.send_file_download(name, data)
        return data

    @guarded
    def on_export_playback(self, fmt: str = "html") -> bytes:
        from cobev_app.export import playback

        data, name = playback(self.session, fmt)
        self.client.send_file_download(name, data)
        return data

    def close(self) -> None:
        """The client left: stop playback, stop touching its widgets, and release the session's
        stage cache (forecasts are MBs each; viser may keep the app reachable a while longer)."""
        self.playing = False
        self.closed = True
        self.panels = None
        cond = getattr(self, "_panel_cond", None)
        if cond is not None:  # the results-panel worker exits now, not at its next poll
            with cond:
                cond.notify_all()
        session = getattr(self, "session", None)
        if session is not None:
            session.cache.clear()


def whole_number(what: str, value, lo: int, hi: int) -> int:
    """``value`` as an int when it is a whole number within ``lo..hi`` (a client's slider,
    number box or a test); else a ValueError naming it (no NaN, no 1e308 silently clipped)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{what} {str(value)[:40]!r} is not a number")
    v = float(value)
    if not np.isfinite(v) or v != int(v):
        raise ValueError(f"{what} {v} is not a whole number")
    if not lo <= int(v) <= hi:
        raise ValueError(f"{what} {int(v) if abs(v) < 1e15 else v:g} is outside {lo}..{hi}")
    return int(v)
