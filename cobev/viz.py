"""Static figures (matplotlib, Agg) for command-line outputs: a scene seen by one agent."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cobev.classes import BevClass
from cobev.geometry import box_corners

#: RGB per BEV class, used by every raster picture.
CLASS_COLORS = {
    BevClass.EMPTY: (0.96, 0.96, 0.96),
    BevClass.OCCUPIED: (0.85, 0.15, 0.15),
    BevClass.SHADOW: (0.35, 0.35, 0.45),
    BevClass.OUT_OF_RANGE: (0.75, 0.82, 0.90),
}

#: Line style per lane-boundary type: (colour, width, dashes or None).
LANE_STYLES = {
    "curbstone": ("#333333", 1.6, None),
    "road_border": ("#333333", 1.6, None),
    "guard_rail": ("#555555", 1.6, None),
    "line_thick": ("#777777", 1.2, None),
    "line_thin": ("#999999", 0.8, None),
    "virtual": ("#cccccc", 0.5, (2, 3)),
    "stop_line": ("#aa4444", 1.2, None),
    "pedestrian_marking": ("#6688aa", 0.8, (1, 1)),
}


def class_image(classes: np.ndarray) -> np.ndarray:
    """(H, W, 3) float RGB picture of a (H, W) class raster."""
    lut = np.array([CLASS_COLORS[c] for c in BevClass])
    return lut[classes]


def draw_frame_png(
    path: Path, recording, roadmap, frame: int, agent: int, scan, observation,
    range_m: float | None = None, title: str = "",
) -> None:
    """Write a two-panel PNG: the scene with one agent's lidar rays and shadow, and its BEV raster.

    Args:
        path: output PNG.
        recording, roadmap: the scene.
        frame: frame id drawn.
        agent: agent index whose rays and raster are drawn.
        scan: that agent's ``LidarScan``.
        observation: that agent's ``BevObservation``.
        range_m: lidar range, the length drawn for rays that hit nothing.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch, Polygon
    from matplotlib.transforms import Affine2D

    fig, (ax, ax_bev) = plt.subplots(1, 2, figsize=(15, 7.5), gridspec_kw={"width_ratios": [1.15, 1]})
    # Lanes by type.
    for b in roadmap.boundaries:
        color, width, dashes = LANE_STYLES.get(b.type, ("#bbbbbb", 0.6, None))
        (line,) = ax.plot(b.points[:, 0], b.points[:, 1], color=color, lw=width, zorder=1)
        if dashes:
            line.set_dashes(dashes)
    # The focus agent's shadow mask, drawn in world coordinates: the raster's (col, row) pixel
    # coordinates mapped to world by world_from_cell (which takes (row, col)).
    world_from_cell = np.linalg.inv(observation.cell_from_world)  # not rigid: scale + flip
    swap = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    rows, cols = observation.classes.shape
    overlay = np.zeros((rows, cols, 4))
    overlay[observation.classes == BevClass.SHADOW] = (*CLASS_COLORS[BevClass.SHADOW], 0.45)
    ax.imshow(overlay, extent=(0, cols, rows, 0), interpolation="nearest", zorder=2,
              transform=Affine2D(world_from_cell @ swap) + ax.transData)
    # Rays: hits red up to the hit, misses faint up to the range.
    sx, sy = scan.sensor_pose[:2]
    hit = scan.hit_index >= 0
    max_range = float(np.nanmax(np.where(np.isfinite(scan.ranges_m), scan.ranges_m, np.nan), initial=0.0))
    reach = np.where(hit, scan.ranges_m, max(max_range, 1.0) if range_m is None else range_m)
    for mask, color, alpha in ((~hit, "#88aacc", 0.12), (hit, "#d62728", 0.5)):
        ang, r = scan.angles_rad[mask], reach[mask]
        ex, ey = sx + r * np.cos(ang), sy + r * np.sin(ang)
        ax.plot(np.stack([np.full_like(ex, sx), ex]), np.stack([np.full_like(ey, sy), ey]),
                color=color, lw=0.4, alpha=alpha, zorder=3)
    # Agents by role.
    boxes = recording.boxes_at(frame)
    corners = box_corners(boxes.xy, boxes.yaw, boxes.length, boxes.width)
    visible = set(observation.visible.tolist())
    for k, idx in enumerate(boxes.agent_index):
        if idx == agent:
            face, edge = "#1f77b4", "#0b3c5d"
        elif idx in visible:
            face, edge = "#ff9f43", "#8a4b00"
        else:
            face, edge = "#dddddd", "#777777"
        ax.add_patch(Polygon(corners[k], closed=True, fc=face, ec=edge, lw=0.8, zorder=4))
        if idx == agent or recording.num_agents < 80:
            ax.text(*boxes.xy[k], recording.track_ids[idx], fontsize=5, ha="center", va="center", zorder=5)
    ax.set_aspect("equal")
    half = 60.0
    ax.set_xlim(sx - half, sx + half)
    ax.set_ylim(sy - half, sy + half)
    ax.set_title(title or f"{recording.scene}/{recording.name} frame {frame}: agent {recording.track_ids[agent]}")
    ax.legend(
        handles=[
            Patch(fc="#1f77b4", label="sensing agent"),
            Patch(fc="#ff9f43", label="seen by it"),
            Patch(fc="#dddddd", ec="#777777", label="unseen"),
            Patch(fc=CLASS_COLORS[BevClass.SHADOW], alpha=0.5, label="its shadow"),
        ],
        loc="upper right", fontsize=8,
    )
    ax_bev.imshow(class_image(observation.classes), interpolation="nearest")
    ax_bev.set_title("BEV raster in the agent frame (x right, y up)")
    ax_bev.legend(handles=[Patch(fc=CLASS_COLORS[c], label=c.name) for c in BevClass], loc="upper right", fontsize=8)
    ax_bev.set_xticks([])
    ax_bev.set_yticks([])
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
