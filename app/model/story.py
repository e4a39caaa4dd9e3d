"""The story a scenario tells: the guided sequence of the paper's Figure 1 on live data (blind
ego -> who is concerned -> talk -> fused plan) and the scenario the dashboard opens on.

:data:`STEPS` says what each step shows; :func:`step_markdown` says it in words from the live
result; :func:`choose_opening` picks the opening scenario by outcome. The panel that shows them
over the canvas is ``cobev_app.gui.story_panel.StoryPanel``.
"""

from __future__ import annotations

from dataclasses import dataclass

from cobev.pipeline import MODE_LABELS
from cobev_app.model.results import PAPER_MODE, decision, plan_phrase, unseen_summary
from cobev_app.model.session import Session
from cobev_app.model.textsafe import md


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
            f"**{step.label}.** Every supporter forecasts its own view, scores the ego's 64 "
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
        why = ("no supporter is switched on" if not res.scenario.comm else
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
