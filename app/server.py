"""Entry point of the dashboard: ``serve(data_roots, host, port)``.

Every browser that connects gets its own :class:`~cobev_app.controller.ClientApp` (own session, own
scene nodes, own GUI) built in ``on_client_connect``; the data catalog is shared and read-only.

The door (:class:`Door`): viser 1.1.1 serves its websocket with no ``origins=`` check, so any web
page the user visits could open it. Every dashboard server therefore wraps viser's
``process_request`` at the one seam it has (the ``websockets.asyncio.server.serve`` call, wrapped
only while our server starts): a websocket handshake whose ``Origin`` is not the served host
itself is refused with 403, and so is one without the per-run token when the dashboard has one.
``serve`` always makes a token (``secrets.token_urlsafe``) and prints it in the URL, as Jupyter
does: the page request ``/?token=...`` sets an ``HttpOnly; SameSite=Strict`` cookie that the
page's websocket then carries; a page request without it gets a 403 page saying where the token
is. ``--host`` beyond this machine is only allowed with the token. Every request, token or
not, must name the server in its ``Host`` header (:meth:`Door.host_ok`: the bound address,
``localhost`` or a loopback address, with the bound port), so a DNS-rebound name cannot reach it
(421). Non-browser clients send no ``Origin`` and pass the Origin check (a web page cannot omit
it). Once the page is in, the token leaves its address bar (the cookie carries it), so the
address a user copies as a shareable ``?view=`` link never carries the key.

Start-up: :func:`serve` checks every data root (layout, scenes, maps, recording lists) before it
binds; a bad root raises :class:`cobev.data.DataError` (the CLI prints one line, exit 2). A bad
recording found while the index is mined in the background is skipped
(:mod:`cobev_app.model.index`) and every browser gets a notification naming it
(:attr:`Dashboard.notices`).
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import hmac
import http
import io
import ipaddress
import logging
import secrets
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import viser
import websockets.asyncio.server as _ws_server

from cobev_app.controller import ClientApp
from cobev_app.gui.page import page_response
from cobev_app.model import index as idx
from cobev_app.model.catalog import Catalog
from cobev_app.model.paper import TABLE_SCENARIOS, LiveTable1
from cobev_app.model.playlist import OutcomeIndex

log = logging.getLogger("cobev.app")

_LOOPBACK_NAMES = {"localhost", "127.0.0.1", "::1", "[::1]"}
#: Longest request line (bytes) the dashboard's server reads: a page request with a view link
#: of up to four times ``cobev_app.model.link.MAX_LINK_CHARS`` is served (the link then refused with
#: a notification above that bound); longer lines get websockets' empty response.
REQUEST_LINE_BYTES = 64 * 1024


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (``127.0.0.0/8``, ``::1``)."""
    host = host.strip("[]")
    if host in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name.strip("[]"))
    except ValueError:
        return False
    return True


def _split_host(value: str) -> tuple[str, int | None]:
    parts = urlsplit(f"//{value}")
    try:
        return (parts.hostname or "").lower(), parts.port
    except ValueError:
        return "", None


