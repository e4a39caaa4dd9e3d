"""The Talk tab's plots (viser's uPlot, ``gui.add_uplot``): (a) each agent's concern w against
the selection threshold, (b) the candidates' fused scores sorted, the chosen one marked, and
(c) bytes on the channel against outcome over the scenarios the playlist has classified.

Every number comes from the pipeline's result (``Session.result``: ``concern``, ``links``,
``scores``, ``ranking``, ``colliding``, ``bytes``) or from the playlist's outcome classes
(``cobev_app.model.playlist.OutcomeIndex``: each scenario's top-ranked plan and its bytes, per
mode, as the scenario opens). The data functions (:func:`concern_data`, :func:`fused_data`,
:func:`bytes_data`) are plain numpy and tested alone; :class:`Plots` sends them, only when they
changed. Track ids never go into a plot (uPlot's title and legend are text, but the words under
each plot carry the ids, through :func:`cobev_app.model.textsafe.md`).

Where a series has no value at some x it holds NaN; every plot's scales have explicit ranges,
so a NaN never reaches uPlot's auto-ranging (it draws no point there). uPlot reads x as time
unless the x scale says ``time: False``.
"""

from __future__ import annotations

import numpy as np

from cobev.pipeline import MODE_LABELS
from cobev_app.model.textsafe import add_markdown, md, set_markdown

#: Series colours (CSS): the ego's concern and the fused scores, links, the threshold, colliding
#: candidates, the chosen plan, the picked candidate (as on the canvas).
BLUE, GREEN, RED, DARK_RED, CHOSEN, PICKED = (
    "#1e88e5", "#2e7d32", "#c62828", "#b00020", "rgb(0, 90, 255)", "rgb(0, 210, 255)")
PLOT_HEIGHT_PX = 190


def _points(label: str, color: str, size: float = 8.0, line: bool = False) -> dict:
    return {"label": label, "stroke": color, "width": 1.5 if line else 0,
            "points": {"show": True, "size": size, "width": 1.5, "stroke": color, "fill": color}}


def _range(lo: float, hi: float, pad: float = 0.08) -> tuple[float, float]:
    if not hi > lo:
        lo, hi = lo - 1.0, hi + 1.0
    d = (hi - lo) * pad
    return (float(lo - d), float(hi + d))


def concern_data(res) -> dict:
    """(a): x 0 = the ego, 1.. its supporters (the scenario's order); each agent's concern w,
    the links' again (NaN for the others) and the threshold a supporter's w must exceed to be
    linked by the selection rules (the ego's own w, Eq. 12)."""
    sc = res.scenario
    agents = [sc.ego, *sc.comm]
    w = np.array([res.concern[a] for a in agents], dtype=np.float64)
    linked = np.array([res.concern[a] if a in res.links else np.nan for a in agents])
    x = np.arange(len(agents), dtype=np.float64)
    return {"agents": agents, "x": x, "w": w, "linked": linked,
            "threshold": np.full(len(agents), w[0])}


def fused_data(res, picked: int | None = None) -> dict:
    """(b): x = rank 1..N; the fused scores best first; the colliding ones again (NaN for the
    safe); the chosen plan (rank 1) and the ``picked`` candidate (NaN elsewhere)."""
    order = np.asarray(res.ranking)
    f = np.asarray(res.scores, dtype=np.float64)[order]
    hit = np.asarray(res.colliding, bool)[order]
    chosen = np.full(len(f), np.nan)
    chosen[0] = f[0]
    mark = np.full(len(f), np.nan)
    if picked is not None and picked in order:
        k = int(np.flatnonzero(order == picked)[0])
        mark[k] = f[k]
    return {"x": np.arange(1, len(f) + 1, dtype=np.float64), "fused": f,
            "colliding": np.where(hit, f, np.nan), "chosen": chosen, "picked": mark}


def bytes_data(outcomes: dict, mode: str, here: tuple[int, bool] | None = None) -> dict:
    """(c): over the classified scenarios (``OutcomeIndex.snapshot()``), for ``mode``: x = the
    distinct byte counts its plans put on the channel, the share of those scenarios whose
    top-ranked plan collides (%) and how many there are; ``here`` = (bytes, collides) of the
    open scenario as it is now, marked at its x (NaN elsewhere)."""
    pairs = [(dict(o.bytes)[mode], o.hits(mode)) for o in outcomes.values()
             if mode in dict(o.bytes)]
    xs = sorted({b for b, _ in pairs} | ({here[0]} if here is not None else set()))
    n = np.array([sum(b == x for b, _ in pairs) for x in xs], dtype=np.float64)
    hit = np.array([sum(h for b, h in pairs if b == x) for x in xs], dtype=np.float64)
    share = np.where(n > 0, 100.0 * hit / np.maximum(n, 1), np.nan)
    mine = np.full(len(xs), np.nan)
    if here is not None:
        mine[xs.index(here[0])] = 100.0 if here[1] else 0.0
    return {"x": np.array(xs, dtype=np.float64), "share": share, "n": n, "here": mine,
            "scenarios": len(pairs)}


