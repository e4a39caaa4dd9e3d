"""Dashboard latency: from a user event to the updated scene arriving at the client.

A real ViserServer runs the dashboard on the synthetic root (or ``--data``); clients speak
viser's websocket protocol (``cobev_app.testing.headless``): they send exactly what a browser sends when a
widget changes or a gizmo is dragged, and the clock stops when the redrawn scene node arrives
back (the first scene-node message of the redraw: layers are updated in place and only what
changed is sent). Browser rendering is not included: ``bench_browser.py`` measures that. Scenario: the most critical one with ego + 3 communicators.

Measured: occluder drag (every step a new pose near all four agents: their observation frames
are re-simulated, the 4 agents re-forecast in one batched pass and re-scored from cached
footprints) to its first window (the first scene node back: what the simulator decides) and to
its plan window (the ``/candidates/all`` update: the pipeline's result, computed off the
client's lock by its plan worker), each move once the last one's plan and results panel are
done, communicator toggle, fusion-mode switch (first visit of a state and repeats), time
scrub one frame (first pass and repeat), and 8 concurrent clients dragging at once. Run with the
oracle forecaster and with the CNN (same architecture as the shipped model; random weights when
none are shipped, same cost). The 1-minute load average is recorded beside every figure.

Usage: ``python benchmarks/bench_app.py [--data ROOT] [--repeats N]``; writes
``benchmarks/results/app.json`` and ``app.md``. ``--only drag`` measures a drag's first and
plan windows alone (``--forecaster cnn`` or ``oracle`` for one of the two) and prints them,
writing nothing: a quick before/after check of the drag path.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from cobev.forecast import DEFAULT_WEIGHTS  # noqa: E402
from cobev.pipeline import MODE_LABELS, PipelineSettings  # noqa: E402
from cobev_app.model.catalog import Catalog  # noqa: E402
from cobev_app.server import Dashboard  # noqa: E402
from cobev_app.testing.headless import HeadlessClient  # noqa: E402

BARS_MS = {"edit": 100.0, "scrub": 50.0}


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ms(xs) -> dict:
    xs = [1000.0 * x for x in xs]
    return {
        "median_ms": round(statistics.median(xs), 2) if xs else float("nan"),
        "p90_ms": round(float(np.percentile(xs, 90)), 2) if xs else float("nan"),
        "n": len(xs),
        "load_1min": round(os.getloadavg()[0], 2),
    }


def connect(dash: Dashboard, entry):
    known = set(dash.apps)
    client = HeadlessClient(dash.port)
    app = dash.wait_for_new_app(known, timeout_s=120)
    app.on_load(entry)
    app.on_add_occluder()
    gizmo = client.wait_for(lambda r: r.type == "TransformControlsMessage", since=0.0)
    return client, app, gizmo


def scene_update(client, t: float, timeout_s: float = 60.0) -> float:
    """Seconds from ``t`` to the first scene-node message back (layers are updated in place
    and only what changed is sent, so the first one is the redraw's bundle)."""
    r = client.wait_for(
        lambda r: r.name.startswith("/") and "Gui" not in r.type and r.name != "/edit", t,
        timeout_s,
    )
    return r.time - t


#: The scene node whose update is an edit's plan window (the candidates, recoloured).
PLAN_NODE = "/candidates/all"


def scene_update_or_none(client, t: float, timeout_s: float = 5.0) -> float | None:
    """:func:`scene_update`, or None when no scene node came back (a mode whose plan, links
    and labels equal the last mode's sends nothing)."""
    try:
        return scene_update(client, t, timeout_s)
    except TimeoutError:
        return None


def gizmo_position(app) -> np.ndarray:
    """Where the dragged gizmo is: the placed agent being edited (the occluder just added;
    an augmented twin's own occluder and pedestrian come before it and have none)."""
    return np.asarray(app.canvas.gizmos[app.canvas.editing].position, dtype=float)


def drag_once(client, app, gizmo, k: int, plan: list | None = None) -> float:
    """Seconds from one gizmo drag update to its first window back; with ``plan``, also
    wait for the plan window (appended: seconds, or None when the move recoloured no
    candidate, so none was sent) and for the results panel, so that the next move starts
    on an idle server."""
    pos = gizmo_position(app) + [0.25 * ((k % 8) - 4), 0.2, 0.0]
    yaw = 0.05 * (k % 5)
    t = client.drag(gizmo.name, pos, (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)), gizmo.owner)
    first = scene_update(client, t)
    if plan is not None:
        app.plan_worker.settle()
        try:
            plan.append(client.node_received(PLAN_NODE, t, timeout_s=5.0) - t)
        except TimeoutError:
            plan.append(None)
        app.flush_panels()
    return first


