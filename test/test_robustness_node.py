"""
What the node says about bad input: /diagnostics per reason and state, log lines, outputs.

A real EstimatorNode in a real Context; its subscription callbacks are fed
the bundled pitch-up bag's messages (some altered), and a subscriber node
receives, for real, its /diagnostics and coefficient topics.
"""

import copy
import math
import struct

from aerostate_ros import records
from aerostate_ros.inputs import BY_DEFAULT_TOPIC
from aerostate_ros.ros.estimator_node import TOPIC_COEFFICIENTS, TOPIC_COEFFICIENTS_MEASURED
from aerostate_ros.wire.cdr import imu_from_cdr, NotCdr
from aerostate_ros.wire.messages import coefficients_from_msg, seconds_to_stamp, stamp_to_seconds
from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from robustness_helpers import bag_messages, pipeline, since_start

pytestmark = pytest.mark.ros

BAG = 'pitch_up_60'


def values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


def _since_start(msg):
    """Return a message's stamp in seconds since the bag's start (the windows count from it)."""
    return since_start(BAG, stamp_to_seconds(msg.header.stamp))


def test_rejections_are_on_diagnostics_per_input_and_reason(harness):
    # sim time without /clock: the node's clock stands still, so no input goes stale (on the
    # wall clock the IMU's 0.05 s can pass before the report on a busy machine: STALE then)
    r = harness(Parameter('use_sim_time', value=True))
    messages = bag_messages(BAG, until=2.0)
    r.feed(messages[:400])
    imu = next(m for t, m in messages[400:] if t == records.TOPIC_IMU)
    air = next(m for t, m in messages[400:] if t == records.TOPIC_AIR_DATA)
    bad = []
    for value in (math.nan, math.inf):
        m = copy.deepcopy(imu)
        m.linear_acceleration.z = value
        bad.append((records.TOPIC_IMU, m))
    frame = copy.deepcopy(air)
    frame.header.frame_id = 'odom'
    bad.append((records.TOPIC_AIR_DATA, frame))
    since = len(r.received['/diagnostics'])
    r.feed(bad + messages[400:])
    statuses = r.statuses()
    imu_values = values(statuses['input imu'])
    assert imu_values['dropped_non_finite'] == '2' and imu_values['dropped'] == '2'
    assert values(statuses['input air_data'])['dropped_unknown_frame'] == '1'
    assert 'odom' in values(statuses['input air_data'])['last_problem']
    warned = [s for s in r.reports('input imu', since) if s.level == DiagnosticStatus.WARN]
    assert len(warned) == 1 and '2 dropped' in warned[0].message
    assert r.node.dropped_counts()[records.TOPIC_IMU] == {'non_finite': 2}


def test_measured_coefficients_are_finite_and_diagnostics_say_which_are_measured(harness):
    r = harness()
    r.feed(bag_messages(BAG, until=1.0))
    model = [coefficients_from_msg(m).values for m in r.received[TOPIC_COEFFICIENTS]]
    measured = [coefficients_from_msg(m).values
                for m in r.received[TOPIC_COEFFICIENTS_MEASURED]]
    assert len(measured) == len(model) > 150
    assert all(math.isfinite(v) for row in measured for v in row)
    assert all(m[0] == c[0] for m, c in zip(measured, model))     # C_X: the model's value
    assert values(r.statuses()['filter'])['measured'] == 'C_Y C_Z C_l C_m C_n'


def test_low_dynamic_pressure_is_a_warning_and_a_log_line(harness, capfd):
    # the filter's STALE (no estimate within imu_timeout_s on the node's wall clock) would
    # stand in for the WARN on a busy machine: the reports come after the last input
    r = harness(Parameter('imu_timeout_s', value=60.0))
    messages = bag_messages(BAG, until=1.5)
    for topic, msg in messages:
        if _since_start(msg) > 0.8:
            if topic == records.TOPIC_AIR_DATA:
                lin = msg.twist.twist.linear
                lin.x, lin.y, lin.z = lin.x * 0.05, lin.y * 0.05, lin.z * 0.05
            elif topic == records.TOPIC_DYNAMIC_PRESSURE:
                msg.fluid_pressure *= 0.0025
    r.feed(messages)
    status = r.statuses()['filter']
    assert status.level == DiagnosticStatus.WARN
    assert 'predicting only: dynamic pressure below 100 Pa' in status.message
    assert int(values(status)['predict_only_low_dynamic_pressure']) > 100
    assert 'dynamic pressure below 100 Pa: predicting only' in capfd.readouterr().err
    # no step since that report: the condition is still in force
    again = r.statuses()['filter']
    assert again.level == DiagnosticStatus.WARN
    assert again.message == ('predicting only: dynamic pressure below 100 Pa '
                             '(no step since the last report)')


