"""
Bad sensor input through the core's InputPipeline (the path of the node and of replay --direct).

Data: the bundled pitch-up bag (pitch_up_60, truth included), altered in
place; every expected rejection is counted under its reason, nothing
non-finite comes out, and what the gates and checks do is compared with the
unaltered run or the truth.
"""

import math

from aerostate_ros import inputs as inputs_registry
from aerostate_ros import records
from aerostate_ros.estimation import EstimatorSettings, FlowStateEstimator
from aerostate_ros.estimation.validation import (
    InputValidator,
    NEW_TIMELINE_RECORDS,
    REASONS,
    record_problem,
)
from aerostate_ros.inputs import BY_DEFAULT_TOPIC, BY_NAME
from aerostate_ros.wire.messages import (
    air_data_to_msg,
    controls_to_msg,
    dynamic_pressure_to_msg,
    imu_to_msg,
    static_pressure_to_msg,
    temperature_to_msg,
)
import numpy as np
import pytest
from robustness_helpers import (
    all_finite,
    bag_records,
    model,
    pipeline,
    run_records,
    since_start,
    truth,
    x_error,
    X_TARGET,
)

BAG = 'pitch_up_60'


def _since(t):
    """Seconds since the bag's start of stamps ``t``: the windows below count from it."""
    return since_start(BAG, t)


@pytest.fixture(scope='module')
def clean():
    """Estimates of the unaltered first 6 s of the bag."""
    return run_records(pipeline(), bag_records(BAG, until=6.0))


def _states(estimates):
    return np.array([e.state for e in estimates])


# -- the records boundary ----------------------------------------------------------

def test_message_problems_are_rejected_at_the_records_boundary_with_their_reason():
    v = InputValidator(EstimatorSettings.default())
    air = records.AirData.from_angles(1.0, 100.0, 0.1, 0.0, np.eye(3) * 0.25)
    imu = records.ImuSample(1.0, np.zeros(3), np.array([0.0, 0.0, -9.81]))
    controls = records.Controls(1.0, 0.0, 0.0, 0.0)

    def air_msg(**cov):
        msg = air_data_to_msg(air)
        for index, value in cov.items():
            msg.twist.covariance[int(index[1:])] = value
        return msg

    bad = []
    msg = air_msg()
    msg.header.frame_id = 'map'
    bad.append((records.TOPIC_AIR_DATA, msg, 'unknown_frame'))
    bad.append((records.TOPIC_AIR_DATA, air_msg(c0=-1.0), 'bad_covariance'))
    bad.append((records.TOPIC_AIR_DATA, air_msg(c7=math.nan), 'bad_covariance'))
    msg = imu_to_msg(imu)
    msg.angular_velocity_covariance[0] = -1.0          # sensor_msgs: "no estimate"
    bad.append((records.TOPIC_IMU, msg, 'no_data'))
    msg = imu_to_msg(imu)
    msg.linear_acceleration_covariance[4] = math.inf
    bad.append((records.TOPIC_IMU, msg, 'bad_covariance'))
    msg = imu_to_msg(imu, records.FRAME_FLU)
    msg.header.frame_id = 'imu_mount'       # no mounting parameter describes it
    bad.append((records.TOPIC_IMU, msg, 'unknown_frame'))
    msg = dynamic_pressure_to_msg(records.DynamicPressure(1.0, 6000.0, 2500.0))
    msg.variance = math.nan
    bad.append((records.TOPIC_DYNAMIC_PRESSURE, msg, 'bad_covariance'))
    msg = static_pressure_to_msg(records.StaticPressure(1.0, 80000.0, 4.0))
    msg.variance = math.nan
    bad.append((records.TOPIC_STATIC_PRESSURE, msg, 'bad_covariance'))
    msg = temperature_to_msg(records.AirTemperature(1.0, 270.0, 0.25))
    msg.variance = -1.0
    bad.append((records.TOPIC_TEMPERATURE, msg, 'bad_covariance'))
    msg = controls_to_msg(controls)
    msg.position = [0.0, 0.0]
    bad.append((records.TOPIC_CONTROLS, msg, 'wrong_length'))
    msg = controls_to_msg(controls)
    msg.name = ['elevator', 'aileron', 'rudr']
    bad.append((records.TOPIC_CONTROLS, msg, 'missing_name'))
    for topic, msg, reason in bad:
        assert v.convert(BY_DEFAULT_TOPIC[topic], msg) is None, reason
    assert v.counts() == {
        'air_data': {'unknown_frame': 1, 'bad_covariance': 2},
        'imu': {'no_data': 1, 'bad_covariance': 1, 'unknown_frame': 1},
        'dynamic_pressure': {'bad_covariance': 1},
        'controls': {'wrong_length': 1, 'missing_name': 1},
        'thrust': {},
        'static_pressure': {'bad_covariance': 1},
        'temperature': {'bad_covariance': 1},
    }
    assert 'rudder' in v.rejections['controls'].last
    assert set().union(*(r.by_reason for r in v.rejections.values())) <= set(REASONS)

    # accepted: all-zero covariances mean "unknown" (sensor_msgs), the orientation is unused
    msg = imu_to_msg(imu)
    msg.orientation.x = msg.orientation.y = msg.orientation.z = msg.orientation.w = 0.0
    msg.orientation_covariance[0] = 0.0
    msg.angular_velocity_covariance[:] = 0.0
    msg.linear_acceleration_covariance[:] = 0.0
    assert v.convert(BY_NAME['imu'], msg) is not None
    msg.orientation.w = math.nan
    assert v.convert(BY_NAME['imu'], msg) is not None
    assert v.convert(BY_NAME['air_data'], air_data_to_msg(
        records.AirData.from_angles(1.0, 100.0, 0.1, 0.0))) is not None
    assert v.total == len(bad)


