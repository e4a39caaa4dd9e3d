"""The shareable link's state and its one validated decoding (pure: no viser).

The browser's address bar holds ``?view=<text>`` (:func:`encode_link`: scenario, time, mode,
communicators and placed agents); ``cobev_app.address.AddressBar`` reads and writes it through
viser's messages. A link is input from anyone: :func:`decode_link` is its one validated decoding
(a stated size bound, ``MAX_LINK_CHARS``; types, finite integers, ranges, known names, unique
ids) and :func:`check_link` checks it against the opened scenario before anything changes
(communicators, placed ids, poses within ``PLACE_RANGE_M`` of the ego: :func:`check_pose`, the
same check a typed or dragged pose gets). What is refused is named in the ValueError; the
dashboard shows it in a notification and the scenario opens without the link's changes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from cobev.data.names import id_problem
from cobev_app.model.state import MAX_COMM_CHOICES, T_MAX, T_MIN, EditState, Placed

#: The longest ``view`` value (characters) a link may carry: the dashboard writes none longer
#: into the address bar and refuses a longer one with a notification that states this bound.
#: (The page request itself may be up to ``cobev_app.server.REQUEST_LINE_BYTES`` long, so an
#: over-long link still gets the page and that notification, not an empty response.)
MAX_LINK_CHARS = 16384
#: Bounds of a decoded link: its JSON (after zlib), names, placed agents and their tracks.
MAX_LINK_JSON_BYTES = 1 << 20
MAX_NAME_CHARS = 256
MAX_PLACED = 64
MAX_PLACED_FRAMES = 2000
#: Frame numbers and coordinates a link may name (cm and mrad are ints below this).
MAX_FRAME = 10**9
MAX_LINK_INT = 10**10
#: A placed agent's size, metres, each side.
SIZE_RANGE_M = (0.1, 30.0)
#: How far from the ego (at frame0, metres) a placed agent may stand, and its largest |yaw|
#: typed in degrees: beyond them a typed or linked pose is refused (a number box that drops
#: the 'e' of 1e308 sends 1308, which lands hundreds of metres away).
PLACE_RANGE_M = 150.0
MAX_YAW_DEG = 360.0

#: Version tag of the shared-link format (``?view=...``).
LINK_VERSION = 1


@dataclass(frozen=True)
class LinkState:
    """What a shared link restores: the scenario, the time, the mode, the communicators and
    the placed agents.

    Attributes:
        scene, recording, frame0, ego_id: the scenario's identity (as in the index).
        t: time offset from frame0.
        mode, selection, extraction: as in ``EditState``.
        comm_ids: track ids of the communicators switched on.
        placed: (kind, track_id, origin, frames (F,), poses (F, 3), size) per placed agent.
    """

    scene: str
    recording: str
    frame0: int
    ego_id: str
    t: int
    mode: str
    selection: str
    extraction: str
    comm_ids: tuple[str, ...]
    placed: tuple[Placed, ...] = ()


def encode_link(link: LinkState) -> str:
    """``LinkState`` -> URL-safe text (JSON, zlib, base64url; poses rounded to 1 cm / 1 mrad)."""
    import base64
    import zlib

    doc = {
        "v": LINK_VERSION,
        "sc": [link.scene, link.recording, int(link.frame0), link.ego_id],
        "t": int(link.t),
        "m": [link.mode, link.selection, link.extraction],
        "c": list(link.comm_ids),
        "p": [
            [
                p.kind,
                p.track_id,
                p.origin,
                int(p.frames[0]),
                [round(float(v), 3) for v in p.size],
                np.round(np.asarray(p.poses) * [100, 100, 1000]).astype(int).ravel().tolist(),
            ]
            for p in link.placed
        ],
    }
    raw = zlib.compress(json.dumps(doc, separators=(",", ":")).encode(), 9)
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def link_state(session) -> LinkState:
    """What a link to the session's open scenario, as it is now, restores."""
    sc, st = session.scenario0, session.state
    ids = session.base.track_ids
    return LinkState(
        sc.scene, sc.recording, int(sc.frame0), sc.ego_id, int(session.t), st.mode,
        st.selection, st.extraction, tuple(str(ids[a]) for a in st.comm), st.placed,
    )


def find_entry(catalog, link: LinkState):
    """The catalog row ``link`` names (an augmented twin's row when its placed agents came from
    the generator), or None while the index does not hold it."""
    rows = catalog.snapshot()
    same = [e for e in rows if (e.scene, e.recording, e.frame0, e.ego_id)
            == (link.scene, link.recording, link.frame0, link.ego_id)]
    twin = any(p.origin == "adversarial" for p in link.placed)
    return next((e for e in same if e.augmented == twin), None) or next(iter(same), None)


