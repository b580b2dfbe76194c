"""
CDR bytes <-> records: the one codec of the serialized messages.

Plain CDR (XCDR1) as rmw_fastrtps exchanges it: a 4-byte encapsulation
header (byte 1: 1 little, 0 big endian), then each primitive aligned to its
size (8 at most) counted from the end of that header; strings and sequences
a uint32 length first (a string's includes its NUL); nested messages add no
alignment of their own.

* Inputs: the node takes its inputs as CDR bytes (``raw=True``
  subscriptions) and both replays read a bag's bytes, through the
  ``*_from_cdr`` readers: in rclpy, deserializing a sensor_msgs/Imu into a
  Python message object costs several times what the values are worth to
  the estimator. They give the records of the ``*_from_msg`` functions of
  :mod:`aerostate_ros.wire.messages` (the same builders and checks of
  :mod:`aerostate_ros.wire.fields`, the same floats), and raise
  :class:`NotCdr` for bytes to be read by rclpy instead.
* Outputs: the node publishes its estimates pre-serialized, through the
  ``*_to_cdr`` writers: the bytes ``serialize_message`` gives, padding
  zeroed (tested against rclpy's own). :func:`with_stamp` puts an input's
  stamp bytes (:func:`stamp_bytes`) on them.
* Bags: :func:`canonical_cdr` cuts what ``rclpy.serialization.serialize_message``
  returns to its true length and zeroes its padding. With the Jazzy wheels
  (rmw_fastrtps), ``serialize_message`` returns the buffer sized by the
  type support's *estimated* serialized size, not the bytes actually
  written: e.g. an empty ``sensor_msgs/JointState`` comes back as 44 bytes
  where its CDR is 36, and the alignment padding inside is left
  uninitialized. Subscribers and rclpy's own deserializer ignore both, but
  the bytes are non-deterministic (heap contents leak into the bag, so the
  same messages give different files) and strict CDR readers reject the
  trailing bytes (rosbags: "CDR message size mismatch"). It walks the data
  along the message's rosidl type description (``SLOT_TYPES``, compiled
  once per type); the values themselves are copied untouched, so rclpy
  stays the serializer of record.
"""

from __future__ import annotations

from functools import lru_cache
import importlib
import struct

from aerostate_ros.errors import InvalidInput
from aerostate_ros.records import (
    AirData,
    AirTemperature,
    Coefficients,
    Controls,
    DynamicPressure,
    FlowStateTruth,
    FRAME_FRD,
    ImuSample,
    StaticPressure,
    Thrust,
)
from aerostate_ros.wire.fields import (
    air_data_record,
    controls_record,
    dynamic_pressure_record,
    imu_record,
    input_stamp_seconds,
    stamp_parts,
    stamp_parts_ns,
    static_pressure_record,
    temperature_record,
    thrust_record,
)
import numpy as np
from rosidl_parser.definition import (
    AbstractSequence,
    AbstractString,
    AbstractWString,
    Array,
    BasicType,
    NamespacedType,
)

_HEADER = 4                                  # the encapsulation header
_LITTLE_ENDIAN = b'\x00\x01\x00\x00'
_STAMP = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')
_U32 = {0: struct.Struct('>I'), 1: struct.Struct('<I')}  # by the endianness byte


def _is_plain(data: bytes) -> bool:
    """Return whether ``data`` starts with a plain CDR encapsulation header."""
    return len(data) >= _HEADER and data[0] == 0 and data[1] <= 1


class NotCdr(ValueError):
    """Bytes that are not plain CDR of the expected type (decode them with rclpy instead)."""


# -- reading the inputs -----------------------------------------------------------------------

def _cdr_header(data: bytes) -> tuple:
    """(byte order for struct, stamp in s, frame_id, position after the Header)."""
    if len(data) < 16 or data[0] != 0 or data[1] > 1:
        raise NotCdr('not plain CDR')
    order = '<' if data[1] else '>'
    sec, nanosec, length = struct.unpack_from(order + 'iII', data, _HEADER)
    end = 16 + length
    if length == 0 or end > len(data):
        raise NotCdr('frame_id runs past the data')
    return order, input_stamp_seconds(sec, nanosec), _text(data[16:end - 1]), end


