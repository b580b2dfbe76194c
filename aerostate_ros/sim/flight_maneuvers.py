"""
Flight maneuvers: the pilots that fly them and the named presets.

A pilot is a callable ``pilot(state: FlightState) -> ControlCommand`` called
once per simulation step; the maneuvers are flown, not prescribed: the
elevator, aileron and throttle come from scripted stick inputs and simple
feedback laws (:class:`AlphaHold`, :class:`BankHold`, :class:`AltitudeHold`)
acting on the simulated state, and α(t) is whatever the aircraft does in
response.

A seed varies a preset's pilot slightly (:class:`PilotVariation`: input
amplitudes by a few percent, timings by a fraction of a second), so that
runs with different seeds are different flights of the same maneuver; the
same seed gives the same flight.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable

from aerostate_ros.model.aircraft import Aircraft
from aerostate_ros.sim.flight_jsbsim import ControlCommand, ELEVATOR, FlightState, Trim
import numpy as np

DEG = math.pi / 180.0

# Dynamic pressure at which the AlphaHold gains were tuned (150 m/s at sea level).
REFERENCE_QBAR = 0.5 * 1.225 * 150.0 ** 2      # Pa


class PilotVariation:
    """Seeded perturbations of a pilot's parameters; none without a seed."""

    def __init__(self, seed: int | None):
        self.rng = None if seed is None else np.random.default_rng(seed)

    def scale(self, value: float, relative: float) -> float:
        """``value``·(1 + U(−relative, relative))."""
        if self.rng is None:
            return value
        return value * (1.0 + relative * self.rng.uniform(-1.0, 1.0))

    def shift(self, value: float, spread: float) -> float:
        """``value`` + U(−spread, spread)."""
        if self.rng is None:
            return value
        return value + spread * self.rng.uniform(-1.0, 1.0)


class AlphaHold:
    """
    α-command law on the elevator (an autopilot, or a pilot holding an α).

        δe_cmd = δe_st(α_c) + s·[k_α·(α − α_c) + k_i·∫(α − α_c)dt + k_q·q]

    δe_st(α) = −C_m^st(α)/C_mδe is the elevator that trims C_m at α with
    the static flow state (feedforward); s = q̄_ref/q̄ (clipped to [0.5, 4])
    keeps the loop gain constant as the dynamic pressure changes, since the
    elevator's moment is proportional to q̄. Positive elevator is trailing
    edge down (nose down), so α above the command gives positive elevator.
    The integral stops growing while the elevator is saturated.
    """

    def __init__(self, model: Aircraft, reference_qbar: float, k_alpha: float = 1.0,
                 k_integral: float = 0.5, k_rate: float = 1.2):
        self.model = model
        self.reference_qbar = reference_qbar
        self.k_alpha = k_alpha
        self.k_integral = k_integral
        self.k_rate = k_rate
        self.integral = 0.0
        self._last_t = None

    def static_elevator(self, alpha: float) -> float:
        return -self.model.static_outputs(alpha)['C_m'] / self.model.d['C_mde']

    def __call__(self, alpha_command: float, state: FlightState) -> float:
        dt = 0.0 if self._last_t is None else state.t - self._last_t
        self._last_t = state.t
        error = state.alpha - alpha_command
        gain = min(max(self.reference_qbar / max(state.qbar, 1.0), 0.5), 4.0)
        feedback = gain * (self.k_alpha * error + self.k_integral * self.integral
                           + self.k_rate * state.q)
        command = self.static_elevator(alpha_command) + feedback
        if abs(command) < ELEVATOR.limit:
            self.integral += error * dt
        return command


class BankHold:
    """Bank-angle law on the aileron: δa_cmd = k_φ·(φ_c − φ) − k_p·p (positive rolls right)."""

    def __init__(self, k_phi: float = 0.5, k_p: float = 0.2):
        self.k_phi = k_phi
        self.k_p = k_p

    def __call__(self, phi_command: float, state: FlightState) -> float:
        return self.k_phi * (phi_command - state.phi) - self.k_p * state.p


class AltitudeHold:
    """Autothrottle at the trim altitude: throttle = trim + k_h·(h_c − h) − k_ḣ·ḣ, in [0, 1]."""

    def __init__(self, trim: Trim, k_h: float = 0.002, k_climb: float = 0.02):
        self.trim = trim
        self.k_h = k_h
        self.k_climb = k_climb

    def __call__(self, state: FlightState) -> float:
        command = (self.trim.throttle + self.k_h * (self.trim.altitude - state.altitude)
                   - self.k_climb * state.climb_rate)
        return min(max(command, 0.0), 1.0)


