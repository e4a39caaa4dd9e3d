"""One connected browser: its session, its scene, its camera, its panels, and the named
callbacks.

Every user action is a method ``on_*`` here; the GUI widgets call them and so do the tests.
Each is wrapped by :func:`guarded`: an exception becomes a notification for that client and is
logged; the server keeps running. Redraws happen inside ``client.atomic()`` so a client sees one
consistent update.

A :class:`ClientApp` is composed of components, each made here with what it needs:

- ``session`` (``cobev_app.model.session.Session``): the state, the undo stack and the calls
  into ``cobev``;
- ``canvas`` (``cobev_app.view.Canvas``): the scene layers and gizmos;
- ``camera`` (``cobev_app.camera_control.CameraControl``): presets, reset view, follow;
- ``address`` (``cobev_app.address.AddressBar``): the shareable link in the address bar;
- ``results_worker`` (``cobev_app.gui.worker.ResultsWorker``): the results panel's refresh
  off the event-to-scene path;
- ``plan_worker`` (``cobev_app.gui.worker.PlanWorker``): a drag's pipeline run off the
  client's lock, the newest pose only;
- ``panels`` (``cobev_app.gui.panels.Panels``, None without a GUI): the widgets.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
import traceback

import numpy as np
import viser

from cobev.pipeline import MODES
from cobev.scenarios.augment import AugmentationError
from cobev_app.address import AddressBar, restore_extras, view_extras
from cobev_app.camera_control import CameraControl
from cobev_app.gui.panels import Panels, clock_markdown
from cobev_app.gui.worker import PlanJob, PlanWorker, ResultsWorker
from cobev_app.model.candidate_info import candidate_info, hit_phrase, pick_candidate
from cobev_app.model.catalog import Catalog, ScenarioEntry
from cobev_app.model.edits import no_augmentation_sentence
from cobev_app.model.export import commonroad_zip, scenario_zip
from cobev_app.model.link import LinkState, check_link, check_pose, find_entry
from cobev_app.model.playlist import OutcomeIndex
from cobev_app.model.results import augmentation_outcome, compared_plans
from cobev_app.model.session import Session
from cobev_app.model.state import T_MAX, T_MIN
from cobev_app.model.story import STEPS, choose_opening
from cobev_app.model.textsafe import set_markdown, visible
from cobev_app.render.layers import LAYERS, Layers
from cobev_app.render.playback import playback
from cobev_app.view import Canvas, pick_agent

log = logging.getLogger("cobev.app")


#: Actions that do not mean the user took over the view (see ``ClientApp.auto_follow``).
_PASSIVE = ("on_load", "on_layer", "on_export_zip", "on_export_commonroad", "on_export_playback",
            "on_playback_speed")


def guarded(method=None, *, exclusive: bool = True):
    """Run ``method``; on error notify the client and return None (never raise).

    ``exclusive``: hold the app's lock, so one client's actions run one at a time (viser calls
    callbacks from a thread pool); it first waits while the plan worker computes a drag's
    pipeline run (``PlanWorker.wait_computed``), so an action right after a drag reuses its
    forecasts instead of computing them a second time beside it.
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
            self.results_worker.action_begins()
            try:
                self.plan_worker.wait_computed()
                with self.lock:
                    return method(self, *args, **kwargs)
            finally:
                self.results_worker.action_ends()
        except Exception as exc:  # noqa: BLE001 - the server must survive any user action
            log.warning("action %s failed: %s\n%s", method.__name__, exc, traceback.format_exc())
            self.errors.append(f"{method.__name__}: {exc}")
            self.notify("Action failed", f"{method.__name__}: {exc}", color="red")
            return None

    return wrapper


