"""
MCAP bag writer and reader, laid out as rosbag2 (Jazzy) lays out its .mcap files.

ROS-free: messages are (de)serialized with ``rclpy.serialization``, which needs
the message type support libraries but no ``rclpy.init`` and no DDS.

What a :class:`BagWriter` file shares with one written by ``ros2 bag record -s
mcap`` (rosbag2_storage_mcap, Jazzy):

* header profile ``ros2``;
* one schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``,
  data = the .msg text with its dependencies concatenated
  (:func:`aerostate_ros.bag.msgdefs.full_definition`);
* one channel per topic, named by its fully qualified name (``/imu``: a
  relative name given to the writer is taken in the root namespace, as a
  node there would resolve it): message encoding ``cdr``, metadata
  ``offered_qos_profiles`` (:mod:`aerostate_ros.bag.qos`) and
  ``topic_type_hash`` (REP-2011 hash from the installed interface .json);
* chunked data with message indexes, a summary section with repeated schemas
  and channels, statistics (which rosbag2 needs: it takes message counts and
  the time range from them), chunk and metadata indexes, summary offsets;
* a metadata record ``rosbag2`` with key ``serialized_metadata``: the YAML of
  rosbag2's ``BagMetadata`` (version 9: storage identifier, duration,
  starting time, message count, topics with their message counts, QoS
  profiles and type hashes, files, ``ros_distro``), written when the bag is
  closed, as ``rosbag2_storage_mcap``'s ``update_metadata`` does.

Where it differs, on purpose:

* chunks are zstd-compressed (rosbag2's default is uncompressed chunks; its
  ``zstd_fast``/``zstd_small`` presets and the rosbags reader handle zstd), and
  chunk CRCs are written (rosbag2 sets ``noChunkCRC``);
* ``sequence`` counts messages per channel from 0 (rosbag2 writes 0);
* message data is ``serialize_message`` output cut to its true length with
  zeroed padding (:func:`aerostate_ros.wire.cdr.canonical_cdr`): the Jazzy wheels return
  trailing and padding bytes with uninitialized memory in them;
* ``log_time`` and ``publish_time`` come from the message header stamp (rosbag2
  uses receive and send time);
* the header's library string names this package and the MCAP library it uses
  (rosbag2's is libmcap's default, ``libmcap <version>``);
* the project's own key/values go in a metadata record named ``aerostate``
  (``name=``), written at the start so that a salvage read of a truncated file
  still finds it.

Reading, every topic is named by its fully qualified name, whatever the
file stores (bags written before the names were qualified store ``imu``):
:meth:`BagReader.topics` and :meth:`BagReader.messages` give ``/imu``, and
take either spelling in (:func:`aerostate_ros.records.resolve_name`, as
``ros2 bag play --topics`` expands its arguments). That is the one
spelling of a bag's topics in this package; the input registry's relative
names (``imu``) are names in the node's namespace.

Output is atomic, through :mod:`aerostate_ros.output_files` as every other
output: the bag is written to a private temporary file in the same
directory and renamed onto ``<path>`` when it is complete (inside an active
:class:`~aerostate_ros.output_files.OutputSet`, together with the run's other
outputs).
"""

from __future__ import annotations

import heapq
import io
import os
import struct
from typing import Any, Iterable, Iterator, Mapping
import zlib

from aerostate_ros import __version__, output_files
from aerostate_ros.bag import msgdefs
from aerostate_ros.bag import qos as _qos
from aerostate_ros.bag import start_time
from aerostate_ros.errors import AerostateError
from aerostate_ros.interrupts import caused_by_interrupt
from aerostate_ros.records import resolve_name
from aerostate_ros.wire.cdr import canonical_cdr, header_stamp_ns
from aerostate_ros.yaml_files import short_repr
from mcap import __version__ as _mcap_version
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError
from mcap.writer import CompressionType, Writer
from rclpy.serialization import deserialize_message, serialize_message
import yaml
import zstandard

try:
    import lz4.frame as _lz4_frame
except ImportError:     # lz4 chunks then cannot be read (the mcap library says the same)
    _lz4_frame = None

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
METADATA_NAME = 'aerostate'
# rosbag2_storage_mcap's record of the bag information (rosbag2_storage::BagMetadata).
ROSBAG2_METADATA_NAME = 'rosbag2'
ROSBAG2_METADATA_VERSION = 9    # BagMetadata::version in Jazzy
STORAGE_IDENTIFIER = 'mcap'
# The distribution whose interface definitions the schemas hold: the environment's when a
# ROS 2 setup is sourced, else Jazzy's (the ros-jazzy-* wheels of requirements.txt).
ROS_DISTRO = os.environ.get('ROS_DISTRO') or 'jazzy'
LIBRARY = f'aerostate_ros {__version__} (mcap-python {_mcap_version})'
# libmcap's DefaultChunkSize, which rosbag2 uses.
DEFAULT_CHUNK_SIZE = 768 * 1024

