"""The hostile corpus: data roots built at test time from the real INTERACTION files (never
committed), one valid base and 80+ variants, each a function that edits a copy of the base.

The base: ``DR_DEU_Roundabout_OF`` frames 863..1040 (17.8 s, 13 agents: vehicles plus the
pedestrian P3), cut line by line from the real track files, and the real ``.osm_xy`` map. It
holds the one communication-critical window of the real recording (frame0 1020, ego 49).

Each case says what it expects: ``valid`` (every output byte-identical to the base's),
``encoded`` (exit 0, the renamed track's files named by :func:`cobev.data.names.file_name`,
nothing outside --out) or an error: ``(level, pattern)``
with ``level`` ``root`` (refused before anything loads: ``serve`` exits 2 too) or ``recording``
(``serve`` starts and skips the recording with a notification), and ``pattern`` the regex the
message must match, which names the file and its line, column or field.
"""

from __future__ import annotations

import os
import random
import shutil
from dataclasses import dataclass
from pathlib import Path

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "interaction"
SCENE = "DR_DEU_Roundabout_OF"
FRAMES = (863, 1040)
#: The critical window of the real recording inside the base (found by ``cobev identify``).
FRAME0, EGO = 1020, "49"
VEH = f"recorded_trackfiles/{SCENE}/vehicle_tracks_000.csv"
PED = f"recorded_trackfiles/{SCENE}/pedestrian_tracks_000.csv"
MAP = f"maps/{SCENE}.osm_xy"


@dataclass(frozen=True)
class Case:
    """One hostile input.

    Attributes:
        name: short id.
        edit: ``edit(root)`` changes a copy of the base root in place.
        expect: ``"valid"``, ``"encoded"`` or ``"error"``.
        level: for errors, ``"root"`` or ``"recording"`` (see the module docstring).
        pattern: for errors, a regex the message must match.
    """

    name: str
    edit: object
    expect: str = "error"
    level: str = "recording"
    pattern: str = ""


def build_base(root: Path) -> Path:
    """Write the base root (cut from the real files) into ``root``."""
    src = SHARED / "DR-v1_0"
    (root / "maps").mkdir(parents=True)
    shutil.copyfile(src / MAP, root / MAP)
    (root / VEH).parent.mkdir(parents=True)
    for rel in (VEH, PED):
        lines = (src / rel).read_text().splitlines(keepends=True)
        keep = [ln for ln in lines[1:] if FRAMES[0] <= int(ln.split(",")[1]) <= FRAMES[1]]
        (root / rel).write_text(lines[0] + "".join(keep))
    return root


# ---------------------------------------------------------------------------- edit helpers
def rows(root: Path, rel: str) -> tuple[list[str], list[list[str]]]:
    lines = (root / rel).read_text().splitlines()
    return lines[0].split(","), [ln.split(",") for ln in lines[1:] if ln]


def put(root: Path, rel: str, header: list[str], body: list[list[str]], eol: str = "\n") -> None:
    (root / rel).write_text(eol.join([",".join(header)] + [",".join(r) for r in body]) + eol)


def set_cell(rel: str, column: str, value: str, row: int = 5):
    def edit(root: Path) -> None:
        head, body = rows(root, rel)
        body[row][head.index(column)] = value
        put(root, rel, head, body)
    return edit


def set_track(rel: str, column: str, value: str):
    """Set ``column`` on every row of the first track."""
    def edit(root: Path) -> None:
        head, body = rows(root, rel)
        tid = body[0][0]
        for r in body:
            if r[0] == tid:
                r[head.index(column)] = value
        put(root, rel, head, body)
    return edit


def text_edit(rel: str, fn):
    def edit(root: Path) -> None:
        (root / rel).write_text(fn((root / rel).read_text()))
    return edit


def bytes_edit(rel: str, fn):
    def edit(root: Path) -> None:
        (root / rel).write_bytes(fn((root / rel).read_bytes()))
    return edit


def drop_column(rel: str, column: str, rename: str | None = None, twice: bool = False):
    def edit(root: Path) -> None:
        head, body = rows(root, rel)
        k = head.index(column)
        if twice:
            head, body = head + [column], [r + [r[k]] for r in body]
        elif rename:
            head[k] = rename
        else:
            head, body = head[:k] + head[k + 1:], [r[:k] + r[k + 1:] for r in body]
        put(root, rel, head, body)
    return edit


def reorder(rel: str):
    def edit(root: Path) -> None:
        head, body = rows(root, rel)
        order = list(range(len(head)))[::-1]
        put(root, rel, [head[i] for i in order], [[r[i] for i in order] for r in body])
    return edit


