"""The side panel's tabs, one class each: Scenario, Talk, Edit, Layers and Paper.

Each tab is built in its constructor from the client's GUI and its ``ClientApp`` (``app``: the
session, the catalog and the named callbacks ``on_*``), holds its widgets, and brings them in
line with the session when :class:`cobev_app.gui.panels.Panels` refreshes it. Widgets only call
``app.on_*``; a programmatic ``handle.value = ...`` (``event.client is None``) is ignored
(:func:`cobev_app.gui.widgets.user`), so refreshing a widget never re-triggers an action.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import replace

import numpy as np
from viser._messages import GuiSliderMark

from cobev.pipeline import MODE_LABELS, MODES
from cobev.planning import EXTRACTION_STRATEGIES, SELECTION_RULES
from cobev_app.gui.plots import Plots
from cobev_app.gui.widgets import safe, user
from cobev_app.model.candidate_info import (
    EXTRACTION_WORDS,
    SELECTION_WORDS,
    candidate_info,
    candidate_markdown,
    candidate_options,
    talk_markdown,
)
from cobev_app.model.export import commonroad_status
from cobev_app.model.link import MAX_YAW_DEG
from cobev_app.model.playlist import (
    ALL,
    CLASSES,
    DCE_LIMITS_M,
    TTC_LIMITS_S,
    ListFilter,
    class_label,
    counted,
    dce_label,
    entry_markdown,
    page_index,
    pages,
    ttc_label,
    uncounted,
)
from cobev_app.model.results import (
    collision_mark,
    collision_markdown,
    collision_step,
    compare_markdown,
    decision,
    plan_collision_words,
    second_mode,
    selection_markdown,
)
from cobev_app.model.state import T_MAX, T_MIN
from cobev_app.model.textsafe import add_markdown, md, set_markdown, visible
from cobev_app.render import figures
from cobev_app.render.layers import DEFAULT_HIDDEN, LAYERS

#: The scenario dropdown lists at most this many rows (Next / Previous critical walk them all).
MAX_LIST = 300
#: The time slider's marks; the chosen plan's collision instant is added (``refresh_timeline``).
TIME_MARKS = ((T_MIN, "-3 s"), (0, "0"), (T_MAX, "+1 s"))
#: Playback speeds offered (1x = 10 frames per second, the recording's rate).
SPEEDS = ("0.25x", "0.5x", "1x", "2x")
_MODE_BY_LABEL = {v: k for k, v in MODE_LABELS.items()}
log = logging.getLogger("cobev.app")


def clock_markdown(frame0: int, t: int) -> str:
    """"frame 452 · t = +0.2 s (planned)": the absolute frame, and seconds from t = 0 (the last
    observed frame), at 10 Hz."""
    phase = "observed" if t <= 0 else "planned"
    return f"frame **{frame0 + t}** · t = **{t / 10:+.1f} s** ({phase}; 0 = last observed frame)"


#: A collision mark's words need about this many frames of the slider on either side (the
#: side panel's slider is about 5 px a frame): a tick's or another mark's words closer than
#: that would run into them.
MARK_CLEAR_FRAMES = 6


def timeline_marks(ticks: dict[int, str], hits: dict[int, str]) -> list[tuple[int, str]]:
    """The time slider's marks, (frame, words) in order: the ``ticks`` ("-3 s", "0", "+1 s")
    and the collision marks ``hits`` (frame -> "✕ P1", "orange ✕ P1"), none of whose words
    run into another's: a tick within ``MARK_CLEAR_FRAMES`` of a collision keeps its dot and
    loses its words (the clock says the time), and a collision that close after another one
    joins its words to the earlier one's (its own dot stays, bare)."""
    words: dict[int, str] = dict(ticks)
    shown: list[int] = []
    for t in sorted(hits):
        if shown and t - shown[-1] < MARK_CLEAR_FRAMES:
            words[shown[-1]] += f" · {hits[t]}"
            words.setdefault(t, "")
            if t in ticks:
                words[t] = ""
            continue
        words[t] = hits[t]
        shown.append(t)
    for t in ticks:
        if t not in hits and any(abs(t - h) < MARK_CLEAR_FRAMES for h in shown):
            words[t] = ""
    return sorted(words.items())


