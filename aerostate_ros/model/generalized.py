"""
Generalized flow-state dynamics, beyond Eq. 3 (Goman & Khrabrov 1994, Conclusion).

The paper's conclusion proposes two generalizations of Eq. 3,
τ1·ẋ + x = x0(α − τ2·α̇):

* a richer right-hand side x0(α, α̇, q, …): :class:`GeneralizedFlowState`
  and the relaxation model :class:`GeneralizedSeparation`;
* a nonlinear ẋ = F(x, α, α̇, q, …) whose steady form F(x, α, 0, …) = 0
  has bistable roots, i.e. static aerodynamic hysteresis:
  :class:`BistableSeparation`.

Both are models of the flow state only; the coefficients come from an
existing model's coefficient map g(x, u) (Eq. 1) through
:class:`ModelCoefficients`, so a model here is flow-state dynamics plus a
coefficient map, e.g. the bistable flow state with the aircraft's C_Z/C_m
blending (Eq. 14) or the Kirchhoff airfoil's C_L (Eq. 2).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.base import Inputs, RelaxationModel, seconds, StateSpaceModel
from aerostate_ros.model.flow_state import FlowStateDynamics
import numpy as np
from scipy.optimize import brentq


class ModelCoefficients:
    """
    The coefficient map g(x, u) of an existing model (Eq. 1), for a new flow state.

    ``model.outputs`` is evaluated with the flow state x in the model's
    first state slot and its other states (e.g. the aircraft's vortex
    rolling moment C_l^vor) held at zero. Only outputs that do not depend
    on those other states may be borrowed; this is checked here, so a
    wrong choice fails at construction rather than giving silent zeros.
    """

    def __init__(self, model: StateSpaceModel, outputs=None):
        if outputs is None:
            outputs = tuple(model.output_names)
        unknown = [name for name in outputs if name not in model.output_names]
        if unknown:
            raise AerostateError(f'coefficients: {type(model).__name__} has no output '
                                 f"{', '.join(unknown)}")
        self.model = model
        self.output_names = tuple(outputs)
        self._state = np.zeros(model.n_states)
        if model.n_states > 1:
            self._refuse_outputs_of_other_states()

    def _refuse_outputs_of_other_states(self):
        probe = Inputs(alpha=0.3, airspeed=50.0, beta=0.1)
        held = self.model.outputs(self._state, probe)
        disturbed = self.model.outputs(np.r_[0.0, np.ones(self.model.n_states - 1)], probe)
        coupled = [name for name in self.output_names
                   if not math.isclose(held[name], disturbed[name], rel_tol=0.0, abs_tol=1e-15)]
        if coupled:
            raise AerostateError(
                f"coefficients: {', '.join(coupled)} of {type(self.model).__name__} depend on "
                f"states other than x ({', '.join(self.model.state_names[1:])})")

    def __call__(self, x: float, u: Inputs) -> dict:
        state = self._state.copy()
        state[0] = x
        values = self.model.outputs(state, u)
        return {name: values[name] for name in self.output_names}


@dataclass(frozen=True)
class GeneralizedFlowState:
    """
    x0(α, α̇, q) as an effective angle: x0(α − τ2·α̇ − τq·q).

    Extends Eq. 3's right-hand side (Goman & Khrabrov 1994, Eq. 3 and
    Conclusion) with a pitch-rate term: τq (in units of c/V, like τ2; any
    sign) shifts the separation angle by −τq·q·c/V. Pitch rate changes the
    local incidence along the chord (the aft part sees α + q·ξ/V at ξ aft of
    the pitch axis), which α̇ alone does not capture: in a plunge α̇ ≠ 0,
    q = 0; in a pull-up at constant α, q ≠ 0, α̇ = 0. In a pure pitch
    oscillation (q = α̇) it acts as τ2 + τq, so only plunge or flight data
    separate the two. With τq = 0 the target is exactly Eq. 3's.
    """

    flow: FlowStateDynamics
    tau_q: float = 0.0        # c/V

    def __post_init__(self):
        if not math.isfinite(self.tau_q):
            raise AerostateError(f'tau_q: must be a finite number, got {self.tau_q!r}')

    @property
    def x0(self):
        return self.flow.x0

    def tau1_s(self, airspeed: float) -> float:
        return self.flow.tau1_s(airspeed)

    def effective_alpha(self, u: Inputs) -> float:
        """α − τ2·α̇ − τq·q (seconds-converted τ), the argument of x0."""
        return (self.flow.delayed_alpha(u)
                - seconds(self.tau_q, self.flow.length_m, u.airspeed) * u.q)

    def target(self, u: Inputs) -> float:
        return self.flow.x0(self.effective_alpha(u))


class _FlowStateOnly:
    """State x ∈ [0, 1] and outputs from an optional coefficient map (x alone if none)."""

    state_names = ('x',)

    def __init__(self, flow: GeneralizedFlowState, coefficients: ModelCoefficients | None = None):
        self.flow = flow
        self.coefficients = coefficients

    @property
    def output_names(self):
        return ('x',) if self.coefficients is None else self.coefficients.output_names

    @property
    def state_bounds(self):
        return np.zeros(1), np.ones(1)

    def outputs(self, x, u: Inputs) -> dict:
        if self.coefficients is None:
            return {'x': float(x[0])}
        return self.coefficients(float(x[0]), u)


class GeneralizedSeparation(_FlowStateOnly, RelaxationModel):
    """
    τ1·ẋ + x = x0(α − τ2·α̇ − τq·q), x ∈ [0, 1] (Goman & Khrabrov 1994, Eq. 3 generalized).

    A relaxation model, so it has the exact first-order-hold step of
    :class:`RelaxationModel`. With τq = 0 it is Eq. 3 exactly (same target,
    time constant and step as :class:`SeparationModel`).
    """

    def targets(self, u: Inputs):
        return np.array([self.flow.target(u)])

    def time_constants(self, u: Inputs):
        return np.array([self.flow.tau1_s(u.airspeed)])


@dataclass(frozen=True)
class Equilibrium:
    """A root of F(x, u) = 0 and its linearization ∂F/∂x (1/s): stable when negative."""

    x: float
    eigenvalue: float

    @property
    def stable(self) -> bool:
        return self.eigenvalue < 0.0


class BistableSeparation(_FlowStateOnly, StateSpaceModel):
    """
    Nonlinear flow state with static hysteresis (Goman & Khrabrov 1994, Conclusion).

        ẋ = F(x, u) = [x0(θ) − x]/τ1,   θ = α − τ2·α̇ − τq·q − κ·(x − ½)

    The flow state feeds back on its own separation angle: attached flow
    (x → 1) delays separation by κ/2, separated flow (x → 0) delays
    reattachment by κ/2 (κ = ``feedback_angle``, rad). κ = 0 is Eq. 3.
    Since 0 ≤ x0 ≤ 1, F ≥ 0 at x = 0 and F ≤ 0 at x = 1: x stays in [0, 1].

    Steady states solve x = x0(α − κ(x − ½)). For the smooth
    x0 = ½(1 − tanh(a1(α − α*))), with y = 2x − 1, z = a1(α − α*) and
    K = a1·κ/2, this is y = tanh(K·y − z): for K ≤ 1 one root at every α;
    for K > 1 three roots in the band |z| < K·y_f − artanh(y_f),
    y_f = √(1 − 1/K), two stable (attached and separated branches) and one
    unstable between them. ∂F/∂x = −(1 + κ·x0'(θ))/τ1, so a branch loses
    stability (a fold) where x0'(θ) = −1/κ. A slow α sweep up follows the
    attached branch to the upper fold and jumps down; a sweep down follows
    the separated branch to the lower fold and jumps up: a hysteresis loop.

    F is nonlinear in x (the target depends on x), so the closed-form step
    of :class:`RelaxationModel` (which solves τ·ẋ + x = y(t) for a y(t)
    independent of x) does not apply, and the ODE has no closed-form
    solution for a general x0; :meth:`step` is the base class's solve_ivp
    integration.
    """

    def __init__(self, flow: GeneralizedFlowState, feedback_angle: float,
                 coefficients: ModelCoefficients | None = None):
        if not (math.isfinite(feedback_angle) and feedback_angle >= 0.0):
            raise AerostateError(
                f'feedback_angle: must be a non-negative number, got {feedback_angle!r}')
        super().__init__(flow, coefficients)
        self.feedback_angle = float(feedback_angle)

    def separation_angle(self, x, u: Inputs):
        """θ = α − τ2·α̇ − τq·q − κ·(x − ½), the argument of x0."""
        return self.flow.effective_alpha(u) - self.feedback_angle * (np.asarray(x) - 0.5)

    def derivatives(self, x, u: Inputs):
        x = float(x[0])
        return np.array([(self.flow.x0(self.separation_angle(x, u)) - x)
                         / self.flow.tau1_s(u.airspeed)])

    def state_derivative(self, x: float, u: Inputs) -> float:
        """∂F/∂x = −(1 + κ·x0'(θ))/τ1, 1/s."""
        slope = self.flow.x0.derivative(self.separation_angle(x, u))
        return -(1.0 + self.feedback_angle * slope) / self.flow.tau1_s(u.airspeed)

    def equilibria(self, u: Inputs) -> tuple:
        """
        All roots of F(x, u) = 0 in [0, 1], ascending, as :class:`Equilibrium`.

        Between consecutive zeros of ∂F/∂x, F is monotone in x and has at
        most one root; those zeros are found first, so roots a hair apart
        near a fold are not merged by a grid.
        """
        def residual(x):
            return self.flow.x0(self.separation_angle(x, u)) - x

        def slope(x):
            angle = self.separation_angle(x, u)
            return -1.0 - self.feedback_angle * self.flow.x0.derivative(angle)

        grid = np.linspace(0.0, 1.0, 401)
        turning = _sign_change_roots(slope, grid)
        edges = [0.0, *turning, 1.0]
        roots = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            r_lo, r_hi = residual(lo), residual(hi)
            if r_lo == 0.0:
                roots.append(lo)
            elif r_lo * r_hi < 0.0:
                roots.append(brentq(residual, lo, hi, xtol=1e-14, rtol=1e-14))
        if residual(1.0) == 0.0:
            roots.append(1.0)
        roots = sorted(set(roots))
        return tuple(Equilibrium(x, self.state_derivative(x, u)) for x in roots)

    def steady_state(self, u: Inputs, branch: str = 'attached'):
        """Return the stable root reached from attached (x = 1) or separated (x = 0) flow."""
        if branch not in ('attached', 'separated'):
            raise AerostateError(f'branch: must be attached or separated, got {branch!r}')
        stable = [e.x for e in self.equilibria(u) if e.stable]
        return np.array([stable[-1] if branch == 'attached' else stable[0]])

    def fold_angles(self) -> tuple:
        """
        Angles of attack (rad, at α̇ = q = 0) where a branch appears or vanishes.

        At a fold F = 0 and ∂F/∂x = 0: x0'(θ) = −1/κ, x = x0(θ), and
        α = θ + κ·(x − ½). Returned ascending: (reattachment, stall) for a
        single hysteresis loop; empty when the flow is not bistable.
        """
        if self.feedback_angle == 0.0:
            return ()
        x0 = self.flow.x0
        critical = _sign_change_roots(lambda t: x0.derivative(t) + 1.0 / self.feedback_angle,
                                      np.linspace(-0.5 * math.pi, math.pi, 5401))
        return tuple(sorted(t + self.feedback_angle * (x0(t) - 0.5) for t in critical))


def _sign_change_roots(function, grid) -> list:
    """Roots of a scalar function bracketed by sign changes on a grid (brentq)."""
    values = np.array([function(v) for v in grid])
    roots = []
    for i in np.flatnonzero(values[:-1] * values[1:] < 0.0):
        roots.append(brentq(function, grid[i], grid[i + 1], xtol=1e-14, rtol=1e-14))
    roots.extend(grid[values == 0.0])
    return sorted(float(r) for r in roots)


__all__ = ['BistableSeparation', 'Equilibrium', 'GeneralizedFlowState',
           'GeneralizedSeparation', 'ModelCoefficients']
