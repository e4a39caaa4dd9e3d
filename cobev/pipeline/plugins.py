"""Methods from outside the package: ``cobev evaluate --method`` and ``cobev.methods`` entry points.

A method from outside is a function ``PlanInputs -> Decision`` (or a ready
:class:`~cobev.pipeline.methods.Method`, or a list of them) in the user's own module or
installed package; ``docs/methods.md`` is the guide, with a complete example package in
``examples/cobev-example-method/``. Two ways in:

- ``--method MODULE:ATTR[:NAME[:N_COM]]`` (:class:`MethodSpec`): ``MODULE`` is imported (from
  the installed packages, ``PYTHONPATH``, then the current folder), ``ATTR`` (dotted for a
  nested attribute) is the function or Method; ``NAME`` names the Table 1 row (default: the
  Method's name, else ``ATTR``'s last part) and ``N_COM`` the communicators it assumes
  (default: the Method's, else the function's ``n_com`` attribute, else 3, every available
  supporter). A function may also set ``needs`` (``"gt_vision"``, ``"oracle"`` or
  ``"caution"``) to receive that extra table.
- an entry point in the group :data:`ENTRY_POINT_GROUP` of an installed distribution: its name
  is the row name for a function (a Method keeps its own), and its object is what ``ATTR``
  would be. Entry points are discovered by :func:`load_methods` (``cobev evaluate``, ``cobev
  serve``); one that does not load or does not give a valid method is skipped with a
  :class:`PluginWarning` naming it, never stopping the others.

Every method from outside is registered wrapped (:func:`external`): it receives only the first
``n_com`` supporters (and their forecasts), its own seeded generator, and its Decision is
checked (:meth:`Decision.problem`) when it is scored; an exception or an invalid Decision
raises :class:`MethodError` naming the method, where it came from and the scenario. It becomes
a Table 1 row (after the package's own, in load order) and a dashboard mode: its name is
appended to ``cobev.pipeline.MODES`` with a label in ``MODE_LABELS`` and a rule in
``MODE_METHODS`` (the row with the most communicators that the scenario's supporters fill).
A name may not be one of the package's rows or modes.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import os
import re
import sys
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from cobev.data.names import ID_CHARS, id_problem
from cobev.pipeline import types
from cobev.pipeline.methods import METHODS, MODE_METHODS, Decision, Method, PlanInputs
from cobev.scenarios.windows import WindowConfig, scenario_rng

#: The entry point group a distribution registers its methods in.
ENTRY_POINT_GROUP = "cobev.methods"
#: ``n_com`` of a function that does not say: every available supporter.
DEFAULT_N_COM = WindowConfig().max_comm
#: The extra tables a method may ask for (``Method.needs``).
NEEDS = ("", "gt_vision", "oracle", "caution")
_MODULE = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")
_NAME_CHARS = ID_CHARS.replace(" and '.'", ", '.' and '+'")


class MethodSpecError(ValueError):
    """A ``--method`` value or an entry point that does not give a usable method."""


class MethodError(ValueError):
    """A method from outside failed or returned an invalid Decision on a scenario."""


class PluginWarning(UserWarning):
    """An installed ``cobev.methods`` entry point was skipped (the message says which, why)."""


@dataclass(frozen=True)
class MethodSpec:
    """One ``--method MODULE:ATTR[:NAME[:N_COM]]`` value, parsed.

    Attributes:
        text: the value as given (named in every error).
        module: dotted module name.
        attr: attribute path in the module (dots for nested attributes).
        name: the row name asked for, or None (the default, module docstring).
        n_com: the row's communicators asked for, or None.
        folder: the folder the value was given in (searched last for ``module``, also by
            worker processes).
    """

    text: str
    module: str
    attr: str
    name: str | None = None
    n_com: int | None = None
    folder: str = ""

    @classmethod
    def parse(cls, text: str, folder: str | None = None) -> MethodSpec:
        """Parse ``MODULE:ATTR[:NAME[:N_COM]]``; :class:`MethodSpecError` names the value."""
        parts = str(text).split(":")
        where = f"--method {text!r}"
        if not 2 <= len(parts) <= 4:
            raise MethodSpecError(f"{where}: expected MODULE:ATTR[:NAME[:N_COM]], e.g. "
                                  "mypkg.planner:decide:my-planner:2")
        module, attr = parts[0], parts[1]
        if not _MODULE.fullmatch(module):
            raise MethodSpecError(f"{where}: {module!r} is not a Python module name")
        if not _MODULE.fullmatch(attr):
            raise MethodSpecError(f"{where}: {attr!r} is not an attribute name")
        name = parts[2] if len(parts) > 2 and parts[2] != "" else None
        if name is not None:
            problem = name_problem(name)
            if problem:
                raise MethodSpecError(f"{where}: the name {name!r} {problem}")
        n_com = None
        if len(parts) == 4:
            n_com = _n_com(parts[3], where)
        return cls(str(text), module, attr, name, n_com, folder if folder is not None
                   else os.getcwd())


def name_problem(name: object) -> str | None:
    """Why ``name`` cannot name a row (None when it can): 1 to 64 of the characters of an
    id (``cobev.data.names.ID_CHARS``) or ``+``."""
    if not isinstance(name, str):
        return f"is a {type(name).__name__}, not text"
    problem = id_problem(name.replace("+", "-"))
    if problem is not None and problem.startswith("holds characters"):
        return f"holds characters other than {_NAME_CHARS}"
    return problem


def _n_com(value: object, where: str) -> int:
    """``value`` as a row's n_com: a whole number 0..DEFAULT_N_COM (an int or its digits)."""
    n = None
    if isinstance(value, int | np.integer) and not isinstance(value, bool):
        n = int(value)
    elif isinstance(value, str) and value.strip().isdigit():
        n = int(value)
    if n is None or not 0 <= n <= DEFAULT_N_COM:
        raise MethodSpecError(f"{where}: N_COM must be a whole number 0..{DEFAULT_N_COM} "
                              f"(communicators the row assumes), got {value!r:.30}")
    return n


