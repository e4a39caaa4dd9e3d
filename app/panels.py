"""The GUI of one client: tabs of controls wired to the named callbacks of ``ClientApp``.

Widgets only call ``app.on_*``; a programmatic ``handle.value = ...`` (``event.client is None``)
is ignored so refreshing a widget never re-triggers an action.
"""

from __future__ import annotations

import threading

import numpy as np

from app.layers import DEFAULT_HIDDEN, LAYERS
from app.session import T_MAX, T_MIN
from cobev.pipeline import MODE_LABELS, MODES
from cobev.planning import EXTRACTION_STRATEGIES, SELECTION_RULES

MAX_LIST = 300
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
            self.play = gui.add_checkbox("Play (P)", False, hint="J / K step one frame")
            self.follow = gui.add_checkbox("Follow ego", False)
        self.scene.on_update(_user(lambda e: self.refresh("list")))
        self.kind.on_update(_user(lambda e: self.refresh("list")))
        self.scenario.on_update(_user(lambda e: self._pick(e.target.value)))
        prev.on_click(lambda e: app.on_step_critical(-1))
        nxt.on_click(lambda e: app.on_step_critical(+1))
        self.time.on_update(_user(lambda e: app.on_time(int(e.target.value))))
        self.play.on_update(_user(lambda e: app.on_play(bool(e.target.value))))
        self.follow.on_update(_user(lambda e: app.on_follow_ego(bool(e.target.value))))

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
            gui.add_markdown("Drag the gizmo of an added agent (x, y, yaw ring).")
            gui.add_button("Add occluder", icon="truck").on_click(lambda e: app.on_add_occluder())
            gui.add_button("Add pedestrian", icon="walk").on_click(
                lambda e: app.on_add_pedestrian()
            )
            self.placed = gui.add_dropdown("Added agents", ["(none)"])
            gui.add_button("Remove selected", icon="trash").on_click(lambda e: self._remove())
            gui.add_button("Generate adversarial augmentation", icon="bolt", color="red").on_click(
                lambda e: app.on_generate_adversarial(int(self.seed.value))
            )
            self.seed = gui.add_number("Seed", 0, min=0, step=1)
            gui.add_button("Undo", icon="arrow-back-up").on_click(lambda e: app.on_undo())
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

    def _layers_tab(self, tab) -> None:
        with tab:
            for name in LAYERS:
                box = self.gui.add_checkbox(name, name not in DEFAULT_HIDDEN)
                box.on_update(_user(lambda e, n=name: self.app.on_layer(n, bool(e.target.value))))

    def _figures_tab(self, tab) -> None:
        from app import figures

        with tab:
            self.gui.add_markdown(figures.table1_markdown(self.app.catalog))
            img = figures.figure4_image(self.app.catalog)
            if img is not None:
                self.gui.add_image(img, label="Figure 4: candidates hitting unseen agents")

    # ------------------------------------------------------------------ behaviour
    def _set_play(self, on: bool) -> None:
        self.play.value = on
        self.app.on_play(on)

    def _pick(self, label: str) -> None:
        for e in self._rows:
            if self._label(e) == label:
                self.app.on_load(e)
                return

    def _remove(self) -> None:
        names = [p.track_id for p in self.app.session.state.placed]
        tid = str(self.placed.value).split(" ")[0]
        if tid in names:
            self.app.on_remove_placed(names.index(tid))

    def rows(self) -> list:
        """The ranked scenario entries that pass the filters."""
        return self.app.catalog.filtered(str(self.scene.value), str(self.kind.value))

    def _label(self, e) -> str:
        return f"#{self._rank[e]} {e.label}"

    def build_index(self) -> None:
        """Build the catalog index in a thread, showing progress; then open the most critical."""

        def work() -> None:
            self.progress.visible = True
            self.app.catalog.entries(progress=lambda f: setattr(self.progress, "value", 100.0 * f))
            self.progress.visible = False
            self.refresh("list")
            if self.app.session.entry is None and self._rows:
                self.app.on_load(self._rows[0])

        threading.Thread(target=work, daemon=True).start()

    def refresh(self, what: str = "all") -> None:
        """Bring widgets in line with the session (``list``, ``time``, ``comm``, ``edit``,
        ``result`` or ``all``)."""
        s = self.app.session
        if what in ("list", "all") and self.app.catalog.ready:
            self._rank = {e: i + 1 for i, e in enumerate(self.app.catalog.entries())}
            self._rows = self.rows()[:MAX_LIST]
            labels = [self._label(e) for e in self._rows] or ["(no scenario matches)"]
            self.scenario.options = labels
            if s.entry in self._rows:
                self.scenario.value = self._label(s.entry)
        if s.entry is None:
            return
        if what in ("time", "all"):
            self.time.value = s.t
        if what in ("comm", "all"):
            self._comm_boxes()
        if what in ("edit", "all"):
            opts = [f"{p.track_id} ({p.kind}, {p.origin})" for p in s.state.placed] or ["(none)"]
            self.placed.options = opts
            self.placed.value = opts[-1]
        if what == "all":
            self.mode.value = MODE_LABELS[s.state.mode]
            self.rule.value = s.state.selection
            self.extraction.value = s.state.extraction
        if what in ("result", "all"):
            self.results.content = results_markdown(s)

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


def unseen_present(session) -> np.ndarray:
    """Agents in the window (present at any of its frames, the ego excluded) the ego never saw."""
    rec, sc = session.recording, session.scenario0
    _, present = rec.window(sc.frames)
    mask = session.unseen() & present.any(axis=1)
    mask[sc.ego] = False
    return np.flatnonzero(mask)


def results_markdown(session) -> str:
    """The results panel: every mode side by side, then concern, links and bytes."""
    res = session.result()
    sc = res.scenario
    ids = session.recording.track_ids
    lines = [
        f"**{sc.scene}/{sc.recording}** frame0 {sc.frame0}, ego {sc.ego_id}, "
        f"{int(res.colliding.sum())}/{len(res.colliding)} candidates collide",
        "",
        "| mode | top-1 | top-10 | links | bytes |",
        "| --- | --- | --- | --- | --- |",
    ]
    for m in MODES:
        o = res.outcomes.get(m)
        if o is None:
            continue
        mark = " **(on)**" if m == res.mode else ""
        lines.append(
            f"| {MODE_LABELS[m]}{mark} | {100 * o.topk_collision[1]:.0f}% | "
            f"{100 * o.topk_collision[10]:.0f}% | {o.links} | {o.bytes} |"
        )
    lines += ["", "| agent | role | concern w |", "| --- | --- | --- |"]
    for a, w in res.concern.items():
        role = "ego" if a == sc.ego else ("linked" if a in res.links else "supporter")
        lines.append(f"| {ids[a]} | {role} | {w:.1f} |")
    src = {af.source for af in res.forecasts.values()}
    best = int(res.ranking[0])
    lines += [
        "",
        f"Chosen candidate {best} ({'collides' if res.colliding[best] else 'safe'}); "
        f"links: {', '.join(str(ids[a]) for a in res.links) or 'none'}; {res.bytes} bytes; "
        f"forecaster: {', '.join(sorted(src))}",
    ]
    lines += [
        "",
        f"never seen by the ego: {', '.join(str(ids[a]) for a in unseen_present(session)) or 'none'}",
    ]
    return "\n".join(lines)
