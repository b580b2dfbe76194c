"""
Online identification of τ1 and τ2 (``tau_online_std`` > 0).

The augmented step's sensitivities against finite differences, and convergence on the pitch-up
bags.
"""

import math

from aerostate_ros.estimation import FlowStateEstimator
from aerostate_ros.estimation.settings import resolve_config
from aerostate_ros.model import Inputs, load_model
from aerostate_ros.model.config import build_model, read_yaml
from aerostate_ros.replay import report
from aerostate_ros.replay.direct import load_settings, run_direct
import numpy as np
import pytest

pytestmark = pytest.mark.slow

START_OFF = {'tau1': 1.3, 'tau2': 0.7}      # 30% off, in opposite directions
TAU1_TOLERANCE = 0.10                       # issue 6: within 10% before the end of the bag


@pytest.fixture(scope='module')
def fighter(repo_root):
    return load_model(repo_root / 'config' / 'generic_fighter.yaml')


U0 = Inputs(alpha=0.5, airspeed=90.0, alpha_dot=0.4, beta=0.05, beta_dot=0.1)
U1 = Inputs(alpha=0.52, airspeed=89.0, alpha_dot=0.5, beta=0.06, beta_dot=0.12)


@pytest.mark.parametrize('dt', [0.005, 0.5])
def test_step_with_time_constants_is_the_step_and_its_sensitivities_are_derivatives(
        fighter, dt):
    x = np.array([0.6, 0.01])
    tau1, tau2 = fighter.flow.tau1, fighter.flow.tau2
    x1, decay, d_tau1, d_tau2 = fighter.step_with_time_constants(x, U0, U1, dt, tau1, tau2)
    expected, expected_decay = fighter.step_with_decay(x, U0, U1, dt)
    np.testing.assert_allclose(x1, expected, rtol=0, atol=1e-13)
    np.testing.assert_allclose(decay, expected_decay, rtol=1e-13)
    h = 1e-6                                 # central differences in ln τ
    for which, analytic in ((0, d_tau1), (1, d_tau2)):
        step = [math.exp(h) if i == which else 1.0 for i in range(2)]
        plus = fighter.step_with_time_constants(x, U0, U1, dt, tau1 * step[0], tau2 * step[1])
        step = [math.exp(-h) if i == which else 1.0 for i in range(2)]
        minus = fighter.step_with_time_constants(x, U0, U1, dt, tau1 * step[0], tau2 * step[1])
        numeric = (plus[0] - minus[0]) / (2 * h)
        assert abs(numeric[0]) > 1e-6            # the step does depend on τ
        np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-10)


@pytest.fixture(scope='module')
def online_runs(repo_root):
    """run_direct on each pitch-up bag with τ1, τ2 30% off in the model and estimated online."""
    data = read_yaml(resolve_config('generic_fighter.yaml'))
    truth = {name: data['flow_state'][name] for name in START_OFF}
    for name, factor in START_OFF.items():
        data['flow_state'][name] *= factor
    model = build_model(data)
    settings = load_settings().with_changes(tau_online_std=0.5)
    runs = {name: run_direct(repo_root / 'bags' / f'{name}.mcap', settings, model, smooth=False)
            for name in ('pitch_up_60', 'pitch_up_90')}
    return truth, runs


@pytest.mark.parametrize('bag', ['pitch_up_60', 'pitch_up_90'])
def test_online_tau1_converges_within_10_percent_on_the_pitch_up_bags(online_runs, bag):
    truth, runs = online_runs
    estimates = runs[bag].estimates
    first, last = estimates[0], estimates[-1]
    assert first.time_constants['tau1'] == pytest.approx(truth['tau1'] * START_OFF['tau1'])
    assert abs(last.time_constants['tau1'] / truth['tau1'] - 1.0) < TAU1_TOLERANCE
    # the pitch-up is what informs it: the 1σ shrinks well below the start's
    assert last.time_constant_std['tau1'] < 0.2 * first.time_constant_std['tau1']
    assert abs(last.time_constants['tau2'] / truth['tau2'] - 1.0) < 0.25
    assert runs[bag].health.divergences == 0


def test_online_time_constants_are_csv_columns(online_runs):
    columns = report.columns(online_runs[1]['pitch_up_60'])
    for name in ('tau1', 'tau1_std', 'tau2', 'tau2_std'):
        assert np.all(np.isfinite(columns[name])) and np.all(columns[name] > 0), name


def test_without_the_option_there_are_no_time_constant_states(fighter):
    settings = load_settings()
    assert settings.tau_online_std == 0.0
    off = FlowStateEstimator(fighter, settings).flow_filter
    corrections = off.corrections.size
    assert off.dim == fighter.n_states + len(settings.fused_coefficients) + corrections
    assert off.time_constants is None
    on = FlowStateEstimator(fighter, settings.with_changes(tau_online_std=0.3)).flow_filter
    assert on.dim == off.dim + 2
