"""A computation in a background thread that readers follow by version: the dashboard's
background Table 1 (``paper.LiveTable1``) and the playlist's outcome classes
(``playlist.OutcomeIndex``) each hold one, as their ``job`` (a component, not a base class).

:class:`BackgroundJob` holds what they share: the thread (daemon, the lowest CPU priority, started
once by :meth:`~BackgroundJob.start`), the ``version`` bumped by every change made inside
:meth:`~BackgroundJob.change` (readers block in :meth:`~BackgroundJob.wait_change`), and the
end: ``finished`` once the work returned or raised, ``error`` naming the exception in the second
case (logged, never raised: a background failure is shown, not a crash).
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
from collections.abc import Callable

log = logging.getLogger("cobev.app")


def lower_priority() -> None:
    """Give the calling thread the lowest CPU priority (Linux: threads have their own nice
    value); a no-op where that is not possible."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
    except (AttributeError, OSError):
        pass


class BackgroundJob:
    """``work()`` in a daemon thread at the lowest CPU priority.

    Args:
        work: the computation; it makes its changes inside :meth:`change`.
        thread_name: the thread's name.
        what: what the log calls the work when it fails.

    Attributes:
        started, finished: :meth:`start` was called; the work returned or raised.
        error: ``"Type: message"`` of the exception that stopped the work, "" otherwise.
        version: bumped on every change (:meth:`wait_change`).
        cond: the condition that guards the fields the work changes (hold it to read them).
        thread: the thread.
    """

    def __init__(self, work: Callable[[], None], thread_name: str, what: str) -> None:
        self.work = work
        self.what = what
        self.started = False
        self.finished = False
        self.error = ""
        self.version = 0
        self.cond = threading.Condition()
        self.thread = threading.Thread(target=self._run, name=thread_name, daemon=True)

    def start(self) -> None:
        """Start the thread (once; later calls change nothing)."""
        with self.cond:
            if self.started:
                return
            self.started = True
        self.thread.start()

    def wait_change(self, version: int, timeout_s: float = 1.0) -> int:
        """Block until the job changed past ``version`` (or is finished); the new version."""
        with self.cond:
            self.cond.wait_for(lambda: self.version != version or self.finished, timeout_s)
            return self.version

    def wait_finished(self, timeout_s: float = 60.0) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: self.finished, timeout_s)

    @contextlib.contextmanager
    def change(self):
        """Change the job's fields inside the block; the waiters see one new version."""
        with self.cond:
            yield
            self.version += 1
            self.cond.notify_all()

    def _run(self) -> None:
        lower_priority()
        try:
            self.work()
        except Exception as exc:  # noqa: BLE001 - a background failure is shown, never raised
            log.warning("%s failed: %s", self.what, exc, exc_info=True)
            with self.change():
                self.error = f"{type(exc).__name__}: {exc}"
        finally:
            with self.change():
                self.finished = True
