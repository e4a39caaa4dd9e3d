"""The results panel's refresh, off the event-to-scene path: :class:`ResultsWorker`.

The results panel needs every mode (the ego* forecasts once more: 100-200 ms under the client's
lock with the CNN). A drag's edits come back to back, and a refresh taken between two of them
would delay the next; so the worker refreshes once the edits pause, in a thread of its own that
coalesces bursts.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

log = logging.getLogger("cobev.app")

#: The results panel waits for this long without a new edit (a drag) before it recomputes.
PANEL_DEBOUNCE_S = 0.15


class ResultsWorker:
    """Runs ``refresh`` (under ``lock``) once the client's actions pause after a request.

    Args:
        lock: the client's lock (every action holds it; the refresh takes it too).
        refresh: what to run: the results panel and whatever follows every edit (the
            address bar).

    Attributes:
        dirty: a refresh was asked for and has not run yet.
        busy: exclusive actions running or waiting for the lock (:meth:`action_begins`).
        closed: the client left (:meth:`close`): the thread ends.
    """

    def __init__(self, lock, refresh: Callable[[], None]) -> None:
        self.lock = lock
        self.refresh = refresh
        self.cond = threading.Condition()
        self.dirty = False
        self.stamp = 0.0  # when the last refresh was asked for
        self.busy = 0
        self.idle_since = 0.0  # when the last action ended
        self.thread: threading.Thread | None = None
        self.closed = False

    def request(self) -> None:
        """Ask for a refresh (the thread starts on the first request)."""
        with self.cond:
            self.dirty = True
            self.stamp = time.monotonic()
            self.cond.notify()
            if self.thread is None:
                self.thread = threading.Thread(target=self._loop, daemon=True)
                self.thread.start()

    def action_begins(self) -> None:
        with self.cond:
            self.busy += 1

    def action_ends(self) -> None:
        with self.cond:
            self.busy -= 1
            self.idle_since = time.monotonic()

    def paused(self) -> bool:
        """No action running or waiting, none for ``PANEL_DEBOUNCE_S``, and no refresh asked
        for within it: a drag's edits come back to back, and a refresh taken between two of
        them (it holds the lock for 100-200 ms) would delay the next."""
        with self.cond:
            last = max(self.stamp, self.idle_since)
            return self.busy == 0 and time.monotonic() - last >= PANEL_DEBOUNCE_S

    def _loop(self) -> None:
        while not self.closed:
            with self.cond:
                while not self.dirty:
                    self.cond.wait(timeout=1.0)
                    if self.closed:
                        return
            while not self.paused():
                if self.closed:
                    return
                time.sleep(PANEL_DEBOUNCE_S / 3)
            with self.cond:
                self.dirty = False
            try:
                with self.lock:
                    if not self.closed:
                        self.refresh()
            except Exception as exc:  # noqa: BLE001 - keep the worker alive
                log.warning("results panel refresh failed: %s", exc)

    def flush(self, timeout_s: float = 10.0) -> None:
        """Wait until a pending refresh has run (tests)."""
        t0 = time.monotonic()
        while self.dirty and time.monotonic() - t0 < timeout_s:
            time.sleep(0.01)
        with self.lock:
            pass

    def close(self) -> None:
        """The client left: the thread exits now, not at its next poll."""
        with self.cond:
            self.closed = True
            self.cond.notify_all()
