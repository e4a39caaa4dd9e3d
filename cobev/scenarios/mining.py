"""Mining at scale (``cobev identify``): every window of every recording of a data root,
optionally with its augmented twin, streamed to ``criticality.csv``; Figure 4's histogram.

Work is split into tasks of up to ``chunk`` windows of one recording; each task loads its
recording once (cached per worker process) and returns rows. Rows are appended to the index as
tasks finish (resumable: rows already there, keyed by (scene, recording, frame0, ego_id,
augmented), are skipped) and the file is rewritten sorted by that key at the end, so the
process pool, a single process and Ray give byte-identical files.

The augmented twin of a window: an adversarial occluder blinds the window's ego (the occluder
crosses in front of the ego, so the ego cannot see the pedestrian while a supporter may) and an
adversarial pedestrian enters the ego's path, with a seed drawn from the window's identity. The
twin keeps the original ego and supporters. When no draw succeeds the twin row repeats the
original's numbers with ``aug_ok = 0`` (the window stays as it was in the augmented dataset).
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cobev.config import SimConfig
from cobev.scenarios.adversary import AdversaryConfig, generate_augmentation
from cobev.scenarios.augment import AugmentationError, apply_augmentation
from cobev.scenarios.candidates import CandidateConfig
from cobev.scenarios.identify import identify
from cobev.scenarios.windows import (
    WindowConfig,
    eligible_vehicles,
    make_scenario,
    scenario_rng,
    window_starts,
)

COLUMNS = (
    "scene", "recording", "frame0", "ego_id", "augmented", "comm_ids", "n_candidates",
    "n_collide", "n_collide_unseen", "unseen_collider_ids", "collider_ids", "resolvable_by",
    "n_resolvable", "aug_ok", "aug_attempts", "aug_error",
)


@dataclass(frozen=True)
class MiningConfig:
    """What ``mine`` computes.

    Attributes:
        window: window lengths, stride and supporter choice.
        candidates: the candidate set.
        sim: the sensor model.
        adversary: the augmentation generator.
        seed: base seed (supporters and augmentations are seeded per window from it).
        augment: also compute every window's augmented twin.
        max_windows: at most this many windows per recording, evenly spaced (None = all).
        chunk: windows per task.
    """

    window: WindowConfig = field(default_factory=WindowConfig)
    candidates: CandidateConfig = field(default_factory=CandidateConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    adversary: AdversaryConfig = field(default_factory=AdversaryConfig)
    seed: int = 0
    augment: bool = False
    max_windows: int | None = None
    chunk: int = 100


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


def run_task(task: tuple) -> list[dict]:
    """Rows for one task ``(root, scene, recording, [(frame0, ego_id, need_orig, need_aug)], cfg)``."""
    root_path, scene, rec_name, items, cfg = task
    recording, roadmap = _load(root_path, scene, rec_name)
    rows = []
    for frame0, ego_id, need_orig, need_aug in items:
        ego = recording.index_of(ego_id)
        sc = make_scenario(recording, frame0, ego, cfg.window, cfg.seed)
        crit = identify(recording, sc, cfg.sim, cfg.candidates)
        base = {**crit.to_row(), "aug_ok": "", "aug_attempts": "", "aug_error": ""}
        if need_orig:
            rows.append({**base, "augmented": 0})
        if need_aug:
            seed = int(scenario_rng(cfg.seed + 1, scene, rec_name, frame0, ego_id).integers(2**31))
            try:
                aug = generate_augmentation(recording, roadmap, ego_id, frame0, seed, cfg.sim,
                                            cfg.candidates, acfg=cfg.adversary, wcfg=cfg.window)
            except AugmentationError as err:
                msg = str(err).split("; all:")[0].split("most common reason: ")[-1]
                rows.append({**base, "augmented": 1, "aug_ok": 0,
                             "aug_attempts": cfg.adversary.max_attempts, "aug_error": msg})
                continue
            twin = identify(apply_augmentation(recording, aug), sc, cfg.sim, cfg.candidates)
            rows.append({**twin.to_row(), "augmented": 1, "aug_ok": 1,
                         "aug_attempts": aug.attempts, "aug_error": ""})
    return rows


def _key(row: dict) -> tuple:
    return (row["scene"], row["recording"], int(row["frame0"]), str(row["ego_id"]),
            int(row["augmented"]))


def read_index(path: Path) -> list[dict]:
    """Rows of an index file (a torn last line from an interrupted run is dropped)."""
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            return []
        return [dict(zip(header, r, strict=True)) for r in reader if len(r) == len(header)]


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


def _results(tasks, workers: int, engine: str, address: str | None):
    """Yield the row lists of the tasks as they finish."""
    if engine == "ray":
        import ray

        started = not ray.is_initialized()
        if started:
            kw = {"address": address} if address else {"num_cpus": workers}
            ray.init(include_dashboard=False, log_to_driver=False, **kw)
        try:
            remote = ray.remote(run_task)
            pending = [remote.remote(t) for t in tasks]
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                yield ray.get(ready[0])
        finally:
            if started:
                ray.shutdown()
    elif engine == "process" and workers > 1 and len(tasks) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            for fut in as_completed([pool.submit(run_task, t) for t in tasks]):
                yield fut.result()
    elif engine in ("process", "serial"):
        for t in tasks:
            yield run_task(t)
    else:
        raise ValueError(f"unknown engine {engine!r}; choose 'process' or 'ray'")


def mine(
    root_path: str | Path,
    out_dir: str | Path,
    scenes: list[str] | None = None,
    cfg: MiningConfig | None = None,
    workers: int | None = None,
    engine: str = "process",
    address: str | None = None,
    progress: bool = True,
) -> Path:
    """Mine a data root into ``out_dir/criticality.csv`` (+ histogram.csv/.png); resumable.

    Raises:
        ValueError: an unknown scene (the message lists the root's scenes) or engine.
    """
    from tqdm import tqdm

    cfg = MiningConfig() if cfg is None else cfg

    from cobev.data.root import DataRoot

    root = DataRoot(root_path)
    have = root.scenes()
    scenes = list(have) if not scenes else list(scenes)
    unknown = [s for s in scenes if s not in have]
    if unknown:
        raise ValueError(f"unknown scene(s) {unknown} in data root {root_path}; scenes: {have}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    index = out / "criticality.csv"
    rows = read_index(index)
    done = {_key(r) for r in rows}
    tasks = plan_tasks(root, str(Path(root_path).resolve()), scenes, cfg, done)
    total = sum(int(o) + int(a) for t in tasks for _, _, o, a in t[3])
    workers = max(1, int(workers or os.cpu_count() or 1))
    # The rows kept from an earlier run are written back first (a torn last line is dropped).
    with open(index, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
        with tqdm(total=total, desc="identify", unit="row", disable=not progress) as bar:
            for batch in _results(tasks, workers, engine, address):
                writer.writerows(batch)
                fh.flush()
                bar.update(len(batch))
    finalize(out)
    return index


def finalize(out_dir: str | Path) -> None:
    """Rewrite the index sorted and deduplicated, then write histogram.csv and histogram.png."""
    out = Path(out_dir)
    index = out / "criticality.csv"
    rows = {_key(r): r for r in read_index(index)}
    ordered = [rows[k] for k in sorted(rows)]
    tmp = index.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(ordered)
    tmp.replace(index)
    from cobev.scenarios.histogram import write_histogram

    write_histogram(ordered, out)
