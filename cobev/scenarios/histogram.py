"""Figure 4: scenarios by number of candidates colliding with unseen agents, before and after
augmentation, log-scale (paper Fig. 4, "Prevalence of communication-critical scenarios")."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


def histogram_counts(rows: list[dict], num_candidates: int = 64) -> np.ndarray:
    """(num_candidates + 1, 2) int: rows per n_collide_unseen = 0..N, (original, augmented)."""
    out = np.zeros((num_candidates + 1, 2), dtype=np.int64)
    for r in rows:
        n = int(r["n_collide_unseen"])
        out[min(n, num_candidates), int(r["augmented"])] += 1
    return out


def share_positive(counts: np.ndarray) -> tuple[float, float]:
    """(original, augmented) share of scenarios with n_collide_unseen > 0 (NaN when empty)."""
    tot = counts.sum(axis=0)
    pos = counts[1:].sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = pos / tot
    return float(s[0]), float(s[1])


def write_histogram(rows: list[dict], out_dir: str | Path, num_candidates: int = 64) -> np.ndarray:
    """Write ``histogram.csv`` (n_collide_unseen, count_original, count_augmented) and
    ``histogram.png`` (two log-scale panels side by side). Returns the counts."""
    out = Path(out_dir)
    if rows:
        num_candidates = max(num_candidates, max(int(r["n_candidates"]) for r in rows))
    counts = histogram_counts(rows, num_candidates)
    tmp = out / "histogram.csv.tmp"
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["n_collide_unseen", "count_original", "count_augmented"])
        for n, (a, b) in enumerate(counts):
            w.writerow([n, int(a), int(b)])
    tmp.replace(out / "histogram.csv")
    plot_histogram(counts, out / "histogram.png")
    return counts


def plot_histogram(counts: np.ndarray, path: str | Path) -> None:
    """Two panels, original (left) and augmented (right), bars per n on a log y axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    n = np.arange(len(counts))
    so, sa = share_positive(counts)
    for ax, col, title, share, colour in (
        (axes[0], 0, "original", so, "tab:blue"), (axes[1], 1, "augmented", sa, "tab:red"),
    ):
        ax.bar(n, counts[:, col], width=0.9, color=colour)
        ax.set_yscale("log")
        ax.set_xlim(-1, len(counts))
        ax.set_xlabel(f"candidates colliding with unseen agents (of {len(counts) - 1})")
        ax.set_title(f"{title}: {int(counts[:, col].sum())} scenarios, n>0: {100 * share:.2f}%"
                     if np.isfinite(share) else f"{title}: no scenarios")
    axes[0].set_ylabel("scenarios (log)")
    fig.tight_layout()
    tmp = Path(path).with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
