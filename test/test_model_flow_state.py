"""
The flow-state variable x and its ODE (Goman & Khrabrov 1994, Eq. 3).

Tables (PCHIP, no overshoot, derivatives), the smooth x0 form, the
conversion of τ from c/V to seconds, x staying in [0, 1], and the exact
one-step discretization against scipy's solve_ivp.
"""

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model import Inputs, load_model
from aerostate_ros.model.flow_state import (
    FlowStateDynamics,
    SeparationModel,
    SmoothSeparation,
    Table1D,
    TabulatedSeparation,
)
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

DEG = math.pi / 180.0
# A step-like x0: attached to 20°, burst by 30°. A natural cubic spline
# through these points overshoots below 0 and above 1; PCHIP must not.
STEP_ALPHA = np.radians([0.0, 10.0, 20.0, 22.0, 28.0, 30.0, 40.0, 60.0])
STEP_X0 = np.array([1.0, 1.0, 1.0, 0.9, 0.1, 0.0, 0.0, 0.0])


def config_path(repo_root, name):
    return repo_root / 'config' / f'{name}.yaml'


# --- tables -----------------------------------------------------------------

def test_pchip_x0_never_leaves_unit_interval_where_a_cubic_spline_does():
    x0 = TabulatedSeparation(STEP_ALPHA, STEP_X0)
    dense = np.linspace(STEP_ALPHA[0] - 0.1, STEP_ALPHA[-1] + 0.1, 20001)
    vector = x0(dense)
    scalar = np.array([x0(a) for a in dense[::50]])
    assert vector.min() >= 0.0 and vector.max() <= 1.0
    assert scalar.min() >= 0.0 and scalar.max() <= 1.0
    np.testing.assert_allclose(scalar, vector[::50], rtol=0, atol=1e-14)
    # The data are a real test: a cubic spline through them leaves [0, 1].
    spline = CubicSpline(STEP_ALPHA, STEP_X0)(dense[(dense >= 0) & (dense <= STEP_ALPHA[-1])])
    assert spline.min() < -0.01 and spline.max() > 1.01


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=2, max_size=12),
       st.lists(st.floats(0.05, 1.0), min_size=12, max_size=12))
def test_pchip_x0_stays_within_data_bounds_for_any_table(values, spacing):
    alpha = np.cumsum(spacing[:len(values)]) * 0.2
    x0 = TabulatedSeparation(alpha, values)
    dense = np.linspace(alpha[0] - 0.05, alpha[-1] + 0.05, 3001)
    y = x0(dense)
    assert y.min() >= min(values) - 1e-12 and y.max() <= max(values) + 1e-12
    for a in dense[::97]:
        assert abs(x0(float(a)) - x0(np.array([a]))[0]) < 1e-12


def test_table_holds_end_values_and_reports_range():
    table = Table1D(STEP_ALPHA, STEP_X0)
    assert table(-1.0) == 1.0 and table(2.0) == 0.0
    np.testing.assert_array_equal(table(np.array([-1.0, 2.0])), [1.0, 0.0])
    assert table.alpha_range == (STEP_ALPHA[0], STEP_ALPHA[-1])
    assert table.derivative(-1.0) == 0.0
    np.testing.assert_array_equal(table.derivative(np.array([-1.0, 2.0])), [0.0, 0.0])


