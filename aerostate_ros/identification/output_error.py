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
    """
    A fittable parameter: its configuration key, and the factor from SI to the file's unit.

    ``index`` selects one entry of a list (an envelope table's value at one
    α node); ``screen`` is the change of the parameter whose effect on the
    weighted residuals decides whether the data excite it
    (:data:`EXCITATION`).
    """

    name: str
    key: str                 # dotted key in the configuration YAML
    file_scale: float        # file value = internal value · file_scale
    unit: str
    lower: float
    upper: float
    screen: float = 0.1      # relative to |start| when relative, else absolute
    relative: bool = True
    index: int | None = None


DEG = math.pi / 180.0
PARAMETERS = {p.name: p for p in (
    Parameter('tau1', 'flow_state.tau1', 1.0, 'c/V', 1e-3, math.inf),
    Parameter('tau2', 'flow_state.tau2', 1.0, 'c/V', 0.0, math.inf),
    Parameter('a1', 'flow_state.x0.a1_per_rad', 1.0, '1/rad', 1e-3, math.inf),
    Parameter('alpha_star', 'flow_state.x0.alpha_star_deg', 1.0 / DEG, 'deg', -math.pi, math.pi,
              screen=1.0 * DEG, relative=False),
    Parameter('blend_a', 'blend_a', 1.0, '', -1.0, 1.0, screen=0.05, relative=False),
    Parameter('K_beta', 'roll_vortex.K_beta', 1.0, '1/rad', -math.inf, math.inf),
    Parameter('tau3', 'roll_vortex.tau3', 1.0, 'c/V', 0.0, math.inf),
)}
DEFAULT_FREE = tuple(PARAMETERS)
# The static envelopes whose values at the α nodes of tables.alpha_deg can be
# fitted, as env_<table>@<alpha_deg> (Goman & Khrabrov 1994, Eq. 14).
ENVELOPE_TABLES = ('C_Z1', 'C_Z2', 'C_m1', 'C_m2')
# An envelope node is screened with a change of this fraction of its table's largest |value|.
ENVELOPE_SCREEN = 0.01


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


def config_value(data: dict, key: str, index: int | None = None):
    """Return the value at a dotted ``key`` of a configuration mapping (``index``: of a list)."""
    node = data
    for part in key.split('.'):
        if not isinstance(node, dict) or part not in node:
            raise AerostateError(f'{key}: missing from the start configuration')
        node = node[part]
    return node if index is None else node[index]


def set_config_value(data: dict, key: str, value: float, index: int | None = None):
    """Set the value at a dotted ``key`` (its parents exist) of a configuration mapping."""
    *parents, last = key.split('.')
    node = data
    for part in parents:
        node = node[part]
    if index is None:
        node[last] = value
    else:
        node[last][index] = value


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


def moves(name: str) -> tuple:
    """Return the coefficients that a parameter changes (for an envelope node, its table)."""
    if name.startswith('env_'):
        return (name[len('env_'):len('env_') + 3],)
    return MOVES[name]


def check_free(free, fit) -> None:
    """Refuse a free parameter that moves no coefficient of ``fit`` (it cannot be fitted)."""
    for name in free:
        if not set(moves(name)) & set(fit):
            raise AerostateError(f"--free {name}: moves only {', '.join(moves(name))}, which "
                                 f"--fit {','.join(fit)} leaves out")


def envelope_parameter(name: str, start_config: dict) -> Parameter:
    """
    Return the parameter ``env_<table>@<alpha_deg>``: the value of an envelope at one node.

    The node must be a point of the start configuration's ``tables.alpha_deg``.
    """
    table, _, where = name[len('env_'):].partition('@')
    if table not in ENVELOPE_TABLES:
        raise AerostateError(f'--free: {name}: the envelope must be one of '
                             f"{', '.join(ENVELOPE_TABLES)}")
    grid = [float(a) for a in config_value(start_config, 'tables.alpha_deg')]
    try:
        alpha = float(where)
    except ValueError:
        raise AerostateError(f'--free: {name}: {where!r} is not an angle in degrees') from None
    matches = [i for i, a in enumerate(grid) if abs(a - alpha) < 1e-9]
    if not matches:
        raise AerostateError(f'--free: {name}: {alpha:g} deg is not a node of tables.alpha_deg '
                             f"({', '.join(f'{a:g}' for a in grid)})")
    values = [float(v) for v in config_value(start_config, f'tables.{table}')]
    scale = ENVELOPE_SCREEN * max(max(abs(v) for v in values), 1e-3)
    return Parameter(name, f'tables.{table}', 1.0, '', -math.inf, math.inf, screen=scale,
                     relative=False, index=matches[0])


