"""Hostile zips given as ``--data X.zip`` (issues 24 and 25): every failure of reading one is one
``error:`` line naming the zip and the member, exit 2, no traceback, no cache path in the
message, and nothing of it left in ``$COBEV_CACHE/zip-roots``; an unpacked copy changed in the
cache is unpacked again, not reused.

Each zip is built at test time from a small real data root (``test_mining._tiny_root``), with
``zipfile`` and, for what ``zipfile`` will not write (a damaged deflate stream, the encrypted
flag, an unknown method, a wrong CRC, sizes that lie), byte surgery on its headers.
"""

from __future__ import annotations

import json
import struct
import warnings
import zipfile
import zlib
from pathlib import Path

import pytest
from test_mining import _tiny_root

from cobev.cli.main import main
from cobev.data.errors import DataWarning

TOP = "ROAD_export"
TRACKS = f"{TOP}/recorded_trackfiles/ROAD/vehicle_tracks_000.csv"
MAP = f"{TOP}/maps/ROAD.osm_xy"
SIMULATE = ["simulate", "--scene", "ROAD", "--frame", "30"]

#: (offset in the local header, offset in the central directory entry, struct format)
FIELDS = {"flags": (6, 8, "<H"), "method": (8, 10, "<H"), "crc": (14, 16, "<I"),
          "csize": (18, 20, "<I"), "usize": (22, 24, "<I")}


