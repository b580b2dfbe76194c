"""
The model instances: airfoil (Eqs. 2–3), delta wing (Eqs. 5–6, 9–11), aircraft (Eqs. 13–14).

Steady states, ramp overshoot/undershoot (Fig. 1), output partials against
finite differences, and the equivalence of the delta wing's x_l, x_r roll
model with the C_l^vor state of Eq. 10.
"""

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model import Aircraft, Inputs, load_model
from aerostate_ros.model.aircraft import blend, COEFFICIENTS, Geometry, MassProperties
from aerostate_ros.model.airfoil import kirchhoff_center_of_pressure, kirchhoff_lift
from aerostate_ros.model.config import AIRCRAFT_DERIVATIVES, AIRCRAFT_TABLES, read_yaml
from aerostate_ros.model.flow_state import FlowStateDynamics, Table1D, TabulatedSeparation
from aerostate_ros.model.motions import alpha_rate, pitch_ramp
import numpy as np
import pytest

DEG = math.pi / 180.0
CONFIGS = ('naca0015', 'delta_wing_a15_water', 'delta_wing_a15_wind', 'generic_fighter')
AIRSPEED = {'naca0015': 14.0, 'delta_wing_a15_water': 0.1, 'delta_wing_a15_wind': 30.0,
            'generic_fighter': 100.0}


def config(repo_root, name):
    return load_model(repo_root / 'config' / f'{name}.yaml')


# --- steady state -----------------------------------------------------------

@pytest.mark.parametrize('name', CONFIGS)
def test_constant_alpha_settles_to_x0_and_static_coefficients(repo_root, name):
    """Held α for 25 τ1 from the opposite flow state: x → x0(α), C → C^st(α) to 1e-6."""
    model = config(repo_root, name)
    airspeed = AIRSPEED[name]
    tau = model.flow.tau1_s(airspeed)
    times = np.arange(0.0, 25.0 * tau, 0.2 * tau)
    low, high = model.alpha_range
    for alpha in np.linspace(max(low, -5 * DEG), min(high, 60 * DEG), 9):
        u = Inputs(alpha=float(alpha), airspeed=airspeed)
        x0 = model.flow.x0(float(alpha))
        start = model.steady_state(u)
        start[[i for i, s in enumerate(model.state_names) if s.startswith('x')]] = 1.0 - x0
        states, outputs = model.simulate(times, [u] * len(times), x_initial=start)
        final = states[-1]
        np.testing.assert_allclose(model.steady_state(u), final, atol=1e-6)
        for i, state in enumerate(model.state_names):
            assert final[i] == pytest.approx(x0 if state.startswith('x') else 0.0, abs=1e-6)
        static = model.static_outputs(float(alpha))
        for coefficient, value in static.items():
            assert outputs[coefficient][-1] == pytest.approx(value, abs=1e-6)
        for coefficient in set(model.output_names) - set(static):
            # Lateral coefficients at β = 0, no rates.
            assert outputs[coefficient][-1] == pytest.approx(0.0, abs=1e-6)


def test_roll_model_settles_to_shifted_breakdown_positions_in_sideslip(repo_root):
    """Held α, β: x_l,r → x0 ± K_β·β and C_l → D·(x_l − x_r) + C_lβ·β (Eqs. 9, 11)."""
    model = config(repo_root, 'delta_wing_a15_water')
    airspeed = 0.1
    tau = model.flow.tau1_s(airspeed)
    times = np.arange(0.0, 25.0 * tau, 0.2 * tau)
    alpha, beta = 34 * DEG, 5 * DEG
    u = Inputs(alpha=alpha, airspeed=airspeed, beta=beta)
    states, outputs = model.simulate(times, [u] * len(times), x_initial=[0.5, 0.5])
    x0, shift = model.flow.x0(alpha), model.K_beta * beta
    np.testing.assert_allclose(states[-1], [x0 + shift, x0 - shift], atol=1e-6)
    expected = model.dCl_vor_dx(alpha) * 2 * shift + model.C_l_beta(alpha) * beta
    assert outputs['C_l'][-1] == pytest.approx(expected, abs=1e-6)


# --- ramps (Fig. 1, Fig. 2) --------------------------------------------------

def ramp_response(model, start_deg, end_deg, reduced_rate, airspeed):
    """(α, C_L − C_L^st(α), C_L) over the ramp itself, sampled at c/V / 50."""
    length = model.flow.length_m
    interval = length / airspeed / 50.0
    times, inputs = pitch_ramp(start_deg * DEG, end_deg * DEG,
                               alpha_rate(reduced_rate, airspeed, length), airspeed, interval)
    _, outputs = model.simulate(times, inputs)
    alpha = np.array([u.alpha for u in inputs])
    lift = outputs['C_L']
    return alpha, lift - model.static_outputs(alpha)['C_L'], lift


