"""``cobev export commonroad``: scenario windows as CommonRoad XML (issue 22).

One window (``--scene --recording --frame0 --ego [--twin]``) or every window of a scenario file
(``--scenarios FILE``, e.g. a frozen set written by ``cobev evaluate``; schema in
:mod:`cobev.export.windows`). Per window: ``<stem>.xml`` (scenario + planning problem),
``<stem>.candidates/candidate_NN.xml`` (the 64 candidates as CommonRoad solutions) and
``<stem>.cobev.json`` (sidecar); plus ``DIR/index.csv``, one row per window (:data:`INDEX_COLUMNS`).
Every exported scenario is read back with commonroad-io before the run succeeds; ``--check``
also puts every candidate to commonroad-drivability-checker's collision checker and compares
it with cobev's label (:mod:`cobev.export.agreement`; disagreements in ``DIR/agreement.json``,
exit 1). Needs the ``[commonroad]`` extra.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
from pathlib import Path

from cobev.cli.augment import add_occluder_option
from cobev.cli.common import add_data_option

#: Columns of ``DIR/index.csv``. ``checker_n_collide`` and ``disagreements`` are empty without
#: ``--check``.
INDEX_COLUMNS = ("stem", "scene", "recording", "frame0", "ego_id", "kind", "benchmark_id",
                 "n_obstacles", "n_candidates", "n_collide", "checker_n_collide", "disagreements",
                 "export_s")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="export scenario windows as CommonRoad XML (scenario, planning problem, candidates)",
        description=(
            "Write one CommonRoad XML scenario per window with commonroad-io: the map's lanelet "
            "network, every other agent of the window (3 s observed + 1 s planned) as a dynamic "
            "obstacle with its recorded trajectory (a twin's occluder and pedestrian included), "
            "the ego's state at t = 0 and a planning problem whose goal follows its recorded "
            "path, and the ego's 64 candidates as CommonRoad solution files. Time step k is "
            "frame frame0 - 29 + k (dt 0.1 s); the planning problem starts at step 29. Each "
            "scenario is read back with commonroad-io; --check compares commonroad-drivability-"
            "checker's collision verdict on every candidate with cobev's label. Needs the "
            "[commonroad] extra (pip install -e \".[commonroad]\")."
        ),
    )
    p.add_argument("format", choices=("commonroad",), help="the export format")
    add_data_option(p)
    p.add_argument("--scene", metavar="NAME", help="scene of the window")
    p.add_argument("--recording", default=None,
                   help="recording name (e.g. 000) or its index in the scene's list (default: "
                        "the scene's only recording)")
    p.add_argument("--frame0", type=int, default=None, metavar="F",
                   help="last observed frame of the window")
    p.add_argument("--ego", default=None, metavar="ID", help="track id of the ego vehicle")
    p.add_argument("--twin", action="store_true",
                   help="export the window's augmented twin (the one `cobev evaluate` scores "
                        "with the same --seed and --occluder) instead of the natural window")
    add_occluder_option(p)
    p.add_argument("--seed", type=int, default=0,
                   help="base seed of the supporters and the twin (default 0, as evaluate)")
    p.add_argument("--scenarios", type=Path, default=None, metavar="FILE",
                   help="export every window of this scenario file (scenario_set.json) instead")
    p.add_argument("--check", action="store_true",
                   help="also check every candidate with commonroad-drivability-checker's "
                        "collision checker against cobev's label (exit 1 on a disagreement)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty --out, replacing what an earlier export wrote")
    p.set_defaults(run=run)


def _specs(args: argparse.Namespace, root) -> list:
    from cobev.cli.simulate import resolve_recording
    from cobev.export.windows import WindowSpec, read_scenario_list

    single = {"--scene": args.scene, "--recording": args.recording, "--frame0": args.frame0,
              "--ego": args.ego}
    if args.scenarios is not None:
        given = [k for k, v in single.items() if v is not None] + (["--twin"] if args.twin else [])
        if given:
            raise ValueError(f"--scenarios names its windows itself; drop {', '.join(given)}")
        return read_scenario_list(args.scenarios)
    missing = [k for k in ("--scene", "--frame0", "--ego") if single[k] is None]
    if missing:
        raise ValueError(f"name the window with {', '.join(missing)} (or pass --scenarios FILE)")
    if args.scene not in root.scenes():
        raise ValueError(f"unknown scene {args.scene!r}; scenes: {root.scenes()}")
    if args.recording is None:
        names = root.recordings(args.scene)
        if len(names) != 1:
            raise ValueError(f"scene {args.scene} has recordings {names}; choose one with "
                             "--recording")
        recording = names[0]
    else:
        recording = resolve_recording(root, args.scene, str(args.recording))
    return [WindowSpec(args.scene, recording, int(args.frame0), str(args.ego),
                       args.occluder if args.twin else "", int(args.seed))]


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from cobev.cli.common import Staged, input_paths, open_root, prepare_out_dir
    from cobev.export.extras import require

    require("commonroad", "cobev export commonroad")
    from cobev.export.agreement import check_exported
    from cobev.export.commonroad import read_back, timed_build_and_write, window_stem
    from cobev.export.windows import make_window

    root = open_root(args.data)
    specs = _specs(args, root)
    inputs = input_paths(args) + [root.path] + ([args.scenarios] if args.scenarios else [])
    out = prepare_out_dir(args.out, args.force, "export", inputs)
    cache: dict = {}
    rows, details, seen = [], [], {}
    with Staged(out, "export") as st:
        for spec in tqdm(specs, desc="export", unit="window",
                         disable=args.no_progress or len(specs) < 2):
            window = make_window(root, spec, cache)
            stem = window_stem(window)
            if stem in seen:
                raise ValueError(f"{spec.where or stem}: the same window as {seen[stem]}")
            seen[stem] = spec.where or stem
            names, secs, built = timed_build_and_write(window, st.dir)
            if not args.check:  # --check reads it back itself
                read_back(st.dir / f"{stem}.xml")
            row = {"stem": stem, "scene": window.scenario.scene,
                   "recording": built.sidecar["recording"], "frame0": window.scenario.frame0,
                   "ego_id": window.scenario.ego_id, "kind": window.kind,
                   "benchmark_id": built.sidecar["benchmark_id"],
                   "n_obstacles": len(built.sidecar["obstacles"]),
                   "n_candidates": len(built.collides), "n_collide": int(built.collides.sum()),
                   "checker_n_collide": "", "disagreements": "", "export_s": f"{secs:.3f}"}
            if args.check:
                agreement = check_exported(st.dir / f"{stem}.xml")
                row["checker_n_collide"] = int(agreement.checker.sum())
                row["disagreements"] = len(agreement.disagreements)
                details += [{"stem": stem, **d} for d in agreement.disagreements]
            rows.append(row)
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=INDEX_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        st.path("index.csv").write_text(buf.getvalue())
        if args.check:
            st.path("agreement.json").write_text(json.dumps(
                {"windows": len(rows), "candidates": sum(r["n_candidates"] for r in rows),
                 "disagreements": details}, indent=1))
        st.commit({"windows": len(rows)})
    total = sum(r["n_candidates"] for r in rows)
    print(f"wrote {len(rows)} CommonRoad scenario(s) with {total} candidate solutions to {out} "
          f"(index.csv)")
    if args.check:
        print(f"collision check: {len(rows)} windows x candidates = {total} checked, "
              f"{len(details)} disagreement(s) with cobev's label"
              + (" (agreement.json)" if details else ""))
        return 1 if details else 0
    return 0
