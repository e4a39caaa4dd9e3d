"""Table 1 per kind of scenario: top-k collision rates, rel to ego, links, bytes, progress, hard
braking, what the chosen plan hits, paired bootstrap CIs; CSV, Markdown, PNG.

Rows are (method, n_com, kind) over the compact per-scenario records
(``cobev.evaluation.metrics.ScenarioRecord``). Kinds (``KINDS``): ``natural`` (identified
windows, resolvable or not), ``natural-resolvable`` (the subset some supporter could fix),
``twin-crossing``, ``twin-parallel``, ``original`` (the twins' windows as recorded, without the
hidden danger: what each method's caution costs in progress where there is nothing to fear) and
``all`` (every critical scenario, originals not included); scenarios where every candidate
collides are counted per kind (``n_unavoidable``) and left out of every rate. The bootstrap is paired: one
seeded set of resampled scenarios per kind, shared by all its rows, gives each row's CI and, for
the headline rows (``HEADLINE``), the CI of the difference in top-1 to ``ego`` and to the best
single-agent control (``cobev.pipeline.methods.CONTROLS``, lowest top-1 in that kind).
"""

from __future__ import annotations

import csv
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cobev.evaluation.metrics import ScenarioRecord, scenario_record, topk_share
from cobev.pipeline import ScenarioResult
from cobev.planning import raster_bytes

#: The paper's Table 1: (method, n_com) -> (top1 %, top1 rel, top10 %, top10 rel, links).
PAPER = {
    ("ego", 0): (5.8, 100, 14.3, 100, 0.000),
    ("randTraj", 0): (48.6, 837, 52.2, 365.5, 0.000),
    ("rand", 1): (8.0, 137, 22.3, 156.3, 0.783),
    ("ego+all", 3): (4.3, 75.0, 14.0, 98.0, 2.862),
    ("ego*", 0): (1.4, 25.0, 12.5, 87.8, 0.000),
    ("ego+concern", 1): (4.3, 75.0, 8.7, 60.9, 0.754),
    ("ego+concern", 2): (3.6, 62.5, 7.8, 54.8, 1.348),
    ("ego+concern", 3): (4.3, 75.0, 11.0, 77.2, 2.080),
    ("ego+concern+uncertainty", 1): (3.6, 62.5, 7.8, 54.8, 0.754),
    ("ego+concern+uncertainty", 2): (2.9, 50.0, 6.6, 46.2, 1.348),
    ("ego+concern+uncertainty", 3): (2.2, 37.5, 5.5, 38.6, 2.080),
}

COLUMNS = ("method", "n_com", "kind", "top1", "top1_rel", "top10", "top10_rel", "links", "bytes",
           "top1_ci_low", "top1_ci_high", "top10_ci_low", "top10_ci_high", "raster_bytes_f16",
           "raster_bytes_2bit", "n_scenarios", "n_unavoidable", "progress_m", "progress_rel",
           "hard_brake_pct", "hit_unseen_pct", "hit_seen_pct", "hit_pedestrian_pct",
           "hit_vehicle_pct", "hit_occluder_pct", "diff_ego", "diff_ego_lo", "diff_ego_hi",
           "best_control", "diff_control", "diff_control_lo", "diff_control_hi")

#: Table 1's kinds of scenario, in the order of the table (DESIGN section 4, "Kinds of scenario").
KINDS = ("natural", "natural-resolvable", "twin-crossing", "twin-parallel", "original", "all")
#: The rows whose differences to ``ego`` and to the best single-agent control get intervals.
HEADLINE = ("ego+concern+uncertainty", "ego+concern", "ego+all", "ego+all+brake", "ego+concern+brake")
#: Bootstrap resamples per kind.
N_BOOT = 2000

_NAN = float("nan")


@dataclass(frozen=True)
class Row:
    """One row of the table (rates, shares and differences in percent; progress in metres).

    The first fields are the paper's columns; ``kind`` and the cost, attribution and paired
    difference columns follow (README.md of this package says what each means).
    """

    method: str
    n_com: int
    top1: float
    top1_rel: float
    top10: float
    top10_rel: float
    links: float
    bytes: float
    top1_ci_low: float
    top1_ci_high: float
    top10_ci_low: float
    top10_ci_high: float
    raster_bytes_f16: float
    raster_bytes_2bit: float
    n_scenarios: int
    kind: str = "all"
    n_unavoidable: int = 0
    progress_m: float = _NAN
    progress_rel: float = _NAN
    hard_brake_pct: float = _NAN
    hit_unseen_pct: float = _NAN
    hit_seen_pct: float = _NAN
    hit_pedestrian_pct: float = _NAN
    hit_vehicle_pct: float = _NAN
    hit_occluder_pct: float = _NAN
    diff_ego: float = _NAN
    diff_ego_lo: float = _NAN
    diff_ego_hi: float = _NAN
    best_control: str = ""
    diff_control: float = _NAN
    diff_control_lo: float = _NAN
    diff_control_hi: float = _NAN


