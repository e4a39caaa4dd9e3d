"""Fingerprints of inputs, so that a resumable output or a cache knows where it came from.

A fingerprint is a plain dict (JSON-ready): the stage and its code version, the config, the seed
and the SHA-256 of every input file (relative to its data root, so a moved root still matches).
:func:`differences` names what changed between two of them; a resumable writer refuses or
restarts on any difference, never merges.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

_DIGESTS: dict[tuple, str] = {}


def file_digest(path: str | os.PathLike) -> str:
    """``sha256:<hex>`` of a file's bytes (cached per path, size, mtime and inode)."""
    st = os.stat(path)
    key = (str(Path(path).resolve()), st.st_size, st.st_mtime_ns, st.st_ino)
    if key not in _DIGESTS:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        if len(_DIGESTS) > 4096:
            _DIGESTS.clear()
        _DIGESTS[key] = f"sha256:{h.hexdigest()}"
    return _DIGESTS[key]


def root_files(root, scenes: list[str] | None = None,
               recordings: list[str] | None = None) -> list[Path]:
    """The map and track files of ``scenes`` (default: all) of a :class:`DataRoot`, sorted;
    with ``recordings``, only those recordings' track files (and the scenes' maps)."""
    files: set[Path] = set()
    for scene in scenes if scenes is not None else root.scenes():
        files.add(root.map_path(scene))
        for rec in root.recordings(scene) if recordings is None else recordings:
            files.update(root.track_files(scene, rec))
    aug = Path(root.path) / "augmentation.json"
    if aug.is_file():
        files.add(aug)
    return sorted(files)


def data_fingerprint(root, scenes: list[str] | None = None,
                     recordings: list[str] | None = None) -> dict[str, str]:
    """``{path relative to the root: sha256}`` of the inputs of ``scenes`` (of only
    ``recordings`` of them when given, :func:`root_files`)."""
    base = Path(root.path)
    out = {}
    for f in root_files(root, scenes, recordings):
        try:
            out[str(f.relative_to(base))] = file_digest(f)
        except OSError as exc:  # a broken link, a folder: named, so it still compares equal
            out[str(f.relative_to(base))] = f"unreadable: {exc.strerror or exc}"
    return out


def code_version() -> str:
    """The installed cobev package version (``"unknown"`` when not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("cobev")
    except PackageNotFoundError:
        return "unknown"


def fingerprint(stage: str, version: str, config: object, data: dict[str, str]) -> dict:
    """A stage's fingerprint: ``{"stage", "version", "config", "data"}``; ``config`` is kept as
    its ``repr`` (frozen dataclasses print every field, the seed included)."""
    return {"stage": stage, "version": version, "config": repr(config), "data": dict(data)}


def digest(fp: dict) -> str:
    """Short hex digest of a fingerprint (for cache folder names)."""
    return hashlib.sha256(json.dumps(fp, sort_keys=True).encode()).hexdigest()[:16]


def _config_difference(old: str, new: str) -> str:
    """``config seed=0 -> seed=7`` for the ``name=value`` items of two reprs that differ."""
    item = re.compile(r"(\w+)=('[^']*'|\[[^\]]*\]|[^,()]+)")
    a, b = item.findall(old), item.findall(new)
    changed = [f"{x[0]}={x[1]} -> {y[0]}={y[1]}" for x, y in zip(a, b, strict=False) if x != y]
    if len(a) == len(b) and changed:
        return "config " + ", ".join(changed[:4])
    i = next((k for k, (x, y) in enumerate(zip(old, new, strict=False)) if x != y),
             min(len(old), len(new)))
    lo = max(0, i - 40)
    return f"config ...{old[lo:i + 80]} -> ...{new[lo:i + 80]}"


def differences(old: dict, new: dict) -> list[str]:
    """What differs between two fingerprints, in words (empty when they match)."""
    out = []
    for key in ("stage", "version"):
        if old.get(key) != new.get(key):
            out.append(f"{key} {old.get(key)!s:.200} -> {new.get(key)!s:.200}")
    if old.get("config") != new.get("config"):
        out.append(_config_difference(str(old.get("config")), str(new.get("config"))))
    a, b = old.get("data", {}) or {}, new.get("data", {}) or {}
    changed = sorted(k for k in set(a) & set(b) if a[k] != b[k])
    gone, added = sorted(set(a) - set(b)), sorted(set(b) - set(a))
    for what, names in (("changed", changed), ("no longer an input", gone), ("new input", added)):
        if names:
            more = f" and {len(names) - 3} more" if len(names) > 3 else ""
            out.append(f"data {what}: {', '.join(names[:3])}{more}")
    return out
