"""The page URL as a shareable link (mixed into :class:`cobev_app.controller.ClientApp`).

The browser's address bar holds ``?view=<text>`` (:func:`cobev_app.state.encode_link`: scenario,
time, mode, communicators and placed agents). viser gives the server no access to the page URL,
so two of its own messages carry it: a ``RunJavascriptMessage`` copies ``location.search`` into
the page's localStorage, which the server reads back with ``client.local_storage``; after each
change another one rewrites the address bar with ``history.replaceState`` (no reload). Opening
a link restores the view; a link that no longer matches the data gives a notification.

A link is input from anyone: :func:`decode_link` is its one validated decoding (a stated size
bound, ``MAX_LINK_CHARS``; types, finite integers, ranges, known names, unique ids) and
:meth:`LinkMixin.apply_link` checks it against the opened scenario before anything changes
(communicators, placed ids, poses within ``PLACE_RANGE_M`` of the ego: :func:`check_pose`, the
same check a typed or dragged pose gets). What is refused is named in a notification; the
scenario then opens without the link's changes.
"""

from __future__ import annotations

import json
import logging
import math
from urllib.parse import parse_qs

import numpy as np
from viser import _messages

from cobev.data.names import id_problem
from cobev_app.state import LINK_VERSION, EditState, LinkState, Placed, encode_link

log = logging.getLogger("cobev.app")

#: localStorage key (viser namespaces it) the page's query string is copied to.
URL_KEY = "cobev-url"
#: Query parameter holding the state.
PARAM = "view"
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


