"""Lane centrelines as a small graph, for placing and driving an adversarial occluder.

Every road-like lanelet (crosswalks and walkways excluded) contributes its centreline resampled
every ``spacing_m``; lanelet j follows lanelet i when i's last centreline point lies within
``join_m`` of j's first and their headings there differ by less than 60 degrees.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from cobev.data.roadmap import RoadMap

_SKIP = ("crosswalk", "walkway")


def resample_polyline(points: np.ndarray, spacing_m: float) -> np.ndarray:
    """(P, 2) points along ``points`` every ``spacing_m`` (both ends kept)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 1e-9:
        return points[:1].copy()
    t = np.linspace(0.0, s[-1], max(int(np.ceil(s[-1] / spacing_m)) + 1, 2))
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], axis=1)


def _heading(points: np.ndarray) -> np.ndarray:
    d = np.gradient(points, axis=0) if len(points) > 1 else np.array([[1.0, 0.0]])
    return np.arctan2(d[:, 1], d[:, 0])


@dataclass(frozen=True, eq=False)
class LaneNet:
    """Centrelines and their successor/predecessor links.

    Attributes:
        lines: per lane, (P, 2) world-frame centreline points, ``spacing_m`` apart.
        succ: per lane, the lanes that continue it.
        pred: per lane, the lanes it continues.
        sample_xy: (M, 2) every centreline point of every lane.
        sample_yaw: (M,) driving direction at each sample, radians.
        sample_lane: (M,) lane of each sample; sample_s: (M,) its arc length along the lane, m.
    """

    lines: tuple[np.ndarray, ...]
    succ: tuple[tuple[int, ...], ...]
    pred: tuple[tuple[int, ...], ...]
    sample_xy: np.ndarray
    sample_yaw: np.ndarray
    sample_lane: np.ndarray
    sample_s: np.ndarray


@lru_cache(maxsize=16)
def lane_net(roadmap: RoadMap, spacing_m: float = 1.0, join_m: float = 1.5) -> LaneNet:
    """The lane graph of a map (cached per map object)."""
    lines = [
        resample_polyline(ll.oriented().centerline, spacing_m)  # in the driving direction
        for ll in roadmap.lanelets
        if ll.subtype not in _SKIP
    ]
    lines = [ln for ln in lines if len(ln) >= 2]
    if not lines:
        raise ValueError(f"map {roadmap.name} has no road lanelets to drive an occluder on")
    heads = [_heading(ln) for ln in lines]
    starts = np.array([ln[0] for ln in lines])
    ends = np.array([ln[-1] for ln in lines])
    h0 = np.array([h[0] for h in heads])
    h1 = np.array([h[-1] for h in heads])
    close = np.linalg.norm(ends[:, None] - starts[None], axis=-1) < join_m  # Shape: (L, L)
    dh = np.abs((h0[None] - h1[:, None] + np.pi) % (2 * np.pi) - np.pi)
    link = close & (dh < np.pi / 3) & ~np.eye(len(lines), dtype=bool)
    succ = tuple(tuple(int(j) for j in np.flatnonzero(link[i])) for i in range(len(lines)))
    pred = tuple(tuple(int(i) for i in np.flatnonzero(link[:, j])) for j in range(len(lines)))
    return LaneNet(
        lines=tuple(lines),
        succ=succ,
        pred=pred,
        sample_xy=np.concatenate(lines),
        sample_yaw=np.concatenate(heads),
        sample_lane=np.concatenate([np.full(len(ln), i) for i, ln in enumerate(lines)]),
        sample_s=np.concatenate([np.arange(len(ln)) * spacing_m for ln in lines]),
    )


def _length(line: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum())


def lane_path(
    net: LaneNet, lane: int, s0: float, back_m: float, ahead_m: float, rng: np.random.Generator
) -> tuple[np.ndarray, float] | None:
    """A polyline through ``lane`` reaching ``back_m`` before and ``ahead_m`` after arc ``s0``.

    Predecessors and successors are chosen at random where the lane graph branches.

    Returns:
        (polyline (P, 2), arc length of the ``s0`` point along it), or None when the graph ends
        before the requested extent.
    """
    line = net.lines[lane]
    s_at = s0
    cur = lane
    ahead = _length(line) - s0
    for _ in range(50):
        if ahead >= ahead_m:
            break
        if not net.succ[cur]:
            return None
        cur = int(rng.choice(net.succ[cur]))
        nxt = net.lines[cur]
        line = np.concatenate([line, nxt[1:]])
        ahead += _length(nxt)
    else:
        return None
    cur = lane
    for _ in range(50):
        if s_at >= back_m:
            break
        if not net.pred[cur]:
            return None
        cur = int(rng.choice(net.pred[cur]))
        prv = net.lines[cur]
        line = np.concatenate([prv[:-1], line])
        s_at += _length(prv)
    else:
        return None
    return line, s_at


def along(line: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (S, 2) and headings (S,) at arc lengths ``s`` along a polyline."""
    seg = np.diff(line, axis=0)
    segl = np.linalg.norm(seg, axis=1)
    keep = segl > 1e-9
    pts = np.concatenate([line[:1], line[1:][keep]])
    seg, segl = seg[keep], segl[keep]
    cum = np.concatenate([[0.0], np.cumsum(segl)])
    xy = np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], axis=1)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    yaw = np.arctan2(seg[k, 1], seg[k, 0])
    return xy, yaw
