"""How close the synthetic presets are to real traffic: speed, gap and density histograms.

Per vehicle row (pedestrians and bicycles left out), on every ``frame_step``-th frame:

- **speed**: ``hypot(vx, vy)`` in m/s; a row is *moving* above ``MOVING_MPS``;
- **gap**: bumper-to-bumper distance (m) to the leader, the nearest other vehicle ahead whose
  centre lies within ``LANE_HALF_M`` of the row's heading line and whose heading is within 45
  degrees (map-free, so it is computed the same way on every location); rows with no leader
  within ``MAX_GAP_M`` count in ``leader_share`` only;
- **density**: other vehicles whose centre is within ``RANGE_M`` (the lidar range), i.e. what
  one agent's sensor could see.

The distance between two locations (or pools of them) is the 1-Wasserstein distance of each
sample set (m/s, m, vehicles) plus the difference in moving share.

Run ``python -m cobev.data.synthetic.realism --data ../shared/interaction/DR-v1_0 --out
benchmarks/results/realism`` to write ``realism.json`` and ``realism.md`` (the synthetic presets
at seeds 0 and 1000-1003, 120 s each, against every real location and their pool).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import wasserstein_distance

MOVING_MPS = 0.5
LANE_HALF_M = 1.75
MAX_GAP_M = 100.0
RANGE_M = 40.0
SPEED_BINS = np.arange(0.0, 21.0, 1.0)
GAP_BINS = np.arange(0.0, 62.0, 2.0)
DENSITY_BINS = np.arange(0.0, 42.0, 2.0)


@dataclass(frozen=True)
class TrafficStats:
    """Samples of one location (or a pool of them).

    Attributes:
        speed_mps: (N,) speed of every sampled vehicle row.
        gap_m: (G,) bumper-to-bumper gap of the rows that have a leader within MAX_GAP_M.
        density: (N,) other vehicles within RANGE_M of each row.
    """

    speed_mps: np.ndarray
    gap_m: np.ndarray
    density: np.ndarray

    @property
    def moving_share(self) -> float:
        return float(np.mean(self.speed_mps > MOVING_MPS)) if len(self.speed_mps) else float("nan")

    @property
    def leader_share(self) -> float:
        return float(len(self.gap_m) / len(self.speed_mps)) if len(self.speed_mps) else float("nan")

    @classmethod
    def pool(cls, parts: list[TrafficStats]) -> TrafficStats:
        return cls(*(np.concatenate([getattr(p, k) for p in parts])
                     for k in ("speed_mps", "gap_m", "density")))

    def summary(self) -> dict:
        moving = self.speed_mps[self.speed_mps > MOVING_MPS]
        return {
            "rows": int(len(self.speed_mps)), "moving_share": self.moving_share,
            "speed_moving_median_mps": float(np.median(moving)) if len(moving) else float("nan"),
            "leader_share": self.leader_share,
            "gap_median_m": float(np.median(self.gap_m)) if len(self.gap_m) else float("nan"),
            "density_mean": float(np.mean(self.density)) if len(self.density) else float("nan"),
            "hist_speed": np.histogram(np.minimum(self.speed_mps, SPEED_BINS[-1] - 1e-9),
                                       SPEED_BINS)[0].tolist(),
            "hist_gap": np.histogram(np.minimum(self.gap_m, GAP_BINS[-1] - 1e-9), GAP_BINS)[0].tolist(),
            "hist_density": np.histogram(np.minimum(self.density, DENSITY_BINS[-1] - 1e-9),
                                         DENSITY_BINS)[0].tolist(),
        }


def frame_stats(xy: np.ndarray, yaw: np.ndarray, vel: np.ndarray, length: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(speed (K,), gap (K,) with inf where no leader, density (K,)) of one frame's vehicles.

    Args:
        xy: (K, 2) centres; yaw: (K,) headings; vel: (K, 2) velocities; length: (K,) metres.
    """
    d = xy[None, :, :] - xy[:, None, :]  # Shape: (K, K, 2) from row i to vehicle j
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    ahead = c * d[..., 0] + s * d[..., 1]
    side = -s * d[..., 0] + c * d[..., 1]
    dyaw = np.abs(np.angle(np.exp(1j * (yaw[None, :] - yaw[:, None]))))
    gap = ahead - 0.5 * (length[:, None] + length[None, :])
    lead = (ahead > 0) & (np.abs(side) < LANE_HALF_M) & (dyaw < np.pi / 4)
    np.fill_diagonal(lead, False)
    gap = np.where(lead, np.maximum(gap, 0.0), np.inf).min(axis=1) if len(xy) else np.zeros(0)
    dist = np.hypot(d[..., 0], d[..., 1])
    density = (dist < RANGE_M).sum(axis=1) - 1
    return np.hypot(vel[:, 0], vel[:, 1]), gap, density


