"""Data I/O: INTERACTION tracks and Lanelet2 maps in, :class:`Recording` and :class:`RoadMap` out.

See README.md beside this file for what goes in and what comes out.
"""

from cobev.data.errors import DataError, DataWarning
from cobev.data.interaction import (
    read_case_ids,
    read_tracks,
    read_v10_recording,
    read_v12_cases,
)
from cobev.data.osm import read_map
from cobev.data.recording import AgentBoxes, Recording
from cobev.data.roadmap import LaneBoundary, Lanelet, RoadMap
from cobev.data.root import DataRoot, check_map_covers, default_data_root
from cobev.data.writer import write_map, write_recording

__all__ = [
    "AgentBoxes",
    "DataError",
    "DataRoot",
    "DataWarning",
    "LaneBoundary",
    "Lanelet",
    "Recording",
    "RoadMap",
    "check_map_covers",
    "default_data_root",
    "read_case_ids",
    "read_map",
    "read_tracks",
    "read_v10_recording",
    "read_v12_cases",
    "write_map",
    "write_recording",
]
