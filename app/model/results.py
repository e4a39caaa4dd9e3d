"""What the numbers say, in words: the results table, the story title and outcome banner,
and the summary of agents the ego never saw. Text only (markdown); every number comes from
``Session.result`` (``cobev.pipeline.run_scenario``) and ``Session.collisions``.

Ids, scene and recording names come from data: inside markdown they go through
:func:`cobev_app.textsafe.md`, inside the banner's HTML through :func:`cobev_app.textsafe.html`;
:func:`plan_phrase` and :func:`unseen_summary` pass each id through their ``esc`` argument
(``md`` where the phrase goes into markdown; the banner escapes the whole phrase as HTML)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobev.pipeline import MODE_LABELS, MODES
from cobev_app.textsafe import html, md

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


def unseen_present(session) -> np.ndarray:
    """Agents in the window (present at any of its frames, the ego excluded) the ego never saw."""
    rec, sc = session.recording, session.scenario0
    _, present = rec.window(sc.frames)
    mask = session.unseen() & present.any(axis=1)
    mask[sc.ego] = False
    return np.flatnonzero(mask)


def decision(session, mode: str) -> Decision:
    """The top-ranked plan of ``mode`` on the session's state and what it runs into."""
    res = session.result(all_modes=False, mode=mode)
    col = session.collisions()
    ids = session.recording.track_ids
    best = int(res.ranking[0])
    hit_k = np.flatnonzero(col.collides[best]) if len(col.agents) else np.zeros(0, int)
    agents = [int(col.agents[k]) for k in hit_k]
    unseen = session.unseen()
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


def title_markdown(session) -> str:
    """One line: where, when, who."""
    e, sc = session.entry, session.scenario0
    kind = " · augmented twin (an inserted occluder hides a pedestrian)" if e.augmented else ""
    return (
        f"**{md(sc.scene)}/{md(sc.recording)} · frame {sc.frame0} · ego {md(sc.ego_id)}**"
        f"{kind} · {len(session.state.comm)} communicator(s) on"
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
    col = session.collisions()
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
        role = "ego" if a == sc.ego else ("linked" if a in res.links else "supporter")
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