MAGIC = b'\x89MCAP0\r\n'
_FOOTER_LEN = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc
_SCHEMA_ENCODINGS = ('ros2msg', 'ros2idl')
_COMPRESSION = {'zstd': CompressionType.ZSTD,
                'lz4': CompressionType.LZ4, 'none': CompressionType.NONE}

# A chunk's uncompressed size above this is damage (BagWriter and rosbag2 write 768 KiB).
MAX_CHUNK_BYTES = 1 << 30

# What damaged MCAP data raises inside the mcap library, zstandard and lz4.
_DAMAGE = (
    McapError, EOFError, struct.error, ValueError, KeyError, IndexError,
    OverflowError, RuntimeError, zstandard.ZstdError,
)


def _one_line(exc: BaseException) -> str:
    """Return an exception as one line; the mcap library's own messages need no type name."""
    text = ' '.join(str(exc).split())
    if not text:
        return type(exc).__name__
    return text if isinstance(exc, McapError) else f'{type(exc).__name__}: {text}'


class TopicTypes(dict):
    """
    Topic -> type name, keyed by fully qualified names, looked up by either spelling.

    ``'imu' in topics`` and ``topics['imu']`` find ``/imu``: in a bag (the
    root namespace) both name the same topic.
    """

    def __contains__(self, topic) -> bool:
        return isinstance(topic, str) and dict.__contains__(self, resolve_name(topic))

    def __getitem__(self, topic):
        return dict.__getitem__(self, resolve_name(topic))

    def get(self, topic, default=None):
        return dict.get(self, resolve_name(topic), default) if isinstance(
            topic, str) else default


class _SizedFile:
    """
    Refuse, before allocating them, reads of more bytes than the file has left.

    The mcap library reads a length field, then that many bytes: handed this
    file, every length field in a bag is checked against the file's size, so a
    damaged one (2^40 bytes) is an McapError, not a MemoryError.
    """

    def __init__(self, f, size: int):
        self._f, self._size = f, size

    def read(self, n: int = -1) -> bytes:
        if n is not None and n > 0:
            position = self._f.tell()
            if n > self._size - position:
                raise McapError(f'a length field at byte {position} asks for {n} bytes; the '
                                f'file has {self._size - position} left')
        return self._f.read(n)

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()

    def seekable(self) -> bool:
        return True

    def readable(self) -> bool:
        return True


def _decompressed(chunk: Chunk) -> bytes:
    """Decompress a chunk's records within the size its record states (bounded)."""
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES:
        raise McapError(f'chunk says it holds {size} bytes uncompressed, more than '
                        f'{MAX_CHUNK_BYTES}')
    if chunk.compression == 'zstd':
        declared = zstandard.frame_content_size(chunk.data)
        if declared >= 0 and declared != size:
            raise McapError(f'chunk of {size} bytes holds a zstd frame of {declared}')
        return zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=size)
    if chunk.compression == 'lz4':
        if _lz4_frame is None:
            raise McapError('lz4-compressed chunk, and the lz4 module is not installed')
        return _lz4_frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size)
    if chunk.compression:
        raise McapError(f'chunk compression {short_repr(chunk.compression)} is not supported')
    return chunk.data


_RECORD_HEAD = struct.Struct('<BQ')
_MESSAGE_HEAD = struct.Struct('<HIQQ')      # channel id, sequence, log time, publish time


def _stream(data: bytes) -> ReadDataStream:
    """Return a stream over ``data`` whose length fields are checked against its size."""
    return ReadDataStream(_SizedFile(io.BytesIO(data), len(data)))


def _chunk_records(chunk: Chunk) -> list:
    """
    Return the schemas, channels and messages of a chunk, decompressed within bounds.

    As ``mcap.stream_reader.breakup_chunk``, with the CRC checked and every
    record's length checked against what the chunk holds.
    """
    data = _decompressed(chunk)
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise CRCValidationError(expected=chunk.uncompressed_crc, actual=zlib.crc32(data),
                                 record=chunk)
    records = []
    offset, end = 0, len(data)
    while offset < end:
        if end - offset < 9:
            raise McapError(f'record header cut short at byte {offset} of a chunk')
        opcode, length = _RECORD_HEAD.unpack_from(data, offset)
        offset += 9
        if length > end - offset:
            raise McapError(f'record at byte {offset - 9} of a chunk says {length} bytes; the '
                            f'chunk has {end - offset} left')
        if opcode == Opcode.MESSAGE:    # the bulk of a chunk: unpacked here, without a stream
            if length < _MESSAGE_HEAD.size:
                raise McapError(f'message record of {length} bytes in a chunk')
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, offset)
            records.append(Message(channel_id=channel_id, sequence=sequence, log_time=log_time,
                                   publish_time=publish_time,
                                   data=data[offset + _MESSAGE_HEAD.size:offset + length]))
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            records.extend(BagReader._parse_record(opcode, data[offset:offset + length]))
        offset += length
    return records