def parameter(name: str, start_config: dict) -> Parameter:
    """Return the parameter called ``name``: of :data:`PARAMETERS`, or an envelope node."""
    if name in PARAMETERS:
        return PARAMETERS[name]
    if name.startswith('env_'):
        return envelope_parameter(name, start_config)
    raise AerostateError(f'--free: unknown parameter(s) {name}; choose from '
                         f"{', '.join(PARAMETERS)} or env_<table>@<alpha_deg>, "
                         f"env_<table>@*, env@* (<table> one of {', '.join(ENVELOPE_TABLES)})")


def parse_free(text: str, start_config: dict | None = None) -> tuple:
    """
    Return (names, covered_only) from comma-separated parameter names.

    ``env_<table>@*`` stands for every node of that table, ``env@*`` for
    every node of the four envelopes; those nodes are ``covered_only``: kept
    only where the data excite them. Needs ``start_config`` for envelopes.
    """
    items = [name.strip() for name in text.split(',') if name.strip()]
    if not items:
        raise AerostateError('--free: unknown parameter(s) (none); choose from '
                             + ', '.join(PARAMETERS))
    names, covered_only = [], set()
    for item in items:
        if item.endswith('@*') and item.startswith('env'):
            tables = ENVELOPE_TABLES if item == 'env@*' else (item[len('env_'):-2],)
            if start_config is None or any(t not in ENVELOPE_TABLES for t in tables):
                parameter(item[:-2] + '@0', start_config or {'tables': {}})
            grid = config_value(start_config, 'tables.alpha_deg')
            expanded = [f'env_{t}@{float(a):g}' for t in tables for a in grid]
            names += expanded
            covered_only.update(expanded)
        else:
            if item.startswith('env_') and start_config is None:
                raise AerostateError(f'--free: {item}: needs the start configuration')
            parameter(item, start_config)
            names.append(item)
    if len(set(names)) != len(names):
        raise AerostateError('--free: a parameter is listed twice')
    return tuple(names), frozenset(covered_only)


def _driven_inputs(maneuver: Maneuver, biases: dict) -> dict:
    arrays = dict(maneuver.inputs)
    arrays['alpha'] = arrays['alpha'] - biases.get('alpha_bias', 0.0)
    arrays['beta'] = arrays['beta'] - biases.get('beta_bias', 0.0)
    return arrays


def simulate_states(model: Aircraft, maneuver: Maneuver, biases=None) -> np.ndarray:
    """Return the (N, n_states) flow states along the maneuver, from the steady state."""
    arrays = _driven_inputs(maneuver, biases or {})
    inputs = [Inputs(*row) for row in zip(*(arrays[name].tolist() for name in INPUT_NAMES))]
    states = np.empty((len(maneuver.t), model.n_states))
    x = model.steady_state(inputs[0])
    states[0] = x
    for k in range(1, len(inputs)):
        x = model.step(x, inputs[k - 1], inputs[k], maneuver.t[k] - maneuver.t[k - 1])
        states[k] = x
    return states


def predict(model: Aircraft, maneuver: Maneuver, biases=None, states=None) -> np.ndarray:
    """
    Return the (N, 3) C_Z, C_m, C_l the sensors would give along the maneuver.

    The model starts from its steady state. ``biases`` maps :data:`NUISANCE`
    names to values (internal units; absent ones are 0): the model is driven
    with the measured α − b_α and β − b_β, and an accelerometer bias adds
    m·b_z/(q̄·S) to the C_Z of the reduction (C_Z = m·f_z/(q̄·S)). ``states``
    are :func:`simulate_states` of the same model and biases, if known.
    """
    biases = biases or {}
    if states is None:
        states = simulate_states(model, maneuver, biases)
    outputs = model.outputs(states.T, Inputs(**_driven_inputs(maneuver, biases)))
    predicted = np.column_stack([outputs[name] for name in FITTED_COEFFICIENTS])
    predicted[:, 0] += (model.mass.mass_kg * biases.get('accel_bias_z', 0.0)
                        / (maneuver.dynamic_pressure * model.geometry.area_m2))
    return predicted


