"""The model-error test bed: a JSBSim truth that differs from the configuration in the bag."""

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.base import Inputs
from aerostate_ros.model.config import build_model, load_model
from aerostate_ros.model.flow_state import SmoothSeparation
from aerostate_ros.sim.model_error import (
    Buffet,
    ENVELOPES,
    ModelError,
    RichardsSeparation,
    SinusoidError,
    truth_model,
)
from aerostate_ros.sim.presets import PRESETS, synthesize
import numpy as np
import pytest
import yaml

DEG = math.pi / 180.0
SEED = 4711          # not a bundled bag's seed


@pytest.fixture(scope='module')
def fighter(repo_root):
    return load_model(repo_root / 'config' / 'generic_fighter.yaml')


def test_spec_parses_fractions_percentages_and_factors():
    error = ModelError.parse('envelopes=10%,tau1=+30%,tau2=-30%,reattach=2,x0_skew=3,'
                             'buffet=0.05,seed=9')
    assert error.envelopes == pytest.approx(0.1)
    assert (error.tau1, error.tau2) == (pytest.approx(1.3), pytest.approx(0.7))
    assert (error.reattach, error.x0_skew, error.buffet, error.seed) == (2.0, 3.0, 0.05, 9)
    assert ModelError.parse(error.to_spec()) == error
    assert ModelError().to_spec() == 'none'


@pytest.mark.parametrize('spec, message', [
    ('', 'empty'),
    ('envelopes', 'not key=value'),
    ('wobble=1', 'not key=value'),
    ('envelopes=abc', 'not a number'),
    ('envelopes=1.5', 'below 1'),
    ('tau1=0', 'positive'),
    ('tau1=1.1,tau1=1.2', 'given twice'),
    ('buffet=-0.1', '>= 0'),
])
def test_bad_specs_are_refused_with_one_line(spec, message):
    with pytest.raises(AerostateError, match=message):
        ModelError.parse(spec)


def test_envelope_error_peaks_at_the_stated_level_and_is_no_hat_function(fighter):
    """The peak |ε| over the tables' range is exactly ε; no 10° hat basis reproduces it."""
    low, high = fighter.alpha_range
    alpha = np.linspace(low, high, 4001)
    for seed in (1, 2):
        shape = SinusoidError(0.2, (low, high), np.random.default_rng(seed))
        values = shape(alpha)
        assert np.max(np.abs(values)) == pytest.approx(0.2, rel=1e-3)
        nodes = np.arange(low, high + 1e-9, 10.0 * DEG)
        best_hat = np.interp(alpha, nodes, shape(nodes))   # interpolation at the nodes
        assert np.max(np.abs(values - best_hat)) > 0.002
        step = 1e-6
        assert shape.derivative(0.3) == pytest.approx(
            (shape(0.3 + step) - shape(0.3 - step)) / (2 * step), rel=1e-5)


def test_truth_envelopes_time_constants_and_x0(fighter):
    error = ModelError.parse('envelopes=0.1,tau1=1.3,tau2=0.7,reattach=2,x0_skew=3,seed=5')
    truth = truth_model(fighter, error, 400.0)
    aircraft = truth.aircraft
    alpha = np.radians(np.linspace(-10.0, 90.0, 501))
    for name in ENVELOPES:
        nominal = fighter.tables[name](alpha)
        finite = np.abs(nominal) > 1e-3
        ratio = aircraft.tables[name](alpha[finite]) / nominal[finite]
        assert np.max(np.abs(ratio - 1.0)) <= 0.1 + 1e-9
        assert np.max(np.abs(ratio - 1.0)) > 0.05
    assert aircraft.tables['C_X0'] is fighter.tables['C_X0']
    assert aircraft.flow.tau1 == pytest.approx(1.3 * fighter.flow.tau1)
    assert aircraft.flow.tau2 == pytest.approx(0.7 * fighter.flow.tau2)
    assert aircraft.flow.x0(fighter.flow.x0.alpha_star) == pytest.approx(0.5)
    shapes = aircraft.flow.x0(alpha) - fighter.flow.x0(alpha)
    assert np.max(np.abs(shapes)) > 0.05
    described = truth.description
    assert described['flow_state']['tau1_reattachment'] == pytest.approx(
        2.0 * described['flow_state']['tau1_separation'])
    assert set(described['envelopes']['tables']) == set(ENVELOPES)


