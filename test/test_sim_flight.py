"""
The JSBSim flight truth simulation (aerostate_ros.sim.flight*), with real JSBSim.

Histories are simulated once per module (fixtures) and shared by the tests
that read them; the whole file takes about ten seconds.
"""

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model import COEFFICIENTS, load_model
from aerostate_ros.model.base import INPUT_NAMES, Inputs
from aerostate_ros.sim.flight import (
    FLIGHT_PRESETS,
    FlightHistory,
    get_flight_preset,
    simulate_flight,
)
from aerostate_ros.sim.flight_jsbsim import (
    ControlCommand,
    ELEVATOR,
    FlightSimulation,
    fly,
    FT,
    SLUG,
)
import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.jsbsim

DEG = math.pi / 180.0


@pytest.fixture(scope='module')
def config_path(repo_root):
    return repo_root / 'config' / 'generic_fighter.yaml'


@pytest.fixture(scope='module')
def fighter(config_path):
    return load_model(config_path)


@pytest.fixture(scope='module')
def pitch_up_90(config_path):
    return simulate_flight('pitch_up_90', config_path=config_path)


@pytest.fixture(scope='module')
def pitch_up_60(config_path):
    return simulate_flight('pitch_up_60', config_path=config_path)


@pytest.fixture(scope='module')
def aileron_doublet(config_path):
    return simulate_flight('aileron_doublet', duration=6.0, config_path=config_path)


@pytest.fixture(scope='module')
def roll_oscillation(config_path):
    return simulate_flight('roll_oscillation_35', config_path=config_path)


# --- the aircraft definition ----------------------------------------------------

def test_definition_matches_the_configuration(fighter):
    sim = FlightSimulation(fighter)
    fdm = sim.fdm
    assert fdm['metrics/Sw-sqft'] * FT ** 2 == pytest.approx(fighter.geometry.area_m2, rel=1e-6)
    assert fdm['metrics/cbarw-ft'] * FT == pytest.approx(fighter.geometry.chord_m, rel=1e-6)
    assert fdm['metrics/bw-ft'] * FT == pytest.approx(fighter.geometry.span_m, rel=1e-6)
    assert fdm['inertia/mass-slugs'] * SLUG == pytest.approx(fighter.mass.mass_kg, rel=1e-6)
    J = sim.inertia_tensor()
    np.testing.assert_allclose(J, fighter.mass.inertia, rtol=1e-6, atol=1e-6 * fighter.mass.Ixx)
    assert J[0, 2] < 0.0            # tensor element −Ixz with Ixz = ∫xz dm > 0 in the config


def test_a_mismatching_configuration_is_refused(config_path, write_yaml):
    data = yaml.safe_load(config_path.read_text())
    data['mass']['mass_kg'] *= 1.01
    with pytest.raises(AerostateError, match=r'does not match the configuration: mass\.mass_kg'):
        FlightSimulation(load_model(write_yaml(data)))
    data = yaml.safe_load(config_path.read_text())
    data['name'] = 'no_such_aircraft'
    with pytest.raises(AerostateError, match='no JSBSim aircraft definition'):
        FlightSimulation(load_model(write_yaml(data, name='other.yaml')))


def test_bad_requests_are_refused(repo_root, fighter):
    with pytest.raises(AerostateError, match='needs an aircraft'):
        FlightSimulation(load_model(repo_root / 'config' / 'naca0015.yaml'))
    with pytest.raises(AerostateError, match='rate_hz'):
        FlightSimulation(fighter, rate_hz=10.0)
    with pytest.raises(AerostateError, match="unknown flight preset 'loop'"):
        simulate_flight('loop')
    with pytest.raises(AerostateError, match='duration'):
        simulate_flight('pitch_up_60', duration=-1.0)
    with pytest.raises(AerostateError, match='seed'):
        simulate_flight('pitch_up_60', seed=-3)
    with pytest.raises(AerostateError, match='trim'):
        FlightSimulation(fighter).trim(3000.0, 89.0 * DEG)


# --- the coupling ---------------------------------------------------------------

def _jsbsim_coefficients(h: FlightHistory) -> np.ndarray:
    """Return JSBSim's applied loads made nondimensional with its q̄ and the reference geometry."""
    qS = h.qbar * h.area_m2
    lengths = np.array([h.span_m, h.chord_m, h.span_m])
    return np.column_stack([h.aero_force / qS[:, None], h.aero_moment / (qS[:, None] * lengths)])


