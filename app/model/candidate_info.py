"""One candidate plan, in numbers and words: its rank in the selected mode's fused ranking,
each agent's score (the ego and every link) and uncertainty weight u, the fused score, and
whether, when and with whom it collides (the Talk tab's "Candidate" box; a click on the canvas
near a candidate picks it).

Every number is read from the pipeline's result (``Session.result``, a
``cobev.pipeline.ScenarioResult``): the rank and the fused score from its ``ranking`` and
``scores``, an agent's score from its ``ScoreTable`` (``tables[a].min_score()``, the min_t C of
Eq. 13-15), u from that table through the pipeline's own Eq. (16)
(``cobev.planning.uncertainty_weight``, what ``fuse_uncertainty`` multiplies by), the links
from ``links``, the collisions from ``collisions`` (``CollisionResult``: which agent, at which
planning step) and "never seen" from ``unseen``. Nothing is worked out again here.

Track ids come from data: :func:`candidate_markdown` passes each through
:func:`cobev_app.model.textsafe.md`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobev.pipeline import MODE_LABELS
from cobev.planning import FUSION_MODES, uncertainty_weight
from cobev_app.model.textsafe import md

#: A click farther than this (metres) from every candidate's line picks none.
PICK_CANDIDATE_M = 1.0
#: The ``tables`` key of ground-truth vision (ego*) in a ``ScenarioResult``.
EGO_STAR_TABLE = -1


@dataclass(frozen=True)
class AgentScore:
    """One agent's part in a candidate's fused score.

    Attributes:
        agent: agent index in the recording; track_id: its id.
        role: ``"ego"``, ``"link"`` (a supporter whose scores the ego receives) or
            ``"ego*"`` (the ego's table from ground-truth vision).
        score: min_t C of the candidate on this agent's forecast, metres (higher = safer).
        u: the uncertainty weight of Eq. (16), or None when the mode does not use it.
    """

    agent: int
    track_id: str
    role: str
    score: float
    u: float | None


@dataclass(frozen=True)
class Hit:
    """An agent a candidate's box overlaps in the planning window.

    Attributes:
        track_id: its id; kind: ``"pedestrian"``, ``"vehicle"`` or ``"occluder"`` (an added
            one); added: placed by the user or the generator.
        seen: the ego's lidar saw it during the observation window.
        step: the first planning step of overlap (1..T, 10 Hz); seconds: ``step / 10``.
    """

    track_id: str
    kind: str
    added: bool
    seen: bool
    step: int
    seconds: float


@dataclass(frozen=True)
class CandidateInfo:
    """One candidate in one mode.

    Attributes:
        mode: the mode whose ranking it is ranked in; candidate: its index.
        rank: its place in that ranking (1 = the chosen plan); count: how many candidates.
        fused: its fused score in that mode (the pipeline's ``scores``).
        agents: the ego's part then each link's (:class:`AgentScore`).
        uses_u: the mode weights the scores by u (Eq. 15).
        hits: whom it runs into, first first (empty: safe).
    """

    mode: str
    candidate: int
    rank: int
    count: int
    fused: float
    agents: tuple[AgentScore, ...]
    uses_u: bool
    hits: tuple[Hit, ...]

    @property
    def safe(self) -> bool:
        return not self.hits


def uses_uncertainty(mode: str) -> bool:
    """The mode is a fusion mode whose links carry the weights u (``FusionMode.sends_weights``;
    ego*, +brake and outside methods are not fusion modes: no u)."""
    fm = FUSION_MODES.get(mode)
    return bool(fm is not None and fm.sends_weights)


def candidate_info(session, candidate: int, mode: str | None = None) -> CandidateInfo:
    """Candidate ``candidate`` ranked by ``mode`` (default: the selected one) on the session's
    state (module docstring: every number from ``Session.result``)."""
    mode = session.state.mode if mode is None else mode
    res = session.result(all_modes=False, mode=mode)
    n = len(res.ranking)
    i = int(candidate)
    if not 0 <= i < n:
        raise ValueError(f"candidate {candidate} is not one of 0..{n - 1}")
    rec = session.recording
    ids = rec.track_ids
    ego = res.scenario.ego
    u_on = uses_uncertainty(mode)
    parts = ([(EGO_STAR_TABLE, ego, "ego*")] if mode == "ego*" and EGO_STAR_TABLE in res.tables
             else [(ego, ego, "ego")] + [(a, a, "link") for a in res.links])
    agents = []
    for key, a, role in parts:
        table = res.tables[key]
        u = float(uncertainty_weight(table)[i]) if u_on else None
        agents.append(AgentScore(int(a), str(ids[a]), role, float(table.min_score()[i]), u))
    rank = int(np.flatnonzero(np.asarray(res.ranking) == i)[0]) + 1
    return CandidateInfo(mode, i, rank, n, float(res.scores[i]), tuple(agents), u_on,
                         hits_of(session, res, i))


def hits_of(session, res, candidate: int) -> tuple[Hit, ...]:
    """Whom ``candidate`` runs into (``res.collisions``), by first planning step."""
    col = res.collisions
    if col is None or len(col.agents) == 0:
        return ()
    rec = session.recording
    n_base = session.base.num_agents
    kinds = {p.track_id: p.kind for p in session.state.placed}
    first = col.first_step[candidate]
    out = []
    for k in np.flatnonzero(col.collides[candidate]):
        a = int(col.agents[k])
        tid = str(rec.track_ids[a])
        added = a >= n_base
        kind = ("pedestrian" if rec.is_pedestrian[a]
                else "occluder" if added and kinds.get(tid) == "occluder" else "vehicle")
        step = int(first[k]) + 1
        out.append(Hit(tid, kind, added, not bool(res.unseen[a]), step, 0.1 * step))
    return tuple(sorted(out, key=lambda h: (h.step, h.track_id)))


def hit_phrase(h: Hit, esc=md) -> str:
    """"PA1 (pedestrian, added, never seen) at step 6 (+0.6 s)" (the id through ``esc``)."""
    what = [h.kind] + (["added"] if h.added else []) + ["seen" if h.seen else "never seen"]
    return f"{esc(h.track_id)} ({', '.join(what)}) at step {h.step} (+{h.seconds:.1f} s)"


def fusion_words(info: CandidateInfo) -> str:
    """How the fused score is made from the agents' scores, in the paper's terms."""
    if info.mode == "ego*":
        return "the ego's score with ground-truth vision (no occlusion)"
    if info.mode == "brake":
        return ("the ego's score, re-ordered by the +brake rule (within 0.1 m of the best, the "
                "hardest braking first)")
    fm = FUSION_MODES.get(info.mode)
    if fm is None:
        return f"{md(MODE_LABELS.get(info.mode, info.mode))}'s own score"
    if fm.participants == "ego":
        return "the ego's score"
    if info.uses_u:
        return "sum of u x score over the ego and its links (Eq. 15)"
    return "sum of the scores of the ego and its links (Eq. 13/14)"


def candidate_markdown(info: CandidateInfo) -> str:
    """The candidate box: rank, fused score, one table row per agent, and its collisions."""
    mode = md(MODE_LABELS.get(info.mode, info.mode))
    chosen = " (the chosen plan)" if info.rank == 1 else ""
    lines = [
        f"**Candidate {info.candidate}**: rank **{info.rank}** of {info.count} in {mode}"
        f"{chosen}; fused score **{info.fused:.2f}** ({fusion_words(info)})",
        "",
        "| agent | role | score min_t C (m) |" + (" u (Eq. 16) |" if info.uses_u else ""),
        "| --- | --- | --- |" + (" --- |" if info.uses_u else ""),
    ]
    for a in info.agents:
        u = f" {a.u:.2f} |" if a.u is not None else ""
        lines.append(f"| {md(a.track_id)} | {md(a.role)} | {a.score:.2f} |{u}")
    lines.append("")
    if info.safe:
        lines.append("Safe: its box overlaps no agent in the planning window (+0.1 to +1.0 s).")
    else:
        lines.append("**Collides** with " + "; ".join(hit_phrase(h) for h in info.hits) + ".")
    return "\n".join(lines)


def pick_candidate(res, xy, radius_m: float = PICK_CANDIDATE_M) -> int | None:
    """The candidate whose drawn line (from the ego at t = 0 through its poses) passes nearest
    the world point ``xy``, within ``radius_m``; the better-ranked one where lines coincide
    (they share their start); None when none is that close."""
    start = res.forecasts[res.scenario.ego].pose[:2]
    poses = np.asarray(res.candidates_world)[..., :2]  # Shape: (N, T, 2)
    n = len(poses)
    pts = np.concatenate([np.broadcast_to(start, (n, 1, 2)), poses], axis=1)
    a, b = pts[:, :-1], pts[:, 1:]  # Shape: (N, T, 2) each
    ab = b - a
    p = np.asarray(xy, dtype=np.float64)
    s = np.clip(np.einsum("ntk,ntk->nt", p - a, ab)
                / np.maximum(np.einsum("ntk,ntk->nt", ab, ab), 1e-12), 0.0, 1.0)
    d = np.linalg.norm(a + s[..., None] * ab - p, axis=-1).min(axis=1)  # Shape: (N,)
    near = d <= min(float(d.min()) + 1e-3, radius_m)
    if not near.any():
        return None
    order = np.asarray(res.ranking)
    return int(order[np.isin(order, np.flatnonzero(near))][0])


def candidate_options(res) -> list[tuple[str, int]]:
    """The candidate picker's options, best-ranked first: ("#1 · candidate 7 (safe)", 7)."""
    out = []
    for r, i in enumerate(np.asarray(res.ranking).tolist()):
        state = "collides" if res.colliding[i] else "safe"
        out.append((f"#{r + 1} · candidate {i} ({state})", int(i)))
    return out


def ego_star_note(session) -> str:
    """Why ground-truth vision (ego*) runs into an agent the ego "never saw", when its chosen
    plan does (else ""): "never seen" is the ego's own lidar; ego* observes every box in range
    with nothing occluded, so occlusion is not why: the agent was not there to see before
    t = 0, every candidate collides, or the forecast (or a tie) put this plan first (numbers
    from the ego* result, presence from the recording)."""
    res = session.result(all_modes=False, mode="ego*")
    best = int(res.ranking[0])
    unseen = [h for h in hits_of(session, res, best) if not h.seen]
    if not unseen:
        return ""
    rec, sc = session.recording, res.scenario
    names = ", ".join(md(h.track_id) for h in unseen)
    head = (f"**Why ego\\* hits {names}**: \"never seen\" is what the ego's own lidar missed in "
            "the 3 s observed; ego\\* observes with ground-truth vision (every box in range, "
            "nothing occluded), so occlusion is not the reason. ")
    _, present = rec.window(sc.obs_frames)
    late = [h for h in unseen if not present[rec.index_of(h.track_id)].any()]
    if late:
        head += (f"{', '.join(md(h.track_id) for h in late)} enters the recording only after "
                 "t = 0: no vision could have seen it. ")
    colliding = np.asarray(res.colliding, bool)
    if colliding.all():
        return head + f"Every one of its {len(colliding)} candidates collides: no plan avoids it."
    scores = np.asarray(res.scores, np.float64)
    safe_best = float(scores[~colliding].max())
    af = res.forecasts.get(EGO_STAR_TABLE) or res.forecasts[sc.ego]
    if scores[best] > safe_best:
        return head + (f"Its forecast ({md(af.source)}) scores this plan {scores[best]:.2f} m "
                       f"clear, above the best safe plan ({safe_best:.2f} m).")
    return head + (f"This plan ties with the best safe plan at {scores[best]:.2f} m and the "
                   "neutral tie order put it first.")


#: What each extraction strategy (``cobev.planning.EXTRACTION_STRATEGIES``) reads under the
#: ego's box to give one score C per candidate and step (Eq. 6).
EXTRACTION_WORDS = {
    "min": "the paper's minimum on the continuous box: its clearance to the nearest forecast-"
           "occupied cell (negative inside one), exact box contact; the default",
    "min_cells": "the smallest SDF value at the cell centres under the box (the cell-centre "
                 "reading of the minimum)",
    "max": "the largest SDF value under the box (optimistic: one free cell makes it look clear)",
    "avg": "the mean SDF value under the box",
}
#: What each selection rule (``cobev.planning.SELECTION_RULES``) links (Eq. 12).
SELECTION_WORDS = {
    "more_concerned": "links every supporter more concerned than the ego (concern w above the "
                      "ego's)",
    "argmax": "links the single most concerned supporter, if it is more concerned than the ego",
}


def talk_markdown(session) -> str:
    """The Talk tab's words under the rule and strategy: what a supporter and a link are, what
    the selected rule and extraction do, and (ego* selected) why it collides."""
    st = session.state
    lines = [
        "A **supporter** is an agent that could talk to the ego; a **link** is a supporter the "
        "ego selects and whose scores it receives.",
        "",
        f"Selection rule **{md(st.selection)}**: "
        f"{SELECTION_WORDS.get(st.selection, 'an outside rule')}.",
        "",
        f"Extraction **{md(st.extraction)}**: each agent scores a candidate by "
        f"{EXTRACTION_WORDS.get(st.extraction, 'an outside strategy')} (Eq. 6), then takes the "
        "minimum over the 10 planning steps.",
    ]
    if st.mode == "ego*":
        note = ego_star_note(session)
        if note:
            lines += ["", note]
    return "\n".join(lines)
