"""Entry point of the dashboard: ``serve(data_roots, host, port)``.

Every browser that connects gets its own :class:`~app.controller.ClientApp` (own session, own
scene nodes, own GUI) built in ``on_client_connect``; the data catalog is shared and read-only.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import viser

from app.catalog import Catalog
from app.controller import ClientApp

log = logging.getLogger("cobev.app")


class Dashboard:
    """A running dashboard: the viser server, the catalog and one app per client.

    Args:
        catalog: the data to browse.
        host: interface to bind (127.0.0.1 unless told otherwise).
        port: TCP port.
        build_gui: build the GUI panels for each client (tests may turn it off).
        settings: ``cobev.pipeline.PipelineSettings`` for every session (default: defaults).
    """

    def __init__(
        self,
        catalog: Catalog,
        host: str = "127.0.0.1",
        port: int = 8080,
        build_gui: bool = True,
        settings=None,
    ) -> None:
        self.catalog = catalog
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.gui.configure_theme(
            titlebar_content=None,
            control_width="large",
            show_share_button=False,
            brand_color=(40, 110, 230),
        )
        self.server.initial_camera.up = (0.0, 1.0, 0.0)
        self.server.initial_camera.position = (0.0, -0.01, 120.0)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.0)
        self.build_gui = build_gui
        self.settings = settings
        self.apps: dict[int, ClientApp] = {}
        self._lock = threading.Lock()
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        threading.Thread(target=self._warm_index, daemon=True).start()

    def _warm_index(self) -> None:
        try:
            self.catalog.entries()
        except Exception:  # noqa: BLE001 - reported to each client when it asks
            log.exception("building the scenario index failed")

    def _on_connect(self, client: viser.ClientHandle) -> None:
        try:
            app = ClientApp(
                self.server, client, self.catalog, build_gui=self.build_gui, settings=self.settings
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
        self.server.stop()


def serve(
    data_roots: Sequence[str | Path] | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    results: Sequence[str | Path] = (),
    block: bool = True,
) -> Dashboard:
    """Start the dashboard on ``data_roots`` (default: the built-in synthetic root).

    Args:
        data_roots: INTERACTION-format data roots.
        host: interface to bind; 127.0.0.1 (this machine only) unless told otherwise.
        port: TCP port.
        results: ``cobev identify`` / ``cobev evaluate`` output folders (index, Table 1,
            Figure 4).
        block: serve until interrupted (False: return the running dashboard).
    """
    if not data_roots:
        from cobev.data import default_data_root

        data_roots = [default_data_root()]
    catalog = Catalog(list(data_roots), results=list(results))
    dash = Dashboard(catalog, host=host, port=port)
    print(f"cobev dashboard on http://{host}:{dash.port} (data: {', '.join(map(str, data_roots))})")
    if not block:
        return dash
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        dash.stop()
    return dash
