"""CoBEV-Sim: 2D lidar scans and four-class BEV rasters of recorded agents (paper section III).

Public API (contract in docs/architecture.md, conventions in docs/conventions.md).
"""

from cobev.sensing.lidar import cast_scan, visible_agents
from cobev.sensing.observe import future_observations, observation_sequence, observe
from cobev.sensing.oracle import cast_scan_bruteforce, raster_bruteforce
from cobev.sensing.raster import observe_boxes
from cobev.sensing.types import BevObservation, LidarScan
from cobev.sensing.visibility import seen_during, visibility

__all__ = [
    "BevObservation",
    "LidarScan",
    "cast_scan",
    "cast_scan_bruteforce",
    "future_observations",
    "observation_sequence",
    "observe",
    "observe_boxes",
    "raster_bruteforce",
    "seen_during",
    "visibility",
    "visible_agents",
]