def compare_collision_markdown(session, asked: str) -> str:
    """The compare view's second plan on the timeline, in words: "Compare plan (ego only,
    orange): **collides at +1.0 s with P1 (never seen)** (orange ✕ on the time slider)" or
    "... safe through +1.0 s" (ids escaped)."""
    m = second_mode(session.state.mode, asked)
    return plan_collision_words(decision(session, m), f"Compare plan ({md(MODE_LABELS[m])}, "
                                "orange)", "safe through +1.0 s", "orange \u2715")


class ScenarioTab:
    """The scenario list (scene and kind filters, the demo playlist of outcome classes, the
    criticality-measure filters, each choice with its count; the ranked dropdown, paged; next /
    previous critical), the open scenario's details, the time slider with the chosen plan's
    collision instant marked, the clock, playback and follow-ego.

    Attributes:
        shown: the rows the dropdown lists, in its order (the open one first when the filters
            or the page exclude it).
        matching: the rows that pass the filters, in order, while they leave some out (None:
            every row passes).
        rank: each row of the index -> its place in the ranked index (1 = most critical).
        filter: the playlist and measure filters (``cobev_app.model.playlist.ListFilter``; its
            ``mode`` is the session's, read when the list is made).
        page_no: the page of the list shown (``MAX_LIST`` rows a page).
        listed_mode: the mode the list's outcome classes were last worded for.
        following: a thread follows the outcome classes as they are computed.
        loose: the dropdowns whose options change as the list grows (their counts).
    """

    def __init__(self, tab, gui, app) -> None:
        self.app = app
        mode = app.session.state.mode
        with tab:
            self.progress = gui.add_progress_bar(0.0, animated=True, visible=False)
            self.scene = gui.add_dropdown(
                "Scene", ["all", *app.catalog.scene_names()], initial_value="all"
            )
            self.kind = gui.add_dropdown(
                "Kind", ["all", "original", "augmented"], initial_value="all"
            )
            self.playlist = gui.add_dropdown(
                "Playlist", [counted(class_label(ALL, mode), 0)],
                hint="outcome classes of the scenarios as they open: what the ego alone's "
                     "plan and the mode on screen's plan hit, where that mode talks (links to "
                     "a supporter; else 'no links'); computed in the background when first "
                     "asked for; the open scenario's details say its class in full",
            )
            self.dce = gui.add_dropdown(
                "Closest encounter", [counted("any", 0)],
                hint="commonroad-crime's distance of closest encounter of the ego's recorded "
                     "planning window (criticality.csv)",
            )
            self.ttc = gui.add_dropdown(
                "Time to collision", [counted("any", 0)],
                hint="commonroad-crime's time to collision (criticality.csv); finite only for "
                     "agents on the ego's lane",
            )
            self.scenario = gui.add_dropdown(
                "Scenario", ["(building index)"], hint="ranked by criticality"
            )
            self.page = gui.add_dropdown("List page", pages(0, MAX_LIST), visible=False)
            self.details = add_markdown(gui, "")
            with gui.add_folder("Critical", expand_by_default=True):
                prev = gui.add_button("Previous critical", icon="arrow-left")
                nxt = gui.add_button("Next critical", icon="arrow-right")
            self.time = gui.add_slider(
                "Time t (frames)",
                T_MIN,
                T_MAX,
                1,
                0,
                marks=TIME_MARKS,
            )
            self.collision = add_markdown(gui, "")
            self.clock = add_markdown(gui, "")
            self.play = gui.add_checkbox("Play (P)", False, hint="J / K step one frame")
            self.speed = gui.add_dropdown("Playback speed", SPEEDS, initial_value="1x")
            self.follow = gui.add_checkbox("Follow ego", False)
        self.shown: list = []
        self.matching: list | None = None
        self.rank: dict = {}
        self.filter = ListFilter(mode=mode)
        self.page_no = 0
        self.listed_mode = mode
        self.following = False
        self.loose = (self.scenario, self.playlist, self.dce, self.ttc, self.page)
        self.scene.on_update(user(lambda e: self._picked_scene_or_kind()))
        self.kind.on_update(user(lambda e: self._picked_scene_or_kind()))
        self.playlist.on_update(user(lambda e: self._pick_outcome(e.target.value)))
        self.dce.on_update(user(lambda e: self._pick_limit("dce", e.target.value)))
        self.ttc.on_update(user(lambda e: self._pick_limit("ttc", e.target.value)))
        self.page.on_update(user(lambda e: self._pick_page(e.target.value)))
        self.scenario.on_update(user(lambda e: self._pick(e.target.value)))
        prev.on_click(lambda e: app.on_step_critical(-1))
        nxt.on_click(lambda e: app.on_step_critical(+1))
        self.time.on_update(user(lambda e: app.on_time(e.target.value)))
        self.play.on_update(user(lambda e: app.on_play(bool(e.target.value))))
        self.follow.on_update(user(lambda e: app.on_follow_ego(bool(e.target.value))))
        self.speed.on_update(user(lambda e: app.on_playback_speed(
            float(str(e.target.value).rstrip("x")) if e.target.value in SPEEDS else math.nan)))

    def list_filter(self) -> ListFilter:
        """The playlist and measure filters, for the mode on screen."""
        return replace(self.filter, mode=self.app.session.state.mode)

    def rows(self) -> list:
        """The ranked scenario entries that pass the filters (every page)."""
        base = self.app.catalog.filtered(str(self.scene.value), str(self.kind.value))
        return self.list_filter().rows(base, self.app.outcomes.snapshot())

    def label(self, e) -> str:
        rank = self.rank.get(e)
        return f"#{rank} {e.label}" if rank is not None else e.label

    def _pick(self, label: str) -> None:
        for e in self.shown:
            if self.label(e) == label:
                if e != self.app.session.entry:
                    self.app.on_load(e)
                return

    def _first_page(self) -> None:
        self.page_no = 0
        self.refresh_list()

    def _picked_scene_or_kind(self) -> None:
        self._first_page()
        self.app.address.sync_url()

    def _pick_outcome(self, label: str) -> None:
        """A playlist choice (a label sent before its count changed names it too); a class
        starts the outcome classes (``OutcomeIndex``) and follows them."""
        words = uncounted(label)
        mode = self.app.session.state.mode
        keys = [k for k in (ALL, *CLASSES)
                if words in {class_label(k, mode), class_label(k, self.listed_mode)}]
        if not keys:
            return
        self.filter = replace(self.filter, outcome=keys[0])
        if keys[0] != ALL:
            self.follow_outcomes()
        self._first_page()
        self.app.address.sync_url()

    def _pick_limit(self, which: str, label: str) -> None:
        words = uncounted(label)
        limits = DCE_LIMITS_M if which == "dce" else TTC_LIMITS_S
        word = dce_label if which == "dce" else ttc_label
        found = [x for x in (None, *limits) if word(x) == words]
        if not found:
            return
        field = "dce_max_m" if which == "dce" else "ttc_max_s"
        self.filter = replace(self.filter, **{field: found[0]})
        self._first_page()
        self.app.address.sync_url()

    def apply_filter(self, flt: ListFilter, scene: str, kind: str) -> None:
        """The list's filters as a shared link has them (``cobev_app.address``): scene and
        kind (ignored when this dashboard has no such option), the playlist class and the
        measure limits."""
        if scene in self.scene.options and self.scene.value != scene:
            self.scene.value = scene
        if kind in self.kind.options and self.kind.value != kind:
            self.kind.value = kind
        self.filter = replace(flt, mode=self.app.session.state.mode)
        if flt.outcome != ALL:
            self.follow_outcomes()
        self._first_page()

    def _pick_page(self, label: str) -> None:
        self.page_no = page_index(label) // MAX_LIST
        self.refresh_list()

    def follow_outcomes(self) -> None:
        """Start the outcome classes (shared by the clients) and, once per client, a thread
        that refreshes the list as they come in."""
        outcomes = self.app.outcomes.start()
        if self.following:
            return
        self.following = True
        threading.Thread(target=self._follow_outcomes, args=(outcomes,), daemon=True).start()

    def _follow_outcomes(self, outcomes) -> None:
        version = -1
        try:
            while not self.app.closed:
                version = outcomes.job.wait_change(version, timeout_s=2.0)
                if self.app.closed:
                    return
                self.refresh_list()
                if outcomes.job.finished:
                    return
                time.sleep(0.5)  # a few list refreshes a second at most
        except Exception as exc:  # noqa: BLE001 - a background thread ends with word
            log.warning("following the outcome classes failed: %s", exc, exc_info=True)
            self.app.notify("Playlist", f"could not be updated ({type(exc).__name__}: {exc})",
                            color="red")
        finally:
            self.following = False

    def set_play(self, on: bool) -> None:
        self.play.value = on
        self.app.on_play(on)

    def refresh_list(self) -> None:
        """The dropdown lists the filtered rows of the page; the loaded scenario is always its
        value (first, marked, when the filters or the page exclude it), so the dropdown never
        names a scenario that is not loaded and picking any other row loads it. Every filter's
        options carry their counts; the hint says how many match, the page, and how far the
        outcome classes are."""
        s, cat = self.app.session, self.app.catalog
        rows = cat.snapshot()
        self.rank = {e: i + 1 for i, e in enumerate(rows)}
        base = cat.filtered(str(self.scene.value), str(self.kind.value))
        outcomes = self.app.outcomes.snapshot()
        f = self.list_filter()
        self.listed_mode = f.mode
        matching = f.rows(base, outcomes)
        labels_pages = pages(len(matching), MAX_LIST)
        self.page_no = min(self.page_no, len(labels_pages) - 1)
        shown = matching[self.page_no * MAX_LIST:(self.page_no + 1) * MAX_LIST]
        if s.entry is not None and s.entry not in shown:
            shown.insert(0, s.entry)
        self.shown = shown
        labels = [self.label(e) for e in shown]
        counts = f.counts(base, outcomes)
        _options(self.playlist, [(counted(class_label(k, f.mode), n), k == f.outcome)
                                 for k, n in counts["outcome"].items()])
        _options(self.dce, [(counted(dce_label(x), n), x == f.dce_max_m)
                            for x, n in counts["dce"].items()])
        _options(self.ttc, [(counted(ttc_label(x), n), x == f.ttc_max_s)
                            for x, n in counts["ttc"].items()])
        _options(self.page, [(p, i == self.page_no) for i, p in enumerate(labels_pages)])
        if self.page.visible != (len(matching) > MAX_LIST):
            self.page.visible = len(matching) > MAX_LIST
        if not labels:
            labels = ["(building index)" if not cat.ready else "(no scenario)"]
        self.scenario.options = labels
        self.scenario.value = self.label(s.entry) if s.entry is not None else labels[0]
        paged = (f"; page {self.page_no + 1} of {len(labels_pages)} ({MAX_LIST} a page: List "
                 f"page), Next / Previous critical walk all {len(matching)}"
                 if len(matching) > MAX_LIST else "")
        classes = ""
        if f.outcome != ALL or self.app.outcomes.job.started:
            known = sum(e in outcomes for e in base)
            classes = (f"; outcome classes: {known} of {len(base)} classified"
                       + ("" if self.app.outcomes.job.finished else " so far"))
        self.scenario.hint = (
            f"{len(matching)} of {len(rows)} scenarios pass the filters{paged}{classes}"
            + ("" if cat.ready else " (index still building)")
        )
        self.matching = matching if len(matching) != len(rows) else None
        self.refresh_details(outcomes, len(rows))

    def refresh_details(self, outcomes=None, total: int | None = None) -> None:
        """The open scenario's row (``cobev_app.model.playlist.entry_markdown``): while a
        filter leaves out some rows, its place among those that match and how many do."""
        e = self.app.session.entry
        if e is None:
            return
        outcomes = self.app.outcomes.snapshot() if outcomes is None else outcomes
        total = len(self.rank) if total is None else total
        listed = None
        if self.matching is not None:
            place = self.matching.index(e) + 1 if e in self.matching else None
            listed = (place, len(self.matching))
        set_markdown(self.details, entry_markdown(e, self.rank.get(e), total, outcomes.get(e),
                                                  self.app.session.state.mode, listed))

    def refresh_time(self) -> None:
        s = self.app.session
        self.time.value = s.t
        set_markdown(self.clock, clock_markdown(s.scenario0.frame0, s.t))

    def refresh_timeline(self) -> None:
        """The selected mode's chosen plan on the timeline: a mark on the time slider at the
        instant it first collides (with whom: "✕ P1"), and the same in words below it; while
        the compare view is on, the second plan's too, told apart by its colour ("orange ✕
        P1"); the list's outcome classes follow a new mode."""
        s, app = self.app.session, self.app
        sel = s.state.mode
        plans = [(decision(s, sel), "")]
        comparing = app.layers is not None and app.layers.visible["compare"]
        if comparing:
            plans.append((decision(s, second_mode(sel, app.compare_with)), "orange "))
        hits: dict[int, str] = {}
        for d, colour in plans:
            t = collision_step(d)
            if t is not None:
                mark = colour + collision_mark(d, visible)
                hits[t] = f"{hits[t]} {mark}" if t in hits else mark
        want = tuple(GuiSliderMark(float(v), text)
                     for v, text in timeline_marks(dict(TIME_MARKS), hits))
        if self.time._marks != want:
            self.time._marks = want
        words = collision_markdown(s)
        if comparing:
            words += "  \n" + compare_collision_markdown(s, app.compare_with)
        set_markdown(self.collision, words)
        if s.state.mode != self.listed_mode:
            self.refresh_list()


