"""
Output-error identification of the flow-state parameters from recorded maneuvers.

The model (Goman & Khrabrov 1994, Eqs. 3, 9–14, :class:`~aerostate_ros.model.aircraft.Aircraft`)
is driven along the *measured* α(t), V(t), β(t), rates and controls of each
bag and its predicted C_Z, C_m, C_l are compared with the coefficients
reduced from the sensors (IMU + air data + the configuration's mass and
geometry, :func:`aerostate_ros.identification.maneuver.read_maneuver`). The
truth topics of a synthesized bag are never read. The free parameters θ
(a subset of τ1, τ2, a1, α*, blend_a, K_β, τ3) minimize, over the
coefficients c of ``fit`` (C_Z, C_m, C_l or a subset),

    Σ_bags Σ_c Σ_k (w_ck·(C_c^meas(t_k) − C_c^model(t_k; θ, b)))²

with ``scipy.optimize.least_squares``, together with nuisance parameters b
per bag (:data:`NUISANCE`): constant vane biases δα, δβ (the model is driven
with α_meas − δα, β_meas − δβ) and the accelerometer's z bias, which adds
m·b_z/(q̄S) to the reduced C_Z. Each would otherwise be charged to the flow
parameters.

α̇ and β̇ are the vane angles differentiated (Savitzky–Golay). The vane
noise, differentiated, enters the model through x0(α − τ2·α̇) and the roll
forcing β − τ3·β̇, and output error with noisy inputs is biased (errors in
variables). α̇: a cubic fit over ``ANGLE_RATE_WINDOW_S`` = 0.2 s, twice the
reduction's window. β̇: the local slope (a linear fit) over
``BETA_RATE_WINDOW_S`` = 0.4 s, as β changes slowly. How the windows were
chosen: ``doc/design.md``.

Weights: first each channel's spread about the start, then the first fit's
residual RMS over a moving ``VARIANCE_WINDOW_S`` (the dynamic-pressure noise
makes the C_Z noise grow as 1/q̄ along a maneuver). Standard errors come from
the Jacobian at the optimum with the Newey–West covariance of each bag's
residuals (:mod:`aerostate_ros.identification.statistics`): the sensor noise
is white at the IMU rate, but the reduction's smoothing and the noisy model
inputs make neighbouring residuals correlated and their variance uneven.

Simulation: the model's own exact first-order-hold step
(:meth:`RelaxationModel.step`) sample by sample, outputs evaluated
vectorized over the record. The fit runs on the IMU samples decimated to
at most ``FIT_RATE_HZ`` (the step is exact for any interval; the decimation
keeps the cost down and the residual correlation short); each maneuver's
notes say when the fit runs below the data's rate.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.identification.maneuver import (
    ANGLE_RATE_WINDOW_S,
    BETA_RATE_WINDOW_S,
    FIT_RATE_HZ,
    Maneuver,
    MEASURED_COEFFICIENTS,
    read_maneuver,
)
from aerostate_ros.identification.statistics import estimate_from_jacobian, ParameterEstimate
from aerostate_ros.model.aircraft import Aircraft
from aerostate_ros.model.base import INPUT_NAMES, Inputs
from aerostate_ros.model.config import build_model
import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.optimize import least_squares

# The coefficients the model predicts and the sensors measure; ``fit`` chooses which enter
# the cost (default all).
FITTED_COEFFICIENTS = MEASURED_COEFFICIENTS
VARIANCE_WINDOW_S = 1.0


@dataclass(frozen=True)
class Parameter:
    """A fittable parameter: its configuration key, and the factor from SI to the file's unit."""

    name: str
    key: str                 # dotted key in the configuration YAML
    file_scale: float        # file value = internal value · file_scale
    unit: str
    lower: float
    upper: float