@pytest.mark.parametrize('which', ['pitch_up_90', 'aileron_doublet'])
def test_jsbsim_coefficients_are_the_library_outputs(which, request, fighter):
    """The loads of JSBSim and the library, driven by the same α(t), V(t), …, agree to 1e-6."""
    h = request.getfixturevalue(which)
    arrays = h.model_inputs()
    samples = [Inputs(**{name: float(getattr(arrays, name)[k]) for name in INPUT_NAMES})
               for k in range(len(h))]
    states, outputs = fighter.simulate(h.t, samples)
    library = np.column_stack([outputs[name] for name in COEFFICIENTS])
    np.testing.assert_allclose(_jsbsim_coefficients(h), library, rtol=0, atol=1e-6)
    np.testing.assert_allclose(h.coefficients, library, rtol=0, atol=1e-9)
    np.testing.assert_allclose(h.flow_states, states, rtol=0, atol=1e-9)
    # C_X, C_Z, C_m or C_Y, C_l, C_n
    excited = [0, 2, 4] if which == 'pitch_up_90' else [1, 3, 5]
    assert np.ptp(library[:, excited], axis=0).min() > 0.005


def test_specific_force_is_the_aerodynamic_force_plus_thrust(pitch_up_90, roll_oscillation):
    for h in (pitch_up_90, roll_oscillation):
        qS = (h.qbar * h.area_m2)[:, None]
        expected = qS * np.column_stack([h.C_X, h.C_Y, h.C_Z])
        expected[:, 0] += h.thrust
        np.testing.assert_allclose(h.mass_kg * h.specific_force, expected, rtol=0,
                                   atol=1e-6 * np.abs(expected).max())


def test_jsbsim_moves_the_aircraft_by_the_recorded_force_and_moment(pitch_up_90, roll_oscillation,
                                                                    fighter):
    """
    Finite differences of the recorded motion obey the recorded f and ω̇.

    du/dt = f + g_b − ω×v up to Earth-rate terms (Coriolis, centripetal) and
    the difference between JSBSim's gravity and g0, both below 0.1 m/s²;
    J·ω̇ + ω×Jω = M with the configuration's inertia tensor, and ω̇ is the
    derivative of the recorded rates.
    """
    J = fighter.mass.inertia
    for h in (pitch_up_90, roll_oscillation):
        v, w = h.air_velocity, h.body_rates
        gravity = 9.80665 * np.column_stack([-np.sin(h.theta), np.sin(h.phi) * np.cos(h.theta),
                                             np.cos(h.phi) * np.cos(h.theta)])
        dv = np.gradient(v, h.t, axis=0)
        kinematic = h.specific_force + gravity - np.cross(w, v)
        np.testing.assert_allclose(dv[1:-1], kinematic[1:-1], rtol=0, atol=0.1)
        assert np.abs(h.specific_force).max() > 10.0
        # Euler's equations hold for the inertial rates ω_i = ω + Ω_earth, with
        # ω̇_i = ω̇ − ω_i×Ω_earth (Ω_earth constant in inertial space).
        w_i = w + h.earth_rate
        dw_i = h.angular_acceleration - np.cross(w_i, h.earth_rate)
        euler = dw_i @ J.T + np.cross(w_i, w_i @ J.T)
        np.testing.assert_allclose(euler, h.aero_moment, rtol=0,
                                   atol=1e-6 * np.abs(h.aero_moment).max())
        dw = np.gradient(w, h.t, axis=0)
        np.testing.assert_allclose(dw[1:-1], h.angular_acceleration[1:-1], rtol=0, atol=0.02)


def test_alpha_rates_are_the_kinematic_rates(pitch_up_90, roll_oscillation):
    """The α̇, β̇ the model used match dα/dt, dβ/dt (one-step lag in the aerodynamic part)."""
    for h in (pitch_up_90, roll_oscillation):
        for rate, angle in ((h.alpha_dot, h.alpha), (h.beta_dot, h.beta)):
            numeric = np.gradient(angle, h.t)
            np.testing.assert_allclose(rate[1:-1], numeric[1:-1], rtol=0,
                                       atol=0.01 * max(np.abs(numeric).max(), 0.1))


# --- trim and maneuvers -----------------------------------------------------------

