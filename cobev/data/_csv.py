"""Validated CSV reading: every cell read as text, converted here, errors name file/line/column.

Line numbers are 1-based with the header on line 1, so data row ``i`` (0-based) is on line
``i + 2``. Blank lines keep their place in the numbering and are dropped.
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from cobev.data.errors import DataError, DataWarning


def read_table(
    path: Path, required: tuple[str, ...], optional: tuple[str, ...] = ()
) -> tuple[pd.DataFrame, np.ndarray]:
    """Read a CSV as strings and check its header.

    Args:
        path: the CSV file.
        required: columns that must be present (any order).
        optional: columns that may be present without a warning.

    Returns:
        table: (N, C) DataFrame of ``str`` cells (``""`` where empty), blank lines dropped.
        lines: (N,) int64 1-based file line of each row.

    Raises:
        DataError: missing file, empty file, bad encoding, wrong field count, missing column.
    """
    path = Path(path)
    check_regular_file(path)
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    if not head.strip():
        raise DataError("file is empty (expected a CSV header and rows)", path, 1)
    _check_header(head, path, required)
    if b"\r\n" in head:
        warnings.warn(f"{path}: CRLF line endings (accepted)", DataWarning, stacklevel=3)
    try:
        table = pd.read_csv(
            path, dtype=str, keep_default_na=False, na_filter=False, skip_blank_lines=False,
            encoding="utf-8-sig",
        )
    except pd.errors.ParserError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise DataError(
            f"malformed CSV row ({str(exc).strip()})", path, int(m.group(1)) if m else None
        ) from None
    except UnicodeDecodeError as exc:
        line = _first_undecodable_line(path)
        raise DataError(f"not UTF-8 text ({exc.reason})", path, line) from None
    except (pd.errors.EmptyDataError, ValueError) as exc:
        raise DataError(f"unreadable CSV ({exc})", path) from None
    table.columns = [str(c).strip() for c in table.columns]
    missing = [c for c in required if c not in table.columns]
    if missing:
        raise DataError(
            f"missing column(s) {missing}; the header has {list(table.columns)}",
            path, 1, missing[0],
        )
    extra = [c for c in table.columns if c not in required and c not in optional]
    if extra:
        warnings.warn(f"{path}: ignoring extra column(s) {extra}", DataWarning, stacklevel=3)
    lines = np.arange(len(table), dtype=np.int64) + 2
    keep = (table != "").any(axis=1).to_numpy()
    if not keep.all():
        table, lines = table[keep], lines[keep]
    return table, lines


def check_regular_file(path: Path, what: str = "file") -> None:
    """Raise a :class:`DataError` saying why ``path`` is not a readable regular file."""
    if path.is_symlink() and not path.exists():
        raise DataError(f"{what} is a broken symbolic link or a symlink loop", path)
    if not path.exists():
        raise DataError(f"no such {what}", path)
    if path.is_dir():
        raise DataError(f"{what} is a directory, not a file", path)
    if not path.is_file():
        raise DataError(f"{what} is not a regular file", path)
    if not os.access(path, os.R_OK):
        raise DataError(f"{what} is not readable (permission denied)", path)


def _first_undecodable_line(path: Path) -> int | None:
    """1-based line of the first line that is not UTF-8 (read line by line; error path only)."""
    with open(path, "rb") as fh:
        for n, raw in enumerate(fh, start=1):
            try:
                raw.decode("utf-8-sig" if n == 1 else "utf-8")
            except UnicodeDecodeError:
                return n
    return None


def _check_header(head: bytes, path: Path, required: tuple[str, ...]) -> None:
    """Refuse a file whose first line is not a CSV header with the required columns, before
    pandas reads the whole file (a 200 MB binary fails here at once)."""
    first = head.split(b"\n", 1)[0]
    if b"\n" not in head and len(head) >= 1 << 16:
        raise DataError("no CSV header: the first 64 KiB hold no line break", path, 1)
    if b"\x00" in first:
        raise DataError("binary data, not a CSV header (NUL bytes)", path, 1)
    try:
        text = first.decode("utf-8-sig").strip("\r")
    except UnicodeDecodeError as exc:
        raise DataError(f"not UTF-8 text ({exc.reason} at byte {exc.start})", path, 1) from None
    names = [c.strip().strip('"').strip() for c in text.split(",")]
    dup = sorted({c for c in names if names.count(c) > 1 and c})
    if dup:
        raise DataError(f"column(s) {dup} appear more than once in the header", path, 1, dup[0])
    missing = [c for c in required if c not in names]
    if missing:
        shown = names if len(text) <= 300 else names[:12] + ["..."]
        raise DataError(f"missing column(s) {missing}; the header has {shown}", path, 1,
                        missing[0])


def numbers(
    table: pd.DataFrame, column: str, lines: np.ndarray, path: Path, allow_empty: bool = False
) -> np.ndarray:
    """(N,) float64 values of ``column``; NaN only where empty and ``allow_empty``.

    Raises:
        DataError: naming the line and column of the first empty, non-numeric or non-finite value.
    """
    text = table[column]
    values = pd.to_numeric(text, errors="coerce").to_numpy(dtype=np.float64)
    bad = ~np.isfinite(values)
    if allow_empty and bad.any():
        bad &= (text.str.strip() != "").to_numpy()
    if bad.any():
        i = int(np.argmax(bad))
        raw = str(text.iloc[i])
        reason = "empty value" if not raw.strip() else f"{raw!r} is not a finite number"
        raise DataError(reason, path, int(lines[i]), column)
    return values


def integers(table: pd.DataFrame, column: str, lines: np.ndarray, path: Path) -> np.ndarray:
    """(N,) int64 values of ``column``, which must be integral (``1.0`` is accepted)."""
    values = numbers(table, column, lines, path)
    huge = np.abs(values) > 2.0**53
    if huge.any():
        i = int(np.argmax(huge))
        raise DataError(f"{table[column].iloc[i]!r} is too large for an integer", path,
                        int(lines[i]), column)
    bad = values != np.round(values)
    if bad.any():
        i = int(np.argmax(bad))
        raise DataError(f"{table[column].iloc[i]!r} is not an integer", path, int(lines[i]), column)
    return values.astype(np.int64)


def strings(table: pd.DataFrame, column: str, lines: np.ndarray, path: Path) -> np.ndarray:
    """(N,) object array of stripped non-empty strings of ``column``."""
    values = table[column].str.strip().to_numpy(dtype=object)
    empty = values == ""
    if empty.any():
        i = int(np.argmax(empty))
        raise DataError("empty value", path, int(lines[i]), column)
    return values
