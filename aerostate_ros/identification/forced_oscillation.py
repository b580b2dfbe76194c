"""
τ1 and K(α) from forced-oscillation derivative tables (Goman & Khrabrov 1994, Eqs. 8, 12).

Pitch (Eq. 8), α = α1 + αs·sin ωt, q = α̇, k = ω·c/V, τ1 in c/V:

    in-phase:      C_α^fo(α, k)        = S(α) + K(α)·k²τ1/(1 + k²τ1²)
    out-of-phase:  (C_q + C_α̇)^fo(α, k) = C_att + K(α)/(1 + k²τ1²)

with S(α) = dC^st/dα and C_att = C_q^att + C_α̇^att. Roll (Eq. 12), rolling
sting at incidence α, β = φ·sin α, k = ω·b/V:

    out-of-phase:  (C_lp + C_lβ̇·sin α)^fo = C_lp^att + C_lβ̇^att·sin α + K_p(α)/(1 + ω²τ1²)

with ωτ1 = k·τ1·(c/b) when τ1 is in c/V. The roll in-phase derivative
carries K_β and τ3 as well (not one K_p), so, as in the paper's Fig. 5, only
the out-of-phase column is fitted for roll.

Unknowns: one τ1, one K(α) (and S(α) for pitch) per tabulated α, and the
attached-flow constants unless given. For fixed τ1 the model is linear in
all the others, so τ1 is started from a scan of the profiled residual
(variable projection) and then everything is refined together with
``scipy.optimize.least_squares``. The two columns are weighted by the
inverse of their own residual standard deviation (estimated from a first
fit), and the standard errors follow from the Jacobian at the optimum
(:mod:`aerostate_ros.identification.statistics`).
"""

from __future__ import annotations

from dataclasses import dataclass
import hashlib
import math
from pathlib import Path

from aerostate_ros.errors import AerostateError
from aerostate_ros.identification.statistics import estimate_from_jacobian, ParameterEstimate
from aerostate_ros.output_files import note_input
import numpy as np
from scipy.optimize import least_squares

COLUMNS = ('alpha_deg', 'reduced_frequency', 'in_phase', 'out_of_phase')
MOTIONS = ('pitch', 'roll')
# τ1 scan for the start value, in the table's time unit (c/V).
_TAU_SCAN = np.geomspace(1e-2, 1e3, 121)


@dataclass(frozen=True)
class ForcedOscillationTable:
    """Rows of (α [rad], k, in-phase, out-of-phase), as ``aerostate derivatives`` writes them."""

    alpha: np.ndarray
    reduced_frequency: np.ndarray
    in_phase: np.ndarray
    out_of_phase: np.ndarray
    source: str = 'table'
    sha256: str = ''

    @classmethod
    def read_csv(cls, path) -> 'ForcedOscillationTable':
        path = Path(path)
        note_input(path)
        if not path.is_file():
            raise AerostateError(f'{path}: table file not found')
        text = path.read_bytes()
        lines = text.decode('utf-8', errors='replace').splitlines()
        if not lines:
            raise AerostateError(f'{path}: empty file')
        header = [name.strip() for name in lines[0].split(',')]
        missing = [name for name in COLUMNS if name not in header]
        if missing:
            raise AerostateError(f"{path}: missing column(s) {', '.join(missing)} "
                                 f"(needs {', '.join(COLUMNS)})")
        rows = []
        for number, line in enumerate(lines[1:], start=2):
            if not line.strip():
                continue
            cells = line.split(',')
            try:
                values = [float(cells[header.index(name)]) for name in COLUMNS]
            except (ValueError, IndexError):
                raise AerostateError(f'{path}: line {number}: not {len(header)} numbers') from None
            if not all(math.isfinite(v) for v in values):
                raise AerostateError(f'{path}: line {number}: non-finite value')
            rows.append(values)
        if not rows:
            raise AerostateError(f'{path}: no data rows')
        data = np.array(rows)
        return cls(np.radians(data[:, 0]), data[:, 1], data[:, 2], data[:, 3],
                   source=str(path), sha256=hashlib.sha256(text).hexdigest())


@dataclass
class ForcedOscillationFit:
    """τ1 and the per-angle gains fitted to one table."""

    motion: str
    tau1: float
    tau1_standard_error: float
    alpha: np.ndarray                 # the table's distinct angles, rad
    gain: np.ndarray                  # K(α) (pitch) or K_p(α) (roll)
    gain_standard_error: np.ndarray
    static_slope: np.ndarray | None   # S(α) = dC^st/dα, pitch only
    static_slope_standard_error: np.ndarray | None
    attached: dict                    # name → (value, standard error or None if given)
    residual_std: dict                # column → residual standard deviation
    estimate: ParameterEstimate


