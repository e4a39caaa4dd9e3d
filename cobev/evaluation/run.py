"""``cobev evaluate`` end to end: collect critical scenarios, score every method, write tables.

One job per recording (collect its critical scenarios, identified and augmented twins, then run
every registered method on each through ``cobev.pipeline``); jobs run in this process, on a
process pool (``workers > 1``) or on Ray (``engine="ray"``). Every job is a pure function of
(root, scene, recording, configs), so the outputs are identical across engines and worker
counts; results are gathered in (scene, recording) order. Each scenario's decisions become a
compact record in the job (``cobev.evaluation.metrics.ScenarioRecord``: top-k, progress, hard
braking, what the chosen plan hits, its kind); only records cross the process pool or Ray.
Table 1 is written pooled and per location (scene), one row set per kind of scenario
(``cobev.evaluation.table1``), and Figure 4's headline per location: the share of windows with
a candidate hitting an agent the ego never saw, original and after augmentation.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from cobev.data.names import file_name
from cobev.evaluation.collect import (
    CollectConfig,
    WindowCounts,
    cap_critical,
    critical_in_recording,
    window_key,
)
from cobev.evaluation.metrics import record_of
from cobev.evaluation.scenario import evaluate_scenario
from cobev.evaluation.scenario_set import FILE_NAME as SET_FILE
from cobev.evaluation.table1 import aggregate, kind_counts, markdown, plot, write_csv
from cobev.pipeline import PipelineSettings, StageCache


@dataclasses.dataclass(frozen=True)
class Job:
    """One recording to evaluate.

    Attributes:
        root: data root path.
        scene, recording: what to load.
        cap: at most this many critical scenarios from it (None: all collected).
        methods: the ``--method`` values (``cobev.pipeline.plugins.MethodSpec``) every
            process registers before scoring.
        entry_points: also register the installed ``cobev.methods`` entry points.
        replay: the scenario set entries of this recording to score instead of collecting
            (``cobev.evaluation.scenario_set``), or None.
        set_path: the scenario set file (named in errors), with ``replay``.
    """

    root: str
    scene: str
    recording: str
    cap: int | None
    methods: tuple = ()
    entry_points: bool = False
    replay: tuple | None = None
    set_path: str = ""


def _original_of_critical(cs) -> tuple[bool, tuple]:
    sc = cs.scenario
    return cs.kind == "original", window_key(sc.scene, sc.recording, sc.frame0, sc.ego_id)


def _original_of_pair(pair) -> tuple[bool, tuple]:
    record = pair[0]
    return record.kind == "original", window_key(*record.key)


def run_job(job: Job, settings: PipelineSettings, ccfg: CollectConfig):
    """(ScenarioRecords, WindowCounts, scenario set entries without their ``data``) of one
    recording (``cobev.evaluation.metrics``, ``cobev.evaluation.scenario_set``)."""
    import torch

    from cobev.data.root import DataRoot
    from cobev.evaluation.scenario_set import SetEntry, replay_recording
    from cobev.pipeline import METHODS
    from cobev.pipeline.plugins import load_methods

    torch.set_num_threads(1)
    load_methods(job.methods, job.entry_points, quiet=True)  # a worker: what the parent loaded
    root = DataRoot(Path(job.root))
    rec = root.load(job.scene, job.recording)
    try:
        roadmap = root.map(job.scene)
    except Exception:  # noqa: BLE001 - a scene without a usable map is evaluated unaugmented
        roadmap = None
    counts = WindowCounts()
    if job.replay is not None:
        crit = list(replay_recording(rec, roadmap, job.replay, settings.sim, job.set_path))
    else:
        crit = list(critical_in_recording(rec, roadmap, ccfg, settings.sim, counts))
    crit = cap_critical(crit, job.cap, _original_of_critical)
    out, entries = [], []
    keys = list(METHODS)
    for cs in crit:
        cache = StageCache()
        r = evaluate_scenario(cs.recording, cs.scenario, settings, methods=keys, cache=cache)
        out.append(record_of(cs, r, settings, cache))
        if job.replay is None:
            entries.append(SetEntry.of(cs, job.recording, ccfg.seed, {}))
    return out, counts, list(job.replay) if job.replay is not None else entries


def _run_all(jobs, settings: list, ccfg, workers: int, engine: str, progress: bool):
    if engine == "ray":
        import ray

        if not ray.is_initialized():
            ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
        remote = ray.remote(run_job)
        return ray.get([remote.remote(j, s, ccfg) for j, s in zip(jobs, settings, strict=True)])
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint)
        try:
            return list(pool.map(run_job, jobs, settings, [ccfg] * len(jobs)))
        except KeyboardInterrupt:
            _stop_pool(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    out = []
    for j, s in zip(jobs, settings, strict=True):
        out.append(run_job(j, s, ccfg))
        if progress:
            print(f"  {j.scene}/{j.recording}: {len(out[-1][0])} scenarios", flush=True)
    return out


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the parent (a terminal sends SIGINT to the whole process
    group): no worker prints a ``KeyboardInterrupt`` traceback; the parent stops them."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool(pool) -> None:
    """Ctrl-C in the parent: drop the queued jobs and end the running workers now (their jobs
    are pure; nothing of theirs is kept)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # shutdown forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)