def test_airfoil_ramps_overshoot_up_and_undershoot_down_growing_with_rate(repo_root):
    """NACA 0015 ramps 0 ↔ 30° at α̇c/V = 0.005 … 0.04 (the rates of Fig. 2's kind)."""
    model = config(repo_root, 'naca0015')
    static_max = model.static_outputs(np.radians(np.linspace(0, 30, 301)))['C_L'].max()
    rates = [0.005, 0.01, 0.02, 0.04]
    overshoot, peak, undershoot = [], [], []
    for rate in rates:
        alpha, excess, lift = ramp_response(model, 0.0, 30.0, rate, 14.0)
        separating = alpha > 8 * DEG
        assert excess[separating].min() > 0.0          # above the static curve all along
        overshoot.append(excess.max())
        peak.append(lift.max())
        alpha, excess, _ = ramp_response(model, 30.0, 0.0, -rate, 14.0)
        reattaching = (alpha > 8 * DEG) & (alpha < 29 * DEG)
        assert excess[reattaching].max() < 0.0         # below the static curve all along
        undershoot.append(excess.min())
    assert np.all(np.diff(overshoot) > 0) and overshoot[0] > 0.01, overshoot
    assert np.all(np.diff(peak) > 0) and peak[0] > static_max, (peak, static_max)
    assert np.all(np.diff(undershoot) < 0) and undershoot[0] < -0.01, undershoot


def test_delta_wing_ramps_overshoot_up_and_undershoot_down_growing_with_rate(repo_root):
    """A = 1.5 wing in the water tunnel, ramps 0 ↔ 60° at the paper's kind of rates (Fig. 3)."""
    model = config(repo_root, 'delta_wing_a15_water')
    up, down = [], []
    for rate in [0.05, 0.1, 0.3]:
        alpha, excess, _ = ramp_response(model, 0.0, 60.0, rate, 0.1)
        assert excess[(alpha > 20 * DEG)].min() > 0.0
        up.append(excess.max())
        alpha, excess, _ = ramp_response(model, 60.0, 0.0, -rate, 0.1)
        assert excess[(alpha > 20 * DEG) & (alpha < 59 * DEG)].max() < 0.0
        down.append(excess.min())
    assert np.all(np.diff(up) > 0) and up[0] > 0.01, up
    assert np.all(np.diff(down) < 0) and down[0] < -0.01, down


# --- airfoil (Eq. 2) ---------------------------------------------------------

def test_kirchhoff_limits():
    """
    Kirchhoff limits of lift and centre of pressure at x = 1 and x = 0.

    x = 1: thin-airfoil 2π·sin α, centre of pressure at c/4; x = 0: (π/2)·sin α at 5c/16.
    """
    assert kirchhoff_lift(0.2, 1.0) == pytest.approx(2 * math.pi * math.sin(0.2))
    assert kirchhoff_lift(0.2, 0.0) == pytest.approx(0.5 * math.pi * math.sin(0.2))
    assert kirchhoff_center_of_pressure(1.0) == pytest.approx(0.25)
    assert kirchhoff_center_of_pressure(0.0) == pytest.approx(5.0 / 16.0)


def test_airfoil_static_lift_reproduces_the_polar_it_was_inverted_from(repo_root):
    path = repo_root / 'config' / 'naca0015.yaml'
    polar = read_yaml(path)['flow_state']['x0']
    model = load_model(path)
    alpha = np.radians(polar['alpha_deg'])
    lift = model.static_outputs(alpha)['C_L']
    # Where the inversion is not clipped (0 < x0 < 1), the static C_L is the polar.
    x0 = model.flow.x0(alpha)
    inside = (x0 > 0.0) & (x0 < 1.0)
    np.testing.assert_allclose(lift[inside], np.asarray(polar['C_L'])[inside], rtol=1e-9)
    assert inside.sum() >= 10
    # C_m is the aerospace nose-up moment about the leading edge: negative with lift.
    assert np.all(model.static_outputs(alpha[1:])['C_m'] < 0.0)


def test_airfoil_refuses_linearization_where_x0_vanishes():
    flow = FlowStateDynamics(TabulatedSeparation(np.radians([0, 10, 20, 30]),
                                                 [1.0, 0.6, 0.0, 0.0]),
                             tau1=0.5, tau2=4.5, length_m=0.5)
    from aerostate_ros.model import Airfoil
    model = Airfoil(flow)
    with pytest.raises(AerostateError, match=r'x0 = 0 at alpha = 25.0 deg.*unbounded'):
        model.forced_oscillation_derivatives(25 * DEG, 0.1)
    with pytest.raises(AerostateError, match='not C_m'):
        model.forced_oscillation_derivatives(10 * DEG, 0.1, output='C_m')


