"""
Forced-oscillation derivatives measured on the nonlinear model, by Fourier projection.

A virtual forced-oscillation experiment: the model is driven by a small
harmonic motion, its transient is discarded, and the periodic response of a
coefficient C is projected on the fundamental over whole periods T:

    a = (2/T)·∫ C·sin ωt dt,     b = (2/T)·∫ C·cos ωt dt

For a pitch oscillation α = α1 + αs·sin ωt (q = α̇, k = ω·l/V), the
linearized response C ≈ C^st(α1) + C_α^fo·αs·sin ωt + C_α̇^fo·αs·k·cos ωt
(Goman & Khrabrov 1994, text above Eq. 8) gives

    in-phase C_α^fo = a/αs,    out-of-phase (C_q + C_α̇)^fo = b/(αs·k)

per rad and per unit α̇·l/V. For a rolling-sting oscillation φ = φs·sin ωt
(k = ω·b/V, Eq. 12) the same projection gives the derivatives per unit φ
and per unit p·b/V. The analytic values (Eqs. 4, 8, 12) are the models'
``forced_oscillation_derivatives`` / ``roll_forced_oscillation_derivatives``;
this module measures what the time-domain model actually does, to check
them.
"""

from __future__ import annotations

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.base import Inputs
from aerostate_ros.model.motions import angular_frequency, harmonic_pitch, harmonic_roll
from aerostate_ros.numpy_compat import trapezoid
import numpy as np

# 0.25°: the fundamental's nonlinear part stays below
# 1% of the largest derivative for the shipped configurations (k ≤ 0.4 for the airfoil).
DEFAULT_AMPLITUDE = math.radians(0.25)
# The transient decays as exp(−t/τ1); it is discarded until it is below this
# fraction of its initial size.
SETTLE_FRACTION = 1e-5


def fourier_projection(times, signal, omega: float):
    """
    Return (a, b) with signal ≈ mean + a·sin ωt + b·cos ωt, over whole periods.

    ``times`` must be uniform and span an integer number of periods
    (endpoints included): the trapezoid rule is then exact for every
    harmonic below the Nyquist frequency.
    """
    times = np.asarray(times, dtype=float)
    signal = np.asarray(signal, dtype=float)
    span = times[-1] - times[0]
    periods = span * omega / (2.0 * math.pi)
    if len(times) < 3 or abs(periods - round(periods)) > 1e-6 or round(periods) < 1:
        raise AerostateError('fourier_projection: the samples must span whole periods')
    a = 2.0 / span * trapezoid(signal * np.sin(omega * times), times)
    b = 2.0 / span * trapezoid(signal * np.cos(omega * times), times)
    return a, b


def _oscillate(model, motion, angle, amplitude, omega, airspeed, output,
               samples_per_cycle, measured_cycles):
    """Drive the model until settled; project the last ``measured_cycles`` periods."""
    if output not in model.output_names:
        raise AerostateError(
            f"output: the model has {', '.join(model.output_names)}, not {output}")
    tau_max = float(np.max(model.time_constants(Inputs(alpha=angle, airspeed=airspeed))))
    settling = math.ceil(-math.log(SETTLE_FRACTION) * tau_max * omega / (2.0 * math.pi))
    period = 2.0 * math.pi / omega
    times, inputs = motion(angle, amplitude, omega, airspeed, settling + measured_cycles,
                           period / samples_per_cycle)
    _, outputs = model.simulate(times, inputs)
    window = slice(len(times) - 1 - measured_cycles * samples_per_cycle, len(times))
    return fourier_projection(times[window], outputs[output][window], omega)


def pitch_oscillation_derivatives(model, alpha_mean: float, reduced_frequency: float,
                                  airspeed: float, output: str | None = None,
                                  amplitude: float = DEFAULT_AMPLITUDE,
                                  samples_per_cycle: int = 200, measured_cycles: int = 1):
    """
    In-phase and out-of-phase pitch derivatives of ``output`` from a simulation.

    α = α1 + αs·sin ωt, q = α̇, k = ω·l/V with l = ``model.flow.length_m``
    (the c of the model's τ in c/V and of its q·c/V terms). Returns
    (per rad, per unit α̇·l/V), comparable with Eqs. 4 and 8 of Goman &
    Khrabrov (1994).
    """
    omega = angular_frequency(reduced_frequency, airspeed, model.flow.length_m)
    a, b = _oscillate(model, harmonic_pitch, alpha_mean, amplitude, omega, airspeed,
                      output or model.primary_output, samples_per_cycle, measured_cycles)
    return a / amplitude, b / (amplitude * reduced_frequency)


def roll_oscillation_derivatives(model, alpha: float, reduced_frequency: float,
                                 airspeed: float, output: str = 'C_l',
                                 amplitude: float = DEFAULT_AMPLITUDE,
                                 samples_per_cycle: int = 200, measured_cycles: int = 1):
    """
    Rolling-sting derivatives of ``output`` from a simulation (Eq. 12's experiment).

    φ = φs·sin ωt at incidence α (β = φ·sin α, p = φ̇), k = ω·b/V with
    b = ``model.span_m``. Returns (per unit φ, per unit p·b/V).
    """
    omega = angular_frequency(reduced_frequency, airspeed, model.span_m)
    a, b = _oscillate(model, harmonic_roll, alpha, amplitude, omega, airspeed, output,
                      samples_per_cycle, measured_cycles)
    return a / amplitude, b / (amplitude * reduced_frequency)


__all__ = ['DEFAULT_AMPLITUDE', 'fourier_projection', 'pitch_oscillation_derivatives',
           'roll_oscillation_derivatives']
