"""The page's address bar as a shareable link: one :class:`AddressBar` per client.

The browser's address bar holds ``?view=<text>`` (:func:`cobev_app.model.link.encode_link`:
scenario, time, mode, communicators and placed agents). viser gives the server no access to the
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
from collections.abc import Callable
from urllib.parse import parse_qs

from viser import _messages

from cobev_app.model import link as links
from cobev_app.model.link import LinkState, decode_link, encode_link, link_state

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


class AddressBar:
    """Reads the link a client's page opened with and keeps its address bar on the session.

    Args:
        client: the viser client (its websocket and localStorage).
        session: the client's ``cobev_app.model.session.Session``.
        notify: ``notify(title, body, color=...)``, a notification to this client.

    Attributes:
        closed: the client left (set by :meth:`close`): nothing is written any more.
        too_long: the last view's link was over ``MAX_LINK_CHARS`` (told once until it fits).
    """

    def __init__(self, client, session, notify: Callable[..., None]) -> None:
        self.client = client
        self.session = session
        self.notify = notify
        self.closed = False
        self.too_long = False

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
            self.run_js(
                "const q = new URLSearchParams(window.location.search);"
                f"{change}q.delete('token');"
                "window.history.replaceState(null, '', '?' + q.toString());"
            )
        except Exception as exc:  # noqa: BLE001 - a link that cannot be written is not fatal
            log.debug("URL not updated: %s", exc)

    def close(self) -> None:
        self.closed = True