@pytest.mark.slow
def test_non_finite_out_of_range_and_misplaced_stamps_are_rejected_and_change_nothing(clean):
    inputs = bag_records(BAG, until=6.0)
    imu = next(r for r in inputs if isinstance(r, records.ImuSample) and _since(r.t) > 3.0)
    air = next(r for r in inputs if isinstance(r, records.AirData) and _since(r.t) > 3.0)
    bad = [
        (records.ImuSample(imu.t + 0.001, np.array([0.0, math.nan, 0.0]),
                           imu.linear_acceleration), 'imu', 'non_finite'),
        (records.ImuSample(math.inf, imu.angular_velocity, imu.linear_acceleration),
         'imu', 'non_finite'),
        (records.ImuSample(imu.t + 0.002, np.array([0.0, 40.0, 0.0]),     # 2300 deg/s
                           imu.linear_acceleration), 'imu', 'out_of_range'),
        (records.AirData(air.t + 0.001, np.array([math.inf, 0.0, 0.0]), np.zeros((3, 3))),
         'air_data', 'non_finite'),
        (records.AirData(air.t + 0.002, np.array([900.0, 0.0, 0.0]), np.zeros((3, 3))),
         'air_data', 'out_of_range'),
        (records.DynamicPressure(air.t + 0.001, -5.0), 'dynamic_pressure', 'out_of_range'),
        (records.Controls(air.t + 0.001, 2.0, 0.0, 0.0), 'controls', 'out_of_range'),
        (records.StaticPressure(air.t + 0.001, 3.0e5), 'static_pressure', 'out_of_range'),
        (records.AirTemperature(air.t + 0.001, math.nan), 'temperature', 'non_finite'),
        (records.AirTemperature(air.t + 0.002, 20.0), 'temperature', 'out_of_range'),
        (records.ImuSample(imu.t, imu.angular_velocity, imu.linear_acceleration),
         'imu', 'stamp_repeated'),
        (records.ImuSample(imu.t + 5.0, imu.angular_velocity, imu.linear_acceleration),
         'imu', 'stamp_future'),
        (records.AirData(air.t - 1.0, air.velocity, air.covariance), 'air_data',
         'stamp_backwards'),
    ]
    k = inputs.index(imu) + 1
    altered = inputs[:k] + [record for record, _, _ in bad] + inputs[k:]
    p = pipeline()
    out = run_records(p, altered)
    expected = {name: {} for name in inputs_registry.NAMES}
    for _, name, reason in bad:
        expected[name][reason] = expected[name].get(reason, 0) + 1
    assert p.validator.counts() == expected
    # the estimator never saw them: the same estimates as without them
    assert [e.t for e in out] == [e.t for e in clean]
    np.testing.assert_array_equal(_states(out), _states(clean))
    # the estimator's own entry check (for records given to it directly) is the same function
    est = FlowStateEstimator(model(), EstimatorSettings.default())
    for record, name, reason in bad[:10]:
        assert record_problem(record, est._limits)[0] == reason
        assert est.process(record) == []
    assert sum(c.invalid for c in est.health.inputs.values()) == 10


