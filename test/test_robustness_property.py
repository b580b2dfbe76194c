"""
Property test: bursts of generated bad and good messages, node and core alike.

One real :class:`EstimatorNode` in a real rclpy Context and one core
:class:`InputPipeline` (the path of ``aerostate replay --direct``) are fed
the same message sequence: the bundled pitch-up bag's sensor messages,
looped with its stamps shifted on, and at each example a burst of
generated messages spliced into 0.25 s of it. The node's subscription
callbacks are called directly (no DDS traffic for the inputs); what it
publishes is received for real by a subscriber node in the same Context.

Properties, per example:

* no exception escapes the node's callbacks or the core;
* nothing non-finite is ever published (every float of every message on
  ``aero/coefficients``, ``aero/coefficients_measured``, ``aero/flow_state``
  and every number on ``/diagnostics``), and the core's estimates are finite;
* the node's estimates are the core's (same code path, same sequence);
* once valid data resume, x is back within the accuracy target (RMSE
  against truth <= 0.05) over [2.0, 2.25] s of data after the burst.

Bursts: 25-45 message templates, each sent 1-40 times (stamps spread over
the burst); the test checks that at least 10,000 went to each path. The
node and core carry their state from one example to the next (a ground
station does not restart between glitches), so each example starts from
where the previous one left the estimator. Where the bag loops (a jump in
the flight state no estimator should bridge) both are reset, the node
through its ``~/reset`` service; bursts and recovery windows stay inside
one loop.

The examples come from ``random.Random(seed)``, one seed each, so an
example is the same whatever ran before it in the process. (Hypothesis,
which drew them before, mixes into its draws the constants of every local
module imported so far: derandomized or not, its examples changed with the
tests that ran first, and a stateful test like this one cannot be shrunk
or replayed anyway.)
"""

import json
import math
import os
from pathlib import Path
import random

from aerostate_ros import records
from aerostate_ros.inputs import BY_DEFAULT_TOPIC
from aerostate_ros.ros.estimator_node import (
    EstimatorNode,
    make_executor,
    measured_for_publication,
    OUTPUT_TOPICS,
    TOPIC_DIAGNOSTICS,
    TOPIC_FLOW_STATE,
)
from aerostate_ros.wire.messages import (
    air_data_to_msg,
    controls_to_msg,
    dynamic_pressure_to_msg,
    imu_to_msg,
    stamp_to_seconds,
)
import numpy as np
import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from robustness_helpers import all_finite, at, bag_messages, pipeline, since_start, truth, X_TARGET
from std_srvs.srv import Trigger

pytestmark = [pytest.mark.ros, pytest.mark.slow]

BAG = 'pitch_up_60'
BAG_LENGTH_S = 15.0                # stamps of the loop k are shifted by k x this
BURST_S = 0.25
RECOVERY_WINDOW_S = (2.0, 2.25)    # after the burst
# CI runs the examples of seeds 0..27 every time. AEROSTATE_PROPERTY_EXPLORE=N runs N others,
# from the seed AEROSTATE_PROPERTY_SEED on (default: one drawn and printed): how the defect
# behind test_air_data_reversed_during_an_imu_gap_... was found.
EXPLORE = int(os.environ.get('AEROSTATE_PROPERTY_EXPLORE', '0'))
EXAMPLES = EXPLORE or 28
MIN_GENERATED = 10_000

NAN, INF = math.nan, math.inf

KINDS = (records.TOPIC_AIR_DATA, records.TOPIC_DYNAMIC_PRESSURE, records.TOPIC_IMU,
         records.TOPIC_CONTROLS)
ODD_FLOATS = (NAN, INF, -INF, 0.0, 1e300, -1e300, 1e-300, 5e5, -7e4)
# where the stamp lies: mostly inside the burst, else NaN, inf, negative, a repeat of the
# previous message's, a little / far ahead, behind
STAMPS = ('burst',) * 8 + ('nan', 'inf', 'negative', 'repeat', 'ahead', 'far_future', 'behind')
FRAMES = (records.FRAME_FRD,) * 3 + (records.FRAME_FLU, '', 'map')
# "spike": the nearest good message of its kind with its values scaled/offset;
# "raw": the drawn values as they are
VALUE_MODES = ('spike', 'raw')
COVARIANCES = ('keep', 'zero', 'negative', 'nan', 'absent')
NAMES = ('keep', 'missing', 'short', 'shuffled', 'extra')
QUATERNIONS = ('keep', 'zero', 'nan')