def test_table_derivative_matches_finite_differences(repo_root):
    # A non-uniform, non-monotonic table (the aircraft's C_Z1) and a monotone one.
    fighter = load_model(config_path(repo_root, 'generic_fighter'))
    tables = [fighter.tables['C_Z1'], fighter.tables['C_m2'], Table1D(STEP_ALPHA, STEP_X0)]
    # PCHIP is only C¹: at a knot a central difference is off by ~h·jump(y''), hence h small.
    h = 1e-7
    for table in tables:
        low, high = table.alpha_range
        points = np.linspace(low + 0.01, high - 0.01, 37)
        fd = (table(points + h) - table(points - h)) / (2 * h)
        np.testing.assert_allclose(table.derivative(points), fd, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose([table.derivative(float(a)) for a in points], fd,
                                   rtol=1e-5, atol=1e-5)


def test_smooth_separation_form_value_and_derivative():
    x0 = SmoothSeparation(a1=7.0, alpha_star=30.0 * DEG)
    assert x0(30.0 * DEG) == pytest.approx(0.5)
    assert x0(-1.0) == pytest.approx(1.0, abs=1e-6) and x0(2.0) == pytest.approx(0.0, abs=1e-6)
    points = np.linspace(-0.5, 1.5, 41)
    h = 1e-6
    fd = (x0(points + h) - x0(points - h)) / (2 * h)
    np.testing.assert_allclose(x0.derivative(points), fd, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose([x0.derivative(float(a)) for a in points], fd, rtol=1e-6, atol=1e-8)
    assert x0.derivative(30.0 * DEG) == pytest.approx(-7.0 / 2.0)


@pytest.mark.parametrize('alpha, values, message', [
    ([0.0, 0.2, 0.1], [1.0, 0.5, 0.0], 'not strictly increasing'),
    ([0.0, 0.1], [1.0, 0.5, 0.0], 'equally long'),
    ([0.0, float('nan')], [1.0, 0.5], 'non-finite'),
])
def test_bad_tables_are_refused(alpha, values, message):
    with pytest.raises(AerostateError, match=message):
        Table1D(alpha, values, name='x0')


def test_tabulated_x0_outside_unit_interval_is_refused():
    with pytest.raises(AerostateError, match=r'x0: values must lie in \[0, 1\]'):
        TabulatedSeparation([0.0, 0.1, 0.2], [1.0, 1.2, 0.0])


# --- Eq. 3 and its time scales ----------------------------------------------

def test_time_constants_convert_from_chord_over_airspeed():
    """τ[s] = τ·c/V, down to the water tunnel's 0.1 m/s (no clipping of V there)."""
    flow = FlowStateDynamics(SmoothSeparation(7.0, 0.5), tau1=1.5, tau2=0.5, length_m=0.3)
    assert flow.tau1_s(0.1) == pytest.approx(1.5 * 0.3 / 0.1)
    assert flow.tau2_s(20.0) == pytest.approx(0.5 * 0.3 / 20.0)
    u = Inputs(alpha=0.5, airspeed=2.0, alpha_dot=0.4)
    assert flow.delayed_alpha(u) == pytest.approx(0.5 - 0.5 * 0.3 / 2.0 * 0.4)
    assert flow.target(u) == pytest.approx(flow.x0(flow.delayed_alpha(u)))


@pytest.mark.parametrize('tau1, tau2, length, key', [
    (-1.0, 0.5, 0.3, 'tau1'), (0.0, 0.5, 0.3, 'tau1'), (1.0, -0.5, 0.3, 'tau2'),
    (1.0, 0.5, 0.0, 'reference length'), (float('nan'), 0.5, 0.3, 'tau1'),
])
def test_bad_time_constants_are_refused(tau1, tau2, length, key):
    with pytest.raises(AerostateError, match=key):
        FlowStateDynamics(SmoothSeparation(7.0, 0.5), tau1=tau1, tau2=tau2, length_m=length)


def test_held_step_is_the_closed_form_relaxation():
    """x(t+h) = x0 + (x − x0)·exp(−h/τ1) with the input held (equation sheet, Eq. 3)."""
    flow = FlowStateDynamics(SmoothSeparation(7.0, 0.5), tau1=2.0, tau2=1.0, length_m=0.5)
    model = SeparationModel(flow)
    u = Inputs(alpha=0.45, airspeed=5.0, alpha_dot=0.2)
    x0 = flow.target(u)
    for x, h in [(0.9, 0.01), (0.1, 0.3), (1.0, 5.0)]:
        expected = x0 + (x - x0) * math.exp(-h / flow.tau1_s(5.0))
        assert model.step([x], u, u, h)[0] == pytest.approx(expected, abs=1e-15)


# --- x stays in [0, 1] --------------------------------------------------------

@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.5, 2.0), st.floats(-20.0, 20.0), st.floats(-1.0, 1.0)),
                min_size=2, max_size=40),
       st.floats(1e-4, 0.5), st.floats(0.0, 1.0))
def test_flow_states_stay_in_unit_interval(repo_root, samples, dt, x_start):
    """Wild α, α̇ (rad, rad/s) and β: x (and x_l, x_r) never leave [0, 1]."""
    times = dt * np.arange(len(samples))
    for name in ('naca0015', 'delta_wing_a15_water', 'generic_fighter'):
        model = load_model(config_path(repo_root, name))
        inputs = [Inputs(alpha=a, airspeed=10.0, alpha_dot=ad, q=ad, beta=b, beta_dot=10 * b)
                  for a, ad, b in samples]
        # The aircraft's second state, C_l^vor, is a moment, not bounded.
        flow_states = [i for i, s in enumerate(model.state_names) if s.startswith('x')]
        x_initial = model.steady_state(inputs[0])
        x_initial[flow_states] = x_start
        states, _ = model.simulate(times, inputs, x_initial=x_initial)
        assert states[:, flow_states].min() >= 0.0 and states[:, flow_states].max() <= 1.0


