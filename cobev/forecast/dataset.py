"""Training samples for the forecaster: inputs, targets, and a leak-free held-out split.

A sample is one agent in one scenario: inputs ``x`` are its aligned observations at the
``ForecastConfig.input_frames``, targets ``y`` its future at the scenario's plan frames, in
its t = 0 grid. Two targets (``TARGETS``):

- ``"seen"`` (the default since the motion-prior model): exactly what the pipeline's truth
  forecaster gives the planner (``cobev.sensing.seen_future``): the true future occupancy of
  every agent the observer saw in its observation window, also where it walks behind an
  occluder, the SHADOW the scene casts from the t = 0 pose, nothing of agents it never saw.
  Inputs are built by the functions the pipeline calls too (``cobev.sensing.forecast_inputs``;
  a supporter observes with the ego as a planner body), so the net learns on exactly the
  rasters it meets in Table 1, and the truth forecaster is the perfect version of it.
- ``"observation"``: the true future observations with the sensor held at the t = 0 pose
  (``future_observations``; DESIGN.md section 4): agents vanish behind occluders and agents
  never seen appear, neither of which a forecaster can know (the first shipped model's target).

Everything is uint8 and cached as ``.npz``; ``prior`` (optional) holds the motion prior of
each sample's inputs (``prior.prior_masks``), computed once before a fit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cobev.classes import BevClass
from cobev.forecast.model import ForecastConfig

#: Frames a scenario spans (30 observed + 10 planned); windows closer than this overlap.
WINDOW_FRAMES = 40
#: What a sample's target is (module docstring).
TARGETS = ("seen", "observation")


@dataclass(frozen=True)
class ForecastSamples:
    """A stack of training samples.

    Attributes:
        x: (S, F, H, W) uint8 input classes, oldest frame first, aligned to t = 0.
        y: (S, T, H, W) uint8 target classes at t = 1..T.
        source: (S,) int, which recording (scene + recording) each sample comes from.
        frame0: (S,) int, the sample's t = 0 frame in that recording.
        prior: (S, T, H, W) uint8 motion prior of each sample's inputs, or None.
        prior_of: ``prior.prior_tag`` of the config (and prior code) that computed ``prior``;
            a prior cached by another one is computed again (``with_prior``).
    """

    x: np.ndarray
    y: np.ndarray
    source: np.ndarray
    frame0: np.ndarray
    prior: np.ndarray | None = None
    prior_of: str = ""

    def __post_init__(self) -> None:
        s = self.x.shape[0]
        if self.x.ndim != 4 or self.y.ndim != 4 or self.y.shape[0] != s:
            raise ValueError(f"bad sample shapes x {self.x.shape}, y {self.y.shape}")
        if self.x.dtype != np.uint8 or self.y.dtype != np.uint8:
            raise ValueError("samples must be uint8 class rasters")
        if self.source.shape != (s,) or self.frame0.shape != (s,):
            raise ValueError("source and frame0 must be (S,)")
        if self.prior is not None and (self.prior.shape != self.y.shape or self.prior.dtype != np.uint8):
            raise ValueError(f"prior {self.prior.shape} must be uint8 shaped like y {self.y.shape}")

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def subset(self, idx: np.ndarray) -> ForecastSamples:
        prior = None if self.prior is None else self.prior[idx]
        return ForecastSamples(self.x[idx], self.y[idx], self.source[idx], self.frame0[idx], prior,
                               self.prior_of)

    def with_prior(self, cfg: ForecastConfig, batch: int = 64) -> ForecastSamples:
        """These samples with ``prior`` computed for ``cfg`` (unchanged if it reads none, or
        if the prior they hold was computed for the same ``prior_tag``)."""
        from cobev.forecast.prior import prior_masks, prior_tag

        if cfg.prior == "none":
            return self
        tag = prior_tag(cfg)
        if self.prior is not None and self.prior_of == tag:
            return self
        prior = np.empty(self.y.shape, np.uint8)
        for i in range(0, len(self), batch):
            prior[i : i + batch] = prior_masks(self.x[i : i + batch], cfg)
        return ForecastSamples(self.x, self.y, self.source, self.frame0, prior, tag)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        extra = {} if self.prior is None else {"prior": self.prior,
                                                "prior_of": np.array(self.prior_of)}
        np.savez_compressed(tmp, x=self.x, y=self.y, source=self.source, frame0=self.frame0, **extra)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> ForecastSamples:
        with np.load(Path(path), allow_pickle=False) as z:
            prior = z["prior"] if "prior" in z.files else None
            tag = str(z["prior_of"]) if "prior_of" in z.files else ""
            return cls(z["x"], z["y"], z["source"], z["frame0"], prior, tag)

    @classmethod
    def concatenate(cls, parts: list[ForecastSamples]) -> ForecastSamples:
        cols = [np.concatenate([getattr(p, k) for p in parts]) for k in ("x", "y", "source", "frame0")]
        priors, tags = [p.prior for p in parts], {p.prior_of for p in parts}
        same = bool(priors) and all(q is not None for q in priors) and len(tags) == 1
        return cls(*cols, np.concatenate(priors) if same else None, tags.pop() if same else "")


def split_held_out(
    source: np.ndarray, frame0: np.ndarray, val_fraction: float, seed: int,
    block_frames: int = 200, gap_frames: int = WINDOW_FRAMES,
) -> tuple[np.ndarray, np.ndarray]:
    """Held-out split by time block, without leakage of overlapping windows.

    Each recording is cut into blocks of ``block_frames``; a seeded random ``val_fraction`` of
    the blocks is held out; training samples whose t = 0 lies within ``gap_frames`` of any
    held-out sample of the same recording are dropped (their windows would overlap).

    Returns:
        (train_idx, val_idx) int arrays.
    """
    source = np.asarray(source, dtype=np.int64)
    frame0 = np.asarray(frame0, dtype=np.int64)
    block = source * (1 << 32) + frame0 // block_frames
    blocks = np.unique(block)
    rng = np.random.default_rng(seed)
    n_val = max(1, int(round(val_fraction * len(blocks)))) if len(blocks) > 1 else 0
    val_blocks = rng.choice(blocks, size=n_val, replace=False) if n_val else np.array([], np.int64)
    is_val = np.isin(block, val_blocks)
    keep = ~is_val
    for src in np.unique(source[is_val]):
        vf = frame0[is_val & (source == src)]
        same = keep & (source == src)
        near = np.abs(frame0[same, None] - vf[None, :]).min(axis=1) < gap_frames
        keep[np.nonzero(same)[0][near]] = False
    return np.nonzero(keep)[0], np.nonzero(is_val)[0]


def toy_samples(
    num: int, cfg: ForecastConfig, seed: int = 0, num_boxes: int = 3, speed_cells: float = 0.6
) -> ForecastSamples:
    """Random boxes moving at constant velocity seen from the grid centre (tests only).

    OUT_OF_RANGE outside a disc, OCCUPIED on boxes, SHADOW behind them (sampled along the
    sight line), EMPTY elsewhere.
    """
    rng = np.random.default_rng(seed)
    h, w = cfg.grid
    rr, cc = np.mgrid[0:h, 0:w] + 0.5
    cy, cx = h / 2, w / 2
    in_range = (rr - cy) ** 2 + (cc - cx) ** 2 <= (0.45 * min(h, w)) ** 2
    fracs = np.linspace(0.15, 0.95, 8)

    def raster(centres: np.ndarray, half: np.ndarray) -> np.ndarray:
        def occ_at(r, c):
            hit = np.zeros(r.shape, dtype=bool)
            for (br, bc), (hr, hc) in zip(centres, half, strict=True):
                hit |= (np.abs(r - br) <= hr) & (np.abs(c - bc) <= hc)
            return hit

        occ = occ_at(rr, cc)
        shadow = np.zeros_like(occ)
        for f in fracs:
            shadow |= occ_at(cy + f * (rr - cy), cx + f * (cc - cx))
        out = np.full((h, w), BevClass.EMPTY, dtype=np.uint8)
        out[shadow & ~occ] = BevClass.SHADOW
        out[occ] = BevClass.OCCUPIED
        out[~in_range] = BevClass.OUT_OF_RANGE
        return out

    times = list(cfg.input_frames) + list(range(1, cfg.horizon + 1))
    xs, ys = [], []
    for _ in range(num):
        start = rng.uniform([0.15 * h, 0.15 * w], [0.85 * h, 0.85 * w], size=(num_boxes, 2))
        vel = rng.normal(0.0, speed_cells, size=(num_boxes, 2))
        half = rng.uniform(1.0, 2.5, size=(num_boxes, 2))
        frames = np.stack([raster(start + t * vel, half) for t in times])
        xs.append(frames[: cfg.num_inputs])
        ys.append(frames[cfg.num_inputs :])
    return ForecastSamples(
        np.stack(xs), np.stack(ys), np.zeros(num, dtype=np.int64), np.arange(num, dtype=np.int64) * 1000
    )


def scenario_samples(recording, scenarios, cfg: ForecastConfig, sim_cfg, source: int,
                     gt_vision_share: float = 0.0, seed: int = 0, target: str = "seen"
                     ) -> ForecastSamples:
    """Samples for the ego and every communicator of each scenario of one recording.

    Args:
        recording: a ``cobev.data.Recording``.
        scenarios: ``cobev.scenarios.Scenario`` objects of that recording.
        cfg: which observation frames feed the net and the horizon.
        sim_cfg: ``cobev.config.SimConfig`` of the sensor simulation.
        source: id stored in ``ForecastSamples.source``.
        gt_vision_share: share of samples (seeded draw per sample) observed with ground-truth
            vision, inputs and target alike (no occlusion, no SHADOW), so that the same model
            also serves the ``ego*`` row instead of meeting shadow-free input only at test time.
        seed: seeds that draw (with ``source``).
        target: ``"seen"`` or ``"observation"`` (module docstring).
    """
    if target not in TARGETS:
        raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(source), 0x67F]))
    from cobev.sensing import future_observations, observation_sequence

    xs, ys, f0 = [], [], []
    for sc in scenarios:
        obs_frames = np.asarray(sc.obs_frames)[cfg.obs_indices(len(sc.obs_frames))]
        plan_frames = np.asarray(sc.plan_frames)[: cfg.horizon]
        for agent in (sc.ego, *sc.comm):
            gt = bool(gt_vision_share > 0 and rng.random() < gt_vision_share)
            if target == "seen":
                x, y = _pipeline_pair(recording, sc, agent, gt, cfg, sim_cfg)
            else:
                x = observation_sequence(recording, agent, obs_frames, sim_cfg, ground_truth=gt)
                y = future_observations(recording, agent, sc.frame0, plan_frames, sim_cfg,
                                        ground_truth=gt)
            xs.append(x)
            ys.append(y)
            f0.append(sc.frame0)
    h, w = sim_cfg.grid.size
    if not xs:
        return ForecastSamples(
            np.zeros((0, cfg.num_inputs, h, w), np.uint8), np.zeros((0, cfg.horizon, h, w), np.uint8),
            np.zeros(0, np.int64), np.zeros(0, np.int64),
        )
    return ForecastSamples(
        np.stack(xs).astype(np.uint8), np.stack(ys).astype(np.uint8),
        np.full(len(xs), source, dtype=np.int64), np.asarray(f0, dtype=np.int64),
    )


def _pipeline_pair(recording, sc, agent: int, gt: bool, cfg: ForecastConfig, sim_cfg):
    """(inputs, target) of one agent as the pipeline builds them: the CNN's input rasters and
    the truth forecaster's future (``cobev.sensing.forecast_inputs`` and ``seen_future``, the
    functions ``cobev.pipeline.forecasts`` calls; a supporter observes with the ego as a
    planner body)."""
    from cobev.sensing import forecast_inputs, seen_future

    if len(sc.plan_frames) < cfg.horizon:
        raise ValueError(f"scenario at frame {sc.frame0} plans {len(sc.plan_frames)} frames, "
                         f"fewer than the horizon {cfg.horizon}")
    t0 = max(int(sc.frame0), int(recording.frame_range[0]))
    body = () if agent == sc.ego else (sc.ego,)
    x = forecast_inputs(recording, agent, t0, cfg.input_frames, sim_cfg, gt, body)
    y = seen_future(recording, agent, t0, cfg.horizon, len(sc.obs_frames), sim_cfg, gt, body)
    return np.stack(x), np.stack(y)
