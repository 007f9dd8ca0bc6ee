"""How an exchange step flows: the data-driven lockstep, in one place (no ROS in here).

Exchange step k covers [t_k, t_k+1], t_k = k H (H: ``scenario.exchange_step_s``, carried in the
START tick). Every participant computes step k as soon as it holds every input stamped
(run, k), and publishes its outputs stamped (run, k); nothing else is on the critical path:

    plant    PlantState(k) ---------> engine   -> EngineOutput(k)   --> plant
                           ---------> tcu      -> ActuatorCommand(k) -> actuator
                           ---------> actuator -> ActuatorOutput(k) --> plant
                           (all four) -> recorder -> PROGRESS(k) (every few steps) -> plant
    plant, holding EngineOutput(k), ActuatorOutput(k) and PROGRESS >= k - FLOW_WINDOW,
    integrates [t_k, t_k+1] and publishes PlantState(k+1).

* The plant publishes PlantState(0) when the run starts. ``PlantState(k).final`` (the run's end
  condition, ``dct_sim.cosim.RunClock``, from the START tick) marks the last step: the others
  compute step k as usual, acknowledge it (LockstepAck ACK, step k) and the run is over.
* Start: before its first message of a run, a participant waits until each of its publishers has
  matched every roster member that reads it (:func:`consumers`); what still goes missing (a
  reader that restarted) comes back with RESEND.
* Flow control: the recorder reports PROGRESS p = every step <= p is held completely; the plant
  never runs more than :data:`FLOW_WINDOW` steps ahead of it, so no publisher's history (depth
  100) ever drops a message the recorder has not taken. Lossless by construction.
* The master (``sim_clock``) is not a hop of a step: it fixes the roster, sends START (repeated
  until every participant has started), follows the heartbeats, publishes /clock and the run
  status, asks for a RESEND when nothing moves (a message published before its reader matched),
  names a stalled participant (:func:`culprit`) and ends the run when every participant has
  acknowledged the final step.
* Recovery of a lost message: RESEND carries the oldest step a roster member may still lack
  (:func:`resend_from`); each participant re-publishes every output it keeps
  (:data:`OUTPUT_HISTORY` steps) from that step on. The recorder lags the others by up to
  FLOW_WINDOW steps, so its lost input is older than its producer's newest output; and the
  recorder's heartbeat carries its progress, so a lost PROGRESS costs one heartbeat period.
  A re-sent message of a step its receiver is past is ignored without counting.
* Heartbeats: every participant sends LockstepAck HEARTBEAT (JOIN while idle) every
  :data:`HEARTBEAT_PERIOD_S` from a thread of its own, also while it computes; its ``step`` is
  the number of steps it has completed (the step it works on next). ACK's ``step`` is the final
  step; PROGRESS's the last step up to which the recorder holds everything.
* Roster: the master fixes, with START, which process plays each role (the GUID prefix of the
  publisher of its JOIN, and the random token the JOIN carried). Participants take inputs,
  RESEND/STOP and statuses of the run only from those processes, the master takes heartbeats
  only from them; anything else is dropped, counted and named (``foreign_messages``).
* Determinism: every computation uses only inputs stamped (run, k); the monolithic master
  (``dct_sim.cosim.simulate``) calls the same functions in the same order, so the two agree bit for
  bit. A free-running TCU (not in the roster) breaks this on purpose: the actuator then applies
  the latest command it holds and says which in ActuatorOutput.command_*.
"""
from __future__ import annotations

import re
from typing import NamedTuple

PLANT_STATE = "/dct/plant/state"
ENGINE_OUTPUT = "/dct/engine/output"
ACTUATOR_OUTPUT = "/dct/actuator/output"
TCU_COMMAND = "/dct/tcu/command"

ROLES = ("engine", "actuator", "plant", "tcu", "recorder")
DATA_TOPICS = (PLANT_STATE, ENGINE_OUTPUT, ACTUATOR_OUTPUT, TCU_COMMAND)
PRODUCER = {PLANT_STATE: "plant", ENGINE_OUTPUT: "engine", ACTUATOR_OUTPUT: "actuator",
            TCU_COMMAND: "tcu"}

FLOW_WINDOW = 48            # steps the plant may run ahead of the recorder's PROGRESS
PROGRESS_EVERY = 16         # the recorder reports PROGRESS every this many steps (or sooner
                            # when the plant is half a window ahead of the last report)
