"""SDF backends (OpenCV vs SciPy, both exact Euclidean) and candidate extraction timing.

Writes benchmarks/results/planning.{json,md}. Run: python benchmarks/bench_planning.py
"""

from __future__ import annotations

import json
import platform
import sys
from pathlib import Path

import numpy as np
from _timing import median_ms  # benchmarks/ is on sys.path when run as a script

from cobev.config import GridConfig
from cobev.forecast import ground_truth_forecast
from cobev.planning import plan, score_candidates, sdf

RESULTS = Path(__file__).resolve().parent / "results"


def scene_masks(rng: np.random.Generator, t: int = 10, size: int = 160) -> np.ndarray:
    """(t, size, size) bool: ~30 car-sized boxes, like an OCCUPIED forecast."""
    m = np.zeros((t, size, size), bool)
    for _ in range(30):
        r, c = rng.integers(0, size - 10, 2)
        h, w = (9, 4) if rng.random() < 0.5 else (4, 9)
        m[:, r : r + h, c : c + w] = True
    return m


def main() -> int:
    import cv2
    import torch

    torch.set_num_threads(2)
    cv2.setNumThreads(2)
    rng = np.random.default_rng(0)
    masks = scene_masks(rng)
    agree = float(np.abs(sdf(masks, 0.5, 10.0, "cv2") - sdf(masks, 0.5, 10.0, "scipy")).max())
    t_cv2 = median_ms(lambda: sdf(masks, 0.5, 10.0, "cv2"))
    t_scipy = median_ms(lambda: sdf(masks, 0.5, 10.0, "scipy"))
    grid = GridConfig()
    fc = ground_truth_forecast(masks.astype(np.uint8))
    d = sdf(masks, 0.5, 10.0)
    cands = np.zeros((64, 10, 3))
    cands[..., 0] = np.linspace(0.5, 15, 10)[None] * np.linspace(0.3, 1.2, 64)[:, None]
    cands[..., 1] = np.linspace(-3, 3, 64)[:, None] * np.linspace(0, 1, 10)[None]
    ego, sup = np.array([0.0, 0.0, 0.0]), np.array([10.0, -8.0, 1.2])
    t_extract = median_ms(lambda: score_candidates(fc, d, cands, ego, sup, grid, 4.5, 1.8))
    # The dashboard's hot path: the footprint is planned once per pose pair, then each new
    # forecast is scored from it; the contact-resolving min beside the cell-centre reading.
    from cobev.planning import candidates_in_agent_frame, footprint_scores, plan_footprint

    poses = candidates_in_agent_frame(cands, ego, sup)
    t_plan_fp = median_ms(lambda: plan_footprint(poses, grid, 4.5, 1.8), 20)
    fp = plan_footprint(poses, grid, 4.5, 1.8)
    t_contact = median_ms(lambda: footprint_scores(fc, d, fp, "min"))
    t_cells = median_ms(lambda: footprint_scores(fc, d, fp, "min_cells"))
    tabs = [score_candidates(fc, d, cands, ego, ego, grid, 4.5, 1.8)] * 4
    t_fuse = median_ms(lambda: plan(tabs[0], tabs[1:], "uncertainty"), 200)
    res = {
        "machine": (f"{platform.machine()}, {__import__('os').cpu_count()} cores, Python {platform.python_version()}; "
                    f"load average before the run {__import__('os').getloadavg()[0]:.2f} (shared machine)"),
        "sdf_10x160x160_cv2_ms": t_cv2, "sdf_10x160x160_scipy_ms": t_scipy,
        "sdf_scipy_over_cv2": t_scipy / t_cv2, "sdf_backends_max_abs_diff_m": agree,
        "extract_64x10_candidates_ms": t_extract, "fuse_uncertainty_3_supporters_ms": t_fuse,
        "footprint_plan_ms": t_plan_fp, "footprint_scores_min_contact_ms": t_contact,
        "footprint_scores_min_cells_ms": t_cells,
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "planning.json").write_text(json.dumps(res, indent=2))
    md = [
        "# planning: SDF and extraction", "", f"Machine: {res['machine']}", "",
        "| what | time | side by side |", "| --- | --- | --- |",
        f"| SDF (Eq. 4), 10 x 160 x 160, cv2 DIST_MASK_PRECISE | {t_cv2:.2f} ms | scipy edt {t_scipy:.2f} ms ({t_scipy / t_cv2:.1f}x slower); max diff {agree:.1e} m |",
        f"| extract 64 candidates x 10 steps (Eq. 5-10) | {t_extract:.2f} ms | - |",
        f"| plan: uncertainty fusion, ego + 3 supporters (Eq. 11-17) | {t_fuse:.3f} ms | - |",
        f"| footprint planned once per pose pair (window to CONTACT_MARGIN_M = 1 m beyond the box) | {t_plan_fp:.2f} ms | - |",
        f"| scores from a planned footprint, `min` (exact contact) | {t_contact:.2f} ms | `min_cells` (cell centres) {t_cells:.2f} ms ({t_contact / t_cells:.2f}x) |",
    ]
    (RESULTS / "planning.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
