"""Which windows to export: one named on the command line, or a list of them in a scenario file.

The scenario file (``cobev export commonroad --scenarios FILE``) is JSON, a frozen scenario set
written by ``cobev evaluate`` or any file with this minimal schema::

    {"seed": 0,                                  # optional base seed (default 0)
     "scenarios": [                              # or the list alone, as the whole file
       {"scene": "SYN_Intersection", "recording": "000", "frame0": 300, "ego": "5",
        "supporters": ["7", "9"],                # optional: else drawn with the seed
        "kind": "twin-crossing",                 # optional: natural..., twin-<family>
        "twin": {"family": "crossing", "base_seed": 0, "seed": 123}}]}   # optional

An entry is a twin when ``twin`` is an object with ``family`` (``base_seed`` and the twin's own
``seed`` optional; a recorded ``seed`` must match the rebuilt twin's), a family name, ``true``
(family from ``kind``, else ``crossing``), or when ``kind`` is ``twin-<family>``; ``ego_id`` is
accepted for ``ego``. Other fields are ignored. The twin is rebuilt by the one twin rule
(``cobev.scenarios.twins.make_twin``), so it is the twin ``cobev evaluate`` scored. Every
problem is a :class:`DataError` naming the file, the entry (``scenarios[i]``) and the field.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from cobev.data.errors import DataError, read_json
from cobev.data.names import id_problem, shown_id

#: Largest scenario file read (bytes).
MAX_BYTES = 256 * 1024 * 1024


@dataclass(frozen=True)
class WindowSpec:
    """One window to export.

    Attributes:
        scene, recording: where (the recording's name in the root).
        frame0: last observed frame.
        ego_id: the ego's track id.
        family: the twin's occluder family, ``""`` for the natural window.
        seed: base seed of the supporters' draw and the twin.
        supporters: the supporters' track ids, or None to draw them with ``seed``.
        twin_seed: the twin's own seed as recorded (checked when given).
        where: how error messages name it (``FILE scenarios[i]`` or ``--scene ...``).
    """

    scene: str
    recording: str
    frame0: int
    ego_id: str
    family: str = ""
    seed: int = 0
    supporters: tuple[str, ...] | None = None
    twin_seed: int | None = None
    where: str = ""


def _need(entry: dict, key: str, kind: type, path: Path, i: int, alias: str | None = None):
    value = entry.get(key, entry.get(alias) if alias else None)
    if value is None:
        raise DataError(f"scenarios[{i}] has no {key!r}", path, column=key)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise DataError(f"scenarios[{i}].{key} = {value!r:.40} is not an integer", path,
                            column=key)
        return value
    if kind is str and isinstance(value, int) and not isinstance(value, bool):
        value = str(value)
    if not isinstance(value, str) or not value:
        raise DataError(f"scenarios[{i}].{key} = {value!r:.40} is not a non-empty string",
                        path, column=key)
    return value


def _family(entry: dict, path: Path, i: int) -> tuple[str, int | None, int | None]:
    """(family, base seed or None, twin seed or None) of an entry ("" when natural)."""
    from cobev.scenarios.twins import FAMILIES

    kind = entry.get("kind")
    if kind is not None and not isinstance(kind, str):
        raise DataError(f"scenarios[{i}].kind = {kind!r:.40} is not a string", path, column="kind")
    from_kind = kind[5:] if isinstance(kind, str) and kind.startswith("twin-") else None
    twin = entry.get("twin")
    base = seed = None
    if twin is None or twin is False:
        family = from_kind or ""
    elif twin is True:
        family = from_kind or FAMILIES[0]
    elif isinstance(twin, str):
        family = twin
    elif isinstance(twin, dict):
        family = twin.get("family", from_kind)
        if not isinstance(family, str):
            raise DataError(f"scenarios[{i}].twin has no family", path, column="twin.family")
        for key in ("base_seed", "seed"):
            v = twin.get(key)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int)):
                raise DataError(f"scenarios[{i}].twin.{key} = {v!r:.40} is not an integer",
                                path, column=f"twin.{key}")
        base, seed = twin.get("base_seed"), twin.get("seed")
    else:
        raise DataError(f"scenarios[{i}].twin = {twin!r:.40} is neither null, true, a family "
                        "nor an object", path, column="twin")
    if family and family not in FAMILIES:
        raise DataError(f"scenarios[{i}]: unknown twin family {family!r:.40}; choose one of "
                        f"{', '.join(FAMILIES)}", path, column="twin.family")
    return family, base, seed


def read_scenario_list(path: str | Path) -> list[WindowSpec]:
    """The windows of a scenario file (module docstring), in file order.

    Raises:
        DataError: unreadable or not JSON, no scenarios, or an entry with a missing or malformed
            field (naming ``scenarios[i]`` and the field).
    """
    path = Path(path)
    data = read_json(path, MAX_BYTES, "a scenario file (a scenario_set.json or a list of windows)")
    top_seed = 0
    if isinstance(data, dict):
        top_seed = data.get("seed", 0)
        if isinstance(top_seed, bool) or not isinstance(top_seed, int):
            raise DataError(f"seed = {top_seed!r:.40} is not an integer", path, column="seed")
        data = data.get("scenarios")
    if not isinstance(data, list) or not data:
        raise DataError("holds no scenarios (expected a non-empty list, or an object with a "
                        "non-empty 'scenarios' list)", path, column="scenarios")
    out = []
    for i, entry in enumerate(data):
        if not isinstance(entry, dict):
            raise DataError(f"scenarios[{i}] is not an object", path, column="scenarios")
        scene = _need(entry, "scene", str, path, i)
        recording = _need(entry, "recording", str, path, i).split("+aug")[0]
        frame0 = _need(entry, "frame0", int, path, i)
        ego = _need(entry, "ego", str, path, i, alias="ego_id")
        if id_problem(ego) is not None:
            raise DataError(f"scenarios[{i}].ego {shown_id(ego)} {id_problem(ego)}", path,
                            column="ego")
        family, base, tseed = _family(entry, path, i)
        seed = entry.get("seed", top_seed if base is None else base)
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise DataError(f"scenarios[{i}].seed = {seed!r:.40} is not an integer", path,
                            column="seed")
        sup = entry.get("supporters")
        if sup is not None:
            if not isinstance(sup, list) or any(not isinstance(s, str) or id_problem(s)
                                                for s in sup):
                raise DataError(f"scenarios[{i}].supporters is not a list of track ids", path,
                                column="supporters")
            sup = tuple(sup)
        out.append(WindowSpec(scene, recording, frame0, ego, family, seed, sup, tseed,
                              f"{path} scenarios[{i}]"))
    return out


def make_window(root, spec: WindowSpec, cache: dict | None = None):
    """The :class:`cobev.export.commonroad.Window` of a spec on a ``DataRoot``.

    ``cache`` (optional) keeps loaded recordings and maps between calls.

    Raises:
        ValueError: an unknown scene or recording, the window is not a window of the recording
            (frame0, ego), a supporter is not an eligible vehicle of it, or the twin cannot be
            built (naming ``spec.where``).
    """
    from cobev.export.commonroad import Window
    from cobev.scenarios.augment import AugmentationError, apply_augmentation
    from cobev.scenarios.twins import make_twin
    from cobev.scenarios.windows import WindowConfig, eligible_vehicles, make_scenario

    cache = {} if cache is None else cache
    where = spec.where or f"{spec.scene}/{spec.recording} frame0 {spec.frame0} ego {spec.ego_id}"
    key = (spec.scene, spec.recording)
    if key not in cache:
        try:
            cache[key] = (root.load(spec.scene, spec.recording), root.map(spec.scene))
        except DataError as exc:  # an unknown scene or recording: name the entry too
            raise ValueError(f"{where}: {exc}") from None
    recording, roadmap = cache[key]
    cfg = WindowConfig()
    try:
        ego = recording.index_of(spec.ego_id)
        sc = make_scenario(recording, spec.frame0, ego, cfg, spec.seed)
    except (KeyError, ValueError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) else exc
        raise ValueError(f"{where}: {msg}") from None
    if spec.supporters is not None and tuple(spec.supporters) != sc.comm_ids:
        eligible = set(eligible_vehicles(recording, spec.frame0, cfg).tolist())
        comm = []
        for s in spec.supporters:
            try:
                idx = recording.index_of(s)
            except KeyError:
                idx = None
            if idx is None or idx not in eligible or idx == ego:
                raise ValueError(f"{where}: supporter {shown_id(s)} is not a vehicle present "
                                 "throughout the window")
            comm.append(idx)
        comm.sort()
        sc = dataclasses.replace(sc, comm=tuple(comm),
                                 comm_ids=tuple(str(recording.track_ids[c]) for c in comm))
    if not spec.family:
        return Window(recording, roadmap, sc, "", None, spec.seed)
    try:
        aug = make_twin(recording, roadmap, sc, spec.family, spec.seed)
    except AugmentationError as exc:
        raise ValueError(f"{where}: no {spec.family} twin: {exc}") from None
    if spec.twin_seed is not None and int(aug.seed) != spec.twin_seed:
        raise ValueError(f"{where}: the rebuilt twin has seed {aug.seed}, the file records "
                         f"{spec.twin_seed} (the twin code or the seed changed)")
    return Window(apply_augmentation(recording, aug), roadmap, sc, spec.family, aug, spec.seed)
