"""The page's address bar as a shareable link: one :class:`AddressBar` per client.

The browser's address bar holds ``?view=<text>`` (:func:`cobev_app.model.link.encode_link`:
scenario, time, mode, communicators and placed agents) and, beside it, how the client looks at
it (:class:`ViewExtras`): ``cmp=<mode>`` while the compare view is on (its second mode), and the
scenario list's filters, ``pl=<class>`` (the playlist's outcome class), ``dce=<m>``,
``ttc=<s>``, ``scene=<name>`` and ``kind=<kind>`` when they are not "any" / "all". viser gives the server no access to the
page URL, so two of its own messages carry it: a ``RunJavascriptMessage`` copies
``location.search`` into the page's localStorage, which the server reads back with
``client.local_storage``; after each change another one rewrites the address bar with
``history.replaceState`` (no reload). What a link holds is decoded and checked in
:mod:`cobev_app.model.link` (a refusal is named in a "Link not restored" notification); opening
it is ``ClientApp.restore_link``. The access token leaves the address bar as soon as the page
connects, so a shared view never shares the key.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from urllib.parse import parse_qs

from viser import _messages

from cobev.pipeline import MODES
from cobev_app.model import link as links
from cobev_app.model.link import (
    MAX_NAME_CHARS,
    LinkState,
    decode_link,
    encode_link,
    link_state,
)
from cobev_app.model.playlist import ALL, CLASSES, DCE_LIMITS_M, TTC_LIMITS_S, ListFilter

log = logging.getLogger("cobev.app")

#: localStorage key (viser namespaces it) the page's query string is copied to.
URL_KEY = "cobev-url"
#: Query parameter holding the state.
PARAM = "view"

_DROP_TOKEN_JS = (
    "{const q = new URLSearchParams(window.location.search);"
    "if (q.has('token')) {q.delete('token'); const s = q.toString();"
    "window.history.replaceState(null, '', s ? '?' + s : window.location.pathname);}}"
)


#: The list's scene and kind filters offered besides a scene's name.
KINDS = ("all", "original", "augmented")


@dataclass(frozen=True)
class ViewExtras:
    """How a client looks at the open scenario, beside what ``view`` restores.

    Attributes:
        compare: the compare view's second mode while it is on, None when off.
        outcome, dce_max_m, ttc_max_s: the scenario list's playlist class and measure limits
            (``cobev_app.model.playlist.ListFilter``).
        scene, kind: the list's scene and kind filters ("all": any).
    """

    compare: str | None = None
    outcome: str = ALL
    dce_max_m: float | None = None
    ttc_max_s: float | None = None
    scene: str = "all"
    kind: str = "all"

    def list_filter(self) -> ListFilter:
        return ListFilter(dce_max_m=self.dce_max_m, ttc_max_s=self.ttc_max_s,
                          outcome=self.outcome)


def extras_query(x: ViewExtras) -> dict[str, str | None]:
    """The query parameters of ``x`` (None: the parameter is left out: off, or "any")."""
    return {
        "cmp": x.compare,
        "pl": None if x.outcome == ALL else x.outcome,
        "dce": None if x.dce_max_m is None else f"{x.dce_max_m:g}",
        "ttc": None if x.ttc_max_s is None else f"{x.ttc_max_s:g}",
        "scene": None if x.scene == "all" else x.scene,
        "kind": None if x.kind == "all" else x.kind,
    }


def _limit(name: str, text: str, allowed: tuple[float, ...]) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if v not in allowed:  # NaN is in no tuple
        shown = ", ".join(f"{a:g}" for a in allowed)
        raise ValueError(f"link: {name} {text[:40]!r} is not one of {shown}")
    return v


def decode_extras(params: dict[str, list[str]]) -> ViewExtras:
    """The :class:`ViewExtras` of a page's query parameters (``parse_qs``), each checked:
    a known mode, class, limit or kind, a scene name of at most ``MAX_NAME_CHARS`` characters
    (which scenes the dashboard has is checked when it is applied).

    Raises:
        ValueError: naming the refused parameter.
    """
    def one(key: str) -> str | None:
        values = params.get(key)
        if not values:
            return None
        if len(values) > 1:
            raise ValueError(f"link: {key} given {len(values)} times")
        return values[0]

    cmp, pl, dce, ttc, scene, kind = (one(k) for k in ("cmp", "pl", "dce", "ttc", "scene",
                                                        "kind"))
    if cmp is not None and cmp not in MODES:
        raise ValueError(f"link: cmp {cmp[:40]!r} is not a mode; modes: {', '.join(MODES)}")
    if pl is not None and pl not in (ALL, *CLASSES):
        raise ValueError(f"link: pl {pl[:40]!r} is not a playlist class; classes: "
                         f"{', '.join((ALL, *CLASSES))}")
    if kind is not None and kind not in KINDS:
        raise ValueError(f"link: kind {kind[:40]!r} is not one of {', '.join(KINDS)}")
    if scene is not None and (len(scene) > MAX_NAME_CHARS or not scene.isprintable()):
        raise ValueError(f"link: scene is not a scene name ({len(scene)} characters)")
    return ViewExtras(
        compare=cmp,
        outcome=pl or ALL,
        dce_max_m=None if dce is None else _limit("dce", dce, DCE_LIMITS_M),
        ttc_max_s=None if ttc is None else _limit("ttc", ttc, TTC_LIMITS_S),
        scene=scene or "all",
        kind=kind or "all",
    )


def view_extras(app) -> ViewExtras:
    """What client ``app`` (a ``ClientApp``) shows beside the session: its compare view and
    its scenario list's filters."""
    layers = app.layers
    compare = app.compare_with if layers is not None and layers.visible["compare"] else None
    tab = app.panels.scenarios if app.panels is not None else None
    if tab is None:
        return ViewExtras(compare=compare)
    f = tab.filter
    return ViewExtras(compare, f.outcome, f.dce_max_m, f.ttc_max_s, str(tab.scene.value),
                      str(tab.kind.value))