# What a derivative table can hold: beyond these the fit's sums of squares overflow, and no
# wind-tunnel or model table comes near them.
TABLE_LIMITS = {'alpha_deg': 180.0, 'reduced_frequency': 100.0, 'in_phase': 1e6,
                'out_of_phase': 1e6}


def _check_table(table: ForcedOscillationTable, motion: str):
    if motion not in MOTIONS:
        raise AerostateError(f"motion: must be one of {', '.join(MOTIONS)}, got {motion!r}")
    columns = {'alpha_deg': np.degrees(table.alpha), 'reduced_frequency': table.reduced_frequency,
               'in_phase': table.in_phase, 'out_of_phase': table.out_of_phase}
    for name, limit in TABLE_LIMITS.items():
        worst = float(np.max(np.abs(columns[name])))
        if worst > limit:
            raise AerostateError(f'{table.source}: {name}: {worst:.6g} is out of range '
                                 f'(|value| <= {limit:g})')
    frequencies = np.unique(table.reduced_frequency)
    if np.any(frequencies < 0.0):
        raise AerostateError(f'{table.source}: reduced_frequency must not be negative')
    if np.count_nonzero(frequencies > 0.0) < 2:
        raise AerostateError(f'{table.source}: needs at least two distinct positive reduced '
                             f'frequencies to separate τ1 from K(α), has '
                             f'{np.count_nonzero(frequencies > 0.0)}')


class _Problem:
    """Residuals of Eq. 8 or 12 for θ = (τ1, K(α_i)…, [S(α_i)…], [attached…])."""

    def __init__(self, table, motion, attached, time_scale):
        self.table = table
        self.motion = motion
        self.time_scale = time_scale
        self.angles, self.index = np.unique(np.round(table.alpha, 12), return_inverse=True)
        self.n_alpha = len(self.angles)
        self.given_attached = attached
        if motion == 'pitch':
            self.attached_names = ('C_att',)
        else:
            self.attached_names = ('C_lp_att', 'C_lbeta_dot_att')
        self.fit_attached = attached is None
        self.weights = np.ones(2 if motion == 'pitch' else 1)

    @property
    def names(self):
        names = ['tau1'] + [f'K[{math.degrees(a):g} deg]' for a in self.angles]
        if self.motion == 'pitch':
            names += [f'S[{math.degrees(a):g} deg]' for a in self.angles]
        if self.fit_attached:
            names += list(self.attached_names)
        return tuple(names)

    def _attached_design(self):
        """Columns multiplying the attached constants in the out-of-phase rows."""
        if self.motion == 'pitch':
            return np.ones((len(self.table.alpha), 1))
        return np.column_stack((np.ones_like(self.table.alpha), np.sin(self.table.alpha)))

    def _given_attached_value(self):
        if self.fit_attached:
            return 0.0
        return float(self.given_attached)

    def design(self, tau1):
        """Linear model for fixed τ1: (A, b) with residual A·θ_lin − b, rows weighted."""
        t = self.table
        omega_tau = t.reduced_frequency * tau1 * self.time_scale
        lag = 1.0 / (1.0 + omega_tau ** 2)
        n = len(t.alpha)
        k_cols = np.zeros((n, self.n_alpha))
        k_cols[np.arange(n), self.index] = 1.0
        out_rows = k_cols * lag[:, None]
        blocks_out = [out_rows]
        targets_out = t.out_of_phase - self._given_attached_value()
        if self.motion == 'pitch':
            blocks_out.append(np.zeros((n, self.n_alpha)))
        if self.fit_attached:
            blocks_out.append(self._attached_design())
        rows = [np.hstack(blocks_out) * self.weights[-1]]
        targets = [targets_out * self.weights[-1]]
        if self.motion == 'pitch':
            in_rows = [k_cols * (omega_tau * omega_tau / tau1 * lag)[:, None], k_cols]
            if self.fit_attached:
                in_rows.append(np.zeros((n, 1)))
            rows.insert(0, np.hstack(in_rows) * self.weights[0])
            targets.insert(0, t.in_phase * self.weights[0])
        return np.vstack(rows), np.concatenate(targets)

    def residuals(self, theta):
        matrix, target = self.design(theta[0])
        return matrix @ theta[1:] - target

    def profiled(self, tau1):
        matrix, target = self.design(tau1)
        linear, *_ = np.linalg.lstsq(matrix, target, rcond=None)
        return linear, float(np.sum((matrix @ linear - target) ** 2))

    def column_residuals(self, theta):
        """Unweighted residuals per column (in-phase first for pitch)."""
        r = self.residuals(theta)
        n = len(self.table.alpha)
        columns = [r[i * n:(i + 1) * n] / w for i, w in enumerate(self.weights)]
        return dict(zip(('in_phase', 'out_of_phase') if self.motion == 'pitch'
                        else ('out_of_phase',), columns))