class Door:
    """Who may open a dashboard's websocket (see the module docstring).

    Every request (page or websocket, token or not) must name the server in its ``Host``
    header: the bound address, ``localhost`` or a loopback address, and the bound port; for
    a wildcard ``--host`` (``0.0.0.0``, ``::``) any IP address or this machine's own name.
    Any other name is a DNS-rebinding page (its name now points at this machine) and gets
    421, valid token or not.

    Attributes:
        token: the per-run token, or None (then only loopback ``Host`` names are served).
        host: the address the server bound (``--host``).
        refused: (reason, origin, host) of every refused handshake, newest last.
        accepted: number of websocket handshakes let through.
    """

    def __init__(self, token: str | None, host: str = "127.0.0.1") -> None:
        self.token = token
        self.host = host
        self.refused: list[tuple[str, str, str]] = []
        self.accepted = 0
        self._lock = threading.Lock()

    def host_ok(self, host_header: str, port: int | None) -> bool:
        """``Host`` names this server (see the class docstring); ``port``: the bound one
        (None: not checked)."""
        name, got = _split_host(host_header)
        if not name or (port is not None and (got or 80) != port):
            return False
        bound = self.host.strip("[]").lower()
        if is_loopback(name) and (name == "localhost" or _is_ip(name)):
            return True
        if name == bound:
            return True
        if bound in ("", "0.0.0.0", "::"):
            import socket

            return _is_ip(name) or name in {socket.gethostname().lower(),
                                            socket.getfqdn().lower()}
        return False

    def cookie_name(self, host_header: str) -> str:
        return f"cobev-token-{_split_host(host_header)[1] or 0}"

    def _token_ok(self, request) -> tuple[bool, bool]:
        """(token present and right, it came in the query string)."""
        if self.token is None:
            return True, False
        query = parse_qs(urlsplit(request.path).query).get("token", [])
        if any(hmac.compare_digest(q.encode(), self.token.encode()) for q in query):
            return True, True
        name = self.cookie_name(request.headers.get("Host", ""))
        for header in request.headers.get_all("Cookie"):
            for part in header.split(";"):
                key, _, value = part.strip().partition("=")
                if key == name and hmac.compare_digest(value.encode(), self.token.encode()):
                    return True, False
        return False, False

    def _refuse(self, connection, request, reason: str,
                status: http.HTTPStatus = http.HTTPStatus.FORBIDDEN):
        with self._lock:
            self.refused.append((reason, request.headers.get("Origin", ""),
                                 request.headers.get("Host", "")))
        log.info("refused %s %s: %s", request.headers.get("Origin", "-"),
                 request.path[:200], reason)
        if status != http.HTTPStatus.FORBIDDEN or (
                request.headers.get("Upgrade", "").lower() == "websocket"):
            return connection.respond(status, f"refused: {reason}\n")
        page = ("<!doctype html><title>cobev: token needed</title><p>This cobev dashboard needs "
                "its access token: open the URL that <code>cobev serve</code> printed (it ends "
                "in <code>?token=...</code>).</p>\n")
        response = connection.respond(http.HTTPStatus.FORBIDDEN, page)
        response.headers["Content-Type"] = "text/html; charset=utf-8"
        return response

    def check(self, connection, request, port: int | None = None):
        """A 403 (421 for a ``Host`` that is not this server: ``host_ok``) response for a
        refused request, else None (viser then serves it); ``port``: the bound port."""
        host = request.headers.get("Host", "")
        if not self.host_ok(host, port):
            return self._refuse(connection, request,
                                f"host {host[:100]} is not this machine (served as {self.host}"
                                f"{'' if port is None else f' port {port}'})",
                                http.HTTPStatus.MISDIRECTED_REQUEST)
        ok, _ = self._token_ok(request)
        if request.headers.get("Upgrade", "").lower() != "websocket":
            return None if ok else self._refuse(connection, request, "no valid token")
        origin = request.headers.get("Origin")
        if origin is not None:
            o = urlsplit(origin)
            o_host, o_port = _split_host(o.netloc)
            h_host, h_port = _split_host(host)
            default = {"http": 80, "https": 443}.get(o.scheme)
            if (o.scheme not in ("http", "https") or o_host != h_host
                    or (o_port or default) != (h_port or default)):
                return self._refuse(connection, request,
                                    f"origin {origin} is not the served host {host}")
        if self.token is None and not is_loopback(_split_host(host)[0]):
            return self._refuse(connection, request, f"host {host} is not this machine")
        if not ok:
            return self._refuse(connection, request, "no valid token")
        with self._lock:
            self.accepted += 1
        return None

    def decorate(self, request, response):
        """Set the token cookie on the page served for ``/?token=...``."""
        ok, from_query = self._token_ok(request)
        if response is not None and ok and from_query and self.token is not None:
            name = self.cookie_name(request.headers.get("Host", ""))
            response.headers["Set-Cookie"] = (f"{name}={self.token}; Path=/; HttpOnly; "
                                              "SameSite=Strict")
        return response


_ORIGINAL_SERVE = _ws_server.serve
_START_LOCK = threading.Lock()
_STARTING: list[Door | None] = [None]


