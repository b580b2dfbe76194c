"""
Bag I/O: MCAP files as rosbag2 (Jazzy) writes them, read back three ways.

Real files only. A bag with every message type the project records is written
once per module and read with our BagReader, with rosbags' AnyReader (which
builds its types from the ros2msg schemas stored in the file) and with the
mcap_ros2 decoder (which parses the schema text too).
"""

import copy
import itertools
import json
import math
import os
from pathlib import Path
import random
import re
import struct

from aerostate_ros import records
from aerostate_ros.bag import BagReader, BagWriter, full_definition, mcap_io, msgdefs
from aerostate_ros.errors import AerostateError, InvalidInput
from aerostate_ros.inputs import BY_DEFAULT_TOPIC
from aerostate_ros.wire.cdr import (
    canonical_cdr,
    coefficients_to_cdr,
    flow_state_to_cdr,
    imu_from_cdr,
    NotCdr,
)
from aerostate_ros.wire.messages import (
    air_data_from_msg,
    air_data_to_msg,
    coefficients_to_msg,
    controls_from_msg,
    controls_to_msg,
    dynamic_pressure_from_msg,
    dynamic_pressure_to_msg,
    flow_state_to_msg,
    imu_from_msg,
    imu_to_msg,
)
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TwistWithCovarianceStamped, WrenchStamped
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, Imu, JointState
from std_msgs.msg import Empty, String
import yaml

T0 = 1_700_000_000 * 10**9
DT = 10_000_000  # 100 Hz
N = 25

