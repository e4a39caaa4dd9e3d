"""A small deterministic traffic model: IDM car following on routes, zone grants, crosswalks.

Per 0.1 s step:

1. Pedestrians walk to the curb, wait for a gap (no vehicle in or within ~4 s of the crossing),
   then cross at constant speed; vehicles yield to a crossing pedestrian until it has passed
   their lane.
2. Vehicles spawn at route starts (Poisson per spawn group) when the entry is free.
3. Car following: the leader of a vehicle is the nearest vehicle ahead along its route, found
   through the precomputed following map (shared lanes, merges, splits). IDM acceleration.
4. Conflict zones (crossing paths, merge tapers, splits): before entering, a vehicle requests
   every zone within 25 m ahead at once and holds them until its rear leaves them. A request
   fails while the other side holds the zone or while an other-side vehicle would arrive before
   this one clears it (higher priority: ring / main road; equal priority: first come first
   served). A refused vehicle stops at the zone's wait point (stop line, or 1 m before the zone).
5. Hard limits: a vehicle's front never passes its wait point or its leader's rear minus 0.5 m,
   and never moves backwards; a final oriented-box check reverts any move that would overlap
   another box (last-resort guarantee, rarely triggered).

Entry point: :func:`simulate`.
"""

from __future__ import annotations

import numpy as np

from cobev.data.synthetic.boxes import _eta, box_overlaps, box_overlaps_pairs
from cobev.data.synthetic.paths import DS_M, Layout, RouteTables
from cobev.data.synthetic.pedestrians import PedestrianMixin

DT_S = 0.1
IDM_ACC, IDM_DEC, IDM_S0, IDM_T = 1.5, 2.0, 2.0, 1.2
__all__ = ["box_overlaps", "box_overlaps_pairs", "simulate"]
CAP = 256


