"""
Faults: an input topic stops and comes back; the node is reset mid-manoeuvre.

The bags are derived from the bundled pitch-up (``pitch_up_60``: α from 8°
to 63° and back between 1.5 and 3.5 s, x from 1 down to 0.07 and up again) by
dropping messages into ``tmp_path`` (BagReader -> BagWriter), and replayed
through the node (real rclpy/Fast DDS, use_sim_time on the bag's /clock, its
/diagnostics recorded into the output bag) and directly through the core.
"""

import math

from aerostate_ros import records
from aerostate_ros.bag import BagReader, BagWriter
from aerostate_ros.bag.start_time import nanoseconds_to_seconds_since_start
from aerostate_ros.replay.direct import load_settings, run_direct
from aerostate_ros.replay.through_node import replay_through_node
from aerostate_ros.ros.estimator_node import EstimatorNode, make_executor
from aerostate_ros.wire.messages import stamp_to_seconds
from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
import pytest
import rclpy
from rclpy.serialization import serialize_message
from robustness_helpers import bag_messages, BAGS, since_start, start_ns, truth, X_TARGET
from std_srvs.srv import Trigger

pytestmark = [pytest.mark.ros, pytest.mark.slow]

BAG = 'pitch_up_60'
GAP = (2.0, 5.0)                    # 3 s, over the manoeuvre
NAME = 'aerostate_estimator'


def derived_bag(path, drop) -> None:
    """
    Write the bundled bag without the messages ``drop(topic, t_s)`` selects.

    ``topic``: the node's (relative) name of the topic, as ``records.TOPIC_*``; ``t_s``: its
    log time in seconds since the bag's start.
    """
    reader = BagReader(BAGS / f'{BAG}.mcap')
    with BagWriter(path, reader.metadata()) as writer:
        for topic, time_ns, msg in reader.messages():
            if not drop(topic[1:], nanoseconds_to_seconds_since_start(time_ns, start_ns(BAG))):
                writer.write(topic, msg, time_ns)


def _since(t):
    """Seconds since the bag's start of stamps ``t``: the windows here count from it."""
    return since_start(BAG, t)


def in_gap(t_s: float) -> bool:
    """``t_s``: seconds since the bag's start."""
    return GAP[0] < t_s < GAP[1]


def diagnostics(out_bag) -> list:
    """(s since the bag's start, {status name without the node prefix: status}) of /diagnostics."""
    out = []
    for _, _, msg in BagReader(out_bag).messages('/diagnostics'):
        out.append((_since(stamp_to_seconds(msg.header.stamp)),
                    {s.name.split(': ', 1)[1]: s for s in msg.status}))
    return out


def x_rmse(estimates, start, stop) -> float:
    window = [e for e in estimates if start <= _since(e.t) <= stop]
    assert len(window) >= 50
    t = np.array([e.t for e in window])
    error = np.array([e.state[0] for e in window]) - truth(BAG).at(t)['x']
    return float(np.sqrt(np.mean(error ** 2)))


@pytest.fixture(scope='module')
def settings():
    return load_settings()


def test_air_data_stop_means_stale_and_predict_only_then_recovery(tmp_path, settings):
    bag = tmp_path / 'air_gap.mcap'
    derived_bag(bag, lambda topic, t: topic in (records.TOPIC_AIR_DATA,
                                                records.TOPIC_DYNAMIC_PRESSURE) and in_gap(t))
    out = tmp_path / 'out.mcap'
    node = replay_through_node(bag, out, settings, smooth=False, progress=False)
    direct = run_direct(bag, settings, smooth=False)
    assert [e.t for e in node.estimates] == [e.t for e in direct.estimates]

    timeout = settings.air_data_timeout_s
    during = [e for e in node.estimates if GAP[0] + timeout + 0.02 < _since(e.t) < GAP[1]]
    assert len(during) > 500                                  # the IMU drives the output on
    assert all('air_data' in e.stale and 'predict_only' in e.flags for e in during)
    assert all(not any(n in e.innovations for n in settings.fused_coefficients) or
               e.innovations == during[0].innovations for e in during)
    after = [e for e in node.estimates if _since(e.t) > GAP[1] + 0.05]
    assert after and not any('predict_only' in e.flags for e in after)
    assert node.health.predict_only.stale_air_data >= len(during)

    statuses = diagnostics(out)
    in_gap_reports = [(t, s) for t, s in statuses if GAP[0] + 0.5 < t < GAP[1]]
    assert len(in_gap_reports) >= 2
    for _, s in in_gap_reports:
        assert s['input air_data'].level == DiagnosticStatus.STALE
        assert s['input air_data'].message.startswith('no data for')
        assert s['filter'].level == DiagnosticStatus.WARN
        assert 'predicting only: air data stale' in s['filter'].message
        assert s['input imu'].level == DiagnosticStatus.OK
    later = [s for t, s in statuses if t > GAP[1] + 1.5]
    assert later and all(s['input air_data'].level == DiagnosticStatus.OK for s in later)
    assert all(s['filter'].level == DiagnosticStatus.OK for s in later)
    # back within the accuracy target within 2 s of data
    assert x_rmse(node.estimates, GAP[1] + 2.0, GAP[1] + 4.0) <= X_TARGET