# --- the exact discretization ------------------------------------------------

def smooth_random_motion(seed, mean, span, top_frequency_hz, components=4):
    """
    Return (α, α̇, α̈, α⃛) of a sum of sines.

    α(t) = mean + Σ a_i·sin(2π f_i t + φ_i), Σ a_i = span, f_i ≤ top.
    """
    rng = np.random.default_rng(seed)
    f = 2 * np.pi * rng.uniform(0.2, 1.0, components) * top_frequency_hz
    phase = rng.uniform(0.0, 2 * np.pi, components)
    a = rng.uniform(0.5, 1.0, components)
    a *= span / a.sum()

    def derivative(order):
        def value(t):
            t = np.asarray(t, dtype=float)[..., None]
            return (mean if order == 0 else 0.0) + np.sum(
                a * f ** order * np.sin(f * t + phase + order * np.pi / 2), axis=-1)
        return value
    return tuple(derivative(k) for k in range(4))


def motion_inputs(times, alpha, alpha_dot, airspeed, beta=None):
    return [Inputs(alpha=float(alpha(t)), airspeed=airspeed, alpha_dot=float(alpha_dot(t)),
                   q=float(alpha_dot(t)),
                   beta=0.0 if beta is None else float(beta[0](t)),
                   beta_dot=0.0 if beta is None else float(beta[1](t)))
            for t in times]


@pytest.mark.parametrize('name, airspeed, mean_deg, span_deg', [
    ('naca0015', 14.0, 14.0, 9.0),               # through the separation range 5–23°
    ('delta_wing_a15_water', 0.1, 34.0, 14.0),   # x_l, x_r with sideslip, breakdown range
    ('generic_fighter', 100.0, 30.0, 20.0),      # x and C_l_vor
])
def test_step_is_exact_under_first_order_hold_of_the_target(repo_root, name, airspeed,
                                                            mean_deg, span_deg):
    """
    Against solve_ivp (rtol 1e-9) of τ·ẋ + x = y(t), y linear between the samples' targets.

    The step is exact for that forcing, so the sample interval is deliberately
    coarse (half a relaxation time) and the agreement is still ≤ 1e-6.
    """
    model = load_model(config_path(repo_root, name))
    tau = model.flow.tau1_s(airspeed)
    alpha, alpha_dot, _, _ = smooth_random_motion(1, mean_deg * DEG, span_deg * DEG, 0.1 / tau)
    beta = smooth_random_motion(2, 0.0, 4.0 * DEG, 0.1 / tau)[:2]
    times = np.arange(0.0, 40.0 * tau, 0.5 * tau)
    inputs = motion_inputs(times, alpha, alpha_dot, airspeed, beta)
    states, _ = model.simulate(times, inputs)
    targets = np.array([model.targets(u) for u in inputs])

    def rhs(t, x):
        held = np.array([np.interp(t, times, targets[:, i]) for i in range(model.n_states)])
        return (held - x) / tau

    reference = solve_ivp(rhs, (times[0], times[-1]), states[0], t_eval=times, rtol=1e-9,
                          atol=1e-12, max_step=0.25 * tau)
    assert np.abs(states - reference.y.T).max() < 1e-6


def continuous_reference(model, times, alpha, alpha_dot, airspeed):
    """solve_ivp of Eq. 3 with the true, continuous α(t), α̇(t) (no hold)."""
    def rhs(t, x):
        return model.derivatives(x, Inputs(alpha=float(alpha(t)), airspeed=airspeed,
                                           alpha_dot=float(alpha_dot(t)), q=float(alpha_dot(t))))
    u0 = Inputs(alpha=float(alpha(0.0)), airspeed=airspeed, alpha_dot=float(alpha_dot(0.0)))
    return solve_ivp(rhs, (times[0], times[-1]), model.steady_state(u0), method='DOP853',
                     rtol=1e-11, atol=1e-13, dense_output=True)


