"""
Replay figures from the data alone: NIS, whiteness, one-step prediction, regimes, row flags.

The statistics are checked on innovation sequences of known law (white
with a known variance, an AR(1) sequence), then on a replay of a short
synthesized flight: its air-data vanes have the noise the parameter file
states, so their mean NIS must come out near 1 and their innovations near
white; the summary and the CSV carry every figure without truth.
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest


def _estimates(y, variance, gate=5.0, name='C_Z', alpha_dot=0.0):
    """Estimate-like records with innovations y of variance S in ``name``."""
    out = []
    for k, value in enumerate(y):
        out.append(SimpleNamespace(
            t=0.01 * k, innovations={name: float(value)},
            test_ratios={name: float(value) ** 2 / (gate ** 2 * variance)},
            rejected={name: False}, flags=(), stale=(), alpha_dot=alpha_dot,
            state=np.array([1.0 - k / len(y), 0.0]), biases={name: 0.0},
            measured=np.full(6, math.nan), coefficients=np.zeros(6), quasi_steady=np.zeros(6)))
    return out


def _table(estimates, name='C_Z'):
    """Return the self-check's columns of ``_estimates`` records (as the estimate table)."""
    return {'t': np.array([e.t for e in estimates]),
            f'{name}_innovation': np.array([e.innovations[name] for e in estimates]),
            f'{name}_test_ratio': np.array([e.test_ratios[name] for e in estimates])}


def test_nis_of_white_innovations_with_their_true_variance_is_chi2():
    from aerostate_ros.estimation import self_check
    rng = np.random.default_rng(1)
    variance = 0.04
    y = rng.normal(0.0, math.sqrt(variance), 4000)
    figures = self_check.nis_figures(_table(_estimates(y, variance)), ('C_Z',), gate=5.0)['C_Z']
    low, high = figures['nis_bounds']
    assert figures['samples'] == 4000
    assert low < figures['mean_nis'] < high
    assert 0.035 < figures['share_above_chi2_95'] < 0.065
    assert all(abs(r) < 2.0 * figures['white_band'] for r in figures['autocorrelation'])
    assert math.isclose(figures['lag_s'], 0.01)
    # the same innovations with a variance set 4 times too large: NIS 1/4, below the bounds
    quarter = self_check.nis_figures(_table(_estimates(y, 4 * variance)), ('C_Z',),
                                     gate=5.0)['C_Z']
    assert quarter['mean_nis'] < 0.3 < low


def test_autocorrelation_of_an_ar1_sequence_is_its_coefficient():
    from aerostate_ros.estimation import self_check
    rng = np.random.default_rng(2)
    phi, e = 0.8, rng.normal(size=20000)
    y = np.empty_like(e)
    y[0] = e[0]
    for k in range(1, len(e)):
        y[k] = phi * y[k - 1] + e[k]
    r = self_check.autocorrelation(y, 3)
    np.testing.assert_allclose(r, [phi, phi ** 2, phi ** 3], atol=0.03)


def test_repeated_air_data_updates_count_once_and_regimes_and_flags():
    from aerostate_ros.estimation import self_check
    est = _estimates([0.1, 0.1, -0.2, -0.2, 0.3], 0.01, name='alpha')
    sequences = self_check.nis_sequences(_table(est, 'alpha'), (), gate=5.0)
    np.testing.assert_allclose(sequences['alpha'][1], [0.1, -0.2, 0.3])
    est = _estimates(np.zeros(10), 1.0)
    est[3].flags = ('predict_only',)
    est[4].flags = ('alpha_clamped',)
    est[5].rejected = {'C_Z': True}
    est[6].stale = ('controls',)
    flags = self_check.row_flags(est)
    assert [list(flags[n]).index(1) for n in self_check.FLAG_COLUMNS] == [3, 4, 5, 6]
    shares = self_check.regime_shares([e.state[0] for e in est])   # x from 1.0 down to 0.1
    assert shares == {'attached': 0.3, 'separated': 0.2, 'transitional': 0.5}


@pytest.fixture(scope='module')
def short_replay(tmp_path_factory):
    """Replay a 5 s synthesized pitch-up (project layout) without ROS."""
    from aerostate_ros.cli import main
    from aerostate_ros.replay.direct import load_settings, run_direct
    path = tmp_path_factory.mktemp('replay') / 'pitch_up.mcap'
    assert main(['synth', 'pitch_up_60', '--seed', '6161', '--duration', '5', '--out',
                 str(path)]) == 0
    return run_direct(path, load_settings(), smooth=False)


@pytest.mark.jsbsim
@pytest.mark.slow
def test_replay_summary_and_csv_judge_the_run_without_truth(short_replay, tmp_path):
    from aerostate_ros.replay import report
    result = short_replay
    result.truth = None                                 # judged from the data alone
    figures = report.summary(result)
    assert 'x_rmse_filter' not in figures
    vanes = figures['nis']['alpha']
    assert 0.7 < vanes['mean_nis'] < 1.3               # the vane noise the settings state
    assert abs(vanes['autocorrelation'][0]) < 0.2
    assert set(figures['nis']) >= set(result.settings.fused_coefficients)
    for name in ('C_Z', 'C_m'):
        prediction = figures['prediction'][name]
        assert prediction['samples'] > 0.9 * figures['estimates']
        assert prediction['prediction_rms'] < prediction['quasi_steady_rms']
    assert figures['prediction']['C_m']['fused'] is False
    assert 0.0 < figures['dynamic_fraction_estimated'] < 1.0
    assert math.isclose(sum(figures['regimes'].values()), 1.0)
    text = report.format_summary(figures)
    for label in ('mean NIS (95% chi2 bounds)', 'innovation autocorrelation',
                  'C_m one-step RMS (unfused) / quasi-steady', 'time attached / transitional',
                  'rows flagged predict_only / clamped / rejected / stale'):
        assert label in text
    columns = report.columns(result)
    for name in ('predict_only', 'clamped', 'rejected', 'stale', 'C_Z_nis'):
        assert len(columns[name]) == figures['estimates']
    assert 'x_true' not in columns