DEG = math.pi / 180.0
PARAMETERS = {p.name: p for p in (
    Parameter('tau1', 'flow_state.tau1', 1.0, 'c/V', 1e-3, math.inf),
    Parameter('tau2', 'flow_state.tau2', 1.0, 'c/V', 0.0, math.inf),
    Parameter('a1', 'flow_state.x0.a1_per_rad', 1.0, '1/rad', 1e-3, math.inf),
    Parameter('alpha_star', 'flow_state.x0.alpha_star_deg', 1.0 / DEG, 'deg', -math.pi, math.pi),
    Parameter('blend_a', 'blend_a', 1.0, '', -1.0, 1.0),
    Parameter('K_beta', 'roll_vortex.K_beta', 1.0, '1/rad', -math.inf, math.inf),
    Parameter('tau3', 'roll_vortex.tau3', 1.0, 'c/V', 0.0, math.inf),
)}
DEFAULT_FREE = tuple(PARAMETERS)
# The coefficients each parameter moves: the roll vortex (Eq. 10) only C_l, the flow state x
# (Eq. 3) and the blend of the tables only the x-dependent C_Z and C_m.
MOVES = {name: ('C_l',) if name in ('K_beta', 'tau3') else ('C_Z', 'C_m')
         for name in PARAMETERS}


@dataclass(frozen=True)
class Nuisance:
    """A constant sensor bias fitted for each bag alongside the flow parameters."""

    name: str
    file_scale: float        # reported value = internal value · file_scale
    unit: str
    bound: float             # |value| ≤ bound, internal units
    channels: tuple          # indices into FITTED_COEFFICIENTS of what it moves


# A vane bias of 0.1° moves C_Z by ~0.006 and α* by as much; an accelerometer
# bias of 0.02 m/s² moves the reduced C_Z by m·b/(q̄S) ≈ 0.002 at q̄ = 3 kPa,
# 2–5 times the standard error of a bag's mean C_Z. Left to the flow
# parameters, either biases them. (A gyro bias of 0.05°/s moves C_m by ~1e-4;
# fitted, it came out at ±0.05–0.2°/s and changed no flow parameter by more
# than a tenth of its standard error, so it is not fitted.)
NUISANCE = (
    Nuisance('alpha_bias', 1.0 / DEG, 'deg', 5.0 * DEG, (0, 1, 2)),
    Nuisance('beta_bias', 1.0 / DEG, 'deg', 5.0 * DEG, (2,)),      # beta enters only C_l
    Nuisance('accel_bias_z', 1.0, 'm/s^2', 1.0, (0,)),
)


def config_value(data: dict, key: str):
    """Return the value at a dotted ``key`` of a configuration mapping."""
    node = data
    for part in key.split('.'):
        if not isinstance(node, dict) or part not in node:
            raise AerostateError(f'{key}: missing from the start configuration')
        node = node[part]
    return node


def set_config_value(data: dict, key: str, value: float):
    """Set the value at a dotted ``key`` (its parents exist) of a configuration mapping."""
    *parents, last = key.split('.')
    node = data
    for part in parents:
        node = node[part]
    node[last] = value


def parse_fit(text: str) -> tuple:
    """Comma-separated coefficients to fit, checked against :data:`FITTED_COEFFICIENTS`."""
    names = tuple(name.strip() for name in text.split(',') if name.strip())
    unknown = [name for name in names if name not in FITTED_COEFFICIENTS]
    if unknown or not names:
        raise AerostateError(f"--fit: unknown coefficient(s) {', '.join(unknown) or '(none)'}; "
                             f"choose from {', '.join(FITTED_COEFFICIENTS)}")
    if len(set(names)) != len(names):
        raise AerostateError('--fit: a coefficient is listed twice')
    return tuple(c for c in FITTED_COEFFICIENTS if c in names)


def default_free(fit=FITTED_COEFFICIENTS) -> tuple:
    """Return the parameters of :data:`DEFAULT_FREE` that move a coefficient of ``fit``."""
    return tuple(name for name in DEFAULT_FREE if set(MOVES[name]) & set(fit))


def check_free(free, fit) -> None:
    """Refuse a free parameter that moves no coefficient of ``fit`` (it cannot be fitted)."""
    for name in free:
        if not set(MOVES[name]) & set(fit):
            raise AerostateError(f"--free {name}: moves only {', '.join(MOVES[name])}, which "
                                 f"--fit {','.join(fit)} leaves out")


