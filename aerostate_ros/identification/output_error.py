"""Output-error identification of the flow-state parameters from recorded maneuvers.

The model (Goman & Khrabrov 1994, Eqs. 3, 9–14, :class:`~aerostate_ros.model.aircraft.Aircraft`)
is driven along the *measured* α(t), V(t), β(t), rates and controls of each
bag and its predicted C_Z, C_m, C_l are compared with the coefficients
reduced from the sensors (IMU + air data + the configuration's mass and
geometry, :func:`aerostate_ros.sim.consistency.measured_coefficients`). The
truth topics of a synthesized bag are never read. The free parameters θ
(a subset of τ1, τ2, a1, α*, blend_a, K_β, τ3) minimize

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
reduction's window (over 0.1 s: τ3 −4%, blend_a +6% in the calibration);
the pitch-ups' α̇ is then distorted by < 0.001 rad/s RMS (a cubic over
0.3 s, tried over 20 seeds, took a1's mean z from +0.50 to +0.33 but τ2's
and blend_a's coverage down to 85% and 90%: not adopted). β̇: the local slope (a linear fit) over
``BETA_RATE_WINDOW_S`` = 0.4 s. β changes slowly (the roll oscillation's
β̇ is 0.055 rad/s RMS): on it the cubic fit over 0.2 s leaves 0.022 rad/s
of noise, the slope over 0.4 s 0.0034 rad/s with 0.0007 rad/s distortion
(against the truth of a synthesized bag); τ3 moved from −1.6% to +0.9% on
the calibration's first seeds, as with the true β̇ (+1.2%).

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
``FIT_RATE_HZ`` (the step is exact for any interval; the decimation keeps
the cost down and the residual correlation short).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
import hashlib
import math
from pathlib import Path

from aerostate_ros import records
from aerostate_ros.bag import BagReader
from aerostate_ros.errors import AerostateError
from aerostate_ros.identification.statistics import estimate_from_jacobian, ParameterEstimate
from aerostate_ros.inputs import record_problem
from aerostate_ros.model.aircraft import Aircraft, COEFFICIENTS
from aerostate_ros.model.base import INPUT_NAMES, Inputs
from aerostate_ros.model.config import build_model
from aerostate_ros.sim.consistency import DEFAULT_WINDOW_S, measured_coefficients, smooth
import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.optimize import least_squares

FITTED_COEFFICIENTS = ('C_Z', 'C_m', 'C_l')
FIT_RATE_HZ = 50.0
ANGLE_RATE_WINDOW_S = 0.2
BETA_RATE_WINDOW_S = 0.4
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
    Nuisance('beta_bias', 1.0 / DEG, 'deg', 5.0 * DEG, (0, 1, 2)),
    Nuisance('accel_bias_z', 1.0, 'm/s^2', 1.0, (0,)),
)


def config_value(data: dict, key: str):
    """The value at a dotted ``key`` of a configuration mapping."""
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


@dataclass
class Maneuver:
    """One bag reduced to the model's inputs and the measured coefficients, on the fit grid."""

    source: str
    sha256: str
    description: str
    t: np.ndarray
    inputs: dict               # input name → (N,) array (the fields of Inputs)
    measured: np.ndarray       # (N, 3): C_Z, C_m, C_l
    dynamic_pressure: np.ndarray   # (N,) q̄ at the CG, Pa

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])


def _sensor_records(path, settings, remaps):
    """(air data, dynamic pressure, IMU, controls, metadata) records of a bag's inputs, read
    through the input registry's converters (topics, frames and joint names of
    ``settings``)."""
    from aerostate_ros.estimation.validation import InputValidator
    from aerostate_ros.inputs import read_records

    validator = InputValidator(settings)
    with BagReader(path) as reader:
        metadata = reader.metadata()
        records_in = read_records(reader, validator, remaps, source=str(path))
    streams = {kind: [] for kind in (records.AirData, records.DynamicPressure,
                                     records.ImuSample, records.Controls)}
    for record in records_in:
        if type(record) in streams and record_problem(record, validator.limits) is None:
            streams[type(record)].append(record)
    air, pressure, imu, controls = streams.values()
    for name, stream in (('air_data', air), ('imu', imu), ('controls', controls)):
        if len(stream) < 20:
            raise AerostateError(f'{path}: input {name} has {len(stream)} usable messages, '
                                 f'too few to fit')
    return air, pressure, imu, controls, metadata