# --- delta wing (Eqs. 5–7) ---------------------------------------------------

def test_polhamus_partials_and_breakdown_gain_match_finite_differences(repo_root):
    model = config(repo_root, 'delta_wing_a15_wind')
    h = 1e-7
    for alpha in np.radians([5, 20, 30, 45, 70]):
        for x in (0.0, 0.3, 1.0):
            d_alpha, d_x = model.lift_partials(alpha, x)

            def lift(a, xx):
                return model.outputs([xx, xx], Inputs(alpha=a, airspeed=30.0))['C_L']

            assert d_alpha == pytest.approx((lift(alpha + h, x) - lift(alpha - h, x)) / (2 * h),
                                            rel=1e-6, abs=1e-8)
            assert d_x == pytest.approx((lift(alpha, x + h) - lift(alpha, x - h)) / (2 * h),
                                        rel=1e-6, abs=1e-8)
        # K(α) = −(τ1 + τ2)·∂C_L/∂x·x0' (Eq. 7), x0' by differences.
        slope = (model.flow.x0(alpha + h) - model.flow.x0(alpha - h)) / (2 * h)
        expected = -(model.flow.tau1 + model.flow.tau2) * model.lift_partials(
            alpha, model.flow.x0(alpha))[1] * slope
        assert model.breakdown_gain(alpha) == pytest.approx(expected, rel=1e-5, abs=1e-8)
    # k_p = πA/2 and k_v = π by default (Eq. 5).
    assert model.k_p == pytest.approx(math.pi * 1.5 / 2) and model.k_v == pytest.approx(math.pi)


def test_attached_rate_terms_use_chord_over_airspeed(repo_root):
    """C_L = C_L^nl + C_Lq·qc/V + C_Lα̇·α̇c/V (Eq. 6), at the water tunnel's 0.1 m/s."""
    model = config(repo_root, 'delta_wing_a15_water')
    u = Inputs(alpha=0.5, airspeed=0.1, alpha_dot=0.01, q=0.02)
    x = [0.4, 0.4]
    still = model.outputs(x, Inputs(alpha=0.5, airspeed=0.1))['C_L']
    expected = still + (model.C_Lq * 0.02 + model.C_Lalpha_dot * 0.01) * 0.30 / 0.1
    assert model.outputs(x, u)['C_L'] == pytest.approx(expected, rel=1e-12)


# --- roll (Eqs. 9–11) --------------------------------------------------------

def test_roll_vortex_moment_obeys_eq10(repo_root):
    """
    At constant α the vortex roll moment relaxes as the delta wing's flow states do.

    τ1·d(C_l^vor)/dt + C_l^vor = 2·D·K_β·(β − τ3·β̇) with C_l^vor = D·(x_l − x_r).
    """
    model = config(repo_root, 'delta_wing_a15_wind')
    rng = np.random.default_rng(5)
    airspeed = 30.0
    tau1 = model.flow.tau1_s(airspeed)
    tau3 = model.tau3 * model.chord_m / airspeed
    for _ in range(20):
        alpha = rng.uniform(24, 46) * DEG
        beta, beta_dot = rng.uniform(-0.05, 0.05), rng.uniform(-0.2, 0.2)
        x = model.flow.x0(alpha) + rng.uniform(-0.05, 0.05, 2)
        u = Inputs(alpha=alpha, airspeed=airspeed, beta=beta, beta_dot=beta_dot)
        D = model.dCl_vor_dx(alpha)
        x_dot = model.derivatives(x, u)
        vortex, vortex_dot = D * (x[0] - x[1]), D * (x_dot[0] - x_dot[1])
        rhs = 2 * D * model.K_beta * (beta - tau3 * beta_dot)
        assert tau1 * vortex_dot + vortex == pytest.approx(rhs, rel=1e-10, abs=1e-14)


def aircraft_with_roll_block_of(wing):
    """Return an Aircraft whose Eq. 10–11 roll block is the wing's: D, K_β, τ1, τ3, C_lβ, C_lp."""
    zero = Table1D(wing.dCl_vor_dx.alpha, np.zeros_like(wing.dCl_vor_dx.alpha))
    tables = {name: zero for name in AIRCRAFT_TABLES}
    tables['dCl_vor_dx'] = wing.dCl_vor_dx
    tables['C_l_beta'] = wing.C_l_beta
    derivatives = dict.fromkeys(AIRCRAFT_DERIVATIVES, 0.0)
    derivatives['C_lp'] = wing.C_lp
    derivatives['C_lbeta_dot'] = wing.C_lbeta_dot
    return Aircraft(wing.flow, Geometry(area_m2=1.0, chord_m=wing.chord_m, span_m=wing.span_m),
                    MassProperties(1.0, 1.0, 1.0, 1.0), tables, derivatives, blend_a=0.0,
                    K_beta=wing.K_beta, tau3=wing.tau3)


