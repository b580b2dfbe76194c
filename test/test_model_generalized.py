"""
The generalized flow-state models (Goman & Khrabrov 1994, Conclusion).

GeneralizedSeparation: x0(α − τ2·α̇ − τq·q) reduces to Eq. 3 at τq = 0 and
its exact step agrees with solve_ivp. BistableSeparation: equilibria,
their stability, fold angles from the closed form for the smooth x0, a
static hysteresis loop whose jumps converge to those folds, and hysteresis
in the coefficients of existing coefficient maps (aircraft, airfoil).
"""

import dataclasses
import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model import Airfoil, Inputs, load_model, SeparationModel, SmoothSeparation
from aerostate_ros.model.generalized import (
    BistableSeparation,
    GeneralizedFlowState,
    GeneralizedSeparation,
    ModelCoefficients,
)
from aerostate_ros.numpy_compat import trapezoid
import numpy as np
import pytest
from scipy.integrate import solve_ivp

AIRSPEED = 100.0
FEEDBACK = 0.6                      # κ, rad: K = a1·κ/2 = 2.1 for the fighter's a1 = 7/rad


@pytest.fixture(scope='module')
def fighter(repo_root):
    return load_model(repo_root / 'config' / 'generic_fighter.yaml')


@pytest.fixture(scope='module')
def naca(repo_root):
    return load_model(repo_root / 'config' / 'naca0015.yaml')


@pytest.fixture(scope='module')
def bistable(fighter):
    return BistableSeparation(GeneralizedFlowState(fighter.flow), FEEDBACK,
                              ModelCoefficients(fighter, ('C_X', 'C_Z', 'C_m')))


def random_inputs(rng, n):
    return [Inputs(alpha=rng.uniform(-0.2, 1.2), airspeed=rng.uniform(20.0, 150.0),
                   alpha_dot=rng.uniform(-2.0, 2.0), q=rng.uniform(-2.0, 2.0))
            for _ in range(n)]


def closed_form_folds(a1, alpha_star, feedback):
    """Folds of y = tanh(K·y − z), y = 2x − 1, z = a1(α − α*), K = a1·κ/2 (derived in the test)."""
    K = 0.5 * a1 * feedback
    y_fold = math.sqrt(1.0 - 1.0 / K)
    half_band = (K * y_fold - math.atanh(y_fold)) / a1
    return alpha_star - half_band, alpha_star + half_band


# --- GeneralizedSeparation -------------------------------------------------

def test_generalized_reduces_exactly_to_eq3_when_tau_q_is_zero(fighter):
    rng = np.random.default_rng(1)
    eq3 = SeparationModel(fighter.flow)
    general = GeneralizedSeparation(GeneralizedFlowState(fighter.flow, tau_q=0.0))
    for u0, u1 in zip(random_inputs(rng, 200), random_inputs(rng, 200)):
        x = np.array([rng.uniform(0.0, 1.0)])
        assert general.targets(u0)[0] == eq3.targets(u0)[0]
        assert general.time_constants(u0)[0] == eq3.time_constants(u0)[0]
        assert general.derivatives(x, u0)[0] == eq3.derivatives(x, u0)[0]
        assert general.step(x, u0, u1, 0.01)[0] == eq3.step(x, u0, u1, 0.01)[0]


def test_generalized_with_airfoil_coefficients_reproduces_the_airfoil(naca):
    general = GeneralizedSeparation(GeneralizedFlowState(naca.flow), ModelCoefficients(naca))
    times = np.arange(0.0, 0.5, 1e-3)
    omega = 40.0
    inputs = [Inputs(alpha=math.radians(15.0 + 6.0 * math.sin(omega * t)), airspeed=30.0,
                     alpha_dot=math.radians(6.0) * omega * math.cos(omega * t),
                     q=math.radians(6.0) * omega * math.cos(omega * t)) for t in times]
    states, outputs = general.simulate(times, inputs)
    ref_states, ref_outputs = naca.simulate(times, inputs)
    assert general.output_names == ('C_L', 'C_m')
    np.testing.assert_array_equal(states, ref_states)
    for name in ('C_L', 'C_m'):
        np.testing.assert_array_equal(outputs[name], ref_outputs[name])
    assert np.ptp(states[:, 0]) > 0.1          # the motion really crosses the separation range


