"""How much OCCUPIED IoU a motion model could gain over ``ctrv``: kinematic forecasts from the
*true* state (issue 21's forecaster bar, ``assets/MODEL_CARD.md``).

``ctrv`` (``cobev.forecast.cv``) estimates each agent's motion from the observer's own BEV
rasters. Here the same extrapolations start from the recorded state at t = 0 instead, so the
table separates what is lost estimating the motion from rasters from what no extrapolation of
the present can know (braking, turning, yielding that has not begun):

- ``state_cv``: the recorded velocity at t = 0, heading kept;
- ``state_ctrv``: the recorded speed and the turn rate of the last ``history_s``;
- ``state_ca``: straight, with the recorded speed change over the last ``history_s`` as a
  constant acceleration (speed clamped at 0);
- ``state_ctra``: both.

Each is scored like every forecaster of the model card: the agent's future observation with
every seen agent's future rows replaced by the extrapolation (its past untouched, so the set of
agents it saw is the same; an agent hidden at t = 0 is extrapolated from the last frame the
observer saw it at, as the observer knows it) against the truth forecaster's (``cobev.sensing.seen_future``),
OCCUPIED IoU at 1 s and over the 10 steps, beside the raster ``ctrv`` on the same samples.
These are bounds, not forecasters: an observer never has another agent's true state.

Run as ``python -m cobev.forecast.headroom --data ROOT [--scenarios-per-recording N] --out
F.json`` (writes F.json and F.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from cobev.classes import NUM_CLASSES
from cobev.forecast.metrics import confusion, occupied_iou

#: The state-based extrapolations (module docstring).
STATE_MODELS = ("state_cv", "state_ctrv", "state_ca", "state_ctra")
#: Frames per second of the recordings.
FPS = 10.0


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def extrapolate(state0: np.ndarray, state_back: np.ndarray | None, model: str, steps: int,
                history_s: float, pedestrian: bool = False) -> np.ndarray:
    """(steps, 5) states (x, y, yaw, vx, vy) at 1 .. ``steps`` frames after ``state0``.

    ``state_back`` is the state ``history_s`` earlier (None: unknown, then no turn rate and no
    acceleration). Pedestrians move at their velocity with the yaw of ``state0`` kept.
    """
    if model not in STATE_MODELS:
        raise ValueError(f"unknown state model {model!r}; choose one of {STATE_MODELS}")
    x, y, yaw, vx, vy = (float(v) for v in state0)
    speed = float(np.hypot(vx, vy))
    t = np.arange(1, steps + 1) / FPS
    turn = model in ("state_ctrv", "state_ctra") and state_back is not None and not pedestrian
    accel = model in ("state_ca", "state_ctra") and state_back is not None
    omega = _wrap(yaw - float(state_back[2])) / history_s if turn else 0.0
    a = (speed - float(np.hypot(state_back[3], state_back[4]))) / history_s if accel else 0.0
    # Direction of travel: the velocity's (it can differ from the box's yaw when reversing or
    # for pedestrians); a still agent stays where it is.
    head = float(np.arctan2(vy, vx)) if speed > 1e-6 else yaw
    t_stop = speed / -a if a < 0 else np.inf  # a braking agent stops and stays
    # Heading and speed over a fine grid (20 substeps a frame), positions by the trapezoid
    # rule; a stopped agent does not turn.
    fine = np.linspace(0.0, t[-1], len(t) * 20 + 1)
    moving = np.minimum(fine, t_stop)
    fv = np.maximum(speed + a * moving, 0.0)
    fth = head + omega * moving
    step = np.diff(fine)
    fx = np.concatenate([[0.0], np.cumsum(0.5 * step * (fv[1:] * np.cos(fth[1:])
                                                        + fv[:-1] * np.cos(fth[:-1])))])
    fy = np.concatenate([[0.0], np.cumsum(0.5 * step * (fv[1:] * np.sin(fth[1:])
                                                        + fv[:-1] * np.sin(fth[:-1])))])
    idx = np.arange(1, len(t) + 1) * 20
    px, py, th, v_t = x + fx[idx], y + fy[idx], fth[idx], fv[idx]
    yaw_t = yaw + (th - head)
    return np.stack([px, py, yaw_t, v_t * np.cos(th), v_t * np.sin(th)], axis=1)


def extrapolated_recording(recording, t0: int, agents, model: str, steps: int,
                           history_s: float = 0.5, last_seen: dict[int, int] | None = None):
    """A copy of ``recording`` whose rows of ``agents`` at frames ``t0 + 1 .. t0 + steps``
    hold ``model``'s extrapolation (rows that exist only: an agent that leaves keeps leaving);
    every other row unchanged. Each agent is extrapolated from its state at ``last_seen[a]``
    (default ``t0``): an observer knows an agent hidden at t = 0 only as it last saw it."""
    state = recording.state.copy()
    back = int(round(history_s * FPS))
    for a in agents:
        fr, st = recording.track(int(a))
        f0 = int(t0 if last_seen is None else last_seen.get(int(a), t0))
        i0 = np.searchsorted(fr, f0)
        if i0 >= len(fr) or fr[i0] != f0:
            continue
        ib = np.searchsorted(fr, f0 - back)
        s_back = st[ib] if ib < len(fr) and fr[ib] == f0 - back else None
        gap = int(t0) - f0
        pred = extrapolate(st[i0], s_back, model, gap + steps, history_s,
                           bool(recording.is_pedestrian[int(a)]))[gap:]
        rows = np.flatnonzero(recording.agent_index == int(a))
        k = recording.frame_ids[rows] - int(t0)
        sel = (k >= 1) & (k <= steps)
        state[rows[sel]] = pred[k[sel] - 1]
    return dataclasses.replace(recording, state=state)


def last_seen_frames(recording, agent: int, t0: int, window: int, lidar) -> dict[int, int]:
    """{other agent: the last of the ``window`` frames ending at ``t0`` at which ``agent``'s
    lidar hit it} (agents never hit are absent)."""
    from cobev.sensing import seen_during

    first = int(recording.frame_range[0])
    out: dict[int, int] = {}
    for f in range(int(t0), max(int(t0) - int(window) + 1, first) - 1, -1):
        hit = seen_during(recording, agent, np.array([f]), lidar)
        for a in np.flatnonzero(hit):
            out.setdefault(int(a), f)
    out.pop(int(agent), None)
    return out


def sample_confusions(recording, sc, agent: int, cfg, sim, models=STATE_MODELS,
                      with_ctrv: bool = True) -> dict[str, np.ndarray]:
    """{predictor: (T, C, C)} confusions of one (scenario, observer) sample against the truth
    forecaster's future, as the model card's samples are built (``dataset._pipeline_pair``)."""
    from cobev.forecast.heldout import predict
    from cobev.sensing import forecast_inputs, seen_future

    t0 = max(int(sc.frame0), int(recording.frame_range[0]))
    body = () if agent == sc.ego else (sc.ego,)
    window = len(sc.obs_frames)
    y = np.stack(seen_future(recording, agent, t0, cfg.horizon, window, sim, False, body))
    last = last_seen_frames(recording, agent, t0, window, sim.lidar)
    out = {}
    for m in models:
        rec_m = extrapolated_recording(recording, t0, sorted(last), m, cfg.horizon,
                                       last_seen=last)
        p = np.stack(seen_future(rec_m, agent, t0, cfg.horizon, window, sim, False, body))
        out[m] = np.stack([confusion(p[k], y[k], NUM_CLASSES) for k in range(len(y))])
    if with_ctrv:
        x = np.stack(forecast_inputs(recording, agent, t0, cfg.input_frames, sim, False, body))
        p = predict("ctrv", x[None], cfg.horizon, cfg.input_frames, sim.grid.resolution_m)[0]
        out["ctrv"] = np.stack([confusion(p[k], y[k], NUM_CLASSES) for k in range(len(y))])
    return out


def location_totals(recordings, cfg, sim, scenarios_per_recording: int, seed: int = 0
                    ) -> tuple[int, dict[str, np.ndarray]]:
    """(samples, {predictor: (T, C, C) summed confusions}) over a location's samples (the
    model card's seeded draw of scenarios, every observer: the ego and its supporters)."""
    from cobev.scenarios.windows import WindowConfig, make_scenarios

    total: dict[str, np.ndarray] = {}
    n = 0
    for source, rec in enumerate(recordings):
        scen = make_scenarios(rec, WindowConfig(stride_frames=10), seed=seed)
        rng = np.random.default_rng(np.random.SeedSequence([seed, source]))
        pick = np.sort(rng.permutation(len(scen))[:scenarios_per_recording])
        for i in pick:
            sc = scen[i]
            if len(sc.plan_frames) < cfg.horizon:
                continue
            for agent in (sc.ego, *sc.comm):
                cms = sample_confusions(rec, sc, int(agent), cfg, sim)
                for k, v in cms.items():
                    total[k] = total.get(k, 0) + v
                n += 1
    return n, total


