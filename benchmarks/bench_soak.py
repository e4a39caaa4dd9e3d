"""Soak: a long dashboard session, edits without pause, memory and latency over time.

One dashboard (in this process) on the synthetic root with the shipped CNN forecaster, one
connected websocket client (``cobev_app.testing.headless``, which drains every message the server sends).
For ``--minutes`` the session is edited without pause: occluder moves, communicator toggles,
fusion-mode switches (among naive, selective and uncertainty-aware fusion, so every toggle
changes the ranking) and time scrubs (alternating between t = 0 and an earlier frame), in turn;
every 50 edits the client leaves and a new one connects (session churn: a new session, scene
and occluder each time). Latency: the wall time of the named callback the GUI calls for the edit
(the pipeline rerun and the redrawn scene queued to the client); ``bench_app`` measures the
websocket round trip of single edits. RSS (``/proc/self/status`` VmRSS of the process holding
server and client) is sampled every 5 s.

Usage: ``python benchmarks/bench_soak.py [--minutes 10] [--data ROOT]``; writes
``benchmarks/results/soak.json`` and ``soak.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from bench_app import connect, free_port, machine  # noqa: E402

from cobev.pipeline import PipelineSettings  # noqa: E402
from cobev_app.model.catalog import Catalog  # noqa: E402
from cobev_app.server import Dashboard  # noqa: E402

CHURN = os.environ.get("SOAK_CHURN", "1") == "1"


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def edit(kind: str, k: int, client, app, gizmo) -> float:
    """One edit through the named callback the GUI calls; its wall time in seconds."""
    s = app.session
    t = time.perf_counter()
    if kind == "drag":
        x, y, yaw = s.state.placed[0].pose_at(s.scenario0.frame0)[:3]
        app.on_move_placed(0, x + 0.25 * ((k % 8) - 4), y + 0.2 * ((k % 3) - 1), yaw + 0.02)
    elif kind == "toggle":
        agent = s.comm_choices[0]  # off and on again (as bench_app)
        app.on_toggle_comm(agent, agent not in s.state.comm)
    elif kind == "mode":
        modes = [m for m in ("naive", "selective", "uncertainty") if m != s.state.mode]
        app.on_mode(modes[k % len(modes)])
    else:
        app.on_time(-1 - k % 20 if s.t == 0 else 0)
    return time.perf_counter() - t


def soak(minutes: float, data: str) -> dict:
    catalog = Catalog([data])
    entries = [e for e in catalog.entries() if len(e.comm_ids) == 3] or catalog.entries()
    entry = entries[0]
    dash = Dashboard(catalog, port=free_port(), settings=PipelineSettings())
    latencies: dict[str, list[float]] = {"drag": [], "toggle": [], "mode": [], "scrub": []}
    samples, errors, reconnects = [], 0, 0
    try:
        client, app, gizmo = connect(dash, entry)
        for k in range(8):  # warm-up: caches, first visits
            edit(("drag", "toggle", "mode", "scrub")[k % 4], k, client, app, gizmo)
        t0 = time.monotonic()
        rss0 = rss_mb()
        samples.append((0.0, rss0))
        next_sample, k = 5.0, 0
        while time.monotonic() - t0 < 60.0 * minutes:
            kind = ("drag", "toggle", "mode", "scrub")[k % 4]
            latencies[kind].append(edit(kind, k, client, app, gizmo))
            k += 1
            if CHURN and k % 50 == 0:
                client.close()
                client, app, gizmo = connect(dash, entry)
                reconnects += 1
            errors += len(app.errors)
            app.errors.clear()
            now = time.monotonic() - t0
            if now >= next_sample:
                samples.append((round(now, 1), rss_mb()))
                next_sample += 5.0
        client.close()
    finally:
        dash.stop()
    rss = [r for _, r in samples]
    every = [x for xs in latencies.values() for x in xs]
    pct = lambda xs, q: round(1000.0 * float(np.percentile(xs, q)), 2)  # noqa: E731
    return {
        "minutes": minutes,
        "edits": len(every),
        "reconnects": reconnects,
        "errors": errors,
        "rss_mb": {"start": round(rss[0], 1), "end": round(rss[-1], 1), "max": round(max(rss), 1),
                   "growth_pct": round(100.0 * (rss[-1] / rss[0] - 1.0), 2)},
        "latency_ms": {"all": {"p50": pct(every, 50), "p95": pct(every, 95)},
                       **{k: {"p50": pct(v, 50), "p95": pct(v, 95), "n": len(v)}
                          for k, v in latencies.items() if v}},
        "rss_samples": samples,
        "scenario": [entry.scene, entry.recording, entry.frame0, entry.ego_id, entry.augmented],
    }


def markdown(r: dict) -> str:
    s = r["soak"]
    lat = s["latency_ms"]
    lines = [
        "# soak: a long dashboard session",
        "",
        f"Machine: {r['machine']}; load average before/after: "
        f"{', '.join(f'{x:.2f}' for x in r['load_avg_before'])} / "
        f"{', '.join(f'{x:.2f}' for x in r['load_avg_after'])}.",
        f"Data: `{r['data']}`, scenario {s['scenario']}; shipped CNN forecaster. "
        f"{s['minutes']:g} minutes, {s['edits']} edits, {s['reconnects']} reconnects, "
        f"{s['errors']} errors.",
        "",
        "| RSS start | RSS end | RSS max | growth |",
        "| --- | --- | --- | --- |",
        f"| {s['rss_mb']['start']} MB | {s['rss_mb']['end']} MB | {s['rss_mb']['max']} MB | "
        f"{s['rss_mb']['growth_pct']}% |",
        "",
        "| edit | p50 | p95 | n |",
        "| --- | --- | --- | --- |",
        f"| all | {lat['all']['p50']} ms | {lat['all']['p95']} ms | {s['edits']} |",
    ]
    for kind in ("drag", "toggle", "mode", "scrub"):
        if kind in lat:
            lines.append(f"| {kind} | {lat[kind]['p50']} ms | {lat[kind]['p95']} ms | "
                         f"{lat[kind]['n']} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--data", default=None, help="data root (default: the synthetic root)")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    if args.data is None:
        from cobev.data import default_data_root

        args.data = str(default_data_root())
    results = {"machine": machine(), "load_avg_before": os.getloadavg(), "data": args.data}
    results["soak"] = soak(args.minutes, args.data)
    results["load_avg_after"] = os.getloadavg()
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    (out / "soak.json").write_text(json.dumps(results, indent=1))
    (out / "soak.md").write_text(markdown(results))
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
