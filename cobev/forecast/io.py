"""Saving and loading forecaster weights safely (``torch.load(weights_only=True)``).

The file holds plain containers only: ``{"format": "cobev-forecaster-v1", "config": dict,
"state_dict": {name: tensor}, "metadata": dict of str/int/float/list}``. Written to a temporary
file and renamed, so a crash never leaves half a file.

Every load goes through :func:`load_forecaster`, which validates a file against its own
config before a model is built (``check_payload``): the file size (``MAX_FILE_BYTES``), the
format tag, the config's fields, types and ranges, the parameter count the config asks for
(``MAX_PARAMETERS``, counted on the ``meta`` device, so nothing is allocated), every tensor's
name, shape and dtype, and that every value is finite. A bad file is refused with one
:class:`~cobev.data.errors.DataError` line naming the file and the first thing wrong (the CLI
prints it and exits 2). The shipped weights, ``--weights``, ``--lolo-weights DIR``, ``cobev serve
--weights`` and the pipeline's own model cache all load this way.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import torch

from cobev.data.errors import DataError
from cobev.forecast.model import ForecastConfig, ForecastNet
from cobev.forecast.prior import PRIORS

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


#: Refused before reading: far above any forecaster (the shipped one is 0.6 MB).
MAX_FILE_BYTES = 256 * 2**20
#: Parameters (and buffers) a config may ask for (the shipped one has 142 k); counted on the
#: ``meta`` device before anything is allocated.
MAX_PARAMETERS = 32_000_000
#: Config ranges checked before ``ForecastConfig`` is built.
MAX_CHANNELS = 1024
MAX_HORIZON = 100
MAX_GRID = 4096
#: Config fields: required, then optional.
_REQUIRED = ("input_frames", "horizon", "grid", "channels")
_OPTIONAL = ("prior", "resolution_m")


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 160 else text[:157] + "..."


def _int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _int_list(value, n: int | None, lo: int, hi: int, what: str) -> str | None:
    """Why ``value`` is not a list of ``n`` ints in [lo, hi] (None when it is)."""
    if not isinstance(value, (list, tuple)):
        return f"config {what} must be a list of integers, got {type(value).__name__}"
    if n is not None and len(value) != n:
        return f"config {what} must hold {n} integers, got {len(value)}"
    if not value or len(value) > 64:
        return f"config {what} must hold 1 to 64 integers, got {len(value)}"
    for v in value:
        if not _int(v):
            return f"config {what} must hold integers, got {v!r:.40}"
        if not lo <= v <= hi:
            return f"config {what} value {v} is outside [{lo}, {hi}]"
    return None


def check_config(config) -> ForecastConfig:
    """The ``ForecastConfig`` of a checkpoint's ``config`` dict; raises ValueError (a bare
    reason, no file) on a wrong type, an unknown or missing field or a value out of range."""
    if not isinstance(config, dict):
        raise ValueError(f"config must be a dict, got {type(config).__name__}")
    unknown = sorted(str(k) for k in config if k not in _REQUIRED + _OPTIONAL)
    if unknown:
        raise ValueError(f"config has an unknown field {unknown[0]!r:.60}")
    missing = [k for k in _REQUIRED if k not in config]
    if missing:
        raise ValueError(f"config has no field {missing[0]!r}")
    why = (_int_list(config["input_frames"], None, -29, 0, "input_frames")
           or _int_list(config["grid"], 2, 8, MAX_GRID, "grid")
           or _int_list(config["channels"], 3, 1, MAX_CHANNELS, "channels"))
    if why:
        raise ValueError(why)
    horizon = config["horizon"]
    if not _int(horizon) or not 1 <= horizon <= MAX_HORIZON:
        raise ValueError(f"config horizon must be an integer in [1, {MAX_HORIZON}], "
                         f"got {horizon!r:.40}")
    prior = config.get("prior", "none")  # weights saved before the prior existed: "none"
    if not isinstance(prior, str) or prior not in PRIORS:
        raise ValueError(f"config prior must be one of {PRIORS}, got {prior!r:.40}")
    res = config.get("resolution_m", 0.5)
    if isinstance(res, bool) or not isinstance(res, (int, float)) or not (
            math.isfinite(res) and 0 < res <= 100):
        raise ValueError(f"config resolution_m must be a number in (0, 100], got {res!r:.40}")
    return ForecastConfig.from_dict(config)  # its own checks (ascending frames, grid % 8)


def expected_tensors(cfg: ForecastConfig) -> dict[str, tuple[tuple[int, ...], torch.dtype]]:
    """{name: (shape, dtype)} of the state dict ``cfg`` asks for, built on the ``meta`` device
    (nothing allocated); raises ValueError when it holds more than ``MAX_PARAMETERS``."""
    with torch.device("meta"):
        net = ForecastNet(cfg)
    out = {k: (tuple(v.shape), v.dtype) for k, v in net.state_dict().items()}
    n = sum(math.prod(s) for s, _ in out.values())
    if n > MAX_PARAMETERS:
        raise ValueError(f"config channels {list(cfg.channels)} ask for {n:,} parameters, more "
                         f"than the {MAX_PARAMETERS:,} a forecaster may have")
    return out


def _check_tensor(name: str, t, shape: tuple, dtype: torch.dtype, cfg: ForecastConfig) -> None:
    if not isinstance(t, torch.Tensor):
        raise ValueError(f"state_dict[{name!r}] is a {type(t).__name__}, not a tensor")
    if t.layout != torch.strided or t.is_quantized or t.device.type != "cpu":
        raise ValueError(f"state_dict[{name!r}] is not a dense CPU tensor")
    if tuple(t.shape) != shape:
        raise ValueError(f"state_dict[{name!r}] has shape {tuple(t.shape)}, but its config "
                         f"(channels {list(cfg.channels)}, horizon {cfg.horizon}, "
                         f"{cfg.num_inputs} input frames, prior {cfg.prior}) needs {shape}")
    if t.dtype != dtype:
        raise ValueError(f"state_dict[{name!r}] has dtype {t.dtype}, expected {dtype}")
    if t.is_floating_point():
        finite = torch.isfinite(t)
        if not bool(finite.all()):
            bad = int((~finite).sum())
            raise ValueError(f"state_dict[{name!r}] holds {bad} non-finite value(s) (NaN or inf) "
                             f"of {t.numel()}")
        if name.endswith("running_var") and bool((t < 0).any()):
            raise ValueError(f"state_dict[{name!r}] holds a negative variance")
    elif bool((t < 0).any()):
        raise ValueError(f"state_dict[{name!r}] holds a negative count")


def check_payload(payload) -> ForecastConfig:
    """Validate a loaded checkpoint (format, config, tensors); returns its config. Raises
    ValueError with the first thing wrong (a bare reason: :func:`load_forecaster` names the
    file)."""
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"not a {FORMAT} file")
    cfg = check_config(payload.get("config"))
    expected = expected_tensors(cfg)
    sd = payload.get("state_dict")
    if not isinstance(sd, dict):
        raise ValueError(f"state_dict must be a dict of tensors, got {type(sd).__name__}")
    missing = [k for k in expected if k not in sd]
    extra = sorted(str(k) for k in sd if k not in expected)
    for what, names in (("no tensor", missing), ("an unexpected tensor", extra)):
        if names:
            more = f" (and {len(names) - 1} more)" if len(names) > 1 else ""
            raise ValueError(f"state_dict has {what} {names[0]!r:.80}{more} for its config")
    for name, (shape, dtype) in expected.items():
        _check_tensor(name, sd[name], shape, dtype, cfg)
    if not isinstance(payload.get("metadata", {}), dict):
        raise ValueError("metadata must be a dict")
    return cfg


def _read(path: Path):
    """The checkpoint's payload, read with ``weights_only=True`` after the size check."""
    if not path.is_file():
        raise DataError("no such forecaster weights file", path)
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise DataError(f"{size:,} bytes, more than the {MAX_FILE_BYTES:,} a forecaster weights "
                        "file may have", path)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad file
        raise DataError(f"not a loadable weights file ({_one_line(exc)})", path) from None


