"""
Replay a bag through the estimator node: player -> node -> recorder, in one process.

:func:`replay_through_node` starts three nodes on a private rclpy
:class:`~rclpy.context.Context` and one executor:

* :class:`BagPlayer` publishes the bag's input topics (sensor-data QoS, the
  profile the node subscribes with) and ``/clock`` (``rosgraph_msgs/msg/Clock``, 40 Hz
  of bag time, as ``ros2 bag play --clock`` publishes it by default);
* the :class:`~aerostate_ros.ros.estimator_node.EstimatorNode`, the node
  that runs on the aircraft, here with ``use_sim_time`` on;
* :class:`BagRecorder` subscribes to every output topic and writes what it
  receives into an MCAP bag with :class:`~aerostate_ros.bag.BagWriter`.

The player publishes the CDR bytes read from the bag and the recorder writes
the CDR bytes it receives (``raw`` subscriptions): the node's subscriptions
and publishers are the only (de)serialization on the way, as in flight.

Flow control, so that nothing is dropped on the way (the node's
subscriptions are best effort): the player publishes one message, then spins
the executor until the node has taken it (its input counters), the node's
clock has reached the message's ``/clock`` time and the recorder holds every
output the node has published; only then the next message goes out. The node
therefore sees the bag's messages in the bag's order, as
``aerostate replay --direct`` feeds them to the core, which is what makes
both paths give the same estimates. (In one process ``publish()`` hands a
message to the subscriptions before it returns, so a window of messages in
flight would save no work.) A message that does not arrive within
:data:`DELIVERY_TIMEOUT_S` is an error, never a silent drop. ``rate=None``
runs as fast as this allows; ``rate=R`` also paces the messages at R× the
bag's time.

The private context has DDS discovery switched off
(``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` while it initialises): the three nodes
share one participant and match inside the process, and no replayed ``imu``
message can reach, or be disturbed by, a live ROS system on the same domain.
"""

from __future__ import annotations

from collections import Counter
import math
import os
import time

from aerostate_ros import __version__
from aerostate_ros.bag import BagReader, BagWriter, message_class, START_TIME_KEY
from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation import EstimatorSettings
from aerostate_ros.estimation.validation import InputValidator
from aerostate_ros.inputs import match_topics, resolve_name
from aerostate_ros.replay.direct import (
    check_rates, finished_replay, NodeTraffic, read_bag, ReplayResult)
from aerostate_ros.ros.estimator_node import (
    EstimatorNode,
    make_executor,
    NODE_NAME,
    OUTPUT_TOPICS,
)
from aerostate_ros.wire.cdr import clock_to_cdr
from mcap.reader import make_reader
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from tqdm import tqdm

# Pacing of the player (--rate): slower than 1/100 of real time is a hang in practice.
MIN_RATE = 0.01
MAX_RATE = 1000.0
CLOCK_PERIOD_NS = 25_000_000
# rclpy's TimeSource subscribes /clock best effort, depth 1.
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
# Deep enough that the recorder never loses an output between two spins.
RECORDER_QOS = QoSProfile(depth=1000)
DELIVERY_TIMEOUT_S = 10.0


class BagPlayer(Node):
    """
    Publishes recorded input messages and the bag's time on ``/clock``.

    :meth:`publish` takes a message or, as :meth:`BagReader.messages` gives it
    with ``raw=True``, its CDR bytes, which go out as they are (rclpy's
    ``publish_raw``): no deserialization in the player.
    """

    def __init__(self, topic_types: dict, *, context: Context):
        super().__init__('aerostate_replay_player', context=context)
        self._pubs = {topic: self.create_publisher(message_class(type_name), topic,
                                                   qos_profile_sensor_data)
                      for topic, type_name in topic_types.items()}
        self._clock_pub = self.create_publisher(Clock, '/clock', CLOCK_QOS)
        self.sent = Counter()
        self.clock_ns: int | None = None

    def matched(self, clock: bool = True) -> bool:
        """Every input publisher (and the /clock one) has a subscriber."""
        pubs = [*self._pubs.values(), *([self._clock_pub] if clock else [])]
        return all(p.get_subscription_count() > 0 for p in pubs)

    def publish_clock(self, time_ns: int) -> None:
        self._clock_pub.publish(clock_to_cdr(time_ns))
        self.clock_ns = time_ns

    def publish(self, topic: str, msg) -> None:
        """``msg``: a message of the topic's type, or its serialized ``bytes``."""
        self._pubs[topic].publish(msg)
        self.sent[topic] += 1