# Excitation: a parameter (or a bag's channel) counts as excited by the data
# when changing it by its screening step moves the weighted residuals (unit
# variance each) by at least this norm; otherwise it is held at its start
# value (the channel: left out of the cost), since the data cannot determine it.
EXCITATION = 3.0
# Smoothness prior of fitted envelope nodes: the second difference of the
# corrections (fit − start) of three neighbouring nodes, over this fraction of
# the table's largest |value|, is one more unit-variance residual.
SMOOTHNESS_PRIOR = 0.05
# Global stage: the start is replaced by the best of a grid of (α*, τ1, a1)
# over the data's α range; local fits run from the best few of them.
GLOBAL_ALPHA_STAR_POINTS = 7
GLOBAL_TAU1_FACTORS = (0.5, 0.7, 1.0, 1.4, 2.0)
GLOBAL_A1_FACTORS = (0.6, 1.0, 1.6)
GLOBAL_CANDIDATES = 2
# Checks: α* within this margin of the data's α range; x must vary by at least
# MIN_X_RANGE along the data; a parameter within BOUND_TOLERANCE (relative) of
# a finite bound is at it.
ALPHA_STAR_MARGIN = 5.0 * DEG
# Screening steps of the sensor biases (internal units).
NUISANCE_SCREEN = {'alpha_bias': 0.1 * DEG, 'beta_bias': 0.1 * DEG, 'accel_bias_z': 0.02}
MIN_X_RANGE = 0.2
BOUND_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Check:
    """One check of a fit: its name, whether it passed, and what was found."""

    name: str
    passed: bool
    detail: str


@dataclass
class OutputErrorFit:
    """The fitted configuration, the estimate, the per-bag residuals and the checks."""

    config: dict                    # start configuration with the fitted values
    estimate: ParameterEstimate     # internal units (rad, c/V)
    free: tuple                     # the fitted parameters (the excited ones of those asked)
    maneuvers: list
    residual_std: np.ndarray        # (bags, 3): σ of C_Z, C_m, C_l residuals
    start_prediction: list
    fitted_prediction: list
    fit: tuple = FITTED_COEFFICIENTS    # the coefficients in the cost
    parameters: list = None         # Parameter of each name in free
    not_excited: tuple = ()         # asked for but held at the start: the data do not excite them
    dropped_channels: tuple = ()    # (bag number, coefficient) left out of the cost
    checks: tuple = ()
    global_stage: dict = None

    @property
    def failed_checks(self) -> list:
        return [c for c in self.checks if not c.passed]


