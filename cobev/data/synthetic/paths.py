"""Scene layouts (what a preset declares) and the route tables the traffic model runs on.

A *route* is a vehicle path from a map edge to a map edge, the concatenated centrelines of the
lanelets it drives through, resampled every ``DS_M`` metres. Between every pair of routes we
precompute (a) a *following map*: where a vehicle on one route lies along another route when the
two run side by side within a lateral tolerance (shared lanes, merges, splits), and (b)
*conflict zones*: arclength intervals where the two paths come closer than ``CONFLICT_M`` without
being the same lane (crossings, merge tapers, splits). Each vehicle must hold a grant for a zone
before it enters (see traffic.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy.spatial import cKDTree

from cobev.data.roadmap import Lanelet, RoadMap
from cobev.data.synthetic.builder import heading_of, resample

DS_M = 0.5  #: route sampling step, metres
FOLLOW_M = 2.2  #: lateral tolerance for "same lane" following
CONFLICT_M = 3.2  #: centreline distance below which two paths conflict
SHARED_M = 0.3  #: centreline distance below which two paths are the same lane
LAT_ACC_MPS2 = 2.0  #: comfortable lateral acceleration for curve speeds
COMFORT_DEC_MPS2 = 2.0


@dataclass(frozen=True)
class Route:
    """A vehicle path. ``priority`` (one int per lanelet; higher wins) sets right of way in zones.
    ``stop_xy``: where a stop line crosses the route (vehicles wait there for zones just after).
    ``switch_to``: index of a route with the same prefix to switch to when a zone is refused
    (merge: try the next gap further down the acceleration lane). ``phase``: signal phase
    (0 or 1) that lets it pass its stop line when the layout has a signal cycle."""

    lanelets: tuple[Lanelet, ...]
    priority: tuple[int, ...]
    stop_xy: tuple[float, float] | None = None
    switch_to: int | None = None
    phase: int | None = None


@dataclass(frozen=True)
class SpawnGroup:
    """Vehicles entering at one lane: Poisson arrivals of ``rate_per_s`` vehicles a second on
    average, each drawing a route from ``routes`` with ``weights``, a desired speed in
    ``speed_mps`` and a truck with probability ``truck_share`` (trucks only take routes in
    ``truck_routes`` if given). ``platoon`` > 1: vehicles arrive in platoons of 1 + Poisson
    (platoon - 1) vehicles (mean ``platoon``) that enter one after the other as soon as the
    entry is free, as real traffic bunches behind signals and slow leaders upstream."""

    routes: tuple[int, ...]
    weights: tuple[float, ...]
    rate_per_s: float
    speed_mps: tuple[float, float]
    truck_share: float = 0.1
    truck_routes: tuple[int, ...] | None = None
    platoon: float = 1.0


@dataclass(frozen=True)
class Crossing:
    """A pedestrian path (2, 2) from one sidewalk point to another; walked both ways.
    At a ``zebra`` vehicles stop for waiting pedestrians; elsewhere pedestrians wait for a gap."""

    ends: tuple[tuple[float, float], tuple[float, float]]
    rate_per_s: float
    zebra: bool = True


@dataclass(frozen=True)
class Parked:
    """A static vehicle box: centre, yaw (rad), length and width (m), agent type."""

    x: float
    y: float
    yaw: float
    length: float
    width: float
    agent_type: str


@dataclass(frozen=True)
class Layout:
    """Everything a preset declares: the map and the traffic that runs on it."""

    roadmap: RoadMap
    routes: tuple[Route, ...]
    spawns: tuple[SpawnGroup, ...]
    crossings: tuple[Crossing, ...] = ()
    parked: tuple[Parked, ...] = ()
    burn_in_s: float = 40.0
    signal_cycle_s: float | None = None


def route_points(route: Route) -> tuple[np.ndarray, np.ndarray]:
    """(P, 2) samples every DS_M metres along the route and (P,) int priority of each sample."""
    pieces, prio = [], []
    for ll, p in zip(route.lanelets, route.priority, strict=True):
        c = ll.centerline
        if pieces and np.linalg.norm(pieces[-1][-1] - c[0]) < 1e-6:
            c = c[1:]
        pieces.append(c)
        prio.append(np.full(len(c), p))
    pts, pr = np.concatenate(pieces), np.concatenate(prio)
    s_raw = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    out = resample(pts, DS_M)
    s_out = np.arange(len(out)) * DS_M
    return out, pr[np.clip(np.searchsorted(s_raw, s_out, side="right") - 1, 0, len(pr) - 1)]


@dataclass(frozen=True, eq=False)
class RouteTables:
    """Precomputed per-route arrays (R routes, padded to S samples).

    Attributes:
        xy: (R, S, 2) samples, world metres; heading: (R, S) radians; nsamp: (R,) valid samples.
        vlim: (R, S) speed limit anticipating curves ahead, m/s.
        follow: (R, R, S) int32: follow[i, j, k] = sample on route i beside sample k of route j,
            -1 when they are not the same lane there.
        zones: per route, (Z, 5) float rows (s_in, s_out, wait_s, conflict id, side), by s_in.
        zone_prio: (C, 2) int priority of each side of each conflict; zone_route: (C, 2) int.
        zone_s: (C, 2, 2) (s_in, s_out) of each side.
        cross_zones: per route, (K, 5) rows (s_in, s_out, crossing id, t0, t1).
        crossing_road: (X, 2) the road part (t0, t1) of each pedestrian path, metres from start.
        stop_s: (R,) arclength of each route's stop line (inf where none).
    """

    xy: np.ndarray
    heading: np.ndarray
    nsamp: np.ndarray
    vlim: np.ndarray
    follow: np.ndarray
    zones: list = field(default_factory=list)
    zone_prio: np.ndarray | None = None
    zone_route: np.ndarray | None = None
    zone_s: np.ndarray | None = None
    cross_zones: list = field(default_factory=list)
    crossing_road: np.ndarray | None = None
    stop_s: np.ndarray | None = None


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (start, end) index pairs of the True runs of a 1-D bool mask."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0] - 1, strict=True))


def build_tables(layout: Layout) -> RouteTables:
    """Sample every route and precompute following maps, conflict zones and crosswalk zones."""
    sampled = [route_points(r) for r in layout.routes]
    nr = len(sampled)
    nsamp = np.array([len(p) for p, _ in sampled])
    smax = int(nsamp.max())
    xy = np.zeros((nr, smax, 2))
    heading = np.zeros((nr, smax))
    vlim = np.zeros((nr, smax))
    prio = np.zeros((nr, smax), dtype=np.int64)
    for i, (p, pr) in enumerate(sampled):
        n = len(p)
        xy[i, :n], xy[i, n:] = p, p[-1]
        h = heading_of(p)
        heading[i, :n], heading[i, n:] = h, h[-1]
        prio[i, :n], prio[i, n:] = pr, pr[-1]
        curv = np.abs(np.gradient(np.unwrap(h))) / DS_M
        v = np.sqrt(LAT_ACC_MPS2 / np.maximum(curv, 1e-4))
        for k in range(n - 2, -1, -1):  # anticipate: brake comfortably before curves
            v[k] = min(v[k], np.sqrt(v[k + 1] ** 2 + 2 * COMFORT_DEC_MPS2 * DS_M))
        vlim[i, :n], vlim[i, n:] = v, v[-1]
    trees = [cKDTree(p) for p, _ in sampled]
    follow = np.full((nr, nr, smax), -1, dtype=np.int32)
    near = {}
    for i in range(nr):
        for j in range(nr):
            d, k = trees[i].query(sampled[j][0])
            near[i, j] = d
            dh = np.abs(np.angle(np.exp(1j * (heading[i, k] - heading[j, : nsamp[j]]))))
            ok = (d < FOLLOW_M) & (dh < np.pi / 4)
            follow[i, j, : nsamp[j]] = np.where(ok, k, -1)
    zone_rows = [[] for _ in range(nr)]
    zprio, zroute, zs = [], [], []
    stop_s = [_stop_s(r, p) for r, (p, _) in zip(layout.routes, sampled, strict=True)]
    dims = _route_dims(layout)
    for i in range(nr):
        for j in range(i + 1, nr):
            ki, kj = _box_conflicts(i, j, sampled, trees, heading, follow, dims)
            if ki.size == 0:
                continue
            mask = np.zeros(nsamp[i], bool)
            mask[ki] = True
            for a, b in _runs(mask):
                sel = (ki >= a) & (ki <= b)
                c = len(zprio)
                ivals = ((a * DS_M, b * DS_M), (kj[sel].min() * DS_M, kj[sel].max() * DS_M))
                zs.append(ivals)
                zroute.append((i, j))
                zprio.append((prio[i, a], prio[j, kj[sel].min()]))
                for side, (r, (s0, s1)) in enumerate(zip((i, j), ivals, strict=True)):
                    wait = s0 - 1.0
                    if stop_s[r] is not None and stop_s[r] <= s0 < stop_s[r] + 25.0:
                        wait = min(wait, stop_s[r])
                    zone_rows[r].append((s0, s1, wait, c, side))
    zones = [np.array(sorted(z), dtype=np.float64).reshape(-1, 5) for z in zone_rows]
    cross_zones, road = _crossing_zones(layout, sampled)
    return RouteTables(
        xy, heading, nsamp, vlim, follow, zones, np.array(zprio, dtype=np.int64).reshape(-1, 2),
        np.array(zroute, dtype=np.int64).reshape(-1, 2), np.array(zs).reshape(-1, 2, 2),
        cross_zones, road, np.array([np.inf if x is None else x for x in stop_s]),
    )


def _route_dims(layout: Layout) -> np.ndarray:
    """(R, 2) largest (length, width) of a vehicle that may drive each route."""
    dims = np.tile([5.0, 2.0], (len(layout.routes), 1))
    for g in layout.spawns:
        if g.truck_share > 0:
            for r in g.truck_routes if g.truck_routes is not None else g.routes:
                dims[r] = (12.0, 2.5)
    return dims


def _box_conflicts(i, j, sampled, trees, heading, follow, dims):
    """Sample index pairs (k on i, l on j) where the largest boxes of the two routes overlap
    (grown by 0.3 m) and neither position is a same-lane (following) position of the other."""
    from cobev.data.synthetic.boxes import box_overlaps_pairs

    reach = 0.5 * (np.hypot(*dims[i]) + np.hypot(*dims[j])) + 0.6
    pairs = trees[i].sparse_distance_matrix(trees[j], reach, output_type="ndarray")
    k, m = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
    keep = ~((follow[i, j, m] >= 0) & (follow[j, i, k] >= 0))
    k, m = k[keep], m[keep]
    if k.size == 0:
        return k, m
    hit = box_overlaps_pairs(sampled[i][0][k], heading[i, k], dims[i], sampled[j][0][m],
                             heading[j, m], dims[j], 0.3)
    return k[hit], m[hit]


def _stop_s(route: Route, pts: np.ndarray) -> float | None:
    if route.stop_xy is None:
        return None
    return float(np.argmin(np.linalg.norm(pts - np.asarray(route.stop_xy), axis=1)) * DS_M)


def _crossing_zones(layout: Layout, sampled) -> tuple[list, np.ndarray]:
    """Route intervals within reach of each pedestrian path, and the road part of each path."""
    area = layout.roadmap.drivable_area
    road = []
    for cr in layout.crossings:
        a, b = np.asarray(cr.ends[0], float), np.asarray(cr.ends[1], float)
        inter = shapely.LineString([a, b]).intersection(area)
        u = (b - a) / np.linalg.norm(b - a)
        pts = np.asarray(shapely.get_coordinates(inter)) if not inter.is_empty else a[None]
        t = (pts - a) @ u
        road.append((float(t.min()), float(t.max())))
    rows = []
    for p, _ in sampled:
        zr = []
        for x, cr in enumerate(layout.crossings):
            a, b = np.asarray(cr.ends[0], float), np.asarray(cr.ends[1], float)
            length = np.linalg.norm(b - a)
            u = (b - a) / length
            t = (p - a) @ u
            lat = np.abs((p - a) @ np.array([-u[1], u[0]]))
            hit = (lat < 3.0) & (t > -1.0) & (t < length + 1.0)
            for s0, s1 in _runs(hit):
                tc = t[s0 : s1 + 1]
                zr.append((s0 * DS_M, s1 * DS_M, x, tc.min() - 2.0, tc.max() + 2.0))
        rows.append(np.array(sorted(zr), dtype=np.float64).reshape(-1, 5))
    return rows, np.array(road, dtype=np.float64).reshape(-1, 2)
