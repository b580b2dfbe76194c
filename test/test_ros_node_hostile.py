"""
The live node under hostile input: malformed CDR, stamps at the ends of the time type.

Also online tau1, tau2 across a jump of the time line. A real EstimatorNode
in a real Context, fed through its subscription callbacks (the raw CDR
bytes, as the executor hands them over) and heard by a real subscriber; the
live-node fuzz runs the ``estimator`` executable itself
(``benchmarks/node_fuzz.py``).
"""

import copy
import importlib.util
import json
import math
import os
import random
import signal
import struct
import subprocess
import sys
import time

from aerostate_ros import records
from aerostate_ros.errors import InvalidInput
from aerostate_ros.estimation import EstimatorSettings
from aerostate_ros.estimation.filter import TIME_CONSTANT_RANGE_CV
from aerostate_ros.inputs import BY_DEFAULT_TOPIC
from aerostate_ros.model.base import Inputs
from aerostate_ros.ros.estimator_node import EstimatorNode, make_executor
from aerostate_ros.wire.cdr import clock_to_cdr, coefficients_to_cdr, flow_state_to_cdr
from aerostate_ros.wire.fields import stamp_parts, STAMP_SEC_MAX, STAMP_SEC_MIN
from aerostate_ros.wire.messages import (
    coefficients_from_msg,
    coefficients_to_msg,
    flow_state_to_msg,
    imu_to_msg,
    seconds_to_stamp,
    stamp_to_seconds,
)
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from robustness_helpers import (
    all_finite,
    bag_messages,
    bag_records,
    model,
    pipeline,
    REPO,
    run_records,
    since_start,
)
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

pytestmark = pytest.mark.ros

BAG = 'pitch_up_60'
OUTPUTS = {'aero/coefficients': WrenchStamped, 'aero/coefficients_measured': WrenchStamped,
           'aero/flow_state': JointState, '/diagnostics': DiagnosticArray}


