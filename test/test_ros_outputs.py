"""
The outputs a ground station plots and screens: air data with 1σ, per-sample flags, quasi-steady.

A real EstimatorNode fed a bundled bag through its raw callbacks; a
subscriber of another node decodes ``aero/air_data``, ``aero/flags`` and
``aero/coefficients_quasi_steady`` received over Fast DDS and compares them
with the estimates of the same messages run through the core directly (the
direct replay's path). The σ of α̇ and β̇ (the air-data tracker's covariance
carried through the kinematic relation) is checked against finite
differences and a Monte Carlo spread.
"""

import math

from aerostate_ros.estimation import EstimatorSettings
from aerostate_ros.inputs import BY_DEFAULT_TOPIC
from aerostate_ros.ros.estimator_node import (
    AIR_DATA_NAMES,
    FIXED_FLAG_NAMES,
    flag_names,
    OUTPUT_TOPICS,
    TOPIC_AIR_DATA_ESTIMATE,
    TOPIC_COEFFICIENTS_QUASI_STEADY,
    TOPIC_FLAGS,
)
import numpy as np
import pytest
from robustness_helpers import bag_messages, pipeline, since_start

BAG = 'pitch_up_60'


def _direct(messages):
    """Return the estimates of ``messages`` through the core alone, as the direct replay does."""
    core = pipeline()
    out = []
    for topic, msg in messages:
        out += core.push_message(BY_DEFAULT_TOPIC[topic], msg)
    return out + core.finish()


