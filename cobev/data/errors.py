"""Errors and warnings of the data layer.

Every problem with an input file is a :class:`DataError` whose message names the file and,
where known, the 1-based line (the CSV header is line 1) and the column or field. The CLI
prints it as ``error: ...`` and exits 2. Tolerated oddities (extra columns, CRLF line endings,
unknown agent types) are reported with ``warnings.warn(..., DataWarning)``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


class DataError(ValueError):
    """Malformed or inconsistent input data.

    Attributes:
        path: the offending file (``None`` if not file-bound).
        line: 1-based line number in ``path`` (header = 1), or ``None``.
        column: the column, field or XML attribute concerned, or ``None``.
        reason: the bare description, without the location prefix.
    """

    def __init__(
        self,
        reason: str,
        path: str | os.PathLike | None = None,
        line: int | None = None,
        column: str | None = None,
    ) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        self.column = column
        self.reason = reason
        where = []
        if self.path is not None:
            where.append(self.path)
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {column!r}")
        super().__init__(f"{', '.join(where)}: {reason}" if where else reason)


class DataWarning(UserWarning):
    """Input accepted, but something in it was unusual (extra column, CRLF, unknown type)."""


def read_json(path: str | os.PathLike, max_bytes: int, what: str) -> Any:
    """The JSON document in ``path`` (``what`` names the kind of file in the messages).

    Raises:
        DataError: missing, larger than ``max_bytes``, not UTF-8 or not JSON (with the line).
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"no such file ({what})", path)
    if path.stat().st_size > max_bytes:
        raise DataError(f"larger than {max_bytes // 2**20} MiB; not {what}", path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise DataError(f"not UTF-8 text ({exc.reason})", path) from None
    except json.JSONDecodeError as exc:
        raise DataError(f"not JSON: {exc.msg} (column {exc.colno})", path, line=exc.lineno) \
            from None