PENDING_LIMIT = FLOW_WINDOW + 8   # early inputs kept per topic
OUTPUT_HISTORY = FLOW_WINDOW + 8  # steps of its outputs a participant keeps for a RESEND: the
                                  # recorder may lack one up to FLOW_WINDOW + 1 steps back
HEARTBEAT_PERIOD_S = 0.2

# LockstepAck kinds
JOIN, ACK, LEAVE, HEARTBEAT, PROGRESS = 0, 1, 2, 3, 4
# LockstepTick commands
START, RESEND, STOP = 0, 1, 2


class RunSpec(NamedTuple):
    """What the START tick fixes for a run."""
    run_id: int
    exchange_step_s: float
    end_time_s: float
    end_after_lockup_s: float
    roster: tuple[str, ...]
    realtime: bool
    identities: dict = {}          # role -> publisher GUID prefix (bytes) of its process


def guid_prefix(info) -> bytes:
    """The publishing process of a message taken with its info: the 12-byte GUID prefix of the
    publisher's gid (every endpoint of one DDS participant, i.e. one rclpy context, shares it)."""
    try:
        return bytes(info["publisher_gid"]["data"][:12])
    except (TypeError, KeyError):
        return b""


FASTDDS_VENDOR = b"\x01\x0f"     # eProsima: the first two bytes of a Fast DDS GUID prefix


def prefix_pid(prefix: bytes) -> int | None:
    """The process id (its low 16 bits) a Fast DDS GUID prefix carries -- bytes 0-1 vendor,
    2-3 host, 4-5 the pid, little-endian -- or None for another vendor's prefix. What ties a
    message to a process we started (``dct-sim run`` and its sim_clock); a hostile participant
    can forge it (docs/RELIABILITY.md)."""
    if len(prefix) < 6 or prefix[:2] != FASTDDS_VENDOR:
        return None
    return int.from_bytes(prefix[4:6], "little")


def from_process(prefix: bytes, pid: int) -> bool:
    """Was a message with this GUID prefix published by process ``pid``?"""
    return prefix_pid(prefix) == pid & 0xFFFF


def publisher_name(node, topic: str, prefix: bytes) -> str | None:
    """The node behind a GUID prefix on ``topic`` from the ROS graph ("node /ns/name"), or None
    when the graph does not show it (yet)."""
    try:
        for ep in node.get_publishers_info_by_topic(topic):
            if bytes(ep.endpoint_gid[:12]) == prefix and "_UNKNOWN_" not in ep.node_name:
                return f"node {ep.node_namespace.rstrip('/')}/{ep.node_name}"
    except Exception:   # noqa: BLE001 - the graph is a courtesy here
        pass
    return None


# -- a TCU written the ordinary ROS 2 way (``dct-sim run --tcu-style ros``) ------------------
# It takes part through its topics only (docs/TCU_CONTRACT.md, "the ordinary ROS 2 way"): no
# JOIN, no heartbeat, no run id. The run is gated by sim time: the plant publishes /clock after
# every PlantState, and at every multiple of the TCU period (``gate_every`` exchange steps, from
# step ``gate_every`` on: a sim-time timer created at t = 0 first fires one period later) the
# actuator waits for the named node's command stamped with that time, then holds it.

_NODE_NAME = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$")


def node_path(name: str) -> str | None:
    """``tcu`` or ``/ns/tcu`` -> the fully qualified node name (``/tcu``), None if invalid."""
    name = name.strip()
    if name and not name.startswith("/"):
        name = "/" + name
    return name if _NODE_NAME.match(name) else None


def gate_every(tcu_period_s: float, exchange_step_s: float) -> int | None:
    """The TCU period in exchange steps, or None when it is not a whole multiple of the step."""
    if not (tcu_period_s > 0 and exchange_step_s > 0):
        return None
    m = round(tcu_period_s / exchange_step_s)
    if m < 1 or abs(m * exchange_step_s - tcu_period_s) > 1e-9 * max(tcu_period_s, 1e-9):
        return None
    return m


def endpoint_gid(info) -> bytes:
    """The whole gid (GUID prefix and entity id, 16 bytes) of a message's publisher: one
    publisher of one node, even when several nodes share a process (one DDS participant)."""
    try:
        return bytes(info["publisher_gid"]["data"][:16])
    except (TypeError, KeyError):
        return b""


