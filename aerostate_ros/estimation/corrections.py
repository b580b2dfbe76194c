"""
Corrections of the static envelopes C_1(α), C_2(α) learned in flight, and their prior.

The aircraft model's x-dependent coefficients (C_Z, C_m) blend two static
envelopes by the flow state (Goman & Khrabrov 1994, Eq. 14):

    C = C_1(α)·g(x) + C_2(α)·[1 − g(x)] + (rate and control terms)

A flight-test team has these envelopes from the tunnel, not exact. The
filter carries an additive correction of each envelope on a coarse α grid,
interpolated by hat functions h_k(α) (piecewise linear, Σ h_k = 1):

    C = [C_1(α) + Σ_k h_k(α)·c1_k]·g(x) + [C_2(α) + Σ_k h_k(α)·c2_k]·[1 − g(x)] + …

so that ∂C/∂c1_k = h_k(α)·g(x), ∂C/∂c2_k = h_k(α)·[1 − g(x)] and ∂C/∂x
gains Σ_k h_k(α)·(c1_k − c2_k)·g'(x). Each c is a random walk starting at
0 with the prior 1σ of the table it corrects: the configuration's
``table_std`` of it at α_k when it gives one (a configuration written by
:func:`corrected_configuration`), else its relative uncertainty times
|C_i(α_k)|; at least ``ABSOLUTE_FLOOR``. Carried as states, the
table uncertainty enters every innovation variance through P, with its
correlation over time and α, which a white measurement noise cannot
express: that is what keeps the filter's σ of x honest when the tables
are off. With the corrections ``frozen`` (values and covariance given,
no states) the same terms enter as constants and as added measurement
variance H_c·P_c·H_cᵀ (the smoother's pass over a finished flight).

What separates a correction from x (doc/design.md, "Estimator under model
error"): at one α, steady flight holds x at x0(α) and measures only the
blend c1_k·g0 + c2_k·(1 − g0); in a transient x moves away from x0(α) at
the same α and the measurement weighs c1_k and c2_k differently, and x
follows Eq. 3, so a residual that persists at an α whatever x does goes
into the corrections, one that follows α̇ into x.
"""

from __future__ import annotations

import bisect
import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.aircraft import blend, blend_slope
import numpy as np

# The envelopes of each correctable coefficient: (upper x = 1, lower x = 0) table names.
ENVELOPES = {'C_Z': ('C_Z1', 'C_Z2'), 'C_m': ('C_m1', 'C_m2')}
# Prior 1σ of a correction where the table itself is near zero.
ABSOLUTE_FLOOR = 1e-3


def correction_nodes(alpha_range, spacing: float) -> list:
    """α nodes (rad) every ``spacing`` rad over the tables' range, both ends included."""
    low, high = alpha_range
    if not (spacing > 0.0 and math.isfinite(low) and math.isfinite(high) and high > low):
        raise AerostateError('table corrections: need a finite alpha range and a positive '
                             'spacing')
    count = max(int(math.ceil((high - low) / spacing - 1e-9)), 1)
    return [low + (high - low) * k / count for k in range(count + 1)]