def _options(handle, options: list[tuple[str, bool]]) -> None:
    """A dropdown's options ((label, chosen) each; the first when none is chosen), sent only
    when they changed."""
    labels = [label for label, _ in options]
    value = next((label for label, on in options if on), labels[0])
    if list(handle.options) != labels:
        handle.options = labels
    if handle.value != value:
        handle.value = value


#: The candidate picker's first option: no candidate picked.
NO_CANDIDATE = "(none)"


class TalkTab:
    """The supporters that may be switched on (a checkbox each, and how many), the fusion
    mode, the selection rule and the extraction strategy (each explained), a candidate's
    rank, scores and collisions (picked here or by a click on its line), the compare view (a
    second mode's chosen plan beside the selected one's) and the plots
    (:class:`cobev_app.gui.plots.Plots`).

    Words: a *supporter* is an agent that could talk; a *link* is a supporter the ego selects
    and whose scores it receives.

    Attributes:
        comm_boxes: agent index -> its checkbox (rebuilt for each scenario).
        candidate_of: the picker's option labels -> candidate index.
    """

    def __init__(self, tab, gui, app) -> None:
        self.app = app
        self.gui = gui
        with tab:
            self.comm_folder = gui.add_folder("Supporters (agents that could talk)",
                                              expand_by_default=True)
            self.num_comm = gui.add_slider(
                "Supporters switched on", 0, 8, 1, 0,
                hint="the first n supporters on, the rest off; the ego links those the "
                     "selection rule picks",
            )
            self.mode = gui.add_dropdown(
                "Fusion mode",
                [MODE_LABELS[m] for m in MODES],
                initial_value=MODE_LABELS["uncertainty"],
            )
            self.rule = gui.add_dropdown(
                "Selection rule", list(SELECTION_RULES), initial_value="more_concerned",
                hint="; ".join(f"{k}: {SELECTION_WORDS.get(k, 'an outside rule')}"
                               for k in SELECTION_RULES),
            )
            self.extraction = gui.add_dropdown(
                "Extraction", list(EXTRACTION_STRATEGIES), initial_value="min",
                hint="how an agent reads its costmap under the ego's box (Eq. 6): "
                     + "; ".join(f"{k}: {EXTRACTION_WORDS.get(k, 'an outside strategy')}"
                                 for k in EXTRACTION_STRATEGIES),
            )
            self.words = add_markdown(gui, "")
            with gui.add_folder("Candidate", expand_by_default=True):
                self.candidate = gui.add_dropdown(
                    "Candidate", [NO_CANDIDATE],
                    hint="rank in the selected mode; a click on a candidate's line on the "
                         "canvas picks it too (drawn cyan)",
                )
                self.candidate_text = add_markdown(
                    gui, "*Pick a candidate here or click its line on the canvas.*")
            with gui.add_folder("Compare two plans", expand_by_default=True):
                self.compare = gui.add_checkbox(
                    "Compare with a second mode", False,
                    hint="the second mode's chosen plan in orange beside the blue one, each "
                         "labelled with its outcome",
                )
                self.compare_mode = gui.add_dropdown(
                    "Second mode", [MODE_LABELS[m] for m in MODES],
                    initial_value=MODE_LABELS["ego"],
                    hint="the ego alone by default (the paper's mode when the ego alone is "
                         "on screen)",
                )
                self.compare_text = add_markdown(gui, "")
            with gui.add_folder("Plots", expand_by_default=False):
                self.plots = Plots(gui)
        self.comm_boxes: dict[int, object] = {}
        self.candidate_of: dict[str, int] = {}
        self.candidate.on_update(user(lambda e: self._pick_candidate(e.target.value)))
        self.compare.on_update(user(lambda e: app.on_compare(bool(e.target.value))))
        self.compare_mode.on_update(user(lambda e: app.on_compare(
            bool(self.compare.value), _MODE_BY_LABEL.get(e.target.value, e.target.value))))
        self.num_comm.on_update(user(lambda e: app.on_num_comm(e.target.value)))
        self.mode.on_update(
            user(lambda e: app.on_mode(_MODE_BY_LABEL.get(e.target.value, e.target.value)))
        )
        self.rule.on_update(user(lambda e: app.on_selection(e.target.value)))
        self.extraction.on_update(user(lambda e: app.on_extraction(e.target.value)))

    def refresh_boxes(self) -> None:
        """One checkbox per vehicle that may communicate (``Session.comm_choices``)."""
        s = self.app.session
        for b in self.comm_boxes.values():
            b.remove()
        self.comm_boxes = {}
        with self.comm_folder:
            for a in s.comm_choices:
                box = self.gui.add_checkbox(f"vehicle {s.base.track_ids[a]}", a in s.state.comm)
                box.on_update(
                    user(lambda e, a=a: self.app.on_toggle_comm(a, bool(e.target.value)))
                )
                self.comm_boxes[a] = box
        self.num_comm.max = max(len(s.comm_choices), 1)
        self.sync_num_comm()

    def sync_num_comm(self) -> None:
        """The "Supporters switched on" slider shows how many are switched on (a checkbox
        switched one off and the slider stayed where it was)."""
        n = len(self.app.session.state.comm)
        if self.num_comm.value != n:
            self.num_comm.value = n

    def refresh_names(self) -> None:
        """Mode, rule and strategy as the session has them."""
        st = self.app.session.state
        self.refresh_mode()
        self.rule.value = st.selection
        self.extraction.value = st.extraction

    def refresh_mode(self) -> None:
        self.mode.value = MODE_LABELS[self.app.session.state.mode]

    def _pick_candidate(self, label: str) -> None:
        if label == NO_CANDIDATE:
            self.app.on_pick_candidate(None)
        elif label in self.candidate_of:
            self.app.on_pick_candidate(self.candidate_of[label])

    def refresh_result(self) -> None:
        """What follows the pipeline's result: the words under the rule and strategy, the
        candidate picker (ranked by the selected mode) and its box, and the plots."""
        s = self.app.session
        set_markdown(self.words, talk_markdown(s))
        self.refresh_candidate()
        self.plots.refresh(s, self.app.outcomes.snapshot(), self.app.candidate)

    def refresh_candidate(self) -> None:
        """The picker lists the candidates by rank in the selected mode, the picked one its
        value; the box below gives its rank, scores and collisions."""
        s, picked = self.app.session, self.app.candidate
        opts = candidate_options(s.result(all_modes=False))
        self.candidate_of = {label: i for label, i in opts}
        labels = [NO_CANDIDATE] + [label for label, _ in opts]
        value = next((label for label, i in opts if i == picked), NO_CANDIDATE)
        if list(self.candidate.options) != labels:
            self.candidate.options = labels
        if self.candidate.value != value:
            self.candidate.value = value
        set_markdown(self.candidate_text, candidate_markdown(candidate_info(s, picked))
                     if picked is not None else
                     "*Pick a candidate here or click its line on the canvas.*")

    def refresh_compare(self) -> None:
        """The compare view's checkbox and second mode as the client has them."""
        layers = self.app.layers
        if layers is not None and self.compare.value != layers.visible["compare"]:
            self.compare.value = layers.visible["compare"]
        label = MODE_LABELS[self.app.compare_with]
        if self.compare_mode.value != label:
            self.compare_mode.value = label
        on = layers is not None and layers.visible["compare"]
        set_markdown(self.compare_text, compare_markdown(self.app.session, self.app.compare_with)
                     if on and self.app.session.entry is not None else "")


