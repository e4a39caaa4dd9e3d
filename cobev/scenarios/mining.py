"""Mining at scale (``cobev identify``): every window of every recording of a data root,
optionally with its augmented twin, streamed to ``criticality.csv``; Figure 4's histogram.

Work is split into tasks of up to ``chunk`` windows of one recording; each task loads its
recording once (cached per worker process) and returns rows. Rows are appended to the index as
tasks finish and the file is rewritten sorted by (scene, recording, frame0, ego_id, augmented)
at the end, so the process pool, a single process and Ray give byte-identical files.

Resume: ``.cobev-identify.json`` beside the index records the fingerprint of the inputs (every
data file's SHA-256, the config with its seed, the scenes, the stage's code version). A rerun
keeps the rows already there only when the fingerprint matches; a mismatch is an error (or,
with ``force``, a fresh start), never a merge. A torn last line (a kill, a full disk) or a row
with missing or non-integer counts is dropped and redone. Ctrl-C keeps every finished row,
including those of the tasks in flight.

The augmented twin of a window: ``cobev.scenarios.twins.make_twin`` (the project's one twin
rule, the one ``cobev evaluate`` and the dashboard call) with the occluder family
``MiningConfig.occluder`` (``crossing`` by default: a vehicle crossing the ego's view ahead hides
a pedestrian who then meets its recorded path; ``parallel``: a truck beside the path), seeded
from the window's identity. The twin keeps the original ego and supporters. When no placement
passes (or the window is not eligible) the twin row repeats the original's numbers with
``aug_ok = 0`` and the reason in ``aug_error`` (the window stays as it was in the augmented
dataset).

With ``MiningConfig.crime`` (``cobev identify`` sets it unless ``--no-crime``) the critical rows
(``n_collide_unseen > 0``, original or twin) also get commonroad-crime's measures of the ego's
recorded planning window, the columns :data:`cobev.export.crime.CRIME_COLUMNS`; every other row
has them empty with the reason in ``crime_note`` (not critical, measures off, the ``[crime]``
extra not installed, or what crime raised).
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cobev.config import SimConfig
from cobev.export.crime import CRIME_COLUMNS, crime_columns, crime_status, empty_row
from cobev.scenarios.augment import AugmentationError, apply_augmentation
from cobev.scenarios.candidates import CandidateConfig
from cobev.scenarios.identify import identify
from cobev.scenarios.twins import FAMILIES, make_twin
from cobev.scenarios.windows import (
    WindowConfig,
    eligible_vehicles,
    make_scenario,
    window_starts,
)

COLUMNS = (
    "scene", "recording", "frame0", "ego_id", "augmented", "comm_ids", "n_candidates",
    "n_collide", "n_collide_unseen", "unseen_collider_ids", "collider_ids", "resolvable_by",
    "n_resolvable", "aug_ok", "aug_attempts", "aug_error", "occluder", *CRIME_COLUMNS,
)
#: The note of the crime columns when ``MiningConfig.crime`` is off.
CRIME_OFF = "not computed: criticality measures not asked for (MiningConfig.crime = False, cobev identify --no-crime)"


@dataclass(frozen=True)
class MiningConfig:
    """What ``mine`` computes.

    Attributes:
        window: window lengths, stride and supporter choice.
        candidates: the candidate set.
        sim: the sensor model.
        occluder: the twins' occluder family (``cobev.scenarios.twins.FAMILIES``).
        seed: base seed (supporters and twins are seeded per window from it).
        augment: also compute every window's augmented twin.
        max_windows: at most this many windows per recording, evenly spaced (None = all).
        chunk: windows per task.
        crime: fill the commonroad-crime columns (``cobev.export.crime``) of the critical rows
            (``n_collide_unseen > 0``; about 0.2 s each, too slow for every window); without the
            ``[crime]`` extra they stay empty with a note saying so.
    """

    window: WindowConfig = field(default_factory=WindowConfig)
    candidates: CandidateConfig = field(default_factory=CandidateConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    occluder: str = "crossing"
    seed: int = 0
    augment: bool = False
    max_windows: int | None = None
    chunk: int = 100
    crime: bool = False

    def __post_init__(self) -> None:
        if self.occluder not in FAMILIES:
            raise ValueError(f"MiningConfig.occluder must be one of {', '.join(FAMILIES)}, got "
                             f"{self.occluder!r}")


def recording_windows(recording, cfg: MiningConfig) -> list[tuple[int, int]]:
    """(frame0, ego agent index) of every window, capped per recording by ``max_windows``."""
    out = []
    for f0 in window_starts(recording, cfg.window):
        out.extend((int(f0), int(e)) for e in eligible_vehicles(recording, int(f0), cfg.window))
    if cfg.max_windows is not None and len(out) > cfg.max_windows:
        pick = np.unique(np.linspace(0, len(out) - 1, max(cfg.max_windows, 0)).round().astype(int))
        out = [out[i] for i in pick]
    return out


_CACHE: dict = {}


def _load(root_path: str, scene: str, rec_name: str):
    key = (root_path, scene, rec_name)
    if key not in _CACHE:
        from cobev.data.root import DataRoot

        if len(_CACHE) > 4:
            _CACHE.clear()
        root = DataRoot(root_path)
        _CACHE[key] = (root.load(scene, rec_name), root.map(scene))
    return _CACHE[key]


#: Set when a task was cut short by Ctrl-C in this process (its finished rows are returned).
_STOPPED = [False]


def run_task(task: tuple) -> list[dict]:
    """Rows for one task ``(root, scene, recording, [(frame0, ego_id, need_orig, need_aug)], cfg)``.

    Ctrl-C inside a task returns the rows finished so far (and marks this process stopped), so
    an interrupted worker still hands back every finished row.
    """
    rows: list[dict] = []
    try:
        _fill_rows(task, rows)
    except KeyboardInterrupt:
        _STOPPED[0] = True
    return rows


def _fill_rows(task: tuple, rows: list[dict]) -> None:
    root_path, scene, rec_name, items, cfg = task
    recording, roadmap = _load(root_path, scene, rec_name)
    window_rows(recording, roadmap, scene, rec_name, items, cfg, rows)


def window_rows(recording, roadmap, scene: str, rec_name: str, items, cfg: MiningConfig,
                rows: list[dict] | None = None) -> list[dict]:
    """The rows of ``items`` (``[(frame0, ego_id, need_orig, need_aug)]``) of a recording that
    is already loaded (what :func:`run_task` computes after loading it), appended to ``rows``
    as each finishes; ``rows``."""
    rows = [] if rows is None else rows

    def crime(rec, sc, crit) -> dict:
        if not cfg.crime:
            return empty_row(CRIME_OFF)
        return crime_columns(rec, roadmap, sc, crit.n_collide_unseen > 0)

    for frame0, ego_id, need_orig, need_aug in items:
        ego = recording.index_of(ego_id)
        sc = make_scenario(recording, frame0, ego, cfg.window, cfg.seed)
        crit = identify(recording, sc, cfg.sim, cfg.candidates)
        base = {**crit.to_row(), "aug_ok": "", "aug_attempts": "", "aug_error": "",
                "occluder": ""}
        if need_orig:
            base.update(crime(recording, sc, crit))
            rows.append({**base, "augmented": 0})
        if need_aug:
            try:
                aug = make_twin(recording, roadmap, sc, cfg.occluder, cfg.seed, cfg.sim,
                                cand=cfg.candidates, wcfg=cfg.window)
            except AugmentationError as err:
                msg = str(err).split(": ", 1)[-1]
                if not need_orig:
                    base.update(crime(recording, sc, crit))
                rows.append({**base, "augmented": 1, "aug_ok": 0, "occluder": cfg.occluder,
                             "aug_attempts": int(err.numbers.get("tried", 0)), "aug_error": msg})
                continue
            rec2 = apply_augmentation(recording, aug)
            twin = identify(rec2, sc, cfg.sim, cfg.candidates)
            rows.append({**twin.to_row(), "augmented": 1, "aug_ok": 1,
                         "aug_attempts": aug.attempts, "aug_error": "", "occluder": cfg.occluder,
                         **crime(rec2, sc, twin)})
    return rows


def _key(row: dict) -> tuple:
    return (row["scene"], row["recording"], int(row["frame0"]), str(row["ego_id"]),
            int(row["augmented"]))


_INT_COLUMNS = ("frame0", "augmented", "n_candidates", "n_collide", "n_collide_unseen",
                "n_resolvable")


def _complete(row: dict) -> bool:
    """A row every column of which is present and whose counts are integers."""
    try:
        return all(int(row[c]) >= 0 for c in _INT_COLUMNS) and bool(row["scene"])
    except (KeyError, TypeError, ValueError):
        return False


def read_index(path: Path) -> list[dict]:
    """The complete rows of an index file.

    A row is kept only when its line ends in a newline (a kill or a full disk tears the last
    line, in any field) and it has every column with integer counts; torn rows are dropped and
    redone by a resume.
    """
    if not path.is_file():
        return []
    data = path.read_bytes()
    if not data.endswith(b"\n"):
        data = data[: data.rfind(b"\n") + 1]  # the torn tail (no newline yet)
    reader = csv.reader(io.StringIO(data.decode("utf-8", "replace"), newline=""))
    header = next(reader, None)
    if header is None:
        return []
    rows = (dict(zip(header, r, strict=True)) for r in reader if len(r) == len(header))
    return [r for r in rows if _complete(r)]


def plan_tasks(root, root_path: str, scenes: list[str], cfg: MiningConfig, done: set) -> list[tuple]:
    """Tasks for every window whose rows are not in ``done``."""
    tasks = []
    for scene in scenes:
        for rec_name in root.recordings(scene):
            recording = root.load(scene, rec_name)
            items = []
            for f0, ego in recording_windows(recording, cfg):
                eid = str(recording.track_ids[ego])
                need_o = (scene, rec_name, f0, eid, 0) not in done
                need_a = cfg.augment and (scene, rec_name, f0, eid, 1) not in done
                if need_o or need_a:
                    items.append((f0, eid, need_o, need_a))
            for i in range(0, len(items), cfg.chunk):
                tasks.append((root_path, scene, rec_name, items[i:i + cfg.chunk], cfg))
    return tasks


def _drain(tasks, workers: int, engine: str, address: str | None, write) -> bool:
    """Run ``tasks``, calling ``write(rows)`` as each finishes; True when Ctrl-C stopped it.

    On Ctrl-C the tasks not started are cancelled and the ones in flight are waited for (a
    worker that got the Ctrl-C too returns its finished rows), so every finished row is written.
    """
    if engine == "ray":
        return _drain_ray(tasks, workers, address, write)
    if engine not in ("process", "serial"):
        raise ValueError(f"unknown engine {engine!r}; choose 'process' or 'ray'")
    if engine == "serial" or workers <= 1 or len(tasks) <= 1:
        _STOPPED[0] = False
        for t in tasks:
            write(run_task(t))
            if _STOPPED[0]:
                return True
        return False
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [pool.submit(run_task, t) for t in tasks]
        written: set = set()
        try:
            for fut in as_completed(futures):
                write(fut.result())
                written.add(fut)
            return False
        except KeyboardInterrupt:
            for f in futures:
                f.cancel()
            for f in futures:  # a batch cut mid-write is written again: finalize dedups by key
                if f in written or f.cancelled():
                    continue
                try:
                    write(f.result())
                except Exception:  # noqa: BLE001 - a worker killed by the Ctrl-C: redone on resume
                    pass
            return True


def _drain_ray(tasks, workers: int, address: str | None, write) -> bool:
    import ray

    started = not ray.is_initialized()
    if started:
        kw = {"address": address} if address else {"num_cpus": workers}
        ray.init(include_dashboard=False, log_to_driver=False, **kw)
    try:
        remote = ray.remote(run_task)
        pending = [remote.remote(t) for t in tasks]
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                write(ray.get(ready[0]))
            return False
        except KeyboardInterrupt:
            ready, _ = ray.wait(pending, num_returns=len(pending), timeout=0)
            for ref in ready:
                write(ray.get(ref))
            return True
    finally:
        if started:
            ray.shutdown()


#: Code version of the identify stage (in the fingerprint: a new version never resumes old rows).
MINING_VERSION = "identify-v4"


def index_fingerprint(root, scenes: list[str], cfg: MiningConfig) -> dict:
    """What an index depends on: the stage version, the config (the seed included; not the
    chunk size, which changes no row), the scenes and the SHA-256 of every input file."""
    import dataclasses

    from cobev.data.fingerprint import code_version, data_fingerprint, fingerprint

    config = (dataclasses.replace(cfg, chunk=0), sorted(scenes))
    crime = f" crime {crime_status()[0] or 'absent'}" if cfg.crime else ""
    return fingerprint("identify", f"{MINING_VERSION} cobev {code_version()}{crime}", config,
                       data_fingerprint(root, scenes))


#: The files ``mine`` writes into its output folder (``--force`` clears them).
OUTPUTS = ("criticality.csv", "histogram.csv", "histogram.png")
MANIFEST = ".cobev-identify.json"


def _start_or_resume(out: Path, fp: dict, force: bool) -> list[dict]:
    """Rows to keep from an earlier run in ``out`` (after checking its fingerprint)."""
    import json

    from cobev.data.fingerprint import differences

    index, manifest = out / "criticality.csv", out / MANIFEST
    if force:
        for name in (*OUTPUTS, MANIFEST):
            if (out / name).is_file() and not (out / name).is_symlink():
                (out / name).unlink()
        return []
    if not index.exists() and not manifest.exists():
        return []
    try:
        old = json.loads(manifest.read_text())["fingerprint"]
    except (OSError, ValueError, KeyError, TypeError):
        raise ValueError(f"{out} holds {index.name} without a readable {MANIFEST} (the record "
                         "of its inputs), so it cannot be resumed safely; pass --force to start "
                         "afresh or choose another --out") from None
    diff = differences(old, fp)
    if diff:
        raise ValueError(f"{out} holds rows of another run ({'; '.join(diff)}); resuming would "
                         "mix them. Pass --force to start afresh or choose another --out")
    return read_index(index)


def _write_manifest(out: Path, fp: dict, status: str) -> None:
    import json
    import tempfile

    fd, tmp = tempfile.mkstemp(dir=out, prefix=f"{MANIFEST}.", suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump({"command": "identify", "status": status, "files": list(OUTPUTS),
                   "fingerprint": fp}, fh, indent=1)
    os.replace(tmp, out / MANIFEST)


def mine(
    root_path: str | Path,
    out_dir: str | Path,
    scenes: list[str] | None = None,
    cfg: MiningConfig | None = None,
    workers: int | None = None,
    engine: str = "process",
    address: str | None = None,
    progress: bool = True,
    force: bool = False,
) -> Path:
    """Mine a data root into ``out_dir/criticality.csv`` (+ histogram.csv/.png); resumable.

    ``out_dir/.cobev-identify.json`` records the inputs' fingerprint (:func:`index_fingerprint`).
    A rerun into the same folder resumes only when the fingerprint matches (rows already there
    are kept, torn rows redone); any difference raises ``ValueError`` naming it, and
    ``force=True`` starts afresh instead. Ctrl-C keeps every finished row, writes the sorted
    index and histogram, then re-raises ``KeyboardInterrupt``.

    Raises:
        ValueError: an unknown scene (the message lists the root's scenes) or engine, or a
            fingerprint mismatch without ``force``.
    """
    from tqdm import tqdm

    cfg = MiningConfig() if cfg is None else cfg

    from cobev.data.root import DataRoot

    root = DataRoot(root_path)
    have = root.require_scenes()
    scenes = list(have) if not scenes else list(scenes)
    unknown = [s for s in scenes if s not in have]
    if unknown:
        raise ValueError(f"unknown scene(s) {unknown} in data root {root_path}; scenes: {have}")
    if engine not in ("process", "serial", "ray"):
        raise ValueError(f"unknown engine {engine!r}; choose 'process' or 'ray'")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    index = out / "criticality.csv"
    fp = index_fingerprint(root, scenes, cfg)
    rows = _start_or_resume(out, fp, force)
    done = {_key(r) for r in rows}
    tasks = plan_tasks(root, str(Path(root_path).resolve()), scenes, cfg, done)
    total = sum(int(o) + int(a) for t in tasks for _, _, o, a in t[3])
    workers = max(1, int(workers or os.cpu_count() or 1))
    # The kept rows are written back atomically first; new rows are appended as tasks finish.
    _write_rows(index, rows)
    _write_manifest(out, fp, "partial")
    with open(index, "a", newline="") as fh, \
            tqdm(total=total, desc="identify", unit="row", disable=not progress) as bar:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")

        def write(batch: list[dict]) -> None:
            writer.writerows(batch)
            fh.flush()
            bar.update(len(batch))

        stopped = _drain(tasks, workers, engine, address, write)
    finalize(out)
    if stopped:
        n = len(read_index(index))
        raise KeyboardInterrupt(f"{n} finished rows kept in {index}; rerun the same command to "
                                "resume")
    _write_manifest(out, fp, "complete")
    return index


def _write_rows(index: Path, rows: list[dict]) -> None:
    tmp = index.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(index)


def finalize(out_dir: str | Path) -> None:
    """Rewrite the index sorted and deduplicated, then write histogram.csv and histogram.png."""
    out = Path(out_dir)
    index = out / "criticality.csv"
    rows = {_key(r): r for r in read_index(index)}
    ordered = [rows[k] for k in sorted(rows)]
    _write_rows(index, ordered)
    from cobev.scenarios.histogram import write_histogram

    write_histogram(ordered, out)