def _text(data: bytes) -> str:
    try:
        return data.decode()
    except UnicodeDecodeError:
        raise InvalidInput('undecodable', 'a string that is not valid UTF-8') from None


def _align(pos: int, size: int) -> int:
    return pos + (-(pos - _HEADER) % size)


def _doubles(data: bytes, order: str, pos: int, count: int) -> tuple:
    try:
        return struct.unpack_from(f'{order}{count}d', data, _align(pos, 8))
    except struct.error as exc:
        raise NotCdr(str(exc)) from None


def air_data_from_cdr(data: bytes, mounting=None) -> AirData:
    """:func:`air_data_from_msg` of a TwistWithCovarianceStamped's CDR."""
    order, t, frame, pos = _cdr_header(data)
    values = _doubles(data, order, pos, 42)        # twist (linear, angular), covariance 6x6
    return air_data_record(t, frame, values[0:3], values[6:42], mounting)


def dynamic_pressure_from_cdr(data: bytes, mounting=None) -> DynamicPressure:
    """:func:`dynamic_pressure_from_msg` of a FluidPressure's CDR."""
    order, t, _, pos = _cdr_header(data)
    pascal, variance = _doubles(data, order, pos, 2)
    return dynamic_pressure_record(t, pascal, variance)


def static_pressure_from_cdr(data: bytes, mounting=None) -> StaticPressure:
    """:func:`static_pressure_from_msg` of a FluidPressure's CDR."""
    order, t, _, pos = _cdr_header(data)
    pascal, variance = _doubles(data, order, pos, 2)
    return static_pressure_record(t, pascal, variance)


def temperature_from_cdr(data: bytes, mounting=None) -> AirTemperature:
    """:func:`temperature_from_msg` of a Temperature's CDR."""
    order, t, _, pos = _cdr_header(data)
    celsius, variance = _doubles(data, order, pos, 2)
    return temperature_record(t, celsius, variance)


def imu_from_cdr(data: bytes, mounting=None) -> ImuSample:
    """:func:`imu_from_msg` of an Imu's CDR."""
    order, t, frame, pos = _cdr_header(data)
    # orientation 4, its covariance 9, angular_velocity 3, covariance 9, linear_acceleration
    # 3, covariance 9
    v = _doubles(data, order, pos, 37)
    return imu_record(t, frame, v[13:16], v[16:25], v[25:28], v[28:37], mounting)


def _sequence_count(data: bytes, order: str, pos: int) -> tuple:
    pos = _align(pos, 4)
    if pos + 4 > len(data):
        raise NotCdr('sequence length runs past the data')
    return struct.unpack_from(order + 'I', data, pos)[0], pos + 4


def _joint_state_from_cdr(data: bytes, sequences: int) -> tuple:
    """
    Read a JointState's CDR.

    Return (stamp, names, and the first ``sequences`` of position, velocity, effort).
    """
    order, t, _, pos = _cdr_header(data)
    count, pos = _sequence_count(data, order, pos)
    names = []
    for _ in range(count):
        length, pos = _sequence_count(data, order, pos)
        if length == 0 or pos + length > len(data):
            raise NotCdr('name runs past the data')
        names.append(_text(data[pos:pos + length - 1]))
        pos += length
    values = []
    for _ in range(sequences):
        count, pos = _sequence_count(data, order, pos)
        values.append(_doubles(data, order, pos, count) if count else ())
        pos = _align(pos, 8) + 8 * count if count else pos
    return t, names, values


def controls_from_cdr(data: bytes, mounting=None) -> Controls:
    """:func:`controls_from_msg` of a JointState's CDR (names and positions)."""
    t, names, (positions,) = _joint_state_from_cdr(data, 1)
    return controls_record(t, names, positions, mounting)


