"""
Full-aircraft unsteady aerodynamics (Goman & Khrabrov 1994, Eqs. 9–14).

Six body-axis coefficients in the aerospace convention (FRD): C_X forward,
C_Y right, C_Z down; C_l roll (right wing down), C_m pitch (nose up), C_n
yaw (nose right). Rates are normalized as in the paper: q·c̄/V, α̇·c̄/V,
p·b/V, r·b/V, β̇·b/V.

States: the generalized flow state x (Eq. 3, 13) and the vortex rolling
moment C_l^vor (Eq. 10).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.base import Inputs, MIN_AIRSPEED_MPS, RelaxationModel, seconds
from aerostate_ros.model.flow_state import common_alpha_range, FlowStateDynamics
import numpy as np

COEFFICIENTS = ('C_X', 'C_Y', 'C_Z', 'C_l', 'C_m', 'C_n')


@dataclass(frozen=True)
class Geometry:
    area_m2: float
    chord_m: float          # mean aerodynamic chord c̄
    span_m: float           # b

    def __post_init__(self):
        for key in ('area_m2', 'chord_m', 'span_m'):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise AerostateError(f'reference.{key}: must be positive, got {value!r}')


@dataclass(frozen=True)
class MassProperties:
    """Mass and inertia about the CG, body axes (FRD), kg and kg·m²."""

    mass_kg: float
    Ixx: float
    Iyy: float
    Izz: float
    Ixz: float = 0.0

    def __post_init__(self):
        for key in ('mass_kg', 'Ixx', 'Iyy', 'Izz'):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise AerostateError(f'mass.{key}: must be positive, got {value!r}')
        if not math.isfinite(self.Ixz):
            raise AerostateError(f'mass.Ixz: must be finite, got {self.Ixz!r}')

    @property
    def inertia(self):
        return np.array([[self.Ixx, 0.0, -self.Ixz],
                         [0.0, self.Iyy, 0.0],
                         [-self.Ixz, 0.0, self.Izz]])


def blend(x, a):
    """g(x) = x + a·x·(x − 1), the weight of the x = 1 envelope (Eq. 14)."""
    return x + a * x * (x - 1.0)


def blend_slope(x, a):
    """dg/dx = 1 + a·(2x − 1)."""
    return 1.0 + a * (2.0 * x - 1.0)


class Aircraft(RelaxationModel):
    """
    Aircraft with separated/vortex flow state (Goman & Khrabrov 1994, Eqs. 13–14).

        τ1·ẋ + x = x0(α − τ2·α̇),  x ∈ [0, 1]                      (Eq. 13)
        C_Z = C_Z1(α)·g(x) + C_Z2(α)·[1 − g(x)]
              + C_Zq·qc̄/V + C_Zα̇·α̇c̄/V + C_Zδe·δe                  (Eqs. 13–14)
        C_m likewise
        τ1·Ċ_l^vor + C_l^vor = 2·(dC_l^vor/dx)(α)·K_β·(β − τ3·β̇)   (Eq. 10)
        C_l = C_l^vor + C_lβ(α)·β + C_lp·pb/V + C_lr·rb/V
              + C_lβ̇·β̇b/V + C_lδa·δa + C_lδr·δr                    (Eq. 11)

    C_X, C_Y and C_n are conventional: a C_X0(α) table, C_nβ(α), and
    constant derivatives.
    """

    state_names = ('x', 'C_l_vor')
    output_names = COEFFICIENTS
    primary_output = 'C_Z'
    lateral_output = 'C_l'

    def __init__(self, flow: FlowStateDynamics, geometry: Geometry, mass: MassProperties,
                 tables: dict, derivatives: dict, blend_a: float, K_beta: float, tau3: float):
        if not (-1.0 <= blend_a <= 1.0):
            raise AerostateError(f'blend_a: must lie in [-1, 1], got {blend_a!r}')
        if not (math.isfinite(tau3) and tau3 >= 0.0):
            raise AerostateError(f'roll_vortex.tau3: must be a non-negative number, got {tau3!r}')
        self.flow = flow
        self.geometry = geometry
        self.mass = mass
        self.blend_a = float(blend_a)
        self.K_beta = float(K_beta)
        self.tau3 = float(tau3)
        self.tables = tables
        # Optional 1σ of envelope tables (name -> Table1D), from the configuration.
        self.table_std = {}
        self.d = derivatives
        (self._Z1, self._Z2, self._m1, self._m2, self._X0,
         self._lbeta, self._nbeta, self._Dvor) = (
            tables[name] for name in ('C_Z1', 'C_Z2', 'C_m1', 'C_m2', 'C_X0',
                                      'C_l_beta', 'C_n_beta', 'dCl_vor_dx'))
        # The coefficients that depend on x (Eq. 14): their x = 1 and x = 0 envelopes and the
        # names of their q, alpha_dot and elevator derivatives.
        self._pitch_plane = {'C_Z': (self._Z1, self._Z2, 'C_Zq', 'C_Zalpha_dot', 'C_Zde'),
                             'C_m': (self._m1, self._m2, 'C_mq', 'C_malpha_dot', 'C_mde')}

    @property
    def state_bounds(self):
        return np.array([0.0, -np.inf]), np.array([1.0, np.inf])

    @property
    def alpha_range(self):
        """α interval (rad) covered by all tables; beyond it they hold their end values."""
        return common_alpha_range(self.flow.alpha_range,
                                  *(table.alpha_range for table in self.tables.values()))

    def vortex_roll_target(self, u: Inputs):
        """2·(dC_l^vor/dx)·K_β·(β − τ3·β̇), the right side of Eq. 10."""
        tau3_s = seconds(self.tau3, self.geometry.chord_m, u.airspeed)
        return 2.0 * self._Dvor(u.alpha) * self.K_beta * (u.beta - tau3_s * u.beta_dot)

    def targets(self, u: Inputs):
        return np.array(self.target_list(u))

    def target_list(self, u: Inputs) -> list:
        return [self.flow.target(u), self.vortex_roll_target(u)]

    def time_constants(self, u: Inputs):
        return np.array(self._time_constants(u.airspeed))

    def step_time_constants(self, u0: Inputs, u1: Inputs) -> list:
        # τ depends on the airspeed alone: the mean input's is the mean airspeed's (no
        # interpolated Inputs to build, the filter steps ~10^4 times a second).
        return self._time_constants(0.5 * (u0.airspeed + u1.airspeed))

    def _time_constants(self, airspeed: float) -> list:
        tau = self.flow.tau1_s(airspeed)
        return [tau, tau]

    def step_with_time_constants(self, x, u0: Inputs, u1: Inputs, dt: float, tau1: float,
                                 tau2: float):
        """
        Return the exact step of :meth:`step` with τ1, τ2 (c/V) given, and its sensitivities.

        τ1, τ2 replace the configuration's, for a filter that estimates them.

        Both states relax with T = τ1·c/V̄ (V̄ the step's mean airspeed) towards
        the targets y0 → y1 (Eqs. 3, 10); with a = exp(−h/T) and
        r = (T/h)(1 − a) the step is x' = y1(1 − r) + y0(r − a) + x·a, so, using
        ∂a/∂ln T = a·h/T and ∂r/∂ln T = r − a,

            ∂x'/∂ln τ1 = (x − y0)·a·h/T − (y1 − y0)(r − a)
            ∂x'/∂ln τ2 = (1 − r)·∂y1/∂ln τ2 + (r − a)·∂y0/∂ln τ2,

        with ∂y/∂ln τ2 = −x0'(α − τ2_s·α̇)·τ2_s·α̇ for x (τ2_s = τ2·c/V) and 0
        for C_l^vor, whose target (Eq. 10) holds no τ2.

        Returns (x' as an array, ∂x'/∂x = a per state, ∂x'/∂ln τ1 and
        ∂x'/∂ln τ2 per state), the last three lists.
        """
        if dt <= 0.0:
            return np.array(x, dtype=float), [1.0, 1.0], [0.0, 0.0], [0.0, 0.0]
        flow, length = self.flow, self.flow.length_m
        targets, sensitivities = [], []
        for u in (u0, u1):
            tau2_s = seconds(tau2, length, u.airspeed)
            argument = u.alpha - tau2_s * u.alpha_dot
            targets.append((flow.x0(argument), self.vortex_roll_target(u)))
            sensitivities.append(-flow.x0.derivative(argument) * tau2_s * u.alpha_dot)
        T = seconds(tau1, length, 0.5 * (u0.airspeed + u1.airspeed))
        rate = -dt / T
        a = math.exp(rate)
        r = math.expm1(rate) / rate if rate else 1.0   # h/T below the smallest float: r → 1
        x_next, d_tau1 = [], []
        for xi, y0, y1, low, high in zip(np.asarray(x, dtype=float).tolist(), *targets,
                                         *(b.tolist() for b in self.state_bounds)):
            x_next.append(min(max(y1 * (1.0 - r) + y0 * (r - a) + xi * a, low), high))
            d_tau1.append((xi - y0) * a * dt / T - (y1 - y0) * (r - a))
        d_tau2 = [(1.0 - r) * sensitivities[1] + (r - a) * sensitivities[0], 0.0]
        return np.array(x_next), [a, a], d_tau1, d_tau2

    def outputs(self, x, u: Inputs, names=COEFFICIENTS) -> dict:
        """
        Return the coefficients (Eqs. 10–14) named in ``names``, all by default.

        The Kalman filter asks for the ones it fuses only, every sample.
        """
        d = self.d
        a = u.alpha
        V = (max(u.airspeed, MIN_AIRSPEED_MPS) if type(u.airspeed) is float
             else np.maximum(u.airspeed, MIN_AIRSPEED_MPS))
        g = blend(x[0], self.blend_a)
        pitch_plane = self._pitch_plane
        out = {}
        for name in names:
            if name in pitch_plane:
                upper, lower, rate, alpha_rate, control = pitch_plane[name]
                chord = self.geometry.chord_m
                out[name] = (upper(a) * g + lower(a) * (1.0 - g)
                             + d[rate] * (u.q * chord / V)
                             + d[alpha_rate] * (u.alpha_dot * chord / V)
                             + d[control] * u.elevator)
            elif name == 'C_l':
                span = self.geometry.span_m
                out[name] = (x[1] + self._lbeta(a) * u.beta + d['C_lp'] * (u.p * span / V)
                             + d['C_lr'] * (u.r * span / V)
                             + d['C_lbeta_dot'] * (u.beta_dot * span / V)
                             + d['C_lda'] * u.aileron + d['C_ldr'] * u.rudder)
            elif name == 'C_X':
                out[name] = (self._X0(a) + d['C_Xq'] * (u.q * self.geometry.chord_m / V)
                             + d['C_Xde'] * u.elevator)
            elif name == 'C_Y':
                span = self.geometry.span_m
                out[name] = (d['C_Ybeta'] * u.beta + d['C_Yp'] * (u.p * span / V)
                             + d['C_Yr'] * (u.r * span / V) + d['C_Yda'] * u.aileron
                             + d['C_Ydr'] * u.rudder)
            elif name == 'C_n':
                span = self.geometry.span_m
                out[name] = (self._nbeta(a) * u.beta + d['C_np'] * (u.p * span / V)
                             + d['C_nr'] * (u.r * span / V) + d['C_nda'] * u.aileron
                             + d['C_ndr'] * u.rudder)
            else:
                raise AerostateError(f'aircraft: no output named {name!r}')
        return out

    def output_jacobian(self, x, u: Inputs, names=COEFFICIENTS):
        """
        ∂C/∂x of the coefficients named in ``names``, a (len(names), 2) array.

        For the Kalman filter.

        Only C_Z and C_m depend on x (through g), and only C_l on C_l^vor.
        """
        a = u.alpha
        rows = []
        for name in names:
            if name in self._pitch_plane:
                upper, lower = self._pitch_plane[name][:2]
                rows.append(((upper(a) - lower(a)) * blend_slope(x[0], self.blend_a), 0.0))
            elif name == 'C_l':
                rows.append((0.0, 1.0))
            else:
                rows.append((0.0, 0.0))
        return np.array(rows)

    def static_outputs(self, alpha) -> dict:
        """C^st(α): steady flow at β = 0, no rates, controls neutral."""
        x0 = self.flow.x0(alpha)
        g = blend(x0, self.blend_a)
        out = {'C_X': self._X0(alpha)}
        for name, (upper, lower, *_) in self._pitch_plane.items():
            out[name] = upper(alpha) * g + lower(alpha) * (1.0 - g)
        return out

    def forced_oscillation_derivatives(self, alpha: float, reduced_frequency: float,
                                       output: str = 'C_Z'):
        """
        Pitch forced-oscillation derivatives of C_Z or C_m (Eq. 8 applied to Eq. 13).

        With ∂C/∂x = (C_1 − C_2)·g'(x0) and K = −(τ1 + τ2)·∂C/∂x·x0', k = ω·c̄/V:

            C_α^fo          = dC^st/dα + K·k²τ1/(1 + k²τ1²)
            (C_q + C_α̇)^fo  = C_q^att + C_α̇^att + K/(1 + k²τ1²)
        """
        if output not in self._pitch_plane:
            raise AerostateError(
                f'derivatives: the aircraft model linearizes C_Z or C_m, not {output}')
        upper, lower, rate, alpha_rate, _ = self._pitch_plane[output]
        x0 = self.flow.x0(alpha)
        slope_x0 = self.flow.x0.derivative(alpha)
        g = blend(x0, self.blend_a)
        d_x = (upper(alpha) - lower(alpha)) * blend_slope(x0, self.blend_a)
        d_alpha = upper.derivative(alpha) * g + lower.derivative(alpha) * (1.0 - g)
        gain = -(self.flow.tau1 + self.flow.tau2) * d_x * slope_x0
        k, t1 = reduced_frequency, self.flow.tau1
        lag = 1.0 + (k * t1) ** 2
        in_phase = d_alpha + d_x * slope_x0 + gain * k * k * t1 / lag
        out_of_phase = self.d[rate] + self.d[alpha_rate] + gain / lag
        return in_phase, out_of_phase
