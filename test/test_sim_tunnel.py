"""Wind-tunnel truth rigs (aerostate_ros.sim.tunnel): kinematics, model coupling, Figs. 2, 4-6."""

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model import load_model
from aerostate_ros.model.config import read_yaml
from aerostate_ros.sim import tunnel
from aerostate_ros.sim.presets import AIRFOIL_RAMPS, FREE_PITCH_RIG
import numpy as np
import pytest

DEG = math.pi / 180.0


@pytest.fixture(scope='module')
def delta_wing(repo_root):
    return load_model(repo_root / 'config' / 'delta_wing_a15_wind.yaml')


@pytest.fixture(scope='module')
def airfoil(repo_root):
    return load_model(repo_root / 'config' / 'naca0015.yaml')


@pytest.fixture(scope='module')
def free_pitch(repo_root):
    config = read_yaml(repo_root / 'config' / 'generic_fighter.yaml')
    model = FREE_PITCH_RIG.scaled_model(config, 'generic_fighter.yaml')
    return model, tunnel.free_pitch_release(model, FREE_PITCH_RIG, 5.0)


def harmonic_fit(t, signal, omega):
    """(mean, in-phase, quadrature) of signal ≈ c0 + a·sin ωt + b·cos ωt (+ 2nd harmonic)."""
    basis = np.column_stack([np.ones_like(t), np.sin(omega * t), np.cos(omega * t),
                             np.sin(2 * omega * t), np.cos(2 * omega * t)])
    coefficients, *_ = np.linalg.lstsq(basis, signal, rcond=None)
    return coefficients[:3]


def test_lift_and_body_coefficients_round_trip(airfoil):
    alpha = np.radians([0.0, 10.0, 25.0])
    lift = np.array([0.0, 1.0, 0.8])
    body = tunnel.body_coefficients(airfoil, alpha, {'C_L': lift, 'C_m': -0.25 * lift})
    assert np.allclose(body[:, 0], 0.0)                       # chord-normal force
    assert np.allclose(body[:, 2], -lift / np.cos(alpha))
    assert np.allclose(body[:, 4], -0.25 * lift)
    assert np.all(np.isnan(body[:, [1, 3, 5]]))               # not described by the model
    assert np.allclose(tunnel.lift_coefficient(body, alpha), lift)


def test_gravity_reaction_is_one_g_upward():
    f = tunnel.gravity_reaction(np.array([[0.0, 0.0, 0.0], [0.0, math.pi / 2, 0.0],
                                          [0.3, 0.4, 0.0]]))
    g = tunnel.STANDARD_GRAVITY
    assert np.allclose(f[0], [0.0, 0.0, -g])
    assert np.allclose(f[1], [g, 0.0, 0.0], atol=1e-12)
    assert np.allclose(np.linalg.norm(f, axis=1), g)


@pytest.mark.parametrize('k', [0.015, 0.144, 0.306])
def test_small_pitch_oscillation_reproduces_eq8(delta_wing, k):
    """The rig's C_L at αs = 0.5° has the in- and out-of-phase derivatives of Eq. 8."""
    V, mean, amplitude = delta_wing.tunnel_airspeed_mps, 30.0 * DEG, 0.5 * DEG
    omega = k * V / delta_wing.reference_length_m
    duration = 2 * 2 * math.pi / omega
    h = tunnel.forced_pitch_oscillation(delta_wing, mean, amplitude, k, duration, V)
    assert h.t[0] == 0.0 and math.isclose(h.alpha[0], mean)
    assert np.allclose(h.rates[:, 1], h.alpha_dot)             # q = α̇
    assert np.allclose(np.gradient(h.alpha, h.t)[1:-1], h.alpha_dot[1:-1],
                       atol=1e-3 * amplitude * omega)          # central difference: (hω)²/6
    _, a, b = harmonic_fit(h.t, tunnel.lift_coefficient(h.coefficients, h.alpha), omega)
    in_phase, out_of_phase = delta_wing.forced_oscillation_derivatives(mean, k)
    assert a / amplitude == pytest.approx(in_phase, rel=0.02)
    assert b / (amplitude * k) == pytest.approx(out_of_phase, rel=0.02)


def test_roll_oscillation_kinematics_and_eq12(delta_wing):
    V, sigma, phi_s, k = delta_wing.tunnel_airspeed_mps, 30.0 * DEG, 10.0 * DEG, 0.061
    omega = k * V / delta_wing.span_m
    h = tunnel.forced_roll_oscillation(delta_wing, sigma, phi_s, k, 6.0, V, delta_wing.span_m)
    phi = h.euler[:, 0]
    assert np.allclose(np.linalg.norm(h.velocity, axis=1), V)
    # β = φ·sin α to first order in φ (Fig. 5); the exact rolling-sting kinematics differ by O(φ³)
    assert np.max(np.abs(h.beta - phi * math.sin(sigma))) < math.sin(sigma) * phi_s ** 3 / 6 * 1.05
    for angle, rate in ((phi, h.rates[:, 0]), (h.alpha, h.alpha_dot), (h.beta, h.beta_dot)):
        assert np.allclose(np.gradient(angle, h.t)[1:-1], rate[1:-1], atol=1e-3 * phi_s * omega)
    _, a, b = harmonic_fit(h.t, phi, omega)
    assert math.hypot(a, b) == pytest.approx(phi_s, rel=1e-9)

    # small amplitude: C_l's derivatives are those of Eq. 12
    small = 0.5 * DEG
    h = tunnel.forced_roll_oscillation(delta_wing, sigma, small, k, 2 * 2 * math.pi / omega, V,
                                       delta_wing.span_m)
    _, a, b = harmonic_fit(h.t, h.coefficient('C_l'), omega)
    in_phase, out_of_phase = delta_wing.roll_forced_oscillation_derivatives(sigma, k)
    assert a / small == pytest.approx(in_phase, rel=0.02)
    assert b / (small * k) == pytest.approx(out_of_phase, rel=0.02)