def test_richards_with_nu_one_is_the_tanh_form():
    smooth = SmoothSeparation(7.0, 30.0 * DEG)
    richards = RichardsSeparation(7.0, 30.0 * DEG, 1.0)
    alpha = np.radians(np.linspace(0.0, 60.0, 61))
    assert np.allclose(richards(alpha), smooth(alpha), atol=1e-12)
    assert np.allclose(richards.derivative(alpha), smooth.derivative(alpha), atol=1e-10)


def test_reattachment_is_slower_than_separation(fighter):
    """From x = 0.5 at a held α, x moves halfway to x0 in ln 2·τ, twice that when rising."""
    aircraft = truth_model(fighter, ModelError(reattach=2.0, seed=1), 400.0).aircraft
    tau = aircraft.flow.tau1_s(100.0)
    times = {}
    for alpha_deg in (10.0, 50.0):
        u = Inputs(alpha=alpha_deg * DEG, airspeed=100.0)
        target = aircraft.flow.x0(u.alpha)
        x, t, dt = np.array([0.5, 0.0]), 0.0, 1e-3
        while abs(x[0] - 0.5) < 0.5 * abs(target - 0.5):
            x = aircraft.step(x, u, u, dt)
            t += dt
        times[alpha_deg] = t
    assert times[50.0] == pytest.approx(math.log(2.0) * tau, abs=2e-3)
    assert times[10.0] == pytest.approx(2.0 * math.log(2.0) * tau, abs=2e-3)


def test_buffet_is_band_limited_unit_noise_scaled_by_separation():
    buffet = Buffet((0.05, 0.01, 0.005), 400.0, seed=3)
    samples = np.array([[buffet(k, 0.0)[c] for c in ('C_Z', 'C_m', 'C_l')]
                        for k in range(40000)])
    assert np.std(samples, axis=0) == pytest.approx([0.05, 0.01, 0.005], rel=0.1)
    spectrum = np.abs(np.fft.rfft(samples[:, 0])) ** 2
    frequency = np.fft.rfftfreq(len(samples), 1.0 / 400.0)
    in_band = spectrum[(frequency > 2.0) & (frequency < 10.0)].sum()
    assert in_band > 0.7 * spectrum.sum()
    assert buffet(5, 1.0) == {'C_Z': 0.0, 'C_m': 0.0, 'C_l': 0.0}
    assert buffet(5, 0.5)['C_Z'] == pytest.approx(0.5 * buffet(5, 0.0)['C_Z'])


def test_model_error_presets_exist_for_the_issue_cases():
    for name in ('pitch_up_60_env10', 'pitch_up_90_env10', 'pitch_up_60_env20',
                 'pitch_up_60_tau_reattach', 'pitch_up_60_buffet', 'pitch_up_60_x0_skew',
                 'stall_sweep', 'stall_sweep_env20'):
        assert name in PRESETS
    assert PRESETS['pitch_up_60'].model_error is None
    assert PRESETS['pitch_up_60_env20'].model_error.envelopes == pytest.approx(0.2)


@pytest.fixture(scope='module')
def env_synthesis():
    return synthesize('pitch_up_60_env20', seed=SEED, duration=6.0)


@pytest.mark.slow
def test_bag_metadata_names_the_nominal_configuration_and_what_differs(
        env_synthesis, fighter):
    metadata = env_synthesis.metadata
    nominal = build_model(yaml.safe_load(metadata['config_yaml']))
    assert nominal.flow.tau1 == fighter.flow.tau1       # the estimator gets the configuration
    assert metadata['model_error'] == f'envelopes=0.2,seed={SEED}'
    described = yaml.safe_load(metadata['model_error_truth'])
    tables = described['truth_tables']
    alpha = np.radians(tables['alpha_deg'])
    truth = truth_model(nominal, ModelError.parse(metadata['model_error']), 400.0).aircraft
    for name in ENVELOPES:
        assert np.allclose(tables[name], truth.tables[name](alpha), atol=2e-6)
        assert not np.allclose(tables[name], nominal.tables[name](alpha), atol=1e-3)


