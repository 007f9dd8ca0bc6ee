"""`sim_clock` node: the co-simulation master. One run per process; exits 0 when the run is
done, 1 when it failed (missing or dead participant), 2 on a bad parameter, 3 when a
participant reported a numerical failure, 130/143 when interrupted (SIGINT/SIGTERM).

1. WAITING: collects the participants' JOIN announcements (any start order) until every name
   in ``participants`` has been seen, then waits ``settle_s`` more after the last newcomer
   (DDS discovery between the participants themselves). After ``participant_timeout_s`` it
   names the missing ones in a FAILED RunStatus and exits 1.
2. RUNNING: for k = 0, 1, ...: publishes /clock (t_k = k h) and LockstepTick(k), waits for the
   ACK of step k from every lockstep participant (those that joined with ``lockstep`` true)
   and, when ``plant`` is one of them, for PlantState(k) (whose ``locked`` decides the end of
   the run, with ``dct_sim.cosim.RunClock`` like the monolithic master), then starts k+1.
   The tick of the last step carries ``final``; if the end is only known after step k (lockup
   at k with ``end_after_lockup_s`` < h), tick k is sent again with ``final``.
   A participant that has not acknowledged within ``ack_timeout_s`` fails the run: RunStatus
   FAILED names it and the step, and says whether it was still sending heartbeats (JOIN); one
   that the step waits for and that has sent neither an ACK nor a JOIN for
   ``heartbeat_timeout_s`` (1 s) has died, and fails the run at once. A participant's own
   FAILED RunStatus for the run (numerical failure, ``dct_sim.nodes.common``) ends it with
   that reason. A PlantState that fails ``dct_sim.nodes.validation`` is ignored and counted.
   ``realtime`` true: tick k is published at wall time t_start + k h; a step whose acks arrive
   after the next tick's deadline is an overrun (RunStatus.overruns).
3. DONE: RunStatus DONE with the reason; exit 0.

RunStatus (transient local) is published on every state change and at least every
``status_period_s`` while running; ``participants`` lists the names seen (WAITING) or the
run's lockstep participants (RUNNING, DONE, FAILED) -- the actuator reads it to know whether
to wait for a lockstep TCU.
"""
from __future__ import annotations

import random
import sys
import time

from dct_sim.nodes.common import ROLES, Spinner, Terminated, main_entry, set_stamp, use_sim_time
from dct_sim.ros_params import NODE_SECTIONS, declare_config, node_parameter

DEFAULT_PARTICIPANTS = list(ROLES)
FIRST_STEP_TIMEOUT_S = 6.0    # step 0 may wait for discovery among fresh participants
OWN_PARAMS = ("participants", "participant_timeout_s", "ack_timeout_s", "heartbeat_timeout_s",
              "realtime", "run_id", "settle_s", "status_period_s")
EXIT_NUMERICAL = 3            # a participant reported a numerical failure


def _node_base():
    from rclpy.node import Node
    return Node