class EditTab:
    """The selected agent, adding and removing occluders and pedestrians, their typed poses,
    the adversarial generator, undo / redo and the exports.

    Attributes:
        commonroad: the CommonRoad download button (disabled, its hint the install command,
            without the ``[commonroad]`` extra: ``cobev_app.model.export.commonroad_status``).
    """

    def __init__(self, tab, gui, app) -> None:
        self.app = app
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
                safe(lambda e: self._remove())
            )
            gui.add_button("Generate adversarial augmentation", icon="bolt", color="red").on_click(
                safe(lambda e: app.on_generate_adversarial(self.seed.value))
            )
            self.seed = gui.add_number("Seed", 0, min=0, step=1)
            undo = gui.add_button_group("History", ("Undo", "Redo"))
            undo.on_click(
                safe(lambda e: app.on_undo() if e.target.value == "Undo" else app.on_redo())
            )
            with gui.add_folder("Export"):
                gui.add_button("Download scenario (.zip)", icon="download").on_click(
                    lambda e: app.on_export_zip()
                )
                ok, why = commonroad_status()
                self.commonroad = gui.add_button(
                    "Download CommonRoad scenario (.zip)", icon="road", disabled=not ok,
                    hint=why,
                )
                self.commonroad.on_click(lambda e: app.on_export_commonroad())
                gui.add_button("Download playback (.html)", icon="world-download").on_click(
                    lambda e: app.on_export_playback("html")
                )
                gui.add_button("Download playback (.viser)", icon="file-download").on_click(
                    lambda e: app.on_export_playback("viser")
                )
        self.placed.on_update(user(lambda e: self._picked_placed()))
        for box in (self.pose_x, self.pose_y, self.pose_yaw):
            box.on_update(user(lambda e: self._typed_pose()))

    def placed_index(self) -> int | None:
        """The placed agent the dropdown names (None: none)."""
        names = [p.track_id for p in self.app.session.state.placed]
        tid = str(self.placed.value).split(" ")[0]
        return names.index(tid) if tid in names else None

    def _picked_placed(self) -> None:
        """An added agent chosen in the dropdown: its pose in the fields, its gizmo drawn."""
        self.refresh_pose()
        i = self.placed_index()
        if i is not None:
            self.app.on_edit_placed(i)

    def _typed_pose(self) -> None:
        i = self.placed_index()
        if i is None:
            self.app.notify("Edit", "add an occluder or a pedestrian first")
            return
        yaw = self.pose_yaw.value
        if not isinstance(yaw, (int, float)) or not abs(yaw) <= MAX_YAW_DEG:
            self.app.notify("Value refused", f"yaw (deg): {yaw} is outside "
                            f"-{MAX_YAW_DEG:g}..{MAX_YAW_DEG:g}", color="red")
            self.refresh_pose()
            return
        failed = len(self.app.errors)
        self.app.on_move_placed(i, self.pose_x.value, self.pose_y.value, float(np.deg2rad(yaw)))
        if len(self.app.errors) > failed:  # refused: the boxes show the pose the agent has
            self.refresh_pose()

    def _remove(self) -> None:
        i = self.placed_index()
        if i is not None:
            self.app.on_remove_placed(i)

    def refresh_placed(self) -> None:
        """The dropdown lists the placed agents; a new agent is the one the fields edit."""
        s = self.app.session
        opts = [f"{p.track_id} ({p.kind}, {p.origin})" for p in s.state.placed] or ["(none)"]
        grew = len(opts) > len(self.placed.options) or self.placed.options[0] == "(none)"
        self.placed.options = opts
        if self.placed.value not in opts or grew:
            self.placed.value = opts[-1]

    def refresh_pose(self) -> None:
        """The pose fields show the named agent's frame0 pose (after an Add, a typed pose, an
        undo and, once the pipeline has caught up, a drag: they kept the old values)."""
        s = self.app.session
        i = self.placed_index()
        if i is not None:
            pose = s.state.placed[i].pose_at(s.scenario0.frame0)
            for box, v in ((self.pose_x, round(float(pose[0]), 2)),
                           (self.pose_y, round(float(pose[1]), 2)),
                           (self.pose_yaw, round(float(np.rad2deg(pose[2])), 1))):
                if box.value != v:  # only what changed (a drag's refresh sends the new pose)
                    box.value = v

    def refresh_selected(self) -> None:
        set_markdown(self.selected, selection_markdown(self.app.session, self.app.selected))