def check_link(session, link: LinkState) -> EditState:
    """The edit state ``link`` gives the session's open scenario (its time is ``link.t``).

    Raises:
        ValueError: naming what the scenario refuses (an unknown communicator, one that cannot
            communicate, the ego, a placed id the recording already has, a placed agent out of
            reach or that cannot be added); nothing has changed then.
    """
    ids = [str(v) for v in session.base.track_ids]
    ego_id = str(session.scenario0.ego_id)
    if ego_id in link.comm_ids:
        raise ValueError(f"link: the ego {ego_id} cannot be its own supporter")
    missing = [c for c in link.comm_ids if c not in ids]
    if missing:
        raise ValueError(f"link: supporter(s) {', '.join(missing)} not in the scenario")
    comm = tuple(sorted(ids.index(c) for c in link.comm_ids))
    bad = [a for a in comm if a not in session.comm_choices]
    if bad:
        raise ValueError(f"link: vehicle(s) {', '.join(ids[a] for a in bad)} cannot "
                         "be a supporter in this scenario")
    check_names(link)
    check_placed(session, link.placed)
    return EditState(comm, link.mode, link.selection, link.extraction, link.placed)


def check_names(link: LinkState) -> None:
    """ValueError naming the field when a link's mode, rule or strategy is unknown."""
    from cobev.pipeline import MODES
    from cobev.planning import EXTRACTION_STRATEGIES, SELECTION_RULES

    if link.mode not in MODES:
        raise ValueError(f"link: unknown mode {link.mode!r}; modes: {', '.join(MODES)}")
    for field, name, registry in (
        ("selection", link.selection, SELECTION_RULES),
        ("extraction", link.extraction, EXTRACTION_STRATEGIES),
    ):
        if name not in registry:
            raise ValueError(f"link: unknown {field} {name!r}; known: {', '.join(registry)}")


def decode_link(text: str) -> LinkState:
    """The one validated decoding of a ``view`` value (:func:`encode_link`'s
    inverse): at most ``MAX_LINK_CHARS`` characters, ``MAX_LINK_JSON_BYTES`` once inflated;
    every field of the right type, integers where the format has them (so no NaN, no
    Infinity), within range (time, frames, sizes), names known (mode, rule, strategy, kinds,
    origins), ids unique, the ego not its own communicator nor a placed agent.

    Raises:
        ValueError: naming the refused field (never another exception).
    """
    import base64
    import binascii
    import zlib

    if not isinstance(text, str):
        raise ValueError("link: 'view' is not text")
    if len(text) > MAX_LINK_CHARS:
        raise ValueError(f"link: {len(text)} characters, over the {MAX_LINK_CHARS} this "
                         "dashboard accepts")
    try:
        raw = base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))
        inflate = zlib.decompressobj()
        body = inflate.decompress(raw, MAX_LINK_JSON_BYTES)
        if inflate.unconsumed_tail:
            raise ValueError(f"inflates past {MAX_LINK_JSON_BYTES} bytes")
        doc = json.loads(body)
    except (binascii.Error, zlib.error, ValueError, RecursionError) as exc:
        raise ValueError(f"link: 'view' is not a dashboard link ({exc})") from None
    if not isinstance(doc, dict) or not _is_int(doc.get("v")) or doc.get("v") != LINK_VERSION:
        got = doc.get("v") if isinstance(doc, dict) else type(doc).__name__
        raise ValueError(f"link: unsupported version {str(got)[:40]!r}")
    try:
        return _link_from_doc(doc)
    except ValueError:
        raise
    except Exception as exc:  # noqa: BLE001 - one refusal for anything else malformed
        raise ValueError(f"link: malformed ({type(exc).__name__})") from None


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _name(v, what: str) -> str:
    if not isinstance(v, str) or not 0 < len(v) <= MAX_NAME_CHARS:
        raise ValueError(f"link: {what} is not a name of at most {MAX_NAME_CHARS} characters")
    return v


def _link_from_doc(doc: dict) -> LinkState:
    def field(name, check, what):
        if name not in doc or not check(doc[name]):
            raise ValueError(f"link: field {name!r} is missing or malformed ({what})")
        return doc[name]

    sc = field("sc", lambda v: isinstance(v, list) and len(v) == 4,
               "[scene, recording, frame0, ego]")
    scene, recording = _name(sc[0], "the scene"), _name(sc[1], "the recording")
    ego_id = _name(sc[3], "the ego")
    if not _is_int(sc[2]) or not 0 <= sc[2] <= MAX_FRAME:
        raise ValueError(f"link: frame0 {str(sc[2])[:40]} is not a frame number "
                         f"(an integer in 0..{MAX_FRAME})")
    frame0 = int(sc[2])
    t = field("t", _is_int, "an integer")
    if not T_MIN <= t <= T_MAX:
        raise ValueError(f"link: time {t} is outside {T_MIN}..{T_MAX}")
    m = field("m", lambda v: isinstance(v, list) and len(v) == 3
              and all(isinstance(x, str) and len(x) <= MAX_NAME_CHARS for x in v),
              "[mode, rule, strategy]")
    c = field("c", lambda v: isinstance(v, list) and len(v) <= MAX_COMM_CHOICES
              and all(isinstance(x, str) and 0 < len(x) <= MAX_NAME_CHARS for x in v),
              f"at most {MAX_COMM_CHOICES} track ids")
    if len(set(c)) != len(c):
        raise ValueError("link: a supporter is named twice")
    if ego_id in c:
        raise ValueError(f"link: the ego {ego_id} cannot be its own supporter")
    rows = field("p", lambda v: isinstance(v, list) and len(v) <= MAX_PLACED,
                 f"at most {MAX_PLACED} placed agents")
    placed = tuple(_placed_from_row(i, row) for i, row in enumerate(rows))
    names = [p.track_id for p in placed]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"link: placed id(s) {', '.join(dup)} named twice")
    if ego_id in names:
        raise ValueError(f"link: a placed agent cannot take the ego's id {ego_id}")
    link = LinkState(scene, recording, frame0, ego_id, int(t), m[0], m[1], m[2], tuple(c),
                     placed)
    check_names(link)
    return link