def restore_extras(app, x: ViewExtras | None) -> None:
    """Apply a link's :class:`ViewExtras` to client ``app``: the compare view and the list's
    filters (a scene this dashboard does not have leaves the scene filter as it is)."""
    if x is None:
        return
    if x.compare is not None:
        app.on_compare(True, x.compare)
    if app.panels is not None:
        app.panels.scenarios.apply_filter(x.list_filter(), x.scene, x.kind)


class AddressBar:
    """Reads the link a client's page opened with and keeps its address bar on the session.

    Args:
        client: the viser client (its websocket and localStorage).
        session: the client's ``cobev_app.model.session.Session``.
        notify: ``notify(title, body, color=...)``, a notification to this client.
        extras: ``extras()``, the client's :class:`ViewExtras` now (None: none kept).

    Attributes:
        closed: the client left (set by :meth:`close`): nothing is written any more.
        too_long: the last view's link was over ``MAX_LINK_CHARS`` (told once until it fits).
        restored: the :class:`ViewExtras` of the link the page opened with (None: none, or
            refused).
    """

    def __init__(self, client, session, notify: Callable[..., None],
                 extras: Callable[[], ViewExtras] | None = None) -> None:
        self.client = client
        self.session = session
        self.notify = notify
        self.extras = extras
        self.closed = False
        self.too_long = False
        self.restored: ViewExtras | None = None

    def run_js(self, source: str) -> None:
        self.client._websock_connection.queue_message(_messages.RunJavascriptMessage(source))

    def read_link(self, timeout_s: float = 5.0) -> LinkState | None:
        """The state in the page's URL (None when it has none or cannot be read)."""
        key = json.dumps("viser-user:" + URL_KEY)
        # The page got in (its token cookie is set), so the token leaves the address bar: a
        # copied address never carries the key.
        self.run_js(f"localStorage.setItem({key}, window.location.search);" + _DROP_TOKEN_JS)
        try:
            query = self.client.local_storage.get_item(URL_KEY, timeout=timeout_s) or ""
        except (RuntimeError, TimeoutError) as exc:
            log.debug("page URL not readable: %s", exc)
            return None
        try:
            params = parse_qs(str(query).lstrip("?"))
            values = params.get(PARAM)
            if not values:
                return None
            link = decode_link(values[0])
        except ValueError as exc:
            log.info("link refused: %s", exc)
            self.notify("Link not restored", str(exc), color="red")
            return None
        except Exception as exc:  # noqa: BLE001 - a link must never stop the page opening
            log.warning("link refused: %r", exc, exc_info=True)
            self.notify("Link not restored", f"link: not readable ({type(exc).__name__})",
                        color="red")
            return None
        try:
            self.restored = decode_extras(params)
        except ValueError as exc:  # the scenario opens; the view as it was
            log.info("link's view refused: %s", exc)
            self.notify("Link's view not restored", str(exc), color="red")
        return link

    def link_state(self) -> LinkState:
        return link_state(self.session)

    def link_url_query(self) -> str:
        return f"?{PARAM}={encode_link(self.link_state())}"

    def sync_url(self) -> None:
        """Write the current state into the address bar (no reload, no history entry); viser's
        own query parameters are kept, the access token never (the cookie carries it: the
        address is the link a user shares). A view whose link would be over
        ``MAX_LINK_CHARS`` leaves no ``view`` there, and the user is told once."""
        if self.session.entry is None or self.closed:
            return
        try:
            text = encode_link(self.link_state())
            bound = links.MAX_LINK_CHARS  # read here: the one bound, in cobev_app.model.link
            too_long = len(text) > bound
            if too_long and not self.too_long:
                self.notify(
                    "View too large for a link",
                    f"its link would be {len(text)} characters, over the {bound} this "
                    "dashboard accepts: the address bar holds no view now (download the "
                    "scenario as a .zip to share it)", color="yellow")
            self.too_long = too_long
            if too_long:
                change = f"q.delete({json.dumps(PARAM)});"
            else:
                change = f"q.set({json.dumps(PARAM)}, {json.dumps(text)});"
            extra = extras_query(self.extras() if self.extras is not None else ViewExtras())
            for key, value in extra.items():
                change += (f"q.delete({json.dumps(key)});" if value is None or too_long
                           else f"q.set({json.dumps(key)}, {json.dumps(value)});")
            self.run_js(
                "const q = new URLSearchParams(window.location.search);"
                f"{change}q.delete('token');"
                "window.history.replaceState(null, '', '?' + q.toString());"
            )
        except Exception as exc:  # noqa: BLE001 - a link that cannot be written is not fatal
            log.debug("URL not updated: %s", exc)

    def close(self) -> None:
        self.closed = True