class EnvelopeCorrections:
    """
    Hat-function corrections of the envelopes of ``coefficients`` (``C_Z``, ``C_m``).

    ``relative_std`` maps each envelope table name (``C_Z1`` …) to its
    relative 1σ; ``random_walk`` is the density (1/√s) of each correction
    as a fraction of its prior 1σ. States, in order: for each coefficient,
    for each envelope, one per node (:attr:`names`).
    """

    def __init__(self, model, coefficients, nodes, relative_std: dict, random_walk: float):
        self.model = model
        self.coefficients = tuple(c for c in coefficients if c in ENVELOPES)
        self.nodes = [float(a) for a in nodes]
        self.tables = tuple(t for c in self.coefficients for t in ENVELOPES[c])
        k = len(self.nodes)
        self.size = k * len(self.tables)
        names, prior = [], []
        given = getattr(model, 'table_std', {})
        for table in self.tables:
            envelope = model.tables[table]
            for alpha in self.nodes:
                names.append(f'{table}_correction_{math.degrees(alpha):g}deg')
                std = (float(given[table](alpha)) if table in given
                       else relative_std[table] * abs(float(envelope(alpha))))
                prior.append(max(std, ABSOLUTE_FLOOR))
        self.names = tuple(names)
        self.prior_std = np.array(prior)
        self.random_walk = random_walk
        # Offset of each coefficient's (upper, lower) blocks in the correction vector.
        self._offset = {c: 2 * i * k for i, c in enumerate(self.coefficients)}

    @property
    def random_walk(self) -> float:
        return self._random_walk

    @random_walk.setter
    def random_walk(self, density: float) -> None:
        self._random_walk = float(density)
        self.process_variance = ((self.prior_std * self._random_walk) ** 2).tolist()

    def hats(self, alpha: float):
        """(i, w): h_i(α) = 1 − w, h_{i+1}(α) = w, every other h_k zero (clamped at the ends)."""
        nodes = self.nodes
        if alpha <= nodes[0]:
            return 0, 0.0
        if alpha >= nodes[-1]:
            return len(nodes) - 2, 1.0
        i = bisect.bisect_right(nodes, alpha) - 1
        return i, (alpha - nodes[i]) / (nodes[i + 1] - nodes[i])

    def columns(self, alpha: float) -> list:
        """Return the indices of the corrections that are nonzero at α (every table's)."""
        i, _ = self.hats(alpha)
        k = len(self.nodes)
        return [j * k + i + d for j in range(len(self.tables)) for d in (0, 1)]

    def terms(self, name: str, x: float, alpha: float, values):
        """
        Return (ΔC, ∂ΔC/∂x, [(index, ∂ΔC/∂c_index), …]) of coefficient ``name``.

        ``values`` is the correction vector (a list); a coefficient without envelopes has
        (0, 0, ()).
        """
        offset = self._offset.get(name)
        if offset is None:
            return 0.0, 0.0, ()
        i, w = self.hats(alpha)
        k = len(self.nodes)
        g = blend(x, self.model.blend_a)
        upper, lower = offset + i, offset + k + i
        d_upper = (1.0 - w) * values[upper] + w * values[upper + 1]
        d_lower = (1.0 - w) * values[lower] + w * values[lower + 1]
        delta = d_upper * g + d_lower * (1.0 - g)
        slope = (d_upper - d_lower) * blend_slope(x, self.model.blend_a)
        return delta, slope, ((upper, (1.0 - w) * g), (upper + 1, w * g),
                              (lower, (1.0 - w) * (1.0 - g)), (lower + 1, w * (1.0 - g)))

    def envelope_values(self, values, alpha) -> dict:
        """Corrected envelope tables at ``alpha`` (array): table name → values."""
        alpha = np.asarray(alpha, dtype=float)
        k = len(self.nodes)
        out = {}
        for j, table in enumerate(self.tables):
            nodes_values = np.asarray(values[j * k:(j + 1) * k], dtype=float)
            out[table] = (np.asarray(self.model.tables[table](alpha), dtype=float)
                          + np.interp(alpha, self.nodes, nodes_values))
        return out


def corrected_configuration(data: dict, corrections: EnvelopeCorrections, values,
                            covariance) -> dict:
    """
    Return the aircraft configuration ``data`` with its envelope tables corrected.

    Each corrected table becomes C_i(α_j) + Σ_k h_k(α_j)·c_k on its own α
    grid, with ``table_std`` (the corrections' posterior 1σ there,
    √(h·P·hᵀ)) beside it: the next flight's tables and prior. Where the
    flight did not reach, c stays at 0 with its prior 1σ.
    """
    out = {key: (dict(value) if isinstance(value, dict) else value)
           for key, value in data.items()}
    alpha = np.radians(np.asarray(data['tables']['alpha_deg'], dtype=float))
    k = len(corrections.nodes)
    eye = np.eye(k)
    hats = np.column_stack([np.interp(alpha, corrections.nodes, eye[i]) for i in range(k)])
    values = np.asarray(values, dtype=float)
    covariance = np.asarray(covariance, dtype=float)
    std = dict(out.get('table_std') or {})
    for j, table in enumerate(corrections.tables):
        block = slice(j * k, (j + 1) * k)
        corrected = np.asarray(data['tables'][table], dtype=float) + hats @ values[block]
        variance = np.einsum('ik,kl,il->i', hats, covariance[block, block], hats)
        out['tables'][table] = [round(float(v), 6) for v in corrected]
        std[table] = [round(float(v), 6) for v in np.sqrt(np.maximum(variance, 0.0))]
    out['table_std'] = std
    return out


class FrozenCorrections:
    """
    Corrections held at ``values``: constants of the measurement model.

    ``covariance`` (an array, or a mapping i → j → value over the ones
    used) gives their uncertainty, added to the measurement variance.
    """

    def __init__(self, corrections: EnvelopeCorrections, values, covariance):
        self.corrections = corrections
        self.values = [float(v) for v in values]
        self.covariance = (np.asarray(covariance, dtype=float).tolist()
                           if isinstance(covariance, np.ndarray) else covariance)

    def terms(self, name, x, alpha):
        """(ΔC, ∂ΔC/∂x, variance of ΔC) of coefficient ``name``."""
        delta, slope, columns = self.corrections.terms(name, x, alpha, self.values)
        covariance = self.covariance
        variance = sum(hi * hj * covariance[i][j] for i, hi in columns for j, hj in columns)
        return delta, slope, max(variance, 0.0)


__all__ = ['ENVELOPES', 'EnvelopeCorrections', 'FrozenCorrections', 'corrected_configuration',
           'correction_nodes']
