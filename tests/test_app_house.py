"""The dashboard's house (``app/README.md``): sub-packages with one direction of imports, and
composed components whose state is all set in their constructor.

- Layers, bottom to top: ``model`` (no viser) <- ``render`` <- ``gui`` <- the top level (the
  server and the client's callbacks); a module imports only its own layer and those below.
  ``testing`` (the probes) is imported by nothing in the dashboard.
- No class of the dashboard inherits from another of its classes (no mixins), none creates an
  attribute outside ``__init__`` and none reads its own state through ``getattr(self, ...)`` /
  ``hasattr(self, ...)`` (state created lazily, whose list lived only in docstrings).

Each rule is an AST walk over the source; each is also shown to catch a file that breaks it.
"""

from __future__ import annotations

import ast
from pathlib import Path

APP = Path(__file__).resolve().parents[1] / "app"

#: Layer of each sub-package (the top level is the server and the callbacks).
LAYERS = {"model": 0, "render": 1, "gui": 2}
TOP = 3
#: What the top level holds besides ``__init__`` and ``__main__``.
TOP_MODULES = {"server", "controller", "view", "camera_control", "address"}


def module_name(path: Path, root: Path = APP) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(("cobev_app", *parts))


def layer_of(module: str) -> int | None:
    """The layer of a ``cobev_app`` module (None: ``testing``, outside the layers)."""
    parts = module.split(".")
    if len(parts) < 2 or parts[1] not in (*LAYERS, "testing"):
        return TOP
    return LAYERS.get(parts[1])


def imported(tree: ast.AST, module: str) -> list[tuple[int, str]]:
    """(line, name) of every import in ``tree`` (inside functions too), each imported name in
    full: ``from cobev_app.model import session`` imports ``cobev_app.model.session``, ``from
    viser import _messages`` ``viser._messages``."""
    package = module if module.count(".") == 0 else module.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the module's package
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            out += [(node.lineno, f"{base}.{a.name}") for a in node.names]
    return out


def import_violations(root: Path = APP) -> list[str]:
    """Imports against the direction of the layers, of ``testing`` from dashboard code, and of
    viser in ``model``."""
    bad = []
    for path in sorted(root.rglob("*.py")):
        mod = module_name(path, root)
        own = layer_of(mod)
        if own is None:  # the probes may import anything
            continue
        for line, name in imported(ast.parse(path.read_text()), mod):
            where = f"{path.relative_to(root)}:{line} imports {name}"
            if own == 0 and (name == "viser" or name.startswith("viser.")):
                bad.append(f"{where} (no viser in model)")
            if not name.startswith("cobev_app."):
                continue
            theirs = layer_of(name)
            if theirs is None:
                bad.append(f"{where} (the test probes are not dashboard code)")
            elif theirs > own:
                bad.append(f"{where} (layer {theirs} above its own, {own})")
    return bad


def test_the_dashboard_is_sub_packages():
    packages = {p.parent.name for p in APP.glob("*/__init__.py")}
    assert packages == {*LAYERS, "testing"}
    top = {p.stem for p in APP.glob("*.py")} - {"__init__", "__main__"}
    assert top == TOP_MODULES


def test_imports_go_one_way_and_model_has_no_viser():
    assert import_violations() == []


def test_the_import_rule_catches_what_breaks_it(tmp_path):
    for name in ("model", "render", "gui", "testing"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("")
    (tmp_path / "model" / "a.py").write_text(
        "import viser\nfrom cobev_app.render import layers\n"
        "def f():\n    from cobev_app import controller\n")
    (tmp_path / "render" / "b.py").write_text("from cobev_app.gui.panels import Panels\n"
                                              "from cobev_app.model.state import Placed\n")
    (tmp_path / "gui" / "c.py").write_text("from cobev_app.testing import headless\n"
                                           "from cobev_app.render import draw\n")
    (tmp_path / "controller.py").write_text("from cobev_app.gui import panels\nimport viser\n")
    (tmp_path / "testing" / "d.py").write_text("from cobev_app.controller import ClientApp\n")
    found = import_violations(tmp_path)
    assert [f.split(" (")[0] for f in found] == [
        "gui/c.py:1 imports cobev_app.testing.headless",
        "model/a.py:1 imports viser",
        "model/a.py:2 imports cobev_app.render.layers",
        "model/a.py:4 imports cobev_app.controller",
        "render/b.py:1 imports cobev_app.gui.panels.Panels",
    ]


# ------------------------------------------------------------------------ components


def _self_attributes(fn: ast.AST):
    """(name, line) of every ``self.<name> = ...`` (plain, augmented, annotated, in a tuple)."""
    for node in ast.walk(fn):
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, (ast.AugAssign, ast.AnnAssign)):
            targets = [node.target]
        else:
            continue
        for t in targets:
            for e in t.elts if isinstance(t, (ast.Tuple, ast.List)) else [t]:
                if (isinstance(e, ast.Attribute) and isinstance(e.value, ast.Name)
                        and e.value.id == "self"):
                    yield e.attr, node.lineno


def component_violations(source: str, where: str = "") -> list[str]:
    """Classes that inherit from a class of the same source set (a mixin), create an attribute
    outside ``__init__`` or read their own attributes through ``getattr`` / ``hasattr``."""
    bad = []
    tree = ast.parse(source)
    for cls in [n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)]:
        methods = [n for n in cls.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
        init = {a for m in methods if m.name == "__init__" for a, _ in _self_attributes(m)}
        for m in methods:
            if m.name == "__init__":
                continue
            for a, line in _self_attributes(m):
                if a not in init:
                    bad.append(f"{where}:{line} {cls.name}.{m.name} creates self.{a}")
        for node in ast.walk(cls):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id in ("getattr", "hasattr", "setattr") and node.args
                    and isinstance(node.args[0], ast.Name) and node.args[0].id == "self"):
                bad.append(f"{where}:{node.lineno} {cls.name} {node.func.id}(self, ...)")
    return bad


def mixins(sources: dict[str, str]) -> list[str]:
    """Classes whose bases include a class defined in ``sources`` (file -> source)."""
    trees = {f: ast.parse(s) for f, s in sources.items()}
    ours = {n.name for t in trees.values() for n in ast.walk(t) if isinstance(n, ast.ClassDef)}
    bad = []
    for f, tree in trees.items():
        for cls in [n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)]:
            for b in cls.bases:
                name = b.id if isinstance(b, ast.Name) else getattr(b, "attr", "")
                if name in ours:
                    bad.append(f"{f}:{cls.lineno} {cls.name}({name})")
    return bad


def _sources(root: Path = APP) -> dict[str, str]:
    return {str(p.relative_to(root)): p.read_text() for p in sorted(root.rglob("*.py"))}


def test_every_attribute_is_set_in_init_and_no_class_is_a_mixin():
    sources = _sources()
    assert [v for f, s in sources.items() for v in component_violations(s, f)] == []
    assert mixins(sources) == []


def test_the_component_rules_catch_what_breaks_them():
    bad = '''
class Base:
    def __init__(self):
        self.a = 1
        self.b, self.c = 2, 3

    def later(self):
        self.a = 4          # set in __init__: fine
        self.d = 5          # created here
        self.e: int = 6     # created here

    def lazy(self):
        return getattr(self, "f", None)


class Mixed(Base):
    pass
'''
    assert component_violations(bad, "x.py") == [
        "x.py:9 Base.later creates self.d",
        "x.py:10 Base.later creates self.e",
        "x.py:13 Base getattr(self, ...)",
    ]
    assert mixins({"x.py": bad}) == ["x.py:16 Mixed(Base)"]
