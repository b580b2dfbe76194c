"""
The state-space abstraction of Goman & Khrabrov (1994), Eq. 1.

    dx/dt = f(x, u; p)        C = g(x, u; p)

Every model in this package (airfoil, delta wing, aircraft, the generalized
and bistable forms) is an instance of :class:`StateSpaceModel`: explicit
parameters ``p`` (the constructor), named states ``x``, the common input
vector ``u`` (:class:`Inputs`) and named outputs ``C`` (coefficients).

Most flow states of the paper obey a first-order relaxation,
T(u)·dx/dt + x = x_target(u) (Eqs. 3, 9, 10); :class:`RelaxationModel`
gives those a closed-form one-step discretization.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
import math

import numpy as np
from scipy.integrate import solve_ivp


@dataclass(frozen=True)
class Inputs:
    """
    Kinematic and control inputs h of the paper, SI units and radians.

    Rates are body rates (FRD): p roll, q pitch, r yaw, rad/s. ``alpha_dot``
    and ``beta_dot`` are rad/s. Control deflections in rad. Fields accept
    floats or equally shaped numpy arrays (vectorized output evaluation).
    """

    alpha: float
    airspeed: float
    alpha_dot: float = 0.0
    beta: float = 0.0
    beta_dot: float = 0.0
    p: float = 0.0
    q: float = 0.0
    r: float = 0.0
    elevator: float = 0.0
    aileron: float = 0.0
    rudder: float = 0.0

    def with_(self, **changes) -> 'Inputs':
        return replace(self, **changes)

    def interpolate(self, other: 'Inputs', weight: float) -> 'Inputs':
        """Linear blend (1 − weight)·self + weight·other, field by field."""
        keep = 1.0 - weight
        return Inputs(*[keep * getattr(self, name) + weight * getattr(other, name)
                        for name in INPUT_NAMES])


INPUT_NAMES = tuple(f.name for f in fields(Inputs))


class StateSpaceModel:
    """
    dx/dt = f(x, u), C = g(x, u) (Goman & Khrabrov 1994, Eq. 1).

    Subclasses define ``state_names``, ``output_names``, ``state_bounds``
    and implement :meth:`derivatives`, :meth:`outputs` and
    :meth:`steady_state`. :meth:`step` integrates f over one sample interval
    with the inputs held as a first-order hold between ``u0`` and ``u1``;
    relaxation models override it with their closed form.
    """

    state_names: tuple = ()
    output_names: tuple = ()

    @property
    def n_states(self) -> int:
        return len(self.state_names)

    @property
    def state_bounds(self):
        """(lower, upper) arrays; ±inf where a state is unbounded."""
        return (np.full(self.n_states, -np.inf), np.full(self.n_states, np.inf))

    def clamp(self, x):
        """Clip x to the state bounds; x is (n_states,) or (n_states, ...) (vectorized)."""
        x = np.asarray(x, dtype=float)
        lower, upper = self.state_bounds
        if x.ndim == 1:     # the filter's hot path; np.clip costs 3x more
            return np.minimum(np.maximum(x, lower), upper)
        trailing = (1,) * max(x.ndim - 1, 0)
        return np.clip(x, lower.reshape(lower.shape + trailing),
                       upper.reshape(upper.shape + trailing))

    def derivatives(self, x, u: Inputs):
        """f(x, u): time derivative of the state, 1/s."""
        raise NotImplementedError

    def outputs(self, x, u: Inputs) -> dict:
        """g(x, u): the aerodynamic coefficients, nondimensional."""
        raise NotImplementedError

    def steady_state(self, u: Inputs):
        """Return the state the model settles to with u held constant."""
        raise NotImplementedError

    def step(self, x, u0: Inputs, u1: Inputs, dt: float):
        """State after ``dt`` seconds, inputs varying linearly from u0 to u1."""
        if dt <= 0.0:
            return np.array(x, dtype=float)

        def rhs(t, state):
            return self.derivatives(state, u0.interpolate(u1, t / dt))

        sol = solve_ivp(rhs, (0.0, dt), np.asarray(x, dtype=float), method='LSODA',
                        rtol=1e-9, atol=1e-12)
        return self.clamp(sol.y[:, -1])

    def simulate(self, times, inputs, x_initial=None):
        """
        Step the model through sampled inputs; return states and outputs.

        ``inputs`` is a sequence of :class:`Inputs`, one per time. The state
        starts at ``x_initial`` or at the steady state of the first input.
        Returns ``(states, outputs)``: an (N, n_states) array and a dict of
        (N,) arrays keyed by output name.
        """
        times = np.asarray(times, dtype=float)
        x = self.steady_state(inputs[0]) if x_initial is None else np.asarray(x_initial, float)
        states = np.empty((len(times), self.n_states))
        outputs = {name: np.empty(len(times)) for name in self.output_names}
        for k, u in enumerate(inputs):
            if k > 0:
                x = self.step(x, inputs[k - 1], u, times[k] - times[k - 1])
            states[k] = x
            for name, value in self.outputs(x, u).items():
                outputs[name][k] = value
        return states, outputs


class RelaxationModel(StateSpaceModel):
    """
    States with first-order relaxation, T_i(u)·dx_i/dt + x_i = target_i(u).

    This is Eq. 3 of Goman & Khrabrov (1994) (and Eqs. 9, 10 for the
    lateral states). Subclasses implement :meth:`targets` and
    :meth:`time_constants` (seconds).

    The one-step discretization is exact when the target varies linearly
    over the step (first-order hold) and T is held at its value for the
    step's mean input. With a = exp(−h/T), targets y0 → y1:

        x(t+h) = y1 + (x(t) − y0)·a − (y1 − y0)·(T/h)·(1 − a)

    which reduces to x0 + (x − x0)·a when the target is held (Eq. 3 sheet).
    """

    def targets(self, u: Inputs):
        raise NotImplementedError

    def target_list(self, u: Inputs) -> list:
        """:meth:`targets` at scalar inputs, as Python floats (the step's fast path)."""
        return self.targets(u).tolist()

    def time_constants(self, u: Inputs):
        raise NotImplementedError

    def step_time_constants(self, u0: Inputs, u1: Inputs) -> list:
        """T_i held over a step from u0 to u1: at the step's mean input (a list)."""
        return self.time_constants(u0.interpolate(u1, 0.5)).tolist()

    def derivatives(self, x, u: Inputs):
        return (self.targets(u) - np.asarray(x, dtype=float)) / self.time_constants(u)

    def steady_state(self, u: Inputs):
        return self.clamp(self.targets(u))

    def step(self, x, u0: Inputs, u1: Inputs, dt: float):
        x = np.asarray(x, dtype=float)
        if dt <= 0.0:
            return x.copy()
        return np.array(self._step(x.tolist(), u0, u1, dt)[0])

    def step_with_decay(self, x, u0: Inputs, u1: Inputs, dt: float):
        """
        Return (:meth:`step`, the diagonal of :meth:`step_jacobian`) as lists of Python floats.

        Both come from one evaluation of targets and τ.

        The Kalman filter's prediction needs both every sample.
        """
        x = x.tolist() if isinstance(x, np.ndarray) else [float(xi) for xi in x]
        if dt <= 0.0:
            return x, [1.0] * len(x)
        return self._step(x, u0, u1, dt)

    def _step(self, x: list, u0: Inputs, u1: Inputs, dt: float):
        """
        (x(t+h), decay per state), lists.

        Python floats: with 1–3 states numpy's per-call
        overhead would be most of the cost, and the Kalman filter steps ~10^4 times a second.
        """
        # A filter steps u0 → u1, then u1 → u2: the targets at u1 are reused (Inputs is frozen).
        last_u, last_y = self._last_targets
        y0 = last_y if u0 is last_u else self.target_list(u0)
        y1 = self.target_list(u1)
        self._last_targets = (u1, y1)
        taus = self.step_time_constants(u0, u1)
        if self._bound_lists is None:
            self._bound_lists = tuple(b.tolist() for b in self.state_bounds)
        x_next, decay = [], []
        tau_before = None
        for xi, a0, a1, tau, low, high in zip(x, y0, y1, taus, *self._bound_lists):
            if tau != tau_before:        # states that share a τ share its exponentials
                rate = -dt / tau
                a = math.exp(rate)
                ramp = math.expm1(rate) / rate        # (T/h)·(1 − exp(−h/T))
                tau_before = tau
            x_next.append(min(max(a1 + (xi - a0) * a - (a1 - a0) * ramp, low), high))
            decay.append(a)
        return x_next, decay

    _last_targets = (None, None)
    _bound_lists = None

    def step_jacobian(self, u0: Inputs, u1: Inputs, dt: float):
        """∂x(t+h)/∂x(t): diagonal exp(−h/T), for the Kalman filter."""
        tau = self.step_time_constants(u0, u1)
        return np.diag(np.exp(-dt / np.asarray(tau, dtype=float)))


def seconds(tau_reduced: float, length_m: float, airspeed_mps: float) -> float:
    """Convert a time in units of length/V (e.g. c/V) to seconds."""
    return tau_reduced * length_m / max(airspeed_mps, MIN_AIRSPEED_MPS)


# Keeps τ and the rate normalizations finite at V → 0; well below the slowest
# configuration (the water tunnel, 0.1 m/s), which must not be clipped.
MIN_AIRSPEED_MPS = 0.01

__all__ = ['Inputs', 'INPUT_NAMES', 'StateSpaceModel', 'RelaxationModel', 'seconds',
           'MIN_AIRSPEED_MPS']