def _value(rng) -> float:
    return rng.choice(ODD_FLOATS) if rng.random() < 0.5 else rng.uniform(-300.0, 300.0)


def _template(rng) -> dict:
    return {'topic': rng.choice(KINDS), 'stamp': rng.choice(STAMPS),
            'frame': rng.choice(FRAMES),
            'values': (rng.choice(VALUE_MODES), [_value(rng) for _ in range(6)]),
            'covariance': rng.choice(COVARIANCES), 'names': rng.choice(NAMES),
            'quaternion': rng.choice(QUATERNIONS), 'copies': rng.randint(1, 40)}


def burst(seed: int) -> tuple:
    """Return (message templates, the seed of their stamps and arrival order) of ``seed``."""
    rng = random.Random(seed)
    templates = [_template(rng) for _ in range(rng.randint(25, 45))]
    return templates, rng.getrandbits(32)


def example_seeds() -> range:
    if not EXPLORE:
        return range(EXAMPLES)
    first = int(os.environ.get('AEROSTATE_PROPERTY_SEED', random.SystemRandom().getrandbits(31)))
    print(f'\nAEROSTATE_PROPERTY_SEED={first}')
    return range(first, first + EXAMPLES)


class Stream:
    """
    The bag's input messages looped without end (stamps shifted by BAG_LENGTH_S a loop).

    Its times (:meth:`peek_time`, :meth:`until`) are seconds since the bag's start.
    """

    def __init__(self):
        self.base = bag_messages(BAG)
        self.loop = 0
        self.index = 0

    @property
    def offset_s(self) -> float:
        return self.loop * BAG_LENGTH_S

    def peek_time(self) -> float:
        return since_start(BAG, stamp_to_seconds(self.base[self.index][1].header.stamp)) \
            + self.offset_s

    def take(self):
        topic, msg = self.base[self.index]
        msg = _copy(msg)
        ns = int(round(self.offset_s * 1e9))
        stamp = msg.header.stamp
        total = stamp.sec * 1_000_000_000 + stamp.nanosec + ns
        stamp.sec, stamp.nanosec = divmod(total, 1_000_000_000)
        self.index += 1
        if self.index == len(self.base):
            self.index, self.loop = 0, self.loop + 1
        return topic, msg

    def until(self, t_s: float) -> list:
        out = []
        while self.peek_time() <= t_s:
            out.append(self.take())
        return out

    def start_of_next_window(self) -> float:
        """Return a burst start such that burst and recovery window stay inside one loop."""
        t = self.peek_time()
        local = t - self.offset_s
        if local + BURST_S + RECOVERY_WINDOW_S[1] > BAG_LENGTH_S - 0.05:
            return self.offset_s + BAG_LENGTH_S + 1.0
        return max(t, self.offset_s + 1.0)


def _copy(msg):
    copy = type(msg)()
    for name in msg.get_fields_and_field_types():
        setattr(copy, name, _field_copy(getattr(msg, name)))
    return copy


def _field_copy(value):
    if hasattr(value, 'get_fields_and_field_types'):
        return _copy(value)
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, list):
        return list(value)
    return value


def _set_stamp(msg, t: float) -> None:
    """Header stamp from seconds; non-finite or negative ones as far as the message allows."""
    if not math.isfinite(t):
        t = 2.0 ** 31 - 1.0          # int32 sec: the largest stamp a message can carry
    ns = int(round(max(t, -2.0 ** 31) * 1e9))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)


def _generated(templates, rng, good: list, t0: float) -> list:
    """
    (topic, message) of the burst's generated messages, in no particular order.

    ``t0``: the burst's start in seconds since the bag's start.
    """
    nearest = {topic: [m for tp, m in good if tp == topic] for topic in KINDS}
    out = []
    start = at(BAG, t0)                 # the stamps are times of day
    previous_stamp = start
    for spec in templates:
        topic = spec['topic']
        for _ in range(spec['copies']):
            base = nearest[topic][rng.randrange(len(nearest[topic]))] if nearest[topic] \
                else None
            msg = _message(topic, spec, base, rng)
            kind = spec['stamp']
            t = {'burst': start + rng.uniform(0.0, BURST_S), 'nan': NAN, 'inf': INF,
                 'negative': -5.0, 'repeat': previous_stamp,
                 'ahead': start + rng.uniform(0.3, 2.0),
                 'far_future': start + rng.uniform(1e3, 1e8),
                 'behind': start - rng.uniform(0.05, 10.0)}[kind]
            _set_stamp(msg, t)
            previous_stamp = t if math.isfinite(t) else previous_stamp
            out.append((topic, msg))
    return out


