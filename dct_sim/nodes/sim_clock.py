"""`sim_clock` node: the co-simulation master. One run per process; exits 0 when the run is
done, 1 when it failed (missing, dead, stopped or hung participant), 2 on a bad parameter, 3
when a participant reported a numerical failure, 130/143 when interrupted (SIGINT/SIGTERM).

The master is not a hop of a step (``dct_sim.nodes.protocol``):

1. WAITING: collects the participants' JOINs (any start order) until every name in
   ``participants`` has been seen and ``settle_s`` has passed since the last newcomer. The
   roster of the run is the names that joined with ``lockstep`` true (a TCU that joined with
   ``lockstep`` false runs free). After ``participant_timeout_s`` it names the missing ones.
2. START: LockstepTick START (run id, roster, exchange step, end condition, real-time flag),
   repeated every ``protocol.HEARTBEAT_PERIOD_S`` until every roster member has started.
3. RUNNING: follows the heartbeats (each carries the last step its sender completed), publishes
   /clock (the plant's last step; with ``clock_rate_hz`` the plant's own) and RunStatus every ``status_period_s``. When no participant
   has moved for ``resend_after_s`` it sends RESEND (everyone re-publishes its latest outputs: a
   reader that matched after a message went out gets it now). A roster member silent for
   ``heartbeat_timeout_s`` has died, was stopped or hangs outside Python: the run fails at once,
   naming it. When nothing has moved for ``stall_timeout_s`` the run fails naming the
   participant whose inputs are all there (``protocol.culprit``): it is alive but hangs. A
   participant's own FAILED RunStatus (numerical failure) ends the run with its reason.
4. DONE: when the plant has acknowledged the final step (it marks it from the end condition) and
   every roster member has completed it (ACK, or a heartbeat that far): RunStatus DONE with the
   plant's end reason; exit 0.

RunStatus (transient local) is published on every state change and at least every
``status_period_s`` while running; ``participants`` lists the names seen (WAITING) or the roster.

A TCU written the ordinary ROS 2 way (``tcu_node``, ``dct-sim run --tcu-style ros``,
docs/TCU_CONTRACT.md) joins nothing: after the participants, sim_clock waits (within
``participant_timeout_s``) until the ROS graph shows that node publishing /dct/tcu/command and
reading /dct/plant/state and /clock (else it fails naming what is missing), publishes /clock
t = 0 (the TCU's timer then first fires one period later) and waits 0.3 s more. During the run
the plant publishes /clock after the PlantState of every TCU period (``dct_sim.nodes.plant``;
sim_clock publishes none of its own then: an older time would make the TCU's sim-time timer
jump back); the actuator waits at every ``tcu_period_s`` for the node's command. A run that
stalls there fails naming the TCU; instead of a RESEND sim_clock then re-publishes /clock (the
TCU's /clock reader is best effort, depth 1).
"""
from __future__ import annotations

import random
import sys
import time

from dct_sim.nodes.common import (MASTER_LOST_AFTER_S, Spinner, Terminated, arm_exit_alarm,
                                  main_entry, ros_tcu_parameters, set_stamp, use_sim_time)
from dct_sim.nodes import announce, protocol as P
from dct_sim.ros_params import NODE_SECTIONS, declare_config, node_parameter

DEFAULT_PARTICIPANTS = list(P.ROLES)
FIRST_STEP_TIMEOUT_S = 10.0   # the first steps may wait for discovery among fresh participants
MATCH_GRACE_FULL_S = 10.0     # a full roster's wait for every reader to match before START
OWN_PARAMS = ("participants", "participant_timeout_s", "stall_timeout_s", "heartbeat_timeout_s",
              "resend_after_s", "realtime", "run_id", "settle_s", "status_period_s",
              "participant_pids", "tcu_node", "tcu_period_s", "clock_rate_hz")
ROS_TCU_SETTLE_S = 0.3        # the ROS-style TCU seen this long in the graph: every side matched


