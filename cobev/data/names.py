"""Data-derived names as file names: encoded, never interpreted as paths.

Track ids, scene and recording names and agent ids come from input files, so they may hold
``/``, ``..``, NUL or anything else. Before one becomes part of a file name it goes through
:func:`file_name`, which keeps ``[A-Za-z0-9_-]`` and inner dots and percent-encodes every other
character (UTF-8 bytes as ``%XX``; a dot is kept only between two kept characters), so ``"12"``, ``"P3"`` and ``"DR_DEU_Roundabout_OF"`` are
unchanged and ``"../../x"`` becomes ``"%2E%2E%2F%2E%2E%2Fx"``: one path component, never a
separator, never ``.`` or ``..``, never hidden. The encoding is injective (``%`` itself is
encoded), so two ids never share a file. Names longer than :data:`MAX_NAME` characters are cut
and given a digest of the whole name.

:func:`inside` resolves a joined path and refuses anything that lands outside its root (a
symlink already in the output folder, say), as the last check before a file is written.

Agent ids are stricter: :func:`id_problem` allows only :data:`ID_CHARS` (letters, digits,
``_``, ``-``, ``.``), 1 to :data:`MAX_ID_CHARS` of them, wherever an id enters (a track file,
an augmentation or scenario file, a link, a placed agent; :class:`cobev.data.Recording` checks
every id it holds). An id is then never markup, never a path and never a line break, whatever
shows it; the real dataset's ids (``"12"``, ``"P3"``) and the project's (``"PA1"``, ``"A1"``)
all fit.
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

#: Longest encoded name kept whole (file systems allow 255 bytes; room for a suffix).
MAX_NAME = 120
_KEEP = re.compile(r"[A-Za-z0-9_\-]")
#: Longest agent id.
MAX_ID_CHARS = 64
#: The characters an agent id may hold (described for error messages).
ID_CHARS = "letters A-Z a-z, digits, '_', '-' and '.'"
_ID = re.compile(r"[A-Za-z0-9_.\-]+")


def id_problem(text: object) -> str | None:
    """Why ``text`` is not an acceptable agent id, or None when it is (module docstring)."""
    if not isinstance(text, str):
        return f"is a {type(text).__name__}, not text"
    if not text:
        return "is empty"
    if len(text) > MAX_ID_CHARS:
        return f"is longer than {MAX_ID_CHARS} characters"
    if any(ord(c) < 32 or 127 <= ord(c) < 160 for c in text):
        return "holds control characters"
    if not _ID.fullmatch(text):
        return f"holds characters other than {ID_CHARS}"
    return None


def shown_id(text: object) -> str:
    """``text`` quoted for an error message, cut at 40 characters."""
    t = str(text)
    return repr(t if len(t) <= 40 else t[:40] + "...")


def file_name(text: object) -> str:
    """``text`` as one safe path component (see the module docstring).

    Examples: ``"12" -> "12"``, ``"train_1" -> "train_1"``, ``"a/b" -> "a%2Fb"``,
    ``".." -> "%2E%2E"``, ``"" -> "%"``.
    """
    text = str(text)
    out = []
    for i, ch in enumerate(text):
        if _KEEP.fullmatch(ch) or (
            ch == "." and 0 < i < len(text) - 1
            and _KEEP.fullmatch(text[i - 1]) and _KEEP.fullmatch(text[i + 1])
        ):
            out.append(ch)
        else:
            out.extend(f"%{b:02X}" for b in ch.encode("utf-8", "surrogatepass"))
    name = "".join(out) or "%"
    if len(name) > MAX_NAME:
        digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:16]
        name = f"{name[: MAX_NAME - 18]}~{digest}"
    return name


def inside(root: str | os.PathLike, *parts: str) -> Path:
    """``root / parts...``, refused unless it resolves inside ``root`` (symlinks followed).

    Raises:
        ValueError: the path would lie outside ``root``.
    """
    base = Path(root).resolve()
    path = Path(root).joinpath(*parts)
    real = path.resolve()
    if real != base and base not in real.parents:
        raise ValueError(f"refusing to write {path}: it resolves to {real}, outside {base}")
    return path