def test_pitch_rate_term_shifts_the_steady_separation_angle(fighter):
    tau_q = 3.0
    general = GeneralizedSeparation(GeneralizedFlowState(fighter.flow, tau_q=tau_q))
    chord = fighter.geometry.chord_m
    for alpha_deg, q in ((25.0, 0.3), (30.0, -0.4), (35.0, 0.8)):
        u = Inputs(alpha=math.radians(alpha_deg), airspeed=AIRSPEED, q=q)
        expected = fighter.flow.x0(u.alpha - tau_q * chord / AIRSPEED * q)
        assert general.steady_state(u)[0] == pytest.approx(expected, abs=1e-15)
        assert abs(expected - fighter.flow.x0(u.alpha)) > 1e-3


def test_in_pitch_oscillation_tau_q_adds_to_tau2_and_in_plunge_it_is_inert(fighter):
    tau_q = 2.5
    general = GeneralizedSeparation(GeneralizedFlowState(fighter.flow, tau_q=tau_q))
    same_as_pitch = SeparationModel(dataclasses.replace(fighter.flow,
                                                        tau2=fighter.flow.tau2 + tau_q))
    plain = SeparationModel(fighter.flow)
    times = np.arange(0.0, 4.0, 0.01)
    omega = 3.0
    alpha = np.radians(30.0 + 8.0 * np.sin(omega * times))
    rate = np.radians(8.0) * omega * np.cos(omega * times)
    pitching = [Inputs(a, AIRSPEED, alpha_dot=r, q=r) for a, r in zip(alpha, rate)]
    plunging = [Inputs(a, AIRSPEED, alpha_dot=r, q=0.0) for a, r in zip(alpha, rate)]
    x_pitch, _ = general.simulate(times, pitching)
    x_plunge, _ = general.simulate(times, plunging)
    np.testing.assert_allclose(x_pitch, same_as_pitch.simulate(times, pitching)[0], atol=1e-12)
    np.testing.assert_allclose(x_plunge, plain.simulate(times, plunging)[0], atol=1e-12)
    assert np.max(np.abs(x_pitch - x_plunge)) > 0.05


def _rate_history(general, dt, duration=6.0):
    """Return inputs sampled from an arbitrary α(t), q(t); α̇ from the samples, as sensed."""
    times = np.arange(0.0, duration + dt / 2, dt)
    alpha = np.radians(28.0 + 10.0 * np.sin(1.3 * times) + 4.0 * np.sin(3.7 * times + 0.4))
    q = 0.5 * np.sin(2.1 * times) + 0.2 * np.cos(5.3 * times)
    alpha_dot = np.gradient(alpha, times)
    return times, [Inputs(a, AIRSPEED, alpha_dot=ad, q=r) for a, ad, r in zip(alpha, alpha_dot, q)]


def _integrate(rhs, times, x_initial, rtol=1e-9):
    return solve_ivp(rhs, (0.0, times[-1]), [x_initial], t_eval=times, method='DOP853',
                     rtol=rtol, atol=1e-2 * rtol, max_step=times[1] - times[0]).y[0]


def test_generalized_step_is_exact_for_a_linearly_varying_target(fighter):
    """The closed-form step solves τ1·ẋ + x = y(t) exactly for y linear over each step."""
    general = GeneralizedSeparation(GeneralizedFlowState(fighter.flow, tau_q=-2.0))
    times, inputs = _rate_history(general, dt=0.02)
    dt = times[1] - times[0]
    targets = np.array([general.targets(u)[0] for u in inputs])
    tau = general.time_constants(inputs[0])[0]

    # One solve_ivp per step: the target's kink at every sample would otherwise sit inside
    # an integrator step, where the error estimate does not see it.
    reference = [0.9]
    for k in range(len(times) - 1):
        def rhs(t, x, k=k):
            weight = (t - times[k]) / dt
            return ((1.0 - weight) * targets[k] + weight * targets[k + 1] - x) / tau

        segment = solve_ivp(rhs, (times[k], times[k + 1]), [reference[-1]], method='DOP853',
                            rtol=1e-12, atol=1e-14)
        reference.append(segment.y[0, -1])

    states, _ = general.simulate(times, inputs, x_initial=[0.9])
    np.testing.assert_allclose(states[:, 0], reference, atol=1e-9)
    assert np.ptp(states[:, 0]) > 0.3


