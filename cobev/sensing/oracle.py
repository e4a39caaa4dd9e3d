"""Brute-force oracles for tests and benchmarks: obviously correct, not fast.

``cast_scan_bruteforce`` intersects every ray with every box edge (ray/segment intersection);
``raster_bruteforce`` classifies each cell centre by intersecting the segment from the sensor to
that centre with every occluder edge. Neither shares code with the fast paths except the
definitions (which boxes are occluders).
"""

from __future__ import annotations

import numpy as np

from cobev.classes import BevClass
from cobev.config import LidarConfig, SimConfig
from cobev.data.recording import AgentBoxes
from cobev.geometry import agent_from_world, box_corners, transform_points
from cobev.sensing.types import LidarScan


def occluders(boxes: AgentBoxes, sensor_xy: np.ndarray, exclude: int | None) -> AgentBoxes:
    """Boxes that block rays: all but ``exclude`` and those containing the sensor (boundary in),
    sorted by agent index."""
    d = np.asarray(sensor_xy, dtype=np.float64) - boxes.xy
    c, s = np.cos(boxes.yaw), np.sin(boxes.yaw)
    inside = (np.abs(c * d[:, 0] + s * d[:, 1]) <= 0.5 * boxes.length) & (
        np.abs(c * d[:, 1] - s * d[:, 0]) <= 0.5 * boxes.width
    )
    keep = ~inside if exclude is None else ~inside & (boxes.agent_index != exclude)
    sub = boxes.select(keep)
    return sub.select(np.argsort(sub.agent_index, kind="stable"))


def edges(boxes: AgentBoxes) -> tuple[np.ndarray, np.ndarray]:
    """(E, 2) segment starts and (E, 2) ends, E = 4 K, edge e belonging to box e // 4."""
    corners = box_corners(boxes.xy, boxes.yaw, boxes.length, boxes.width)  # Shape: (K, 4, 2)
    return corners.reshape(-1, 2), np.roll(corners, -1, axis=1).reshape(-1, 2)


def segment_params(origin: np.ndarray, direction: np.ndarray, a: np.ndarray, b: np.ndarray):
    """Intersections of lines ``origin + t * direction`` (N, 2) with segments a->b (E, 2).

    Returns:
        (N, E) t where the line crosses the closed segment, ``nan`` where it does not
        (parallel lines never cross).
    """
    e = b - a  # Shape: (E, 2)
    w = a[None, :, :] - origin[:, None, :]  # Shape: (N, E, 2)
    dx, dy = direction[:, None, 0], direction[:, None, 1]
    den = dx * e[None, :, 1] - dy * e[None, :, 0]  # cross(d, e), Shape: (N, E)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / den
        u = (w[..., 0] * dy - w[..., 1] * dx) / den
    ok = (den != 0) & (u >= 0.0) & (u <= 1.0)
    return np.where(ok, t, np.nan)


def cast_scan_bruteforce(
    boxes: AgentBoxes, sensor_pose: np.ndarray, lidar: LidarConfig, exclude: int | None = None
) -> LidarScan:
    """Every ray against every occluder edge; nearest crossing per ray, ties to the lower index."""
    pose = np.asarray(sensor_pose, dtype=np.float64).copy()
    n = lidar.num_rays
    angles = pose[2] + 2.0 * np.pi * np.arange(n) / n
    ranges = np.full(n, np.inf)
    hit = np.full(n, -1, dtype=np.int64)
    occ = occluders(boxes, pose[:2], exclude)
    if len(occ):
        d = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        a, b = edges(occ)
        t = segment_params(np.broadcast_to(pose[:2], (n, 2)), d, a, b)
        t = np.where(t >= 0.0, t, np.inf)  # Shape: (R, E), nan -> inf
        per_box = t.reshape(n, len(occ), 4).min(axis=2)  # Shape: (R, K)
        best = np.argmin(per_box, axis=1)  # first minimum = lowest agent index
        r = per_box[np.arange(n), best]
        ok = r <= lidar.range_m
        ranges[ok] = r[ok]
        hit[ok] = occ.agent_index[best[ok]]
    angles = (angles + np.pi) % (2.0 * np.pi) - np.pi
    return LidarScan(pose, angles, ranges, hit)


def raster_bruteforce(
    boxes: AgentBoxes,
    sensor_pose: np.ndarray,
    cfg: SimConfig,
    exclude: int | None,
    grid_pose: np.ndarray | None = None,
    ground_truth: bool = False,
) -> np.ndarray:
    """(H, W) uint8 classes by the per-cell definitions of docs/conventions.md.

    A cell is SHADOW when the segment from the sensor to its centre crosses an occluder edge
    strictly before the centre (``t < 1``); OCCUPIED when its centre is inside the box of an
    agent the brute-force scan hits (ground truth: of any occluder within range).
    """
    pose = np.asarray(sensor_pose, dtype=np.float64)
    gpose = pose if grid_pose is None else np.asarray(grid_pose, dtype=np.float64)
    rows, cols = cfg.grid.size
    world = transform_points(np.linalg.inv(agent_from_world(gpose)), cfg.grid.cell_centres_agent())
    world = world.reshape(-1, 2)  # Shape: (H*W, 2)
    rel = world - pose[:2]
    in_range = np.hypot(rel[:, 0], rel[:, 1]) <= cfg.lidar.range_m
    occ = occluders(boxes, pose[:2], exclude)
    out = np.where(in_range, np.uint8(BevClass.EMPTY), np.uint8(BevClass.OUT_OF_RANGE))
    if len(occ) == 0:
        return out.reshape(rows, cols)
    if ground_truth:
        d = pose[:2] - occ.xy  # sensor relative to each box centre
        c, s = np.cos(occ.yaw), np.sin(occ.yaw)
        gx = np.abs(c * d[:, 0] + s * d[:, 1]) - 0.5 * occ.length
        gy = np.abs(c * d[:, 1] - s * d[:, 0]) - 0.5 * occ.width
        near = np.hypot(np.maximum(gx, 0.0), np.maximum(gy, 0.0))  # point-box distance
        drawn = occ.select(near <= cfg.lidar.range_m)
    else:
        a, b = edges(occ)
        t = segment_params(np.broadcast_to(pose[:2], rel.shape), rel, a, b)  # Shape: (H*W, E)
        blocked = np.any((t > 0.0) & (t < 1.0), axis=1)
        out[blocked & in_range] = BevClass.SHADOW
        seen = cast_scan_bruteforce(boxes, pose, cfg.lidar, exclude).visible()
        drawn = occ.select(np.isin(occ.agent_index, seen))
    for i in range(len(drawn)):
        d = world - drawn.xy[i]
        c, s = np.cos(drawn.yaw[i]), np.sin(drawn.yaw[i])
        inside = (np.abs(c * d[:, 0] + s * d[:, 1]) <= 0.5 * drawn.length[i]) & (
            np.abs(c * d[:, 1] - s * d[:, 0]) <= 0.5 * drawn.width[i]
        )
        out[inside & in_range] = BevClass.OCCUPIED
    return out.reshape(rows, cols)
