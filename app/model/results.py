"""What the numbers say, in words: the results table, the story title and outcome banner,
and the summary of agents the ego never saw. Text only (markdown); every number comes from
``Session.result`` (``cobev.pipeline.run_scenario``): its rankings, links and bytes, which
candidate hits whom and when (``ScenarioResult.collisions``) and the agents the ego never saw
(``ScenarioResult.unseen``).

Ids, scene and recording names come from data: inside markdown they go through
:func:`cobev_app.model.textsafe.md`, inside the banner's HTML through
:func:`cobev_app.model.textsafe.html`;
:func:`plan_phrase` and :func:`unseen_summary` pass each id through their ``esc`` argument
(``md`` where the phrase goes into markdown; the banner escapes the whole phrase as HTML)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobev.pipeline import MODE_LABELS, MODES
from cobev_app.model.textsafe import html, md, visible

#: The paper's method, the mode the story ends on.
PAPER_MODE = "uncertainty"
#: Unseen agents within this distance of the ego are named; farther ones only counted.
NEAR_M = 30.0
#: At most this many unseen agents are named.
MAX_NAMED = 5


@dataclass(frozen=True)
class Decision:
    """One mode's top-ranked plan.

    Attributes:
        mode: mode name.
        candidate: index of the top-ranked candidate.
        hits: track ids the candidate's box overlaps in the planning window.
        hit_unseen: the subset of ``hits`` the ego never saw.
        first_s: seconds after t = 0 of the first overlap (None when safe).
        links, bytes: communication links and bytes of the mode.
    """

    mode: str
    candidate: int
    hits: tuple[str, ...]
    hit_unseen: tuple[str, ...]
    first_s: float | None
    links: int
    bytes: int

    @property
    def safe(self) -> bool:
        return not self.hits


@dataclass(frozen=True, eq=False)
class ShownPlan:
    """One plan of the compare view.

    Attributes:
        mode: the mode that chose it; label: its words (``MODE_LABELS``) and colour.
        poses: (T, 3) world (x, y, yaw) of the chosen candidate at t = 1..T.
        decision: what it runs into (:func:`decision`); outcome: that in words
            (:func:`plan_phrase`, ids through ``textsafe.visible``: a scene label is text,
            never markup).
        result: the pipeline result it comes from.
    """

    mode: str
    label: str
    poses: np.ndarray
    decision: Decision
    outcome: str
    result: object


def second_mode(selected: str, asked: str) -> str:
    """The compare view's other mode: ``asked``, unless that is the one on screen (then the
    ego alone, or the paper's mode when the ego alone is on screen)."""
    if asked != selected:
        return asked
    return PAPER_MODE if selected == "ego" else "ego"


def compared_plans(session, asked: str = "ego") -> tuple[ShownPlan, ShownPlan]:
    """The chosen plans of the selected mode (blue) and of :func:`second_mode` (orange), each
    with its outcome: the compare view (by default the ego alone against the fused mode)."""
    sel = session.state.mode
    out = []
    for m, colour in ((sel, "blue"), (second_mode(sel, asked), "orange")):
        res = session.result(all_modes=False, mode=m)
        d = decision(session, m)
        out.append(ShownPlan(m, f"{MODE_LABELS[m]} ({colour})", res.candidates_world[d.candidate],
                             d, plan_phrase(d, visible), res))
    return out[0], out[1]


def compare_markdown(session, asked: str = "ego") -> str:
    """The compare view's two plans in words (the Talk tab, beside the canvas labels)."""
    rows = []
    for p in compared_plans(session, asked):
        d = p.decision
        talk = f", {d.links} link(s)" if d.links else ""
        rows.append(f"**{md(p.label)}**: candidate {d.candidate}, {plan_phrase(d, md)}{talk}")
    return "  \n".join(rows)


def unseen_present(session) -> np.ndarray:
    """Agents in the window (present at any of its frames, the ego excluded) the ego never saw."""
    rec, sc = session.recording, session.scenario0
    _, present = rec.window(sc.frames)
    mask = session.result(all_modes=False).unseen & present.any(axis=1)
    mask[sc.ego] = False
    return np.flatnonzero(mask)


def decision(session, mode: str) -> Decision:
    """The top-ranked plan of ``mode`` on the session's state and what it runs into."""
    res = session.result(all_modes=False, mode=mode)
    col = res.collisions
    ids = session.recording.track_ids
    best = int(res.ranking[0])
    hit_k = np.flatnonzero(col.collides[best]) if len(col.agents) else np.zeros(0, int)
    agents = [int(col.agents[k]) for k in hit_k]
    unseen = res.unseen
    first = [int(col.first_step[best, k]) for k in hit_k]
    return Decision(
        mode,
        best,
        tuple(str(ids[a]) for a in agents),
        tuple(str(ids[a]) for a in agents if unseen[a]),
        0.1 * (min(first) + 1) if first else None,
        len(res.links),
        int(res.bytes),
    )