class PitchUpPilot:
    """
    Rapid pitch-up and recovery, the Cobra-like maneuver of Fig. 7.

    Trimmed flight until ``pull_s``; then full aft stick with full throttle
    until α reaches ``push_alpha`` (or the pitch rate reverses more than
    ``APEX_MARGIN`` above the trim α); then the α-hold law
    commands ``recovery_alpha``, which first saturates the elevator nose down
    (the push) and then arrests the pitch-down and levels the aircraft.
    """

    APEX_MARGIN = 20.0 * DEG

    def __init__(self, trim: Trim, alpha_hold: AlphaHold, pull_s: float, push_alpha: float,
                 recovery_alpha: float):
        self.trim = trim
        self.alpha_hold = alpha_hold
        self.pull_s = pull_s
        self.push_alpha = push_alpha
        self.recovery_alpha = recovery_alpha
        self.phase = 'trim'

    def __call__(self, state: FlightState) -> ControlCommand:
        if self.phase == 'trim' and state.t >= self.pull_s:
            self.phase = 'pull'
        if self.phase == 'pull' and (state.alpha >= self.push_alpha
                                     or (state.q <= 0.0
                                         and state.alpha > self.trim.alpha + self.APEX_MARGIN)):
            self.phase = 'recover'
        if self.phase == 'trim':
            return ControlCommand(self.trim.elevator, throttle=self.trim.throttle)
        if self.phase == 'pull':
            return ControlCommand(-ELEVATOR.limit, throttle=1.0)
        return ControlCommand(self.alpha_hold(self.recovery_alpha, state), throttle=1.0)


@dataclass(frozen=True)
class AlphaProgram:
    """α command as a piecewise-linear function of time (s, rad)."""

    times: tuple
    alphas: tuple

    def __call__(self, t: float) -> float:
        return float(np.interp(t, self.times, self.alphas))


class AlphaProgramPilot:
    """
    Follow an α program with :class:`AlphaHold`, wings level, at the trim altitude.

    Wings are held level by :class:`BankHold`, the altitude by :class:`AltitudeHold` on the
    throttle.

    ``roll_input(t)`` (rad, optional) adds an aileron command on top of the
    bank hold, e.g. the roll oscillation.
    """

    def __init__(self, trim: Trim, alpha_hold: AlphaHold, program: AlphaProgram,
                 roll_input: Callable[[float], float] | None = None):
        self.alpha_hold = alpha_hold
        self.program = program
        self.roll_input = roll_input
        self.bank_hold = BankHold()
        self.altitude_hold = AltitudeHold(trim)

    def __call__(self, state: FlightState) -> ControlCommand:
        aileron = self.bank_hold(0.0, state)
        if self.roll_input is not None:
            aileron += self.roll_input(state.t)
        return ControlCommand(self.alpha_hold(self.program(state.t), state), aileron=aileron,
                              throttle=self.altitude_hold(state))


def doublet(t: float, start: float, half_period: float, amplitude: float) -> float:
    """+amplitude for one half period from ``start``, −amplitude for the next, else 0."""
    phase = (t - start) / half_period
    if 0.0 <= phase < 1.0:
        return amplitude
    if 1.0 <= phase < 2.0:
        return -amplitude
    return 0.0


class DoubletPilot:
    """
    Open-loop doublets on one surface about the trim controls (stick-fixed response).

    ``surface`` is ``"elevator"`` or ``"aileron"``; one doublet starts at
    each time in ``starts``.
    """

    def __init__(self, trim: Trim, surface: str, starts: tuple, half_period: float,
                 amplitude: float):
        self.trim = trim
        self.surface = surface
        self.starts = starts
        self.half_period = half_period
        self.amplitude = amplitude

    def __call__(self, state: FlightState) -> ControlCommand:
        pulse = sum(doublet(state.t, start, self.half_period, self.amplitude)
                    for start in self.starts)
        if self.surface == 'elevator':
            return ControlCommand(self.trim.elevator + pulse, throttle=self.trim.throttle)
        return ControlCommand(self.trim.elevator, aileron=pulse, throttle=self.trim.throttle)


# --- presets -------------------------------------------------------------------

@dataclass(frozen=True)
class FlightPreset:
    """
    A named maneuver: trimmed start (altitude, α) and the pilot that flies it.

    ``make_pilot(trim, model, variation)`` returns the pilot callable.
    """

    name: str
    description: str
    default_duration_s: float
    altitude_m: float
    trim_alpha_deg: float
    make_pilot: Callable


def _pitch_up(push_alpha_deg: float):
    def make_pilot(trim, model, variation):
        return PitchUpPilot(trim, AlphaHold(model, REFERENCE_QBAR),
                            pull_s=variation.shift(1.0, 0.2),
                            push_alpha=variation.shift(push_alpha_deg, 1.0) * DEG,
                            recovery_alpha=8.0 * DEG)
    return make_pilot


def _stall_approach(trim, model, variation):
    """α from trim to 35 deg at 1 deg/s, held 4 s, back to 8 deg at 3 deg/s."""
    start = variation.shift(2.0, 0.3)
    rate = variation.scale(1.0, 0.1) * DEG
    peak, recovery = 35.0 * DEG, 8.0 * DEG
    top = start + (peak - trim.alpha) / rate
    hold = top + variation.scale(4.0, 0.1)
    program = AlphaProgram((start, top, hold, hold + (peak - recovery) / (3.0 * DEG)),
                           (trim.alpha, peak, peak, recovery))
    return AlphaProgramPilot(trim, AlphaHold(model, REFERENCE_QBAR), program)


