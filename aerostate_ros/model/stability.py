"""
Short-period stability with the flow state (beyond Goman & Khrabrov 1994).

The aircraft's flow state x (Eq. 13) adds a lagged degree of freedom to
the pitch dynamics. This module linearizes the coupled short-period +
flow-state system of an :class:`Aircraft` about a trim point and compares
its eigenvalues with those of the quasi-steady model (x = x0(α) at once,
no flow state), which shows what the flow lag does to the short period.

Short-period model (constant airspeed V, body axes FRD, β = 0), states
z = (α, q, x):

    α̇ = q + k_N·[N(α, q, α̇, x) − N_e],   N = C_Z·cos α − C_X·sin α
    q̇ = k_M·C_m(α, q, α̇, x)
    τ1·ẋ + x = x0(α − τ2·α̇)                              (Eq. 13)

with k_N = q̄S/(mV) (1/s), k_M = q̄Sc̄/I_yy (1/s²), q̄ = ½ρV². The first
line is the α kinematics of planar flight, α̇ = q − γ̇ with
γ̇ = (Z·cos α − X·sin α)/(mV) + g·cos γ/V (Z, X the aerodynamic forces).
Short-period approximation: V constant, the flight path held at γ = 0, so
gravity contributes the constant g/V; thrust is not modelled. The constant
−k_N·N_e replaces it so that the trim is an equilibrium at any (α_e, V);
it drops out of the Jacobian, so the eigenvalues are those of the standard
perturbation equations. The trim is 1-g level flight only where lift
equals weight; :attr:`TrimPoint.load_factor` n = −N_e·q̄S/(m·g) says which
load factor the trim normal force implies (n ≠ 1: the perturbation model
of a manoeuvre held at that n). Trim: q_e = 0, α̇_e = 0, x_e = x0(α_e),
C_m(α_e, δe) = 0.

Linearization. α̇ appears on both sides: C_Z and C_m carry C_Zα̇, C_mα̇
(Eq. 13) and x0's argument carries τ2. Writing ż = f(z, α̇), the
perturbations obey δż = F_z·δz + F_α̇·δα̇ with δα̇ = δż_1, i.e. the
descriptor form

    E·δż = A·δz,   E = I − F_α̇·e1ᵀ,   A = F_z

solved as the generalized eigenproblem (scipy.linalg.eig(A, E)). With
T = c̄/V, g = g(x_e) the blend of Eq. 14, g' its slope, ' = d/dα, τ in
seconds, all at trim:

    C_Z,α = C_Z1'·g + C_Z2'·(1 − g)     C_Z,x = (C_Z1 − C_Z2)·g'
    C_Z,q = C_Zq·T   C_Z,α̇ = C_Zα̇·T   (C_m likewise)   C_X,α = C_X0'   C_X,q = C_Xq·T
    N_α = C_Z,α·cos α − C_Z·sin α − C_X,α·sin α − C_X·cos α
    N_q = C_Z,q·cos α − C_X,q·sin α     N_x = C_Z,x·cos α     N_α̇ = C_Z,α̇·cos α

    A = | k_N·N_α        1 + k_N·N_q    k_N·N_x   |     F_α̇ = | k_N·N_α̇        |
        | k_M·C_m,α      k_M·C_m,q      k_M·C_m,x |            | k_M·C_m,α̇      |
        | x0'(α_e)/τ1    0              −1/τ1     |            | −τ2·x0'(α_e)/τ1 |

The quasi-steady comparison (no flow state, τ1 = τ2 = 0) eliminates x with
x = x0(α): the 2×2 block with C_α → C_α + C_x·x0' and no τ2 term.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.aircraft import Aircraft, blend, blend_slope
from aerostate_ros.model.base import Inputs
import numpy as np
import scipy.linalg
from scipy.optimize import brentq

STANDARD_GRAVITY = 9.80665            # m/s²
SEA_LEVEL_DENSITY = 1.225             # kg/m³, ISA


def _require_aircraft(model):
    if not isinstance(model, Aircraft):
        raise AerostateError(
            f'stability: needs an aircraft configuration (model: aircraft), got '
            f'{type(model).__name__}')


# Flight conditions the trim and linearization stay finite over (beyond them the dynamic
# pressure or the time scale c/V overflows); any real flight or tunnel lies well inside.
AIRSPEED_RANGE_MPS = (1e-2, 1e4)
AIR_DENSITY_RANGE = (1e-4, 1e4)


def _check_flight_condition(airspeed: float, air_density: float):
    if not (math.isfinite(airspeed) and airspeed > 0.0):
        raise AerostateError(f'airspeed: must be a positive number of m/s, got {airspeed!r}')
    if not (math.isfinite(air_density) and air_density > 0.0):
        raise AerostateError(
            f'air density: must be a positive number of kg/m³, got {air_density!r}')
    low, high = AIRSPEED_RANGE_MPS
    if not low <= airspeed <= high:
        raise AerostateError(f'airspeed: must lie in [{low:g}, {high:g}] m/s, got {airspeed:g}')
    low, high = AIR_DENSITY_RANGE
    if not low <= air_density <= high:
        raise AerostateError(f'air density: must lie in [{low:g}, {high:g}] kg/m³, '
                             f'got {air_density:g}')


@dataclass(frozen=True)
class TrimPoint:
    """Equilibrium of the short-period model: q = 0, α̇ = 0, x = x0(α), C_m = 0."""

    alpha: float              # rad
    airspeed: float           # m/s
    elevator: float           # rad
    x: float
    air_density: float        # kg/m³
    load_factor: float        # n = lift/weight the trim normal force implies


def _trim_point(aircraft: Aircraft, alpha: float, elevator: float, airspeed: float,
                air_density: float) -> TrimPoint:
    x = aircraft.flow.x0(alpha)
    coefficients = aircraft.outputs((x, 0.0), Inputs(alpha, airspeed, elevator=elevator))
    normal = coefficients['C_Z'] * math.cos(alpha) - coefficients['C_X'] * math.sin(alpha)
    qbar_s = 0.5 * air_density * airspeed ** 2 * aircraft.geometry.area_m2
    load_factor = -normal * qbar_s / (aircraft.mass.mass_kg * STANDARD_GRAVITY)
    return TrimPoint(alpha, airspeed, elevator, x, air_density, load_factor)


def trim_for_alpha(aircraft: Aircraft, alpha: float, airspeed: float,
                   air_density: float = SEA_LEVEL_DENSITY) -> TrimPoint:
    """
    Return the trim at angle of attack ``alpha`` (rad): the elevator that zeroes C_m.

    C_m is affine in δe (Eq. 13), so δe = −C_m(α, x0(α), δe = 0)/C_mδe.
    The static C_m does not depend on V, so neither does δe.
    """
    _require_aircraft(aircraft)
    _check_flight_condition(airspeed, air_density)
    low, high = aircraft.alpha_range
    if not low <= alpha <= high:
        raise AerostateError(
            f"trim: alpha {math.degrees(alpha):g} deg is outside the aircraft's tables "
            f'[{math.degrees(low):g}, {math.degrees(high):g}] deg')
    x = aircraft.flow.x0(alpha)
    pitching = aircraft.outputs((x, 0.0), Inputs(alpha, airspeed))['C_m']
    elevator = -pitching / aircraft.d['C_mde']
    return _trim_point(aircraft, alpha, elevator, airspeed, air_density)


def trim_for_elevator(aircraft: Aircraft, elevator: float, airspeed: float,
                      air_density: float = SEA_LEVEL_DENSITY) -> tuple:
    """
    All trims with elevator ``elevator`` (rad) in the aircraft's table range, ascending α.

    Roots of C_m(α, x0(α), δe) = 0 bracketed on a 0.25° grid and refined
    with brentq. Raises :class:`AerostateError` when there is none.
    """
    _require_aircraft(aircraft)
    _check_flight_condition(airspeed, air_density)

    def pitching(alpha):
        x = aircraft.flow.x0(alpha)
        return aircraft.outputs((x, 0.0), Inputs(alpha, airspeed, elevator=elevator))['C_m']

    low, high = aircraft.alpha_range
    grid = np.linspace(low, high, int(round(math.degrees(high - low) / 0.25)) + 1)
    values = np.array([pitching(a) for a in grid])
    roots = [brentq(pitching, grid[i], grid[i + 1], xtol=1e-13)
             for i in np.flatnonzero(values[:-1] * values[1:] < 0.0)]
    roots += list(grid[values == 0.0])
    if not roots:
        raise AerostateError(
            f'trim: no angle of attack in {math.degrees(low):.0f}..{math.degrees(high):.0f} deg '
            f'trims C_m with elevator {math.degrees(elevator):.2f} deg')
    return tuple(_trim_point(aircraft, a, elevator, airspeed, air_density) for a in sorted(roots))


@dataclass(frozen=True)
class Mode:
    """
    One eigenvalue λ (1/s) with its natural frequency |λ| (rad/s) and damping ratio −Re λ/|λ|.

    A real λ has damping ratio +1 (decaying) or −1 (diverging).
    """

    eigenvalue: complex

    @property
    def natural_frequency(self) -> float:
        return abs(self.eigenvalue)

    @property
    def damping_ratio(self) -> float:
        magnitude = abs(self.eigenvalue)
        return -self.eigenvalue.real / magnitude if magnitude > 0.0 else float('nan')

    @property
    def oscillatory(self) -> bool:
        return self.eigenvalue.imag != 0.0


class ShortPeriod:
    """
    Coupled short-period + flow-state dynamics of an :class:`Aircraft` about a trim.

    States z = (α, q, x); see the module docstring for the equations and
    the derivation of :meth:`linearization`.
    """

    state_names = ('alpha', 'q', 'x')

    def __init__(self, aircraft: Aircraft, trim: TrimPoint):
        _require_aircraft(aircraft)
        self.aircraft = aircraft
        self.trim = trim
        V = trim.airspeed
        qbar_s = 0.5 * trim.air_density * V * V * aircraft.geometry.area_m2
        self.normal_gain = qbar_s / (aircraft.mass.mass_kg * V)                      # k_N, 1/s
        self.pitch_gain = qbar_s * aircraft.geometry.chord_m / aircraft.mass.Iyy    # k_M, 1/s²
        self.chord_time = aircraft.geometry.chord_m / V                              # T = c̄/V, s
        self.trim_normal = self._normal(
            trim.alpha, self._coefficients(trim.alpha, 0.0, trim.x, 0.0))

    @property
    def trim_state(self):
        return np.array([self.trim.alpha, 0.0, self.trim.x])

    def _inputs(self, alpha, q, alpha_dot):
        return Inputs(alpha, self.trim.airspeed, alpha_dot=alpha_dot, q=q,
                      elevator=self.trim.elevator)

    def _coefficients(self, alpha, q, x, alpha_dot):
        return self.aircraft.outputs((x, 0.0), self._inputs(alpha, q, alpha_dot))

    @staticmethod
    def _normal(alpha, coefficients):
        return coefficients['C_Z'] * math.cos(alpha) - coefficients['C_X'] * math.sin(alpha)

    def rates(self, z):
        """
        ż = (α̇, q̇, ẋ) of the nonlinear model, with the implicit α̇ solved exactly.

        N is affine in α̇ (only C_Z carries α̇, as C_Zα̇·α̇·c̄/V), so
        α̇ = [q + k_N·(N(α̇ = 0) − N_e)] / (1 − k_N·C_Zα̇·(c̄/V)·cos α).
        """
        alpha, q, x = (float(v) for v in z)
        k_n = self.normal_gain
        normal_at_rest = self._normal(alpha, self._coefficients(alpha, q, x, 0.0))
        normal_per_alpha_dot = self.aircraft.d['C_Zalpha_dot'] * self.chord_time * math.cos(alpha)
        alpha_dot = ((q + k_n * (normal_at_rest - self.trim_normal))
                     / (1.0 - k_n * normal_per_alpha_dot))
        u = self._inputs(alpha, q, alpha_dot)
        pitch_acceleration = self.pitch_gain * self.aircraft.outputs((x, 0.0), u)['C_m']
        flow_rate = self.aircraft.derivatives((x, 0.0), u)[0]
        return np.array([alpha_dot, pitch_acceleration, flow_rate])

    def _partials(self):
        """Coefficient partials at trim (module docstring), as a dict."""
        ac, a, x = self.aircraft, self.trim.alpha, self.trim.x
        d, T = ac.d, self.chord_time
        t = ac.tables
        g, g_slope = blend(x, ac.blend_a), blend_slope(x, ac.blend_a)
        c = self._coefficients(a, 0.0, x, 0.0)
        cos_a, sin_a = math.cos(a), math.sin(a)
        Z_alpha = t['C_Z1'].derivative(a) * g + t['C_Z2'].derivative(a) * (1.0 - g)
        Z_x = (t['C_Z1'](a) - t['C_Z2'](a)) * g_slope
        X_alpha = t['C_X0'].derivative(a)
        return {
            'N_alpha': Z_alpha * cos_a - c['C_Z'] * sin_a - X_alpha * sin_a - c['C_X'] * cos_a,
            'N_q': d['C_Zq'] * T * cos_a - d['C_Xq'] * T * sin_a,
            'N_x': Z_x * cos_a,
            'N_alpha_dot': d['C_Zalpha_dot'] * T * cos_a,
            'm_alpha': t['C_m1'].derivative(a) * g + t['C_m2'].derivative(a) * (1.0 - g),
            'm_q': d['C_mq'] * T,
            'm_x': (t['C_m1'](a) - t['C_m2'](a)) * g_slope,
            'm_alpha_dot': d['C_malpha_dot'] * T,
            'x0_slope': ac.flow.x0.derivative(a),
            'tau1': ac.flow.tau1_s(self.trim.airspeed),
            'tau2': ac.flow.tau2_s(self.trim.airspeed),
        }

    def linearization(self):
        """(E, A) of the descriptor form E·δż = A·δz for z = (α, q, x)."""
        p, k_n, k_m = self._partials(), self.normal_gain, self.pitch_gain
        A = np.array([
            [k_n * p['N_alpha'], 1.0 + k_n * p['N_q'], k_n * p['N_x']],
            [k_m * p['m_alpha'], k_m * p['m_q'], k_m * p['m_x']],
            [p['x0_slope'] / p['tau1'], 0.0, -1.0 / p['tau1']],
        ])
        rate_column = np.array([k_n * p['N_alpha_dot'], k_m * p['m_alpha_dot'],
                                -p['tau2'] * p['x0_slope'] / p['tau1']])
        E = np.eye(3) - np.outer(rate_column, [1.0, 0.0, 0.0])
        return E, A

    def quasi_steady_linearization(self):
        """(E, A) for z = (α, q) with x = x0(α) at once (no flow state)."""
        p, k_n, k_m = self._partials(), self.normal_gain, self.pitch_gain
        slope = p['x0_slope']
        A = np.array([
            [k_n * (p['N_alpha'] + p['N_x'] * slope), 1.0 + k_n * p['N_q']],
            [k_m * (p['m_alpha'] + p['m_x'] * slope), k_m * p['m_q']],
        ])
        E = np.eye(2) - np.outer([k_n * p['N_alpha_dot'], k_m * p['m_alpha_dot']], [1.0, 0.0])
        return E, A

    def modes(self, flow_state: bool = True) -> tuple:
        """Eigenvalues as :class:`Mode`, one per conjugate pair (Im λ ≥ 0), slowest first."""
        E, A = self.linearization() if flow_state else self.quasi_steady_linearization()
        eigenvalues = scipy.linalg.eig(A, E, right=False)
        kept = [complex(v) for v in eigenvalues if v.imag >= 0.0]
        return tuple(Mode(v) for v in sorted(kept, key=lambda v: (abs(v), v.imag)))


STABILITY_COLUMNS = ('alpha_deg', 'elevator_deg', 'load_factor', 'x', 'model', 'eigenvalue_re',
                     'eigenvalue_im', 'natural_frequency_rad_s', 'damping_ratio')


def stability_table(aircraft: Aircraft, alphas, airspeed: float,
                    air_density: float = SEA_LEVEL_DENSITY) -> list:
    """
    Eigenvalues with and without the flow state at trims α_e ∈ ``alphas`` (rad).

    One row (a dict keyed by :data:`STABILITY_COLUMNS`) per eigenvalue with
    Im λ ≥ 0; ``model`` is ``flow_state`` (α, q, x) or ``quasi_steady`` (α, q).
    """
    rows = []
    for alpha in alphas:
        trim = trim_for_alpha(aircraft, alpha, airspeed, air_density)
        system = ShortPeriod(aircraft, trim)
        for model, flow_state in (('flow_state', True), ('quasi_steady', False)):
            for mode in system.modes(flow_state):
                rows.append({
                    'alpha_deg': math.degrees(alpha), 'elevator_deg': math.degrees(trim.elevator),
                    'load_factor': trim.load_factor, 'x': trim.x, 'model': model,
                    'eigenvalue_re': mode.eigenvalue.real, 'eigenvalue_im': mode.eigenvalue.imag,
                    'natural_frequency_rad_s': mode.natural_frequency,
                    'damping_ratio': mode.damping_ratio,
                })
    return rows


def format_stability_table(rows) -> str:
    """Return the rows of :func:`stability_table` as an aligned text table."""
    header = (f"{'alpha':>6} {'elev':>7} {'n':>6} {'x_e':>6}  {'model':<12} "
              f"{'Re(lambda)':>11} {'Im(lambda)':>11} {'w_n':>8} {'zeta':>7}")
    units = (f"{'deg':>6} {'deg':>7} {'':>6} {'':>6}  {'':<12} "
             f"{'1/s':>11} {'rad/s':>11} {'rad/s':>8} {'':>7}")
    lines = [header, units]
    previous = None
    for row in rows:
        if previous is not None and row['alpha_deg'] != previous:
            lines.append('')
        previous = row['alpha_deg']
        lines.append(
            f"{row['alpha_deg']:6.1f} {row['elevator_deg']:7.2f} {row['load_factor']:6.2f} "
            f"{row['x']:6.3f}  {row['model']:<12} {row['eigenvalue_re']:11.4f} "
            f"{row['eigenvalue_im']:11.4f} {row['natural_frequency_rad_s']:8.4f} "
            f"{row['damping_ratio']:7.3f}")
    return '\n'.join(lines)


__all__ = ['Mode', 'SEA_LEVEL_DENSITY', 'STABILITY_COLUMNS', 'STANDARD_GRAVITY', 'ShortPeriod',
           'TrimPoint', 'format_stability_table', 'stability_table', 'trim_for_alpha',
           'trim_for_elevator']
