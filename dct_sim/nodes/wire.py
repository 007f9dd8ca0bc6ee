"""Pre-serialized messages for the lockstep's hot path: CDR written into and read from bytes,
without building rclpy message objects (docs/NODES.md, "Cheap messages").

A hot-path message (PlantState, EngineOutput, ActuatorOutput, ActuatorCommand) is laid out as
``header, run_id, step``, a block of fixed-size fields, then the variable-size fields (strings,
sequences). :class:`Codec` derives the layout from the rosidl class (``get_fields_and_field_types``),
so the bytes are exactly what ``rclpy.serialization.serialize_message`` would produce
(``test/test_wire.py`` checks it, field by field, through rclpy's deserialization); rclpy publishes them with ``publish(bytes)`` and
subscribers take them with ``take_message(..., raw=True)``. ``ros2 topic echo`` and the bag readers
see ordinary messages.

* :meth:`Codec.encode` packs the prefix and the fixed block with one ``struct.pack_into`` into a
  reused buffer and appends the variable fields.
* :meth:`Codec.decode_fixed` returns ``(stamp_ns, run_id, step, *fixed)`` with one ``unpack_from``;
  :meth:`Codec.decode_tail` the variable fields (numeric sequences as numpy arrays).

Plain CDR (XCDR1, little or big endian) and XCDR2 (4-byte maximum alignment) are read; bytes are
written little-endian XCDR1, as rclpy does. A message that does not parse raises :class:`WireError`.
"""
from __future__ import annotations

import struct

import numpy as np

from dct_sim.bags import cdr

_PRIM = {  # rosidl type -> (struct code, size)
    "boolean": ("?", 1), "octet": ("B", 1), "byte": ("B", 1), "char": ("b", 1),
    "uint8": ("B", 1), "int8": ("b", 1), "uint16": ("H", 2), "int16": ("h", 2),
    "uint32": ("I", 4), "int32": ("i", 4), "uint64": ("Q", 8), "int64": ("q", 8),
    "float": ("f", 4), "double": ("d", 8),
}
_NESTED = {"builtin_interfaces/Time": (("sec", "int32"), ("nanosec", "uint32")),
           "builtin_interfaces/Duration": (("sec", "int32"), ("nanosec", "uint32"))}
_NP = {"d": "f8", "f": "f4", "B": "u1", "b": "i1", "?": "?", "H": "u2", "h": "i2", "I": "u4",
       "i": "i4", "Q": "u8", "q": "i8"}


# count of a sequence after p pad bytes, followed by q pad bytes (8-byte elements)
_HEADS = [[struct.Struct(f"<{p}xI{q}x") for q in range(8)] for p in range(4)]


class WireError(ValueError):
    """Serialized bytes that are not a well-formed message of the expected type."""


def _pad(offset: int, size: int, max_align: int) -> int:
    a = min(size, max_align)
    return (-(offset - 4)) % a          # alignment counts from the end of the encapsulation


def _flatten(msg_class) -> tuple[list, list]:
    """(fixed fields [(name, code, size)], tail fields [(name, kind, code, size)]) after the prefix."""
    items = list(msg_class.get_fields_and_field_types().items())
    if [n for n, _ in items[:3]] != ["header", "run_id", "step"]:
        raise TypeError(f"{msg_class.__name__}: a hot-path message starts header, run_id, step")
    fixed, tail = [], []
    for name, typ in items[3:]:
        if typ in _PRIM or typ in _NESTED:
            if tail:
                raise TypeError(f"{msg_class.__name__}.{name}: fixed-size field after a variable one")
            for sub, styp in (_NESTED[typ] if typ in _NESTED else ((None, typ),)):
                code, size = _PRIM[styp]
                fixed.append((name if sub is None else f"{name}.{sub}", code, size))
        elif typ == "string":
            tail.append((name, "string", None, 0))
        elif typ.startswith("sequence<") and typ.endswith(">"):
            elem = typ[9:-1]
            if elem == "string":
                tail.append((name, "strings", None, 0))
            elif elem in _PRIM:
                code, size = _PRIM[elem]
                tail.append((name, "array", code, size))
            else:
                raise TypeError(f"{msg_class.__name__}.{name}: {typ} not supported")
        else:
            raise TypeError(f"{msg_class.__name__}.{name}: {typ} not supported")
    return fixed, tail