def pipeline_mismatch(cfg: ForecastConfig) -> str | None:
    """Why a (self-consistent) forecaster cannot serve the pipeline's defaults (its planning
    horizon, BEV grid and resolution), or None."""
    from cobev.config import SimConfig
    from cobev.scenarios.windows import WindowConfig

    grid, plan = SimConfig().grid, WindowConfig().plan_frames
    if cfg.horizon != plan:
        return f"it forecasts {cfg.horizon} steps, the pipeline plans {plan}"
    if cfg.grid != tuple(grid.size) or cfg.resolution_m != grid.resolution_m:
        return (f"it was made for {cfg.grid[0]}x{cfg.grid[1]} rasters at {cfg.resolution_m} m, "
                f"the pipeline's are {grid.size[0]}x{grid.size[1]} at {grid.resolution_m} m")
    return None


def load_forecaster(
    path: str | os.PathLike | None = None, *, for_pipeline: bool = False,
) -> tuple[ForecastNet, ForecastConfig]:
    """Load weights written by ``save_forecaster`` (default: the shipped assets/forecaster.pt).

    Uses ``torch.load(weights_only=True)``: no pickled code runs. The file is validated against
    its own config before a model is built (``check_payload``: size, format, config types and
    ranges, parameter count, tensor names, shapes, dtypes, finite values); with
    ``for_pipeline``, also against the pipeline's horizon and grid (``pipeline_mismatch``: the
    check of ``cobev evaluate --weights / --lolo-weights`` and ``cobev serve --weights``). The
    model is in eval mode.

    Raises:
        DataError: (a ValueError) naming the file and the first thing wrong, on one line.
    """
    path = Path(path) if path is not None else DEFAULT_WEIGHTS
    payload = _read(path)
    try:
        cfg = check_payload(payload)
        if for_pipeline and (why := pipeline_mismatch(cfg)):
            raise ValueError(f"not usable by the pipeline: {why}")
        model = ForecastNet(cfg)
        model.load_state_dict(payload["state_dict"], strict=True)
    except (ValueError, TypeError, KeyError, RuntimeError) as exc:
        raise DataError(_one_line(exc), path) from None
    except MemoryError:
        raise DataError("out of memory building the model its config asks for", path) from None
    model.eval()
    return model, cfg


def load_metadata(path: str | os.PathLike) -> dict:
    """The metadata dict stored beside the weights (the file validated as by
    :func:`load_forecaster`)."""
    path = Path(path)
    payload = _read(path)
    try:
        check_payload(payload)
    except (ValueError, TypeError, KeyError, RuntimeError) as exc:
        raise DataError(_one_line(exc), path) from None
    return dict(payload.get("metadata", {}))