def read_maneuver(path, model: Aircraft, fit_rate_hz: float = FIT_RATE_HZ, settings=None,
                  remaps=()) -> Maneuver:
    """
    Reduce a bag's sensor topics (not its truth) to model inputs and measured coefficients.

    The instruments are those of the estimator parameters ``settings``
    (default: the packaged ones): topics (after ``remaps``), frames, joint
    names, the air-data head's and the IMU's lever arms, and the density
    that gives the dynamic pressure when the bag has none.
    """
    from aerostate_ros.estimation.kinematics import specific_force_at_cg
    from aerostate_ros.estimation.settings import EstimatorSettings

    path = Path(path)
    if not path.is_file():
        raise AerostateError(f'{path}: bag not found')
    settings = EstimatorSettings.default() if settings is None else settings
    air, pressure, imu, controls, metadata = _sensor_records(path, settings, remaps)

    t_imu = np.array([s.t for s in imu])
    gyro = np.array([s.angular_velocity for s in imu])
    accel = np.array([s.linear_acceleration for s in imu])
    arm = np.asarray(settings.imu_lever_arm_m, dtype=float)
    if arm.any():
        gyro_dot = smooth(t_imu, gyro, DEFAULT_WINDOW_S, deriv=1)
        accel = np.array([specific_force_at_cg(f, w, wd, arm)
                          for f, w, wd in zip(accel, gyro, gyro_dot)])
    t_air = np.array([s.t for s in air])
    velocity = np.array([s.velocity for s in air])
    if pressure:
        t_q = np.array([s.t for s in pressure])
        qbar = np.interp(t_air, t_q, [s.pascal for s in pressure])
    else:     # q̄ = ½ρV² at the head, with the parameters' density
        qbar = 0.5 * settings.density_kgpm3 * np.sum(velocity ** 2, axis=1)
    reduced = measured_coefficients(t_imu, gyro, accel, t_air, velocity, qbar, model.geometry,
                                    model.mass, settings.air_data_lever_arm_m)
    alpha_dot = smooth(t_imu, reduced.alpha, ANGLE_RATE_WINDOW_S, deriv=1)
    beta_dot = smooth(t_imu, reduced.beta, BETA_RATE_WINDOW_S, deriv=1, polyorder=1)
    t_c = np.array([c.t for c in controls])
    surfaces = {name: np.interp(t_imu, t_c, [getattr(c, name) for c in controls])
                for name in records.CONTROL_NAMES}

    # Both ends lose the filters' edge fits (at least half of each window).
    edge = max(ANGLE_RATE_WINDOW_S, 0.5 * BETA_RATE_WINDOW_S)
    start, stop = t_imu[0] + edge, t_imu[-1] - edge
    imu_rate_hz = 1.0 / float(np.median(np.diff(t_imu)))     # measured, not assumed
    stride = max(1, int(round(imu_rate_hz / fit_rate_hz)))
    keep = np.flatnonzero((t_imu >= start) & (t_imu <= stop))[::stride]
    fields = dict(alpha=reduced.alpha, airspeed=reduced.airspeed, alpha_dot=alpha_dot,
                  beta=reduced.beta, beta_dot=beta_dot, p=reduced.rates[:, 0],
                  q=reduced.rates[:, 1], r=reduced.rates[:, 2], **surfaces)
    arrays = {name: np.asarray(fields[name], dtype=float)[keep] for name in INPUT_NAMES}
    columns = [COEFFICIENTS.index(name) for name in FITTED_COEFFICIENTS]
    description = ', '.join(f'{k} {metadata[k]}' for k in ('preset', 'seed') if k in metadata)
    return Maneuver(str(path), hashlib.sha256(path.read_bytes()).hexdigest(), description,
                    t_imu[keep], arrays, reduced.coefficients[keep][:, columns],
                    reduced.dynamic_pressure[keep])


def predict(model: Aircraft, maneuver: Maneuver, biases=None) -> np.ndarray:
    """(N, 3) C_Z, C_m, C_l the sensors would give along the maneuver (model from steady state).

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


class OutputErrorProblem:
    """Weighted residuals for θ = (free parameters…, each :data:`NUISANCE` bias for every bag…)."""

    def __init__(self, start_config: dict, maneuvers: list, free: tuple, source: str = 'start'):
        self.start_config = start_config
        self.maneuvers = maneuvers
        self.free = free
        self.source = source
        self.parameters = [PARAMETERS[name] for name in free]
        # per bag, the weight of each residual: (3,) per coefficient or (N, 3) per sample
        self.weights = [np.ones(len(FITTED_COEFFICIENTS)) for _ in maneuvers]
        self.on_evaluation = None

    @property
    def names(self) -> tuple:
        bags = range(1, len(self.maneuvers) + 1)
        return self.free + tuple(f'{n.name}[{b}]' for n in NUISANCE for b in bags)

    def start_vector(self) -> np.ndarray:
        flow = [float(config_value(self.start_config, p.key)) / p.file_scale
                for p in self.parameters]
        return np.concatenate((flow, np.zeros(len(NUISANCE) * len(self.maneuvers))))

    def config_for(self, theta) -> dict:
        data = copy.deepcopy(self.start_config)
        for p, value in zip(self.parameters, theta):
            set_config_value(data, p.key, float(value) * p.file_scale)
        return data

    def biases(self, theta) -> np.ndarray:
        """(bags, len(NUISANCE)): each bag's biases in :data:`NUISANCE` order."""
        b = len(self.maneuvers)
        return np.reshape(theta[len(self.free):], (len(NUISANCE), b)).T

    def predictions(self, theta) -> list:
        model = build_model(self.config_for(theta), source=self.source)
        names = [n.name for n in NUISANCE]
        return [predict(model, m, dict(zip(names, biases)))
                for m, biases in zip(self.maneuvers, self.biases(theta))]

    def residual_blocks(self, theta) -> list:
        """Per bag, (N, 3) unweighted measured − predicted."""
        return [m.measured - p for m, p in zip(self.maneuvers, self.predictions(theta))]

    def residuals(self, theta) -> np.ndarray:
        if self.on_evaluation is not None:
            self.on_evaluation()
        blocks = self.residual_blocks(theta)
        return np.concatenate([(b * w).ravel(order='F') for b, w in zip(blocks, self.weights)])

    def series(self) -> list:
        """Per bag, the (N, 3) rows of :meth:`residuals` at each time step and coefficient."""
        out, offset = [], 0
        channels = np.arange(len(FITTED_COEFFICIENTS))
        for m in self.maneuvers:
            n = len(m.t)
            out.append(offset + np.arange(n)[:, None] + n * channels[None, :])
            offset += n * len(channels)
        return out

    def sparsity(self) -> np.ndarray:
        """Which residuals each parameter can move: a bag's biases only their channels of it.

        Lets ``least_squares`` perturb all bags' biases in one evaluation.
        """
        series = self.series()
        pattern = np.zeros((sum(rows.size for rows in series), len(self.names)))
        pattern[:, :len(self.free)] = 1.0
        column = len(self.free)
        for nuisance in NUISANCE:
            for rows in series:
                pattern[rows[:, list(nuisance.channels)].ravel(), column] = 1.0
                column += 1
        return pattern

    def bounds(self):
        bias = np.repeat([n.bound for n in NUISANCE], len(self.maneuvers))
        return (np.concatenate(([p.lower for p in self.parameters], -bias)),
                np.concatenate(([p.upper for p in self.parameters], bias)))


