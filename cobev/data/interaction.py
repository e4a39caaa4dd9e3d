"""Readers for INTERACTION track CSVs (format facts: ../shared/interaction/README.md).

- v1.0: ``recorded_trackfiles/<scene>/vehicle_tracks_NNN.csv`` (+ ``pedestrian_tracks_NNN.csv``)
  -> one :class:`Recording` named ``"NNN"``.
- v1.2: ``<split>/<scene>_<split>.csv`` with a leading ``case_id`` column -> one Recording per
  case, named ``"<split>_<case>"`` (e.g. ``train_1``); pedestrians inline with empty
  ``psi_rad,length,width``.

Rules (shared by both layouts):

- Every cell is read as text and validated; a bad value raises :class:`DataError` naming the
  file, the 1-based line (header = 1) and the column. Duplicate (track, frame) rows, a track
  whose ``agent_type`` changes, a vehicle without size and an empty recording are errors.
  Extra columns, CRLF line endings and unknown agent types are accepted with a
  :class:`DataWarning`.
- Pedestrians (every row of a pedestrian file, rows of a type in :data:`PEDESTRIAN_TYPES`,
  and rows of an unknown type without size) get ``length = width = pedestrian_size_m`` and a yaw
  from their velocity, ``atan2(vy, vx)``, held from the last frame moving at >= 0.2 m/s
  (frames before the first motion take the first moving yaw; a track that never moves: 0).
- Vehicle ``psi_rad`` is kept as printed (not re-wrapped); a track's size is its first row's.
- Agents are ordered vehicles first, then pedestrians, each by natural track-id order
  (``"2" < "10"``, ``"P2" < "P10"``). If a pedestrian shares its id with a vehicle of the same
  recording (possible in v1.2, where both are integers), the pedestrian becomes ``"P<id>"``.
- ``timestamp_ms`` must be numeric; a value other than ``100 * frame_id`` only warns.
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from cobev.data import _csv
from cobev.data.bounds import LIMITS, check_continuity, check_range, check_track_ids
from cobev.data.errors import DataError, DataWarning
from cobev.data.recording import Recording
from cobev.geometry import wrap_angle

VEHICLE_COLUMNS = (
    "track_id", "frame_id", "timestamp_ms", "agent_type", "x", "y", "vx", "vy", "psi_rad",
    "length", "width",
)
PEDESTRIAN_COLUMNS = VEHICLE_COLUMNS[:8]
CASE_COLUMNS = ("case_id", *VEHICLE_COLUMNS)
PEDESTRIAN_TYPES = frozenset({"pedestrian/bicycle", "pedestrian", "bicycle"})
VEHICLE_TYPES = frozenset({"car", "truck"})
#: Below this speed a pedestrian's yaw is held from its last moving frame.
MOVING_SPEED_MPS = 0.2
_V10_NAME = re.compile(r"^(vehicle|pedestrian)_tracks_(.+)\.csv$")


def velocity_yaw(
    vx: np.ndarray, vy: np.ndarray, new_track: np.ndarray, min_speed_mps: float = MOVING_SPEED_MPS
) -> np.ndarray:
    """Heading from velocity, held while slower than ``min_speed_mps``.

    Args:
        vx, vy: (N,) m/s, rows sorted by (track, frame).
        new_track: (N,) bool, True on the first row of each track (row 0 must be True).

    Returns:
        (N,) radians in [-pi, pi).
    """
    n = len(vx)
    idx = np.arange(n)
    moving = np.hypot(vx, vy) >= min_speed_mps
    end_mask = np.append(new_track[1:], True)
    start = np.maximum.accumulate(np.where(new_track, idx, 0))
    end = np.minimum.accumulate(np.where(end_mask, idx, n)[::-1])[::-1]
    last = np.maximum.accumulate(np.where(moving, idx, -1))
    nxt = np.minimum.accumulate(np.where(moving, idx, n)[::-1])[::-1]
    src = np.where(last >= start, last, np.where(nxt <= end, nxt, -1))
    yaw = np.arctan2(vy, vx)
    return np.where(src >= 0, wrap_angle(yaw[np.clip(src, 0, None)]), 0.0)


def _natural(track_id: str) -> tuple:
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", track_id))


def _columns(table: pd.DataFrame, lines: np.ndarray, path: Path, sized: bool, src: int = 0) -> dict:
    """Validated, bounded columns of one track table (sizes NaN where absent).

    ``src`` is the file's index in the list of files the recording is read from.
    """
    lim = LIMITS
    out = {
        "track": _csv.strings(table, "track_id", lines, path),
        "frame": _csv.integers(table, "frame_id", lines, path),
        "time": _csv.numbers(table, "timestamp_ms", lines, path),
        "type": _csv.strings(table, "agent_type", lines, path),
        "line": lines,
        "src": np.full(len(lines), src, dtype=np.int64),
        "no_size": np.full(len(lines), not sized),
    }
    check_track_ids(out["track"], lines, path)
    check_range(out["frame"], lines, path, "frame_id", 0, lim.max_frame, "frames count from 0")
    check_range(out["time"], lines, path, "timestamp_ms", 0, 100.0 * lim.max_frame,
                "milliseconds from the start")
    for c in ("x", "y", "vx", "vy"):
        out[c] = _csv.numbers(table, c, lines, path)
    for c in ("x", "y"):
        check_range(out[c], lines, path, c, -lim.max_abs_xy_m, lim.max_abs_xy_m, "metres")
    for c in ("vx", "vy"):
        check_range(out[c], lines, path, c, -lim.max_abs_speed_mps, lim.max_abs_speed_mps, "m/s")
    for c in ("psi_rad", "length", "width"):
        out[c] = (
            _csv.numbers(table, c, lines, path, allow_empty=True)
            if sized else np.full(len(lines), np.nan)
        )
    check_range(out["psi_rad"], lines, path, "psi_rad", -lim.max_abs_yaw_rad, lim.max_abs_yaw_rad,
                "radians")
    check_range(out["length"], lines, path, "length", -np.inf, lim.max_length_m, "metres")
    check_range(out["width"], lines, path, "width", -np.inf, lim.max_width_m, "metres")
    return out


def _assemble(scene: str, name: str, cols: dict, paths, ped_size: float) -> Recording:
    """Validate rows (any order) of one recording and build it.

    ``paths`` is one file or the list of files ``cols["src"]`` indexes; every error about a row
    names that row's own file and line.
    """
    paths = list(paths) if isinstance(paths, (list, tuple)) else [paths]
    everywhere = paths[0] if len(paths) == 1 else " + ".join(map(str, paths))
    types, lines, src = cols["type"], cols["line"], cols["src"]

    def at(i: int):
        return paths[int(src[i])]

    if len(lines) == 0:
        raise DataError(f"recording {scene}/{name} has no data rows", everywhere)
    unknown = sorted(set(types.tolist()) - PEDESTRIAN_TYPES - VEHICLE_TYPES)
    if unknown:
        warnings.warn(f"{everywhere}: unknown agent_type(s) {unknown} (accepted)", DataWarning,
                      stacklevel=3)
    sizeless = np.isnan(cols["length"]) | np.isnan(cols["width"]) | np.isnan(cols["psi_rad"])
    is_ped = cols["no_size"] | np.isin(types, list(PEDESTRIAN_TYPES)) | (
        sizeless & ~np.isin(types, list(VEHICLE_TYPES))
    )
    bad = sizeless & ~is_ped
    if bad.any():
        i = int(np.argmax(bad))
        col = next(c for c in ("psi_rad", "length", "width") if np.isnan(cols[c][i]))
        raise DataError(f"empty value for a {str(types[i])!r}", at(i), int(lines[i]), col)
    track = cols["track"].astype(str)
    clash = is_ped & np.isin(track, np.unique(track[~is_ped]))
    if clash.any():
        ids = sorted(set(track[clash].tolist()), key=_natural)
        warnings.warn(f"{everywhere}: pedestrian ids {ids} also name vehicles; renamed to "
                      "'P<id>'", DataWarning, stacklevel=3)
        track = np.where(clash, np.char.add("P", track), track)
    codes, uniques = pd.factorize(pd.Series(track), sort=False)
    first_row = np.full(len(uniques), -1)
    first_row[codes[::-1]] = np.arange(len(codes))[::-1]
    changed = (types != types[first_row[codes]]) | (is_ped != is_ped[first_row[codes]])
    if changed.any():
        i = int(np.argmax(changed))
        raise DataError(
            f"track {str(track[i])!r} changes agent_type from {str(types[first_row[codes[i]]])!r} "
            f"to {str(types[i])!r}", at(i), int(lines[i]), "agent_type",
        )
    order = sorted(range(len(uniques)), key=lambda a: (bool(is_ped[first_row[a]]), _natural(uniques[a])))
    remap = np.empty(len(uniques), dtype=np.int64)
    remap[order] = np.arange(len(uniques))
    agent = remap[codes]
    frame = cols["frame"]
    span = int(frame.max() - frame.min())
    if span > LIMITS.max_span_frames:
        i = int(np.argmax(frame))
        raise DataError(f"recording {scene}/{name} spans {span} frames (frames {int(frame.min())}"
                        f"..{int(frame.max())}), more than {LIMITS.max_span_frames}", at(i),
                        int(lines[i]), "frame_id")
    rows = np.lexsort((frame, agent))  # Shape: (N,) rows sorted by (agent, frame)
    a_s, f_s = agent[rows], frame[rows]
    dup = (np.diff(a_s) == 0) & (np.diff(f_s) == 0)
    if dup.any():
        j = int(np.argmax(dup))
        r1, r2 = sorted((int(rows[j]), int(rows[j + 1])), key=lambda r: (src[r], lines[r]))
        first = f"line {int(lines[r1])}" + (f" of {at(r1)}" if src[r1] != src[r2] else "")
        raise DataError(
            f"duplicate row for track {str(track[rows[j]])!r} frame {int(f_s[j])} (first on "
            f"{first})", at(r2), int(lines[r2]),
        )
    check_continuity(track, agent, frame, np.stack([cols["x"], cols["y"]], axis=1), lines, rows, at)
    off = np.abs(cols["time"] - 100.0 * frame) > 0.5
    if off.any():
        i = int(np.argmax(off))
        warnings.warn(f"{at(i)}: line {int(lines[i])}: timestamp_ms is not 100 * frame_id",
                      DataWarning, stacklevel=3)
    small = ~is_ped & ((cols["length"] <= 0) | (cols["width"] <= 0))
    if small.any():
        i = int(np.argmax(small))
        col = "length" if cols["length"][i] <= 0 else "width"
        raise DataError("box size must be > 0", at(i), int(lines[i]), col)
    fr = first_row[np.asarray(order)]  # Shape: (A,) first file row of each agent
    agent_ped = is_ped[fr]
    yaw = cols["psi_rad"].copy()
    ped_rows = rows[is_ped[rows]]
    if ped_rows.size:
        new_track = np.append(True, np.diff(agent[ped_rows]) != 0)
        yaw[ped_rows] = velocity_yaw(cols["vx"][ped_rows], cols["vy"][ped_rows], new_track)
    state = np.stack([cols["x"], cols["y"], yaw, cols["vx"], cols["vy"]], axis=1)
    return Recording.from_rows(
        scene, name, uniques.to_numpy(dtype=object)[order], types[fr],
        np.where(agent_ped, ped_size, cols["length"][fr]),
        np.where(agent_ped, ped_size, cols["width"][fr]), agent_ped, frame, agent, state,
    )


def read_v10_recording(
    vehicle_csv: str | Path | None,
    pedestrian_csv: str | Path | None = None,
    *,
    scene: str | None = None,
    name: str | None = None,
    pedestrian_size_m: float = 1.0,
) -> Recording:
    """One v1.0 recording from its vehicle and/or pedestrian track files.

    ``scene`` defaults to the files' folder name, ``name`` to the ``NNN`` of the file name.
    """
    paths = [Path(p) for p in (vehicle_csv, pedestrian_csv) if p is not None]
    if not paths:
        raise ValueError("read_v10_recording needs a vehicle or a pedestrian track file")
    scene = scene or paths[0].resolve().parent.name
    if name is None:
        m = _V10_NAME.match(paths[0].name)
        name = m.group(2) if m else paths[0].stem
    parts = []
    if vehicle_csv is not None:
        t, lines = _csv.read_table(Path(vehicle_csv), VEHICLE_COLUMNS)
        if len(t) == 0:
            raise DataError("vehicle file has a header but no data rows", vehicle_csv, 2)
        parts.append(_columns(t, lines, Path(vehicle_csv), sized=True, src=0))
    if pedestrian_csv is not None:
        t, lines = _csv.read_table(Path(pedestrian_csv), PEDESTRIAN_COLUMNS)
        _check_pedestrian_file(t, lines, Path(pedestrian_csv))
        parts.append(_columns(t, lines, Path(pedestrian_csv), sized=False, src=len(parts)))
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return _assemble(scene, name, cols, paths, pedestrian_size_m)


def _check_pedestrian_file(table: pd.DataFrame, lines: np.ndarray, path: Path) -> None:
    """A pedestrian file holds no vehicle columns and no vehicle rows (say, a copy of the
    vehicle file under the pedestrian name, which would load every car twice)."""
    sized = [c for c in ("psi_rad", "length", "width") if c in table.columns]
    if sized:
        raise DataError(f"a pedestrian file with vehicle column(s) {sized}: is it a copy of the "
                        "vehicle file?", path, 1, sized[0])
    types = table["agent_type"].str.strip().to_numpy(dtype=object)
    cars = np.isin(types, list(VEHICLE_TYPES))
    if cars.any():
        i = int(np.argmax(cars))
        raise DataError(f"agent_type {str(types[i])!r} in a pedestrian file", path,
                        int(lines[i]), "agent_type")


def _split_of(path: Path, split: str | None) -> tuple[str, str]:
    stem = path.stem
    for s in ("train", "val", "test"):
        if stem.endswith("_" + s):
            return stem[: -len(s) - 1], split or s
    return stem, split or "case"


def read_case_ids(path: str | Path) -> list[int]:
    """The sorted case ids of a v1.2 file (reads only what it needs to validate them)."""
    path = Path(path)
    table, lines = _csv.read_table(path, CASE_COLUMNS)
    case = _csv.integers(table, "case_id", lines, path)
    check_range(case, lines, path, "case_id", 0, LIMITS.max_case_id, "case ids are integers")
    return sorted(set(case.tolist()))


def read_v12_cases(
    path: str | Path,
    *,
    scene: str | None = None,
    split: str | None = None,
    cases: list[int] | None = None,
    pedestrian_size_m: float = 1.0,
) -> list[Recording]:
    """Every case (or the listed ``cases``) of a v1.2 ``<scene>_<split>.csv``, in case order."""
    path = Path(path)
    stem_scene, split = _split_of(path, split)
    scene = scene or stem_scene
    table, lines = _csv.read_table(path, CASE_COLUMNS)
    if len(table) == 0:
        raise DataError("no data rows", path)
    case = _csv.integers(table, "case_id", lines, path)
    check_range(case, lines, path, "case_id", 0, LIMITS.max_case_id, "case ids are integers")
    cols = _columns(table, lines, path, sized=True)
    order = np.argsort(case, kind="stable")
    ids, starts = np.unique(case[order], return_index=True)
    bounds = np.append(starts, len(order))
    want = None if cases is None else set(int(c) for c in cases)
    if want is not None and not want <= set(ids.tolist()):
        raise DataError(f"case(s) {sorted(want - set(ids.tolist()))} not in file; it has "
                        f"{ids.tolist()[:20]}{' ...' if len(ids) > 20 else ''}", path)
    out = []
    for k, cid in enumerate(ids.tolist()):
        if want is not None and cid not in want:
            continue
        sel = order[bounds[k] : bounds[k + 1]]
        sub = {key: v[sel] for key, v in cols.items()}
        out.append(_assemble(scene, f"{split}_{cid}", sub, path, pedestrian_size_m))
    return out


def read_tracks(path: str | Path, pedestrian_size_m: float = 1.0) -> list[Recording]:
    """Read any INTERACTION track file.

    A v1.0 ``vehicle_tracks_NNN.csv`` or ``pedestrian_tracks_NNN.csv`` is read together with its
    sibling (if present) into one Recording; otherwise a file whose header has ``case_id`` is
    read as v1.2 (one Recording per case) and any other as a single v1.0 vehicle file (or
    pedestrian file, if its header lacks ``psi_rad``).
    """
    path = Path(path)
    m = _V10_NAME.match(path.name)
    if m:
        veh = path.with_name(f"vehicle_tracks_{m.group(2)}.csv")
        ped = path.with_name(f"pedestrian_tracks_{m.group(2)}.csv")
        return [read_v10_recording(veh if veh.is_file() else None, ped if ped.is_file() else None,
                                   pedestrian_size_m=pedestrian_size_m)]
    with open(path, "rb") if path.is_file() else open(os.devnull, "rb") as f:
        header = f.readline().decode("utf-8", "replace").split(",")
    header = [h.strip().lstrip("\ufeff") for h in header]
    if "case_id" in header or "psi_rad" not in header and "x" not in header:
        return read_v12_cases(path, pedestrian_size_m=pedestrian_size_m)
    if "psi_rad" in header:
        return [read_v10_recording(path, pedestrian_size_m=pedestrian_size_m)]
    return [read_v10_recording(None, path, pedestrian_size_m=pedestrian_size_m)]
