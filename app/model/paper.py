"""Table 1 computed in the background on the loaded data (``cobev serve`` without ``--results``).

:class:`LiveTable1` waits for the scenario index, takes its first ``n`` critical rows (ranked by
criticality; a row is critical when some candidate hits an agent the ego never saw), opens each
as a dashboard session would (``Session.load``: an augmented twin with its regenerated occluder
and pedestrian) and scores every Table 1 method on it with the evaluation's own function
(``cobev.evaluation.scenario.evaluate_scenario``, i.e. ``cobev.pipeline.run_scenario``). After
each scenario the rows are aggregated again (``cobev.evaluation.table1.aggregate``: rates and
their bootstrap CIs), so the Paper tab shows the table growing with its progress. The thread
runs at the lowest CPU priority (``nice`` 19 on Linux) and never holds a lock a client waits on
for longer than one scenario's load; a failure becomes the table's error line, never a crash.
"""

from __future__ import annotations

import dataclasses

from cobev.evaluation.scenario import evaluate_scenario
from cobev.evaluation.table1 import PAPER, Row, aggregate
from cobev.pipeline import PipelineSettings, StageCache
from cobev_app.model.background import BackgroundJob
from cobev_app.model.session import Session
from cobev_app.model.textsafe import md

#: Critical scenarios of the index that ``cobev serve`` computes Table 1 on (``--table-scenarios``).
TABLE_SCENARIOS = 20


class LiveTable1:
    """Table 1 on the first ``n`` critical scenarios of a catalog's index, in a background thread
    (its ``job``, a :class:`cobev_app.model.background.BackgroundJob`: ``started``,
    ``finished``, ``error``, ``version``, ``wait_change``).

    Args:
        catalog: the dashboard's catalog (its index is built by the dashboard).
        settings: pipeline settings (the dashboard's; default the pipeline's defaults).
        n: how many critical scenarios (the first of the ranked index).

    Attributes:
        rows: the aggregated rows so far (``cobev.evaluation.table1.Row``).
        done, total: scenarios scored so far, and how many will be (None until the index is
            complete).
        forecaster: the forecaster that produced the forecasts (``"cnn"``, ``"cv"``,
            ``"truth"``; several joined by ``+``), "" until the first scenario is scored.
    """

    def __init__(self, catalog, settings: PipelineSettings | None = None,
                 n: int = TABLE_SCENARIOS) -> None:
        self.job = BackgroundJob(self._work, "cobev-table1", "background Table 1")
        self.catalog = catalog
        self.settings = settings or PipelineSettings()
        self.n = max(0, int(n))
        self.rows: list[Row] = []
        self.done = 0
        self.total: int | None = None
        self.forecaster = ""

    def start(self) -> LiveTable1:
        """Start the background computation (once); returns the table."""
        self.job.start()
        return self

    def _work(self) -> None:
        entries = self.catalog.entries()  # waits for the dashboard's index build
        critical = [e for e in entries if e.n_collide_unseen > 0][: self.n]
        with self.job.change():
            self.total = len(critical)
        session = Session(self.catalog, self.settings)
        results, sources = [], set()
        for e in critical:
            try:
                session.load(e)
            except ValueError:  # a row naming what is not in the data: dropped and notified
                with self.job.change():
                    self.total = self.total - 1 if self.total else 0
                continue
            r = evaluate_scenario(session.recording, session.scenario0, self.settings,
                                  cache=StageCache())
            sources |= {af.source for af in r.forecasts.values()}
            horizon = r.forecasts[r.scenario.ego].forecast.horizon
            results.append(dataclasses.replace(r, forecasts={}, tables={}))  # keep it small
            rows = aggregate(results, seed=self.settings.seed, horizon=horizon,
                             tie_rule=self.settings.tie_rule,
                             grid=self.settings.sim.grid.size)
            with self.job.change():
                self.rows, self.done = rows, len(results)
                self.forecaster = "+".join(sorted(sources))

    def markdown(self) -> str:
        """The table as the Paper tab shows it: what it was computed on, its progress, then one
        row per method (top-1 collision rate with its 95% bootstrap CI, the paper's number,
        top-10, mean links)."""
        with self.job.cond:
            rows, done, total = list(self.rows), self.done, self.total
            forecaster, error, finished = self.forecaster, self.job.error, self.job.finished
        if total is None:
            state = (f"waiting for the scenario index ({100 * self.catalog.progress:.0f}%) to "
                     f"take its first {self.n} critical scenarios")
        elif finished and not error:
            state = "complete"
        else:
            state = f"computing: {done} of {total} scenarios done"
        fc = f", forecaster **{md(forecaster)}**" if forecaster else ""
        head = [f"**Table 1**, computed on {done if rows else 0} scenario(s) of this root "
                f"(the first {total if total is not None else self.n} critical ones of the "
                f"index){fc}; {state}."]
        if error:
            head.append(f"Stopped: {md(error)}")
        if total == 0:
            head.append("The index holds no critical scenario (no candidate hits an agent the "
                        "ego never saw), so there is nothing to score.")
        if not rows:
            return "\n\n".join(head)
        lines = ["", "| method | N_com | top-1 % (95% CI) | paper | top-10 % | links |",
                 "| --- | --- | --- | --- | --- | --- |"]
        for r in rows:
            paper = PAPER.get((r.method, r.n_com))
            lines.append(
                f"| {md(r.method)} | {r.n_com} | **{r.top1:.1f}** ({r.top1_ci_low:.1f}-"
                f"{r.top1_ci_high:.1f}) | {f'{paper[0]:.1f}' if paper else '-'} | "
                f"{r.top10:.1f} | {r.links:.2f} |"
            )
        lines += ["", "Top-1: share of scenarios whose best-ranked plan collides. Paper: the "
                  "paper's Table 1 on INTERACTION. `cobev evaluate --out DIR` computes the full "
                  "table; `cobev serve --results DIR` shows it here."]
        return "\n\n".join(head) + "\n" + "\n".join(lines)
