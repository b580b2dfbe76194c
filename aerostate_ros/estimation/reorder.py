"""
Stamp ordering of records that arrive slightly out of order.

Used identically by ``aerostate replay --direct`` and by the node, so both
feed the estimator the same sequence.
"""

from __future__ import annotations

import heapq
import itertools


class ReorderBuffer:
    """
    Holds records for ``window_s`` of stamp time and releases them in stamp order.

    :meth:`push` returns the records whose stamp is at least ``window_s``
    older than the newest stamp seen, oldest first (ties in arrival order).
    A record older than one already released can no longer be put in
    order: it is dropped and counted in :attr:`dropped`. With
    ``window_s = 0`` every in-order record is released at once.
    """

    def __init__(self, window_s: float):
        self.window_s = float(window_s)
        self._heap = []
        self._arrival = itertools.count()
        self._newest = -float('inf')
        self._released = -float('inf')
        self.dropped = 0

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, record) -> list:
        if record.t < self._released:
            self.dropped += 1
            return []
        heapq.heappush(self._heap, (record.t, next(self._arrival), record))
        self._newest = max(self._newest, record.t)
        return self._release(self._newest - self.window_s)

    def flush(self) -> list:
        """Everything still held, in order (end of the input stream)."""
        return self._release(float('inf'))

    def clear(self) -> None:
        self._heap.clear()
        self._newest = self._released = -float('inf')

    def _release(self, until: float) -> list:
        out = []
        heap = self._heap
        while heap and heap[0][0] <= until:
            t, _, record = heapq.heappop(heap)
            self._released = t
            out.append(record)
        return out


__all__ = ['ReorderBuffer']