def _stamp_ns(msg) -> int | None:
    header = getattr(msg, 'header', None)
    stamp = getattr(header, 'stamp', None)
    if stamp is None or not hasattr(stamp, 'nanosec'):
        return None
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _normalize_type(type_or_class) -> str:
    if isinstance(type_or_class, str):
        pkg, name = msgdefs.split_type_name(type_or_class)
        return f'{pkg}/msg/{name}'
    return msgdefs.type_name_of(type_or_class)


class BagWriter:
    """
    Write ROS 2 messages to an MCAP bag that ``ros2 bag play`` and Foxglove read.

    ``BagWriter(path, metadata, name="aerostate", protect=(), ...)`` opens a
    private temporary file beside ``path``
    (:class:`aerostate_ros.output_files.OutputSet`); :meth:`close` (or leaving
    the ``with`` block normally) completes it and renames it onto ``path``,
    or, inside an active output set, leaves the rename to that set's commit.
    An exception in the ``with`` block, or :meth:`abort`, deletes the
    temporary file, so a half-written bag never sits under the final name (a
    killed process can leave the temporary behind, never ``path``).

    ``metadata`` (str -> str) is stored as an MCAP metadata record called
    ``name``. ``protect`` lists input files the output must not replace.
    ``compression`` is ``'zstd'`` (default), ``'lz4'`` or ``'none'``;
    ``chunk_size`` is the uncompressed chunk size in bytes.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        metadata: Mapping[str, str] | None = None,
        *,
        name: str = METADATA_NAME,
        protect: Iterable[str | os.PathLike] = (),
        compression: str = 'zstd',
        chunk_size: int = DEFAULT_CHUNK_SIZE,
    ) -> None:
        self.path = os.fspath(path)
        if compression not in _COMPRESSION:
            raise ValueError(
                f'compression must be one of {sorted(_COMPRESSION)}, not {compression!r}')
        if metadata is not None:
            for key, value in metadata.items():
                if not isinstance(key, str) or not isinstance(value, str):
                    raise TypeError(
                        f'bag metadata must map str to str; {key!r}: {type(value).__name__}'
                    )
        self._run = output_files.active()
        self._own = self._run is None       # a run of its own: commit on close
        if self._own:
            self._run = output_files.OutputSet(protect)
        else:
            for protected in protect:
                self._run.add_input(protected)
        self.partial_path = os.fspath(self._run.add(self.path))
        try:
            self._file = open(self.partial_path, 'wb')
        except OSError as exc:
            self._run.drop(self.path)
            raise AerostateError(f'cannot create {self.path}: {exc.strerror or exc}') from None
        self._writer = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=_COMPRESSION[compression],
        )
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, type name)
        self._sequence: dict[int, int] = {}
        self._classes: dict[str, Any] = {}  # topic -> message class, for write_serialized
        self._offered: dict[str, tuple] = {}  # topic -> (QoS profile, type hash)
        self._time_range: list[int] = []      # [first, last] log time, ns
        self._closed = False
        self.size: int | None = None    # bytes written, once closed
        try:
            self._writer.start(profile=PROFILE, library=LIBRARY)
            if metadata is not None:
                self._writer.add_metadata(name, dict(metadata))
        except BaseException:
            self.abort()
            raise

    # -- context manager -------------------------------------------------
    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    # -- writing -----------------------------------------------------------
    def add_topic(self, topic: str, msg_type, *, qos=None) -> None:
        """
        Register ``topic`` with a type (``'pkg/msg/Type'`` or a message class).

        :meth:`write` does this on a topic's first message; call it directly to
        give a topic a QoS profile or to list a topic that gets no messages.
        ``qos``: a ``rclpy.qos.QoSProfile``, ``'reliable'`` (default: keep_last
        10, reliable, volatile) or ``'sensor_data'`` (keep_last 5, best_effort).
        """
        self._check_open()
        topic = resolve_name(topic)
        type_name = _normalize_type(msg_type)
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != type_name:
                raise ValueError(f'topic {topic} already has type {known[1]}, not {type_name}')
            return
        profile = _qos.resolve(qos)
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            text = msgdefs.full_definition(type_name)
            schema_id = self._writer.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING, data=text.encode('utf-8')
            )
            self._schemas[type_name] = schema_id
        channel_id = self._writer.register_channel(
            topic=topic,
            message_encoding=MESSAGE_ENCODING,
            schema_id=schema_id,
            metadata={
                'offered_qos_profiles': _qos.offered_qos_profiles_yaml([profile]),
                'topic_type_hash': msgdefs.type_hash(type_name),
            },
        )
        self._channels[topic] = (channel_id, type_name)
        self._sequence[channel_id] = 0
        self._offered[topic] = (profile, msgdefs.type_hash(type_name))

    def write(self, topic: str, msg, time_ns: int | None = None, *, qos=None) -> None:
        """
        Append one message.

        ``log_time`` is ``time_ns`` if given, else the message's
        ``header.stamp``; messages without a header need ``time_ns``.
        ``publish_time`` is the header stamp when there is one, else
        ``log_time``. ``qos`` applies only when this call registers the topic.
        """
        self._check_open()
        topic = resolve_name(topic)
        if topic not in self._channels:
            self.add_topic(topic, type(msg), qos=qos)
        type_name = self._channels[topic][1]
        msg_type = msgdefs.type_name_of(msg)
        if msg_type != type_name:
            raise ValueError(f'topic {topic} has type {type_name}, got a {msg_type}')
        self._append(topic, canonical_cdr(serialize_message(msg), type(msg)), _stamp_ns(msg),
                     time_ns)

    def write_serialized(self, topic: str, data: bytes, time_ns: int | None = None) -> None:
        """
        Append one message given as its CDR bytes on a topic registered with :meth:`add_topic`.

        The bytes come, e.g., from a ``raw=True`` subscription.

        The bytes are cut to length with zeroed padding (:func:`canonical_cdr`)
        and the times taken as :meth:`write` takes them, so a message gives the
        same record either way.
        """
        self._check_open()
        topic = resolve_name(topic)
        if topic not in self._channels:
            raise ValueError(f'topic {topic} is not registered; add_topic() it first')
        cls = self._classes.get(topic)
        if cls is None:
            cls = self._classes[topic] = msgdefs.message_class(self._channels[topic][1])
        data = canonical_cdr(bytes(data), cls)
        self._append(topic, data, header_stamp_ns(data, cls), time_ns)

    def _append(self, topic: str, data: bytes, stamp: int | None, time_ns: int | None) -> None:
        channel_id, type_name = self._channels[topic]
        log_time = int(time_ns) if time_ns is not None else stamp
        if log_time is None:
            raise ValueError(f'{type_name} on {topic} has no header stamp; pass time_ns')
        publish_time = stamp if stamp is not None else log_time
        if log_time < 0 or publish_time < 0:
            raise ValueError(
                f'negative time for {topic}: log {log_time} ns, publish {publish_time} ns')
        sequence = self._sequence[channel_id]
        self._sequence[channel_id] = sequence + 1
        if self._time_range:
            self._time_range = [min(self._time_range[0], log_time),
                                max(self._time_range[1], log_time)]
        else:
            self._time_range = [log_time, log_time]
        self._writer.add_message(
            channel_id=channel_id,
            log_time=log_time,
            data=data,
            publish_time=publish_time,
            sequence=sequence,
        )

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add another MCAP metadata record (str -> str)."""
        self._check_open()
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    # -- finishing ---------------------------------------------------------
    def close(self) -> None:
        """Complete the file and move it to :attr:`path`. Idempotent."""
        if self._closed:
            return
        try:
            self._writer.add_metadata(ROSBAG2_METADATA_NAME,
                                      {'serialized_metadata': self.bag_information_yaml()})
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self.size = self._file.tell()
            self._file.close()
            self._run.written(self.path)
            if self._own:
                self._run.commit()
        except BaseException as exc:
            self.abort()
            if isinstance(exc, OSError):
                raise AerostateError(f'cannot write {self.path}: {exc.strerror or exc}') from None
            raise
        self._closed = True

    def bag_information_yaml(self) -> str:
        """
        Return the YAML of rosbag2's ``BagMetadata`` for what has been written so far.

        The fields and their order are those of ``YAML::convert<BagMetadata>::encode``
        (rosbag2_storage, Jazzy, version 9), which ``rosbag2_storage_mcap`` stores in the
        ``rosbag2`` record; ``ros2 bag info`` reads ``ros_distro`` from it. Times are the
        first and last log time; compression is per chunk inside the MCAP file, which
        rosbag2 does not count as bag compression (``compression_mode`` empty).
        """
        start, end = self._time_range or [0, 0]
        duration = end - start
        count = sum(self._sequence.values())
        name = os.path.basename(self.path)
        topics = []
        for topic, (channel_id, type_name) in self._channels.items():
            profile, type_hash = self._offered[topic]
            topics.append({
                'topic_metadata': {
                    'name': topic,
                    'type': type_name,
                    'serialization_format': MESSAGE_ENCODING,
                    'offered_qos_profiles': yaml.safe_load(
                        _qos.offered_qos_profiles_yaml([profile])),
                    'type_description_hash': type_hash,
                },
                'message_count': self._sequence[channel_id],
            })
        information = {
            'version': ROSBAG2_METADATA_VERSION,
            'storage_identifier': STORAGE_IDENTIFIER,
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [name],
            'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': count}],
            'custom_data': None,
            'ros_distro': ROS_DISTRO,
        }
        return yaml.safe_dump(information, sort_keys=False, default_flow_style=False)

    def abort(self) -> None:
        """Discard the output: close and delete the temporary file. Idempotent."""
        self._closed = True
        try:
            self._file.close()
        except OSError:
            pass
        self._run.drop(self.path)

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f'BagWriter for {self.path} is closed')


