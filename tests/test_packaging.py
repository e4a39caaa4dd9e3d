"""What the distribution installs: ``cobev`` and the dashboard as ``cobev_app`` (from the
``app/`` folder), never a generic top-level ``app``; and pyproject's package list names every
package folder (a new subpackage left out of it would silently be missing from the wheel)."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

ROOT = Path(__file__).resolve().parents[1]


def test_pyproject_lists_every_package_and_maps_app_to_cobev_app():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert cfg["package-dir"] == {"cobev_app": "app"}
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "cobev").rglob(
        "__init__.py")}
    # app/ is cobev_app: its subpackages (model, render, gui, testing) are cobev_app.<name>.
    found |= {".".join(("cobev_app", *p.parent.relative_to(ROOT / "app").parts))
              for p in (ROOT / "app").rglob("__init__.py")}
    assert set(cfg["packages"]) == found
    assert (ROOT / "app" / "__init__.py").is_file()


def test_the_installed_distribution_provides_cobev_app_not_app():
    top = importlib.metadata.distribution("cobev").read_text("top_level.txt").split()
    assert sorted(top) == ["cobev", "cobev_app"]
    spec = importlib.util.find_spec("cobev_app")
    assert spec is not None and Path(spec.origin).parent.name == "app"
    # Outside the checkout (no folder named app/ on the path) there is no module ``app``.
    code = "import importlib.util, sys; sys.exit(importlib.util.find_spec('app') is not None)"
    assert subprocess.run([sys.executable, "-c", code], cwd="/").returncode == 0