def _ep_node(ep) -> str:
    return ep.node_namespace.rstrip("/") + "/" + ep.node_name


def endpoints_of(node, topic: str, name: str, publishers: bool) -> list:
    """The named node's publishers (or subscriptions) on ``topic``, from the ROS graph."""
    try:
        eps = node.get_publishers_info_by_topic(topic) if publishers else \
            node.get_subscriptions_info_by_topic(topic)
    except Exception:   # noqa: BLE001 - the graph is being torn down
        return []
    return [ep for ep in eps if _ep_node(ep) == name]


class PublisherNodes:
    """Which ROS node a publisher on ``topic`` (its gid) belongs to, from the ROS graph: looked
    up until the graph shows it, then kept (the node of a gid never changes)."""

    def __init__(self, node, topic: str):
        self.node, self.topic = node, topic
        self.known: dict[bytes, str] = {}

    def node_of(self, gid: bytes) -> str | None:
        name = self.known.get(gid)
        if name is None:
            try:
                for ep in self.node.get_publishers_info_by_topic(self.topic):
                    if bytes(ep.endpoint_gid[:16]) == gid and "_UNKNOWN_" not in ep.node_name:
                        name = _ep_node(ep)
                        if len(self.known) < 256:
                            self.known[gid] = name
                        break
            except Exception:   # noqa: BLE001 - the graph is a courtesy here
                return None
        return name


TICK_TOPIC = "/dct/lockstep/tick"
REDISCOVER_AFTER_S = 3.0    # a joined member's reader that has discovered no writer of a joined
                            # producer this long: dct-sim run starts that producer again, once
REDISCOVER_MARK = "rediscover: "   # a WAITING status's reason that asks dct-sim run for it
_UNDISCOVERED = " undiscovered "


def producer_of(topic: str) -> str | None:
    """The role that writes a lockstep topic (sim_clock for the tick), or None."""
    return "sim_clock" if topic == TICK_TOPIC else PRODUCER.get(topic)


def join_note(token: str, undiscovered=()) -> str:
    """A JOIN's note: the process's token, then the topics whose reader has discovered no
    writer at all (the ROS graph names none: a one-sided discovery when the writer's process
    has joined)."""
    return token + (_UNDISCOVERED + ",".join(undiscovered) if undiscovered else "")


def parse_join_note(note: str) -> tuple[str, tuple[str, ...]]:
    """:func:`join_note` -> (token, undiscovered topics)."""
    token, _, rest = str(note).partition(_UNDISCOVERED)
    return token, tuple(t for t in rest.split(",") if t)


def rediscover_reason(roles, member: str, topics, waited_s: float) -> str:
    return (f"{REDISCOVER_MARK}{','.join(roles)} ({member}'s reader of {', '.join(topics)} has "
            f"discovered no writer for {waited_s:.1f} s although its process joined: one-sided "
            "DDS discovery)")


def parse_rediscover(reason: str) -> tuple[list[str], str] | None:
    """A WAITING status's reason -> (roles to start again, why), or None."""
    if not str(reason).startswith(REDISCOVER_MARK):
        return None
    roles, _, why = reason[len(REDISCOVER_MARK):].partition(" (")
    return [r for r in roles.split(",") if r], why.rstrip(")")


def roster_id(prefix: bytes, token: str) -> str:
    return f"{prefix.hex()}/{token}"


def parse_roster(roster, roster_ids) -> dict[str, tuple[bytes, str]]:
    """START's roster -> {role: (GUID prefix, token)} (entries that do not parse are left out)."""
    out = {}
    for role, ident in zip(roster, roster_ids):
        prefix, _, token = str(ident).partition("/")
        try:
            out[str(role)] = (bytes.fromhex(prefix), token)
        except ValueError:
            continue
    return out


def inputs_of(role: str, tcu_lockstep: bool = True) -> tuple[str, ...]:
    """Topics a participant needs stamped (run, k) to compute its step k."""
    if role == "plant":
        return (ENGINE_OUTPUT, ACTUATOR_OUTPUT)
    if role == "actuator":
        return (PLANT_STATE, TCU_COMMAND) if tcu_lockstep else (PLANT_STATE,)
    if role in ("engine", "tcu"):
        return (PLANT_STATE,)
    if role == "recorder":
        return DATA_TOPICS if tcu_lockstep else (PLANT_STATE, ENGINE_OUTPUT, ACTUATOR_OUTPUT)
    return (PLANT_STATE,)                    # a foreign lockstep participant: a controller


