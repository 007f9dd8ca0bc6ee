"""Read the leading fields of serialized (CDR) messages without decoding the rest.

Every simulation message starts ``std_msgs/Header header, uint32 run_id, uint64 step``; the
recorder needs the stamp, ``run_id`` and ``step`` of each serialized message to do lockstep
accounting and to time-stamp bag entries, at >50k messages/s, so it reads them in place.

Supported encapsulations: CDR (XCDR1, ``0x0000``/``0x0001``, 8-byte alignment of 64-bit values)
and plain XCDR2 (``0x0006``/``0x0007``, 4-byte maximum alignment). Alignment is relative to
the end of the 4-byte encapsulation header.
"""
from __future__ import annotations

import struct
from typing import NamedTuple

_U32 = {True: struct.Struct("<I"), False: struct.Struct(">I")}
_I32 = {True: struct.Struct("<i"), False: struct.Struct(">i")}
_U64 = {True: struct.Struct("<Q"), False: struct.Struct(">Q")}
_F64 = {True: struct.Struct("<d"), False: struct.Struct(">d")}


class CdrError(ValueError):
    """Serialized data too short or with an unknown encapsulation."""


class StampedPrefix(NamedTuple):
    stamp_ns: int
    run_id: int
    step: int
    end: int          # offset just after ``step`` (absolute, including the 4-byte header)


def encapsulation(data: bytes) -> tuple[bool, int]:
    """(little endian?, maximum alignment) of a serialized message's CDR encapsulation."""
    if len(data) < 4:
        raise CdrError("serialized message shorter than its encapsulation header")
    kind = data[1] | (data[0] << 8)
    if kind in (0x0000, 0x0001):
        return kind == 0x0001, 8
    if kind in (0x0006, 0x0007, 0x000A, 0x000B):
        return kind in (0x0007, 0x000B), 4
    raise CdrError(f"unknown CDR encapsulation 0x{kind:04x}")


def _align(offset: int, size: int, max_align: int) -> int:
    a = min(size, max_align)
    rel = offset - 4
    return offset + (-rel) % a


def stamp_ns(data: bytes) -> int:
    """``header.stamp`` (or ``Clock.clock``) in nanoseconds: both start the message."""
    le, _ = encapsulation(data)
    try:
        sec = _I32[le].unpack_from(data, 4)[0]
        nsec = _U32[le].unpack_from(data, 8)[0]
    except struct.error as err:
        raise CdrError(str(err)) from None
    return sec * 1_000_000_000 + nsec


def stamped_prefix(data: bytes) -> StampedPrefix:
    """Header stamp, ``run_id`` and ``step`` of a message that starts with them."""
    le, max_align = encapsulation(data)
    try:
        sec = _I32[le].unpack_from(data, 4)[0]
        nsec = _U32[le].unpack_from(data, 8)[0]
        slen = _U32[le].unpack_from(data, 12)[0]
        off = 16 + slen
        off = _align(off, 4, max_align)
        run_id = _U32[le].unpack_from(data, off)[0]
        off = _align(off + 4, 8, max_align)
        step = _U64[le].unpack_from(data, off)[0]
    except struct.error as err:
        raise CdrError(str(err)) from None
    return StampedPrefix(sec * 1_000_000_000 + nsec, run_id, step, off + 8)


class RunStatusFields(NamedTuple):
    run_id: int
    step: int
    sim_time_s: float
    state: int


def run_status(data: bytes) -> RunStatusFields:
    """The leading fields of a serialized ``dct_interfaces/msg/RunStatus``."""
    le, max_align = encapsulation(data)
    p = stamped_prefix(data)
    try:
        off = _align(p.end, 8, max_align)
        sim_time = _F64[le].unpack_from(data, off)[0]
        state = data[off + 8]
    except (struct.error, IndexError) as err:
        raise CdrError(str(err)) from None
    return RunStatusFields(p.run_id, p.step, sim_time, state)
