"""
Replay through the node (player -> estimator node -> recorder over real rclpy / Fast DDS).

The central property: on every bundled bag, the estimates of the replay
through the node equal those of ``aerostate replay --direct`` (the core run
without ROS) to 1e-9, both as the Estimate objects the node published and
as the messages the recorder wrote into the output bag; nothing is dropped
on the way. What could make the two paths differ is the way through ROS
(order, losses, conversions, clock, end of stream), the same in every second
of a bag: so each bag is compared over its first :data:`SLICE_S` seconds (a
copy of the bag cut there, every topic), the demo's pitch-up bag over its
whole length -- a third of the messages of all the bags, for the same
guarantee.
"""

import csv
from pathlib import Path
import threading

from aerostate_ros import records
from aerostate_ros.bag import BagReader, BagWriter, message_class, type_name_of
from aerostate_ros.errors import AerostateError
from aerostate_ros.inputs import resolve_name
from aerostate_ros.replay.direct import load_settings, run_direct
from aerostate_ros.replay.through_node import replay_through_node
from aerostate_ros.ros.estimator_node import (
    measured_for_publication,
    OUTPUT_TOPICS,
    TOPIC_COEFFICIENTS,
    TOPIC_COEFFICIENTS_MEASURED,
    TOPIC_FLOW_STATE,
)
from aerostate_ros.wire.messages import air_data_to_msg, coefficients_from_msg, stamp_to_seconds
import numpy as np
import pytest
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parent.parent
BAGS = sorted((REPO / 'bags').glob('*.mcap'))
ESTIMATE_ARRAYS = ('state', 'state_rate', 'state_std', 'coefficients', 'measured', 'quasi_steady')
ESTIMATE_SCALARS = ('t', 'alpha', 'beta', 'airspeed', 'qbar', 'alpha_dot', 'beta_dot', 'margin')
TOLERANCE = 1e-9
SLICE_S = 6.0
WHOLE_BAG = 'pitch_up_90'       # the bag of `make demo`, compared over all of it


def assert_close(a, b, what):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, what
    assert np.array_equal(np.isnan(a), np.isnan(b)), what
    finite = np.isfinite(a)
    worst = float(np.max(np.abs(a[finite] - b[finite]), initial=0.0))
    assert worst <= TOLERANCE, f'{what}: differs by {worst:g}'


def recorded(path, topic):
    return [msg for _, _, msg in BagReader(path).messages(topic)]


def input_counts(bag):
    """Messages per input topic, under the node's (relative) name of the topic."""
    names = [records.TOPIC_AIR_DATA, records.TOPIC_IMU, records.TOPIC_DYNAMIC_PRESSURE,
             records.TOPIC_CONTROLS]
    node_topic = {resolve_name(name): name for name in names}
    counts = {}
    for topic, _, _ in BagReader(bag).messages(names, raw=True):
        counts[node_topic[topic]] = counts.get(node_topic[topic], 0) + 1
    return counts


def sliced(bag, out_dir):
    """
    Return ``bag`` itself, or a copy of its first SLICE_S seconds.

    ``bag`` itself if it is :data:`WHOLE_BAG` or no longer than :data:`SLICE_S`; the copy has every
    topic, the same bytes, log times and metadata.
    """
    reader = BagReader(bag)
    messages = list(reader.messages(raw=True))
    end = messages[0][1] + int(SLICE_S * 1e9)
    if bag.stem == WHOLE_BAG or messages[-1][1] <= end:
        return bag
    out = out_dir / bag.name
    with BagWriter(out, reader.metadata()) as writer:
        for topic, type_name in reader.topics().items():
            writer.add_topic(topic, message_class(type_name))
        for topic, time_ns, data in messages:
            if time_ns <= end:
                writer.write_serialized(topic, data, time_ns)
    return out


