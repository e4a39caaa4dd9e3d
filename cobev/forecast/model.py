"""Eq. (1)-(3): the forecaster Phi, its output Forecast (P, M), and ground-truth forecasts.

``ForecastNet`` is a small U-Net over the one-hot BEV classes of a subsampled observation
window (default t = -20, -15, -10, -5, 0; 20 input channels). The encoder works at 1/2, 1/4
and 1/8 resolution (dilated 3x3 convolutions at 1/8 give a receptive field of about 60 m);
the decoder upsamples bilinearly back to 1/2 with skips, predicts logits for every
(future step, class) there, upsamples them bilinearly to full resolution and adds a full-
resolution 1x1 "skip" from the last observed frame's one-hot, so static structure (the
OUT_OF_RANGE disc, near shadows) stays sharp at cell level.

The output type ``Forecast`` and the masks of Eq. (3) live in ``types.py`` (numpy only), the
motion prior the net reads in ``prior.py``; both are re-exported here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from cobev.classes import NUM_CLASSES, BevClass
from cobev.forecast.prior import PRIORS, prior_masks, prior_tag
from cobev.forecast.types import Forecast, ground_truth_forecast, semantic_masks

#: Logit scale the prior skip starts with: a fresh net forecasts the prior at about 95%.
PRIOR_GAIN = 3.0


@dataclass(frozen=True)
class ForecastConfig:
    """Shape and width of the forecaster.

    Attributes:
        input_frames: observation times fed to the net, relative to t = 0 (the last observed
            frame), ascending, each in [-29, 0], ending at 0 (the frame the rasters align to).
        horizon: T+, number of future steps forecast (t = 1..horizon).
        grid: (rows, cols) of the BEV raster; both divisible by 8.
        channels: encoder widths at 1/2, 1/4 and 1/8 resolution.
        prior: ``"none"`` or ``"ctrv"``: the motion prior the net reads (module docstring).
        resolution_m: metres per cell of the grid (the prior's speeds).
    """

    input_frames: tuple[int, ...] = (-20, -15, -10, -5, 0)
    horizon: int = 10
    grid: tuple[int, int] = (160, 160)
    channels: tuple[int, int, int] = (16, 32, 64)
    prior: str = "none"
    resolution_m: float = 0.5

    def __post_init__(self) -> None:
        fr = tuple(int(f) for f in self.input_frames)
        if not fr or list(fr) != sorted(set(fr)) or fr[0] < -29 or fr[-1] != 0:
            raise ValueError(f"input_frames must be ascending, unique, in [-29, 0], end at 0: {fr}")
        if self.horizon < 1:
            raise ValueError("horizon must be >= 1")
        if self.grid[0] % 8 or self.grid[1] % 8:
            raise ValueError(f"grid {self.grid} must be divisible by 8")
        if len(self.channels) != 3:
            raise ValueError("channels must hold three widths")
        if self.prior not in PRIORS:
            raise ValueError(f"prior must be one of {PRIORS}, got {self.prior!r}")
        if not self.resolution_m > 0:
            raise ValueError("resolution_m must be > 0")
        object.__setattr__(self, "input_frames", fr)
        object.__setattr__(self, "grid", tuple(int(g) for g in self.grid))
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))

    @property
    def num_inputs(self) -> int:
        return len(self.input_frames)

    def obs_indices(self, window: int = 30) -> np.ndarray:
        """Indices into a ``window``-frame observation sequence (last = t 0) of the inputs."""
        return np.asarray(self.input_frames, dtype=np.int64) + window - 1

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> ForecastConfig:
        # Weights saved before the prior existed read as prior "none".
        return cls(
            input_frames=tuple(d["input_frames"]), horizon=int(d["horizon"]),
            grid=tuple(d["grid"]), channels=tuple(d["channels"]),
            prior=str(d.get("prior", "none")), resolution_m=float(d.get("resolution_m", 0.5)),
        )


def _block(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class ForecastNet(nn.Module):
    """Eq. (1): P^{1:T+} = Phi(X^{T-:0}) as logits.

    Input: (B, F, H, W) uint8 class rasters or (B, F*4, H, W) float one-hot; with a prior,
    optionally ``prior`` (B, T, H, W) uint8 classes of the prior forecast (computed from the
    inputs when not given: ``prior_masks``).
    Output: (B, T, 4, H, W) float logits.
    """

    def __init__(self, cfg: ForecastConfig = ForecastConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        c1, c2, c3 = cfg.channels
        cin = cfg.num_inputs * NUM_CLASSES
        out = cfg.horizon * NUM_CLASSES
        if cfg.prior != "none":
            cin += out
            self.prior_skip = nn.Conv2d(NUM_CLASSES, NUM_CLASSES, 1)
            with torch.no_grad():
                self.prior_skip.weight.copy_(PRIOR_GAIN * torch.eye(NUM_CLASSES)[:, :, None, None])
                self.prior_skip.bias.zero_()
        self.enc1 = _block(cin, c1, stride=2)  # 1/2
        self.enc2 = _block(c1, c2, stride=2)  # 1/4
        self.enc3 = nn.Sequential(  # 1/8, dilated context
            _block(c2, c3, stride=2), _block(c3, c3, dilation=2), _block(c3, c3, dilation=4)
        )
        self.dec2 = _block(c3 + c2, c2)
        self.dec1 = _block(c2 + c1, c1)
        self.head = nn.Conv2d(c1, out, 1)
        self.skip = nn.Conv2d(NUM_CLASSES, out, 1)

    def forward(self, x: torch.Tensor, prior: torch.Tensor | None = None) -> torch.Tensor:
        if x.dtype != torch.uint8:
            x = _classes_of(x)  # a one-hot input reads as its classes
        if self.cfg.prior == "none":
            prior = None
        elif prior is None:
            prior = torch.from_numpy(prior_masks(x.numpy(), self.cfg))
        b, _, h, w = x.shape
        # One one-hot of the input frames and the prior's steps (frame-major), one encoder pass.
        frames = x if prior is None else torch.cat([x, prior], 1)
        e1 = self.enc1(one_hot_inputs(frames))
        e2 = self.enc2(e1)
        e3 = self.enc3(e2)
        d2 = self.dec2(torch.cat([_up(e3, e2), e2], 1))
        d1 = self.dec1(torch.cat([_up(d2, e1), e1], 1))
        # Bilinear upsampling commutes with the 1x1 head (its weights sum to 1 per output
        # cell), so the c1 features are upsampled rather than the T*4 logits: the same numbers
        # from fewer channels.
        logits = self.head(F.interpolate(d1, size=(h, w), mode="bilinear", align_corners=False))
        logits = logits.view(b, self.cfg.horizon, NUM_CLASSES, h, w)
        # The full-resolution skips are 1x1 convs of one-hots (the last frame's, and the
        # prior's at each step): one row gather of their summed weight columns by the cell's
        # codes, the same numbers at a fraction of the convs' cost.
        table, codes = self._skip_lookup(x[:, -1:], prior)
        if logits.requires_grad:  # training: autograd through the gathered rows
            return logits + F.embedding(codes, table.T.contiguous()).permute(0, 1, 4, 2, 3)
        # Inference: each class plane gets its gathered skip added in place, the same sums
        # without the (B, T, H, W, 4) gather, its permuted read and a new output tensor.
        for c in range(NUM_CLASSES):
            logits[:, :, c] += table[c][codes]
        return logits

    def _skip_lookup(self, last: torch.Tensor, prior: torch.Tensor | None):
        """(4, T*K) table of skip logits and (B, T, H, W) codes into it.

        The code of a cell at step t is ``t*K + last_class*K' + prior_class``, K = 16 with a
        prior (K' = 4), K = 4 without.
        """
        t = self.cfg.horizon
        skip = self.skip.weight[:, :, 0, 0].T + self.skip.bias  # (in class, T*4)
        skip = skip.view(NUM_CLASSES, t, NUM_CLASSES).permute(1, 0, 2)  # (T, last, out)
        codes = last.long()
        if prior is None:
            k, table = NUM_CLASSES, skip
        else:
            k = NUM_CLASSES * NUM_CLASSES
            prior_skip = self.prior_skip.weight[:, :, 0, 0].T + self.prior_skip.bias  # (in, out)
            table = skip[:, :, None, :] + prior_skip[None, None]  # (T, last, prior, out)
            codes = codes * NUM_CLASSES + prior.long()
        steps = torch.arange(t).view(1, t, 1, 1) * k
        return table.reshape(t * k, NUM_CLASSES).T, codes + steps


def _classes_of(one_hot: torch.Tensor) -> torch.Tensor:
    """(B, F*4, H, W) one-hot -> (B, F, H, W) uint8 classes."""
    b, fc, h, w = one_hot.shape
    return one_hot.view(b, fc // NUM_CLASSES, NUM_CLASSES, h, w).argmax(2).to(torch.uint8)


def _argmax_classes(logits: torch.Tensor) -> torch.Tensor:
    """(B, T, 4, H, W) -> (B, T, H, W) uint8 argmax over the classes, ties to the lower class.

    Three comparisons of whole class planes: torch's argmax over a size-4 middle (or last)
    axis is many times slower.
    """
    best = logits[:, :, 0].clone()
    out = torch.zeros(best.shape, dtype=torch.uint8)
    for c in range(1, logits.shape[2]):
        plane = logits[:, :, c]
        out.masked_fill_(plane > best, c)  # a fill, not a boolean-index write: 3x faster
        torch.maximum(best, plane, out=best)
    return out


def _up(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x, size=like.shape[-2:], mode="bilinear", align_corners=False)


def one_hot_inputs(classes: torch.Tensor) -> torch.Tensor:
    """(B, F, H, W) uint8 classes -> (B, F*4, H, W) float32 one-hot, frame-major.

    Each class plane is written straight into the float output by numpy's comparison (exact
    0.0 / 1.0): no bool tensor and no second pass converting it (5x faster at B = 4, F = 15).
    """
    b, f, h, w = classes.shape
    src = classes.numpy()
    out = np.empty((b, f, NUM_CLASSES, h, w), np.float32)
    for c in range(NUM_CLASSES):
        np.equal(src, c, out=out[:, :, c], casting="unsafe")
    return torch.from_numpy(out).view(b, f * NUM_CLASSES, h, w)


def forecast(model: ForecastNet, obs_seq: np.ndarray) -> Forecast | list[Forecast]:
    """Eq. (1)-(3): run Phi on aligned observations.

    Args:
        model: a ForecastNet (put in eval mode here).
        obs_seq: (F, H, W) uint8 already subsampled to ``model.cfg.input_frames``, or a batch
            (B, F, H, W). A full 30-frame window is subsampled automatically.

    Returns:
        A Forecast, or a list of them for a batch.
    """
    obs = np.asarray(obs_seq)
    single = obs.ndim == 3
    if single:
        obs = obs[None]
    if obs.shape[1] != model.cfg.num_inputs:
        obs = obs[:, model.cfg.obs_indices(obs.shape[1])]
    model.eval()
    with torch.inference_mode():
        logits = model(torch.from_numpy(np.ascontiguousarray(obs, dtype=np.uint8)))
        probs = torch.softmax(logits, dim=2)
        masks = _argmax_classes(logits)
    out = [Forecast(p.numpy(), m.numpy()) for p, m in zip(probs, masks, strict=True)]
    return out[0] if single else out


def num_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


__all__ = [
    "BevClass", "Forecast", "ForecastConfig", "ForecastNet", "PRIORS", "PRIOR_GAIN", "forecast",
    "ground_truth_forecast", "num_parameters", "one_hot_inputs", "prior_masks", "prior_tag",
    "semantic_masks",
]
