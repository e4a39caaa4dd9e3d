"""The scenario index of a data root: read from an identify output, or mined on the fly.

``cobev identify`` writes ``criticality.csv`` (one row per window and per augmented twin). A root
without one gets a quick index: :func:`quick_rows` mines a few evenly spaced windows per
recording with their augmented twins (``cobev.scenarios.mining.run_task``, the same rows as
``cobev identify --augment --max-windows N``), streaming rows as they come; the finished index is
written under the cache dir (``$COBEV_CACHE`` or ``~/.cache/cobev``, beside the synthetic root),
never into the data root, so the next start reads it at once.
"""

from __future__ import annotations

import csv
import hashlib
import logging
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from cobev.scenarios.augment import REQUIRED_CHECKS
from cobev.scenarios.mining import COLUMNS, MiningConfig, finalize, recording_windows, run_task
from cobev.scenarios.windows import WindowConfig, scenario_rng

log = logging.getLogger("cobev.app")

#: Windows mined per recording for a quick index (each with its augmented twin).
QUICK_WINDOWS = 40
_VERSION = "dashboard-index-v1"


def cache_base() -> Path:
    """``$COBEV_CACHE`` or ``~/.cache/cobev`` (where ``default_data_root`` lives too)."""
    base = os.environ.get("COBEV_CACHE")
    return Path(base) if base else Path.home() / ".cache" / "cobev"


def quick_config(window: WindowConfig, seed: int, max_windows: int = QUICK_WINDOWS) -> MiningConfig:
    return MiningConfig(window=window, seed=seed, augment=True, max_windows=max_windows, chunk=1)


def quick_index_dir(root_path: str | Path, cfg: MiningConfig) -> Path:
    """The cache folder of a root's quick index (keyed by the root's path and the config)."""
    root = Path(root_path).resolve()
    # The required augmentation checks are in the key: changing them changes which twins exist.
    tag = (f"{_VERSION}|{root}|{cfg.max_windows}|{cfg.seed}|{cfg.window}|{cfg.candidates}|"
           f"{','.join(REQUIRED_CHECKS)}")
    digest = hashlib.sha1(tag.encode()).hexdigest()[:12]
    return cache_base() / "dashboard-index" / f"{root.name}-{digest}"


def twin_seed(seed: int, scene: str, recording: str, frame0: int, ego_id: str) -> int:
    """The augmentation seed ``cobev identify`` uses for a window's twin (mining.run_task)."""
    return int(scenario_rng(seed + 1, scene, recording, frame0, ego_id).integers(2**31))


def quick_rows(root, root_path: str, cfg: MiningConfig) -> Iterator[tuple[list[dict], float]]:
    """Yield (rows of one window, fraction done); windows interleaved across recordings so
    every scene shows up early."""
    per_rec = []
    for scene in root.scenes():
        for rec_name in root.recordings(scene):
            rec = root.load(scene, rec_name)
            wins = [(f0, str(rec.track_ids[e])) for f0, e in recording_windows(rec, cfg)]
            per_rec.append((scene, rec_name, wins))
    order = [
        (scene, rec_name, w[k])
        for k in range(max((len(w) for _, _, w in per_rec), default=0))
        for scene, rec_name, w in per_rec
        if k < len(w)
    ]
    for j, (scene, rec_name, (f0, eid)) in enumerate(order):
        rows = run_task((root_path, scene, rec_name, [(f0, eid, True, True)], cfg))
        yield rows, (j + 1) / len(order)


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
        if out_dir.exists():
            shutil.rmtree(out_dir, ignore_errors=True)
        os.replace(tmp, out_dir)
        return out_dir / "criticality.csv"
    except OSError as exc:
        log.warning("could not cache the scenario index in %s: %s", out_dir, exc)
        return None


def read_rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def scenes_in(path: Path) -> set[str]:
    return {row.get("scene", "") for row in read_rows(path)}