def plan_phrase(d: Decision, esc=str) -> str:
    """"collides with PA1 (never seen) after 0.6 s" or "safe" (each id through ``esc``)."""
    if d.safe:
        return "safe"
    names = ", ".join(f"{esc(h)} (never seen)" if h in d.hit_unseen else esc(h) for h in d.hits)
    return f"collides with {names} after {d.first_s:.1f} s"


def collision_step(d: Decision) -> int | None:
    """The time offset (frames after t = 0) at which ``d``'s plan first overlaps an agent."""
    return None if d.first_s is None else int(round(10 * d.first_s))


def collision_mark(d: Decision, esc=str) -> str:
    """The time slider's mark at the collision instant: "✕ PA1" (ids through ``esc``)."""
    return "\u2715 " + ", ".join(esc(h) for h in d.hits)


def plan_collision_words(d, head: str, safe: str, mark: str) -> str:
    """A decision's plan on the timeline, in words: "<head>: **collides at +0.6 s with PA1
    (never seen)** (<mark> on the time slider)" or "<head>: <safe>" (ids escaped)."""
    if d.safe:
        return f"{head}: {safe}"
    names = ", ".join(f"{md(h)} (never seen)" if h in d.hit_unseen else md(h) for h in d.hits)
    return f"{head}: **collides at +{d.first_s:.1f} s with {names}** ({mark} on the time slider)"


def collision_markdown(session) -> str:
    """The selected mode's chosen plan on the timeline, in words: "Chosen plan
    (uncertainty-aware): **collides at +0.6 s with PA1 (never seen)**" or "... safe through
    +1.0 s" (ids escaped)."""
    d = decision(session, session.state.mode)
    return plan_collision_words(d, f"Chosen plan ({md(MODE_LABELS[d.mode])})",
                                "safe through +1.0 s (no overlap in the planning window)",
                                "\u2715")


def title_markdown(session) -> str:
    """One line: where, when, who."""
    e, sc = session.entry, session.scenario0
    kind = " · augmented twin (an inserted occluder hides a pedestrian)" if e.augmented else ""
    return (
        f"**{md(sc.scene)}/{md(sc.recording)} · frame {sc.frame0} · ego {md(sc.ego_id)}**"
        f"{kind} · {len(session.state.comm)} supporter(s) on"
    )


#: Badge colours of the outcome banner: a colliding plan, a safe one.
BAD_CSS, GOOD_CSS = "#c62828", "#2e7d32"


def banner_html(session) -> str:
    """What each mode's top plan does, one coloured badge per mode (red: collides, green:
    safe; the mode on screen outlined)."""
    parts = []
    for m in MODES:
        d = decision(session, m)
        talk = f", {d.links} link(s), {d.bytes} B" if d.links else ""
        ring = "outline:3px solid #1e88e5;" if m == session.state.mode else ""
        parts.append(
            f'<span data-mode="{html(m)}" data-safe="{int(d.safe)}" style="display:inline-block;'
            f"margin:2px 4px 2px 0;padding:1px 7px;border-radius:4px;color:white;{ring}"
            f'background:{GOOD_CSS if d.safe else BAD_CSS}"><b>{html(MODE_LABELS[m])}</b>: '
            f"{html(plan_phrase(d))}{html(talk)}</span>"
        )
    return '<div style="font-size:12.5px;line-height:1.5">' + "".join(parts) + "</div>"


def unseen_summary(session, esc=str) -> str:
    """"never seen by the ego: 42 agents in the window; near it (<= 30 m): P2, PA1; hit by a
    candidate: PA1" instead of every id (each id through ``esc``)."""
    rec, sc = session.recording, session.scenario0
    ids = rec.track_ids
    agents = unseen_present(session)
    if len(agents) == 0:
        return "never seen by the ego: none"
    ego_xy = rec.state_at(sc.ego, sc.frame0)[:2]
    dist = []
    for a in agents:
        st = rec.state_at(int(a), int(sc.frame0))
        dist.append(np.inf if st is None else float(np.linalg.norm(st[:2] - ego_xy)))
    order = np.argsort(dist, kind="stable")
    near = [esc(str(ids[agents[i]])) for i in order if dist[i] <= NEAR_M]
    col = session.result(all_modes=False).collisions
    hit = {int(col.agents[k]) for k in np.flatnonzero(col.collides.any(axis=0))}
    hit_unseen = [esc(str(ids[a])) for a in agents if int(a) in hit]
    more = f" (+{len(near) - MAX_NAMED} more)" if len(near) > MAX_NAMED else ""
    text = f"never seen by the ego: {len(agents)} agent(s) in the window"
    text += f"; within {NEAR_M:.0f} m: {', '.join(near[:MAX_NAMED]) or 'none'}{more}"
    if hit_unseen:
        text += f"; hit by some candidate: {', '.join(hit_unseen)}"
    return text


