"""FlowStateEstimator on real bag records: ordering, staleness, gating, reset, settings."""

import copy
import math

from aerostate_ros import records
from aerostate_ros.bag import BagReader, seconds_since_start
from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation import EstimatorSettings, FlowStateEstimator
from aerostate_ros.model import COEFFICIENTS, load_model
from aerostate_ros.replay.direct import read_bag
import numpy as np
import pytest


@pytest.fixture(scope='module')
def fighter(repo_root):
    return load_model(repo_root / 'config' / 'generic_fighter.yaml')


@pytest.fixture(scope='module')
def doublet_start(repo_root):
    """Return the elevator doublet's start (ns since the epoch): the times here count from it."""
    return BagReader(repo_root / 'bags' / 'elevator_doublet.mcap').start_time_ns()


@pytest.fixture(scope='module')
def doublet_records(repo_root, doublet_start):
    """Return the first 3 s of the elevator doublet's sensor records, in bag order."""
    inputs, _ = read_bag(repo_root / 'bags' / 'elevator_doublet.mcap')
    return [r for r in inputs if seconds_since_start(r.t, doublet_start) <= 3.0]


def run(estimator, inputs):
    out = []
    for r in inputs:
        out.extend(estimator.process(r))
    return out


@pytest.mark.slow
def test_one_estimate_per_imu_sample_after_the_first_air_data(fighter, doublet_records):
    est = FlowStateEstimator(fighter, EstimatorSettings.default())
    out = run(est, doublet_records)
    # after it in bag order: as floats of seconds since the epoch, the first air data and the
    # IMU sample 56 ns before it are the same time
    first_air = next(i for i, r in enumerate(doublet_records) if isinstance(r, records.AirData))
    imu_after = [r.t for r in doublet_records[first_air:] if isinstance(r, records.ImuSample)]
    assert [e.t for e in out] == imu_after
    e = out[-1]
    assert e.state_names == ('x', 'C_l_vor') and e.state.shape == e.state_std.shape == (2,)
    assert e.coefficients.shape == e.measured.shape == e.quasi_steady.shape == (6,)
    assert math.isnan(e.measured[COEFFICIENTS.index('C_X')])     # thrust is in f_x
    assert np.isfinite(e.measured[1:]).all()
    assert e.margin == e.state[0]
    assert set(e.innovations) == {'C_Z', 'C_l', 'airspeed', 'alpha', 'beta'}
    assert set(e.test_ratios) == set(e.rejected) == set(e.innovations)
    assert not any(e.rejected.values()) and e.stale == ()
    assert set(e.biases) == {'C_Z', 'C_l'}
    health = est.health
    assert health.estimates == len(out) and health.initialized
    c_z = health.aid_sources['C_Z']
    assert c_z.rejected_count == 0 and c_z.fused_count == len(out)


def test_older_records_are_dropped_and_counted(fighter, doublet_records):
    est = FlowStateEstimator(fighter, EstimatorSettings.default())
    run(est, doublet_records)
    late = copy.copy(next(r for r in doublet_records if isinstance(r, records.ImuSample)))
    assert est.process(late) == []
    assert est.health.dropped_out_of_order == 1


def test_invalid_records_are_counted_not_used(fighter, doublet_records):
    est = FlowStateEstimator(fighter, EstimatorSettings.default())
    run(est, doublet_records)
    later = doublet_records[-1].t + 7.0
    bad = records.ImuSample(later, np.array([0.0, math.nan, 0.0]), np.zeros(3))
    assert est.process(bad) == []
    assert est.health.inputs['imu'].invalid == 1
    with pytest.raises(AerostateError, match='FlowStateTruth'):
        est.process(records.FlowStateTruth(later, ('x',), np.ones(1), np.zeros(1)))


def test_stale_air_data_means_predict_only(fighter, doublet_records, doublet_start):
    est = FlowStateEstimator(fighter, EstimatorSettings.default())
    cut = 1.5

    def since_start(t):
        return seconds_since_start(t, doublet_start)
    inputs = [r for r in doublet_records
              if not (isinstance(r, records.AirData) and since_start(r.t) > cut)]
    out = run(est, inputs)
    late = [e for e in out if since_start(e.t) > cut + est.settings.air_data_timeout_s + 0.01]
    assert late and all('air_data' in e.stale for e in late)
    assert all('C_Z' not in e.innovations for e in late)
    stale = [e for e in out if 'air_data' in e.stale]
    last_air = max(r.t for r in inputs if isinstance(r, records.AirData))
    assert all(e.t > last_air + est.settings.air_data_timeout_s for e in stale)
    assert est.health.predict_only.total == est.health.inputs['air_data'].stale_steps == len(stale)
    # unobserved, the C_Z bias random-walks (x itself relaxes towards x0(alpha) regardless)
    assert late[-1].bias_std['C_Z'] > late[0].bias_std['C_Z']


def test_an_accelerometer_spike_is_gated_out(fighter, doublet_records):
    est = FlowStateEstimator(fighter, EstimatorSettings.default())
    imu = [i for i, r in enumerate(doublet_records) if isinstance(r, records.ImuSample)]
    spiked = list(doublet_records)
    k = imu[300]
    original = spiked[k]
    spiked[k] = records.ImuSample(original.t, original.angular_velocity,
                                  original.linear_acceleration * np.array([1.0, 1.0, 1.5]))
    out = run(est, spiked)
    hit = next(e for e in out if e.t == original.t)
    assert hit.rejected['C_Z'] and hit.test_ratios['C_Z'] > 1.0
    assert est.health.aid_sources['C_Z'].rejected_count == 1
    assert abs(hit.state[0] - out[0].state[0]) < 0.01


@pytest.mark.slow
def test_reset_starts_again_from_the_next_data(fighter, doublet_records):
    est = FlowStateEstimator(fighter, EstimatorSettings.default())
    run(est, doublet_records)
    est.reset()
    assert est.health.resets == 1 and not est.health.initialized
    again = run(est, doublet_records)          # same stamps again: accepted after a reset
    assert again and est.health.dropped_out_of_order == 0


def test_runtime_settings_change_and_structure_is_refused(fighter, doublet_records):
    est = FlowStateEstimator(fighter, EstimatorSettings.default())
    run(est, doublet_records[:400])
    est.update_settings(gate=2.0, vane_noise_deg=0.3)
    assert est.settings.gate == 2.0
    run(est, doublet_records[400:])
    with pytest.raises(AerostateError, match='angular_accel_window_s'):
        est.update_settings(angular_accel_window_s=0.2)
    with pytest.raises(AerostateError, match='gate'):
        est.update_settings(gate=0.1)
    assert est.settings.gate == 2.0


def test_a_model_without_mass_and_geometry_is_refused(repo_root):
    airfoil = load_model(repo_root / 'config' / 'naca0015.yaml')
    with pytest.raises(AerostateError, match='aircraft model'):
        FlowStateEstimator(airfoil, EstimatorSettings.default())