def _guarded_serve(handler, *args, process_request=None, **kwargs):
    """``websockets`` ``serve`` with the starting dashboard's door in front of viser's handler,
    and viser's page served with the software-WebGL script (:mod:`cobev_app.gui.page`); servers
    started outside :func:`_start_viser` are passed through unchanged."""
    door = _STARTING[0]
    if door is None:
        return _ORIGINAL_SERVE(handler, *args, process_request=process_request, **kwargs)
    port = kwargs.get("port", args[1] if len(args) > 1 else None)  # the port this try binds
    port = int(port) if isinstance(port, int) and port > 0 else None

    def process(connection, request):
        refused = door.check(connection, request, port)
        if refused is not None:
            return refused
        response = process_request(connection, request) if process_request else None
        return door.decorate(request, page_response(request, response))

    return _ORIGINAL_SERVE(handler, *args, process_request=process, **kwargs)


def release_memory() -> bool:
    """Collect garbage and hand the freed heap back to the system (glibc ``malloc_trim``).

    A session's stage cache holds hundreds of MB (forecasts, results); once its browser has
    left, the session is garbage, but glibc keeps the freed memory in its heap: in a soak with
    a new session every 50 edits the process grew from 0.6 to 2.3 GB in 3 minutes with no
    session alive but the current one (``benchmarks/bench_soak.py``). Returns whether the heap
    was trimmed (False where there is no glibc)."""
    gc.collect()
    try:
        libc = ctypes.CDLL(None)
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return False
    trim.argtypes = [ctypes.c_size_t]
    trim(0)
    return True


def _start_viser(host: str, port: int, door: Door) -> viser.ViserServer:
    """A ViserServer whose websocket (every port it tries) is guarded by ``door``."""
    import websockets.http11 as _http11

    # A page request carries the view link (cobev_app.model.link.MAX_LINK_CHARS) in its first line:
    # room for it and more, so an over-long link gets the page and a notification saying it
    # was refused, not an empty response (websockets' default line limit is 8 KiB).
    _http11.MAX_LINE_LENGTH = max(_http11.MAX_LINE_LENGTH, REQUEST_LINE_BYTES)
    with _START_LOCK:
        _ws_server.serve = _guarded_serve
        _STARTING[0] = door
        try:
            # viser 1.1.1 prints its own banner whatever ``verbose`` says, with the URL
            # without the token, before ours (the only URL that opens the page): swallow it.
            with contextlib.redirect_stdout(io.StringIO()):
                return viser.ViserServer(host=host, port=port, verbose=False)
        finally:
            _STARTING[0] = None


