"""The three synthetic scene presets: map geometry, routes, spawns, crossings, parked vehicles.

World frame around (1000, 1000), metres; right-hand traffic. See README.md in this folder.
"""

from __future__ import annotations

import numpy as np

from cobev.data.roadmap import Lanelet
from cobev.data.synthetic.builder import MapBuilder, arc, bezier, line, offset
from cobev.data.synthetic.paths import Crossing, Layout, Parked, Route, SpawnGroup

C = np.array([1000.0, 1000.0])
LANE_M = 3.5
CURB = ("curbstone", "low")
SOLID = ("line_thin", "solid")
DASHED = ("line_thin", "dashed")
VIRTUAL = ("virtual", "")
#: Vehicles per second per spawn group, tuned against the real locations
#: (``cobev.data.synthetic.realism``; the first presets had 0.075 and 0.13).
RATE_INTERSECTION = 0.033
RATE_ROUNDABOUT = 0.065


def _arm(k: int):
    """Unit outward direction u and its left normal n of arm k (k * 90 degrees from east)."""
    a = k * np.pi / 2
    return np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])


def _p(k: int, r: float, lat: float) -> np.ndarray:
    u, n = _arm(k)
    return C + r * u + lat * n


def _seg(k: int, r0: float, r1: float, lat: float) -> np.ndarray:
    return line(_p(k, r0, lat), _p(k, r1, lat))


def _virtual_lane(centre: np.ndarray, width_m) -> Lanelet:
    """A lanelet used only by a route (lane changes), not part of the map."""
    half = 0.5 * np.asarray(width_m, float)
    return Lanelet("virtual", "road", offset(centre, half), offset(centre, -half))


def _crosswalk(mb: MapBuilder, a: np.ndarray, b: np.ndarray, along: np.ndarray) -> None:
    """Zebra from a to b (across the road), 3 m wide along unit ``along``."""
    d = b - a
    if d[0] * along[1] - d[1] * along[0] < 0:  # keep the left boundary on the left of a -> b
        along = -along
    left = mb.way(line(a + 1.5 * along, b + 1.5 * along), "pedestrian_marking")
    right = mb.way(line(a - 1.5 * along, b - 1.5 * along), "pedestrian_marking")
    mb.lanelet(left, right, "crosswalk")


def _parked(k: int, r: float, lat: float, length: float, width: float, kind: str) -> Parked:
    x, y = _p(k, r, lat)
    yaw = float(np.angle(np.exp(1j * (k * np.pi / 2 + np.pi))))
    return Parked(float(x), float(y), yaw, length, width, kind)