class OutputErrorProblem:
    """
    Weighted residuals for θ = (free parameters…, each :data:`NUISANCE` bias for every bag…).

    ``active`` (default all) selects the entries of θ that are fitted; the
    others stay at :meth:`start_vector`'s values. Residuals are those of the
    data (weighted) followed by the smoothness prior of the envelope nodes.
    """

    def __init__(self, start_config: dict, maneuvers: list, free: tuple, source: str = 'start'):
        self.start_config = start_config
        self.maneuvers = maneuvers
        self.free = tuple(free)
        self.source = source
        self.parameters = [parameter(name, start_config) for name in self.free]
        # per bag, the weight of each residual: (3,) per coefficient or (N, 3) per sample
        self.weights = [np.ones(len(FITTED_COEFFICIENTS)) for _ in maneuvers]
        self.on_evaluation = None
        self.active = np.arange(len(self.names))
        self.base = self.start_vector()
        self._cache = [None] * len(maneuvers)
        self._prior_rows = self._smoothness_rows()

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state['on_evaluation'] = None       # a copy in another process reports no progress here
        return state

    @property
    def names(self) -> tuple:
        bags = range(1, len(self.maneuvers) + 1)
        return self.free + tuple(f'{n.name}[{b}]' for n in NUISANCE for b in bags)

    def start_vector(self) -> np.ndarray:
        flow = [float(config_value(self.start_config, p.key, p.index)) / p.file_scale
                for p in self.parameters]
        return np.concatenate((flow, np.zeros(len(NUISANCE) * len(self.maneuvers))))

    def full(self, reduced) -> np.ndarray:
        """θ with the active entries from ``reduced``, the others from :attr:`base`."""
        theta = self.base.copy()
        theta[self.active] = reduced
        return theta

    def config_for(self, theta) -> dict:
        data = copy.deepcopy(self.start_config)
        for p, value in zip(self.parameters, theta):
            set_config_value(data, p.key, float(value) * p.file_scale, p.index)
        return data

    def biases(self, theta) -> np.ndarray:
        """(bags, len(NUISANCE)): each bag's biases in :data:`NUISANCE` order."""
        b = len(self.maneuvers)
        return np.reshape(theta[len(self.free):], (len(NUISANCE), b)).T

    def predictions(self, theta) -> list:
        model = build_model(self.config_for(theta), source=self.source)
        names = [n.name for n in NUISANCE]
        # The envelopes do not enter the flow states (Eq. 3): states are reused while
        # only envelope nodes, blend_a or the accelerometer bias change.
        dynamic = tuple(float(v) for p, v in zip(self.parameters, theta)
                        if p.index is None and p.name != 'blend_a')
        out = []
        for b, (m, biases) in enumerate(zip(self.maneuvers, self.biases(theta))):
            bias = dict(zip(names, biases))
            key = dynamic + (bias['alpha_bias'], bias['beta_bias'])
            if self._cache[b] is None or self._cache[b][0] != key:
                self._cache[b] = (key, simulate_states(model, m, bias))
            out.append(predict(model, m, bias, states=self._cache[b][1]))
        return out

    def residual_blocks(self, theta) -> list:
        """Per bag, (N, 3) unweighted measured − predicted."""
        return [m.measured - p for m, p in zip(self.maneuvers, self.predictions(theta))]

    def _smoothness_rows(self) -> list:
        """(i, j, k, σ): θ indices of three neighbouring nodes of one table, and the prior σ."""
        nodes = {}
        for i, p in enumerate(self.parameters):
            if p.index is not None:
                nodes.setdefault(p.key, {})[p.index] = i
        rows = []
        for key, by_index in nodes.items():
            values = [float(v) for v in config_value(self.start_config, key)]
            sigma = SMOOTHNESS_PRIOR * max(max(abs(v) for v in values), 1e-3)
            for index, i in by_index.items():
                if index - 1 in by_index and index + 1 in by_index:
                    rows.append((by_index[index - 1], i, by_index[index + 1], sigma))
        return rows

    def prior_residuals(self, theta) -> np.ndarray:
        start = self.start_vector()
        d = theta - start
        return np.array([(d[i] - 2.0 * d[j] + d[k]) / sigma
                         for i, j, k, sigma in self._prior_rows
                         if {i, j, k} <= set(self.active.tolist())])

    def residuals_full(self, theta) -> np.ndarray:
        if self.on_evaluation is not None:
            self.on_evaluation()
        blocks = self.residual_blocks(theta)
        data = np.concatenate([(b * w).ravel(order='F') for b, w in zip(blocks, self.weights)])
        return np.concatenate((data, self.prior_residuals(theta)))

    def residuals(self, reduced) -> np.ndarray:
        return self.residuals_full(self.full(reduced))

    def cost(self, theta) -> float:
        r = self.residuals_full(theta)
        return float(r @ r)

    @property
    def data_rows(self) -> int:
        return sum(len(m.t) for m in self.maneuvers) * len(FITTED_COEFFICIENTS)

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
        """
        Return which residuals each active parameter can move.

        A bag's biases move only their channels of it; an envelope node only
        its coefficient's rows where the measured α lies within two nodes of
        it (PCHIP's support), widened by the α bias bound; a prior row only
        its nodes. Lets ``least_squares`` perturb many of them in one evaluation.
        """
        series = self.series()
        rows = self.data_rows + len(self.prior_residuals(self.base))
        pattern = np.zeros((rows, len(self.names)))
        grid = np.radians([float(a) for a in config_value(self.start_config, 'tables.alpha_deg')])
        margin = NUISANCE[0].bound
        for j, p in enumerate(self.parameters):
            if p.index is None:
                pattern[:self.data_rows, j] = 1.0
                continue
            channel = FITTED_COEFFICIENTS.index(p.key.split('.')[-1][:3])
            low = grid[max(p.index - 2, 0)] - margin
            high = grid[min(p.index + 2, len(grid) - 1)] + margin
            for m, block in zip(self.maneuvers, series):
                near = (m.inputs['alpha'] >= low) & (m.inputs['alpha'] <= high)
                pattern[block[near, channel], j] = 1.0
        column = len(self.free)
        for nuisance in NUISANCE:
            for block in series:
                pattern[block[:, list(nuisance.channels)].ravel(), column] = 1.0
                column += 1
        active = set(self.active.tolist())
        prior = [r for r in self._prior_rows if {r[0], r[1], r[2]} <= active]
        for row, (i, j, k, _) in enumerate(prior):
            pattern[self.data_rows + row, [i, j, k]] = 1.0
        return pattern[:, self.active]

    def bounds(self):
        bias = np.repeat([n.bound for n in NUISANCE], len(self.maneuvers))
        lower = np.concatenate(([p.lower for p in self.parameters], -bias))
        upper = np.concatenate(([p.upper for p in self.parameters], bias))
        return lower[self.active], upper[self.active]