class ClientApp:
    """The dashboard of one client (its components: the module docstring).

    Args:
        server: the viser server.
        client: the client handle (its own scene and GUI).
        catalog: the shared data catalog.
        build_gui: build the panels (tests may drive a headless app without them).
        settings: ``PipelineSettings`` of the session (default: the pipeline's defaults).
        table1: the dashboard's background Table 1 (``cobev_app.model.paper.LiveTable1``) that
            the Paper tab shows, or None.
        outcomes: the outcome classes of the playlist (``cobev_app.model.playlist.OutcomeIndex``,
            shared by the server's clients); None: the client's own.

    Attributes:
        errors: every failed action's message, in order (tests read them).
        ready: a scenario has been loaded.
        timings: seconds of the last redraw of each kind (``all``, ``result``, ``frame``, and
            ``scene``: an edit's first window); for a drag (``on_drag_placed``) ``scene`` runs
            from the pose's arrival to its first window sent, ``plan`` from its arrival to its
            plan window sent (the pipeline's result drawn), ``pipeline`` the run itself.
        drawn: the pipeline result the scene last drew (None before one).
        follow_ego, rays_all, selected: what the user chose to see (the camera follows the ego;
            every sensor's rays; the agent selected by a click).
        candidate: the candidate picked (Talk -> Candidate, or a click on its line), None.
        compare_with: the compare view's second mode (``cobev_app.model.results.second_mode``;
            the view is the ``compare`` layer).
        auto_follow: the open scenario was opened for the user, who has not acted since.
        playing, speed, player: playback on, its speed (1 = 10 Hz), its thread.
        closed: the client left.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        client: viser.ClientHandle,
        catalog: Catalog,
        build_gui: bool = True,
        settings=None,
        table1=None,
        outcomes=None,
    ) -> None:
        self.server = server
        self.table1 = table1
        self.client = client
        self.catalog = catalog
        self.session = Session(catalog, settings)
        self.outcomes = outcomes if outcomes is not None else OutcomeIndex(catalog, settings)
        self.errors: list[str] = []
        self.lock = threading.RLock()
        self.ready = False
        self.timings: dict[str, float] = {}
        self.drawn = None
        self.follow_ego = False
        self.rays_all = False
        self.compare_with = "ego"
        self.auto_follow = False
        self.playing = False
        self.speed = 1.0
        self.player: threading.Thread | None = None
        self.selected: int | None = None
        self.candidate: int | None = None
        self.closed = False
        self._drag_pending: dict[int, tuple[tuple[float, float, float], float]] = {}
        self._drag_lock = threading.Lock()
        self.results_worker = ResultsWorker(self.lock, self._refresh_results)
        self.plan_worker = PlanWorker(self.lock, self._publish_plan,
                                      self.results_worker.action_begins,
                                      self.results_worker.action_ends, self._plan_failed)
        self.address = AddressBar(client, self.session, self.notify,
                                  lambda: view_extras(self))
        self.canvas = Canvas(client, self.session, self.on_select_at, self.on_drag_placed)
        self.camera = CameraControl(client, self.session, self.canvas, self.lock)
        self.panels: Panels | None = None
        if build_gui:
            self.panels = Panels(self)

    @property
    def layers(self) -> Layers | None:
        """The scene layers of the open scenario (``Canvas.layers``)."""
        return self.canvas.layers

    # ------------------------------------------------------------------ helpers
    def notify(self, title: str, body: str, color: str | None = None) -> None:
        try:
            self.client.add_notification(title, body, auto_close_seconds=8.0, color=color)
        except Exception:  # noqa: BLE001 - a closed connection must not raise again
            log.debug("notification to a closed client dropped")

    # ------------------------------------------------------------------ drawing
    def redraw(self, what: str = "all", moved: bool = True) -> None:
        """Redraw the scene for the session's state: ``all`` (a new scenario: every layer and
        the camera), ``result`` (an edit) or ``frame`` (a time step), in one window with the
        camera (``Canvas.draw``, ``CameraControl``).

        ``moved``: for ``result``, whether the edit changed what the simulator sees (an agent
        added, moved or removed): then what it alone decides is sent first
        (``Canvas.draw_scene_first``). A communicator or mode change leaves the scene as it is
        and sends one window."""
        t0 = time.perf_counter()
        s, canvas, camera = self.session, self.canvas, self.camera
        with s.lock:
            if self.selected is not None and self.selected >= s.recording.num_agents:
                self.selected = None  # a removed (or undone) added agent is not selected
            view = s.frame_view()
            if what == "result" and moved and canvas.layers is not None:
                canvas.draw_scene_first(view, self.rays_all)
                self.timings["scene"] = time.perf_counter() - t0
            result = s.result(all_modes=False)
            plans = (compared_plans(s, self.compare_with)
                     if canvas.layers is not None and canvas.layers.visible["compare"] else None)
            with self.client.atomic():
                view = canvas.draw(view, result, reset=what == "all", gizmos=what != "frame",
                                   rays_all=self.rays_all, selected=self.selected, plans=plans)
                self.drawn = result
                if what == "all":
                    camera.restart_follow()
                    camera.frame("ego")
                if self.follow_ego and s.scenario0.ego in view.agent_index:
                    camera.follow(view.xy[list(view.agent_index).index(s.scenario0.ego)])
                if what != "all":  # "all" framed the ego, which set the reset view too
                    camera.put_reset_view(camera.fit("ego"))
        # Send the window now: viser otherwise holds a finished window up to a frame
        # (1/60 s) before it sends it (nested in a caller's atomic block, the caller flushes).
        self.client.flush()
        self.timings[what] = time.perf_counter() - t0
        if what != "frame":
            self._refresh_panels("result")

    def _refresh_panels(self, what: str = "all") -> None:
        if self.panels is None:
            return
        if what != "result":
            self.panels.refresh(what)
            return
        # The results panel needs every mode (ego* forecasts once more): off the
        # event-to-scene path, once the edits pause (ResultsWorker).
        self.results_worker.request()

    def _refresh_results(self) -> None:
        """What the results worker runs (under the lock): the results panel, and the address
        bar follows every edit."""
        if self.panels is not None:
            self.panels.refresh("result")
            self.address.sync_url()

    def flush_panels(self, timeout_s: float = 10.0) -> None:
        """Wait until a drag's pending plan window and then a pending results-panel refresh
        have run (tests, benchmarks)."""
        self.plan_worker.settle(timeout_s)
        self.results_worker.flush(timeout_s)

    # ------------------------------------------------------------------ actions (named callbacks)
    @guarded
    def on_load(self, entry: ScenarioEntry, auto: bool = False) -> None:
        """Open a scenario from the index (``auto``: opened for the user, not by them; kept as
        ``auto_follow`` until the user acts; nothing replaces it while the index grows)."""
        self.auto_follow = bool(auto)
        self.session.load(entry)
        self.selected = None
        self.candidate = None  # the new scenario's layers draw no picked line
        self.canvas.forget_plan()  # the last scenario's plan never plays here
        self.canvas.editing = None  # no gizmo until an added agent is picked for editing
        if self.panels is not None:
            self.panels.story.step = None
        self.canvas.drop_gizmos()
        self.redraw("all")
        self._refresh_panels("all")
        self.ready = True
        self.address.sync_url()

    @guarded
    def on_step_critical(self, step: int) -> None:
        """Open the next (+1) or previous (-1) scenario of the filtered ranked list."""
        rows = self.panels.scenarios.rows() if self.panels is not None else self.catalog.entries()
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
                set_markdown(self.panels.scenarios.clock, clock_markdown(
                    self.session.scenario0.frame0, self.session.t
                ))
            self.address.sync_url()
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
            self.panels.talk.sync_num_comm()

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
        if visible and layer in ("forecast", "sdf", "labels", "links", "compare"):
            self.redraw("result", moved=False)  # hidden layers are not kept up to date
        if self.panels is not None:
            self.panels.story.refresh_legend()
            if layer == "compare":
                self.panels.talk.refresh_compare()
                self.panels.scenarios.refresh_timeline()
        if layer == "compare":
            self.address.sync_url()

    @guarded
    def on_compare(self, on: bool, mode: str | None = None) -> None:
        """The compare view on or off: the selected mode's chosen plan (blue) and ``mode``'s
        (orange; default the last asked, first the ego alone), each with its outcome
        (``cobev_app.model.results.compared_plans``)."""
        if self.layers is None:
            raise ValueError("open a scenario first")
        if mode is not None:
            if mode not in MODES:
                raise ValueError(f"unknown mode {str(mode)[:40]!r}; modes: {', '.join(MODES)}")
            self.compare_with = mode
        self.layers.set_visible("compare", bool(on))
        self.redraw("result", moved=False)
        if self.panels is not None:
            self.panels.story.refresh_legend()
            self.panels.layers.refresh()
            self.panels.talk.refresh_compare()
        self.address.sync_url()

    @guarded
    def on_rays_all(self, on: bool) -> None:
        """Rays and shadow of every communicator switched on (default: the ego and the
        communicators it links to)."""
        self.rays_all = bool(on)
        self.redraw("frame")

    @guarded
    def on_add_occluder(self) -> None:
        p = self.session.add_occluder()
        self.selected = self.session.recording.index_of(p.track_id)  # "selected" names it
        self.canvas.editing = len(self.session.state.placed) - 1  # its gizmo, the fields
        self.redraw("result")
        self._refresh_panels("edit")

    @guarded
    def on_add_pedestrian(self) -> None:
        p = self.session.add_pedestrian()
        self.selected = self.session.recording.index_of(p.track_id)  # "selected" names it
        self.canvas.editing = len(self.session.state.placed) - 1
        self.redraw("result")
        self._refresh_panels("edit")

    @guarded
    def on_remove_placed(self, index: int) -> None:
        self.session.remove_placed(index)
        self.canvas.editing = None
        if self.selected is not None and self.selected >= self.session.base.num_agents:
            self.selected = None  # the added agents' indices moved
        self.redraw("result")
        self._refresh_panels("edit")

    @guarded
    def on_move_placed(self, index: int, x: float, y: float, yaw: float) -> None:
        """Move placed agent ``index`` so its frame0 pose is (x, y, yaw), world frame (refused,
        changing nothing, unless finite and near the ego: ``cobev_app.model.link.check_pose``)."""
        x, y, yaw = check_pose(self.session, x, y, yaw, what="move")
        self.session.move_placed(whole_number("agent", index, 0,
                                              len(self.session.state.placed) - 1), x, y, yaw)
        self.redraw("result")

    @guarded(exclusive=False)
    def on_drag_placed(self, index: int, x: float, y: float, yaw: float) -> None:
        """A gizmo drag update (a pose that is not finite or not near the ego is refused before
        it is queued). Latest wins twice: the poses that arrive while one is applied are
        coalesced to the newest, and each applied pose sends its first window at once
        (:meth:`_drag_step`) and hands its pipeline run to the plan worker, which runs the
        newest one only, off the lock, and sends its plan window (:meth:`_publish_plan`)."""
        pose = check_pose(self.session, x, y, yaw, what="drag")
        self._drag_pending[index] = (pose, time.perf_counter())
        while self._drag_pending:
            if not self._drag_lock.acquire(blocking=False):
                return  # the running drag loop picks up the pending pose
            try:
                while self._drag_pending:
                    i, (pose, t_edit) = self._drag_pending.popitem()
                    self._drag_step(i, pose, t_edit)
            finally:
                self._drag_lock.release()

    def _drag_step(self, index: int, pose: tuple[float, float, float], t_edit: float) -> None:
        """Apply one drag pose: the move, its first window (``Canvas.draw_scene_first``: boxes,
        shadows, rays; the plan drawn so far stays), and its pipeline run queued in the plan
        worker (``Session.result_job``: the very value ``Session.result`` then returns)."""
        s = self.session
        self.results_worker.action_begins()
        try:
            with self.lock:
                s.move_placed(index, *pose, gesture=True)
                if self.canvas.layers is None:  # nothing drawn yet: one whole redraw
                    self.redraw("result")
                    return
                with s.lock:
                    view = s.frame_view()
                    self.canvas.draw_scene_first(view, self.rays_all)
                    self.timings["scene"] = time.perf_counter() - t_edit
                    job = PlanJob((s.entry, s.state), s.result_job(all_modes=False), t_edit)
                self.plan_worker.request(job)
        finally:
            self.results_worker.action_ends()

    def _publish_plan(self, job: PlanJob, result) -> None:
        """The plan worker's result (under the lock): drawn as the scene's plan window while
        the client is still in the state it was computed for (``redraw`` asks the session,
        which returns the value the job cached); a stale one is dropped (a newer job
        follows)."""
        s = self.session
        if self.closed or job.token[0] is not s.entry or job.token[1] is not s.state:
            return
        self.redraw("result", moved=False)
        self.timings["plan"] = time.perf_counter() - job.t_edit
        self.timings["pipeline"] = self.plan_worker.compute_s

    def _plan_failed(self, job: PlanJob, exc: Exception) -> None:
        """A drag's pipeline run or its window failed: the client is told, like any action."""
        self.errors.append(f"on_drag_placed: {exc}")
        self.notify("Action failed", f"on_drag_placed: {exc}", color="red")

    @guarded
    def on_generate_adversarial(self, seed: int = 0) -> bool:
        """An occluder + pedestrian from the constructive generator (``generate_augmentation``);
        when none fits, one sentence says why (``no_augmentation_sentence``). True on success."""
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
        self.notify("Adversarial augmentation", augmentation_outcome(self.session, aug),
                    color="green")
        return True

    @guarded
    def on_undo(self) -> None:
        if not self.session.undo():
            self.notify("Undo", "nothing to undo")
            return
        if self.selected is not None and self.selected >= self.session.recording.num_agents:
            self.selected = None  # an added agent that is gone again
        self.redraw("result")
        self._refresh_panels("all")

    @guarded
    def on_redo(self) -> None:
        if not self.session.redo():
            self.notify("Redo", "nothing to redo")
            return
        if self.selected is not None and self.selected >= self.session.recording.num_agents:
            self.selected = None  # an added agent that is gone again
        self.redraw("result")
        self._refresh_panels("all")

    @guarded
    def on_follow_ego(self, on: bool) -> None:
        """Follow the ego: frame it now, then move the camera with it at every time step."""
        self.follow_ego = bool(on)
        if on:
            self.camera.frame("ego")
            self.camera.restart_follow()
            self.redraw("frame")

    @guarded
    def on_frame(self, what: str = "ego") -> None:
        """The "Frame ego" / "Frame scene" presets (top-down, fitted beside the panels)."""
        if what not in ("ego", "scene"):
            raise ValueError(f"unknown framing {what!r}; ego or scene")
        self.camera.frame(what)

    @guarded
    def on_select_at(self, x: float, y: float) -> None:
        """Select the agent whose box holds the world point (x, y) at the current frame (the
        nearest within 2 m otherwise; nothing when none is that close)."""
        view = self.session.frame_view()
        self.selected = pick_agent(view, np.array([x, y]))
        if self.selected is None and self.layers is not None and self.layers.visible["candidates"]:
            hit = pick_candidate(self.session.result(all_modes=False), np.array([x, y]))
            if hit is not None:  # no agent there, a candidate's line: pick it
                self.on_pick_candidate(hit, told=True)
        placed = self.session.state.placed
        n_base = self.session.base.num_agents
        # An added agent clicked is the one edited (its gizmo); anything else: no gizmo.
        self.canvas.editing = (self.selected - n_base if self.selected is not None
                               and self.selected >= n_base else None)
        if self.panels is not None and self.selected is not None and self.selected >= n_base:
            tid = str(self.session.recording.track_ids[self.selected])
            opts = [f"{p.track_id} ({p.kind}, {p.origin})" for p in placed]
            hit = [o for o in opts if o.split(" ")[0] == tid]
            if hit:
                self.panels.edit.placed.value = hit[0]
                self._refresh_panels("pose")
        self.redraw("frame")
        self._refresh_panels("select")

    @guarded
    def on_pick_candidate(self, index: int | None, told: bool = False) -> None:
        """Pick candidate ``index`` (None: none): drawn cyan on the canvas, its rank, scores
        and collisions in Talk -> Candidate (``told``: also in a notification, for a click on
        the canvas)."""
        s = self.session
        res = s.result(all_modes=False)
        if index is not None:
            index = whole_number("candidate", index, 0, len(res.ranking) - 1)
        self.candidate = index
        if self.layers is not None:
            with self.client.atomic():
                self.layers.draw_picked(None if index is None else res.candidates_world[index],
                                        res.forecasts[res.scenario.ego].pose[:2])
            self.client.flush()
        if self.panels is not None:
            self.panels.talk.refresh_candidate()
            self.panels.talk.plots.refresh(s, self.outcomes.snapshot(), index)
        if told and index is not None:
            info = candidate_info(s, index)
            fate = ("safe" if info.safe else "collides with "
                    + "; ".join(hit_phrase(h, visible) for h in info.hits))
            self.notify(f"Candidate {index}", f"rank {info.rank} of {info.count}, fused score "
                        f"{info.fused:.2f}, {fate} (Talk -> Candidate)")

    @guarded
    def on_edit_placed(self, index: int) -> None:
        """Placed agent ``index`` is the one edited (the Edit tab's "Added agents"): its gizmo
        is drawn, no other."""
        self.canvas.editing = whole_number("agent", index, 0, len(self.session.state.placed) - 1)
        self.redraw("frame")

    @guarded
    def on_story_step(self, index: int) -> None:
        """Step ``index`` of the guided sequence (``cobev_app.model.story.STEPS``): its mode,
        rays and layers; the camera stays where it is."""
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
        self.address.sync_url()

    @guarded
    def on_playback_speed(self, speed: float) -> None:
        if not 0.05 <= float(speed) <= 10.0:
            raise ValueError(f"playback speed must be within 0.05..10, got {speed}")
        self.speed = float(speed)

    @guarded(exclusive=False)
    def on_play(self, on: bool) -> None:
        """Play the window at 10 Hz in a background thread (looping), or pause."""
        self.playing = bool(on)
        if on and self.player is None:
            self.player = threading.Thread(target=self._play_loop, daemon=True)
            self.player.start()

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
            self.player = None

    @guarded
    def on_export_zip(self) -> bytes:
        data, name = scenario_zip(self.session)
        self.client.send_file_download(name, data)
        return data

    @guarded
    def on_export_commonroad(self) -> bytes:
        """The window as a CommonRoad zip download (``cobev_app.model.export.commonroad_zip``;
        without the ``[commonroad]`` extra the notification says how to install it)."""
        data, name = commonroad_zip(self.session)
        self.client.send_file_download(name, data)
        return data

    @guarded
    def on_export_playback(self, fmt: str = "html") -> bytes:
        data, name = playback(self.session, fmt)
        self.client.send_file_download(name, data)
        return data

    # ------------------------------------------------------------------ the link
    def opening(self):
        """The scenario to open on (chosen by outcome, ``cobev_app.model.story.choose_opening``)."""
        return choose_opening(self.catalog, self.session.base_settings)

    def restore_link(self, link: LinkState, final: bool) -> bool:
        """Open the scenario ``link`` names and apply its state; False while the index does not
        hold it yet (``final``: the index is complete, so a missing scenario is an error)."""
        entry = find_entry(self.catalog, link)
        if entry is None:
            if final:
                self.notify(
                    "Link not restored",
                    f"scenario {link.scene}/{link.recording} frame {link.frame0} ego "
                    f"{link.ego_id} is not in this dashboard's data",
                    color="red",
                )
                return True
            return False
        self.on_load(entry)
        if self.session.entry != entry:  # the load failed (on_load said so)
            return True
        try:
            self.apply_link(link)
        except ValueError as exc:  # refused before anything changed
            log.info("link refused: %s", exc)
            self.notify("Link not restored",
                        f"{exc}; the scenario opened without the link's changes", color="red")
        except Exception as exc:  # noqa: BLE001 - the page goes on with the plain scenario
            log.warning("link not applied: %r", exc, exc_info=True)
            self.notify("Link not restored", f"link: not applicable ({exc})", color="red")
        restore_extras(self, self.address.restored)  # the compare view, the list's filters
        self.address.sync_url()
        return True

    def apply_link(self, link: LinkState) -> None:
        """Apply a link's time, modes, communicators and placed agents to the open scenario.

        Raises:
            ValueError: naming what the scenario refuses (``cobev_app.model.link.check_link``);
                nothing has changed then.
        """
        with self.lock:
            state = check_link(self.session, link)
            self.session.restore(state, link.t)
            self.canvas.drop_gizmos()
            self.redraw("result")
            self.redraw("frame")
            self._refresh_panels("all")
        self.address.sync_url()

    def close(self) -> None:
        """The client left: stop playback, stop touching its widgets, and release the session's
        stage cache (forecasts are MBs each; viser may keep the app reachable a while longer)."""
        self.playing = False
        self.closed = True
        self.panels = None
        self.results_worker.close()  # its thread exits now, not at its next poll
        self.plan_worker.close()
        self.address.close()
        self.camera.close()
        self.session.cache.clear()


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
