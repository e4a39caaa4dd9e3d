"""The results panel of one session: every mode side by side, concern, links and bytes."""

from __future__ import annotations

import numpy as np

from cobev.pipeline import MODE_LABELS, MODES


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
