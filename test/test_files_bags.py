"""
Hostile bags: every length field checked against the file, one type per topic, known packages.

Each bag is the bundled elevator doublet with one field rewritten, or a real
MCAP file written with the mcap library. Every command that reads a bag
must answer with one line and exit status 2 (or, with --salvage, read what
precedes the damage), never a MemoryError, AttributeError or an import of a
module a file names.
"""

from pathlib import Path
import struct
import sys

from aerostate_ros.bag import BagReader, BagWriter, msgdefs, START_TIME_KEY
from aerostate_ros.errors import AerostateError
from mcap.reader import make_reader
from mcap.writer import Writer
import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import String

REPO = Path(__file__).resolve().parent.parent
SOURCE = REPO / 'bags' / 'elevator_doublet.mcap'
FIGHTER = REPO / 'config' / 'generic_fighter.yaml'
HUGE = 2 ** 40


def _chunk_indexes():
    with open(SOURCE, 'rb') as f:
        return make_reader(f).get_summary().chunk_indexes


def _rewrite(path: Path, offset: int, fmt: str, value: int) -> Path:
    data = bytearray(SOURCE.read_bytes())
    struct.pack_into(fmt, data, offset, value)
    path.write_bytes(bytes(data))
    return path


def _hostile_lengths(folder: Path) -> dict:
    """
    Return bags with one length field saying 2^40 bytes, by name.

    name -> bag with one length field saying 2^40 bytes (or a chunk of 2^40 bytes).
    """
    chunk = _chunk_indexes()[1]
    start = chunk.chunk_start_offset
    data = SOURCE.read_bytes()
    compression_length = struct.unpack_from('<I', data, start + 9 + 28)[0]
    data_length_at = start + 9 + 32 + compression_length
    summary_start = struct.unpack_from('<Q', data, len(data) - 8 - 20)[0]
    return {
        'chunk record length': _rewrite(folder / 'record.mcap', start + 1, '<Q', HUGE),
        'chunk uncompressed size': _rewrite(folder / 'uncompressed.mcap', start + 9 + 16, '<Q',
                                            HUGE),
        'chunk data length': _rewrite(folder / 'data.mcap', data_length_at, '<Q', HUGE),
        'summary record length': _rewrite(folder / 'summary.mcap', summary_start + 1, '<Q',
                                          HUGE),
    }


READERS = {
    'replay --direct': lambda bag, o, *s: ['replay', bag, '--direct', '--csv', o / 'o.csv', *s],
    'plot': lambda bag, o, *s: ['plot', bag, '--out', o / 'o.png', *s],
    'identify': lambda bag, o, *s: ['identify', bag, '--config', FIGHTER, '--out', o / 'f.yaml'],
}


@pytest.mark.slow
@pytest.mark.parametrize('salvage', [False, True])
@pytest.mark.parametrize('command', READERS)
def test_a_length_field_of_two_to_the_40_is_one_line(tmp_path, aerostate_cli, command, salvage):
    """
    Refuse a length field of 2^40 in one line, with --salvage too.

    The issue's chunk whose record length says 2^40 (MemoryError, also with --salvage), and the
    other length fields of a chunk and of the summary.
    """
    bags = tmp_path / 'bags'
    bags.mkdir()
    out = tmp_path / 'out'
    out.mkdir()
    for what, bag in _hostile_lengths(bags).items():
        if salvage and command == 'identify':
            continue
        status, stdout, err = aerostate_cli(*READERS[command](
            bag, out, *(['--salvage'] if salvage else [])))
        if salvage and status == 0:
            assert 'salvaged: read up to the damage' in stdout, what
            for p in out.iterdir():
                p.unlink()
            continue
        assert status == 2 and len(err) == 1, (what, err)
        assert str(bag) in err[0] and 'Error' not in err[0].split(':')[0], (what, err[0])
        assert not list(out.iterdir()), what


def test_the_reader_names_the_length_field_and_salvages_before_it(tmp_path):
    bag = _hostile_lengths(tmp_path)['chunk data length']
    with pytest.raises(AerostateError) as excinfo:
        list(BagReader(bag).messages())
    assert str(bag) in str(excinfo.value) and '\n' not in str(excinfo.value)
    reader = BagReader(bag, salvage=True)
    got = list(reader.messages())
    assert reader.damage and 0 < len(got) < reader.message_count


def _with_second_channel(path: Path, topic: str, type_name: str = 'std_msgs/msg/String',
                         schema_name: str | None = None) -> Path:
    """
    Write the doublet with one more channel on ``topic``, of another type.

    The doublet with one more channel on ``topic`` of another type (a real MCAP file).
    """
    reader = BagReader(SOURCE)
    with BagWriter(path, reader.metadata()) as writer:
        for name, t, msg in reader.messages():
            writer.write(name, msg, t)
        schema_id = writer._writer.register_schema(
            name=schema_name or type_name, encoding='ros2msg',
            data=msgdefs.full_definition(type_name).encode())
        channel_id = writer._writer.register_channel(topic=topic, message_encoding='cdr',
                                                     schema_id=schema_id)
        writer._writer.add_message(channel_id=channel_id, log_time=t, publish_time=t,
                                   data=serialize_message(String(data='x')))
    return path


