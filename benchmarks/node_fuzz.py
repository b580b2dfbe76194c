#!/usr/bin/env python3
"""
Live-node fuzz: malformed CDR on every input topic of a running ``estimator``.

Starts the real ``estimator`` executable in a namespace of its own and
publishes, over Fast DDS, the input messages of a bundled bag with malformed
messages mixed in (``--messages`` of them, spread over all four input
topics): truncated, random bytes, a wrong encapsulation header, strings that
are not valid UTF-8, length fields made large, and valid messages with bits
flipped. Checks, throughout and at the end, that the node is alive, that
every float it published is finite, and that what it received and dropped
(by reason, from ``/diagnostics``) adds up; then stops it with Ctrl-C (exit
status 0, no traceback). Prints a JSON summary; exit status 1 when a check
failed.

The node's inputs are made reliable with a deep queue (``qos_overrides``
parameters), so that every message sent reaches it.

``python benchmarks/node_fuzz.py --messages 10000`` (the issue's figure);
the suite runs it with a few hundred (``test_ros_node_hostile.py``).
"""

import argparse
import json
import math
import os
from pathlib import Path
import random
import signal
import struct
import subprocess
import sys
import time

REPO = Path(__file__).resolve().parent.parent
INPUT_TOPICS = ('air_data', 'air_data/dynamic_pressure', 'imu', 'control_surfaces')
KINDS = ('truncated', 'random_bytes', 'encapsulation', 'invalid_utf8', 'length_field',
         'bit_flips')
_ENCAPSULATIONS = (b'\x00\x00\x00\x00', b'\x00\x07\x00\x00', b'\x00\x06\x00\x00',
                   b'\x00\x0b\x00\x00', b'\x00\x03\x00\x00', b'\x01\x01\x00\x00',
                   b'\xff\xff\xff\xff')


def mutate(data: bytes, kind: str, rng: random.Random) -> bytes:
    """Return a malformed copy of the serialized message ``data`` (encapsulation, Header)."""
    if kind == 'truncated':
        return data[:rng.randrange(1, len(data))]
    if kind == 'random_bytes':
        return rng.randbytes(rng.randrange(1, 2 * len(data)))
    if kind == 'encapsulation':
        return rng.choice(_ENCAPSULATIONS + (rng.randbytes(4),)) + data[4:]
    if kind == 'invalid_utf8':
        # the Header's frame_id, or when it is empty (JointState) the first name: bytes
        # 0x80..0xff are never valid on their own in UTF-8
        out = bytearray(data)
        start, length = 16, struct.unpack_from('<I', data, 12)[0]
        if length <= 1:                     # '' then the names: count at 20, first at 24
            start, length = 28, struct.unpack_from('<I', data, 24)[0]
        for i in range(start, start + length - 1):
            out[i] = rng.randrange(0x80, 0x100)
        return bytes(out)
    if kind == 'length_field':
        out = bytearray(data)
        offset = rng.randrange(4, max(5, len(out) - 4)) & ~3
        struct.pack_into('<I', out, offset, rng.choice(
            (0xffffffff, 0x7fffffff, 0x10000, len(data), rng.randrange(1 << 32))))
        return bytes(out)
    out = bytearray(data)                   # bit flips: 1 to 16 anywhere
    for _ in range(rng.randrange(1, 17)):
        i = rng.randrange(len(out))
        out[i] ^= 1 << rng.randrange(8)
    return bytes(out)


def fuzz_stream(messages, count: int, seed: int):
    """
    Yield (topic, bytes, kind): the bag's ``messages`` with ``count`` malformed ones.

    ``messages`` are (topic, serialized) in stamp order; the malformed ones
    are spread evenly among them, each after a valid one of the same topic,
    cycling through the kinds; kind None for the valid messages.
    """
    rng = random.Random(seed)
    made = 0
    for k, (topic, data) in enumerate(messages):
        yield topic, data, None
        due = count * (k + 1) // len(messages)
        while made < due:
            kind = KINDS[made % len(KINDS)]
            yield topic, mutate(data, kind, rng), kind
            made += 1


def bag_inputs(bag: Path, seconds: float) -> list:
    """(topic, CDR bytes) of the bag's input topics, the first ``seconds`` of it."""
    from aerostate_ros.bag import BagReader
    from rclpy.serialization import serialize_message

    out, t0 = [], None
    for topic, _, msg in BagReader(bag).messages(list(INPUT_TOPICS)):
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        t0 = t if t0 is None else t0
        if t - t0 > seconds:
            break
        out.append((topic.lstrip('/'), serialize_message(msg)))
    return out


def finite_floats(msg) -> bool:
    """Every float of a published output message is finite."""
    from geometry_msgs.msg import WrenchStamped

    if isinstance(msg, WrenchStamped):
        f, m = msg.wrench.force, msg.wrench.torque
        values = (f.x, f.y, f.z, m.x, m.y, m.z)
    else:
        values = tuple(msg.position) + tuple(msg.velocity) + tuple(msg.effort)
    return all(math.isfinite(v) for v in values)


def _estimator_command() -> list:
    script = Path(sys.executable).with_name('estimator')
    if script.exists():
        return [str(script)]
    return [sys.executable, '-c', 'import sys; from aerostate_ros.ros import estimator_main; '
                                  'sys.exit(estimator_main())']


