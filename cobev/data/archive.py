"""A zipped data root (the dashboard's "Download scenario (.zip)") opened with ``--data X.zip``.

The zip is checked member by member before anything is written (:func:`check_members`):
absolute names, drive letters, ``..`` components, backslashes, links and special files, members
marked encrypted, compression methods other than stored and deflated, duplicate names, names
that overlap once normalised (``a//b`` and ``a/./b``; names equal but for case or Unicode form,
which a case-insensitive or normalising file system would merge), a member that is both a file
and the folder of another, a name component longer than :data:`NAME_MAX` bytes or a name longer
than :data:`MAX_NAME_BYTES`, more than :data:`MAX_MEMBERS` members, more than
:data:`MAX_TOTAL_BYTES` declared or a member declaring more than :data:`MAX_RATIO` times its
compressed size, and a zip that holds no data root are all refused with one :class:`DataError`
naming the zip and the member. Every failure of reading it (a damaged deflate stream, a bad
CRC, a truncated member) is such a ``DataError`` too, never a traceback, and no message names
the cache.

Unpacking streams each member in chunks and counts the bytes it really inflates: a member that
inflates more than it declares (or less) is refused, so the declared sizes the checks above
trusted are proven. The members are unpacked into a temporary folder under the cache dir
(``$COBEV_CACHE/zip-roots`` or ``~/.cache/cobev/zip-roots``, never beside the zip or inside a
data root), with a record of what was unpacked (``unpacked.json``: the data root's place and the
size and sha256 of every file) written into it, and the folder is renamed into
``<cache>/zip-roots/<sha256 of the zip>`` only when complete; on any refusal or error the
temporary folder is removed, so nothing of a refused zip stays in the cache. A later run
reuses the unpacked copy only if its files still match that record (every file hashed again);
a copy changed since (a file edited, added or removed) or without a record is discarded and
the zip unpacked again, with a :class:`DataWarning` saying so.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import shutil
import stat
import struct
import tempfile
import unicodedata
import warnings
import zipfile
import zlib
from pathlib import Path, PurePosixPath

from cobev.data.errors import DataError, DataWarning

MAX_MEMBERS = 10_000
MAX_TOTAL_BYTES = 4 << 30
MAX_RATIO = 400
#: Longest name component (bytes of UTF-8), as on ext4, XFS, APFS and NTFS.
NAME_MAX = 255
#: Longest member name (bytes of UTF-8); keeps the unpacked paths well inside PATH_MAX.
MAX_NAME_BYTES = 1024
#: Compression methods read (what the dashboard and common zip tools write). bzip2 and LZMA are
#: refused: their decompressors cannot bound the bytes one read inflates.
METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflated"}
#: Bytes read from a member at a time while unpacking.
CHUNK = 1 << 20
#: Inside an unpacked copy: the zip's files, and the record of them (written before the rename).
FILES, RECORD = "files", "unpacked.json"


def cache_base() -> Path:
    """``$COBEV_CACHE`` or ``~/.cache/cobev``."""
    base = os.environ.get("COBEV_CACHE")
    return Path(base) if base else Path.home() / ".cache" / "cobev"


def is_zip_root(path: str | os.PathLike) -> bool:
    """True for a regular file that is a zip archive."""
    p = Path(path)
    return p.is_file() and zipfile.is_zipfile(p)


def _shown(name: str) -> str:
    """``name`` as an error shows it: a very long one cut in the middle."""
    return name if len(name) <= 160 else f"{name[:100]}...{name[-40:]}"


def _refuse(where: Path, name: str, reason: str) -> DataError:
    """The one-line error for member ``name`` of the zip ``where``:
    ``X.zip, column '<member>': <reason>``."""
    return DataError(reason, where, column=_shown(name))


def _parts(name: str) -> tuple[str, ...]:
    """A member name's components as it unpacks (``a//b``, ``a/./b`` and ``a/b/`` are ``a/b``)."""
    return PurePosixPath(name).parts


def _fold(parts: tuple[str, ...]) -> tuple[str, ...]:
    """The components as a case-insensitive, Unicode-normalising file system compares them."""
    return tuple(unicodedata.normalize("NFC", p).casefold() for p in parts)