def recording_stats(rec, frame_step: int = 10) -> TrafficStats:
    """TrafficStats of the vehicles of a ``cobev.data.Recording`` every ``frame_step`` frames."""
    f0, f1 = rec.frame_range
    speeds, gaps, dens = [], [], []
    for frame in range(f0, f1 + 1, frame_step):
        b = rec.boxes_at(frame)
        b = b.select(~rec.is_pedestrian[b.agent_index])
        if len(b) == 0:
            continue
        sp, gap, de = frame_stats(b.xy, b.yaw, b.velocity, b.length)
        speeds.append(sp)
        gaps.append(gap[gap <= MAX_GAP_M])
        dens.append(de.astype(np.float64))
    if not speeds:
        z = np.zeros(0)
        return TrafficStats(z, z, z)
    return TrafficStats(np.concatenate(speeds), np.concatenate(gaps), np.concatenate(dens))


def distance(a: TrafficStats, b: TrafficStats) -> dict:
    """W1 distances of speed (m/s), gap (m) and density (vehicles), moving-share difference."""
    return {
        "w1_speed_mps": float(wasserstein_distance(a.speed_mps, b.speed_mps)),
        "w1_gap_m": float(wasserstein_distance(a.gap_m, b.gap_m)),
        "w1_density": float(wasserstein_distance(a.density, b.density)),
        "moving_share_diff": a.moving_share - b.moving_share,
    }


def kind_of(scene: str) -> str:
    """``intersection``, ``roundabout``, ``merge`` or ``other`` from a scene name."""
    low = scene.lower()
    return next((k for k in ("intersection", "roundabout", "merge") if k in low), "other")