class BagRecorder(Node):
    """
    Writes every message of the given topics into a :class:`BagWriter`.

    Each topic is in the bag, with the QoS its publisher offers (rclpy's
    default, reliable keep last 10), even if no message comes. The
    subscriptions are ``raw``: the CDR bytes go into the bag without a
    deserialize/serialize round trip (:meth:`BagWriter.write_serialized`).
    """

    def __init__(self, writer: BagWriter, topic_classes: dict, *, context: Context):
        super().__init__('aerostate_replay_recorder', context=context)
        self._writer = writer
        self.received = Counter()
        self.total = 0          # = received.total(), kept for the player's checks
        for topic, cls in topic_classes.items():
            writer.add_topic(topic, cls)
        self._subs = [self.create_subscription(cls, topic, self._recorder_for(topic), RECORDER_QOS,
                                               raw=True)
                      for topic, cls in topic_classes.items()]

    def _recorder_for(self, topic: str):
        write = self._writer.write_serialized

        def record(data: bytes):
            write(topic, data)
            self.received[topic] += 1
            self.total += 1
        return record

    def matched(self) -> bool:
        return all(s.get_publisher_count() > 0 for s in self._subs)


def private_context() -> Context:
    """Return an initialised rclpy Context whose nodes see only each other (discovery off)."""
    context = Context()
    previous = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')
    # rcl reads the discovery range from the environment when a context is
    # initialised; rclpy offers no other way to set it per context.
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'OFF'
    try:
        # the node's start-up line would interleave with the progress bar and summary
        rclpy.init(args=['--ros-args', '--log-level', f'{NODE_NAME}:=warn'], context=context)
    finally:
        if previous is None:
            del os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']
        else:
            os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = previous
    return context


class RosSession:
    """
    A :func:`private_context`, an executor on it and the nodes of one run, torn down together.

    ``executor_factory(context)`` makes the executor (the node's :func:`make_executor` by
    default). The nodes appended to :attr:`nodes` are removed from the executor and destroyed
    on exit, then the executor and the context are shut down.
    """

    def __init__(self, executor_factory=None):
        self.context = private_context()
        self.executor = (make_executor if executor_factory is None
                         else executor_factory)(self.context)
        self.nodes = []

    def __enter__(self) -> 'RosSession':
        return self

    def __exit__(self, *exc) -> None:
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


def not_delivered(what: str) -> AerostateError:
    return AerostateError(f'replay through the node: {what} not delivered within '
                          f'{DELIVERY_TIMEOUT_S:g} s')


def spin_until(executor, done, what: str) -> None:
    """Spin until ``done()``; AerostateError naming ``what`` after DELIVERY_TIMEOUT_S."""
    deadline = time.monotonic() + DELIVERY_TIMEOUT_S
    while not done():
        if time.monotonic() > deadline:
            raise not_delivered(what)
        executor.spin_once(timeout_sec=0.1)


def _input_counts(path, topics) -> dict:
    """Messages per topic from the MCAP summary statistics (no pass over the data)."""
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    if summary is None or summary.statistics is None:
        return {}
    counts = summary.statistics.channel_message_counts
    wanted = {resolve_name(t) for t in topics}
    out = {}
    for channel in summary.channels.values():
        topic = resolve_name(channel.topic)
        if topic in wanted:
            out[topic] = out.get(topic, 0) + counts.get(channel.id, 0)
    return out