def _arrival_order(bad: list, good: list, rng) -> list:
    """Arrival order of a glitching link: the generated messages anywhere, the good in order."""
    slots = [True] * len(bad) + [False] * len(good)
    rng.shuffle(slots)
    bad_iter, good_iter = iter(bad), iter(good)
    return [next(bad_iter) if is_bad else next(good_iter) for is_bad in slots]


def _message(topic, spec, base, rng):
    mode, values = spec['values']
    v = list(values)
    if mode == 'spike' and base is not None:
        msg = _copy(base)
        factor = rng.choice([0.0, -1.0, 2.0, 5.0, 30.0])
        if topic == records.TOPIC_AIR_DATA:
            lin = msg.twist.twist.linear
            lin.x, lin.y, lin.z = lin.x * factor + v[0], lin.y + v[1], lin.z * factor + v[2]
        elif topic == records.TOPIC_DYNAMIC_PRESSURE:
            msg.fluid_pressure = msg.fluid_pressure * factor + v[0]
        elif topic == records.TOPIC_IMU:
            w, a = msg.angular_velocity, msg.linear_acceleration
            w.x, w.y, w.z = w.x + v[0] / 30.0, w.y * factor, w.z + v[2] / 30.0
            a.x, a.y, a.z = a.x + v[3], a.y * factor, a.z * factor + v[5]
        else:
            msg.position = [p + x / 100.0 for p, x in zip(msg.position, v)]
    else:
        if topic == records.TOPIC_AIR_DATA:
            msg = air_data_to_msg(records.AirData(0.0, np.array(v[:3]), np.eye(3)))
        elif topic == records.TOPIC_DYNAMIC_PRESSURE:
            msg = dynamic_pressure_to_msg(records.DynamicPressure(0.0, v[0], 2500.0))
        elif topic == records.TOPIC_IMU:
            msg = imu_to_msg(records.ImuSample(0.0, np.array(v[:3]), np.array(v[3:])),
                             gyro_variance=1e-6, accel_variance=2e-4)
        else:
            msg = controls_to_msg(records.Controls(0.0, *v[:3]))
    if topic in (records.TOPIC_AIR_DATA, records.TOPIC_IMU):
        msg.header.frame_id = spec['frame']
    _covariance(msg, topic, spec['covariance'])
    if topic == records.TOPIC_CONTROLS:
        _names(msg, spec['names'], rng)
    if topic == records.TOPIC_IMU and spec['quaternion'] != 'keep':
        q = msg.orientation
        q.x = q.y = q.z = q.w = 0.0 if spec['quaternion'] == 'zero' else NAN
    return msg


def _covariance(msg, topic, kind):
    if kind == 'keep':
        return
    fill = {'zero': 0.0, 'negative': -0.5, 'nan': NAN, 'absent': -1.0}[kind]
    if topic == records.TOPIC_AIR_DATA:
        msg.twist.covariance[0 if kind == 'absent' else 14] = fill
    elif topic == records.TOPIC_DYNAMIC_PRESSURE:
        msg.variance = fill
    elif topic == records.TOPIC_IMU:
        msg.linear_acceleration_covariance[0 if kind == 'absent' else 8] = fill
        if kind == 'zero':
            msg.angular_velocity_covariance[:] = 0.0


def _names(msg, kind, rng):
    names = list(msg.name)
    if kind == 'missing':
        msg.name = [n for n in names if n != rng.choice(names)]
        msg.position = list(msg.position)[:len(msg.name)]
    elif kind == 'short':
        msg.position = list(msg.position)[:-1]
    elif kind == 'shuffled':
        order = list(range(len(names)))
        rng.shuffle(order)
        msg.name = [names[i] for i in order]
        msg.position = [list(msg.position)[i] for i in order]
    elif kind == 'extra':
        msg.name = names + ['flaps']
        msg.position = list(msg.position) + [0.2]


# -- the output side -----------------------------------------------------------------

def _floats(msg):
    """Every float in a message (recursively)."""
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        if hasattr(value, 'get_fields_and_field_types'):
            yield from _floats(value)
        elif isinstance(value, float):
            yield value
        elif isinstance(value, (list, tuple, np.ndarray)):
            for item in value:
                if isinstance(item, (float, np.floating)):
                    yield float(item)
                elif hasattr(item, 'get_fields_and_field_types'):
                    yield from _floats(item)


def _diagnostic_numbers(msg):
    for status in msg.status:
        for kv in status.values:
            try:
                yield float(kv.value)
            except ValueError:
                if kv.value.lower() in ('nan', 'inf', '-inf', 'infinity'):
                    yield math.nan