def builtin_names() -> set[str]:
    """Row names of the package's own methods and the dashboard's own modes."""
    return {m.name for m in METHODS.values() if not m.source} | set(_BUILTIN_MODES)


_BUILTIN_MODES = tuple(types.MODES)


def methods_of(obj: object, name: str | None, n_com: int | None, source: str) -> list[Method]:
    """The Method(s) an imported object gives (module docstring), not yet wrapped.

    Raises:
        MethodSpecError: not a function, Method or list of Methods; a bad name, n_com or
            needs; a function that cannot take one argument.
    """
    if isinstance(obj, Method):
        found = [replace(obj, name=name or obj.name,
                         n_com=obj.n_com if n_com is None else n_com)]
    elif isinstance(obj, list | tuple) and obj and all(isinstance(m, Method) for m in obj):
        if name is not None or n_com is not None:
            raise MethodSpecError(f"{source}: gives {len(obj)} Methods; NAME and N_COM apply "
                                  "to one (name each Method instead)")
        found = list(obj)
    elif callable(obj) and not isinstance(obj, type):
        try:
            inspect.signature(obj).bind(None)
        except TypeError:
            raise MethodSpecError(f"{source}: {_shown(obj)} does not take one argument; a "
                                  "method is a function PlanInputs -> Decision") from None
        except ValueError:  # no signature (a builtin): let the call say
            pass
        default = getattr(obj, "__name__", None) or "method"
        found = [Method(name or default, _n_com(getattr(obj, "n_com", DEFAULT_N_COM), source)
                        if n_com is None else n_com, obj, getattr(obj, "needs", ""))]
    else:
        raise MethodSpecError(f"{source}: {_shown(obj)} is not a function (PlanInputs -> "
                              "Decision), a cobev Method or a list of Methods")
    for m in found:
        problem = name_problem(m.name)
        if problem:
            raise MethodSpecError(f"{source}: the row name {str(m.name)[:40]!r} {problem}")
        _n_com(m.n_com, f"{source}: method {m.name!r}")
        if m.needs not in NEEDS:
            raise MethodSpecError(f"{source}: method {m.name!r} needs {str(m.needs)[:30]!r}; "
                                  f"known: {', '.join(repr(x) for x in NEEDS)}")
        if not callable(m.decide):
            raise MethodSpecError(f"{source}: method {m.name!r}: decide is not callable")
    return found


def _shown(obj: object) -> str:
    name = getattr(obj, "__qualname__", None)
    if isinstance(name, str):
        return f"{name:.60} (a {type(obj).__name__})"
    return f"{obj!r:.40} (of type {type(obj).__name__})"


