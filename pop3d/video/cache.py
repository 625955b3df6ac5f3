"""A frame cache keyed by frame index that evicts the frames farthest from the cursor.

While a user steps or plays around the current frame, the frames worth keeping
are the ones near it: when the cache is full, the frame farthest from the
cursor goes first (ties: the least recently used). The cache is thread-safe.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterable

import numpy as np

__all__ = ["FrameCache"]


class FrameCache:
    """Images by frame index, bounded by a frame count and optionally bytes.

    Parameters
    ----------
    capacity : int
        Most frames kept (>= 1).
    max_bytes : int, optional
        Most image bytes kept (e.g. 300 frames of 960x540 RGB = 445 MiB).

    Examples
    --------
    >>> cache = FrameCache(capacity=2)
    >>> cache.cursor = 10
    >>> for n in (9, 10, 30):
    ...     cache.put(n, np.zeros((1, 1, 3), np.uint8))
    >>> sorted(cache.keys())
    [9, 10]
    """

    def __init__(self, capacity: int = 300, max_bytes: int | None = None):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.max_bytes = max_bytes
        self._items: OrderedDict[int, np.ndarray] = OrderedDict()
        self._nbytes = 0
        self._cursor = 0
        self._lock = threading.RLock()

    @property
    def cursor(self) -> int:
        """The frame index eviction distances are measured from."""
        return self._cursor

    @cursor.setter
    def cursor(self, n: int) -> None:
        with self._lock:
            self._cursor = int(n)

    @property
    def nbytes(self) -> int:
        """Bytes held by the cached images."""
        return self._nbytes

    def get(self, n: int) -> np.ndarray | None:
        """The image of frame ``n`` (marked as recently used), or None."""
        with self._lock:
            img = self._items.get(n)
            if img is not None:
                self._items.move_to_end(n)
            return img

    def put(self, n: int, image: np.ndarray) -> None:
        """Store the image of frame ``n`` and evict down to the limits."""
        with self._lock:
            old = self._items.pop(n, None)
            if old is not None:
                self._nbytes -= old.nbytes
            self._items[n] = image
            self._nbytes += image.nbytes
            self._evict()

    def _evict(self) -> None:
        while len(self._items) > 1 and (
            len(self._items) > self.capacity
            or (self.max_bytes is not None and self._nbytes > self.max_bytes)
        ):
            # max() keeps the first maximum, i.e. the least recently used among ties
            far = max(self._items, key=lambda k: abs(k - self._cursor))
            self._nbytes -= self._items.pop(far).nbytes

    def missing(self, indices: Iterable[int]) -> list[int]:
        """The indices in ``indices`` that are not cached, in the given order."""
        with self._lock:
            return [n for n in indices if n not in self._items]

    def keys(self) -> list[int]:
        """Cached frame indices (least recently used first)."""
        with self._lock:
            return list(self._items)

    def clear(self) -> None:
        """Drop every image."""
        with self._lock:
            self._items.clear()
            self._nbytes = 0

    def __contains__(self, n: int) -> bool:
        with self._lock:
            return n in self._items

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)