def local_residual_sigma(t, block) -> np.ndarray:
    """(N, 3) RMS of each residual channel over a moving window of ``VARIANCE_WINDOW_S``."""
    samples = max(1, int(round(VARIANCE_WINDOW_S / float(np.median(np.diff(t))))))
    mean_square = uniform_filter1d(np.square(block), samples, axis=0, mode='nearest')
    return np.sqrt(np.maximum(mean_square, 1e-18))


def _screen(problem: OutputErrorProblem, start: np.ndarray, start_blocks: list):
    """
    Return (excited parameter mask, excited channel mask per bag) at the start.

    Each free parameter is moved by its screening step; its effect on bag
    b's channel c is the norm of the change of that channel's weighted
    residuals. A channel no parameter moves by :data:`EXCITATION` is not
    excited (e.g. C_l in a longitudinal maneuver); a parameter whose effect
    on the excited channels is below it is not either.
    """
    n_free = len(problem.free)
    effects = np.zeros((n_free, len(problem.maneuvers), len(FITTED_COEFFICIENTS)))
    for j, p in enumerate(problem.parameters):
        step = p.screen * (abs(start[j]) if p.relative else 1.0)
        if step == 0.0:
            step = p.screen
        theta = start.copy()
        theta[j] = start[j] + step if start[j] + step <= p.upper else start[j] - step
        blocks = problem.residual_blocks(theta)
        for b, (new, old, w) in enumerate(zip(blocks, start_blocks, problem.weights)):
            effects[j, b] = np.sqrt(np.sum(np.square((new - old) * w), axis=0))
    channels = effects.max(axis=0) >= EXCITATION if n_free else np.ones(
        (len(problem.maneuvers), len(FITTED_COEFFICIENTS)), bool)
    excited = np.sqrt(np.sum(np.square(effects * channels[None]), axis=(1, 2))) >= EXCITATION
    return excited, channels


def serial_map(function, shared, items) -> list:
    """Return ``[function(shared, item) for item in items]``, in this process."""
    return [function(shared, item) for item in items]


def _cost(problem: OutputErrorProblem, theta: np.ndarray) -> float:
    return problem.cost(theta)


def _global_candidates(problem: OutputErrorProblem, start: np.ndarray,
                       mapper=serial_map) -> tuple:
    """
    Return (the start vectors to fit locally from, a summary) of the global stage.

    A grid over α* (across the data's α range), τ1 and a1 (factors of their
    starts), whichever of them are fitted, the other parameters at their
    starts; the cost of each point is one model run per bag (the points
    evaluated by ``mapper``, :func:`fit_output_error`). The start and
    those of the best :data:`GLOBAL_CANDIDATES` points that cost less than
    it are returned.
    """
    index = {name: problem.free.index(name) for name in ('alpha_star', 'tau1', 'a1')
             if name in problem.free and problem.free.index(name) in problem.active}
    if not index:
        return [start], None
    alpha = np.concatenate([m.inputs['alpha'] for m in problem.maneuvers])
    axes = {'alpha_star': np.linspace(alpha.min(), alpha.max(), GLOBAL_ALPHA_STAR_POINTS),
            'tau1': start[index['tau1']] * np.array(GLOBAL_TAU1_FACTORS) if 'tau1' in index
            else None,
            'a1': start[index['a1']] * np.array(GLOBAL_A1_FACTORS) if 'a1' in index else None}
    names = list(index)
    grid = np.array(np.meshgrid(*(axes[n] for n in names), indexing='ij')).reshape(
        len(names), -1).T
    thetas = []
    for point in grid:
        theta = start.copy()
        theta[[index[n] for n in names]] = point
        thetas.append(theta)
    scored = list(zip(mapper(_cost, problem, thetas), thetas))
    start_cost = problem.cost(start)
    scored.sort(key=lambda item: item[0])
    candidates = [start] + [theta for cost, theta in scored[:GLOBAL_CANDIDATES]
                            if cost < start_cost]
    scale = {n: PARAMETERS[n].file_scale for n in names}
    summary = {'grid': {n: [float(f'{v * scale[n]:.6g}') for v in axes[n]] for n in names},
               'points': len(grid), 'best_cost': float(scored[0][0]),
               'start_cost': float(start_cost)}
    return candidates, summary