@pytest.mark.slow
def test_step_converges_with_order_two_to_the_continuous_ode(repo_root):
    """
    With the target only sampled, the hold's interpolation error makes the step O(h²).

    The NACA 0015 in its tunnel (V = 14 m/s, c/V = 39 ms) through a smooth α(t)
    across the separation range; sample rates 1–8 kHz.
    """
    model = load_model(config_path(repo_root, 'naca0015'))
    airspeed = 14.0
    alpha, alpha_dot, _, _ = smooth_random_motion(3, 14.0 * DEG, 8.0 * DEG, 2.0)
    reference = continuous_reference(model, np.array([0.0, 1.5]), alpha, alpha_dot, airspeed)
    errors = []
    for rate_hz in (1000.0, 2000.0, 4000.0, 8000.0):
        times = np.linspace(0.0, 1.5, int(1.5 * rate_hz) + 1)
        states, _ = model.simulate(times, motion_inputs(times, alpha, alpha_dot, airspeed))
        errors.append(np.abs(states[:, 0] - reference.sol(times)[0]).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 1.8) and np.all(orders < 2.2), (errors, orders)
    assert errors[-1] < 1e-6


@pytest.mark.slow
def test_step_at_the_filter_rate_against_the_continuous_ode(repo_root):
    """
    The aircraft at the estimator's 200 Hz IMU rate (V = 100 m/s, c̄/V = 34.5 ms, h = 0.145 c̄/V).

    The state error is bounded by the hold's interpolation error of the
    target y(t) = x0(α − τ2·α̇): the relaxation has unit DC gain and a
    positive impulse response, so |x − x_ref| ≤ max|y − y_hold| ≤ h²/8·max|ÿ|.
    * a quasi-steady α sweep (components ≤ 0.1 Hz, 15–45°): agreement ≤ 1e-6;
    * a fast high-α manoeuvre (≤ 0.5 Hz, 10–50°, up to ~40°/s): 1e-6 is not
      physical at 200 Hz; the error is ~1e-5 and must respect the h²/8 bound.
    """
    model = load_model(config_path(repo_root, 'generic_fighter'))
    airspeed, h = 100.0, 1.0 / 200.0
    tau2 = model.flow.tau2_s(airspeed)
    for top_hz, span_deg, tolerance in ((0.1, 15.0, 1e-6), (0.5, 20.0, None)):
        alpha, alpha_dot, alpha_ddot, alpha_dddot = smooth_random_motion(
            4, 30.0 * DEG, span_deg * DEG, top_hz)
        duration = 2.0 / top_hz
        times = np.arange(0.0, duration + h / 2, h)
        states, _ = model.simulate(times, motion_inputs(times, alpha, alpha_dot, airspeed))
        reference = continuous_reference(model, times, alpha, alpha_dot, airspeed)
        error = np.abs(states[:, 0] - reference.sol(times)[0]).max()
        # ÿ of y = x0(s), s = α − τ2·α̇: x0''·ṡ² + x0'·s̈, x0'' by differences.
        fine = np.linspace(0.0, duration, 200001)
        s, s_dot = alpha(fine) - tau2 * alpha_dot(fine), alpha_dot(fine) - tau2 * alpha_ddot(fine)
        s_ddot = alpha_ddot(fine) - tau2 * alpha_dddot(fine)
        x0 = model.flow.x0
        x0_second = (x0.derivative(s + 1e-6) - x0.derivative(s - 1e-6)) / 2e-6
        y_ddot = x0_second * s_dot ** 2 + x0.derivative(s) * s_ddot
        bound = h * h / 8.0 * np.abs(y_ddot).max()
        assert error <= bound
        if tolerance is not None:
            assert error < tolerance


def test_step_jacobian_matches_finite_differences(repo_root):
    for name in ('naca0015', 'delta_wing_a15_wind', 'generic_fighter'):
        model = load_model(config_path(repo_root, name))
        u0 = Inputs(alpha=0.5, airspeed=30.0, alpha_dot=0.3, beta=0.02, beta_dot=0.05)
        u1 = Inputs(alpha=0.52, airspeed=30.0, alpha_dot=0.2, beta=0.03, beta_dot=0.04)
        dt = 0.01
        x = model.steady_state(u0) * 0.9 + 0.05
        jacobian = model.step_jacobian(u0, u1, dt)
        h = 1e-6
        fd = np.column_stack([
            (model.step(x + h * e, u0, u1, dt) - model.step(x - h * e, u0, u1, dt)) / (2 * h)
            for e in np.eye(model.n_states)])
        np.testing.assert_allclose(jacobian, fd, rtol=1e-7, atol=1e-9)
