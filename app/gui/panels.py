"""The GUI of one client: tabs of controls wired to the named callbacks of ``ClientApp``.

Widgets only call ``cobev_app.on_*``; a programmatic ``handle.value = ...`` (``event.client is None``)
is ignored so refreshing a widget never re-triggers an action.
"""

from __future__ import annotations

import inspect
import logging
import math
import threading
import time

import numpy as np
from viser import _messages

from cobev.pipeline import MODE_LABELS, MODES
from cobev.planning import EXTRACTION_STRATEGIES, SELECTION_RULES
from cobev_app.layers import DEFAULT_HIDDEN, LAYERS
from cobev_app.results import results_markdown
from cobev_app.session import T_MAX, T_MIN
from cobev_app.story import StoryPanel
from cobev_app.textsafe import add_markdown, set_markdown

MAX_LIST = 300
#: Playback speeds offered (1x = 10 frames per second, the recording's rate).
SPEEDS = ("0.25x", "0.5x", "1x", "2x")
_MODE_BY_LABEL = {v: k for k, v in MODE_LABELS.items()}
log = logging.getLogger("cobev.app")


def _tell(event, title: str, body: str) -> None:
    try:
        event.client.add_notification(title, body, auto_close_seconds=8.0, color="red")
    except Exception:  # noqa: BLE001 - a client that is leaving
        log.debug("notification to a closed client dropped")


def _user(fn):
    """Wrap a widget callback: run only for events a user caused; an error becomes a
    notification and a log line, never an exception out of viser's callback."""

    def cb(event) -> None:
        if event.client is not None:
            _safe(fn)(event)

    return cb


def _safe(fn):
    """Wrap a button / command callback: an error becomes a notification and a log line."""

    def cb(event) -> None:
        try:
            fn(event)
        except Exception as exc:  # noqa: BLE001 - the server must survive any client value
            log.warning("GUI callback failed: %r", exc, exc_info=True)
            if getattr(event, "client", None) is not None:
                _tell(event, "Action failed", str(exc) or type(exc).__name__)

    return cb


