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
    older than the release time, oldest first (ties in arrival order). The
    release time is the newest stamp seen; with a ``clock`` (the record type
    that steps the estimator: the IMU sample) it is held back to the
    clock's newest stamp, by at most ``hold_s``:

        release = min(newest, max(newest clock, newest − hold_s)) − window_s

    so a record stamped ahead of the clock (an aid source whose stamps run
    early, a spike with a stamp ahead) waits for the clock instead of
    releasing, and so dropping, the clock samples it overtook. The
    estimator cannot use such a record before its clock reaches it, so the
    hold delays no estimate. A record older than one already released can
    no longer be put in order: it is dropped and counted in
    :attr:`dropped`. With ``window_s = 0`` and no clock every in-order
    record is released at once.
    """

    def __init__(self, window_s: float, clock: type | None = None, hold_s: float = 0.0):
        self.window_s = float(window_s)
        self.clock = clock
        self.hold_s = float(hold_s)
        self._heap = []
        self._arrival = itertools.count()
        self.dropped = 0
        self.clear()

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, record) -> list:
        t = record.t
        if t < self._released:
            self.dropped += 1
            return []
        heapq.heappush(self._heap, (t, next(self._arrival), record))
        self._newest = max(self._newest, t)
        release = self._newest
        if self.clock is not None:
            if type(record) is self.clock:
                self._newest_clock = max(self._newest_clock, t)
            release = min(release, max(self._newest_clock, release - self.hold_s))
        return self._release(release - self.window_s)

    def flush(self) -> list:
        """Everything still held, in order (end of the input stream)."""
        return self._release(float('inf'))

    def clear(self) -> None:
        self._heap.clear()
        self._newest = self._newest_clock = self._released = -float('inf')

    def _release(self, until: float) -> list:
        out = []
        heap = self._heap
        while heap and heap[0][0] <= until:
            t, _, record = heapq.heappop(heap)
            self._released = t
            out.append(record)
        return out


__all__ = ['ReorderBuffer']