def _stall_sweep(trim, model, variation):
    """α from trim to 50 deg at 1.5 deg/s, held 3 s, back to 10 deg at 1.5 deg/s."""
    start = variation.shift(2.0, 0.3)
    rate = variation.scale(1.5, 0.1) * DEG
    peak, recovery = variation.shift(50.0, 1.0) * DEG, 10.0 * DEG
    top = start + (peak - trim.alpha) / rate
    hold = top + variation.scale(3.0, 0.1)
    program = AlphaProgram((start, top, hold, hold + (peak - recovery) / rate),
                           (trim.alpha, peak, peak, recovery))
    return AlphaProgramPilot(trim, AlphaHold(model, REFERENCE_QBAR), program)


def _roll_oscillation(trim, model, variation):
    """α to 35 deg at 1.5 deg/s; there, three cycles of sinusoidal aileron; back to 8 deg."""
    peak, recovery = 35.0 * DEG, 8.0 * DEG
    top = 2.0 + (peak - trim.alpha) / (1.5 * DEG)
    start = top + 2.0
    cycles, frequency = 3, variation.scale(0.25, 0.05)    # Hz
    amplitude = variation.scale(12.0, 0.1) * DEG
    end = start + cycles / frequency
    program = AlphaProgram((2.0, top, end + 2.0, end + 2.0 + (peak - recovery) / (3.0 * DEG)),
                           (trim.alpha, peak, peak, recovery))

    def roll_input(t):
        if start <= t < end:
            return amplitude * math.sin(2.0 * math.pi * frequency * (t - start))
        return 0.0

    return AlphaProgramPilot(trim, AlphaHold(model, REFERENCE_QBAR), program,
                             roll_input=roll_input)


def _doublets(surface: str, amplitude_deg: float, half_period_s: float):
    def make_pilot(trim, model, variation):
        starts = (variation.shift(2.0, 0.3), variation.shift(9.0, 0.3))
        return DoubletPilot(trim, surface, starts, variation.scale(half_period_s, 0.1),
                            variation.scale(amplitude_deg, 0.1) * DEG)
    return make_pilot


FLIGHT_PRESETS = {p.name: p for p in (
    FlightPreset(
        'pitch_up_60',
        'Fig. 7: Cobra-like pitch-up from level flight at alpha 8 deg, 3000 m: full aft stick '
        'at 1 s, push at alpha 30 deg, peak alpha ~60 deg, recovery to 8 deg',
        15.0, 3000.0, 8.0, _pitch_up(30.0)),
    FlightPreset(
        'pitch_up_90',
        'Fig. 7: Cobra-like pitch-up from level flight at alpha 8 deg, 3000 m: full aft stick '
        'at 1 s, push at alpha 55 deg, peak alpha ~90 deg, recovery to 8 deg',
        15.0, 3000.0, 8.0, _pitch_up(55.0)),
    FlightPreset(
        'stall_approach_35',
        'Quasi-steady stall approach from level flight at alpha 12 deg, 4000 m, throttle '
        'holding altitude: alpha-hold ramps alpha to 35 deg at 1 deg/s, holds 4 s, '
        'recovers to 8 deg at 3 deg/s',
        42.0, 4000.0, 12.0, _stall_approach),
    FlightPreset(
        'roll_oscillation_35',
        'Roll oscillations at alpha 35 deg: from level flight at alpha 12 deg, 4000 m, '
        'alpha-hold to 35 deg, 3 cycles of +/-12 deg aileron at 0.25 Hz on a wings-level '
        'hold, back to 8 deg',
        44.0, 4000.0, 12.0, _roll_oscillation),
    FlightPreset(
        'elevator_doublet',
        'Stick-fixed elevator doublets +/-2 deg (0.6 s each way) at 2 s and 9 s from level '
        'flight at alpha 5 deg, 3000 m: attached flow, x ~ 1',
        15.0, 3000.0, 5.0, _doublets('elevator', 2.0, 0.6)),
    FlightPreset(
        'aileron_doublet',
        'Aileron doublets +/-5 deg (0.8 s each way) at 2 s and 9 s from level flight at '
        'alpha 5 deg, 3000 m: attached flow, x ~ 1',
        15.0, 3000.0, 5.0, _doublets('aileron', 5.0, 0.8)),
    FlightPreset(
        'stall_sweep',
        'Quasi-steady stall sweep, the static identification maneuver: from level flight at '
        'alpha 12 deg, 4000 m, throttle holding altitude, alpha-hold ramps alpha to 50 deg '
        'at 1.5 deg/s, holds 3 s, ramps back to 10 deg at 1.5 deg/s',
        56.0, 4000.0, 12.0, _stall_sweep),
)}