def check_members(zf: zipfile.ZipFile, where: Path) -> list[zipfile.ZipInfo]:
    """The members to extract (folders skipped), every one checked (see the module docstring).

    Only the zip's directory is read: nothing is inflated or written.

    Raises:
        DataError: naming the zip and the first refused member.
    """
    infos = zf.infolist()
    if len(infos) > MAX_MEMBERS:
        raise DataError(f"zip holds {len(infos)} members, more than {MAX_MEMBERS}", where)
    total, out = 0, []
    files: dict[tuple[str, ...], str] = {}  # folded parts -> the member naming that file
    folders: dict[tuple[str, ...], str] = {}  # folded parts -> a member inside (or naming) it
    for info in infos:
        name = info.filename
        parts = _parts(name)
        if (name.startswith(("/", "\\")) or "\\" in name or ":" in name or ".." in parts
                or "\x00" in name or not parts):
            raise _refuse(where, name, "the member has an absolute or parent ('..') path; "
                                       "refused")
        kind = stat.S_IFMT(info.external_attr >> 16)  # 0: no Unix type recorded (a file)
        if kind not in (0, stat.S_IFREG, stat.S_IFDIR):
            raise _refuse(where, name, "the member is a link or special file; refused")
        if info.flag_bits & 0x1:
            raise _refuse(where, name, "the member is encrypted; refused (cobev reads "
                                       "unencrypted zips only)")
        if info.compress_type not in METHODS:
            raise _refuse(where, name, f"the member uses compression method "
                                       f"{info.compress_type}, which cobev does not read (only "
                                       f"{' and '.join(METHODS.values())}); refused")
        long = [p for p in parts if len(p.encode("utf-8", "surrogateescape")) > NAME_MAX]
        if long:
            raise _refuse(where, name, f"the member has a name component of "
                                       f"{len(long[0].encode('utf-8', 'surrogateescape'))} bytes, "
                                       f"more than the {NAME_MAX} a file system allows; refused")
        if len("/".join(parts).encode("utf-8", "surrogateescape")) > MAX_NAME_BYTES:
            raise _refuse(where, name, f"the member has a name longer than "
                                       f"{MAX_NAME_BYTES} bytes; refused")
        key = _fold(parts)
        if info.is_dir():
            if key in files:
                raise _refuse(where, name, f"the member is a folder and the file "
                                           f"{files[key]!r}; refused")
            folders.setdefault(key, name)
        else:
            if key in files:
                same = "appears twice" if files[key] == name else (
                    f"names the same file as member {files[key]!r} once normalised (slashes, '.', "
                    "case, Unicode form)")
                raise _refuse(where, name, f"the member {same}; refused")
            if key in folders:
                raise _refuse(where, name, f"the member is a file and the folder of member "
                                           f"{folders[key]!r}; refused")
            files[key] = name
        for i in range(1, len(key)):
            if key[:i] in files:
                raise _refuse(where, name, f"the member lies inside {files[key[:i]]!r}, "
                                           "which is a file; refused")
            folders.setdefault(key[:i], name)
        if info.is_dir():
            continue
        total += info.file_size
        if total > MAX_TOTAL_BYTES:
            raise _refuse(where, name, f"zip unpacks to more than {MAX_TOTAL_BYTES} bytes; refused")
        if info.file_size > MAX_RATIO * max(info.compress_size, 1024):
            raise _refuse(where, name, f"the member inflates {info.file_size} bytes from "
                                       f"{info.compress_size} (a zip bomb?); refused")
        out.append(info)
    return out