def continuous_drag(client, app, gizmo, seconds: float = 2.0, every_s: float = 0.05) -> dict:
    """A continuous drag: a pose every ``every_s`` (a mouse at 20 Hz) for ``seconds``, 0.3 m
    apart. Per pose sent: seconds until the first window of it or of a newer pose arrives
    (the moved occluder's ``/agents/outline``); after the last one, seconds until its plan
    window arrives (the pipeline's result of the final pose)."""
    base = gizmo_position(app)
    sent = []
    n = int(seconds / every_s)
    for k in range(n):
        pos = base + [0.3 * (k % 10) - 1.5, 0.1, 0.0]
        sent.append(client.drag(gizmo.name, pos, (1.0, 0.0, 0.0, 0.0), gizmo.owner))
        time.sleep(max(0.0, sent[-1] + every_s - time.perf_counter()))
    app.flush_panels()
    time.sleep(0.5)
    outline = sorted(r.time for r in list(client.received)
                     if r.name == "/agents/outline" and r.time >= sent[0])
    first = []
    for t in sent:
        later = [x for x in outline if x >= t]
        if later:
            first.append(later[0] - t)
    plan = [r.time for r in list(client.received) if r.name == PLAN_NODE and r.time >= sent[-1]]
    out = ms(first)
    out["poses"] = n
    out["plan_after_last_ms"] = round(1000 * (plan[0] - sent[-1]), 1) if plan else None
    return out


def drag_rows(client, app, gizmo, repeats: int) -> dict:
    """A drag's first and plan windows, ``repeats`` moves after a warm-up one; with the
    server's own figures of the plan window (``timings``: plan = edit arrived to plan sent,
    pipeline = the plan worker's compute, result = drawing and sending the plan window),
    medians in ms."""
    drag_once(client, app, gizmo, 0, [])  # warm-up
    plans: list = []
    server: dict[str, list] = {"plan": [], "pipeline": [], "result": []}
    first = []
    for k in range(repeats):
        first.append(drag_once(client, app, gizmo, k + 1, plans))
        for name, xs in server.items():
            xs.append(app.timings.get(name, float("nan")))
    out = {"drag_occluder": ms(first), "drag_occluder_plan": ms([x for x in plans if x is not None])}
    out["drag_occluder_plan"]["moves"] = len(plans)
    out["drag_occluder_plan"]["server_ms"] = {
        name: round(1000 * statistics.median(xs), 1) for name, xs in server.items()}
    return out


