"""
The node under load: input loss on /diagnostics, a storm of reset calls, QoS the ROS way.

Real rclpy and Fast DDS throughout: an in-process EstimatorNode (its
callbacks fed directly where the loss must be exact), or the ``estimator``
executable with a publisher faster than it can follow.
"""

import contextlib
import itertools
import os
import signal
import subprocess
import sys
import time

from aerostate_ros import records
from aerostate_ros.wire.messages import imu_to_msg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    qos_profile_sensor_data,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.serialization import serialize_message
from robustness_helpers import bag_messages
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

pytestmark = pytest.mark.ros

BAG = 'pitch_up_60'
TIMEOUT_S = 30.0


def values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


# -- input loss ---------------------------------------------------------------------

def test_no_loss_no_warning_and_messages_missing_by_their_stamps_are_counted(harness):
    # sim time without /clock: the node's clock stands still, so no input goes stale
    r = harness(Parameter('use_sim_time', value=True), topics=False)
    messages = [(t, serialize_message(m)) for t, m in bag_messages(BAG, until=3.0)]
    clean, rest = messages[:600], messages[600:]
    for topic, data in clean:
        r.callbacks[topic](data)
    statuses = r.statuses()
    imu = values(statuses['input imu'])
    assert statuses['input imu'].level == DiagnosticStatus.OK, statuses['input imu'].message
    # learned from the stamps: a low quantile of their intervals, a little above 200 Hz with
    # the bag's stamp jitter
    assert imu['missing'] == '0' and 200.0 <= float(imu['expected_rate_hz']) <= 230.0
    # every third IMU message and every other control message do not arrive
    kept, lost = [], {'imu': 0, 'control_surfaces': 0}
    seen = {'imu': 0, 'control_surfaces': 0}
    for topic, data in rest:
        if topic in seen:
            seen[topic] += 1
            if seen[topic] % (3 if topic == 'imu' else 2) == 0:
                lost[topic] += 1
                continue
        kept.append((topic, data))
    for topic, data in kept:
        r.callbacks[topic](data)
    statuses = r.statuses()
    for topic in lost:
        status = statuses[f'input {topic}']
        v = values(status)
        assert status.level == DiagnosticStatus.WARN, (topic, status.message)
        assert 'missing by the stamps' in status.message
        # the last one lost (if the stream ends on one) leaves no gap to see
        assert lost[topic] - 1 <= int(v['missing']) <= lost[topic], (topic, v)
        assert float(v['loss_fraction']) > 0.3
    assert statuses['input air_data'].level == DiagnosticStatus.OK


def test_input_loss_warning_threshold_is_a_parameter(harness):
    r = harness(Parameter('use_sim_time', value=True), Parameter('input_loss_warn', value=0.5),
                topics=False)
    messages = [(t, serialize_message(m)) for t, m in bag_messages(BAG, until=2.0)]
    imu = 0
    for topic, data in messages:
        if topic == 'imu':
            imu += 1
            if imu % 4 == 0:                 # a quarter lost: below 0.5
                continue
        r.callbacks[topic](data)
    status = r.statuses()['input imu']
    assert status.level == DiagnosticStatus.OK and int(values(status)['missing']) > 50


