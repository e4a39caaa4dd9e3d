"""A Lanelet2-style road map: lane boundaries by type and lanelet polygons, world frame."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from shapely.geometry import Polygon

#: How far beside a lanelet a vehicle's centre still counts as on it (``RoadMap.lane_area``).
LANE_MARGIN_M = 3.0


@dataclass(frozen=True)
class LaneBoundary:
    """One OSM way drawn as a polyline.

    Attributes:
        way_id: the OSM way id.
        type: the way's ``type`` tag (``curbstone``, ``line_thin``, ``virtual``, ...; ``""`` if none).
        subtype: the way's ``subtype`` tag (``dashed``, ``solid``, ``low``, ...; ``""`` if none).
        points: (P, 2) float64 world-frame vertices, metres.
    """

    way_id: str
    type: str
    subtype: str
    points: np.ndarray


@dataclass(frozen=True)
class Lanelet:
    """One ``lanelet`` relation.

    Attributes:
        lanelet_id: the OSM relation id.
        subtype: the relation's ``subtype`` tag (``road``, ``crosswalk``, ...).
        left: (P, 2) left boundary, as stored (both boundaries run the same way; :meth:`oriented`
            gives the driving direction).
        right: (Q, 2) right boundary, as stored.
    """

    lanelet_id: str
    subtype: str
    left: np.ndarray
    right: np.ndarray

    def oriented(self) -> Lanelet:
        """This lanelet with both boundaries running in its driving direction. Lanelet2 defines
        the direction as the one in which the left boundary lies on the left; the map's ways
        may be stored either way (``cobev.data.osm.read_map`` only makes the two run the same
        way), and in the INTERACTION maps about 40% run against it (on the six shared real
        maps the oriented direction matches the recorded traffic on 134 of 140 lanelets with
        traffic, the stored one on 75). Decided by the sign of the outline's area."""
        ring = np.concatenate([self.left, self.right[::-1]])
        x, y = ring[:, 0], ring[:, 1]
        area2 = float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
        if area2 <= 0:  # clockwise outline (left forward, right back): left on the left
            return self
        return Lanelet(self.lanelet_id, self.subtype, self.left[::-1].copy(),
                       self.right[::-1].copy())

    @property
    def centerline(self) -> np.ndarray:
        """(P, 2) centreline sampled where both boundaries are resampled to a common count."""
        n = max(len(self.left), len(self.right), 2)
        return 0.5 * (_resample(self.left, n) + _resample(self.right, n))

    @property
    def polygon(self) -> np.ndarray:
        """(P + Q, 2) closed outline: left boundary forward, right boundary backward."""
        return np.concatenate([self.left, self.right[::-1]], axis=0)


def _resample(points: np.ndarray, n: int) -> np.ndarray:
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(points[:1], n, axis=0)
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], axis=1)


@dataclass(frozen=True, eq=False)
class RoadMap:
    """Lane boundaries, lanelets and keep-out areas of one scene.

    Attributes:
        name: map name (file stem).
        boundaries: every way with at least two nodes.
        lanelets: every lanelet relation whose two boundary ways resolved.
        keepout: (P, 2) outlines of ``multipolygon`` keep-out areas.
        source: the file it was read from (``""`` if built in memory).
    """

    name: str
    boundaries: tuple[LaneBoundary, ...]
    lanelets: tuple[Lanelet, ...]
    keepout: tuple[np.ndarray, ...] = ()
    source: str = ""

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) over all boundary vertices."""
        pts = np.concatenate([b.points for b in self.boundaries], axis=0)
        return (float(pts[:, 0].min()), float(pts[:, 1].min()), float(pts[:, 0].max()), float(pts[:, 1].max()))

    @cached_property
    def drivable_area(self) -> shapely.Geometry:
        """Union of the ``road``-like lanelet polygons (crosswalks excluded), a shapely geometry."""
        polys = []
        for ll in self.lanelets:
            if ll.subtype in ("crosswalk", "walkway"):
                continue
            p = Polygon(ll.polygon)
            if not p.is_valid:
                p = p.buffer(0)
            if not p.is_empty:
                polys.append(p)
        return shapely.union_all(polys) if polys else Polygon()

    @cached_property
    def lane_area(self) -> shapely.Geometry:
        """Union of every lanelet polygon (crosswalks included) grown by
        :data:`LANE_MARGIN_M`, prepared for fast point queries (the map coverage check)."""
        polys = []
        for ll in self.lanelets:
            p = Polygon(ll.polygon)
            if not p.is_valid:
                p = p.buffer(0)
            if not p.is_empty:
                polys.append(p)
        area = shapely.union_all(polys).buffer(LANE_MARGIN_M) if polys else Polygon()
        shapely.prepare(area)
        return area
