"""
Benchmarks of the ROS node (``make bench``; registered in :mod:`benchmarks.registry`).

* ``node_replay`` -- ``aerostate replay`` through the node (player -> node
  -> recorder, one process, flow-controlled so that nothing is dropped):
  bag time per wall-clock second on each 200 Hz flight bag; the figure is
  the slowest bag. Printed beside it: the replay's CPU time (bag time per
  CPU second is what a core of its own would give) and the estimator core's
  CPU time alone on the same bag.
* ``node_vs_relay`` -- input messages per second the estimator node takes,
  over those a bare rclpy relay node takes, alternating in one run; medians.
  Both get the same messages (a flight bag's air data, dynamic pressure,
  IMU, controls, published as their CDR bytes like the replay's player
  does) the same way: one at a time, each only once the previous one has
  been taken and every output it caused has reached a counting subscriber;
  same executor (the EventsExecutor), same QoS (sensor data in, reliable
  keep last 10 out). The relay is the plain one: it takes each message as
  a message object and republishes it on ``relay/<topic>``; the node takes
  the CDR bytes (``raw`` subscriptions, read into records) and publishes
  its three outputs per IMU message as CDR bytes. Printed beside it: a raw
  relay (bytes in, bytes out: the least any rclpy node can cost), the
  estimator core alone on the same records (no ROS: the part of the node's
  time a relay cannot have) and the node's CPU time without it against the
  relay's, and the relay in rclpy's SingleThreadedExecutor (why the node
  runs in the EventsExecutor).
* ``node_latency_p99`` -- the node in its own process (the installed
  ``main()``), fed a flight bag at real time (200 Hz IMU) from this one:
  from an IMU message's publication here to the node's publication of the
  matching ``aero/coefficients`` (same stamp; the DDS source timestamp of
  the output, recorded by a probe in a third process, so no one's
  scheduling after the publication counts), i.e. the node's
  arrival-to-publish latency plus one local DDS hop. This process only
  publishes, from a SCHED_FIFO thread where allowed (a sensor driver's
  timing is the hardware's); how late it published against the bag's
  schedule is printed, since a late publisher sends bursts that queue (and,
  past the sensor-data depth of 5, drop) in the node -- and since it is what
  the machine's scheduling alone costs a real-time thread. The figure: the
  node at normal priority, as ``ros2 run`` starts it, with
  ``reorder_window_s`` 0 (the packaged 20 ms window holds every input for
  20 ms by design). Printed too: the node at SCHED_FIFO (as ``chrt -f``
  deploys a latency-critical node) and with the packaged window.
"""

from __future__ import annotations

from collections import Counter
from contextlib import contextmanager
import os
from pathlib import Path
import statistics
import subprocess
import sys
import time

from aerostate_ros import records
from aerostate_ros.wire.messages import stamp_to_seconds
from benchmarks.registry import benchmark
import numpy as np

REPOSITORY = Path(__file__).resolve().parent.parent
BAGS_DIR = REPOSITORY / 'bags'


def flight_bags() -> list:
    from aerostate_ros.bag import BagReader
    return [p for p in sorted(BAGS_DIR.glob('*.mcap'))
            if BagReader(p).metadata().get('kind') == 'flight']


def _input_messages(bag, limit=None, raw=False) -> list:
    """(node topic, message) of the bag's input topics in bag order; ``raw``: CDR bytes."""
    from aerostate_ros.bag import BagReader
    from aerostate_ros.ros.estimator_node import INPUT_TOPICS
    out = []
    for topic, _, msg in BagReader(bag).messages(list(INPUT_TOPICS), raw=raw):
        out.append((topic[1:], msg))    # /imu in the bag, imu for the node
        if limit is not None and len(out) >= limit:
            break
    return out


