"""The GUI of one client: tabs of controls wired to the named callbacks of ``ClientApp``.

Widgets only call ``cobev_app.on_*``; a programmatic ``handle.value = ...`` (``event.client is None``)
is ignored so refreshing a widget never re-triggers an action.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from cobev.pipeline import MODE_LABELS, MODES
from cobev.planning import EXTRACTION_STRATEGIES, SELECTION_RULES
from cobev_app.layers import DEFAULT_HIDDEN, LAYERS
from cobev_app.results import results_markdown
from cobev_app.session import T_MAX, T_MIN
from cobev_app.story import StoryPanel

MAX_LIST = 300
#: Playback speeds offered (1x = 10 frames per second, the recording's rate).
SPEEDS = ("0.25x", "0.5x", "1x", "2x")
_MODE_BY_LABEL = {v: k for k, v in MODE_LABELS.items()}


def _user(fn):
    """Wrap a widget callback: run only for events a user caused."""

    def cb(event) -> None:
        if event.client is not None:
            fn(event)

    return cb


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
        self.results = gui.add_markdown("*loading...*")
        for label, key, step in (("Step forward", "K", +1), ("Step back", "J", -1)):
            cmd = gui.add_command(label, hotkey=key, description=f"time {step:+d} frame")
            cmd.on_trigger(lambda _e, s=step: app.on_step_time(s))
        play = gui.add_command("Play / pause", hotkey="P")
        play.on_trigger(lambda _e: self._set_play(not app.playing))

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
            self.clock = gui.add_markdown("")
            self.play = gui.add_checkbox("Play (P)", False, hint="J / K step one frame")
            self.speed = gui.add_dropdown("Playback speed", SPEEDS, initial_value="1x")
            self.follow = gui.add_checkbox("Follow ego", False)
        self.scene.on_update(_user(lambda e: self.refresh("list")))
        self.kind.on_update(_user(lambda e: self.refresh("list")))
        self.scenario.on_update(_user(lambda e: self._pick(e.target.value)))
        prev.on_click(lambda e: app.on_step_critical(-1))
        nxt.on_click(lambda e: app.on_step_critical(+1))
        self.time.on_update(_user(lambda e: app.on_time(int(e.target.value))))
        self.play.on_update(_user(lambda e: app.on_play(bool(e.target.value))))
        self.follow.on_update(_user(lambda e: app.on_follow_ego(bool(e.target.value))))
        self.speed.on_update(
            _user(lambda e: app.on_playback_speed(float(str(e.target.value).rstrip("x"))))
        )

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
        self.num_comm.on_update(_user(lambda e: app.on_num_comm(int(e.target.value))))
        self.mode.on_update(_user(lambda e: app.on_mode(_MODE_BY_LABEL[e.target.value])))
        self.rule.on_update(_user(lambda e: app.on_selection(e.target.value)))
        self.extraction.on_update(_user(lambda e: app.on_extraction(e.target.value)))

    def _edit_tab(self, tab) -> None:
        app, gui = self.app, self.gui
        with tab:
            gui.add_markdown("Click an agent to inspect it; drag an added agent's gizmo or type "
                             "its pose.")
            self.selected = gui.add_markdown("*nothing selected*")
            gui.add_button("Add occluder", icon="truck").on_click(lambda e: app.on_add_occluder())
            gui.add_button("Add pedestrian", icon="walk").on_click(
                lambda e: app.on_add_pedestrian()
            )
            self.placed = gui.add_dropdown("Added agents", ["(none)"])
            self.pose_x = gui.add_number("x (m)", 0.0, step=0.1)
            self.pose_y = gui.add_number("y (m)", 0.0, step=0.1)
            self.pose_yaw = gui.add_number("yaw (deg)", 0.0, step=1.0)
            gui.add_button("Remove selected", icon="trash").on_click(lambda e: self._remove())
            gui.add_button("Generate adversarial augmentation", icon="bolt", color="red").on_click(
                lambda e: app.on_generate_adversarial(int(self.seed.value))
            )
            self.seed = gui.add_number("Seed", 0, min=0, step=1)
            undo = gui.add_button_group("History", ("Undo", "Redo"))
            undo.on_click(lambda e: app.on_undo() if e.target.value == "Undo" else app.on_redo())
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
        self.app.on_move_placed(
            i, float(self.pose_x.value), float(self.pose_y.value),
            float(np.deg2rad(self.pose_yaw.value)),
        )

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
            self.gui.add_markdown("The legend is on the canvas (Legend tab of the story panel).")

    def _figures_tab(self, tab) -> None:
        from cobev_app import figures

        live = self.app.table1
        with tab:
            self.table1_progress = self.gui.add_progress_bar(
                0.0, animated=True, visible=live is not None and not live.finished
            )
            self.table1 = self.gui.add_markdown(figures.table1_markdown(self.app.catalog, live))
            self._fig_folder = self.gui.add_folder("Figure 4", expand_by_default=True)
            big = self.gui.add_button("Open Table 1 and Figure 4 full size", icon="maximize")
        big.on_click(lambda e: self._paper_modal())
        self._fig4 = None
        self._figure4()

    def _follow_table1(self) -> None:
        """Show the background Table 1 (``cobev_app.paper.LiveTable1``) as it grows, with its
        progress, until it is finished or the client leaves."""
        from cobev_app import figures

        live, version = self.app.table1, -1
        while self.app.panels is not None:
            version = live.wait_change(version, timeout_s=2.0)
            if self.app.panels is None:
                return
            total = live.total
            self.table1_progress.value = (100.0 * live.done / total if total
                                          else 100.0 * self.app.catalog.progress)
            self.table1.content = figures.table1_markdown(self.app.catalog, live)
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

        with self.gui.add_modal("Table 1 and Figure 4", size="xl") as modal:
            self.gui.add_markdown(figures.table1_markdown(self.app.catalog, self.app.table1))
            img = figures.figure4_image(self.app.catalog, large=True)
            if img is not None:
                self.gui.add_image(img, label="Figure 4: candidates hitting unseen agents")
            else:
                self.gui.add_markdown("*Figure 4 appears once the scenario index is built.*")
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
        self.progress.visible = not cat.ready
        link = app.read_link()
        version = -1
        while app.panels is not None:
            version = cat.wait_change(version, timeout_s=1.0)
            self.progress.value = 100.0 * cat.progress
            self.refresh("list")
            if app.session.entry is None and link is not None:
                if app.restore_link(link, final=cat.ready):
                    link = None
            if app.session.entry is None and link is None and cat.first_batch_ready:
                self._open_first()
            if cat.ready:
                break
            time.sleep(0.3)  # refresh the list a few times a second at most
        if app.panels is None:  # the client left
            return
        self.progress.visible = False
        self.refresh("list")
        self._figure4()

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
            self.clock.content = clock_markdown(s.scenario0.frame0, s.t)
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
            self.selected.content = self.app.selection_markdown()
        if what in ("layers", "all"):
            for name, box in self.layer_boxes.items():
                box.value = self.app.layers.visible[name] if self.app.layers else box.value
            self.rays_all.value = self.app.rays_all
        if what == "all":
            self.mode.value = MODE_LABELS[s.state.mode]
            self.rule.value = s.state.selection
            self.extraction.value = s.state.extraction
        if what in ("result", "all"):
            self.results.content = results_markdown(s)
            self.mode.value = MODE_LABELS[s.state.mode]
            self.story.refresh()

    def _refresh_list(self) -> None:
        """The dropdown lists the filtered rows; the loaded scenario is always its value (first,
        marked, when the filters exclude it), so the dropdown never names a scenario that is
        not loaded and picking any other row loads it."""
        s = self.app.session
        rows = self.app.catalog.snapshot()
        self._rank = {e: i + 1 for i, e in enumerate(rows)}
        self._rows = self.rows()[:MAX_LIST]
        labels = [self._label(e) for e in self._rows]
        if s.entry is not None and s.entry not in self._rows:
            self._rows.insert(0, s.entry)
            labels.insert(0, self._label(s.entry))
        if not labels:
            labels = ["(building index)" if not self.app.catalog.ready else "(no scenario)"]
        self.scenario.options = labels
        self.scenario.value = self._label(s.entry) if s.entry is not None else labels[0]
        self.scenario.hint = (
            f"{len(self._rows)} of {len(rows)} scenarios pass the filters"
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
        self.num_comm.value = len(s.state.comm)


def clock_markdown(frame0: int, t: int) -> str:
    """"frame 452 · t = +0.2 s (planned)": the absolute frame, and seconds from t = 0 (the last
    observed frame), at 10 Hz."""
    phase = "observed" if t <= 0 else "planned"
    return f"frame **{frame0 + t}** · t = **{t / 10:+.1f} s** ({phase}; 0 = last observed frame)"