class LinkMixin:
    """Needs ``client``, ``session``, ``catalog``, ``notify``, ``on_load``, ``redraw``,
    ``_refresh_panels`` and ``lock``."""

    def _run_js(self, source: str) -> None:
        self.client._websock_connection.queue_message(_messages.RunJavascriptMessage(source))

    def read_link(self, timeout_s: float = 5.0) -> LinkState | None:
        """The state in the page's URL (None when it has none or cannot be read)."""
        key = json.dumps("viser-user:" + URL_KEY)
        # The page got in (its token cookie is set), so the token leaves the address bar: a
        # copied address never carries the key.
        self._run_js(f"localStorage.setItem({key}, window.location.search);" + _DROP_TOKEN_JS)
        try:
            query = self.client.local_storage.get_item(URL_KEY, timeout=timeout_s) or ""
        except (RuntimeError, TimeoutError) as exc:
            log.debug("page URL not readable: %s", exc)
            return None
        try:
            values = parse_qs(str(query).lstrip("?")).get(PARAM)
            if not values:
                return None
            return decode_link(values[0])
        except ValueError as exc:
            log.info("link refused: %s", exc)
            self.notify("Link not restored", str(exc), color="red")
            return None
        except Exception as exc:  # noqa: BLE001 - a link must never stop the page opening
            log.warning("link refused: %r", exc, exc_info=True)
            self.notify("Link not restored", f"link: not readable ({type(exc).__name__})",
                        color="red")
            return None

    def link_state(self) -> LinkState:
        s = self.session
        sc, st = s.scenario0, s.state
        ids = s.base.track_ids
        return LinkState(
            sc.scene, sc.recording, int(sc.frame0), sc.ego_id, int(s.t), st.mode,
            st.selection, st.extraction, tuple(str(ids[a]) for a in st.comm), st.placed,
        )

    def link_url_query(self) -> str:
        return f"?{PARAM}={encode_link(self.link_state())}"

    def sync_url(self) -> None:
        """Write the current state into the address bar (no reload, no history entry); viser's
        own query parameters are kept, the access token never (the cookie carries it: the
        address is the link a user shares). A view whose link would be over
        ``MAX_LINK_CHARS`` leaves no ``view`` there, and the user is told once."""
        if self.session.entry is None or getattr(self, "closed", False):
            return
        try:
            text = encode_link(self.link_state())
            too_long = len(text) > MAX_LINK_CHARS
            if too_long and not self._link_too_long:
                self.notify(
                    "View too large for a link",
                    f"its link would be {len(text)} characters, over the {MAX_LINK_CHARS} this "
                    "dashboard accepts: the address bar holds no view now (download the "
                    "scenario as a .zip to share it)", color="yellow")
            self._link_too_long = too_long
            if too_long:
                change = f"q.delete({json.dumps(PARAM)});"
            else:
                change = f"q.set({json.dumps(PARAM)}, {json.dumps(text)});"
            self._run_js(
                "const q = new URLSearchParams(window.location.search);"
                f"{change}q.delete('token');"
                "window.history.replaceState(null, '', '?' + q.toString());"
            )
        except Exception as exc:  # noqa: BLE001 - a link that cannot be written is not fatal
            log.debug("URL not updated: %s", exc)

    def restore_link(self, link: LinkState, final: bool) -> bool:
        """Open the scenario ``link`` names and apply its state; False while the index does not
        hold it yet (``final``: the index is complete, so a missing scenario is an error)."""
        entry = next(
            (
                e
                for e in self.catalog.snapshot()
                if (e.scene, e.recording, e.frame0, e.ego_id)
                == (link.scene, link.recording, link.frame0, link.ego_id)
                and e.augmented == any(p.origin == "adversarial" for p in link.placed)
            ),
            None,
        ) or next(
            (
                e
                for e in self.catalog.snapshot()
                if (e.scene, e.recording, e.frame0, e.ego_id)
                == (link.scene, link.recording, link.frame0, link.ego_id)
            ),
            None,
        )
        if entry is None:
            if final:
                self.notify(
                    "Link not restored",
                    f"scenario {link.scene}/{link.recording} frame {link.frame0} ego "
                    f"{link.ego_id} is not in this dashboard's data",
                    color="red",
                )
                return True
            return False
        self.on_load(entry)
        if self.session.entry != entry:  # the load failed (on_load said so)
            return True
        try:
            self.apply_link(link)
        except ValueError as exc:  # refused before anything changed
            log.info("link refused: %s", exc)
            self.notify("Link not restored",
                        f"{exc}; the scenario opened without the link's changes", color="red")
        except Exception as exc:  # noqa: BLE001 - the page goes on with the plain scenario
            log.warning("link not applied: %r", exc, exc_info=True)
            self.notify("Link not restored", f"link: not applicable ({exc})", color="red")
        return True

    def apply_link(self, link: LinkState) -> None:
        """Apply a link's time, modes, communicators and placed agents to the open scenario.

        Raises:
            ValueError: naming what the scenario refuses (an unknown communicator, one that
                cannot communicate, the ego, a placed id the recording already has, a placed
                agent out of reach or that cannot be added); nothing has changed then.
        """
        with self.lock:
            s = self.session
            ids = [str(v) for v in s.base.track_ids]
            ego_id = str(s.scenario0.ego_id)
            if ego_id in link.comm_ids:
                raise ValueError(f"link: the ego {ego_id} cannot be its own communicator")
            missing = [c for c in link.comm_ids if c not in ids]
            if missing:
                raise ValueError(f"link: communicator(s) {', '.join(missing)} not in the scenario")
            comm = tuple(sorted(ids.index(c) for c in link.comm_ids))
            bad = [a for a in comm if a not in s.comm_choices]
            if bad:
                raise ValueError(f"link: vehicle(s) {', '.join(ids[a] for a in bad)} cannot "
                                 "communicate in this scenario")
            check_names(link)
            check_placed(s, link.placed)
            state = EditState(comm, link.mode, link.selection, link.extraction, link.placed)
            s.restore(state, link.t)
            for i in list(self._gizmos):
                self._drop_gizmo(i)
            self.redraw("result")
            self.redraw("frame")
            self._refresh_panels("all")
        self.sync_url()

    def opening(self):
        """The scenario to open on (chosen by outcome, see ``cobev_app.story.choose_opening``)."""
        from cobev_app.story import choose_opening

        return choose_opening(self.catalog, self.session.base_settings)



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


_DROP_TOKEN_JS = (
    "{const q = new URLSearchParams(window.location.search);"
    "if (q.has('token')) {q.delete('token'); const s = q.toString();"
    "window.history.replaceState(null, '', s ? '?' + s : window.location.pathname);}}"
)


def decode_link(text: str) -> LinkState:
    """The one validated decoding of a ``view`` value (:func:`cobev_app.state.encode_link`'s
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
    from cobev_app.session import MAX_COMM_CHOICES, T_MAX, T_MIN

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
        raise ValueError("link: a communicator is named twice")
    if ego_id in c:
        raise ValueError(f"link: the ego {ego_id} cannot be its own communicator")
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
