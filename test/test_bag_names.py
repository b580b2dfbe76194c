"""
Bag topic names and the rosbag2 bag information, read back by independent readers.

BagWriter stores fully qualified names (``/imu``) and a ``rosbag2`` metadata record
as rosbag2_storage_mcap (Jazzy) writes it; the readers take either spelling of a name,
so bags written with relative names (before the names were qualified) still read.
"""

import dataclasses
from pathlib import Path

from aerostate_ros import records
from aerostate_ros.bag import BagReader, BagWriter, full_definition
from aerostate_ros.bag.mcap_io import ROSBAG2_METADATA_VERSION
from aerostate_ros.inputs import resolve_name
from aerostate_ros.replay.direct import read_bag
from mcap.reader import make_reader
from mcap.writer import Writer
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from sensor_msgs.msg import Imu
import yaml

BAGS = Path(__file__).resolve().parent.parent / 'bags'
BAG = BAGS / 'pitch_up_60.mcap'

# the contract's topics less the inputs synthesis does not write (thrust; static pressure and
# temperature, which only the recorded layout has)
UNSYNTHESIZED = (records.TOPIC_THRUST, records.TOPIC_STATIC_PRESSURE, records.TOPIC_TEMPERATURE)
SYNTHESIZED = {t: v for t, v in records.TOPIC_TYPES.items() if t not in UNSYNTHESIZED}


def _imu(t_ns):
    msg = Imu()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    msg.header.frame_id = 'base_link'
    return msg