def _table(stats: dict[str, TrafficStats], real_pool: TrafficStats,
           by_kind: dict[str, TrafficStats]) -> list[str]:
    lines = ["| location | rows | moving | moving speed median (m/s) | leader within 100 m | "
             "gap median (m) | vehicles within 40 m | W1 speed / gap / density vs real pool | "
             "vs real of its kind |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, st in stats.items():
        s, d = st.summary(), distance(st, real_pool)
        kind = by_kind.get(kind_of(name))
        dk = distance(st, kind) if kind is not None and kind is not st else None
        vk = (f"{dk['w1_speed_mps']:.2f} / {dk['w1_gap_m']:.1f} / {dk['w1_density']:.1f}"
              if dk else "-")
        lines.append(
            f"| {name} | {s['rows']} | {100 * s['moving_share']:.0f}% | "
            f"{s['speed_moving_median_mps']:.1f} | {100 * s['leader_share']:.0f}% | "
            f"{s['gap_median_m']:.1f} | {s['density_mean']:.1f} | "
            f"{d['w1_speed_mps']:.2f} / {d['w1_gap_m']:.1f} / {d['w1_density']:.1f} | {vk} |")
    return lines


def measure(real_root: Path, seeds: tuple[int, ...], duration_s: float, frame_step: int) -> dict:
    """{"real": {scene: stats}, "synthetic": {scene: stats}} (stats pooled over recordings/seeds)."""
    from cobev.data.root import DataRoot
    from cobev.data.synthetic import SCENES, generate_scene

    root = DataRoot(real_root)
    real = {scene: TrafficStats.pool([recording_stats(root.load(scene, r), frame_step)
                                      for r in root.recordings(scene)])
            for scene in root.scenes()}
    syn = {name: TrafficStats.pool([recording_stats(generate_scene(name, s, duration_s)[0],
                                                    frame_step) for s in seeds])
           for name in SCENES}
    return {"real": real, "synthetic": syn}


def report(real: dict[str, TrafficStats], syn: dict[str, TrafficStats]) -> tuple[dict, str]:
    """(JSON-able results, markdown table) of the synthetic presets against the real locations."""
    real_pool = TrafficStats.pool(list(real.values()))
    by_kind = {k: TrafficStats.pool([v for n, v in real.items() if kind_of(n) == k])
               for k in {kind_of(n) for n in real}}
    syn_pool = TrafficStats.pool(list(syn.values()))
    # The real locations hold no highway: the pool of the kinds they do hold is the fair one.
    syn_matched = TrafficStats.pool([v for k, v in syn.items() if kind_of(k) in by_kind])
    rows = {**{f"real {k}": v for k, v in real.items()}, "real pool": real_pool,
            **{f"synthetic {k}": v for k, v in syn.items()}, "synthetic pool": syn_pool,
            "synthetic pool of the real kinds": syn_matched}
    md = _table(rows, real_pool, by_kind)
    out = {"constants": {"moving_mps": MOVING_MPS, "lane_half_m": LANE_HALF_M,
                         "max_gap_m": MAX_GAP_M, "range_m": RANGE_M,
                         "speed_bins": SPEED_BINS.tolist(), "gap_bins": GAP_BINS.tolist(),
                         "density_bins": DENSITY_BINS.tolist()},
           "locations": {k: {**v.summary(), "vs_real_pool": distance(v, real_pool)}
                         for k, v in rows.items()},
           "synthetic_pool_vs_real_pool": distance(syn_pool, real_pool),
           "synthetic_real_kinds_vs_real_pool": distance(syn_matched, real_pool),
           "synthetic_vs_real_of_its_kind": {k: distance(v, by_kind[kind_of(k)])
                                             for k, v in syn.items() if kind_of(k) in by_kind}}
    return out, "\n".join(md)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, required=True, help="real INTERACTION root")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1000, 1001, 1002, 1003])
    p.add_argument("--duration-s", type=float, default=120.0)
    p.add_argument("--frame-step", type=int, default=10)
    p.add_argument("--out", type=Path, required=True, help="OUT.json and OUT.md are written")
    args = p.parse_args(argv)
    m = measure(args.data, tuple(args.seeds), args.duration_s, args.frame_step)
    res, md = report(m["real"], m["synthetic"])
    res["seeds"], res["duration_s"], res["frame_step"] = args.seeds, args.duration_s, args.frame_step
    text = (f"# realism: synthetic presets against the real locations\n\nSynthetic seeds "
            f"{args.seeds}, {args.duration_s:.0f} s each; every {args.frame_step}th frame; "
            f"vehicles only (`python -m cobev.data.synthetic.realism`).\n\n{md}\n\n"
            "Synthetic pool vs real pool: "
            + ", ".join(f"{k} {v:.3f}" for k, v in res["synthetic_pool_vs_real_pool"].items())
            + ".\nSynthetic intersection + roundabout vs real pool: "
            + ", ".join(f"{k} {v:.3f}" for k, v in res["synthetic_real_kinds_vs_real_pool"].items())
            + ".\n")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    for suffix, body in ((".json", json.dumps(res, indent=2)), (".md", text)):
        path = args.out.with_suffix(suffix)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(body)
        tmp.replace(path)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