class Outputs:
    """Subscribes, for real, to everything the node publishes; checks every message."""

    def __init__(self, context, executor):
        self.node = rclpy.create_node('robustness_outputs', context=context)
        self.received = dict.fromkeys(OUTPUT_TOPICS, 0)
        self.non_finite = []
        qos = QoSProfile(depth=50_000, reliability=ReliabilityPolicy.RELIABLE)
        self.subs = [self.node.create_subscription(cls, topic, self._checker(topic), qos)
                     for topic, cls in OUTPUT_TOPICS.items()]
        executor.add_node(self.node)

    def _checker(self, topic):
        def check(msg):
            self.received[topic] += 1
            numbers = _diagnostic_numbers(msg) if topic == TOPIC_DIAGNOSTICS else _floats(msg)
            if not all(math.isfinite(v) for v in numbers):
                self.non_finite.append((topic, msg))
        return check


@pytest.fixture(scope='module')
def rig():
    from rclpy.context import Context
    context = Context()
    rclpy.init(args=[], context=context)
    executor = make_executor(context)
    node_estimates = []
    node = EstimatorNode(context=context, on_estimate=node_estimates.append)
    executor.add_node(node)
    outputs = Outputs(context, executor)
    deadline = 100
    while not all(s.get_publisher_count() > 0 for s in outputs.subs) and deadline:
        executor.spin_once(timeout_sec=0.1)
        deadline -= 1
    callbacks = {sub.topic_name.lstrip('/'): sub.callback for sub in node.subscriptions
                 if sub.topic_name.lstrip('/') in KINDS}
    assert set(callbacks) == set(KINDS)
    reset_client = outputs.node.create_client(Trigger, f'/{node.get_name()}/reset')
    while not reset_client.service_is_ready() and deadline:
        executor.spin_once(timeout_sec=0.1)
        deadline -= 1
    state = {'stream': Stream(), 'core': pipeline(), 'core_estimates': [], 'generated': 0,
             'examples': 0, 'worst_recovery': 0.0, 'reset_loop': 0,
             'reset_client': reset_client}
    yield dict(context=context, executor=executor, node=node, outputs=outputs,
               callbacks=callbacks, node_estimates=node_estimates, **state)
    executor.remove_node(node)
    executor.remove_node(outputs.node)
    node.destroy_node()
    outputs.node.destroy_node()
    executor.shutdown()
    rclpy.try_shutdown(context=context)


# The node's publishers keep the last 10 (reliable): the subscriber takes what they sent
# before that many more are out.
DRAIN_EVERY = 5


def _advance(rig, t_s: float) -> None:
    """Feed the good stream up to ``t_s``; reset node and core where the bag loops."""
    stream = rig['stream']
    while stream.peek_time() <= t_s:
        if stream.index == 0 and stream.loop > rig['reset_loop']:
            rig['reset_loop'] = stream.loop
            _reset(rig)
        _feed(rig, [stream.take()])


def _reset(rig) -> None:
    client = rig['reset_client']
    future = client.call_async(Trigger.Request())
    for _ in range(200):
        if future.done():
            break
        rig['executor'].spin_once(timeout_sec=0.05)
    assert future.done() and future.result().success
    rig['core'].estimator.reset()


def _feed(rig, messages) -> None:
    core = rig['core']
    callbacks = rig['callbacks']
    published, received = rig['node'].published, rig['outputs'].received
    for topic, msg in messages:
        callbacks[topic](serialize_message(msg))     # the node's (raw) subscription callback
        rig['core_estimates'].extend(core.push_message(BY_DEFAULT_TOPIC[topic], msg))
        if published[TOPIC_FLOW_STATE] - received[TOPIC_FLOW_STATE] >= DRAIN_EVERY:
            _drain(rig)


def _drain(rig) -> None:
    """Spin until every message the node published has been received (reliable, in-process)."""
    published, outputs = rig['node'].published, rig['outputs']
    spins = 0
    while not all(outputs.received[t] == published[t] for t in OUTPUT_TOPICS):
        rig['executor'].spin_once(timeout_sec=0.0 if spins < 100 else 0.05)
        spins += 1
        assert spins < 400, f'outputs not received: {dict(published)} vs {outputs.received}'


