"""
Wind-tunnel truth: the rigs of Goman & Khrabrov (1994), Figs. 2, 4, 5 and 6.

No JSBSim: each rig is a prescribed motion (or a 1-DOF free motion) of a
model of :mod:`aerostate_ros.model` in a uniform horizontal stream of speed
V and density ρ. The tunnel x axis points downstream; a model pitched to
incidence α has attitude θ = α, so the air-relative velocity in body FRD is
(V·cos α, 0, V·sin α).

Rigs:

* :func:`forced_pitch_oscillation`: α = α1 + αs·sin ωt, q = α̇ (Fig. 4, Eq. 8);
* :func:`forced_roll_oscillation`: rolling sting at incidence σ,
  φ = φs·sin ωt about the body x axis, p = φ̇ (Fig. 5, Eq. 12). The exact
  kinematics u = V·cos σ, v = V·sin σ·sin φ, w = V·sin σ·cos φ give
  β = asin(sin σ·sin φ), whose small-φ form is the paper's β = φ·sin α;
* :func:`airfoil_ramps`: up and down ramps between two angles at several
  rates α̇ (Figs. 1–2);
* :func:`free_pitch_release`: the model on a cardan joint at its reference
  point, free in pitch, held at a low α and released to a high-α trim with
  a fixed elevator (Fig. 6): I_yy·q̇ = q̄·S·c̄·C_m(α, x, q, α̇, δe), α̇ = q.

Truth is sampled at :data:`TRUTH_RATE_HZ`. Prescribed motions step the flow
state with the model's exact first-order-hold step
(:meth:`RelaxationModel.step`); the free rig integrates (α, q, flow states)
as one ODE with scipy's ``solve_ivp`` (DOP853).

Body coefficients. The airfoil (Kirchhoff, Eq. 2) and delta-wing (Polhamus,
Eq. 5) models give the lift C_L; both describe a force normal to the chord
plane (no leading-edge suction, skin friction neglected), so the body
components are C_X = 0, C_Z = −C_L/cos α (:func:`body_coefficients`), and
C_L = C_X·sin α − C_Z·cos α recovers the lift (:func:`lift_coefficient`).
Components a model does not describe are NaN.

The IMU of a tunnel model sits at the pivot, which does not move: its
specific force is the reaction to gravity only, f = −g_body (REP-145).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.aircraft import Aircraft, COEFFICIENTS
from aerostate_ros.model.base import Inputs
from aerostate_ros.model.config import build_model
from aerostate_ros.model.motions import alpha_rate, angular_frequency
from aerostate_ros.sim.truth import TruthHistory
import numpy as np
from scipy.integrate import solve_ivp

TRUTH_RATE_HZ = 400.0
STANDARD_GRAVITY = 9.80665          # m/s²
SEA_LEVEL_DENSITY = 1.225           # kg/m³, ISA
# The record of a periodic rig starts after this many relaxation times τ1,
# when the start-up transient has decayed to exp(−10) ≈ 5e-5 of its size.
WARM_UP_TIME_CONSTANTS = 10.0


def body_coefficients(model, alpha, outputs: dict) -> np.ndarray:
    """
    Return the model's outputs as (C_X, C_Y, C_Z, C_l, C_m, C_n), body FRD, (N, 6).

    An aircraft model already outputs body coefficients. For the lift
    models, the force is normal to the chord plane: C_X = 0,
    C_Z = −C_L/cos α. Undescribed components are NaN.
    """
    alpha = np.asarray(alpha, dtype=float)
    result = np.full(alpha.shape + (len(COEFFICIENTS),), np.nan)
    if isinstance(model, Aircraft):
        for i, name in enumerate(COEFFICIENTS):
            result[..., i] = outputs[name]
        return result
    result[..., 0] = 0.0
    result[..., 2] = -np.asarray(outputs['C_L']) / np.cos(alpha)
    for name in ('C_l', 'C_m'):
        if name in outputs:
            result[..., COEFFICIENTS.index(name)] = outputs[name]
    return result


def lift_coefficient(coefficients, alpha) -> np.ndarray:
    """C_L = C_X·sin α − C_Z·cos α (wind-axis lift from body coefficients, β = 0)."""
    coefficients = np.asarray(coefficients, dtype=float)
    return coefficients[..., 0] * np.sin(alpha) - coefficients[..., 2] * np.cos(alpha)


def gravity_reaction(euler) -> np.ndarray:
    """Return the specific force at rest, −g in body axes: g(sin θ, −sin φ cos θ, −cos φ cos θ)."""
    euler = np.atleast_2d(euler)
    phi, theta = euler[:, 0], euler[:, 1]
    return STANDARD_GRAVITY * np.column_stack(
        (np.sin(theta), -np.sin(phi) * np.cos(theta), -np.cos(phi) * np.cos(theta)))


def _time_grid(duration: float, rate_hz: float, warm_up_samples: int = 0) -> np.ndarray:
    """Uniform times from −warm_up_samples/rate to ``duration``, with a sample at 0."""
    if not (duration > 0.0 and math.isfinite(duration)):
        raise AerostateError(f'duration: must be a positive number of seconds, got {duration!r}')
    n = int(round(duration * rate_hz))
    return np.arange(-warm_up_samples, n + 1) / rate_hz


def _prescribed_history(model, t, alpha, alpha_dot, beta, beta_dot, rates, angular_acceleration,
                        euler, velocity, airspeed, density, controls=(0.0, 0.0, 0.0),
                        record_from=0):
    """Step the model through a prescribed motion; keep samples from ``record_from`` on."""
    elevator, aileron, rudder = controls
    inputs = [Inputs(alpha=float(alpha[k]), airspeed=airspeed, alpha_dot=float(alpha_dot[k]),
                     beta=float(beta[k]), beta_dot=float(beta_dot[k]), p=float(rates[k, 0]),
                     q=float(rates[k, 1]), r=float(rates[k, 2]), elevator=elevator,
                     aileron=aileron, rudder=rudder)
              for k in range(len(t))]
    states, outputs = model.simulate(t, inputs)
    keep = slice(record_from, None)
    rate_of_state = np.array([model.derivatives(states[k], inputs[k])
                              for k in range(record_from, len(t))])
    n = len(t) - record_from
    return TruthHistory(
        t=t[keep],
        velocity=velocity[keep],
        alpha=alpha[keep], beta=beta[keep], airspeed=np.full(n, airspeed),
        alpha_dot=alpha_dot[keep], beta_dot=beta_dot[keep],
        rates=rates[keep], earth_rate=np.zeros((n, 3)),
        angular_acceleration=angular_acceleration[keep],
        euler=euler[keep], specific_force=gravity_reaction(euler[keep]),
        controls=np.tile(np.asarray(controls, float), (n, 1)),
        dynamic_pressure=np.full(n, 0.5 * density * airspeed ** 2),
        density=np.full(n, density),
        flow_state=states[keep], flow_state_rate=rate_of_state.reshape(n, -1),
        coefficients=body_coefficients(model, alpha[keep],
                                       {k: np.asarray(v)[keep] for k, v in outputs.items()}),
        thrust=np.zeros((n, 3)),
        flow_state_names=tuple(model.state_names),
    )


def _warm_up_samples(model, airspeed: float, rate_hz: float) -> int:
    tau1 = model.flow.tau1_s(airspeed)
    return int(math.ceil(WARM_UP_TIME_CONSTANTS * tau1 * rate_hz))


def forced_pitch_oscillation(model, mean_alpha: float, amplitude: float,
                             reduced_frequency: float, duration: float, airspeed: float,
                             density: float = SEA_LEVEL_DENSITY,
                             rate_hz: float = TRUTH_RATE_HZ) -> TruthHistory:
    """
    α = α1 + αs·sin ωt, q = α̇, ω = k·V/c (Goman & Khrabrov 1994, Eq. 8, Fig. 4).

    The motion starts 10 τ1 before the record, which begins at t = 0, an
    upward zero crossing of sin ωt: the record is the periodic response.
    """
    omega = angular_frequency(reduced_frequency, airspeed, model.reference_length_m)
    warm = _warm_up_samples(model, airspeed, rate_hz)
    t = _time_grid(duration, rate_hz, warm)
    phase = omega * t
    alpha = mean_alpha + amplitude * np.sin(phase)
    alpha_dot = amplitude * omega * np.cos(phase)
    alpha_ddot = -amplitude * omega ** 2 * np.sin(phase)
    zeros = np.zeros_like(t)
    return _prescribed_history(
        model, t, alpha, alpha_dot, zeros, zeros,
        rates=np.column_stack((zeros, alpha_dot, zeros)),
        angular_acceleration=np.column_stack((zeros, alpha_ddot, zeros)),
        euler=np.column_stack((zeros, alpha, zeros)),
        velocity=airspeed * np.column_stack((np.cos(alpha), zeros, np.sin(alpha))),
        airspeed=airspeed, density=density, record_from=warm)


def forced_roll_oscillation(model, incidence: float, roll_amplitude: float,
                            reduced_frequency: float, duration: float, airspeed: float,
                            span_m: float, density: float = SEA_LEVEL_DENSITY,
                            rate_hz: float = TRUTH_RATE_HZ) -> TruthHistory:
    """
    Return the rolling sting: φ = φs·sin ωt about the body x axis at incidence σ (Eq. 12, Fig. 5).

    ω = k·V/b with b = ``span_m``; u = V·cos σ, v = V·sin σ·sin φ, w = V·sin σ·cos φ, so
    α = atan(tan σ·cos φ) and β = asin(sin σ·sin φ) ≈ φ·sin α; p = φ̇, q = r = 0;
    attitude (φ, σ, 0).
    """
    omega = angular_frequency(reduced_frequency, airspeed, span_m)
    warm = _warm_up_samples(model, airspeed, rate_hz)
    t = _time_grid(duration, rate_hz, warm)
    phase = omega * t
    phi = roll_amplitude * np.sin(phase)
    phi_dot = roll_amplitude * omega * np.cos(phase)
    phi_ddot = -roll_amplitude * omega ** 2 * np.sin(phase)
    s, c = math.sin(incidence), math.cos(incidence)
    velocity = airspeed * np.column_stack((np.full_like(t, c), s * np.sin(phi), s * np.cos(phi)))
    alpha = np.arctan2(velocity[:, 2], velocity[:, 0])
    beta = np.arcsin(s * np.sin(phi))
    # d/dt atan(tan σ·cos φ) and d/dt asin(sin σ·sin φ)
    tan_sigma = s / c
    alpha_dot = -tan_sigma * np.sin(phi) * phi_dot / (1.0 + (tan_sigma * np.cos(phi)) ** 2)
    beta_dot = s * np.cos(phi) * phi_dot / np.sqrt(1.0 - (s * np.sin(phi)) ** 2)
    zeros = np.zeros_like(t)
    return _prescribed_history(
        model, t, alpha, alpha_dot, beta, beta_dot,
        rates=np.column_stack((phi_dot, zeros, zeros)),
        angular_acceleration=np.column_stack((phi_ddot, zeros, zeros)),
        euler=np.column_stack((phi, np.full_like(t, incidence), zeros)),
        velocity=velocity, airspeed=airspeed, density=density, record_from=warm)


@dataclass(frozen=True)
class RampProgram:
    """
    Up and down ramps between ``alpha_low`` and ``alpha_high`` at each reduced rate α̇c/V.

    Each rate gives: hold at α_low, ramp up, hold at α_high, ramp down. The
    corners are rounded by a moving average over ``corner_s`` seconds, so α̇
    is continuous and α̈ finite (a rig's drive cannot jump in rate).
    """

    alpha_low: float
    alpha_high: float
    reduced_rates: tuple
    hold_s: float
    corner_s: float

    def knots(self, airspeed: float, length_m: float):
        """Corner times (s) and angles (rad) of the piecewise-linear program."""
        times, values = [0.0], [self.alpha_low]
        span = self.alpha_high - self.alpha_low
        for reduced in self.reduced_rates:
            ramp = span / alpha_rate(reduced, airspeed, length_m)
            for step, angle in ((self.hold_s, self.alpha_low), (ramp, self.alpha_high),
                                (self.hold_s, self.alpha_high), (ramp, self.alpha_low)):
                times.append(times[-1] + step)
                values.append(angle)
        times.append(times[-1] + self.hold_s)
        values.append(self.alpha_low)
        return np.array(times), np.array(values)


def smoothed_piecewise_linear(knot_times, knot_values, width: float, t):
    """
    (y, ẏ, ÿ) of a piecewise-linear y(t) averaged over a window of ``width`` s.

    y_w(t) = (1/w)·∫ y over [t − w/2, t + w/2], computed exactly from the
    integral of the piecewise-linear function: y_w is C¹ and piecewise
    quadratic, ẏ_w = (y(t + w/2) − y(t − w/2))/w. Constant beyond the knots.
    """
    kt = np.asarray(knot_times, dtype=float)
    kv = np.asarray(knot_values, dtype=float)
    slopes = np.diff(kv) / np.diff(kt)
    cumulative = np.concatenate(([0.0], np.cumsum(np.diff(kt) * (kv[:-1] + kv[1:]) / 2.0)))

    def integral(s):
        s = np.asarray(s, dtype=float)
        i = np.clip(np.searchsorted(kt, s, side='right') - 1, 0, len(kt) - 2)
        ds = s - kt[i]
        inside = cumulative[i] + ds * kv[i] + 0.5 * slopes[i] * ds * ds
        before = (s - kt[0]) * kv[0]
        after = cumulative[-1] + (s - kt[-1]) * kv[-1]
        return np.where(s < kt[0], before, np.where(s > kt[-1], after, inside))

    def slope(s):
        i = np.searchsorted(kt, s, side='right') - 1
        inside = (i >= 0) & (i < len(slopes))
        return np.where(inside, slopes[np.clip(i, 0, len(slopes) - 1)], 0.0)

    t = np.asarray(t, dtype=float)
    lo, hi = t - width / 2.0, t + width / 2.0
    value = (integral(hi) - integral(lo)) / width
    rate = (np.interp(hi, kt, kv) - np.interp(lo, kt, kv)) / width
    accel = (slope(hi) - slope(lo)) / width
    return value, rate, accel


def airfoil_ramps(model, program: RampProgram, duration: float | None, airspeed: float,
                  density: float = SEA_LEVEL_DENSITY,
                  rate_hz: float = TRUTH_RATE_HZ) -> TruthHistory:
    """
    Pitch ramps at several rates (Goman & Khrabrov 1994, Figs. 1–2), q = α̇.

    ``duration`` None runs the whole program; a shorter one cuts it, a
    longer one extends the final hold.
    """
    kt, kv = program.knots(airspeed, model.reference_length_m)
    duration = kt[-1] if duration is None else duration
    t = _time_grid(duration, rate_hz)
    alpha, alpha_dot, alpha_ddot = smoothed_piecewise_linear(kt, kv, program.corner_s, t)
    zeros = np.zeros_like(t)
    return _prescribed_history(
        model, t, alpha, alpha_dot, zeros, zeros,
        rates=np.column_stack((zeros, alpha_dot, zeros)),
        angular_acceleration=np.column_stack((zeros, alpha_ddot, zeros)),
        euler=np.column_stack((zeros, alpha, zeros)),
        velocity=airspeed * np.column_stack((np.cos(alpha), zeros, np.sin(alpha))),
        airspeed=airspeed, density=density)


@dataclass(frozen=True)
class FreePitchRig:
    """
    A dynamically scaled aircraft model on a cardan joint, free in pitch (Fig. 6).

    The joint is at the model's moment reference point (its CG). ``scale``
    multiplies the full-scale lengths (area by scale²); the nondimensional
    aerodynamics, and τ1, τ2 in c̄/V, carry over. ``pitch_inertia`` is the
    model's I_yy about the joint (kg·m²); joint friction is neglected. The
    elevator is fixed at the value that trims the static moment,
    C_m^st(α_trim) + C_mδe·δe = 0. The model is held at ``hold_alpha``
    (flow settled) and released at ``release_s``.
    """

    scale: float
    airspeed: float
    pitch_inertia: float
    trim_alpha: float
    hold_alpha: float
    release_s: float
    density: float = SEA_LEVEL_DENSITY

    def scaled_model(self, config: dict, source: str) -> Aircraft:
        scaled = dict(config)
        reference = dict(config.get('reference', {}))
        for key, power in (('area_m2', 2), ('chord_m', 1), ('span_m', 1)):
            if isinstance(reference.get(key), (int, float)):
                reference[key] = reference[key] * self.scale ** power
        scaled['reference'] = reference
        model = build_model(scaled, source=source)
        if not isinstance(model, Aircraft):
            raise AerostateError(f'{source}: the free-pitch rig needs an aircraft model, '
                                 f'got {type(model).__name__}')
        return model

    def trim_elevator(self, model: Aircraft) -> float:
        """δe with C_m^st(α_trim) + C_mδe·δe = 0."""
        return -float(model.static_outputs(self.trim_alpha)['C_m']) / model.d['C_mde']


def free_pitch_release(model: Aircraft, rig: FreePitchRig, duration: float,
                       rate_hz: float = TRUTH_RATE_HZ) -> TruthHistory:
    """
    Release of the free-pitch model (Goman & Khrabrov 1994, Fig. 6).

    After release, (α, q, x, C_l^vor) obey one ODE, integrated with
    ``solve_ivp`` (DOP853, rtol 1e-10) and sampled at the truth grid:

        α̇ = q,   I_yy·q̇ = q̄·S·c̄·C_m(α, x, q, α̇ = q, δe),   ẋ = f(x, u)  (Eqs. 3, 13)
    """
    if not duration > rig.release_s:
        raise AerostateError(f'duration: the free-pitch model is released at {rig.release_s:g} s; '
                             f'a run of {duration:g} s ends there or before')
    elevator = rig.trim_elevator(model)
    V, qbar = rig.airspeed, 0.5 * rig.density * rig.airspeed ** 2
    moment_scale = qbar * model.geometry.area_m2 * model.geometry.chord_m / rig.pitch_inertia
    t = _time_grid(duration, rate_hz)

    def inputs(alpha, q):
        return Inputs(alpha=alpha, airspeed=V, alpha_dot=q, q=q, elevator=elevator)

    def rhs(_, y):
        u = inputs(y[0], y[1])
        flow = y[2:]
        return np.concatenate(([y[1], moment_scale * model.outputs(flow, u)['C_m']],
                               model.derivatives(flow, u)))

    held = inputs(rig.hold_alpha, 0.0)
    y0 = np.concatenate(([rig.hold_alpha, 0.0], model.steady_state(held)))
    free = t >= rig.release_s
    states = np.tile(y0, (len(t), 1))
    if np.any(free):
        solution = solve_ivp(rhs, (rig.release_s, t[-1]), y0, method='DOP853',
                             t_eval=t[free], rtol=1e-10, atol=1e-12)
        if not solution.success:
            raise AerostateError(f'free-pitch rig: integration failed ({solution.message})')
        states[free] = solution.y.T
    alpha, q = states[:, 0], states[:, 1]
    n = len(t)
    flow = states[:, 2:]
    all_inputs = [inputs(a, r) for a, r in zip(alpha, q)]
    flow_rate = np.array([model.derivatives(flow[k], all_inputs[k]) for k in range(n)])
    outputs = [model.outputs(flow[k], all_inputs[k]) for k in range(n)]
    coefficients = np.array([[o[name] for name in COEFFICIENTS] for o in outputs])
    q_dot = np.where(free, moment_scale * coefficients[:, COEFFICIENTS.index('C_m')], 0.0)
    zeros = np.zeros(n)
    euler = np.column_stack((zeros, alpha, zeros))
    return TruthHistory(
        t=t, velocity=V * np.column_stack((np.cos(alpha), zeros, np.sin(alpha))),
        alpha=alpha, beta=zeros, airspeed=np.full(n, V), alpha_dot=q, beta_dot=zeros,
        rates=np.column_stack((zeros, q, zeros)), earth_rate=np.zeros((n, 3)),
        angular_acceleration=np.column_stack((zeros, q_dot, zeros)),
        euler=euler, specific_force=gravity_reaction(euler),
        controls=np.tile([elevator, 0.0, 0.0], (n, 1)),
        dynamic_pressure=np.full(n, qbar), density=np.full(n, rig.density),
        flow_state=flow, flow_state_rate=flow_rate, coefficients=coefficients,
        thrust=np.zeros((n, 3)), flow_state_names=tuple(model.state_names))


__all__ = ['FreePitchRig', 'RampProgram', 'STANDARD_GRAVITY', 'TRUTH_RATE_HZ', 'airfoil_ramps',
           'body_coefficients', 'forced_pitch_oscillation', 'forced_roll_oscillation',
           'free_pitch_release', 'gravity_reaction', 'lift_coefficient',
           'smoothed_piecewise_linear']
