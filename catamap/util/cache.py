"""One bounded cache for everything catamap derives from a calibration
(packed geometry, lens polynomial, inverse tables, bird's-eye tables, the
app's curves): least recently used out first, safe to share between
threads."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any


class LRUCache:
    """A map of at most ``size`` entries; the least recently used goes first.

    ``make`` runs outside the lock, so a slow build does not block readers of
    other keys; two threads that miss the same key at once may both build it
    (the values are equal, the last one is kept).
    """

    def __init__(self, size: int):
        if size < 1:
            raise ValueError(f"LRUCache: size must be at least 1, got {size}")
        self.size = int(size)
        self._data: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable, default: Any = None) -> Any:
        with self._lock:
            if key in self._data:
                self._data.move_to_end(key)
                return self._data[key]
        return default

    def put(self, key: Hashable, value: Any) -> Any:
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.size:
                self._data.popitem(last=False)
        return value

    def get_or(self, key: Hashable, make: Callable[[], Any]) -> Any:
        """The cached value of ``key``, built by ``make()`` on a miss."""
        with self._lock:
            if key in self._data:
                self._data.move_to_end(key)
                return self._data[key]
        return self.put(key, make())

    def clear(self) -> None:
        with self._lock:
            self._data.clear()

    def __len__(self) -> int:
        return len(self._data)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._data