@pytest.mark.slow
@pytest.mark.parametrize('topic', ['imu', 'air_data', 'truth/flow_state'])
@pytest.mark.parametrize('command', READERS)
def test_a_second_channel_of_another_type_on_a_known_topic_is_one_line(
        tmp_path, aerostate_cli, command, topic):
    bag = _with_second_channel(tmp_path / 'two.mcap', topic)
    out = tmp_path / 'out'
    out.mkdir()
    status, _, err = aerostate_cli(*READERS[command](bag, out))
    assert status == 2 and len(err) == 1, err
    # the bag's own channel is /imu: a channel named imu is the same topic
    assert f'topic /{topic} has channels of 2 types' in err[0], err[0]
    assert not list(out.iterdir())


def _with_start_time(path: Path, value: str) -> Path:
    """Write the doublet with ``value`` as the start time of its metadata."""
    reader = BagReader(SOURCE)
    with BagWriter(path, {**reader.metadata(), START_TIME_KEY: value}) as writer:
        for name, t, msg in reader.messages():
            writer.write(name, msg, t)
    return path


@pytest.mark.parametrize('value', ['abc', '1e400', '9' * 23, '-5', '2147483648', ''])
def test_a_start_time_no_stamp_can_carry_is_one_line(tmp_path, value):
    bag = _with_start_time(tmp_path / 'start.mcap', value)
    with pytest.raises(AerostateError) as excinfo:
        BagReader(bag).start_time_ns()
    message = str(excinfo.value)
    assert message.startswith(f'{bag}: ') and START_TIME_KEY in message and '\n' not in message
    assert BagReader(_with_start_time(tmp_path / 'edge.mcap', '2147483647')).start_time_ns() \
        == 2147483647 * 10 ** 9


@pytest.mark.slow
@pytest.mark.parametrize('command', [*READERS, 'replay'])
def test_a_bad_start_time_is_one_line_for_every_reader(tmp_path, aerostate_cli, command):
    bag = _with_start_time(tmp_path / 'start.mcap', 'abc')
    out = tmp_path / 'out'
    out.mkdir()
    args = READERS[command](bag, out) if command in READERS else [
        'replay', bag, '--out', out / 'o.mcap', '--csv', out / 'o.csv']
    status, _, err = aerostate_cli(*args)
    assert status == 2 and len(err) == 1, err
    assert f"{START_TIME_KEY} 'abc' is not whole seconds" in err[0], err[0]
    assert not list(out.iterdir())


@pytest.mark.slow
def test_a_schema_name_never_imports_a_module_outside_the_message_packages(
        tmp_path, aerostate_cli):
    """
    Resolve schema names only within the message packages.

    A schema naming `this/msg/X` (the Zen of Python prints on import) or any other module: refused
    by name, never imported.
    """
    assert 'this' not in sys.modules
    for name in ('this/msg/String', 'os/msg/String', 'aerostate_ros/msg/String',
                 'std_msgs/msg/__class__', 'std_msgs/msg/lower'):
        with pytest.raises(LookupError):
            msgdefs.message_class(name)
    bag = _with_second_channel(tmp_path / 'this.mcap', 'extra', schema_name='this/msg/String')
    status, _, err = aerostate_cli('replay', bag, '--direct', '--csv', tmp_path / 'o.csv')
    assert status == 0      # the replay reads only its own topics
    reader = BagReader(bag)
    with pytest.raises(AerostateError) as excinfo:
        list(reader.messages(['extra']))
    assert "message package 'this' is not one this package reads" in str(excinfo.value)
    assert 'this' not in sys.modules


def test_a_bag_with_no_chunks_and_messages_of_huge_length_is_refused(tmp_path):
    """
    Check the record lengths of a file without chunks.

    A linear (unchunked, no summary) file whose message record says 2^40 bytes: the front-to-back
    read checks it against the file too.
    """
    path = tmp_path / 'linear.mcap'
    with open(path, 'wb') as f:
        writer = Writer(f, use_chunking=False, use_summary_offsets=False)
        writer.start('ros2', 'test')
        schema = writer.register_schema('std_msgs/msg/String', 'ros2msg',
                                        msgdefs.full_definition('std_msgs/msg/String').encode())
        channel = writer.register_channel('s', 'cdr', schema)
        for i in range(5):
            writer.add_message(channel, i, serialize_message(String(data=str(i))), i)
        writer.finish()
    data = bytearray(path.read_bytes())
    first_message = data.index(serialize_message(String(data='2'))) - (2 + 4 + 8 + 8) - 9
    assert data[first_message] == 0x05
    struct.pack_into('<Q', data, first_message + 1, HUGE)
    path.write_bytes(bytes(data))
    with pytest.raises(AerostateError):
        list(BagReader(path).messages())
    reader = BagReader(path, salvage=True)
    assert [m.data for _, _, m in reader.messages()] == ['0', '1'] and reader.damage