def test_truth_coefficients_are_the_truth_models_not_the_configurations(
        env_synthesis, fighter):
    history = env_synthesis.truth
    error = ModelError.parse(env_synthesis.metadata['model_error'])
    truth = truth_model(fighter, error, 400.0).aircraft
    k = np.arange(0, len(history.t), 20)
    u = Inputs(alpha=history.alpha[k], airspeed=history.airspeed[k],
               alpha_dot=history.alpha_dot[k], beta=history.beta[k],
               beta_dot=history.beta_dot[k], p=history.rates[k, 0], q=history.rates[k, 1],
               r=history.rates[k, 2], elevator=history.controls[k, 0],
               aileron=history.controls[k, 1], rudder=history.controls[k, 2])
    states = history.flow_state[k].T
    recorded = history.coefficient('C_Z')[k]
    assert np.allclose(recorded, truth.outputs(states, u)['C_Z'], atol=1e-9)
    assert np.max(np.abs(recorded - fighter.outputs(states, u)['C_Z'])) > 0.02


@pytest.mark.slow
def test_regeneration_from_metadata_is_identical(env_synthesis):
    metadata = env_synthesis.metadata
    again = synthesize(metadata['preset'], seed=int(metadata['seed']),
                       duration=float(metadata['duration_s']), model_error=metadata['model_error'])
    assert again.metadata == metadata
    assert np.array_equal(again.truth.coefficients, env_synthesis.truth.coefficients)


@pytest.mark.slow
def test_buffet_flight_loads_grow_with_separation_and_leave_x_alone(fighter):
    synthesis = synthesize('pitch_up_60_buffet', seed=SEED, duration=8.0)
    history = synthesis.truth
    truth = truth_model(fighter, ModelError.parse(synthesis.metadata['model_error']),
                        400.0).aircraft
    u = Inputs(alpha=history.alpha, airspeed=history.airspeed, alpha_dot=history.alpha_dot,
               beta=history.beta, beta_dot=history.beta_dot, p=history.rates[:, 0],
               q=history.rates[:, 1], r=history.rates[:, 2], elevator=history.controls[:, 0],
               aileron=history.controls[:, 1], rudder=history.controls[:, 2])
    x = history.state('x')
    load = history.coefficient('C_Z') - truth.outputs(history.flow_state.T, u)['C_Z']
    attached, separated = x > 0.98, x < 0.3
    assert np.std(load[attached]) < 0.002
    relative = load[separated] / (1.0 - x[separated])
    assert np.std(relative) == pytest.approx(0.05, rel=0.35)
    # x is Eq. 3 of the recorded α: the buffet is a load, not a flow-state change
    replayed = np.empty_like(x)
    state = history.flow_state[0]
    replayed[0] = state[0]
    for k in range(1, len(x)):
        u0 = Inputs(alpha=history.alpha[k - 1], airspeed=history.airspeed[k - 1],
                    alpha_dot=history.alpha_dot[k - 1])
        u1 = Inputs(alpha=history.alpha[k], airspeed=history.airspeed[k],
                    alpha_dot=history.alpha_dot[k])
        state = truth.step(state, u0, u1, history.t[k] - history.t[k - 1])
        replayed[k] = state[0]
    assert np.max(np.abs(replayed - x)) < 1e-9


def test_tunnel_presets_refuse_a_model_error():
    with pytest.raises(AerostateError, match='wind-tunnel preset'):
        synthesize('tunnel_free_pitch', seed=1, duration=1.0, model_error='envelopes=0.1')


@pytest.mark.slow
def test_cli_refuses_a_bad_spec(run_aerostate, tmp_path):
    out = tmp_path / 'bad.mcap'
    result = run_aerostate('synth', 'pitch_up_60', '--out', str(out), '--model-error',
                           'envelopes=2')
    assert result.returncode == 2
    assert result.stderr.strip().count('\n') == 0 and 'envelopes' in result.stderr
    assert not out.exists()