@pytest.mark.parametrize('bag', BAGS, ids=lambda p: p.stem)
def test_node_replay_equals_direct_replay(bag, tmp_path):
    bag = sliced(bag, tmp_path)
    settings = load_settings()
    direct = run_direct(bag, settings, smooth=False)
    out = tmp_path / 'node.mcap'
    node = replay_through_node(bag, out, settings, smooth=False, progress=False)

    # nothing lost between player, node and recorder
    assert node.node.messages_in == input_counts(bag)
    assert all(v == 0 for d in node.node.dropped.values() for v in d.values())
    n = len(direct.estimates)
    assert n > 500 and len(node.estimates) == n
    assert repr(node.health) == repr(direct.health)      # NaN == NaN in its text

    for name in ESTIMATE_SCALARS + ESTIMATE_ARRAYS:
        assert_close([getattr(e, name) for e in direct.estimates],
                     [getattr(e, name) for e in node.estimates], f'Estimate.{name}')
    assert [e.test_ratios.keys() for e in direct.estimates] == \
        [e.test_ratios.keys() for e in node.estimates]
    assert_close([v for e in direct.estimates for v in e.test_ratios.values()],
                 [v for e in node.estimates for v in e.test_ratios.values()], 'test ratios')
    assert [e.stale for e in direct.estimates] == [e.stale for e in node.estimates]

    # what went over DDS into the output bag is the same
    coefficients = recorded(out, TOPIC_COEFFICIENTS)
    measured = recorded(out, TOPIC_COEFFICIENTS_MEASURED)
    flow = recorded(out, TOPIC_FLOW_STATE)
    assert len(coefficients) == len(measured) == len(flow) == n
    t = np.array([e.t for e in direct.estimates])
    assert_close([stamp_to_seconds(m.header.stamp) for m in coefficients], t, 'stamps')
    assert_close([coefficients_from_msg(m).values for m in coefficients],
                 [e.coefficients for e in direct.estimates], 'aero/coefficients')
    # published: the measured values, the model's where not measured (all finite)
    assert_close([coefficients_from_msg(m).values for m in measured],
                 [measured_for_publication(e) for e in direct.estimates],
                 'aero/coefficients_measured')
    assert all(np.isfinite(coefficients_from_msg(m).values).all() for m in measured)
    assert_close([m.position for m in flow], [e.state for e in direct.estimates],
                 'aero/flow_state position')
    assert_close([m.velocity for m in flow], [e.state_rate for e in direct.estimates],
                 'aero/flow_state velocity')
    assert_close([m.effort for m in flow], [e.state_std for e in direct.estimates],
                 'aero/flow_state effort')
    assert list(flow[0].name) == list(direct.estimates[0].state_names)
    assert BagReader(out).topics()['/diagnostics'] == 'diagnostic_msgs/msg/DiagnosticArray'


def _shortest_bag():
    return min(BAGS, key=lambda p: p.stat().st_size)


def test_rate_paces_the_replay_in_bag_time(tmp_path):
    bag = _shortest_bag()
    result = replay_through_node(bag, tmp_path / 'out.mcap', load_settings(), rate=8.0,
                                 smooth=False, progress=False)
    # paced: the wall time cannot be shorter than bag time / rate
    assert result.elapsed_s >= result.duration_s / 8.0


def test_replay_is_invisible_to_the_ros_graph(tmp_path, ros_context):
    """The replay's private context has discovery off: a node on this domain sees none of it."""
    heard = []
    listener = rclpy.create_node('aerostate_listener', context=ros_context)
    listener.create_subscription(Imu, records.TOPIC_IMU, heard.append, qos_profile_sensor_data)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(listener)
    seen_nodes = set()
    done = threading.Event()
    failure = []

    def replay():
        try:
            replay_through_node(_shortest_bag(), tmp_path / 'out.mcap', load_settings(),
                                rate=4.0, smooth=False, progress=False)
        except Exception as exc:   # reported by the main thread
            failure.append(exc)
        finally:
            done.set()

    thread = threading.Thread(target=replay)
    thread.start()
    while not done.is_set():
        executor.spin_once(timeout_sec=0.05)
        seen_nodes.update(listener.get_node_names())
    thread.join()
    executor.shutdown()
    assert not failure, failure
    assert 'aerostate_estimator' not in seen_nodes and 'aerostate_replay_player' not in seen_nodes
    assert heard == []


