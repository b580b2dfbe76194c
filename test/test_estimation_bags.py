"""
Accuracy of the estimator on the bundled flight bags, and that the bounds catch a broken filter.

The bounds are looser than the issue's targets (which the benchmark
reports: x RMSE ≤ 0.03 pitch-up / 0.05 every bag, dynamic C_Z and C_m
3× better than quasi-steady, 90 % 2σ coverage, τ ±30 % → x RMSE ≤ 0.06)
so that they hold on any honest run, yet each fails with the process
model, the measurement Jacobian or the boom correction broken (shown
below on the same bag).
"""

import csv
import math

from aerostate_ros.bag import BagReader
from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation.settings import resolve_config
from aerostate_ros.replay import report
from aerostate_ros.replay.direct import (
    load_estimator_model,
    load_settings,
    perturbed_model,
    run_direct,
)
from aerostate_ros.sim.presets import DEFAULT_START_TIME_S
from aerostate_ros.wire.messages import stamp_to_seconds
import numpy as np
import pytest

pytestmark = pytest.mark.slow

FLIGHT_BAGS = ('pitch_up_60', 'pitch_up_90', 'stall_approach_35', 'roll_oscillation_35',
               'elevator_doublet', 'aileron_doublet')
PITCH_UP = ('pitch_up_60', 'pitch_up_90')
X_RMSE_BOUND = {'pitch_up': 0.04, 'other': 0.06}
RATIO_BOUND = 2.0
COVERAGE_BOUND = 0.85
NEES_BOUND = 2.0


def bag_path(repo_root, name):
    path = repo_root / 'bags' / f'{name}.mcap'
    assert path.is_file(), f'bundled bag {path} is missing'
    return path


@pytest.fixture(scope='module')
def figures(repo_root):
    """Summary figures per flight bag with the packaged settings (each bag run once)."""
    settings = load_settings()
    model = load_estimator_model(settings)
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = report.summary(run_direct(bag_path(repo_root, name), settings, model))
        return cache[name]
    return get


def x_bound(name):
    return X_RMSE_BOUND['pitch_up' if name in PITCH_UP else 'other']


@pytest.mark.parametrize('name', FLIGHT_BAGS)
def test_flow_state_accuracy_and_consistency(figures, name):
    f = figures(name)
    assert f['x_rmse_filter'] <= x_bound(name)
    assert f['x_rmse_filter'] < f['x_rmse_quasi_steady'] or f['x_rmse_quasi_steady'] < 1e-3
    assert f['coverage_2sigma'] >= COVERAGE_BOUND
    assert f['x_nees'] <= NEES_BOUND                    # not overconfident
    assert f['x_std_min'] > 1e-4                         # no collapse
    assert f['x_rmse_smoother'] < f['x_rmse_filter']     # the target, every flight bag
    assert f['coverage_2sigma_smoother'] >= COVERAGE_BOUND
    assert f['rejected']['C_Z'] <= 0.01 * f['estimates']


@pytest.mark.parametrize('name', PITCH_UP)
def test_dynamic_segments_beat_quasi_steady(figures, name):
    f = figures(name)
    assert f['dynamic_fraction'] > 0.1
    assert f['C_Z_ratio_dynamic'] >= RATIO_BOUND
    assert f['C_m_ratio_dynamic'] >= RATIO_BOUND


def _run_with_events(repo_root, name, settings, shift=False, air_data_gap=False):
    """
    Return (estimator, estimates, truth) of the estimator (keep_history) over a bundled bag.

    Run-time settings are changed at a quarter and three quarters, a reset halfway and, with
    ``shift``, the accelerometer's z off by 3 m/s² for a tenth of the run (a sustained C_Z shift,
    so restarts) and, with ``air_data_gap``, no air data for 2 % of it (predict-only steps).
    """
    import dataclasses

    from aerostate_ros import records
    from aerostate_ros.estimation import FlowStateEstimator
    from aerostate_ros.replay.direct import read_bag
    from aerostate_ros.estimation.validation import InputPipeline

    inputs, truth = read_bag(bag_path(repo_root, name))
    estimator = FlowStateEstimator(load_estimator_model(settings), settings, keep_history=True)
    pipeline = InputPipeline(estimator, settings)
    tau = settings.tau_online_std > 0.0
    estimates, n = [], len(inputs)
    for i, record in enumerate(inputs):
        if i == n // 4:
            estimator.update_settings(x_process_noise=3e-5, x_target_noise_deg=2.0, gate=3.0,
                                      C_Z_bias_random_walk=0.005,
                                      **({'tau_online_random_walk': 0.05} if tau else {}))
        elif i == n // 2:
            estimates += pipeline.finish()
            estimator.reset()
        elif i == 3 * n // 4:
            estimator.update_settings(x_rate_noise=0.25, gate=5.0)
        if shift and isinstance(record, records.ImuSample) and 0.3 * n < i < 0.4 * n:
            record = dataclasses.replace(record, linear_acceleration=record.linear_acceleration
                                         + np.array([0.0, 0.0, 3.0]))
        if air_data_gap and isinstance(record, records.AirData) and 0.6 * n < i < 0.62 * n:
            continue
        estimates += pipeline.push(record)
    estimates += pipeline.finish()
    return estimator, estimates, truth


