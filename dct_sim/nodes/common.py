"""What every dct_sim node shares: start-up and clean shutdown, a lean single-threaded spin
loop, and the lockstep participant protocol (docs/ARCHITECTURE.md, docs/NODES.md).

Lockstep, from a participant's side (``LockstepNode``):

* while idle (no tick for ``JOIN_PERIOD_S``), announce yourself: ``LockstepAck`` kind JOIN with
  ``participant`` = role and ``lockstep`` = true, every ``JOIN_PERIOD_S``; the same message is
  the heartbeat of a participant that is waiting inside a run;
* on ``LockstepTick`` (run r, step k): a new ``run_id`` starts a new run from the initial state
  (only at k = 0; a run first seen at a later step is ignored); then ``begin_step`` (the plant
  publishes its state at t_k here), then wait until every input of step k (messages stamped
  run r, step k) is there, ``compute`` (publish the outputs of step k) and acknowledge with
  kind ACK. Inputs that arrive before their tick are kept (at most ``PENDING_LIMIT`` per topic);
  inputs with bad values or a stamp that is not t_k (``dct_sim.nodes.validation``), of another
  run or step, or a second, different one for a step are rejected: counted (``rejected``,
  sent in every ACK) and warned about (throttled); a re-sent copy is ignored silently.
* numerical failure: ``compute`` raising :class:`NumericalFailure` (non-finite outputs, via
  ``check_outputs``) or an ArithmeticError/ValueError from the physics: nothing of the step
  is published, no ACK; a FAILED RunStatus with the diagnostic goes out and the run ends.
* a tick with ``final`` set: compute and acknowledge it as usual, then reset and go back to
  idle. A final tick that repeats the step just acknowledged (the master learnt only after
  step k that it was the last one) is acknowledged again without recomputing.
* a ``RunStatus`` DONE or FAILED for the current run ends it too (reset, idle).

The spin loop (``Spinner``) waits on one rcl wait set with the node's subscriptions, services
and the SIGINT/SIGTERM guard condition and calls the callbacks itself: no executor, no
callback groups, no per-step allocation in Python beyond the messages rclpy creates, no
logging per step. Parameter services keep working (``ros2 param get``).
"""
from __future__ import annotations

import os
import signal
import sys
import time
from typing import Callable

JOIN_PERIOD_S = 0.2
HOT_TIMEOUT_S = 0.02      # a hot wait that long with nothing: wait on everything once
PENDING_LIMIT = 8
DISCOVERY_RANGE_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"

ROLES = ("engine", "actuator", "plant", "tcu", "recorder")


class Terminated(Exception):
    """SIGTERM arrived (raised from the Python-level handler)."""


class NumericalFailure(Exception):
    """A participant's physics produced non-finite values (or its solver failed) in a step;
    ``str()`` is the diagnostic: what, simulated time, phase, the step's inputs."""


def _on_sigterm(signum, frame):
    raise Terminated()


def set_stamp(header, t_s: float) -> None:
    ns = int(round(t_s * 1e9))
    header.stamp.sec, header.stamp.nanosec = divmod(ns, 1_000_000_000)


# --------------------------------------------------------------------------- spinning

