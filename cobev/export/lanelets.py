"""A scene's Lanelet2 map (:class:`cobev.data.roadmap.RoadMap`) as a CommonRoad lanelet network.

CommonRoad lanelets need their left, centre and right polylines to have the same number of
vertices; Lanelet2 boundaries do not. Each lanelet's two boundaries are resampled at the union of
their own vertices' relative arc lengths (:func:`paired_boundaries`), so every original vertex
stays on its polyline and the outline is unchanged; the centre line is their midpoint.

Each lanelet runs in its driving direction, the one in which its left boundary lies on the left
(:func:`oriented`; the stored ways may run either way). Topology, which :class:`RoadMap` does
not keep as ids, is recovered from the shared geometry (a
Lanelet2 map shares nodes between lanelets): B succeeds A when A's left and right boundaries end
where B's begin (within :data:`JOIN_TOL_M`); A and B are neighbours when A's left boundary is B's
right one (same direction) or B's left one reversed (opposite direction). Lanelet types:
``road`` -> URBAN, ``crosswalk`` -> CROSSWALK, ``walkway`` -> SIDEWALK, ``parking`` -> PARKING,
``emergency_lane`` -> SHOULDER, anything else UNKNOWN. Lanelets get CommonRoad ids 1..L in map
order; :class:`LaneletIds` maps them back to the OSM relation ids.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from cobev.data.errors import DataWarning
from cobev.data.roadmap import Lanelet, RoadMap

#: Boundary end points closer than this are the same node (a successor / neighbour join).
JOIN_TOL_M = 0.05
#: Lanelet2 subtype -> CommonRoad LaneletType name.
LANELET_TYPES = {"road": "URBAN", "crosswalk": "CROSSWALK", "walkway": "SIDEWALK",
                 "parking": "PARKING", "emergency_lane": "SHOULDER"}


@dataclass(frozen=True)
class LaneletIds:
    """CommonRoad lanelet id -> OSM lanelet relation id (``osm_of[cr_id]``)."""

    osm_of: dict[int, str]

    @property
    def next_free_id(self) -> int:
        """The first id above every lanelet id (obstacles are numbered from here)."""
        return max(self.osm_of, default=0) + 1


def _arc(points: np.ndarray) -> np.ndarray:
    """(P,) cumulative arc length of a polyline, metres."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def _at(points: np.ndarray, s_rel: np.ndarray) -> np.ndarray:
    """(S, 2) points of a polyline at relative arc lengths ``s_rel`` in [0, 1]."""
    s = _arc(points)
    t = s_rel * s[-1]
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], axis=1)


def _dedup(points: np.ndarray) -> np.ndarray:
    """The polyline without consecutive repeated vertices."""
    keep = np.ones(len(points), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9
    return points[keep]


def oriented(lanelet: Lanelet) -> tuple[np.ndarray, np.ndarray]:
    """(left, right) of a lanelet in its driving direction (:meth:`Lanelet.oriented`), without
    consecutive repeated vertices."""
    o = lanelet.oriented()
    return _dedup(np.asarray(o.left, float)), _dedup(np.asarray(o.right, float))


def paired_boundaries(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(left (S, 2), right (S, 2)) resampled at the union of both boundaries' relative arc
    lengths (every vertex of each kept on its polyline), or None when a boundary has zero length
    (nothing to export)."""
    if len(left) < 2 or len(right) < 2:
        return None
    sl, sr = _arc(left), _arc(right)
    if sl[-1] <= 0 or sr[-1] <= 0:
        return None
    s = np.unique(np.round(np.concatenate([sl / sl[-1], sr / sr[-1]]), 12))
    return _at(left, s), _at(right, s)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.all(np.linalg.norm(a - b, axis=1) <= JOIN_TOL_M))


def _near(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(L, L) bool: point a[i] is within :data:`JOIN_TOL_M` of point b[j]."""
    return np.linalg.norm(a[:, None] - b[None], axis=-1) <= JOIN_TOL_M


def lanelet_network(roadmap: RoadMap):
    """The map as a ``commonroad.scenario.lanelet.LaneletNetwork`` and its :class:`LaneletIds`.

    Lanelets whose boundaries have zero length are skipped with a :class:`DataWarning`.
    """
    from commonroad.scenario.lanelet import Lanelet as CrLanelet
    from commonroad.scenario.lanelet import LaneletNetwork, LaneletType

    kept = []  # (cr id, lanelet, oriented left, oriented right, resampled left, resampled right)
    for ll in roadmap.lanelets:
        left, right = oriented(ll)
        pair = paired_boundaries(left, right)
        if pair is None:
            warnings.warn(f"map {roadmap.name}: lanelet {ll.lanelet_id} has a boundary of zero "
                          "length; not exported", DataWarning, stacklevel=2)
            continue
        kept.append((len(kept) + 1, ll, left, right, *pair))
    n = len(kept)
    # End points of the kept lanelets in driving direction. Shape: (L, 2) each.
    l0, l1, r0, r1 = (np.array([k[c][e] for k in kept]).reshape(n, 2)
                      for c, e in ((2, 0), (2, -1), (3, 0), (3, -1)))
    succ = _near(l1, l0) & _near(r1, r0)  # Shape: (L, L): j follows i
    np.fill_diagonal(succ, False)
    same_dir = _near(l0, r0) & _near(l1, r1)  # i's left boundary may be j's right one
    opposite = _near(l0, l1) & _near(l1, l0)  # i's left boundary may be j's left one, reversed
    adj: dict[int, dict] = {i: {} for i in range(n)}
    for i, j in zip(*np.nonzero(same_dir | opposite), strict=True):
        if i == j:
            continue
        if same_dir[i, j] and _same(kept[i][2], kept[j][3]):
            adj[i]["left"] = (int(j), True)
            adj[int(j)]["right"] = (int(i), True)
        elif opposite[i, j] and _same(kept[i][2], kept[j][2][::-1]):
            adj[i]["left"] = (int(j), False)
    lanelets = []
    for i, (cr_id, ll, _, _, left, right) in enumerate(kept):
        left_n, right_n = adj[i].get("left"), adj[i].get("right")
        kind = getattr(LaneletType, LANELET_TYPES.get(ll.subtype, "UNKNOWN"))
        lanelets.append(CrLanelet(
            left_vertices=left, center_vertices=0.5 * (left + right), right_vertices=right,
            lanelet_id=cr_id,
            predecessor=[kept[j][0] for j in np.flatnonzero(succ[:, i])],
            successor=[kept[j][0] for j in np.flatnonzero(succ[i])],
            adjacent_left=kept[left_n[0]][0] if left_n else None,
            adjacent_left_same_direction=left_n[1] if left_n else None,
            adjacent_right=kept[right_n[0]][0] if right_n else None,
            adjacent_right_same_direction=right_n[1] if right_n else None,
            lanelet_type={kind},
        ))
    network = LaneletNetwork.create_from_lanelet_list(lanelets, cleanup_ids=False)
    return network, LaneletIds({k[0]: str(k[1].lanelet_id) for k in kept})
