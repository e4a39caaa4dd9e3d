"""CommonRoad export on the real locations: does commonroad-drivability-checker's collision
checker agree with cobev's collision label on every candidate, what does an export cost, and
which commonroad-crime measures are reliable and how fast.

Per location (the real ones under ../shared/interaction/DR-v1_0, read in place; else the
built-in synthetic root), from all its recordings (stride 1 s, supporters with seed 0), a seeded
sample of ``--windows`` natural windows, half of them among the windows where some candidate
collides (the interesting half for an agreement check), and ``--twins`` crossing twins of
eligible windows (base seed 0: the twins ``cobev evaluate`` scores). Each is exported as
``cobev export commonroad`` does (:func:`cobev.export.commonroad.timed_build_and_write`), read
back with commonroad-io and every candidate put to the checker
(:func:`cobev.export.agreement.check_exported`). Costs are wall milliseconds on a shared,
loaded machine (the 1-minute load is recorded).

crime: on the critical windows among them (``n_collide_unseen > 0``, the rows ``cobev identify``
fills) and, to have enough, the natural windows with a colliding candidate, up to
``--crime-windows`` per location: the columns of ``criticality.csv``
(:func:`cobev.export.crime.window_measures`: DCE, TTCE, TTC) with their cost, and the other
measures tried, each against every agent within 40 m at t = 0: how often it is finite, inf,
NaN or raises. ``TTCStar`` runs in a subprocess (so that a failure in its C++ road-boundary
triangulation cannot stop the benchmark) on up to ``--crime-windows`` natural windows with a
colliding candidate per location.

Usage: ``python benchmarks/bench_commonroad.py [--windows N] [--twins M] [--crime-windows K]
[--scene NAME ...]``. Writes benchmarks/results/commonroad.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
import warnings
from collections import Counter
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared" / "interaction" / "DR-v1_0"
#: Measures tried beyond the three kept (constructor name in commonroad_crime.measure).
TRIED = ("THW", "HW", "PET", "ET", "ALongReq", "DST")


def _sample(root, scene: str, n: int, n_twins: int):
    """(recordings, natural scenarios, twin candidates) of one location, seeded."""
    from cobev.scenarios.identify import scenario_collisions
    from cobev.scenarios.windows import WindowConfig, make_scenarios, scenario_rng

    recs, pool = {}, []
    for name in root.recordings(scene):
        rec = root.load(scene, name)
        recs[name] = rec
        pool += make_scenarios(rec, WindowConfig(stride_frames=10), seed=0)
    rng = scenario_rng(0, (scene,), "bench-commonroad")
    order = rng.permutation(len(pool))
    hit, rest = [], []
    for i in order:
        sc = pool[i]
        if len(hit) < n // 2 and scenario_collisions(recs[sc.recording], sc).candidate_collides.any():
            hit.append(sc)
        elif len(rest) < n - n // 2:
            rest.append(sc)
        if len(hit) >= n // 2 and len(rest) >= n - n // 2:
            break
    natural = hit + rest[: n - len(hit)]
    eligible = [pool[i] for i in order if pool[i].comm
                and np.hypot(*recs[pool[i].recording].state_at(pool[i].ego, pool[i].frame0)[3:5])
                >= 2.0]
    return recs, natural, eligible[: 4 * n_twins]


def _windows(root, scene: str, n: int, n_twins: int):
    """The Window objects to export: natural ones, then up to ``n_twins`` crossing twins."""
    from cobev.export.commonroad import Window
    from cobev.scenarios.augment import AugmentationError, apply_augmentation
    from cobev.scenarios.twins import make_twin

    recs, natural, eligible = _sample(root, scene, n, n_twins)
    roadmap = root.map(scene)
    out = [Window(recs[sc.recording], roadmap, sc) for sc in natural]
    twins = 0
    for sc in eligible:
        if twins >= n_twins:
            break
        try:
            aug = make_twin(recs[sc.recording], roadmap, sc, "crossing", 0)
        except AugmentationError:
            continue
        out.append(Window(apply_augmentation(recs[sc.recording], aug), roadmap, sc, "crossing",
                          aug, 0))
        twins += 1
    return out


def _agreement(windows, folder: Path) -> dict:
    from cobev.export.agreement import check_exported
    from cobev.export.commonroad import timed_build_and_write, window_stem

    export_ms, check_ms, size_kb, rows, details = [], [], [], [], []
    for w in windows:
        names, secs, built = timed_build_and_write(w, folder)
        export_ms.append(1e3 * secs)
        xml = folder / f"{window_stem(w)}.xml"
        size_kb.append(sum((folder / n).stat().st_size for n in names) / 1024)
        a = check_exported(xml)
        check_ms.append(1e3 * a.seconds)
        rows.append((w.kind, int(a.cobev.sum()), int(a.checker.sum()), len(a.disagreements)))
        details += [{"window": window_stem(w), **d} for d in a.disagreements]
    kinds = Counter(r[0] for r in rows)
    return {
        "windows": len(rows), "kinds": dict(kinds), "candidates": 64 * len(rows),
        "cobev_colliding": sum(r[1] for r in rows), "checker_colliding": sum(r[2] for r in rows),
        "windows_with_collisions": sum(r[1] > 0 for r in rows),
        "disagreements": sum(r[3] for r in rows), "details": details[:50],
        "export_ms_median": float(np.median(export_ms)), "export_ms_mean": float(np.mean(export_ms)),
        "check_ms_median": float(np.median(check_ms)), "files_kb_median": float(np.median(size_kb)),
    }


def _classify(values: list) -> dict:
    v = np.array([np.nan if x is None else float(x) for x in values if not isinstance(x, str)])
    return {"pairs": len(values), "errors": sum(isinstance(x, str) for x in values),
            "finite": int(np.isfinite(v).sum()), "inf": int(np.isinf(v).sum()),
            "nan": int(np.isnan(v).sum()),
            "finite_median": float(np.median(v[np.isfinite(v)])) if np.isfinite(v).any() else None}


def _crime(windows, limit: int) -> dict:
    """Kept columns (per window) and every measure tried (per agent pair) on up to ``limit``
    windows with a colliding candidate, the critical ones first."""
    from cobev.export.crime import _quiet, _scene, window_measures
    from cobev.scenarios.identify import identify

    picked = []
    for w in windows:
        crit = identify(w.recording, w.scenario)
        if crit.n_collide_unseen > 0 or crit.n_collide > 0:
            picked.append((w, crit.n_collide_unseen > 0))
    natural = [(w.scenario.scene, w.recording.name, int(w.scenario.frame0), w.scenario.ego_id)
               for w, _ in picked if not w.family]  # TTCStar's probe rebuilds these
    picked = sorted(picked, key=lambda p: not p[1])[:limit]
    kept_ms, kept, fails = [], Counter(), []
    tried: dict = {m: [] for m in ("DCE", "TTCE", "TTC", *TRIED)}
    tried_ms: dict = {m: 0.0 for m in tried}
    for w, _critical in picked:
        t0 = time.perf_counter()
        try:
            m = window_measures(w.recording, w.roadmap, w.scenario)
        except Exception as exc:  # noqa: BLE001 - counted: the note crime_columns writes
            fails.append(f"{type(exc).__name__}: {str(exc)[:100]}")
            continue
        kept_ms.append(1e3 * (time.perf_counter() - t0))
        kept["dce_finite"] += math.isfinite(m.dce_m)
        kept["dce_zero"] += m.dce_m == 0.0
        kept["ttc_finite"] += math.isfinite(m.ttc_s)
        with _quiet():
            import commonroad_crime.measure as measures
            from commonroad_crime.data_structure.configuration import CriMeConfiguration

            cr, ego_id, tracks = _scene(w.recording, w.roadmap, w.scenario, 40.0)
            cfg = CriMeConfiguration()
            cfg.update(ego_id=ego_id, sce=cr)
            for name in tried:
                t1 = time.perf_counter()
                try:
                    meas = getattr(measures, name)(cfg)
                except Exception as exc:  # noqa: BLE001
                    tried[name] += [f"init {type(exc).__name__}"] * len(tracks)
                    continue
                for oid in tracks:
                    try:
                        tried[name].append(meas.compute(oid, 0, verbose=False))
                    except Exception as exc:  # noqa: BLE001
                        tried[name].append(f"{type(exc).__name__}")
                tried_ms[name] += 1e3 * (time.perf_counter() - t1)
    pairs = {k: _classify(v) for k, v in tried.items()}
    for k in pairs:
        pairs[k]["ms_per_pair"] = tried_ms[k] / max(len(tried[k]), 1)
    return {"windows": len(picked), "critical": sum(c for _, c in picked),
            "natural": natural[:limit],
            "computed": len(kept_ms), "failed": fails,
            "ms_median": float(np.median(kept_ms)) if kept_ms else None,
            "ms_mean": float(np.mean(kept_ms)) if kept_ms else None,
            "dce_finite": kept["dce_finite"], "dce_zero": kept["dce_zero"],
            "ttc_finite": kept["ttc_finite"], "measures": pairs}


_PROBE = """
import json, sys, warnings, logging
warnings.simplefilter("ignore"); logging.disable(logging.CRITICAL)
from cobev.data.root import DataRoot
from cobev.scenarios.windows import WindowConfig, make_scenario
from cobev.export.crime import _scene
import commonroad_crime.measure as M
from commonroad_crime.data_structure.configuration import CriMeConfiguration
root = DataRoot(sys.argv[1])
for scene, recording, frame0, ego in json.loads(sys.argv[2]):
    rec = root.load(scene, recording)
    sc = make_scenario(rec, frame0, rec.index_of(ego), WindowConfig(), 0)
    cr, ego_id, tracks = _scene(rec, root.map(scene), sc, 40.0)
    cfg = CriMeConfiguration(); cfg.update(ego_id=ego_id, sce=cr)
    try:
        value = float(M.TTCStar(cfg).compute(0, next(iter(tracks)), verbose=False))
    except Exception as exc:
        value = type(exc).__name__
    print(json.dumps([scene, recording, frame0, ego, value]), flush=True)