def parse_free(text: str) -> tuple:
    """Comma-separated parameter names, checked against :data:`PARAMETERS`."""
    names = tuple(name.strip() for name in text.split(',') if name.strip())
    unknown = [name for name in names if name not in PARAMETERS]
    if unknown or not names:
        raise AerostateError(f"--free: unknown parameter(s) {', '.join(unknown) or '(none)'}; "
                             f"choose from {', '.join(PARAMETERS)}")
    if len(set(names)) != len(names):
        raise AerostateError('--free: a parameter is listed twice')
    return names


def predict(model: Aircraft, maneuver: Maneuver, biases=None) -> np.ndarray:
    """
    (N, 3) C_Z, C_m, C_l the sensors would give along the maneuver (model from steady state).

    ``biases`` maps :data:`NUISANCE` names to values (internal units; absent
    ones are 0): the model is driven with the measured α − b_α and β − b_β,
    and an accelerometer bias adds m·b_z/(q̄·S) to the C_Z of the reduction
    (C_Z = m·f_z/(q̄·S)).
    """
    biases = biases or {}
    arrays = dict(maneuver.inputs)
    arrays['alpha'] = arrays['alpha'] - biases.get('alpha_bias', 0.0)
    arrays['beta'] = arrays['beta'] - biases.get('beta_bias', 0.0)
    inputs = [Inputs(*row) for row in zip(*(arrays[name].tolist() for name in INPUT_NAMES))]
    states = np.empty((len(maneuver.t), model.n_states))
    x = model.steady_state(inputs[0])
    states[0] = x
    for k in range(1, len(inputs)):
        x = model.step(x, inputs[k - 1], inputs[k], maneuver.t[k] - maneuver.t[k - 1])
        states[k] = x
    outputs = model.outputs(states.T, Inputs(**arrays))
    predicted = np.column_stack([outputs[name] for name in FITTED_COEFFICIENTS])
    predicted[:, 0] += (model.mass.mass_kg * biases.get('accel_bias_z', 0.0)
                        / (maneuver.dynamic_pressure * model.geometry.area_m2))
    return predicted


@dataclass
class OutputErrorFit:
    """The fitted configuration, the estimate and the per-bag residuals."""

    config: dict                    # start configuration with the fitted values
    estimate: ParameterEstimate     # internal units (rad, c/V)
    free: tuple
    maneuvers: list
    residual_std: np.ndarray        # (bags, 3): σ of C_Z, C_m, C_l residuals
    start_prediction: list
    fitted_prediction: list
    fit: tuple = FITTED_COEFFICIENTS    # the coefficients in the cost