# ---------------------------------------------------------------------------- intersection
def intersection() -> Layout:
    """Four-way intersection, two lanes each way, turn paths through the box, no signals."""
    mb = MapBuilder("SYN_Intersection")
    box, near, end, park = 12.0, 18.0, 90.0, 2.8
    lanes_in, lanes_out = {}, {}
    for k in range(4):
        for r0, r1, edge in ((box, near, CURB), (near, end, SOLID)):
            w = {lat: mb.way(_seg(k, r0, r1, lat), *t) for lat, t in
                 ((0.0, SOLID), (LANE_M, DASHED), (2 * LANE_M, edge), (-LANE_M, DASHED),
                  (-2 * LANE_M, CURB))}
            # Inbound lanes drive towards the centre: their boundaries are the ways reversed.
            lanes_in[k, r0, 0] = mb.lanelet(w[0.0][::-1], w[LANE_M][::-1])
            lanes_in[k, r0, 1] = mb.lanelet(w[LANE_M][::-1], w[2 * LANE_M][::-1])
            lanes_out[k, r0, 0] = mb.lanelet(w[0.0], w[-LANE_M])
            lanes_out[k, r0, 1] = mb.lanelet(w[-LANE_M], w[-2 * LANE_M])
            if r0 == near:  # parking strip beside the inbound lanes
                curb = mb.way(_seg(k, near, end, 2 * LANE_M + park), *CURB)
                mb.lanelet(w[2 * LANE_M][::-1], curb[::-1], "parking")
        mb.way(line(_p(k, near, 2 * LANE_M), _p(k, near, 2 * LANE_M + park)), *CURB)
        mb.way(line(_p(k, box + 5, 0.0), _p(k, box + 5, 2 * LANE_M)), "stop_line")
        u, _ = _arm(k)
        _crosswalk(mb, _p(k, box + 2.5, -2 * LANE_M), _p(k, box + 2.5, 2 * LANE_M), u)
        mb.way(bezier(_p(k, box, -2 * LANE_M), k * np.pi / 2 + np.pi,
                      _p((k + 3) % 4, box, 2 * LANE_M), (k + 3) * np.pi / 2, 12), *CURB)
    routes, spawns = [], []
    for k in range(4):
        yaw_in = k * np.pi / 2 + np.pi
        group = {}
        for lane, moves in ((0, ((2, 0), (3, 0))), (1, ((2, 1), (1, 1)))):
            for dk, out_lane in moves:
                m = (k + dk) % 4
                lat_in, lat_out = (0.5 + lane) * LANE_M, -(0.5 + out_lane) * LANE_M
                cb = bezier(_p(k, box, lat_in), yaw_in, _p(m, box, lat_out), m * np.pi / 2, 30)
                conn = mb.lane(cb, LANE_M, VIRTUAL, VIRTUAL)
                group.setdefault(lane, []).append((len(routes), dk))
                pr = 0 if dk == 3 else 1  # permissive left turns yield to oncoming traffic
                routes.append(Route(
                    (lanes_in[k, near, lane], lanes_in[k, box, lane], conn, lanes_out[m, box, out_lane],
                     lanes_out[m, near, out_lane]),
                    (pr, pr, pr, pr, pr), stop_xy=tuple(_p(k, box + 5, lat_in)), phase=k % 2))
        for lane, weights in ((0, (0.65, 0.35)), (1, (0.6, 0.4))):
            idx = tuple(i for i, _ in group[lane])
            straight = tuple(i for i, dk in group[lane] if dk == 2)
            spawns.append(SpawnGroup(idx, weights, RATE_INTERSECTION, (5.0, 8.0), 0.12, straight,
                                     platoon=2.0))
    crossings = [Crossing((tuple(_p(k, box + 2.5, -9.0)), tuple(_p(k, box + 2.5, 9.0))), 0.018)
                 for k in range(4)]
    crossings += [Crossing((tuple(_p(0, 47.0, 11.5)), tuple(_p(0, 47.0, -9.0))), 0.008, False),
                  Crossing((tuple(_p(2, 34.3, 11.5)), tuple(_p(2, 34.3, -9.0))), 0.008, False)]
    lat = 2 * LANE_M + 0.5 * park
    parked = (  # occluders beside two zebras and around the arm-0 mid-block crossing
        _parked(1, near + 6.5, lat, 11.0, 2.5, "truck"), _parked(3, near + 4.0, lat, 6.0, 2.1, "car"),
        _parked(0, 40.0, lat, 4.6, 1.9, "car"), _parked(0, 55.0, lat, 11.5, 2.5, "truck"),
    )
    return Layout(mb.build(), tuple(routes), tuple(spawns), tuple(crossings), parked,
                  signal_cycle_s=40.0)