def local_residual_sigma(t, block) -> np.ndarray:
    """(N, 3) RMS of each residual channel over a moving window of ``VARIANCE_WINDOW_S``."""
    samples = max(1, int(round(VARIANCE_WINDOW_S / float(np.median(np.diff(t))))))
    mean_square = uniform_filter1d(np.square(block), samples, axis=0, mode='nearest')
    return np.sqrt(np.maximum(mean_square, 1e-18))


def fit_output_error(start_config: dict, maneuvers: list, free=DEFAULT_FREE,
                     source: str = 'start', on_evaluation=None) -> OutputErrorFit:
    """Fit ``free`` parameters of the aircraft configuration to the maneuvers (module docstring)."""
    if not maneuvers:
        raise AerostateError('identify: no maneuvers to fit')
    problem = OutputErrorProblem(start_config, maneuvers, tuple(free), source)
    problem.on_evaluation = on_evaluation
    start = problem.start_vector()
    lower, upper = problem.bounds()
    if np.any(start < lower) or np.any(start > upper):
        raise AerostateError(f"{source}: a start value lies outside its parameter's bounds")
    start_blocks = problem.residual_blocks(start)
    theta, blocks = start, start_blocks
    # Weights: first each channel's spread about the start, then the first
    # fit's local residual σ (the C_Z noise goes as 1/q̄ along a maneuver).
    problem.weights = [1.0 / np.maximum(np.std(b, axis=0), 1e-9) for b in blocks]
    for round_ in range(2):
        if round_:
            problem.weights = [1.0 / local_residual_sigma(m.t, b)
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
                          residual_std, start_prediction, fitted_prediction)


def identification_block(fit: OutputErrorFit) -> dict:
    """The ``identification:`` metadata the fitted configuration carries (the loader ignores it)."""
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
        'method': ('output-error least squares (scipy.optimize.least_squares) of C_Z, C_m, C_l '
                   'reduced from imu, air_data, air_data/dynamic_pressure and control_surfaces, '
                   'with a vane bias (alpha, beta) and an accelerometer bias (z) per bag; '
                   'standard errors from the Jacobian with the Newey-West (HAC) covariance of '
                   'the residuals of each bag (variance_inflation: over the white-residual '
                   'value)'),
        'parameters': parameters,
        'sensor_biases': biases,
        'correlation': {'order': list(fit.free),
                        'matrix': [[float(f'{v:.4f}') for v in row]
                                   for row in est.correlation[:n, :n]]},
        'bags': [{'path': m.source, 'sha256': m.sha256, 'recorded': m.description,
                  'duration_s': float(f'{m.duration_s:.4g}'), 'samples': int(len(m.t)),
                  'residual_std': dict(zip(FITTED_COEFFICIENTS,
                                           (float(f'{v:.4g}') for v in fit.residual_std[i])))}
                 for i, m in enumerate(fit.maneuvers)],
        'warnings': list(est.warnings),
    }


__all__ = ['ANGLE_RATE_WINDOW_S', 'BETA_RATE_WINDOW_S', 'DEFAULT_FREE', 'FITTED_COEFFICIENTS',
           'FIT_RATE_HZ', 'Maneuver', 'NUISANCE', 'VARIANCE_WINDOW_S', 'Nuisance', 'OutputErrorFit',
           'OutputErrorProblem', 'PARAMETERS', 'Parameter', 'config_value', 'fit_output_error',
           'identification_block', 'local_residual_sigma', 'parse_free', 'predict', 'read_maneuver', 'set_config_value']