@pytest.mark.slow
def test_a_source_whose_clock_restarts_gets_a_new_time_line_and_a_fresh_start():
    first = bag_records(BAG, until=3.0)
    second = bag_records(BAG, until=3.0)        # the same stamps again: the clock was reset
    p = pipeline()
    out = run_records(p, first + second)
    assert p.validator.new_timelines == 1
    rejected = p.validator.counts()
    assert sum(r.get('stamp_backwards', 0) for r in rejected.values()) == \
        NEW_TIMELINE_RECORDS - 1
    # the first pass as it was, then the estimator restarted on the new time line
    before = run_records(pipeline(), first)
    after = run_records(pipeline(), second[NEW_TIMELINE_RECORDS - 1:])
    assert [e.t for e in out] == [e.t for e in before + after]
    np.testing.assert_array_equal(_states(out), _states(before + after))
    assert p.estimator.health.resets == 1


@pytest.mark.slow
def test_data_resuming_after_a_total_outage_are_taken_without_a_restart():
    inputs = bag_records(BAG, until=8.0)
    gap = (3.0, 13.0)                # 10 s without any input, then the rest shifted on
    for record in inputs:
        if _since(record.t) > gap[0]:
            record.t += gap[1] - gap[0]
    p = pipeline()
    out = run_records(p, inputs)
    assert p.validator.new_timelines == 1
    rejected = p.validator.counts()
    assert sum(r.get('stamp_future', 0) for r in rejected.values()) == NEW_TIMELINE_RECORDS - 1
    assert p.estimator.health.resets == 0 and p.estimator.health.divergences == 0
    after = [e for e in out if _since(e.t) > gap[1]]
    assert after and all(all_finite(e) for e in after)
    t = np.array([e.t for e in after])
    x_true = truth(BAG).at(t - (gap[1] - gap[0]))['x']
    error = np.abs(np.array([e.state[0] for e in after]) - x_true)
    assert error[_since(t) > gap[1] + 2.0].max() <= X_TARGET


@pytest.mark.slow
def test_a_single_input_with_a_bad_clock_never_moves_the_time_line():
    inputs = bag_records(BAG, until=4.0)
    for record in inputs:
        if isinstance(record, records.Controls) and _since(record.t) > 2.0:
            record.t += 50.0
    p = pipeline()
    out = run_records(p, inputs)
    assert p.validator.new_timelines == 0
    assert p.validator.counts()['controls']['stamp_future'] > 50
    assert _since(out[-1].t) == pytest.approx(4.0, abs=0.01) and 'controls' in out[-1].stale


# -- valid data the estimator must cope with ---------------------------------------

@pytest.mark.slow
def test_airspeed_near_zero_means_predict_only_and_nothing_measured():
    inputs = bag_records(BAG, until=6.0)
    low = (3.0, 4.0)
    changed = 0
    for record in inputs:
        if low[0] <= _since(record.t) <= low[1]:
            if isinstance(record, records.AirData):
                record.velocity = record.velocity / np.linalg.norm(record.velocity) * 3.0
                changed += 1
            elif isinstance(record, records.DynamicPressure):
                record.pascal = 0.5 * 1.225 * 9.0
    p = pipeline()
    out = run_records(p, inputs)
    health = p.estimator.health
    assert health.low_dynamic_pressure_samples == changed
    during = [e for e in out if low[0] + 0.01 < _since(e.t) <= low[1]]
    assert during and all('low_dynamic_pressure' in e.flags and 'predict_only' in e.flags
                          for e in during)
    assert all(np.isnan(e.measured).all() for e in during)
    assert health.predict_only.low_dynamic_pressure >= len(during)
    assert all(all_finite(e) for e in out)
    t, error = x_error(out, BAG)
    assert error[_since(t) > low[1] + 0.5].max() <= X_TARGET
    assert not any('low_dynamic_pressure' in e.flags for e in out if _since(e.t) > low[1] + 0.02)


