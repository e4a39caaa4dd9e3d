"""Scenarios leaving the project (issue 22): CommonRoad XML export
(:mod:`cobev.export.commonroad`, the map as lanelets in :mod:`cobev.export.lanelets`, which
windows in :mod:`cobev.export.windows`), the collision check that shows it faithful
(:mod:`cobev.export.agreement`) and commonroad-crime criticality measures for
``criticality.csv`` (:mod:`cobev.export.crime`).

Every CommonRoad package is an optional extra (:mod:`cobev.export.extras`); importing this
package or any of its modules needs none of them. The names below are loaded on first use
(``cobev.scenarios.mining`` imports :mod:`cobev.export.crime`, so nothing here imports the
scenario stages eagerly).
"""

from __future__ import annotations

import importlib

_NAMES = {
    "Window": "commonroad", "Built": "commonroad", "build": "commonroad",
    "export_window": "commonroad", "export_window_zip": "commonroad",
    "read_back": "commonroad", "read_solution": "commonroad", "window_stem": "commonroad",
    "Agreement": "agreement", "check_exported": "agreement",
    "WindowSpec": "windows", "read_scenario_list": "windows", "make_window": "windows",
    "CRIME_COLUMNS": "crime", "crime_columns": "crime", "window_measures": "crime",
    "MissingExtra": "extras", "have": "extras",
}

__all__ = sorted(_NAMES)


def __getattr__(name: str):
    if name in _NAMES:
        return getattr(importlib.import_module(f"cobev.export.{_NAMES[name]}"), name)
    raise AttributeError(f"module 'cobev.export' has no attribute {name!r}")