def single_client(dash: Dashboard, entry, repeats: int, only: str = "all") -> dict:
    client, app, gizmo = connect(dash, entry)
    out = {}
    try:
        out.update(drag_rows(client, app, gizmo, repeats))
        if only == "drag":
            return out
        out["drag_continuous"] = continuous_drag(client, app, gizmo)
        agent = app.session.comm_choices[0]
        label = f"vehicle {app.session.base.track_ids[agent]}"
        on = agent in app.session.state.comm
        lat = []
        for k in range(repeats):
            t = client.set_gui(label, (not on) if k % 2 == 0 else on)
            lat.append(scene_update(client, t))
        out["toggle_communicator"] = ms(lat)
        first, again = [], []
        for rnd in range(max(2, repeats // 5)):
            for m in ("naive", "selective", "uncertainty", "ego", "ego*"):
                t = client.set_gui("Fusion mode", MODE_LABELS[m])
                (first if rnd == 0 else again).append(scene_update_or_none(client, t))
        unchanged = sum(x is None for x in first + again)
        first, again = [x for x in first if x is not None], [x for x in again if x is not None]
        out["mode_switch_first_visit"] = ms(first)
        out["mode_switch_repeat"] = ms(again)
        out["mode_switch"] = ms(first + again)
        out["mode_switch"]["unchanged_scene"] = unchanged
        cold, warm = [], []
        for rnd in range(2):
            for tt in range(-29, 11):
                t = client.set_gui("Time t (frames)", tt)
                (cold if rnd == 0 else warm).append(scene_update(client, t))
        out["time_scrub_first_pass"] = ms(cold)
        out["time_scrub_repeat"] = ms(warm)
        out["time_scrub"] = ms(cold + warm)
        out["supporters"] = len(app.session.state.comm)
        out["errors"] = list(app.errors)
    finally:
        client.close()
    return out


def concurrent(dash: Dashboard, entry, n_clients: int, repeats: int) -> dict:
    sessions = [connect(dash, entry) for _ in range(n_clients)]
    lat: list[float] = []
    lock = threading.Lock()

    def work(i: int) -> None:
        c, a, g = sessions[i]
        for k in range(repeats):
            x = drag_once(c, a, g, k + i)
            with lock:
                lat.append(x)

    t0 = time.perf_counter()
    threads = [threading.Thread(target=work, args=(i,)) for i in range(n_clients)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    wall = time.perf_counter() - t0
    for c, _, _ in sessions:
        c.close()
    res = ms(lat)
    res["edits_per_s"] = round(len(lat) / wall, 2)
    res["clients"] = n_clients
    return res


def cnn_weights(tmp: Path) -> str:
    from cobev.forecast import DEFAULT_WEIGHTS, ForecastNet, save_forecaster

    if DEFAULT_WEIGHTS.is_file():
        return ""
    import torch

    torch.manual_seed(0)
    return str(save_forecaster(tmp / "random.pt", ForecastNet()))


def machine() -> str:
    cpu = platform.machine()
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
    return f"{platform.system()} {platform.machine()}, {os.cpu_count()} cores ({cpu}), Python {platform.python_version()}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=None, help="data root (default: the synthetic root)")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--only", choices=("all", "drag"), default="all",
                        help="drag: a drag's first and plan windows only, printed, nothing written")
    parser.add_argument("--forecaster", choices=("both", "oracle", "cnn"), default="both")
    args = parser.parse_args()
    if args.data is None:
        from cobev.data import default_data_root

        args.data = str(default_data_root())
    catalog = Catalog([args.data])
    t0 = time.perf_counter()
    rows = catalog.entries()
    index_s = time.perf_counter() - t0
    entries = [e for e in rows if len(e.comm_ids) == 3]
    if not entries:
        raise SystemExit("no scenario with 3 communicators in the data")
    entry = entries[0]
    results = {
        "machine": machine(),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", ""),  # import cobev sets PASSIVE
        "load_avg_before": os.getloadavg(),
        "data": args.data,
        "scenario": list(entry.__dict__.values())[1:5] + [entry.augmented],
        "index_build_or_read_s": round(index_s, 2),
        "weights": "assets/forecaster.pt" if DEFAULT_WEIGHTS.is_file() else "untrained",
        "bars_ms": BARS_MS,
        "runs": {},
    }
    with tempfile.TemporaryDirectory() as tmp:
        for name, settings in (
            ("oracle", PipelineSettings(forecaster="oracle")),
            ("cnn", PipelineSettings(forecaster="cnn", weights=cnn_weights(Path(tmp)))),
        ):
            if args.forecaster not in ("both", name):
                continue
            dash = Dashboard(catalog, port=free_port(), settings=settings)
            try:
                run = single_client(dash, entry, args.repeats, args.only)
                if args.only == "all":
                    run["concurrent"] = concurrent(dash, entry, args.clients,
                                                   max(3, args.repeats // 4))
            finally:
                dash.stop()
            results["runs"][name] = run
            print(name, json.dumps(run, indent=1))
    results["load_avg_after"] = os.getloadavg()
    if args.only != "all" or args.forecaster != "both":
        return 0  # a partial run: printed, the committed results left as they are
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    (out / "app.json").write_text(json.dumps(results, indent=1))
    (out / "app.md").write_text(markdown(results))
    return 0


def markdown(r: dict) -> str:
    lines = [
        "# app: dashboard event-to-scene latency",
        "",
        f"Machine: {r['machine']}; OMP_WAIT_POLICY={r.get('omp_wait_policy') or 'unset'}; "
        "load average before/after: "
        f"{', '.join(f'{x:.2f}' for x in r['load_avg_before'])} / "
        f"{', '.join(f'{x:.2f}' for x in r['load_avg_after'])}.",
        f"Data: `{r['data']}`, scenario {r['scenario']} (scene, recording, frame0, ego, "
        f"augmented; ego + 3 communicators); CNN weights: {r['weights']}. "
        "Latency = user event sent by a websocket client until the redrawn scene node "
        "arrives back (no browser rendering); for a drag, the first window (the first scene "
        "node) and the plan window (the candidates' update: the pipeline's result), each "
        "move on an idle server; the concurrent clients' figure is their first windows.",
        "",
        "| what | forecaster | median | p90 | n | load (1 min) | bar |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    rows = [
        ("drag occluder (nothing cached): first window", "drag_occluder", "edit"),
        ("drag occluder (nothing cached): plan window", "drag_occluder_plan", "edit"),
        ("toggle communicator", "toggle_communicator", "edit"),
        ("mode switch (all)", "mode_switch", "edit"),
        ("mode switch, first visit", "mode_switch_first_visit", "edit"),
        ("time scrub one frame (all)", "time_scrub", "scrub"),
        ("time scrub, first pass", "time_scrub_first_pass", "scrub"),
    ]
    for name, run in r["runs"].items():
        for label, key, bar in rows:
            m = run[key]
            ok = "ok" if m["median_ms"] <= BARS_MS[bar] else "**over**"
            lines.append(
                f"| {label} | {name} | {m['median_ms']:.1f} ms | {m['p90_ms']:.1f} ms | "
                f"{m['n']} | {m['load_1min']:.2f} | <= {BARS_MS[bar]:.0f} ms {ok} |"
            )
        d = run.get("drag_continuous")
        if d:
            plan = d["plan_after_last_ms"]
            lines.append(
                f"| drag, continuous ({d['poses']} poses at 20 Hz): each pose to its (or a newer "
                f"pose's) first window | {name} | {d['median_ms']:.1f} ms | {d['p90_ms']:.1f} ms "
                f"| {d['n']} | {d['load_1min']:.2f} | plan window "
                f"{'-' if plan is None else f'{plan:.0f} ms'} after the last pose |"
            )
        c = run["concurrent"]
        lines.append(
            f"| {c['clients']} clients dragging at once | {name} | {c['median_ms']:.1f} ms | "
            f"{c['p90_ms']:.1f} ms | {c['n']} | {c['load_1min']:.2f} | "
            f"{c['edits_per_s']} edits/s served |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
