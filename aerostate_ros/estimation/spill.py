"""
Step records of a run, kept in memory or spilled to a temporary file, for post-flight passes.

A pass over the whole flight (the smoother's second filter run and its
backward Rauch–Tung–Striebel pass) needs every step of the run. Kept as
Python objects that is about 3 kB per IMU step, some 2 GB for an hour at
200 Hz. Spilled, one chunk of :data:`CHUNK` steps at a time is in memory and
the others are in an anonymous temporary file (deleted when closed), read
back in order or, for the backward pass, chunk by chunk from the end.
"""

from __future__ import annotations

import pickle
import tempfile

import numpy as np

CHUNK = 4096
# Bytes of one spilled chunk of wide rows (the filter history's steps).
CHUNK_BYTES = 8 * 2 ** 20


class StepLog:
    """
    Append-only sequence of picklable items, iterated in order.

    ``spill``: every ``chunk`` items (:data:`CHUNK` if None) go to a temporary file. Instances of
    ``shared`` types are not copied into it: the file refers to them, and
    iterating gives back the very objects appended (identity kept).
    """

    def __init__(self, spill: bool = False, shared=(), chunk: int | None = None):
        self._tail = []
        self._file = tempfile.TemporaryFile() if spill else None
        self._offsets = []              # file offset of each spilled chunk
        self._spilled = 0
        self._chunk = CHUNK if chunk is None else chunk
        self._shared_types = tuple(shared)
        self._shared = []
        self._shared_ids = {}

    def append(self, item) -> None:
        self._tail.append(item)
        if self._file is not None and len(self._tail) >= self._chunk:
            self._flush()

    def _flush(self) -> None:
        handle = self._file
        handle.seek(0, 2)
        self._offsets.append(handle.tell())
        pickler = pickle.Pickler(handle, pickle.HIGHEST_PROTOCOL)
        if self._shared_types:
            pickler.persistent_id = self._persistent_id
        pickler.dump(self._tail)
        self._spilled += len(self._tail)
        self._tail = []

    def _persistent_id(self, obj):
        if not isinstance(obj, self._shared_types):
            return None
        index = self._shared_ids.get(id(obj))
        if index is None:               # the list keeps obj alive: its id is not reused
            index = self._shared_ids[id(obj)] = len(self._shared)
            self._shared.append(obj)
        return index

    def __len__(self) -> int:
        return self._spilled + len(self._tail)

    def __iter__(self):
        for offset in list(self._offsets):
            self._file.seek(offset)
            unpickler = pickle.Unpickler(self._file)
            unpickler.persistent_load = self._shared.__getitem__
            yield from unpickler.load()
        yield from list(self._tail)


class StepArrays:
    """
    Append-only table of equally shaped float64 rows, read back as chunks of rows.

    ``spill``: every ``chunk`` rows (:data:`CHUNK` if None) go to a temporary
    file. Rows come one at a time (:meth:`append`) or as a block
    (:meth:`extend`), which is read back as one chunk of its own.
    """

    def __init__(self, width: int, spill: bool = False, chunk: int | None = None):
        self.width = width
        self._tail = []
        self._file = tempfile.TemporaryFile() if spill else None
        self._chunks = []               # (first row, rows, file offset or the block in memory)
        self._count = 0
        self._chunk = CHUNK if chunk is None else chunk

    def append(self, row) -> None:
        self._tail.append(row)
        if self._file is not None and len(self._tail) >= self._chunk:
            self._close_tail()

    def extend(self, block) -> None:
        """Append the rows of ``block`` (k, width) as one chunk."""
        self._close_tail()
        self._store(np.ascontiguousarray(block, dtype=float).reshape(-1, self.width))

    def _close_tail(self) -> None:
        if self._tail:
            block = np.array(self._tail, dtype=float).reshape(-1, self.width)
            self._tail = []
            self._store(block)

    def _store(self, block) -> None:
        if self._file is None:
            kept = block
        else:
            self._file.seek(0, 2)
            kept = self._file.tell()
            self._file.write(block.tobytes())
        self._chunks.append((self._count, len(block), kept))
        self._count += len(block)

    def __len__(self) -> int:
        return self._count + len(self._tail)

    @property
    def spilled(self) -> bool:
        """Return whether full chunks go to the temporary file."""
        return self._file is not None

    def chunks(self, reverse: bool = False):
        """Yield (first row index, rows (k, width)) of the chunks, in order or ``reverse``."""
        spans = list(self._chunks)
        if self._tail:
            spans.append((self._count, len(self._tail), None))
        for start, rows, kept in (reversed(spans) if reverse else spans):
            if kept is None:
                yield start, np.array(self._tail, dtype=float).reshape(rows, self.width)
            elif isinstance(kept, np.ndarray):
                yield start, kept
            else:
                self._file.seek(kept)
                block = np.frombuffer(self._file.read(rows * self.width * 8), dtype=float)
                yield start, block.reshape(rows, self.width)

    def close(self) -> None:
        """Delete the temporary file (if spilled); the table is unusable after."""
        if self._file is not None:
            self._file.close()


__all__ = ['CHUNK', 'StepArrays', 'StepLog']
