"""
The truth history of a synthesized run: what the sensors sample.

Wind-tunnel rigs return a :class:`TruthHistory`; the JSBSim flight
simulation returns its own, aircraft-specific record
(:class:`aerostate_ros.sim.flight.FlightHistory`), which
:meth:`TruthHistory.from_flight` converts. This type is the one the sensor
models read; it is generic over the flow states (x for an airfoil, x_l and
x_r for a rolling delta wing, x and C_l^vor for an aircraft). Every array
is SI, radians, body axes FRD (``base_link_frd``, the PX4/MAVROS name); vectors are
(N, 3) arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.aircraft import COEFFICIENTS
import numpy as np


@dataclass
class TruthHistory:
    """
    Sampled truth of one run, every field an array over ``t``.

    Kinematics of the air-relative motion at the CG:

    * ``velocity``: (u, v, w), velocity of the CG relative to the air mass, m/s,
      with α = atan2(w, u), β = asin(v/V), V = |velocity| (``alpha``, ``beta``,
      ``airspeed`` hold these, and ``alpha_dot``, ``beta_dot`` their rates);
    * ``rates``: body rates (p, q, r) relative to the air mass (and the
      Earth), rad/s; ``angular_acceleration`` their time derivative, rad/s²;
      ``earth_rate`` the Earth's rotation in body axes, which a gyro adds
      (zero for a tunnel rig, where it is neglected);
    * ``euler``: (φ, θ, ψ), rad (ZYX);
    * ``specific_force``: (aerodynamic + thrust + support force)/m at the CG,
      m/s², gravity not removed (REP-145: at rest it reads 1 g upward,
      f_z = −g in FRD);
    * ``controls``: (elevator, aileron, rudder), rad;
    * ``dynamic_pressure`` q̄ = ½ρV², Pa; ``density`` ρ, kg/m³;
    * ``flow_state``/``flow_state_rate``: the model's internal states and
      their time derivatives, columns named by ``flow_state_names``;
    * ``coefficients``: (C_X, C_Y, C_Z, C_l, C_m, C_n) in the body frame FRD,
      nondimensional; NaN for a component the model does not describe;
    * ``thrust``: (T_x, T_y, T_z), N, body FRD (zero on a wind-tunnel rig).
    """

    t: np.ndarray
    velocity: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    airspeed: np.ndarray
    alpha_dot: np.ndarray
    beta_dot: np.ndarray
    rates: np.ndarray
    earth_rate: np.ndarray
    angular_acceleration: np.ndarray
    euler: np.ndarray
    specific_force: np.ndarray
    controls: np.ndarray
    dynamic_pressure: np.ndarray
    density: np.ndarray
    flow_state: np.ndarray
    flow_state_rate: np.ndarray
    coefficients: np.ndarray
    thrust: np.ndarray
    flow_state_names: tuple = field(default=())

    def __post_init__(self):
        n = len(self.t)
        if n < 2 or np.any(np.diff(self.t) <= 0.0):
            raise AerostateError('truth history: needs at least 2 strictly increasing times')
        for f in fields(self):
            if f.name in ('t', 'flow_state_names'):
                continue
            value = np.asarray(getattr(self, f.name), dtype=float)
            if value.shape[0] != n:
                raise AerostateError(f'truth history: {f.name} has {value.shape[0]} rows, '
                                     f'expected {n}')
            setattr(self, f.name, value)
        if self.coefficients.shape != (n, len(COEFFICIENTS)):
            raise AerostateError('truth history: coefficients must be (N, 6)')
        if self.flow_state.shape != (n, len(self.flow_state_names)):
            raise AerostateError('truth history: flow_state columns must match flow_state_names')
        self.flow_state_rate = self.flow_state_rate.reshape(self.flow_state.shape)

    @classmethod
    def from_flight(cls, history) -> 'TruthHistory':
        """
        Return the truth of a JSBSim :class:`~aerostate_ros.sim.flight.FlightHistory`.

        Thrust acts along +x through the CG: thrust = (T, 0, 0).
        """
        n = len(history.t)
        zeros = np.zeros(n)
        return cls(
            t=history.t, velocity=history.air_velocity, alpha=history.alpha, beta=history.beta,
            airspeed=history.airspeed, alpha_dot=history.alpha_dot, beta_dot=history.beta_dot,
            rates=history.body_rates, earth_rate=history.earth_rate,
            angular_acceleration=history.angular_acceleration,
            euler=np.column_stack((history.phi, history.theta, history.psi)),
            specific_force=history.specific_force,
            controls=np.column_stack((history.elevator, history.aileron, history.rudder)),
            dynamic_pressure=history.qbar, density=history.density,
            flow_state=history.flow_states,
            flow_state_rate=np.column_stack((history.x_dot, history.C_l_vor_dot)),
            coefficients=history.coefficients,
            thrust=np.column_stack((history.thrust, zeros, zeros)),
            flow_state_names=('x', 'C_l_vor'))

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def coefficient(self, name: str) -> np.ndarray:
        """One column of :attr:`coefficients` by name (C_X … C_n)."""
        return self.coefficients[:, COEFFICIENTS.index(name)]

    def state(self, name: str) -> np.ndarray:
        """One flow state by name (e.g. ``x``)."""
        if name not in self.flow_state_names:
            raise AerostateError(f'truth history: no flow state {name!r} '
                                 f"(have {', '.join(self.flow_state_names)})")
        return self.flow_state[:, self.flow_state_names.index(name)]


__all__ = ['TruthHistory']