TOPICS = {
    '/aero/twist': 'geometry_msgs/msg/TwistWithCovarianceStamped',
    '/air/pressure': 'sensor_msgs/msg/FluidPressure',
    '/imu': 'sensor_msgs/msg/Imu',
    '/joint_states': 'sensor_msgs/msg/JointState',
    '/wrench': 'geometry_msgs/msg/WrenchStamped',
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
METADATA = {'preset': 'f16_pitch_ramp', 'seed': '42',
            'configuration': 'a: 1\nb: [2, 3]\n', 'version': '0.1.0'}


def stamp(ns):
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def make_messages(i):
    """(topic, msg, time_ns or None) for sample i; values vary with i."""
    t = T0 + i * DT
    x = 0.1 * i
    tw = TwistWithCovarianceStamped()
    tw.header.stamp, tw.header.frame_id = stamp(t), 'body'
    tw.twist.twist.linear.x, tw.twist.twist.linear.z = 30.0 + x, -1.5 * x
    tw.twist.twist.angular.y = math.sin(x)
    tw.twist.covariance = [float(k) * (1 + x) for k in range(36)]
    fp = FluidPressure()
    fp.header.stamp, fp.header.frame_id = stamp(t + 1000), 'pitot'
    fp.fluid_pressure, fp.variance = 101325.0 - 3.0 * i, 0.25
    imu = Imu()
    imu.header.stamp, imu.header.frame_id = stamp(t + 2000), 'imu'
    imu.orientation.w, imu.orientation.x = math.cos(x / 2), math.sin(x / 2)
    imu.orientation_covariance = [0.01 * k for k in range(9)]
    imu.angular_velocity.y = 0.3 * x
    imu.linear_acceleration.z = -9.81 + x
    imu.linear_acceleration_covariance = [1e-3] * 9
    js = JointState()
    js.header.stamp = stamp(t + 3000)
    js.name = ['elevator', 'aileron']
    js.position = [0.05 * x, -0.01 * i]
    js.velocity = [0.5, 0.0]
    ws = WrenchStamped()
    ws.header.stamp, ws.header.frame_id = stamp(t + 4000), 'body'
    ws.wrench.force.x, ws.wrench.torque.y = 12.5 * x, -0.75 * x
    clk = Clock(clock=stamp(t))
    out = [
        ('/aero/twist', tw, None),
        ('/air/pressure', fp, None),
        ('/imu', imu, None),
        ('/joint_states', js, None),
        ('/wrench', ws, None),
        ('/clock', clk, t),
    ]
    if i % 5 == 0:
        da = DiagnosticArray()
        da.header.stamp = stamp(t + 5000)
        da.status = [
            DiagnosticStatus(
                level=DiagnosticStatus.WARN if i else DiagnosticStatus.OK,
                name='aerostate/estimator',
                message=f'sample {i}',
                hardware_id='sim',
                values=[KeyValue(key='x_sep', value=f'{0.5 + 0.01 * i:.3f}')],
            )
        ]
        out.append(('/diagnostics', da, None))
    return out


def log_time(topic, msg, time_ns):
    if time_ns is not None:
        return time_ns
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def write_sample_bag(path, chunk_size=mcap_io.DEFAULT_CHUNK_SIZE, n=N):
    """Write the sample bag; return the expected (topic, time, msg) in log-time order."""
    expected = []
    with BagWriter(path, METADATA, chunk_size=chunk_size) as bag:
        bag.add_topic('/imu', Imu, qos='sensor_data')
        for i in range(n):
            for topic, msg, time_ns in make_messages(i):
                bag.write(topic, msg, time_ns)
                expected.append((topic, log_time(topic, msg, time_ns), msg))
    expected.sort(key=lambda e: e[1])
    return expected


@pytest.fixture(scope='module')
def sample(tmp_path_factory):
    path = tmp_path_factory.mktemp('bag') / 'sample.mcap'
    expected = write_sample_bag(str(path))
    return str(path), expected


def _byte(value):
    # rclpy gives a .msg `byte` as a 1-byte bytes object; other readers give an int
    return value[0] if isinstance(value, bytes) and len(value) == 1 else value


def assert_same(ours, other, where='msg'):
    """Field-by-field comparison of a generated rclpy message with another reader's object."""
    for field in ours.get_fields_and_field_types():
        a, b = getattr(ours, field), getattr(other, field)
        here = f'{where}.{field}'
        if hasattr(a, 'get_fields_and_field_types'):
            assert_same(a, b, here)
        elif isinstance(a, (str, bytes, int, float, bool)):
            assert _byte(a) == _byte(b), here
        else:  # sequences and arrays: list, array.array, numpy
            a, b = list(a), list(b)
            assert len(a) == len(b), here
            for k, (x, y) in enumerate(zip(a, b)):
                if hasattr(x, 'get_fields_and_field_types'):
                    assert_same(x, y, f'{here}[{k}]')
                else:
                    assert x == y, f'{here}[{k}]'


def assert_one_line_error(excinfo, path, *words):
    text = str(excinfo.value)
    assert '\n' not in text
    assert str(path) in text
    for word in words:
        assert word in text, text


# -- the file layout -------------------------------------------------------


def test_layout_matches_rosbag2(sample):
    path, expected = sample
    with open(path, 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == 'ros2'
        assert header.library.startswith('aerostate_ros ')
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == set(TOPICS.values())
        for name, schema in schemas.items():
            assert schema.encoding == 'ros2msg'
            assert schema.data.decode() == full_definition(name)
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == set(TOPICS)
        for topic, channel in channels.items():
            assert channel.message_encoding == 'cdr'
            assert summary.schemas[channel.schema_id].name == TOPICS[topic]
            assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
            profiles = yaml.safe_load(channel.metadata['offered_qos_profiles'])
            assert isinstance(profiles, list) and len(profiles) == 1
            assert list(profiles[0]) == [
                'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
                'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions',
            ]
            assert profiles[0]['history'] == 'keep_last'
            assert profiles[0]['durability'] == 'volatile'
            assert profiles[0]['deadline'] == {'sec': 0, 'nsec': 0}
            want = ('best_effort', 5) if topic == '/imu' else ('reliable', 10)
            assert (profiles[0]['reliability'], profiles[0]['depth']) == want
            pkg, _, name = TOPICS[topic].split('/')
            with open(msgdefs._interface_file(pkg, name, '.json')) as jf:
                expected_hash = json.load(jf)['type_hashes'][0]['hash_string']
                assert channel.metadata['topic_type_hash'] == expected_hash
        stats = summary.statistics
        assert stats.message_count == len(expected)
        assert summary.chunk_indexes and all(
            c.compression == 'zstd' for c in summary.chunk_indexes)
        # the project metadata record
        records = {m.name: m.metadata for m in reader.iter_metadata()}
        assert set(records) == {'aerostate', 'rosbag2'}    # the latter: test_bag_names.py
        assert records['aerostate'] == METADATA
        # log/publish time = header stamp (or the explicit time); sequence per channel
        f.seek(0)
        by_topic = {}
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            by_topic.setdefault(channel.topic, []).append(message)
    for topic, messages in by_topic.items():
        assert [m.sequence for m in messages] == list(range(len(messages)))
        want = [t for tp, t, _ in expected if tp == topic]
        assert sorted(m.log_time for m in messages) == want
        assert all(m.publish_time == m.log_time for m in messages)


def test_schema_text_is_rosbag2_concatenation():
    text = full_definition('geometry_msgs/msg/TwistWithCovarianceStamped')
    delimiter = '\n' + '=' * 80 + '\n'
    root, *sections = text.split(delimiter)
    with open(msgdefs._interface_file('geometry_msgs', 'TwistWithCovarianceStamped', '.msg')) as f:
        assert root == f.read()
    names = [s.split('\n', 1)[0] for s in sections]
    assert names == [
        'MSG: geometry_msgs/TwistWithCovariance',
        'MSG: geometry_msgs/Twist',
        'MSG: geometry_msgs/Vector3',
        'MSG: std_msgs/Header',
        'MSG: builtin_interfaces/Time',
    ]


def test_dependency_parse_agrees_with_rosbag2_regex():
    """Our line parser vs the regex rosbag2_cpp uses, over every installed .msg file."""
    rosbag2_regex = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
    primitives = msgdefs.PRIMITIVE_TYPES - {'wstring'}
    share = msgdefs._interface_file('std_msgs', 'Header', '.msg').parents[2]
    files = sorted(share.glob('*/msg/*.msg'))
    assert len(files) > 50
    for path in files:
        pkg = path.parts[-3]
        text = path.read_text()
        oracle = set()
        for match in rosbag2_regex.finditer(text):
            typ = match.group(1)
            if typ not in primitives:
                oracle.add(typ if '/' in typ else f'{pkg}/{typ}')
        assert msgdefs.msg_dependencies(text, pkg) == oracle, path


def test_canonical_cdr_is_what_rosbags_serializes():
    """Check rclpy's bytes, cut to length, zero-padded, against an independent CDR encoder."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    samples = [m for i in (0, 7) for _, m, _ in make_messages(i)]
    samples += [JointState(), Empty(), String(data='abc'), JointState(name=['a'], effort=[1.0])]
    for msg in samples:
        type_name = msgdefs.type_name_of(msg)
        raw = serialize_message(msg)
        data = canonical_cdr(raw, type(msg))
        assert len(data) <= len(raw)
        assert deserialize_message(data, type(msg)) == msg
        assert typestore.serialize_cdr(
            typestore.deserialize_cdr(data, type_name), type_name) == data


def test_same_messages_give_the_same_file(tmp_path):
    # the file name is part of the bag (the rosbag2 record's relative_file_paths)
    (tmp_path / 'a').mkdir()
    (tmp_path / 'b').mkdir()
    write_sample_bag(tmp_path / 'a' / 'bag.mcap', n=6)
    write_sample_bag(tmp_path / 'b' / 'bag.mcap', n=6)
    assert (tmp_path / 'a' / 'bag.mcap').read_bytes() == (tmp_path / 'b' / 'bag.mcap').read_bytes()


# -- reading back ----------------------------------------------------------


def test_own_reader_round_trip(sample):
    path, expected = sample
    with BagReader(path) as bag:
        assert bag.topics() == TOPICS
        assert bag.metadata() == METADATA
        assert bag.message_count == len(expected)
        assert bag.damaged is None and bag.truncated is None
        got = list(bag.messages())
        assert [(t, ns) for t, ns, _ in got] == [(t, ns) for t, ns, _ in expected]
        assert all(m == e for (_, _, m), (_, _, e) in zip(got, expected))
        only = list(bag.messages(topics=['/clock', '/diagnostics']))
        assert {t for t, _, _ in only} == {'/clock', '/diagnostics'}
        assert len(only) == N + len(range(0, N, 5))
        bag.require({'/imu': 'sensor_msgs/msg/Imu', '/clock': Clock,
                    '/wrench': 'geometry_msgs/WrenchStamped'})


def test_raw_read_and_serialized_write_give_the_same_file(sample, tmp_path):
    """
    messages(raw=True) gives the stored CDR.

    Write_serialized() of rclpy's (padded, garbage-carrying) bytes stores what write() of
    the message stores.
    """
    path, expected = sample
    with BagReader(path) as bag:
        raw = list(bag.messages(raw=True))
    assert [(t, ns) for t, ns, _ in raw] == [(t, ns) for t, ns, _ in expected]
    assert all(deserialize_message(data, type(msg)) == msg
               for (_, _, data), (_, _, msg) in zip(raw, expected))
    copy = tmp_path / 'copy.mcap'
    with BagWriter(copy, METADATA) as bag:
        bag.add_topic('/imu', Imu, qos='sensor_data')
        for topic, type_name in TOPICS.items():
            bag.add_topic(topic, type_name)
        for topic, time_ns, msg in expected:
            bag.write_serialized(topic, serialize_message(msg), time_ns)
    with BagReader(copy) as bag:
        assert list(bag.messages(raw=True)) == raw
    with pytest.raises(ValueError, match='not registered'):
        with BagWriter(tmp_path / 'bad.mcap') as bag:
            bag.write_serialized('/unknown', raw[0][2])


@pytest.mark.parametrize('order, chunk_size', [
    ('in_time_order', 2000), ('ties', 2000), ('jittered', 2000), ('random', 2000),
    ('random', mcap_io.DEFAULT_CHUNK_SIZE),     # one chunk: its messages sorted
])
def test_read_order_is_mcaps_log_time_order(tmp_path, order, chunk_size):
    """
    Chunks in time order are sorted one by one.

    The result equals mcap's heap merge, as does the merge used when chunks overlap in
    time.
    """
    rng = random.Random(7)
    path = tmp_path / f'{order}.mcap'
    with BagWriter(path, chunk_size=chunk_size) as bag:
        for i in range(600):
            t = {'in_time_order': T0 + i * DT, 'ties': T0 + (i // 7) * DT,
                 'jittered': T0 + i * DT + rng.randrange(-3 * DT, 3 * DT),
                 'random': T0 + rng.randrange(600 * DT)}[order]
            msg = WrenchStamped()
            msg.wrench.force.x = float(i)
            bag.write(rng.choice(['/a', '/b', '/c']), msg, t)
    for topics in (None, ['/a'], ['/b', '/c']):
        with open(path, 'rb') as f:
            mcap_order = [(c.topic, m.log_time, m.data) for _, c, m in
                          make_reader(f).iter_messages(topics=topics, log_time_order=True)]
        assert len(mcap_order) > 100
        assert list(BagReader(path).messages(topics, raw=True)) == mcap_order


def test_rosbags_reader_reads_schemas_from_file(sample):
    path, expected = sample
    with AnyReader([Path(path)]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        got = []
        for connection, timestamp, raw in reader.messages():
            got.append((connection.topic, timestamp, reader.deserialize(raw, connection.msgtype)))
        # the type descriptions rosbags derives from our schema text hash to the official hashes
        for topic, msgtype in TOPICS.items():
            assert reader.typestore.hash_rihs01(msgtype) == msgdefs.type_hash(msgtype), topic
    assert [(t, ns) for t, ns, _ in got] == [(t, ns) for t, ns, _ in expected]
    for (_, _, theirs), (topic, _, ours) in zip(got, expected):
        assert_same(ours, theirs, topic)


def test_mcap_ros2_decoder_parses_schema_text(sample):
    path, expected = sample
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        got = [
            (channel.topic, message.log_time, decoded)
            for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True)
        ]
    assert [(t, ns) for t, ns, _ in got] == [(t, ns) for t, ns, _ in expected]
    for (_, _, theirs), (topic, _, ours) in zip(got, expected):
        assert_same(ours, theirs, topic)


def test_require_names_missing_topic_and_wrong_type(sample):
    path, _ = sample
    bag = BagReader(path)
    with pytest.raises(AerostateError) as excinfo:
        bag.require({'/imu': Imu, '/airdata': 'sensor_msgs/msg/FluidPressure'})
    assert_one_line_error(excinfo, path, 'missing topic /airdata', 'sensor_msgs/msg/FluidPressure')
    with pytest.raises(AerostateError) as excinfo:
        bag.require({'/imu': 'sensor_msgs/msg/MagneticField'})
    assert_one_line_error(excinfo, path, '/imu', 'sensor_msgs/msg/Imu',
                          'sensor_msgs/msg/MagneticField')


# -- bad input files ---------------------------------------------------------


def test_missing_empty_and_garbage_files(tmp_path):
    missing = tmp_path / 'nope.mcap'
    with pytest.raises(AerostateError) as excinfo:
        BagReader(missing)
    assert_one_line_error(excinfo, missing, 'no such file')

    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    with pytest.raises(AerostateError) as excinfo:
        BagReader(empty)
    assert_one_line_error(excinfo, empty, 'empty')

    garbage = tmp_path / 'garbage.mcap'
    garbage.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(AerostateError) as excinfo:
        BagReader(garbage)
    assert_one_line_error(excinfo, garbage, 'not an MCAP file')

    stub = tmp_path / 'stub.mcap'
    stub.write_bytes(mcap_io.MAGIC[:5])
    with pytest.raises(AerostateError) as excinfo:
        BagReader(stub)
    assert_one_line_error(excinfo, stub, 'truncated')


def test_unsupported_message_encoding(tmp_path):
    path = tmp_path / 'json.mcap'
    with open(path, 'wb') as f:
        writer = Writer(f)
        writer.start(profile='', library='test')
        schema = writer.register_schema('Point', 'jsonschema', b'{}')
        channel = writer.register_channel('/points', 'json', schema)
        writer.add_message(channel, log_time=1, data=b'{"x": 1}', publish_time=1)
        writer.finish()
    with pytest.raises(AerostateError) as excinfo:
        BagReader(path)
    assert_one_line_error(excinfo, path, '/points', "'json'", 'cdr')


@pytest.fixture(scope='module')
def chunked(tmp_path_factory):
    """Return a bag with many small chunks (so a cut leaves whole chunks before it)."""
    path = tmp_path_factory.mktemp('chunked') / 'chunked.mcap'
    expected = write_sample_bag(str(path), chunk_size=4096, n=60)
    return str(path), expected


def test_truncated_file_is_an_error(chunked, tmp_path):
    path, _ = chunked
    data = Path(path).read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[: len(data) * 6 // 10])
    with pytest.raises(AerostateError) as excinfo:
        BagReader(cut)
    assert_one_line_error(excinfo, cut, 'truncated or corrupt', 'salvage')


def test_salvage_reads_up_to_the_damage(chunked, tmp_path):
    path, expected = chunked
    data = Path(path).read_bytes()
    with open(path, 'rb') as f:
        chunk_starts = sorted(c.chunk_start_offset
                              for c in make_reader(f).get_summary().chunk_indexes)
    assert len(chunk_starts) > 10
    # cut in the middle of the 9th chunk: the first eight survive whole (the
    # first few hold the schema and channel records)
    cut_at = (chunk_starts[8] + chunk_starts[9]) // 2
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:cut_at])

    bag = BagReader(cut, salvage=True)
    assert bag.damaged and bag.truncated
    assert bag.topics() == TOPICS
    assert bag.metadata() == METADATA
    got = list(bag.messages())
    assert 0 < len(got) < len(expected)
    assert bag.message_count == len(got)
    # what came back is exactly the first messages of the recording, in order
    assert [(t, ns) for t, ns, _ in got] == [(t, ns) for t, ns, _ in expected[: len(got)]]
    assert all(m == e for (_, _, m), (_, _, e) in zip(got, expected))
    assert 'stopped at byte' in bag.truncated and '\n' not in bag.truncated

    # an intact file read in salvage mode: everything, nothing flagged
    whole = BagReader(path, salvage=True)
    assert len(list(whole.messages())) == len(expected)
    assert whole.damaged is None and whole.truncated is None


def test_salvage_with_only_the_summary_lost(chunked, tmp_path):
    path, expected = chunked
    with open(path, 'rb') as f:
        f.seek(-(8 + 29), os.SEEK_END)
        summary_start = struct.unpack('<Q', f.read(29)[9:17])[0]
    cut = tmp_path / 'nosummary.mcap'
    cut.write_bytes(Path(path).read_bytes()[:summary_start])  # data section ends with DataEnd
    with pytest.raises(AerostateError) as excinfo:
        BagReader(cut)
    assert_one_line_error(excinfo, cut, 'truncated or corrupt')
    bag = BagReader(cut, salvage=True)
    got = list(bag.messages())
    assert bag.damaged and bag.truncated is None
    assert [(t, ns) for t, ns, _ in got] == [(t, ns) for t, ns, _ in expected]
    assert all(m == e for (_, _, m), (_, _, e) in zip(got, expected))
    assert [t for t, _, _ in bag.messages(topics='/clock')] == ['/clock'] * 60


def test_corrupt_chunk_with_intact_summary(chunked, tmp_path):
    path, expected = chunked
    data = bytearray(Path(path).read_bytes())
    with open(path, 'rb') as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    bad = chunks[2]
    middle = bad.chunk_start_offset + bad.chunk_length // 2
    data[middle: middle + 16] = bytes(16)
    broken = tmp_path / 'broken.mcap'
    broken.write_bytes(bytes(data))

    bag = BagReader(broken)  # summary and footer are fine: opens
    with pytest.raises(AerostateError) as excinfo:
        list(bag.messages())
    assert_one_line_error(excinfo, broken, 'corrupt')

    bag = BagReader(broken, salvage=True)
    got = list(bag.messages())
    assert bag.truncated and bag.damaged
    first_bad_time = bad.message_start_time
    assert got and all(ns <= first_bad_time for _, ns, _ in got)
    assert [(t, ns) for t, ns, _ in got] == [(t, ns) for t, ns, _ in expected[: len(got)]]


# -- atomic output -------------------------------------------------------------


def test_exception_leaves_no_file(tmp_path):
    path = tmp_path / 'out.mcap'
    with pytest.raises(RuntimeError, match='boom'):
        with BagWriter(path, METADATA) as bag:
            for topic, msg, time_ns in make_messages(0):
                bag.write(topic, msg, time_ns)
            assert not path.exists()
            assert Path(bag.partial_path).exists()
            assert Path(bag.partial_path).parent == path.parent
            raise RuntimeError('boom')
    assert not path.exists()
    assert not Path(str(path) + '.partial').exists()
    assert list(tmp_path.iterdir()) == []


def test_exception_keeps_previous_output(tmp_path):
    path = tmp_path / 'out.mcap'
    write_sample_bag(path, n=2)
    before = path.read_bytes()
    with pytest.raises(ValueError):
        with BagWriter(path, {'run': 'second'}) as bag:
            bag.write('/clock', Clock(clock=stamp(T0)))  # no header and no time_ns
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ['out.mcap']


def test_protect_refuses_to_overwrite_input(sample, tmp_path):
    path, _ = sample
    before = os.stat(path)
    with pytest.raises(AerostateError) as excinfo:
        BagWriter(path, METADATA, protect=[path])
    assert_one_line_error(excinfo, path, 'input')
    # also through a different spelling of the same path
    other = os.path.join(os.path.dirname(path), '.', os.path.basename(path))
    with pytest.raises(AerostateError):
        BagWriter(other, None, protect=[path])
    assert not os.path.exists(path + '.partial')
    assert os.stat(path).st_mtime_ns == before.st_mtime_ns


def test_writer_rejects_bad_use(tmp_path):
    with pytest.raises(AerostateError) as excinfo:
        BagWriter(tmp_path / 'no' / 'such' / 'dir.mcap')
    assert_one_line_error(excinfo, tmp_path / 'no' / 'such' / 'dir.mcap', 'cannot create')
    with pytest.raises(TypeError):
        BagWriter(tmp_path / 'x.mcap', {'seed': 42})
    with BagWriter(tmp_path / 'y.mcap') as bag:
        bag.write('/imu', Imu(), 5)
        with pytest.raises(ValueError, match='/imu'):
            bag.write('/imu', FluidPressure(), 6)
    with BagReader(tmp_path / 'y.mcap') as bag:
        assert bag.metadata() == {} and bag.topics() == {'/imu': 'sensor_msgs/msg/Imu'}
        assert [(t, ns) for t, ns, _ in bag.messages()] == [('/imu', 5)]


def _record_or_reason(convert, arg):
    try:
        return repr(convert(arg))
    except InvalidInput as exc:
        return exc.reason


def test_records_from_cdr_equal_records_from_messages_in_both_byte_orders():
    """
    The node's raw-subscription path gives the records, or rejections, of the message path.

    The raw path is wire.cdr's *_from_cdr. Cases: bundled-bag messages, FLU frames, bad values,
    an odd frame_id length, little- and big-endian CDR (rosbags writes the latter).
    """
    typestore = get_typestore(Stores.ROS2_JAZZY)
    from_msg = {records.TOPIC_AIR_DATA: air_data_from_msg,
                records.TOPIC_DYNAMIC_PRESSURE: dynamic_pressure_from_msg,
                records.TOPIC_IMU: imu_from_msg,
                records.TOPIC_CONTROLS: controls_from_msg}
    bag = Path(__file__).resolve().parent.parent / 'bags' / 'tunnel_free_pitch.mcap'
    cases = [(topic[1:], msg) for topic, _, msg in      # the node's name of /imu is imu
             itertools.islice(BagReader(bag).messages(list(from_msg)), 200)]
    imu = imu_to_msg(records.ImuSample(1.25, np.array([0.1, -0.2, 0.3]),
                                       np.array([1.0, 2.0, -9.0])), records.FRAME_FLU)
    cases.append((records.TOPIC_IMU, imu))
    for frame in ('imu', 'base_link_frd', ''):                # unknown, FRD, empty
        odd = copy.deepcopy(imu)
        odd.header.frame_id = frame
        cases.append((records.TOPIC_IMU, odd))
    no_data = copy.deepcopy(imu)
    no_data.angular_velocity_covariance[0] = -1.0
    cases.append((records.TOPIC_IMU, no_data))
    air = air_data_to_msg(records.AirData.from_angles(
        2.5, 80.0, 0.4, -0.1, np.eye(3) * 0.04), records.FRAME_FLU)
    cases.append((records.TOPIC_AIR_DATA, air))
    bad_air = copy.deepcopy(air)
    bad_air.twist.covariance[7] = math.nan
    cases.append((records.TOPIC_AIR_DATA, bad_air))
    cases.append((records.TOPIC_DYNAMIC_PRESSURE, dynamic_pressure_to_msg(
        records.DynamicPressure(3.0, 5000.0, -1.0))))
    controls = controls_to_msg(records.Controls(4.0, 0.1, -0.2, 0.3))
    controls.name = ['rudder', 'elevator', 'flap', 'aileron']
    controls.position = [0.3, 0.1, 0.5, -0.2]
    cases.append((records.TOPIC_CONTROLS, controls))
    short = copy.deepcopy(controls)
    short.position = [0.3]
    cases.append((records.TOPIC_CONTROLS, short))
    reasons = set()
    for topic, msg in cases:
        expected = _record_or_reason(from_msg[topic], msg)
        is_record = expected.startswith(('AirData', 'Imu', 'Dyn', 'Con'))
        reasons.add('ok' if is_record else expected)
        little = serialize_message(msg)
        type_name = records.TOPIC_TYPES[topic]
        decoded = typestore.deserialize_cdr(canonical_cdr(little, type(msg)), type_name)
        big = bytes(typestore.serialize_cdr(decoded, type_name, little_endian=False))
        assert big[1] == 0
        for data in (little, big):
            reason = _record_or_reason(BY_DEFAULT_TOPIC[topic].from_cdr, data)
            assert reason == expected, (topic, msg)
    assert reasons == {'ok', 'unknown_frame', 'no_data', 'bad_covariance', 'wrong_length'}
    for data in (b'', b'\x00\x07\x00\x00' + bytes(40), serialize_message(imu)[:30]):
        with pytest.raises(NotCdr):
            imu_from_cdr(data)


def test_estimates_to_cdr_are_the_bytes_rclpy_serializes():
    """
    The node's published bytes (wire.cdr's *_to_cdr) are rclpy's serialization of the message.

    They are the filled message cut to length with zero padding; rclpy reads them back to the same
    message.
    """
    values = np.array([0.1, -0.2, 3.0, math.nan, 1e-300, -7.0])
    for t in (0.0, 12.345678901, 1_700_000_000.5):
        record = records.Coefficients(t, values)
        msg = coefficients_to_msg(record)
        data = coefficients_to_cdr(record)
        assert data == canonical_cdr(serialize_message(msg), WrenchStamped)
        assert repr(deserialize_message(data, WrenchStamped)) == repr(msg)
    for names, stddev in ((('x', 'C_l_vor'), [0.01, 0.02]), (('x',), None),
                          (('abc', 'de', 'f'), [1.0, 2.0, 3.0]), ((), None)):
        record = records.FlowStateTruth(3.25, names, np.arange(len(names)) * 0.5,
                                        np.arange(len(names)) * -0.25)
        msg = flow_state_to_msg(record, stddev)
        data = flow_state_to_cdr(record, stddev)
        assert data == canonical_cdr(serialize_message(msg), JointState)
        assert deserialize_message(data, JointState) == msg
