"""The per-session stage cache: memoises stage outputs by the values they depend on.

Part of ``cobev.pipeline`` (see its docstring).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable

#: Entries a StageCache keeps per stage (forecasts hold ~4 MB each; frames 26 kB).
STAGE_LIMITS = {
    "forecast": 40,
    "result": 24,
    "table": 400,
    "footprint": 64,
    "obsframe": 4096,
    "frame": 256,
    "collide": 32,
    "seen": 64,  # keyed by the recording object: bounded so edited recordings are released
}


class StageCache:
    """A thread-safe LRU memo of stage outputs, one LRU per stage.

    Keys are tuples whose first item names the stage (``"forecast"``, ``"table"``, ...); each
    stage keeps at most ``limits[stage]`` entries (``maxsize`` for stages not listed), so the big
    outputs (forecasts) cannot crowd out the small ones nor grow without bound.

    :meth:`get` computes a key once when threads ask for it at the same time (the dashboard's
    plan worker and a client's own action on the same edit): the later callers wait for the
    first one's value instead of computing it again.
    """

    def __init__(self, maxsize: int = 512, limits: dict[str, int] | None = None) -> None:
        self.maxsize = maxsize
        self.limits = dict(STAGE_LIMITS if limits is None else limits)
        self._data: dict[object, OrderedDict] = {}
        self._lock = threading.Lock()
        # key -> (done event, thread computing it) while one thread computes it.
        self._inflight: dict[Hashable, tuple[threading.Event, int]] = {}

    def _lru(self, key: Hashable) -> OrderedDict:
        stage = key[0] if isinstance(key, tuple) and key and isinstance(key[0], str) else None
        return self._data.setdefault(stage, OrderedDict())

    def peek(self, key: Hashable, default=None):
        """The cached value of ``key`` (made most recent), or ``default``."""
        with self._lock:
            lru = self._lru(key)
            if key in lru:
                lru.move_to_end(key)
                return lru[key]
        return default

    def put(self, key: Hashable, value) -> None:
        with self._lock:
            lru = self._lru(key)
            lru[key] = value
            stage = key[0] if isinstance(key, tuple) and key else None
            limit = self.limits.get(stage, self.maxsize) if isinstance(stage, str) else self.maxsize
            while len(lru) > limit:
                lru.popitem(last=False)

    def get(self, key: Hashable, compute: Callable[[], object]):
        """The cached value of ``key``, else ``compute()`` (cached). While another thread
        computes the same key, wait for its value (when that thread fails, or the value is
        already evicted, compute here); the thread computing it never waits on itself."""
        missing = object()
        me = threading.get_ident()
        while True:
            value = self.peek(key, missing)
            if value is not missing:
                return value
            with self._lock:
                running = self._inflight.get(key)
                if running is None or running[1] == me:
                    done = threading.Event()
                    self._inflight.setdefault(key, (done, me))
                    break
            running[0].wait()
        try:
            value = compute()
            self.put(key, value)
            return value
        finally:
            with self._lock:
                if self._inflight.get(key, (None,))[0] is done:
                    del self._inflight[key]
            done.set()

    def __len__(self) -> int:
        with self._lock:
            return sum(len(v) for v in self._data.values())

    def clear(self) -> None:
        with self._lock:
            self._data.clear()


class _NoCache(StageCache):
    def peek(self, key, default=None):
        return default

    def put(self, key, value) -> None:
        return None