def _root_prefix(members: list[zipfile.ZipInfo], where: Path) -> tuple[str, ...]:
    """Where the data root lies among the member names: ``()`` (the zip's top) or its one
    top-level folder holding one, as :class:`cobev.data.root.DataRoot` would find it once
    unpacked. Decided from the names alone, so a zip without a root is refused unread."""
    from cobev.data.root import SPLITS

    folders = {_parts(i.filename)[:n] for i in members for n in range(1, len(_parts(i.filename)))}

    def layout(p: tuple[str, ...]) -> bool:
        return p + ("maps",) in folders and any(p + (d,) in folders
                                                 for d in ("recorded_trackfiles", *SPLITS))

    if layout(()):
        return ()
    subs = sorted(p for p in folders if len(p) == 1 and layout(p))
    if len(subs) != 1:
        raise DataError("the zip holds no data root (maps/ with recorded_trackfiles/, or train/ "
                        f"/ val/), or more than one: {[p[0] for p in subs]}", where)
    return subs[0]


def _unpack_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, target: Path,
                   where: Path) -> tuple[int, str]:
    """Stream one member into ``target`` (a new file); returns its (size, sha256).

    The member is read with room for one byte more than it declares, so one that inflates more
    is caught (zipfile itself would cut it at the declared size) instead of trusted.
    """
    name = info.filename
    probe = copy.copy(info)
    probe.file_size = info.file_size + 1
    probe.CRC = None  # checked below, after the size: a longer stream fails the CRC as well
    h, n, crc = hashlib.sha256(), 0, 0
    try:
        with zf.open(probe) as src, open(target, "xb") as dst:
            while chunk := src.read(CHUNK):
                n += len(chunk)
                if n > info.file_size:
                    raise _refuse(where, name, "the member inflates to more than the "
                                               f"{info.file_size} bytes it declares; refused")
                h.update(chunk)
                crc = zlib.crc32(chunk, crc)
                dst.write(chunk)
    except DataError:
        raise
    except (zlib.error, zipfile.BadZipFile, EOFError, struct.error) as exc:
        raise _refuse(where, name, f"the member is damaged ({exc}); refused") from None
    except NotImplementedError as exc:
        raise _refuse(where, name, f"the member cannot be read ({exc}); refused") from None
    except RuntimeError:  # zipfile: "... is encrypted, password required"
        raise _refuse(where, name, "the member cannot be read (encrypted?); refused") from None
    except OSError as exc:  # ENAMETOOLONG, ENOSPC, EACCES: named without the cache's path
        raise _refuse(where, name, f"the member could not be unpacked into the cache: "
                                   f"{exc.strerror or exc}") from None
    if n != info.file_size:
        raise _refuse(where, name, f"the member inflates to {n} bytes, not the "
                                   f"{info.file_size} it declares (truncated?); refused")
    if crc != info.CRC:
        raise _refuse(where, name, "the member is damaged (its CRC-32 does not match); refused")
    return n, h.hexdigest()


def _extract(zf: zipfile.ZipFile, members: list[zipfile.ZipInfo], dest: Path,
             where: Path) -> dict[str, list]:
    """Unpack ``members`` into the folder ``dest``; returns ``{name: [size, sha256]}``."""
    dest.mkdir()
    base = dest.resolve()
    record, total = {}, 0
    for info in members:
        rel = "/".join(_parts(info.filename))
        target = dest.joinpath(*_parts(info.filename))
        if base not in target.resolve().parents:
            raise _refuse(where, info.filename, "the member would land outside "
                                                "the folder; refused")
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _refuse(where, info.filename, f"the member could not be "
                                                f"unpacked into the cache: {exc.strerror or exc}"
                          ) from None
        size, sha = _unpack_member(zf, info, target, where)  # size == declared, proven
        total += size
        if total > MAX_TOTAL_BYTES:
            raise _refuse(where, info.filename, f"zip unpacks to more than {MAX_TOTAL_BYTES} "
                                                "bytes; refused")
        record[rel] = [size, sha]
    return record


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(CHUNK), b""):
            h.update(block)
    return h.hexdigest()