def flow_state_from_cdr(data: bytes) -> FlowStateTruth:
    """:func:`flow_state_from_msg` of a JointState's CDR."""
    t, names, (values, rates) = _joint_state_from_cdr(data, 2)
    return FlowStateTruth(t, tuple(names), np.asarray(values, float), np.asarray(rates, float))


def coefficients_from_cdr(data: bytes) -> Coefficients:
    """:func:`coefficients_from_msg` of a WrenchStamped's CDR."""
    order, t, _, pos = _cdr_header(data)
    return Coefficients(t, np.array(_doubles(data, order, pos, 6), dtype=float))


def thrust_from_cdr(data: bytes, mounting=None) -> Thrust:
    """:func:`thrust_from_msg` of a WrenchStamped's CDR."""
    order, t, frame, pos = _cdr_header(data)
    v = _doubles(data, order, pos, 6)
    return thrust_record(t, frame, v[0:3], v[3:6])


# -- writing the outputs ----------------------------------------------------------------------

def stamp_bytes(data: bytes) -> bytes | None:
    """
    Return the little-endian bytes of the header stamp of a message's plain CDR, or None.

    None for bytes that are not plain CDR. The stamp is the first thing in
    the data: int32 sec, uint32 nanosec, right after the encapsulation header.
    """
    if not _is_plain(data):
        return None
    return data[4:12] if data[1] else _STAMP.pack(*_STAMP_BE.unpack_from(data, _HEADER))


def with_stamp(data: bytes, stamp: bytes) -> bytes:
    """Return the little-endian CDR ``data`` of a stamped message, stamped ``stamp`` instead."""
    return data[:4] + stamp + data[12:]


def _cdr_string(s: str, pos: int) -> tuple:
    """(bytes, position after) of a string written at ``pos``: padding to 4, length, text, NUL."""
    text = s.encode() + b'\0'
    pad = -(pos - _HEADER) % 4
    return bytes(pad) + struct.pack('<I', len(text)) + text, pos + pad + 4 + len(text)


def _double_sequences(pos: int, counts) -> str:
    """Return the struct format (after '<') of double sequences of ``counts`` at ``pos``."""
    fmt = ''
    for count in counts:
        pad = -(pos - _HEADER) % 4
        fmt += 'x' * pad + 'I'
        pos += pad + 4
        if count:
            pad = -(pos - _HEADER) % 8
            fmt += 'x' * pad + f'{count}d'
            pos += pad + 8 * count
    return fmt


def _stamp_bytes(t: float) -> bytes:
    return _STAMP.pack(*stamp_parts(t))


def _floats(values) -> list:
    return np.asarray(values, dtype=float).tolist()   # struct packs Python floats fastest


def clock_to_cdr(time_ns: int) -> bytes:
    """Return the CDR of a ``rosgraph_msgs/msg/Clock`` at ``time_ns`` (int32 sec, uint32 ns)."""
    return _LITTLE_ENDIAN + _STAMP.pack(*stamp_parts_ns(time_ns))


@lru_cache(maxsize=None)
def _wrench_layout(frame_id: str) -> tuple:
    """(bytes from frame_id to the force, struct of the six values)."""
    frame, pos = _cdr_string(frame_id, _HEADER + 8)
    pad = -(pos - _HEADER) % 8
    return frame + bytes(pad), struct.Struct('<6d')


def coefficients_to_cdr(record: Coefficients) -> bytes:
    """Return the CDR of :func:`coefficients_to_msg` ``(record)``."""
    middle, values = _wrench_layout(FRAME_FRD)
    return (_LITTLE_ENDIAN + _stamp_bytes(record.t) + middle
            + values.pack(*_floats(record.values)))


