"""Saving and loading forecaster weights safely (``torch.load(weights_only=True)``).

The file holds plain containers only: ``{"format": "cobev-forecaster-v1", "config": dict,
"state_dict": {name: tensor}, "metadata": dict of str/int/float/list}``. Written to a temporary
file and renamed, so a crash never leaves half a file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import torch

from cobev.forecast.model import ForecastConfig, ForecastNet

FORMAT = "cobev-forecaster-v1"

#: The weights shipped with the project (trained on synthetic scenes; assets/MODEL_CARD.md).
DEFAULT_WEIGHTS = Path(__file__).resolve().parents[2] / "assets" / "forecaster.pt"


def save_forecaster(
    path: str | os.PathLike, model: ForecastNet, cfg: ForecastConfig | None = None,
    metadata: dict | None = None,
) -> Path:
    """Write ``model`` (its config and weights, plus JSON-like ``metadata``) to ``path``."""
    cfg = cfg or model.cfg
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT,
        "config": cfg.to_dict(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "metadata": dict(metadata or {}),
    }
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    os.close(fd)
    try:
        torch.save(payload, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def load_forecaster(path: str | os.PathLike | None = None) -> tuple[ForecastNet, ForecastConfig]:
    """Load weights written by ``save_forecaster`` (default: the shipped assets/forecaster.pt).

    Uses ``torch.load(weights_only=True)``: no pickled code runs. The model is in eval mode.
    Raises ValueError naming the file when it is not a cobev forecaster.
    """
    path = Path(path) if path is not None else DEFAULT_WEIGHTS
    if not path.is_file():
        raise ValueError(f"{path}: no such forecaster weights file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad file
        raise ValueError(f"{path}: not a loadable weights file ({exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} file")
    cfg = ForecastConfig.from_dict(payload["config"])
    model = ForecastNet(cfg)
    model.load_state_dict(payload["state_dict"])
    model.eval()
    return model, cfg


def load_metadata(path: str | os.PathLike) -> dict:
    """The metadata dict stored beside the weights."""
    return dict(torch.load(Path(path), map_location="cpu", weights_only=True).get("metadata", {}))
