"""Oriented-box overlap tests (separating axes) and a small kinematic helper.

Boxes are centred on ``xy`` with ``length`` along ``yaw`` and ``width`` across, world metres.
"""

from __future__ import annotations

import numpy as np

IDM_ACC = 1.5  #: comfortable acceleration, m/s^2


def _eta(dist: float, v: float, acc: float = IDM_ACC) -> float:
    """Seconds to cover ``dist`` metres from speed ``v`` accelerating at ``acc``."""
    return (-v + np.sqrt(v * v + 2.0 * acc * max(dist, 0.0))) / acc


def box_overlaps(xy: np.ndarray, yaw: np.ndarray, length: np.ndarray, width: np.ndarray,
                 margin_m: float = 0.0) -> np.ndarray:
    """(P, 2) index pairs (i < j) of oriented boxes that overlap (separating-axis test).

    Args:
        xy: (K, 2) centres; yaw: (K,) headings; length, width: (K,) extents, metres.
        margin_m: boxes are grown by this much on every side before testing.
    """
    hl, hw = 0.5 * length + margin_m, 0.5 * width + margin_m
    rad = np.hypot(hl, hw)
    d = xy[None, :, :] - xy[:, None, :]  # Shape: (K, K, 2)
    near = np.hypot(d[..., 0], d[..., 1]) < rad[:, None] + rad[None, :]
    i, j = np.nonzero(np.triu(near, 1))
    if i.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    dims = np.stack([length, width], axis=1)
    hit = box_overlaps_pairs(xy[i], yaw[i], dims[i], xy[j], yaw[j], dims[j], margin_m)
    return np.stack([i[hit], j[hit]], axis=1)


def box_overlaps_pairs(xy_a, yaw_a, dims_a, xy_b, yaw_b, dims_b, margin_m: float = 0.0):
    """(P,) bool: box a[p] overlaps box b[p]; xy (P, 2), yaw (P,), dims (2,) or (P, 2)."""
    dims_a, dims_b = np.broadcast_to(dims_a, (len(xy_a), 2)), np.broadcast_to(dims_b, (len(xy_b), 2))
    hla, hwa = 0.5 * dims_a[:, 0] + margin_m, 0.5 * dims_a[:, 1] + margin_m
    hlb, hwb = 0.5 * dims_b[:, 0] + margin_m, 0.5 * dims_b[:, 1] + margin_m
    dx, dy = xy_b[:, 0] - xy_a[:, 0], xy_b[:, 1] - xy_a[:, 1]
    dc, ds = np.abs(np.cos(yaw_b - yaw_a)), np.abs(np.sin(yaw_b - yaw_a))
    ca, sa, cb, sb = np.cos(yaw_a), np.sin(yaw_a), np.cos(yaw_b), np.sin(yaw_b)
    sep = (
        (np.abs(dx * ca + dy * sa) >= hla + hlb * dc + hwb * ds)
        | (np.abs(-dx * sa + dy * ca) >= hwa + hlb * ds + hwb * dc)
        | (np.abs(dx * cb + dy * sb) >= hlb + hla * dc + hwa * ds)
        | (np.abs(-dx * sb + dy * cb) >= hwb + hla * ds + hwa * dc)
    )
    return ~sep
