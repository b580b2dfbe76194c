"""
Short-period + flow-state stability of the generic fighter.

The analytic descriptor-form Jacobian against finite differences of the
nonlinear right-hand side (which runs through Aircraft.outputs and
Aircraft.derivatives), eigenvalues against small-perturbation time
simulations, trims, the quasi-steady limit τ → 0, and the CLI.
"""

import csv
import dataclasses
import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model import Aircraft, Inputs, load_model
from aerostate_ros.model.stability import (
    format_stability_table,
    ShortPeriod,
    STABILITY_COLUMNS,
    stability_table,
    trim_for_alpha,
    trim_for_elevator,
)
import numpy as np
import pytest
from scipy.integrate import solve_ivp
import scipy.linalg
from scipy.optimize import curve_fit

AIRSPEED = 100.0
TRIM_ALPHAS_DEG = (5.0, 15.0, 25.0, 30.0, 35.0, 45.0, 60.0)


@pytest.fixture(scope='module')
def fighter(repo_root):
    return load_model(repo_root / 'config' / 'generic_fighter.yaml')


def short_period(aircraft, alpha_deg, airspeed=AIRSPEED):
    return ShortPeriod(aircraft, trim_for_alpha(aircraft, math.radians(alpha_deg), airspeed))


def finite_difference_jacobian(system, z, step=1e-6):
    jac = np.empty((3, 3))
    for j in range(3):
        dz = np.zeros(3)
        dz[j] = step
        jac[:, j] = (system.rates(z + dz) - system.rates(z - dz)) / (2.0 * step)
    return jac


@pytest.mark.parametrize('alpha_deg', TRIM_ALPHAS_DEG)
def test_trim_is_an_equilibrium_of_the_nonlinear_model(fighter, alpha_deg):
    system = short_period(fighter, alpha_deg)
    trim = system.trim
    assert trim.x == fighter.flow.x0(trim.alpha)
    np.testing.assert_allclose(system.rates(system.trim_state), 0.0, atol=1e-12)


@pytest.mark.parametrize('alpha_deg', TRIM_ALPHAS_DEG)
def test_analytic_jacobian_matches_finite_differences(fighter, alpha_deg):
    system = short_period(fighter, alpha_deg)
    E, A = system.linearization()
    analytic = np.linalg.solve(E, A)
    numeric = finite_difference_jacobian(system, system.trim_state)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-6 * np.abs(numeric).max())
    # The descriptor eigenproblem has the eigenvalues of the explicit Jacobian.
    numeric_eigenvalues = np.linalg.eigvals(numeric)
    for value in scipy.linalg.eig(A, E, right=False):
        assert np.min(np.abs(numeric_eigenvalues - value)) < 1e-5 * abs(value)


def test_the_implicit_alpha_rate_matters(fighter):
    """Dropping E (treating α̇ in C_Z, C_m, x0 as known) changes the Jacobian measurably."""
    system = short_period(fighter, 30.0)
    E, A = system.linearization()
    numeric = finite_difference_jacobian(system, system.trim_state)
    assert np.abs(A - numeric).max() > 100 * np.abs(np.linalg.solve(E, A) - numeric).max()


def simulate_perturbation(system, delta_alpha, duration=8.0):
    times = np.linspace(0.0, duration, 801)
    z0 = system.trim_state
    start = z0 + np.array([delta_alpha, 0.0, 0.0])
    sol = solve_ivp(lambda t, z: system.rates(z), (0.0, duration), start, t_eval=times,
                    method='DOP853', rtol=1e-10, atol=1e-13)
    return times, sol.y - z0[:, None]


@pytest.mark.slow
@pytest.mark.parametrize('alpha_deg', (10.0, 30.0, 45.0))
def test_linear_modes_predict_the_nonlinear_small_perturbation_response(fighter, alpha_deg):
    system = short_period(fighter, alpha_deg)
    delta = math.radians(0.05)
    times, response = simulate_perturbation(system, delta)
    E, A = system.linearization()
    propagator = np.linalg.solve(E, A)
    predicted = np.array([scipy.linalg.expm(propagator * t) @ [delta, 0.0, 0.0] for t in times]).T
    for row in range(2):                  # α and q (x barely moves where x0' ≈ 0)
        scale = np.abs(response[row]).max()
        assert np.abs(response[row] - predicted[row]).max() < 0.01 * scale


@pytest.mark.parametrize('alpha_deg', (10.0, 30.0, 45.0))
def test_fitted_decay_rate_and_frequency_equal_the_short_period_eigenvalue(fighter, alpha_deg):
    """Fit α(t) with a damped oscillation + an exponential, from a fixed generic guess."""
    system = short_period(fighter, alpha_deg)
    delta = math.radians(0.05)
    times, response = simulate_perturbation(system, delta)

    def model(t, amplitude, decay, frequency, phase, b, rate):
        return (amplitude * np.exp(decay * t) * np.cos(frequency * t + phase)
                + b * np.exp(rate * t))

    params, _ = curve_fit(model, times, response[0] / delta, p0=[1.0, -0.5, 1.0, 0.0, 0.1, -3.0],
                          bounds=([-10, -5, 0, -2 * np.pi, -10, -20],
                                  [10, 5, 10, 2 * np.pi, 10, 0]))
    oscillatory = [m.eigenvalue for m in system.modes() if m.oscillatory]
    assert len(oscillatory) == 1
    sp = oscillatory[0]
    assert params[1] == pytest.approx(sp.real, abs=0.005 * abs(sp))
    assert abs(params[2]) == pytest.approx(sp.imag, abs=0.005 * abs(sp))