def test_a_sustained_shift_is_a_warning_and_a_log_line(harness, capfd):
    r = harness(Parameter('rejection_timeout_s', value=0.2))
    messages = bag_messages(BAG, until=1.5)
    for topic, msg in messages:
        if topic == records.TOPIC_AIR_DATA and _since_start(msg) > 0.8:
            lin = msg.twist.twist.linear
            angle = math.atan2(lin.z, lin.x) + math.radians(5.0)
            speed = math.hypot(lin.x, lin.z)
            lin.x, lin.z = speed * math.cos(angle), speed * math.sin(angle)
    since = len(r.received['/diagnostics'])
    r.feed(messages)
    assert values(r.statuses()['measurement alpha'])['shifts_accepted'] == '1'
    warned = [s for s in r.reports('measurement alpha', since)
              if s.level == DiagnosticStatus.WARN and 'sustained shift accepted' in s.message]
    assert len(warned) == 1
    assert 'was accepted as a sustained shift' in capfd.readouterr().err


def test_a_divergence_is_an_error_with_a_log_line(harness, capfd):
    """The variance of x grows without bound with an absurd process noise and no air data."""
    r = harness(Parameter('x_process_noise', value=10.0))
    messages = [(t, m) for t, m in bag_messages(BAG, until=1.5)
                if not (t == records.TOPIC_AIR_DATA and _since_start(m) > 1.0)]
    since = len(r.received['/diagnostics'])
    r.feed(messages)
    assert int(values(r.statuses()['filter'])['divergences']) >= 1
    errors = [s for s in r.reports('filter', since) if s.level == DiagnosticStatus.ERROR]
    assert errors and all(s.message.startswith('diverged') and 'x 1-sigma' in s.message
                          for s in errors)
    err = capfd.readouterr().err
    assert '[ERROR]' in err and 'filter diverged' in err
    assert r.node.withheld == 0


def test_alpha_beyond_the_tables_is_a_warning(harness):
    # C_l alone: the steady 1 g of this made-up flight at 95 deg does not fit the model's C_Z
    r = harness(Parameter('fused_coefficients', value=['C_l']))
    messages = bag_messages(BAG, until=1.5)
    for topic, msg in messages:
        if topic == records.TOPIC_AIR_DATA:
            lin = msg.twist.twist.linear
            speed = math.sqrt(lin.x ** 2 + lin.y ** 2 + lin.z ** 2)
            lin.x, lin.y, lin.z = speed * math.cos(math.radians(95.0)), 0.0, \
                speed * math.sin(math.radians(95.0))
        elif topic == records.TOPIC_IMU:
            msg.angular_velocity.x = msg.angular_velocity.y = msg.angular_velocity.z = 0.0
            msg.linear_acceleration.x, msg.linear_acceleration.y = 0.0, 0.0
            msg.linear_acceleration.z = -9.81
    r.feed(messages[:300])          # the angular-acceleration fit fills: nothing measured yet
    r.statuses()
    since = len(r.received['/diagnostics'])
    r.feed(messages[300:])
    status = r.statuses()['filter']
    assert int(values(status)['clamped_alpha_steps']) == r.node.estimator.health.estimates
    assert any(s.level == DiagnosticStatus.WARN
               and "alpha outside the model's range: clamped" in s.message
               for s in r.reports('filter', since))


def _xcdr2_imu(msg) -> bytes:
    """
    Return an Imu as plain XCDR2 (encapsulation 0x0007; 8-byte values aligned to 4, not 8).

    An encoding rclpy reads and imu_from_cdr leaves to it.
    """
    frame = msg.header.frame_id.encode() + b'\0'
    body = struct.pack('<iII', msg.header.stamp.sec, msg.header.stamp.nanosec, len(frame)) + frame
    body += bytes(-len(body) % 4)
    q, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
    body += struct.pack('<37d', q.x, q.y, q.z, q.w, *msg.orientation_covariance, w.x, w.y, w.z,
                        *msg.angular_velocity_covariance, a.x, a.y, a.z,
                        *msg.linear_acceleration_covariance)
    return b'\x00\x07\x00\x00' + body


def test_inputs_in_another_cdr_encoding_give_the_same_estimates(harness):
    """The raw subscriptions read plain CDR themselves and hand anything else to rclpy."""
    r = harness()
    messages = bag_messages(BAG, until=1.0)
    imu = next(msg for topic, msg in messages if topic == records.TOPIC_IMU)
    with pytest.raises(NotCdr):
        imu_from_cdr(_xcdr2_imu(imu))
    for i, (topic, msg) in enumerate(messages):
        r.callbacks[topic](_xcdr2_imu(msg) if topic == records.TOPIC_IMU
                           else serialize_message(msg))
        if i % 8 == 7:
            r.drain()
    r.node.finish()
    r.drain()
    reference = pipeline()
    expected = [e for topic, msg in messages
                for e in reference.push_message(BY_DEFAULT_TOPIC[topic], msg)]
    expected += reference.finish()
    published = r.received[TOPIC_COEFFICIENTS]
    assert len(published) == len(expected) > 150
    assert all(v == 0 for d in r.node.dropped_counts().values() for v in d.values())
    assert [stamp_to_seconds(m.header.stamp) for m in published] == \
        [stamp_to_seconds(seconds_to_stamp(e.t)) for e in expected]
    assert all(np.array_equal(coefficients_from_msg(m).values, e.coefficients)
               for m, e in zip(published, expected))