@lru_cache(maxsize=None)
def _joint_state_layout(names: tuple, counts: tuple) -> tuple:
    """(bytes from frame_id to the end of the names, struct of position, velocity, effort)."""
    middle, pos = _cdr_string('', _HEADER + 8)
    count = struct.pack('<I', len(names))
    pad = -(pos - _HEADER) % 4
    middle += bytes(pad) + count
    pos += pad + 4
    for name in names:
        text, pos = _cdr_string(name, pos)
        middle += text
    return middle, struct.Struct('<' + _double_sequences(pos, counts))


def flow_state_to_cdr(record: FlowStateTruth, stddev=None) -> bytes:
    """Return the CDR of :func:`flow_state_to_msg` ``(record, stddev)``."""
    effort = [] if stddev is None else _floats(stddev)
    values, rates = _floats(record.values), _floats(record.rates)
    middle, sequences = _joint_state_layout(tuple(record.names),
                                            (len(values), len(rates), len(effort)))
    return (_LITTLE_ENDIAN + _stamp_bytes(record.t) + middle
            + sequences.pack(len(values), *values, len(rates), *rates, len(effort), *effort))


# -- canonical CDR of rclpy's serialization ---------------------------------------------------

_SIZES = {
    'boolean': 1, 'octet': 1, 'char': 1, 'int8': 1, 'uint8': 1,
    'int16': 2, 'uint16': 2,
    'int32': 4, 'uint32': 4, 'float': 4,
    'int64': 8, 'uint64': 8, 'double': 8,
}


class _Unsupported(Exception):
    """A type this walker does not measure (wchar, wstring, long double)."""


@lru_cache(maxsize=None)
def _nested_class(namespaces: tuple[str, ...], name: str):
    return getattr(importlib.import_module('.'.join(namespaces)), name)


# A message type compiles once into a flat plan of steps (nested messages
# inlined, runs of primitives with no padding between them merged): walking
# it costs a few steps per message, where walking the type description costs
# calls per field.
_PRIMITIVES = 0          # (_PRIMITIVES, alignment, bytes)
_STRING = 1              # (_STRING,): uint32 length (NUL included), then the bytes
_PRIMITIVE_SEQUENCE = 2  # (_PRIMITIVE_SEQUENCE, size): uint32 count, then count * size
_SEQUENCE = 3            # (_SEQUENCE, plan): uint32 count, then count * plan
_ARRAY = 4               # (_ARRAY, n, plan): n * plan
_UNSUPPORTED = 5         # (_UNSUPPORTED, name): raises _Unsupported when reached


@lru_cache(maxsize=None)
def _plan(cls) -> tuple:
    steps: list[tuple] = []
    _add_message(cls, steps)
    return tuple(steps)


def _add_message(cls, steps: list) -> None:
    slot_types = cls.SLOT_TYPES
    if not slot_types:  # rosidl gives empty structures one uint8 member
        _add_primitives(steps, 1, 1)
    for slot_type in slot_types:
        _add_value(slot_type, steps)


def _add_primitives(steps: list, alignment: int, nbytes: int) -> None:
    if steps and steps[-1][0] == _PRIMITIVES:
        _, run_alignment, run_bytes = steps[-1]
        # sizes are powers of two: no padding when the run so far ends aligned
        if alignment <= run_alignment and run_bytes % alignment == 0:
            steps[-1] = (_PRIMITIVES, run_alignment, run_bytes + nbytes)
            return
    steps.append((_PRIMITIVES, alignment, nbytes))


def _element_plan(typ) -> tuple:
    steps: list[tuple] = []
    _add_value(typ, steps)
    return tuple(steps)


def _primitive_size(typ) -> int | None:
    return _SIZES.get(typ.typename) if isinstance(typ, BasicType) else None