def bootstrap_ci(values: np.ndarray, rng: np.random.Generator, n_boot: int = 2000,
                 level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean over scenarios (one row on its own; the table
    uses the paired ``resample_weights`` instead)."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) == 0:
        return float("nan"), float("nan")
    idx = rng.integers(0, len(values), size=(n_boot, len(values)))
    means = values[idx].mean(axis=1)
    a = (1 - level) / 2
    return float(np.quantile(means, a)), float(np.quantile(means, 1 - a))


def resample_weights(n: int, seed: int, kind: str, n_boot: int = N_BOOT) -> np.ndarray:
    """(n_boot, n) bootstrap weights (multiplicity / n) of the n scenarios of one kind: one
    seeded set of resamples, shared by every row of that kind (paired intervals)."""
    rng = np.random.default_rng(np.random.SeedSequence(
        [int(seed) & 0xFFFFFFFF, zlib.crc32(str(kind).encode())]))
    idx = rng.integers(0, n, size=(n_boot, n)) + n * np.arange(n_boot)[:, None]
    return np.bincount(idx.ravel(), minlength=n_boot * n).reshape(n_boot, n) / n


def top_k(result: ScenarioResult, k: int, tie_rule: str = "expected") -> dict[tuple[str, int], float]:
    """(method, n_com) -> share of the k best-ranked candidates that collide in one scenario
    (its expectation over the orders of tied candidates under ``"expected"``)."""
    return {key: topk_share(result.colliding, d.scores, d.ranking, k, tie_rule)
            for key, d in result.methods.items()}


def in_kind(record_kind: str, kind: str) -> bool:
    """Does a scenario of ``record_kind`` count in the rows of ``kind``? ``all`` holds every
    critical scenario (not the ``original`` windows, which hold no hidden danger), ``natural``
    the resolvable natural ones too."""
    if kind == "all":
        return record_kind != "original"
    if kind == "natural":
        return record_kind in ("natural", "natural-resolvable")
    return record_kind == kind


def kinds_of(records: Sequence[ScenarioRecord]) -> list[str]:
    """The kinds to report: ``KINDS`` in order, any other twin family before ``all``."""
    extra = sorted({r.kind for r in records} - set(KINDS))
    return [*KINDS[:-1], *extra, "all"]


def _quantiles(boot: np.ndarray, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    a = (1 - level) / 2
    lo, hi = np.quantile(boot, [a, 1 - a], axis=0)
    return lo, hi


def _pct(num: float, den: float) -> float:
    return 100.0 * num / den if den > 0 else _NAN


def _kind_rows(records: Sequence[ScenarioRecord], kind: str, n_unavoidable: int, seed: int,
               f16: int, b2: int, n_boot: int) -> list[Row]:
    """The rows of one kind over its scored (avoidable) records."""
    from cobev.pipeline.methods import CONTROLS

    keys = [k for k in records[0].methods if all(k in r.methods for r in records)]
    n = len(records)
    rec = [[r.methods[k] for k in keys] for r in records]  # (n, K) MethodRecords
    t1 = np.array([[m.top1 for m in row] for row in rec])  # Shape: (n, K)
    t10 = np.array([[m.top10 for m in row] for row in rec])
    links = np.array([[m.links for m in row] for row in rec], dtype=np.float64)
    nbytes = np.array([[m.bytes for m in row] for row in rec], dtype=np.float64)
    progress = np.array([[m.progress_m for m in row] for row in rec])
    brake = np.array([[m.hard_brake for m in row] for row in rec])
    hits = np.array([[m.hits for m in row] for row in rec]).sum(axis=0)  # Shape: (K, 5)
    ego_progress = float(np.mean([r.ego_progress_m for r in records]))
    w = resample_weights(n, seed, kind, n_boot)
    boot1, boot10 = w @ t1, w @ t10  # Shape: (n_boot, K), the same resamples for every row
    lo1, hi1 = _quantiles(boot1)
    lo10, hi10 = _quantiles(boot10)
    m1, m10 = 100 * t1.mean(axis=0), 100 * t10.mean(axis=0)
    col = {k: i for i, k in enumerate(keys)}
    ego = col.get(("ego", 0))
    controls = [c for c in CONTROLS if c in col]
    best = min(controls, key=lambda c: m1[col[c]]) if controls else None

    def diff(j: int, ref: int | None) -> tuple[float, float, float]:
        if ref is None:
            return _NAN, _NAN, _NAN
        lo, hi = _quantiles(100 * (boot1[:, j] - boot1[:, ref]))
        return float(m1[j] - m1[ref]), float(lo), float(hi)

    rows = []
    for j, key in enumerate(keys):
        headline = key[0] in HEADLINE
        d_ego = diff(j, ego) if headline else (_NAN,) * 3
        d_ctl = diff(j, col[best]) if headline and best is not None else (_NAN,) * 3
        e1 = m1[ego] if ego is not None else _NAN
        e10 = m10[ego] if ego is not None else _NAN
        mean_links = float(links[:, j].mean())
        mean_progress = float(progress[:, j].mean())
        top1_hits = float(t1[:, j].sum())
        rows.append(Row(
            key[0], key[1], float(m1[j]), _pct(m1[j], e1), float(m10[j]), _pct(m10[j], e10),
            mean_links, float(nbytes[:, j].mean()), 100 * float(lo1[j]), 100 * float(hi1[j]),
            100 * float(lo10[j]), 100 * float(hi10[j]), mean_links * f16, mean_links * b2, n,
            kind=kind, n_unavoidable=n_unavoidable, progress_m=mean_progress,
            progress_rel=_pct(mean_progress, ego_progress),
            hard_brake_pct=100 * float(brake[:, j].mean()),
            hit_unseen_pct=_pct(hits[j, 0], top1_hits), hit_seen_pct=_pct(hits[j, 1], top1_hits),
            hit_pedestrian_pct=_pct(hits[j, 2], top1_hits),
            hit_vehicle_pct=_pct(hits[j, 3], top1_hits),
            hit_occluder_pct=_pct(hits[j, 4], top1_hits),
            diff_ego=d_ego[0], diff_ego_lo=d_ego[1], diff_ego_hi=d_ego[2],
            best_control=(_label(best) if headline and best is not None else ""),
            diff_control=d_ctl[0], diff_control_lo=d_ctl[1], diff_control_hi=d_ctl[2],
        ))
    return rows


def _label(key: tuple[str, int]) -> str:
    return key[0] if key[1] == 0 else f"{key[0]} ({key[1]})"


def aggregate(results: Sequence, seed: int = 0, horizon: int = 10,
              grid: tuple[int, int] = (160, 160), tie_rule: str = "expected",
              n_boot: int = N_BOOT) -> list[Row]:
    """Rows per kind x method, in ``kinds_of`` order, methods in the order of the first record.

    ``results``: ``ScenarioRecord``s (``cobev.evaluation.metrics``), or ``ScenarioResult``s
    (the dashboard's live table): those become records of kind ``all`` scored with
    ``tie_rule`` (top-k, links and bytes; no recording, so progress, braking and attribution are
    NaN), giving one row per method. Unavoidable scenarios are left out of the rates and counted
    in ``n_unavoidable``; a kind with no scored scenario has no rows.
    """
    if not results:
        return []
    records = [r if isinstance(r, ScenarioRecord) else _record(r, tie_rule) for r in results]
    f16 = raster_bytes(horizon, *grid, "float16")
    b2 = raster_bytes(horizon, *grid, "2bit")
    rows: list[Row] = []
    for kind in kinds_of(records):
        members = [r for r in records if in_kind(r.kind, kind)]
        scored = [r for r in members if not r.unavoidable]
        if scored:
            rows += _kind_rows(scored, kind, len(members) - len(scored), seed, f16, b2, n_boot)
    return rows


def _record(result: ScenarioResult, tie_rule: str) -> ScenarioRecord:
    from cobev.pipeline import PipelineSettings

    return scenario_record(result, None, PipelineSettings(tie_rule=tie_rule))


def kind_counts(records: Sequence[ScenarioRecord]) -> dict[str, tuple[int, int]]:
    """kind -> (scored scenarios, unavoidable ones), every kind of ``kinds_of``."""
    out = {}
    for kind in kinds_of(records):
        members = [r for r in records if in_kind(r.kind, kind)]
        un = sum(r.unavoidable for r in members)
        out[kind] = (len(members) - un, un)
    return out


def _cell(v) -> str:
    if isinstance(v, str | int):
        return str(v)
    return "nan" if not np.isfinite(v) else f"{v:.4f}"


def write_csv(rows: Sequence[Row], path: Path) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([_cell(getattr(r, c)) for c in COLUMNS])
    return path


def _f(v: float, fmt: str = "{:.1f}") -> str:
    return fmt.format(v) if np.isfinite(v) else "-"


def markdown(rows: Sequence[Row], title: str = "",
             unscored: dict[str, int] | None = None) -> str:
    """One section per kind: our rows beside the paper's numbers (paper in brackets where the
    paper has the row), costs, attribution and, for the headline rows, the paired difference
    to ego and to the best single-agent control.

    ``unscored``: kind -> unavoidable scenarios of kinds that have no scored scenario (named
    under the sections so no scenario goes unmentioned).
    """
    def p(key, i, fmt="{:.1f}"):
        v = PAPER.get(key)
        return f" [{fmt.format(v[i])}]" if v else ""

    def d(v, lo, hi, name=""):
        if not np.isfinite(v):
            return ""
        return f"{v:+.1f} ({lo:+.1f} to {hi:+.1f}){' vs ' + name if name else ''}"

    lines = [title, "", "Rates in percent; [paper's Table 1] in brackets; 95% paired bootstrap CI "
             "(the same resampled scenarios for every row of a kind) in parentheses. Progress: "
             "path length of the chosen plan in the 1 s, metres (% of the ego's recorded). Hard "
             "brake: chosen plans decelerating more than 3 m/s^2. Hits: the top-1 collisions by "
             "what the chosen plan hits, % of them: an agent the ego never saw / one it saw; "
             "pedestrian / vehicle / the twin's occluder. Δ: top-1 minus that of ego / of the best "
             "single-agent control, percentage points, headline rows. Scenarios where every "
             "candidate collides are unavoidable: counted, not scored."]
    kinds = list(dict.fromkeys(r.kind for r in rows))
    for kind in kinds:
        sel = [r for r in rows if r.kind == kind]
        lines += ["", f"## {kind}: {sel[0].n_scenarios} scenarios scored, "
                  f"{sel[0].n_unavoidable} unavoidable left out", "",
                  "| method | N_com | top-1 (95% CI) | rel | top-10 | links | bytes | raster B f16 / 2bit "
                  "| progress m (rel %) | hard brake % | hits unseen / seen | hits ped / veh / occ "
                  "| Δ ego (95% CI) | Δ best control (95% CI) |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in sel:
            k = (r.method, r.n_com)
            lines.append(
                f"| {r.method} | {r.n_com} | {r.top1:.1f}{p(k, 0)} ({r.top1_ci_low:.1f}-"
                f"{r.top1_ci_high:.1f}) | {_f(r.top1_rel)}{p(k, 1)} | {r.top10:.1f}{p(k, 2)} "
                f"| {r.links:.3f}{p(k, 4, '{:.3f}')} | {r.bytes:.0f} "
                f"| {r.raster_bytes_f16:.0f} / {r.raster_bytes_2bit:.0f} "
                f"| {_f(r.progress_m, '{:.2f}')} ({_f(r.progress_rel, '{:.0f}')}) "
                f"| {_f(r.hard_brake_pct)} | {_f(r.hit_unseen_pct, '{:.0f}')} / "
                f"{_f(r.hit_seen_pct, '{:.0f}')} | {_f(r.hit_pedestrian_pct, '{:.0f}')} / "
                f"{_f(r.hit_vehicle_pct, '{:.0f}')} / {_f(r.hit_occluder_pct, '{:.0f}')} "
                f"| {d(r.diff_ego, r.diff_ego_lo, r.diff_ego_hi)} "
                f"| {d(r.diff_control, r.diff_control_lo, r.diff_control_hi, r.best_control)} |"
            )
    for kind, n_un in (unscored or {}).items():
        if kind not in kinds and n_un:
            lines += ["", f"## {kind}: no scenario scored, {n_un} unavoidable left out"]
    return "\n".join(lines) + "\n"


def plot(rows: Sequence[Row], path: Path, title: str = "") -> Path:
    """Bar chart of top-1 and top-10 rates with CIs, paper values as markers (the ``all`` rows,
    else the first kind's)."""
    import matplotlib

    kinds = [r.kind for r in rows]
    if kinds:
        rows = [r for r in rows if r.kind == ("all" if "all" in kinds else kinds[0])]

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [f"{r.method}\n({r.n_com})" for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(8, 0.6 * len(rows)), 4.5))
    for off, attr, lo, hi, name in ((-0.2, "top1", "top1_ci_low", "top1_ci_high", "top-1"),
                                    (0.2, "top10", "top10_ci_low", "top10_ci_high", "top-10")):
        v = np.array([getattr(r, attr) for r in rows])
        err = np.array([[getattr(r, attr) - getattr(r, lo), getattr(r, hi) - getattr(r, attr)] for r in rows]).T
        ax.bar(x + off, v, 0.4, yerr=err, capsize=2, label=name)
    for i, r in enumerate(rows):
        pv = PAPER.get((r.method, r.n_com))
        if pv:
            ax.plot([i - 0.2, i + 0.2], [pv[0], pv[2]], "k_", ms=10, mew=2,
                    label="paper" if i == 0 else None)
    ax.set_xticks(x, labels, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("top-k collision rate (%)")
    ax.set_title(title or "Table 1")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