class OutputErrorProblem:
    """Weighted residuals for θ = (free parameters…, each :data:`NUISANCE` bias for every bag…)."""

    def __init__(self, start_config: dict, maneuvers: list, free: tuple, source: str = 'start',
                 fit: tuple = FITTED_COEFFICIENTS):
        self.start_config = start_config
        self.maneuvers = maneuvers
        self.free = free
        self.source = source
        self.parameters = [PARAMETERS[name] for name in free]
        # the columns of FITTED_COEFFICIENTS in the cost, and the biases that move one of them
        self.fit = tuple(fit)
        self.channels = [FITTED_COEFFICIENTS.index(name) for name in self.fit]
        self.nuisance = tuple(n for n in NUISANCE if set(n.channels) & set(self.channels))
        # per bag, the weight of each residual: (C,) per coefficient or (N, C) per sample
        self.weights = [np.ones(len(self.channels)) for _ in maneuvers]
        self.on_evaluation = None

    @property
    def names(self) -> tuple:
        bags = range(1, len(self.maneuvers) + 1)
        return self.free + tuple(f'{n.name}[{b}]' for n in self.nuisance for b in bags)

    def start_vector(self) -> np.ndarray:
        flow = [float(config_value(self.start_config, p.key)) / p.file_scale
                for p in self.parameters]
        return np.concatenate((flow, np.zeros(len(self.nuisance) * len(self.maneuvers))))

    def config_for(self, theta) -> dict:
        data = copy.deepcopy(self.start_config)
        for p, value in zip(self.parameters, theta):
            set_config_value(data, p.key, float(value) * p.file_scale)
        return data

    def biases(self, theta) -> np.ndarray:
        """(bags, len(nuisance)): each bag's biases in :attr:`nuisance` order."""
        b = len(self.maneuvers)
        return np.reshape(theta[len(self.free):], (len(self.nuisance), b)).T

    def predictions(self, theta) -> list:
        model = build_model(self.config_for(theta), source=self.source)
        names = [n.name for n in self.nuisance]
        return [predict(model, m, dict(zip(names, biases)))
                for m, biases in zip(self.maneuvers, self.biases(theta))]

    def residual_blocks(self, theta) -> list:
        """Per bag, (N, 3) unweighted measured − predicted."""
        return [m.measured - p for m, p in zip(self.maneuvers, self.predictions(theta))]

    def residuals(self, theta) -> np.ndarray:
        if self.on_evaluation is not None:
            self.on_evaluation()
        blocks = self.residual_blocks(theta)
        return np.concatenate([(b[:, self.channels] * w).ravel(order='F')
                               for b, w in zip(blocks, self.weights)])

    def series(self) -> list:
        """Return per bag the (N, C) rows of :meth:`residuals`, per time step and coefficient."""
        out, offset = [], 0
        channels = np.arange(len(self.channels))
        for m in self.maneuvers:
            n = len(m.t)
            out.append(offset + np.arange(n)[:, None] + n * channels[None, :])
            offset += n * len(channels)
        return out

    def sparsity(self) -> np.ndarray:
        """
        Which residuals each parameter can move: a bag's biases only their channels of it.

        Lets ``least_squares`` perturb all bags' biases in one evaluation.
        """
        series = self.series()
        pattern = np.zeros((sum(rows.size for rows in series), len(self.names)))
        pattern[:, :len(self.free)] = 1.0
        column = len(self.free)
        for nuisance in self.nuisance:
            moved = [self.channels.index(c) for c in nuisance.channels if c in self.channels]
            for rows in series:
                pattern[rows[:, moved].ravel(), column] = 1.0
                column += 1
        return pattern

    def bounds(self):
        bias = np.repeat([n.bound for n in self.nuisance], len(self.maneuvers))
        return (np.concatenate(([p.lower for p in self.parameters], -bias)),
                np.concatenate(([p.upper for p in self.parameters], bias)))


def local_residual_sigma(t, block) -> np.ndarray:
    """(N, 3) RMS of each residual channel over a moving window of ``VARIANCE_WINDOW_S``."""
    samples = max(1, int(round(VARIANCE_WINDOW_S / float(np.median(np.diff(t))))))
    mean_square = uniform_filter1d(np.square(block), samples, axis=0, mode='nearest')
    return np.sqrt(np.maximum(mean_square, 1e-18))


def fit_output_error(start_config: dict, maneuvers: list, free=DEFAULT_FREE,
                     source: str = 'start', on_evaluation=None,
                     fit=FITTED_COEFFICIENTS) -> OutputErrorFit:
    """
    Fit ``free`` parameters of the aircraft configuration to the maneuvers (module docstring).

    ``fit``: the coefficients of :data:`FITTED_COEFFICIENTS` in the cost.
    """
    if not maneuvers:
        raise AerostateError('identify: no maneuvers to fit')
    check_free(free, fit)
    problem = OutputErrorProblem(start_config, maneuvers, tuple(free), source, fit)
    problem.on_evaluation = on_evaluation
    start = problem.start_vector()
    lower, upper = problem.bounds()
    if np.any(start < lower) or np.any(start > upper):
        raise AerostateError(f"{source}: a start value lies outside its parameter's bounds")
    start_blocks = problem.residual_blocks(start)
    theta, blocks = start, start_blocks
    # Weights: first each channel's spread about the start, then the first
    # fit's local residual σ (the C_Z noise goes as 1/q̄ along a maneuver).
    channels = problem.channels
    problem.weights = [1.0 / np.maximum(np.std(b[:, channels], axis=0), 1e-9) for b in blocks]
    for round_ in range(2):
        if round_:
            problem.weights = [1.0 / local_residual_sigma(m.t, b[:, channels])
                               for m, b in zip(maneuvers, blocks)]
        solution = least_squares(problem.residuals, theta, bounds=(lower, upper),
                                 x_scale='jac', method='trf', diff_step=1e-4,
                                 jac_sparsity=problem.sparsity(), tr_solver='lsmr',
                                 xtol=1e-10, ftol=1e-10, max_nfev=200)
        theta = solution.x
        blocks = problem.residual_blocks(theta)
    residual_std = np.array([[float(np.std(b[:, c])) for c in range(b.shape[1])] for b in blocks])
    jacobian = solution.jac.toarray() if hasattr(solution.jac, 'toarray') else solution.jac
    estimate = estimate_from_jacobian(problem.names, start, theta, jacobian, solution.fun,
                                      series=problem.series(), checked=problem.free,
                                      correlated=problem.free)
    start_prediction = [m.measured - b for m, b in zip(maneuvers, start_blocks)]
    fitted_prediction = [m.measured - b for m, b in zip(maneuvers, blocks)]
    return OutputErrorFit(problem.config_for(theta), estimate, problem.free, maneuvers,
                          residual_std, start_prediction, fitted_prediction, problem.fit)


