"""Topic names, message types and QoS profiles: the one place the whole project takes them from.

Importing this module does not import rclpy; :func:`qos_for` and :func:`message_class` do,
on first use, so ROS-free tools (bag readers, analysis) can use the names and the QoS
descriptions too.

QoS (fixed by the architecture):

* data topics (``/clock`` and every ``/dct/...`` topic except the run status):
  reliable, keep_last depth 100, volatile;
* ``/dct/run/status``: reliable, keep_last depth 10, transient_local (late joiners get the
  last states).

A best-effort subscriber (rclpy's ``use_sim_time`` clock subscription is one) is compatible
with these reliable publishers.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass

CLOCK = "/clock"
LOCKSTEP_TICK = "/dct/lockstep/tick"
LOCKSTEP_ACK = "/dct/lockstep/ack"
PLANT_STATE = "/dct/plant/state"
ENGINE_OUTPUT = "/dct/engine/output"
ACTUATOR_OUTPUT = "/dct/actuator/output"
TCU_COMMAND = "/dct/tcu/command"
RUN_STATUS = "/dct/run/status"

#: topic -> ROS type name (``pkg/msg/Type``), as written in bags and used by ROS tools.
TOPIC_TYPES: dict[str, str] = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    LOCKSTEP_TICK: "dct_interfaces/msg/LockstepTick",
    LOCKSTEP_ACK: "dct_interfaces/msg/LockstepAck",
    PLANT_STATE: "dct_interfaces/msg/PlantState",
    ENGINE_OUTPUT: "dct_interfaces/msg/EngineOutput",
    ACTUATOR_OUTPUT: "dct_interfaces/msg/ActuatorOutput",
    TCU_COMMAND: "dct_interfaces/msg/ActuatorCommand",
    RUN_STATUS: "dct_interfaces/msg/RunStatus",
}

#: Topics whose messages carry ``run_id`` and ``step`` and are published once per lockstep step
#: by a participant (the recorder waits for all of them before it acknowledges a step).
LOCKSTEP_DATA_TOPICS: tuple[str, ...] = (PLANT_STATE, ENGINE_OUTPUT, ACTUATOR_OUTPUT, TCU_COMMAND)

#: What the recorder records unless told otherwise.
DEFAULT_RECORDED_TOPICS: tuple[str, ...] = (CLOCK,) + LOCKSTEP_DATA_TOPICS + (RUN_STATUS,)

#: Every topic of the simulation.
ALL_TOPICS: tuple[str, ...] = tuple(TOPIC_TYPES)

DATA_DEPTH = 100
STATUS_DEPTH = 10


@dataclass(frozen=True)
class QosSpec:
    """A ROS-free description of a QoS profile (what bags store as ``offered_qos_profiles``)."""

    reliability: str = "reliable"       # reliable | best_effort
    durability: str = "volatile"        # volatile | transient_local
    history: str = "keep_last"          # keep_last | keep_all
    depth: int = DATA_DEPTH

    def to_profile(self):
        """The rclpy ``QoSProfile`` (imports rclpy)."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST if self.history == "keep_last" else HistoryPolicy.KEEP_ALL,
            depth=self.depth,
            reliability=(ReliabilityPolicy.RELIABLE if self.reliability == "reliable"
                         else ReliabilityPolicy.BEST_EFFORT),
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if self.durability == "transient_local"
                        else DurabilityPolicy.VOLATILE),
        )


DATA_QOS = QosSpec()
STATUS_QOS = QosSpec(durability="transient_local", depth=STATUS_DEPTH)


def qos_spec(topic: str) -> QosSpec:
    """QoS description for ``topic`` (unknown topics get the data profile)."""
    return STATUS_QOS if topic == RUN_STATUS else DATA_QOS


def qos_for(topic: str):
    """The rclpy ``QoSProfile`` to publish and subscribe ``topic`` with."""
    return qos_spec(topic).to_profile()


def type_name(topic: str) -> str:
    """ROS type name of a simulation topic; KeyError for unknown topics."""
    return TOPIC_TYPES[topic]


def split_type_name(name: str) -> tuple[str, str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> (pkg, "msg", Type)."""
    parts = name.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise ValueError(f"not a ROS type name: {name!r}")


def message_class(type_or_topic: str):
    """The Python message class for a type name (``pkg/msg/Type``) or a known topic."""
    name = TOPIC_TYPES.get(type_or_topic, type_or_topic)
    pkg, ns, cls = split_type_name(name)
    module = importlib.import_module(f"{pkg}.{ns}")
    return getattr(module, cls)
