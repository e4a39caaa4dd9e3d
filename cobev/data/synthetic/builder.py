"""Geometry helpers and a small Lanelet2-style map builder for the synthetic presets.

All coordinates are world-frame metres (x east, y north, docs/conventions.md). Polylines are
``(P, 2)`` float64 arrays ordered in driving direction.
"""

from __future__ import annotations

import numpy as np

from cobev.data.roadmap import LaneBoundary, Lanelet, RoadMap


def heading_of(points: np.ndarray) -> np.ndarray:
    """(P,) tangent heading (radians) of a polyline (P, 2), central differences."""
    d = np.gradient(points, axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def offset(points: np.ndarray, lateral_m: np.ndarray | float) -> np.ndarray:
    """(P, 2) polyline shifted ``lateral_m`` to the left of its direction (negative: right)."""
    h = heading_of(points)
    normal = np.stack([-np.sin(h), np.cos(h)], axis=1)  # Shape: (P, 2)
    return points + np.asarray(lateral_m, dtype=np.float64).reshape(-1, 1) * normal


def resample(points: np.ndarray, ds_m: float) -> np.ndarray:
    """(Q, 2) polyline resampled at ``ds_m`` arclength spacing from its start (last point kept)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.arange(0.0, s[-1], ds_m)
    t = np.append(t, s[-1]) if s[-1] - t[-1] > 1e-6 else t
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], axis=1)


def line(p0, p1, n: int = 2) -> np.ndarray:
    """(n, 2) straight segment from ``p0`` to ``p1``."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1.0 - t) * np.asarray(p0, float) + t * np.asarray(p1, float)


def arc(centre, radius_m: float, a0: float, a1: float, step_rad: float = 0.05) -> np.ndarray:
    """(P, 2) circular arc from angle ``a0`` to ``a1`` (radians; a1 < a0 runs clockwise)."""
    n = max(int(abs(a1 - a0) / step_rad) + 1, 2)
    a = np.linspace(a0, a1, n)
    return np.asarray(centre, float) + radius_m * np.stack([np.cos(a), np.sin(a)], axis=1)


def bezier(p0, yaw0: float, p1, yaw1: float, n: int = 24, handle: float = 0.45) -> np.ndarray:
    """(n, 2) cubic Bezier leaving ``p0`` at heading ``yaw0`` and reaching ``p1`` at ``yaw1``."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    h = handle * np.linalg.norm(p1 - p0)
    c0 = p0 + h * np.array([np.cos(yaw0), np.sin(yaw0)])
    c1 = p1 - h * np.array([np.cos(yaw1), np.sin(yaw1)])
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * c0 + 3 * (1 - t) * t**2 * c1 + t**3 * p1


class MapBuilder:
    """Collects boundary ways and lanelets; ``build()`` returns the :class:`RoadMap`.

    Lanelets refer to boundaries by point array: a lanelet's ``left``/``right`` is exactly a
    boundary's points, possibly reversed (real Lanelet2 maps share ways the same way).
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self._ways: list[LaneBoundary] = []
        self._lanelets: list[Lanelet] = []

    def way(self, points: np.ndarray, type_: str, subtype: str = "") -> np.ndarray:
        """Add a way; returns its (P, 2) points for use as a lanelet boundary."""
        pts = np.round(np.asarray(points, dtype=np.float64), 3)
        self._ways.append(LaneBoundary(str(10000 + len(self._ways)), type_, subtype, pts))
        return pts

    def lanelet(self, left: np.ndarray, right: np.ndarray, subtype: str = "road") -> Lanelet:
        """Add a lanelet with boundaries already oriented in driving direction."""
        ll = Lanelet(str(30000 + len(self._lanelets)), subtype, left, right)
        self._lanelets.append(ll)
        return ll

    def lane(self, centre: np.ndarray, width_m, left: tuple[str, str], right: tuple[str, str],
             subtype: str = "road") -> Lanelet:
        """A lanelet around ``centre`` (P, 2) with new left/right ways of the given (type, subtype)."""
        half = 0.5 * np.asarray(width_m, dtype=np.float64)
        lw = self.way(offset(centre, half), *left)
        rw = self.way(offset(centre, -half), *right)
        return self.lanelet(lw, rw, subtype)

    def build(self) -> RoadMap:
        return RoadMap(self.name, tuple(self._ways), tuple(self._lanelets))
