"""Frozen configuration of the simulator: lidar and BEV grid. Defaults and reasons in
docs/conventions.md."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LidarConfig:
    """A 2D 360-degree lidar mounted at the box centre.

    Attributes:
        range_m: maximum range; a ray that hits nothing reports ``inf``.
        num_rays: rays evenly spaced over 360 degrees, the first along the agent's heading.
        shadow_bins: angular bins of the fine depth buffer used to classify SHADOW cells.
    """

    range_m: float = 40.0
    num_rays: int = 720
    shadow_bins: int = 4096

    def __post_init__(self) -> None:
        if not self.range_m > 0:
            raise ValueError(f"LidarConfig.range_m must be > 0, got {self.range_m}")
        if self.num_rays < 1 or self.shadow_bins < 1:
            raise ValueError("LidarConfig.num_rays and shadow_bins must be >= 1")


@dataclass(frozen=True)
class GridConfig:
    """An agent-centred BEV grid; see docs/conventions.md for the row/column convention.

    Attributes:
        size: (rows, cols) of the raster.
        resolution_m: edge length of one square cell.
    """

    size: tuple[int, int] = (160, 160)
    resolution_m: float = 0.5

    def __post_init__(self) -> None:
        if self.size[0] < 1 or self.size[1] < 1 or not self.resolution_m > 0:
            raise ValueError(f"bad GridConfig {self}")

    @property
    def half_extent_m(self) -> tuple[float, float]:
        """(half height along agent y, half width along agent x) in metres."""
        return (0.5 * self.size[0] * self.resolution_m, 0.5 * self.size[1] * self.resolution_m)

    def cell_from_agent(self) -> np.ndarray:
        """3x3 affine taking agent-frame (x, y, 1) to continuous (row, col, 1).

        Columns grow with +x (forward), rows grow with -y (so the raster drawn as an image shows
        the agent frame with x to the right and y up). Cell (r, c) covers [r, r+1) x [c, c+1);
        its centre is (r + 0.5, c + 0.5); the agent origin lies at (rows/2, cols/2).
        """
        inv = 1.0 / self.resolution_m
        return np.array(
            [[0.0, -inv, 0.5 * self.size[0]], [inv, 0.0, 0.5 * self.size[1]], [0.0, 0.0, 1.0]]
        )

    def cell_centres_agent(self) -> np.ndarray:
        """(rows, cols, 2) agent-frame (x, y) of every cell centre."""
        rows, cols = self.size
        r = np.arange(rows) + 0.5
        c = np.arange(cols) + 0.5
        x = (c - 0.5 * cols) * self.resolution_m
        y = (0.5 * rows - r) * self.resolution_m
        return np.stack(np.broadcast_arrays(x[None, :], y[:, None]), axis=-1)


@dataclass(frozen=True)
class SimConfig:
    """Everything the sensor simulation needs.

    Attributes:
        lidar: the lidar model.
        grid: the BEV raster.
        pedestrian_size_m: square footprint given to pedestrians/bicycles (they carry no size).
    """

    lidar: LidarConfig = LidarConfig()
    grid: GridConfig = GridConfig()
    pedestrian_size_m: float = 1.0
