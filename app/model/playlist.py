"""What the scenario list shows: the filters beside scene and kind, and the demo playlist.

- Criticality measures (commonroad-crime's columns of ``criticality.csv``,
  ``cobev_app.model.catalog.Measures``): "closest encounter <= X m" (:data:`DCE_LIMITS_M`) and
  "time to collision <= Y s" (:data:`TTC_LIMITS_S`; ``inf`` there: any finite one). A row without
  the measure (not computed, or an index without the columns) passes only "any".
- Outcome classes (:data:`CLASSES`): what the scenario does as it opens (its seeded supporters,
  the default rule and strategy), told by the same top-ranked plans as the outcome badges
  (``cobev_app.model.results.decision``): the ego alone against the selected fusion mode
  (:func:`fused_mode`: the paper's when the ego alone is selected), among the scenarios where
  that mode actually talks (links to at least one supporter; seeded supporters it links to
  none of are "no links"). The dropdown names each class in a short fixed form
  (:func:`class_label`); the details of the open scenario in full (:func:`class_words`). :class:`OutcomeIndex`
  classifies the index in a background thread, most critical first, started the first time a
  client asks for a class (every load runs the forecaster); the list then says how many are
  classified so far.
- :class:`ListFilter` applies all of them and counts what each choice would leave
  (:meth:`ListFilter.counts`), so every option carries its count; :func:`pages` cuts a long list
  into pages, none left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from cobev.pipeline import MODE_LABELS, MODES, PipelineSettings
from cobev_app.model.background import BackgroundJob
from cobev_app.model.catalog import ScenarioEntry
from cobev_app.model.results import PAPER_MODE, decision
from cobev_app.model.session import Session
from cobev_app.model.textsafe import md

#: "Closest encounter <= X m" choices (0: the recorded boxes touch or overlap).
DCE_LIMITS_M = (0.0, 0.5, 1.0, 2.0, 5.0)
#: "Time to collision <= Y s" choices (``inf``: any finite time to collision).
TTC_LIMITS_S = (1.0, 2.0, 3.0, 5.0, math.inf)
#: The outcome classes, in the order the playlist offers them (:func:`class_label`).
CLASSES = ("story", "both_collide", "fused_collides", "both_safe", "no_comm")
ALL = "all"


def fused_mode(selected: str) -> str:
    """The fusion mode the ego alone is set against: the selected one, the paper's when the
    ego alone is selected."""
    return PAPER_MODE if selected == "ego" else selected


@dataclass(frozen=True)
class Outcome:
    """A scenario's top-ranked plans as it opens.

    Attributes:
        collides: (mode, its top-ranked plan collides) for every mode of ``MODES``.
        links: (mode, how many supporters it links to) for every mode of ``MODES``.
        bytes: (mode, bytes it put on the channel) for every mode (the Talk tab's plot).
    """

    collides: tuple[tuple[str, bool], ...]
    links: tuple[tuple[str, int], ...]
    bytes: tuple[tuple[str, int], ...] = ()

    def hits(self, mode: str) -> bool:
        return dict(self.collides)[mode]

    def talks(self, mode: str) -> bool:
        """``mode`` links to at least one supporter."""
        return dict(self.links)[mode] > 0


def outcome_class(o: Outcome, selected: str) -> str:
    """The class of :data:`CLASSES` of outcome ``o`` with mode ``selected`` on screen: "no
    links" when the fused mode links to no supporter, else by what the two plans hit."""
    if not o.talks(fused_mode(selected)):
        return "no_comm"
    ego, fused = o.hits("ego"), o.hits(fused_mode(selected))
    if ego:
        return "both_collide" if fused else "story"
    return "fused_collides" if fused else "both_safe"


#: Short names of the modes in the playlist's labels (``MODE_LABELS`` is the full one).
SHORT_MODE = {"ego": "ego", "naive": "naive", "selective": "selective",
              "uncertainty": "uncertainty", "ego*": "ego*", "brake": "brake"}


def short_mode(mode: str) -> str:
    return SHORT_MODE.get(mode, mode)


def class_label(key: str, selected: str) -> str:
    """A class in the dropdown: short and of one form, "ego hits, uncertainty safe, talks"
    (at most 34 characters, the count after it; ``all``: every scenario); the full words are
    :func:`class_words`."""
    fused = short_mode(fused_mode(selected))
    return {
        ALL: "all outcomes",
        "story": f"ego hits, {fused} safe, talks",
        "both_collide": f"ego hits, {fused} hits, talks",
        "fused_collides": f"ego safe, {fused} hits, talks",
        "both_safe": f"ego safe, {fused} safe, talks",
        "no_comm": f"{fused}: no links",
    }[key]


def class_words(key: str, selected: str) -> str:
    """A class in full (the open scenario's details, the playlist's hint)."""
    fused = MODE_LABELS[fused_mode(selected)]
    talks = f"{fused} links to at least one supporter"
    return {
        ALL: "every scenario",
        "story": f"the ego alone collides, {fused} is safe ({talks})",
        "both_collide": f"the ego alone collides, {fused} collides too ({talks})",
        "fused_collides": f"the ego alone is safe, {fused} collides ({talks})",
        "both_safe": f"the ego alone is safe, {fused} is safe too ({talks})",
        "no_comm": f"{fused} links to no supporter (talk plays no part)",
    }[key]


def dce_label(limit: float | None) -> str:
    if limit is None:
        return "any"
    return "touching (0 m)" if limit == 0 else f"<= {limit:g} m"


def ttc_label(limit: float | None) -> str:
    if limit is None:
        return "any"
    return "finite" if math.isinf(limit) else f"<= {limit:g} s"


def counted(text: str, n: int) -> str:
    """An option's label: its words and how many scenarios it leaves ("<= 1 m (12)")."""
    return f"{text} ({n})"


def uncounted(label: str) -> str:
    """The words of an option's label (:func:`counted` undone; a label sent before the counts
    changed still names its option)."""
    head, sep, tail = str(label).rpartition(" (")
    return head if sep and tail.endswith(")") and tail[:-1].isdigit() else str(label)


def dce_passes(e: ScenarioEntry, limit: float | None) -> bool:
    if limit is None:
        return True
    m = e.crime
    return m is not None and m.dce_m is not None and m.dce_m <= limit


def ttc_passes(e: ScenarioEntry, limit: float | None) -> bool:
    if limit is None:
        return True
    m = e.crime
    if m is None or m.ttc_s is None or math.isinf(m.ttc_s):
        return False
    return m.ttc_s <= limit


@dataclass(frozen=True)
class ListFilter:
    """The filters of the scenario list beyond scene and kind.

    Attributes:
        dce_max_m: closest encounter at most this (None: any).
        ttc_max_s: time to collision at most this (``inf``: any finite; None: any).
        outcome: a class of :data:`CLASSES`, or ``all``.
        mode: the fusion mode on screen (the classes set the ego alone against it).
    """

    dce_max_m: float | None = None
    ttc_max_s: float | None = None
    outcome: str = ALL
    mode: str = PAPER_MODE

    def passes(self, e: ScenarioEntry, outcomes: dict) -> bool:
        if not (dce_passes(e, self.dce_max_m) and ttc_passes(e, self.ttc_max_s)):
            return False
        if self.outcome == ALL:
            return True
        o = outcomes.get(e)
        return o is not None and outcome_class(o, self.mode) == self.outcome

    def rows(self, rows: list, outcomes: dict) -> list:
        """The rows that pass, in their order (a class: only the rows classified so far)."""
        return [e for e in rows if self.passes(e, outcomes)]

    def counts(self, rows: list, outcomes: dict) -> dict:
        """How many of ``rows`` each choice leaves, the other filters as they are:
        ``{"dce": {limit: n}, "ttc": {limit: n}, "outcome": {class: n}}`` (None and ``all``:
        the choice "any")."""
        def n(f: ListFilter) -> int:
            return sum(f.passes(e, outcomes) for e in rows)

        return {
            "dce": {x: n(replace(self, dce_max_m=x)) for x in (None, *DCE_LIMITS_M)},
            "ttc": {x: n(replace(self, ttc_max_s=x)) for x in (None, *TTC_LIMITS_S)},
            "outcome": {k: n(replace(self, outcome=k)) for k in (ALL, *CLASSES)},
        }


def pages(n: int, size: int) -> list[str]:
    """Page labels of a list of ``n`` rows, ``size`` a page ("1-300 of 1440", ...)."""
    if n <= 0:
        return [f"0 of {n}"]
    return [f"{i + 1}-{min(i + size, n)} of {n}" for i in range(0, n, size)]


def page_index(label: str) -> int:
    """The page a label of :func:`pages` names (0 when it names none)."""
    head = str(label).split("-", 1)[0]
    return max(0, int(head) - 1) if head.isdigit() else 0


class OutcomeIndex:
    """Every row of a catalog's index classified by outcome (:class:`Outcome`), in a background
    thread at the lowest CPU priority, started by the first :meth:`start`
    (its ``job``, a :class:`cobev_app.model.background.BackgroundJob`: ``started``,
    ``finished``, ``error``, ``version``, ``wait_change``, ``wait_finished``).

    Args:
        catalog: the dashboard's catalog.
        settings: the pipeline settings of the dashboard.

    Attributes:
        outcomes: entry -> its :class:`Outcome` so far.
        skipped: rows that did not open (dropped from the catalog, which said why).
    """

    def __init__(self, catalog, settings: PipelineSettings | None = None) -> None:
        self.job = BackgroundJob(self._work, "cobev-outcomes", "outcome classes")
        self.catalog = catalog
        self.settings = settings or PipelineSettings()
        self.outcomes: dict[ScenarioEntry, Outcome] = {}
        self.skipped: set[ScenarioEntry] = set()

    def start(self) -> OutcomeIndex:
        """Start the classification (once); returns the index."""
        self.job.start()
        return self

    def snapshot(self) -> dict[ScenarioEntry, Outcome]:
        with self.job.cond:
            return dict(self.outcomes)

    def _work(self) -> None:
        session = Session(self.catalog, self.settings)
        version = -1
        while True:
            ready = self.catalog.ready  # read before the rows: a complete index ends the loop
            todo = [e for e in self.catalog.snapshot()
                    if e not in self.outcomes and e not in self.skipped]
            for e in todo:
                o = classify(session, e)
                with self.job.change():
                    if o is None:
                        self.skipped.add(e)
                    else:
                        self.outcomes[e] = o
            if ready and not todo:
                return
            if not todo:
                version = self.catalog.wait_change(version, timeout_s=1.0)


def classify(session: Session, e: ScenarioEntry) -> Outcome | None:
    """``e`` opened in ``session`` and its outcome; None when it does not open."""
    try:
        session.load(e)
    except ValueError:  # a row naming what is not in the data: dropped and notified
        return None
    ds = {m: decision(session, m) for m in MODES}
    return Outcome(tuple((m, not d.safe) for m, d in ds.items()),
                   tuple((m, d.links) for m, d in ds.items()),
                   tuple((m, d.bytes) for m, d in ds.items()))


def _num(x: float, unit: str) -> str:
    return "inf" if math.isinf(x) else f"{x:.2f} {unit}"


def measures_markdown(e: ScenarioEntry) -> str:
    """commonroad-crime's measures of a row in words (ids and the note escaped)."""
    m = e.crime
    if m is None:
        return "Criticality measures: none in this index (no crime_* columns)."
    if not m.computed:
        return f"Criticality measures not computed: {md(m.note)}."
    if math.isinf(m.dce_m):
        dce = "closest encounter: no agent within reach"
    else:
        dce = (f"closest encounter **{_num(m.dce_m, 'm')}** with {md(m.dce_agent)} after "
               f"{_num(m.ttce_s, 's')}")
    ttc = ("time to collision: none (no agent on the ego's lane closes in)"
           if math.isinf(m.ttc_s) else
           f"time to collision **{_num(m.ttc_s, 's')}** with {md(m.ttc_agent)}")
    return f"Criticality (commonroad-crime, recorded planning window): {dce}; {ttc}."


def entry_markdown(e: ScenarioEntry, rank: int | None, total: int,
                   outcome: Outcome | None, mode: str,
                   listed: tuple[int | None, int] | None = None) -> str:
    """The open scenario's row: its place, criticality counts, supporters, kind,
    commonroad-crime measures and outcome class in full (when classified).

    ``listed``: while a filter is on, (its place in the filtered list, 1-based, None when
    the filters leave it out; how many match): "#3 of 29 matching (rank 13 of 240)";
    None: no filter, "#13 of 240" (its rank in the whole index)."""
    if listed is not None:
        place, n = listed
        rank_words = f"rank {rank} of {total}" if rank is not None else f"{total} in all"
        where = (f"#{place} of {n} matching ({rank_words}) · " if place is not None
                 else f"not among the {n} matching ({rank_words}) · ")
    else:
        where = f"#{rank} of {total} · " if rank is not None else ""
    kind = "augmented twin" + (f" ({md(e.family)})" if e.family else "") if e.augmented else (
        "original")
    sup = ", ".join(md(c) for c in e.comm_ids) or "none"
    lines = [
        f"{where}**{e.n_collide_unseen}** candidate(s) hit an agent the ego never saw "
        f"({e.n_resolvable} of them some supporter sees); {e.n_collide} collide in all · "
        f"{kind} · seeded supporters: {sup}",
        "",
        measures_markdown(e),
    ]
    if outcome is not None:
        key = outcome_class(outcome, mode)
        lines += ["", f"Outcome as opened: {md(class_words(key, mode))}."]
    return "\n".join(lines)