def results_markdown(session) -> str:
    """The results panel: every mode side by side, then concern, links and bytes."""
    res = session.result()
    sc = res.scenario
    ids = session.recording.track_ids
    lines = [
        f"**{md(sc.scene)}/{md(sc.recording)}** frame {sc.frame0}, ego {md(sc.ego_id)}: "
        f"{int(res.colliding.sum())} of {len(res.colliding)} candidate plans collide",
        "",
        "| mode | top-1 collides | top-10 colliding | links | bytes |",
        "| --- | --- | --- | --- | --- |",
    ]
    for m in MODES:
        o = res.outcomes.get(m)
        if o is None:
            continue
        mark = " **(on)**" if m == res.mode else ""
        lines.append(
            f"| {md(MODE_LABELS[m])}{mark} | {'yes' if o.topk_collision[1] > 0 else 'no'} | "
            f"{100 * o.topk_collision[10]:.0f}% | {o.links} | {o.bytes} |"
        )
    lines += [
        "",
        "Concern w (Eq. 11): how much an agent's forecast says the ego's plans are at risk; "
        "the ego talks to supporters more concerned than itself.",
        "",
        "| agent | role | concern w |",
        "| --- | --- | --- |",
    ]
    for a, w in res.concern.items():
        role = "ego" if a == sc.ego else ("link" if a in res.links else "supporter, not linked")
        lines.append(f"| {md(ids[a])} | {role} | {w:.1f} |")
    src = {af.source for af in res.forecasts.values()}
    best = int(res.ranking[0])
    lines += [
        "",
        f"Chosen candidate {best} ({'collides' if res.colliding[best] else 'safe'}); "
        f"links: {', '.join(md(ids[a]) for a in res.links) or 'none'}; {res.bytes} bytes; "
        f"forecaster: {', '.join(md(x) for x in sorted(src))}",
        "",
        unseen_summary(session, md),
    ]
    return "\n".join(lines)


def selection_markdown(session, selected: int | None) -> str:
    """Id, role, speed and whether the ego saw the ``selected`` agent (None: nothing)."""
    a = selected
    if a is None:
        return ("*nothing selected (click an agent; a click on a candidate's line picks it in "
                "Talk -> Candidate)*")
    view = session.frame_view()
    where = {int(k): i for i, k in enumerate(view.agent_index)}
    rec = session.recording
    st = rec.state_at(a, view.frame)
    speed = "absent at this frame" if st is None else f"{float(np.hypot(st[3], st[4])):.1f} m/s"
    role = view.roles[where[a]] if a in where else "absent"
    role = {"comm": "supporter (on)" + (" and link" if a in session.result(all_modes=False).links
                                        else ", not linked"),
            "idle": "supporter (could talk), switched off"}.get(role, role)
    unseen = session.result(all_modes=False).unseen
    seen = "no, never seen in the 3 s observed" if unseen[a] else "yes"
    if a == session.scenario0.ego:
        seen = "- (it is the ego)"
    return (
        f"**selected {md(rec.track_ids[a])}**: {md(role)}, {speed} at frame {view.frame}; "
        f"seen by the ego: {seen}"
    )


def augmentation_outcome(session, aug) -> str:
    """What a generated occluder and pedestrian do to the decisions, in one sentence ("added
    occluder A2 hiding pedestrian PA2: the ego alone now collides with PA2 (never seen) after
    0.6 s; uncertainty-aware fusion with 2 links is safe"): the generator checks the recorded
    path, not the ego's plan, so success is not assumed."""
    alone, fused = decision(session, "ego"), decision(session, PAPER_MODE)
    head = f"added occluder {aug.occluder_id} hiding pedestrian {aug.pedestrian_id}"
    ego = ("the ego alone stays safe (its plan brakes or steers clear)" if alone.safe
           else f"the ego alone now {plan_phrase(alone)}")
    talk = f" with {fused.links} link(s)" if fused.links else " (no supporter linked)"
    mode = MODE_LABELS[PAPER_MODE]
    return f"{head}: {ego}; {mode}{talk} {'is safe' if fused.safe else plan_phrase(fused)}."
