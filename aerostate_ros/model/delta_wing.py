"""
Slender delta wing with vortex breakdown (Goman & Khrabrov 1994, Eqs. 5–12).

x is the vortex-breakdown position along the root chord, from the apex:
1 unburst over the whole wing, 0 burst at the apex.
"""

from __future__ import annotations

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.base import Inputs, MIN_AIRSPEED_MPS, RelaxationModel, seconds
from aerostate_ros.model.flow_state import common_alpha_range, FlowStateDynamics, Table1D
import numpy as np


def polhamus_lift(alpha, x, k_p, k_v):
    """
    C_L = k_p·sin α·cos²α + x²·k_v·sin²α·cos α (Goman & Khrabrov 1994, Eq. 5).

    Potential lift plus Polhamus vortex-suction lift on the unburst part of
    the wing (the x² factor).
    """
    s, c = np.sin(alpha), np.cos(alpha)
    return k_p * s * c * c + np.square(x) * k_v * s * s * c


class DeltaWing(RelaxationModel):
    """
    Delta wing in pitch (Goman & Khrabrov 1994, Eqs. 3, 5, 6).

    C_L = C_L^nl(α, x) + C_Lq^att·qc/V + C_Lα̇^att·α̇c/V, with c the root
    chord. k_p defaults to πA/2 and k_v to π.
    """

    state_names = ('x',)
    output_names = ('C_L',)
    primary_output = 'C_L'

    def __init__(self, flow: FlowStateDynamics, aspect_ratio: float, chord_m: float,
                 C_Lq: float = 0.0, C_Lalpha_dot: float = 0.0,
                 k_p: float | None = None, k_v: float = math.pi):
        if not aspect_ratio > 0.0:
            raise AerostateError(f'aspect_ratio: must be positive, got {aspect_ratio!r}')
        self.flow = flow
        self.aspect_ratio = float(aspect_ratio)
        self.chord_m = float(chord_m)
        self.k_p = math.pi * aspect_ratio / 2.0 if k_p is None else float(k_p)
        self.k_v = float(k_v)
        self.C_Lq = float(C_Lq)
        self.C_Lalpha_dot = float(C_Lalpha_dot)

    @property
    def state_bounds(self):
        return np.zeros(self.n_states), np.ones(self.n_states)

    @property
    def alpha_range(self):
        """α interval (rad) covered by x0(α); beyond it the tables hold their end values."""
        return self.flow.alpha_range

    def targets(self, u: Inputs):
        return np.array([self.flow.target(u)])

    def time_constants(self, u: Inputs):
        return np.full(self.n_states, self.flow.tau1_s(u.airspeed))

    def _attached_rate_lift(self, u: Inputs):
        scale = self.chord_m / np.maximum(u.airspeed, MIN_AIRSPEED_MPS)
        return self.C_Lq * u.q * scale + self.C_Lalpha_dot * u.alpha_dot * scale

    def outputs(self, x, u: Inputs) -> dict:
        return {'C_L': polhamus_lift(u.alpha, x[0], self.k_p, self.k_v)
                + self._attached_rate_lift(u)}

    def static_outputs(self, alpha) -> dict:
        return {'C_L': polhamus_lift(alpha, self.flow.x0(alpha), self.k_p, self.k_v)}

    def lift_partials(self, alpha: float, x: float):
        """(∂C_L^nl/∂α at fixed x, ∂C_L^nl/∂x) of Eq. 5."""
        s, c = math.sin(alpha), math.cos(alpha)
        d_alpha = (self.k_p * c * (c * c - 2.0 * s * s)
                   + x * x * self.k_v * s * (2.0 * c * c - s * s))
        d_x = 2.0 * x * self.k_v * s * s * c
        return d_alpha, d_x

    def breakdown_gain(self, alpha: float) -> float:
        """K(α) = −(τ1 + τ2)·∂C_L/∂x·dx0/dα (Goman & Khrabrov 1994, Eq. 7)."""
        _, d_x = self.lift_partials(alpha, self.flow.x0(alpha))
        return -(self.flow.tau1 + self.flow.tau2) * d_x * self.flow.x0.derivative(alpha)

    def forced_oscillation_derivatives(self, alpha: float, reduced_frequency: float,
                                       output: str = 'C_L'):
        """
        Pitch forced-oscillation derivatives (Goman & Khrabrov 1994, Eq. 8).

        For α = α1 + αs·sin ωt, q = α̇, k = ω·c/V, τ in c/V:

            C_Lα^fo         = C_Lα^st + K·k²τ1/(1 + k²τ1²)
            (C_Lq + C_Lα̇)^fo = C_Lq^att + C_Lα̇^att + K/(1 + k²τ1²)

        Returns (in_phase, out_of_phase).
        """
        if output != 'C_L':
            raise AerostateError(f'derivatives: Eq. 8 covers C_L, not {output}')
        x0 = self.flow.x0(alpha)
        d_alpha, d_x = self.lift_partials(alpha, x0)
        static_slope = d_alpha + d_x * self.flow.x0.derivative(alpha)
        gain = self.breakdown_gain(alpha)
        k, t1 = reduced_frequency, self.flow.tau1
        lag = 1.0 + (k * t1) ** 2
        in_phase = static_slope + gain * k * k * t1 / lag
        out_of_phase = self.C_Lq + self.C_Lalpha_dot + gain / lag
        return in_phase, out_of_phase


