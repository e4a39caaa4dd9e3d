"""Training the forecaster: class-weighted cross-entropy, Adam, checkpoints, held-out metrics.

``fit`` trains on arrays (used by the tests on toy samples); ``train`` builds the samples from
scenes, caches them as ``samples.npz`` in the output folder, fits and saves the weights.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from cobev.classes import NUM_CLASSES
from cobev.forecast.dataset import ForecastSamples
from cobev.forecast.io import save_forecaster
from cobev.forecast.metrics import SegMetrics, confusion
from cobev.forecast.model import ForecastConfig, ForecastNet, _argmax_classes


@dataclass(frozen=True)
class FitConfig:
    """Optimisation schedule.

    Attributes:
        epochs: passes over the training samples.
        batch_size: samples per step.
        lr: Adam learning rate (cosine-decayed to 5% over the run: steps or the time limit,
            whichever runs out first; ``lr_factor``).
        weight_decay: Adam weight decay.
        class_weight_power: class weights = (frequency) ** -power, normalised to mean 1 over
            the classes present (0.5: inverse square root, OCCUPIED weighted up).
        max_class_weight: clip on any one class weight.
        flip: random mirror across the agent's x axis (rows) as augmentation.
        seed: seeds torch and the shuffling.
        num_threads: torch CPU threads.
        time_limit_s: stop after this many seconds of training (None: no limit).
        progress: show a tqdm bar.
    """

    epochs: int = 8
    batch_size: int = 8
    lr: float = 3e-3
    weight_decay: float = 1e-5
    class_weight_power: float = 0.5
    max_class_weight: float = 20.0
    flip: bool = True
    seed: int = 0
    num_threads: int = 2
    time_limit_s: float | None = None
    progress: bool = True


@dataclass(frozen=True)
class TrainResult:
    """What a training run produced.

    Attributes:
        model: the trained net (eval mode).
        history: one dict per epoch: epoch, train_loss, val metrics, seconds.
        metrics: held-out metrics of the final model (``SegMetrics.as_dict``), {} without val.
        class_weights: (4,) the cross-entropy weights used.
        num_train, num_val: sample counts.
        seconds: wall time of the fit.
        weights_path: where the weights went (None for ``fit`` alone).
    """

    model: ForecastNet
    history: list[dict]
    metrics: dict
    class_weights: np.ndarray
    num_train: int
    num_val: int
    seconds: float
    weights_path: Path | None = None
    extra: dict = field(default_factory=dict)


def class_weights(y: np.ndarray, power: float = 0.5, max_weight: float = 20.0) -> np.ndarray:
    """(4,) float32 weights (frequency ** -power), mean 1 over present classes, clipped."""
    counts = np.bincount(y.ravel(), minlength=NUM_CLASSES).astype(np.float64)
    present = counts > 0
    w = np.zeros(NUM_CLASSES)
    w[present] = (counts[present] / counts.sum()) ** -power
    w[present] /= w[present].mean()
    return np.clip(w, 0.0, max_weight).astype(np.float32)


def lr_factor(step: int, total_steps: int, elapsed_s: float = 0.0,
              time_limit_s: float | None = None) -> float:
    """Cosine decay to 5% over the run's progress.

    Progress is the larger of the share of steps done and, under a time limit, the share of
    the time limit spent, so a run the time limit cuts short still ends at the low rate.
    """
    frac = min(step, total_steps) / max(total_steps, 1)
    if time_limit_s is not None and time_limit_s > 0:
        frac = max(frac, min(elapsed_s / time_limit_s, 1.0))
    return float(0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * frac)))


def loss_fn(logits: torch.Tensor, y: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Class-weighted cross-entropy over (B, T, 4, H, W) logits and (B, T, H, W) targets."""
    b, t, c, h, w = logits.shape
    return F.cross_entropy(logits.reshape(b * t, c, h, w), y.reshape(b * t, h, w).long(), weight=weights)


def evaluate(model: ForecastNet, samples: ForecastSamples, batch_size: int = 16) -> SegMetrics:
    """Held-out metrics of argmax forecasts against the targets."""
    model.eval()
    samples = samples.with_prior(model.cfg)
    cm = np.zeros((NUM_CLASSES, NUM_CLASSES), dtype=np.int64)
    with torch.inference_mode():
        for i in range(0, len(samples), batch_size):
            logits = model(torch.from_numpy(samples.x[i : i + batch_size]),
                           _prior_batch(samples, slice(i, i + batch_size)))
            pred = _argmax_classes(logits).numpy()
            cm += confusion(pred, samples.y[i : i + batch_size])
    return SegMetrics.from_confusion(cm)


