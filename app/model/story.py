"""The story on the canvas: a floating panel over the top of the scene with the title, the
outcome of every mode, the guided sequence of the paper's Figure 1 on live data (blind ego ->
who is concerned -> talk -> fused plan), and the legend of every colour in use.

:data:`STEPS` says what each step shows; :func:`step_markdown` says it in words from the live
result; :class:`StoryPanel` is the viser panel (it only calls ``cobev_app.on_*``).
"""

from __future__ import annotations

from dataclasses import dataclass

from cobev.pipeline import MODE_LABELS
from cobev_app.legend import legend_html
from cobev_app.results import (
    PAPER_MODE,
    banner_html,
    decision,
    plan_phrase,
    title_markdown,
    unseen_summary,
)
from cobev_app.textsafe import add_html, add_markdown, md, set_html, set_markdown

#: Width of the floating story panel, CSS pixels (the camera frames below it).
STORY_WIDTH_PX = 900


@dataclass(frozen=True)
class Step:
    """One step of the guided sequence.

    Attributes:
        key: short name.
        label: button label.
        mode: fusion mode shown.
        rays_all: rays and shadows of every communicator (not only the linked ones).
        layers: (layer, visible) pairs set when the step opens.
    """

    key: str
    label: str
    mode: str
    rays_all: bool
    layers: tuple[tuple[str, bool], ...]


STEPS = (
    Step("blind", "1 Blind ego", "ego", False,
         (("shadow", True), ("rays", True), ("candidates", True), ("links", False))),
    Step("concern", "2 Who is concerned", "ego", True,
         (("shadow", True), ("rays", True), ("candidates", False), ("links", False))),
    Step("talk", "3 Talk", PAPER_MODE, False,
         (("shadow", True), ("rays", True), ("candidates", False), ("links", True))),
    Step("fused", "4 Fused plan", PAPER_MODE, False,
         (("shadow", True), ("rays", True), ("candidates", True), ("links", True))),
)
STEP_LABELS = tuple(s.label for s in STEPS)


def _sentence(text: str) -> str:
    """``text`` with its first letter upper case (the rest as it is: ids keep their case)."""
    return text[:1].upper() + text[1:]


def _outcome(d) -> str:
    """"is **safe**" or "**collides with PA1 (never seen) after 0.6 s**" (ids escaped)."""
    return "is **safe**" if d.safe else f"**{plan_phrase(d, md)}**"


def step_markdown(session, index: int) -> str:
    """The words of step ``index`` for the session's scenario."""
    step = STEPS[index]
    ids = session.recording.track_ids
    sc = session.scenario0
    if step.key == "blind":
        d = decision(session, "ego")
        return (
            f"**{step.label}.** The ego (red) sees only its own lidar; grey is its shadow. "
            f"{_sentence(unseen_summary(session, md))}. Alone, its best plan (blue) "
            f"{_outcome(d)}."
        )
    res = session.result(all_modes=False, mode=PAPER_MODE)
    if step.key == "concern":
        ws = ", ".join(
            f"{'ego' if a == sc.ego else md(ids[a])} {w:.1f}" for a, w in res.concern.items()
        )
        linked = ", ".join(md(ids[a]) for a in res.links) or "nobody"
        return (
            f"**{step.label}.** Every communicator forecasts its own view, scores the ego's 64 "
            f"plans in it and broadcasts one number, its concern w (Eq. 11): {ws}. "
            f"Rule *{md(session.state.selection)}*: the ego talks to **{linked}**."
        )
    if step.key == "talk":
        from cobev.planning import raster_bytes

        grid = session.base_settings.sim.grid
        horizon = res.forecasts[sc.ego].forecast.horizon
        raw = len(res.links) * raster_bytes(horizon, *grid.size)
        linked = ", ".join(md(ids[a]) for a in res.links) or "nobody"
        return (
            f"**{step.label}.** The ego exchanges candidate scores with **{linked}** "
            f"({len(res.links)} link(s), **{res.bytes} B** on the channel; sending the raw "
            f"forecast rasters instead would take {raw / 1e6:.1f} MB)."
        )
    d, alone = decision(session, PAPER_MODE), decision(session, "ego")
    same = " (the same plan)" if d.candidate == alone.candidate else ""
    if not res.links:
        why = ("no communicator is switched on" if not res.scenario.comm else
               "no supporter is more concerned than the ego, so it talks to nobody")
        return (
            f"**{step.label}.** Here {why}: {md(MODE_LABELS[PAPER_MODE])} ranks the ego's own "
            f"scores, weighted by its own uncertainty (Eq. 15). Its best plan {_outcome(d)}; "
            f"ego only, its best plan {_outcome(alone)}{same}."
        )
    return (
        f"**{step.label}.** Fusing their scores ({md(MODE_LABELS[PAPER_MODE])}, "
        f"Eq. 13-16), the ego's best plan {_outcome(d)}; alone, its best plan "
        f"{_outcome(alone)}{same}."
    )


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


#: How many of the most critical scenarios ``choose_opening`` runs the pipeline on.
OPENING_CANDIDATES = 24
_OPENINGS: dict[tuple, object] = {}


def tells_the_story(session) -> bool:
    """The blind ego's top plan hits an agent it never saw, and the paper's method's top plan
    is safe."""
    alone = decision(session, "ego")
    return bool(alone.hit_unseen) and decision(session, PAPER_MODE).safe


def choose_opening(catalog, settings, limit: int = OPENING_CANDIDATES):
    """The opening scenario: the one an exported root pins (``Catalog.pinned``), else chosen
    by outcome among the first ``limit`` entries of the index (as far as it is built), most
    critical first: the first with supporters where :func:`tells_the_story` by talking (the
    paper's method uses a link); else the first that tells it at all (a twin without supporters,
    whose own uncertainty weights avoid the danger); else the most critical entry. None for an
    empty index. Entries without supporters are not loaded once a fallback is known (every load
    runs the forecaster). Memoised per catalog index and settings."""
    from cobev_app.session import Session

    rows = catalog.snapshot()
    if not rows:
        return None
    pinned = [e for e in rows if catalog.pinned(e) is not None]
    if pinned:  # an exported scenario opens as the user left it
        return pinned[0]
    key = (id(catalog), catalog.version, len(rows), settings)
    if key not in _OPENINGS:
        s = Session(catalog, settings)
        talked = fallback = None
        for e in rows[:limit]:
            if fallback is not None and not e.comm_ids:
                continue
            try:
                s.load(e)
            except ValueError:  # a row naming what is not in the data: dropped and notified
                continue
            if tells_the_story(s):
                if e.comm_ids and decision(s, PAPER_MODE).links > 0:
                    talked = e
                    break
                fallback = fallback or e
        left = catalog.snapshot()  # without the rows that did not open
        best = talked or fallback or (left[0] if left else None)
        _OPENINGS[key] = best
    return _OPENINGS[key]