def test_airfoil_ramps_run_at_four_rates(airfoil):
    V, c = airfoil.tunnel_airspeed_mps, airfoil.reference_length_m
    h = tunnel.airfoil_ramps(airfoil, AIRFOIL_RAMPS, None, V)
    reduced = h.alpha_dot * c / V
    # plateaus of the up-ramps, in the order flown
    up = (reduced > 0.5 * min(AIRFOIL_RAMPS.reduced_rates)).astype(int)
    starts = np.flatnonzero(np.diff(up) == 1) + 1
    ends = np.flatnonzero(np.diff(up) == -1) + 1
    plateaus = [np.max(reduced[a:b]) for a, b in zip(starts, ends)]
    assert plateaus == pytest.approx(list(AIRFOIL_RAMPS.reduced_rates), rel=1e-9)
    assert np.degrees(h.alpha.max()) == pytest.approx(30.0, abs=1e-9)
    assert np.degrees(h.alpha[-1]) == pytest.approx(0.0, abs=1e-9)
    # α̇ is continuous (rounded corners) and integrates to α
    dt = h.t[1] - h.t[0]
    steepest = np.max(h.alpha_dot) * dt / AIRFOIL_RAMPS.corner_s
    assert np.max(np.abs(np.diff(h.alpha_dot))) <= (1 + 1e-9) * steepest
    integral = np.concatenate(([0.0], np.cumsum(np.diff(h.t) * 0.5 * (h.alpha_dot[1:]
                                                                      + h.alpha_dot[:-1]))))
    assert np.allclose(h.alpha, h.alpha[0] + integral, atol=1e-4)   # trapezoid error at corners
    # the flow separates on the way up and reattaches on the way down, at every rate
    assert h.state('x').min() < 0.01 and h.state('x')[-1] > 0.99


def test_free_pitch_release_obeys_the_rig_equation(free_pitch):
    model, h = free_pitch
    rig = FREE_PITCH_RIG
    held = h.t < rig.release_s
    assert np.allclose(h.alpha[held], rig.hold_alpha) and np.allclose(h.rates[held], 0.0)
    # α̇ = q and I_yy·q̇ = q̄·S·c̄·C_m, checked by differentiating the solution numerically
    free = slice(int(np.argmax(~held)) + 2, -1)
    q = h.rates[:, 1]
    assert np.allclose(np.gradient(h.alpha, h.t)[free], q[free], atol=1e-3 * np.ptp(q))
    moment = (h.dynamic_pressure * model.geometry.area_m2 * model.geometry.chord_m
              * h.coefficient('C_m') / rig.pitch_inertia)
    assert np.allclose(np.gradient(q, h.t)[free], moment[free], atol=2e-3 * np.ptp(moment))
    # ẋ recorded is the model's Eq. 3 rate
    assert np.allclose(np.gradient(h.state('x'), h.t)[free], h.flow_state_rate[free, 0],
                       atol=2e-3 * np.ptp(h.flow_state_rate[:, 0]))


def test_free_pitch_release_overshoots_to_high_alpha_and_trims(free_pitch):
    """Fig. 6: α overshoots the trim, and C_Z at α_max exceeds its static value (flow lag)."""
    model, h = free_pitch
    peak = int(np.argmax(h.alpha))
    alpha_max = h.alpha[peak]
    assert alpha_max > FREE_PITCH_RIG.trim_alpha + 10.0 * DEG
    assert abs(h.alpha[-1] - FREE_PITCH_RIG.trim_alpha) < 0.1 * DEG
    static = model.static_outputs(alpha_max)
    assert abs(h.coefficient('C_Z')[peak]) > abs(static['C_Z']) + 0.3
    assert h.state('x')[peak] > model.flow.x0(alpha_max) + 0.05
    assert np.allclose(h.controls[:, 0], FREE_PITCH_RIG.trim_elevator(model))


def test_free_pitch_rig_needs_an_aircraft(repo_root):
    with pytest.raises(AerostateError, match='aircraft model'):
        FREE_PITCH_RIG.scaled_model(read_yaml(repo_root / 'config' / 'naca0015.yaml'), 'naca')


def test_smoothed_piecewise_linear_is_exact_away_from_corners():
    t = np.linspace(-1.0, 4.0, 2001)
    y, rate, accel = tunnel.smoothed_piecewise_linear([0.0, 1.0, 3.0], [0.0, 2.0, 2.0], 0.2, t)
    away = (np.abs(t - 0.0) > 0.11) & (np.abs(t - 1.0) > 0.11) & (np.abs(t - 3.0) > 0.11)
    assert np.allclose(y[away], np.interp(t[away], [0.0, 1.0, 3.0], [0.0, 2.0, 2.0]))
    assert np.allclose(rate[(t > 0.2) & (t < 0.8)], 2.0)
    assert np.allclose(accel[(t > -0.09) & (t < 0.09)], 2.0 / 0.2)
    assert np.allclose(np.gradient(y, t)[1:-1], rate[1:-1], atol=0.02)
