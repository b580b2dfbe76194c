"""
Prescribed motions: sampled α(t), φ(t) histories as model inputs.

Each builder returns ``(times, inputs)``: sample times in seconds from 0 and
one :class:`~aerostate_ros.model.base.Inputs` per time, with the rates
consistent with the angles (α̇ = dα/dt, and for a pitching model q = α̇).
Angles in rad, angular frequencies in rad/s, rates in rad/s. The reduced
quantities of the paper convert with :func:`angular_frequency` and
:func:`alpha_rate` (reduced frequency k = ω·l/V, reduced rate α̇·l/V, with
l the reference length of the normalization).

Motions of Goman & Khrabrov (1994):

* pitch oscillation α = α1 + αs·sin ωt, q = α̇ (Eq. 8);
* pitch ramp at constant α̇ between two held angles (Figs. 1–3);
* roll oscillation on a rolling sting at fixed incidence, φ = φs·sin ωt with
  β = φ·sin α, β̇ = φ̇·sin α, p = φ̇ (Eq. 12).
"""

from __future__ import annotations

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.base import Inputs
import numpy as np


def angular_frequency(reduced_frequency: float, airspeed: float, length_m: float) -> float:
    """ω in rad/s from k = ω·l/V."""
    return reduced_frequency * airspeed / length_m


def alpha_rate(reduced_rate: float, airspeed: float, length_m: float) -> float:
    """α̇ in rad/s from the reduced rate α̇·l/V."""
    return reduced_rate * airspeed / length_m


def harmonic_signal(times, mean: float, amplitude: float, omega: float):
    """(mean + amplitude·sin ωt, amplitude·ω·cos ωt) at ``times``."""
    times = np.asarray(times, dtype=float)
    return mean + amplitude * np.sin(omega * times), amplitude * omega * np.cos(omega * times)


# A motion is a list of Inputs (~0.3 kB each): beyond this it would not fit in memory.
MAX_SAMPLES = 5_000_000


def _sample_count(span: float) -> int:
    """Return the number of sample intervals over ``span`` sample intervals (rounded up)."""
    if not span + 1.0 <= MAX_SAMPLES:      # also inf and nan, before int() meets them
        raise AerostateError(f'motion: {span + 1.0:.3g} samples is more than {MAX_SAMPLES}; '
                             'use a lower sample rate or a shorter motion')
    return math.ceil(span - 1e-9)


def _periodic_times(omega: float, cycles: float, sample_interval: float):
    """Uniform times over ``cycles`` periods, the interval shortened to fit them exactly."""
    if not (omega > 0.0 and math.isfinite(omega)):
        raise AerostateError(f'frequency: must be positive, got {omega!r} rad/s')
    if not (cycles > 0.0 and math.isfinite(cycles)):
        raise AerostateError(f'cycles: must be positive, got {cycles!r}')
    _check_interval(sample_interval)
    duration = cycles * 2.0 * math.pi / omega
    intervals = max(1, _sample_count(duration / sample_interval))
    return np.linspace(0.0, duration, intervals + 1)


def _check_interval(sample_interval: float):
    if not (sample_interval > 0.0 and math.isfinite(sample_interval)):
        raise AerostateError(f'sample interval: must be positive, got {sample_interval!r} s')


def harmonic_pitch(alpha_mean: float, amplitude: float, omega: float, airspeed: float,
                   cycles: float, sample_interval: float):
    """
    Pitch oscillation α = α1 + αs·sin ωt, q = α̇ (Goman & Khrabrov 1994, Eq. 8).

    ``cycles`` whole periods, sampled at most ``sample_interval`` s apart
    (shortened so that the last sample ends the last period).
    """
    times = _periodic_times(omega, cycles, sample_interval)
    alpha, rate = harmonic_signal(times, alpha_mean, amplitude, omega)
    return times, [Inputs(alpha=float(a), airspeed=airspeed, alpha_dot=float(ad), q=float(ad))
                   for a, ad in zip(alpha, rate)]


def harmonic_roll(alpha: float, roll_amplitude: float, omega: float, airspeed: float,
                  cycles: float, sample_interval: float):
    """
    Rolling-sting oscillation φ = φs·sin ωt at fixed incidence α (Eq. 12).

    Rolling about the body axis tilts the incidence plane: β = φ·sin α,
    β̇ = φ̇·sin α, and the roll rate p = φ̇ (small φ; α stays α).
    """
    times = _periodic_times(omega, cycles, sample_interval)
    roll, roll_rate = harmonic_signal(times, 0.0, roll_amplitude, omega)
    s = math.sin(alpha)
    return times, [Inputs(alpha=alpha, airspeed=airspeed, beta=float(phi) * s,
                          beta_dot=float(phi_dot) * s, p=float(phi_dot))
                   for phi, phi_dot in zip(roll, roll_rate)]


def pitch_ramp(alpha_start: float, alpha_end: float, rate: float, airspeed: float,
               sample_interval: float, hold_before: float = 0.0, hold_after: float = 0.0):
    """
    Constant-rate pitch ramp between two held angles (Goman & Khrabrov 1994, Fig. 1).

    α holds at ``alpha_start`` for ``hold_before`` s, moves at α̇ = ``rate``
    (rad/s; negative for a down-ramp) to ``alpha_end``, then holds for
    ``hold_after`` s; q = α̇. Samples are uniform, ``sample_interval`` apart,
    the last one at or just after the end of the final hold. α̇ jumps at the
    ramp's corners; a sample on a corner takes the ramp's rate.
    """
    _check_interval(sample_interval)
    if alpha_end == alpha_start:
        raise AerostateError('ramp: start and end angles are equal')
    if not (math.isfinite(rate) and rate != 0.0 and (rate > 0.0) == (alpha_end > alpha_start)):
        raise AerostateError(
            f'ramp rate: must be non-zero with the sign of end − start '
            f'(positive for an up-ramp), got {rate!r}')
    if hold_before < 0.0 or hold_after < 0.0:
        raise AerostateError('ramp: hold times must not be negative')
    ramp_start = hold_before
    ramp_end = hold_before + (alpha_end - alpha_start) / rate
    intervals = _sample_count((ramp_end + hold_after) / sample_interval)
    times = np.arange(intervals + 1) * sample_interval
    alpha = np.clip(alpha_start + rate * (times - ramp_start),
                    min(alpha_start, alpha_end), max(alpha_start, alpha_end))
    alpha_dot = np.where((times >= ramp_start) & (times <= ramp_end), rate, 0.0)
    return times, [Inputs(alpha=float(a), airspeed=airspeed, alpha_dot=float(ad), q=float(ad))
                   for a, ad in zip(alpha, alpha_dot)]


__all__ = ['alpha_rate', 'angular_frequency', 'harmonic_pitch', 'harmonic_roll',
           'harmonic_signal', 'pitch_ramp']