def test_replay_errors_name_the_problem(tmp_path):
    settings = load_settings()
    with pytest.raises(AerostateError, match='no such file'):
        replay_through_node(tmp_path / 'missing.mcap', tmp_path / 'o.mcap', settings,
                            progress=False)
    for rate in (0.0, 1e-300, 1e9, float('nan')):     # 1e-300: a replay that never ends
        with pytest.raises(AerostateError, match='--rate'):
            replay_through_node(_shortest_bag(), tmp_path / 'o.mcap', settings, rate=rate,
                                progress=False)
    with pytest.raises(AerostateError, match='input file'):
        replay_through_node(_shortest_bag(), _shortest_bag(), settings, progress=False)
    no_imu = tmp_path / 'no_imu.mcap'
    with BagWriter(no_imu, {}) as writer:
        writer.write(records.TOPIC_AIR_DATA, air_data_to_msg(
            records.AirData.from_angles(0.0, 100.0, 0.1, 0.0)))
    with pytest.raises(AerostateError, match='imu'):
        replay_through_node(no_imu, tmp_path / 'o.mcap', settings, progress=False)
    assert not (tmp_path / 'o.mcap').exists()


def _read_csv(path):
    with open(path, newline='') as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    return header, np.array([[float(v) for v in row] for row in body])


def test_cli_replay_through_the_node_writes_the_direct_csv_and_a_rosbag2_bag(run_aerostate,
                                                                             tmp_path):
    from rosbags.highlevel import AnyReader

    bag = REPO / 'bags' / 'tunnel_free_pitch.mcap'      # short, and the estimator's model
    out, node_csv, direct_csv, plot = (tmp_path / n for n in
                                       ('out.mcap', 'node.csv', 'direct.csv', 'node.png'))
    node = run_aerostate('replay', bag, '--out', out, '--csv', node_csv, '--plot', plot)
    assert node.returncode == 0, node.stderr
    assert 'Traceback' not in node.stderr
    direct = run_aerostate('replay', bag, '--direct', '--csv', direct_csv)
    assert direct.returncode == 0, direct.stderr
    assert 'x RMSE, filter' in node.stdout          # the summary table of the direct mode
    assert plot.stat().st_size > 10_000

    header, values = _read_csv(node_csv)
    direct_header, direct_values = _read_csv(direct_csv)
    assert header == direct_header and {'t_s', 'x', 'x_std', 'x_true'} <= set(header)
    assert_close(values, direct_values, 'CSV of the replay through the node vs --direct')

    with AnyReader([out]) as reader:                 # an independent rosbag2/MCAP reader
        types = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
    # every output of the node's contract, under its fully qualified name
    assert types == {'/' + topic.lstrip('/'): type_name_of(cls)
                     for topic, cls in OUTPUT_TOPICS.items()}
    assert types['/' + TOPIC_COEFFICIENTS] == 'geometry_msgs/msg/WrenchStamped'
    assert len({counts[topic] for topic in types if topic.startswith('/aero/')}) == 1
    assert counts['/' + TOPIC_COEFFICIENTS] == len(values)


def test_cli_replay_errors_are_one_line(run_aerostate, tmp_path):
    bag = _shortest_bag()
    for args, words in (
            (('--csv', tmp_path / 'a.csv'), '--out'),                     # node mode needs it
            (('--out', tmp_path / 'a.mcap', '--csv', tmp_path / 'a.csv', '--rate', '-2'),
             '--rate'),
            (('--direct', '--out', tmp_path / 'a.mcap', '--csv', tmp_path / 'a.csv'), '--out'),
    ):
        proc = run_aerostate('replay', bag, *args)
        assert proc.returncode == 2, (args, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0] and 'Traceback' not in proc.stderr, \
            proc.stderr
    assert not (tmp_path / 'a.csv').exists() and not (tmp_path / 'a.mcap').exists()