def gui_value_refusal(impl, value, any_option: bool = False) -> str | None:
    """Why a value a client sent for a widget is refused (None: it is accepted): it must have
    the widget's type (a number for a number or a slider, finite, whole for an integer one,
    within its min..max; a bool for a checkbox; a text among a dropdown's options, any text
    with ``any_option``)."""
    current = impl.value
    props = impl.props
    if isinstance(current, bool):
        return None if isinstance(value, bool) else f"{str(value)[:40]!r} is not true / false"
    if isinstance(current, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{str(value)[:40]!r} is not a number"
        if not math.isfinite(value):
            return f"{value} is not a finite number"
        if isinstance(current, int) and value != int(value):
            return f"{value} is not a whole number"
        lo, hi = getattr(props, "min", None), getattr(props, "max", None)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            shown = "..".join("" if b is None else f"{b:g}" for b in (lo, hi))
            return f"{value:g} is outside {shown}"
        return None
    if isinstance(current, str):
        options = getattr(props, "options", None)
        if not isinstance(value, str):
            return f"{str(value)[:40]!r} is not text"
        if options is not None and not any_option and value not in options:
            return f"{value[:40]!r} is not one of its options"
    return None


def guard_gui_updates(client, gui, loose=()) -> bool:
    """Put a check in front of viser's handler of a client's widget updates (``gui`` is
    ``client.gui``): viser casts the value with the widget's type before any callback runs
    (``float('abc')`` raises there, ``str(None)`` passes as ``'None'``), so a value of the
    wrong type, not finite, out of range or not among a dropdown's options is refused here
    with a notification naming the widget, and viser never sees it. ``loose``: dropdowns whose
    options the server replaces as it goes (the scenario list grows, its ranks shift), where a
    text no longer among them is left to the callback (which ignores it). False where viser's
    handler is not found (then only the callbacks' own checks apply)."""
    loose_ids = {h._impl.uuid for h in loose}
    conn = getattr(client, "_websock_connection", None)
    handlers = getattr(conn, "_incoming_handlers", {}).get(_messages.GuiUpdateMessage, [])
    for k, handler in enumerate(handlers):
        if getattr(handler, "__self__", None) is not gui:
            continue

        async def checked(client_id, message, _inner=handler):
            try:
                handle = gui._gui_input_handle_from_uuid.get(message.uuid)
                why = None
                if handle is not None and isinstance(message.updates, dict):
                    impl = handle._impl
                    unknown = [k for k in message.updates if not hasattr(impl, str(k))]
                    if unknown:
                        why = f"unknown field {str(unknown[0])[:40]!r}"
                    elif "value" in message.updates and not impl.is_button:
                        why = gui_value_refusal(impl, message.updates["value"],
                                                any_option=message.uuid in loose_ids)
                elif handle is not None:
                    why = "malformed update"
            except Exception as exc:  # noqa: BLE001 - refuse what cannot even be checked
                why = f"malformed update ({type(exc).__name__})"
            if why is not None:
                label = getattr(getattr(handle, "_impl", None), "props", None)
                label = getattr(label, "label", None) or "a control"
                log.info("client %s: refused %s: %s", client_id, label, why)
                try:
                    client.add_notification("Value refused", f"{label}: {why}",
                                            auto_close_seconds=8.0, color="red")
                except Exception:  # noqa: BLE001
                    pass
                return
            try:
                out = _inner(client_id, message)
                if inspect.isawaitable(out):
                    await out
            except Exception as exc:  # noqa: BLE001 - viser's own handler failed on a value
                log.warning("widget update failed: %r", exc, exc_info=True)

        handlers[k] = checked
        return True
    return False


class Panels:
    """Builds and refreshes the GUI of ``app`` (a ``ClientApp``)."""

    def __init__(self, app) -> None:
        self.app = app
        gui = app.client.gui
        self.gui = gui
        self._rows: list = []
        self.comm_boxes: dict[int, object] = {}
        self.story = StoryPanel(app)
        self.layer_boxes: dict[str, object] = {}
        self.tabs = gui.add_tab_group()
        self._scenario_tab(self.tabs.add_tab("Scenario", icon="list"))
        self._collab_tab(self.tabs.add_tab("Talk", icon="antenna"))
        self._edit_tab(self.tabs.add_tab("Edit", icon="pencil"))
        self._layers_tab(self.tabs.add_tab("Layers", icon="stack"))
        self._figures_tab(self.tabs.add_tab("Paper", icon="table"))
        self.results = add_markdown(gui, "*loading...*")
        for label, key, step in (("Step forward", "K", +1), ("Step back", "J", -1)):
            cmd = gui.add_command(label, hotkey=key, description=f"time {step:+d} frame")
            cmd.on_trigger(_safe(lambda _e, s=step: app.on_step_time(s)))
        play = gui.add_command("Play / pause", hotkey="P")
        play.on_trigger(_safe(lambda _e: self._set_play(not app.playing)))
        guard_gui_updates(app.client, gui, loose=(self.scenario, self.placed))

    # ------------------------------------------------------------------ tabs
    def _scenario_tab(self, tab) -> None:
        app, gui = self.app, self.gui
        with tab:
            self.progress = gui.add_progress_bar(0.0, animated=True, visible=False)
            self.scene = gui.add_dropdown(
                "Scene", ["all", *app.catalog.scene_names()], initial_value="all"
            )
            self.kind = gui.add_dropdown(
                "Kind", ["all", "original", "augmented"], initial_value="all"
            )
            self.scenario = gui.add_dropdown(
                "Scenario", ["(building index)"], hint="ranked by criticality"
            )
            with gui.add_folder("Critical", expand_by_default=True):
                prev = gui.add_button("Previous critical", icon="arrow-left")
                nxt = gui.add_button("Next critical", icon="arrow-right")
            self.time = gui.add_slider(
                "Time t (frames)",
                T_MIN,
                T_MAX,
                1,
                0,
                marks=((T_MIN, "-3 s"), (0, "0"), (T_MAX, "+1 s")),
            )
            self.clock = add_markdown(gui, "")
            self.play = gui.add_checkbox("Play (P)", False, hint="J / K step one frame")
            self.speed = gui.add_dropdown("Playback speed", SPEEDS, initial_value="1x")
            self.follow = gui.add_checkbox("Follow ego", False)
        self.scene.on_update(_user(lambda e: self.refresh("list")))
        self.kind.on_update(_user(lambda e: self.refresh("list")))
        self.scenario.on_update(_user(lambda e: self._pick(e.target.value)))
        prev.on_click(lambda e: app.on_step_critical(-1))
        nxt.on_click(lambda e: app.on_step_critical(+1))
        self.time.on_update(_user(lambda e: app.on_time(e.target.value)))
        self.play.on_update(_user(lambda e: app.on_play(bool(e.target.value))))
        self.follow.on_update(_user(lambda e: app.on_follow_ego(bool(e.target.value))))
        self.speed.on_update(_user(lambda e: app.on_playback_speed(
            float(str(e.target.value).rstrip("x")) if e.target.value in SPEEDS else math.nan)))

    def _collab_tab(self, tab) -> None:
        app, gui = self.app, self.gui
        with tab:
            self.comm_folder = gui.add_folder("Communicators", expand_by_default=True)
            self.num_comm = gui.add_slider("Number of communicators", 0, 8, 1, 0)
            self.mode = gui.add_dropdown(
                "Fusion mode",
                [MODE_LABELS[m] for m in MODES],
                initial_value=MODE_LABELS["uncertainty"],
            )
            self.rule = gui.add_dropdown(
                "Selection rule", list(SELECTION_RULES), initial_value="more_concerned"
            )
            self.extraction = gui.add_dropdown(
                "Extraction", list(EXTRACTION_STRATEGIES), initial_value="min"
            )
        self.num_comm.on_update(_user(lambda e: app.on_num_comm(e.target.value)))
        self.mode.on_update(
            _user(lambda e: app.on_mode(_MODE_BY_LABEL.get(e.target.value, e.target.value)))
        )
        self.rule.on_update(_user(lambda e: app.on_selection(e.target.value)))
        self.extraction.on_update(_user(lambda e: app.on_extraction(e.target.value)))

    def _edit_tab(self, tab) -> None:
        app, gui = self.app, self.gui
        with tab:
            add_markdown(gui, "Click an agent to inspect it; drag an added agent's gizmo or type "
                             "its pose.")
            self.selected = add_markdown(gui, "*nothing selected*")
            gui.add_button("Add occluder", icon="truck").on_click(lambda e: app.on_add_occluder())
            gui.add_button("Add pedestrian", icon="walk").on_click(
                lambda e: app.on_add_pedestrian()
            )
            self.placed = gui.add_dropdown("Added agents", ["(none)"])
            self.pose_x = gui.add_number("x (m)", 0.0, step=0.1)
            self.pose_y = gui.add_number("y (m)", 0.0, step=0.1)
            self.pose_yaw = gui.add_number("yaw (deg)", 0.0, step=1.0)
            gui.add_button("Remove selected", icon="trash").on_click(
                _safe(lambda e: self._remove())
            )
            gui.add_button("Generate adversarial augmentation", icon="bolt", color="red").on_click(
                _safe(lambda e: app.on_generate_adversarial(self.seed.value))
            )
            self.seed = gui.add_number("Seed", 0, min=0, step=1)
            undo = gui.add_button_group("History", ("Undo", "Redo"))
            undo.on_click(
                _safe(lambda e: app.on_undo() if e.target.value == "Undo" else app.on_redo())
            )
            with gui.add_folder("Export"):
                gui.add_button("Download scenario (.zip)", icon="download").on_click(
                    lambda e: app.on_export_zip()
                )
                gui.add_button("Download playback (.html)", icon="world-download").on_click(
                    lambda e: app.on_export_playback("html")
                )
                gui.add_button("Download playback (.viser)", icon="file-download").on_click(
                    lambda e: app.on_export_playback("viser")
                )
        self.placed.on_update(_user(lambda e: self.refresh("pose")))
        for box in (self.pose_x, self.pose_y, self.pose_yaw):
            box.on_update(_user(lambda e: self._typed_pose()))

    def _placed_index(self) -> int | None:
        names = [p.track_id for p in self.app.session.state.placed]
        tid = str(self.placed.value).split(" ")[0]
        return names.index(tid) if tid in names else None

    def _typed_pose(self) -> None:
        i = self._placed_index()
        if i is None:
            self.app.notify("Edit", "add an occluder or a pedestrian first")
            return
        from cobev_app.link import MAX_YAW_DEG

        yaw = self.pose_yaw.value
        if not isinstance(yaw, (int, float)) or not abs(yaw) <= MAX_YAW_DEG:
            self.app.notify("Value refused", f"yaw (deg): {yaw} is outside "
                            f"-{MAX_YAW_DEG:g}..{MAX_YAW_DEG:g}", color="red")
            self.refresh("pose")
            return
        failed = len(self.app.errors)
        self.app.on_move_placed(i, self.pose_x.value, self.pose_y.value, float(np.deg2rad(yaw)))
        if len(self.app.errors) > failed:  # refused: the boxes show the pose the agent has
            self.refresh("pose")

    def _layers_tab(self, tab) -> None:
        with tab:
            for name in LAYERS:
                box = self.gui.add_checkbox(name, name not in DEFAULT_HIDDEN)
                box.on_update(_user(lambda e, n=name: self.app.on_layer(n, bool(e.target.value))))
                self.layer_boxes[name] = box
            rays = self.gui.add_checkbox(
                "rays of every communicator",
                False,
                hint="default: the ego and the communicators it links to",
            )
            rays.on_update(_user(lambda e: self.app.on_rays_all(bool(e.target.value))))
            self.rays_all = rays
            add_markdown(self.gui, "The legend is on the canvas (Legend tab of the story panel).")

    def _figures_tab(self, tab) -> None:
        from cobev_app import figures

        live = self.app.table1
        with tab:
            self.table1_progress = self.gui.add_progress_bar(
                0.0, animated=True, visible=live is not None and not live.finished
            )
            self.table1 = add_markdown(self.gui, figures.table1_markdown(self.app.catalog, live))
            self._fig_folder = self.gui.add_folder("Figure 4", expand_by_default=True)
            big = self.gui.add_button("Open Table 1 and Figure 4 full size", icon="maximize")
        big.on_click(_safe(lambda e: self._paper_modal()))
        self._fig4 = None
        self._figure4()

    def _follow_table1(self) -> None:
        """Show the background Table 1 (``cobev_app.paper.LiveTable1``) as it grows, with its
        progress, until it is finished or the client leaves."""
        try:
            self._follow_table1_loop()
        except Exception as exc:  # noqa: BLE001 - see _follow_failed
            self._follow_failed(exc, set())

    def _follow_table1_loop(self) -> None:
        from cobev_app import figures

        live, version = self.app.table1, -1
        while self.app.panels is not None:
            version = live.wait_change(version, timeout_s=2.0)
            if self.app.panels is None:
                return
            total = live.total
            self.table1_progress.value = (100.0 * live.done / total if total
                                          else 100.0 * self.app.catalog.progress)
            set_markdown(self.table1, figures.table1_markdown(self.app.catalog, live))
            if live.finished:
                self.table1_progress.visible = False
                return
            time.sleep(0.5)

    def _figure4(self) -> None:
        from cobev_app import figures

        if self._fig4 is not None:
            return
        img = figures.figure4_image(self.app.catalog)
        if img is not None:
            with self._fig_folder:
                self._fig4 = self.gui.add_image(
                    img, label="candidates hitting unseen agents (index)"
                )

    def _paper_modal(self) -> None:
        """Table 1 and Figure 4 in a wide modal window (the side panel is too narrow)."""
        from cobev_app import figures

        # viser's add_modal takes no size (it raised TypeError here): the page's stylesheet
        # (cobev_app.page.PAGE_CSS) widens a modal that holds a table.
        with self.gui.add_modal("Table 1 and Figure 4") as modal:
            add_markdown(self.gui, figures.table1_markdown(self.app.catalog, self.app.table1))
            img = figures.figure4_image(self.app.catalog, large=True)
            if img is not None:
                self.gui.add_image(img, label="Figure 4: candidates hitting unseen agents")
            else:
                add_markdown(self.gui, "*Figure 4 appears once the scenario index is built.*")
            self.gui.add_button("Close").on_click(lambda e: modal.close())

    def _set_play(self, on: bool) -> None:
        self.play.value = on
        self.app.on_play(on)

    def _pick(self, label: str) -> None:
        for e in self._rows:
            if self._label(e) == label:
                if e != self.app.session.entry:
                    self.app.on_load(e)
                return

    def _remove(self) -> None:
        i = self._placed_index()
        if i is not None:
            self.app.on_remove_placed(i)

    def rows(self) -> list:
        """The ranked scenario entries that pass the filters."""
        return self.app.catalog.filtered(str(self.scene.value), str(self.kind.value))

    def _label(self, e) -> str:
        rank = self._rank.get(e)
        return f"#{rank} {e.label}" if rank is not None else e.label

    def build_index(self) -> None:
        """Follow the catalog's index as it is built (progress bar, list) in a thread, and the
        background Table 1 (when the dashboard computes one) in another."""
        threading.Thread(target=self._follow_index, daemon=True).start()
        if self.app.table1 is not None and self.app.catalog.output_file("table.md") is None:
            threading.Thread(target=self._follow_table1, daemon=True).start()

    def _follow_index(self) -> None:
        """Follow the index as it grows: new rows only extend the dropdown and the filters.

        What the link in the page's URL names opens as soon as it is in the index; else, once
        the first batch is in (``Catalog.first_batch_ready``), the opening scenario chosen by
        outcome on those rows (``cobev_app.story.choose_opening``), unless the user has picked
        one meanwhile. That is the only automatic load: once a scenario is shown, later rows
        never change what is loaded."""
        cat, app = self.app.catalog, self.app
        told: set[str] = set()  # each distinct failure is told once, the thread goes on
        link = None
        try:
            self.progress.visible = not cat.ready
            link = app.read_link()
        except Exception as exc:  # noqa: BLE001 - see _follow_failed
            self._follow_failed(exc, told)
        version = -1
        while app.panels is not None:
            try:
                version = cat.wait_change(version, timeout_s=1.0)
                self.progress.value = 100.0 * cat.progress
                self.refresh("list")
                if app.session.entry is None and link is not None:
                    try:
                        done = app.restore_link(link, final=cat.ready)
                    except Exception:
                        link = None  # a link that failed to open is not tried again
                        raise
                    if done:
                        link = None
                if app.session.entry is None and link is None and cat.first_batch_ready:
                    self._open_first()
                if cat.ready:
                    break
            except Exception as exc:  # noqa: BLE001 - see _follow_failed
                if self._follow_failed(exc, told) and cat.ready:
                    break
            time.sleep(0.3)  # refresh the list a few times a second at most
        if app.panels is None:  # the client left
            return
        try:
            self.progress.visible = False
            self.refresh("list")
            self._figure4()
        except Exception as exc:  # noqa: BLE001 - see _follow_failed
            self._follow_failed(exc, told)

    def _follow_failed(self, exc: Exception, told: set[str]) -> bool:
        """A failure while following the index (or the background Table 1): a log line and,
        once per distinct message, a notification; a page that has no scenario yet says so
        instead of "loading...". True when it had been told already (the same failure
        again)."""
        app = self.app
        text = f"{type(exc).__name__}: {exc}"
        if app.panels is None:
            return True
        again = text in told
        if not again:
            told.add(text)
            log.warning("following the scenario index failed: %s", text, exc_info=True)
            app.notify("Scenario list", f"could not be updated ({text})", color="red")
            if app.session.entry is None:
                try:
                    set_markdown(self.results, "*No scenario is open: the scenario list could "
                                 "not be updated (see the notification).*")
                except Exception:  # noqa: BLE001 - a client that is leaving
                    pass
        return again

    def _open_first(self) -> None:
        """Open the opening scenario of the rows found so far, only while nothing is loaded
        (under the app's lock, so a scenario the user picks meanwhile is kept)."""
        app = self.app
        best = app.opening()
        with app.lock:
            if best is not None and app.session.entry is None:
                app.on_load(best, auto=True)

    def refresh(self, what: str = "all") -> None:
        """Bring widgets in line with the session (``list``, ``time``, ``comm``, ``edit``,
        ``pose``, ``select``, ``layers``, ``result`` or ``all``)."""
        s = self.app.session
        if what in ("list", "all"):
            self._refresh_list()
        if s.entry is None:
            return
        if what in ("time", "all"):
            self.time.value = s.t
            set_markdown(self.clock, clock_markdown(s.scenario0.frame0, s.t))
        if what in ("comm", "all"):
            self._comm_boxes()
        if what in ("edit", "all"):
            opts = [f"{p.track_id} ({p.kind}, {p.origin})" for p in s.state.placed] or ["(none)"]
            grew = len(opts) > len(self.placed.options) or self.placed.options[0] == "(none)"
            self.placed.options = opts
            if self.placed.value not in opts or grew:
                self.placed.value = opts[-1]  # a new agent is the one the fields edit
        if what in ("edit", "pose", "all"):
            i = self._placed_index()
            if i is not None:
                pose = s.state.placed[i].pose_at(s.scenario0.frame0)
                self.pose_x.value = round(float(pose[0]), 2)
                self.pose_y.value = round(float(pose[1]), 2)
                self.pose_yaw.value = round(float(np.rad2deg(pose[2])), 1)
        if what in ("select", "all", "result"):
            set_markdown(self.selected, self.app.selection_markdown())
        if what in ("layers", "all"):
            for name, box in self.layer_boxes.items():
                box.value = self.app.layers.visible[name] if self.app.layers else box.value
            self.rays_all.value = self.app.rays_all
        if what == "all":
            self.mode.value = MODE_LABELS[s.state.mode]
            self.rule.value = s.state.selection
            self.extraction.value = s.state.extraction
        if what in ("result", "all"):
            set_markdown(self.results, results_markdown(s))
            self.mode.value = MODE_LABELS[s.state.mode]
            self.story.refresh()

    def _refresh_list(self) -> None:
        """The dropdown lists the filtered rows; the loaded scenario is always its value (first,
        marked, when the filters exclude it), so the dropdown never names a scenario that is
        not loaded and picking any other row loads it."""
        s = self.app.session
        rows = self.app.catalog.snapshot()
        self._rank = {e: i + 1 for i, e in enumerate(rows)}
        matching = self.rows()
        self._rows = matching[:MAX_LIST]
        labels = [self._label(e) for e in self._rows]
        if s.entry is not None and s.entry not in self._rows:
            self._rows.insert(0, s.entry)
            labels.insert(0, self._label(s.entry))
        if not labels:
            labels = ["(building index)" if not self.app.catalog.ready else "(no scenario)"]
        self.scenario.options = labels
        self.scenario.value = self._label(s.entry) if s.entry is not None else labels[0]
        capped = (f"; the list shows the {MAX_LIST} most critical, Next / Previous critical "
                  f"walk all {len(matching)}" if len(matching) > MAX_LIST else "")
        self.scenario.hint = (
            f"{len(matching)} of {len(rows)} scenarios pass the filters{capped}"
            + ("" if self.app.catalog.ready else " (index still building)")
        )

    def _comm_boxes(self) -> None:
        s = self.app.session
        for b in self.comm_boxes.values():
            b.remove()
        self.comm_boxes = {}
        with self.comm_folder:
            for a in s.comm_choices:
                box = self.gui.add_checkbox(f"vehicle {s.base.track_ids[a]}", a in s.state.comm)
                box.on_update(
                    _user(lambda e, a=a: self.app.on_toggle_comm(a, bool(e.target.value)))
                )
                self.comm_boxes[a] = box
        self.num_comm.max = max(len(s.comm_choices), 1)
        self.sync_num_comm()

    def sync_num_comm(self) -> None:
        """The "Number of communicators" slider shows how many are switched on (a checkbox
        switched one off and the slider stayed where it was)."""
        n = len(self.app.session.state.comm)
        if self.num_comm.value != n:
            self.num_comm.value = n


def clock_markdown(frame0: int, t: int) -> str:
    """"frame 452 · t = +0.2 s (planned)": the absolute frame, and seconds from t = 0 (the last
    observed frame), at 10 Hz."""
    phase = "observed" if t <= 0 else "planned"
    return f"frame **{frame0 + t}** · t = **{t / 10:+.1f} s** ({phase}; 0 = last observed frame)"
