"""
Airfoil with trailing-edge separation (Goman & Khrabrov 1994, Eqs. 2–4).

x is the separation-point position on the upper surface, chord fractions
from the leading edge: 1 attached, 0 separated at the leading edge.
"""

from __future__ import annotations

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.base import Inputs, RelaxationModel
from aerostate_ros.model.flow_state import FlowStateDynamics, TabulatedSeparation
import numpy as np


def kirchhoff_lift(alpha, x):
    """C_L = (π/2)·sin α·(1 + √x)² (Goman & Khrabrov 1994, Eq. 2)."""
    return 0.5 * np.pi * np.sin(alpha) * (1.0 + np.sqrt(x)) ** 2


def kirchhoff_center_of_pressure(x):
    """Centre of pressure aft of the nose, chords: [5(1 − √x)² + 4√x]/16 (Eq. 2)."""
    s = np.sqrt(x)
    return (5.0 * (1.0 - s) ** 2 + 4.0 * s) / 16.0


def separation_from_static_lift(alpha, lift) -> TabulatedSeparation:
    """
    x0(α) by inverting C_L^st(α) = (π/2)·sin α·(1 + √x0)² (Eq. 2).

    √x0 = √(2·C_L/(π·sin α)) − 1, clipped to [0, 1]. Near α = 0 both sides
    vanish; the flow is attached there, so x0 = 1 where sin α < 1e-3.
    """
    alpha = np.asarray(alpha, dtype=float)
    lift = np.asarray(lift, dtype=float)
    if alpha.shape != lift.shape:
        raise AerostateError('static_lift: alpha_deg and C_L must have the same length')
    x0 = np.ones_like(alpha)
    loaded = np.abs(np.sin(alpha)) >= 1e-3
    ratio = np.clip(2.0 * lift[loaded] / (np.pi * np.sin(alpha[loaded])), 0.0, None)
    x0[loaded] = np.clip(np.sqrt(ratio) - 1.0, 0.0, 1.0) ** 2
    return TabulatedSeparation(alpha, x0, name='static_lift (inverted to x0)')


class Airfoil(RelaxationModel):
    """
    Kirchhoff airfoil with the separation ODE (Goman & Khrabrov 1994, Eqs. 2–3).

    State x (separation point). Outputs C_L and C_m. C_m is about the
    leading edge in the aerospace convention (nose-up positive), so it is
    C_m = −C_L·x_cp(x): the paper's Eq. 2 quotes the magnitude C_L·x_cp.
    """

    state_names = ('x',)
    output_names = ('C_L', 'C_m')
    primary_output = 'C_L'

    def __init__(self, flow: FlowStateDynamics):
        self.flow = flow

    @property
    def state_bounds(self):
        return np.zeros(1), np.ones(1)

    @property
    def alpha_range(self):
        """α interval (rad) covered by x0(α); beyond it the tables hold their end values."""
        return self.flow.alpha_range

    def targets(self, u: Inputs):
        return np.array([self.flow.target(u)])

    def time_constants(self, u: Inputs):
        return np.array([self.flow.tau1_s(u.airspeed)])

    def outputs(self, x, u: Inputs) -> dict:
        lift = kirchhoff_lift(u.alpha, x[0])
        return {'C_L': lift, 'C_m': -lift * kirchhoff_center_of_pressure(x[0])}

    def static_outputs(self, alpha) -> dict:
        """C^st(α) = C(α, x0(α))."""
        x0 = self.flow.x0(alpha)
        lift = kirchhoff_lift(alpha, x0)
        return {'C_L': lift, 'C_m': -lift * kirchhoff_center_of_pressure(x0)}

    def forced_oscillation_derivatives(self, alpha: float, reduced_frequency: float,
                                       output: str = 'C_L'):
        """
        In-phase and out-of-phase C_L derivatives (Goman & Khrabrov 1994, Eq. 4).

        For α = α1 + αs·sin ωt with k = ω·c/V and τ in c/V:

            C_Lα^fo  = (π/2)·cos α·(1 + √x0)² + ∂C_L/∂x·x0'·(1 − k²τ1τ2)/(1 + k²τ1²)
            C_Lα̇^fo = −∂C_L/∂x·x0'·(τ1 + τ2)/(1 + k²τ1²)      (per unit α̇c/V)

        with ∂C_L/∂x = (π/2)·sin α·(1 + √x0)/√x0. Returns (in_phase, out_of_phase).
        """
        if output != 'C_L':
            raise AerostateError(f"derivatives: the airfoil's Eq. 4 covers C_L, not {output}")
        x0 = self.flow.x0(alpha)
        if x0 <= 0.0:
            raise AerostateError(
                f'derivatives: x0 = 0 at alpha = {math.degrees(alpha):.1f} deg, '
                'where ∂C_L/∂x of Eq. 4 is unbounded')
        s = math.sqrt(x0)
        dlift_dalpha = 0.5 * math.pi * math.cos(alpha) * (1.0 + s) ** 2
        dlift_dx = 0.5 * math.pi * math.sin(alpha) * (1.0 + s) / s
        slope = self.flow.x0.derivative(alpha)
        t1, t2, k = self.flow.tau1, self.flow.tau2, reduced_frequency
        lag = 1.0 + (k * t1) ** 2
        in_phase = dlift_dalpha + dlift_dx * slope * (1.0 - k * k * t1 * t2) / lag
        out_of_phase = -dlift_dx * slope * (t1 + t2) / lag
        return in_phase, out_of_phase