class Dashboard:
    """A running dashboard: the viser server, the catalog and one app per client.

    Args:
        catalog: the data to browse.
        host: interface to bind (127.0.0.1 unless told otherwise).
        port: TCP port.
        build_gui: build the GUI panels for each client (tests may turn it off).
        settings: ``cobev.pipeline.PipelineSettings`` for every session (default: defaults).
        token: the per-run access token (None: no token, loopback ``host`` only).
        table_scenarios: compute Table 1 in the background on the first this many critical
            scenarios of the index (:mod:`cobev_app.model.paper`) when no ``table.md`` of ``cobev
            evaluate`` is at hand; 0: never (the Paper tab then says where one comes from).

    Raises:
        ValueError: a ``host`` beyond this machine without a token.
    """

    def __init__(
        self,
        catalog: Catalog,
        host: str = "127.0.0.1",
        port: int = 8080,
        build_gui: bool = True,
        settings=None,
        token: str | None = None,
        table_scenarios: int = 0,
    ) -> None:
        if token is None and not is_loopback(host):
            raise ValueError(f"--host {host} lets other machines connect: only with a token")
        self.catalog = catalog
        self.door = Door(token, host)
        self.notices: list[tuple[str, str]] = []
        self._notice_handler = _NoticeHandler(self)
        logging.getLogger("cobev.app").addHandler(self._notice_handler)
        self.server = _start_viser(host, port, self.door)
        self.server.gui.configure_theme(
            titlebar_content=None,
            control_width="large",
            show_share_button=False,
            brand_color=(40, 110, 230),
        )
        # Only until a scenario is loaded: each client's "Reset View" then frames its ego
        # (``CameraControl.put_reset_view``).
        self.server.initial_camera.up = (0.0, 1.0, 0.0)
        self.server.initial_camera.position = (0.0, -0.01, 120.0)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.0)
        self.build_gui = build_gui
        self.settings = settings
        self.apps: dict[int, ClientApp] = {}
        self._lock = threading.Lock()
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        # Rows and sources the index skips (a bad criticality.csv row, a scenario that does
        # not open) reach every browser as notices.
        catalog.on_notice(self.notice)
        #: Builds the scenario index in the background (skipped recordings become notices).
        self.index_thread = threading.Thread(target=self._warm_index, daemon=True)
        self.index_thread.start()
        #: Table 1 on the loaded data, computed at low priority (None: not computed).
        self.table1: LiveTable1 | None = None
        if table_scenarios > 0 and catalog.output_file("table.md") is None:
            self.table1 = LiveTable1(catalog, settings, table_scenarios).start()
        #: Every row's outcome class for the playlist, shared by the clients (its thread
        #: starts when a client first asks for a class).
        self.outcomes = OutcomeIndex(catalog, settings)

    @property
    def roots(self) -> list[str]:
        """Resolved paths of the catalog's data roots."""
        return [str(Path(s.path).resolve()) for s in self.catalog.sources
                if getattr(s, "path", None) is not None]

    def notice(self, title: str, body: str) -> None:
        """Tell every browser (now and when it connects later), once per distinct notice."""
        with self._lock:
            if (title, body) in self.notices:
                return
            self.notices.append((title, body))
            clients = list(self.server.get_clients().values())
        for client in clients:
            _notify(client, title, body)

    def _warm_index(self) -> None:
        try:
            self.catalog.entries()
        except Exception as exc:  # noqa: BLE001 - a background failure becomes a notice
            log.error("building the scenario index failed: %s", exc)
            self.notice("Scenario index failed", str(exc))
        for root in self.roots:
            for rec, message in idx.skipped_recordings(root, self.catalog):
                self.notice(f"Skipped recording {rec}", message)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            notices = list(self.notices)
        for title, body in notices:
            _notify(client, title, body)
        try:
            app = ClientApp(
                self.server, client, self.catalog, build_gui=self.build_gui,
                settings=self.settings, table1=self.table1, outcomes=self.outcomes,
            )
            with self._lock:
                self.apps[client.client_id] = app
            if app.panels is not None:
                app.panels.build_index()
            else:
                rows = self.catalog.entries()
                if rows:
                    app.on_load(rows[0])
        except Exception as exc:  # noqa: BLE001 - a broken client must not take the server down
            log.exception("client %s setup failed", client.client_id)
            try:
                client.add_notification("Dashboard error", str(exc), color="red")
            except Exception:  # noqa: BLE001
                pass

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            app = self.apps.pop(client.client_id, None)
        if app is not None:
            app.close()
            del app
            release_memory()

    def wait_for_clients(self, n: int, timeout_s: float = 30.0) -> list[ClientApp]:
        """Block until ``n`` clients have an app with a loaded scenario (tests, benchmarks)."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            with self._lock:
                apps = [a for a in self.apps.values() if a.ready]
            if len(apps) >= n:
                return apps
            time.sleep(0.05)
        raise TimeoutError(f"{n} client(s) did not load a scenario within {timeout_s} s")

    def wait_for_new_app(self, known: set[int], timeout_s: float = 30.0) -> ClientApp:
        """Block until a client whose id is not in ``known`` has loaded a scenario."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            with self._lock:
                apps = [a for cid, a in self.apps.items() if cid not in known and a.ready]
            if apps:
                return apps[0]
            time.sleep(0.02)
        raise TimeoutError(f"no new client loaded a scenario within {timeout_s} s")

    @property
    def port(self) -> int:
        return self.server.get_port()

    def stop(self, grace_s: float = 1.0) -> None:
        """Stop serving (waits up to ``grace_s`` for clients that are disconnecting)."""
        t0 = time.monotonic()
        while self.server.get_clients() and time.monotonic() - t0 < grace_s:
            time.sleep(0.02)
        for app in list(self.apps.values()):
            app.close()
        logging.getLogger("cobev.app").removeHandler(self._notice_handler)
        self.server.stop()


def _notify(client, title: str, body: str) -> None:
    try:
        client.add_notification(title, body, color="yellow")
    except Exception:  # noqa: BLE001 - a client that is leaving
        pass