class DeltaWingRoll(DeltaWing):
    """
    Delta wing with asymmetric breakdown in sideslip (Goman & Khrabrov 1994, Eqs. 9–11).

    States x_l, x_r:  τ1·ẋ_l,r + x_l,r = x0(α − τ2·α̇) ± K_β·(β − τ3·β̇)  (Eq. 9,
    targets clipped to [0, 1]). The vortex rolling moment is
    C_l^vor = (dC_l^vor/dx)(α)·(x_l − x_r), which obeys Eq. 10 at constant α,
    and the total (Eq. 11)

        C_l = C_l^vor + C_lβ^att(α)·β + C_lp^att·pb/V + C_lβ̇^att·β̇b/V

    with b the lateral reference length (for the paper's wing, the
    semispan). The lift uses the mean of x_l² and x_r².
    """

    state_names = ('x_l', 'x_r')
    output_names = ('C_L', 'C_l')
    lateral_output = 'C_l'

    def __init__(self, flow: FlowStateDynamics, aspect_ratio: float, chord_m: float,
                 span_m: float, K_beta: float, tau3: float, dCl_vor_dx: Table1D,
                 C_l_beta: Table1D, C_lp: float = 0.0, C_lbeta_dot: float = 0.0, **pitch):
        super().__init__(flow, aspect_ratio, chord_m, **pitch)
        if not span_m > 0.0:
            raise AerostateError(f'reference.span_m: must be positive, got {span_m!r}')
        if not (math.isfinite(tau3) and tau3 >= 0.0):
            raise AerostateError(f'roll.tau3: must be a non-negative number, got {tau3!r}')
        self.span_m = float(span_m)
        self.K_beta = float(K_beta)
        self.tau3 = float(tau3)
        self.dCl_vor_dx = dCl_vor_dx
        self.C_l_beta = C_l_beta
        self.C_lp = float(C_lp)
        self.C_lbeta_dot = float(C_lbeta_dot)

    @property
    def alpha_range(self):
        """α interval (rad) covered by x0(α) and the roll tables."""
        return common_alpha_range(self.flow.alpha_range, self.dCl_vor_dx.alpha_range,
                                  self.C_l_beta.alpha_range)

    def sideslip_shift(self, u: Inputs) -> float:
        """K_β·(β − τ3·β̇), τ3 in c/V (Eq. 9)."""
        return self.K_beta * (u.beta - seconds(self.tau3, self.chord_m, u.airspeed) * u.beta_dot)

    def targets(self, u: Inputs):
        x0 = self.flow.target(u)
        shift = self.sideslip_shift(u)
        return np.clip(np.array([x0 + shift, x0 - shift]), 0.0, 1.0)

    def outputs(self, x, u: Inputs) -> dict:
        x_l, x_r = x[0], x[1]
        mean_square = 0.5 * (x_l * x_l + x_r * x_r)
        lift = polhamus_lift(u.alpha, np.sqrt(mean_square), self.k_p, self.k_v)
        scale = self.span_m / np.maximum(u.airspeed, MIN_AIRSPEED_MPS)
        roll = (self.dCl_vor_dx(u.alpha) * (x_l - x_r) + self.C_l_beta(u.alpha) * u.beta
                + self.C_lp * u.p * scale + self.C_lbeta_dot * u.beta_dot * scale)
        return {'C_L': lift + self._attached_rate_lift(u), 'C_l': roll}

    def roll_gain(self, alpha: float) -> float:
        """
        K_p(α) = −2·(dC_l^vor/dx)·K_β·sin α·(τ1 + τ3)·c/b (Eq. 12, derived from Eqs. 9–11).

        The paper fits K_p(α) freely; this is its value implied by the model.
        """
        return (-2.0 * self.dCl_vor_dx(alpha) * self.K_beta * math.sin(alpha)
                * (self.flow.tau1 + self.tau3) * self.chord_m / self.span_m)

    def roll_forced_oscillation_derivatives(self, alpha: float, reduced_frequency: float):
        """
        Rolling-sting derivatives (Goman & Khrabrov 1994, Eq. 12).

        Roll φ = φs·sin ωt about the body axis at incidence α, β = φ·sin α,
        p = φ̇, reduced frequency k = ω·b/V (the paper's V/b). With
        ωτ1 = k·τ1·c/b:

            (C_lp + C_lβ̇·sin α)^fo = C_lp^att + C_lβ̇^att·sin α + K_p/(1 + ω²τ1²)
            C_lβ^fo·sin α = sin α·[C_lβ^att + 2·D·K_β·(1 − ω²τ1τ3)/(1 + ω²τ1²)]

        D = dC_l^vor/dx. Returns (in_phase per unit φ, out_of_phase per unit pb/V).
        """
        wt1 = reduced_frequency * self.flow.tau1 * self.chord_m / self.span_m
        wt3 = reduced_frequency * self.tau3 * self.chord_m / self.span_m
        lag = 1.0 + wt1 * wt1
        s = math.sin(alpha)
        vortex = 2.0 * self.dCl_vor_dx(alpha) * self.K_beta
        in_phase = s * (self.C_l_beta(alpha) + vortex * (1.0 - wt1 * wt3) / lag)
        out_of_phase = self.C_lp + self.C_lbeta_dot * s + self.roll_gain(alpha) / lag
        return in_phase, out_of_phase