class BagReader:
    """
    Read a ROS 2 MCAP bag (ours or rosbag2's), validating it on open.

    Problems a user can cause raise a one-line :class:`AerostateError` naming
    the file: missing or empty file, not an MCAP file, truncated or corrupt
    data, a message encoding other than ``cdr``, a type that is not installed.

    With ``salvage=True`` a damaged file is read up to the damage instead:
    :attr:`damaged` says what is wrong with the file, :attr:`truncated` says
    why reading stopped before the end of the data (both None for an intact
    file). Both are known after :meth:`messages` has run to the end; a damaged
    end of file (no usable summary or footer, the usual result of a recorder
    that was killed or a copy that was cut short) is already found on open.
    Without a usable summary the file is read front to back (once on open to
    find the readable records, again by :meth:`messages`, which merges them
    into log-time order as the indexed read does).
    """

    def __init__(self, path: str | os.PathLike, *, salvage: bool = False,
                 name: str = METADATA_NAME) -> None:
        self.path = os.fspath(path)
        self.salvage = salvage
        self.name = name
        self.damaged: str | None = None
        self.truncated: str | None = None
        self.profile = ''
        self.library = ''
        self.message_count: int | None = None
        self._first_log_time: int | None = None
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._metadata: dict[str, dict[str, str]] = {}
        self._linear = False  # no usable summary: read front to back
        self._classes: dict[str, Any] = {}
        output_files.note_input(self.path)
        self._open()

    def __enter__(self) -> 'BagReader':
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        return False

    def close(self) -> None:
        """Nothing to release (each :meth:`messages` call opens its own handle)."""

    # -- opening -----------------------------------------------------------
    def _fail(self, problem: str) -> AerostateError:
        return AerostateError(f'{self.path}: {problem}')

    def _open(self) -> None:
        if not os.path.exists(self.path):
            raise self._fail('no such file')
        if os.path.isdir(self.path):
            raise self._fail('is a directory; give the .mcap file inside it')
        try:
            size = os.path.getsize(self.path)
            f = open(self.path, 'rb')
        except OSError as exc:
            raise self._fail(f'cannot open: {exc.strerror or exc}') from None
        with f:
            if size == 0:
                raise self._fail('file is empty')
            magic = f.read(len(MAGIC))
            if magic != MAGIC:
                if len(magic) < len(MAGIC) and MAGIC.startswith(magic):
                    raise self._fail(f'truncated MCAP file (only {size} bytes)')
                raise self._fail('not an MCAP file (bad magic bytes)')
            try:
                self._read_summary(f, size)
            except _DAMAGE as exc:
                problem = f'truncated or corrupt MCAP file ({_one_line(exc)})'
                if not self.salvage:
                    raise self._fail(
                        problem + '; a salvage read can recover the messages before the damage'
                    ) from None
                self.damaged = problem
                self._linear = True
            if self._linear:
                self._scan(f, size)
        self._check_encodings()

    def _read_summary(self, f, size: int) -> None:
        """Header, footer and summary of an intact file; sets _linear if there is no summary."""
        f.seek(0)
        reader = SeekingReader(_SizedFile(f, size), validate_crcs=True, record_size_limit=size)
        header = reader.get_header()
        self.profile, self.library = header.profile, header.library
        if size < len(MAGIC) * 2 + _FOOTER_LEN:
            raise McapError(f'file too short for an MCAP footer ({size} bytes)')
        f.seek(-len(MAGIC), io.SEEK_END)
        if f.read(len(MAGIC)) != MAGIC:
            raise McapError('file does not end with the MCAP magic bytes')
        f.seek(-(len(MAGIC) + _FOOTER_LEN), io.SEEK_END)
        footer_bytes = f.read(_FOOTER_LEN)
        if footer_bytes[0] != Opcode.FOOTER:
            raise McapError('no footer record at the end of the file')
        summary_start, _, summary_crc = struct.unpack('<QQI', footer_bytes[9:])
        footer_start = size - len(MAGIC) - _FOOTER_LEN
        if summary_start and not len(MAGIC) <= summary_start <= footer_start:
            raise McapError(f'footer points at summary offset {summary_start} outside the file')
        if summary_start and summary_crc:
            f.seek(summary_start)
            covered = f.read(footer_start - summary_start) + footer_bytes[:-4]
            if zlib.crc32(covered) != summary_crc:
                raise McapError('summary section CRC mismatch')
        summary = reader.get_summary()
        if summary is None or not summary.chunk_indexes:
            self._linear = True  # valid MCAP without a summary section, or without chunks
            return
        self._schemas = dict(summary.schemas)
        self._channels = dict(summary.channels)
        if summary.statistics is not None:
            self.message_count = summary.statistics.message_count
        self._first_log_time = min(c.message_start_time for c in summary.chunk_indexes)
        for record in reader.iter_metadata():
            self._metadata[record.name] = dict(record.metadata)

    def _scan(self, f, size: int) -> None:
        """
        Read the data section front to back (no usable summary).

        Collects schemas, channels, metadata and, for each record holding
        messages, (earliest log time, offset, length) in ``_index``. Stops at
        the first damaged record: a salvage read records why in ``truncated``,
        a strict read raises.
        """
        self._index: list[tuple[int, int, int]] = []
        count = 0
        f.seek(len(MAGIC))
        offset = len(MAGIC)

        def stop(problem: str) -> None:
            problem = f'stopped at byte {offset} of {size}: {problem}'
            if not self.salvage:
                raise self._fail(f'truncated or corrupt MCAP file ({problem})')
            self.truncated = problem
            if self.damaged is None:
                self.damaged = problem

        try:
            while True:
                head = f.read(9)
                if not head:
                    return stop('file ends before the data-end record')
                if len(head) < 9:
                    return stop('record header cut short')
                opcode, length = struct.unpack('<BQ', head)
                if length > size - offset - 9:
                    return stop(f'record (opcode 0x{opcode:02x}) of {length} bytes runs past '
                                'the end of the file')
                body = f.read(length)
                if len(body) != length:
                    return stop('record cut short')
                try:
                    records = self._parse_record(opcode, body)
                except _DAMAGE as exc:
                    return stop(f'unreadable record (opcode 0x{opcode:02x}): {_one_line(exc)}')
                if records is None:  # data end: the rest is the summary
                    return None
                times = []
                for record in records:
                    if isinstance(record, Message):
                        times.append(record.log_time)
                    elif isinstance(record, Schema):
                        self._schemas[record.id] = record
                    elif isinstance(record, Channel):
                        self._channels[record.id] = record
                    elif isinstance(record, Metadata):
                        self._metadata[record.name] = dict(record.metadata)
                    elif isinstance(record, Header):
                        self.profile, self.library = record.profile, record.library
                if times:
                    self._index.append((min(times), offset, 9 + length))
                    earliest = min(times)
                    if self._first_log_time is None or earliest < self._first_log_time:
                        self._first_log_time = earliest
                    count += len(times)
                offset += 9 + length
        finally:
            self.message_count = count

    def _merged_messages(self, f, index, topics) -> Iterator[Message]:
        """
        Merge the messages of the records ``index`` lists into log-time order.

        ``index``: (earliest log time, offset, length) per record holding
        messages. Same order as mcap's indexed reader: by log time, then file
        position. Only the records whose time range has been reached are decoded.
        """
        wanted = None if topics is None else set(topics)
        heap: list[tuple[int, int, int, Any]] = [(t, off, -1, n) for t, off, n in index]
        heapq.heapify(heap)
        while heap:
            _, offset, position, item = heapq.heappop(heap)
            if position >= 0:
                yield item
                continue
            f.seek(offset)
            raw = f.read(item)
            if len(raw) != item or item < 9:
                raise McapError(f'record at byte {offset} is cut short')
            opcode, length = struct.unpack('<BQ', raw[:9])
            if length != item - 9:
                raise McapError(f'record at byte {offset} is not the length its index says')
            records = self._parse_record(opcode, raw[9:]) or []
            messages = [r for r in records if isinstance(r, Message)]
            for position, message in enumerate(messages):
                channel = self._channels.get(message.channel_id)
                if wanted is None or (channel is not None and channel.topic in wanted):
                    heapq.heappush(heap, (message.log_time, offset, position, message))

    def _indexed_messages(self, f, topics) -> Iterator[Message]:
        """
        Yield the messages of a file with a summary, in mcap's log-time order.

        The order is by log time, then file position.

        When the chunks, in file order, cover times one after the other (as BagWriter and
        rosbag2 write them from messages in time order), sorting each chunk on its own by
        log time (stable) gives that same order, without merging every message through a
        heap of Python objects (which cost as much as the rest of reading). Files whose
        chunks overlap in time are merged as a front-to-back read is. Every chunk is read
        whole (its index's length, checked against the file) before it is decoded.
        """
        size = os.fstat(f.fileno()).st_size
        reader = SeekingReader(_SizedFile(f, size), validate_crcs=True, record_size_limit=size)
        summary = reader.get_summary()
        chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        for chunk in chunks:
            if not (9 <= chunk.chunk_length
                    and chunk.chunk_start_offset + chunk.chunk_length <= size):
                raise McapError(f'chunk index points at bytes {chunk.chunk_start_offset} + '
                                f'{chunk.chunk_length}, outside the file of {size}')
        if any(a.message_end_time > b.message_start_time for a, b in zip(chunks, chunks[1:])):
            yield from self._merged_messages(
                f, [(c.message_start_time, c.chunk_start_offset, c.chunk_length)
                    for c in chunks], topics)
            return
        wanted = None if topics is None else {
            channel_id for channel_id, channel in summary.channels.items()
            if channel.topic in topics}
        for chunk_index in chunks:
            indexed = chunk_index.message_index_offsets
            if wanted is not None and indexed and wanted.isdisjoint(indexed):
                continue
            f.seek(chunk_index.chunk_start_offset)
            raw = f.read(chunk_index.chunk_length)
            opcode, length = struct.unpack('<BQ', raw[:9])
            if opcode != Opcode.CHUNK or length != chunk_index.chunk_length - 9:
                raise McapError(f'no chunk of the indexed length at byte '
                                f'{chunk_index.chunk_start_offset}')
            records = self._parse_record(opcode, raw[9:])
            messages = [r for r in records if isinstance(r, Message)
                        and (wanted is None or r.channel_id in wanted)]
            messages.sort(key=lambda m: m.log_time)
            yield from messages

    @staticmethod
    def _parse_record(opcode: int, body: bytes) -> list | None:
        stream = _stream(body)
        if opcode == Opcode.CHUNK:
            return _chunk_records(Chunk.read(stream))
        if opcode == Opcode.MESSAGE:
            return [Message.read(stream, len(body))]
        if opcode == Opcode.SCHEMA:
            return [Schema.read(stream)]
        if opcode == Opcode.CHANNEL:
            return [Channel.read(stream)]
        if opcode == Opcode.METADATA:
            return [Metadata.read(stream)]
        if opcode == Opcode.HEADER:
            return [Header.read(stream)]
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            return None
        return []  # indexes, attachments, unknown records

    def _check_encodings(self) -> None:
        types: dict[str, set[str]] = {}
        for channel in self._channels.values():
            schema = self._schemas.get(channel.schema_id)
            if schema is not None:
                types.setdefault(resolve_name(channel.topic), set()).add(schema.name)
        for topic, names in types.items():
            if len(names) > 1:
                kinds = ', '.join(sorted(map(short_repr, names)))
                raise self._fail(f'topic {short_repr(topic)[1:-1]} has channels of '
                                 f'{len(names)} types ({kinds}); a topic has one type')
        for channel in self._channels.values():
            if channel.message_encoding != MESSAGE_ENCODING:
                raise self._fail(
                    f'topic {channel.topic} has message encoding {channel.message_encoding!r}; '
                    f'only {MESSAGE_ENCODING!r} (ROS 2) is supported'
                )
            schema = self._schemas.get(channel.schema_id)
            if schema is None:
                if self._linear and self.truncated:
                    continue  # schema lost with the damaged part; its messages are skipped
                raise self._fail(f'topic {channel.topic} has no schema (message type unknown)')
            if schema.encoding not in _SCHEMA_ENCODINGS:
                raise self._fail(
                    f'topic {channel.topic} has schema encoding {schema.encoding!r}; '
                    f"expected one of {', '.join(_SCHEMA_ENCODINGS)}"
                )

    # -- queries -----------------------------------------------------------
    @property
    def damage(self) -> str | None:
        """
        Describe what a salvage read met, in one line; None for an intact file.

        The line names the damage found and, if it came to it, where reading stopped.
        """
        parts = [p for p in (self.damaged, self.truncated) if p]
        return '; '.join(dict.fromkeys(parts)) or None

    def topics(self) -> TopicTypes:
        """Return fully qualified topic -> type ``pkg/msg/Type`` (either spelling finds one)."""
        out = TopicTypes()
        for channel in sorted(self._channels.values(), key=lambda c: c.id):
            schema = self._schemas.get(channel.schema_id)
            if schema is not None:
                out[resolve_name(channel.topic)] = schema.name
        return out

    def metadata(self) -> dict[str, str]:
        """Return the key/values of the metadata record ``name`` ('aerostate'); {} if absent."""
        return dict(self._metadata.get(self.name, {}))

    def start_time_ns(self) -> int | None:
        """
        Return the instant the bag's times count from, in nanoseconds since the epoch.

        The ``start_time_s`` of its metadata, else its earliest log time; None without
        messages (:mod:`aerostate_ros.bag.start_time`).
        """
        try:
            return start_time.start_time_ns(self.metadata(), self._first_log_time)
        except ValueError as exc:
            raise self._fail(f"metadata '{self.name}': {exc}") from None

    def metadata_records(self) -> dict[str, dict[str, str]]:
        """Every metadata record, by name."""
        return {k: dict(v) for k, v in self._metadata.items()}

    def require(self, topic_types: Mapping[str, Any]) -> None:
        """Check that each topic exists with its type (a name or message class)."""
        have = self.topics()
        missing = []
        for topic, expected in topic_types.items():
            expected = _normalize_type(expected)
            if topic not in have:
                missing.append(f'{topic} ({expected})')
            elif _normalize_type(have[topic]) != expected:
                raise self._fail(f'topic {topic} has type {have[topic]}, expected {expected}')
        if missing:
            raise self._fail(
                f"missing topic{'s' if len(missing) > 1 else ''} {', '.join(missing)}")

    def _class_for(self, type_name: str, topic: str):
        cls = self._classes.get(type_name)
        if cls is None:
            try:
                cls = msgdefs.message_class(type_name)
            except (LookupError, ValueError) as exc:
                raise self._fail(f'cannot read topic {topic}: {exc}') from None
            self._classes[type_name] = cls
        return cls

    def messages(self, topics: Iterable[str] | str | None = None, *,
                 raw: bool = False) -> Iterator[tuple[str, int, Any]]:
        """
        Yield ``(topic, log_time_ns, message)`` in log-time order.

        ``topic`` is the fully qualified name (``/imu``). ``topics``
        restricts the output to those topics, in either spelling (unknown
        names yield nothing). With ``raw=True`` the message is its CDR ``bytes``, not
        deserialized (as rclpy's ``raw=True`` subscriptions give it; a
        publisher takes such bytes too). Each call reads the file anew.
        """
        if isinstance(topics, str):
            topics = [topics]
        if topics is not None:
            asked = {resolve_name(t) for t in topics}
            topics = {c.topic for c in self._channels.values()
                      if resolve_name(c.topic) in asked}    # as stored
        with open(self.path, 'rb') as f:
            if self._linear:
                source = self._merged_messages(f, self._index, topics)
            else:
                source = self._indexed_messages(f, topics)
            channels = self._channels
            while True:
                try:
                    message = next(source)
                except StopIteration:
                    return
                except _DAMAGE as exc:
                    problem = f'corrupt MCAP data ({_one_line(exc)})'
                    if not self.salvage:
                        raise self._fail(problem) from None
                    self.truncated = self.damaged = problem
                    return
                channel = channels.get(message.channel_id)
                schema = None if channel is None else self._schemas.get(channel.schema_id)
                if channel is None or schema is None:
                    problem = f'message on unknown channel {message.channel_id}'
                    if not self.salvage:
                        raise self._fail(problem)
                    continue
                topic = resolve_name(channel.topic)
                if raw:
                    yield topic, message.log_time, message.data
                    continue
                cls = self._class_for(schema.name, channel.topic)
                try:
                    msg = deserialize_message(message.data, cls)
                except Exception as exc:  # the C type support raises various types
                    if caused_by_interrupt(exc):     # Ctrl-C while rclpy's C code ran
                        raise KeyboardInterrupt from None
                    problem = (
                        f'message at {message.log_time} ns on {channel.topic} does not '
                        f'deserialize as {schema.name} ({_one_line(exc)})'
                    )
                    if not self.salvage:
                        raise self._fail(problem) from None
                    self.truncated = self.damaged = problem
                    return
                yield topic, message.log_time, msg