class _NoticeHandler(logging.Handler):
    """Forwards the ``cobev_skipped`` log records of :mod:`cobev_app.model.index` about this
    dashboard's roots, and the ``cobev_refused`` ones of its catalog (a results file over its
    bounds, ``Catalog.output_file``), to its browsers."""

    def __init__(self, dash: Dashboard) -> None:
        super().__init__(logging.WARNING)
        self.dash = dash

    def emit(self, record: logging.LogRecord) -> None:
        skipped = getattr(record, "cobev_skipped", None)
        if skipped and skipped[0] in self.dash.roots:
            self.dash.notice(f"Skipped recording {skipped[1]}", skipped[2])
        refused = getattr(record, "cobev_refused", None)  # Catalog.output_file
        if refused and refused[0] == id(self.dash.catalog):
            self.dash.notice(refused[1], refused[2])


def check_roots(data_roots: Sequence[str | Path]) -> list[Path]:
    """Refuse a bad data root before anything binds: its layout, scenes, maps and recording
    lists are read, and an exported root's ``scenario.json`` and ``augmentation.json`` (the
    recordings themselves are read by the background index).

    Raises:
        DataError: naming the root, file and line.
    """
    from cobev.data import DataError, DataRoot
    from cobev_app.model.reopen import read_augmentations, read_pinned

    out = []
    for path in data_roots:
        root = DataRoot(path)
        scenes = root.require_scenes()
        for scene in scenes:
            root.map(scene)
            if not root.recordings(scene):
                raise DataError(f"scene {scene!r} has no recordings", root.path)
        read_augmentations(root.path)
        pin = read_pinned(root.path)  # an exported scenario: it must name one of the root's
        if pin is not None and (pin.scene not in scenes
                                or pin.recording not in root.recordings(pin.scene)):
            raise DataError(f"scenario.json names {pin.scene}/{pin.recording}, which this root "
                            "does not hold", root.path / "scenario.json")
        out.append(root.path)
    return out


def _block(dash: Dashboard) -> None:
    """Serve until Ctrl-C."""
    while True:
        time.sleep(1.0)


def serve(
    data_roots: Sequence[str | Path] | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    results: Sequence[str | Path] = (),
    block: bool = True,
    token: str | None = None,
    weights: str | Path | None = None,
    table_scenarios: int = TABLE_SCENARIOS,
) -> Dashboard:
    """Start the dashboard on ``data_roots`` (default: the built-in synthetic root).

    Args:
        data_roots: INTERACTION-format data roots (checked first, :func:`check_roots`).
        host: interface to bind; 127.0.0.1 (this machine only) unless told otherwise.
        port: TCP port.
        results: ``cobev identify`` / ``cobev evaluate`` output folders (index, Table 1,
            Figure 4).
        block: serve until interrupted (False: return the running dashboard).
        token: the access token (default: a new random one, printed in the URL).
        weights: forecaster weights for every session (default: the shipped ones).
        table_scenarios: critical scenarios of the index Table 1 is computed on in the
            background when no ``results`` folder (or ``<root>/evaluate/``) holds ``table.md``
            (0: not computed).

    Raises:
        DataError: a bad data root (nothing is bound then).
    """
    if not data_roots:
        from cobev.data import default_data_root

        data_roots = [default_data_root()]
    data_roots = check_roots(data_roots)
    catalog = Catalog(list(data_roots), results=list(results), quick_windows=idx.QUICK_WINDOWS)
    token = token or secrets.token_urlsafe(24)
    settings = None
    if weights is not None:
        from cobev.forecast import load_forecaster
        from cobev.pipeline import PipelineSettings

        load_forecaster(Path(weights), for_pipeline=True)  # fail at start-up, naming the file
        settings = PipelineSettings(forecaster="cnn", weights=str(weights))
    dash = Dashboard(catalog, host=host, port=port, token=token, settings=settings,
                     table_scenarios=table_scenarios)
    shown = f"[{host}]" if ":" in host else host
    print(f"cobev dashboard on http://{shown}:{dash.port}/?token={token} (data: "
          f"{', '.join(map(str, data_roots))})", flush=True)
    if not block:
        return dash
    try:
        _block(dash)
    except KeyboardInterrupt:
        pass
    finally:
        dash.stop()
    return dash