class Spinner:
    """Single-threaded spin over one node's subscriptions and services (no executor).

    Two wait sets: the *full* one (every subscription, every service) and a *hot* one (only
    the subscriptions given to :meth:`set_hot`). A wake-up from either takes every message
    waiting on *every* subscription, so a "cold" subscription (e.g. /clock, or the tick for a
    participant whose step is started by a data input anyway) costs no wake-up of its own on
    this 2-core machine, where each thread wake-up costs tens of microseconds of CPU."""

    def __init__(self, node):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.signals import SignalHandlerGuardCondition
        self._rclpy = _rclpy
        self.node = node
        self.context = node.context
        self._gc = SignalHandlerGuardCondition(node.context)
        self._hot_subs: list = []
        self.refresh()

    def refresh(self) -> None:
        """Re-read the node's entities (call after creating or destroying one)."""
        subs = list(self.node.subscriptions)
        srvs = list(self.node.services)
        self._subs = [(s.handle, s.msg_type, s.callback) for s in subs]
        self._sub_handles = [s.handle for s in subs]
        self._srvs = srvs
        self._srv_handles = [s.handle for s in srvs]
        self._ws = self._rclpy.WaitSet(len(subs), 1, 0, 0, len(srvs), 0, self.context.handle)
        self.set_hot(self._hot_subs)

    def set_hot(self, subscriptions) -> None:
        """Subscriptions (rclpy objects) the hot wait set waits on."""
        self._hot_subs = list(subscriptions)
        self._hot_handles = [s.handle for s in self._hot_subs]
        self._ws_hot = self._rclpy.WaitSet(len(self._hot_handles), 1, 0, 0, 0, 0,
                                           self.context.handle)

    def spin_once(self, timeout_s: float, hot: bool = False) -> bool:
        """Wait up to ``timeout_s`` (full or hot set), then run the callbacks of everything
        waiting. True if any message was taken."""
        if hot:
            ws = self._ws_hot
            ws.clear_entities()
            for h in self._hot_handles:
                ws.add_subscription(h)
        else:
            ws = self._ws
            ws.clear_entities()
            for h in self._sub_handles:
                ws.add_subscription(h)
            for h in self._srv_handles:
                ws.add_service(h)
        ws.add_guard_condition(self._gc.handle)
        ws.wait(int(timeout_s * 1e9) if timeout_s >= 0 else -1)
        took = False
        for h, msg_type, callback in self._subs:
            while True:
                got = h.take_message(msg_type, False)
                if got is None:
                    break
                took = True
                callback(got[0])
        if not hot and self._srvs and ws.get_ready_entities("service"):
            self._serve()
        if not self.context.ok():
            from rclpy.executors import ExternalShutdownException
            raise ExternalShutdownException()
        return took

    def _serve(self) -> None:
        for srv in self._srvs:
            while True:
                request, header = srv.handle.service_take_request(srv.srv_type.Request)
                if header is None:
                    break
                response = srv.callback(request, srv.srv_type.Response())
                srv.send_response(response, header)

    def destroy(self) -> None:
        try:
            self._gc.destroy()
        except Exception:   # noqa: BLE001 - already gone at shutdown
            pass


# --------------------------------------------------------------------------- start-up

def _sigint(signum, frame):
    raise KeyboardInterrupt()


def main_entry(factory: Callable, argv: list[str] | None = None, name: str = "",
               own_signals: bool = False) -> int:
    """``main()`` of a node: environment, signals, rclpy init, construct, spin, clean exit.

    ``factory()`` returns an object with ``spin()`` (which returns an exit code or None),
    ``destroy_node()`` and ``get_name()``. Configuration errors end with one line and exit 2;
    SIGINT/SIGTERM end with exit 0 (or the node's own code) within a few hundred ms, no
    traceback.

    ``own_signals``: SIGINT/SIGTERM are handled in Python only (KeyboardInterrupt /
    :class:`Terminated` raised in the main thread when a wait returns), not by rclpy, so that the
    node can still publish before it goes (sim_clock: its waits are short)."""
    os.environ.setdefault(DISCOVERY_RANGE_VAR, "LOCALHOST")
    if not os.environ.get(DISCOVERY_RANGE_VAR):
        os.environ[DISCOVERY_RANGE_VAR] = "LOCALHOST"
    # before rclpy.init: rclpy's own handler chains to this one, so SIGTERM also interrupts
    # pure Python work (e.g. a long physics step) at once.
    signal.signal(signal.SIGTERM, _on_sigterm)
    if own_signals:
        signal.signal(signal.SIGINT, _sigint)
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.executors import ExternalShutdownException
    from dct_sim.schema import ConfigError
    label = name or "dct_sim node"
    node = None
    code = 0
    try:
        rclpy.init(args=sys.argv if argv is None else argv,
                   signal_handler_options=SignalHandlerOptions.NO if own_signals
                   else SignalHandlerOptions.ALL)
        node = factory()
        label = node.get_name()
        code = node.spin() or 0
    except ConfigError as err:
        print(f"{label}: error: {err}", file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException, Terminated):
        code = getattr(node, "interrupted_code", 0) if node is not None else 0
    except Exception as err:  # noqa: BLE001
        from rclpy.utilities import ok
        try:
            still_ok = ok()
        except Exception:      # noqa: BLE001
            still_ok = False
        if still_ok:
            raise
        # the context was shut down by a signal while we were in the middle of something
        code = 0 if not isinstance(err, ConfigError) else 2
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        try:
            rclpy.try_shutdown()
        except Exception:      # noqa: BLE001
            pass
    return int(code)