class _Sim(PedestrianMixin):
    """Mutable simulation state (internal; :func:`simulate` is the pure entry point)."""

    def __init__(self, layout: Layout, tables: RouteTables, rng: np.random.Generator) -> None:
        self.lay, self.tab, self.rng = layout, tables, rng
        self.alive = np.zeros(CAP, bool)
        self.agent = np.full(CAP, -1)
        self.route = np.zeros(CAP, np.int64)
        self.s = np.zeros(CAP)
        self.v = np.zeros(CAP)
        self.L = np.ones(CAP)
        self.W = np.ones(CAP)
        self.v0 = np.ones(CAP)
        self.gptr = np.zeros(CAP, np.int64)
        self.waited = np.zeros(CAP)
        self.held: list[list[tuple[float, int, int]]] = [[] for _ in range(CAP)]
        self.hold = np.zeros((len(tables.zone_prio), 2), np.int64)
        self.agents: list[tuple[str, str, float, float, bool]] = []
        self.n_veh = 0
        self.time = -layout.burn_in_s
        self.next_spawn = self.time + rng.exponential(
            np.array([g.platoon / g.rate_per_s for g in layout.spawns]))
        self.pending = np.zeros(len(layout.spawns), np.int64)
        self.length = tables.nsamp.astype(float) * DS_M - DS_M
        self.peds: list[list] = []  # [agent, crossing, dir, t, speed, state]
        self.next_ped = self.time + rng.exponential(1.0 / np.array([c.rate_per_s for c in layout.crossings]
                                                       or [1.0]))
        ends = np.array([c.ends for c in layout.crossings], float).reshape(-1, 2, 2)
        self.cross_a = ends[:, 0]
        self.cross_len = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
        self.cross_u = (ends[:, 1] - ends[:, 0]) / np.maximum(self.cross_len, 1e-9)[:, None]
        self.crossing_peds: list[list] = [[] for _ in layout.crossings]
        self.waiting = np.zeros(len(layout.crossings), bool)
        pk = layout.parked
        self.park_xy = np.array([[p.x, p.y] for p in pk], float).reshape(-1, 2)
        self.park_yaw = np.array([p.yaw for p in pk], float)
        self.park_L = np.array([p.length for p in pk], float)
        self.park_W = np.array([p.width for p in pk], float)
        self.park_agents = []
        for p in pk:
            self.park_agents.append(self._new_agent(p.agent_type, p.length, p.width, False))

    # ------------------------------------------------------------------ helpers
    def _new_agent(self, kind: str, length: float, width: float, ped: bool) -> int:
        if ped:
            tid = f"P{sum(a[4] for a in self.agents) + 1}"
        else:
            self.n_veh += 1
            tid = str(self.n_veh)
        self.agents.append((tid, kind, length, width, ped))
        return len(self.agents) - 1

    def pose(self, idx: np.ndarray, s: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World (K, 2) centres and (K,) headings of vehicles ``idx`` at arclength ``s``."""
        s = self.s[idx] if s is None else s
        r = self.route[idx]
        f = np.clip(s / DS_M, 0, self.tab.nsamp[r] - 1.001)
        k = f.astype(np.int64)
        f = (f - k)[:, None]
        xy = self.tab.xy[r, k] * (1 - f) + self.tab.xy[r, k + 1] * f
        h0, h1 = self.tab.heading[r, k], self.tab.heading[r, k + 1]
        h = h0 + f[:, 0] * np.angle(np.exp(1j * (h1 - h0)))
        return xy, np.angle(np.exp(1j * h))

    def leaders(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For vehicles ``idx`` (K,): gap to the leader's rear (m, inf if none), leader speed,
        and the leader's rear position on the follower's route."""
        r = self.route[idx]
        k = np.minimum((self.s[idx] / DS_M).astype(np.int64), self.tab.nsamp[r] - 1)
        proj = self.tab.follow[r[:, None], r[None, :], k[None, :]]  # Shape: (K, K)
        s_on = proj * DS_M + (self.s[idx] - k * DS_M)[None, :]
        rear = s_on - 0.5 * self.L[idx][None, :]
        ahead = (proj >= 0) & (s_on > self.s[idx][:, None]) & ~np.eye(len(idx), dtype=bool)
        rear = np.where(ahead, rear, np.inf)
        j = np.argmin(rear, axis=1) if len(idx) else np.zeros(0, np.int64)
        lead_rear = rear[np.arange(len(idx)), j] if len(idx) else np.zeros(0)
        gap = lead_rear - (self.s[idx] + 0.5 * self.L[idx])
        return gap, np.where(np.isfinite(gap), self.v[idx][j], 0.0), lead_rear

    # ------------------------------------------------------------------ vehicles
    def spawn(self) -> None:
        lay = self.lay
        for g, grp in enumerate(lay.spawns):
            while self.time >= self.next_spawn[g]:
                self.next_spawn[g] += self.rng.exponential(grp.platoon / grp.rate_per_s)
                n = 1 if grp.platoon <= 1.0 else 1 + int(self.rng.poisson(grp.platoon - 1.0))
                self.pending[g] = min(self.pending[g] + n, max(2, int(np.ceil(2 * grp.platoon))))
            if self.pending[g] == 0:
                continue
            truck = self.rng.random() < grp.truck_share
            pool = grp.truck_routes if truck and grp.truck_routes else grp.routes
            w = np.array([grp.weights[grp.routes.index(r)] for r in pool])
            route = int(pool[self.rng.choice(len(pool), p=w / w.sum())])
            if truck:
                length, width, kind = self.rng.uniform(10.0, 12.0), 2.5, "truck"
            else:
                length, width, kind = self.rng.uniform(4.0, 5.0), self.rng.uniform(1.8, 2.0), "car"
            v0 = self.rng.uniform(*grp.speed_mps) * (0.85 if truck else 1.0)
            if not self._entry_free(route, length, width):
                continue
            slot = int(np.argmin(self.alive))
            self.alive[slot], self.route[slot], self.s[slot] = True, route, 0.5 * length + 0.1
            self.L[slot], self.W[slot], self.v0[slot], self.gptr[slot] = length, width, v0, 0
            self.held[slot], self.waited[slot] = [], 0.0
            gap, lead_v, _ = self.leaders(np.nonzero(self.alive)[0])
            me = int(np.nonzero(np.nonzero(self.alive)[0] == slot)[0][0])
            lim = self.tab.vlim[route, 0]
            self.v[slot] = min(v0, lim, lead_v[me] + 0.1 * gap[me]) if np.isfinite(gap[me]) else min(v0, lim)
            self.v[slot] = max(self.v[slot], 0.0)
            self.agent[slot] = self._new_agent(kind, length, width, False)
            self.pending[g] -= 1

    def _entry_free(self, route: int, length: float, width: float) -> bool:
        idx = np.nonzero(self.alive)[0]
        if idx.size:
            k = np.minimum((self.s[idx] / DS_M).astype(np.int64), self.tab.nsamp[self.route[idx]] - 1)
            proj = self.tab.follow[route, self.route[idx], k]
            s_on = proj * DS_M
            if np.any((proj >= 0) & (s_on - 0.5 * self.L[idx] < length + 4.0)):
                return False
        xy = self.tab.xy[route, int(0.5 * length / DS_M)]
        h = self.tab.heading[route, int(0.5 * length / DS_M)]
        bx, by, bl, bw = self._all_boxes(idx)
        bx = np.concatenate([bx, xy[None]])
        pairs = box_overlaps(bx, np.append(by, h), np.append(bl, length), np.append(bw, width), 0.5)
        return not np.any(pairs[:, 1] == len(bx) - 1)

    def _all_boxes(self, idx: np.ndarray):
        xy, yaw = self.pose(idx)
        return (np.concatenate([xy, self.park_xy]), np.concatenate([yaw, self.park_yaw]),
                np.concatenate([self.L[idx], self.park_L]), np.concatenate([self.W[idx], self.park_W]))

    def grants(self, idx: np.ndarray, gap: np.ndarray, lead_v: np.ndarray) -> np.ndarray:
        """Process zone requests; returns (K,) front limits (inf where nothing is refused)."""
        tab, lay = self.tab, self.lay
        limit = np.full(len(idx), np.inf)
        front = self.s[idx] + 0.5 * self.L[idx]
        by_route: dict[int, list[int]] = {}
        for i in idx:
            by_route.setdefault(int(self.route[i]), []).append(int(i))
        todo = []
        self.key = np.full(CAP, np.inf)  # first come, first served order (equal priority)
        for n, i in enumerate(idx):
            z = tab.zones[self.route[i]]
            if self.gptr[i] < len(z):
                wait = z[self.gptr[i], 2]
                self.key[i] = _eta(z[self.gptr[i], 0] - front[n], self.v[i]) - 0.3 * self.waited[i]
                if front[n] >= wait - (self.v[i] ** 2 / (2 * IDM_DEC) + 8.0):
                    todo.append((self.key[i], n, int(i)))
        self.red = np.zeros(CAP, bool)
        cyc = lay.signal_cycle_s
        if cyc is not None:
            half = 0.5 * cyc
            green = int((self.time % cyc) // half) if (self.time % half) < half - 3.0 else -1
            for n, i in enumerate(idx):
                ph = lay.routes[self.route[i]].phase
                if ph is not None and ph != green and front[n] < tab.stop_s[self.route[i]] + 0.5:
                    self.red[i], self.key[i] = True, np.inf
        for _key, n, i in sorted(todo):
            if self.red[i]:
                limit[n] = tab.stop_s[self.route[i]]
                continue
            if self._request(i, front[n], gap[n], lead_v[n], by_route):
                self.waited[i] = 0.0
                continue
            z = tab.zones[self.route[i]]
            wait = z[self.gptr[i], 2]
            nxt = lay.routes[self.route[i]].switch_to
            if nxt is None:
                limit[n] = wait
                self.waited[i] += DT_S
            elif front[n] > wait - (self.v[i] ** 2 / (2 * IDM_DEC) + 2.0):
                # Too late for this gap: keep going and try the next merge point.
                self.route[i] = nxt
                self.gptr[i] = int(np.searchsorted(tab.zones[nxt][:, 0], front[n]))
        return limit

    def _request(self, i: int, front: float, gap: float, lead_v: float,
                 by_route: dict[int, list[int]]) -> bool:
        tab = self.tab
        z = tab.zones[self.route[i]]
        g0 = int(self.gptr[i])
        # One atomic group: every zone the vehicle could not stop between (deadlock avoidance).
        g1, last = g0 + 1, z[g0, 1]
        while g1 < len(z) and z[g1, 2] < last + self.L[i] + 1.0:
            last = max(last, z[g1, 1])
            g1 += 1
        rear = self.s[i] - 0.5 * self.L[i]
        yields = np.any(tab.zone_prio[z[g0:g1, 3].astype(np.int64), 1 - z[g0:g1, 4].astype(np.int64)]
                        > tab.zone_prio[z[g0:g1, 3].astype(np.int64), z[g0:g1, 4].astype(np.int64)])
        if np.isfinite(gap) and (lead_v < 2.0 or yields) and front + gap < last + self.L[i] + 1.0:
            return False  # no room to clear the zones behind the leader
        v = self.v[i]
        for _s0, s1, _w, c, side in z[g0:g1]:
            c, side, other = int(c), int(side), 1 - int(side)
            if self.hold[c, other] > 0:
                return False
            t_clear = _eta(s1 - rear, v) + 1.0
            os0, os1 = tab.zone_s[c, other]
            po, ps = tab.zone_prio[c, other], tab.zone_prio[c, side]
            for b in by_route.get(int(tab.zone_route[c, other]), ()):
                bf, br, vb = self.s[b] + 0.5 * self.L[b], self.s[b] - 0.5 * self.L[b], self.v[b]
                if br > os1 or self.red[b]:
                    continue
                kb = min(int(self.s[b] / DS_M), int(tab.nsamp[self.route[b]]) - 1)
                on_mine = tab.follow[self.route[i], self.route[b], kb]
                if 0 <= on_mine * DS_M < self.s[i]:
                    continue  # it follows me in my lane
                if bf >= os0:
                    return False
                dist = os0 - bf
                if dist > vb * 8.0 + 10.0:
                    continue
                eta_b = _eta(dist, vb)
                stoppable = dist > vb * vb / (2 * 3.0) + 0.5
                if po > ps and eta_b < t_clear:
                    return False
                first = (self.key[b], b) < (self.key[i], i)
                if po == ps and eta_b < t_clear and (first or not stoppable):
                    return False
                if po < ps and not stoppable:
                    return False
        for _s0, s1, _w, c, side in z[g0:g1]:
            self.hold[int(c), int(side)] += 1
            self.held[i].append((s1, int(c), int(side)))
        self.gptr[i] = g1
        return True

    def release(self, i: int, everything: bool = False) -> None:
        rear = self.s[i] - 0.5 * self.L[i]
        keep = []
        for s1, c, side in self.held[i]:
            if everything or rear > s1:
                self.hold[c, side] -= 1
            else:
                keep.append((s1, c, side))
        self.held[i] = keep

    def step(self) -> None:
        self.step_peds()
        self.spawn()
        idx = np.nonzero(self.alive)[0]
        if idx.size == 0:
            self.time += DT_S
            return
        for i in idx:
            if self.held[i]:
                self.release(int(i))
        gap, lead_v, lead_rear = self.leaders(idx)
        limit = self.grants(idx, gap, lead_v)
        gap, lead_v, lead_rear = self.leaders(idx)
        for n, i in enumerate(idx):
            limit[n] = min(limit[n], self.crosswalk_limit(int(i)))
        s, v, L = self.s[idx], self.v[idx], self.L[idx]
        front = s + 0.5 * L
        r = self.route[idx]
        k = np.minimum((s / DS_M).astype(np.int64), self.tab.nsamp[r] - 1)
        v0 = np.minimum(self.v0[idx], np.maximum(self.tab.vlim[r, k], 1.0))
        free = 1.0 - (v / v0) ** 4
        acc = IDM_ACC * free
        for g, dv in ((gap, v - lead_v), (limit - front, v)):
            star = IDM_S0 + v * IDM_T + v * dv / (2 * np.sqrt(IDM_ACC * IDM_DEC))
            a = IDM_ACC * (free - (np.maximum(star, 0) / np.maximum(g, 0.1)) ** 2)
            acc = np.minimum(acc, np.where(np.isfinite(g), a, np.inf))
        nv = np.clip(v + np.clip(acc, -8.0, IDM_ACC) * DT_S, 0.0, None)
        new_front = np.minimum(front + nv * DT_S, np.minimum(limit, lead_rear - 0.5))
        new_s = np.maximum(new_front - 0.5 * L, s)
        old_s = s.copy()
        self.s[idx] = new_s
        for _ in range(len(idx) + 1):
            bx, by, bl, bw = self._all_boxes(idx)
            pairs = box_overlaps(bx, by, bl, bw)
            moved = np.append(self.s[idx] != old_s, np.zeros(len(self.park_L), bool))
            pairs = pairs[moved[pairs[:, 0]] | moved[pairs[:, 1]]]
            if len(pairs) == 0:
                break
            # Revert the one driving into the other (behind it), or the only one that moved.
            a, b = pairs[:, 0], pairs[:, 1]
            d = bx[b] - bx[a]
            behind_a = (d[:, 0] * np.cos(by[a]) + d[:, 1] * np.sin(by[a])
                        >= -(d[:, 0] * np.cos(by[b]) + d[:, 1] * np.sin(by[b])))
            pick = np.where((behind_a & moved[a]) | ~moved[b], a, b)
            self.s[idx[pick]] = old_s[pick]
        self.v[idx] = (self.s[idx] - old_s) / DT_S
        done = idx[self.s[idx] + 0.5 * self.L[idx] >= self.length[self.route[idx]]]
        for i in done:
            self.release(int(i), everything=True)
            self.alive[i] = False
        self.time += DT_S

    def snapshot(self, frame: int, rows: list) -> None:
        idx = np.nonzero(self.alive)[0]
        xy, yaw = self.pose(idx)
        v = self.v[idx]
        st = np.stack([xy[:, 0], xy[:, 1], yaw, v * np.cos(yaw), v * np.sin(yaw)], axis=1)
        rows.append((np.full(len(idx), frame), self.agent[idx], st))
        if len(self.park_agents):
            z = np.zeros(len(self.park_agents))
            st = np.stack([self.park_xy[:, 0], self.park_xy[:, 1], self.park_yaw, z, z], axis=1)
            rows.append((np.full(len(z), frame), np.array(self.park_agents), st))
        self.snapshot_peds(frame, rows)


def simulate(layout: Layout, tables: RouteTables, seed: int, duration_s: float):
    """Run the traffic model; returns (agents, frame_ids (N,), agent_index (N,), state (N, 5)).

    ``agents`` lists (track_id, agent_type, length_m, width_m, is_pedestrian) per agent; rows
    cover frames 1..round(duration_s * 10) at 10 Hz after ``layout.burn_in_s`` of warm-up.
    """
    sim = _Sim(layout, tables, np.random.default_rng(seed))
    for _ in range(int(round(layout.burn_in_s / DT_S))):
        sim.step()
    rows: list = []
    for frame in range(1, int(round(duration_s / DT_S)) + 1):
        sim.step()
        sim.snapshot(frame, rows)
    frames = np.concatenate([r[0] for r in rows])
    agent = np.concatenate([r[1] for r in rows])
    state = np.concatenate([r[2] for r in rows])
    return sim.agents, frames, agent, state
