"""Outputs of CoBEV-Sim: one lidar scan and one BEV observation per agent and frame.

Conventions (frames, grid, classes) are in docs/conventions.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class LidarScan:
    """One 2D 360-degree scan.

    Attributes:
        sensor_pose: (3,) float64 world-frame (x, y, yaw) of the sensor (the agent's box centre).
        angles_rad: (R,) float64 world-frame angle of each ray, ``yaw + 2*pi*k/R`` wrapped to
            [-pi, pi).
        ranges_m: (R,) float64 distance to the first box surface along the ray, metres; ``inf``
            where nothing is hit within ``LidarConfig.range_m``.
        hit_index: (R,) int64 agent index (into the recording's agent tables) of the box hit
            first, -1 where nothing is hit.
    """

    sensor_pose: np.ndarray
    angles_rad: np.ndarray
    ranges_m: np.ndarray
    hit_index: np.ndarray

    def __post_init__(self) -> None:
        r = self.angles_rad.shape
        if self.sensor_pose.shape != (3,) or self.ranges_m.shape != r or self.hit_index.shape != r:
            raise ValueError("LidarScan: sensor_pose must be (3,), angles/ranges/hit_index (R,)")

    @property
    def num_rays(self) -> int:
        return int(self.angles_rad.shape[0])

    def visible(self) -> np.ndarray:
        """(K,) int64 sorted agent indices hit by at least one ray."""
        return np.unique(self.hit_index[self.hit_index >= 0])

    def endpoints(self, max_range_m: float) -> np.ndarray:
        """(R, 2) world-frame ray end points: the hit point, or the point at ``max_range_m``."""
        r = np.where(np.isfinite(self.ranges_m), self.ranges_m, max_range_m)
        d = np.stack([np.cos(self.angles_rad), np.sin(self.angles_rad)], axis=-1)
        return self.sensor_pose[:2] + r[:, None] * d


@dataclass(frozen=True, eq=False)
class BevObservation:
    """One BEV raster of the four classes of ``cobev.classes.BevClass``.

    Attributes:
        classes: (H, W) uint8 BevClass per cell; row/column convention in docs/conventions.md.
        sensor_pose: (3,) float64 world-frame pose of the sensor that observed.
        grid_pose: (3,) float64 world-frame pose the grid is centred on and aligned with (equal
            to ``sensor_pose`` unless the observation was rasterised into another agent frame).
        cell_from_world: (3, 3) float64 affine taking world (x, y, 1) to continuous
            (row, col, 1): ``GridConfig.cell_from_agent() @ agent_from_world(grid_pose)``.
        visible: (K,) int64 sorted agent indices drawn as OCCUPIED's source: agents hit by at
            least one ray (ground truth: every box within range).
    """

    classes: np.ndarray
    sensor_pose: np.ndarray
    grid_pose: np.ndarray
    cell_from_world: np.ndarray
    visible: np.ndarray

    def __post_init__(self) -> None:
        if self.classes.ndim != 2 or self.classes.dtype != np.uint8:
            raise ValueError("BevObservation.classes must be (H, W) uint8")
        if self.sensor_pose.shape != (3,) or self.grid_pose.shape != (3,):
            raise ValueError("BevObservation poses must be (3,)")
        if self.cell_from_world.shape != (3, 3) or self.visible.ndim != 1:
            raise ValueError("BevObservation.cell_from_world must be (3, 3), visible (K,)")
