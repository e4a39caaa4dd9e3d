"""A computation in a background thread that readers follow by version: the dashboard's
background Table 1 (``paper.LiveTable1``) and the playlist's outcome classes
(``playlist.OutcomeIndex``) are both one.

:class:`BackgroundJob` holds what they share: the thread (daemon, the lowest CPU priority, started
once by :meth:`~BackgroundJob.start`), the ``version`` bumped by every change made inside
:meth:`~BackgroundJob._change` (readers block in :meth:`~BackgroundJob.wait_change`), and the
end: ``finished`` once the work returned or raised, ``error`` naming the exception in the second
case (logged, never raised: a background failure is shown, not a crash).
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading

log = logging.getLogger("cobev.app")


def lower_priority() -> None:
    """Give the calling thread the lowest CPU priority (Linux: threads have their own nice
    value); a no-op where that is not possible."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
    except (AttributeError, OSError):
        pass


class BackgroundJob:
    """:meth:`_work` (a subclass's) in a daemon thread at the lowest CPU priority.

    Attributes:
        started, finished: :meth:`start` was called; the work returned or raised.
        error: ``"Type: message"`` of the exception that stopped the work, "" otherwise.
        version: bumped on every change (:meth:`wait_change`).
        thread: the thread (named ``thread_name``).
    """

    #: The thread's name, and what the log calls the work when it fails.
    thread_name = "cobev-background"
    what = "background work"

    def __init__(self) -> None:
        self.started = False
        self.finished = False
        self.error = ""
        self.version = 0
        self._cond = threading.Condition()
        self.thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)

    def start(self):
        """Start the thread (once; later calls change nothing); returns the job."""
        with self._cond:
            if self.started:
                return self
            self.started = True
        self.thread.start()
        return self

    def wait_change(self, version: int, timeout_s: float = 1.0) -> int:
        """Block until the job changed past ``version`` (or is finished); the new version."""
        with self._cond:
            self._cond.wait_for(lambda: self.version != version or self.finished, timeout_s)
            return self.version

    def wait_finished(self, timeout_s: float = 60.0) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: self.finished, timeout_s)

    @contextlib.contextmanager
    def _change(self):
        """Change the job's fields inside the block; the waiters see one new version."""
        with self._cond:
            yield
            self.version += 1
            self._cond.notify_all()

    def _work(self) -> None:
        raise NotImplementedError

    def _run(self) -> None:
        lower_priority()
        try:
            self._work()
        except Exception as exc:  # noqa: BLE001 - a background failure is shown, never raised
            log.warning("%s failed: %s", self.what, exc, exc_info=True)
            with self._change():
                self.error = f"{type(exc).__name__}: {exc}"
        finally:
            with self._change():
                self.finished = True
