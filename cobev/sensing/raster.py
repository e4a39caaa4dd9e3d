"""The BEV raster of CoBEV-Sim: one lidar scan turned into the four classes of Eq. (2).

Rules (docs/conventions.md), all on cell centres:

- OUT_OF_RANGE: farther than ``LidarConfig.range_m`` from the sensor.
- OCCUPIED: in range and inside the box of an agent hit by at least one lidar ray (exact
  centre-in-box test on the cells of each box's bounding rectangle, vectorised over boxes).
- SHADOW: in range, not OCCUPIED, and farther from the sensor than the first box surface in its
  direction. The first surface is a fine angular depth buffer of ``LidarConfig.shadow_bins``
  bins holding the exact ray/box distance at each bin centre (same interval machinery as the
  lidar); a cell compares its range with the depth of the bin its angle falls in. Every
  occluder counts, also one that no lidar ray happens to hit (its cells are then SHADOW).
  Cells within half a bin of a silhouette edge may differ from the exact per-cell answer.
- EMPTY: the rest in range. The sensor's own box and a box containing the sensor are not
  occluders and are not drawn: their cells fall as they fall (EMPTY).
- Planner bodies (``body``): boxes that block rays and cast shadow like any other, but whose own
  in-range cells are EMPTY, not OCCUPIED. A supporter scoring the ego's candidates observes
  with ``body=(ego,)``: the ego is a physical object that hides what lies behind it, but its own
  cells are no obstacle to its own candidates (DESIGN.md section 4).
- Ground truth (``ego*``): every box within range is OCCUPIED (centre inside, cell in range);
  no SHADOW.

Per-cell ranges and bins depend only on the grid and the sensor's pose in the grid frame, so
they are cached; for the usual case (sensor at the grid origin) they are constant.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from cobev.classes import BevClass
from cobev.config import GridConfig, SimConfig
from cobev.data.recording import AgentBoxes
from cobev.geometry import agent_from_world, transform_poses
from cobev.sensing.lidar import TWO_PI, Pairs, ray_ranges, scan_from_hits, single_sensor_pairs
from cobev.sensing.types import BevObservation, LidarScan


class CellGeometry(NamedTuple):
    """Per-cell geometry of a grid seen from a sensor (read-only arrays).

    Attributes:
        range_m: (H, W) float64 distance of each cell centre from the sensor; -1 where out of
            range (so it never compares as shadowed).
        bin: (H, W) int64 depth-buffer bin of each cell centre's angle about the sensor heading.
        base: (H, W) uint8 EMPTY in range, OUT_OF_RANGE beyond.
    """

    range_m: np.ndarray
    bin: np.ndarray
    base: np.ndarray


@lru_cache(maxsize=32)
def _cell_geometry(
    grid: GridConfig, dx: float, dy: float, dyaw: float, bins: int, range_m: float
) -> CellGeometry:
    centres = grid.cell_centres_agent()  # Shape: (H, W, 2) grid-frame metres
    c, s = np.cos(dyaw), np.sin(dyaw)
    qx, qy = centres[..., 0] - dx, centres[..., 1] - dy
    sx, sy = c * qx + s * qy, c * qy - s * qx  # Shape: (H, W) sensor frame
    rng = np.hypot(sx, sy)
    ang = np.arctan2(sy, sx) % TWO_PI
    b = np.minimum((ang * (bins / TWO_PI)).astype(np.int64), bins - 1)
    out = rng > range_m
    base = np.where(out, np.uint8(BevClass.OUT_OF_RANGE), np.uint8(BevClass.EMPTY))
    rng = np.where(out, -1.0, rng)
    for arr in (rng, b, base):
        arr.flags.writeable = False
    return CellGeometry(rng, b, base)


def cell_geometry(grid: GridConfig, sensor_in_grid: np.ndarray, bins: int, range_m: float):
    """Cached CellGeometry for a sensor at ``sensor_in_grid`` = (x, y, yaw) in the grid frame."""
    key = tuple(round(float(v), 9) + 0.0 for v in sensor_in_grid)
    return _cell_geometry(grid, key[0], key[1], key[2], int(bins), float(range_m))


def depth_buffer(pairs: Pairs, bins: int, range_m: float) -> np.ndarray:
    """(bins,) float64 first-surface distance at each bin centre ``(b + 0.5) * 2*pi/bins``
    about the sensor heading; ``inf`` where nothing is within ``range_m``."""
    _, k, r = ray_ranges(pairs, bins, 0.5, range_m)
    depth = np.full(bins, np.inf)
    np.minimum.at(depth, k, r)
    return depth


def rasterise_boxes(
    classes: np.ndarray,
    grid: GridConfig,
    box_pose: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    grid_pose: np.ndarray,
    value: int = BevClass.OCCUPIED,
    grid_from_world: np.ndarray | None = None,
) -> None:
    """Set ``value`` (OCCUPIED), in place, on in-range cells whose centre lies inside a box.

    Exact centre-in-box test (boundary counts as inside) on the cells of each box's bounding
    rectangle, expanded box -> rows -> cells with ``np.repeat`` (no loop over boxes).

    Args:
        classes: (H, W) uint8 raster with OUT_OF_RANGE already set (those cells stay).
        grid: the grid; box_pose: (K, 3) world poses; length, width: (K,) metres.
        grid_pose: (3,) world pose the grid is centred on.
        grid_from_world: ``agent_from_world(grid_pose)`` when the caller has it already.
    """
    if len(box_pose) == 0:
        return
    rows, cols = grid.size
    res = grid.resolution_m
    if grid_from_world is None:
        grid_from_world = agent_from_world(grid_pose)
    local = transform_poses(grid_from_world, box_pose)  # Shape: (K, 3) grid frame
    c, s = np.cos(local[:, 2]), np.sin(local[:, 2])
    hl, hw = 0.5 * length, 0.5 * width
    ex = np.abs(c) * hl + np.abs(s) * hw  # half extents of the bounding rectangle, grid axes
    ey = np.abs(s) * hl + np.abs(c) * hw
    # Cells whose centre index i (continuous i + 0.5) falls inside [lo, hi]: ceil(lo - .5)..
    col_lo = (local[:, 0] - ex) / res + 0.5 * cols
    col_hi = (local[:, 0] + ex) / res + 0.5 * cols
    row_lo = 0.5 * rows - (local[:, 1] + ey) / res
    row_hi = 0.5 * rows - (local[:, 1] - ey) / res
    # Clipped to the grid by minimum/maximum: np.clip's values at several times less overhead
    # on these few-element arrays.
    c0 = np.minimum(np.maximum(np.ceil(col_lo - 0.5), 0), cols).astype(np.int64)  # Shape: (K,)
    c1 = np.minimum(np.maximum(np.floor(col_hi - 0.5) + 1, 0), cols).astype(np.int64)
    r0 = np.minimum(np.maximum(np.ceil(row_lo - 0.5), 0), rows).astype(np.int64)
    r1 = np.minimum(np.maximum(np.floor(row_hi - 0.5) + 1, 0), rows).astype(np.int64)
    nr, nc = np.maximum(r1 - r0, 0), np.maximum(c1 - c0, 0)
    # Level 1: one entry per (box, row).
    br = np.repeat(np.arange(len(nr)), nr)  # Shape: (KR,)
    rr = np.arange(int(nr.sum())) - np.repeat(np.cumsum(nr) - nr - r0, nr)
    y = (0.5 * rows - rr - 0.5) * res - local[br, 1]  # row centre relative to the box
    x = (c0[br] + 0.5 - 0.5 * cols) * res - local[br, 0]  # first cell centre of the row
    cb, sb = c[br], s[br]
    u0, v0 = cb * x + sb * y, cb * y - sb * x  # box-frame coordinates of the first cell
    ncr = nc[br]
    flat0 = rr * cols + c0[br]
    # Level 2: one entry per candidate cell.
    j = np.arange(int(ncr.sum())) - np.repeat(np.cumsum(ncr) - ncr, ncr)  # Shape: (N,)
    u = np.repeat(u0, ncr) + np.repeat(cb * res, ncr) * j
    v = np.repeat(v0, ncr) - np.repeat(sb * res, ncr) * j
    inside = (np.abs(u) <= np.repeat(hl[br], ncr)) & (np.abs(v) <= np.repeat(hw[br], ncr))
    flat = (np.repeat(flat0, ncr) + j)[inside]
    out = classes.reshape(-1)
    out[flat[out[flat] != BevClass.OUT_OF_RANGE]] = value


def _in_range_agents(pairs: Pairs, range_m: float) -> np.ndarray:
    """Agents of ``pairs`` whose box comes within ``range_m`` of the sensor (point-box distance)."""
    ex = np.maximum(np.abs(pairs.px) - pairs.hl, 0.0)
    ey = np.maximum(np.abs(pairs.py) - pairs.hw, 0.0)
    return np.unique(pairs.agent[ex * ex + ey * ey <= range_m * range_m])


def _member(agents: np.ndarray, chosen: np.ndarray) -> np.ndarray:
    """``np.isin(agents, chosen)`` for small non-negative agent indices, by a lookup table
    (np.isin's sort costs more than the whole lookup on a frame's few boxes)."""
    chosen = np.asarray(chosen, dtype=np.int64)
    if not len(agents) or not len(chosen):
        return np.zeros(len(agents), dtype=bool)
    if int(agents.min()) < 0:
        return np.isin(agents, chosen)
    hit = np.zeros(max(int(agents.max()), int(chosen.max())) + 1, dtype=bool)
    hit[chosen[chosen >= 0]] = True
    return hit[agents]


def observe_boxes(
    boxes: AgentBoxes,
    sensor_pose: np.ndarray,
    cfg: SimConfig,
    exclude: int | None,
    grid_pose: np.ndarray | None = None,
    ground_truth: bool = False,
    body: tuple[int, ...] = (),
    draw_all: bool = False,
) -> tuple[LidarScan, BevObservation]:
    """Scan and rasterise one observation.

    Args:
        boxes: world-frame agent boxes at one frame.
        sensor_pose: (3,) world-frame sensor pose.
        cfg: lidar and grid.
        exclude: agent index of the sensor's own box (never an occluder, never drawn), or None.
        grid_pose: (3,) world pose the grid is centred on; default ``sensor_pose``.
        ground_truth: every box within range OCCUPIED, no SHADOW (the scan is still cast).
        body: agent indices of planner bodies (module docstring): occluders whose own cells
            are EMPTY.
        draw_all: every box within range is OCCUPIED, hit by a ray or not, while SHADOW is
            still cast (the occupancy of known agents seen through the sensor's visibility:
            the truth forecaster's target).

    Returns:
        (LidarScan, BevObservation) with classes of shape ``cfg.grid.size``.
    """
    lidar, grid = cfg.lidar, cfg.grid
    sensor_pose = np.asarray(sensor_pose, dtype=np.float64).copy()
    grid_pose = sensor_pose.copy() if grid_pose is None else np.asarray(grid_pose, float).copy()
    grid_from_world = agent_from_world(grid_pose)
    if np.array_equal(grid_pose, sensor_pose):
        sensor_in_grid = np.zeros(3)
    else:
        sensor_in_grid = transform_poses(grid_from_world, sensor_pose)
    geom = cell_geometry(grid, sensor_in_grid, lidar.shadow_bins, lidar.range_m)

    pairs = single_sensor_pairs(boxes, sensor_pose, exclude, lidar.range_m)
    p, k, r = ray_ranges(pairs, lidar.num_rays, 0.0, lidar.range_m)
    scan = scan_from_hits(sensor_pose, lidar.num_rays, k, r, pairs.agent[p])
    if ground_truth:
        visible = _in_range_agents(pairs, lidar.range_m)
        classes = geom.base.copy()
    else:
        visible = scan.visible()
        depth = depth_buffer(pairs, lidar.shadow_bins, lidar.range_m)
        shadow = geom.range_m > depth[geom.bin]  # Shape: (H, W)
        classes = np.where(shadow, np.uint8(BevClass.SHADOW), geom.base)
    if draw_all and not ground_truth:
        drawn = _member(boxes.agent_index, _in_range_agents(pairs, lidar.range_m))
    else:
        drawn = _member(boxes.agent_index, visible)
    blank = _member(boxes.agent_index, np.asarray(body, dtype=np.int64)) if len(body) else None
    if blank is not None:
        drawn &= ~blank
    poses = boxes.poses()
    rasterise_boxes(classes, grid, poses[drawn], boxes.length[drawn], boxes.width[drawn],
                    grid_pose, grid_from_world=grid_from_world)
    if blank is not None and blank.any():
        rasterise_boxes(classes, grid, poses[blank], boxes.length[blank], boxes.width[blank],
                        grid_pose, value=BevClass.EMPTY, grid_from_world=grid_from_world)
    obs = BevObservation(
        classes, sensor_pose, grid_pose, grid.cell_from_agent() @ grid_from_world, visible
    )
    return scan, obs