@benchmark('node_replay', unit='x realtime', target=10)
def node_replay(runner) -> float:
    """Replay through the node (player, node, recorder; nothing dropped), slowest flight bag."""
    import tempfile

    from aerostate_ros.estimation import EstimatorSettings
    from aerostate_ros.replay.through_node import replay_through_node

    bags = flight_bags()
    if runner.quick:
        bags = [min(bags, key=lambda p: p.stat().st_size)]
    speeds = []
    with tempfile.TemporaryDirectory() as tmp:
        for bag in bags:
            result = replay_through_node(bag, Path(tmp) / 'out.mcap', EstimatorSettings.default(),
                                         smooth=False, progress=False)
            speeds.append(result.duration_s / result.elapsed_s)
            _, _, core_cpu = _core_time(bag)
            cpu = result.node.cpu_s
            print(f'  node_replay {bag.stem}: {speeds[-1]:.1f}x real time '
                  f'({result.duration_s:.0f} s of bag in {result.elapsed_s:.2f} s; CPU '
                  f'{cpu:.2f} s, {result.duration_s / cpu:.1f}x per CPU second; the estimator '
                  f'core alone {core_cpu:.2f} s of CPU, {result.duration_s / core_cpu:.1f}x; '
                  f'load average {os.getloadavg()[0]:.1f})')
    return min(speeds)


class _Relay:
    """
    A bare rclpy relay: each input message republished on relay/<topic>.

    ``raw``: as the CDR bytes it arrives as, else as a message object.
    """

    def __init__(self, context, topics, raw=False):
        from aerostate_ros.ros.estimator_node import INPUTS
        import rclpy
        from rclpy.qos import qos_profile_sensor_data

        self.node = rclpy.create_node('aerostate_relay', context=context)
        self.received = Counter()
        self.published = Counter()
        self.output_topics = {}
        for topic in topics:
            cls = INPUTS[topic][0]
            pub = self.node.create_publisher(cls, f'relay/{topic}', 10)
            self.output_topics[f'relay/{topic}'] = cls
            self.node.create_subscription(cls, topic, self._relay(topic, pub),
                                          qos_profile_sensor_data, raw=raw)

    def _relay(self, topic, pub):
        def relay(msg):
            self.received[topic] += 1
            pub.publish(msg)
            self.published[f'relay/{topic}'] += 1
        return relay


class _Sink:
    """
    Count what arrives on the given topics.

    Raw: no deserialization, the same cost for the relay's outputs and the node's.
    """

    def __init__(self, context, topic_classes):
        import rclpy
        self.node = rclpy.create_node('aerostate_sink', context=context)
        self.received = Counter()
        self.subs = [self.node.create_subscription(cls, topic, self._count(topic), 1000, raw=True)
                     for topic, cls in topic_classes.items()]

    def _count(self, topic):
        def count(_data):
            self.received[topic] += 1
        return count


def _lockstep_rate(messages, target: str, single_threaded: bool = False) -> tuple:
    """
    Measure input messages per second (wall, CPU) through the relay or the estimator node.

    Messages are fed one at a time (CDR bytes, as the replay's player sends them), in the node's
    executor (or rclpy's SingleThreadedExecutor): the next message goes out when the previous one
    has been taken and every output it caused has reached the sink.
    """
    from aerostate_ros.ros.estimator_node import EstimatorNode, OUTPUT_TOPICS
    from aerostate_ros.replay.through_node import BagPlayer, RosSession, spin_until
    from rclpy.executors import SingleThreadedExecutor

    topics = {topic: records.TOPIC_TYPES[topic] for topic in dict(messages)}
    single = (lambda context: SingleThreadedExecutor(context=context)) if single_threaded else None
    with RosSession(single) as session:
        context, executor, nodes = session.context, session.executor, session.nodes
        player = BagPlayer(topics, context=context)
        nodes.append(player)
        if target in ('relay', 'raw relay'):
            relay = _Relay(context, topics, raw=target == 'raw relay')
            node, published, outputs = relay.node, relay.published, relay.output_topics
            taken = relay.received.__getitem__
        else:
            node = EstimatorNode(context=context)
            published, outputs = node.published, OUTPUT_TOPICS

            def taken(topic):
                return node.inputs[topic].received
        sink = _Sink(context, outputs)
        nodes += [node, sink.node]
        for n in nodes:
            executor.add_node(n)
        spin_until(executor, lambda: player.matched(clock=False) and all(
            s.get_publisher_count() > 0 for s in sink.subs), 'matching')

        received = sink.received
        start, start_cpu = time.perf_counter(), time.process_time()
        for topic, data in messages:
            player.publish(topic, data)
            sent = player.sent[topic]
            # the sink gets only what was published: equal totals are equal counts
            spin_until(executor, lambda: taken(topic) == sent
                       and received.total() == published.total(), f'{topic} through {target}')
        return (len(messages) / (time.perf_counter() - start),
                len(messages) / (time.process_time() - start_cpu))