@contextlib.contextmanager
def running_estimator(ros_context, *parameters):
    """
    Run the ``estimator`` executable in a namespace of its own, with a probe node beside it.

    Yields ``(process, probe node, executor, namespace)`` once the node's
    ``~/reset`` service is up; on exit stops the executable with a Ctrl-C and
    asserts it exited 0.
    """
    namespace = f'/load{os.getpid()}_{next(_RUNS)}'
    arguments = ['--ros-args', '-r', f'__ns:={namespace}']
    for parameter in parameters:
        arguments += ['-p', parameter]
    proc = subprocess.Popen(
        [sys.executable, '-c', 'import sys; from aerostate_ros.ros import estimator_main; '
                               'sys.exit(estimator_main())', *arguments],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    probe = rclpy.create_node('load_probe', namespace=namespace, context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(probe)
    try:
        client = probe.create_client(Trigger, 'aerostate_estimator/reset')
        assert client.wait_for_service(timeout_sec=60.0), 'the node did not come up'
        probe.destroy_client(client)
        yield proc, probe, executor, namespace
    finally:
        executor.remove_node(probe)
        executor.shutdown()
        probe.destroy_node()
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0


_RUNS = itertools.count()


def test_an_imu_faster_than_the_node_is_shed_and_that_shows_on_diagnostics(ros_context):
    """
    Publish 5 kHz IMU for 2 s to the real executable (the issue's overload).

    Whatever this machine manages, what the node did not get it reports
    missing, as a lower bound (``imu_expected_rate_hz`` 5000: a node that
    takes one message in ten sees no two in a row to learn the rate from),
    and a period that lost more than ``input_loss_warn`` warns. A stall
    longer than ``max_stamp_jump_s`` (the node's start on a busy machine)
    loses a gap that is not counted, so how much is counted depends on the
    machine; what must hold does not.
    """
    with running_estimator(ros_context, 'imu_expected_rate_hz:=5000.0') as running:
        proc, probe, executor, namespace = running
        pub = probe.create_publisher(Imu, 'imu', QoSProfile(depth=10))
        reports = []
        own = f'{namespace}/aerostate_estimator'
        probe.create_subscription(
            DiagnosticArray, '/diagnostics',
            lambda m: reports.append(m) if m.status[0].hardware_id == own else None, 10)
        while not pub.get_subscription_count():
            executor.spin_once(timeout_sec=0.05)
        rate_hz, sent = 5000.0, 10_000
        start = time.monotonic()
        for k in range(sent):
            sample = records.ImuSample(k / rate_hz, np.zeros(3), np.array([0.0, 0.0, -9.81]))
            pub.publish(serialize_message(imu_to_msg(sample)))
            while time.monotonic() < start + (k + 1) / rate_hz:
                pass
        elapsed = time.monotonic() - start
        count = len(reports)
        deadline = time.monotonic() + 20.0
        while len(reports) < count + 2 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert proc.poll() is None
        imu = [s for m in reports for s in m.status if s.name.endswith(': input imu')]
        last = values(imu[-1])
        received, missing = int(last['received']), int(last['missing'])
        print(f'sent {sent} in {elapsed:.2f} s, received {received}, missing {missing}')
        # never more missing than did not arrive: a lower bound (gaps beyond
        # max_stamp_jump_s, which a stalled node also makes, are not counted)
        assert received + missing <= sent
        periods = [(s, values(s)) for s in imu]
        over = [(s, v) for s, v in periods if float(v['loss_fraction']) > float(v['loss_warn'])]
        for s, v in over:          # a period that lost more than input_loss_warn says so
            assert s.level in (DiagnosticStatus.WARN, DiagnosticStatus.STALE), s.message
            if s.level == DiagnosticStatus.WARN and v['rate_problem'] == 'none':
                assert 'missing by the stamps' in s.message, s.message
        # the periods share the count out: more than input_loss_warn missing in all is more
        # in one of them at least (whether the machine lets the node fall behind or not)
        if missing > float(last['loss_warn']) * (received + missing):
            assert over


# -- a storm of reset calls -----------------------------------------------------------

# rclpy's default service QoS keeps 10: a client with more calls in flight than
# its own depth loses replies (or requests) of any server, so these clients keep 100.
CLIENT_QOS = QoSProfile(depth=100)


def test_a_hundred_concurrent_resets_are_all_answered(harness):
    """Call ``~/reset`` 100 times at once in-process (20 clients, 5 calls in flight each)."""
    r = harness(topics=False)
    for topic, msg in bag_messages(BAG, until=0.5):
        r.callbacks[topic](serialize_message(msg))
    assert r.node.estimator.health.initialized
    service = r.node.get_fully_qualified_name() + '/reset'
    clients = [r.tester.create_client(Trigger, service, qos_profile=CLIENT_QOS)
               for _ in range(20)]
    r.spin_until(lambda: all(c.service_is_ready() for c in clients), 'service')
    futures = [c.call_async(Trigger.Request()) for c in clients for _ in range(5)]
    r.spin_until(lambda: all(f.done() for f in futures), 'every reply')
    replies = [f.result() for f in futures]
    assert all(reply.success for reply in replies)
    messages = {reply.message.split(';')[0] for reply in replies}
    assert messages == {'estimator reset', 'already reset'}
    # one reset: the calls before the next input are the same request
    assert r.node.estimator.health.resets == 1
    for topic, msg in bag_messages(BAG, until=1.0)[200:]:
        r.callbacks[topic](serialize_message(msg))
    assert r.node.estimator.health.initialized
    futures = [clients[0].call_async(Trigger.Request()) for _ in range(3)]
    r.spin_until(lambda: all(f.done() for f in futures), 'replies')
    assert r.node.estimator.health.resets == 2


def test_resets_from_another_process_are_all_answered(ros_context):
    """Call the real executable's ``~/reset`` 100 times at once from another process."""
    with running_estimator(ros_context) as (proc, probe, executor, namespace):
        clients = [probe.create_client(Trigger, 'aerostate_estimator/reset',
                                       qos_profile=CLIENT_QOS) for _ in range(20)]
        for client in clients:
            assert client.wait_for_service(timeout_sec=TIMEOUT_S)
        futures = [c.call_async(Trigger.Request()) for c in clients for _ in range(5)]
        deadline = time.monotonic() + TIMEOUT_S
        while not all(f.done() for f in futures) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        answered = [f.result() for f in futures if f.done()]
        assert len(answered) == len(futures), f'{len(answered)} of {len(futures)} answered'
        # no input since start: every call is answered, none resets a filter twice
        assert all(reply.success for reply in answered)
        assert proc.poll() is None


# -- QoS ---------------------------------------------------------------------------

def _info(node, topic, kind):
    get = node.get_subscriptions_info_by_topic if kind == 'sub' else \
        node.get_publishers_info_by_topic
    infos = [i for i in get(topic) if i.node_name == 'aerostate_estimator']
    assert len(infos) == 1, infos
    return infos[0].qos_profile


def test_default_qos_follows_rep_2003(harness):
    r = harness(topics=False, namespace='/qos_default')
    for topic in ('air_data', 'air_data/dynamic_pressure', 'imu', 'control_surfaces'):
        qos = _info(r.tester, f'/qos_default/{topic}', 'sub')
        assert qos.reliability == ReliabilityPolicy.BEST_EFFORT, topic
        assert qos.durability == DurabilityPolicy.VOLATILE, topic
    for topic in ('aero/coefficients', 'aero/coefficients_measured', 'aero/flow_state'):
        assert _info(r.tester, f'/qos_default/{topic}', 'pub').reliability == \
            ReliabilityPolicy.RELIABLE
    imu = [s for s in r.node.subscriptions if s.topic_name.endswith('/imu')][0]
    assert imu.qos_profile.depth == 5 and imu.qos_profile.history == HistoryPolicy.KEEP_LAST


def test_qos_overrides_parameters_set_input_and_output_qos(harness):
    r = harness(Parameter('qos_overrides./qos/imu.subscription.reliability', value='reliable'),
                Parameter('qos_overrides./qos/imu.subscription.depth', value=200),
                Parameter('qos_overrides./qos/aero/coefficients.publisher.depth', value=50),
                Parameter('qos_overrides./qos/aero/flow_state.publisher.reliability',
                          value='best_effort'),
                namespace='/qos', topics=False)
    imu = [s for s in r.node.subscriptions if s.topic_name == '/qos/imu'][0]
    assert imu.qos_profile.depth == 200
    assert imu.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    assert _info(r.tester, '/qos/imu', 'sub').reliability == ReliabilityPolicy.RELIABLE
    assert _info(r.tester, '/qos/air_data', 'sub').reliability == ReliabilityPolicy.BEST_EFFORT
    assert _info(r.tester, '/qos/aero/flow_state', 'pub').reliability == \
        ReliabilityPolicy.BEST_EFFORT
    coefficients = [p for p in r.node.publishers if p.topic_name == '/qos/aero/coefficients']
    assert coefficients[0].qos_profile.depth == 50
    # only where overridden: the packaged profiles stay as they are
    assert _info(r.tester, '/qos/aero/coefficients_measured', 'pub').reliability == \
        ReliabilityPolicy.RELIABLE
    assert qos_profile_sensor_data.depth == 5
    assert qos_profile_sensor_data.reliability == ReliabilityPolicy.BEST_EFFORT
    # the overrides are read-only parameters of the node, as rclpy declares them
    described = r.node.describe_parameter('qos_overrides./qos/imu.subscription.depth')
    assert described.read_only