def test_imu_stop_means_stale_and_no_output_then_recovery(tmp_path, settings):
    bag = tmp_path / 'imu_gap.mcap'
    derived_bag(bag, lambda topic, t: topic == records.TOPIC_IMU and in_gap(t))
    out = tmp_path / 'out.mcap'
    node = replay_through_node(bag, out, settings, smooth=False, progress=False)
    direct = run_direct(bag, settings, smooth=False)
    assert [e.t for e in node.estimates] == [e.t for e in direct.estimates]
    assert not [e for e in node.estimates if in_gap(_since(e.t))]       # no IMU, no estimate
    after = [e for e in node.estimates if _since(e.t) > GAP[1]]
    assert len(after) > 1000 and all(math.isfinite(e.state[0]) for e in after)

    statuses = diagnostics(out)
    in_gap_reports = [s for t, s in statuses if GAP[0] + 0.5 < t < GAP[1]]
    assert len(in_gap_reports) >= 2
    for s in in_gap_reports:
        assert s['input imu'].level == DiagnosticStatus.STALE
        assert s['filter'].level == DiagnosticStatus.STALE
        assert s['filter'].message.startswith('no estimate for')
        assert s['input air_data'].level == DiagnosticStatus.OK
    later = [s for t, s in statuses if t > GAP[1] + 1.5]
    assert later and all(s['input imu'].level == DiagnosticStatus.OK for s in later)
    assert x_rmse(node.estimates, GAP[1] + 2.0, GAP[1] + 4.0) <= X_TARGET


RESET_AT_S = 2.25       # α ≈ 57° and rising, x ≈ 0.46 and falling fast


def test_reset_mid_manoeuvre_reinitialises_and_reconverges(ros_context):
    estimates = []
    node = EstimatorNode(context=ros_context, on_estimate=estimates.append)
    caller = rclpy.create_node('reset_caller', context=ros_context)
    executor = make_executor(ros_context)
    for n in (node, caller):
        executor.add_node(n)
    try:
        client = caller.create_client(Trigger, f'/{NAME}/reset')
        for _ in range(200):
            if client.service_is_ready():
                break
            executor.spin_once(timeout_sec=0.05)
        callbacks = {sub.topic_name.lstrip('/'): sub.callback for sub in node.subscriptions}
        messages = bag_messages(BAG, until=10.0)
        before = [m for m in messages
                  if _since(stamp_to_seconds(m[1].header.stamp)) <= RESET_AT_S]
        for topic, msg in before:
            callbacks[topic](serialize_message(msg))   # raw subscriptions: CDR bytes
        count = len(estimates)
        assert node.estimator.health.initialized
        future = client.call_async(Trigger.Request())
        for _ in range(200):
            if future.done():
                break
            executor.spin_once(timeout_sec=0.05)
        assert future.result().success
        assert node.estimator.health.resets == 1 and not node.estimator.health.initialized
        for topic, msg in messages[len(before):]:
            callbacks[topic](serialize_message(msg))   # raw subscriptions: CDR bytes
    finally:
        for n in (node, caller):
            executor.remove_node(n)
            n.destroy_node()
        executor.shutdown()
    after = estimates[count:]
    first = after[0]
    assert _since(first.t) - RESET_AT_S < 0.02                   # from the next valid data
    errors = {f'{a:g}-{b:g} s': x_rmse(after, RESET_AT_S + a, RESET_AT_S + b)
              for a, b in ((0.0, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 3.0))}
    print(f'\nx RMSE after a reset at {RESET_AT_S} s: {errors}')
    assert errors['2-3 s'] <= X_TARGET