def identification_block(fit: OutputErrorFit) -> dict:
    """Return the ``identification:`` metadata of the fitted configuration (not loaded)."""
    est = fit.estimate
    parameters = {}
    for i, name in enumerate(fit.free):
        p = PARAMETERS[name]
        parameters[name] = {
            'key': p.key, 'unit': p.unit,
            'start': float(f'{est.start[i] * p.file_scale:.6g}'),
            'estimate': float(f'{est.values[i] * p.file_scale:.6g}'),
            'standard_error': float(f'{est.standard_errors[i] * p.file_scale:.4g}'),
            'variance_inflation': float(f'{est.variance_inflation[i]:.4g}'),
        }
    n = len(fit.free)
    scales = {f'{nuisance.name}[{b}]': nuisance
              for nuisance in NUISANCE for b in range(1, len(fit.maneuvers) + 1)}
    biases = {name: {'unit': scales[name].unit,
                     'estimate': float(f'{est.values[n + i] * scales[name].file_scale:.4g}'),
                     'standard_error': float(
                         f'{est.standard_errors[n + i] * scales[name].file_scale:.3g}')}
              for i, name in enumerate(est.names[n:])}
    return {
        'method': ('output-error least squares (scipy.optimize.least_squares) of '
                   f"{', '.join(fit.fit)} reduced from the IMU, air data, dynamic pressure and "
                   'control surfaces, with a vane bias (alpha, beta) and an accelerometer bias '
                   '(z) per bag where they move a fitted coefficient; '
                   'standard errors from the Jacobian with the Newey-West (HAC) covariance of '
                   'the residuals of each bag (variance_inflation: over the white-residual '
                   'value)'),
        'fitted_coefficients': list(fit.fit),
        'parameters': parameters,
        'sensor_biases': biases,
        'correlation': {'order': list(fit.free),
                        'matrix': [[float(f'{v:.4f}') for v in row]
                                   for row in est.correlation[:n, :n]]},
        'bags': [{'path': m.source, 'sha256': m.sha256, 'recorded': m.description,
                  'duration_s': float(f'{m.duration_s:.4g}'), 'samples': int(len(m.t)),
                  'rates_hz': {topic: float(f'{rate:.4g}') for topic, rate in m.rates_hz.items()},
                  'fit_rate_hz': float(f'{m.fit_rate_hz:.4g}'), 'notes': list(m.notes),
                  'residual_std': dict(zip(FITTED_COEFFICIENTS,
                                           (float(f'{v:.4g}') for v in fit.residual_std[i])))}
                 for i, m in enumerate(fit.maneuvers)],
        'warnings': list(est.warnings),
    }


__all__ = ['ANGLE_RATE_WINDOW_S', 'BETA_RATE_WINDOW_S', 'DEFAULT_FREE', 'FITTED_COEFFICIENTS',
           'FIT_RATE_HZ', 'MOVES', 'Maneuver', 'NUISANCE', 'VARIANCE_WINDOW_S', 'Nuisance',
           'OutputErrorFit', 'OutputErrorProblem', 'PARAMETERS', 'Parameter', 'check_free',
           'config_value', 'default_free', 'fit_output_error', 'identification_block',
           'local_residual_sigma', 'parse_fit', 'parse_free', 'predict', 'read_maneuver',
           'set_config_value']