"""


def _probe_ttc_star(root_path: Path, windows: list) -> dict:
    """Run crime's TTCStar (the ego's recorded box against every obstacle and the road
    boundary) on ``windows`` [(scene, recording, frame0, ego)] in a subprocess:
    the values, its return code and the last lines it wrote."""
    values, rc, tail = [], None, []
    try:
        res = subprocess.run([sys.executable, "-c", _PROBE, str(root_path), json.dumps(windows)],
                             capture_output=True, text=True, timeout=600)
        rc = res.returncode
        for line in res.stdout.splitlines():
            if line.startswith("["):
                values.append(json.loads(line)[-1])
        tail = [ln for ln in (res.stderr or "").strip().splitlines() if "leaked" not in ln][-2:]
    except subprocess.TimeoutExpired:
        tail = ["timed out after 600 s"]
    finite = [v for v in values if isinstance(v, float) and math.isfinite(v)]
    return {"windows": len(windows), "done": len(values), "returncode": rc, "tail": tail,
            "finite": len(finite), "inf": sum(v == math.inf for v in values if isinstance(v, float)),
            "raised": sum(isinstance(v, str) for v in values)}


def _markdown(res: dict) -> str:
    lines = [f"# CommonRoad export: collision agreement, export cost, crime measures "
             f"(1-min load {res['load_1min']:.1f})", "",
             f"Machine: {res['machine']}; commonroad-io {res['versions']['commonroad-io']}, "
             f"commonroad-drivability-checker {res['versions']['commonroad-drivability-checker']}, "
             f"commonroad-crime {res['versions']['commonroad-crime']}. Root: `{res['root']}`. "
             f"Command: `{res['command']}`.", "",
             "Agreement: every candidate of every exported window, cobev's label "
             "(`scenario_collisions`: the ego's box at each planning step against every other "
             "agent's true box at that frame) against commonroad-drivability-checker's "
             "`collide` on the files read back by commonroad-io (the scenario's obstacles; the "
             "candidate's solution, steps 30..39, with the ego's box). Export: build + write "
             "one window (scenario XML, 64 solution files, sidecar), wall ms; check: read back "
             "scenario + 64 solutions and check them.", "",
             "| location | windows (natural / twin) | with a colliding candidate | candidates "
             "checked | colliding (cobev / checker) | disagreements | export ms median / mean "
             "| check ms median | files KB |", "| --- | --- | --- | --- | --- | --- | --- | --- "
             "| --- |"]
    tot = Counter()
    for scene, r in res["agreement"].items():
        k = r["kinds"]
        lines.append(f"| {scene} | {r['windows']} ({k.get('natural', 0)} / "
                     f"{k.get('twin-crossing', 0)}) | {r['windows_with_collisions']} | "
                     f"{r['candidates']} | {r['cobev_colliding']} / {r['checker_colliding']} | "
                     f"{r['disagreements']} | {r['export_ms_median']:.0f} / "
                     f"{r['export_ms_mean']:.0f} | {r['check_ms_median']:.0f} | "
                     f"{r['files_kb_median']:.0f} |")
        for key in ("windows", "candidates", "cobev_colliding", "checker_colliding",
                    "disagreements"):
            tot[key] += r[key]
    lines.append(f"| **all** | {tot['windows']} | | {tot['candidates']} | "
                 f"{tot['cobev_colliding']} / {tot['checker_colliding']} | "
                 f"{tot['disagreements']} | | | |")
    details = [d for r in res["agreement"].values() for d in r["details"]]
    lines += ["", "Disagreements: " + ("none." if not details else "")]
    lines += [f"- {d['window']} candidate {d['candidate']}: cobev {d['cobev']}, checker "
              f"{d['checker']}, steps {d['steps']}, smallest gap {d['gap_m']}" for d in details]
    lines += ["", "## commonroad-crime", "",
              "Kept columns of `criticality.csv` (`cobev.export.crime.window_measures`: DCE, "
              "TTCE, TTC of the ego's recorded planning window against every agent within 40 m "
              "at t = 0), computed for the critical rows only; here on the windows above with a "
              "colliding candidate:", "",
              "| location | windows | computed | failed | ms per window median / mean | DCE "
              "finite | DCE = 0 | TTC finite |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for scene, c in res["crime"].items():
        ms = (f"{c['ms_median']:.0f} / {c['ms_mean']:.0f}" if c["ms_median"] is not None
              else "-")
        lines.append(f"| {scene} | {c['windows']} | {c['computed']} | {len(c['failed'])} | {ms} "
                     f"| {c['dce_finite']} | {c['dce_zero']} | {c['ttc_finite']} |")
    fails = Counter(f for c in res["crime"].values() for f in c["failed"])
    if fails:
        lines += ["", "Failures (the row's `crime_note`): "
                  + "; ".join(f"{k} ({v})" for k, v in fails.most_common())]
    lines += ["", "Every measure tried, per (window, agent within 40 m) pair, all locations "
              "pooled:", "", "| measure | pairs | finite | inf | NaN | raised | finite median "
              "| ms per pair |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    pooled: dict = {}
    for c in res["crime"].values():
        for name, m in c["measures"].items():
            p = pooled.setdefault(name, Counter())
            for key in ("pairs", "finite", "inf", "nan", "errors"):
                p[key] += m[key]
            p["ms"] += m["ms_per_pair"] * m["pairs"]
            if m["finite_median"] is not None:
                p.setdefault("medians", []).append(m["finite_median"])
    for name, p in pooled.items():
        med = f"{np.median(p['medians']):.2f}" if p.get("medians") else "-"
        lines.append(f"| {name} | {p['pairs']} | {p['finite']} | {p['inf']} | {p['nan']} | "
                     f"{p['errors']} | {med} | {p['ms'] / max(p['pairs'], 1):.1f} |")
    probe = res["ttc_star_probe"]
    lines += ["", f"TTCStar (the ego's recorded box against every obstacle and a road-boundary "
              f"obstacle crime triangulates from the lanelets), in its own process on the crime "
              f"windows above: {probe['done']} of {probe['windows']} windows done, return code "
              f"{probe['returncode']}; finite {probe['finite']}, inf {probe['inf']}, raised "
              f"{probe['raised']}" + (f"; last output: {' / '.join(probe['tail'])}"
                                     if probe["returncode"] else "")]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--windows", type=int, default=20, help="natural windows per location")
    parser.add_argument("--twins", type=int, default=10, help="crossing twins per location")
    parser.add_argument("--crime-windows", type=int, default=10,
                        help="windows per location for the crime measures")
    parser.add_argument("--scene", nargs="+", default=None, help="locations (default: all)")
    parser.add_argument("--out", type=Path, default=HERE / "results")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    from importlib.metadata import version

    from cobev.data.root import DataRoot, default_data_root

    root_path = SHARED if SHARED.is_dir() else default_data_root()
    root = DataRoot(root_path)
    scenes = args.scene or root.scenes()
    res: dict = {
        "load_1min": os.getloadavg()[0], "root": str(root_path),
        "machine": f"{platform.system()} {platform.machine()}, {os.cpu_count()} cores, "
                   f"Python {platform.python_version()}",
        "versions": {p: version(p) for p in ("commonroad-io", "commonroad-drivability-checker",
                                             "commonroad-crime")},
        "command": "python benchmarks/bench_commonroad.py"
                   + (f" --windows {args.windows}" if args.windows != 20 else "")
                   + (f" --twins {args.twins}" if args.twins != 10 else "")
                   + (f" --crime-windows {args.crime_windows}" if args.crime_windows != 10 else ""),
        "agreement": {}, "crime": {},
    }
    with tempfile.TemporaryDirectory() as tmp:
        for scene in scenes:
            t0 = time.perf_counter()
            windows = _windows(root, scene, args.windows, args.twins)
            folder = Path(tmp) / scene
            folder.mkdir()
            res["agreement"][scene] = _agreement(windows, folder)
            res["crime"][scene] = _crime(windows, args.crime_windows)
            a = res["agreement"][scene]
            print(f"{scene}: {a['windows']} windows, {a['candidates']} candidates, "
                  f"{a['disagreements']} disagreements, export {a['export_ms_median']:.0f} ms, "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)
    res["ttc_star_probe"] = _probe_ttc_star(
        root_path, [w for c in res["crime"].values() for w in c["natural"]])
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "commonroad.json").write_text(json.dumps(res, indent=2))
    text = _markdown(res)
    (args.out / "commonroad.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