def _changed(copy_dir: Path) -> str | None:
    """Why the unpacked copy ``copy_dir`` no longer matches its record (None: it matches)."""
    try:
        record = json.loads((copy_dir / RECORD).read_text())
        want = {str(k): list(v) for k, v in record["files"].items()}
        folders = {str(d) for d in record["folders"]}
        str(record["root"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return "has no readable record of what was unpacked"
    files = copy_dir / FILES
    seen, seen_folders = {}, set()
    try:
        if not files.is_dir():
            return "lacks its files"
        for dirpath, dirs, names in os.walk(files, followlinks=False, onerror=_reraise):
            d = Path(dirpath)
            for x in dirs + names:
                p = d / x
                rel = p.relative_to(files).as_posix()
                mode = p.lstat().st_mode
                if stat.S_ISDIR(mode):
                    seen_folders.add(rel)
                elif stat.S_ISREG(mode):
                    seen[rel] = p
                else:
                    return f"holds {rel!r}, a link or special file"
        for rel in sorted(set(want) | set(seen)):
            if rel not in seen:
                return f"lacks {rel!r}"
            if rel not in want:
                return f"holds {rel!r}, which the zip does not"
            if seen[rel].stat().st_size != want[rel][0] or _sha256(seen[rel]) != want[rel][1]:
                return f"has {rel!r} changed since it was unpacked"
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    if seen_folders != folders:
        extra = sorted(seen_folders ^ folders)
        return f"has folders other than the zip's ({extra[0]!r})"
    return None


def _reraise(exc: OSError) -> None:
    raise exc


def _discard(copy_dir: Path) -> None:
    """Move an unpacked copy out of the way (atomically) and delete it."""
    trash = Path(tempfile.mkdtemp(dir=copy_dir.parent, prefix=".discard-"))
    try:
        os.rename(copy_dir, trash / "old")
    except FileNotFoundError:  # another run discarded it first
        pass
    finally:
        shutil.rmtree(trash, ignore_errors=True)


def _root_in(copy_dir: Path, where: Path) -> Path:
    from cobev.data.root import _layout

    record = json.loads((copy_dir / RECORD).read_text())
    root = copy_dir / FILES / str(record["root"]) if record["root"] else copy_dir / FILES
    if not _layout(root):
        raise DataError("the zip holds no data root (maps/ with recorded_trackfiles/, or train/ "
                        "/ val/)", where)
    return root


def _open(where: Path) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(where)
    except (zipfile.BadZipFile, EOFError, ValueError, struct.error, NotImplementedError) as exc:
        raise DataError(f"not a readable zip archive ({exc})", where) from None


def unpack_root(zip_path: str | os.PathLike) -> Path:
    """The data root inside an exported zip, unpacked once into the cache (see module docstring).

    Returns the unpacked folder if it is itself a data root, else its single subfolder.

    Raises:
        DataError: a refused member, a corrupt zip, or no data root inside; nothing of the zip
            is left in the cache then.
    """
    from cobev.data.fingerprint import file_digest

    where = Path(zip_path)
    base = cache_base() / "zip-roots"
    dest = base / file_digest(where).split(":")[1][:24]
    if dest.is_dir():
        problem = _changed(dest)
        if problem is None:
            return _root_in(dest, where)
        warnings.warn(f"{where}: its copy unpacked in the cache {problem}; unpacking the zip "
                      "again", DataWarning, stacklevel=2)
        _discard(dest)
    with _open(where) as zf:
        members = check_members(zf, where)
        prefix = _root_prefix(members, where)
        made = [d for d in (base, base.parent) if not d.exists()]  # removed again on failure
        base.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=base, prefix=".unpack-"))
        try:
            files = _extract(zf, members, tmp / FILES, where)
            folders = sorted({"/".join(PurePosixPath(f).parts[:n]) for f in files
                              for n in range(1, len(PurePosixPath(f).parts))})
            (tmp / RECORD).write_text(json.dumps(
                {"zip": where.name, "root": "/".join(prefix), "files": files,
                 "folders": folders}, indent=1))
            try:
                os.rename(tmp, dest)
            except OSError as exc:  # another run unpacked the same zip meanwhile: use its copy
                if not dest.is_dir() or _changed(dest) is not None:
                    raise DataError("could not place the unpacked zip in the cache: "
                                    f"{exc.strerror or exc}", where) from None
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            for d in made:  # the cache folders this run created, if no other run uses them
                try:
                    d.rmdir()
                except OSError:
                    break
            raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return _root_in(dest, where)
