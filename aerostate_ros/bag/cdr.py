"""Trim and zero-pad the CDR that ``rclpy.serialization.serialize_message`` returns.

With the Jazzy wheels (rmw_fastrtps), ``serialize_message`` returns the
buffer sized by the type support's *estimated* serialized size, not the bytes
actually written: e.g. an empty ``sensor_msgs/JointState`` comes back as 44
bytes where its CDR is 36, and the alignment padding inside is left
uninitialized. Subscribers and rclpy's own deserializer ignore both, but the
bytes are non-deterministic (heap contents leak into the bag, so the same
messages give different files) and strict CDR readers reject the trailing
bytes (rosbags: "CDR message size mismatch").

:func:`canonical_cdr` walks the serialized data along the message's rosidl
type description (``SLOT_TYPES``), cuts it at the true end and zeroes every
padding byte. The values themselves are copied untouched, so rclpy stays the
serializer of record. Layout: plain (XCDR1) CDR as rmw_fastrtps writes it, a
4-byte encapsulation header, then every primitive aligned to its size (8 at
most) relative to the end of that header; strings and sequences have a uint32
length; nested messages add no alignment of their own.
"""

from __future__ import annotations

import importlib
import struct
from functools import lru_cache

from rosidl_parser.definition import (
    AbstractSequence,
    AbstractString,
    AbstractWString,
    Array,
    BasicType,
    NamespacedType,
)

_SIZES = {
    "boolean": 1, "octet": 1, "char": 1, "int8": 1, "uint8": 1,
    "int16": 2, "uint16": 2,
    "int32": 4, "uint32": 4, "float": 4,
    "int64": 8, "uint64": 8, "double": 8,
}
_HEADER = 4


class _Unsupported(Exception):
    """A type this walker does not measure (wchar, wstring, long double)."""


@lru_cache(maxsize=None)
def _nested_class(namespaces: tuple[str, ...], name: str):
    return getattr(importlib.import_module(".".join(namespaces)), name)


class _Walk:
    def __init__(self, data: bytes, little_endian: bool):
        self.data = data
        self.pos = _HEADER
        self.pads: list[tuple[int, int]] = []
        self.u32 = struct.Struct("<I" if little_endian else ">I")

    def skip(self, n: int) -> None:
        if self.pos + n > len(self.data):
            raise ValueError("CDR data ends early")
        self.pos += n

    def align(self, n: int) -> None:
        pad = -(self.pos - _HEADER) % n
        if pad:
            self.pads.append((self.pos, self.pos + pad))
            self.skip(pad)

    def count(self) -> int:
        self.align(4)
        if self.pos + 4 > len(self.data):
            raise ValueError("CDR data ends early")
        (value,) = self.u32.unpack_from(self.data, self.pos)
        self.pos += 4
        return value

    def message(self, cls) -> None:
        slot_types = cls.SLOT_TYPES
        if not slot_types:  # rosidl gives empty structures one uint8 member
            self.skip(1)
        for slot_type in slot_types:
            self.value(slot_type)

    def value(self, typ) -> None:
        if isinstance(typ, BasicType):
            size = _SIZES.get(typ.typename)
            if size is None:
                raise _Unsupported(typ.typename)
            self.align(size)
            self.skip(size)
        elif isinstance(typ, AbstractString):
            self.skip(self.count())  # length includes the terminating NUL
        elif isinstance(typ, AbstractWString):
            raise _Unsupported("wstring")
        elif isinstance(typ, NamespacedType):
            self.message(_nested_class(tuple(typ.namespaces), typ.name))
        elif isinstance(typ, Array):
            self.elements(typ.value_type, typ.size)
        elif isinstance(typ, AbstractSequence):
            self.elements(typ.value_type, self.count())
        else:
            raise _Unsupported(type(typ).__name__)

    def elements(self, typ, n: int) -> None:
        if n == 0:
            return
        if isinstance(typ, BasicType) and typ.typename in _SIZES:
            size = _SIZES[typ.typename]
            self.align(size)
            self.skip(size * n)
        else:
            for _ in range(n):
                self.value(typ)


def canonical_cdr(data: bytes, cls) -> bytes:
    """``data`` (CDR of a ``cls`` message) cut to its true length, padding zeroed.

    Returns ``data`` unchanged for types the walk does not cover (wide
    strings and characters) or that do not look like CDR.
    """
    if len(data) < _HEADER or data[0] != 0 or data[1] not in (0, 1):
        return data
    walk = _Walk(data, little_endian=data[1] == 1)
    try:
        walk.message(cls)
    except (_Unsupported, ValueError, struct.error):
        return data
    out = bytearray(data[: walk.pos])
    out[2:4] = b"\x00\x00"  # encapsulation options: no padding declared
    for start, end in walk.pads:
        out[start:end] = bytes(end - start)
    return bytes(out)