@pytest.mark.slow
def test_generalized_step_matches_solve_ivp_of_the_continuous_model(fighter):
    """Inputs linear between 2 ms samples, x0 nonlinear: the step matches the ODE to 1e-6."""
    general = GeneralizedSeparation(GeneralizedFlowState(fighter.flow, tau_q=-2.0))
    times, inputs = _rate_history(general, dt=0.002)
    dt = times[1] - times[0]

    def rhs(t, x):
        k = min(int(t / dt), len(times) - 2)
        return general.derivatives(x, inputs[k].interpolate(inputs[k + 1], (t - times[k]) / dt))

    states, _ = general.simulate(times, inputs, x_initial=[0.9])
    np.testing.assert_allclose(states[:, 0], _integrate(rhs, times, 0.9), atol=1e-6)


def test_generalized_refuses_a_non_finite_tau_q(fighter):
    with pytest.raises(AerostateError, match='tau_q'):
        GeneralizedFlowState(fighter.flow, tau_q=float('nan'))


# --- ModelCoefficients ------------------------------------------------------

def test_coefficient_map_refuses_outputs_that_depend_on_other_states(fighter):
    with pytest.raises(AerostateError, match='C_l .*C_l_vor'):
        ModelCoefficients(fighter, ('C_Z', 'C_l'))
    with pytest.raises(AerostateError, match='C_L'):
        ModelCoefficients(fighter, ('C_L',))
    with pytest.raises(AerostateError, match='depend on states other than x'):
        ModelCoefficients(fighter)


def test_coefficient_map_is_the_models_own_output(fighter):
    coefficients = ModelCoefficients(fighter, ('C_X', 'C_Z', 'C_m'))
    u = Inputs(alpha=0.5, airspeed=80.0, alpha_dot=0.2, q=0.3, elevator=-0.1)
    direct = fighter.outputs(np.array([0.37, 0.0]), u)
    assert coefficients(0.37, u) == {name: direct[name] for name in ('C_X', 'C_Z', 'C_m')}


# --- BistableSeparation ----------------------------------------------------

def test_zero_feedback_is_eq3(fighter):
    model = BistableSeparation(GeneralizedFlowState(fighter.flow), 0.0)
    eq3 = SeparationModel(fighter.flow)
    rng = np.random.default_rng(2)
    for u in random_inputs(rng, 50):
        x = np.array([rng.uniform(0.0, 1.0)])
        assert model.derivatives(x, u)[0] == pytest.approx(eq3.derivatives(x, u)[0], abs=1e-12)
        roots = model.equilibria(u)
        assert len(roots) == 1 and roots[0].stable
        assert roots[0].x == pytest.approx(eq3.targets(u)[0], abs=1e-12)
    assert model.fold_angles() == ()


def test_fold_angles_match_the_closed_form(bistable, fighter):
    x0 = fighter.flow.x0
    assert isinstance(x0, SmoothSeparation)
    expected = closed_form_folds(x0.a1, x0.alpha_star, FEEDBACK)
    folds = bistable.fold_angles()
    assert len(folds) == 2
    np.testing.assert_allclose(folds, expected, atol=1e-10)
    assert math.degrees(folds[1] - folds[0]) > 5.0


def test_weak_feedback_is_never_bistable(fighter):
    a1 = fighter.flow.x0.a1
    weak = BistableSeparation(GeneralizedFlowState(fighter.flow), 0.95 * 2.0 / a1)   # K = 0.95
    assert weak.fold_angles() == ()
    for alpha_deg in np.arange(-10.0, 90.0, 0.5):
        assert len(weak.equilibria(Inputs(math.radians(alpha_deg), AIRSPEED))) == 1


