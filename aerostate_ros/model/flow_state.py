"""
The internal flow-state variable x and its governing ODE.

x ∈ [0, 1] is the nondimensional separation-point position on an airfoil or
the vortex-breakdown position on a delta wing; for a whole aircraft it is a
generalized flow state without a definite physical meaning. x = 1 is
attached (unburst) flow, x = 0 fully separated (burst at the apex).

Eq. 3 (Goman & Khrabrov 1994):  τ1·dx/dt + x = x0(α − τ2·α̇)
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.base import Inputs, RelaxationModel, seconds
import numpy as np
from scipy.interpolate import PchipInterpolator


class Table1D:
    """
    y(α) from a table, shape-preserving cubic (PCHIP), constant beyond the ends.

    PCHIP (Fritsch–Carlson, scipy's ``PchipInterpolator``) is monotone
    between monotone data, so a table in [0, 1] never overshoots out of it.
    Scalar calls are evaluated from scipy's piecewise-polynomial
    coefficients with a bisection and Horner's rule: the filter calls this
    tens of thousands of times a second and scipy's per-call overhead
    (~10 µs) would dominate.
    """

    def __init__(self, alpha, values, name: str = 'table'):
        alpha = np.asarray(alpha, dtype=float)
        values = np.asarray(values, dtype=float)
        if alpha.ndim != 1 or alpha.shape != values.shape or len(alpha) < 2:
            raise AerostateError(f'{name}: needs two equally long lists of at least 2 points')
        if not np.all(np.isfinite(alpha)) or not np.all(np.isfinite(values)):
            raise AerostateError(f'{name}: contains a non-finite value')
        if np.any(np.diff(alpha) <= 0.0):
            raise AerostateError(f'{name}: alpha grid is not strictly increasing')
        self.name = name
        self.alpha = alpha
        self.values = values
        self._spline = PchipInterpolator(alpha, values, extrapolate=False)
        self._dspline = self._spline.derivative()
        self._breaks = alpha.tolist()
        # PCHIP is cubic: per interval (c3, c2, c1, c0), highest power first; its derivative's
        # three. Horner's rule on them, unrolled below.
        self._coeffs = self._spline.c.T.tolist()
        self._dcoeffs = self._dspline.c.T.tolist()
        self._ends = (float(values[0]), float(values[-1]))
        # The last scalar α and value: the estimator evaluates each table 2–3 times per sample
        # at the same α (innovation, Jacobian, estimate, quasi-steady baseline).
        self._last_alpha = self._last_value = None

    @property
    def alpha_range(self):
        return self.alpha[0], self.alpha[-1]

    def __call__(self, alpha):
        # type() first: np.ndim costs ~0.5 µs, and the filter calls this ~10^5 times a second.
        if type(alpha) is float or np.ndim(alpha) == 0:
            a = float(alpha)
            if a == self._last_alpha:
                return self._last_value
            breaks = self._breaks
            if a <= breaks[0]:
                y = self._ends[0]
            elif a >= breaks[-1]:
                y = self._ends[1]
            else:
                i = bisect.bisect_right(breaks, a) - 1
                s = a - breaks[i]
                c3, c2, c1, c0 = self._coeffs[i]
                y = ((c3 * s + c2) * s + c1) * s + c0
            self._last_alpha, self._last_value = a, y
            return y
        a = np.asarray(alpha, dtype=float)
        y = self._spline(np.clip(a, self.alpha[0], self.alpha[-1]))
        return y

    def derivative(self, alpha):
        """dy/dα, zero beyond the table ends (where the value is held)."""
        if type(alpha) is float or np.ndim(alpha) == 0:
            a = float(alpha)
            breaks = self._breaks
            if a <= breaks[0] or a >= breaks[-1]:
                return 0.0
            i = bisect.bisect_right(breaks, a) - 1
            s = a - breaks[i]
            c2, c1, c0 = self._dcoeffs[i]
            return (c2 * s + c1) * s + c0
        a = np.asarray(alpha, dtype=float)
        inside = (a > self.alpha[0]) & (a < self.alpha[-1])
        return np.where(inside, self._dspline(np.clip(a, self.alpha[0], self.alpha[-1])), 0.0)


class SmoothSeparation:
    """
    x0(α) = ½·(1 − tanh(a1·(α − α*))), a1 in 1/rad, α* in rad.

    The smooth static separation (breakdown) curve used for the aircraft and
    for identification: α* is where the flow is half separated, a1 the
    steepness (the transition is ≈ 2/a1 rad wide).
    """

    def __init__(self, a1: float, alpha_star: float):
        if not (a1 > 0.0 and math.isfinite(a1)):
            raise AerostateError(f'x0.a1: must be a positive number, got {a1!r}')
        if not math.isfinite(alpha_star):
            raise AerostateError(f'x0.alpha_star_deg: must be finite, got {alpha_star!r}')
        self.a1 = float(a1)
        self.alpha_star = float(alpha_star)

    def __call__(self, alpha):
        if type(alpha) is float or np.ndim(alpha) == 0:
            return 0.5 * (1.0 - math.tanh(self.a1 * (float(alpha) - self.alpha_star)))
        return 0.5 * (1.0 - np.tanh(self.a1 * (np.asarray(alpha, float) - self.alpha_star)))

    def derivative(self, alpha):
        if type(alpha) is float or np.ndim(alpha) == 0:
            t = math.tanh(self.a1 * (float(alpha) - self.alpha_star))
            return -0.5 * self.a1 * (1.0 - t * t)
        t = np.tanh(self.a1 * (np.asarray(alpha, float) - self.alpha_star))
        return -0.5 * self.a1 * (1.0 - t * t)


def common_alpha_range(*ranges):
    """Return the intersection of (low, high) α intervals."""
    return max(low for low, _ in ranges), min(high for _, high in ranges)


class TabulatedSeparation(Table1D):
    """x0(α) from a table with values in [0, 1] (PCHIP, no overshoot)."""

    def __init__(self, alpha, values, name: str = 'x0'):
        super().__init__(alpha, values, name=name)
        if np.any(self.values < 0.0) or np.any(self.values > 1.0):
            raise AerostateError(f'{name}: values must lie in [0, 1]')


@dataclass(frozen=True)
class FlowStateDynamics:
    """
    Eq. 3 of Goman & Khrabrov (1994): τ1·dx/dt + x = x0(α − τ2·α̇).

    τ1 (relaxation) and τ2 (quasi-steady delay: circulation and boundary-
    layer convection lags) are in units of ``length_m``/V, the paper's c/V;
    they become seconds with the current airspeed.
    """

    x0: object                # SmoothSeparation | TabulatedSeparation
    tau1: float               # c/V
    tau2: float               # c/V
    length_m: float           # the c of c/V

    def __post_init__(self):
        for key in ('tau1', 'tau2'):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0.0):
                raise AerostateError(f'{key}: must be a non-negative number, got {value!r}')
        if not self.tau1 > 0.0:
            raise AerostateError(f'tau1: must be positive, got {self.tau1!r}')
        if not (self.length_m > 0.0 and math.isfinite(self.length_m)):
            raise AerostateError(f'reference length: must be positive, got {self.length_m!r}')

    @property
    def alpha_range(self):
        """(lowest, highest) α in rad that x0 is tabulated for; unbounded for the smooth form."""
        return getattr(self.x0, 'alpha_range', (-math.inf, math.inf))

    def tau1_s(self, airspeed: float) -> float:
        return seconds(self.tau1, self.length_m, airspeed)

    def tau2_s(self, airspeed: float) -> float:
        return seconds(self.tau2, self.length_m, airspeed)

    def delayed_alpha(self, u: Inputs) -> float:
        """α − τ2·α̇, the argument of x0 in Eq. 3."""
        return u.alpha - self.tau2_s(u.airspeed) * u.alpha_dot

    def target(self, u: Inputs) -> float:
        return self.x0(self.delayed_alpha(u))


class SeparationModel(RelaxationModel):
    """The bare flow-state ODE of Eq. 3 as a model whose only output is x."""

    state_names = ('x',)
    output_names = ('x',)

    def __init__(self, flow: FlowStateDynamics):
        self.flow = flow

    @property
    def state_bounds(self):
        return np.zeros(1), np.ones(1)

    def targets(self, u: Inputs):
        return np.array([self.flow.target(u)])

    def time_constants(self, u: Inputs):
        return np.array([self.flow.tau1_s(u.airspeed)])

    def outputs(self, x, u: Inputs) -> dict:
        return {'x': float(x[0])}