def _stamp_s(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


@pytest.mark.ros
def test_a_subscriber_decodes_air_data_flags_and_quasi_steady_as_the_direct_replay_has_them(
        harness):
    # an air-data gap longer than its timeout: the filter predicts only, air data stale
    messages = [(topic, msg) for topic, msg in bag_messages(BAG, until=2.0)
                if not (topic == 'air_data' and 1.0 < since_start(BAG, _stamp_s(msg)) < 1.5)]
    h = harness()
    assert {TOPIC_AIR_DATA_ESTIMATE, TOPIC_FLAGS, TOPIC_COEFFICIENTS_QUASI_STEADY} <= set(
        OUTPUT_TOPICS)
    h.feed(messages)
    h.node.finish()
    h.drain()
    h.spin_until(lambda: all(len(h.received[t]) == h.node.published[t] for t in (
        TOPIC_AIR_DATA_ESTIMATE, TOPIC_FLAGS, TOPIC_COEFFICIENTS_QUASI_STEADY)), 'outputs')
    direct = _direct(messages)
    air, flags = h.received[TOPIC_AIR_DATA_ESTIMATE], h.received[TOPIC_FLAGS]
    quasi = h.received[TOPIC_COEFFICIENTS_QUASI_STEADY]
    assert len(direct) == len(air) == len(flags) == len(quasi) > 300
    names = flag_names(EstimatorSettings.default())
    imu_stamps = {_stamp_s(msg): (msg.header.stamp.sec, msg.header.stamp.nanosec)
                  for topic, msg in messages if topic == 'imu'}
    assert names[:len(FIXED_FLAG_NAMES)] == FIXED_FLAG_NAMES
    seen = set()
    for estimate, a, f, q in zip(direct, air, flags, quasi):
        for msg in (a, f, q):       # the IMU message's stamp, exactly
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == imu_stamps[estimate.t]
        assert tuple(a.name) == AIR_DATA_NAMES and len(a.velocity) == 0
        fields = ('alpha', 'beta', 'airspeed', 'qbar', 'alpha_dot', 'beta_dot')
        values = [getattr(estimate, name) for name in fields]
        sigma = [estimate.air_data_std[name] for name in fields]
        assert list(a.position) == values and list(a.effort) == sigma
        assert all(s > 0.0 for s in sigma)
        assert tuple(f.name) == names and set(f.position) <= {0.0, 1.0}
        on = {name for name, v in zip(f.name, f.position) if v}
        expected = set(estimate.flags) | {f'stale_{n}' for n in estimate.stale} | {
            f'rejected_{n}' for n, r in estimate.rejected.items() if r}
        assert on == expected and expected <= set(names), estimate.t
        seen |= on
        wrench = q.wrench
        assert [wrench.force.x, wrench.force.y, wrench.force.z, wrench.torque.x,
                wrench.torque.y, wrench.torque.z] == list(estimate.quasi_steady)
    assert {'predict_only', 'stale_air_data'} <= seen


def _tracker_in_flight():
    """Return a tracker started on the bundled bag's air data and IMU, run for a second."""
    settings = EstimatorSettings.default()
    core = pipeline(settings)
    for topic, msg in bag_messages(BAG, until=1.0):
        core.push_message(BY_DEFAULT_TOPIC[topic], msg)
    tracker = core.estimator._tracker
    assert tracker.initialized
    return tracker, settings


def _motion(tracker, x, rates, force):
    saved = tracker._kf.x.copy()
    tracker._kf.x = np.asarray(x, dtype=float)
    try:
        return np.array(tracker.motion(rates, force))
    finally:
        tracker._kf.x = saved


def test_air_data_sigma_is_the_trackers_covariance_through_the_kinematic_relation():
    tracker, settings = _tracker_in_flight()
    rates, force = (0.05, 0.3, -0.02), (1.5, 0.4, -14.0)
    x = tracker._kf.x.copy()
    accel, gyro = settings.accel_noise_mps2, settings.gyro_noise_radps
    sigma = np.array(tracker.motion_std(rates, force, accel, gyro))
    # the same propagation with the Jacobian taken by central differences
    eps = 1e-6
    J = np.empty((5, 6))
    for i in range(6):
        step = np.zeros(6)
        step[i] = eps
        J[:, i] = (_motion(tracker, x + step, rates, force)
                   - _motion(tracker, x - step, rates, force)) / (2 * eps)
    J_f, J_w = np.empty((5, 3)), np.empty((5, 3))
    for i in range(3):
        step = np.zeros(3)
        step[i] = eps
        J_f[:, i] = (_motion(tracker, x, rates, np.add(force, step))
                     - _motion(tracker, x, rates, np.subtract(force, step))) / (2 * eps)
        J_w[:, i] = (_motion(tracker, x, np.add(rates, step), force)
                     - _motion(tracker, x, np.subtract(rates, step), force)) / (2 * eps)
    J_f[:3] = J_w[:3] = 0.0     # V, α, β are the state's: sensor noise enters the rates only
    cov = (J @ tracker._kf.P @ J.T + accel ** 2 * J_f @ J_f.T + gyro ** 2 * J_w @ J_w.T)
    assert sigma == pytest.approx(np.sqrt(np.diag(cov)), rel=1e-5)
    # and the linearization holds over the spread: a Monte Carlo of the state and sensors
    rng = np.random.default_rng(7)
    draws = rng.multivariate_normal(x, tracker._kf.P, size=4000)
    spread = np.array([_motion(tracker, d, rng.normal(rates, gyro),
                               rng.normal(force, accel)) for d in draws])
    assert np.std(spread, axis=0) == pytest.approx(sigma, rel=0.06)
    assert math.degrees(sigma[3]) < 5.0     # α̇ to a few °/s: usable, not noise


def test_flag_names_are_fixed_first_then_each_input_and_measurement():
    settings = EstimatorSettings.default()
    names = flag_names(settings)
    assert len(set(names)) == len(names)
    assert names[:len(FIXED_FLAG_NAMES)] == FIXED_FLAG_NAMES
    assert {'predict_only', 'alpha_clamped', 'beta_clamped', 'stale_air_data',
            'rejected_alpha'} <= set(FIXED_FLAG_NAMES)
    assert names[len(FIXED_FLAG_NAMES):] == tuple(
        f'rejected_{c}' for c in settings.fused_coefficients)
