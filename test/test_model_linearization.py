"""
Analytic forced-oscillation derivatives (Eqs. 4, 8, 12) against the nonlinear model.

Each check is a virtual forced-oscillation experiment: the nonlinear
time-domain model is driven by a 0.25° oscillation at its configuration's
airspeed, the start-up transient is discarded (until it has decayed to 1e-5
of its size), and the last period is Fourier-projected. The extracted
derivatives must agree with the closed-form values of the model classes
within 2% of the largest value of the grid (in-phase and out-of-phase
separately). Mean angles lie inside the separation/breakdown range, at
mid-cells of the x0 tables.
"""

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model import load_model
from aerostate_ros.model.linearization import (
    fourier_projection,
    pitch_oscillation_derivatives,
    roll_oscillation_derivatives,
)
from aerostate_ros.model.motions import (
    alpha_rate,
    angular_frequency,
    harmonic_pitch,
    harmonic_roll,
    pitch_ramp,
)
import numpy as np
import pytest

DEG = math.pi / 180.0
TOLERANCE = 0.02


def config(repo_root, name):
    return load_model(repo_root / 'config' / f'{name}.yaml')


def worst_relative_error(measured, analytic):
    """Return max |measured − analytic| / max |analytic|, in-phase and out-of-phase apart."""
    measured, analytic = np.asarray(measured), np.asarray(analytic)
    return np.abs(measured - analytic).max(axis=0) / np.abs(analytic).max(axis=0)


def pitch_grid(model, angles_deg, frequencies, airspeed, output=None, amplitude=0.25 * DEG):
    analytic, measured = [], []
    for angle in angles_deg:
        for k in frequencies:
            kwargs = {} if output is None else {'output': output}
            analytic.append(model.forced_oscillation_derivatives(angle * DEG, k, **kwargs))
            measured.append(pitch_oscillation_derivatives(model, angle * DEG, k, airspeed,
                                                          output=output, amplitude=amplitude))
    return worst_relative_error(measured, analytic)


def test_harmonic_motions_have_consistent_rates():
    omega = angular_frequency(0.3, 20.0, 0.5)
    assert omega == pytest.approx(12.0)
    times, inputs = harmonic_pitch(0.4, 0.05, omega, 20.0, cycles=2, sample_interval=1e-4)
    assert times[-1] == pytest.approx(2 * 2 * math.pi / omega)
    alpha = np.array([u.alpha for u in inputs])
    alpha_dot = np.array([u.alpha_dot for u in inputs])
    np.testing.assert_allclose(np.gradient(alpha, times)[1:-1], alpha_dot[1:-1], atol=1e-6)
    assert all(u.q == u.alpha_dot and u.airspeed == 20.0 for u in inputs)
    times, inputs = harmonic_roll(0.6, 0.1, omega, 20.0, cycles=1, sample_interval=1e-4)
    beta = np.array([u.beta for u in inputs])
    p = np.array([u.p for u in inputs])
    np.testing.assert_allclose(beta, 0.1 * np.sin(omega * times) * math.sin(0.6), atol=1e-15)
    np.testing.assert_allclose(np.gradient(beta, times)[1:-1] / math.sin(0.6), p[1:-1], atol=1e-6)
    np.testing.assert_allclose([u.beta_dot for u in inputs], p * math.sin(0.6), atol=1e-15)
    assert all(u.alpha == 0.6 and u.q == 0.0 for u in inputs)


def test_ramp_holds_ramps_and_holds():
    rate = alpha_rate(0.02, 14.0, 0.55)
    times, inputs = pitch_ramp(0.0, 0.5, rate, 14.0, 1e-3, hold_before=0.1, hold_after=0.2)
    alpha = np.array([u.alpha for u in inputs])
    alpha_dot = np.array([u.alpha_dot for u in inputs])
    np.testing.assert_allclose(np.diff(times), 1e-3)
    assert times[-1] >= 0.1 + 0.5 / rate + 0.2
    assert np.all(alpha[times < 0.1] == 0.0) and np.all(alpha[times > 0.1 + 0.5 / rate] == 0.5)
    moving = (times > 0.1) & (times < 0.1 + 0.5 / rate)
    np.testing.assert_allclose(alpha[moving], rate * (times[moving] - 0.1), atol=1e-12)
    assert np.all(alpha_dot[moving] == rate) and np.all(alpha_dot[times < 0.1] == 0.0)
    assert all(u.q == u.alpha_dot for u in inputs)
    with pytest.raises(AerostateError, match='sign of end'):
        pitch_ramp(0.5, 0.0, rate, 14.0, 1e-3)