def _fuzz_module():
    path = REPO / 'benchmarks' / 'node_fuzz.py'
    spec = importlib.util.spec_from_file_location('node_fuzz', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Node:
    """An EstimatorNode and a listener of all its outputs in one executor."""

    def __init__(self, context, parameters=(), on_estimate=None):
        self.executor = make_executor(context)
        self.node = EstimatorNode(context=context, parameter_overrides=list(parameters),
                                  on_estimate=on_estimate)
        self.listener = rclpy.create_node('hostile_listener', context=context)
        self.received = {topic: [] for topic in OUTPUTS}
        deep = QoSProfile(depth=10_000)
        self.subs = [self.listener.create_subscription(cls, topic, self.received[topic].append,
                                                       deep) for topic, cls in OUTPUTS.items()]
        for n in (self.node, self.listener):
            self.executor.add_node(n)
        self.spin_until(lambda: all(s.get_publisher_count() for s in self.subs), 'matching')
        self.callbacks = {s.topic_name.lstrip('/'): s.callback for s in self.node.subscriptions}

    def spin_until(self, done, what):
        for _ in range(500):
            if done():
                return
            self.executor.spin_once(timeout_sec=0.02)
        raise AssertionError(f'timed out: {what}')

    def feed(self, items):
        """Hand (topic, bytes or message) to the node's callbacks, taking its outputs."""
        for i, (topic, data) in enumerate(items):
            self.callbacks[topic](data if isinstance(data, bytes) else serialize_message(data))
            if i % 8 == 7:
                self.drain()
        self.drain()

    def drain(self):
        published = self.node.published
        self.spin_until(lambda: all(len(self.received[t]) == published[t]
                                    for t in OUTPUTS if t != '/diagnostics'), 'outputs')

    def statuses(self) -> dict:
        count = len(self.received['/diagnostics'])
        self.node.publish_diagnostics()
        self.spin_until(lambda: len(self.received['/diagnostics']) > count, '/diagnostics')
        return {s.name.split(': ', 1)[1]: {kv.key: kv.value for kv in s.values} | {
            '_level': s.level, '_message': s.message}
            for s in self.received['/diagnostics'][-1].status}

    def published_floats(self) -> np.ndarray:
        values = []
        for topic, messages in self.received.items():
            for m in messages:
                if isinstance(m, WrenchStamped):
                    f, t = m.wrench.force, m.wrench.torque
                    values += [f.x, f.y, f.z, t.x, t.y, t.z]
                elif isinstance(m, JointState):
                    values += list(m.position) + list(m.velocity) + list(m.effort)
        return np.array(values)

    def close(self):
        for n in (self.node, self.listener):
            self.executor.remove_node(n)
            n.destroy_node()
        self.executor.shutdown()


@pytest.fixture
def live(ros_context):
    made = []

    def make(*parameters, on_estimate=None):
        made.append(Node(ros_context, parameters, on_estimate))
        return made[-1]
    yield make
    for n in made:
        n.close()


def _with_frame(data: bytes, frame: bytes) -> bytes:
    """Plain CDR ``data`` with its Header's frame_id bytes replaced (same length)."""
    length = struct.unpack_from('<I', data, 12)[0]
    assert len(frame) == length - 1
    return data[:16] + frame + data[16 + len(frame):]


def _xcdr2(data: bytes) -> bytes:
    """Claim XCDR2 (encapsulation 0x0007) for ``data``: records leaves them to rclpy."""
    return b'\x00\x07\x00\x00' + data[4:]


# -- class 1: a malformed message is dropped, counted, and changes nothing -----------------

def test_malformed_messages_are_dropped_as_undecodable_and_change_nothing(live):
    n = live()
    messages = bag_messages(BAG, until=1.2)
    first = {}
    for topic, msg in messages:
        first.setdefault(topic, serialize_message(msg))
    bad = []
    for topic, data in first.items():
        bad += [
            (topic, b'\x00\x01\x00\x00'),                     # the issue's 4-byte message
            (topic, data[:len(data) // 2]),                   # truncated
            (topic, _xcdr2(data[:20])),                        # another encoding, truncated
            (topic, b'\x00\x00\x00\x00' + data[4:]),          # big-endian claim
            (topic, bytes(random.Random(7).randbytes(60))),  # random bytes
        ]
    frame = next(d for t, d in first.items() if t == records.TOPIC_IMU)
    bad.append((records.TOPIC_IMU, _with_frame(frame, b'\xff\xfebase_link_f')))  # not UTF-8
    bad.append((records.TOPIC_AIR_DATA, _with_frame(first[records.TOPIC_AIR_DATA],
                                                    b'base\xc3\x28ink_frd')))
    k = len(messages) // 2
    n.feed(messages[:k] + bad + messages[k:])
    n.node.finish()
    n.drain()
    counts = n.node.dropped_counts()
    assert counts[records.TOPIC_IMU] == {'undecodable': 6}
    assert counts[records.TOPIC_AIR_DATA] == {'undecodable': 6}
    for topic in (records.TOPIC_DYNAMIC_PRESSURE, records.TOPIC_CONTROLS):
        assert counts[topic] == {'undecodable': 5}, topic
    assert sum(n.node.callback_errors.values()) == 0
    # the estimates are those of the clean stream
    reference = pipeline()
    expected = [e for topic, msg in messages
                for e in reference.push_message(BY_DEFAULT_TOPIC[topic], msg)]
    expected += reference.finish()
    published = n.received['aero/coefficients']
    assert len(published) == len(expected) > 150
    assert all(np.array_equal(coefficients_from_msg(m).values, e.coefficients)
               for m, e in zip(published, expected))
    statuses = n.statuses()
    assert statuses['input imu']['dropped_undecodable'] == '6'
    assert 'do not deserialize' in statuses['input air_data/dynamic_pressure']['last_problem']


def test_invalid_utf8_names_of_control_surfaces_are_undecodable(live):
    n = live()
    msg = next(m for t, m in bag_messages(BAG, until=0.5) if t == records.TOPIC_CONTROLS)
    data = bytearray(serialize_message(msg))
    name_at = 28                             # '' frame_id, names count at 20, first at 24
    assert data[name_at:name_at + 8] == b'elevator'
    data[name_at] = 0xe9                     # a Latin-1 é: not UTF-8
    n.feed([(records.TOPIC_CONTROLS, bytes(data)),
            (records.TOPIC_CONTROLS, _xcdr2(bytes(data)))])
    # rclpy decodes the second one with U+FFFD in place of the byte: no 'elevator' then
    counts = n.node.dropped_counts()[records.TOPIC_CONTROLS]
    assert counts == {'undecodable': 1, 'missing_name': 1}


def test_a_failure_inside_a_callback_is_contained_counted_and_the_estimator_restarts(live):
    """Make ``on_estimate`` (the replay's hook) raise: the node's own failure."""
    calls = []

    def failing_once(estimate):
        calls.append(estimate.t)
        if len(calls) == 100:
            raise RuntimeError('a defect in the hook')

    n = live(on_estimate=failing_once)
    n.feed(bag_messages(BAG, until=1.5))
    # the message that released the estimate from the reorder window carries the drop
    [(topic, count)] = n.node.callback_errors.items()
    assert count == 1
    assert {t: d for t, d in n.node.dropped_counts().items() if d} == {
        topic: {'callback_error': 1}}
    assert n.node.estimator.health.resets == 1
    assert len(calls) > 200                  # it went on, and re-initialised
    assert n.statuses()['filter']['callback_errors'] == '1'
    # the report of the period it happened in (the node's 1 Hz timer reports too)
    errors = [s for msg in n.received['/diagnostics'] for s in msg.status
              if s.name.endswith(': filter') and s.level == DiagnosticStatus.ERROR]
    assert len(errors) == 1 and errors[0].message.startswith('1 callback errors contained')


def test_the_estimator_executable_survives_the_issues_messages(ros_context):
    """
    Send the issue's messages over Fast DDS to the real executable.

    A 4-byte message on imu and an Imu whose frame_id is not UTF-8: counted,
    the process alive, Ctrl-C then ends it with status 0.
    """
    namespace = f'/hostile{os.getpid()}'
    proc = subprocess.Popen(
        [sys.executable, '-c', 'import sys; from aerostate_ros.ros import estimator_main; '
                               'sys.exit(estimator_main())', '--ros-args', '-r',
         f'__ns:={namespace}',
         # reliable: both messages arrive however loaded the machine (best effort may drop)
         '-p', f'qos_overrides.{namespace}/imu.subscription.reliability:=reliable'],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    probe = rclpy.create_node('hostile_probe', namespace=namespace, context=ros_context)
    try:
        pub = probe.create_publisher(Imu, 'imu', QoSProfile(depth=10))
        diagnostics = []
        probe.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
        client = probe.create_client(Trigger, 'aerostate_estimator/reset')
        assert client.wait_for_service(timeout_sec=60.0), 'the node did not come up'
        executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
        executor.add_node(probe)
        while not pub.get_subscription_count():
            executor.spin_once(timeout_sec=0.05)
        imu = serialize_message(imu_to_msg(records.ImuSample(
            1.0, np.zeros(3), np.array([0.0, 0.0, -9.81]))))
        pub.publish(b'\x00\x01\x00\x00')
        pub.publish(_with_frame(imu, b'\xff' * len(records.FRAME_FRD)))

        def dropped():
            for msg in diagnostics:
                for s in msg.status:
                    if s.name.endswith(': input imu') and s.hardware_id in ('', namespace,
                                                                            f'{namespace}/'
                                                                            'aerostate_estimator'):
                        values = {kv.key: kv.value for kv in s.values}
                        if values['dropped_undecodable'] == '2':
                            return True
            return False
        deadline = time.monotonic() + 60.0
        while not dropped() and proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert proc.poll() is None, proc.communicate()[1]
        assert dropped()
        executor.remove_node(probe)
        executor.shutdown()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        probe.destroy_node()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert 'Traceback' not in err


def test_live_node_fuzz_keeps_the_node_alive_and_every_published_float_finite():
    """
    Run ``benchmarks/node_fuzz.py`` with 600 malformed messages over all input topics.

    The issue's 10,000: the script without ``--messages``.
    """
    proc = subprocess.run([sys.executable, str(REPO / 'benchmarks' / 'node_fuzz.py'),
                           '--messages', '600', '--seconds', '1.5', '--rate', '1000'],
                          capture_output=True, text=True, timeout=600, cwd=REPO)
    summary = json.loads(proc.stdout)
    assert proc.returncode == 0 and summary['failed'] == [], (summary, proc.stderr[-2000:])
    assert sum(v for k, v in summary['sent'].items() if k != 'valid') == 600
    assert summary['outputs']['coefficients'] > 100
    for topic in ('imu', 'air_data', 'air_data/dynamic_pressure', 'control_surfaces'):
        assert summary['dropped'][topic].get('undecodable', 0) > 0, topic


def test_fuzz_in_process_ten_thousand_messages_over_every_topic(live):
    """
    Hand the fuzz's 10,000 mutations to the node's callbacks (no DDS loss).

    None escapes, each is counted or used, every published float finite.
    """
    fuzz = _fuzz_module()
    n = live()
    messages = [(t, serialize_message(m)) for t, m in bag_messages(BAG, until=2.0)]
    stream = list(fuzz.fuzz_stream(messages, 10_000, seed=3))
    kinds = {kind for _, _, kind in stream}
    assert kinds == set(fuzz.KINDS) | {None}
    n.feed([(t, d) for t, d, _ in stream])
    assert sum(n.node.callback_errors.values()) == 0
    received = sum(m.received for m in n.node.inputs.values())
    assert received == len(stream)
    dropped = n.node.dropped_counts()
    assert all(dropped[t].get('undecodable', 0) > 100 for t in dict(messages)), dropped
    floats = n.published_floats()
    assert len(n.received['aero/coefficients']) > 150
    assert np.isfinite(floats).all()


# -- class 2: the whole range of builtin_interfaces/Time -------------------------------

EDGES = [2147483647.999999999, 2147483648.0, 2147483647.5, 1e300, math.inf, -2147483648.0,
         -2147483648.5, -1e300, -math.inf, 0.0, 1.5e9]


@pytest.mark.parametrize('t', EDGES)
def test_every_time_publishes_as_a_valid_stamp_the_nearest_one(t):
    sec, nanosec = stamp_parts(t)
    assert STAMP_SEC_MIN <= sec <= STAMP_SEC_MAX and 0 <= nanosec < 10 ** 9
    if STAMP_SEC_MIN <= t < STAMP_SEC_MAX + 1:
        assert abs(sec + nanosec * 1e-9 - t) <= 1e-6
    coefficients = records.Coefficients(t, np.arange(6.0))
    msg = deserialize_message(coefficients_to_cdr(coefficients), WrenchStamped)
    assert msg == coefficients_to_msg(coefficients)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (sec, nanosec)
    state = records.FlowStateTruth(t, ('x',), np.array([0.5]), np.array([0.0]))
    assert deserialize_message(flow_state_to_cdr(state, stddev=[0.1]), JointState) \
        == flow_state_to_msg(state, stddev=[0.1])
    assert seconds_to_stamp(t).sec == sec


def test_clock_stamps_saturate_at_the_ends_of_the_type():
    from rosgraph_msgs.msg import Clock
    for ns, expected in ((2 ** 63, (2 ** 31 - 1, 999_999_999)), (-2 ** 63, (-2 ** 31, 0)),
                         (5_000_000_001, (5, 1))):
        clock = deserialize_message(clock_to_cdr(ns), Clock).clock
        assert (clock.sec, clock.nanosec) == expected


def test_inputs_at_the_largest_stamp_are_estimated_and_published(live):
    """The issue's example: inputs stamped up to sec = 2147483647 (the largest Time)."""
    n = live()
    messages = bag_messages(BAG, until=1.0)
    while messages[-1][0] != records.TOPIC_IMU:      # end on an IMU sample: an estimate
        messages.pop()
    last = messages[-1][1].header.stamp
    shift_ns = (2 ** 31 - 1) * 10 ** 9 + 999_999_999 - (last.sec * 10 ** 9 + last.nanosec)
    for _, msg in messages:
        stamp = msg.header.stamp
        stamp.sec, stamp.nanosec = divmod(stamp.sec * 10 ** 9 + stamp.nanosec + shift_ns,
                                          10 ** 9)
    assert messages[-1][1].header.stamp.sec == 2 ** 31 - 1
    n.feed(messages)
    n.node.finish()
    n.drain()
    published = n.received['aero/coefficients']
    assert len(published) > 150 and sum(n.node.callback_errors.values()) == 0
    assert all(v == 0 for d in n.node.dropped_counts().values() for v in d.values())
    stamps = [(m.header.stamp.sec, m.header.stamp.nanosec) for m in published]
    # the last at 2147483647.999999999 s, which a float rounds to 2^31 s: saturated
    assert stamps == sorted(stamps) and stamps[-1] == (2 ** 31 - 1, 999_999_999), stamps[-5:]
    assert np.isfinite(n.published_floats()).all()


def test_a_nanosec_of_a_second_or_more_is_an_invalid_stamp(live):
    messages = bag_messages(BAG, until=0.5)
    firsts = {}
    for topic, msg in messages:
        firsts.setdefault(topic, copy.deepcopy(msg))
    for topic, msg in firsts.items():
        for nanosec in (1_000_000_000, 2 ** 32 - 1):
            msg.header.stamp.nanosec = nanosec
            with pytest.raises(InvalidInput) as raised:                   # plain CDR
                BY_DEFAULT_TOPIC[topic].from_cdr(serialize_message(msg))
            assert raised.value.reason == 'invalid_stamp'
            with pytest.raises(InvalidInput) as raised:                   # message
                BY_DEFAULT_TOPIC[topic].from_msg(msg)
            assert raised.value.reason == 'invalid_stamp'
    n = live()
    bad = []
    for topic, msg in firsts.items():
        msg.header.stamp.nanosec = 1_000_000_000
        data = serialize_message(msg)
        bad += [(topic, data), (topic, _xcdr2(data))]
    n.feed(messages + bad)
    counts = n.node.dropped_counts()
    assert all(counts[t] == {'invalid_stamp': 2} for t in firsts), counts


# -- class 4: online tau1, tau2 across a jump of the time line -----------------------------

# (1e8 s: three years, about the largest jump a stamp can make from the bag's 2025 start)
@pytest.mark.parametrize('jump_s, random_walk', [(1e8, 0.5), (1e8, 0.0), (50.0, 1.0),
                                                 (0.5, 0.5)])
def test_online_time_constants_stay_bounded_and_restart_after_a_jump(jump_s, random_walk):
    settings = EstimatorSettings.default().with_changes(
        tau_online_std=0.5, tau_online_random_walk=random_walk)
    inputs = bag_records(BAG, until=6.0)
    for record in inputs:
        if since_start(BAG, record.t) > 3.0:
            record.t += jump_s
    p = pipeline(settings)
    out = run_records(p, inputs)
    assert out and all(all_finite(e) for e in out)
    low, high = TIME_CONSTANT_RANGE_CV
    for e in out:
        for name, tau in e.time_constants.items():
            assert low <= tau <= high, (e.t, name, tau)
            assert math.isfinite(e.time_constant_std[name])
    after = [e for e in out if since_start(BAG, e.t) > 3.0 + jump_s]
    flow = model().flow
    assert after[0].time_constants == pytest.approx({'tau1': flow.tau1, 'tau2': flow.tau2})
    assert after[0].time_constant_std == pytest.approx({'tau1': 0.5 * flow.tau1,
                                                        'tau2': 0.5 * flow.tau2})


def test_time_constant_step_is_finite_at_any_tau_and_step():
    m = model()
    u = Inputs(alpha=0.4, airspeed=80.0, alpha_dot=0.5)
    x = np.array([0.5, 0.0])
    for tau1 in (1e-300, 1e-3, 12.0, 1e300, math.inf):
        for dt in (1e-320, 1e-9, 0.005, 1e9):
            x_next, decay, d_tau1, d_tau2 = m.step_with_time_constants(x, u, u, dt, tau1, 5.0)
            assert np.isfinite(x_next).all() and np.isfinite(decay + d_tau1 + d_tau2).all()


def test_online_time_constants_through_the_node_across_a_jump(live):
    n = live(Parameter('tau_online_std', value=0.5),
             Parameter('tau_online_random_walk', value=0.5))
    messages = bag_messages(BAG, until=2.0)
    for _, msg in messages:
        if since_start(BAG, stamp_to_seconds(msg.header.stamp)) > 1.0:
            msg.header.stamp.sec += 100_000_000             # three years on
    n.feed(messages)
    assert sum(n.node.callback_errors.values()) == 0
    flow_states = n.received['aero/flow_state']
    assert len(flow_states) > 150
    low, high = TIME_CONSTANT_RANGE_CV
    for msg in flow_states:
        taus = dict(zip(msg.name, msg.position))
        assert low <= taus['tau1'] <= high and low <= taus['tau2'] <= high
    assert np.isfinite(n.published_floats()).all()