def _write_table(records, out: Path, title: str, settings: PipelineSettings, ccfg) -> list:
    out.mkdir(parents=True, exist_ok=True)
    rows = aggregate(records, seed=settings.seed, horizon=10, grid=settings.sim.grid.size,
                     tie_rule=settings.tie_rule)
    write_csv(rows, out / "table.csv")
    n_aug = sum(r.twin for r in records)
    counts = kind_counts(records)
    desc = (f"forecaster {settings.forecaster}, strategy {settings.extraction}, rule "
            f"{settings.selection}, pose noise {settings.pose_noise_m} m / "
            f"{settings.pose_noise_deg} deg, latency {settings.latency_ms} ms, seed {settings.seed}, "
            f"ties {settings.tie_rule}")
    per_kind = ", ".join(f"{k} {n} (+{u} unavoidable)" for k, (n, u) in counts.items() if n or u)
    head = (f"# Table 1{': ' + title if title else ''}\n\n{len(records)} communication-critical "
            f"scenarios ({len(records) - n_aug} identified, {n_aug} augmented); scored per kind: "
            f"{per_kind or 'none'}; {desc}.")
    unscored = {k: u for k, (n, u) in counts.items() if not n}
    (out / "table.md").write_text(markdown(rows, head, unscored) if rows
                                  else head + "\n\nNo scenarios scored.\n")
    if rows:
        plot(rows, out / "table.png", title or "Table 1")
    return rows


def figure4_rows(per_scene: dict[str, WindowCounts]) -> list[dict]:
    """Per location: share of windows critical originally and after augmentation (in percent),
    and the augmentation's success on eligible windows."""
    rows = []
    for scene, c in per_scene.items():
        rows.append({
            "scene": scene, "windows": c.windows, "critical": c.critical,
            "critical_pct": 100.0 * c.critical / c.windows if c.windows else math.nan,
            "eligible_tried": c.eligible, "augmented": c.augmented,
            "augmentation_success_pct": 100.0 * c.augmented / c.eligible if c.eligible else math.nan,
            "twins_critical": c.twins_critical,
            "critical_after_augmentation_pct":
                100.0 * c.twins_critical / c.eligible if c.eligible else math.nan,
            "failures": dict(c.failures),
        })
    return rows