def _local_fit(problem: OutputErrorProblem, theta: np.ndarray):
    lower, upper = problem.bounds()
    reduced = np.clip(theta[problem.active], lower, upper)
    # scipy's lsmr trust-region step needs two or more unknowns; one or two go dense.
    sparse = len(reduced) > 2
    return least_squares(problem.residuals, reduced, bounds=(lower, upper),
                         x_scale='jac', method='trf', diff_step=1e-4,
                         jac_sparsity=problem.sparsity() if sparse else None,
                         tr_solver='lsmr' if sparse else 'exact',
                         xtol=1e-10, ftol=1e-10, max_nfev=200)


def fit_output_error(start_config: dict, maneuvers: list, free=DEFAULT_FREE,
                     source: str = 'start', on_evaluation=None, fit=FITTED_COEFFICIENTS,
                     covered_only=frozenset(), global_stage: bool = True,
                     mapper=serial_map) -> OutputErrorFit:
    """
    Fit ``free`` parameters of the aircraft configuration to the maneuvers (module docstring).

    Stages: screening (:func:`_screen`: unexcited parameters are held at their
    start, unexcited channels left out; ``covered_only`` names parameters,
    e.g. envelope nodes from ``env@*``, that are silently left out when
    unexcited, the others are reported), the global stage
    (:func:`_global_candidates`, when ``global_stage``), local least squares
    from each candidate with the channels' spread as weights, and a second
    fit from the best with the local residual σ as weights. The result
    carries its :func:`check_fit` checks. ``fit``: the coefficients of
    :data:`FITTED_COEFFICIENTS` in the cost (the others are left out as
    unexcited channels are). ``mapper(function, problem, items)`` returns
    ``[function(problem, item) for item in items]``, in order: the global
    stage's grid points and the local fits from its candidates go through it
    (:func:`serial_map` in this process; a Dask engine's ``map`` spreads
    them over workers, with the same results).
    """
    if not maneuvers:
        raise AerostateError('identify: no maneuvers to fit')
    fit = tuple(c for c in FITTED_COEFFICIENTS if c in fit)
    check_free(free, fit)
    problem = OutputErrorProblem(start_config, maneuvers, tuple(free), source)
    problem.on_evaluation = on_evaluation
    start = problem.start_vector()
    lower, upper = problem.bounds()
    if np.any(start < lower) or np.any(start > upper):
        raise AerostateError(f"{source}: a start value lies outside its parameter's bounds")
    start_blocks = problem.residual_blocks(start)
    # Weights: first each channel's spread about the start, then the first
    # fit's local residual σ (the C_Z noise goes as 1/q̄ along a maneuver).
    spread = [np.std(b, axis=0) for b in start_blocks]
    # Screening weighs by the sample-to-sample noise (differences remove a start's slow
    # misfit, which would make a start far off look as if nothing were excited).
    noise = [np.std(np.diff(b, axis=0), axis=0) / math.sqrt(2.0) for b in start_blocks]
    problem.weights = [1.0 / np.maximum(s, 1e-9) for s in noise]
    excited, channels = _screen(problem, start, start_blocks)
    # A channel a sensor bias moves stays in as well (a beta vane bias shows in C_l).
    bias_effect = {}
    for j in range(len(problem.free), len(problem.names)):
        bags = len(maneuvers)
        nuisance, b = NUISANCE[(j - len(problem.free)) // bags], (j - len(problem.free)) % bags
        theta = start.copy()
        theta[j] = NUISANCE_SCREEN[nuisance.name]
        moved = (problem.residual_blocks(theta)[b] - start_blocks[b]) * problem.weights[b]
        bias_effect[(nuisance.name, b)] = np.sqrt(np.sum(np.square(moved), axis=0))
        channels[b] |= bias_effect[(nuisance.name, b)] >= EXCITATION
    in_cost = np.array([c in fit for c in FITTED_COEFFICIENTS])
    for b, s in enumerate(spread):        # an exactly-zero channel carries no information
        channels[b] &= (s > 1e-12) & in_cost
    not_excited = tuple(n for n, e in zip(problem.free, excited)
                        if not e and n not in covered_only)
    keep = [n for n, e in zip(problem.free, excited) if e]
    dropped = tuple((b + 1, FITTED_COEFFICIENTS[c]) for b in range(len(maneuvers))
                    for c in range(len(FITTED_COEFFICIENTS)) if not channels[b, c] and in_cost[c])
    if not keep:
        raise AerostateError('identify: the data excite none of the free parameters ('
                             + ', '.join(not_excited or free) + '); nothing to fit')
    # Refit on the excited parameters alone; a bias that moves no kept channel is held at 0.
    problem = OutputErrorProblem(start_config, maneuvers, tuple(keep), source)
    problem.on_evaluation = on_evaluation
    start = problem.start_vector()
    problem.base = start.copy()
    mask = channels.astype(float)
    problem.weights = [mask[b] / np.maximum(s, 1e-9) for b, s in enumerate(noise)]
    active = list(range(len(keep)))
    for j in range(len(keep), len(problem.names)):
        nuisance = NUISANCE[(j - len(keep)) // len(maneuvers)]
        b = (j - len(keep)) % len(maneuvers)
        effect = np.linalg.norm(bias_effect[(nuisance.name, b)] * channels[b])
        if effect >= EXCITATION:        # e.g. no beta bias where nothing depends on beta
            active.append(j)
    problem.active = np.array(active, dtype=int)
    problem.weights = [mask[b] / np.maximum(s, 1e-9) for b, s in enumerate(spread)]

    candidates, summary = (_global_candidates(problem, start, mapper) if global_stage
                           else ([start], None))
    best = None
    for solution in mapper(_local_fit, problem, candidates):
        if best is None or solution.cost < best.cost:
            best = solution
    theta = problem.full(best.x)
    if summary is not None:
        summary['local_fits'] = len(candidates)
    blocks = problem.residual_blocks(theta)
    problem.weights = [mask[b] / local_residual_sigma(m.t, block)
                       for b, (m, block) in enumerate(zip(maneuvers, blocks))]
    solution = _local_fit(problem, theta)
    theta = problem.full(solution.x)
    blocks = problem.residual_blocks(theta)
    residual_std = np.array([[float(np.std(b[:, c])) for c in range(b.shape[1])] for b in blocks])
    jacobian = solution.jac.toarray() if hasattr(solution.jac, 'toarray') else solution.jac
    rows = problem.data_rows
    active_names = tuple(problem.names[i] for i in problem.active)
    series = [np.asarray(s) for s in problem.series()]
    estimate = estimate_from_jacobian(active_names, start[problem.active], solution.x,
                                      jacobian[:rows], solution.fun[:rows], series=series,
                                      checked=problem.free, correlated=problem.free)
    estimate = _full_estimate(problem, estimate, start, theta)
    for name in not_excited:
        estimate.warnings.append(f'{name}: not excited by these data (held at its start value)')
    start_prediction = [m.measured - b for m, b in zip(maneuvers, start_blocks)]
    fitted_prediction = [m.measured - b for m, b in zip(maneuvers, blocks)]
    fit = OutputErrorFit(problem.config_for(theta), estimate, problem.free, maneuvers,
                         residual_std, start_prediction, fitted_prediction, fit,
                         parameters=problem.parameters, not_excited=not_excited,
                         dropped_channels=dropped, global_stage=summary)
    fit.checks = tuple(check_fit(fit))
    return fit


def _full_estimate(problem, estimate: ParameterEstimate, start, theta) -> ParameterEstimate:
    """Return the estimate over every name of the problem; held entries get zero variance."""
    n = len(problem.names)
    covariance = np.zeros((n, n))
    idx = problem.active
    covariance[np.ix_(idx, idx)] = estimate.covariance
    inflation = np.ones(n)
    inflation[idx] = estimate.variance_inflation
    return ParameterEstimate(problem.names, start, theta, covariance, estimate.residual_rms,
                             estimate.n_residuals, inflation, estimate.warnings)


def check_fit(fit: OutputErrorFit) -> list:
    """
    Return the :class:`Check` of a fit.

    ``alpha_star_in_data``: a fitted α* within :data:`ALPHA_STAR_MARGIN` of
    the data's α range; ``x_varies``: the fitted model's x spans at least
    :data:`MIN_X_RANGE` along the data (else the flow parameters describe
    no separation the data show); ``no_parameter_at_bound``; and
    ``finite_standard_errors`` of every fitted parameter.
    """
    est, checks = fit.estimate, []
    alpha = np.concatenate([m.inputs['alpha'] for m in fit.maneuvers])
    if 'alpha_star' in fit.free:
        star = est.value('alpha_star')
        inside = alpha.min() - ALPHA_STAR_MARGIN <= star <= alpha.max() + ALPHA_STAR_MARGIN
        checks.append(Check('alpha_star_in_data', bool(inside),
                            f'alpha_star {math.degrees(star):.1f} deg, data alpha '
                            f'{math.degrees(alpha.min()):.1f} to {math.degrees(alpha.max()):.1f} '
                            'deg'))
    model = build_model(fit.config)
    x = np.concatenate([simulate_states(model, m, _bias_dict(fit, b))[:, 0]
                        for b, m in enumerate(fit.maneuvers)])
    checks.append(Check('x_varies', float(np.ptp(x)) >= MIN_X_RANGE,
                        f'x spans {float(np.ptp(x)):.3f} along the data (at least '
                        f'{MIN_X_RANGE:g} needed)'))
    at_bound = []
    for p in fit.parameters:
        value = est.value(p.name)
        for bound in (p.lower, p.upper):
            tolerance = BOUND_TOLERANCE * max(1.0, abs(bound))
            if math.isfinite(bound) and abs(value - bound) <= tolerance:
                at_bound.append(f'{p.name} at its bound {bound * p.file_scale:g} {p.unit}'.strip())
    bags = len(fit.maneuvers)
    for i, name in enumerate(est.names[len(fit.free):]):
        nuisance = NUISANCE[i // bags]
        value = est.values[len(fit.free) + i]
        if abs(abs(value) - nuisance.bound) <= BOUND_TOLERANCE * nuisance.bound:
            at_bound.append(f'{name} at its bound {value * nuisance.file_scale:+g} '
                            f'{nuisance.unit}')
    checks.append(Check('no_parameter_at_bound', not at_bound, '; '.join(at_bound) or 'none'))
    infinite = [name for name in fit.free if not math.isfinite(est.standard_error(name))]
    checks.append(Check('finite_standard_errors', not infinite,
                        ('infinite for ' + ', '.join(infinite)) if infinite else 'all finite'))
    return checks


def _bias_dict(fit: OutputErrorFit, bag: int) -> dict:
    return {n.name: fit.estimate.value(f'{n.name}[{bag + 1}]') for n in NUISANCE}


def identification_block(fit: OutputErrorFit) -> dict:
    """Return the ``identification:`` block the fitted configuration carries (not loaded)."""
    est = fit.estimate
    parameters = {}
    for i, p in enumerate(fit.parameters):
        parameters[p.name] = {
            'key': p.key if p.index is None else f'{p.key}[{p.index}]', 'unit': p.unit,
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
        'not_excited': list(fit.not_excited),
        'dropped_channels': [f'{c}[{b}]' for b, c in fit.dropped_channels],
        'global_stage': fit.global_stage,
        'checks': {c.name: {'passed': bool(c.passed), 'detail': c.detail} for c in fit.checks},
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


__all__ = ['ANGLE_RATE_WINDOW_S', 'BETA_RATE_WINDOW_S', 'Check', 'DEFAULT_FREE',
           'ENVELOPE_TABLES', 'EXCITATION', 'FITTED_COEFFICIENTS', 'FIT_RATE_HZ', 'MOVES',
           'Maneuver', 'NUISANCE', 'Nuisance', 'OutputErrorFit', 'OutputErrorProblem',
           'PARAMETERS', 'Parameter', 'VARIANCE_WINDOW_S', 'check_fit', 'check_free',
           'config_value', 'default_free', 'envelope_parameter', 'fit_output_error',
           'identification_block', 'local_residual_sigma', 'moves', 'parameter', 'parse_fit',
           'parse_free', 'predict', 'read_maneuver', 'serial_map', 'set_config_value',
           'simulate_states']