# ---------------------------------------------------------------------------- roundabout
def roundabout() -> Layout:
    """Single-lane roundabout (ring radius 24 m, counter-clockwise) with four two-lane arms
    whose lanes are kept apart by a 2 m splitter line near the ring; trucks do not enter."""
    mb = MapBuilder("SYN_Roundabout")
    rc, ring_w, r_arm, end, alpha, park = 24.0, 6.0, 38.0, 110.0, 0.36, 2.8
    sp, mid = 1.0, 46.0
    angles = np.sort(np.concatenate([np.arange(4) * np.pi / 2 - alpha,
                                     np.arange(4) * np.pi / 2 + alpha]))
    ring = []
    for j in range(8):
        a0, a1 = angles[j], angles[(j + 1) % 8] + (2 * np.pi if j == 7 else 0.0)
        inner = mb.way(arc(C, rc - ring_w / 2, a0, a1), *CURB)
        outer = mb.way(arc(C, rc + ring_w / 2, a0, a1), *(VIRTUAL if j % 2 == 0 else CURB))
        ring.append(mb.lanelet(inner, outer))
    arm_in, arm_out, entry, exit_ = {}, {}, {}, {}
    for k in range(4):
        th = k * np.pi / 2
        for r0, r1 in ((r_arm, mid), (mid, end)):
            edge_in = SOLID if (r0 == mid and k % 2 == 0) else CURB
            ci = mb.way(_seg(k, r0, r1, sp), *(CURB if r0 == r_arm else SOLID))
            co = mb.way(_seg(k, r0, r1, -sp), *(CURB if r0 == r_arm else SOLID))
            wi = mb.way(_seg(k, r0, r1, sp + LANE_M), *edge_in)
            wo = mb.way(_seg(k, r0, r1, -sp - LANE_M), *CURB)
            arm_in[k, r0] = mb.lanelet(ci[::-1], wi[::-1])
            arm_out[k, r0] = mb.lanelet(co, wo)
            if edge_in is SOLID:
                curb = mb.way(_seg(k, r0, r1, sp + LANE_M + park), *CURB)
                mb.lanelet(wi[::-1], curb[::-1], "parking")
                mb.way(line(_p(k, r0, sp + LANE_M), _p(k, r0, sp + LANE_M + park)), *CURB)
        mb.way(line(_p(k, r_arm, sp), _p(k, r_arm, sp + LANE_M)), "stop_line")
        u, _ = _arm(k)
        _crosswalk(mb, _p(k, r_arm + 4.5, -sp - LANE_M), _p(k, r_arm + 4.5, sp + LANE_M), u)
        width = np.linspace(LANE_M, ring_w, 30)
        ce = bezier(_p(k, r_arm, sp + 0.5 * LANE_M), th + np.pi, C + rc * np.array(
            [np.cos(th + alpha), np.sin(th + alpha)]), th + alpha + np.pi / 2, 30)
        entry[k] = mb.lane(ce, width, VIRTUAL, CURB)
        cx = bezier(C + rc * np.array([np.cos(th - alpha), np.sin(th - alpha)]),
                    th - alpha + np.pi / 2, _p(k, r_arm, -sp - 0.5 * LANE_M), th, 30)
        exit_[k] = mb.lane(cx, width[::-1], VIRTUAL, CURB)
    routes, spawns = [], []
    for k in range(4):
        mine = []
        for dk in (1, 2, 3):
            m = (k + dk) % 4
            segs = [ring[j % 8] for j in range(2 * k + 1, 2 * (k + dk))]
            lls = (arm_in[k, mid], arm_in[k, r_arm], entry[k], *segs, exit_[m],
                   arm_out[m, r_arm], arm_out[m, mid])
            mine.append(len(routes))
            routes.append(Route(lls, (0, 0, 0, *([1] * len(segs)), 1, 0, 0)))
        spawns.append(SpawnGroup(tuple(mine), (0.3, 0.45, 0.25), RATE_ROUNDABOUT, (6.0, 9.0), 0.0,
                                 platoon=2.0))
    w = sp + LANE_M + 2.0
    crossings = [Crossing((tuple(_p(k, r_arm + 4.5, -w)), tuple(_p(k, r_arm + 4.5, w))), 0.015)
                 for k in range(4)]
    crossings.append(Crossing((tuple(_p(0, 66.0, w + park)), tuple(_p(0, 66.0, -w))), 0.008, False))
    lat = sp + LANE_M + 0.5 * park
    parked = (
        _parked(0, 53.0, lat, 11.0, 2.5, "truck"), _parked(2, 51.0, lat, 6.0, 2.1, "car"),
        _parked(2, 72.0, lat, 11.5, 2.5, "truck"),
    )
    return Layout(mb.build(), tuple(routes), tuple(spawns), tuple(crossings), parked)