class Plots:
    """The three plots of the Talk tab and the words under each (built in the tab's folder).

    Attributes:
        concern, fused, bytes: the uPlot handles; concern_text, fused_text, bytes_text: the
            markdown under them.
    """

    def __init__(self, gui) -> None:
        empty = (np.zeros(1), np.zeros(1))
        self.concern = gui.add_uplot(
            empty + (np.zeros(1), np.zeros(1)),
            ({"label": "agent"}, _points("concern w", BLUE, 9), _points("link", GREEN, 12),
             {"label": "threshold (ego's w)", "stroke": RED, "width": 2, "dash": (6, 4),
              "points": {"show": False}}),
            title="Concern w per agent vs the selection threshold", height=PLOT_HEIGHT_PX,
            axes=({"label": "agent (0 = ego)"}, {"label": "concern w"}))
        self.concern_text = add_markdown(gui, "")
        self.fused = gui.add_uplot(
            empty + (np.zeros(1), np.zeros(1), np.zeros(1)),
            ({"label": "rank"}, _points("fused score", BLUE, 4, line=True),
             _points("collides", RED, 6), _points("chosen", CHOSEN, 12),
             _points("picked", PICKED, 12)),
            title="Fused scores, best first (selected mode)", height=PLOT_HEIGHT_PX,
            axes=({"label": "rank"}, {"label": "fused score"}))
        self.fused_text = add_markdown(gui, "")
        self.bytes = gui.add_uplot(
            empty + (np.zeros(1), np.zeros(1)),
            ({"label": "bytes"}, _points("plans colliding (%)", DARK_RED, 9),
             {**_points("scenarios", BLUE, 5, line=True), "scale": "n"},
             _points("this scenario (%)", CHOSEN, 12)),
            title="Bytes on the channel vs outcome (classified scenarios)",
            height=PLOT_HEIGHT_PX,
            axes=({"label": "bytes"}, {"label": "% colliding"},
                  {"scale": "n", "side": 1, "label": "scenarios", "grid": {"show": False}}))
        self.bytes_text = add_markdown(gui, "")

    @staticmethod
    def _send(handle, data: tuple, scales: dict) -> None:
        """New data and scales, only what changed (each assignment is a message)."""
        old = handle.data
        if len(old) != len(data) or not all(
                a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
                for a, b in zip(old, data, strict=True)):
            handle.data = data
        if handle.scales != scales:
            handle.scales = scales

    def refresh(self, session, outcomes: dict, picked: int | None = None) -> None:
        """All three plots for the session's state (the selected mode)."""
        res = session.result(all_modes=False)
        ids = session.recording.track_ids
        c = concern_data(res)
        top = float(np.nanmax(c["w"])) if len(c["w"]) else 1.0
        self._send(self.concern, (c["x"], c["w"], c["linked"], c["threshold"]),
                   {"x": {"time": False, "range": (-0.5, len(c["x"]) - 0.5)}, "y": {"range": _range(0.0, top)}})
        names = [f"{k} = {'ego ' if k == 0 else 'supporter '}{md(ids[a])}"
                 + (" (link)" if a in res.links else "") for k, a in enumerate(c["agents"])]
        set_markdown(self.concern_text,
                     f"x: {', '.join(names)}. A supporter more concerned than the ego (above "
                     f"the dashed line, w = {c['threshold'][0]:.1f}) is linked by the rule "
                     "*more_concerned*; *argmax* links only the highest.")
        f = fused_data(res, picked)
        self._send(self.fused, (f["x"], f["fused"], f["colliding"], f["chosen"], f["picked"]),
                   {"x": {"time": False, "range": (0.0, len(f["x"]) + 1.0)},
                    "y": {"range": _range(float(f["fused"].min()), float(f["fused"].max()))}})
        mode = session.state.mode
        best = int(res.ranking[0])
        set_markdown(self.fused_text,
                     f"{md(MODE_LABELS[mode])}: the chosen plan is candidate {best} "
                     f"({'collides' if res.colliding[best] else 'safe'}); "
                     f"{int(np.sum(res.colliding))} of {len(f['x'])} candidates collide (red).")
        here = (int(res.bytes), bool(res.colliding[best]))
        b = bytes_data(outcomes, mode, here)
        hi = float(b["x"].max()) if len(b["x"]) else 1.0
        self._send(self.bytes, (b["x"], b["share"], b["n"], b["here"]),
                   {"x": {"time": False, "range": (-0.05 * hi - 1.0, 1.05 * hi + 1.0)},
                    "y": {"range": (-5.0, 105.0)},
                    "n": {"range": (0.0, float(max(b["n"].max(initial=0.0), 1.0)) * 1.1)}})
        if b["scenarios"]:
            words = (f"Over the {b['scenarios']} scenario(s) the playlist has classified, "
                     f"{md(MODE_LABELS[mode])} as each opens: the share whose plan collides at "
                     "each byte count, and how many (blue, right scale).")
        else:
            words = ("No scenario classified yet: choose an outcome class under Scenario -> "
                     "Playlist to classify them in the background; only this scenario is "
                     "shown.")
        set_markdown(self.bytes_text, words + f" This scenario now: {here[0]} B, "
                     f"{'collides' if here[1] else 'safe'}.")
