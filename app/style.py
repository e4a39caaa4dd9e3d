"""Colours, sizes and array helpers of the scene layers (drawing style only, no viser calls).

World coordinates never reach these helpers' callers unshifted (``Layers.local``); everything
here works on plain numpy arrays so it can be tested without a server.
"""

from __future__ import annotations

import numpy as np

from cobev.geometry import box_corners

#: Layer names, in the order the panel lists their toggles.
LAYERS = (
    "map",
    "agents",
    "labels",
    "rays",
    "shadow",
    "forecast",
    "sdf",
    "candidates",
    "links",
)

#: Layers hidden until the user switches them on (they cover the others).
DEFAULT_HIDDEN = ("sdf", "forecast")

#: RGB colours of agent roles.
ROLE_COLORS = {
    "ego": (220, 40, 40),
    "comm": (40, 110, 230),
    "idle": (150, 175, 205),  # communication-capable but switched off
    "other": (165, 165, 165),
    "pedestrian": (245, 150, 30),
    "added": (60, 60, 60),  # occluders / pedestrians the user (or the generator) inserted
}
UNSEEN_COLOR = (230, 0, 200)
#: Per-communicator colours (paper Fig. 3: blue, purple, yellow).
COMM_PALETTE = ((40, 110, 230), (150, 60, 200), (215, 170, 0), (30, 170, 180), (120, 80, 40))
#: The chosen candidate and the outline of the top-10.
CHOSEN_COLOR = (0, 90, 255)
TOPK_COLOR = (25, 25, 25)
COLLIDE_COLOR = (200, 0, 0)
#: Shadow (occluded, in range) of the ego, and the alpha of a supporter's shadow (its colour).
SHADOW_EGO_RGBA = (90, 90, 110, 45)
SHADOW_ALPHA = 22
#: Forecast OCCUPIED cells (a forecast's SHADOW cells take the agent's colour, alpha 50).
FORECAST_OCCUPIED_RGBA = (200, 30, 30, 170)
FORECAST_SHADOW_ALPHA = 50
#: Alpha of the SDF costmap raster.
SDF_ALPHA = 110
#: Candidate-score ramp by rank: worst, middle, best.
SCORE_RAMP = ((215, 35, 35), (240, 170, 30), (30, 160, 60))


def sdf_range(d_max_m: float) -> tuple[float, float]:
    """(low, high) metres of the SDF colour scale (red at low, green at high)."""
    return (-d_max_m / 4, d_max_m)

#: Map way type -> (colour, thickness m).
LANE_STYLE = {
    "curbstone": ((70, 70, 70), 0.25),
    "road_border": ((70, 70, 70), 0.25),
    "guard_rail": ((70, 70, 70), 0.25),
    "line_thick": ((120, 120, 120), 0.18),
    "line_thin": ((150, 150, 150), 0.1),
    "virtual": ((205, 215, 235), 0.05),
    "stop_line": ((200, 80, 80), 0.2),
    "pedestrian_marking": ((220, 190, 60), 0.15),
}
DEFAULT_LANE = ((180, 180, 180), 0.08)

#: Height of each layer above the ground (later = on top).
Z = {
    "map": 0.0,
    "sdf": -0.06,
    "forecast": -0.04,
    "shadow": -0.02,
    "rays": 0.02,
    "agents": 0.0,
    "candidates": 0.4,
    "links": 0.6,
    "labels": 1.0,
}
#: Boxes are flat slabs: the view is top-down, a tall box only hides its neighbours.
BOX_HEIGHT_M = 0.3


def fade(rgb, amount: float, to=(255, 255, 255)) -> tuple[int, int, int]:
    """``rgb`` mixed with ``to`` (``amount`` 0 = unchanged, 1 = ``to``)."""
    return tuple(int(round((1 - amount) * c + amount * t)) for c, t in zip(rgb, to, strict=True))


def yaw_wxyz(yaw: np.ndarray | float) -> np.ndarray:
    """Quaternions (..., 4) of rotations by ``yaw`` about +z."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], -1)


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """(P, 2) polyline -> (P-1, 2, 2) segments."""
    return np.stack([points[:-1], points[1:]], axis=1)


def lift(segments: np.ndarray, z: float) -> np.ndarray:
    """(N, 2, 2) planar segments -> (N, 2, 3) at height ``z``."""
    out = np.empty(segments.shape[:-1] + (3,), dtype=np.float32)
    out[..., :2] = segments
    out[..., 2] = z
    return out


def box_outline_segments(xy, yaw, length, width) -> np.ndarray:
    """(K, 5, 2, 2) outline (4 edges + heading tick) of K oriented boxes."""
    corners = box_corners(xy, yaw, length, width)  # Shape: (K, 4, 2)
    edges = np.stack([corners, np.roll(corners, -1, axis=1)], axis=2)  # Shape: (K, 4, 2, 2)
    nose = 0.5 * (corners[:, 0] + corners[:, 1])
    tick = np.stack([np.asarray(xy, dtype=np.float64), nose], axis=1)[:, None]
    return np.concatenate([edges, tick], axis=1)


def cross_segments(xy: np.ndarray, half: float = 0.6) -> np.ndarray:
    """(2K, 2, 2) an X of half-size ``half`` at each of K points."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    a = np.stack([xy + [-half, -half], xy + [half, half]], 1)
    b = np.stack([xy + [-half, half], xy + [half, -half]], 1)
    return np.concatenate([a, b]) if len(xy) else np.zeros((0, 2, 2))


def class_rgba(classes: np.ndarray, colors: dict[int, tuple[int, int, int, int]]) -> np.ndarray:
    """(H, W) class raster -> (H, W, 4) uint8 RGBA using a class -> colour table."""
    lut = np.zeros((256, 4), dtype=np.uint8)
    for cls, rgba in colors.items():
        lut[int(cls)] = rgba
    return lut[classes]


def scalar_rgba(values: np.ndarray, vmin: float, vmax: float, alpha: int = 150) -> np.ndarray:
    """(H, W) scalar field -> (H, W, 4) uint8 RGBA, red (low) to green (high)."""
    s = np.clip((np.asarray(values, dtype=np.float32) - vmin) / max(vmax - vmin, 1e-9), 0, 1)
    out = np.empty(s.shape + (4,), dtype=np.uint8)
    out[..., 0] = (255 * (1 - s)).astype(np.uint8)
    out[..., 1] = (200 * s).astype(np.uint8)
    out[..., 2] = 60
    out[..., 3] = alpha
    return out


def score_colors(scores: np.ndarray) -> np.ndarray:
    """(N,) scores -> (N, 3) uint8 by rank: red for the lowest (most dangerous) through orange
    to green for the highest (ranks, not values: a few huge scores must not wash out the rest)."""
    scores = np.asarray(scores, dtype=np.float64)
    finite = np.isfinite(scores)
    if not finite.any():
        return np.tile(np.array([[120, 120, 120]], np.uint8), (len(scores), 1))
    ranks = np.argsort(np.argsort(np.where(finite, scores, -np.inf), kind="stable"), kind="stable")
    s = ranks / max(len(scores) - 1, 1)
    red, amber, green = (np.array(c) for c in SCORE_RAMP)
    lo = (s < 0.5)[:, None]
    u = np.where(s < 0.5, 2 * s, 2 * s - 1)[:, None]
    out = np.where(lo, red + u * (amber - red), amber + u * (green - amber))
    return out.astype(np.uint8)


CUBE_V = np.array(
    [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (0.0, 1.0)], dtype=np.float32
)
CUBE_F = np.array(
    [
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ],
    dtype=np.uint32,
)