def shuffle(rel: str):
    def edit(root: Path) -> None:
        head, body = rows(root, rel)
        random.Random(0).shuffle(body)
        put(root, rel, head, body)
    return edit


def middle_of_a_track(body: list[list[str]]) -> int:
    """Index of a row in the middle of the first track with >= 5 rows."""
    tid = body[0][0]
    idx = [i for i, r in enumerate(body) if r[0] == tid]
    return idx[len(idx) // 2]


def gap(rel: str):
    def edit(root: Path) -> None:
        head, body = rows(root, rel)
        del body[middle_of_a_track(body)]
        put(root, rel, head, body)
    return edit


def jump(rel: str):
    def edit(root: Path) -> None:
        head, body = rows(root, rel)
        r = body[middle_of_a_track(body)]
        r[head.index("x")] = str(float(r[head.index("x")]) + 50.0)
        put(root, rel, head, body)
    return edit


def duplicate(rel: str):
    def edit(root: Path) -> None:
        head, body = rows(root, rel)
        put(root, rel, head, body[:10] + [body[7]] + body[10:])
    return edit


def extra_column(root: Path) -> None:
    head, body = rows(root, VEH)
    put(root, VEH, head + ["acc_long"], [r + ["0.0"] for r in body])


def float_frames(root: Path) -> None:
    head, body = rows(root, VEH)
    k = head.index("frame_id")
    put(root, VEH, head, [r[:k] + [r[k] + ".0"] + r[k + 1:] for r in body])


def quoted(root: Path) -> None:
    head, body = rows(root, VEH)
    put(root, VEH, [f'"{h}"' for h in head], [[f'"{c}"' for c in r] for r in body])


def remove(rel: str):
    def edit(root: Path) -> None:
        (root / rel).unlink()
    return edit


def rename(rel: str, new: str):
    def edit(root: Path) -> None:
        (root / rel).rename(root / Path(rel).parent / new)
    return edit


def symlink_loop(rel: str):
    def edit(root: Path) -> None:
        (root / rel).unlink()
        os.symlink(Path(rel).name, root / rel)
    return edit


def make_dir(rel: str):
    def edit(root: Path) -> None:
        (root / rel).unlink()
        (root / rel).mkdir()
    return edit


def garbage(rel: str, size: int = 8 << 20):
    def edit(root: Path) -> None:
        (root / rel).write_bytes(random.Random(1).randbytes(size))
    return edit


def foreign_map(scene: str):
    def edit(root: Path) -> None:
        shutil.copyfile(SHARED / "DR-v1_0" / "maps" / f"{scene}.osm_xy", root / MAP)
    return edit


def shift_map(dx: float):
    import re

    def edit(root: Path) -> None:
        text = (root / MAP).read_text()
        (root / MAP).write_text(re.sub(r' x="([-0-9.e]+)"',
                                       lambda m: f' x="{float(m.group(1)) + dx!r}"', text))
    return edit


def strip_tag(tag: str):
    import re

    def edit(root: Path) -> None:
        text = (root / MAP).read_text()
        (root / MAP).write_text(re.sub(rf"\s*<{tag}\b.*?</{tag}>", "", text, flags=re.S))
    return edit


BOMB = ('<?xml version="1.0"?>\n<!DOCTYPE osm_xy [\n <!ENTITY a "aaaaaaaaaa">\n'
        + "".join(f' <!ENTITY {c} "{("&" + p + ";") * 10}">\n'
                  for p, c in zip("abcdefgh", "bcdefghi", strict=True)) + "]>\n")
XXE = '<?xml version="1.0"?>\n<!DOCTYPE osm_xy [\n <!ENTITY xxe SYSTEM "file:///etc/passwd">\n]>\n'


def doctype(prolog: str, use: str):
    def edit(root: Path) -> None:
        text = (root / MAP).read_text()
        text = text.replace('<tag k="type"', f'<tag k="{use}" v="x"/><tag k="type"', 1)
        (root / MAP).write_text(prolog + text)
    return edit


#: The issue's stored-script payload: 59 characters, no comma (fits the loader's 64).
SCRIPT_ID = '<iframe srcdoc="<img src=x onerror=top.name=top.location>">'


#: An id with every punctuation character ids may hold (accepted; its file name is itself).
DOTTED_ID = "v.1_a-2"


def rename_track(new_id: str):
    """The first track at frame 1020 (not the ego) gets the id ``new_id`` on every row."""
    def edit(root: Path) -> None:
        head, body = rows(root, VEH)
        tid = next(r[0] for r in body if r[1] == str(FRAME0) and r[0] != EGO)
        for r in body:
            if r[0] == tid:
                r[0] = new_id
        put(root, VEH, head, body)
    return edit


def as_v12(edit_case=None):
    """The root becomes a v1.2 root holding the real ``DR_DEU_Roundabout_OF_train.csv`` case."""
    def edit(root: Path) -> None:
        shutil.rmtree(root / "recorded_trackfiles")
        (root / "train").mkdir()
        rel = f"train/{SCENE}_train.csv"
        shutil.copyfile(SHARED / "v1_2" / rel, root / rel)
        if edit_case:
            head, body = rows(root, rel)
            edit_case(head, body)
            put(root, rel, head, body)
    return edit


def case_id(value: str):
    def edit(head, body):
        body[3][0] = value
    return edit


def loop_scene_dir(root: Path) -> None:
    d = root / "recorded_trackfiles" / SCENE
    shutil.rmtree(d)
    os.symlink(SCENE, d)


def only(*keep: str):
    def edit(root: Path) -> None:
        for p in list(root.iterdir()):
            if p.name not in keep:
                shutil.rmtree(p)
    return edit


def empty_scene(root: Path) -> None:
    for f in (root / "recorded_trackfiles" / SCENE).iterdir():
        f.unlink()


V, P = VEH, PED
_F = r"vehicle_tracks_000\.csv"
_PF = r"pedestrian_tracks_000\.csv"
_M = r"DR_DEU_Roundabout_OF\.osm_xy"


def _cell(file: str, column: str, what: str = "") -> str:
    return rf"{file}, line \d+, column '{column}': .*{what}"


CASES = [
    Case("base", lambda root: None, "valid"),
    # Valid variants: the same data written differently.
    Case("crlf", text_edit(V, lambda t: t.replace("\n", "\r\n")), "valid"),
    Case("bom", bytes_edit(V, lambda b: b"\xef\xbb\xbf" + b), "valid"),
    Case("columns-reordered", reorder(V), "valid"),
    Case("rows-shuffled", shuffle(V), "valid"),
    Case("extra-column", extra_column, "valid"),
    Case("blank-lines", text_edit(V, lambda t: t.replace("\n", "\n\n", 40)), "valid"),
    Case("frames-as-floats", float_frames, "valid"),
    Case("quoted-fields", quoted, "valid"),
    Case("no-final-newline", text_edit(V, lambda t: t.rstrip("\n")), "valid"),
    Case("ped-crlf", text_edit(P, lambda t: t.replace("\n", "\r\n")), "valid"),
    Case("ped-bom", bytes_edit(P, lambda b: b"\xef\xbb\xbf" + b), "valid"),
    Case("ped-shuffled", shuffle(P), "valid"),
    Case("map-crlf", text_edit(MAP, lambda t: t.replace("\n", "\r\n")), "valid"),
    Case("map-comment", text_edit(MAP, lambda t: t.replace("<osm_xy>", "<osm_xy><!-- x -->", 1)),
         "valid"),
    Case("timestamps-off", set_cell(V, "timestamp_ms", "1"), "valid"),
    # Ids are letters, digits, '_', '-', '.': a path or markup in a track id is refused.
    Case("track-id-path", rename_track("../../escaped"),
         pattern=_cell(_F, "track_id", "characters other than")),
    Case("track-id-script", rename_track(SCRIPT_ID),
         pattern=_cell(_F, "track_id", "characters other than")),
    Case("track-id-markdown", rename_track("**bold**_[x](y)"),
         pattern=_cell(_F, "track_id", "characters other than")),
    Case("track-id-dotted", rename_track(DOTTED_ID), "encoded"),
    # Vehicle file: columns and values.
    Case("missing-column", drop_column(V, "x"), pattern=rf"{_F}, line 1, column 'x': missing"),
    Case("renamed-column", drop_column(V, "psi_rad", rename="yaw"),
         pattern=rf"{_F}, line 1, column 'psi_rad': missing"),
    Case("duplicated-column", drop_column(V, "x", twice=True),
         pattern=rf"{_F}, line 1, column 'x': .*more than once"),
    Case("text-in-x", set_cell(V, "x", "abc"), pattern=_cell(_F, "x", "not a finite number")),
    Case("nan-x", set_cell(V, "x", "nan"), pattern=_cell(_F, "x", "not a finite number")),
    Case("inf-y", set_cell(V, "y", "inf"), pattern=_cell(_F, "y", "not a finite number")),
    Case("overflow-y", set_cell(V, "y", "1e400"), pattern=_cell(_F, "y", "not a finite number")),
    Case("x-1e300", set_cell(V, "x", "1e300"), pattern=_cell(_F, "x", "outside the accepted")),
    Case("track-far-away", set_track(V, "x", "90000"),
         pattern=rf"{_M}, column 'track_id': track '\d+' .*outside map"),
    Case("track-far-away-1e5", set_track(V, "y", "-1e5"),
         pattern=rf"{_M}, column 'track_id': track '\d+' .*outside map"),
    Case("empty-x", set_cell(V, "x", ""), pattern=_cell(_F, "x", "empty value")),
    Case("huge-speed", set_cell(V, "vx", "1e4"), pattern=_cell(_F, "vx", "outside")),
    Case("huge-yaw", set_cell(V, "psi_rad", "100"), pattern=_cell(_F, "psi_rad", "outside")),
    Case("negative-length", set_track(V, "length", "-4.5"), pattern=_cell(_F, "length", "> 0")),
    Case("zero-width", set_track(V, "width", "0"), pattern=_cell(_F, "width", "> 0")),
    Case("length-1e6", set_track(V, "length", "1e6"), pattern=_cell(_F, "length", "outside")),
    Case("empty-length", set_cell(V, "length", ""), pattern=_cell(_F, "length", "empty value")),
    Case("type-changes", set_cell(V, "agent_type", "truck"),
         pattern=_cell(_F, "agent_type", "changes agent_type")),
    Case("negative-frame", set_cell(V, "frame_id", "-5"), pattern=_cell(_F, "frame_id", "outside")),
    Case("frame-1e12", set_cell(V, "frame_id", "1e12"), pattern=_cell(_F, "frame_id", "outside")),
    Case("frame-1e20", set_cell(V, "frame_id", "1e20"), pattern=_cell(_F, "frame_id", "too large")),
    Case("frame-text", set_cell(V, "frame_id", "ten"), pattern=_cell(_F, "frame_id", "not a finite")),
    Case("frame-fraction", set_cell(V, "frame_id", "1000.5"),
         pattern=_cell(_F, "frame_id", "not an integer")),
    Case("timestamp-text", set_cell(V, "timestamp_ms", "noon"),
         pattern=_cell(_F, "timestamp_ms", "not a finite")),
    Case("timestamp-negative", set_cell(V, "timestamp_ms", "-100"),
         pattern=_cell(_F, "timestamp_ms", "outside")),
    Case("empty-track-id", set_cell(V, "track_id", ""), pattern=_cell(_F, "track_id", "empty")),
    Case("track-id-control", set_cell(V, "track_id", "4\x07"),
         pattern=_cell(_F, "track_id", "control characters")),
    Case("track-id-long", set_cell(V, "track_id", "9" * 100), pattern=_cell(_F, "track_id", "longer")),
    Case("duplicate-row", duplicate(V), pattern=rf"{_F}, line \d+: duplicate row"),
    Case("gap-in-track", gap(V), pattern=_cell(_F, "frame_id", "has a gap")),
    Case("position-jump", jump(V), pattern=_cell(_F, "x", "moves")),
    Case("extra-field", text_edit(V, lambda t: t.replace("\n", ",7\n", 30).replace(",7\n", "\n", 29)),
         pattern=rf"{_F}, line \d+: malformed CSV row"),
    Case("not-utf8", bytes_edit(V, lambda b: b.replace(b",car,", b",c\xe4r,", 3)),
         pattern=rf"{_F}, line \d+: not UTF-8"),
    Case("empty-file", text_edit(V, lambda t: ""), pattern=rf"{_F}, line 1: file is empty"),
    Case("header-only", text_edit(V, lambda t: t.split("\n")[0] + "\n"),
         pattern=rf"{_F}, line 2: vehicle file has a header but no data rows"),
    Case("vehicle-missing", remove(V), pattern=rf"{_F}: recording '000' has no vehicle_tracks"),
    Case("vehicle-misnamed", rename(V, "vehicles_tracks_000.csv"),
         pattern=rf"{_F}: recording '000' has no vehicle_tracks.*misnamed.*vehicles_tracks_000"),
    Case("vehicle-symlink-loop", symlink_loop(V), pattern=rf"{_F}: .*symlink loop"),
    Case("vehicle-is-dir", make_dir(V), pattern=rf"{_F}: .*is a directory"),
    Case("vehicle-garbage", garbage(V), pattern=rf"{_F}, line 1: (binary|not UTF-8|no CSV)"),
    # Pedestrian file.
    Case("ped-is-vehicle-copy", lambda r: shutil.copyfile(r / V, r / P),
         pattern=rf"{_PF}, line 1, column 'psi_rad': a pedestrian file with vehicle"),
    Case("ped-car-rows", set_cell(P, "agent_type", "car", row=3),
         pattern=_cell(_PF, "agent_type", "in a pedestrian file")),
    Case("ped-nan-vx", set_cell(P, "vx", "NaN"), pattern=_cell(_PF, "vx", "not a finite")),
    Case("ped-missing-column", drop_column(P, "y"), pattern=rf"{_PF}, line 1, column 'y'"),
    Case("ped-duplicate-row", duplicate(P), pattern=rf"{_PF}, line \d+: duplicate row"),
    Case("ped-gap", gap(P), pattern=_cell(_PF, "frame_id", "has a gap")),
    Case("ped-symlink-loop", symlink_loop(P), pattern=rf"{_PF}: .*symlink loop"),
    Case("ped-is-dir", make_dir(P), pattern=rf"{_PF}: .*is a directory"),
    Case("ped-garbage", garbage(P, 1 << 20), pattern=rf"{_PF}, line 1: "),
    # Maps.
    *[Case(f"map-of-{s.split('_', 1)[1]}", foreign_map(s),
           pattern=rf"{_M}, column 'lanelet': map {SCENE} does not match .*another location")
      for s in ("DR_CHN_Roundabout_LN", "DR_USA_Intersection_EP0", "DR_USA_Intersection_MA",
                "DR_USA_Roundabout_EP", "DR_USA_Roundabout_SR")],
    Case("map-shifted-30m", shift_map(30.0),
         pattern=rf"{_M}, column 'lanelet': .*does not match"),
    Case("map-no-lanelets", strip_tag("relation"), pattern=rf"{_M}, column 'lanelet': .*no lanelets"),
    Case("map-broken-xml", text_edit(MAP, lambda t: t[: len(t) // 2]), "error", "root",
         rf"{_M}, line \d+: broken XML"),
    Case("map-empty", text_edit(MAP, lambda t: ""), "error", "root", rf"{_M}, line 1: map file is empty"),
    Case("map-entity-bomb", doctype(BOMB, "&i;"), "error", "root",
         rf"{_M}, line \d+: the map declares an XML entity"),
    Case("map-external-entity", doctype(XXE, "&xxe;"), "error", "root",
         rf"{_M}, line \d+: the map declares an XML entity"),
    Case("map-nan-node", text_edit(MAP, lambda t: t.replace('x="1000.34074"', 'x="nan"', 1)),
         "error", "root", rf"{_M}, line 2, column 'x': .*not finite"),
    Case("map-huge-node", text_edit(MAP, lambda t: t.replace('x="1000.34074"', 'x="1e300"', 1)),
         "error", "root", rf"{_M}, line 2, column 'x': .*outside"),
    Case("map-missing-node", text_edit(MAP, lambda t: t.replace('<node id="1000" ', '<node id="x1000" ', 1)),
         "error", "root", rf"{_M}, line \d+, column 'ref': way \S+ references missing node"),
    Case("map-wrong-root", text_edit(MAP, lambda t: t.replace("osm_xy>", "svg>")), "error", "root",
         rf"{_M}, line 1: root element is <svg>"),
    Case("map-no-ways", strip_tag("way"), "error", "root", rf"{_M}, column 'way': map has no ways"),
    Case("map-missing", remove(MAP), "error", "root", r"maps: no map for scene"),
    Case("map-is-dir", make_dir(MAP), "error", "root", r"maps: no map for scene"),
    # Layout.
    Case("root-empty", only(), "error", "root", r"root: not a data root"),
    Case("no-maps-folder", only("recorded_trackfiles"), "error", "root", r"root: not a data root"),
    Case("scene-dir-symlink-loop", loop_scene_dir, "error", "root", r"root, column 'scenes': data root has no scenes"),
    Case("scene-without-tracks", empty_scene, "error", "root", r"root, column 'scenes': data root has no scenes"),
    # v1.2 layout.
    Case("v12-case-id-1e20", as_v12(case_id("1e20")), "error", "root",
         _cell(rf"{SCENE}_train\.csv", "case_id", "too large")),
    Case("v12-case-id-fraction", as_v12(case_id("1.5")), "error", "root",
         _cell(rf"{SCENE}_train\.csv", "case_id", "not an integer")),
    Case("v12-case-id-negative", as_v12(case_id("-1")), "error", "root",
         _cell(rf"{SCENE}_train\.csv", "case_id", "outside")),
    Case("v12-case-id-text", as_v12(case_id("one")), "error", "root",
         _cell(rf"{SCENE}_train\.csv", "case_id", "not a finite")),
]
