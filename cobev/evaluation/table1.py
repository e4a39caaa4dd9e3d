"""Table 1: top-k collision rates, rel to ego, links, bytes, bootstrap CIs; CSV, Markdown, PNG."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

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

COLUMNS = ("method", "n_com", "top1", "top1_rel", "top10", "top10_rel", "links", "bytes",
           "top1_ci_low", "top1_ci_high", "top10_ci_low", "top10_ci_high", "raster_bytes_f16",
           "raster_bytes_2bit", "n_scenarios")


@dataclass(frozen=True)
class Row:
    """One row of the table (rates in percent)."""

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


def bootstrap_ci(values: np.ndarray, rng: np.random.Generator, n_boot: int = 2000,
                 level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean over scenarios."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) == 0:
        return float("nan"), float("nan")
    idx = rng.integers(0, len(values), size=(n_boot, len(values)))
    means = values[idx].mean(axis=1)
    a = (1 - level) / 2
    return float(np.quantile(means, a)), float(np.quantile(means, 1 - a))


def top_k(result: ScenarioResult, k: int) -> dict[tuple[str, int], float]:
    """(method, n_com) -> share of the k best-ranked candidates that collide in one scenario."""
    return {key: float(result.colliding[d.ranking[:k]].mean()) for key, d in result.methods.items()}


def aggregate(results: Sequence[ScenarioResult], seed: int = 0, horizon: int = 10,
              grid: tuple[int, int] = (160, 160)) -> list[Row]:
    """Average the per-scenario decisions (``ScenarioResult.methods``) into rows, in the order of
    the first result's methods."""
    if not results:
        return []
    keys = list(results[0].methods)
    top = {k: {key: [] for key in keys} for k in (1, 10)}
    links = {key: [] for key in keys}
    nbytes = {key: [] for key in keys}
    for r in results:
        for k in (1, 10):
            for key, v in top_k(r, k).items():
                top[k][key].append(v)
        for key, d in r.methods.items():
            links[key].append(len(d.links))
            nbytes[key].append(d.bytes)
    rng = np.random.default_rng(seed)
    ego1 = 100 * np.mean(top[1][("ego", 0)])
    ego10 = 100 * np.mean(top[10][("ego", 0)])
    f16 = raster_bytes(horizon, *grid, "float16")
    b2 = raster_bytes(horizon, *grid, "2bit")
    rows = []
    for key in keys:
        t1 = 100 * np.mean(top[1][key])
        t10 = 100 * np.mean(top[10][key])
        lo1, hi1 = (100 * x for x in bootstrap_ci(np.array(top[1][key]), rng))
        lo10, hi10 = (100 * x for x in bootstrap_ci(np.array(top[10][key]), rng))
        mean_links = float(np.mean(links[key]))
        rows.append(Row(
            key[0], key[1], t1, 100 * t1 / ego1 if ego1 > 0 else float("nan"), t10,
            100 * t10 / ego10 if ego10 > 0 else float("nan"), mean_links, float(np.mean(nbytes[key])),
            lo1, hi1, lo10, hi10, mean_links * f16, mean_links * b2, len(results),
        ))
    return rows


def write_csv(rows: Sequence[Row], path: Path) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([getattr(r, c) if isinstance(getattr(r, c), str | int) else f"{getattr(r, c):.4f}"
                        for c in COLUMNS])
    return path


def markdown(rows: Sequence[Row], title: str = "") -> str:
    """Our rows beside the paper's numbers (paper in brackets where the paper has the row)."""
    def p(key, i, fmt="{:.1f}"):
        v = PAPER.get(key)
        return f" [{fmt.format(v[i])}]" if v else ""

    lines = [title, "", f"Scenarios: {rows[0].n_scenarios if rows else 0}. Rates in percent; "
             "[paper's Table 1] in brackets; 95% bootstrap CI of top-1 in parentheses.", "",
             "| method | N_com | top-1 | rel | top-10 | rel | links | bytes | raster bytes f16 / 2bit |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        k = (r.method, r.n_com)
        lines.append(
            f"| {r.method} | {r.n_com} | {r.top1:.1f}{p(k, 0)} ({r.top1_ci_low:.1f}-{r.top1_ci_high:.1f}) "
            f"| {r.top1_rel:.1f}{p(k, 1)} | {r.top10:.1f}{p(k, 2)} | {r.top10_rel:.1f}{p(k, 3)} "
            f"| {r.links:.3f}{p(k, 4, '{:.3f}')} | {r.bytes:.0f} | {r.raster_bytes_f16:.0f} / {r.raster_bytes_2bit:.0f} |"
        )
    return "\n".join(lines) + "\n"


def plot(rows: Sequence[Row], path: Path, title: str = "") -> Path:
    """Bar chart of top-1 and top-10 rates with CIs, paper values as markers."""
    import matplotlib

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