def test_three_equilibria_inside_the_band_one_outside(bistable):
    low, high = bistable.fold_angles()
    for alpha in np.linspace(low, high, 25)[1:-1]:
        u = Inputs(alpha, AIRSPEED)
        roots = bistable.equilibria(u)
        assert [r.stable for r in roots] == [True, False, True], math.degrees(alpha)
        for r in roots:
            assert bistable.derivatives([r.x], u)[0] == pytest.approx(0.0, abs=1e-12)
            # Stability from the sign of ∂F/∂x, checked by finite differences.
            h = 1e-6
            slope = (bistable.derivatives([r.x + h], u)[0]
                     - bistable.derivatives([r.x - h], u)[0]) / (2 * h)
            assert slope == pytest.approx(r.eigenvalue, rel=1e-5)
        assert roots[0].x < 0.5 < roots[2].x
    for alpha in (low - math.radians(0.2), high + math.radians(0.2),
                  math.radians(5.0), math.radians(60.0)):
        roots = bistable.equilibria(Inputs(alpha, AIRSPEED))
        assert len(roots) == 1 and roots[0].stable


def test_equilibria_are_independent_of_the_starting_branch_outside_the_band(bistable):
    u = Inputs(math.radians(50.0), AIRSPEED)
    assert bistable.steady_state(u, 'attached')[0] == bistable.steady_state(u, 'separated')[0]
    low, high = bistable.fold_angles()
    inside = Inputs(0.5 * (low + high), AIRSPEED)
    assert bistable.steady_state(inside, 'attached')[0] > 0.9
    assert bistable.steady_state(inside, 'separated')[0] < 0.1
    with pytest.raises(AerostateError, match='branch'):
        bistable.steady_state(inside, 'middle')


def sweep(model, start, end, rate, dt=0.05):
    """Quasi-static ramp α: start → end at |α̇| = rate (rad/s); returns α, x, outputs."""
    sign = 1.0 if end > start else -1.0
    times = np.arange(0.0, abs(end - start) / rate + dt / 2, dt)
    alpha = start + sign * rate * times
    inputs = [Inputs(a, AIRSPEED, alpha_dot=sign * rate) for a in alpha]
    states, outputs = model.simulate(times, inputs)
    return alpha, states[:, 0], outputs


def jump_angle(alpha, x):
    """Where x crosses ½ (between the branches)."""
    side = x > 0.5
    i = np.flatnonzero(side[1:] != side[:-1])[0]
    return alpha[i] + (0.5 - x[i]) * (alpha[i + 1] - alpha[i]) / (x[i + 1] - x[i])


@pytest.mark.slow
def test_static_hysteresis_loop_jumps_at_the_fold_angles(bistable, fighter):
    """
    Slow sweeps follow each branch to its fold; the jump delay → 0 as rate^(2/3).

    Passing a saddle-node at a slow rate μ delays the jump by Δα ∝ μ^(2/3);
    two rates give the extrapolated fold, compared with the closed form.
    """
    x0 = fighter.flow.x0
    reattach, stall = closed_form_folds(x0.a1, x0.alpha_star, FEEDBACK)
    start, end = math.radians(15.0), math.radians(45.0)
    rates = (math.radians(1.0), math.radians(0.25))
    jumps_up, jumps_down = [], []
    for rate in rates:
        alpha_up, x_up, _ = sweep(bistable, start, end, rate)
        alpha_down, x_down, _ = sweep(bistable, end, start, rate)
        jumps_up.append(jump_angle(alpha_up, x_up))
        jumps_down.append(jump_angle(alpha_down, x_down))
    delays_up = [j - stall for j in jumps_up]
    delays_down = [reattach - j for j in jumps_down]
    assert all(d > 0.0 for d in delays_up + delays_down)        # never before the fold
    for delays in (delays_up, delays_down):
        exponent = math.log(delays[0] / delays[1]) / math.log(rates[0] / rates[1])
        assert exponent == pytest.approx(2.0 / 3.0, abs=0.08)
    w = [r ** (2.0 / 3.0) for r in rates]
    for jumps, fold in ((jumps_up, stall), (jumps_down, reattach)):
        extrapolated = (jumps[1] * w[0] - jumps[0] * w[1]) / (w[0] - w[1])
        assert math.degrees(abs(extrapolated - fold)) < 0.1