def test_generated_bursts_never_escape_nor_publish_non_finite_and_the_estimate_recovers(rig):
    stream = rig['stream']
    x_truth = truth(BAG)
    _advance(rig, 3.0)                                    # start from a running filter

    slow_recoveries = []          # (example seed, burst start s, x RMSE)
    for example in example_seeds():
        templates, seed = burst(example)
        rng = random.Random(seed)
        t0 = stream.start_of_next_window()
        _advance(rig, t0)
        good = stream.until(t0 + BURST_S)
        bad = _generated(templates, rng, good, t0)
        mixed = _arrival_order(bad, good, rng)
        rig['generated'] += len(bad)
        _feed(rig, mixed)
        resumed = t0 + BURST_S
        count = len(rig['core_estimates'])
        _advance(rig, resumed + RECOVERY_WINDOW_S[1])
        rig['node'].publish_diagnostics()
        _drain(rig)
        assert not rig['outputs'].non_finite, rig['outputs'].non_finite[:1]
        window = [e for e in rig['core_estimates'][count:]
                  if resumed + RECOVERY_WINDOW_S[0] <= since_start(BAG, e.t)
                  <= resumed + RECOVERY_WINDOW_S[1]]
        assert len(window) >= 40
        t = np.array([e.t for e in window]) - stream.offset_s
        error = np.array([e.state[0] for e in window]) - x_truth.at(t)['x']
        rmse = float(np.sqrt(np.mean(error ** 2)))
        rig['worst_recovery'] = max(rig['worst_recovery'], rmse)
        if rmse > X_TARGET:
            slow_recoveries.append((example, t0, rmse))
        rig['examples'] += 1

    core, node_estimates = rig['core_estimates'], rig['node_estimates']
    print(f"\n{rig['examples']} bursts, {rig['generated']} generated messages to each of node "
          f"and core; worst recovery x RMSE {rig['worst_recovery']:.4f}; rejected by reason "
          f"{rig['node'].dropped_counts()}; health {rig['node'].estimator.health.divergences}"
          f" divergences, {rig['node'].estimator.health.shifts_accepted} "
          f"shifts accepted, {rig['core'].validator.new_timelines} new time lines")
    assert not slow_recoveries, f'x not back within {X_TARGET} after: {slow_recoveries}'
    assert rig['generated'] >= (MIN_GENERATED if not EXPLORE else 1)
    assert all(all_finite(e) and np.isfinite(measured_for_publication(e)).all() for e in core)
    assert len(node_estimates) == len(core)
    assert [e.t for e in node_estimates] == [e.t for e in core]
    np.testing.assert_array_equal([e.state for e in node_estimates], [e.state for e in core])
    assert rig['node'].withheld == 0
    assert sum(sum(r.values()) for r in rig['node'].dropped_counts().values()) > 0.5 * \
        rig['generated']


BURST_ELEVATOR_SPIKES = Path(__file__).parent / 'data' / 'burst_elevator_spikes_stamped_ahead.json'


def test_repeated_elevator_spikes_stamped_ahead_of_a_pull_up_leave_x_within_target():
    # A burst drawn in CI, with its arrival order (seed): 672 generated messages, of which 4
    # control-surface ones decided the outcome (elevator -74 and -84 deg, stamped 0.03 to
    # 0.24 s into the burst, all arriving before the good samples of the burst). Released
    # by their own stamps they made the IMU samples they overtook too late (dropped), and
    # two spikes then in a row were taken as a new elevator level: x 0.072 off 2 s later.
    # Core only: the node runs the same code path.
    example = json.loads(BURST_ELEVATOR_SPIKES.read_text())
    core = pipeline()
    stream = Stream()
    x_truth = truth(BAG)
    estimates = []

    def feed(messages):
        for topic, msg in messages:
            estimates.extend(core.push_message(BY_DEFAULT_TOPIC[topic], msg))

    t0 = 1.0
    feed(stream.until(t0))
    rng = random.Random(example['seed'])
    good = stream.until(t0 + BURST_S)
    bad = _generated(example['templates'], rng, good, t0)
    feed(_arrival_order(bad, good, rng))
    assert 'stamp_backwards' not in core.validator.counts()['imu']
    count = len(estimates)
    resumed = t0 + BURST_S
    feed(stream.until(resumed + RECOVERY_WINDOW_S[1]))
    window = [e for e in estimates[count:] if resumed + RECOVERY_WINDOW_S[0]
              <= since_start(BAG, e.t) <= resumed + RECOVERY_WINDOW_S[1]]
    assert len(window) >= 40
    t = np.array([e.t for e in window])
    error = np.array([e.state[0] for e in window]) - x_truth.at(t)['x']
    assert float(np.sqrt(np.mean(error ** 2))) <= X_TARGET