def _placed_from_row(i: int, row) -> Placed:
    where = f"placed agent {i} ('p'[{i}])"
    if not isinstance(row, list) or len(row) != 6:
        raise ValueError(f"link: {where} is malformed")
    kind, tid, origin, f0, size, flat = row
    if kind not in ("occluder", "pedestrian"):
        raise ValueError(f"link: {where}: unknown kind {str(kind)[:40]!r}")
    if id_problem(tid) is not None:  # the one id rule (cobev.data.names), as Recording's
        raise ValueError(f"link: {where}: id {str(tid)[:40]!r} {id_problem(tid)}")
    if origin not in ("manual", "adversarial"):
        raise ValueError(f"link: {where}: unknown origin {str(origin)[:40]!r}")
    if not _is_int(f0) or not 0 <= f0 <= MAX_FRAME:
        raise ValueError(f"link: {where}: first frame {str(f0)[:40]} is not a frame number")
    lo, hi = SIZE_RANGE_M
    if (not isinstance(size, list) or len(size) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) and lo <= v <= hi for v in size)):
        raise ValueError(f"link: {where}: size {str(size)[:60]} is not two lengths in "
                         f"{lo}..{hi} m")
    if (not isinstance(flat, list) or not 0 < len(flat) <= 3 * MAX_PLACED_FRAMES
            or len(flat) % 3 or not all(_is_int(v) and abs(v) <= MAX_LINK_INT for v in flat)):
        raise ValueError(f"link: {where}: poses are not whole cm / mrad triples (at most "
                         f"{MAX_PLACED_FRAMES} frames)")
    poses = np.asarray(flat, dtype=np.float64).reshape(-1, 3) / [100.0, 100.0, 1000.0]
    frames = np.arange(int(f0), int(f0) + len(poses), dtype=np.int64)
    return Placed(kind, tid, frames, poses, (float(size[0]), float(size[1])), origin)


def check_placed(session, placed) -> None:
    """ValueError naming the placed agent a scenario refuses: an id its recording already has,
    a pose at frame0 farther than ``PLACE_RANGE_M`` from the ego, or one the augmentation
    cannot add (tried on a copy: nothing changes)."""
    from cobev.scenarios.augment import apply_augmentation

    sc = session.scenario0
    have = {str(v) for v in session.base.track_ids}
    rec = session.base
    for p in placed:
        if p.track_id in have:
            raise ValueError(f"link: placed id {p.track_id} is already a track of the recording")
        pose = p.pose_at(int(sc.frame0))
        check_pose(session, float(pose[0]), float(pose[1]), float(pose[2]),
                   what=f"link: placed agent {p.track_id}")
        try:
            rec = apply_augmentation(rec, p.augmentation(sc.ego_id, sc.frame0))
        except Exception as exc:  # noqa: BLE001 - refused, named
            raise ValueError(f"link: placed agent {p.track_id} cannot be added ({exc})") from None


def check_pose(session, x, y, yaw, what: str = "pose") -> tuple[float, float, float]:
    """(x, y, yaw) as floats when they are finite numbers, (x, y) within ``PLACE_RANGE_M`` of
    the ego at frame0 and |yaw| at most ``MAX_YAW_DEG`` degrees (radians here); else a
    ValueError naming the refused value (so no NaN, inf or 1308 enters the session)."""
    vals = []
    for name, v in (("x", x), ("y", y), ("yaw", yaw)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"{what}: {name} {str(v)[:40]!r} is not a number")
        if not math.isfinite(float(v)):
            raise ValueError(f"{what}: {name} {float(v)} is not a finite number")
        vals.append(float(v))
    x, y, yaw = vals
    if abs(yaw) > np.deg2rad(MAX_YAW_DEG):
        raise ValueError(f"{what}: yaw {np.rad2deg(yaw):g} deg is outside "
                         f"-{MAX_YAW_DEG:g}..{MAX_YAW_DEG:g}")
    sc = session.scenario0
    ego = session.base.state_at(sc.ego, sc.frame0)
    if ego is not None:
        d = float(np.hypot(x - ego[0], y - ego[1]))
        if d > PLACE_RANGE_M:
            raise ValueError(f"{what}: ({x:g}, {y:g}) is {d:.4g} m from the ego; added agents "
                             f"stay within {PLACE_RANGE_M:g} m of it")
    return x, y, yaw
