"""Content fingerprints of cached folders: written last, checked on use.

A cache folder (the built-in synthetic root, a dashboard index) is trusted only while its
content is what was written: :func:`write_stamp` records the SHA-256 of every file under it
(``cobev.data.fingerprint.file_digest``) in ``STAMP``, as the folder's last write (a temporary
file renamed, so a half-written stamp never exists); :func:`stamp_problem` says what differs
on use (a file changed, removed or added, or no stamp at all: a folder from an older version
or one that a crash left half-written); :func:`check_stamp` warns and returns False, and the
caller rebuilds the folder.
"""

from __future__ import annotations

import json
import os
import tempfile
import warnings
from pathlib import Path

from cobev.data.errors import DataWarning
from cobev.data.fingerprint import file_digest

#: The stamp's file name, at the top of the stamped folder (not itself fingerprinted).
STAMP = ".cobev-content.json"
_FORMAT = "cobev-content-v1"


def folder_contents(folder: str | os.PathLike) -> dict[str, str]:
    """``{relative path: sha256}`` of every file under ``folder`` (links are recorded by their
    target, never followed; folders by their files; the stamp itself left out)."""
    base = Path(folder)
    out: dict[str, str] = {}
    for dirpath, dirs, files in os.walk(base, followlinks=False):
        d = Path(dirpath)
        for name in sorted(files) + sorted(x for x in dirs if (d / x).is_symlink()):
            p = d / name
            rel = p.relative_to(base).as_posix()
            if rel == STAMP:
                continue
            try:
                out[rel] = (f"link:{os.readlink(p)}" if p.is_symlink() else
                            file_digest(p) if p.is_file() else "not a regular file")
            except OSError as exc:
                out[rel] = f"unreadable: {exc.strerror or exc}"
    return dict(sorted(out.items()))


def write_stamp(folder: str | os.PathLike, kind: str) -> Path:
    """Record the content of ``folder`` in ``folder/STAMP``; call it after the folder's last
    other write."""
    folder = Path(folder)
    body = json.dumps({"format": _FORMAT, "kind": kind, "files": folder_contents(folder)},
                      indent=1, sort_keys=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f"{STAMP}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(body)
        os.replace(tmp, folder / STAMP)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return folder / STAMP


def _names(names: list[str]) -> str:
    more = f" and {len(names) - 3} more" if len(names) > 3 else ""
    return ", ".join(names[:3]) + more


def stamp_problem(folder: str | os.PathLike, kind: str) -> str | None:
    """What differs between ``folder`` and its stamp, in words (None when they match)."""
    folder = Path(folder)
    try:
        stamp = json.loads((folder / STAMP).read_text())
    except FileNotFoundError:
        return "it has no content fingerprint"
    except (OSError, ValueError) as exc:
        return f"its content fingerprint is unreadable ({exc})"
    if not isinstance(stamp, dict) or stamp.get("format") != _FORMAT or stamp.get("kind") != kind \
            or not isinstance(stamp.get("files"), dict):
        return f"its content fingerprint is not a {_FORMAT} {kind} one"
    old, new = stamp["files"], folder_contents(folder)
    parts = []
    changed = sorted(k for k in set(old) & set(new) if old[k] != new[k])
    for what, names in (("changed", changed), ("removed", sorted(set(old) - set(new))),
                        ("added", sorted(set(new) - set(old)))):
        if names:
            parts.append(f"{what} since it was written: {_names(names)}")
    return "; ".join(parts) or None


def check_stamp(folder: str | os.PathLike, kind: str, what: str) -> bool:
    """True when ``folder`` matches its stamp; else a ``DataWarning`` naming ``what`` (e.g.
    "the built-in synthetic root"), the folder and the difference, and False (rebuild it)."""
    problem = stamp_problem(folder, kind)
    if problem is None:
        return True
    warnings.warn(f"{what} {folder}: {problem}; rebuilding it", DataWarning, stacklevel=3)
    return False