def _members(root: Path) -> dict[str, bytes]:
    return {f"{TOP}/{p.relative_to(root).as_posix()}": p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _write_zip(path: Path, members: list[tuple[str, bytes]]) -> Path:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns about the duplicate names asked for
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, data in members:
                zf.writestr(name, data)
    return path


def _entry(buf: bytes, name: str) -> tuple[int, int]:
    """(offset of the central directory entry, offset of the local header) of member ``name``."""
    enc = name.encode()
    i = buf.find(b"PK\x01\x02")
    while i >= 0:
        n = struct.unpack_from("<H", buf, i + 28)[0]
        if buf[i + 46:i + 46 + n] == enc:
            return i, struct.unpack_from("<I", buf, i + 42)[0]
        i = buf.find(b"PK\x01\x02", i + 4)
    raise AssertionError(f"no member {name!r}")


def _patch(path: Path, name: str, **fields: int) -> Path:
    """Set header fields of member ``name`` in both its local header and central entry."""
    buf = bytearray(path.read_bytes())
    central, local = _entry(buf, name)
    for key, value in fields.items():
        at_local, at_central, fmt = FIELDS[key]
        struct.pack_into(fmt, buf, local + at_local, value)
        struct.pack_into(fmt, buf, central + at_central, value)
    path.write_bytes(bytes(buf))
    return path


def _damage_stream(path: Path, name: str) -> Path:
    """Make the deflate stream of ``name`` start with a block of the reserved type 3."""
    buf = bytearray(path.read_bytes())
    _, local = _entry(buf, name)
    n, x = struct.unpack_from("<HH", buf, local + 26)
    buf[local + 30 + n + x] = 0x07  # BFINAL=1, BTYPE=11 (reserved): "invalid block type"
    path.write_bytes(bytes(buf))
    return path


@pytest.fixture
def base(tmp_path, make_recording, monkeypatch):
    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    root = _tiny_root(tmp_path / "root", make_recording)
    return {"root": root, "members": _members(root), "tmp": tmp_path}


def _hostile(base, case: str) -> tuple[Path, str]:
    """(the zip, the member its error must name) for ``case``."""
    members = list(base["members"].items())
    z = base["tmp"] / f"{case}.zip"
    data = base["members"]
    if case == "damaged-stream":  # the damaged member last: the others are unpacked first
        members = [m for m in members if m[0] != TRACKS] + [(TRACKS, data[TRACKS])]
        return _damage_stream(_write_zip(z, members), TRACKS), TRACKS
    if case == "encrypted":
        return _patch(_write_zip(z, members), MAP, flags=0x1), MAP
    if case == "unknown-method":
        return _patch(_write_zip(z, members), MAP, method=99), MAP
    if case == "bad-crc":
        crc = zlib.crc32(data[TRACKS]) ^ 0x1
        return _patch(_write_zip(z, members), TRACKS, crc=crc), TRACKS
    if case == "inflates-more-than-declared":  # declares (and CRCs) the first rows only
        lines = data[TRACKS].splitlines(keepends=True)
        head = b"".join(lines[: len(lines) // 2])
        return _patch(_write_zip(z, members), TRACKS, usize=len(head),
                      crc=zlib.crc32(head)), TRACKS
    if case == "inflates-less-than-declared":
        return _patch(_write_zip(z, members), TRACKS, usize=len(data[TRACKS]) + 100), TRACKS
    if case == "duplicate":
        return _write_zip(z, members + [(MAP, b"<osm/>")]), MAP
    if case == "file-and-folder":
        return _write_zip(z, members + [(f"{MAP}/inner.txt", b"x")]), f"{MAP}/inner.txt"
    if case == "overlap-slashes":
        name = f"{TOP}/maps//ROAD.osm_xy"
        return _write_zip(z, members + [(name, b"<osm/>")]), name
    if case == "overlap-dot":
        name = f"{TOP}/./maps/ROAD.osm_xy"
        return _write_zip(z, members + [(name, b"<osm/>")]), name
    if case == "overlap-case":
        name = f"{TOP}/maps/road.OSM_XY"
        return _write_zip(z, members + [(name, b"<osm/>")]), name
    if case == "component-too-long":
        name = f"{TOP}/{'x' * 300}.txt"
        return _write_zip(z, members + [(name, b"x")]), name
    if case == "path-too-long":
        name = f"{TOP}/" + "/".join(["d" * 200] * 25) + "/f.txt"
        return _write_zip(z, members + [(name, b"x")]), name
    raise AssertionError(case)


CASES = ("damaged-stream", "encrypted", "unknown-method", "bad-crc",
         "inflates-more-than-declared", "inflates-less-than-declared", "duplicate",
         "file-and-folder", "overlap-slashes", "overlap-dot", "overlap-case",
         "component-too-long", "path-too-long")


def _leftovers(base) -> list[str]:
    """What the refused zip left in the (fresh) cache dir: nothing, not even a folder."""
    cache = base["tmp"] / "cache"
    return sorted(str(p.relative_to(cache)) for p in cache.rglob("*")) if cache.exists() else []


def _assert_refused(base, rc: int, text: str, z: Path, member: str | None) -> None:
    assert "Traceback" not in text, text
    assert rc == 2, text
    errors = [ln for ln in text.splitlines() if "error:" in ln]
    assert len(errors) == 1, text
    assert str(z) in errors[0], text
    if member is not None:  # a very long name is shown cut in the middle
        shown = member if len(member) <= 160 else member[:100]
        assert f"column {shown!r}:"[:-2] in errors[0], text
    assert str(base["tmp"] / "cache") not in text, text  # no cache path leaks
    assert _leftovers(base) == [], "left in the cache"


@pytest.mark.parametrize("case", CASES)
def test_hostile_zip_is_one_line_and_leaves_nothing(base, case, capsys):
    z, member = _hostile(base, case)
    out = base["tmp"] / "out"
    capsys.readouterr()
    rc = main([*SIMULATE, "--data", str(z), "--out", str(out)])
    cap = capsys.readouterr()
    _assert_refused(base, rc, cap.out + cap.err, z, member)
    assert not out.exists() or not any(out.iterdir())


def test_a_zip_without_a_root_is_refused_unread(base, capsys):
    """The issue-25 zip bomb: inflated, refused for holding no root, and its bytes kept in the
    cache. Now refused from its names, before anything is inflated."""
    z = _write_zip(base["tmp"] / "noroot.zip", [(f"junk/{i}.bin", bytes(range(256)) * 400)
                                                 for i in range(4)])
    capsys.readouterr()
    rc = main([*SIMULATE, "--data", str(z), "--out", str(base["tmp"] / "out")])
    cap = capsys.readouterr()
    _assert_refused(base, rc, cap.out + cap.err, z, None)
    assert "holds no data root" in cap.err


def _agents(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())["agents"]


@pytest.mark.parametrize("tamper", ("edit", "delete", "add"))
def test_a_changed_cache_copy_is_unpacked_again(base, tamper, capsys):
    tmp = base["tmp"]
    assert main([*SIMULATE, "--data", str(base["root"]), "--out", str(tmp / "direct")]) == 0
    want = _agents(tmp / "direct")
    z = _write_zip(tmp / "good.zip", list(base["members"].items()))
    assert main([*SIMULATE, "--data", str(z), "--out", str(tmp / "first")]) == 0
    assert _agents(tmp / "first") == want
    with warnings.catch_warnings(record=True) as seen:
        assert main([*SIMULATE, "--data", str(z), "--out", str(tmp / "again")]) == 0
    assert not [w for w in seen if issubclass(w.category, DataWarning)]  # a sound copy: reused
    [cached] = (tmp / "cache" / "zip-roots").rglob("vehicle_tracks_000.csv")
    if tamper == "edit":  # drop the rows of car "5"
        lines = cached.read_text().splitlines(keepends=True)
        cached.write_text("".join(ln for ln in lines if not ln.startswith("5,")))
    elif tamper == "delete":
        next(cached.parent.parent.parent.joinpath("maps").iterdir()).unlink()
    else:  # a second recording slipped in
        cached.with_name("vehicle_tracks_001.csv").write_bytes(cached.read_bytes())
    with warnings.catch_warnings(record=True) as seen:
        rc = main([*SIMULATE, "--data", str(z), "--out", str(tmp / "after")])
    assert rc == 0 and _agents(tmp / "after") == want  # not the changed copy's answer
    said = [str(w.message) for w in seen if issubclass(w.category, DataWarning)]
    assert len(said) == 1 and "its copy unpacked in the cache" in said[0], said
    assert "unpacking the zip again" in said[0] and str(tmp / "cache") not in said[0]
    assert len([p for p in (tmp / "cache" / "zip-roots").iterdir()]) == 1  # the old copy gone
