"""dct_sim.nodes.wire: the pre-serialized hot-path messages are exactly what rclpy means by them
(every field, random values and array lengths, read back with rclpy's deserialization), their
fixed fields and tails read back from rclpy's own serialization, and bad bytes refused."""
from __future__ import annotations

import random

import numpy as np
import pytest

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from dct_interfaces.msg import ActuatorCommand, ActuatorOutput, EngineOutput, PlantState  # noqa: E402
from dct_sim.nodes.wire import WireError, codec  # noqa: E402

CLASSES = (PlantState, EngineOutput, ActuatorOutput, ActuatorCommand)


def _value(rng, typ):
    return {"boolean": lambda: rng.random() < 0.5, "uint8": lambda: rng.randrange(256),
            "int8": lambda: rng.randrange(-1, 2), "uint32": lambda: rng.randrange(2 ** 32),
            "uint64": lambda: rng.randrange(2 ** 64), "int32": lambda: rng.randrange(-2 ** 31, 2 ** 31),
            "double": lambda: rng.uniform(-1e3, 1e3)}[typ]()


def _random_message(cls, rng):
    c = codec(cls)
    types = cls.get_fields_and_field_types()
    msg, fixed, tail = cls(), [], []
    for name in c.fixed_names:
        if "." in name:                                   # builtin_interfaces/Time
            outer, inner = name.split(".")
            v = _value(rng, "int32" if inner == "sec" else "uint32")
            setattr(getattr(msg, outer), inner, v)
        else:
            v = _value(rng, types[name])
            setattr(msg, name, v)
        fixed.append(v)
    for name, kind, code, _ in c.tail:
        n = rng.choice([0, 1, 3, 14, 15])
        if kind == "strings":
            v = [rng.choice(["engine", "gear2_sync2", "x"]) for _ in range(n)]
            setattr(msg, name, v)
        else:
            v = np.array([rng.uniform(-1, 1) for _ in range(n)]) if code == "d" else \
                np.array([rng.randrange(10) for _ in range(n)], dtype=np.uint8)
            setattr(msg, name, v.tolist())
        tail.append(v)
    msg.run_id, msg.step = rng.randrange(2 ** 32), rng.randrange(2 ** 40)
    ns = rng.randrange(10 ** 12)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10 ** 9)
    return msg, ns, tuple(fixed), tuple(tail)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_encode_is_what_rclpy_reads_and_decode_reads_what_rclpy_writes(cls):
    rng = random.Random(7)
    c = codec(cls)
    for _ in range(50):
        msg, ns, fixed, tail = _random_message(cls, rng)
        data = c.encode(ns, msg.run_id, msg.step, fixed, tail)
        assert deserialize_message(data, cls) == msg
        ref = serialize_message(msg)
        assert c.decode_fixed(ref) == (ns, msg.run_id, msg.step) + fixed
        for got, want in zip(c.decode_tail(ref), tail):
            assert list(got) == list(want)


def test_fixed_fields_come_before_every_array():
    for cls in CLASSES:
        c = codec(cls)
        names = list(cls.get_fields_and_field_types())
        last_fixed = max(names.index(n.split(".")[0]) for n in c.fixed_names)
        assert all(names.index(n) > last_fixed for n in c.tail_names), cls.__name__


def test_bad_bytes_are_refused_with_a_wire_error():
    c = codec(PlantState)
    good = serialize_message(PlantState(dof_names=["a"] * 3, angle_rad=[0.0] * 3))
    for bad in (b"", good[:10], b"\x00\x42" + good[2:], good[:12] + b"\xff\xff\xff\x7f" + good[16:]):
        with pytest.raises(WireError):
            c.decode_fixed(bad)
    with pytest.raises(WireError):
        c.decode_tail(good[:-30])