def run(count: int, seed: int, bag: Path, seconds: float, rate_hz: float) -> dict:
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(101 + os.getpid() % 100))
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TwistWithCovarianceStamped, WrenchStamped
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import FluidPressure, Imu, JointState
    from std_srvs.srv import Trigger

    namespace = f'/fuzz{os.getpid()}'
    messages = bag_inputs(bag, seconds)
    # inputs reliable with a deep queue (the QoS overrides): every message sent is delivered
    overrides = []
    for topic in INPUT_TOPICS:
        override = f'qos_overrides.{namespace}/{topic}.subscription'
        overrides += ['-p', f'{override}.reliability:=reliable',
                      '-p', f'{override}.depth:=10000']
    node_proc = subprocess.Popen(
        _estimator_command() + ['--ros-args', '-r', f'__ns:={namespace}', *overrides],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    context = Context()
    rclpy.init(args=[], context=context)
    node = rclpy.create_node('node_fuzz', namespace=namespace, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    summary = {'sent': {'valid': 0, **dict.fromkeys(KINDS, 0)}, 'problems': []}
    outputs = {'coefficients': 0, 'non_finite': 0}
    diagnostics = []

    def output(msg):
        outputs['coefficients'] += 1
        if not finite_floats(msg):
            outputs['non_finite'] += 1

    def diagnostic(msg):
        if any(s.name.startswith(f'{namespace[1:]}/') or s.name.startswith('aerostate_estimator')
               for s in msg.status):
            diagnostics.append(msg)

    types = {'air_data': TwistWithCovarianceStamped, 'air_data/dynamic_pressure': FluidPressure,
             'imu': Imu, 'control_surfaces': JointState}
    deep = QoSProfile(depth=1000)
    try:
        pubs = {t: node.create_publisher(cls, t, deep) for t, cls in types.items()}
        subs = [node.create_subscription(WrenchStamped, t, output, deep)
                for t in ('aero/coefficients', 'aero/coefficients_measured')]
        subs.append(node.create_subscription(JointState, 'aero/flow_state', output, deep))
        subs.append(node.create_subscription(DiagnosticArray, '/diagnostics', diagnostic, 100))
        reset = node.create_client(Trigger, 'aerostate_estimator/reset')
        deadline = time.monotonic() + 60.0
        while not (reset.service_is_ready()
                   and all(p.get_subscription_count() for p in pubs.values())
                   and all(s.get_publisher_count() for s in subs[:3])):
            if node_proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError('the estimator did not come up')
            executor.spin_once(timeout_sec=0.05)
        period = 1.0 / rate_hz
        next_send = time.monotonic()
        for i, (topic, data, kind) in enumerate(fuzz_stream(messages, count, seed)):
            try:
                pubs[topic].publish(data)
            except Exception as exc:    # rclpy refuses some bytes itself: not sent
                summary['problems'].append(f'not sent ({kind}): {type(exc).__name__}')
                continue
            summary['sent']['valid' if kind is None else kind] += 1
            next_send += period
            while time.monotonic() < next_send:
                executor.spin_once(timeout_sec=max(0.0, next_send - time.monotonic()))
            if i % 200 == 0 and node_proc.poll() is not None:
                raise RuntimeError(f'the estimator ended after {i} messages')
        # a report covering everything sent
        end = time.monotonic()
        count_before = len(diagnostics)
        while len(diagnostics) < count_before + 2 and time.monotonic() < end + 10.0:
            executor.spin_once(timeout_sec=0.1)
        alive = node_proc.poll() is None
    finally:
        node_proc.send_signal(signal.SIGINT)
        try:
            out, err = node_proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            node_proc.kill()
            out, err = node_proc.communicate()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)

    summary['alive_throughout'] = alive
    summary['exit_status'] = node_proc.returncode
    summary['traceback'] = 'Traceback' in err or 'Traceback' in out
    summary['outputs'] = outputs
    summary['received'], summary['dropped'] = {}, {}
    for s in (diagnostics[-1].status if diagnostics else ()):
        values = {kv.key: kv.value for kv in s.values}
        if ': input ' in s.name:
            topic = s.name.split(': input ', 1)[1]
            summary['received'][topic] = int(values['received'])
            summary['dropped'][topic] = {k[len('dropped_'):]: int(v) for k, v in values.items()
                                         if k.startswith('dropped_') and v != '0'}
        if s.name.endswith(': filter'):
            summary['callback_errors'] = int(values['callback_errors'])
    checks = {
        'alive throughout': alive,
        'exit status 0 on Ctrl-C': node_proc.returncode == 0,
        'no traceback': not summary['traceback'],
        'estimates published': outputs['coefficients'] > 0,
        'every published float finite': outputs['non_finite'] == 0,
        'a /diagnostics report after the last message': bool(diagnostics),
        'every message sent received': sum(summary['received'].values())
        == sum(summary['sent'].values()),
        'no callback error': summary.get('callback_errors') == 0,
    }
    summary['failed'] = [name for name, ok in checks.items() if not ok]
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--messages', type=int, default=10_000,
                        help='malformed messages to send (default 10000)')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--bag', type=Path, default=REPO / 'bags' / 'pitch_up_60.mcap')
    parser.add_argument('--seconds', type=float, default=4.0,
                        help="of the bag's input messages to interleave them with")
    parser.add_argument('--rate', type=float, default=2000.0,
                        help='messages per second sent (default 2000)')
    args = parser.parse_args()
    summary = run(args.messages, args.seed, args.bag, args.seconds, args.rate)
    print(json.dumps(summary, indent=1))
    return 1 if summary['failed'] else 0


if __name__ == '__main__':
    sys.exit(main())
