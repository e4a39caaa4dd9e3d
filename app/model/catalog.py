"""What the dashboard can open: data roots (or in-memory scenes) and their scenario index.

A :class:`Catalog` is shared by every client of a server and never changes what it loaded
(recordings, maps and regenerated twins are computed once and kept). The scenario index ranks
scenarios by criticality (``Criticality.n_collide_unseen``, the x axis of Figure 4). It is read
from an identify output (``criticality.csv`` in a results folder, the root, or under
``<root>/identify/``) when present; else a data root gets a quick index mined on the fly with
augmented twins (:mod:`cobev_app.model.index`, cached under the cache dir) and an in-memory
source has every window identified. Rows stream in while the index is built (``snapshot``,
``wait_change``; ``first_batch_ready`` once the first ``first_batch`` rows are in): they only
ever extend the index, so what a client has open never changes under it.
An augmented twin is regenerated when opened (``twin``) from the seed ``cobev identify`` used.
A root exported by the dashboard (``scenario.json``, :mod:`cobev_app.model.reopen`) is pinned:
its index is that one scenario, and the tracks its ``augmentation.json`` added are placed agents
again (``opened``), never data (no supporter candidate or ego among them).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from cobev.data import DataError, DataRoot, Recording, RoadMap
from cobev.data.bounds import LIMITS
from cobev.data.names import id_problem, inside, shown_id
from cobev.export.crime import CRIME_COLUMNS
from cobev.scenarios import Augmentation, AugmentationError
from cobev.scenarios.augment import apply_augmentation
from cobev.scenarios.identify import identify
from cobev.scenarios.twins import FAMILIES, make_twin
from cobev.scenarios.windows import WindowConfig, make_scenario, make_scenarios
from cobev_app.model import index as idx
from cobev_app.model import reopen
from cobev_app.model.edits import placed_from_augmentation

log = logging.getLogger("cobev.app")

#: Rows of an index still being built after which the dashboard picks its opening scenario.
FIRST_BATCH = 24
#: The twin family of the dashboard's quick index: ``parallel``, not the project's default
#: ``crossing``. Measured (docs/results.md): beside a crossing occluder the blind ego brakes
#: for the vehicle crossing ahead in 90-98% of twins and hits the hidden pedestrian in 1.5-6%,
#: so those twins seldom show what the dashboard is for; beside a parallel truck in 39-51%.
QUICK_OCCLUDER = "parallel"


#: A ``crime_note`` is shown cut at this many characters.
MAX_NOTE_CHARS = 300


@dataclass(frozen=True)
class Measures:
    """commonroad-crime's measures of a window (the ``crime_*`` columns of ``criticality.csv``,
    ``cobev.export.crime``: the ego's recorded planning window).

    Attributes:
        dce_m: distance of closest encounter, metres (>= 0; ``inf`` when no agent was
            measured); None when not computed.
        ttce_s: time to that closest encounter, seconds (>= 0 or ``inf``); None when not
            computed.
        dce_agent: the track id of the closest encounter ("" when none).
        ttc_s: the smallest time to collision, seconds (``inf``: no agent on the ego's lane has
            one); None when not computed.
        ttc_agent: its track id ("" when ``inf``).
        note: "" when computed; else why not (the file's words, cut at
            :data:`MAX_NOTE_CHARS`).
    """

    dce_m: float | None = None
    ttce_s: float | None = None
    dce_agent: str = ""
    ttc_s: float | None = None
    ttc_agent: str = ""
    note: str = ""

    @property
    def computed(self) -> bool:
        return self.dce_m is not None


@dataclass(frozen=True)
class ScenarioEntry:
    """One row of the index.

    Attributes:
        source: index of the data source in the catalog.
        scene, recording, frame0, ego_id: the scenario's identity.
        comm_ids: its seeded supporters.
        n_collide_unseen: candidates that hit an agent the ego never saw (criticality).
        n_collide: candidates that hit anything.
        augmented: the source holds an augmentation (``augmentation.json``) or the row says so.
        n_resolvable: colliding candidates some supporter can see the obstacle of.
        twin: the row is an augmented twin to regenerate when opened (a mined index row with
            ``aug_ok`` = 1; False for a root that already holds its augmentation).
        origin: where the row came from (``".../criticality.csv, line 7"``; "" for a row
            mined here), for the notice when it turns out not to open.
        family: a twin row's occluder family (``occluder`` column: ``crossing``,
            ``parallel``); "" when the index does not say (the catalog's ``occluder`` then).
        crime: the row's commonroad-crime measures (:class:`Measures`); None when the index
            has no ``crime_*`` columns (an identify output written before them, a row mined
            here without them). Not part of the row's identity.
    """

    source: int
    scene: str
    recording: str
    frame0: int
    ego_id: str
    comm_ids: tuple[str, ...]
    n_collide_unseen: int
    n_collide: int
    augmented: bool = False
    n_resolvable: int = 0
    twin: bool = False
    origin: str = field(default="", compare=False)
    family: str = ""
    crime: Measures | None = field(default=None, compare=False)

    @property
    def label(self) -> str:
        aug = " [aug]" if self.augmented else ""
        return (
            f"{self.n_collide_unseen:2d} | {self.scene}/{self.recording} f{self.frame0} "
            f"ego {self.ego_id}{aug}"
        )


class InMemorySource:
    """Scenes held in memory (tests, synthetic previews): scene -> (RoadMap, {name: Recording})."""

    def __init__(
        self, scenes: dict[str, tuple[RoadMap, dict[str, Recording]]], name: str = "memory"
    ):
        self._scenes = scenes
        self.name = name
        self.path: Path | None = None

    def scenes(self) -> list[str]:
        return sorted(self._scenes)

    def recordings(self, scene: str) -> list[str]:
        return sorted(self._scenes[scene][1])

    def load(self, scene: str, recording: str) -> Recording:
        return self._scenes[scene][1][recording]

    def map(self, scene: str) -> RoadMap:
        return self._scenes[scene][0]


class Catalog:
    """Data sources, their loaded recordings and maps, and the ranked scenario index.

    Args:
        sources: data root paths, ``DataRoot`` objects or ``InMemorySource`` objects.
        window: how recordings are cut into scenarios.
        seed: supporter and twin seed (same as ``cobev identify``).
        results: folders written by ``cobev identify --out`` / ``cobev evaluate --out``
            (``criticality.csv``, ``histogram.png``, ``table.md``), searched before the roots.
        quick_windows: windows per recording of a quick index.
        first_batch: rows after which the index is usable while it is still being built
            (:attr:`first_batch_ready`: the opening scenario is chosen from them, once).
        occluder: the twin family of a quick index, and of twin rows whose index does not
            name theirs (:data:`QUICK_OCCLUDER`).
    """

    def __init__(
        self,
        sources,
        window: WindowConfig | None = None,
        seed: int = 0,
        results=(),
        quick_windows: int = idx.QUICK_WINDOWS,
        first_batch: int = FIRST_BATCH,
        occluder: str = QUICK_OCCLUDER,
    ) -> None:
        self.sources = [DataRoot(s) if isinstance(s, (str, Path)) else s for s in sources]
        if not self.sources:
            raise ValueError("the dashboard needs at least one data source")
        self.window = window if window is not None else WindowConfig()
        self.results = [Path(r) for r in results]
        self.seed = seed
        self.quick_windows = quick_windows
        if occluder not in FAMILIES:
            raise ValueError(f"occluder must be one of {', '.join(FAMILIES)}, got {occluder!r}")
        self.occluder = occluder
        self.first_batch = max(1, int(first_batch))
        self._lock = threading.RLock()
        self._build_lock = threading.Lock()
        self._changed = threading.Condition()
        self._recordings: dict[tuple[int, str, str], Recording] = {}
        self._maps: dict[tuple[int, str], RoadMap] = {}
        self._twins: dict[ScenarioEntry, Augmentation | None] = {}
        self._exported: dict[int, tuple[reopen.Pinned | None, list[Augmentation]]] = {}
        self._entries: list[ScenarioEntry] | None = None
        self._partial: list[ScenarioEntry] = []
        self._index_dirs: list[Path] = []
        self.version = 0
        self.progress = 0.0
        self._refused: set[tuple] = set()  # results files refused and logged once
        #: (title, body) of every row or source the index skipped, in order.
        self.notices: list[tuple[str, str]] = []
        self._listeners: list[Callable[[str, str], None]] = []

    # ------------------------------------------------------------------ notices
    def on_notice(self, listener: Callable[[str, str], None]) -> None:
        """Call ``listener(title, body)`` for every notice from now on (and the ones so far)."""
        with self._lock:
            self._listeners.append(listener)
            past = list(self.notices)
        for title, body in past:
            listener(title, body)

    def notice(self, title: str, body: str) -> None:
        """Record a notice (a skipped row or source) and tell the listeners."""
        log.warning("%s: %s", title, body)
        with self._lock:
            self.notices.append((title, body))
            listeners = list(self._listeners)
        for listener in listeners:
            try:
                listener(title, body)
            except Exception:  # noqa: BLE001 - a listener's failure is not the index's
                log.exception("notice listener failed")

    def drop(self, entry: ScenarioEntry, reason: str) -> None:
        """Take ``entry`` out of the index (it does not open: ``reason``) and say so."""
        with self._changed:
            found = entry in self._partial or (self._entries is not None and entry in self._entries)
            self._partial = [e for e in self._partial if e != entry]
            if self._entries is not None:
                self._entries = [e for e in self._entries if e != entry]
            self.version += 1
            self._changed.notify_all()
        if found:
            where = f"{entry.origin}: " if entry.origin else ""
            self.notice(f"Skipped scenario {entry.scene}/{entry.recording} f{entry.frame0} "
                        f"ego {entry.ego_id}", f"{where}{reason}")

    # ------------------------------------------------------------------ data
    def load(self, source: int, scene: str, recording: str) -> Recording:
        key = (source, scene, recording)
        with self._lock:
            if key not in self._recordings:
                self._recordings[key] = self.sources[source].load(scene, recording)
            return self._recordings[key]

    def map(self, source: int, scene: str) -> RoadMap:
        with self._lock:
            if (source, scene) not in self._maps:
                self._maps[(source, scene)] = self.sources[source].map(scene)
            return self._maps[(source, scene)]

    def twin(self, entry: ScenarioEntry) -> Augmentation | None:
        """The augmentation of an augmented twin row, regenerated with the seed ``cobev
        identify`` drew for it (None for an original row, or when it does not regenerate)."""
        if not entry.twin:
            return None
        with self._lock:
            if entry not in self._twins:
                rec = self.load(entry.source, entry.scene, entry.recording)
                # The project's one twin rule (cobev.scenarios.twins.make_twin, the seed derived
                # from the base seed and the window) on the window's own supporters: the twin
                # `cobev identify --augment` and `cobev evaluate` scored.
                try:
                    sc = make_scenario(rec, entry.frame0, rec.index_of(entry.ego_id),
                                       self.window, self.seed)
                    aug = make_twin(rec, self.map(entry.source, entry.scene), sc,
                                    entry.family or self.occluder, self.seed,
                                    wcfg=self.window)
                except (AugmentationError, ValueError) as exc:
                    log.warning("twin of %s did not regenerate: %s", entry.label, exc)
                    aug = None
                self._twins[entry] = aug
            return self._twins[entry]

    def exported(self, source: int) -> tuple[reopen.Pinned | None, list[Augmentation]]:
        """(``scenario.json``, ``augmentation.json``) of a data root (None, [] when absent;
        read once)."""
        with self._lock:
            if source not in self._exported:
                path = getattr(self.sources[source], "path", None)
                self._exported[source] = ((reopen.read_pinned(path),
                                           reopen.read_augmentations(path))
                                          if path is not None else (None, []))
            return self._exported[source]

    def pinned(self, entry: ScenarioEntry) -> reopen.Pinned | None:
        """What ``scenario.json`` pins when ``entry`` is the scenario it names, else None."""
        pin = self.exported(entry.source)[0]
        key = (entry.scene, entry.recording, int(entry.frame0), entry.ego_id)
        return pin if pin is not None and pin.key == key else None

    def opened(self, entry: ScenarioEntry):
        """(base recording, placed agents) to open ``entry`` with: an exported root's added
        tracks stripped and placed again (``cobev_app.model.reopen.split_exported``), an
        augmented twin's regenerated ones placed, else the recording as stored and nothing
        placed."""
        rec = self.load(entry.source, entry.scene, entry.recording)
        pin, augs = self.exported(entry.source)
        if augs:
            return reopen.split_exported(rec, augs, pin)
        twin = self.twin(entry)
        return rec, (placed_from_augmentation(twin) if twin is not None else ())

    def is_augmented(self, source: int) -> bool:
        path = getattr(self.sources[source], "path", None)
        return path is not None and (Path(path) / "augmentation.json").is_file()

    def output_file(self, name: str) -> Path | None:
        """The first ``name`` in the results folders, the quick-index cache, then at or under
        ``identify/`` / ``evaluate/`` of each data root."""
        dirs = [(d, d) for d in list(self.results) + list(self._index_dirs)]
        for src in self.sources:
            if getattr(src, "path", None) is not None:
                root = Path(src.path)
                dirs += [(root, root), (root, root / "identify"), (root, root / "evaluate")]
        for base, d in dirs:
            if (d / name).is_file():
                why = output_refusal(d / name)
                if why is None and not _within(base, d / name):
                    why = f"it lies outside {base} (through a link)"
                if why is None:
                    return d / name
                self._refused_output(d / name, why)
        return None

    def _refused_output(self, path: Path, why: str) -> None:
        """Log a refused results file once (its size and time stamp); the dashboard forwards
        the record to every browser as a notification (``cobev_refused``)."""
        try:
            st = path.stat()
            key = (str(path), st.st_size, st.st_mtime_ns)
        except OSError:
            key = (str(path), None, None)
        with self._lock:
            told = self._refused
            if key in told:
                return
            told.add(key)
        log.warning("%s refused: %s", path, why,
                    extra={"cobev_refused": (id(self), f"{path.name} not shown", f"{path}: {why}")})

    def index_files(self, source: int) -> list[Path]:
        """Identify outputs covering a source (``criticality.csv`` in a results folder whose rows
        name its scenes, or at or under the root)."""
        path = getattr(self.sources[source], "path", None)
        found = [d / "criticality.csv" for d in self.results if (d / "criticality.csv").is_file()]
        if path is not None:
            found += [
                p
                for p in (
                    Path(path) / "criticality.csv",
                    Path(path) / "identify" / "criticality.csv",
                )
                if p.is_file()
            ]
        scenes = set(self.sources[source].scenes())
        return [f for f in found if scenes & idx.scenes_in(f)]

    # ------------------------------------------------------------------ index
    @property
    def ready(self) -> bool:
        return self._entries is not None

    @property
    def first_batch_ready(self) -> bool:
        """The index is complete, or holds at least ``first_batch`` rows already."""
        with self._changed:
            return self._entries is not None or len(self._partial) >= self.first_batch

    def entries(self, progress: Callable[[float], None] | None = None) -> list[ScenarioEntry]:
        """The ranked index (built once, by the first caller; the others wait for it)."""
        if self._entries is None:
            with self._build_lock:
                if self._entries is None:
                    self._build(progress)
        return self._entries

    def snapshot(self) -> list[ScenarioEntry]:
        """The ranked index as far as it is built (all of it once ``ready``)."""
        with self._changed:
            return list(self._entries if self._entries is not None else self._partial)

    def wait_change(self, version: int, timeout_s: float = 1.0) -> int:
        """Block until the index has grown past ``version`` (or is complete); the new version."""
        with self._changed:
            self._changed.wait_for(
                lambda: self.version != version or self._entries is not None, timeout_s
            )
            return self.version

    def _publish(self, rows: list[ScenarioEntry], progress: float, cb) -> None:
        added = {(e.source, t) for e in rows for t in reopen.added_ids(self.exported(e.source)[1])}
        rows = [e for e in rows if (e.source, e.ego_id) not in added]  # an added truck: no ego
        with self._changed:
            self._partial = sorted(self._partial + rows, key=rank_key)
            self.progress = progress
            self.version += 1
            self._changed.notify_all()
        if cb is not None:
            cb(progress)

    def _build(self, progress: Callable[[float], None] | None) -> None:
        t0 = time.monotonic()
        jobs = []
        try:
            for i, src in enumerate(self.sources):
                try:
                    jobs += self._build_source(i, src, progress)
                except Exception as exc:  # noqa: BLE001 - one bad source must not stop the index
                    log.exception("index of source %d failed", i)
                    self.notice(f"Skipped data source {_source_name(src)}", str(exc))
            for j, (i, scene, rec_name) in enumerate(jobs):
                try:
                    self._identify_recording(i, scene, rec_name)
                except Exception as exc:  # noqa: BLE001
                    log.exception("index of %s/%s failed", scene, rec_name)
                    self.notice(f"Skipped recording {scene}/{rec_name}", str(exc))
                self._publish([], (j + 1) / len(jobs), progress)
        finally:  # the index is complete whatever failed: no page waits for it forever
            with self._changed:
                self._entries = list(self._partial)
                self.progress = 1.0
                self.version += 1
                self._changed.notify_all()
        log.info("scenario index: %d rows in %.1f s", len(self._entries), time.monotonic() - t0)

    def _build_source(self, i: int, src, progress) -> list[tuple[int, str, str]]:
        """Index source ``i`` (its pinned scenario, an identify output or a quick index); the
        (source, scene, recording) jobs still to identify for an in-memory source."""
        files = self.index_files(i)
        if self.exported(i)[0] is not None:
            self._publish([self._pinned_entry(i)], 0.0, None)
        elif files:
            self._publish(self._file_entries(files[0], i, src), 0.0, None)
        elif getattr(src, "path", None) is not None:
            self._quick_index(i, src, progress)
        else:
            return [(i, sc, rec) for sc in src.scenes() for rec in src.recordings(sc)]
        return []

    def _file_entries(self, path: Path, i: int, src) -> list[ScenarioEntry]:
        """The rows of an identify output for source ``i``; each bad row skipped with a notice
        naming the file and its line."""
        out = []
        scenes = set(src.scenes())
        known: dict[str, set[str]] = {}
        for line, row in idx.read_numbered(path):
            if row.get("scene") not in scenes:
                continue
            try:
                if row["scene"] not in known:
                    known[row["scene"]] = set(src.recordings(row["scene"]))
                out.append(_row_entry(row, i, self.is_augmented(i), known[row["scene"]],
                                      path, line))
            except DataError as exc:
                self.notice(f"Skipped index row {path.name}, line {line}", str(exc))
        return out

    def _identify_recording(self, i: int, scene: str, rec_name: str) -> None:
        """Identify every window of one in-memory recording and publish the rows."""
        rec = self.load(i, scene, rec_name)
        rows = []
        for s in make_scenarios(rec, self.window, self.seed):
            c = identify(rec, s)
            rows.append(
                ScenarioEntry(
                    i,
                    scene,
                    rec_name,
                    int(s.frame0),
                    s.ego_id,
                    s.comm_ids,
                    c.n_collide_unseen,
                    c.n_collide,
                    self.is_augmented(i),
                    len({k for v in c.resolvable_by.values() for k in v}),
                )
            )
        self._publish(rows, self.progress, None)

    def _pinned_entry(self, i: int) -> ScenarioEntry:
        """The one row of a pinned root: its scenario, scored on the recording it holds."""
        pin, augs = self.exported(i)
        base, placed = reopen.split_exported(self.load(i, pin.scene, pin.recording), augs, pin)
        try:
            sc = make_scenario(base, pin.frame0, base.index_of(pin.ego_id), self.window, self.seed)
            on = tuple(sorted(base.index_of(c) for c in pin.comm_ids))
        except (KeyError, ValueError) as exc:
            raise DataError(f"the pinned scenario ({pin.scene}/{pin.recording} frame0 "
                            f"{pin.frame0} ego {pin.ego_id}) is not in the data: {exc}",
                            Path(self.sources[i].path) / "scenario.json") from None
        rec = base
        for p in placed:  # the session's recording: base agents first, then the added ones
            rec = apply_augmentation(rec, p.augmentation(pin.ego_id, pin.frame0))
        c = identify(rec, replace(sc, comm=on, comm_ids=tuple(str(base.track_ids[a]) for a in on)))
        return ScenarioEntry(i, pin.scene, pin.recording, int(pin.frame0), pin.ego_id,
                             sc.comm_ids, c.n_collide_unseen, c.n_collide, bool(augs),
                             len({k for v in c.resolvable_by.values() for k in v}))

    def _quick_index(self, i: int, src, progress) -> None:
        """Read the cached quick index of a data root, or mine it (streaming: rows are published
        as each window is mined) and cache it once it is complete (written atomically, so an
        interrupted build leaves no index that a later start would trust)."""
        cfg = idx.quick_config(self.window, self.seed, self.quick_windows, self.occluder)
        out = idx.quick_index_dir(src.path, cfg)
        scenes = set(src.scenes())
        if (out / "criticality.csv").is_file():
            self._index_dirs.append(out)
            self._publish(
                _entries(idx.read_rows(out / "criticality.csv"), i, False, scenes), 1.0, progress
            )
            return
        rows_all: list[dict] = []
        mined = idx.quick_rows(src, str(Path(src.path).resolve()), cfg,
                               load=lambda scene, rec: self.load(i, scene, rec),
                               load_map=lambda scene: self.map(i, scene))
        for rows, frac in mined:
            rows_all += rows
            self._publish(_entries(rows, i, False, scenes), frac, progress)
        if idx.save_rows(rows_all, out) is not None:
            self._index_dirs.append(out)

    def filtered(self, scene: str = "all", kind: str = "all") -> list[ScenarioEntry]:
        """Entries of one scene (or all) and kind (``all``, ``original``, ``augmented``)."""
        rows = self.snapshot()
        if scene != "all":
            rows = [e for e in rows if e.scene == scene]
        if kind != "all":
            rows = [e for e in rows if e.augmented == (kind == "augmented")]
        return rows

    def scene_names(self) -> list[str]:
        return sorted({sc for src in self.sources for sc in src.scenes()})


def rank_key(e: ScenarioEntry) -> tuple:
    return (
        -e.n_collide_unseen,
        -e.n_resolvable,
        -e.n_collide,
        e.source,
        e.scene,
        e.recording,
        e.frame0,
        e.ego_id,
        e.augmented,
    )


def _source_name(src) -> str:
    path = getattr(src, "path", None)
    return str(path) if path is not None else "in memory"


def _count(row: dict, column: str, path, line, default=None) -> int:
    value = row.get(column)
    text = "" if value is None else str(value).strip()
    if not text and default is not None:
        return default
    try:
        value = int(text)
    except ValueError:
        raise DataError(f"{shown_id(text)} is not a whole number", path, line, column) from None
    if not 0 <= value <= LIMITS.max_frame:
        raise DataError(f"{value} is outside 0..{LIMITS.max_frame}", path, line, column)
    return value


def _row_entry(
    row: dict, source: int, augmented: bool, recordings: set[str] | None = None,
    path: Path | None = None, line: int | None = None,
) -> ScenarioEntry:
    """One row of a ``Criticality.to_row`` CSV (``cobev identify`` output) as an entry.

    Raises:
        DataError: a recording the source does not hold, an id that is not an id, a count or
            frame that is not a whole number in range (naming ``path``, ``line`` and the column).
    """
    if recordings is not None and row.get("recording") not in recordings:
        raise DataError(f"recording {shown_id(row.get('recording'))} is not in scene "
                        f"{shown_id(row.get('scene'))} of the data", path, line, "recording")
    ego = row.get("ego_id")
    comm = tuple(c for c in str(row.get("comm_ids") or "").split(";") if c)  # None / "": none
    for column, value in [("ego_id", ego)] + [("comm_ids", c) for c in comm]:
        problem = id_problem(value)
        if problem is not None:
            raise DataError(f"{shown_id(value)} {problem}", path, line, column)
    aug_row = str(row.get("augmented", "")).lower() in ("1", "true")
    ok = str(row.get("aug_ok", "1")).strip() not in ("0", "False", "false")
    return ScenarioEntry(
        source,
        row["scene"],
        str(row["recording"]),
        _count(row, "frame0", path, line),
        str(ego),
        comm,
        _count(row, "n_collide_unseen", path, line),
        _count(row, "n_collide", path, line, 0),
        augmented or aug_row,
        _count(row, "n_resolvable", path, line, 0),
        twin=aug_row and ok and not augmented,
        origin=f"{path}, line {line}" if path is not None else "",
        family=_family(row, path, line) if aug_row else "",
        crime=_measures(row, path, line),
    )


def _measure(text: dict, column: str, path, line) -> float:
    """A crime column as a float: a non-negative number or ``inf`` (no NaN, nothing below 0)."""
    value = text[column]
    if not value:
        raise DataError("is empty, and crime_note gives no reason", path, line, column)
    try:
        x = float(value)
    except ValueError:
        raise DataError(f"{shown_id(value)} is not a number", path, line, column) from None
    if math.isnan(x):
        raise DataError("NaN is not a measure", path, line, column)
    if x < 0:
        raise DataError(f"{shown_id(value)} is negative", path, line, column)
    return x


def _measure_agent(text: dict, column: str, value: float, of: str, path, line) -> str:
    """The agent of a measure: an id when the measure is finite, "" when it is ``inf``."""
    agent = text[column]
    if math.isinf(value):
        if agent:
            raise DataError(f"names agent {shown_id(agent)} but {of} is inf", path, line,
                            column)
        return ""
    problem = id_problem(agent)
    if problem is not None:
        raise DataError(f"{shown_id(agent)} {problem}", path, line, column)
    return agent


def _measures(row: dict, path, line) -> Measures | None:
    """The ``crime_*`` columns of a row (None when the file has none of them).

    Raises:
        DataError: a measure that is not a number >= 0 or ``inf``, a finite measure without a
            valid agent id, an ``inf`` one with an agent, a measure missing without a
            ``crime_note``, or measures beside a note saying they were not computed.
    """
    if all(row.get(c) is None for c in CRIME_COLUMNS):
        return None
    text = {c: str(row.get(c) or "").strip() for c in CRIME_COLUMNS}
    note = text["crime_note"]
    if note:
        given = [c for c in CRIME_COLUMNS if c != "crime_note" and text[c]]
        if given:
            raise DataError(f"{shown_id(text[given[0]])} given, but crime_note says the "
                            "measures were not computed", path, line, given[0])
        cut = note if len(note) <= MAX_NOTE_CHARS else note[:MAX_NOTE_CHARS] + "..."
        return Measures(note=cut)
    dce = _measure(text, "crime_dce_m", path, line)
    ttce = _measure(text, "crime_ttce_s", path, line)
    ttc = _measure(text, "crime_ttc_s", path, line)
    return Measures(
        dce, ttce, _measure_agent(text, "crime_dce_agent", dce, "crime_dce_m", path, line),
        ttc, _measure_agent(text, "crime_ttc_agent", ttc, "crime_ttc_s", path, line),
    )


def _family(row: dict, path, line) -> str:
    value = str(row.get("occluder") or "").strip()
    if value and value not in FAMILIES:
        raise DataError(f"{shown_id(value)} is not an occluder family ({', '.join(FAMILIES)})",
                        path, line, "occluder")
    return value


def _entries(
    rows: list[dict], source: int, augmented: bool, scenes: set[str]
) -> list[ScenarioEntry]:
    """Rows of an index the dashboard mined itself (``cobev_app.model.index``) for ``scenes``."""
    return [_row_entry(row, source, augmented) for row in rows if row.get("scene") in scenes]


#: Results files the dashboard reads (``output_file``): their largest size in bytes, and a
#: PNG's largest width and height in pixels, read from its header before anything decodes it
#: (a 20000 x 20000 ``histogram.png`` would cost 1.2 GB decoded).
OUTPUT_MAX_BYTES = {".md": 1 << 20, ".png": 16 << 20}
OUTPUT_DEFAULT_MAX_BYTES = 16 << 20
PNG_MAX_SIDE = 4096
PNG_MAX_PIXELS = 4096 * 4096
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_refusal(head: bytes) -> str | None:
    """Why the PNG whose first bytes are ``head`` is refused (None: its header is a PNG of at
    most ``PNG_MAX_SIDE`` pixels a side and ``PNG_MAX_PIXELS`` in all)."""
    if len(head) < 24 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        return "not a PNG image"
    w, h = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    if w < 1 or h < 1 or w > PNG_MAX_SIDE or h > PNG_MAX_SIDE or w * h > PNG_MAX_PIXELS:
        return (f"{w} x {h} pixels, over the {PNG_MAX_SIDE} x {PNG_MAX_SIDE} the dashboard "
                "shows")
    return None


def _within(base: Path, path: Path) -> bool:
    """``path`` resolves inside ``base`` (resolved too: a folder the user gave may be a link)."""
    try:
        inside(base, path.relative_to(base).as_posix())
    except ValueError:
        return False
    return True


def output_refusal(path: Path) -> str | None:
    """Why a results file is refused (None: a regular file, not a link, within
    ``OUTPUT_MAX_BYTES`` and, a PNG, within the pixel bounds of :func:`png_refusal`). A link
    could name any file of the machine: the dashboard reads only the folders it was given."""
    limit = OUTPUT_MAX_BYTES.get(path.suffix.lower(), OUTPUT_DEFAULT_MAX_BYTES)
    if path.is_symlink():
        return "a symbolic link (the dashboard reads only the folders it was started with)"
    try:
        size = path.stat().st_size
        if size > limit:
            return f"{size} bytes, over the {limit} the dashboard reads"
        if path.suffix.lower() == ".png":
            with open(path, "rb") as fh:
                return png_refusal(fh.read(24))
    except OSError as exc:
        return f"not readable ({exc.strerror or exc})"
    return None
