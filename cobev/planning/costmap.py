"""Eq. (4): signed-distance costmaps of the OCCUPIED forecast.

Sign convention, at cell centres (metres, float32): with ``res`` the cell size,

- a free cell (mask False) holds ``d_occ - res/2``, where ``d_occ`` is the Euclidean distance
  from its centre to the nearest occupied cell centre;
- an occupied cell (mask True) holds ``-(d_free - res/2)``, with ``d_free`` the distance from its
  centre to the nearest free cell centre;
- values are clipped to ``[-d_max, +d_max]``; a mask with no occupied cell is ``+d_max``
  everywhere, one with no free cell ``-d_max`` everywhere.

So the zero level set lies half a cell from the centres on either side of the boundary, the two
cells adjacent across it hold ``+res/2`` and ``-res/2``, and the field is 1-Lipschitz over cell
centres (tested with hypothesis). Higher = safer.

Backend: ``cv2.distanceTransform(DIST_L2, DIST_MASK_PRECISE)`` (exact Euclidean, Felzenszwalb),
measured against ``scipy.ndimage.distance_transform_edt`` in ``benchmarks/bench_planning.py``;
both are exact and agree (tests/test_costmap.py); OpenCV is the faster one (results in
benchmarks/RESULTS.md), so it is the default.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

#: Default clip of the SDF, metres.
D_MAX_M = 10.0


def _edt_cv2(free: np.ndarray) -> np.ndarray:
    """Distance (cells) from each nonzero pixel of ``free`` (H, W) to the nearest zero pixel."""
    return cv2.distanceTransform(free.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def _edt_scipy(free: np.ndarray) -> np.ndarray:
    return ndimage.distance_transform_edt(free).astype(np.float32)


BACKENDS = {"cv2": _edt_cv2, "scipy": _edt_scipy}


def sdf(
    mask: np.ndarray, resolution_m: float, d_max_m: float = D_MAX_M, backend: str = "cv2"
) -> np.ndarray:
    """Eq. (4): signed distance field D^t = SDF(M^t == occupied).

    Args:
        mask: (..., H, W) bool, True where OCCUPIED.
        resolution_m: cell edge length.
        d_max_m: clip magnitude; positive.
        backend: ``"cv2"`` (default) or ``"scipy"``, both exact Euclidean transforms.

    Returns:
        (..., H, W) float32 metres, positive outside OCCUPIED, negative inside (module docstring).
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim < 2:
        raise ValueError(f"sdf needs (..., H, W), got shape {mask.shape}")
    if not d_max_m > 0:
        raise ValueError(f"d_max_m must be > 0, got {d_max_m}")
    edt = BACKENDS[backend]
    flat = mask.reshape(-1, *mask.shape[-2:])
    out = np.empty(flat.shape, dtype=np.float32)
    half = 0.5 * resolution_m
    for i, m in enumerate(flat):
        n_occ = int(m.sum())
        if n_occ == 0:
            out[i] = d_max_m
            continue
        if n_occ == m.size:
            out[i] = -d_max_m
            continue
        # Shape: (H, W) distances in cells; each is 0 on the set it measures to.
        d_occ = edt(~m)
        d_free = edt(m)
        out[i] = np.where(m, half - d_free * resolution_m, d_occ * resolution_m - half)
    np.clip(out, -d_max_m, d_max_m, out=out)
    return out.reshape(mask.shape)