def _core_time(bag, count=None) -> tuple:
    """
    Return (records, wall s, CPU s) of the estimator core alone over the first inputs of ``bag``.

    The core is the InputPipeline the node pushes each record into (validation, reorder window,
    FlowStateEstimator), no ROS; the first ``count`` (default all) inputs.
    """
    from aerostate_ros.estimation import EstimatorSettings, FlowStateEstimator, resolve_config
    from aerostate_ros.replay.direct import read_bag
    from aerostate_ros.estimation.validation import InputPipeline
    from aerostate_ros.model import load_model

    inputs = read_bag(bag)[0][:count]
    settings = EstimatorSettings.default()
    estimator = FlowStateEstimator(load_model(resolve_config(settings.model_config)), settings)
    pipeline = InputPipeline(estimator, settings)
    start, start_cpu = time.perf_counter(), time.process_time()
    for record in inputs:
        pipeline.push(record)
    pipeline.finish()
    return len(inputs), time.perf_counter() - start, time.process_time() - start_cpu


@benchmark('node_vs_relay', unit='ratio', target=0.8)
def node_vs_relay(runner) -> float:
    """Estimator node / bare rclpy relay: input messages per second, same messages, alternating."""
    bag = flight_bags()[0]
    messages = _input_messages(bag, limit=runner.count(4000, quick=400), raw=True)
    runs = {'relay': [], 'raw relay': [], 'estimator': []}
    core = []
    for _ in range(runner.repeats):
        for target, rates in runs.items():
            rates.append(_lockstep_rate(messages, target))
        count, _, core_cpu = _core_time(bag, len(messages))
        core.append(core_cpu / count)
    (relay, relay_cpu), (raw, raw_cpu), (node, node_cpu) = (
        (statistics.median(r[0] for r in rates), statistics.median(r[1] for r in rates))
        for rates in runs.values())
    core_us = 1e6 * statistics.median(core)
    node_us, relay_us = 1e6 / node_cpu, 1e6 / relay_cpu
    single, _ = _lockstep_rate(messages, 'relay', single_threaded=True)
    print(f'  node_vs_relay: relay {relay:,.0f} msg/s, estimator node {node:,.0f} msg/s, raw '
          f'relay {raw:,.0f} msg/s (medians of {runner.repeats}, alternating, EventsExecutor, '
          f'{len(messages)} messages of {bag.stem}); CPU per message: relay {relay_us:.0f} us, '
          f'raw relay {1e6 / raw_cpu:.0f} us, node {node_us:.0f} us, of which the estimator '
          f'core alone (no ROS) {core_us:.0f} us: the node without the core '
          f"{node_us - core_us:.0f} us, {relay_us / (node_us - core_us):.2f}x the relay's "
          f"rate; CPU-time ratio node/relay {relay_us / node_us:.3f}; relay in rclpy's "
          f'SingleThreadedExecutor {single:,.0f} msg/s; load average {os.getloadavg()[0]:.1f}')
    return node / relay


LATENCY_WARMUP_S = 1.0


def latency_probe() -> None:
    """
    Run the latency benchmark's probe, in a process of its own.

    It records the DDS source timestamp of every ``aero/coefficients`` message by its stamp; prints
    ``ready`` once matched with the node, and the record as JSON when its stdin closes.
    """
    import json
    import threading

    from geometry_msgs.msg import WrenchStamped
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    rclpy.init(args=[])
    node = rclpy.create_node('aerostate_latency_probe')
    source_ns = {}

    def on_coefficients(msg, info):
        source_ns[repr(stamp_to_seconds(msg.header.stamp))] = info['source_timestamp']

    sub = node.create_subscription(WrenchStamped, 'aero/coefficients', on_coefficients, 100)
    executor = SingleThreadedExecutor()   # message info: rclpy 7.1's EventsExecutor fails on it
    executor.add_node(node)
    done = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
    while sub.get_publisher_count() == 0 and not done.is_set():
        executor.spin_once(timeout_sec=0.05)
    print('ready', flush=True)
    while not done.is_set():
        executor.spin_once(timeout_sec=0.05)
    json.dump(source_ns, sys.stdout)
    rclpy.try_shutdown()