class SimClock(_node_base()):  # type: ignore[misc]
    def __init__(self):
        super().__init__("sim_clock")
        from dct_interfaces.msg import LockstepAck, LockstepTick, PlantState, RunStatus
        from rosgraph_msgs.msg import Clock
        from dct_sim import topics
        p = self
        self.participants = node_parameter(
            p, "participants", list(DEFAULT_PARTICIPANTS), "a non-empty list of participant names",
            lambda v: len(v) > 0 and all(isinstance(x, str) and x for x in v),
            "lockstep participants that must join before the run starts")
        self.participant_timeout_s = node_parameter(
            p, "participant_timeout_s", 30.0, "a positive number of seconds", lambda v: v > 0,
            "how long to wait for every participant to join")
        self.ack_timeout_s = node_parameter(
            p, "ack_timeout_s", 2.0, "a positive number of seconds", lambda v: v > 0,
            "a participant that does not acknowledge a step within this time fails the run")
        self.heartbeat_timeout_s = node_parameter(
            p, "heartbeat_timeout_s", 1.0, "a positive number of seconds", lambda v: v > 0,
            "a participant that a step waits for and that has sent neither an acknowledgement "
            "nor a heartbeat (JOIN) for this long has died: the run fails at once")
        self.realtime = node_parameter(p, "realtime", False, "true or false",
                                       description="pace the ticks at wall time")
        run_id = node_parameter(p, "run_id", 0, "an integer 0..4294967295 (0: random)",
                                lambda v: 0 <= v <= 0xFFFFFFFF)
        self.settle_s = node_parameter(p, "settle_s", 0.5, "a number of seconds >= 0",
                                       lambda v: v >= 0)
        self.status_period_s = node_parameter(p, "status_period_s", 0.5,
                                              "a positive number of seconds", lambda v: v > 0)
        self.config = declare_config(p, NODE_SECTIONS["sim_clock"], extra=OWN_PARAMS)
        use_sim_time(self)
        self.run_id = run_id or random.SystemRandom().randrange(1, 0xFFFFFFFF)
        self.h = self.config.scenario.macro_step_s
        self._RS = RunStatus
        self._ack_pub_kind = LockstepAck
        self._clock_pub = self.create_publisher(Clock, topics.CLOCK, topics.qos_for(topics.CLOCK))
        self._tick_pub = self.create_publisher(LockstepTick, topics.LOCKSTEP_TICK,
                                               topics.qos_for(topics.LOCKSTEP_TICK))
        self._status_pub = self.create_publisher(RunStatus, topics.RUN_STATUS,
                                                 topics.qos_for(topics.RUN_STATUS))
        self._ack_sub = self.create_subscription(LockstepAck, topics.LOCKSTEP_ACK, self._on_ack,
                                                 topics.qos_for(topics.LOCKSTEP_ACK))
        self.create_subscription(PlantState, topics.PLANT_STATE, self._on_plant,
                                 topics.qos_for(topics.PLANT_STATE))
        # a participant's own FAILED status (numerical failure, dct_sim.nodes.common)
        self.create_subscription(RunStatus, topics.RUN_STATUS, self._on_status,
                                 topics.qos_for(topics.RUN_STATUS))
        from dct_sim.nodes import validation
        self._value_problem, self._stamp_problem = validation.value_problem, \
            validation.stamp_problem
        self._reject_log = validation.RejectLog(self.get_logger().warning)
        self.participant_failure: str | None = None
        self._plant_topic = topics.PLANT_STATE
        self._clock_msg, self._tick_msg = Clock(), LockstepTick()
        self._tick_msg.run_id, self._tick_msg.macro_step_s = self.run_id, self.h
        self._status = RunStatus()
        self._clock_publish = self._clock_pub.handle.publish
        self._tick_publish = self._tick_pub.handle.publish
        # participants
        self.seen: dict[str, bool] = {}          # name -> lockstep flag (latest JOIN)
        self.first_seen: dict[str, float] = {}
        self.last_heard: dict[str, float] = {}
        self.lockstep: tuple[str, ...] = ()
        # run state
        self.state = RunStatus.STATE_WAITING
        self.k = -1
        self.final_sent = False
        self.waiting: set[str] = set()
        self.plant_wanted = False
        self.locked = False
        self.phase = 0
        self.step_done = False
        self.overruns = 0
        self.reason = ""
        self.interrupted_code = 130
        self.t_run_start: float | None = None
        self.rejected_here = 0                      # acks of other runs / future steps
        self.rejected_by: dict[str, int] = {}       # participants' own counts (if reported)
        self._ack_counts = hasattr(LockstepAck(), "rejected_messages")

    # -- callbacks -------------------------------------------------------------------------
    def _on_ack(self, msg) -> None:
        name = msg.participant
        if msg.kind == 1:
            if msg.run_id == self.run_id:
                self.last_heard[name] = time.monotonic()
            if msg.run_id == self.run_id and msg.step == self.k and name in self.waiting:
                self.waiting.discard(name)
                if self._ack_counts:
                    self.rejected_by[name] = msg.rejected_messages
                if not self.waiting and not self.plant_wanted:
                    self.step_done = True
            elif msg.run_id != self.run_id or msg.step > self.k:
                self.rejected_here += 1             # another run's, or a step not ticked yet
            return
        now = time.monotonic()
        self.last_heard[name] = now
        if msg.kind == 0:
            if name not in self.first_seen:
                self.first_seen[name] = now
            self.seen[name] = bool(msg.lockstep)
        elif msg.kind == 2:
            self.seen.pop(name, None)
            self.first_seen.pop(name, None)

    def _on_plant(self, msg) -> None:
        if msg.run_id == self.run_id and msg.step == self.k and self.plant_wanted:
            why = self._value_problem(self._plant_topic, msg) or \
                self._stamp_problem(msg, msg.step, self.h)
            if why is not None:               # a foreign PlantState must not end the run
                self.rejected_here += 1
                self._reject_log.note(self._plant_topic, why)
                return
            self.plant_wanted = False
            self.locked, self.phase = msg.locked, msg.phase
            if not self.waiting:
                self.step_done = True

    def _on_status(self, msg) -> None:
        # our own statuses come back too; a FAILED one for this run while it is running is a
        # participant's (it stopped on a numerical failure and says why)
        if msg.state == self._RS.STATE_FAILED and msg.run_id == self.run_id and \
                self.state == self._RS.STATE_RUNNING and self.participant_failure is None:
            self.participant_failure = msg.reason or "a participant reported a failure"

    # -- status ----------------------------------------------------------------------------
    def publish_status(self, reason: str = "") -> None:
        m, RS = self._status, self._RS
        m.run_id = self.run_id
        m.step = max(self.k, 0)
        m.sim_time_s = max(self.k, 0) * self.h
        set_stamp(m.header, m.sim_time_s)
        m.state = self.state
        m.reason = reason
        m.participants = sorted(self.seen) if self.state == RS.STATE_WAITING else list(self.lockstep)
        m.phase = self.phase
        m.overruns = self.overruns
        m.rejected_messages = self.rejected_here + sum(self.rejected_by.values())
        self._status_pub.publish(m)

    def _finish(self, state: int, reason: str) -> int:
        self.state, self.reason = state, reason
        self.publish_status(reason)
        try:
            self._status_pub.wait_for_all_acked(
                __import__("rclpy").duration.Duration(seconds=1.0))
        except Exception:   # noqa: BLE001
            pass
        stream = sys.stdout if state == self._RS.STATE_DONE else sys.stderr
        rate = ""
        if self.t_run_start is not None and self.k >= 0:
            wall = time.monotonic() - self.t_run_start
            rate = f" [{self.k + 1} steps in {wall:.3f} s wall, {(self.k + 1) / wall:.0f} steps/s" \
                + (f", {self.overruns} overruns" if self.realtime else "") + "]"
        print(f"sim_clock: run {self.run_id} {'done' if state == self._RS.STATE_DONE else 'FAILED'}"
              f": {reason}{rate}", file=stream, flush=True)
        if state == self._RS.STATE_DONE:
            return 0
        return EXIT_NUMERICAL if self.participant_failure is not None else 1

    # -- phases ----------------------------------------------------------------------------
    def _wait_for_participants(self, spin_once) -> bool:
        wanted = list(dict.fromkeys(self.participants))
        t0 = time.monotonic()
        last_status = -1.0
        last_count = -1
        while True:
            now = time.monotonic()
            present = [n for n in wanted if n in self.seen]
            if len(present) != last_count or now - last_status >= self.status_period_s:
                last_count, last_status = len(present), now
                self.publish_status()
            if len(present) == len(wanted):
                newest = max(self.first_seen.get(n, t0) for n in wanted)
                lockstep_n = sum(1 for n in wanted if self.seen[n])
                # every lockstep participant's tick reader matched -- or, for participants that
                # need no ticks (a foreign TCU driven by PlantState alone), a longer settle time
                settled = now - newest >= self.settle_s
                matched = self._tick_pub.get_subscription_count() >= lockstep_n
                if settled and (matched or now - newest >= max(2.0, 4 * self.settle_s)):
                    self.lockstep = tuple(n for n in wanted if self.seen[n])
                    return True
            if now - t0 > self.participant_timeout_s:
                missing = [n for n in wanted if n not in self.seen]
                if not missing:
                    missing = ["(tick subscriptions not matched)"]
                self.k = -1
                return self._fail_start(missing)
            spin_once(0.05)

    def _fail_start(self, missing) -> bool:
        self.reason = (f"participants missing after {self.participant_timeout_s:g} s: "
                       + ", ".join(missing) + " (joined: " + (", ".join(sorted(self.seen)) or
                                                            "none") + ")")
        return False

    def _tick(self, k: int, final: bool, want_plant: bool = True) -> None:
        t = k * self.h
        ns = int(round(t * 1e9))
        c = self._clock_msg.clock
        c.sec, c.nanosec = divmod(ns, 1_000_000_000)
        self._clock_publish(self._clock_msg)
        m = self._tick_msg
        m.step, m.final = k, final
        m.header.stamp.sec, m.header.stamp.nanosec = c.sec, c.nanosec
        self.k, self.final_sent, self.step_done = k, final, False
        self._resent = self._resent_first = time.monotonic()
        self.waiting = set(self.lockstep)
        self.plant_wanted = self._plant_in and want_plant
        self._tick_publish(m)

    def _run(self, spin_once) -> int:
        from dct_sim.cosim import RunClock
        RS = self._RS
        clock = RunClock(self.config, self.h)
        self._plant_in = "plant" in self.lockstep
        self.state = RS.STATE_RUNNING
        self.publish_status()
        realtime, h, ack_timeout = self.realtime, self.h, self.ack_timeout_s
        heartbeat_timeout = self.heartbeat_timeout_s
        retick_s = min(0.5, ack_timeout / 3)
        monotonic = time.monotonic
        t_start = self.t_run_start = monotonic()
        last_status = t_start
        self._tick(0, clock.finished(0, False))
        t_tick = monotonic()
        repeat_final = False
        while True:
            if not self.step_done:
                now = monotonic()
                if self.participant_failure is not None:
                    return self._finish(RS.STATE_FAILED, self.participant_failure)
                if now - t_tick > (ack_timeout if self.k else max(ack_timeout, FIRST_STEP_TIMEOUT_S)):
                    return self._dead(now)
                if now - t_tick > heartbeat_timeout and self._silent(now):
                    return self._dead(now)
                if now - self._resent > retick_s:
                    # stalled: a participant's reader may have matched a writer only after
                    # the step's first messages went out (DDS discovery between participants
                    # that started just now can take a few seconds); the tick again makes
                    # every participant re-send its outputs of this step (duplicates are
                    # ignored by step number)
                    self._resent = now
                    self._tick_publish(self._tick_msg)
                if now - last_status >= self.status_period_s:
                    last_status = now
                    self.publish_status()
                # hot: wake only for acks; PlantState(k) is taken with them (it was published
                # before the plant's ack); wait on everything once every ack is in
                spin_once(min(0.1, ack_timeout), bool(self.waiting))
                continue
            k = self.k
            if repeat_final:
                return self._finish(RS.STATE_DONE, self._end_reason(clock, k))
            finished = clock.finished(k, self.locked)
            if finished:
                if self.final_sent:
                    return self._finish(RS.STATE_DONE, self._end_reason(clock, k))
                repeat_final = True            # tell the participants that k was the last
                self._tick(k, True, want_plant=False)
                t_tick = monotonic()
                continue
            if realtime:
                deadline = t_start + (k + 1) * h
                now = monotonic()
                if now > deadline:
                    self.overruns += 1
                else:
                    while now < deadline:
                        spin_once(deadline - now)
                        now = monotonic()
            self._tick(k + 1, clock.finished(k + 1, False))
            t_tick = monotonic()
            if (k & 255) == 0:
                now = t_tick
                if now - last_status >= self.status_period_s:
                    last_status = now
                    self.publish_status()

    def _end_reason(self, clock, k: int) -> str:
        t = k * self.h
        if clock.lockup_step is not None and k < clock.n_max:
            return (f"{self.config.scenario.end_after_lockup_s:g} s after lockup "
                    f"(lockup at {clock.lockup_step * self.h:.6g} s), step {k}, t = {t:.6g} s")
        return f"end time reached: step {k}, t = {t:.6g} s"

    def _silent(self, now: float) -> list[str]:
        """Waited-for participants heard from (ACK or JOIN) longer ago than heartbeat_timeout_s."""
        return [n for n in self.waiting
                if now - self.last_heard.get(n, 0.0) > self.heartbeat_timeout_s]

    def _dead(self, now: float) -> int:
        missing = sorted(self.waiting)
        silent = self._silent(now)
        parts = []
        for name in missing:
            quiet = now - self.last_heard.get(name, 0.0)
            if name in silent:
                parts.append(f"{name} (no acknowledgement or heartbeat for {min(quiet, 1e6):.1f} s:"
                             " it died or hangs)")
            else:
                parts.append(f"{name} (alive, waiting for its inputs)")
        if self.plant_wanted and "plant" not in missing:
            parts.append("PlantState of this step not received")
        waited = now - self._resent_first if getattr(self, "_resent_first", None) else 0.0
        self.reason = (f"step {self.k} (t = {self.k * self.h:.6g} s) not acknowledged "
                       + (f"within {self.ack_timeout_s:g} s " if not silent else
                          f"after {waited:.1f} s ") + "by " + "; ".join(parts))
        return self._finish(self._RS.STATE_FAILED, self.reason)

    def spin(self) -> int:
        spinner = Spinner(self)
        spinner.set_hot([self._ack_sub])
        try:
            if not self._wait_for_participants(spinner.spin_once):
                return self._finish(self._RS.STATE_FAILED, self.reason)
            return self._run(spinner.spin_once)
        except (KeyboardInterrupt, Terminated) as err:
            sig = "SIGTERM" if isinstance(err, Terminated) else "SIGINT"
            self.interrupted_code = 143 if sig == "SIGTERM" else 130
            self.state = self._RS.STATE_FAILED
            try:
                self._finish(self._RS.STATE_FAILED,
                             f"sim_clock interrupted ({sig}) at step {max(self.k, 0)}")
            except Exception:   # noqa: BLE001
                pass
            return self.interrupted_code
        finally:
            spinner.destroy()


def main(argv=None) -> None:
    sys.exit(main_entry(SimClock, argv, name="sim_clock", own_signals=True))


if __name__ == "__main__":
    main()
