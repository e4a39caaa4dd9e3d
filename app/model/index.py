"""The scenario index of a data root: read from an identify output, or mined on the fly.

``cobev identify`` writes ``criticality.csv`` (one row per window and per augmented twin). A root
without one gets a quick index: :func:`quick_rows` mines a few evenly spaced windows per
recording with their augmented twins (``cobev.scenarios.mining.window_rows``, the same rows as
``cobev identify --augment --max-windows N``), streaming rows as they come (one recording
loaded at a time, so the first rows come within seconds on a new root); the finished index is
written under the cache dir (``$COBEV_CACHE`` or ``~/.cache/cobev``, beside the synthetic root),
never into the data root, so the next start reads it at once. The cache folder's name holds the
fingerprint of the inputs (every map and track file's SHA-256): data changed in place is mined
again. The cached index carries a content fingerprint of its own files (``cobev.data.stamp``,
written last) that is checked on use: an index changed after it was written is mined again,
with a warning. A recording that fails to load is skipped and named (``skipped.json`` in the
cache; the dashboard shows each as a browser notification).
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from cobev.data.errors import DataError
from cobev.data.names import file_name
from cobev.data.stamp import stamp_problem, write_stamp
from cobev.scenarios.augment import REQUIRED_CHECKS
from cobev.scenarios.mining import COLUMNS, MiningConfig, finalize, recording_windows, window_rows
from cobev.scenarios.windows import WindowConfig

log = logging.getLogger("cobev.app")

#: Windows mined per recording for a quick index (each with its augmented twin).
QUICK_WINDOWS = 40
_VERSION = "dashboard-index-v1"


def cache_base() -> Path:
    """``$COBEV_CACHE`` or ``~/.cache/cobev`` (where ``default_data_root`` lives too)."""
    base = os.environ.get("COBEV_CACHE")
    return Path(base) if base else Path.home() / ".cache" / "cobev"


def quick_config(window: WindowConfig, seed: int, max_windows: int = QUICK_WINDOWS,
                 occluder: str = "parallel") -> MiningConfig:
    """The mining config of a quick index (twins of family ``occluder``: the catalog's)."""
    return MiningConfig(window=window, seed=seed, augment=True, max_windows=max_windows, chunk=1,
                        occluder=occluder)


def quick_index_dir(root_path: str | Path, cfg: MiningConfig) -> Path:
    """The cache folder of a root's quick index, keyed by the root's path, the config and the
    fingerprint of its inputs (the SHA-256 of every map and track file), so data changed in
    place is mined again instead of reusing the old index."""
    from cobev.data import DataRoot
    from cobev.data.fingerprint import code_version, data_fingerprint

    root = Path(root_path).resolve()
    try:
        data = data_fingerprint(DataRoot(root))
    except (DataError, OSError) as exc:  # unlistable: its own key, never a good root's
        data = {"unlistable": str(exc)}
    # The required augmentation checks are in the key: changing them changes which twins exist.
    tag = (f"{_VERSION}|{code_version()}|{root}|{cfg.max_windows}|{cfg.seed}|{cfg.window}|"
           f"{cfg.candidates}|{cfg.occluder}|{','.join(REQUIRED_CHECKS)}|{json.dumps(data, sort_keys=True)}")
    digest = hashlib.sha1(tag.encode()).hexdigest()[:12]
    out = cache_base() / "dashboard-index" / f"{file_name(root.name)}-{digest}"
    _discard_if_changed(out)
    return out


def _discard_if_changed(out_dir: Path) -> None:
    """Remove a cached index whose content fingerprint (``cobev.data.stamp``, written last by
    :func:`save_rows`) does not match its files, with a warning, so that it is mined again: a
    file changed, removed or added since it was written, or no fingerprint at all."""
    if not out_dir.is_dir() or (problem := stamp_problem(out_dir, _VERSION)) is None:
        return
    log.warning("cached scenario index %s: %s; mining it again", out_dir, problem)
    stale = out_dir.with_name(f".{out_dir.name}.stale-{os.getpid()}")
    try:
        os.replace(out_dir, stale)  # gone at once; a reader never sees half of it
    except OSError:
        stale = out_dir
    shutil.rmtree(stale, ignore_errors=True)


def _skip(root_path: str, what: str, exc: Exception, skipped: list) -> None:
    """Log a skipped recording (the dashboard turns the record into a browser notification)."""
    message = str(exc)
    skipped.append([what, message])
    log.warning("skipped recording %s of %s: %s", what, root_path, message,
                extra={"cobev_skipped": (str(Path(root_path).resolve()), what, message)})


#: Recordings skipped by the last quick index of each cache folder: {folder: [[name, why]]}.
_SKIPPED: dict[Path, list] = {}


def quick_rows(
    root,
    root_path: str,
    cfg: MiningConfig,
    load: Callable[[str, str], object] | None = None,
    load_map: Callable[[str], object] | None = None,
) -> Iterator[tuple[list[dict], float]]:
    """Yield (rows of one window, fraction done) as they are mined, progressively: a recording
    is loaded only when its first window is due (the first rows come after one recording, not
    after all of them), and windows are interleaved across recordings (round k mines the k-th
    window of each), so every scene shows up early. The rows are those of ``cobev identify
    --augment --max-windows N`` (``cobev.scenarios.mining.window_rows``). ``load`` /
    ``load_map`` (default: ``root.load`` / ``root.map``) read a recording and a scene's map,
    so a catalog can share its own cache. A recording that does not load (a ``DataError``) or
    whose window fails is skipped with a ``cobev_skipped`` warning; the rest stays usable.
    The fraction done counts ``cfg.max_windows`` windows for each recording not loaded yet."""
    load = load or root.load
    load_map = load_map or root.map
    skipped = _SKIPPED.setdefault(quick_index_dir(root_path, cfg), [])
    skipped.clear()
    names: list[tuple[str, str]] = []
    for scene in root.scenes():
        try:
            names += [(scene, r) for r in root.recordings(scene)]
        except DataError as exc:
            _skip(root_path, f"{scene}/*", exc, skipped)
    per_rec: list[list] = []  # [scene, name, recording, roadmap, windows, failed]
    done = tried = 0

    def fraction() -> float:
        unloaded = len(names) - tried
        guess = cfg.max_windows if cfg.max_windows is not None else QUICK_WINDOWS
        total = sum(len(p[4]) for p in per_rec) + unloaded * guess
        return min(1.0, done / total) if total else 1.0

    def mine(p: list, k: int) -> list[dict] | None:
        scene, rec_name, rec, roadmap, wins, _ = p
        f0, eid = wins[k]
        try:
            return window_rows(rec, roadmap, scene, rec_name, [(f0, eid, True, True)], cfg)
        except Exception as exc:  # noqa: BLE001 - one bad recording must not stop the index
            p[5] = True
            _skip(root_path, f"{scene}/{rec_name}", exc, skipped)
            return None

    for scene, rec_name in names:  # round 0: load each recording, mine its first window
        tried += 1
        try:
            rec = load(scene, rec_name)
            roadmap = load_map(scene)
        except DataError as exc:
            _skip(root_path, f"{scene}/{rec_name}", exc, skipped)
            continue
        wins = [(f0, str(rec.track_ids[e])) for f0, e in recording_windows(rec, cfg)]
        p = [scene, rec_name, rec, roadmap, wins, False]
        per_rec.append(p)
        if wins:
            rows = mine(p, 0)
            done += 1
            if rows is not None:
                yield rows, fraction()
    for k in range(1, max((len(p[4]) for p in per_rec), default=0)):
        for p in per_rec:
            if k < len(p[4]) and not p[5]:
                rows = mine(p, k)
                done += 1
                if rows is not None:
                    yield rows, fraction()


def save_rows(rows: list[dict], out_dir: Path) -> Path | None:
    """Write ``criticality.csv`` (+ Figure 4's histogram) into ``out_dir`` atomically; None
    (and a warning) when the cache dir is not writable."""
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=out_dir.parent, prefix=f".{out_dir.name}.tmp-"))
        with open(tmp / "criticality.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)
        finalize(tmp)
        if _SKIPPED.get(out_dir):
            (tmp / "skipped.json").write_text(json.dumps(_SKIPPED[out_dir], indent=1))
        write_stamp(tmp, _VERSION)  # last: the content fingerprint checked on every use
        if out_dir.exists():
            shutil.rmtree(out_dir, ignore_errors=True)
        os.replace(tmp, out_dir)
        return out_dir / "criticality.csv"
    except OSError as exc:
        log.warning("could not cache the scenario index in %s: %s", out_dir, exc)
        return None


def skipped_recordings(root_path: str | Path, catalog) -> list[tuple[str, str]]:
    """(recording, reason) of every recording the root's quick index skipped (also when the
    index came from the cache)."""
    cfg = quick_config(catalog.window, catalog.seed, catalog.quick_windows, catalog.occluder)
    out_dir = quick_index_dir(root_path, cfg)
    found = list(_SKIPPED.get(out_dir, []))
    try:
        found += json.loads((out_dir / "skipped.json").read_text())
    except (OSError, ValueError):
        pass
    return list(dict.fromkeys((str(a), str(b)) for a, b in found))


def read_numbered(path: Path) -> list[tuple[int, dict]]:
    """(1-based line of the row's end, row) of every row of an index CSV (header: line 1).

    Raises:
        DataError: the file cannot be read as CSV (naming it and the line).
    """
    out = []
    try:
        with open(path, newline="", encoding="utf-8", errors="replace") as fh:
            reader = csv.DictReader(fh)
            for row in reader:
                out.append((reader.line_num, row))
    except csv.Error as exc:
        raise DataError(f"not a readable index ({exc})", path, len(out) + 2) from None
    except OSError as exc:
        raise DataError(f"cannot read the index ({exc.strerror or exc})", path) from None
    return out


def read_rows(path: Path) -> list[dict]:
    return [row for _, row in read_numbered(path)]


def scenes_in(path: Path) -> set[str]:
    return {row.get("scene", "") for row in read_rows(path)}