def _prior_batch(samples: ForecastSamples, idx) -> torch.Tensor | None:
    return None if samples.prior is None else torch.from_numpy(samples.prior[idx])


def fit(
    train_set: ForecastSamples, val_set: ForecastSamples | None, model_cfg: ForecastConfig,
    cfg: FitConfig = FitConfig(), checkpoint_dir: Path | None = None,
    model: ForecastNet | None = None,
) -> TrainResult:
    """Train a ForecastNet on samples; evaluate on ``val_set`` after each epoch."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.num_threads)
    rng = np.random.default_rng(cfg.seed)
    model = model or ForecastNet(model_cfg)
    train_set = train_set.with_prior(model.cfg)  # the motion prior, once (not per epoch)
    if val_set is not None:
        val_set = val_set.with_prior(model.cfg)
    weights_np = class_weights(train_set.y, cfg.class_weight_power, cfg.max_class_weight)
    weights = torch.from_numpy(weights_np)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = max(1, int(np.ceil(len(train_set) / cfg.batch_size)))
    total = steps_per_epoch * cfg.epochs
    clock = {"t0": time.perf_counter()}
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, total, time.perf_counter() - clock["t0"], cfg.time_limit_s)
    )
    bar = None
    if cfg.progress:
        from tqdm import tqdm

        bar = tqdm(total=total, desc="train", unit="step")
    history: list[dict] = []
    t0 = clock["t0"] = time.perf_counter()
    stop = False
    for epoch in range(cfg.epochs):
        model.train()
        order = rng.permutation(len(train_set))
        losses = []
        for s in range(steps_per_epoch):
            idx = np.sort(order[s * cfg.batch_size : (s + 1) * cfg.batch_size])
            x = torch.from_numpy(train_set.x[idx])
            y = torch.from_numpy(train_set.y[idx])
            prior = _prior_batch(train_set, idx)
            if cfg.flip and rng.random() < 0.5:
                x, y = x.flip(-2), y.flip(-2)
                prior = None if prior is None else prior.flip(-2)
            loss = loss_fn(model(x, prior), y, weights)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            losses.append(float(loss.detach()))
            if bar is not None:
                bar.update(1)
                bar.set_postfix(epoch=epoch, loss=f"{np.mean(losses[-20:]):.4f}")
            if cfg.time_limit_s is not None and time.perf_counter() - t0 > cfg.time_limit_s:
                stop = True
                break
        entry = {"epoch": epoch, "train_loss": float(np.mean(losses)), "seconds": time.perf_counter() - t0}
        if val_set is not None and len(val_set):
            entry.update(evaluate(model, val_set).as_dict())
        history.append(entry)
        if checkpoint_dir is not None:
            save_forecaster(Path(checkpoint_dir) / "checkpoint.pt", model, model_cfg, {"epoch": epoch, **entry})
        if stop:
            break
    if bar is not None:
        bar.close()
    model.eval()
    metrics = {}
    if val_set is not None and len(val_set):
        # The last epoch's entry already scored this very model (nothing trains after it).
        last = history[-1] if history else {}
        metrics = {k: v for k, v in last.items() if k not in ("epoch", "train_loss", "seconds")} \
            if "pixel_accuracy" in last else evaluate(model, val_set).as_dict()
    return TrainResult(
        model=model, history=history, metrics=metrics, class_weights=weights_np,
        num_train=len(train_set), num_val=0 if val_set is None else len(val_set),
        seconds=time.perf_counter() - t0,
    )


def write_report(result: TrainResult, out_dir: Path, extra: dict | None = None) -> Path:
    """``metrics.json`` beside the weights: history, held-out metrics, counts, timing."""
    out = {
        "metrics": result.metrics, "history": result.history,
        "class_weights": result.class_weights.tolist(), "num_train": result.num_train,
        "num_val": result.num_val, "seconds": result.seconds, **(extra or {}),
    }
    path = Path(out_dir) / "metrics.json"
    path.write_text(json.dumps(out, indent=2, default=float))
    return path


def fit_config_dict(cfg: FitConfig) -> dict:
    return asdict(cfg)
