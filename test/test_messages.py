"""Every dct_interfaces message goes from one process to another intact, over real DDS.

A child process (this file run as a script) publishes, for every message type in
``dct_interfaces/msg/``, two samples whose every field differs from its default (one with
ordinary values, one with the extremes of each type) on ``/dct_test/msg/<Type>/v<k>``, again and
again until it is stopped. This process subscribes and compares each received message, field by
field, with the same sample built here. A new ``.msg`` file is covered without touching this file.
"""
from __future__ import annotations

import array
import importlib
import math
import random
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MSG_DIR = REPO / "dct_interfaces" / "msg"
MESSAGE_NAMES = sorted(p.stem for p in MSG_DIR.glob("*.msg"))
VARIANTS = (0, 1)
TOPIC = "/dct_test/msg/{name}/v{variant}"
RECEIVE_TIMEOUT_S = 30.0

_INT_RANGES = {
    "int8": (-2**7, 2**7 - 1), "uint8": (0, 2**8 - 1), "byte": (0, 255), "octet": (0, 255),
    "int16": (-2**15, 2**15 - 1), "uint16": (0, 2**16 - 1),
    "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1),
    "int64": (-2**63, 2**63 - 1), "uint64": (0, 2**64 - 1),
    "char": (0, 255),
}
_STRINGS = ("Ganganzeige 4 → 5, Ω=418.9 rad/s", "sync2 ✓", "ÿ", "x" * 300, "tab\tnew\nline")


# --------------------------------------------------------------------------------------------
# samples: every field set, deterministically, to something other than its default

def message_class(name: str):
    return getattr(importlib.import_module("dct_interfaces.msg"), name)


def _scalar(typename: str, rnd: random.Random, variant: int, field: str):
    if typename == "boolean":
        return True
    if typename in ("float", "double", "long double"):
        if variant == 1:
            # extremes that survive float32/float64 exactly
            return (-3.4028234663852886e38 if typename == "float" else -1.7976931348623157e308)
        if typename == "float":
            return rnd.randrange(1, 2**20) / 64.0 * rnd.choice((-1, 1))   # exact in float32
        return rnd.uniform(-1e6, 1e6) or 1.5
    if typename in _INT_RANGES:
        lo, hi = _INT_RANGES[typename]
        if field == "nanosec":                       # builtin_interfaces/Time: < 1e9
            return 999_999_999 if variant == 1 else rnd.randrange(1, 10**9)
        if variant == 1:
            return lo if lo < 0 else hi
        value = rnd.randint(max(lo, -10**6), min(hi, 10**6))
        return value if value != 0 else 1
    raise AssertionError(f"no sample rule for type {typename!r}")


def _value(slot_type, rnd: random.Random, variant: int, field: str):
    from rosidl_parser import definition as d

    if isinstance(slot_type, d.BasicType):
        value = _scalar(slot_type.typename, rnd, variant, field)
        if slot_type.typename in ("octet", "byte"):
            return bytes([value])
        if slot_type.typename == "char":
            return chr(value)
        return value
    if isinstance(slot_type, (d.UnboundedString, d.UnboundedWString)):
        return _STRINGS[rnd.randrange(len(_STRINGS))] if variant == 0 else _STRINGS[3]
    if isinstance(slot_type, (d.BoundedString, d.BoundedWString)):
        return ("bounded ✓" * 50)[: slot_type.maximum_size] or "b"
    if isinstance(slot_type, d.NamespacedType):
        module = importlib.import_module(".".join(slot_type.namespaces))
        return sample(getattr(module, slot_type.name), variant, rnd)
    if isinstance(slot_type, d.AbstractNestedType):
        if isinstance(slot_type, d.Array):
            size = slot_type.size
        elif isinstance(slot_type, d.BoundedSequence):
            size = slot_type.maximum_size
        else:
            size = 40 if variant == 1 else 3
        return [_value(slot_type.value_type, rnd, variant, field) for _ in range(size)]
    raise AssertionError(f"no sample rule for {slot_type!r}")


