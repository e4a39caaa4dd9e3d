"""The story on the canvas: a floating panel over the top of the scene with the title, the
outcome of every mode, the guided sequence of the paper's Figure 1 on live data
(:mod:`cobev_app.model.story`), and the legend of every colour in use
(:mod:`cobev_app.render.legend`). It only calls the client's ``on_*`` callbacks."""

from __future__ import annotations

from cobev_app.model.results import banner_html, title_markdown
from cobev_app.model.story import STEP_LABELS, STEPS, step_markdown
from cobev_app.model.textsafe import add_html, add_markdown, set_html, set_markdown
from cobev_app.render.legend import legend_html

#: Width of the floating story panel, CSS pixels (the camera frames below it).
STORY_WIDTH_PX = 900


class StoryPanel:
    """The floating panel of one client: "Story" and "Legend" tabs over the canvas."""

    def __init__(self, app) -> None:
        self.app = app
        gui = app.client.gui
        self.gui = gui
        self.step: int | None = None
        self.panel = gui.add_panel()
        with self.panel.add_tab("Story", icon="movie"):
            self.title = add_markdown(gui, "*loading...*")
            self.banner = add_html(gui, "")
            self.tour = gui.add_button_group("Guided tour", STEP_LABELS)
            self.text = add_markdown(gui, "")
            self.frames = gui.add_button_group("View", ("Frame ego", "Frame scene", "Next step"))
        with self.panel.add_tab("Legend", icon="palette"):
            self.legend = add_html(gui, "")
        self.panel.float(x=15, y=15, width=STORY_WIDTH_PX)
        self.tour.on_click(lambda e: app.on_story_step(STEP_LABELS.index(e.target.value)))
        for i, label in enumerate(STEP_LABELS):  # keys 1-4, as the tour's hint says
            key = gui.add_command(f"Tour: {label}", hotkey=str(i + 1),
                                  description=f"guided tour step {i + 1}")
            key.on_trigger(lambda _e, i=i: app.on_story_step(i))
        self.frames.on_click(lambda e: self._view(e.target.value))

    def _view(self, value: str) -> None:
        if value == "Next step":
            nxt = 0 if self.step is None else (self.step + 1) % len(STEPS)
            self.app.on_story_step(nxt)
        else:
            self.app.on_frame("ego" if value == "Frame ego" else "scene")

    def refresh(self) -> None:
        """Title, banner, step text and legend for the session's current state."""
        s = self.app.session
        if s.entry is None:
            return
        set_markdown(self.title, title_markdown(s))
        set_html(self.banner, banner_html(s))
        set_markdown(self.text, (
            step_markdown(s, self.step) if self.step is not None
            else "*Guided tour: press 1-4 or Next step to walk through the paper's Figure 1.*"
        ))
        self.refresh_legend()

    def refresh_legend(self) -> None:
        s, layers = self.app.session, self.app.layers
        res = s.result(all_modes=False)
        ids = s.recording.track_ids
        supporters = [(str(ids[a]), a in res.links, s.color_slot(a)) for a in res.scenario.comm]
        visible = dict(layers.visible) if layers is not None else {}
        set_html(self.legend, legend_html(supporters, visible, s.base_settings.d_max_m))