def run_evaluation(root, scenes, settings: PipelineSettings, ccfg: CollectConfig, out: Path,
                   title: str = "", progress: bool = True, workers: int = 1,
                   engine: str = "process", max_per_location: int | None = None,
                   weights_by_scene: dict[str, str] | None = None, methods: Sequence = (),
                   entry_points: bool = False, scenario_set=None,
                   scenario_set_path: str | Path = "") -> list:
    """Evaluate and write ``table.{csv,md,png}`` (pooled), ``<scene>/table.*`` per location,
    ``figure4.{csv,md}``, ``criticality.csv``, ``scenarios.json`` and ``scenario_set.json``
    (the frozen set of what was scored, ``cobev.evaluation.scenario_set``).

    ``weights_by_scene`` gives each location its own forecaster weights (leave-one-location-
    out: the model that never trained on that location); other locations use ``settings``'.
    ``methods`` (``--method`` values) and ``entry_points`` name the rows from outside that
    every job registers (``cobev.pipeline.plugins.load_methods``). ``scenario_set`` (a
    loaded ``ScenarioSet``, read from ``scenario_set_path``) scores exactly its scenarios, in
    its order, instead of collecting (``scenes``, ``ccfg``'s selection and
    ``max_per_location`` are then the set's); its Figure 4 counts are the set's collection.
    """
    from cobev.data.fingerprint import code_version, data_fingerprint
    from cobev.evaluation.scenario_set import ScenarioSet
    from cobev.pipeline.plugins import external_methods, load_methods

    t0 = time.perf_counter()
    notices = load_methods(methods, entry_points)
    by_scene = weights_by_scene or {}
    if scenario_set is not None:
        scenario_set.check_root(root, scenario_set_path)
        scenes = list(scenario_set.scenes)
        groups: dict[tuple[str, str], list] = {}
        for e in scenario_set.entries:
            groups.setdefault((e.scene, e.recording), []).append(e)
        jobs = [Job(str(root.path), scene, rec, None, tuple(methods), entry_points, tuple(es),
                    str(scenario_set_path)) for (scene, rec), es in groups.items()]
    else:
        scenes = list(scenes) if scenes else root.scenes()
        jobs = []
        for scene in scenes:
            recs = root.recordings(scene)
            cap = None if max_per_location is None else math.ceil(max_per_location / len(recs))
            jobs += [Job(str(root.path), scene, r, cap, tuple(methods), entry_points)
                     for r in recs]
    job_settings = [dataclasses.replace(settings, weights=by_scene[j.scene]) if j.scene in by_scene
                    else settings for j in jobs]
    got = _run_all(jobs, job_settings, ccfg, workers, engine, progress)
    per_scene: dict[str, list] = {}
    set_entries: dict[str, list] = {}
    counts: dict[str, WindowCounts] = {}
    for job, (res, cnt, ents) in zip(jobs, got, strict=True):
        if scenario_set is None:  # each entry's data: its recording's files, read here
            data = data_fingerprint(root, [job.scene], [job.recording])
            ents = [dataclasses.replace(e, data=data) for e in ents]
        else:  # the set's own entries (a worker returns copies), in the job's order
            ents = list(job.replay)
        per_scene.setdefault(job.scene, []).extend(zip(res, ents, strict=True))
        c = counts.setdefault(job.scene, WindowCounts())
        for f in ("windows", "critical", "eligible", "augmented", "twins_critical"):
            setattr(c, f, getattr(c, f) + getattr(cnt, f))
        for k, v in cnt.failures.items():
            c.failures[k] = c.failures.get(k, 0) + v
    if scenario_set is not None:  # the set's order, and the collection that drew it
        index = {id(e): i for i, e in enumerate(scenario_set.entries)}
        for scene in per_scene:
            per_scene[scene].sort(key=lambda pair: index[id(pair[1])])
        counts = {s: scenario_set.collection[s] for s in scenes}
    elif max_per_location is not None:
        for scene, res in per_scene.items():
            per_scene[scene] = cap_critical(res, max_per_location, _original_of_pair)
    for scene in scenes:
        pairs = per_scene.get(scene, [])
        per_scene[scene], set_entries[scene] = [r for r, _ in pairs], [e for _, e in pairs]
    records = [r for s in scenes for r in per_scene[s]]
    frozen = scenario_set if scenario_set is not None else ScenarioSet(
        tuple(scenes), tuple(e for s in scenes for e in set_entries[s]),
        {s: counts.get(s, WindowCounts()) for s in scenes},
        collect_config={**asdict(ccfg), "max_per_location": max_per_location},
        cobev_version=code_version())
    out.mkdir(parents=True, exist_ok=True)
    rows = _write_table(records, out, title, settings, ccfg)
    if len(scenes) > 1:
        for scene in scenes:
            _write_table(per_scene.get(scene, []), out / file_name(scene), f"{title} {scene}".strip(),
                         settings, ccfg)
    counts = {s: frozen.collection[s] for s in scenes}
    if len(counts) > 1:
        pooled = WindowCounts()
        for c in counts.values():
            for f in ("windows", "critical", "eligible", "augmented", "twins_critical"):
                setattr(pooled, f, getattr(pooled, f) + getattr(c, f))
            for k, v in c.failures.items():
                pooled.failures[k] = pooled.failures.get(k, 0) + v
        counts = {**counts, "pooled": pooled}
    fig4 = figure4_rows(counts)
    _write_figure4(fig4, out)
    meta = {
        "scenarios": [
            {"key": list(map(str, r.key)), "kind": "augmented" if r.twin else "identified",
             "table_kind": r.kind, "unavoidable": r.unavoidable,
             "n_collide_unseen": r.n_collide_unseen, "num_supporters": len(r.comm_ids),
             "n_colliding_candidates": r.n_colliding}
            for r in records
        ],
        "settings": {k: v for k, v in asdict(settings).items() if k not in ("sim", "candidates")},
        "weights_by_scene": dict(by_scene),
        "collect_config": asdict(ccfg),
        "scenario_set": (str(scenario_set_path) if scenario_set is not None
                         else "collected (written to scenario_set.json)"),
        "external_methods": [{"name": m.name, "n_com": m.n_com, "source": m.source}
                             for m in external_methods()],
        "plugin_notices": notices,
        "figure4": fig4,
        "engine": engine, "workers": workers,
        "seconds_total": time.perf_counter() - t0,
    }
    (out / "scenarios.json").write_text(json.dumps(meta, indent=2, default=str))
    frozen.write(out / SET_FILE)
    _write_index(records, out)
    return rows