class _Layout:
    """Struct of prefix + fixed block for one frame_id length and alignment."""

    def __init__(self, fixed, frame_len: int, le: bool, max_align: int):
        fmt = ["<" if le else ">", "4x", "i", "I", "I", f"{frame_len}s"]
        off = 4 + 12 + frame_len
        for code, size in (("I", 4), ("Q", 8)):
            p = _pad(off, size, max_align)
            if p:
                fmt.append(f"{p}x")
            fmt.append(code)
            off += p + size
        for _, code, size in fixed:
            p = _pad(off, size, max_align)
            if p:
                fmt.append(f"{p}x")
            fmt.append(code)
            off += p + size
        self.struct = struct.Struct("".join(fmt))
        self.end = off
        self.frame_len = frame_len


class Codec:
    """CDR of one hot-path message type (see the module doc)."""

    def __init__(self, msg_class):
        self.msg_class = msg_class
        self.fixed, self.tail = _flatten(msg_class)
        self.fixed_names = tuple(n for n, _, _ in self.fixed)
        self.tail_names = tuple(n for n, *_ in self.tail)
        self._layouts: dict[tuple, _Layout] = {}
        self._out = _Layout(self.fixed, 1, True, 8)
        self._buf = bytearray(self._out.end)
        self._strings_cache: dict[tuple, bytes] = {}

    def _layout(self, frame_len: int, le: bool, max_align: int) -> _Layout:
        key = (frame_len, le, max_align)
        lay = self._layouts.get(key)
        if lay is None:
            lay = self._layouts[key] = _Layout(self.fixed, frame_len, le, max_align)
        return lay

    # -- writing ----------------------------------------------------------------------------------
    def encode(self, stamp_ns: int, run_id: int, step: int, fixed: tuple, tail: tuple = ()) -> bytes:
        """Bytes of the message: ``fixed`` in the order of :attr:`fixed_names`, ``tail`` in the
        order of :attr:`tail_names` (numpy arrays or sequences; strings as str)."""
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        buf = self._buf
        self._out.struct.pack_into(buf, 0, sec, nsec, 1, b"\0", run_id, step, *fixed)
        buf[0:4] = b"\x00\x01\x00\x00"
        if not self.tail:
            return bytes(buf)
        parts = [buf]
        off = self._out.end
        for (name, kind, code, size), value in zip(self.tail, tail):
            if kind == "array":
                n = len(value)
                p = (-(off - 4)) & 3
                off += p + 4
                q = (-(off - 4)) & 7 if (n and size == 8) else 0
                parts.append(_HEADS[p][q].pack(n))
                off += q
                if n:
                    if type(value) is not np.ndarray or value.dtype.char != code:
                        value = np.asarray(value, dtype=_NP[code])
                    data = value.tobytes()
                    parts.append(data)
                    off += len(data)
            elif kind == "strings":
                key = (tuple(value), off & 7)
                blob = self._strings_cache.get(key)
                if blob is None:
                    blob = self._strings_blob(key[0], off)
                    if len(self._strings_cache) < 16:
                        self._strings_cache[key] = blob
                parts.append(blob)
                off += len(blob)
            else:
                p = (-(off - 4)) & 3
                raw = value.encode() + b"\0"
                parts.append(b"\0" * p + struct.pack("<I", len(raw)) + raw)
                off += p + 4 + len(raw)
        return b"".join(parts)

    @staticmethod
    def _strings_blob(values: tuple, off: int) -> bytes:
        out = bytearray()
        start = off
        p = (-(off - 4)) % 4
        out += b"\0" * p + struct.pack("<I", len(values))
        off += p + 4
        for s in values:
            raw = s.encode() + b"\0"
            p = (-(off - 4)) % 4
            out += b"\0" * p + struct.pack("<I", len(raw)) + raw
            off += p + 4 + len(raw)
        assert off - start == len(out)
        return bytes(out)

    # -- reading ----------------------------------------------------------------------------------
    def _encapsulation(self, data) -> tuple[bool, int]:
        if len(data) < 16:
            raise WireError(f"{self.msg_class.__name__}: {len(data)} bytes, too short")
        try:
            return cdr.encapsulation(data)
        except cdr.CdrError as err:
            raise WireError(f"{self.msg_class.__name__}: {err}") from None

    def decode_fixed(self, data) -> tuple:
        """``(stamp_ns, run_id, step, *fixed fields)``."""
        le, max_align = self._encapsulation(data)
        frame_len = struct.unpack_from("<I" if le else ">I", data, 12)[0]
        if frame_len > len(data):
            raise WireError(f"{self.msg_class.__name__}: header.frame_id of {frame_len} bytes "
                            f"in a {len(data)}-byte message")
        lay = self._layout(frame_len, le, max_align)
        try:
            v = lay.struct.unpack_from(data, 0)
        except struct.error as err:
            raise WireError(f"{self.msg_class.__name__}: {err}") from None
        return (v[0] * 1_000_000_000 + v[1], v[4], v[5]) + v[6:]

    def decode_tail(self, data) -> tuple:
        """The variable fields, in the order of :attr:`tail_names`."""
        le, max_align = self._encapsulation(data)
        frame_len = struct.unpack_from("<I" if le else ">I", data, 12)[0]
        off = self._layout(frame_len, le, max_align).end
        u32 = struct.Struct("<I" if le else ">I")
        n_data = len(data)
        out = []
        try:
            for name, kind, code, size in self.tail:
                off += _pad(off, 4, max_align)
                n = u32.unpack_from(data, off)[0]
                off += 4
                if kind == "array":
                    if n and size > 4:
                        off += _pad(off, size, max_align)
                    end = off + n * size
                    if end > n_data:
                        raise WireError(f"{self.msg_class.__name__}.{name}: {n} entries do not fit")
                    arr = np.frombuffer(data, dtype=("<" if le else ">") + _NP[code], count=n,
                                        offset=off)
                    out.append(arr)
                    off = end
                elif kind == "strings":
                    if n > n_data:
                        raise WireError(f"{self.msg_class.__name__}.{name}: {n} strings do not fit")
                    items = []
                    for _ in range(n):
                        off += _pad(off, 4, max_align)
                        ln = u32.unpack_from(data, off)[0]
                        off += 4
                        if off + ln > n_data or ln == 0:
                            raise WireError(f"{self.msg_class.__name__}.{name}: bad string length")
                        items.append(bytes(data[off:off + ln - 1]).decode("utf-8", "replace"))
                        off += ln
                    out.append(items)
                else:
                    if off + n > n_data or n == 0:
                        raise WireError(f"{self.msg_class.__name__}.{name}: bad string length")
                    out.append(bytes(data[off:off + n - 1]).decode("utf-8", "replace"))
                    off += n
        except struct.error as err:
            raise WireError(f"{self.msg_class.__name__}: {err}") from None
        return tuple(out)

    def index(self, name: str) -> int:
        """Position of a fixed field in :meth:`decode_fixed`'s tuple."""
        return 3 + self.fixed_names.index(name)


_CODECS: dict[type, Codec] = {}


def codec(msg_class) -> Codec:
    """The (cached) codec of a message class."""
    c = _CODECS.get(msg_class)
    if c is None:
        c = _CODECS[msg_class] = Codec(msg_class)
    return c