def summary(n: int, total: dict[str, np.ndarray]) -> dict:
    """{"samples": n, predictor: {"iou_1s", "iou_all"}} of summed confusions."""
    return {"samples": n, **{k: {"iou_1s": occupied_iou(v[-1]),
                                 "iou_all": occupied_iou(v.sum(axis=0))}
                             for k, v in total.items()}}


def markdown(res: dict, command: str) -> str:
    """The results table (docs/results/forecast_headroom.md)."""
    names = ["ctrv", *STATE_MODELS]
    lines = [
        "# Forecaster headroom: kinematic extrapolation of the true state against ctrv",
        "",
        f"`{command}` (`cobev.forecast.headroom`; seed 0). OCCUPIED IoU at 1 s / over the 10 "
        "steps against the truth forecaster's future, the model card's samples (each "
        "location's recordings, the ego and its supporters). `ctrv`: the shipped non-learned "
        "forecaster on the agent's own rasters; `state_*`: the same kinds of extrapolation "
        "from the recorded state where the observer last saw each agent (bounds, not "
        "forecasters: no observer has another agent's true state).",
        "",
        "| location | samples | " + " | ".join(names) + " | best state - ctrv (1 s) |",
        "| --- | --- | " + " | ".join("---" for _ in names) + " | --- |",
    ]
    for loc, r in res.items():
        cells = [f"{r[k]['iou_1s']:.3f} / {r[k]['iou_all']:.3f}" for k in names]
        gap = max(r[k]["iou_1s"] for k in STATE_MODELS) - r["ctrv"]["iou_1s"]
        lines.append(f"| {loc} | {r['samples']} | " + " | ".join(cells) + f" | +{gap:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from cobev.config import SimConfig
    from cobev.data.root import DataRoot
    from cobev.forecast.model import ForecastConfig

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, required=True, help="data root (one set per location)")
    p.add_argument("--scenes", nargs="*", default=None, help="locations (default: every scene)")
    p.add_argument("--scenarios-per-recording", type=int, default=10)
    p.add_argument("--out", type=Path, required=True, help="JSON file written")
    args = p.parse_args(argv)
    root = DataRoot(args.data)
    cfg, sim = ForecastConfig(prior="ctrv"), SimConfig()
    res, pooled, n_all = {}, {}, 0
    t_start = time.perf_counter()
    for scene in args.scenes or root.scenes():
        recs = [root.load(scene, name) for name in root.recordings(scene)]
        n, total = location_totals(recs, cfg, sim, args.scenarios_per_recording)
        res[scene] = summary(n, total)
        n_all += n
        for k, v in total.items():
            pooled[k] = pooled.get(k, 0) + v
        print(scene, json.dumps(res[scene]), flush=True)
    res["pooled locations"] = summary(n_all, pooled)
    out = {"data": str(args.data), "scenarios_per_recording": args.scenarios_per_recording,
           "seconds": time.perf_counter() - t_start, "locations": res}
    for path, text in ((args.out, json.dumps(out, indent=1)),
                       (args.out.with_suffix(".md"), markdown(res, "python -m "
                        "cobev.forecast.headroom --data ../shared/interaction/DR-v1_0 "
                        f"--scenarios-per-recording {args.scenarios_per_recording} --out "
                        f"{args.out.name}"))):
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return 0


__all__ = ["STATE_MODELS", "extrapolate", "extrapolated_recording", "last_seen_frames",
           "location_totals", "markdown", "summary",
           "sample_confusions"]

if __name__ == "__main__":
    sys.exit(main())
