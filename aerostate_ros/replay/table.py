"""
The estimates of a replay as columns of numbers, in memory or spilled to a temporary file.

:func:`estimate_columns` turns estimates into flat columns (SI units,
radians; name → array, one row per estimate). :class:`EstimateTable`
collects them a chunk of :data:`~aerostate_ros.estimation.spill.CHUNK`
estimates at a time (``chunk``); with ``spill`` each chunk goes to an anonymous
temporary file, column after column, so that a replay of an hour keeps one
chunk of estimates in memory, and a figure reads back only the columns it
uses. The CSV, summary and plot (:mod:`aerostate_ros.replay.report`) read
the table.

Columns: ``t``, ``alpha``, ``beta``, ``airspeed``, ``qbar``, ``alpha_dot``,
``beta_dot``; per flow state its value, ``_std`` and ``_rate``; ``margin``;
the online time constants and learned envelope corrections with their
``_std`` (when estimated); ``<C>_buffet_std`` per fused coefficient; the
predicted, measured (``_meas``) and quasi-steady (``_qs``) coefficients of
:data:`REPORTED_COEFFICIENTS`; ``_innovation`` and ``_test_ratio`` of every
fused coefficient and air-data measurement, ``_bias`` of every fused
coefficient; the row flags (:data:`~aerostate_ros.estimation.self_check.FLAG_COLUMNS`).
"""

from __future__ import annotations

import math
import tempfile

from aerostate_ros.estimation import self_check
from aerostate_ros.estimation import spill as spill_files
from aerostate_ros.model.aircraft import COEFFICIENTS
import numpy as np

REPORTED_COEFFICIENTS = ('C_Y', 'C_Z', 'C_l', 'C_m', 'C_n')


def _column(estimates, attribute):
    return np.array([getattr(e, attribute) for e in estimates], dtype=float)


def estimate_columns(estimates, fused) -> dict:
    """Return the module docstring's columns of ``estimates`` (``fused``: coefficient names)."""
    est = estimates
    out = {name: _column(est, name)
           for name in ('t', 'alpha', 'beta', 'airspeed', 'qbar', 'alpha_dot', 'beta_dot')}
    state = np.array([e.state for e in est])
    std = np.array([e.state_std for e in est])
    rate = np.array([e.state_rate for e in est])
    for i, name in enumerate(est[0].state_names):
        out[name] = state[:, i]
        out[f'{name}_std'] = std[:, i]
        out[f'{name}_rate'] = rate[:, i]
    out['margin'] = _column(est, 'margin')
    for name in est[0].time_constants:            # tau_online_std > 0
        out[name] = np.array([e.time_constants[name] for e in est])
        out[f'{name}_std'] = np.array([e.time_constant_std[name] for e in est])
    for name in est[0].table_corrections:         # table_corrections: learn
        out[name] = np.array([e.table_corrections[name] for e in est])
        out[f'{name}_std'] = np.array([e.table_correction_std[name] for e in est])
    for name in est[0].buffet_std:
        out[f'{name}_buffet_std'] = np.array([e.buffet_std.get(name, math.nan) for e in est])
    for suffix, attribute in (('', 'coefficients'), ('_meas', 'measured'),
                              ('_qs', 'quasi_steady')):
        values = np.array([getattr(e, attribute) for e in est])
        for name in REPORTED_COEFFICIENTS:
            out[f'{name}{suffix}'] = values[:, COEFFICIENTS.index(name)]
    for name in tuple(fused) + self_check.AIR_DATA_MEASUREMENTS:
        out[f'{name}_innovation'] = np.array([e.innovations.get(name, math.nan) for e in est],
                                             dtype=float)
        out[f'{name}_test_ratio'] = np.array([e.test_ratios.get(name, math.nan) for e in est],
                                             dtype=float)
    for name in fused:
        out[f'{name}_bias'] = np.array([e.biases.get(name, 0.0) for e in est], dtype=float)
    out.update({name: values.astype(float) for name, values in
                self_check.row_flags(est).items()})
    return out


class EstimateTable:
    """
    The columns of a run's estimates, appended one estimate at a time.

    ``fused``: the fused coefficient names. ``spill``: full chunks go to a
    temporary file (deleted when the table is); otherwise they stay in memory.
    ``table[name]`` is a whole column, :meth:`chunks` the table a chunk at a
    time.
    """

    def __init__(self, fused, spill: bool = False, chunk: int | None = None):
        self.fused = tuple(fused)
        self._state_names = ()
        self._names = None
        self._pending = []
        self._chunk = spill_files.CHUNK if chunk is None else chunk
        self._file = tempfile.TemporaryFile() if spill else None
        self._blocks = []               # (rows, offset in the file or the columns in memory)
        self._rows = 0

    @classmethod
    def of(cls, estimates, fused) -> 'EstimateTable':
        """Return the in-memory table of a list of estimates."""
        table = cls(fused)
        table.extend(estimates)
        return table

    def append(self, estimate) -> None:
        self._pending.append(estimate)
        if len(self._pending) >= self._chunk:
            self._store()

    def extend(self, estimates) -> None:
        for estimate in estimates:
            self.append(estimate)

    def _store(self) -> None:
        if not self._pending:
            return
        columns = estimate_columns(self._pending, self.fused)
        if self._names is None:
            self._names = tuple(columns)
            self._state_names = tuple(self._pending[0].state_names)
        rows = len(self._pending)
        self._pending = []
        self._rows += rows
        if self._file is None:
            self._blocks.append((rows, columns))
            return
        self._file.seek(0, 2)
        self._blocks.append((rows, self._file.tell()))
        for name in self._names:
            values = columns.get(name)
            values = np.full(rows, math.nan) if values is None else values
            self._file.write(np.ascontiguousarray(values, dtype=float).tobytes())

    def __len__(self) -> int:
        return self._rows + len(self._pending)

    @property
    def names(self) -> tuple:
        """Return the names of the columns (None before the first estimate)."""
        self._store()
        return self._names

    @property
    def state_names(self) -> tuple:
        """Return the flow-state names of the estimates."""
        self._store()
        return self._state_names

    def _block(self, rows, stored, names):
        if not isinstance(stored, int):
            return {name: stored[name] for name in names}
        out = {}
        for name in names:
            self._file.seek(stored + self._names.index(name) * rows * 8)
            out[name] = np.frombuffer(self._file.read(rows * 8), dtype=float)
        return out

    def chunks(self, names=None):
        """Yield dicts name → array of consecutive chunks of rows (``names``: all if None)."""
        names = self.names if names is None else tuple(names)
        for rows, stored in self._blocks:
            yield self._block(rows, stored, names)

    def __contains__(self, name) -> bool:
        return self.names is not None and name in self.names

    def __getitem__(self, name) -> np.ndarray:
        if name not in self:
            raise KeyError(name)
        return np.concatenate([chunk[name] for chunk in self.chunks((name,))])

    def get(self, name, default=None):
        return self[name] if name in self else default


__all__ = ['EstimateTable', 'REPORTED_COEFFICIENTS', 'estimate_columns']