@pytest.mark.slow
def test_slow_sweeps_trace_the_two_stable_branches(bistable):
    """Up and down sweeps give different x at the same α: the static loop."""
    reattach, stall = bistable.fold_angles()
    rate = math.radians(0.25)
    alpha_up, x_up, out_up = sweep(bistable, math.radians(15.0), math.radians(45.0), rate)
    alpha_down, x_down, out_down = sweep(bistable, math.radians(45.0), math.radians(15.0), rate)
    probes = np.linspace(reattach, stall, 9)[1:-1]
    for alpha in probes:
        roots = bistable.equilibria(Inputs(alpha, AIRSPEED))
        up = np.interp(alpha, alpha_up, x_up)
        down = np.interp(alpha, alpha_down[::-1], x_down[::-1])
        assert up == pytest.approx(roots[-1].x, abs=0.01)
        assert down == pytest.approx(roots[0].x, abs=0.01)
        assert up - down > 0.5
    # Through the aircraft's C_Z/C_m blending (Eq. 14) the loop shows in the coefficients.
    mid = 0.5 * (reattach + stall)
    cz_up = np.interp(mid, alpha_up, out_up['C_Z'])
    cz_down = np.interp(mid, alpha_down[::-1], out_down['C_Z'][::-1])
    assert cz_up < cz_down - 0.5                          # more (negative-Z) lift while attached
    loop_area = (trapezoid(out_up['C_Z'], alpha_up)
                 - trapezoid(out_down['C_Z'][::-1], alpha_down[::-1]))
    assert abs(loop_area) > 0.05


@pytest.mark.slow
def test_airfoil_lift_hysteresis_with_a_tabulated_separation(naca):
    """The Kirchhoff C_L (Eq. 2) of the NACA 0015 with the bistable flow state."""
    slope = -np.min(naca.flow.x0.derivative(np.radians(np.linspace(0.0, 30.0, 3001))))
    model = BistableSeparation(GeneralizedFlowState(naca.flow), 2.0 / slope,
                               ModelCoefficients(naca))
    folds = model.fold_angles()
    assert len(folds) == 2
    reattach, stall = folds
    for alpha in np.linspace(reattach, stall, 7)[1:-1]:
        roots = model.equilibria(Inputs(alpha, 30.0))
        assert [r.stable for r in roots] == [True, False, True]
    airfoil = Airfoil(naca.flow)
    times = np.arange(0.0, 40.0, 0.02)
    span = (reattach - math.radians(3.0), stall + math.radians(3.0))
    rate = (span[1] - span[0]) / times[-1]
    up = [Inputs(span[0] + rate * t, 30.0, alpha_dot=rate) for t in times]
    down = [Inputs(span[1] - rate * t, 30.0, alpha_dot=-rate) for t in times]
    x_up, out_up = model.simulate(times, up)
    lift_down = model.simulate(times, down)[1]['C_L'][::-1]
    mid = np.argmin(np.abs(np.array([u.alpha for u in up]) - 0.5 * (reattach + stall)))
    assert out_up['C_L'][mid] - lift_down[mid] > 0.1
    # The lift comes from the airfoil's own Kirchhoff map at the bistable x.
    assert out_up['C_L'][mid] == airfoil.outputs(x_up[mid], up[mid])['C_L']


def test_bistable_refuses_negative_feedback(fighter):
    with pytest.raises(AerostateError, match='feedback_angle'):
        BistableSeparation(GeneralizedFlowState(fighter.flow), -0.1)


def test_bistable_is_not_a_relaxation_model(bistable):
    """Its step is the base-class integration; it must agree with a direct solve_ivp."""
    from aerostate_ros.model.base import RelaxationModel
    assert not isinstance(bistable, RelaxationModel)
    u0 = Inputs(math.radians(33.0), AIRSPEED, alpha_dot=0.3)
    u1 = Inputs(math.radians(34.0), AIRSPEED, alpha_dot=0.3)
    stepped = bistable.step(np.array([0.95]), u0, u1, 0.05)
    reference = solve_ivp(lambda t, x: bistable.derivatives(x, u0.interpolate(u1, t / 0.05)),
                          (0.0, 0.05), [0.95], rtol=1e-11, atol=1e-13)
    assert stepped[0] == pytest.approx(reference.y[0, -1], abs=1e-8)
