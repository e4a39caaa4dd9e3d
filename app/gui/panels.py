"""The GUI of one client: the side panel's tabs (:mod:`cobev_app.gui.tabs`), the results panel
below them, the story panel over the canvas (:mod:`cobev_app.gui.story_panel`) and the keyboard
commands; and the thread that follows the scenario index as it is built (the link the page
opened with, the opening scenario, the list as it grows).

Widgets only call the client's named callbacks (``ClientApp.on_*``); a programmatic
``handle.value = ...`` (``event.client is None``) is ignored so refreshing a widget never
re-triggers an action.
"""

from __future__ import annotations

import logging
import threading
import time

from cobev_app.gui.story_panel import StoryPanel
from cobev_app.gui.tabs import EditTab, LayersTab, PaperTab, ScenarioTab, TalkTab, clock_markdown
from cobev_app.gui.widgets import guard_gui_updates, safe
from cobev_app.model.results import results_markdown
from cobev_app.model.textsafe import add_markdown, set_markdown

__all__ = ["Panels", "clock_markdown"]

log = logging.getLogger("cobev.app")


class Panels:
    """Builds and refreshes the GUI of ``app`` (a ``ClientApp``: its client, session, catalog,
    background Table 1 and named callbacks).

    Attributes:
        story: the story panel over the canvas.
        scenarios, talk, edit, layers, paper: the side panel's tabs.
        results: the results panel (every mode side by side), below the tabs.
    """

    def __init__(self, app) -> None:
        self.app = app
        gui = app.client.gui
        self.gui = gui
        self.story = StoryPanel(app)
        self.tabs = gui.add_tab_group()
        self.scenarios = ScenarioTab(self.tabs.add_tab("Scenario", icon="list"), gui, app)
        self.talk = TalkTab(self.tabs.add_tab("Talk", icon="antenna"), gui, app)
        self.edit = EditTab(self.tabs.add_tab("Edit", icon="pencil"), gui, app)
        self.layers = LayersTab(self.tabs.add_tab("Layers", icon="stack"), gui, app)
        self.paper = PaperTab(self.tabs.add_tab("Paper", icon="table"), gui, app)
        self.results = add_markdown(gui, "*loading...*")
        for label, key, step in (("Step forward", "K", +1), ("Step back", "J", -1)):
            cmd = gui.add_command(label, hotkey=key, description=f"time {step:+d} frame")
            cmd.on_trigger(safe(lambda _e, s=step: app.on_step_time(s)))
        play = gui.add_command("Play / pause", hotkey="P")
        play.on_trigger(safe(lambda _e: self.scenarios.set_play(not app.playing)))
        guard_gui_updates(app.client, gui, loose=(*self.scenarios.loose, self.edit.placed,
                                                  self.talk.candidate))

    def _follow_table1(self) -> None:
        """Show the background Table 1 as it grows (``PaperTab.follow_table1``); a failure is
        told, never raised."""
        try:
            self.paper.follow_table1()
        except Exception as exc:  # noqa: BLE001 - see _follow_failed
            self._follow_failed(exc, set())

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
        outcome on those rows (``cobev_app.model.story.choose_opening``), unless the user has picked
        one meanwhile. That is the only automatic load: once a scenario is shown, later rows
        never change what is loaded."""
        cat, app = self.app.catalog, self.app
        told: set[str] = set()  # each distinct failure is told once, the thread goes on
        link = None
        try:
            self.scenarios.progress.visible = not cat.ready
            link = app.address.read_link()
        except Exception as exc:  # noqa: BLE001 - see _follow_failed
            self._follow_failed(exc, told)
        version = -1
        while not app.closed:
            try:
                version = cat.wait_change(version, timeout_s=1.0)
                self.scenarios.progress.value = 100.0 * cat.progress
                self.scenarios.refresh_list()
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
        if app.closed:  # the client left
            return
        try:
            self.scenarios.progress.visible = False
            self.scenarios.refresh_list()
            self.paper.show_figure4()
        except Exception as exc:  # noqa: BLE001 - see _follow_failed
            self._follow_failed(exc, told)

    def _follow_failed(self, exc: Exception, told: set[str]) -> bool:
        """A failure while following the index (or the background Table 1): a log line and,
        once per distinct message, a notification; a page that has no scenario yet says so
        instead of "loading...". True when it had been told already (the same failure
        again)."""
        app = self.app
        text = f"{type(exc).__name__}: {exc}"
        if app.closed:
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
            self.scenarios.refresh_list()
        if s.entry is None:
            return
        if what in ("time", "all"):
            self.scenarios.refresh_time()
        if what in ("comm", "all"):
            self.talk.refresh_boxes()
        if what in ("edit", "all"):
            self.edit.refresh_placed()
        if what in ("edit", "pose", "all", "result"):  # "result": after a drag, too
            self.edit.refresh_pose()
        if what in ("select", "all", "result"):
            self.edit.refresh_selected()
        if what in ("layers", "all"):
            self.layers.refresh()
        if what == "all":
            self.talk.refresh_names()
        if what in ("result", "all"):
            set_markdown(self.results, results_markdown(s))
            self.talk.refresh_mode()
            self.talk.refresh_compare()
            self.talk.refresh_result()
            self.scenarios.refresh_timeline()
            self.story.refresh()
