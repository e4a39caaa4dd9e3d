"""The page URL as a shareable link (mixed into :class:`cobev_app.controller.ClientApp`).

The browser's address bar holds ``?view=<text>`` (:func:`cobev_app.state.encode_link`: scenario,
time, mode, communicators and placed agents). viser gives the server no access to the page URL,
so two of its own messages carry it: a ``RunJavascriptMessage`` copies ``location.search`` into
the page's localStorage, which the server reads back with ``client.local_storage``; after each
change another one rewrites the address bar with ``history.replaceState`` (no reload). Opening
a link restores the view; a link that no longer matches the data gives a notification.
"""

from __future__ import annotations

import json
import logging
from urllib.parse import parse_qs

from viser import _messages

from cobev_app.state import EditState, LinkState, decode_link, encode_link

log = logging.getLogger("cobev.app")

#: localStorage key (viser namespaces it) the page's query string is copied to.
URL_KEY = "cobev-url"
#: Query parameter holding the state.
PARAM = "view"


class LinkMixin:
    """Needs ``client``, ``session``, ``catalog``, ``notify``, ``on_load``, ``redraw``,
    ``_refresh_panels`` and ``lock``."""

    def _run_js(self, source: str) -> None:
        self.client._websock_connection.queue_message(_messages.RunJavascriptMessage(source))

    def read_link(self, timeout_s: float = 5.0) -> LinkState | None:
        """The state in the page's URL (None when it has none or cannot be read)."""
        key = json.dumps("viser-user:" + URL_KEY)
        self._run_js(f"localStorage.setItem({key}, window.location.search);")
        try:
            query = self.client.local_storage.get_item(URL_KEY, timeout=timeout_s) or ""
        except (RuntimeError, TimeoutError) as exc:
            log.debug("page URL not readable: %s", exc)
            return None
        values = parse_qs(query.lstrip("?")).get(PARAM)
        if not values:
            return None
        try:
            return decode_link(values[0])
        except ValueError as exc:
            self.notify("Link not restored", str(exc), color="red")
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
        """Write the current state into the address bar (no reload, no history entry); the
        page's other query parameters (the access token, viser's own) are kept."""
        if self.session.entry is None or getattr(self, "closed", False):
            return
        try:
            value = json.dumps(encode_link(self.link_state()))
            self._run_js(
                "const q = new URLSearchParams(window.location.search);"
                f"q.set({json.dumps(PARAM)}, {value});"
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
        self.apply_link(link)
        return True

    def apply_link(self, link: LinkState) -> None:
        """Apply a link's time, modes, communicators and placed agents to the open scenario."""
        with self.lock:
            s = self.session
            ids = [str(v) for v in s.base.track_ids]
            missing = [c for c in link.comm_ids if c not in ids]
            if missing:
                raise ValueError(f"link: communicator(s) {', '.join(missing)} not in the scenario")
            comm = tuple(sorted(ids.index(c) for c in link.comm_ids))
            bad = [a for a in comm if a not in s.comm_choices]
            if bad:
                raise ValueError(f"link: vehicle(s) {', '.join(ids[a] for a in bad)} cannot "
                                 "communicate in this scenario")
            check_names(link)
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
