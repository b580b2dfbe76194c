"""
Model error of a synthesized flight: a truth aircraft that differs from its configuration.

A :class:`ModelError` names how the truth flown in JSBSim departs from the
configuration written into the bag (the one an estimator is given):

* ``envelopes`` ε: each static envelope C_Z1, C_Z2, C_m1, C_m2 of the truth
  is the configuration's times (1 + ε_T(α)), with ε_T a sum of
  :data:`ERROR_TERMS` sinusoids in α of seeded wavelengths (in
  :data:`WAVELENGTH_RANGE_DEG`), amplitudes and phases, scaled so that
  max |ε_T| over the tables' α range is exactly ε. This basis is smooth and
  global on purpose: it is not a piecewise-linear (hat) basis on an α grid, so
  a correction model of that form cannot represent it exactly;
* ``tau1``, ``tau2``: factors on the relaxation time τ1 and the delay τ2
  (Goman & Khrabrov 1994, Eq. 3);
* ``reattach``: τ1 while the flow reattaches (ẋ > 0) over τ1 while it
  separates (ẋ < 0);
* ``x0_skew`` ν ≠ 1: the static separation x0(α) of the truth is the
  Richards curve (1 + ν·exp(κ(α − c)))^(−1/ν) with κ = 2·a1 and c placing
  x0 = ½ at the configuration's α*, asymmetric about α* (ν = 1 is the
  configuration's tanh form);
* ``buffet`` σ_Z: band-limited unsteady loads added to C_Z, C_m and C_l,
  each a seeded Gaussian noise through a Butterworth band-pass
  (:data:`BUFFET_BAND_HZ`), of standard deviation σ·(1 − x) with x the
  truth's flow state; σ_m = :data:`BUFFET_C_M_RATIO`·σ_Z and
  σ_l = :data:`BUFFET_C_L_RATIO`·σ_Z unless given. They are loads, not a
  change of the flow state: x obeys Eq. 3 without them.

The shapes and the buffet noise are drawn from their own seed (``seed``, by
default the run's), from streams independent of the sensors' and the pilot's.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.aircraft import Aircraft
from aerostate_ros.model.base import Inputs
from aerostate_ros.model.flow_state import FlowStateDynamics, SmoothSeparation
import numpy as np
from scipy import signal

ENVELOPES = ('C_Z1', 'C_Z2', 'C_m1', 'C_m2')
ERROR_TERMS = 3
WAVELENGTH_RANGE_DEG = (40.0, 140.0)
BUFFET_BAND_HZ = (2.0, 10.0)
BUFFET_ORDER = 2
BUFFET_C_M_RATIO = 0.2
BUFFET_C_L_RATIO = 0.1
# Stream tags: the shape and buffet generators are seeded with (seed, tag), so
# they draw numbers unrelated to the sensors' SeedSequence(seed) and the pilot's.
_SHAPE_TAG = 0x5E7E
_BUFFET_TAG = 0xB0FF

_KEYS = {
    'envelopes': 'max relative error of C_Z1, C_Z2, C_m1, C_m2 (0.1 or 10%)',
    'tau1': 'factor on tau1 (1.3 or +30%)',
    'tau2': 'factor on tau2 (0.7 or -30%)',
    'reattach': 'tau1 when x rises over tau1 when x falls',
    'x0_skew': "Richards exponent nu of the truth x0 (1: the configuration's shape)",
    'buffet': 'C_Z buffet standard deviation at x = 0',
    'buffet_C_m': 'C_m buffet standard deviation at x = 0',
    'buffet_C_l': 'C_l buffet standard deviation at x = 0',
    'seed': 'seed of the envelope error shapes and the buffet (default: the run seed)',
}


@dataclass(frozen=True)
class ModelError:
    """How the truth departs from the configuration; the defaults are no departure."""

    envelopes: float = 0.0
    tau1: float = 1.0
    tau2: float = 1.0
    reattach: float = 1.0
    x0_skew: float = 1.0
    buffet: float = 0.0
    buffet_C_m: float | None = None
    buffet_C_l: float | None = None
    seed: int | None = None

    def __post_init__(self):
        for name, low in (('envelopes', 0.0), ('buffet', 0.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= low):
                raise AerostateError(f'--model-error: {name} must be >= {low:g}, got {value!r}')
        if self.envelopes >= 1.0:
            raise AerostateError(f'--model-error: envelopes must be below 1 (100 %), '
                                 f'got {self.envelopes!r}')
        for name in ('tau1', 'tau2', 'reattach', 'x0_skew'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise AerostateError(f'--model-error: {name} must be positive, got {value!r}')
        for name in ('buffet_C_m', 'buffet_C_l'):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise AerostateError(f'--model-error: {name} must be >= 0, got {value!r}')
        if self.seed is not None and (isinstance(self.seed, bool) or self.seed < 0):
            raise AerostateError(f'--model-error: seed must be a non-negative integer, '
                                 f'got {self.seed!r}')

    @classmethod
    def parse(cls, spec: str) -> 'ModelError':
        """
        Read ``key=value,key=value`` (keys of :data:`_KEYS`).

        Fractions may be written as percentages: ``envelopes=10%``; a factor
        as a signed percentage: ``tau1=+30%`` is 1.3.
        """
        if not isinstance(spec, str) or not spec.strip():
            raise AerostateError('--model-error: empty; give key=value pairs, e.g. envelopes=10%')
        values = {}
        for item in spec.split(','):
            key, sep, text = item.partition('=')
            key, text = key.strip(), text.strip()
            if not sep or key not in _KEYS:
                raise AerostateError(f'--model-error: {item.strip()!r} is not key=value with a '
                                     f"key of {', '.join(_KEYS)}")
            if key in values:
                raise AerostateError(f'--model-error: {key} given twice')
            values[key] = _number(key, text)
        return cls(**values)

    @property
    def is_exact(self) -> bool:
        return self == ModelError(seed=self.seed)

    def buffet_stds(self) -> tuple:
        """(σ_Z, σ_m, σ_l) at x = 0."""
        return (self.buffet,
                BUFFET_C_M_RATIO * self.buffet if self.buffet_C_m is None else self.buffet_C_m,
                BUFFET_C_L_RATIO * self.buffet if self.buffet_C_l is None else self.buffet_C_l)

    def to_spec(self) -> str:
        """Return the canonical SPEC: the fields that differ from no error, in field order."""
        default = ModelError()
        items = [f'{f.name}={_format(getattr(self, f.name))}' for f in fields(self)
                 if getattr(self, f.name) != getattr(default, f.name)]
        return ','.join(items) if items else 'none'

    def with_seed(self, seed: int) -> 'ModelError':
        """Return this error with ``seed`` if it names none."""
        return self if self.seed is not None else replace(self, seed=seed)


def _number(key: str, text: str):
    try:
        if key == 'seed':
            return int(text)
        if text.endswith('%'):
            value = float(text[:-1]) / 100.0
            return 1.0 + value if key in ('tau1', 'tau2') else value
        return float(text)
    except ValueError:
        raise AerostateError(f'--model-error: {key}: not a number: {text!r}') from None


def _format(value) -> str:
    return str(value) if isinstance(value, int) else repr(float(value))


class SinusoidError:
    """
    ε(α) = Σ_k A_k·sin(2π·(α − α_lo)/λ_k + φ_k), max |ε| over [α_lo, α_hi] scaled to ``peak``.

    α in rad; the terms' wavelengths, relative amplitudes and phases are
    drawn from ``rng``.
    """

    def __init__(self, peak: float, alpha_range, rng):
        low, high = (float(a) for a in alpha_range)
        self.alpha_low = low
        wavelengths = np.radians(rng.uniform(*WAVELENGTH_RANGE_DEG, ERROR_TERMS))
        weights = rng.uniform(0.5, 1.0, ERROR_TERMS) * rng.choice((-1.0, 1.0), ERROR_TERMS)
        self.wavenumbers = 2.0 * math.pi / wavelengths
        self.phases = rng.uniform(0.0, 2.0 * math.pi, ERROR_TERMS)
        grid = np.linspace(low, high, 2001)
        largest = float(np.max(np.abs(self._sum(grid, weights))))
        self.amplitudes = weights * (peak / largest if peak > 0.0 else 0.0)

    def _sum(self, alpha, weights):
        arg = np.multiply.outer(np.asarray(alpha, float) - self.alpha_low, self.wavenumbers)
        return np.sin(arg + self.phases) @ weights

    def __call__(self, alpha):
        return self._sum(alpha, self.amplitudes) if np.ndim(alpha) else float(
            self._sum(np.array([alpha]), self.amplitudes)[0])

    def derivative(self, alpha):
        arg = np.multiply.outer(np.atleast_1d(np.asarray(alpha, float)) - self.alpha_low,
                                self.wavenumbers)
        value = np.cos(arg + self.phases) @ (self.amplitudes * self.wavenumbers)
        return value if np.ndim(alpha) else float(value[0])

    def to_mapping(self) -> dict:
        return {'wavelength_deg': [float(v) for v in np.degrees(2.0 * math.pi / self.wavenumbers)],
                'amplitude': [float(v) for v in self.amplitudes],
                'phase_rad': [float(v) for v in self.phases],
                'alpha_origin_deg': math.degrees(self.alpha_low)}


class PerturbedTable:
    """y(α)·(1 + ε(α)): a configuration table with a relative error; same interface as Table1D."""

    def __init__(self, table, error: SinusoidError):
        self.table = table
        self.error = error
        self.name = table.name
        self.alpha_range = table.alpha_range

    def __call__(self, alpha):
        return self.table(alpha) * (1.0 + self.error(alpha))

    def derivative(self, alpha):
        return (self.table.derivative(alpha) * (1.0 + self.error(alpha))
                + self.table(alpha) * self.error.derivative(alpha))


class RichardsSeparation:
    """
    x0(α) = (1 + ν·exp(κ(α − c)))^(−1/ν): a static separation asymmetric about x0 = ½.

    κ = 2·a1 and c = α* − ln((2^ν − 1)/ν)/κ, so that x0(α*) = ½; ν = 1 gives
    ½·(1 − tanh(a1·(α − α*))), the configuration's smooth form.
    """

    def __init__(self, a1: float, alpha_star: float, nu: float):
        self.a1, self.alpha_star, self.nu = float(a1), float(alpha_star), float(nu)
        self.kappa = 2.0 * self.a1
        self.centre = self.alpha_star - math.log((2.0 ** nu - 1.0) / nu) / self.kappa

    def _e(self, alpha):
        z = np.clip(self.kappa * (np.asarray(alpha, float) - self.centre), -700.0, 700.0)
        return np.exp(z)

    def __call__(self, alpha):
        value = (1.0 + self.nu * self._e(alpha)) ** (-1.0 / self.nu)
        return value if np.ndim(alpha) else float(value)

    def derivative(self, alpha):
        e = self._e(alpha)
        value = -self.kappa * e * (1.0 + self.nu * e) ** (-1.0 / self.nu - 1.0)
        return value if np.ndim(alpha) else float(value)


class TruthAircraft(Aircraft):
    """
    An :class:`Aircraft` whose τ1 depends on the direction of the flow's motion.

    τ1·ẋ + x = x0(α − τ2·α̇) (Goman & Khrabrov 1994, Eq. 3) with τ1 the
    configuration's while x falls (separation) and ``reattach``·τ1 while it
    rises (reattachment), the direction being that of x0 − x over the step.
    C_l^vor relaxes with the separation τ1.
    """

    def __init__(self, flow, geometry, mass, tables, derivatives, blend_a, K_beta, tau3,
                 reattach: float):
        super().__init__(flow, geometry, mass, tables, derivatives, blend_a, K_beta, tau3)
        self.reattach = float(reattach)

    def derivatives(self, x, u: Inputs):
        targets = self.targets(u)
        x = np.asarray(x, dtype=float)
        tau = self.flow.tau1_s(u.airspeed)
        taus = np.array([tau * (self.reattach if targets[0] > x[0] else 1.0), tau])
        return (targets - x) / taus

    def step(self, x, u0: Inputs, u1: Inputs, dt: float):
        x = np.asarray(x, dtype=float)
        if dt <= 0.0:
            return x.copy()
        y0, y1 = self.targets(u0), self.targets(u1)
        tau = self.flow.tau1_s(0.5 * (u0.airspeed + u1.airspeed))
        rising = 0.5 * (y0[0] + y1[0]) > x[0]
        taus = np.array([tau * (self.reattach if rising else 1.0), tau])
        rate = -dt / taus
        a = np.exp(rate)
        ramp = np.expm1(rate) / rate
        return self.clamp(y1 + (x - y0) * a - (y1 - y0) * ramp)


class Buffet:
    """
    Unsteady loads ΔC = σ·(1 − x)·n(t) on C_Z, C_m, C_l; n band-limited, unit variance.

    n is seeded white noise at the simulation rate through a Butterworth
    band-pass of :data:`BUFFET_ORDER` over :data:`BUFFET_BAND_HZ`, normalized
    by the filter's white-noise gain (the square root of the sum of its
    squared impulse response).
    """

    CHUNK = 4096

    def __init__(self, stds, rate_hz: float, seed: int):
        self.stds = np.asarray(stds, dtype=float)
        self.sos = signal.butter(BUFFET_ORDER, BUFFET_BAND_HZ, btype='bandpass', fs=rate_hz,
                                 output='sos')
        impulse = np.zeros(int(20 * rate_hz))
        impulse[0] = 1.0
        self.gain = float(np.sqrt(np.sum(signal.sosfilt(self.sos, impulse) ** 2)))
        self.rng = np.random.default_rng([seed, _BUFFET_TAG])
        self.state = np.zeros((self.sos.shape[0], 2, len(self.stds)))
        self.noise = np.empty((0, len(self.stds)))

    def __call__(self, step: int, x: float) -> dict:
        """Return the load increments of simulation step ``step`` at flow state ``x``."""
        while step >= len(self.noise):
            white = self.rng.standard_normal((self.CHUNK, len(self.stds)))
            filtered, self.state = signal.sosfilt(self.sos, white, axis=0, zi=self.state)
            self.noise = np.vstack([self.noise, filtered / self.gain])
        scale = 1.0 - min(max(x, 0.0), 1.0)
        return {name: float(std * scale * n)
                for name, std, n in zip(('C_Z', 'C_m', 'C_l'), self.stds, self.noise[step])}


@dataclass
class TruthModel:
    """The truth aircraft, its buffet (or None) and a description of what differs."""

    aircraft: Aircraft
    buffet: Buffet | None
    error: ModelError
    description: dict


def truth_model(nominal: Aircraft, error: ModelError, rate_hz: float) -> TruthModel:
    """Build the truth of ``nominal`` (the configuration's model) under ``error`` (seed set)."""
    if not isinstance(nominal, Aircraft):
        raise AerostateError('--model-error: needs an aircraft configuration (a flight preset)')
    if error.seed is None:
        raise AerostateError('model error: no seed resolved')
    rng = np.random.default_rng([error.seed, _SHAPE_TAG])
    low, high = nominal.alpha_range
    tables = dict(nominal.tables)
    described = {'spec': error.to_spec(), 'seed': error.seed}
    if error.envelopes > 0.0:
        errors = {}
        for name in ENVELOPES:
            shape = SinusoidError(error.envelopes, (low, high), rng)
            tables[name] = PerturbedTable(nominal.tables[name], shape)
            errors[name] = shape.to_mapping()
        described['envelopes'] = {
            'form': 'truth = configuration * (1 + sum_k amplitude_k * sin(2 pi (alpha - '
                    'alpha_origin) / wavelength_k + phase_k))',
            'max_relative_error': error.envelopes,
            'alpha_range_deg': [math.degrees(low), math.degrees(high)],
            'tables': errors}
    flow = nominal.flow
    x0 = flow.x0
    if error.x0_skew != 1.0:
        if not isinstance(x0, SmoothSeparation):
            raise AerostateError('--model-error: x0_skew needs the smooth x0 form '
                                 '(flow_state.x0.form: smooth)')
        x0 = RichardsSeparation(x0.a1, x0.alpha_star, error.x0_skew)
        described['x0'] = {'form': 'richards: (1 + nu exp(kappa (alpha - centre)))^(-1/nu)',
                           'nu': error.x0_skew, 'kappa_per_rad': x0.kappa,
                           'centre_deg': math.degrees(x0.centre),
                           'alpha_star_deg': math.degrees(x0.alpha_star)}
    truth_flow = FlowStateDynamics(x0, flow.tau1 * error.tau1, flow.tau2 * error.tau2,
                                   flow.length_m)
    described['flow_state'] = {'tau1_separation': truth_flow.tau1,
                               'tau1_reattachment': truth_flow.tau1 * error.reattach,
                               'tau2': truth_flow.tau2,
                               'configuration_tau1': flow.tau1, 'configuration_tau2': flow.tau2}
    aircraft = TruthAircraft(truth_flow, nominal.geometry, nominal.mass, tables, nominal.d,
                             nominal.blend_a, nominal.K_beta, nominal.tau3, error.reattach)
    for attribute in ('name', 'reference_length_m', 'tunnel_airspeed_mps'):
        setattr(aircraft, attribute, getattr(nominal, attribute, None))
    buffet = None
    if error.buffet > 0.0 or any(error.buffet_stds()):
        stds = error.buffet_stds()
        buffet = Buffet(stds, rate_hz, error.seed)
        described['buffet'] = {
            'form': 'delta C = std * (1 - x) * n(t), n unit-variance Butterworth band-pass noise',
            'band_hz': list(BUFFET_BAND_HZ), 'order': BUFFET_ORDER,
            'std_at_x0': dict(zip(('C_Z', 'C_m', 'C_l'), stds))}
    return TruthModel(aircraft, buffet, error, described)


def truth_tables(model: Aircraft, step_deg: float = 1.0) -> dict:
    """Sample the truth's envelopes every ``step_deg`` over its α range (degrees, values)."""
    low, high = (math.degrees(a) for a in model.alpha_range)
    alpha_deg = np.arange(low, high + 0.5 * step_deg, step_deg)
    alpha = np.radians(alpha_deg)
    out = {'alpha_deg': [round(float(a), 6) for a in alpha_deg]}
    for name in ENVELOPES:
        out[name] = [round(float(v), 6) for v in np.asarray(model.tables[name](alpha))]
    return out


__all__ = ['BUFFET_BAND_HZ', 'Buffet', 'ENVELOPES', 'ModelError',
           'PerturbedTable', 'RichardsSeparation', 'SinusoidError', 'TruthAircraft',
           'TruthModel', 'truth_model', 'truth_tables']