def _steady_stream(alpha, beta, seconds=1.0, airspeed=60.0):
    """Steady flight at (alpha, beta): air data 100 Hz, IMU 200 Hz (1 g normal to the path)."""
    out = []
    for k in range(int(seconds / 0.005)):
        t = 0.005 * k
        if k % 2 == 0:
            out.append(records.AirData.from_angles(t, airspeed, alpha, beta))
        out.append(records.ImuSample(t, np.zeros(3), np.array([0.0, 0.0, -9.81])))
    return out


def test_alpha_and_beta_beyond_the_model_are_clamped_and_flagged():
    low, high = model().alpha_range
    p = pipeline()
    out = run_records(p, _steady_stream(high + math.radians(5.0), math.radians(40.0)))
    assert out and all({'alpha_clamped', 'beta_clamped'} <= set(e.flags) for e in out)
    assert all(e.alpha > high and e.beta > math.radians(30.0) for e in out)   # as measured
    health = p.estimator.health
    assert health.clamped_alpha == health.clamped_beta == len(out)
    # the model saw the clamped values: the same coefficients as at the limits
    at_limit = run_records(pipeline(), _steady_stream(high, math.radians(30.0)))
    np.testing.assert_allclose(out[-1].quasi_steady, at_limit[-1].quasi_steady, atol=1e-6)
    assert all(all_finite(e) for e in out)


# -- outliers ------------------------------------------------------------------------

SPIKES = {   # channel: (time, alteration of the record, gated measurement that rejects it)
    'airspeed': (2.5, lambda r: setattr(r, 'velocity', r.velocity * 2.0), 'airspeed'),
    'alpha vane': (3.0, lambda r: setattr(r, 'velocity', records.AirData.from_angles(
        r.t, r.airspeed, r.alpha + math.radians(20.0), r.beta).velocity), 'alpha'),
    'beta vane': (3.5, lambda r: setattr(r, 'velocity', records.AirData.from_angles(
        r.t, r.airspeed, r.alpha, r.beta + math.radians(20.0)).velocity), 'beta'),
    'dynamic pressure': (4.0, lambda r: setattr(r, 'pascal', r.pascal * 5.0), 'density'),
    'accelerometer z': (4.5, lambda r: setattr(r, 'linear_acceleration',
                                               r.linear_acceleration * [1.0, 1.0, 1.5]), 'C_Z'),
    'gyro p': (5.0, lambda r: setattr(r, 'angular_velocity',
                                      r.angular_velocity + [2.0, 0.0, 0.0]), 'gyro'),
    'gyro q': (5.2, lambda r: setattr(r, 'angular_velocity',
                                      r.angular_velocity + [0.0, 30.0, 0.0]), 'gyro'),
    'accelerometer x': (5.4, lambda r: setattr(r, 'linear_acceleration',
                                               r.linear_acceleration + [60.0, 0.0, 0.0]),
                        'accelerometer'),
    'elevator': (5.5, lambda r: setattr(r, 'elevator', r.elevator + 0.4), 'controls'),
}
_KIND = {'airspeed': records.AirData, 'alpha vane': records.AirData,
         'beta vane': records.AirData, 'dynamic pressure': records.DynamicPressure,
         'accelerometer z': records.ImuSample, 'gyro p': records.ImuSample,
         'gyro q': records.ImuSample, 'accelerometer x': records.ImuSample,
         'elevator': records.Controls}


@pytest.mark.slow
def test_single_sample_spikes_in_every_channel_are_gated_out(clean):
    inputs = bag_records(BAG, until=6.0)
    for channel, (at, alter, _) in SPIKES.items():
        alter(next(r for r in inputs if isinstance(r, _KIND[channel]) and _since(r.t) >= at))
    p = pipeline()
    out = run_records(p, inputs)
    health = p.estimator.health
    for channel, (_, _, gate) in SPIKES.items():
        assert health.aid_sources[gate].rejected_count >= 1, channel
    assert health.shifts_accepted == 0 and health.divergences == 0
    # the estimate hardly moves: within 0.01 of the unaltered run, and within the target
    assert [e.t for e in out] == [e.t for e in clean]
    assert np.abs(_states(out)[:, 0] - _states(clean)[:, 0]).max() < 0.01
    assert x_error(out, BAG)[1].max() <= X_TARGET