def _where(key: tuple) -> str:
    if len(key) == 4:
        scene, recording, frame0, ego = key
        return f"{scene}/{recording} frame0 {frame0} ego {ego}"
    return "a scenario"


def external(method: Method, source: str) -> Method:
    """``method`` as a row from outside: the first ``n_com`` supporters only, its own
    generator, its Decision checked (module docstring); ``source`` is named in errors."""
    inner, name, n_com = method.decide, method.name, int(method.n_com)
    label = f"method {name!r} (n_com {n_com}, {source})"

    def decide(x: PlanInputs) -> Decision:
        sups = tuple(x.supporters[:n_com])
        fcs = None if x.forecasts is None else tuple(x.forecasts[: 1 + len(sups)])
        rng = scenario_rng(x.seed, x.key, f"method:{name}:{n_com}")
        y = replace(x, supporters=sups, forecasts=fcs, rng=rng)
        try:
            d = inner(y)
        except Exception as exc:  # noqa: BLE001 - the user's code: named, never a traceback
            raise MethodError(f"{label} failed on {_where(x.key)}: {type(exc).__name__}: "
                              f"{str(exc)[:300]}") from exc
        if not isinstance(d, Decision):
            raise MethodError(f"{label} returned a {type(d).__name__} on {_where(x.key)}, not a "
                              "cobev.pipeline.Decision")
        n = x.ego.num_candidates
        problem = d.problem(n, len(sups))
        if problem:
            raise MethodError(f"{label} returned an invalid Decision on {_where(x.key)}: "
                              f"{problem}")
        return Decision(np.asarray(d.ranking, dtype=np.int64), tuple(int(i) for i in d.links),
                        int(d.bytes),
                        None if d.scores is None else np.asarray(d.scores, dtype=np.float64))

    decide.__doc__ = getattr(inner, "__doc__", None)
    return Method(name, n_com, decide, method.needs, source)


def register_external(methods: Iterable[Method], source: str, label: str) -> list[Method]:
    """Register ``methods`` (from :func:`methods_of`) as rows and dashboard modes.

    ``label`` is shown beside the name in the dashboard's mode list. Registering the same
    rows from the same source again does nothing (worker processes load what the parent
    did).

    Raises:
        MethodSpecError: a name of the package's rows or modes, or a row another source
            registered.
    """
    methods = list(methods)
    taken = builtin_names()
    new = []
    for m in methods:
        if m.name in taken:
            raise MethodSpecError(f"{source}: the row name {m.name!r} is a built-in Table 1 "
                                  "row or dashboard mode; choose another (NAME in "
                                  "--method MODULE:ATTR:NAME)")
        old = METHODS.get(m.key)
        if old is not None:
            if old.source == source:
                continue
            raise MethodSpecError(f"{source}: the row {m.name!r} (n_com {m.n_com}) is already "
                                  f"registered by {old.source}")
        new.append(m)
    if len({m.key for m in new}) != len(new):
        raise MethodSpecError(f"{source}: gives the row {new[0].name!r} twice")
    out = []
    for m in new:
        wrapped = external(m, source)
        METHODS.register(m.key)(wrapped)
        _add_mode(m.name, f"{m.name} ({label})")
        out.append(wrapped)
    return out


def _add_mode(name: str, label: str) -> None:
    """The dashboard mode of row ``name``: every n_com it is registered with, the largest
    the scenario's supporters fill (else the smallest)."""

    def key_for(n: int) -> tuple[str, int]:
        have = sorted(k[1] for k in METHODS if k[0] == name)
        return (name, max([c for c in have if c <= n], default=have[0]))

    MODE_METHODS[name] = key_for
    if name not in types.MODES:
        types.MODES.append(name)
    types.MODE_LABELS.setdefault(name, label)