def replay_through_node(bag_path, out_path, settings: EstimatorSettings, *,
                        rate: float | None = None, smooth: bool = True,
                        progress: bool = True, salvage: bool = False,
                        remaps=()) -> ReplayResult:
    """
    Replay ``bag_path`` through an :class:`EstimatorNode`; record its outputs to ``out_path``.

    The node runs with ``settings`` as its parameters. ``rate``: None for as
    fast as the node keeps up, else the speed-up over the bag's time.
    ``smooth`` records the filter's inputs and smooths after the run, as
    the direct replay does. Returns a :class:`ReplayResult` as the direct
    replay does (``elapsed_s`` is the wall time of the whole replay through
    ROS), with ``node`` the :class:`NodeTraffic`: messages published per
    input topic, recorded per output topic, dropped by the node, and the CPU
    time of this process over the same span.
    ``salvage`` replays a truncated or corrupt bag up to the damage; the
    result's ``damage`` and a metadata record ``aerostate_salvage`` in the
    output bag say what it was. The bag's input topics are matched to the
    inputs as the direct replay matches them (``remaps``: (from, to) rules);
    the player publishes each on the node's topic of that input.
    """
    if rate is not None and not (math.isfinite(rate) and MIN_RATE <= rate <= MAX_RATE):
        raise AerostateError(f'--rate: must be between {MIN_RATE:g} and {MAX_RATE:g} times '
                             f"the bag's speed, got {rate:g}")
    reader = BagReader(bag_path, salvage=salvage)
    matched = match_topics(reader.topics(), settings, remaps, source=str(bag_path))
    # bag topic -> the node's topic of its input
    node_topic = {topic: entry.topic(settings) for topic, entry in matched.items()}
    inputs = {node_topic[topic]: entry.type_name for topic, entry in matched.items()}
    total = None if reader.damage else sum(_input_counts(bag_path, matched).values()) or None
    # the inputs read too (as the node will see them) for their rates
    records_in, truth = read_bag(bag_path, reader=BagReader(bag_path, salvage=salvage),
                                 validator=InputValidator(settings), remaps=remaps)
    check_rates(records_in, settings, remaps, str(bag_path))
    estimates = []
    overrides = [Parameter(k, value=v) for k, v in settings.to_dict().items()]
    overrides.append(Parameter('use_sim_time', value=True))

    with RosSession() as session:
        context, executor, nodes = session.context, session.executor, session.nodes
        node = EstimatorNode(context=context, parameter_overrides=overrides,
                             on_estimate=estimates.append, keep_history=smooth)
        nodes.append(node)
        metadata = {'source_bag': os.fspath(bag_path), 'replay': 'node',
                    'package_version': __version__}
        recorded_start = reader.metadata().get(START_TIME_KEY)
        if recorded_start is not None:      # the outputs count time from the same start
            metadata[START_TIME_KEY] = recorded_start
        with BagWriter(out_path, metadata, protect=[bag_path]) as writer:
            player = BagPlayer(inputs, context=context)
            recorder = BagRecorder(writer, OUTPUT_TOPICS, context=context)
            nodes += [player, recorder]
            for n in nodes:
                executor.add_node(n)
            spin_until(executor, lambda: player.matched() and recorder.matched(),
                       'discovery of the player, node and recorder')
            published, spin_once = node.published, executor.spin_once

            def deliver(topic: str, time_ns: int, clock_ns: int | None) -> None:
                """
                Spin until the node has taken the message just sent on ``topic``, then the outputs.

                Spin until the node has taken the message and the /clock sent with it, then until
                the recorder holds every output published so far. (The recorder gets only what the
                node publishes: as many in total is as many per topic.) Loops of their own rather
                than spin_until: this runs for every message.
                """
                monitor, sent = node.inputs[topic], player.sent[topic]
                deadline = time.monotonic() + DELIVERY_TIMEOUT_S
                while monitor.received != sent or (clock_ns is not None
                                                   and node.clock_ns() < clock_ns):
                    if time.monotonic() > deadline:
                        raise not_delivered(f'{topic} message at {time_ns} ns')
                    spin_once(timeout_sec=0.1)
                outputs = published.total()
                while recorder.total < outputs:
                    if time.monotonic() > deadline:
                        raise not_delivered(f'the outputs of the {topic} message at {time_ns} ns')
                    spin_once(timeout_sec=0.1)

            first_ns = last_ns = None
            start, start_cpu = time.perf_counter(), time.process_time()
            with tqdm(total=total, unit='msg', desc=f'{bag_path}: through the node',
                      disable=not progress, leave=False, mininterval=0.5) as bar:
                for bag_topic, time_ns, data in reader.messages(list(matched), raw=True):
                    topic = node_topic[bag_topic]
                    if first_ns is None:
                        first_ns = time_ns
                    last_ns = time_ns
                    if rate is not None:
                        due = start + (time_ns - first_ns) * 1e-9 / rate
                        while (wait := due - time.perf_counter()) > 0.0:
                            executor.spin_once(timeout_sec=wait)
                    clock_ns = None
                    if player.clock_ns is None or time_ns >= player.clock_ns + CLOCK_PERIOD_NS:
                        player.publish_clock(clock_ns := time_ns)
                    player.publish(topic, data)
                    deliver(topic, time_ns, clock_ns)
                    bar.update()
            node.finish()   # end of the stream: release what the reorder window holds
            spin_until(executor, lambda: recorder.total == published.total(), 'the last outputs')
            elapsed, cpu = time.perf_counter() - start, time.process_time() - start_cpu
            if reader.damage:
                writer.add_metadata('aerostate_salvage', {'source_bag': os.fspath(bag_path),
                                                          'damage': reader.damage})
        result = finished_replay(
            bag_path, node.estimator, node.pipeline, reader, settings=node.settings,
            estimates=estimates, table=None, elapsed_s=elapsed,
            records=sum(player.sent.values()),
            duration_s=None if first_ns is None else (last_ns - first_ns) * 1e-9, truth=truth,
            smooth=smooth, node=NodeTraffic(messages_in=dict(player.sent),
                                            messages_out=dict(recorder.received),
                                            dropped=node.dropped_counts(), cpu_s=cpu))
    return result


def run_command(args, settings: EstimatorSettings, remaps=()) -> ReplayResult:
    """
    Run ``aerostate replay BAG --out OUT.mcap ...`` (without --direct).

    Replay, then print one line on what went through.
    """
    if args.out is None:
        raise AerostateError("--out: required without --direct (the bag of the node's outputs)")
    if not args.out.endswith('.mcap'):
        raise AerostateError(f'--out: must name a .mcap file, got {args.out}')
    result = replay_through_node(args.bag, args.out, settings, rate=args.rate,
                                 salvage=args.salvage, remaps=remaps)
    dropped = {f'{topic} {reason}': n for topic, reasons in result.node.dropped.items()
               for reason, n in reasons.items() if n}
    print(f'through the node: {result.records} messages published and taken, '
          f'{sum(result.node.messages_out.values())} outputs recorded to {args.out}; '
          f"dropped: {', '.join(f'{k} {v}' for k, v in dropped.items()) or 'none'}"
          + (f'; salvaged: read up to the damage ({result.damage})' if result.damage else ''))
    return result
