"""Exact 2D lidar casting against oriented boxes, vectorised over (sensor, box, ray) triples.

The fast path never tests a ray against a box it cannot reach: for each (sensor, box) pair it
computes the box's angular interval as seen from the sensor (its silhouette, unwrapped so that
the +-pi seam needs no special case), enumerates only the ray indices inside that interval
(padded by one ray each side against rounding), and slab-tests those rays in the box frame.
Everything is flattened with ``np.repeat``: there is no Python loop over boxes or sensors.

The same machinery casts any evenly spaced ray set ``angle_k = (k + offset) * 2*pi / n``
relative to the sensor heading: the lidar (``offset = 0``) and the fine shadow depth buffer
(``offset = 0.5``, bin centres) of ``cobev.sensing.raster``.

Conventions: docs/conventions.md (ray k points at world angle ``yaw + 2*pi*k/num_rays``; the
sensor's own box and any box containing the sensor are not occluders).
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from cobev.config import LidarConfig
from cobev.data.recording import AgentBoxes
from cobev.sensing.types import LidarScan

TWO_PI = 2.0 * np.pi
_NO_AGENT = np.iinfo(np.int64).max


class Pairs(NamedTuple):
    """(sensor, box) pairs that can be hit, in the box frame. All fields have shape (P,).

    Attributes:
        query: int64 which scan (sensor) the pair belongs to.
        agent: int64 agent index of the box.
        px, py: float64 sensor position in the box frame, metres.
        hl, hw: float64 half length / half width of the box, metres.
        cos_rel, sin_rel: float64 cos/sin of the sensor yaw minus the box yaw.
        ax0, ax1, ay0, ay1: float64 ``-hl - px``, ``hl - px``, ``-hw - py``, ``hw - py``: the
            slab planes relative to the sensor, box frame (a ray's slab times are these / u).
        lo, hi: float64 silhouette interval, radians relative to the sensor heading, unwrapped
            (``lo <= hi < lo + pi``; values may lie outside [-pi, pi)).
    """

    query: np.ndarray
    agent: np.ndarray
    px: np.ndarray
    py: np.ndarray
    hl: np.ndarray
    hw: np.ndarray
    cos_rel: np.ndarray
    sin_rel: np.ndarray
    ax0: np.ndarray
    ax1: np.ndarray
    ay0: np.ndarray
    ay1: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


# Shape: (4, 2) corner signs (along, across).
_CORNER_SIGNS = np.array([[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]])


def make_pairs(
    query: np.ndarray,
    agent: np.ndarray,
    sensor: np.ndarray,
    box_xy: np.ndarray,
    box_yaw: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    range_m: float,
) -> Pairs:
    """Keep the (sensor, box) pairs a ray could hit and compute their silhouettes.

    Args:
        query: (P,) scan id of each pair; agent: (P,) agent index of the box.
        sensor: (P, 3) world-frame sensor pose of each pair.
        box_xy: (P, 2), box_yaw: (P,), length: (P,), width: (P,) the boxes (world frame, m).
        range_m: boxes whose centre is farther than ``range_m`` + half-diagonal are dropped.

    Returns:
        The pairs with the sensor outside the box (boundary counts as inside) and in reach.
    """
    hl, hw = 0.5 * length, 0.5 * width
    dx, dy = sensor[:, 0] - box_xy[:, 0], sensor[:, 1] - box_xy[:, 1]
    c, s = np.cos(box_yaw), np.sin(box_yaw)
    px, py = c * dx + s * dy, c * dy - s * dx
    reach = range_m + np.sqrt(hl * hl + hw * hw)
    keep = ((np.abs(px) > hl) | (np.abs(py) > hw)) & (dx * dx + dy * dy <= reach * reach)
    px, py, hl, hw = px[keep], py[keep], hl[keep], hw[keep]
    rel_yaw = sensor[keep, 2] - box_yaw[keep]
    # Silhouette: corner angles relative to the direction of the centre, all in the box frame.
    centre = np.arctan2(-py, -px)  # Shape: (P,)
    cx = _CORNER_SIGNS[:, 0] * hl[:, None] - px[:, None]  # Shape: (P, 4)
    cy = _CORNER_SIGNS[:, 1] * hw[:, None] - py[:, None]
    delta = np.arctan2(cy, cx) - centre[:, None]
    delta = (delta + np.pi) % TWO_PI - np.pi  # Shape: (P, 4), each in [-pi, pi)
    base = centre - rel_yaw  # centre direction relative to the sensor heading
    return Pairs(
        query[keep],
        agent[keep],
        px,
        py,
        hl,
        hw,
        np.cos(rel_yaw),
        np.sin(rel_yaw),
        -hl - px,
        hl - px,
        -hw - py,
        hw - py,
        base + delta.min(axis=1),
        base + delta.max(axis=1),
    )


@lru_cache(maxsize=16)
def _ray_table(num: int, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """(2 num,) cos and sin of ray angles ``(k + offset) * 2*pi/num`` for k in [0, 2 num)."""
    a = (np.arange(2 * num) % num + offset) * (TWO_PI / num)
    cos, sin = np.cos(a), np.sin(a)
    cos.flags.writeable = sin.flags.writeable = False
    return cos, sin


def ray_ranges(pairs: Pairs, num: int, offset: float, range_m: float):
    """Slab-test the rays of the set ``(k + offset) * 2*pi/num`` inside each pair's silhouette.

    Returns:
        pair: (M,) int64 index into ``pairs`` of each tested (pair, ray).
        ray: (M,) int64 ray index in [0, num).
        range_m: (M,) float64 distance from the sensor to the box entry point; ``inf`` where
            the ray misses the box or enters it beyond ``range_m``.
    """
    step = TWO_PI / num
    # floor/ceil: every ray inside the silhouette, plus at most one outside each end, so an
    # arctan2 rounding error can never drop a ray (the slab test decides).
    k_lo = np.floor(pairs.lo / step - offset).astype(np.int64)
    counts = np.ceil(pairs.hi / step - offset).astype(np.int64) - k_lo + 1  # Shape: (P,)
    np.minimum(counts, num, out=counts)  # a coarse ray set: each ray at most once per pair
    k_lo %= num
    total = int(counts.sum())
    pair = np.repeat(np.arange(len(counts)), counts)  # Shape: (M,)
    starts = np.cumsum(counts) - counts
    k = np.arange(total) - np.repeat(starts - k_lo, counts)  # Shape: (M,) in [0, 2 num)
    cos_k, sin_k = _ray_table(num, float(offset))
    ck, sk = cos_k[k], sin_k[k]
    cr, sr = pairs.cos_rel[pair], pairs.sin_rel[pair]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ix = 1.0 / (ck * cr - sk * sr)  # ray direction in the box frame, inverted
        iy = 1.0 / (sk * cr + ck * sr)
        t1, t2 = pairs.ax0[pair] * ix, pairs.ax1[pair] * ix
        t3, t4 = pairs.ay0[pair] * iy, pairs.ay1[pair] * iy
        # fmin/fmax ignore the NaN of a ray parallel to a slab with the sensor on its line.
        tmin = np.fmax(np.fmin(t1, t2), np.fmin(t3, t4))
        tmax = np.fmin(np.fmax(t1, t2), np.fmax(t3, t4))
    miss = ~(tmin <= tmax) | (tmin < 0.0) | (tmin > range_m)  # NaN (degenerate box) = miss
    tmin[miss] = np.inf
    k[k >= num] -= num
    return pair, k, tmin


def nearest_per_ray(size: int, key: np.ndarray, rng: np.ndarray, agent: np.ndarray):
    """Nearest hit per ray key; ties go to the lower agent index (``np.minimum.at``, so the
    result never depends on the order of the pairs).

    Args:
        size: number of keys; key: (M,) int64 in [0, size); rng: (M,) (``inf`` = miss);
        agent: (M,) int64.

    Returns:
        best_range: (size,) float64, ``inf`` where no hit; best_agent: (size,) int64, -1 there.
    """
    best = np.full(size, np.inf)
    np.minimum.at(best, key, rng)
    win = (rng == best[key]) & (rng < np.inf)
    best_agent = np.full(size, _NO_AGENT, dtype=np.int64)
    np.minimum.at(best_agent, key[win], agent[win])
    best_agent[best_agent == _NO_AGENT] = -1
    return best, best_agent


def single_sensor_pairs(
    boxes: AgentBoxes, sensor_pose: np.ndarray, exclude: int | None, range_m: float
) -> Pairs:
    """The pairs of one sensor against ``boxes`` minus the ``exclude`` agent."""
    sel = np.ones(len(boxes), dtype=bool) if exclude is None else boxes.agent_index != exclude
    n = int(sel.sum())
    sensor = np.broadcast_to(np.asarray(sensor_pose, dtype=np.float64), (n, 3))
    return make_pairs(
        np.zeros(n, dtype=np.int64),
        boxes.agent_index[sel].astype(np.int64),
        sensor,
        boxes.xy[sel],
        boxes.yaw[sel],
        boxes.length[sel],
        boxes.width[sel],
        range_m,
    )


@lru_cache(maxsize=16)
def _ray_offsets(num: int) -> np.ndarray:
    out = TWO_PI * np.arange(num) / num
    out.flags.writeable = False
    return out


def scan_from_hits(
    sensor_pose: np.ndarray, num_rays: int, ray: np.ndarray, rng: np.ndarray, agent: np.ndarray
) -> LidarScan:
    """Assemble a LidarScan from (M,) tested (ray, range, agent) triples (``inf`` = miss)."""
    pose = np.array(sensor_pose, dtype=np.float64)
    ranges, hit_index = nearest_per_ray(num_rays, ray, rng, agent)
    angles = (pose[2] + np.pi + _ray_offsets(num_rays)) % TWO_PI - np.pi
    return LidarScan(pose, angles, ranges, hit_index)


def cast_scan(
    boxes: AgentBoxes, sensor_pose: np.ndarray, lidar: LidarConfig, exclude: int | None = None
) -> LidarScan:
    """Cast one lidar scan (fast exact path).

    Args:
        boxes: the agent boxes at one frame (world frame).
        sensor_pose: (3,) world-frame (x, y, yaw) of the sensor.
        lidar: ray count and range.
        exclude: agent index of the sensor's own box (not an occluder), or None.

    Returns:
        LidarScan with ``num_rays`` rays; range ``inf`` / hit -1 where nothing is within range.
    """
    pairs = single_sensor_pairs(boxes, sensor_pose, exclude, lidar.range_m)
    p, k, r = ray_ranges(pairs, lidar.num_rays, 0.0, lidar.range_m)
    return scan_from_hits(sensor_pose, lidar.num_rays, k, r, pairs.agent[p])


def visible_agents(
    boxes: AgentBoxes, sensor_pose: np.ndarray, lidar: LidarConfig, exclude: int | None = None
) -> np.ndarray:
    """(K,) int64 sorted agent indices hit by at least one ray of the scan from ``sensor_pose``."""
    return cast_scan(boxes, sensor_pose, lidar, exclude).visible()