def consumers(topic: str, roster: tuple[str, ...]) -> int:
    """How many roster members take ``topic`` as an input: a publisher waits until it has
    matched that many readers before the run's first message on it (a reader that matches
    later would miss it: the data topics are volatile)."""
    tcu = "tcu" in roster
    return sum(1 for role in roster if topic in inputs_of(role, tcu))


class StepInputs:
    """A participant's inputs by step: the ones of the current step k, early ones of later
    steps (at most :data:`PENDING_LIMIT` per topic) and the verdict on each offered message."""

    def __init__(self, topics: tuple[str, ...]):
        self.topics = tuple(topics)
        self.k = 0
        self.run_id: int | None = None
        self.have: dict[str, object] = {}
        self.early: dict[int, dict[str, object]] = {}

    def reset(self, run_id: int | None, topics: tuple[str, ...] | None = None) -> None:
        self.run_id, self.k = run_id, 0
        if topics is not None:
            self.topics = tuple(topics)
        self.have = {}
        self.early = {}

    def offer(self, topic: str, step: int, payload, same) -> str | None:
        """Hold ``payload`` (input ``topic`` of ``step`` in the current run). None if taken or
        a repeat of a held one (``same(a, b)``) or of a step already done (a RESEND: the
        producer re-publishes what it keeps, its roster identity checked by the caller); else
        why it is refused."""
        k = self.k
        if step == k:
            held = self.have.get(topic)
            if held is not None:
                return None if same(held, payload) else f"a second, different message for step {step}"
            self.have[topic] = payload
            return None
        if k < step <= k + PENDING_LIMIT:
            slot = self.early.setdefault(step, {})
            held = slot.get(topic)
            if held is not None:
                return None if same(held, payload) else f"a second, different message for step {step}"
            slot[topic] = payload
            return None
        if step < k:
            return None                                    # a re-sent copy (RESEND)
        return f"step {step} too far in the future (current step {k} of run {self.run_id})"

    def complete(self) -> bool:
        have = self.have
        for t in self.topics:
            if t not in have:
                return False
        return True

    def advance(self) -> None:
        """Step k is done: k + 1 becomes current, with what arrived early for it."""
        self.k += 1
        self.have = self.early.pop(self.k, {})


def resend_from(roster: tuple[str, ...], completed: dict[str, int],
                final_step: int | None) -> int:
    """The step a RESEND asks to re-send from: the oldest one whose inputs a roster member that
    has not finished may still lack (the plant: its next step's, ``completed`` = the last
    PlantState; the others: the step after their last completed one)."""
    needs = []
    for name in roster:
        c = completed.get(name, -1)
        if final_step is None or c < final_step:
            needs.append(c if name == "plant" else c + 1)
    return max(min(needs, default=0), 0)


def culprit(roster: tuple[str, ...], completed: dict[str, int], final_step: int | None,
            tcu_lockstep: bool) -> tuple[str, int] | None:
    """Who holds a stalled run up: the participant whose inputs for its next step are all
    published but which has not completed it. (name, its next step) or None if every
    participant waits for another (a lost message: RESEND helps).

    ``completed[name]``: the last step name has completed (-1: none; the plant: the last
    PlantState it published)."""
    def done(name: str, step: int) -> bool:
        return completed.get(name, -1) >= step

    for name in roster:
        c = completed.get(name, -1)
        if final_step is not None and c >= final_step:
            continue                            # finished its part of the run
        if name == "plant":
            if c < 0:
                return name, 0                  # PlantState(0) needs nothing
            ready = done("engine", c) and done("actuator", c) and \
                ("recorder" not in roster or done("recorder", c - FLOW_WINDOW))
            nxt = c + 1
        elif name == "recorder":
            nxt = c + 1
            ready = all(done(PRODUCER[t], nxt) for t in inputs_of("recorder", tcu_lockstep)
                        if PRODUCER[t] in roster)
        elif name == "actuator":
            nxt = c + 1
            ready = done("plant", nxt) and (not tcu_lockstep or "tcu" not in roster
                                            or done("tcu", nxt))
        else:
            nxt = c + 1
            ready = done("plant", nxt)
        if ready:
            return name, nxt
    return None
