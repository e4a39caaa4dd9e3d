"""The four BEV classes of the paper (Eq. 2), used everywhere."""

from __future__ import annotations

from enum import IntEnum


class BevClass(IntEnum):
    """Per-cell class of a bird's-eye-view observation raster (paper Eq. 2).

    Attributes:
        EMPTY: in sensor range and traversed by a lidar ray before it hit anything.
        OCCUPIED: the footprint of an agent that at least one ray hit.
        SHADOW: in range but behind an obstacle as seen from the sensor (occluded).
        OUT_OF_RANGE: farther from the sensor than the lidar range.
    """

    EMPTY = 0
    OCCUPIED = 1
    SHADOW = 2
    OUT_OF_RANGE = 3


NUM_CLASSES = len(BevClass)