def _shift_from(inputs, start, kind, alter):
    for record in inputs:
        if isinstance(record, kind) and _since(record.t) >= start:
            alter(record)


@pytest.mark.slow
@pytest.mark.parametrize('timeout_s', [0.2, 0.5])
def test_a_sustained_vane_shift_is_accepted_after_the_configured_time(timeout_s):
    start = 3.0
    inputs = bag_records(BAG, until=6.0)
    offset = math.radians(4.0)
    _shift_from(inputs, start, records.AirData, lambda r: setattr(
        r, 'velocity', records.AirData.from_angles(r.t, r.airspeed, r.alpha + offset,
                                                   r.beta).velocity))
    settings = EstimatorSettings.default().with_changes(rejection_timeout_s=timeout_s)
    p = pipeline(settings)
    out = run_records(p, inputs)
    health = p.estimator.health
    alpha = health.aid_sources['alpha']
    assert alpha.shifts_accepted == 1 and alpha.rejected_count > 5
    accepted = next(e for e in out if 'shift_accepted' in e.flags)
    assert start + timeout_s <= _since(accepted.t) <= start + timeout_s + 0.02
    # from then on the vane is fused again: the estimate follows it (truth + 4 deg)
    later = [e for e in out if e.t > accepted.t + 0.5]
    alpha_true = truth(BAG).at([e.t for e in later])['alpha']
    shift = np.array([e.alpha for e in later]) - alpha_true
    assert abs(np.median(shift) - offset) < math.radians(0.5)
    assert not any(e.rejected.get('alpha') for e in later[-100:])


@pytest.mark.slow
def test_a_sustained_coefficient_shift_is_accepted_not_locked_out():
    """
    A 25 % accelerometer scale shift is rejected, then accepted as a shift, not taken as buffet.

    With the tables taken as exact only the shift logic can take it up; with the tables learned
    (the default, next test) a C_Z scale error is also what a table error looks like, and the
    corrections share it.
    """
    start = 3.0
    inputs = bag_records(BAG, until=6.0)
    _shift_from(inputs, start, records.ImuSample, lambda r: setattr(
        r, 'linear_acceleration', r.linear_acceleration * [1.0, 1.0, 1.25]))
    p = pipeline(EstimatorSettings.default().with_changes(table_corrections='exact'))
    out = run_records(p, inputs)
    health = p.estimator.health
    assert health.aid_sources['C_Z'].shifts_accepted >= 1 and health.divergences == 0
    accepted = next(e for e in out if 'shift_accepted' in e.flags)
    assert _since(accepted.t) >= start + p.estimator.settings.rejection_timeout_s
    later = [e for e in out if e.t > accepted.t + 0.1]
    fused = sum(not e.rejected['C_Z'] for e in later)
    assert fused >= 0.95 * len(later)         # fused again, not gated out for good
    assert abs(later[-1].biases['C_Z']) > 0.05  # the bias took the shift up
    assert all(all_finite(e) and 0.0 <= e.state[0] <= 1.0 for e in out)
    assert max(e.buffet_std['C_Z'] for e in out) < 0.02    # not buffet


@pytest.mark.slow
def test_a_sustained_coefficient_shift_with_learned_tables_is_not_taken_for_buffet():
    start = 3.0
    inputs = bag_records(BAG, until=6.0)
    _shift_from(inputs, start, records.ImuSample, lambda r: setattr(
        r, 'linear_acceleration', r.linear_acceleration * [1.0, 1.0, 1.25]))
    p = pipeline()
    out = run_records(p, inputs)
    assert p.estimator.health.divergences == 0
    assert out[-1].buffet_std['C_Z'] < 0.01
    later = [e for e in out if _since(e.t) > 5.0]
    assert sum(not e.rejected['C_Z'] for e in later) >= 0.95 * len(later)
    assert np.abs(x_error(later, BAG)[1]).max() <= X_TARGET
    assert all(all_finite(e) and 0.0 <= e.state[0] <= 1.0 for e in out)