# ---------------------------------------------------------------------------- merge
def merge() -> Layout:
    """Two-lane highway each way (x 800..1200) with an on-ramp joining the eastbound lanes
    through an 80 m acceleration lane and a 30 m taper."""
    mb = MapBuilder("SYN_Merge")
    xs = (800.0, 960.0, 1040.0, 1070.0, 1200.0)
    y_in, y_mid, y_out, y_acc = 999.0, 995.5, 992.0, 988.5  # eastbound lines, north to south
    east = {0: [], 1: []}
    for x0, x1 in zip(xs[:-1], xs[1:], strict=True):
        w0 = mb.way(line((x0, y_in), (x1, y_in)), *CURB)
        w1 = mb.way(line((x0, y_mid), (x1, y_mid)), *DASHED)
        w2 = mb.way(line((x0, y_out), (x1, y_out)), *(DASHED if x0 in (960.0, 1040.0) else CURB))
        east[0].append(mb.lanelet(w0, w1))
        east[1].append(mb.lanelet(w1, w2))
        if x0 == 960.0:  # acceleration lane
            mb.lanelet(w2, mb.way(line((x0, y_acc), (x1, y_acc)), *CURB))
        if x0 == 1040.0:
            mb.lanelet(w2, mb.way(bezier((x0, y_acc), 0.0, (x1, y_out), 0.0, 12), *CURB))
    west = []  # driving -x: the left boundary is the southern one
    for lo, hi, tl, tr in ((1001.0, 1004.5, CURB, DASHED), (1004.5, 1008.0, DASHED, CURB)):
        west.append(mb.lanelet(mb.way(line((1200.0, lo), (800.0, lo)), *tl),
                               mb.way(line((1200.0, hi), (800.0, hi)), *tr)))
    mb.lanelet(west[1].right, mb.way(line((1200.0, 1011.0), (800.0, 1011.0)), *CURB),
               "emergency_lane")  # shoulder with broken-down vehicles
    ramp_c = bezier((840.0, 935.0), 0.5, (960.0, 990.25), 0.0, 40)
    ramp = mb.lane(ramp_c, LANE_M, CURB, CURB)
    k = 8
    t = ramp_c[k + 1] - ramp_c[k - 1]
    t /= np.linalg.norm(t)
    nrm = np.array([-t[1], t[0]])
    _crosswalk(mb, ramp_c[k] - 1.75 * nrm, ramp_c[k] + 1.75 * nrm, t)
    routes = [Route(tuple(east[0]), (1,) * 4), Route(tuple(east[1]), (1,) * 4),
              Route((west[0],), (1,)), Route((west[1],), (1,))]
    merge_at = (965.0, 985.0, 1005.0, 1025.0)
    y_acc_c, y_lane = 0.5 * (y_out + y_acc), 0.5 * (y_mid + y_out)
    for n, xm in enumerate(merge_at):
        pre = _virtual_lane(line((960.0, y_acc_c), (xm, y_acc_c), 8), LANE_M)
        change = _virtual_lane(bezier((xm, y_acc_c), 0.0, (xm + 30.0, y_lane), 0.0, 30), LANE_M)
        post = _virtual_lane(line((xm + 30.0, y_lane), (1200.0, y_lane), 8), LANE_M)
        nxt = len(routes) + 1 if n + 1 < len(merge_at) else None
        routes.append(Route((ramp, pre, change, post), (0, 0, 0, 1), switch_to=nxt))
    spawns = (  # vehicles per second, halved from the first presets (realism.py), in platoons
        SpawnGroup((0,), (1.0,), 0.15, (12.0, 14.0), 0.05, platoon=2.0),
        SpawnGroup((1,), (1.0,), 0.08, (10.0, 13.0), 0.2, platoon=2.0),
        SpawnGroup((2,), (1.0,), 0.15, (12.0, 14.0), 0.05, platoon=2.0),
        SpawnGroup((3,), (1.0,), 0.125, (10.0, 13.0), 0.2, platoon=2.0),
        SpawnGroup((4,), (1.0,), 0.05, (8.0, 11.0), 0.1, platoon=2.0),
    )
    a, b = ramp_c[k] - 4.0 * nrm, ramp_c[k] + 4.0 * nrm
    crossings = (Crossing((tuple(a), tuple(b)), 0.03),)
    parked = (Parked(1050.0, 1009.6, np.pi, 11.0, 2.5, "truck"),
              Parked(900.0, 1009.6, np.pi, 5.5, 2.1, "car"))
    return Layout(mb.build(), tuple(routes), spawns, crossings, parked)
