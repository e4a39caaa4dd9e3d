"""The optional CommonRoad extras: whether they are installed, and the one error that says how to
install them.

- ``[commonroad]``: commonroad-io (XML scenarios, solutions, MPRenderer) and
  commonroad-drivability-checker (the collision checker) -- ``cobev export commonroad``.
- ``[crime]``: commonroad-crime (criticality measures) with its dependencies. commonroad-crime
  needs commonroad-reach, which requires the GUI build ``opencv-python``; it clashes with this
  project's ``opencv-python-headless`` (both install ``cv2``), so the two are installed without
  dependencies: ``pip install -e ".[crime]" && pip install --no-deps commonroad-reach==2025.2.0
  commonroad-crime==0.4.5``.
"""

from __future__ import annotations

import importlib.util

#: What to run for each extra.
INSTALL = {
    "commonroad": 'pip install -e ".[commonroad]"',
    "crime": ('pip install -e ".[crime]" && pip install --no-deps commonroad-reach==2025.2.0 '
              "commonroad-crime==0.4.5"),
}
#: The top-level modules each extra must provide.
MODULES = {
    "commonroad": ("commonroad", "commonroad_dc"),
    "crime": ("commonroad", "commonroad_dc", "commonroad_crime", "commonroad_reach",
              "commonroad_clcs", "commonroad_route_planner"),
}


class MissingExtra(ValueError):
    """An optional extra is not installed (a ValueError, so the CLI prints it and exits 2)."""


def _found(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a broken or half-removed install counts as missing
        return False


def missing_modules(extra: str) -> list[str]:
    """The modules of ``extra`` that cannot be found (empty when it is installed)."""
    return [m for m in MODULES[extra] if not _found(m)]


def have(extra: str) -> bool:
    """Is the extra ``commonroad`` or ``crime`` installed?"""
    return not missing_modules(extra)


def require(extra: str, what: str) -> None:
    """Raise :class:`MissingExtra` naming ``what`` needs it and how to install it."""
    missing = missing_modules(extra)
    if missing:
        raise MissingExtra(f"{what} needs the optional [{extra}] extra (missing: "
                           f"{', '.join(missing)}); install it with: {INSTALL[extra]}")
