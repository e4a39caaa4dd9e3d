"""The "Paper" tab: Table 1 from ``cobev evaluate`` output (else computed in the background on
the loaded data, :mod:`cobev_app.model.paper`), Figure 4 from the identify index."""

from __future__ import annotations

import io
import threading

import numpy as np

from cobev_app.model.catalog import OUTPUT_MAX_BYTES, Catalog
from cobev_app.model.textsafe import untrusted_markdown

_NO_TABLE = (
    "**Table 1** appears here once `cobev evaluate --out DIR` has run; start the dashboard "
    "with `--results DIR` (or put `table.md` under `<root>/evaluate/`)."
)


def table1_markdown(catalog: Catalog, live=None) -> str:
    """``table.md`` written by ``cobev evaluate``, else the table computed in the background
    (``live``, a :class:`cobev_app.model.paper.LiveTable1`), else a hint where it would come
    from."""
    path = catalog.output_file("table.md")
    if path is not None:  # a file of a results folder: its tables, no markup of its own
        limit = OUTPUT_MAX_BYTES[".md"]
        with open(path, "rb") as fh:  # bounded again: it may have grown since it was checked
            data = fh.read(limit + 1)
        if len(data) > limit:
            return f"*`table.md` is over {limit} bytes: not shown.*"
        return untrusted_markdown(data.decode("utf-8", errors="replace"))
    return live.markdown() if live is not None else _NO_TABLE


#: Matplotlib is not thread-safe: sessions render their figures one at a time.
_PLOT_LOCK = threading.Lock()


def figure4_image(catalog: Catalog, large: bool = False) -> np.ndarray | None:
    """Figure 4 as an RGB image: ``histogram.png`` of ``cobev identify``, else drawn from the
    catalog index (None while the index is still being built); ``large``: a bigger drawing
    with larger type, for the full-size window."""
    path = catalog.output_file("histogram.png")  # within its bytes and pixels, or None
    if path is not None:
        img = _bounded_png(path)
        if img is not None:
            return img
    if not catalog.ready:
        return None
    return histogram_image(catalog, large)


def _bounded_png(path) -> np.ndarray | None:
    """The RGB image of a results PNG, read once (at most its byte bound) and decoded only when
    the header read from those same bytes is within the pixel bounds
    (``cobev_app.model.catalog.png_refusal``); None otherwise (logged)."""
    import logging

    import cv2

    from cobev_app.model.catalog import OUTPUT_MAX_BYTES, png_refusal

    limit = OUTPUT_MAX_BYTES[".png"]
    try:
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
    except OSError as exc:
        logging.getLogger("cobev.app").warning("%s not read: %s", path, exc)
        return None
    why = "over its byte bound" if len(data) > limit else png_refusal(data[:24])
    if why is not None:  # it changed since output_file checked it
        logging.getLogger("cobev.app").warning("%s refused: %s", path, why)
        return None
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    return None if img is None else img[:, :, ::-1].copy()


def histogram_image(catalog: Catalog, large: bool = False) -> np.ndarray:
    """Figure 4's two histograms for the catalog's index, as an RGB image (under the plot
    lock; see :func:`_histogram_image`)."""
    with _PLOT_LOCK:
        return _histogram_image(catalog, large)


def _histogram_image(catalog: Catalog, large: bool = False) -> np.ndarray:
    """Counts of scenarios by candidates hitting unseen agents (log scale), original vs augmented."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = catalog.entries()
    # Side panel: the two histograms stacked at the panel's full width with large type (a
    # side-by-side pair is unreadable there); the full-size window: side by side.
    font = 12
    if large:
        fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.2), dpi=110, sharey=True)
    else:
        fig, axes = plt.subplots(2, 1, figsize=(5.0, 5.6), dpi=110, sharex=True)
    bins = np.arange(0, 66) - 0.5
    for ax, aug, title in ((axes[0], False, "original"), (axes[1], True, "augmented")):
        x = [e.n_collide_unseen for e in rows if e.augmented == aug]
        if x:
            ax.hist(x, bins=bins, color="tab:red" if aug else "tab:blue")
            ax.set_yscale("log")
        ax.set_title(f"{title} ({len(x)} scenarios)", fontsize=font)
        ax.set_xlabel("candidates hitting unseen agents", fontsize=font - 1)
        ax.tick_params(labelsize=font - 2)
    for ax in axes if not large else axes[:1]:
        ax.set_ylabel("scenarios (log)", fontsize=font - 1)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    import cv2

    img = cv2.imdecode(np.frombuffer(buf.getvalue(), np.uint8), cv2.IMREAD_COLOR)
    return img[:, :, ::-1].copy()