# The input publisher stands in for a sensor driver, whose timing is the hardware's, not the
# scheduler's: it publishes from a SCHED_FIFO thread (this priority) where the system allows.
INPUT_PRIORITY = 20
# The node's SCHED_FIFO priority in the real-time run: below the input publisher's.
NODE_PRIORITY = 10


def _set_realtime(priority: int | None) -> bool:
    """Move this thread to SCHED_FIFO ``priority`` (None: SCHED_OTHER); False if refused."""
    try:
        if priority is None:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        else:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError):   # not Linux, or no CAP_SYS_NICE
        return False
    return True


def _node_preexec(priority: int | None):
    """
    Return, for Popen, a preexec that puts the node process at SCHED_FIFO ``priority``.

    Its threads, DDS's included, inherit it; None or a refusal leave it at normal priority (see
    _is_realtime).
    """
    if priority is None:
        return None
    return lambda: _set_realtime(priority)


def _is_realtime(pid: int) -> bool:
    try:
        return os.sched_getscheduler(pid) == os.SCHED_FIFO
    except (AttributeError, OSError):
        return False


@contextmanager
def node_with_probe(topics, node_args, bench_name: str, preexec=None):
    """
    Yield the estimator node and the :func:`latency_probe` in subprocesses, with publishers here.

    The node here has a sensor-data publisher per input topic, on this machine only; yields (node
    process, probe process, {topic: publisher}) once the node serves ``~/reset``, the probe is
    ready and every publisher is matched. ``node_args``: the node's ``--ros-args`` after that flag;
    ``preexec``: run in the node's child process before it starts. Stops both processes and
    restores the environment on the way out.
    """
    from aerostate_ros.ros.estimator_node import INPUTS
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import qos_profile_sensor_data
    from std_srvs.srv import Trigger

    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('ROS_DOMAIN_ID', str(101 + os.getpid() % 100))
    previous = {k: os.environ.get(k) for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')}
    os.environ.update({k: env[k] for k in previous})
    node_proc = subprocess.Popen(
        [sys.executable, '-c', 'import sys; from aerostate_ros.ros.estimator_node import main; '
                               'sys.exit(main())', '--ros-args', *node_args],
        env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        preexec_fn=preexec)
    probe_proc = subprocess.Popen(
        [sys.executable, '-c', 'from benchmarks.node import latency_probe; '
                               'latency_probe()'],
        env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        cwd=REPOSITORY)     # benchmarks/ is imported from the repository, not installed
    context = Context()
    rclpy.init(args=[], context=context)
    try:
        bench = rclpy.create_node(bench_name, context=context)
        pubs = {topic: bench.create_publisher(INPUTS[topic][0], topic, qos_profile_sensor_data)
                for topic in topics}
        client = bench.create_client(Trigger, '/aerostate_estimator/reset')
        if not client.wait_for_service(timeout_sec=60.0):
            raise RuntimeError('the estimator node did not come up: '
                               + node_proc.stderr.read().decode(errors='replace')[-500:])
        if probe_proc.stdout.readline().strip() != 'ready':
            raise RuntimeError('the latency probe did not come up')
        deadline = time.monotonic() + 30.0
        while not all(p.get_subscription_count() > 0 for p in pubs.values()):
            if time.monotonic() > deadline:
                raise RuntimeError("the estimator node's subscriptions did not match")
            time.sleep(0.05)
        yield node_proc, probe_proc, pubs
    finally:
        for proc in (probe_proc, node_proc):
            if proc.poll() is None:
                proc.terminate()
            proc.wait(timeout=30)
        rclpy.try_shutdown(context=context)
        for k, v in previous.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _latency_run(messages, reorder_window_s: float, warmup_s: float,
                 node_priority: int | None = None):
    """
    Measure the latency of aero/coefficients after each IMU input, at real time.

    Returns (latencies (s) of aero/coefficients after each IMU input, IMU inputs measured, lateness
    (s) of this process's publications against the bag's schedule, input publisher real-time, node
    real-time): the node and the probe in subprocesses, inputs published here at real time and
    nothing else done here (no executor to spin between publications), from a SCHED_FIFO thread
    when the system allows it; the first ``warmup_s`` of them not measured. ``node_priority``: run
    the node at that SCHED_FIFO priority (as ``chrt -f`` would).
    """
    import json

    node_args = ['-p', f'reorder_window_s:={float(reorder_window_s)}', '--log-level', 'warn']
    with node_with_probe(dict(messages), node_args, 'aerostate_latency_bench',
                         preexec=_node_preexec(node_priority)) as (node_proc, probe_proc, pubs):
        realtime_node = _is_realtime(node_proc.pid)
        published_ns, lateness = {}, []
        t0 = stamp_to_seconds(messages[0][1].header.stamp)
        realtime_input = _set_realtime(INPUT_PRIORITY)
        try:
            start = time.perf_counter()
            for topic, msg in messages:
                stamp = stamp_to_seconds(msg.header.stamp)
                due = start + stamp - t0
                if (wait := due - time.perf_counter()) > 0.0:
                    time.sleep(wait)
                if topic == records.TOPIC_IMU and stamp - t0 >= warmup_s:
                    published_ns[repr(stamp)] = time.time_ns()
                    lateness.append(time.perf_counter() - due)
                pubs[topic].publish(msg)
        finally:
            if realtime_input:
                _set_realtime(None)
        time.sleep(1.0)                          # the last outputs
        output_ns = json.loads(probe_proc.communicate(timeout=30)[0])
    matched = [stamp for stamp in published_ns if stamp in output_ns]
    return (np.array([(output_ns[s] - published_ns[s]) * 1e-9 for s in matched]),
            len(published_ns), np.array(lateness), realtime_input, realtime_node)


@benchmark('node_latency_p99', unit='ms', target=2.0, lower_is_better=True)
def node_latency_p99(runner) -> float:
    """
    Measure IMU in -> aero/coefficients out, p99.

    The node runs in its own process at normal priority, 200 Hz real time, reorder window 0.
    """
    from aerostate_ros.estimation import EstimatorSettings

    seconds = 2.0 if runner.quick else 12.0
    bag = flight_bags()[0]
    messages = _input_messages(bag)
    t0 = stamp_to_seconds(messages[0][1].header.stamp)
    messages = [(t, m) for t, m in messages
                if stamp_to_seconds(m.header.stamp) - t0 < seconds]
    p99 = None
    # (reorder window, node priority): the figure is the first, the node as `ros2 run`
    # starts it; then the same at SCHED_FIFO (as `chrt -f` deploys a latency-critical node)
    # and with the packaged 20 ms window, which holds every input 20 ms by design.
    runs = [(0.0, None)] + ([] if runner.quick else [
        (0.0, NODE_PRIORITY), (EstimatorSettings.default().reorder_window_s, None)])
    for window, priority in runs:
        latency, sent, lateness, realtime_input, realtime_node = _latency_run(
            messages, window, warmup_s=LATENCY_WARMUP_S, node_priority=priority)
        if priority is not None and not realtime_node:
            print('  node_latency: SCHED_FIFO refused here; that run is skipped')
            continue
        latency_ms = latency * 1e3
        publisher = 'SCHED_FIFO' if realtime_input else 'normal priority'
        node = f'SCHED_FIFO {priority}' if realtime_node else 'normal priority'
        print(f'  node_latency reorder_window_s {window:g}, node at {node}: '
              f'{latency_ms.size}/{sent} IMU outputs, median {np.median(latency_ms):.2f} ms, p99 '
              f'{np.percentile(latency_ms, 99):.2f} ms, max {latency_ms.max():.2f} ms '
              f'({bag.stem}, {seconds - LATENCY_WARMUP_S:g} s at real time after '
              f'{LATENCY_WARMUP_S:g} s warm-up); input publisher ({publisher}) late by median '
              f'{np.median(lateness) * 1e3:.2f} ms, p99 {np.percentile(lateness, 99) * 1e3:.2f} '
              f'ms; load average {os.getloadavg()[0]:.1f}')
        if p99 is None:
            p99 = float(np.percentile(latency_ms, 99))
    return p99