def test_roll_model_equals_the_aircraft_vortex_state(repo_root):
    """x_l, x_r (Eq. 9) and the single C_l^vor state (Eq. 10) give the same C_l for any β(t)."""
    wing = config(repo_root, 'delta_wing_a15_wind')
    aircraft = aircraft_with_roll_block_of(wing)
    airspeed, alpha = 30.0, 36 * DEG
    tau = wing.flow.tau1_s(airspeed)
    times = np.arange(0.0, 30 * tau, tau / 20)
    rng = np.random.default_rng(7)
    freq = rng.uniform(0.02, 0.3, 3) / tau
    phase = rng.uniform(0, 2 * np.pi, 3)
    phi = sum(0.03 * np.sin(f * times + p) for f, p in zip(freq, phase))
    phi_dot = sum(0.03 * f * np.cos(f * times + p) for f, p in zip(freq, phase))
    s = math.sin(alpha)
    inputs = [Inputs(alpha=alpha, airspeed=airspeed, beta=b * s, beta_dot=bd * s, p=bd)
              for b, bd in zip(phi, phi_dot)]
    wing_states, wing_out = wing.simulate(times, inputs)
    aircraft_states, aircraft_out = aircraft.simulate(times, inputs)
    vortex = wing.dCl_vor_dx(alpha) * (wing_states[:, 0] - wing_states[:, 1])
    assert np.ptp(vortex) > 1e-3                      # the motion really excites the vortices
    np.testing.assert_allclose(vortex, aircraft_states[:, 1], atol=1e-12)
    np.testing.assert_allclose(wing_out['C_l'], aircraft_out['C_l'], atol=1e-12)


# --- aircraft (Eqs. 13–14) ---------------------------------------------------

def test_aircraft_output_jacobian_matches_finite_differences(repo_root):
    model = config(repo_root, 'generic_fighter')
    rng = np.random.default_rng(11)
    h = 1e-7
    for _ in range(10):
        u = Inputs(alpha=rng.uniform(-5, 80) * DEG, airspeed=rng.uniform(40, 200),
                   alpha_dot=rng.uniform(-0.5, 0.5), beta=rng.uniform(-0.1, 0.1),
                   beta_dot=rng.uniform(-0.3, 0.3), p=rng.uniform(-1, 1), q=rng.uniform(-1, 1),
                   r=rng.uniform(-1, 1), elevator=rng.uniform(-0.3, 0.3),
                   aileron=rng.uniform(-0.3, 0.3), rudder=rng.uniform(-0.3, 0.3))
        x = np.array([rng.uniform(0.05, 0.95), rng.uniform(-0.02, 0.02)])
        jacobian = model.output_jacobian(x, u)
        assert jacobian.shape == (len(COEFFICIENTS), 2)
        for j in range(2):
            e = np.eye(2)[j] * h
            plus, minus = model.outputs(x + e, u), model.outputs(x - e, u)
            fd = [(plus[c] - minus[c]) / (2 * h) for c in COEFFICIENTS]
            np.testing.assert_allclose(jacobian[:, j], fd, rtol=1e-6, atol=1e-7)


def test_aircraft_envelopes_and_blend(repo_root):
    """g(0) = 0, g(1) = 1: x = 1 gives the C_Z1, C_m1 envelopes, x = 0 the C_Z2, C_m2 (Eq. 14)."""
    model = config(repo_root, 'generic_fighter')
    assert blend(0.0, 0.3) == 0.0 and blend(1.0, 0.3) == 1.0
    for alpha in np.radians([0, 25, 50]):
        u = Inputs(alpha=alpha, airspeed=100.0)
        attached, separated = model.outputs([1.0, 0.0], u), model.outputs([0.0, 0.0], u)
        assert attached['C_Z'] == pytest.approx(model.tables['C_Z1'](alpha))
        assert separated['C_Z'] == pytest.approx(model.tables['C_Z2'](alpha))
        assert attached['C_m'] == pytest.approx(model.tables['C_m1'](alpha))
        assert separated['C_m'] == pytest.approx(model.tables['C_m2'](alpha))
    with pytest.raises(AerostateError, match='C_Z or C_m, not C_X'):
        model.forced_oscillation_derivatives(0.5, 0.1, output='C_X')


def test_alpha_ranges_are_the_tables(repo_root):
    expected = {'naca0015': (0, 30), 'delta_wing_a15_water': (0, 90),
                'delta_wing_a15_wind': (0, 90), 'generic_fighter': (-10, 90)}
    for name, (low, high) in expected.items():
        model_low, model_high = config(repo_root, name).alpha_range
        assert model_low == pytest.approx(low * DEG) and model_high == pytest.approx(high * DEG)