def sample(cls, variant: int, rnd: random.Random | None = None):
    """An instance of message class ``cls`` with every field set (deterministic per variant)."""
    rnd = rnd or random.Random(f"{cls.__module__}.{cls.__name__}/{variant}")
    msg = cls()
    for field, slot_type in zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES):
        setattr(msg, field, _value(slot_type, rnd, variant, field))
    return msg


def plain(value):
    """A message as nested dicts/lists of Python values, for comparison and readable diffs."""
    if hasattr(value, "get_fields_and_field_types"):
        return {f: plain(getattr(value, f)) for f in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple, array.array)) or type(value).__name__ == "ndarray":
        return [plain(v) for v in value]
    if type(value).__module__ == "numpy":
        return value.item()
    return value


def _leaves(value, path=""):
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _leaves(v, f"{path}.{k}" if path else k)
    else:
        yield path, value


# --------------------------------------------------------------------------------------------
# the publishing child (this file run as a script)

def _publish_forever() -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    rclpy.init()
    node = rclpy.create_node("dct_test_message_publisher")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pubs = []
    for name in MESSAGE_NAMES:
        cls = message_class(name)
        for variant in VARIANTS:
            pubs.append((node.create_publisher(cls, TOPIC.format(name=name, variant=variant), qos),
                         sample(cls, variant)))

    def tick():
        for pub, msg in pubs:
            pub.publish(msg)

    node.create_timer(0.05, tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(_publish_forever())


# --------------------------------------------------------------------------------------------
# tests

def test_every_msg_file_is_built_and_installed():
    """The installed dct_interfaces has exactly the messages of dct_interfaces/msg (else: ./setup.sh)."""
    assert MESSAGE_NAMES, f"no .msg files in {MSG_DIR}"
    from dct_sim.doctor import interface_message_names
    assert interface_message_names() == MESSAGE_NAMES, "dct_interfaces is stale: run ./setup.sh"
    for name in MESSAGE_NAMES:
        message_class(name)


@pytest.mark.parametrize("name", MESSAGE_NAMES)
def test_samples_set_every_field(name):
    """Guard for the round trip below: a field left at its default would prove nothing."""
    cls = message_class(name)
    default = dict(_leaves(plain(cls())))
    for variant in VARIANTS:
        leaves = dict(_leaves(plain(sample(cls, variant))))
        same = [p for p, v in leaves.items() if v == default[p]]
        assert not same, f"{name} v{variant}: fields at their default: {same}"


@pytest.fixture(scope="module")
def received(module_procs, ros_observer):
    """Starts the publishing child and collects the first message of every topic."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    got: dict[tuple[str, int], object] = {}
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    subs = []
    for name in MESSAGE_NAMES:
        for variant in VARIANTS:
            def callback(msg, key=(name, variant)):
                got.setdefault(key, msg)
            subs.append(ros_observer.node.create_subscription(
                message_class(name), TOPIC.format(name=name, variant=variant), callback, qos))
    child = module_procs.python(__file__, name="msg_publisher")
    wanted = len(MESSAGE_NAMES) * len(VARIANTS)
    ros_observer.spin_until(lambda: len(got) == wanted or not child.running(), RECEIVE_TIMEOUT_S)
    for sub in subs:
        ros_observer.node.destroy_subscription(sub)
    code = child.stop()
    assert len(got) == wanted, (
        f"received {len(got)} of {wanted} topics in {RECEIVE_TIMEOUT_S} s; "
        f"missing {sorted(set((n, v) for n in MESSAGE_NAMES for v in VARIANTS) - set(got))}\n"
        + child.describe())
    assert code == 0, f"publisher did not end cleanly on SIGINT\n{child.describe()}"
    assert "Traceback" not in child.stderr(), child.describe()
    return got


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("name", MESSAGE_NAMES)
def test_message_round_trip(received, name, variant):
    """Published by a child process, received here: equal to the sample in every field."""
    cls = message_class(name)
    expected = sample(cls, variant)
    got = received[(name, variant)]
    assert type(got) is cls
    assert plain(got) == plain(expected)
    assert got == expected
    for path, value in _leaves(plain(got)):
        if isinstance(value, float):
            assert not math.isnan(value), path
