"""CoBEV-Sim: 2D lidar scans and four-class BEV rasters of recorded agents (paper section III).

Public API (contract in docs/architecture.md, conventions in docs/conventions.md).
"""

from cobev.sensing.lidar import cast_scan, visible_agents
from cobev.sensing.observe import future_observations, observation_sequence, observe
from cobev.sensing.oracle import cast_scan_bruteforce, raster_bruteforce
from cobev.sensing.raster import observe_boxes
from cobev.sensing.types import BevObservation, LidarScan
from cobev.sensing.views import (
    forecast_inputs,
    never_seen,
    scene_key,
    scene_observation,
    seen_future,
    seen_in_window,
)
from cobev.sensing.visibility import seen_during, visibility

__all__ = [
    "BevObservation",
    "LidarScan",
    "cast_scan",
    "cast_scan_bruteforce",
    "forecast_inputs",
    "future_observations",
    "never_seen",
    "observation_sequence",
    "observe",
    "observe_boxes",
    "raster_bruteforce",
    "scene_key",
    "scene_observation",
    "seen_during",
    "seen_future",
    "seen_in_window",
    "visibility",
    "visible_agents",
]
