"""``cobev simulate``: lidar scans and BEV rasters of chosen agents at one frame."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from cobev.cli.common import (
    Staged,
    add_data_option,
    input_paths,
    open_root,
    prepare_out_dir,
    read_manifest,
)
from cobev.data.names import file_name


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="lidar scans and BEV rasters of agents at one frame (CoBEV-Sim)",
        description=(
            "Synthesise, for chosen agents at one frame, a 2D lidar scan and a BEV raster "
            "(EMPTY/OCCUPIED/SHADOW/OUT_OF_RANGE) in the agent's frame. Writes DIR/summary.json, "
            "one DIR/<track_id>.npz per agent (bev, angles_rad, ranges_m, hit_ids; an id with "
            "characters other than letters, digits, '_', '-' and inner dots is percent-encoded, "
            "summary.json names each file) and DIR/frame.png. All files are written together "
            "or not at all; --force replaces an earlier output and removes its stale scans."
        ),
    )
    add_data_option(p)
    p.add_argument("--scene", required=True, help="scene name (a map / recorded_trackfiles folder)")
    p.add_argument("--recording", default="0",
                   help="recording name (e.g. 000, train_1) or its index in the scene's list (default 0)")
    p.add_argument("--frame", type=int, required=True, help="frame id (10 Hz, frame 1 = 100 ms)")
    p.add_argument("--agents", default="all",
                   help="'all' (every vehicle present) or comma-separated track ids, e.g. 3,7,P2")
    p.add_argument("--range-m", type=float, default=40.0, help="lidar range in metres (default 40)")
    p.add_argument("--num-rays", type=int, default=720, help="lidar rays over 360 degrees (default 720)")
    p.add_argument("--grid-size", type=int, nargs=2, default=(160, 160), metavar=("ROWS", "COLS"),
                   help="BEV raster size in cells (default 160 160)")
    p.add_argument("--resolution-m", type=float, default=0.5, help="BEV cell size in metres (default 0.5)")
    p.add_argument("--ground-truth", action="store_true",
                   help="ground-truth vision: no occlusion (every box in range is OCCUPIED)")
    p.add_argument("--draw", default=None, metavar="ID",
                   help="track id whose rays and shadow frame.png shows (default: the first agent)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty --out, replacing what an earlier simulate wrote")
    p.set_defaults(run=run)


def resolve_recording(root, scene: str, recording: str) -> str:
    """A recording name from a name or an index into the scene's recordings."""
    names = root.recordings(scene)
    if recording in names:
        return recording
    if recording.lstrip("-").isdigit() and 0 <= int(recording) < len(names):
        return names[int(recording)]
    raise ValueError(f"--recording {recording!r}: scene {scene} has recordings {names}")


def _write_npz(path: Path, **arrays: np.ndarray) -> None:
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def _legacy_scans(out: Path) -> list[str]:
    """Scan files listed by an earlier summary.json (outputs written before manifests)."""
    try:
        agents = json.loads((out / "summary.json").read_text()).get("agents", {})
        return [str(a["scan"]) for a in agents.values() if isinstance(a, dict) and "scan" in a]
    except (OSError, ValueError, AttributeError, TypeError):
        return []


def run(args: argparse.Namespace) -> int:
    from cobev.config import GridConfig, LidarConfig, SimConfig
    from cobev.sensing import observe
    from cobev.viz import draw_frame_png

    root = open_root(args.data)
    rec_name = resolve_recording(root, args.scene, str(args.recording))
    recording = root.load(args.scene, rec_name)
    roadmap = root.map(args.scene)
    recording.check_frame(args.frame)
    cfg = SimConfig(
        lidar=LidarConfig(range_m=args.range_m, num_rays=args.num_rays),
        grid=GridConfig(size=tuple(args.grid_size), resolution_m=args.resolution_m),
    )
    present = recording.boxes_at(args.frame).agent_index
    if args.agents == "all":
        agents = [int(a) for a in present if not recording.is_pedestrian[a]]
    else:
        agents = []
        for tid in (t.strip() for t in args.agents.split(",") if t.strip()):
            a = recording.index_of(tid)
            if a not in present:
                raise ValueError(f"--agents: track {tid} is not present at frame {args.frame}")
            agents.append(a)
    if not agents:
        raise ValueError(f"no agents to simulate at frame {args.frame}")
    out = prepare_out_dir(args.out, args.force, "simulate", input_paths(args))
    summary = {
        "scene": args.scene,
        "recording": rec_name,
        "frame": args.frame,
        "ground_truth": bool(args.ground_truth),
        "lidar": {"range_m": cfg.lidar.range_m, "num_rays": cfg.lidar.num_rays},
        "grid": {"shape": list(cfg.grid.size), "resolution_m": cfg.grid.resolution_m},
        "agents": {},
    }
    draw_agent = recording.index_of(args.draw) if args.draw else agents[0]
    drawn = None
    with Staged(out, "simulate") as stage:
        for a in agents:
            scan, obs = observe(recording, a, args.frame, cfg, ground_truth=args.ground_truth)
            tid = str(recording.track_ids[a])
            scan_name = f"{file_name(tid)}.npz"
            hit_ids = np.where(scan.hit_index >= 0,
                               recording.track_ids[np.maximum(scan.hit_index, 0)], "")
            _write_npz(stage.path(scan_name), bev=obs.classes, angles_rad=scan.angles_rad,
                       ranges_m=scan.ranges_m, hit_ids=hit_ids.astype(str))
            summary["agents"][tid] = {
                "pose": [float(v) for v in obs.sensor_pose],
                "sensor": [float(v) for v in scan.sensor_pose[:2]],
                "visible_ids": sorted(str(recording.track_ids[v]) for v in obs.visible),
                "scan": scan_name,
                "cell_from_world": obs.cell_from_world.tolist(),
            }
            if a == draw_agent:
                drawn = (scan, obs)
        if drawn is None:
            drawn = observe(recording, draw_agent, args.frame, cfg, ground_truth=args.ground_truth)
        draw_frame_png(stage.path("frame.png"), recording, roadmap, args.frame, draw_agent, *drawn,
                       range_m=cfg.lidar.range_m)
        stage.path("summary.json").write_text(json.dumps(summary, indent=1))
        legacy = [] if read_manifest(out, "simulate") else _legacy_scans(out)
        stage.commit(also_old=legacy)
    print(f"wrote {len(agents)} agents to {out} (summary.json, frame.png)")
    return 0