def process_state(pid: int) -> str | None:
    """Why process ``pid`` cannot take part any more ("exited", "stopped"), or None if it
    runs (Linux /proc; elsewhere always None)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            state = fh.read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return "exited"
    except (OSError, IndexError):
        return None
    if state in ("Z", "X"):
        return "exited"
    if state in ("T", "t"):
        return "stopped (SIGSTOP, Ctrl-Z or a debugger)"
    return None


def _pid_map(values) -> dict[str, int]:
    out = {}
    for item in values:
        name, _, pid = str(item).rpartition("=")
        out[name] = int(pid)
    return out
EXIT_NUMERICAL = 3            # a participant reported a numerical failure


def _node_base():
    from rclpy.node import Node
    return Node


class SimClock(_node_base()):  # type: ignore[misc]
    def __init__(self):
        super().__init__("sim_clock")
        from dct_interfaces.msg import LockstepAck, LockstepTick, RunStatus
        from rosgraph_msgs.msg import Clock
        from dct_sim import topics
        p = self
        self.participants = node_parameter(
            p, "participants", list(DEFAULT_PARTICIPANTS), "a non-empty list of participant names",
            lambda v: len(v) > 0 and all(isinstance(x, str) and x for x in v),
            "participants that must join before the run starts")
        self.participant_timeout_s = node_parameter(
            p, "participant_timeout_s", 30.0, "a positive number of seconds", lambda v: v > 0,
            "how long to wait for every participant to join")
        self.stall_timeout_s = node_parameter(
            p, "stall_timeout_s", 5.0, "a positive number of seconds", lambda v: v > 0,
            "no participant completing a step for this long fails the run, naming the one "
            "whose inputs are all there")
        self.heartbeat_timeout_s = node_parameter(
            p, "heartbeat_timeout_s", 3.0, "a positive number of seconds", lambda v: v > 0,
            "a participant silent (no heartbeat) this long has died, was stopped or hangs")
        self.resend_after_s = node_parameter(
            p, "resend_after_s", 0.5, "a positive number of seconds", lambda v: v > 0,
            "no progress for this long: ask every participant to re-send its latest outputs")
        self.realtime = node_parameter(p, "realtime", False, "true or false",
                                       description="pace the exchange steps at wall time (HIL)")
        run_id = node_parameter(p, "run_id", 0, "an integer 0..4294967295 (0: random)",
                                lambda v: 0 <= v <= 0xFFFFFFFF)
        self.settle_s = node_parameter(p, "settle_s", 0.3, "a number of seconds >= 0",
                                       lambda v: v >= 0)
        self.status_period_s = node_parameter(
            p, "status_period_s", 0.5, "a number of seconds in (0, 2] (participants abandon a "
            f"run after {MASTER_LOST_AFTER_S:g} s without a status)", lambda v: 0 < v <= 2.0)
        self.clock_rate_hz = node_parameter(
            p, "clock_rate_hz", 0.0, "a rate in [0, 10000] Hz", lambda v: 0 <= v <= 10_000,
            "> 0: the plant publishes /clock at this wall rate (plant module doc); this node only "
            "the run's first, t = 0")
        pids = node_parameter(
            p, "participant_pids", [""], "a list of name=pid (dct-sim run sets it)",
            lambda v: all(x == "" or ("=" in x and x.rsplit("=", 1)[1].isdigit()) for x in v),
            "processes of the participants on this machine: one that exits or is stopped fails "
            "the run at once, named")
        self.pids = _pid_map(x for x in pids if x)
        self.tcu_node, self.tcu_period_s = ros_tcu_parameters(self)
        if self.tcu_node:                        # it joins nothing (module doc)
            self.participants = [n for n in self.participants if n != "tcu"] or ["plant"]
        self.ros_tcu_found = False
        self.actuator_note = ""                  # the actuator's heartbeat: what it waits for
        self.config = declare_config(p, NODE_SECTIONS["sim_clock"], extra=OWN_PARAMS)
        use_sim_time(self)
        self.run_id = run_id or random.SystemRandom().randrange(1, 0xFFFFFFFF)
        self.h = self.config.scenario.exchange_step_s
        self._RS = RunStatus
        self._clock_pub = self.create_publisher(Clock, topics.CLOCK, topics.qos_for(topics.CLOCK))
        self._tick_pub = self.create_publisher(LockstepTick, topics.LOCKSTEP_TICK,
                                               topics.qos_for(topics.LOCKSTEP_TICK))
        self._status_pub = self.create_publisher(RunStatus, topics.RUN_STATUS,
                                                 topics.qos_for(topics.RUN_STATUS))
        from rclpy.serialization import deserialize_message
        self._deserialize = deserialize_message
        self._ack_cls = LockstepAck
        self._ack_sub = self.create_subscription(
            LockstepAck, topics.LOCKSTEP_ACK,
            lambda data, info=None: self._raw(data, info, LockstepAck, self._on_ack),
            topics.qos_for(topics.LOCKSTEP_ACK), raw=True)
        # a participant's own FAILED status (numerical failure, dct_sim.nodes.common)
        self.create_subscription(
            RunStatus, topics.RUN_STATUS,
            lambda data, info=None: self._raw(data, info, RunStatus, self._on_status),
            topics.qos_for(topics.RUN_STATUS), raw=True)
        self._topic_names = topics
        self._clock_msg, self._tick_msg = Clock(), LockstepTick()
        self._status = RunStatus()
        self.participant_failure: str | None = None
        self._last_reason = ""
        # participants
        self.seen: dict[str, bool] = {}          # name -> lockstep flag (latest JOIN)
        self.ids: dict[str, tuple[bytes, str]] = {}   # name -> (GUID prefix, token) of its JOIN
        self.unmatched: dict[str, int] = {}
        self.beat_notes: dict[str, str] = {}    # participant -> its last heartbeat's note
        # participant -> (topics whose reader has discovered no writer, since): its JOIN's note
        self.undiscovered: dict[str, tuple[tuple[str, ...], float]] = {}
        self.rediscover_asked = False
        self.waiting_reason = ""                # every WAITING status's reason (a request)
        self.own_prefix = b""                    # our own statuses come back: not foreign
        self.foreign_here = 0
        self.foreign_by: dict[str, int] = {}     # participants' counts (heartbeats)
        self.foreign_names: dict[str, None] = {}
        self.first_seen: dict[str, float] = {}
        self.last_heard: dict[str, float] = {}
        self.roster: tuple[str, ...] = ()
        self.free: tuple[str, ...] = ()          # joined with lockstep false (a free TCU)
        # run state
        self.state = RunStatus.STATE_WAITING
        self.completed: dict[str, int] = {}
        self.started: set[str] = set()
        self.final_step: int | None = None
        self.stepping_wall_s = 0.0
        self.last_move = 0.0
        self.end_note = ""
        self.phase = 0
        self.late = (0, 0.0, 0.0, 0.0)           # plant: late periods, p50, p99, max
        self.rejected_by: dict[str, int] = {}
        self.interrupted_code = 130
        self.t_run_start: float | None = None

    # -- callbacks -------------------------------------------------------------------------
    def _raw(self, data, info, cls, handler) -> None:
        try:
            msg = self._deserialize(data, cls)
        except Exception:   # noqa: BLE001 - not a message of that type: an outsider's
            self._foreign("(malformed)", cls.__name__, P.guid_prefix(info))
            return
        handler(msg, P.guid_prefix(info))

    def _foreign(self, who: str, topic: str, prefix: bytes) -> None:
        self.foreign_here += 1
        name = f"{self._publisher_name(topic, prefix)} ({topic})"
        if name not in self.foreign_names:
            self.foreign_names[name] = None
            self.get_logger().warning(f"dropped a message from {name}: {who} is not in the "
                                      f"roster of run {self.run_id}")
            if len(self.foreign_names) > 16:
                del self.foreign_names[next(iter(self.foreign_names))]

    def _publisher_name(self, topic: str, prefix: bytes) -> str:
        """The node behind a GUID prefix (``protocol.publisher_name``: from the ROS graph,
        kept once the graph names it; until then retried)."""
        cache = self.__dict__.setdefault("_names", {})
        name = cache.get(prefix)
        if name is None:
            name = P.publisher_name(self, topic, prefix)
            if name is not None and len(cache) < 64:
                cache[prefix] = name
        return name or f"publisher {prefix.hex() or 'unknown'}"

    def _on_ack(self, msg, prefix: bytes = b"") -> None:
        name, now = msg.participant, time.monotonic()
        kind = msg.kind
        if kind == P.JOIN:
            started = self.pids.get(name)
            if started is not None and prefix and not P.from_process(prefix, started):
                # dct-sim run started this role as process `started`: a JOIN under its name
                # from any other process is a squatter, however early it came
                self._foreign(f"a process joining as {name!r} that is not the one dct-sim run "
                              f"started (pid {started})", self._topic_names.LOCKSTEP_ACK, prefix)
                return
            known = self.ids.get(name)
            if known is not None and known[0] != prefix and \
                    now - self.last_heard.get(name, 0.0) < self.heartbeat_timeout_s:
                self._foreign(f"a second process joining as {name!r}", self._topic_names.LOCKSTEP_ACK,
                              prefix)       # the first one keeps the name while it lives
                return
            if self.state != self._RS.STATE_WAITING and name in self.roster and \
                    (known is None or known[0] != prefix):
                self._foreign(f"a process joining as {name!r} during the run",
                              self._topic_names.LOCKSTEP_ACK, prefix)
                return
            token, undiscovered = P.parse_join_note(msg.note)
            self.ids[name] = (prefix, token)
            if undiscovered != self.undiscovered.get(name, ((), now))[0]:
                self.undiscovered[name] = (undiscovered, now)   # since when it says so
            self.unmatched[name] = int(msg.step)    # its outputs not yet matched (0: ready)
            self.last_heard[name] = now
            if name not in self.first_seen:
                self.first_seen[name] = now
            self.seen[name] = bool(msg.lockstep)
            return
        if kind == P.LEAVE:
            if self.ids.get(name, (prefix,))[0] == prefix and self.state == self._RS.STATE_WAITING:
                self.seen.pop(name, None)
                self.first_seen.pop(name, None)
                self.ids.pop(name, None)
            return
        if msg.run_id != self.run_id or name not in self.roster:
            return
        if self.ids.get(name, (None,))[0] != prefix:
            self._foreign(f"a process reporting as {name!r}", self._topic_names.LOCKSTEP_ACK, prefix)
            return
        self.last_heard[name] = now
        self.started.add(name)
        step = int(msg.step)

        if kind == P.ACK and name == "plant":
            self.final_step = step          # the plant's ACK: the run's last step
            self.end_note = msg.note
            self.stepping_wall_s = msg.stepping_wall_s
        if kind in (P.HEARTBEAT, P.ACK, P.PROGRESS):
            if kind == P.HEARTBEAT:
                step -= 1                    # a heartbeat carries the number of steps completed
            if step > self.completed.get(name, -1):
                self.completed[name] = step
                self.last_move = now
            self.rejected_by[name] = msg.rejected_messages
            self.foreign_by[name] = msg.foreign_messages
            if msg.foreign_publisher:
                self.foreign_names.setdefault(msg.foreign_publisher, None)
        if kind == P.HEARTBEAT:
            self.beat_notes[name] = msg.note    # e.g. its readers that matched no writer
            if name == "actuator":
                self.actuator_note = msg.note
        if name == "plant":
            self.phase = msg.phase
            self.late = (msg.late_periods, msg.lateness_p50_s, msg.lateness_p99_s,
                         msg.lateness_max_s)

    def _on_status(self, msg, prefix: bytes = b"") -> None:
        # our own statuses come back too; a FAILED one for this run while it is running is a
        # participant's (it stopped on a numerical failure and says why) -- if it is a roster
        # member's: anyone else's changes nothing
        if msg.state != self._RS.STATE_FAILED or msg.run_id != self.run_id or \
                self.state != self._RS.STATE_RUNNING:
            return
        if prefix not in {p for n, (p, _) in self.ids.items() if n in self.roster}:
            if msg.reason != self._last_reason:       # not our own (the same text) coming back
                self._foreign("a FAILED status", self._topic_names.RUN_STATUS, prefix)
            return
        if self.participant_failure is None:
            self.participant_failure = msg.reason or "a participant reported a failure"

    # -- status ----------------------------------------------------------------------------
    def plant_step(self) -> int:
        return max(self.completed.get("plant", 0), 0)

    def publish_status(self, reason: str = "") -> None:
        m, RS = self._status, self._RS
        m.run_id = self.run_id
        m.step = self.plant_step()
        m.sim_time_s = m.step * self.h
        set_stamp(m.header, m.sim_time_s)
        m.state = self.state
        m.reason = reason
        m.participants = sorted(self.seen) if self.state == RS.STATE_WAITING else list(self.roster)
        if self.tcu_node and self.ros_tcu_found and self.state == RS.STATE_WAITING:
            m.participants.append(self.tcu_node)
        m.phase = self.phase
        m.late_periods, m.lateness_p50_s, m.lateness_p99_s, m.lateness_max_s = self.late
        m.overruns = self.late[0]
        m.rejected_messages = sum(self.rejected_by.values())
        m.foreign_messages = self.foreign_here + sum(self.foreign_by.values())
        m.foreign_publishers = list(self.foreign_names)
        m.tcu = self.tcu_label()
        m.stepping_wall_s = self.stepping_wall_s
        self._last_reason = reason
        self._status_pub.publish(m)

    def tcu_label(self) -> str:
        if self.tcu_node:
            return f"tcu (clock-gated: {self.tcu_node} every {self.tcu_period_s:g} s)"
        if "tcu" in self.roster:
            return "tcu (lockstep)"
        if "tcu" in self.free:
            return "tcu (free-running)"
        return "none"

    def publish_clock(self, ros_tcu: bool = False, first: bool = False) -> None:
        """/clock = the plant's last step. With a ROS-style TCU the plant publishes /clock
        itself (module doc): only ``ros_tcu`` (t = 0 before START; a stalled period: the same
        time again)."""
        if self.tcu_node and not ros_tcu:
            return
        if self.clock_rate_hz and not first:
            return                        # the plant's, at the set rate (its module doc)
        ns = int(round(self.plant_step() * self.h * 1e9))
        c = self._clock_msg.clock
        c.sec, c.nanosec = divmod(ns, 1_000_000_000)
        self._clock_pub.publish(self._clock_msg)

    def _finish(self, state: int, reason: str) -> int:
        running = self.state == self._RS.STATE_RUNNING
        self.state = state
        end = time.monotonic()
        if running:
            self.publish_clock()          # the run's last /clock: its end time, in every bag
        self.publish_status(reason)
        try:
            # delivery over shared memory is immediate; the acknowledgements lag (and a dead or
            # stopped participant's never come): a short wait, then the log line says it too
            self._status_pub.wait_for_all_acked(__import__("rclpy").duration.Duration(seconds=0.2))
        except Exception:   # noqa: BLE001
            pass
        if any(self.rejected_by.values()) or any(self.foreign_by.values()):
            self.get_logger().info(
                "messages dropped by each participant: rejected "
                + ", ".join(f"{n} {c}" for n, c in self.rejected_by.items())
                + "; from outside the roster " + ", ".join(f"{n} {c}" for n, c in
                                                          self.foreign_by.items()))
        stream = sys.stdout if state == self._RS.STATE_DONE else sys.stderr
        rate = ""
        k = self.plant_step()
        if self.t_run_start is not None and k > 0:
            from_start = end - self.t_run_start
            wall = self.stepping_wall_s or from_start     # the plant's: first to last state
            rate = f" [{k + 1} steps in {wall:.3f} s wall, {(k + 1) / wall:.0f} steps/s" \
                + (f", {self.late[0]} late periods" if self.realtime else "") + \
                f"; {from_start:.3f} s from START]"
        print(f"sim_clock: run {self.run_id} {'done' if state == self._RS.STATE_DONE else 'FAILED'}"
              f": {reason}{rate}", file=stream, flush=True)
        arm_exit_alarm()                  # its last word: the teardown is bounded from here
        if state == self._RS.STATE_DONE:
            return 0
        return EXIT_NUMERICAL if self.participant_failure is not None else 1

    # -- phases ----------------------------------------------------------------------------
    def _wait_for_participants(self, spin_once) -> bool:
        wanted = list(dict.fromkeys(self.participants))
        t0 = time.monotonic()
        last_status, last_count = -1.0, -1
        while True:
            now = time.monotonic()
            present = [n for n in wanted if n in self.seen]
            if len(present) != last_count or now - last_status >= self.status_period_s:
                last_count, last_status = len(present), now
                self.publish_status(self.waiting_reason)
            if len(present) == len(wanted):
                newest = max(self.first_seen.get(n, t0) for n in wanted)
                roster = tuple(n for n in wanted if self.seen[n])
                # every tick reader matched and every participant's outputs matched to its
                # readers (JOIN.step 0)
                matched = self._tick_pub.get_subscription_count() >= len(roster) and \
                    all(self.unmatched.get(n, 0) == 0 for n in wanted)
                # with every role present the counts reach 0 once discovery is done (under
                # load that can take seconds: wait for it); a partial roster never looks
                # complete, so it starts 2 s after its last member joined
                grace = MATCH_GRACE_FULL_S if set(P.ROLES) <= set(wanted) else 2.0
                if not matched and not self.rediscover_asked:
                    self._ask_rediscovery(wanted, now)
                if now - newest >= self.settle_s and (matched or now - newest >= grace):
                    if not matched:
                        self._log_unmatched(wanted, roster, now - newest)
                    self.roster = roster
                    self.free = tuple(n for n in wanted if not self.seen[n])
                    return True
            if now - t0 > self.participant_timeout_s:
                missing = [n for n in wanted if n not in self.seen] or \
                    ["(tick subscriptions not matched)"]
                self.reason = (f"participants missing after {self.participant_timeout_s:g} s: "
                               + ", ".join(missing) + " (joined: "
                               + (", ".join(sorted(self.seen)) or "none") + ")")
                return False
            spin_once(0.05)

    def _ask_rediscovery(self, wanted, now: float) -> None:
        """A joined member whose reader has discovered no writer of a joined producer for
        ``P.REDISCOVER_AFTER_S`` (one-sided discovery: that writer's process matched our reader,
        our participant never learnt of the writer; a new reader cannot help): ask dct-sim
        run, through a WAITING status, to start the producer again (a new participant is
        discovered afresh). Once; by hand (no ``participant_pids``) a warning only."""
        for member, (topics, since) in self.undiscovered.items():
            if member not in wanted or not topics or now - since < P.REDISCOVER_AFTER_S:
                continue
            roles = sorted({r for t in topics if (r := P.producer_of(t)) is not None
                            and (r == "sim_clock" or r in self.seen)})
            if not roles:
                continue                   # its writer's process has not joined: wait for it
            reason = P.rediscover_reason(roles, member, topics, now - since)
            self.rediscover_asked = True
            if self.pids and all(r == "sim_clock" or r in self.pids for r in roles):
                self.get_logger().warning(reason[len(P.REDISCOVER_MARK):] + ": asking dct-sim "
                                          "run to start " + ", ".join(roles) + " again")
                self.waiting_reason = reason
                self.publish_status(reason)
            else:
                self.get_logger().warning(reason[len(P.REDISCOVER_MARK):] + "; starting it "
                                          "again may help")
            return

    def _ros_tcu_problem(self) -> str | None:
        """What the ROS graph does not (yet) show of the ROS-style TCU, or None."""
        T, name = self._topic_names, self.tcu_node
        try:
            nodes = [(ns.rstrip("/") + "/" + n) for n, ns in self.get_node_names_and_namespaces()]
        except Exception:   # noqa: BLE001
            nodes = []
        if name not in nodes:
            others = [n for n in nodes if n not in self._own_nodes()]
            return ("not found on this ROS domain (other nodes seen: "
                    + (", ".join(others[:8]) or "none") + ")")
        if not P.endpoints_of(self, T.TCU_COMMAND, name, True):
            return f"found, but it publishes nothing on {T.TCU_COMMAND}"
        if not P.endpoints_of(self, T.PLANT_STATE, name, False):
            return f"found, but it does not subscribe {T.PLANT_STATE}"
        if not P.endpoints_of(self, T.CLOCK, name, False):
            return ("found, but it does not subscribe /clock: its timers are not on sim time "
                    "(start it with use_sim_time true: --ros-args -p use_sim_time:=true)")
        return None

    def _own_nodes(self) -> set[str]:
        return {"/" + n for n in P.ROLES} | {"/sim_clock", "/dct_sim_run_watcher"}

    def _wait_for_ros_tcu(self, spin_once, t0: float) -> bool:
        """Until the graph shows the ROS-style TCU with its topics (module doc), for
        ``ROS_TCU_SETTLE_S``, or ``participant_timeout_s`` from ``t0``."""
        found_at, last_status, clock_again = None, -1.0, False
        while True:
            now = time.monotonic()
            problem = self._ros_tcu_problem()
            if problem is None:
                if found_at is None:
                    found_at = now
                    self.ros_tcu_found = True
                    self.publish_clock(ros_tcu=True)     # t = 0: its timer's phase, taken
                                                         # before the run (plant module doc)
                    self.get_logger().info(
                        f"TCU node {self.tcu_node} found (publishes /dct/tcu/command, reads "
                        f"/dct/plant/state and /clock): clock-gated every {self.tcu_period_s:g} s")
                    last_status = -1.0
                if not clock_again and now - found_at >= ROS_TCU_SETTLE_S / 3:
                    clock_again = True                   # once more (a reader matched late),
                    self.publish_clock(ros_tcu=True)     # well before START
                if now - found_at >= ROS_TCU_SETTLE_S:
                    return True
            else:
                found_at, self.ros_tcu_found, clock_again = None, False, False
            if now - last_status >= self.status_period_s:
                last_status = now
                self.publish_status()
            if now - t0 > self.participant_timeout_s:
                self.reason = (f"TCU node {self.tcu_node} (--tcu-style ros) {problem}, after "
                               f"{self.participant_timeout_s:g} s")
                return False
            spin_once(0.05)

    def _log_unmatched(self, wanted, roster, waited_s: float) -> None:
        late = [f"{n} ({self.unmatched[n]} unmatched)" for n in wanted if self.unmatched.get(n, 0)]
        ticks = self._tick_pub.get_subscription_count()
        if ticks < len(roster):
            late.append(f"tick readers {ticks} of {len(roster)}")
        self.get_logger().warning(
            f"starting {waited_s:.1f} s after the last JOIN with readers and writers not all "
            f"matched: {', '.join(late)}; a message to an unmatched reader is lost")

    def _send_tick(self, command: int) -> None:
        """START / STOP (step: the plant's) or RESEND (step: re-send from there,
        ``protocol.resend_from``)."""
        sc = self.config.scenario
        m = self._tick_msg
        step = P.resend_from(self.roster, self.completed, self.final_step) \
            if command == P.RESEND else self.plant_step()
        m.run_id, m.step, m.exchange_step_s, m.final = self.run_id, step, self.h, False
        m.end_time_s, m.end_after_lockup_s = sc.end_time_s, sc.end_after_lockup_s
        m.command, m.realtime, m.roster = command, bool(self.realtime), list(self.roster)
        m.roster_ids = [P.roster_id(*self.ids[n]) for n in self.roster]
        m.free_roster = list(self.free)
        m.free_roster_ids = [P.roster_id(*self.ids[n]) for n in self.free]
        set_stamp(m.header, self.plant_step() * self.h)
        self._tick_pub.publish(m)

    def _run(self, spin_once) -> int:
        RS = self._RS
        self.state = RS.STATE_RUNNING
        monotonic = time.monotonic
        now = self.t_run_start = self.last_move = monotonic()
        for name in self.roster:
            self.last_heard[name] = now            # heard when it joined; silence counts from here
        self.publish_status()
        self._send_tick(P.START)
        self.publish_clock(first=True)    # the run's first /clock (t = 0), in every bag
        sc = self.config.scenario
        announce.run_started(self, self.run_id, self.h, self.roster,
                             f"ends at {sc.end_time_s:g} s or {sc.end_after_lockup_s:g} s after "
                             "the DOF merge" + (", real time" if self.realtime else ""))
        last_start = last_status = last_resend = now
        roster = set(self.roster)
        while True:
            spin_once(0.05)
            now = monotonic()
            if self.participant_failure is not None:
                return self._finish(RS.STATE_FAILED, self.participant_failure)
            if self.final_step is not None and all(
                    self.completed.get(n, -1) >= self.final_step for n in roster):
                return self._finish(RS.STATE_DONE, self.end_note or "final step done")
            if self.started < roster and now - last_start >= P.HEARTBEAT_PERIOD_S:
                last_start = now
                self._send_tick(P.START)
            if now - last_status >= self.status_period_s:
                last_status = now
                self.publish_status()
                self.publish_clock()
            gone = [(n, why) for n, pid in self.pids.items() if n in roster
                    and not self._finished(n) and (why := process_state(pid)) is not None]
            if gone:
                return self._gone(gone)
            silent = [n for n in self.roster if not self._finished(n)
                      and now - self.last_heard.get(n, 0.0) > self.heartbeat_timeout_s]
            if silent:
                return self._dead(silent, now)
            idle = now - self.last_move
            if idle >= self.resend_after_s and now - last_resend >= self.resend_after_s:
                last_resend = now
                if self._gate_waiting() is not None:
                    self.publish_clock(ros_tcu=True)   # the TCU's: nothing else is missing
                else:
                    self._send_tick(P.RESEND)
            limit = self.stall_timeout_s if self.completed.get("plant", -1) > 2 else \
                max(self.stall_timeout_s, FIRST_STEP_TIMEOUT_S)
            if idle >= limit:
                return self._stalled(idle)

    def _finished(self, name: str) -> bool:
        return self.final_step is not None and self.completed.get(name, -1) >= self.final_step

    def _dead(self, silent: list[str], now: float) -> int:
        parts = []
        for name in silent:
            quiet = now - self.last_heard.get(name, 0.0)
            step = self.completed.get(name, -1) + 1
            parts.append(f"{name} (no heartbeat for {min(quiet, 1e6):.1f} s at step {step}: it "
                         "died, was stopped or hangs)")
        reason = (f"run stalled at step {self.plant_step()} (t = {self.plant_step() * self.h:.6g} s)"
                  ": " + "; ".join(parts))
        return self._finish(self._RS.STATE_FAILED, reason)

    def _gone(self, gone: list) -> int:
        k = self.plant_step()
        parts = [f"{name} (process {self.pids[name]} {why}; it had completed "
                 f"{self.completed.get(name, -1) + 1} steps)" for name, why in gone]
        return self._finish(self._RS.STATE_FAILED,
                            f"run stalled at step {k} (t = {k * self.h:.6g} s): " + "; ".join(parts))

    def _gate_waiting(self) -> int | None:
        """The step at which the run waits for the ROS-style TCU's command, if it does."""
        if not self.tcu_node:
            return None
        who = P.culprit(self.roster, self.completed, self.final_step, False)
        m = P.gate_every(self.tcu_period_s, self.h)
        if who is None or who[0] != "actuator" or not m or who[1] <= 0 or who[1] % m:
            return None
        return who[1]

    def _stalled(self, idle: float) -> int:
        who = P.culprit(self.roster, self.completed, self.final_step, "tcu" in self.roster)
        k = self.plant_step()
        gate = self._gate_waiting()
        if gate is not None:
            t = gate * self.h
            return self._finish(self._RS.STATE_FAILED, (
                f"run stalled at step {k} (t = {t:.6g} s): TCU node {self.tcu_node} sent no "
                f"command stamped {t:.6g} s for {idle:.1f} s (the run waits for its command at "
                f"every {self.tcu_period_s:g} s of sim time"
                + (f"; actuator: {self.actuator_note}" if self.actuator_note else "")
                + "; is it running, with use_sim_time and a timer on sim time?)"))
        if who is not None:
            name, step = who
            never = "" if name in self.started else \
                f"; it never took START (its heartbeats name no run {self.run_id})"
            said = self.beat_notes.get(name, "")
            said = said[said.find("readers that"):] if "readers that" in said else ""
            reason = (f"run stalled at step {k} (t = {k * self.h:.6g} s): {name} made no "
                      f"progress for {idle:.1f} s on step {step} although its inputs are "
                      f"published (it sends heartbeats: alive, but it hangs{never}"
                      + (f"; its {said}" if said else "") + ")")
        else:
            waits = ", ".join(f"{n} at {self.completed.get(n, -1)}" for n in self.roster)
            reason = (f"run stalled at step {k} (t = {k * self.h:.6g} s): no progress for "
                      f"{idle:.1f} s and every participant waits for another (messages lost "
                      f"even after re-sending; last steps: {waits})")
        return self._finish(self._RS.STATE_FAILED, reason)

    def spin(self) -> int:
        spinner = Spinner(self)
        spinner.set_hot([self._ack_sub])
        announce.ready(self, "sim_clock", ", ".join(self.participants) + " to join",
                       joined=False)
        try:
            t0 = time.monotonic()
            if not self._wait_for_participants(spinner.spin_once):
                return self._finish(self._RS.STATE_FAILED, self.reason)
            if self.tcu_node and not self._wait_for_ros_tcu(spinner.spin_once, t0):
                return self._finish(self._RS.STATE_FAILED, self.reason)
            return self._run(spinner.spin_once)
        except (KeyboardInterrupt, Terminated) as err:
            sig = "SIGTERM" if isinstance(err, Terminated) else "SIGINT"
            self.interrupted_code = 143 if sig == "SIGTERM" else 130
            try:
                if self.state == self._RS.STATE_RUNNING:
                    self._send_tick(P.STOP)
                self.state = self._RS.STATE_FAILED
                self._finish(self._RS.STATE_FAILED,
                             f"sim_clock interrupted ({sig}) at step {self.plant_step()}")
            except Exception:   # noqa: BLE001
                pass
            return self.interrupted_code
        finally:
            spinner.destroy()


def main(argv=None) -> None:
    sys.exit(main_entry(SimClock, argv, name="sim_clock", own_signals=True))


if __name__ == "__main__":
    main()