@pytest.mark.parametrize('name, tau, shift', [('aileron_doublet', False, False),
                                              ('aileron_doublet', False, True),
                                              ('pitch_up_90', True, True)])
def test_the_smoother_pass_at_scale_1_repeats_the_online_run(repo_root, name, tau, shift):
    """
    FlowStateFilter.rerun replays the recorded steps, each with the settings it had.

    The steps are the recorded starts, predictions, updates and restarts. At scale 1 it gives the
    online means and 1-sigmas (and online tau1, tau2) bit for bit, through run-time settings
    changes, a reset and accepted shifts; at the packaged scale (0.1) it is another run.
    """
    settings = load_settings()
    if tau:
        settings = settings.with_changes(tau_online_std=0.3, tau_online_random_walk=0.01)
    estimator, estimates, _ = _run_with_events(repo_root, name, settings, shift)
    health = estimator.health
    assert health.resets == 1
    assert not shift or health.shifts_accepted >= 1
    n = estimator.model.n_states
    again = estimator.flow_filter.rerun(1.0)
    assert len(again) == len(estimates)
    means, covariances = np.array(again.x), np.array(again.P)
    assert np.array_equal(means[:, :n], np.array([e.state for e in estimates]))
    std = np.sqrt(np.maximum(np.diagonal(covariances, axis1=1, axis2=2)[:, :n], 0.0))
    assert np.array_equal(std, np.array([e.state_std for e in estimates]))
    if tau:
        online_tau = np.array([list(e.time_constants.values()) for e in estimates])
        assert np.array_equal(np.exp(means[:, -2:]), online_tau)
    assert not np.array_equal(np.array(estimator.flow_filter.rerun(0.1).x)[:, 0],
                              means[:, 0])


def test_the_packaged_smoother_pass_beats_the_rts_over_the_online_run(repo_root):
    """
    On the aileron doublet the packaged smoother pass beats the RTS over the online run.

    With a reset and settings changes, the RTS over the online run itself (scale 1) is worse than
    the filter, the packaged pass (0.1) better; a second run that diverges on its own (a
    millionfold process noise: x's 1-sigma above 1 in the predict-only steps of an air-data gap)
    starts again as the estimator would, or, without a restart, says so.
    """
    from aerostate_ros.estimation.smoother import rts_smooth

    estimator, estimates, truth = _run_with_events(repo_root, 'aileron_doublet',
                                                   load_settings(), air_data_gap=True)
    assert estimator.health.predict_only.total > 0 and estimator.health.divergences == 0
    x_true = truth.at(np.array([e.t for e in estimates]))['x']

    def rmse(x):
        return float(np.sqrt(np.mean((x - x_true) ** 2)))
    online = np.array([e.state[0] for e in estimates])
    _, smoothed, _ = estimator.smoothed()
    over_online_run = rts_smooth(estimator.flow_filter.rerun(1.0), estimator.model)[0][:, 0]
    assert rmse(smoothed[:, 0]) < rmse(online) < rmse(over_online_run)

    restarts = []

    def restart(u):
        restarts.append(u)
        return estimator._restart_state(u)
    wild = estimator.flow_filter.rerun(1e6, restart=restart)
    assert restarts and len(wild) == len(estimates) and np.isfinite(np.array(wild.x)).all()
    with pytest.raises(AerostateError, match='smoother: its filter pass diverged'):
        estimator.flow_filter.rerun(1e6)


@pytest.mark.parametrize('scale', [0.7, 1.3])
def test_robust_to_time_constants_30_percent_off(repo_root, scale):
    settings = load_settings()
    model = perturbed_model(resolve_config(settings.model_config), scale)
    f = report.summary(run_direct(bag_path(repo_root, 'pitch_up_90'), settings, model))
    assert f['x_rmse_filter'] <= 0.06
    assert f['coverage_2sigma'] >= COVERAGE_BOUND


def _broken_jacobian(model, factor):
    jacobian = model.output_jacobian
    model.output_jacobian = lambda *args: factor * jacobian(*args)
    return model


@pytest.mark.parametrize('case', ['jacobian_sign', 'jacobian_scale', 'time_constants_x10',
                                  'no_boom_correction'])