def _summary(path):
    with open(path, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        information = {m.name: m.metadata for m in reader.iter_metadata()}
    return summary, information


def test_writer_qualifies_relative_names_and_either_spelling_is_one_topic(tmp_path):
    path = tmp_path / 'names.mcap'
    with BagWriter(path, {'preset': 'names'}) as bag:
        bag.add_topic('truth/air_data', records.TOPIC_TYPES[records.TOPIC_TRUTH_AIR_DATA])
        bag.write('imu', _imu(1_000))
        bag.write('/imu', _imu(2_000))
    summary, _ = _summary(path)
    assert sorted(c.topic for c in summary.channels.values()) == ['/imu', '/truth/air_data']
    imu = [c.id for c in summary.channels.values() if c.topic == '/imu']
    assert summary.statistics.channel_message_counts == {imu[0]: 2}
    with AnyReader([path]) as reader:                # an independent rosbag2/MCAP reader
        assert {c.topic for c in reader.connections} == {'/imu', '/truth/air_data'}


def test_rosbag2_record_is_the_bag_information_of_the_file(tmp_path):
    summary, information = _summary(BAG)
    assert set(information) == {'aerostate', 'rosbag2'}
    assert set(information['rosbag2']) == {'serialized_metadata'}
    info = yaml.safe_load(information['rosbag2']['serialized_metadata'])
    assert list(info) == ['version', 'storage_identifier', 'duration', 'starting_time',
                          'message_count', 'topics_with_message_count', 'compression_format',
                          'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                          'ros_distro']
    stats = summary.statistics
    assert info['version'] == ROSBAG2_METADATA_VERSION == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['message_count'] == stats.message_count
    assert info['starting_time'] == {'nanoseconds_since_epoch': stats.message_start_time}
    assert info['duration'] == {'nanoseconds': stats.message_end_time - stats.message_start_time}
    assert info['relative_file_paths'] == [BAG.name]
    assert info['files'] == [{'path': BAG.name, 'starting_time': info['starting_time'],
                              'duration': info['duration'], 'message_count': stats.message_count}]
    channels = {c.topic: c for c in summary.channels.values()}
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == set(channels) == {resolve_name(t) for t in SYNTHESIZED}
    for name, topic in topics.items():
        channel, meta = channels[name], topic['topic_metadata']
        assert topic['message_count'] == stats.channel_message_counts[channel.id]
        assert meta['type'] == summary.schemas[channel.schema_id].name
        assert meta['serialization_format'] == 'cdr'
        assert meta['offered_qos_profiles'] == yaml.safe_load(
            channel.metadata['offered_qos_profiles'])
        assert meta['type_description_hash'] == channel.metadata['topic_type_hash']
        assert meta['type_description_hash'].startswith('RIHS01_')


def test_rosbag2_record_reads_as_rosbag2s_metadata_yaml_with_rosbags(tmp_path):
    """
    The record's YAML, as the metadata.yaml of a bag directory, opens with rosbags.

    rosbags' directory reader checks the version-9 fields (QoS profiles as mappings,
    files, the storage identifier) and finds the file through relative_file_paths.
    """
    _, information = _summary(BAG)
    info = yaml.safe_load(information['rosbag2']['serialized_metadata'])
    bag_dir = tmp_path / 'bag'
    bag_dir.mkdir()
    (bag_dir / BAG.name).write_bytes(BAG.read_bytes())
    (bag_dir / 'metadata.yaml').write_text(
        yaml.safe_dump({'rosbag2_bagfile_information': info}), encoding='utf-8')
    with Rosbag2Reader(bag_dir) as from_directory, Rosbag2Reader(BAG) as from_file:
        assert from_directory.message_count == from_file.message_count == info['message_count']
        assert from_directory.start_time == from_file.start_time
        assert from_directory.duration == from_file.duration
        directory_topics = {c.topic: (c.msgtype, c.msgcount) for c in from_directory.connections}
        file_topics = {c.topic: (c.msgtype, c.msgcount) for c in from_file.connections}
        assert directory_topics == file_topics
        imu = [c for c in from_directory.connections if c.topic == '/imu'][0]
        assert imu.ext.offered_qos_profiles[0].depth == info['topics_with_message_count'][
            [t['topic_metadata']['name'] for t in info['topics_with_message_count']].index(
                '/imu')]['topic_metadata']['offered_qos_profiles'][0]['depth']


def _relative_copy(source, path):
    """Write ``source`` again with relative topic names, as BagWriter stored them before."""
    with open(source, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = [(c.topic, m) for _, c, m in reader.iter_messages(log_time_order=True)]
        metadata = {m.name: m.metadata for m in reader.iter_metadata() if m.name == 'aerostate'}
    with open(path, 'wb') as f:
        writer = Writer(f)
        writer.start(profile='ros2', library='old layout')
        writer.add_metadata('aerostate', metadata['aerostate'])
        channel_ids = {}
        for channel in summary.channels.values():
            name = summary.schemas[channel.schema_id].name
            schema = writer.register_schema(name=name, encoding='ros2msg',
                                            data=full_definition(name).encode())
            channel_ids[channel.topic] = writer.register_channel(
                topic=channel.topic.lstrip('/'), message_encoding='cdr', schema_id=schema,
                metadata=dict(channel.metadata))
        for topic, m in messages:
            writer.add_message(channel_id=channel_ids[topic], log_time=m.log_time,
                               data=m.data, publish_time=m.publish_time, sequence=m.sequence)
        writer.finish()


def test_a_bag_with_relative_names_reads_as_the_bag_with_qualified_ones(tmp_path):
    old = tmp_path / 'old_layout.mcap'
    _relative_copy(BAG, old)
    reader = BagReader(old)
    # stored relative, named fully qualified, found by either spelling
    assert {c.topic for c in _summary(old)[0].channels.values()} == set(SYNTHESIZED)
    assert set(reader.topics()) == {resolve_name(t) for t in SYNTHESIZED}
    assert '/imu' in reader.topics() and 'imu' in reader.topics()
    assert reader.topics()['/imu'] == reader.topics()['imu'] == 'sensor_msgs/msg/Imu'
    reader.require(SYNTHESIZED)
    # one spelling out, whichever the file stores and whichever the caller asks for
    for bag in (reader, BagReader(BAG)):
        assert {t for t, _, _ in bag.messages(['/imu'], raw=True)} == {'/imu'}
        assert {t for t, _, _ in bag.messages(['imu'], raw=True)} == {'/imu'}
        assert {t for t, _, _ in bag.messages(raw=True)} == {
            resolve_name(t) for t in SYNTHESIZED}
    old_inputs, old_truth = read_bag(old)
    new_inputs, new_truth = read_bag(BAG)
    assert len(old_inputs) == len(new_inputs) > 1000
    for old_record, new_record in zip(old_inputs, new_inputs):
        assert type(old_record) is type(new_record)
        assert all(np.array_equal(getattr(old_record, f.name), getattr(new_record, f.name))
                   for f in dataclasses.fields(new_record))
    assert old_truth.alpha.tolist() == new_truth.alpha.tolist()


@pytest.mark.parametrize('name', sorted(p.stem for p in BAGS.glob('*.mcap')))
def test_bundled_bags_store_qualified_names_and_the_rosbag2_record(name):
    summary, information = _summary(BAGS / f'{name}.mcap')
    assert all(c.topic.startswith('/') for c in summary.channels.values())
    info = yaml.safe_load(information['rosbag2']['serialized_metadata'])
    assert info['message_count'] == summary.statistics.message_count
    assert info['relative_file_paths'] == [f'{name}.mcap']