def _add_value(typ, steps: list) -> None:
    if isinstance(typ, BasicType):
        size = _SIZES.get(typ.typename)
        if size is None:
            steps.append((_UNSUPPORTED, typ.typename))
        else:
            _add_primitives(steps, size, size)
    elif isinstance(typ, AbstractString):
        steps.append((_STRING,))
    elif isinstance(typ, AbstractWString):
        steps.append((_UNSUPPORTED, 'wstring'))
    elif isinstance(typ, NamespacedType):
        _add_message(_nested_class(tuple(typ.namespaces), typ.name), steps)
    elif isinstance(typ, Array):
        size = _primitive_size(typ.value_type)
        if typ.size == 0:
            return
        if size is not None:
            _add_primitives(steps, size, size * typ.size)
        else:
            steps.append((_ARRAY, typ.size, _element_plan(typ.value_type)))
    elif isinstance(typ, AbstractSequence):
        size = _primitive_size(typ.value_type)
        if size is not None:
            steps.append((_PRIMITIVE_SEQUENCE, size))
        else:
            steps.append((_SEQUENCE, _element_plan(typ.value_type)))
    else:
        steps.append((_UNSUPPORTED, type(typ).__name__))


def _walk(plan: tuple, data: bytes, pos: int, pads: list, u32: struct.Struct) -> int:
    """Return the position after ``plan`` walked from ``pos``; padding ranges go to ``pads``."""
    end = len(data)
    for step in plan:
        kind = step[0]
        if kind == _PRIMITIVES:
            pad = -(pos - _HEADER) % step[1]
            if pad:
                pads.append((pos, pos + pad))
                pos += pad
            pos += step[2]
        elif kind == _ARRAY:
            element = step[2]
            for _ in range(step[1]):
                pos = _walk(element, data, pos, pads, u32)
        elif kind == _UNSUPPORTED:
            raise _Unsupported(step[1])
        else:  # a uint32 length or count first
            pad = -(pos - _HEADER) % 4
            if pad:
                pads.append((pos, pos + pad))
                pos += pad
            if pos + 4 > end:
                raise ValueError('CDR data ends early')
            (count,) = u32.unpack_from(data, pos)
            pos += 4
            if kind == _STRING:
                pos += count
            elif kind == _PRIMITIVE_SEQUENCE:
                if count:
                    size = step[1]
                    pad = -(pos - _HEADER) % size
                    if pad:
                        pads.append((pos, pos + pad))
                        pos += pad
                    pos += size * count
            else:  # _SEQUENCE
                element = step[1]
                for _ in range(count):
                    pos = _walk(element, data, pos, pads, u32)
        if pos > end:
            raise ValueError('CDR data ends early')
    return pos


def canonical_cdr(data: bytes, cls) -> bytes:
    """
    Cut ``data`` (CDR of a ``cls`` message) to its true length, padding zeroed.

    Returns ``data`` unchanged for types the walk does not cover (wide
    strings and characters) or that do not look like CDR.
    """
    if not _is_plain(data):
        return data
    pads: list[tuple[int, int]] = []
    try:
        end = _walk(_plan(cls), data, _HEADER, pads, _U32[data[1]])
    except (_Unsupported, ValueError, struct.error):
        return data
    out = bytearray(data[:end])
    out[2:4] = b'\x00\x00'  # encapsulation options: no padding declared
    for start, stop in pads:
        out[start:stop] = bytes(stop - start)
    return bytes(out)


@lru_cache(maxsize=None)
def _starts_with_header(cls) -> bool:
    first = cls.SLOT_TYPES[0] if cls.SLOT_TYPES else None
    return (isinstance(first, NamespacedType) and first.name == 'Header'
            and tuple(first.namespaces) == ('std_msgs', 'msg'))


def header_stamp_ns(data: bytes, cls) -> int | None:
    """
    ``header.stamp`` in ns of a ``cls`` message's CDR whose first field is a ``std_msgs/Header``.

    None for other types.

    The stamp is the first thing in the data: int32 sec, uint32 nanosec, both
    aligned at the start of the payload (after the 4-byte encapsulation header).
    """
    if not _starts_with_header(cls):
        return None
    sec, nanosec = (_STAMP if data[1] == 1 else _STAMP_BE).unpack_from(data, _HEADER)
    return sec * 1_000_000_000 + nanosec
