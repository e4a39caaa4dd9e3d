"""Pedestrians for the synthetic traffic model (a mixin of ``traffic._Sim``).

A pedestrian walks its crossing path (``Crossing.ends``) at 1.1-1.6 m/s: to the curb, where it
waits until no vehicle is in, or within about 4 s of, any lane it will cross; then across
without stopping. Vehicles give way to a crossing pedestrian until it has passed their lane,
and at a zebra also to a waiting one when they can stop comfortably.
"""

from __future__ import annotations

import numpy as np

DT_S = 0.1
IDM_DEC = 2.0


class PedestrianMixin:
    """Pedestrian state lives in ``self.peds``: lists [agent, crossing, dir, t, speed, state]
    with state 0 walking to the curb, 1 waiting, 2 crossing, 3 done; ``t`` metres from
    ``Crossing.ends[0]``."""

    def _lane_clear(self, x: int, horizon_s: float) -> bool:
        """True when no vehicle is in, or within ``horizon_s`` of, any lane zone of crossing x."""
        idx = np.nonzero(self.alive)[0]
        for i in idx:
            z = self.tab.cross_zones[self.route[i]]
            for s0, s1, _cx, _t0, _t1 in z[z[:, 2] == x]:
                front, rear = self.s[i] + 0.5 * self.L[i], self.s[i] - 0.5 * self.L[i]
                if rear <= s1 + 0.5 and front >= s0 - 0.5:
                    return False
                if front < s0 and s0 - front < self.v[i] * horizon_s + 1.0:
                    return False
        return True

    def step_peds(self) -> None:
        lay, tab = self.lay, self.tab
        for x in range(len(lay.crossings)):
            if self.time >= self.next_ped[x]:
                self.next_ped[x] += self.rng.exponential(1.0 / lay.crossings[x].rate_per_s)
                d = 1 if self.rng.random() < 0.5 else -1
                a = self._new_agent("pedestrian/bicycle", 1.0, 1.0, True)
                p = [a, x, d, 0.0 if d > 0 else self.cross_len[x], self.rng.uniform(1.1, 1.6), 0]
                self.peds.append(p)
        for p in self.peds:
            _, x, d, t, speed, state = p
            r0, r1 = tab.crossing_road[x]
            curb = r0 - 0.4 if d > 0 else r1 + 0.4
            if state == 1 and self._lane_clear(x, 4.0):
                p[5] = state = 2
                self.crossing_peds[x].append(p)
            if state != 1:
                nt = t + d * speed * DT_S
                if state == 0 and (nt - curb) * d >= 0:
                    nt, p[5] = curb, 1
                p[3] = nt
        for p in self.peds:
            if p[3] < -1e-9 or p[3] > self.cross_len[p[1]] + 1e-9:
                p[5] = 3
        self.peds = [p for p in self.peds if p[5] != 3]
        self.waiting = np.zeros(len(lay.crossings), bool)
        for p in self.peds:
            self.waiting[p[1]] |= p[5] == 1
        self.crossing_peds = [[p for p in q if p[5] == 2] for q in self.crossing_peds]

    def crosswalk_limit(self, i: int) -> float:
        """Front limit (arclength) of vehicle i from pedestrians crossing ahead of it."""
        z = self.tab.cross_zones[self.route[i]]
        front = self.s[i] + 0.5 * self.L[i]
        for s0, _s1, x, t0, t1 in z:
            if s0 - 1.0 < front - 0.01 or s0 - front > 40.0:
                continue
            for p in self.crossing_peds[int(x)]:
                if (p[2] > 0 and p[3] < t1) or (p[2] < 0 and p[3] > t0):
                    return s0 - 1.0
            if self.lay.crossings[int(x)].zebra and self.waiting[int(x)] and (
                    s0 - 1.0 - front > self.v[i] ** 2 / (2 * IDM_DEC) + 1.0):
                return s0 - 1.0  # give way to a pedestrian waiting at a zebra
        return np.inf

    def snapshot_peds(self, frame: int, rows: list) -> None:
        """Append (frames, agents, (K, 5) state) of the pedestrians present to ``rows``."""
        if self.peds:
            a = np.array([p[0] for p in self.peds])
            x = np.array([p[1] for p in self.peds])
            d = np.array([p[2] for p in self.peds], float)
            t = np.array([p[3] for p in self.peds])
            moving = np.array([p[5] != 1 for p in self.peds])
            u = self.cross_u[x] * d[:, None]
            xy = self.cross_a[x] + self.cross_u[x] * t[:, None]
            vel = u * (np.array([p[4] for p in self.peds]) * moving)[:, None]
            st = np.stack([xy[:, 0], xy[:, 1], np.arctan2(u[:, 1], u[:, 0]), vel[:, 0], vel[:, 1]], 1)
            rows.append((np.full(len(a), frame), a, st))