def test_fourier_projection_recovers_a_known_harmonic():
    omega = 3.0
    times = np.linspace(0.0, 2 * 2 * math.pi / omega, 401)
    signal = (0.7 + 1.5 * np.sin(omega * times) - 0.4 * np.cos(omega * times)
              + 0.3 * np.sin(2 * omega * times) + 0.2 * np.cos(5 * omega * times))
    a, b = fourier_projection(times, signal, omega)
    assert a == pytest.approx(1.5, abs=1e-12) and b == pytest.approx(-0.4, abs=1e-12)
    with pytest.raises(AerostateError, match='whole periods'):
        fourier_projection(times[:300], signal[:300], omega)


def test_airfoil_eq4(repo_root):
    """
    NACA 0015 (τ1 = 0.52, τ2 = 4.5 c/V), separation range 9–19° (x0 from 0.93 to 0.16).

    Reduced frequencies up to 0.4: the paper's model neglects the spilled
    vortex, i.e. slow motions; see the next test for higher k.
    """
    model = config(repo_root, 'naca0015')
    error = pitch_grid(model, [9, 11, 13, 15, 17, 19], [0.02, 0.05, 0.1, 0.2, 0.4], 14.0)
    assert np.all(error < TOLERANCE), error


def test_airfoil_eq4_at_high_frequency_is_the_small_amplitude_limit(repo_root):
    """
    At k = 1 Eq. 4's linearization holds at 0.05° but not at 0.25° pitch amplitude.

    The delay term τ2·α̇ swings the argument of x0 by √(1 + k²τ2²) ≈ 4.6 times the pitch amplitude.
    At 0.25° that spans the 2° cells of the x0 table, whose PCHIP second derivative jumps at the
    knots, and the fundamental picks up a few per cent of genuine nonlinearity; at 0.05° the
    linearization holds.
    """
    model = config(repo_root, 'naca0015')
    error = pitch_grid(model, [11, 15, 17], [0.7, 1.0], 14.0, amplitude=0.05 * DEG)
    assert np.all(error < TOLERANCE / 4), error


@pytest.mark.slow
@pytest.mark.parametrize('name, airspeed, frequencies', [
    # The paper's wind-tunnel frequencies ω = 0.015, 0.144, 0.306 V/c (Fig. 4), and two more.
    ('delta_wing_a15_wind', 30.0, [0.015, 0.05, 0.144, 0.306, 0.6]),
    # Water tunnel at V = 0.1 m/s, up to the paper's visualization ω = 2.01 V/c (Fig. 3).
    ('delta_wing_a15_water', 0.1, [0.05, 0.2, 0.5, 1.0, 2.01]),
])
def test_delta_wing_pitch_eq8(repo_root, name, airspeed, frequencies):
    """A = 1.5 delta wing, breakdown range 24–44° (x0 from 0.85 to 0.07)."""
    model = config(repo_root, name)
    error = pitch_grid(model, [24, 28, 32, 36, 40, 44], frequencies, airspeed)
    assert np.all(error < TOLERANCE), error


@pytest.mark.slow
def test_delta_wing_roll_eq12(repo_root):
    """
    Rolling sting (β = φ·sin α, p = φ̇), k = ω·b/V: the paper's 0.030, 0.061, 0.122 V/b and more.

    The roll amplitude keeps x0 ± K_β·β inside (0, 1), where the model is smooth.
    """
    model = config(repo_root, 'delta_wing_a15_wind')
    analytic, measured = [], []
    for angle in [24, 28, 32, 36, 40, 44]:
        for k in [0.01, 0.03, 0.061, 0.122, 0.25]:
            analytic.append(model.roll_forced_oscillation_derivatives(angle * DEG, k))
            measured.append(roll_oscillation_derivatives(model, angle * DEG, k, 30.0))
    error = worst_relative_error(measured, analytic)
    assert np.all(error < TOLERANCE), error


@pytest.mark.slow
@pytest.mark.parametrize('output', ['C_Z', 'C_m'])
def test_aircraft_pitch_derivatives(repo_root, output):
    """Generic fighter, smooth x0 (α* = 30°), 20–40°, k = ω·c̄/V from 0.01 to 0.6, V = 100 m/s."""
    model = config(repo_root, 'generic_fighter')
    error = pitch_grid(model, [20, 25, 30, 35, 40], [0.01, 0.03, 0.1, 0.3, 0.6], 100.0,
                       output=output)
    assert np.all(error < TOLERANCE), error
