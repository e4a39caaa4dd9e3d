"""The package layering (issue 21, "Clean layering"; cobev/forecast/README.md).

- Consumers of forecasts and rasters import without torch: ``cobev.planning`` reads only the
  numpy ``Forecast`` (``cobev.forecast.types``), and ``cobev.sensing``, ``cobev.scenarios``,
  ``cobev.data`` and the numpy parts of ``cobev.forecast`` (types, prior, cv) never load it.
- Inside ``cobev.forecast`` imports run one way: ``cv.py`` and ``model.py`` do not import each
  other (``model`` -> ``prior`` -> ``cv`` -> ``types``).
- No module of ``cobev`` reaches into another subpackage's private names (``_name``): what one
  stage needs from another is public there (the agent views the training set shares with the
  pipeline are ``cobev.sensing.forecast_inputs`` / ``seen_future``).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "cobev"

#: Modules that must import without torch.
TORCH_FREE = (
    "cobev.data",
    "cobev.sensing",
    "cobev.scenarios",
    "cobev.planning",
    "cobev.forecast.types",
    "cobev.forecast.prior",
    "cobev.forecast.cv",
)


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> list[tuple[str, Path, ast.Module]]:
    return [(_module_name(p), p, ast.parse(p.read_text(), filename=str(p)))
            for p in sorted(PACKAGE.rglob("*.py"))]


def _absolute(module: str, path: Path, node: ast.ImportFrom) -> str:
    """The absolute module name of a ``from ... import`` (relative ones resolved)."""
    if not node.level:
        return node.module or ""
    base = module.split(".")
    if path.name != "__init__.py":
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _type_checking(node: ast.AST) -> bool:
    test = node.test if isinstance(node, ast.If) else None
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _runtime_walk(tree: ast.AST):
    """``ast.walk`` that skips ``if TYPE_CHECKING:`` blocks (imports that never run)."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        if _type_checking(node):
            todo.extend(node.orelse)  # type: ignore[attr-defined]
        else:
            todo.extend(ast.iter_child_nodes(node))


def _imports(module: str, path: Path, tree: ast.Module) -> set[str]:
    """Every module a file imports when it runs, anywhere in it (function-level imports
    included, ``if TYPE_CHECKING:`` blocks not)."""
    out: set[str] = set()
    for node in _runtime_walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            src = _absolute(module, path, node)
            out.add(src)
            out.update(f"{src}.{a.name}" for a in node.names)
    return out


def _package(module: str) -> str:
    """``cobev.<subpackage>`` of a module (a top-level module is its own package)."""
    return ".".join(module.split(".")[:2])


def _is_module(name: str) -> bool:
    rel = Path(*name.split("."))
    return (PACKAGE.parent / rel).with_suffix(".py").is_file() or (PACKAGE.parent / rel).is_dir()


def private_crossings() -> list[str]:
    """``file: line: what`` for every private name one cobev subpackage takes from another:
    ``from cobev.x.m import _name``, and ``m._name`` on a module ``m`` of another subpackage
    bound by ``import cobev.x.m as m`` or ``from cobev.x import m``."""
    found = []
    for module, path, tree in _modules():
        here = _package(module)
        foreign: dict[str, str] = {}  # local name -> module of another subpackage
        for node in _runtime_walk(tree):
            if isinstance(node, ast.ImportFrom):
                src = _absolute(module, path, node)
                if not src.startswith("cobev") or _package(src) == here:
                    continue
                for a in node.names:
                    if a.name.startswith("_"):
                        found.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: "
                                     f"from {src} import {a.name}")
                    elif _is_module(f"{src}.{a.name}"):
                        foreign[a.asname or a.name] = f"{src}.{a.name}"
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("cobev.") and _package(a.name) != here and a.asname:
                        foreign[a.asname] = a.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                    and not node.attr.startswith("__") and isinstance(node.value, ast.Name)
                    and node.value.id in foreign):
                found.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: "
                             f"{foreign[node.value.id]}.{node.attr}")
    return found


def test_numpy_layers_import_without_torch():
    code = (
        "import importlib, sys\n"
        f"for name in {TORCH_FREE!r}:\n"
        "    importlib.import_module(name)\n"
        "    if 'torch' in sys.modules:\n"
        "        sys.exit(f'importing {name} loaded torch')\n"
        "from cobev.forecast import Forecast, cv_forecast, ground_truth_forecast, prior_masks\n"
        "assert 'torch' not in sys.modules, 'from cobev.forecast import Forecast loaded torch'\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr.strip().splitlines()[-1:] or res.stdout


def test_the_torch_names_of_cobev_forecast_still_import_from_the_package():
    import cobev.forecast as fc
    from cobev.forecast import io, model, prior, types

    assert fc.ForecastNet is model.ForecastNet and fc.forecast is model.forecast
    assert fc.load_forecaster is io.load_forecaster and fc.DEFAULT_WEIGHTS == io.DEFAULT_WEIGHTS
    # One definition each, re-exported where they were imported before.
    assert model.Forecast is types.Forecast is fc.Forecast
    assert model.semantic_masks is types.semantic_masks
    assert model.ground_truth_forecast is types.ground_truth_forecast
    assert model.prior_masks is prior.prior_masks and model.PRIORS is prior.PRIORS
    assert set(fc.__all__) <= set(dir(fc))
    with pytest.raises(AttributeError):
        fc.no_such_name  # noqa: B018


def test_planning_reads_only_the_numpy_forecast_types():
    for module, path, tree in _modules():
        if not module.startswith("cobev.planning"):
            continue
        forecast = {m for m in _imports(module, path, tree) if m.startswith("cobev.forecast")}
        allowed = {"cobev.forecast.types", "cobev.forecast.types.Forecast"}
        assert forecast <= allowed, (path, forecast)


def test_forecast_cv_and_model_do_not_import_each_other():
    mods = {m: _imports(m, p, t) for m, p, t in _modules()}
    assert not any(m.startswith("cobev.forecast.model") for m in mods["cobev.forecast.cv"])
    assert not any(m.startswith("cobev.forecast.cv") for m in mods["cobev.forecast.model"])
    for numpy_only in ("cobev.forecast.types", "cobev.forecast.prior", "cobev.forecast.cv"):
        assert not any(m == "torch" or m.startswith(("torch.", "cobev.forecast.model",
                                                      "cobev.forecast.io"))
                       for m in mods[numpy_only]), numpy_only


def test_no_subpackage_takes_another_ones_private_names():
    assert private_crossings() == []


def test_private_crossings_finds_both_forms(tmp_path, monkeypatch):
    # The checker itself, on a hand-made package: a private from-import and a private
    # attribute of an aliased module of another subpackage are found; the same package's
    # privates and public names are not.
    root = tmp_path / "cobev"
    for sub in ("a", "b"):
        (root / sub).mkdir(parents=True)
        (root / sub / "__init__.py").write_text("")
    (root / "__init__.py").write_text("")
    (root / "a" / "m.py").write_text("def _hidden(): ...\ndef shown(): ...\n")
    (root / "a" / "n.py").write_text("from cobev.a.m import _hidden\n")
    (root / "b" / "x.py").write_text(
        "from cobev.a.m import _hidden, shown\nfrom cobev.a import m\nimport cobev.a.m as mm\n"
        "m._hidden()\nmm._hidden()\nm.shown()\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", root)
    found = private_crossings()
    assert [f.split(": ", 1)[1] for f in found] == [
        "from cobev.a.m import _hidden", "cobev.a.m._hidden", "cobev.a.m._hidden"]
    assert all(f.startswith("cobev/b/x.py:") for f in found)