class LayersTab:
    """One checkbox per scene layer, and the rays of every communicator.

    Attributes:
        boxes: layer name -> its checkbox.
    """

    def __init__(self, tab, gui, app) -> None:
        self.app = app
        self.boxes: dict[str, object] = {}
        with tab:
            for name in LAYERS:
                box = gui.add_checkbox(name, name not in DEFAULT_HIDDEN)
                box.on_update(user(lambda e, n=name: app.on_layer(n, bool(e.target.value))))
                self.boxes[name] = box
            self.rays_all = gui.add_checkbox(
                "rays of every supporter",
                False,
                hint="default: the ego and its links (the supporters whose scores it receives)",
            )
            add_markdown(gui, "The legend is on the canvas (Legend tab of the story panel).")
        self.rays_all.on_update(user(lambda e: app.on_rays_all(bool(e.target.value))))

    def refresh(self) -> None:
        layers = self.app.layers
        for name, box in self.boxes.items():
            box.value = layers.visible[name] if layers else box.value
        self.rays_all.value = self.app.rays_all


class PaperTab:
    """Table 1 (``cobev evaluate``'s ``table.md``, else the background table growing) and
    Figure 4, and a full-size window of both.

    Attributes:
        figure4: Figure 4's image once the index allows it (None before).
    """

    def __init__(self, tab, gui, app) -> None:
        self.app = app
        self.gui = gui
        live = app.table1
        with tab:
            self.progress = gui.add_progress_bar(
                0.0, animated=True, visible=live is not None and not live.job.finished
            )
            self.table1 = add_markdown(gui, figures.table1_markdown(app.catalog, live))
            self.fig_folder = gui.add_folder("Figure 4", expand_by_default=True)
            big = gui.add_button("Open Table 1 and Figure 4 full size", icon="maximize")
        big.on_click(safe(lambda e: self._modal()))
        self.figure4 = None
        self.show_figure4()

    def follow_table1(self) -> None:
        """Show the background Table 1 (``cobev_app.model.paper.LiveTable1``) as it grows, with
        its progress, until it is finished or the client leaves."""
        live, version = self.app.table1, -1
        while not self.app.closed:
            version = live.job.wait_change(version, timeout_s=2.0)
            if self.app.closed:
                return
            total = live.total
            self.progress.value = (100.0 * live.done / total if total
                                   else 100.0 * self.app.catalog.progress)
            set_markdown(self.table1, figures.table1_markdown(self.app.catalog, live))
            if live.job.finished:
                self.progress.visible = False
                return
            time.sleep(0.5)

    def show_figure4(self) -> None:
        """Figure 4 in its folder, once (nothing while the index is still being built)."""
        if self.figure4 is not None:
            return
        img = figures.figure4_image(self.app.catalog)
        if img is not None:
            with self.fig_folder:
                self.figure4 = self.gui.add_image(
                    img, label="candidates hitting unseen agents (index)"
                )

    def _modal(self) -> None:
        """Table 1 and Figure 4 in a wide modal window (the side panel is too narrow)."""
        # viser's add_modal takes no size (it raised TypeError here): the page's stylesheet
        # (cobev_app.gui.page.PAGE_CSS) widens a modal that holds a table.
        with self.gui.add_modal("Table 1 and Figure 4") as modal:
            add_markdown(self.gui, figures.table1_markdown(self.app.catalog, self.app.table1))
            img = figures.figure4_image(self.app.catalog, large=True)
            if img is not None:
                self.gui.add_image(img, label="Figure 4: candidates hitting unseen agents")
            else:
                add_markdown(self.gui, "*Figure 4 appears once the scenario index is built.*")
            self.gui.add_button("Close").on_click(lambda e: modal.close())
