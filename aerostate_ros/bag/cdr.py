"""
Trim and zero-pad the CDR that ``rclpy.serialization.serialize_message`` returns.

With the Jazzy wheels (rmw_fastrtps), ``serialize_message`` returns the
buffer sized by the type support's *estimated* serialized size, not the bytes
actually written: e.g. an empty ``sensor_msgs/JointState`` comes back as 44
bytes where its CDR is 36, and the alignment padding inside is left
uninitialized. Subscribers and rclpy's own deserializer ignore both, but the
bytes are non-deterministic (heap contents leak into the bag, so the same
messages give different files) and strict CDR readers reject the trailing
bytes (rosbags: "CDR message size mismatch").

:func:`canonical_cdr` walks the serialized data along the message's rosidl
type description (``SLOT_TYPES``, compiled once per type), cuts it at the true end and zeroes every
padding byte. The values themselves are copied untouched, so rclpy stays the
serializer of record. Layout: plain (XCDR1) CDR as rmw_fastrtps writes it, a
4-byte encapsulation header, then every primitive aligned to its size (8 at
most) relative to the end of that header; strings and sequences have a uint32
length; nested messages add no alignment of their own.
"""

from __future__ import annotations

from functools import lru_cache
import importlib
import struct

from rosidl_parser.definition import (
    AbstractSequence,
    AbstractString,
    AbstractWString,
    Array,
    BasicType,
    NamespacedType,
)

_SIZES = {
    'boolean': 1, 'octet': 1, 'char': 1, 'int8': 1, 'uint8': 1,
    'int16': 2, 'uint16': 2,
    'int32': 4, 'uint32': 4, 'float': 4,
    'int64': 8, 'uint64': 8, 'double': 8,
}
_HEADER = 4
_U32 = {0: struct.Struct('>I'), 1: struct.Struct('<I')}  # by the endianness byte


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
    if len(data) < _HEADER or data[0] != 0 or data[1] not in (0, 1):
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
    sec, nanosec = struct.unpack_from('<iI' if data[1] == 1 else '>iI', data, _HEADER)
    return sec * 1_000_000_000 + nanosec