@pytest.mark.slow
def test_air_data_reversed_during_an_imu_gap_do_not_hold_x_off_after_they_recover():
    """
    Garbage air data early with later stamps during an IMU gap do not hold x off afterwards.

    Found by the property test: the garbage made the reorder window drop the good IMU and air data
    of 0.2 s; the tracker, back from the IMU gap, took the garbage (velocity reversed, α ≈ 172°)
    and rejected the good air data until their sustained shift was accepted 0.5 s later; meanwhile
    a C_Z "shift" had put the garbage into the C_Z bias, which then held x near 0 through the
    pitch-up (x RMSE 0.19 two seconds after the garbage ended).
    """
    start, end = 1.0, 1.25
    inputs = []
    for record in bag_records(BAG, until=5.0):
        if start < _since(record.t) <= end and isinstance(record, (records.ImuSample,
                                                                   records.AirData)):
            if isinstance(record, records.ImuSample) and _since(record.t) <= end - 0.03:
                continue                                   # the IMU's good samples lost
            if isinstance(record, records.AirData):
                record.velocity = -1.25 * record.velocity + [0.0, -90.0, 0.0]
        inputs.append(record)
    p = pipeline()
    out = run_records(p, inputs)
    assert p.estimator.health.aid_sources['alpha'].shifts_accepted >= 1
    t, error = x_error([e for e in out if end + 2.0 <= _since(e.t) <= end + 2.25], BAG)
    assert len(t) >= 40 and np.sqrt(np.mean(error ** 2)) <= X_TARGET
    assert all(all_finite(e) for e in out)


@pytest.mark.slow
def test_a_sustained_density_shift_is_accepted():
    inputs = bag_records(BAG, until=5.0)
    _shift_from(inputs, 3.0, records.DynamicPressure, lambda r: setattr(r, 'pascal',
                                                                        r.pascal * 1.3))
    p = pipeline()
    out = run_records(p, inputs)
    health = p.estimator.health
    assert health.aid_sources['density'].shifts_accepted == 1
    assert health.aid_sources['density'].rejected_count >= 40      # 0.5 s of 100 Hz samples
    late = [e for e in out if _since(e.t) > 4.0]
    assert np.median([e.qbar for e in late]) > 1.25 * np.median([e.qbar for e in out
                                                                 if 2.0 < _since(e.t) < 3.0]) / 1.1


# -- the filter's own guarantees ------------------------------------------------------

@pytest.mark.slow
def test_covariance_stays_symmetric_positive_definite_and_x_in_bounds_under_bad_input():
    inputs = bag_records(BAG)
    rng = np.random.default_rng(7)
    for i in rng.choice(len(inputs), size=300, replace=False):   # spikes everywhere
        record = inputs[i]
        if isinstance(record, records.ImuSample):
            record.linear_acceleration = record.linear_acceleration * rng.uniform(0.3, 3.0)
        elif isinstance(record, records.AirData):
            record.velocity = record.velocity * rng.uniform(0.3, 3.0)
    p = pipeline()
    checked = 0
    for record in inputs:
        for estimate in p.push(record):
            P = p.estimator.flow_filter.P
            assert np.array_equal(P, P.T)
            np.linalg.cholesky(P)
            assert 0.0 <= estimate.state[0] <= 1.0 and all_finite(estimate)
            checked += 1
    assert checked > 2900 and p.estimator.health.divergences == 0


def test_divergence_restarts_the_filter_and_is_reported():
    """
    A 1σ of x beyond its whole range is a divergence, which restarts the filter.

    Made here with an absurd process noise and no air data (predict only), so that the variance
    grows without bound.
    """
    inputs = [r for r in bag_records(BAG, until=4.0)
              if not (isinstance(r, records.AirData) and _since(r.t) > 2.0)]
    settings = EstimatorSettings.default().with_changes(x_process_noise=10.0)
    p = pipeline(settings)
    out = run_records(p, inputs)
    health = p.estimator.health
    assert health.divergences >= 5
    assert 'x 1-sigma' in health.last_divergence and 'above 1' in health.last_divergence
    diverged = [e for e in out if 'diverged' in e.flags]
    assert len(diverged) == health.divergences
    assert all(e.state_std[0] <= 1.0 and all_finite(e) for e in out)