def test_without_lag_the_flow_state_model_becomes_the_quasi_steady_one(fighter):
    """τ1, τ2 → 0: the short-period roots of (α, q, x) tend to those of (α, q)."""
    flow = dataclasses.replace(fighter.flow, tau1=fighter.flow.tau1 * 1e-4,
                               tau2=fighter.flow.tau2 * 1e-4)
    fast = Aircraft(flow, fighter.geometry, fighter.mass, fighter.tables, fighter.d,
                    fighter.blend_a, fighter.K_beta, fighter.tau3)
    for alpha_deg in (20.0, 30.0, 40.0):
        slow_system, fast_system = short_period(fighter, alpha_deg), short_period(fast, alpha_deg)
        quasi = [m.eigenvalue for m in fast_system.modes(flow_state=False)]
        lagged = [m.eigenvalue for m in slow_system.modes(flow_state=True) if m.oscillatory]
        nearly = [m.eigenvalue for m in fast_system.modes(flow_state=True) if m.oscillatory]
        assert len(quasi) == 1 and quasi[0].imag > 0.0
        assert abs(nearly[0] - quasi[0]) < 1e-3 * abs(quasi[0])
        assert abs(lagged[0] - quasi[0]) > 0.05 * abs(quasi[0])    # the real lag matters here


def test_trim_for_elevator_inverts_trim_for_alpha(fighter):
    for alpha_deg in (5.0, 20.0, 40.0, 60.0):
        trim = trim_for_alpha(fighter, math.radians(alpha_deg), AIRSPEED)
        found = trim_for_elevator(fighter, trim.elevator, AIRSPEED)
        assert any(abs(t.alpha - trim.alpha) < 1e-9 for t in found)
        for t in found:
            system = ShortPeriod(fighter, t)
            np.testing.assert_allclose(system.rates(system.trim_state), 0.0, atol=1e-10)


def test_trim_load_factor_is_lift_over_weight(fighter):
    trim = trim_for_alpha(fighter, math.radians(12.0), AIRSPEED)
    c = fighter.outputs((trim.x, 0.0), Inputs(trim.alpha, trim.airspeed, elevator=trim.elevator))
    lift = -(c['C_Z'] * math.cos(trim.alpha) - c['C_X'] * math.sin(trim.alpha))
    qbar = 0.5 * 1.225 * AIRSPEED ** 2
    assert trim.load_factor == pytest.approx(
        lift * qbar * fighter.geometry.area_m2 / (fighter.mass.mass_kg * 9.80665), rel=1e-12)
    assert abs(c['C_m']) < 1e-12


def test_bad_stability_requests_are_refused(fighter, repo_root):
    naca = load_model(repo_root / 'config' / 'naca0015.yaml')
    with pytest.raises(AerostateError, match='needs an aircraft'):
        trim_for_alpha(naca, 0.2, AIRSPEED)
    with pytest.raises(AerostateError, match='airspeed'):
        trim_for_alpha(fighter, 0.2, -5.0)
    with pytest.raises(AerostateError, match="outside the aircraft's tables"):
        trim_for_alpha(fighter, math.radians(95.0), AIRSPEED)
    with pytest.raises(AerostateError, match='no angle of attack'):
        trim_for_elevator(fighter, math.radians(80.0), AIRSPEED)


def test_stability_table_rows(fighter):
    alphas = np.radians([5.0, 30.0, 60.0])
    rows = stability_table(fighter, alphas, AIRSPEED)
    assert all(tuple(row) == STABILITY_COLUMNS for row in rows)
    for alpha in alphas:
        system = short_period(fighter, math.degrees(alpha))
        for model, flag in (('flow_state', True), ('quasi_steady', False)):
            expected = [m.eigenvalue for m in system.modes(flag)]
            got = [complex(r['eigenvalue_re'], r['eigenvalue_im']) for r in rows
                   if r['model'] == model and r['alpha_deg'] == pytest.approx(math.degrees(alpha))]
            assert got == expected
    text = format_stability_table(rows)
    assert text.count('flow_state') == sum(r['model'] == 'flow_state' for r in rows)


@pytest.mark.slow
def test_stability_command_prints_and_writes_csv(run_aerostate, repo_root, out_dir):
    csv_path = out_dir / 'stability.csv'
    result = run_aerostate('stability', str(repo_root / 'config' / 'generic_fighter.yaml'),
                           '--alpha-deg', '10,30', '--airspeed', '100', '--csv', str(csv_path))
    assert result.returncode == 0, result.stderr
    assert 'flow_state' in result.stdout and 'quasi_steady' in result.stdout
    with csv_path.open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == STABILITY_COLUMNS
    fighter = load_model(repo_root / 'config' / 'generic_fighter.yaml')
    expected = stability_table(fighter, np.radians([10.0, 30.0]), 100.0)
    assert len(rows) == len(expected)
    for row, ref in zip(rows, expected):
        assert float(row['eigenvalue_re']) == pytest.approx(ref['eigenvalue_re'], rel=1e-9)
        assert float(row['eigenvalue_im']) == pytest.approx(ref['eigenvalue_im'], abs=1e-9)


@pytest.mark.slow
def test_stability_command_refuses_bad_input(run_aerostate, repo_root):
    naca = run_aerostate('stability', str(repo_root / 'config' / 'naca0015.yaml'),
                         '--alpha-deg', '10')
    assert naca.returncode == 2
    assert 'needs an aircraft' in naca.stderr and 'Traceback' not in naca.stderr
    bad_list = run_aerostate('stability', str(repo_root / 'config' / 'generic_fighter.yaml'),
                             '--alpha-deg', '10,abc')
    assert bad_list.returncode == 2 and 'alpha-deg' in bad_list.stderr
