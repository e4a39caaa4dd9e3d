"""A zipped data root (the dashboard's "Download scenario (.zip)") opened with ``--data X.zip``.

The zip is checked member by member before anything is written: absolute names, drive letters,
``..`` components, backslashes, links and special files, more than :data:`MAX_MEMBERS`
members, more than :data:`MAX_TOTAL_BYTES` unpacked or a member that inflates more than
:data:`MAX_RATIO` times are refused with a :class:`DataError` naming the zip and the member.
The members are then unpacked into a temporary folder under the cache dir
(``$COBEV_CACHE/zip-roots`` or ``~/.cache/cobev/zip-roots``, never beside the zip or inside a data
root) and renamed into ``<cache>/zip-roots/<sha256 of the zip>``, so a half-unpacked root is
never used and the same zip is unpacked once.
"""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
import zipfile
from pathlib import Path, PurePosixPath

from cobev.data.errors import DataError

MAX_MEMBERS = 10_000
MAX_TOTAL_BYTES = 4 << 30
MAX_RATIO = 400


def cache_base() -> Path:
    """``$COBEV_CACHE`` or ``~/.cache/cobev``."""
    base = os.environ.get("COBEV_CACHE")
    return Path(base) if base else Path.home() / ".cache" / "cobev"


def is_zip_root(path: str | os.PathLike) -> bool:
    """True for a regular file that is a zip archive."""
    p = Path(path)
    return p.is_file() and zipfile.is_zipfile(p)


def check_members(zf: zipfile.ZipFile, where: Path) -> list[zipfile.ZipInfo]:
    """The members to extract (folders skipped), every one checked (see the module docstring)."""
    infos = zf.infolist()
    if len(infos) > MAX_MEMBERS:
        raise DataError(f"zip holds {len(infos)} members, more than {MAX_MEMBERS}", where)
    total, out = 0, []
    for info in infos:
        name = info.filename
        parts = PurePosixPath(name).parts
        if (name.startswith(("/", "\\")) or "\\" in name or ":" in name or ".." in parts
                or "\x00" in name or not parts):
            raise DataError(f"member {name!r} has an absolute or parent ('..') path; refused",
                            where, column=name)
        kind = stat.S_IFMT(info.external_attr >> 16)  # 0: no Unix type recorded (a file)
        if kind not in (0, stat.S_IFREG, stat.S_IFDIR):
            raise DataError(f"member {name!r} is a link or special file; refused", where,
                            column=name)
        if info.is_dir():
            continue
        total += info.file_size
        if total > MAX_TOTAL_BYTES:
            raise DataError(f"zip unpacks to more than {MAX_TOTAL_BYTES} bytes; refused", where,
                            column=name)
        if info.file_size > MAX_RATIO * max(info.compress_size, 1024):
            raise DataError(f"member {name!r} inflates {info.file_size} bytes from "
                            f"{info.compress_size} (a zip bomb?); refused", where, column=name)
        out.append(info)
    return out


def _extract(zf: zipfile.ZipFile, members: list[zipfile.ZipInfo], dest: Path, where: Path) -> None:
    base = dest.resolve()
    for info in members:
        target = (dest / info.filename).resolve()
        if base not in target.parents:
            raise DataError(f"member {info.filename!r} would land outside the folder", where,
                            column=info.filename)
        target.parent.mkdir(parents=True, exist_ok=True)
        with zf.open(info) as src, open(target, "xb") as dst:  # zipfile stops at file_size
            shutil.copyfileobj(src, dst, 1 << 20)


def unpack_root(zip_path: str | os.PathLike) -> Path:
    """The data root inside an exported zip, unpacked once into the cache (see module docstring).

    Returns the unpacked folder if it is itself a data root, else its single subfolder.

    Raises:
        DataError: a refused member, a corrupt zip, or no data root inside.
    """
    from cobev.data.fingerprint import file_digest
    from cobev.data.root import _layout

    where = Path(zip_path)
    dest = cache_base() / "zip-roots" / file_digest(where).split(":")[1][:24]
    if not dest.is_dir():
        try:
            with zipfile.ZipFile(where) as zf:
                members = check_members(zf, where)
                dest.parent.mkdir(parents=True, exist_ok=True)
                tmp = Path(tempfile.mkdtemp(dir=dest.parent, prefix=".unpack-"))
                try:
                    _extract(zf, members, tmp, where)
                    try:
                        os.rename(tmp, dest)
                    except OSError:
                        if not dest.is_dir():
                            raise
                finally:
                    shutil.rmtree(tmp, ignore_errors=True)
        except zipfile.BadZipFile as exc:
            raise DataError(f"not a readable zip archive ({exc})", where) from None
    if _layout(dest):
        return dest
    subs = sorted(p for p in dest.iterdir() if p.is_dir() and _layout(p))
    if len(subs) != 1:
        raise DataError("the zip holds no data root (maps/ with recorded_trackfiles/, or train/ "
                        f"/ val/), or more than one: {[p.name for p in subs]}", where)
    return subs[0]
