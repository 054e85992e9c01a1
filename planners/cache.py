"""A small keyed LRU cache for objects built once per map (the NLP, the scored lattice).

Pure: no clock, no files; per process. Keys are strings (a JSON of what the object depends on).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class LruCache(Generic[T]):
    """At most ``size`` objects; the least recently used goes first."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: OrderedDict[str, T] = OrderedDict()

    def get(self, key: str, build: Callable[[], T]) -> T:
        """The object for ``key``, built by ``build()`` on first use."""
        item = self._items.get(key)
        if item is None:
            item = build()
            self._items[key] = item
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        self._items.move_to_end(key)
        return item

    def clear(self) -> None:
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)