def test_the_bounds_catch_a_broken_filter(repo_root, case):
    """Each break fails at least one of the bounds the nominal filter passes."""
    settings = load_settings()
    model = load_estimator_model(settings)
    if case == 'jacobian_sign':
        model = _broken_jacobian(model, -1.0)
    elif case == 'jacobian_scale':
        model = _broken_jacobian(model, 0.2)
    elif case == 'time_constants_x10':
        model = perturbed_model(resolve_config(settings.model_config), 10.0)
    else:
        settings = settings.with_changes(air_data_lever_arm_m=[0.0, 0.0, 0.0])
    f = report.summary(run_direct(bag_path(repo_root, 'pitch_up_90'), settings, model))
    passes = (f['x_rmse_filter'] <= x_bound('pitch_up_90')
              and f['coverage_2sigma'] >= COVERAGE_BOUND and f['x_nees'] <= NEES_BOUND
              and f['C_Z_ratio_dynamic'] >= RATIO_BOUND
              and f['C_m_ratio_dynamic'] >= RATIO_BOUND)
    assert not passes, f


REQUIRED_COLUMNS = ('t_s', 'alpha_deg', 'beta_deg', 'airspeed_mps', 'x', 'x_std', 'C_Z', 'C_m',
                    'C_l', 'C_Z_meas', 'C_m_meas', 'C_l_meas', 'C_Z_qs', 'C_m_qs', 'C_l_qs',
                    'x_true', 'C_Z_true', 'C_m_true', 'C_l_true', 'x_smoothed')


def test_cli_replay_direct_writes_csv_plot_and_summary(repo_root, run_aerostate, tmp_path):
    bag = bag_path(repo_root, 'elevator_doublet')
    out_csv, out_png = tmp_path / 'out.csv', tmp_path / 'out.png'
    proc = run_aerostate('replay', bag, '--direct', '--csv', out_csv, '--plot', out_png)
    assert proc.returncode == 0, proc.stderr
    with open(out_csv, newline='') as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    for name in REQUIRED_COLUMNS:
        assert name in header, name
    data = np.array(rows[1:], dtype=float)
    assert len(data) > 2500
    # the IMU stamps, seconds since the epoch (to the float's 0.24 us), and since the bag's start
    t = data[:, header.index('t_s')]
    assert np.all(np.diff(t) > 0)
    imu = {stamp_to_seconds(m.header.stamp)
           for _, _, m in BagReader(bag).messages('/imu')}
    assert set(t) <= imu
    since = data[:, header.index('t_since_start_s')]
    start_s = int(BagReader(bag).metadata()['start_time_s'])
    assert start_s == DEFAULT_START_TIME_S
    np.testing.assert_allclose(t - start_s, since, rtol=0.0, atol=1e-9)
    assert 0.0 < since[0] < 0.05 and 14.9 < since[-1] <= 15.0
    assert np.all(np.isfinite(data[:, header.index('x')]))
    alpha = data[:, header.index('alpha_deg')]
    assert 3.0 < np.median(alpha) < 7.0                       # degrees at the edge
    assert out_png.stat().st_size > 10_000 and out_png.read_bytes()[:4] == b'\x89PNG'
    assert 'x RMSE, filter' in proc.stdout and '2-sigma coverage' in proc.stdout
    assert not list(tmp_path.glob('*.partial*'))
    assert 'note:' not in proc.stderr


def test_cli_replay_of_a_tunnel_bag_says_that_its_estimates_mean_nothing(repo_root,
                                                                         run_aerostate, tmp_path):
    """
    A sting-mounted model's IMU measures no aerodynamic load: the replay says so.

    The replay still runs (the node/direct comparison uses such bags) but says so in one line.
    """
    proc = run_aerostate('replay', bag_path(repo_root, 'tunnel_free_pitch'), '--direct',
                         '--csv', tmp_path / 'out.csv')
    assert proc.returncode == 0, proc.stderr
    notes = [line for line in proc.stderr.splitlines() if line.startswith('note:')]
    assert len(notes) == 1 and 'wind-tunnel run' in notes[0] and 'tunnel/balance' in notes[0]


@pytest.mark.parametrize('args, message', [
    (('replay', 'no_such.mcap', '--direct', '--csv', 'o.csv'), 'no_such.mcap'),
    (('replay', 'BAG', '--direct', '--csv', 'o.txt'), '--csv'),
    (('replay', 'BAG', '--direct', '--csv', 'o.csv', '--plot', 'o.jpg'), '--plot'),
    (('replay', 'BAG', '--direct', '--csv', 'o.csv', '--params', 'none.yaml'), 'none.yaml'),
])
def test_cli_errors_are_one_line(repo_root, run_aerostate, tmp_path, args, message):
    bag = str(bag_path(repo_root, 'elevator_doublet'))
    proc = run_aerostate(*[bag if a == 'BAG' else a for a in args])
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and 'Traceback' not in proc.stderr
    assert not (tmp_path / 'o.csv').exists()


def test_summary_without_truth_has_no_truth_figures(repo_root):
    settings = load_settings()
    result = run_direct(bag_path(repo_root, 'elevator_doublet'), settings, smooth=False)
    result.truth = None
    f = report.summary(result)
    assert 'x_rmse_filter' not in f and f['estimates'] == len(result.estimates)
    text = report.format_summary(f)
    assert 'x RMSE' not in text and 'throughput' in text
    assert math.isfinite(f['imu_steps_per_s'])