def use_sim_time(node) -> None:
    """``use_sim_time`` true unless the user set it."""
    from rclpy.parameter import Parameter
    if "use_sim_time" not in getattr(node, "_parameter_overrides", {}):
        node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])


class _TickClock:
    """Looks like rosgraph_msgs/Clock to rclpy's TimeSource."""
    __slots__ = ("clock",)

    def __init__(self, stamp):
        self.clock = stamp


def clock_from_ticks(node) -> bool:
    """With ``use_sim_time``, drive the node's ROS clock from the lockstep ticks (stamp t_k,
    the same value sim_clock publishes on /clock together with the tick) instead of a /clock
    subscription of its own: one DDS delivery less per step and participant. True if done."""
    ts = getattr(node, "_time_source", None)
    sub = getattr(ts, "_clock_sub", None)
    if ts is None or sub is None or not hasattr(ts, "clock_callback"):
        return False
    node.destroy_subscription(sub)
    ts._clock_sub = None
    return True


# --------------------------------------------------------------------------- participants

def _node_base():
    from rclpy.node import Node
    return Node


class LockstepNode(_node_base()):  # type: ignore[misc]
    """A lockstep participant. Subclasses set ``role``, call ``add_input`` for every input
    topic and implement ``reset``, ``compute`` and optionally ``begin_step``."""

    role = ""

    def __init__(self, node_name: str, sections: tuple[str, ...] = (), extra_params=()):
        super().__init__(node_name)
        from dct_interfaces.msg import LockstepAck, LockstepTick, RunStatus
        from dct_sim import topics
        from dct_sim.ros_params import declare_config, node_parameter
        self._topics = topics
        self.physics = node_parameter(self, "physics", True, "true or false",
                                      description="false: skip the physics (benchmarks only)")
        self.config = declare_config(self, sections, extra=("physics", *extra_params)) \
            if sections else None
        use_sim_time(self)
        self._clock_from_tick = clock_from_ticks(self)
        self._ack_msg = LockstepAck()
        self._ack_msg.participant = self.role
        self._ack_msg.lockstep = True
        # LockstepAck.rejected_messages (if the message has it): this participant's count,
        # summed by sim_clock into RunStatus.rejected_messages
        self._ack_counts = hasattr(self._ack_msg, "rejected_messages")
        self._ack_pub = self.create_publisher(LockstepAck, topics.LOCKSTEP_ACK,
                                              topics.qos_for(topics.LOCKSTEP_ACK))
        self._ack_publish = self._ack_pub.handle.publish
        self._tick_sub = self.create_subscription(LockstepTick, topics.LOCKSTEP_TICK,
                                                  self._on_tick,
                                                  topics.qos_for(topics.LOCKSTEP_TICK))
        self._hot = [self.create_subscription(RunStatus, topics.RUN_STATUS, self._on_status,
                                              topics.qos_for(topics.RUN_STATUS))]
        # a participant whose physics fails publishes a FAILED RunStatus of its own (the
        # diagnostic) instead of its outputs; sim_clock takes it over (docs/RELIABILITY.md)
        self._status_pub = self.create_publisher(RunStatus, topics.RUN_STATUS,
                                                 topics.qos_for(topics.RUN_STATUS))
        from dct_sim.nodes import validation
        self._value_problem = validation.value_problem
        self._stamp_problem = validation.stamp_problem
        self._reject_log = validation.RejectLog(self.get_logger().warning)
        self._prev_have: dict[str, object] = {}
        self.failure: str | None = None       # the last numerical failure (diagnostic)
        #: True: a tick starts this participant's step (the plant), so the tick is always
        #: waited on; False: a data input does, and ticks are taken when that input wakes us
        self.tick_starts_step = False
        self._required: list[str] = []
        self._cold_inputs: list[str] = []
        self._outputs: list = []
        self._pending: dict[str, dict] = {}
        self.have: dict[str, object] = {}
        self.run_id: int | None = None       # current (or last) run
        self.running = False
        self.k = -1
        self.h = 0.0
        self.t_k = 0.0
        self.final = False
        self.done = True
        self.rejected = 0
        self.run_participants: dict[int, tuple[str, ...]] = {}
        self._ended_runs: list[int] = []
        self._last_tick = 0.0
        self._last_join = 0.0
        self._spinner: Spinner | None = None

    # -- inputs --------------------------------------------------------------------------
    def add_input(self, topic: str, msg_type, required: bool = True, callback=None,
                  hot: bool = True):
        """Subscribe an input topic whose messages carry ``run_id`` and ``step``.

        ``hot`` false: the input does not wake the node by itself -- it is taken when another
        input (the one that usually comes last in a step) does; only if that one is there and
        this one is not does the node wait on everything."""
        self._pending[topic] = {}
        if required:
            self._required.append(topic)
        if not hot:
            self._cold_inputs.append(topic)
        handler = callback or (lambda msg, _t=topic: self._on_input(_t, msg))
        sub = self.create_subscription(msg_type, topic, handler, self._topics.qos_for(topic))
        if hot:
            self._hot.append(sub)
        return sub

    def set_required(self, topics_: list[str]) -> None:
        self._required = list(topics_)

    def reject(self, topic: str, why: str) -> None:
        """Count a rejected input message and warn (throttled, ``validation.RejectLog``)."""
        self.rejected += 1
        self._reject_log.note(topic, why)

    def _on_input(self, topic: str, msg) -> None:
        # values first (NaN/inf, array lengths: dct_sim/nodes/validation.py), then run, step
        # and stamp; a re-sent copy of a message already held is ignored, not counted
        why = self._value_problem(topic, msg)
        if why is not None:
            self.reject(topic, why)
            return
        run_id, step = msg.run_id, msg.step
        if run_id == self.run_id and self.running:
            if step == self.k:
                why = self._stamp_problem(msg, step, self.h)
                if why is not None:
                    self.reject(topic, why)
                    return
                held = self.have.get(topic)
                if held is not None:
                    if held != msg:
                        self.reject(topic, f"a second, different message for step {step}")
                    return
                if self.done:
                    self.reject(topic, f"step {step} arrived after the step was computed")
                    return
                if not self.accept(topic, msg):
                    self.reject(topic, "refused by the node")
                    return
                self.have[topic] = msg
                self._maybe_compute()
                return
            if step == self.k + 1:
                self._keep_early(topic, msg, self.h)
                return
            if step + 1 == self.k and self._prev_have.get(topic) == msg:
                return                         # a re-send of the previous step (re-tick)
            self.reject(topic, f"step {step} {'in the past' if step < self.k else 'in the future'}"
                        f" (current step {self.k} of run {self.run_id})")
            return
        if run_id != self.run_id and run_id not in self._ended_runs and step == 0:
            self._keep_early(topic, msg, self.h)   # a new run's first step, before its tick
            return
        if run_id == self.run_id:
            self.reject(topic, f"run_id {run_id}: that run has ended")
        else:
            self.reject(topic, f"run_id {run_id} step {step} is not the current run "
                        f"({self.run_id if self.running else 'none'})")

    def _keep_early(self, topic: str, msg, h: float) -> None:
        """Keep an input of the next step (or of a new run's step 0) until its tick."""
        why = self._stamp_problem(msg, msg.step, h)
        if why is not None:
            self.reject(topic, why)
            return
        if not self.accept(topic, msg):
            self.reject(topic, "refused by the node")
            return
        pend = self._pending[topic]
        key = (msg.run_id, msg.step)
        held = pend.get(key)
        if held is not None:
            if held != msg:
                self.reject(topic, f"a second, different message for step {msg.step}")
            return
        pend[key] = msg
        if len(pend) > PENDING_LIMIT:
            del pend[next(iter(pend))]
            self.reject(topic, f"more than {PENDING_LIMIT} early messages waiting")

    def accept(self, topic: str, msg) -> bool:
        """Input validation hook (values): False rejects the message. Default: accept."""
        return True

    # -- lockstep ------------------------------------------------------------------------
    def _on_tick(self, msg) -> None:
        self._last_tick = time.monotonic()
        if self._clock_from_tick:
            self._time_source.clock_callback(_TickClock(msg.header.stamp))
        r, k = msg.run_id, msg.step
        if r != self.run_id:
            if r in self._ended_runs or k != 0:
                return                         # an old run, or one we did not see start
            if self.running:
                self._end_run()
            self.run_id, self.running, self.k, self.done = r, True, -1, True
            self.rejected = 0                  # counted per run
            self.h = msg.macro_step_s
            self.reset()
        elif not self.running:
            return                             # ticks of a run we have finished
        if k == self.k:
            # a repeated tick: the master's late "that was the last step" (final), or a
            # re-send because the step stalled (a reader matched after our first publish)
            self._republish(k)
            if self.done:
                self._ack(k)
                if msg.final:
                    self._end_run()
            return
        if k != self.k + 1:
            self.rejected += 1
            return
        self.k, self.final, self.done = k, msg.final, False
        self.t_k = k * self.h
        self._prev_have, self.have = self.have, {}
        self.begin_step(k)
        key = (r, k)
        for topic, pend in self._pending.items():
            if pend:
                m = pend.pop(key, None)
                for stale in [x for x in pend if x[0] != r or x[1] <= k]:
                    del pend[stale]
                    self.reject(topic, f"run_id {stale[0]} step {stale[1]} was never ticked")
                if m is not None:
                    self.have[topic] = m
        self._maybe_compute()

    def _maybe_compute(self) -> None:
        if self.done:
            return
        have = self.have
        for topic in self._required:
            if topic not in have:
                return
        if not self.ready():
            return
        try:
            self.compute(self.k, have)
        except NumericalFailure as err:
            self._numerical_failure(str(err))
            return
        except (ArithmeticError, ValueError) as err:    # numpy's LinAlgError is a ValueError
            self._numerical_failure(
                f"{type(err).__name__} in the {self.role} physics ({err}) at t = {self.t_k:.6g} s"
                f" in phase {self._phase_name(have)}; inputs: {self.describe_inputs(have)}")
            return
        self.done = True
        self._ack(self.k)
        if self.final:
            self._end_run()

    def ready(self) -> bool:
        """Extra condition before ``compute`` (default: none)."""
        return True

    # -- numerical failure -------------------------------------------------------------------
    def check_outputs(self, what: str, outputs, t_s: float, phase: int, inputs) -> None:
        """Raise :class:`NumericalFailure` if a float of the physics ``outputs`` is not
        finite: nothing of this step is published then."""
        from dct_sim.nodes.validation import nonfinite_fields, numerical_failure_text
        bad = nonfinite_fields(outputs)
        if bad:
            raise NumericalFailure(numerical_failure_text(what, bad, t_s, phase, inputs))

    def describe_inputs(self, inputs: dict) -> str:
        from dct_sim.nodes.validation import FINITE_FIELDS, describe_record
        return "; ".join(
            f"{topic}: " + describe_record((n, getattr(m, n)) for n in FINITE_FIELDS.get(topic, ()))
            for topic, m in inputs.items())

    def _phase_name(self, inputs: dict) -> str:
        from dct_sim.nodes.validation import PHASES
        ps = inputs.get(self._topics.PLANT_STATE)
        phase = ps.phase if ps is not None else getattr(getattr(self, "out", None), "phase", 0)
        return PHASES[phase] if 0 <= phase < len(PHASES) else str(phase)

    def _numerical_failure(self, diagnostic: str) -> None:
        """Stop this run here: no output, no ACK; a FAILED RunStatus with the diagnostic, which
        sim_clock takes over (and every participant ends the run on)."""
        from dct_interfaces.msg import RunStatus
        from dct_sim.nodes.validation import PHASES
        reason = f"numerical failure in {self.role} at step {self.k}: {diagnostic}"
        self.failure = reason
        self.get_logger().error(reason)
        m = RunStatus()
        m.run_id, m.step, m.sim_time_s = self.run_id, max(self.k, 0), self.t_k
        set_stamp(m.header, self.t_k)
        m.state, m.reason = RunStatus.STATE_FAILED, reason
        m.participants = list(self.run_participants.get(self.run_id, ()))
        name = self._phase_name(self.have)
        m.phase = PHASES.index(name) if name in PHASES else 0
        m.rejected_messages = self.rejected
        self._status_pub.publish(m)
        self._end_run()

    def add_output(self, publish, msg) -> None:
        """Register an output (publish function, its preallocated message) for re-sending."""
        self._outputs.append((publish, msg))

    def _republish(self, k: int) -> None:
        for publish, msg in self._outputs:
            if msg.run_id == self.run_id and msg.step == k:
                publish(msg)

    def _ack(self, k: int) -> None:
        m = self._ack_msg
        m.run_id, m.step, m.kind = self.run_id, k, 1
        if self._ack_counts:
            m.rejected_messages = self.rejected
        set_stamp(m.header, self.t_k)
        self._ack_publish(m)

    def _end_run(self) -> None:
        if self.run_id is not None and self.run_id not in self._ended_runs:
            self._ended_runs.append(self.run_id)
            del self._ended_runs[:-16]
        self.running, self.done = False, True
        self.have, self._prev_have = {}, {}
        for pend in self._pending.values():
            for stale in [x for x in pend if x[0] == self.run_id]:
                del pend[stale]
        self.reset()

    def _on_status(self, msg) -> None:
        from dct_interfaces.msg import RunStatus
        if msg.state in (RunStatus.STATE_RUNNING, RunStatus.STATE_DONE, RunStatus.STATE_FAILED):
            self.run_participants[msg.run_id] = tuple(msg.participants)
            if len(self.run_participants) > 16:
                del self.run_participants[next(iter(self.run_participants))]
        if msg.run_id == self.run_id and self.running and msg.state in (
                RunStatus.STATE_DONE, RunStatus.STATE_FAILED) and not (self.final and self.done):
            self._end_run()
        elif msg.run_id == self.run_id and self.running:
            self._maybe_compute()

    def _join(self, now: float) -> None:
        m = self._ack_msg
        m.run_id = self.run_id if (self.run_id is not None and self.running) else 0
        m.step = max(self.k, 0) if self.running else 0
        m.kind = 0
        self._last_join = now
        self._ack_publish(m)

    def leave(self) -> None:
        m = self._ack_msg
        m.run_id, m.kind = self.run_id or 0, 2
        try:
            self._ack_publish(m)
        except Exception:   # noqa: BLE001 - context already gone
            pass

    # -- hooks -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the initial state (start and end of every run)."""

    def begin_step(self, k: int) -> None:
        """Called on tick k before the inputs are looked at."""

    def compute(self, k: int, inputs: dict) -> None:
        raise NotImplementedError

    # -- loop --------------------------------------------------------------------------------
    def _hot_ok(self) -> bool:
        """May the next wait be on the hot set only? Only inside a run, while the next event is
        a data input (not a tick we are waiting for)."""
        if not self.running:
            return False
        for pend in self._pending.values():
            if pend:
                return False                   # inputs of the next step wait for their tick
        if not self.done:
            have = self.have
            for topic in self._cold_inputs:
                if topic not in have:
                    # a cold input is late: wait on everything if the hot ones are all here
                    return not self.hot_inputs_complete()
        return True

    def hot_inputs_complete(self) -> bool:
        """Are all inputs that wake the node there (so a missing cold one must be waited for)?"""
        return all(t in self.have for t in self._required if t not in self._cold_inputs)

    def spin(self) -> int:
        self._spinner = spinner = Spinner(self)
        hot = list(self._hot) + ([self._tick_sub] if self.tick_starts_step else [])
        spinner.set_hot(hot)
        spin_once = spinner.spin_once
        monotonic = time.monotonic
        self._join(monotonic())
        try:
            while True:
                if self._hot_ok():
                    if spin_once(HOT_TIMEOUT_S, True):
                        continue
                spin_once(JOIN_PERIOD_S)
                now = monotonic()
                if now - self._last_tick >= JOIN_PERIOD_S and now - self._last_join >= JOIN_PERIOD_S:
                    self._join(now)
        finally:
            self.leave()
            spinner.destroy()


def run_main(cls, argv=None) -> None:
    sys.exit(main_entry(cls, argv, name=getattr(cls, "role", "")))


def shutdown_node(node, old_handlers: dict) -> None:
    """End of a node's main(): destroy the node, shut rclpy down, restore the signal handlers."""
    import rclpy
    if node is not None:
        node.destroy_node()
    if rclpy.ok():
        rclpy.shutdown()
    for sig, handler in old_handlers.items():
        signal.signal(sig, handler)
