"""Frozen scenario sets: what ``cobev evaluate`` scored, written down so another run scores
exactly the same scenarios (``cobev evaluate --scenarios FILE``).

``DIR/scenario_set.json`` (:data:`FILE_NAME`, format :data:`FORMAT`) holds, in the order of the
table:

- ``scenes``: the locations evaluated (each gets ``DIR/<scene>/table.*`` when there are
  several), ``window``: the window lengths, ``collection``: what the collection that drew the
  set saw per location (``WindowCounts``, reported again as Figure 4 by a replay),
  ``collect_config`` and ``cobev_version``: how it was drawn (for the reader; not checked);
- ``scenarios``: per scenario ``scene``, ``recording``, ``frame0``, ``ego`` (track id),
  ``supporters`` (track ids, track order), ``kind`` (Table 1's: ``natural``,
  ``natural-resolvable``, ``twin-<family>``), ``n_collide_unseen``, ``data`` (the SHA-256 of
  the data root's files it reads, ``cobev.data.fingerprint.data_fingerprint``: the scene's
  map and the recording's track files) and ``twin``: null, or what rebuilds the twin through
  the one twin rule (``cobev.scenarios.twins.make_twin``): ``family``, ``base_seed``, its
  ``seed``, the name it is scored under (``scored_as``) and what the generator drew
  (``parameters``, ``attempts``, the added tracks' ids, type, sizes and a digest of their
  states).

Replaying (:func:`replay_recording`) rebuilds each scenario and refuses, naming the file, the
entry and the field, anything that does not come out as recorded: a data file whose digest
differs (:meth:`ScenarioSet.check_root`), an ego or supporter not in the window, a twin whose
parameters or tracks differ (the twin code changed: regenerate the set), or a scenario that no
longer identifies with the recorded kind. A replay therefore writes tables byte-identical to the
run that wrote the set, given the same method flags.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cobev.data.bounds import LIMITS
from cobev.data.errors import DataError, read_json
from cobev.data.names import id_problem, shown_id
from cobev.evaluation.collect import CriticalScenario, WindowCounts

#: The file ``cobev evaluate`` writes into ``--out``.
FILE_NAME = "scenario_set.json"
FORMAT = "cobev-scenario-set-v1"
#: Largest scenario set file read (bytes).
MAX_BYTES = 256 * 1024 * 1024
_SHA = re.compile(r"sha256:[0-9a-f]{64}")
_COUNTS = ("windows", "critical", "eligible", "augmented", "twins_critical")


@dataclass(frozen=True)
class TwinRecord:
    """What rebuilds one twin and what it must come out as.

    Attributes:
        family: occluder family (``cobev.scenarios.twins.FAMILIES``).
        base_seed: the collection's seed (``make_twin(..., seed=base_seed)``).
        seed: the twin's own seed (``twins.twin_seed``).
        scored_as: the recording name it is scored under (``<recording>+aug`` or
            ``<recording>+aug-<family>``; it keys the methods' seeded streams).
        attempts: placements tried before this one passed.
        occluder_id, pedestrian_id: the added tracks' ids.
        occluder_type: the occluder's agent type.
        occluder_size_m: (length, width), metres.
        pedestrian_size_m: the pedestrian's square footprint, metres.
        parameters: the generator's draws (``Augmentation.parameters``, JSON values).
        tracks: ``sha256:<hex>`` of the added tracks' frames and states.
    """

    family: str
    base_seed: int
    seed: int
    scored_as: str
    attempts: int
    occluder_id: str
    pedestrian_id: str
    occluder_type: str
    occluder_size_m: tuple[float, float]
    pedestrian_size_m: float
    parameters: dict
    tracks: str

    @classmethod
    def of(cls, aug, family: str, base_seed: int, scored_as: str) -> TwinRecord:
        """The record of an ``Augmentation`` built by ``make_twin``."""
        return cls(family, int(base_seed), int(aug.seed), str(scored_as), int(aug.attempts),
                   str(aug.occluder_id), str(aug.pedestrian_id), str(aug.occluder_type),
                   tuple(float(x) for x in aug.occluder_size), float(aug.pedestrian_size_m),
                   _json_value(aug.parameters), tracks_digest(aug))

    def differences(self, other: TwinRecord) -> list[str]:
        """``field recorded -> rebuilt`` for every field that differs."""
        out = []
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if f.name == "parameters" and a != b:
                keys = sorted(set(a) | set(b))
                out += [f"parameters.{k} {a.get(k, '(absent)')!r:.40} -> "
                        f"{b.get(k, '(absent)')!r:.40}" for k in keys if a.get(k) != b.get(k)]
            elif a != b:
                out.append(f"{f.name} {a!s:.80} -> {b!s:.80}")
        return out


def tracks_digest(aug) -> str:
    """``sha256:<hex>`` of an augmentation's added frames and float64 states."""
    h = hashlib.sha256()
    for arr, dtype in ((aug.occluder_frames, np.int64), (aug.occluder_state, np.float64),
                       (aug.pedestrian_frames, np.int64), (aug.pedestrian_state, np.float64)):
        a = np.ascontiguousarray(arr, dtype=dtype)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return f"sha256:{h.hexdigest()}"


@dataclass(frozen=True)
class SetEntry:
    """One scenario of a set (module docstring).

    Attributes:
        scene, recording: where (the recording's name in the root, never ``+aug``).
        frame0: last observed frame.
        ego: the ego's track id.
        supporters: the available supporters' track ids, in track order.
        kind: Table 1's kind (``CriticalScenario.table_kind``).
        n_collide_unseen: candidates hitting an agent the ego never saw.
        data: ``{path relative to the root: sha256}`` of the files it reads.
        twin: the twin, or None for an identified window.
    """

    scene: str
    recording: str
    frame0: int
    ego: str
    supporters: tuple[str, ...]
    kind: str
    n_collide_unseen: int
    data: dict
    twin: TwinRecord | None = None

    @property
    def where(self) -> str:
        twin = f", twin {self.twin.family}" if self.twin else ""
        return f"{self.scene}/{self.recording} frame0 {self.frame0} ego {self.ego}{twin}"

    @classmethod
    def of(cls, cs: CriticalScenario, recording: str, base_seed: int, data: dict) -> SetEntry:
        """The entry of a collected scenario of ``recording`` (its name in the root)."""
        sc = cs.scenario
        twin = None
        if cs.kind == "augmented":
            twin = TwinRecord.of(cs.augmentation, cs.family, base_seed, sc.recording)
        return cls(str(sc.scene), str(recording), int(sc.frame0), str(sc.ego_id),
                   tuple(str(c) for c in sc.comm_ids), cs.table_kind, int(cs.n_collide_unseen),
                   dict(data), twin)

    def to_json(self) -> dict:
        out = {"scene": self.scene, "recording": self.recording, "frame0": self.frame0,
               "ego": self.ego, "supporters": list(self.supporters), "kind": self.kind,
               "n_collide_unseen": self.n_collide_unseen, "data": dict(sorted(self.data.items())),
               "twin": None}
        if self.twin is not None:
            t = dataclasses.asdict(self.twin)
            t["occluder_size_m"] = list(self.twin.occluder_size_m)
            out["twin"] = t
        return out


@dataclass(frozen=True)
class ScenarioSet:
    """A frozen scenario set (module docstring).

    Attributes:
        scenes: the locations evaluated, in table order.
        entries: the scenarios, in table order.
        collection: scene -> ``WindowCounts`` of the collection that drew the set.
        window: (observed, planned) frames per window.
        collect_config: how it was drawn (``CollectConfig`` as a dict and
            ``max_per_location``; not checked).
        cobev_version: the version that wrote it (not checked).
    """

    scenes: tuple[str, ...]
    entries: tuple[SetEntry, ...]
    collection: dict
    window: tuple[int, int] = (30, 10)
    collect_config: dict = dataclasses.field(default_factory=dict)
    cobev_version: str = ""

    def to_json(self) -> dict:
        return {
            "format": FORMAT, "cobev_version": self.cobev_version, "scenes": list(self.scenes),
            "window": {"obs_frames": self.window[0], "plan_frames": self.window[1]},
            "collect_config": self.collect_config,
            "collection": {s: _counts_json(c) for s, c in self.collection.items()},
            "scenarios": [e.to_json() for e in self.entries],
        }

    def dumps(self) -> str:
        """The file's text: JSON, one scenario per line (a change to one is a one-line
        diff), nothing machine- or time-dependent, so a replay writes the same bytes."""
        doc = self.to_json()
        items = doc.pop("scenarios")
        head = json.dumps(doc, indent=1, allow_nan=False)
        body = ",\n".join("  " + json.dumps(e, allow_nan=False) for e in items)
        return (head[:-2] + ',\n "scenarios": ' + (f"[\n{body}\n ]" if items else "[]")
                + "\n}\n")

    def write(self, path: Path) -> Path:
        """Write the set to ``path`` (a temporary file beside it, renamed into place)."""
        text = self.dumps()
        path = Path(path)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(text)
            os.chmod(tmp, 0o644)  # like the other outputs (mkstemp makes it private)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return path

    def check_root(self, root, path: Path | str) -> None:
        """Refuse (``DataError`` naming ``path``) a root whose files differ from those the set
        was drawn from, or that lacks one of its scenes or recordings."""
        from cobev.data.fingerprint import data_fingerprint, differences

        have = set(root.scenes())
        missing = [s for s in self.scenes if s not in have]
        if missing:
            raise DataError(f"the data root {root.path} has no scene {shown_id(missing[0])} of "
                            f"the set (it has {', '.join(sorted(have)[:6])})", path)
        old: dict[str, str] = {}
        new: dict[str, str] = {}
        for scene, recs in _recordings_of(self.entries).items():
            known = set(root.recordings(scene))
            for rec in recs:
                if rec not in known:
                    raise DataError(f"the data root {root.path} has no recording "
                                    f"{shown_id(rec)} of scene {shown_id(scene)} (used by the "
                                    "set)", path)
            new.update(data_fingerprint(root, [scene], list(recs)))
        for e in self.entries:
            old.update(e.data)
        diff = differences({"data": old}, {"data": new})
        if diff:
            raise DataError(f"the data root {root.path} is not the one this set was drawn "
                            f"from: {'; '.join(diff)} (a set replays only on the same files)",
                            path)


def _recordings_of(entries: Sequence[SetEntry]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for e in entries:
        recs = out.setdefault(e.scene, [])
        if e.recording not in recs:
            recs.append(e.recording)
    return out


def _counts_json(c: WindowCounts) -> dict:
    return {**{f: int(getattr(c, f)) for f in _COUNTS},
            "failures": {str(k): int(v) for k, v in sorted(c.failures.items())}}


def _json_value(v):
    """``v`` as plain JSON values (numpy scalars and tuples converted), as a reload gives."""
    return json.loads(json.dumps(v, default=lambda x: x.item() if hasattr(x, "item") else str(x)))


# ------------------------------------------------------------------------------------ reading
class _Reader:
    """Field checks that name the file and the JSON path of what is wrong."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, where: str, what: str):
        raise DataError(f"{where}: {what}", self.path)

    def get(self, obj: dict, key: str, where: str):
        if key not in obj:
            self.fail(f"{where}.{key}".lstrip("."), "missing")
        return obj[key]

    def obj(self, v, where: str) -> dict:
        if not isinstance(v, dict):
            self.fail(where, f"must be an object, got {type(v).__name__}")
        return v

    def whole(self, v, where: str, low: int, high: int) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
            self.fail(where, f"must be a whole number {low}..{high}, got {str(v)[:40]!r}")
        return int(v)

    def number(self, v, where: str, low: float, high: float) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                or not low <= v <= high:
            self.fail(where, f"must be a number in {low:g}..{high:g}, got {str(v)[:40]!r}")
        return float(v)

    def text(self, v, where: str, max_len: int = 200) -> str:
        if not isinstance(v, str) or not 0 < len(v) <= max_len or any(
                ord(c) < 32 or 127 <= ord(c) < 160 for c in v):
            self.fail(where, f"must be text of 1..{max_len} printable characters, got "
                             f"{str(v)[:40]!r}")
        return v

    def ident(self, v, where: str) -> str:
        problem = id_problem(v)
        if problem:
            self.fail(where, f"{shown_id(v)} {problem}")
        return v

    def sha(self, v, where: str) -> str:
        if not isinstance(v, str) or not _SHA.fullmatch(v):
            self.fail(where, f"must be 'sha256:' and 64 hex digits, got {str(v)[:40]!r}")
        return v


def load_scenario_set(path: str | os.PathLike) -> ScenarioSet:
    """Read and check a scenario set file.

    Raises:
        DataError: not readable, not JSON, another format, or a field missing or malformed
            (named as a JSON path, e.g. ``scenarios[3].twin.seed``).
    """
    from cobev.scenarios.twins import FAMILIES
    from cobev.scenarios.windows import WindowConfig

    path = Path(path)
    doc = read_json(path, MAX_BYTES, "a scenario_set.json written by cobev evaluate")
    r = _Reader(path)
    r.obj(doc, "the file")
    fmt = r.get(doc, "format", "")
    if fmt != FORMAT:
        r.fail("format", f"is {str(fmt)[:40]!r}, not {FORMAT!r}")
    scenes = r.get(doc, "scenes", "")
    if not isinstance(scenes, list) or not scenes:
        r.fail("scenes", "must be a non-empty list of scene names")
    scenes = [r.text(s, f"scenes[{i}]") for i, s in enumerate(scenes)]
    if len(set(scenes)) != len(scenes):
        r.fail("scenes", "names a scene twice")
    win = r.obj(r.get(doc, "window", ""), "window")
    wcfg = WindowConfig()
    window = (r.whole(r.get(win, "obs_frames", "window"), "window.obs_frames", 1, 10**6),
              r.whole(r.get(win, "plan_frames", "window"), "window.plan_frames", 1, 10**6))
    if window != (wcfg.obs_frames, wcfg.plan_frames):
        r.fail("window", f"{window[0]} observed + {window[1]} planned frames; this cobev cuts "
                         f"{wcfg.obs_frames} + {wcfg.plan_frames}")
    coll = r.obj(r.get(doc, "collection", ""), "collection")
    collection = {}
    for s in scenes:
        c = r.obj(r.get(coll, s, "collection"), f"collection.{s}")
        fails = r.obj(r.get(c, "failures", f"collection.{s}"), f"collection.{s}.failures")
        collection[s] = WindowCounts(
            *(r.whole(r.get(c, f, f"collection.{s}"), f"collection.{s}.{f}", 0, 10**12)
              for f in _COUNTS),
            failures={r.text(k, f"collection.{s}.failures"):
                      r.whole(v, f"collection.{s}.failures.{k}", 0, 10**12)
                      for k, v in fails.items()})
    config = r.obj(doc.get("collect_config", {}), "collect_config")
    version = doc.get("cobev_version", "")
    version = r.text(version, "cobev_version", 100) if version else ""
    items = r.get(doc, "scenarios", "")
    if not isinstance(items, list):
        r.fail("scenarios", "must be a list")
    entries, seen = [], {}
    kinds = ("natural", "natural-resolvable", *(f"twin-{f}" for f in FAMILIES), "original")
    for i, item in enumerate(items):
        w = f"scenarios[{i}]"
        e = r.obj(item, w)
        scene = r.text(r.get(e, "scene", w), f"{w}.scene")
        if scene not in scenes:
            r.fail(f"{w}.scene", f"{shown_id(scene)} is not one of the set's scenes")
        recording = r.text(r.get(e, "recording", w), f"{w}.recording")
        frame0 = r.whole(r.get(e, "frame0", w), f"{w}.frame0", 0, LIMITS.max_frame)
        ego = r.ident(r.get(e, "ego", w), f"{w}.ego")
        sups = r.get(e, "supporters", w)
        if not isinstance(sups, list) or len(sups) > wcfg.max_comm:
            r.fail(f"{w}.supporters", f"must be a list of at most {wcfg.max_comm} track ids")
        sups = tuple(r.ident(s, f"{w}.supporters[{j}]") for j, s in enumerate(sups))
        if len(set(sups)) != len(sups) or ego in sups:
            r.fail(f"{w}.supporters", "names a track twice (or the ego)")
        kind = r.get(e, "kind", w)
        if kind not in kinds:
            r.fail(f"{w}.kind", f"is {str(kind)[:40]!r}, not one of {', '.join(kinds)}")
        # A twin's original window holds no hidden danger; every other kind is critical.
        lo, hi = (0, 0) if kind == "original" else (1, 10**6)
        n_unseen = r.whole(r.get(e, "n_collide_unseen", w), f"{w}.n_collide_unseen", lo, hi)
        data = r.obj(r.get(e, "data", w), f"{w}.data")
        if not data:
            r.fail(f"{w}.data", "must name the files the scenario reads")
        data = {r.text(k, f"{w}.data", 500): r.sha(v, f"{w}.data.{k}") for k, v in data.items()}
        twin = _twin(r, r.get(e, "twin", w), f"{w}.twin", recording, FAMILIES)
        if (twin is None) != (not kind.startswith("twin-")) or (
                twin is not None and kind != f"twin-{twin.family}"):
            r.fail(f"{w}.kind", f"{kind} does not match twin "
                                f"{'null' if twin is None else twin.family}")
        key = (scene, twin.scored_as if twin else recording, frame0, ego)
        if key in seen:
            r.fail(w, f"the same scenario as scenarios[{seen[key]}]")
        seen[key] = i
        entries.append(SetEntry(scene, recording, frame0, ego, sups, kind, n_unseen, data, twin))
    return ScenarioSet(tuple(scenes), tuple(entries), collection, window, config, version)


def _twin(r: _Reader, t, where: str, recording: str, families) -> TwinRecord | None:
    if t is None:
        return None
    r.obj(t, where)
    family = r.get(t, "family", where)
    if family not in families:
        r.fail(f"{where}.family", f"is {str(family)[:40]!r}, not one of {', '.join(families)}")
    scored_as = r.get(t, "scored_as", where)
    if scored_as not in (f"{recording}+aug", f"{recording}+aug-{family}"):
        r.fail(f"{where}.scored_as", f"must be {recording}+aug or {recording}+aug-{family}, "
                                     f"got {str(scored_as)[:60]!r}")
    size = r.get(t, "occluder_size_m", where)
    if not isinstance(size, list) or len(size) != 2:
        r.fail(f"{where}.occluder_size_m", "must be [length, width] in metres")
    otype = r.text(r.get(t, "occluder_type", where), f"{where}.occluder_type", 40)
    params = r.obj(r.get(t, "parameters", where), f"{where}.parameters")
    return TwinRecord(
        family, r.whole(r.get(t, "base_seed", where), f"{where}.base_seed", 0, 2**63 - 1),
        r.whole(r.get(t, "seed", where), f"{where}.seed", 0, 2**63 - 1), scored_as,
        r.whole(r.get(t, "attempts", where), f"{where}.attempts", 0, 10**9),
        r.ident(r.get(t, "occluder_id", where), f"{where}.occluder_id"),
        r.ident(r.get(t, "pedestrian_id", where), f"{where}.pedestrian_id"), otype,
        tuple(r.number(x, f"{where}.occluder_size_m[{j}]", 0.1, 100.0)
              for j, x in enumerate(size)),
        r.number(r.get(t, "pedestrian_size_m", where), f"{where}.pedestrian_size_m", 0.1, 10.0),
        _json_value(params), r.sha(r.get(t, "tracks", where), f"{where}.tracks"))


# ------------------------------------------------------------------------------------ replay
def scenario_of(recording, entry: SetEntry, path: Path | str):
    """The ``Scenario`` of ``entry`` on ``recording`` (its recorded ego and supporters);
    ``DataError`` naming ``path`` and the entry when they do not fit the window."""
    from cobev.scenarios.windows import Scenario, WindowConfig, eligible_vehicles, window_frames

    cfg = WindowConfig()
    where = entry.where
    obs, plan = window_frames(entry.frame0, cfg)
    f0, f1 = recording.frame_range
    if obs[0] < f0 or plan[-1] > f1:
        raise DataError(f"{where}: the window {int(obs[0])}..{int(plan[-1])} leaves the "
                        f"recording (frames {f0}..{f1})", path)
    eligible = set(eligible_vehicles(recording, entry.frame0, cfg).tolist())
    idx = []
    for role, tid in (("ego", entry.ego), *(("supporter", s) for s in entry.supporters)):
        try:
            a = recording.index_of(tid)
        except KeyError:
            raise DataError(f"{where}: {role} {shown_id(tid)} is not a track of the "
                            "recording", path) from None
        if a not in eligible:
            raise DataError(f"{where}: {role} {shown_id(tid)} is not a vehicle present "
                            f"throughout frames {int(obs[0])}..{int(plan[-1])}", path)
        idx.append(a)
    comm = tuple(idx[1:])
    if list(comm) != sorted(comm):
        raise DataError(f"{where}: supporters must be in track order (as evaluate writes "
                        "them)", path)
    return Scenario(scene=recording.scene, recording=recording.name, frame0=entry.frame0,
                    ego=idx[0], ego_id=entry.ego, comm=comm, comm_ids=entry.supporters,
                    obs_frames=obs, plan_frames=plan)


def replay_recording(recording, roadmap, entries: Sequence[SetEntry], sim,
                     path: Path | str) -> Iterator[CriticalScenario]:
    """The ``CriticalScenario`` of each entry of one recording, rebuilt and checked
    (module docstring); ``DataError`` naming ``path`` and the entry on any difference."""
    from cobev.scenarios.augment import AugmentationError, apply_augmentation
    from cobev.scenarios.identify import identify
    from cobev.scenarios.twins import make_twin

    for e in entries:
        sc = scenario_of(recording, e, path)
        rec, aug = recording, None
        if e.twin is not None:
            t = e.twin
            try:
                aug = make_twin(recording, roadmap, sc, t.family, t.base_seed, sim)
            except AugmentationError as exc:
                raise DataError(f"{e.where}: the twin no longer builds ({exc}); the twin code "
                                "or the map changed since the set was written: regenerate "
                                "it", path) from None
            diff = t.differences(TwinRecord.of(aug, t.family, t.base_seed, t.scored_as))
            if diff:
                raise DataError(f"{e.where}: the rebuilt twin differs from the recorded one "
                                f"({'; '.join(diff[:4])}); the twin code changed since the set "
                                "was written: regenerate it", path)
            rec = apply_augmentation(recording, aug)
            sc = dataclasses.replace(sc, recording=t.scored_as)
        crit = identify(rec, sc, sim)
        kind = ("augmented" if aug is not None
                else "original" if e.kind == "original" else "identified")
        cs = CriticalScenario(rec, sc, kind, crit.n_collide_unseen,
                              family=e.twin.family if e.twin else "",
                              resolvable=crit.resolvable, augmentation=aug)
        got = (cs.table_kind, int(crit.n_collide_unseen))
        if got != (e.kind, e.n_collide_unseen):
            raise DataError(f"{e.where}: recorded as {e.kind} with {e.n_collide_unseen} "
                            f"candidates hitting an unseen agent, this cobev finds {got[0]} "
                            f"with {got[1]}; regenerate the set", path)
        yield cs
