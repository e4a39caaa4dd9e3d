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
    """

    def __init__(self, maxsize: int = 512, limits: dict[str, int] | None = None) -> None:
        self.maxsize = maxsize
        self.limits = dict(STAGE_LIMITS if limits is None else limits)
        self._data: dict[object, OrderedDict] = {}
        self._lock = threading.Lock()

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
        missing = object()
        value = self.peek(key, missing)
        if value is missing:
            value = compute()
            self.put(key, value)
        return value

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