def fit_forced_oscillation(table: ForcedOscillationTable, motion: str = 'pitch',
                           attached: float | None = None,
                           time_scale: float = 1.0) -> ForcedOscillationFit:
    """
    Fit τ1 and K(α) (pitch, Eq. 8) or K_p(α) (roll, Eq. 12) to ``table``.

    ``attached`` fixes the attached-flow damping C_q^att + C_α̇^att (pitch) or
    C_lp^att (roll, with C_lβ̇^att = 0); None fits it. ``time_scale`` is the
    length ratio that turns the table's k into ω in the unit of τ1: 1 for
    pitch (both c/V), c/b for roll (k in V/b, τ1 in c/V).
    """
    _check_table(table, motion)
    if not (math.isfinite(time_scale) and time_scale > 0.0):
        raise AerostateError(f'time scale: must be positive, got {time_scale!r}')
    problem = _Problem(table, motion, attached, time_scale)
    theta = None
    for _ in range(2):                       # unweighted, then weighted by column noise
        costs = [problem.profiled(tau)[1] for tau in _TAU_SCAN]
        tau_start = float(_TAU_SCAN[int(np.argmin(costs))])
        linear, _ = problem.profiled(tau_start)
        start = np.concatenate(([tau_start], linear))
        lower = np.full(start.shape, -np.inf)
        lower[0] = 0.0
        solution = least_squares(problem.residuals, start, bounds=(lower, np.inf),
                                 x_scale='jac', method='trf')
        theta = solution.x
        spread = [float(np.std(r)) for r in problem.column_residuals(theta).values()]
        floor = 1e-12 * max(float(np.max(np.abs(table.out_of_phase))), 1.0)
        problem.weights = 1.0 / np.maximum(np.array(spread), floor)
    solution = least_squares(problem.residuals, theta, bounds=(lower, np.inf),
                             x_scale='jac', method='trf')
    theta = solution.x
    estimate = estimate_from_jacobian(problem.names, start, theta, solution.jac, solution.fun,
                                      checked=('tau1',))
    se = estimate.standard_errors
    n = problem.n_alpha
    gains = slice(1, 1 + n)
    slopes = slice(1 + n, 1 + 2 * n) if motion == 'pitch' else None
    if problem.fit_attached:
        offset = 1 + (2 * n if motion == 'pitch' else n)
        attached_values = {name: (float(theta[offset + i]), float(se[offset + i]))
                           for i, name in enumerate(problem.attached_names)}
    else:
        attached_values = {problem.attached_names[0]: (float(attached), None)}
    residual_std = {name: float(np.std(r)) for name, r in problem.column_residuals(theta).items()}
    return ForcedOscillationFit(
        motion=motion, tau1=float(theta[0]), tau1_standard_error=float(se[0]),
        alpha=problem.angles, gain=theta[gains].copy(), gain_standard_error=se[gains].copy(),
        static_slope=None if slopes is None else theta[slopes].copy(),
        static_slope_standard_error=None if slopes is None else se[slopes].copy(),
        attached=attached_values, residual_std=residual_std, estimate=estimate)


def fit_to_mapping(fit: ForcedOscillationFit, coefficient: str, table: ForcedOscillationTable,
                   time_unit: str) -> dict:
    """Return the YAML document ``aerostate identify-fo`` writes."""
    def floats(values):
        return [float(f'{v:.6g}') for v in values]

    result = {
        'motion': fit.motion,
        'coefficient': coefficient,
        'tau1': float(f'{fit.tau1:.6g}'),
        'tau1_standard_error': float(f'{fit.tau1_standard_error:.4g}'),
        'tau1_unit': time_unit,
        'alpha_deg': floats(np.degrees(fit.alpha)),
        'K': floats(fit.gain),
        'K_standard_error': floats(fit.gain_standard_error),
    }
    if fit.static_slope is not None:
        result['static_slope'] = floats(fit.static_slope)
        result['static_slope_standard_error'] = floats(fit.static_slope_standard_error)
    result['attached'] = {
        name: {'value': float(f'{value:.6g}'),
               'standard_error': None if se is None else float(f'{se:.4g}'),
               'fitted': se is not None}
        for name, (value, se) in fit.attached.items()}
    result['residual_std'] = {k: float(f'{v:.4g}') for k, v in fit.residual_std.items()}
    result['warnings'] = list(fit.estimate.warnings)
    return {
        'forced_oscillation_fit': result,
        'identification': {
            'method': ('forced-oscillation fit of Goman & Khrabrov (1994) Eq. '
                       + ('8' if fit.motion == 'pitch' else '12')
                       + ', scipy.optimize.least_squares, standard errors from the Jacobian'),
            'source': table.source,
            'source_sha256': table.sha256,
            'rows': int(len(table.alpha)),
            'reduced_frequencies': floats(np.unique(table.reduced_frequency)),
        },
    }


__all__ = ['COLUMNS', 'MOTIONS', 'ForcedOscillationFit', 'ForcedOscillationTable',
           'fit_forced_oscillation', 'fit_to_mapping']
