"""Work off the event-to-scene path: :class:`ResultsWorker` (the results panel) and
:class:`PlanWorker` (a drag's pipeline run).

The results panel needs every mode (the ego* forecasts once more: 100-200 ms under the client's
lock with the CNN). A drag's edits come back to back, and a refresh taken between two of them
would delay the next; so the worker refreshes once the edits pause, in a thread of its own that
coalesces bursts.

A drag's pipeline run (the CNN for every agent that sees the moved box: 150-450 ms on 2 cores)
runs in the plan worker without the client's lock, the newest pose only, so the first window of
the next pose (what the simulator alone decides) is not queued behind the last one's forecasts.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import NamedTuple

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
        dirty: a refresh was asked for and has not run yet; ``running``: one is running.
        busy: exclusive actions running or waiting for the lock (:meth:`action_begins`).
        closed: the client left (:meth:`close`): the thread ends.
    """

    def __init__(self, lock, refresh: Callable[[], None]) -> None:
        self.lock = lock
        self.refresh = refresh
        self.cond = threading.Condition()
        self.dirty = False
        self.running = False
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
                self.running = True
            try:
                with self.lock:
                    if not self.closed:
                        self.refresh()
            except Exception as exc:  # noqa: BLE001 - keep the worker alive
                log.warning("results panel refresh failed: %s", exc)
            finally:
                with self.cond:
                    self.running = False

    def flush(self, timeout_s: float = 10.0) -> None:
        """Wait until a pending refresh has run (tests): not only begun (it clears ``dirty``
        before it takes the lock, so the lock alone could be taken first)."""
        t0 = time.monotonic()
        while (self.dirty or self.running) and time.monotonic() - t0 < timeout_s:
            time.sleep(0.01)

    def close(self, wait_s: float = 5.0) -> None:
        """The client left: the thread exits now, not at its next poll; a running refresh is
        waited for (up to ``wait_s``), so none is left inside torch when the server stops (a
        thread still there when the interpreter exits aborts it)."""
        with self.cond:
            self.closed = True
            self.cond.notify_all()
        thread = self.thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(wait_s)


class PlanJob(NamedTuple):
    """One pipeline run asked for by an edit.

    Attributes:
        token: what the result belongs to (the client's scenario and edit state when asked):
            ``publish`` draws it only while that is still current.
        compute: the run itself, needing no lock (``Session.result_job``).
        t_edit: ``time.perf_counter()`` when the edit arrived.
    """

    token: tuple
    compute: Callable[[], object]
    t_edit: float


class PlanWorker:
    """Runs the newest :class:`PlanJob` in a thread of its own and publishes its result.

    Latest wins: a job replaced by a newer one before it started is dropped (``dropped``
    counts them); a job that ran is published (``publish(job, result)``, under ``lock``),
    which draws it only when the client is still in the job's state. The compute holds no
    lock, so a client's actions never wait for a publish while they hold the lock.

    Args:
        lock: the client's lock (``publish`` runs under it).
        publish: ``publish(job, result)``: draw ``result`` if ``job.token`` is still current.
        begins, ends: called when work arrives and when none is left (the results worker's
            busy count: its refresh never cuts in between a job and its publish).
        failed: ``failed(job, exc)``: a compute or publish raised (the client is told).

    Attributes:
        computing: a job's compute is running; ``compute_s`` its last duration (seconds).
        ran, dropped: jobs computed, jobs replaced before they started.
        closed: the client left (:meth:`close`): the thread ends.
    """

    def __init__(self, lock, publish: Callable[[PlanJob, object], None],
                 begins: Callable[[], None], ends: Callable[[], None],
                 failed: Callable[[PlanJob, Exception], None]) -> None:
        self.lock = lock
        self.publish = publish
        self.begins = begins
        self.ends = ends
        self.failed = failed
        self.cond = threading.Condition()
        self.job: PlanJob | None = None  # the newest job not started yet
        self.computing = False
        self.holding = False  # begins() called, ends() not yet
        self.compute_s = 0.0
        self.ran = 0
        self.dropped = 0
        self.thread: threading.Thread | None = None
        self.closed = False

    def request(self, job: PlanJob) -> None:
        """Queue ``job`` in place of a queued one (the thread starts on the first request)."""
        with self.cond:
            if self.closed:
                return
            if self.job is not None:
                self.dropped += 1
            self.job = job
            if not self.holding:
                self.holding = True
                self.begins()
            self.cond.notify_all()
            if self.thread is None:
                self.thread = threading.Thread(target=self._loop, daemon=True)
                self.thread.start()

    def _loop(self) -> None:
        while True:
            with self.cond:
                while self.job is None and not self.closed:
                    self.cond.wait(timeout=1.0)
                if self.closed:
                    self._release()
                    return
                job, self.job = self.job, None
                self.computing = True
            result, error = None, None
            t0 = time.perf_counter()
            try:
                result = job.compute()
            except Exception as exc:  # noqa: BLE001 - keep the worker alive; the client is told
                error = exc
            finally:
                with self.cond:
                    self.computing = False
                    self.compute_s = time.perf_counter() - t0
                    self.ran += 1
                    self.cond.notify_all()
            try:
                if error is None and not self.closed:
                    with self.lock:
                        if not self.closed:
                            self.publish(job, result)
            except Exception as exc:  # noqa: BLE001 - as above
                error = exc
            if error is not None:
                log.warning("plan worker: %r", error)
                self.failed(job, error)
            with self.cond:
                if self.job is None:
                    self._release()
                self.cond.notify_all()

    def _release(self) -> None:
        if self.holding:
            self.holding = False
            self.ends()

    def wait_computed(self, timeout_s: float = 30.0) -> None:
        """Wait while a job's compute runs (its stages are cached when it ends). Needs no lock
        and waits for no publish, so a thread holding the client's lock may call it."""
        with self.cond:
            self.cond.wait_for(lambda: not self.computing, timeout=timeout_s)

    def settle(self, timeout_s: float = 30.0) -> None:
        """Wait until every job asked for has run and been published (tests, benchmarks;
        never while holding the client's lock: a publish takes it)."""
        with self.cond:
            self.cond.wait_for(lambda: self.closed or not (self.job is not None
                                                           or self.computing or self.holding),
                               timeout=timeout_s)

    def close(self, wait_s: float = 5.0) -> None:
        """The client left: queued work is dropped and a running compute is waited for (up to
        ``wait_s``), so that none is left in the forecaster when the server stops (a thread
        still inside torch when the interpreter exits aborts it); the thread then ends."""
        with self.cond:
            self.closed = True
            self.job = None
            self.cond.notify_all()
        thread = self.thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(wait_s)