def _write_index(records, out: Path) -> None:
    """``criticality.csv`` of exactly the scored scenarios, in the columns of ``cobev identify``:
    ``cobev serve --results DIR`` then lists these scenarios and regenerates the same twins."""
    import csv

    cols = ["scene", "recording", "frame0", "ego_id", "augmented", "comm_ids", "n_candidates",
            "n_collide", "n_collide_unseen", "aug_ok", "occluder"]
    with open(out / "criticality.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in records:
            scene, recording, frame0, ego_id = r.key
            aug = r.twin
            rec_name = re.sub(r"\+aug(-[a-z]+)?$", "", recording) if aug else recording
            w.writerow([scene, rec_name, int(frame0), ego_id, int(aug), ";".join(r.comm_ids),
                        r.n_candidates, r.n_colliding, int(r.n_collide_unseen), 1,
                        r.kind.removeprefix("twin-") if aug else ""])


def _write_figure4(rows: list[dict], out: Path) -> None:
    import csv

    cols = ["scene", "windows", "critical", "critical_pct", "eligible_tried", "augmented",
            "augmentation_success_pct", "twins_critical", "critical_after_augmentation_pct"]
    with open(out / "figure4.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([r[c] if not isinstance(r[c], float) else f"{r[c]:.3f}" for c in cols])
    # With --occluder both every eligible window is tried once per family: "eligible tried"
    # counts twin attempts (windows x families), and the shares are per attempt.
    lines = ["| location | windows | critical (%) | eligible tried (twin attempts) | augmented "
             "(success %) | critical after augmentation (% of attempts) |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['windows']} | {r['critical']} ({r['critical_pct']:.2f}) "
                     f"| {r['eligible_tried']} | {r['augmented']} "
                     f"({r['augmentation_success_pct']:.1f}) | {r['twins_critical']} "
                     f"({r['critical_after_augmentation_pct']:.1f}) |")
    (out / "figure4.md").write_text("\n".join(lines) + "\n")
