"""
Coefficients measured from the instrumentation alone, and the noise that explains their error.

The check that a synthesized bag is physically consistent: the loads a
flight-test engineer would reduce from the accelerometers, gyros and air
data must agree with ``truth/coefficients`` to within what the sensor
errors explain. Non-causal (the whole record at once): the estimator
writes its own causal version.

Reduction (body FRD, at the IMU samples):

* air data at the CG: v_cg = v_boom − ω × r_boom, and the pitot's q̄ scaled
  to the CG, q̄_cg = q̄_boom·|v_cg|²/|v_boom|² (same density);
* forces: (C_X, C_Y, C_Z) = (m·f − T)/(q̄·S), f the specific force;
* moments from the Euler equations, M = J·ω̇ + ω × (J·ω), with
  C_l = M_x/(q̄·S·b), C_m = M_y/(q̄·S·c̄), C_n = M_z/(q̄·S·b)
  (the estimator's reduction,
  :meth:`~aerostate_ros.estimation.measurements.CoefficientExtractor.coefficients`);
* ω, ω̇, f, T and the air data are smoothed (and ω differentiated) with a
  Savitzky–Golay filter (scipy ``savgol_filter``, cubic, ``window_s`` wide)
  on the nominal sample interval; the timestamp jitter is ignored.

:func:`predicted_error` propagates the sensor specification through the
same linear filters: the white noise through the filter coefficients'
norm, the per-run constant biases at their 1σ.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation.measurements import CoefficientExtractor
import numpy as np
from scipy.signal import savgol_coeffs, savgol_filter

POLYORDER = 3
DEFAULT_WINDOW_S = 0.1


def _window_length(window_s: float, interval: float) -> int:
    if not interval > 0.0:
        raise AerostateError(f'smoothing: the sample times do not increase '
                             f'(interval {interval:g} s)')
    n = int(round(window_s / interval)) | 1
    if n <= POLYORDER:
        raise AerostateError(f'window_s: {window_s:g} s spans fewer than {POLYORDER + 1} samples')
    return n


def smooth(t, values, window_s: float = DEFAULT_WINDOW_S, deriv: int = 0,
           polyorder: int = POLYORDER):
    """Savitzky–Golay smoothing (deriv 0) or differentiation (deriv 1) along axis 0."""
    t = np.asarray(t, dtype=float)
    interval = float(np.median(np.diff(t)))
    n = _window_length(window_s, interval)
    return savgol_filter(values, n, polyorder, deriv=deriv, delta=interval, axis=0,
                         mode='interp')


def filter_gain(rate_hz: float, window_s: float = DEFAULT_WINDOW_S, deriv: int = 0) -> float:
    """‖h‖₂ of the filter: white noise of σ per sample leaves with σ·‖h‖ (in unit/s^deriv)."""
    interval = 1.0 / rate_hz
    h = savgol_coeffs(_window_length(window_s, interval), POLYORDER, deriv=deriv, delta=interval,
                      use='dot')
    return float(np.linalg.norm(h))


def air_data_at_cg(velocity_boom, rates, boom_position):
    """v_cg = v_boom − ω × r_boom (body FRD, m/s)."""
    return np.asarray(velocity_boom, float) - np.cross(rates, np.asarray(boom_position, float))


def flow_angles(velocity):
    """(α, β, V) of air-relative velocities: α = atan2(w, u), β = asin(v/V)."""
    velocity = np.asarray(velocity, dtype=float)
    speed = np.linalg.norm(velocity, axis=-1)
    alpha = np.arctan2(velocity[..., 2], velocity[..., 0])
    beta = np.arcsin(np.clip(velocity[..., 1] / speed, -1.0, 1.0))
    return alpha, beta, speed


@dataclass
class MeasuredCoefficients:
    """Coefficients reduced from the sensors, at the IMU sample times."""

    t: np.ndarray
    coefficients: np.ndarray      # (N, 6): C_X, C_Y, C_Z, C_l, C_m, C_n
    alpha: np.ndarray
    beta: np.ndarray
    airspeed: np.ndarray
    dynamic_pressure: np.ndarray  # at the CG, Pa
    rates: np.ndarray             # smoothed gyro, rad/s
    angular_acceleration: np.ndarray


def measured_coefficients(t_imu, gyro, accel, t_air, velocity_boom, dynamic_pressure_boom,
                          geometry, mass, boom_position, thrust=None,
                          window_s: float = DEFAULT_WINDOW_S) -> MeasuredCoefficients:
    """
    Return the six coefficients from IMU and air data (module docstring).

    ``geometry`` and ``mass`` are the model's :class:`Geometry` and
    :class:`MassProperties`; ``thrust`` is the (N, 3) thrust at the IMU
    times in N, or None for none. Air data (velocity at the boom and its
    q̄, at ``t_air``) is smoothed, then interpolated linearly to the IMU times.
    """
    t_imu = np.asarray(t_imu, dtype=float)
    t_air = np.asarray(t_air, dtype=float)
    rates = smooth(t_imu, gyro, window_s)
    rates_dot = smooth(t_imu, gyro, window_s, deriv=1)
    force = smooth(t_imu, accel, window_s)
    v_boom_s = smooth(t_air, velocity_boom, window_s)
    qbar_boom_s = smooth(t_air, dynamic_pressure_boom, window_s)
    v_boom = np.column_stack([np.interp(t_imu, t_air, v_boom_s[:, i]) for i in range(3)])
    qbar_boom = np.interp(t_imu, t_air, qbar_boom_s)
    v_cg = air_data_at_cg(v_boom, rates, boom_position)
    qbar = qbar_boom * np.sum(v_cg ** 2, axis=1) / np.sum(v_boom ** 2, axis=1)
    alpha, beta, speed = flow_angles(v_cg)

    # smoothed like f, so that a thrust step cancels in m·f − T
    thrust = np.zeros_like(force) if thrust is None else smooth(t_imu, thrust, window_s)
    # the estimator's reduction, on the whole record (no thrust moment: T acts at the CG)
    coefficients = np.column_stack(CoefficientExtractor.of(geometry, mass).coefficients(
        qbar, force.T, rates.T, rates_dot.T, (thrust.T, np.zeros(3))))
    return MeasuredCoefficients(t_imu, coefficients, alpha, beta, speed, qbar, rates, rates_dot)


def predicted_error(measured: MeasuredCoefficients, spec, geometry, mass,
                    window_s: float = DEFAULT_WINDOW_S) -> np.ndarray:
    """
    1σ error of each measured coefficient at each sample, (N, 6), from ``spec``.

    Linear propagation through the reduction of :func:`measured_coefficients`:

    * forces: σ² = (m·σ_f)² + (m·σ_bf)² over (q̄S)², plus (C·σ_q̄/q̄)²;
    * moments: δM = J·δω̇ + (ω×J − (Jω)×)·δω, with δω̇ white (σ_g·‖h₁‖) and
      δω the smoothed noise and the bias (σ_g·‖h₀‖ and σ_bg), plus (C·σ_q̄/q̄)²;

    σ_f = σ_a·‖h₀‖ (accelerometer white noise through the smoother),
    σ_q̄ = σ_q̄,boom·‖h₀‖ at the air-data rate.
    """
    h0_imu = filter_gain(spec.imu_rate_hz, window_s)
    h1_imu = filter_gain(spec.imu_rate_hz, window_s, deriv=1)
    h0_air = filter_gain(spec.air_data_rate_hz, window_s)
    qbar = measured.dynamic_pressure
    S, c, b = geometry.area_m2, geometry.chord_m, geometry.span_m
    relative_qbar = spec.dynamic_pressure_noise * h0_air / qbar
    C = measured.coefficients
    force_sigma = mass.mass_kg * math.hypot(spec.accel_noise * h0_imu, spec.accel_bias_sigma)
    sigma = np.empty_like(C)
    sigma[:, :3] = np.hypot(force_sigma / (qbar * S)[:, None], C[:, :3] * relative_qbar[:, None])

    J = mass.inertia
    w = measured.rates
    Jw = w @ J.T
    rate_variance = (spec.gyro_noise * h0_imu) ** 2 + spec.gyro_bias_sigma ** 2
    accel_variance = (spec.gyro_noise * h1_imu) ** 2
    moment_variance = np.empty((len(w), 3))
    for k in range(len(w)):
        coupling = _cross_matrix(w[k]) @ J - _cross_matrix(Jw[k])
        cov = accel_variance * (J @ J.T) + rate_variance * (coupling @ coupling.T)
        moment_variance[k] = np.diag(cov)
    scale = np.column_stack((qbar * S * b, qbar * S * c, qbar * S * b))
    sigma[:, 3:] = np.hypot(np.sqrt(moment_variance) / scale, C[:, 3:] * relative_qbar[:, None])
    return sigma


def predicted_angle_error(spec, window_s: float = DEFAULT_WINDOW_S) -> float:
    """1σ error of a smoothed vane angle (α or β at the CG): √((σ_vane·‖h₀‖)² + σ_bias²)."""
    return math.hypot(spec.vane_noise * filter_gain(spec.air_data_rate_hz, window_s),
                      spec.vane_bias_sigma)


def _cross_matrix(v):
    """[v]×, with [v]×·u = v × u."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


__all__ = ['DEFAULT_WINDOW_S', 'MeasuredCoefficients', 'air_data_at_cg', 'filter_gain',
           'flow_angles', 'measured_coefficients', 'predicted_angle_error', 'predicted_error',
           'smooth']