def _import(spec: MethodSpec):
    where = f"--method {spec.text!r}"
    if spec.folder and spec.folder not in sys.path:
        sys.path.append(spec.folder)  # last: a file there never shadows an installed module
    try:
        obj = importlib.import_module(spec.module)
    except Exception as exc:  # noqa: BLE001 - the user's module: named, never a traceback
        hint = (" (looked in the installed packages, PYTHONPATH and the current folder)"
                if isinstance(exc, ModuleNotFoundError) else "")
        raise MethodSpecError(f"{where}: module {spec.module!r} does not import: "
                              f"{type(exc).__name__}: {str(exc)[:300]}{hint}") from None
    for part in spec.attr.split("."):
        if not hasattr(obj, part):
            public = sorted(a for a in dir(obj) if not a.startswith("_")
                            and callable(getattr(obj, a, None)))[:8]
            raise MethodSpecError(f"{where}: {spec.module} has no attribute {spec.attr!r}"
                                  + (f" (it has {', '.join(public)})" if public else ""))
        obj = getattr(obj, part)
    return obj


def load_spec(spec: MethodSpec | str) -> list[Method]:
    """Import, check and register one ``--method`` value; returns its registered rows
    (already registered: the same rows again).

    Raises:
        MethodSpecError: the module does not import, the attribute is missing or not a
            method, or a name clashes (the message quotes the value).
    """
    spec = spec if isinstance(spec, MethodSpec) else MethodSpec.parse(spec)
    source = f"--method {spec.text!r}"
    found = methods_of(_import(spec), spec.name, spec.n_com, source)
    register_external(found, source, spec.module)
    return [METHODS[m.key] for m in found]


def _entry_points(group: str) -> list:
    eps = importlib.metadata.entry_points(group=group)

    def dist(ep) -> str:
        d = getattr(ep, "dist", None)
        return f"{d.metadata['Name']} {d.version}" if d is not None else "an unknown distribution"

    return sorted(eps, key=lambda ep: (dist(ep), ep.name, ep.value)), dist


def load_entry_points(group: str = ENTRY_POINT_GROUP, quiet: bool = False) -> list[str]:
    """Register every method of the installed ``group`` entry points; returns the notices of
    those skipped (each also a :class:`PluginWarning` unless ``quiet``)."""
    eps, dist = _entry_points(group)
    notices = []
    for ep in eps:
        source = f"entry point {ep.name} = {ep.value} of {dist(ep)}"
        try:
            obj = ep.load()
            found = methods_of(obj, None if isinstance(obj, Method | list | tuple) else ep.name,
                               None, source)
            d = getattr(ep, "dist", None)
            register_external(found, source, d.metadata["Name"] if d is not None else ep.name)
        except Exception as exc:  # noqa: BLE001 - one broken plug-in never stops the others
            why = str(exc) if isinstance(exc, MethodSpecError) else \
                f"{source}: does not load: {type(exc).__name__}: {str(exc)[:300]}"
            notices.append(f"{why}; skipped")
            if not quiet:
                warnings.warn(notices[-1], PluginWarning, stacklevel=2)
    return notices


_STATE = {"entry_points": False, "notices": []}


def load_methods(specs: Sequence[MethodSpec | str] = (), entry_points: bool = True,
                 quiet: bool = False) -> list[str]:
    """Register the ``--method`` values ``specs`` (errors raise :class:`MethodSpecError`)
    and, once per process, the installed entry points (skipped ones are notices); returns
    the notices. Safe to call again (a worker process repeats its parent's call)."""
    if entry_points and not _STATE["entry_points"]:
        _STATE["entry_points"] = True
        _STATE["notices"] = load_entry_points(quiet=quiet)
    for spec in specs:
        load_spec(spec)
    return list(_STATE["notices"]) if entry_points else []


def load_for_cli(specs: Sequence[MethodSpec], entry_points: bool, command: str) -> list[str]:
    """:func:`load_methods` for a command: each skipped entry point is one
    ``cobev <command>: warning: ...`` line on stderr; returns the notices."""
    notices = load_methods(specs, entry_points, quiet=True)
    for note in notices:
        print(f"cobev {command}: warning: {note}", file=sys.stderr)
    return notices


def external_methods() -> list[Method]:
    """The registered rows from outside the package, in table order."""
    return [m for m in METHODS.values() if m.source]


def unregister_external() -> None:
    """Remove every row and mode from outside (tests; a long-lived process reloading)."""
    for m in external_methods():
        del METHODS[m.key]
        MODE_METHODS.pop(m.name, None)
        types.MODE_LABELS.pop(m.name, None)
        if m.name in types.MODES and m.name not in _BUILTIN_MODES:
            types.MODES.remove(m.name)
    _STATE["entry_points"] = False
    _STATE["notices"] = []