def test_trim_holds_without_input(fighter):
    sim = FlightSimulation(fighter)
    trim = sim.trim(3000.0, 5.0 * DEG)
    assert abs(trim.elevator) < ELEVATOR.limit and 0.0 < trim.throttle < 1.0
    hold = ControlCommand(trim.elevator, throttle=trim.throttle)
    arrays = fly(sim, trim, lambda state: hold, 4 * 400 + 1)
    assert np.abs(arrays['alpha'] - trim.alpha).max() < 1e-3 * DEG
    assert np.abs(arrays['q']).max() < 1e-4
    assert np.abs(arrays['airspeed'] - trim.airspeed).max() < 0.05
    assert np.abs(arrays['x'] - arrays['x'][0]).max() < 1e-6


def test_pitch_ups_reach_their_alpha_max_and_recover(pitch_up_60, pitch_up_90, fighter):
    for h, low, high in ((pitch_up_60, 55.0, 70.0), (pitch_up_90, 80.0, 100.0)):
        alpha_max = h.alpha.max()
        assert low * DEG <= alpha_max <= high * DEG
        assert np.all(h.alpha[h.t > h.t[-1] - 3.0] < 20.0 * DEG)
        assert np.all(h.alpha > -15.0 * DEG)
        assert h.elevator.min() < -0.99 * ELEVATOR.limit             # full aft stick
        k = int(np.argmax(h.alpha))
        assert h.x[k] > fighter.flow.x0(h.alpha[k]) + 0.01           # the flow lags (Fig. 7)
        assert h.x.min() < 0.2 and h.x[-1] > 0.95


def test_stall_approach_reaches_35_deg_quasi_steadily(config_path):
    h = simulate_flight('stall_approach_35', config_path=config_path)
    assert 33.0 * DEG < h.alpha.max() < 38.0 * DEG
    near = h.alpha > 33.0 * DEG
    assert near.sum() / h.rate_hz > 3.0
    assert np.abs(h.alpha_dot[h.alpha > 15.0 * DEG]).max() < 5.0 * DEG
    assert np.ptp(h.altitude) < 500.0
    assert h.alpha[-1] < 12.0 * DEG


@pytest.mark.parametrize('name', ['elevator_doublet', 'aileron_doublet'])
def test_doublets_stay_in_attached_flow(name, config_path, aileron_doublet):
    h = (aileron_doublet if name == 'aileron_doublet'
         else simulate_flight(name, duration=6.0, config_path=config_path))
    assert np.all(np.abs(h.alpha - 5.0 * DEG) < 4.0 * DEG)
    assert h.x.min() > 0.99
    response = h.q if name == 'elevator_doublet' else h.p
    assert response.max() > 0.05 and response.min() < -0.05


def test_roll_oscillation_alternates_roll_rate_at_35_deg(roll_oscillation):
    h = roll_oscillation
    rolling = np.abs(h.aileron) > 2.0 * DEG
    assert np.all(np.abs(h.alpha[rolling] - 35.0 * DEG) < 5.0 * DEG)
    p = h.p[rolling]
    strong = p[np.abs(p) > 5.0 * DEG]
    assert np.count_nonzero(np.diff(np.sign(strong))) >= 4
    assert np.ptp(h.beta) > 5.0 * DEG and np.ptp(h.C_l_vor) > 0.01


# --- the history ----------------------------------------------------------------

def test_same_seed_same_flight_other_seed_other_flight(config_path):
    runs = [simulate_flight('pitch_up_60', duration=2.0, seed=seed, config_path=config_path)
            for seed in (7, 7, 8)]
    for name in FlightHistory.__dataclass_fields__:
        a, b = getattr(runs[0], name), getattr(runs[1], name)
        assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b, name
    assert not np.array_equal(runs[0].alpha, runs[2].alpha)


def test_history_layout_and_progress(config_path):
    fractions = []
    h = simulate_flight('elevator_doublet', duration=0.5, rate_hz=200.0,
                        config_path=config_path, progress=fractions.append)
    assert len(h) == 101
    np.testing.assert_array_equal(h.t, np.arange(101) / 200.0)
    for name, field in FlightHistory.__dataclass_fields__.items():
        value = getattr(h, name)
        if isinstance(value, np.ndarray):
            assert value.shape in ((101,), (101, 3)), name
            assert np.all(np.isfinite(value)), name
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and len(fractions) >= 50


def test_every_preset_is_described():
    for name, preset in FLIGHT_PRESETS.items():
        assert get_flight_preset(name) is preset and preset.description
        assert preset.default_duration_s > 0.0
