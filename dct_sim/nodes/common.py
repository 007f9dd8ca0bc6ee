"""What every dct_sim node shares: start-up and clean shutdown, a lean single-threaded spin
loop (:class:`Spinner`), heartbeats (:class:`Heartbeat`) and the participant shell of the
data-driven lockstep (:class:`LockstepNode`). The rules of a step are in
``dct_sim.nodes.protocol``; the bytes on the wire in ``dct_sim.nodes.wire``.

A participant (``LockstepNode``):

* announces itself while idle: LockstepAck JOIN (``participant`` = role, ``lockstep`` = true)
  every ``protocol.HEARTBEAT_PERIOD_S``, from the heartbeat thread; inside a run the same thread
  sends HEARTBEAT with the last step completed, also while the node computes;
* starts run r on LockstepTick START (r, roster, exchange step, end condition); inputs of run r's
  step 0 that arrive before the START are kept;
* takes its inputs raw (``take_message(..., raw=True)``) and reads the fixed fields in place;
  an input is rejected -- counted (``rejected``, in every heartbeat) and warned about, throttled --
  when its values are bad (non-finite, dof_count), its stamp is not t_k, or it is of another run or
  a step too far ahead; a re-sent copy (of the current step or of one already done) is ignored
  silently;
* computes step k (``compute``) as soon as every input of k is held, publishes its outputs
  (pre-serialized bytes) and keeps the last ``protocol.OUTPUT_HISTORY`` steps of them: a RESEND
  (from step s) re-publishes those of steps >= s; after the step ``PlantState.final`` marks as
  the last one it sends ACK for it and the run is over;
* numerical failure (``compute`` raising :class:`NumericalFailure`, or an ArithmeticError or
  ValueError from the physics): nothing of the step is published; a FAILED RunStatus with the
  diagnostic goes out and the run ends. A ``RunStatus`` DONE or FAILED of the run, or a STOP
  tick, ends it too.

The spin loop waits on one rcl wait set with the node's subscriptions, services and the
SIGINT/SIGTERM guard condition and calls the callbacks itself: no executor, no callback groups,
no logging per step. Parameter services keep working (``ros2 param get``).
"""
from __future__ import annotations

import math
import os
import signal
import struct
import sys
import threading
import time
import weakref
from typing import Callable

from dct_sim.nodes import announce, rematch

HOT_TIMEOUT_S = 0.02      # a hot wait that long with nothing: wait on everything once
CONTROL_SWEEP_S = 0.005   # while hot, ticks, statuses and /clock are taken at least this often
IDLE_WAIT_S = 0.2
MASTER_LOST_AFTER_S = 10.0  # inside a run, no status or tick from its sim_clock that long: the
                            # run is abandoned (killed master); longer than `dct-sim run`'s 5 s
MATCH_TIMEOUT_S = 3.0     # at the start of a run, for the readers of our outputs to match
EARLY_POLL_S = 0.02       # while idle, how often a participant looks whether its JOIN has news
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

_SPINNERS: "weakref.WeakSet[Spinner]" = weakref.WeakSet()
_STOP = threading.Event()


def stop_spinning() -> None:
    """Every Spinner of this process ends its loop at once (ExternalShutdownException, as at a
    shutdown): how a container ends its nodes without shutting the context down under their
    waits (a wait on a shut-down context crashes in rcl)."""
    _STOP.set()
    for spinner in list(_SPINNERS):
        spinner.wake()


def stopping() -> bool:
    """Has stop_spinning() been called (for loops of their own, like the recorder's)?"""
    return _STOP.is_set()


class Spinner:
    """Single-threaded spin over one node's subscriptions and services (no executor).

    Two wait sets: the *full* one (every subscription, every service) and a *hot* one (only
    the subscriptions given to :meth:`set_hot`). A wake-up from the full set takes every
    message waiting on every subscription. A wake-up from the hot set takes only the
    *step* subscriptions (the hot ones and the ``also`` of :meth:`set_hot`: a node's other
    inputs of a step), so a "cold" input costs no wake-up of its own on this 2-core machine,
    where each thread wake-up costs tens of microseconds of CPU; the other subscriptions
    (ticks, statuses, /clock) and the context are looked at on a full wake-up and at least every
    :data:`CONTROL_SWEEP_S` while hot (each empty take costs a few microseconds)."""

    def __init__(self, node, group: list | None = None):
        """``group``: nodes of one context whose entities this spinner waits on together
        (default: ``node`` alone)."""
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.signals import SignalHandlerGuardCondition
        self._rclpy = _rclpy
        self.node = node
        self.group = list(group) if group else [node]
        self.context = node.context
        self._gc = SignalHandlerGuardCondition(node.context)
        self._gc_handle = self._gc.handle
        self._hot_subs: list = []
        self._also: list = []
        self._swept = 0.0
        self.refresh()
        _SPINNERS.add(self)

    def wake(self) -> None:
        """End the current wait now (stop_spinning)."""
        try:
            self._gc.trigger()
        except Exception:   # noqa: BLE001 - already destroyed
            pass

    @staticmethod
    def _entry(s) -> tuple:
        return (s.handle, s.msg_type, s.callback, bool(getattr(s, "raw", False)))

    def refresh(self) -> None:
        """Re-read the node's entities (call after creating or destroying one)."""
        subs = [sub for n in self.group for sub in n.subscriptions]
        srvs = [srv for n in self.group for srv in n.services]
        self._subs = [self._entry(s) for s in subs]
        self._sub_handles = [s.handle for s in subs]
        self._srvs = srvs
        self._srv_handles = [s.handle for s in srvs]
        self._ws = self._rclpy.WaitSet(len(subs), 1, 0, 0, len(srvs), 0, self.context.handle)
        self.set_hot(self._hot_subs, self._also)

    def replace(self, old, new) -> None:
        """A subscription made anew (``rematch``): wait on ``new`` where ``old`` was."""
        self._hot_subs = [new if s is old else s for s in self._hot_subs]
        self._also = [new if s is old else s for s in self._also]
        self.refresh()

    def set_hot(self, subscriptions, also=()) -> None:
        """Subscriptions (rclpy objects) the hot wait set waits on; ``also``: further ones
        taken on a hot wake-up (the step's cold inputs)."""
        self._hot_subs, self._also = list(subscriptions), list(also)
        self._hot_handles = [s.handle for s in self._hot_subs]
        step_subs = self._hot_subs + [s for s in self._also if s not in self._hot_subs]
        self._step_subs = [self._entry(s) for s in step_subs]
        self._ws_hot = self._rclpy.WaitSet(len(self._hot_handles), 1, 0, 0, 0, 0,
                                           self.context.handle)

    def spin_once(self, timeout_s: float, hot: bool = False) -> bool:
        """Wait up to ``timeout_s`` (full or hot set), then run the callbacks of everything
        waiting (hot: on the step subscriptions, and on all of them every CONTROL_SWEEP_S).
        True if any message was taken."""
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
        ws.add_guard_condition(self._gc_handle)
        if _STOP.is_set():
            from rclpy.executors import ExternalShutdownException
            raise ExternalShutdownException()
        ws.wait(int(timeout_s * 1e9) if timeout_s >= 0 else -1)
        if _STOP.is_set():
            from rclpy.executors import ExternalShutdownException
            raise ExternalShutdownException()
        now = time.monotonic()
        sweep = not hot or now - self._swept >= CONTROL_SWEEP_S
        if sweep:
            self._swept = now
        took = False
        for h, msg_type, callback, raw in (self._subs if sweep else self._step_subs):
            while True:
                got = h.take_message(msg_type, raw)
                if got is None:
                    break
                took = True
                if raw:
                    callback(got[0], got[1])
                else:
                    callback(got[0])
        if not hot and self._srvs and ws.get_ready_entities("service"):
            self._serve()
        if sweep and not self.context.ok():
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


def report_crashes() -> None:
    """A crash in native code (rclpy, the DDS library) prints where each Python thread was
    before the process dies, instead of a bare "exit -11"."""
    import faulthandler
    faulthandler.enable(file=sys.stderr, all_threads=True)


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
    from dct_sim.rosenv import apply_dds_defaults
    apply_dds_defaults(os.environ)
    report_crashes()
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
        try:
            rclpy.init(args=sys.argv if argv is None else argv,
                       signal_handler_options=SignalHandlerOptions.NO if own_signals
                       else SignalHandlerOptions.ALL)
        except Exception as err:  # noqa: BLE001 - rcl could not parse the command line
            print(f"{label}: error: bad ROS arguments ({str(err).splitlines()[0]}); see "
                  "--ros-args -p name:=value", file=sys.stderr, flush=True)
            return 2
        # own_signals: a SIGINT/SIGTERM while the node is being built waits until it is built
        # (raised inside rclpy's constructors it left half-made objects whose __del__ printed a
        # traceback); then it ends the node as it would a moment later
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM}) \
            if own_signals else None
        try:
            node = factory()
        finally:
            if held is not None:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)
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
        # the node's work is done and said; the DDS library's teardown has hung in native code
        # (a forked sim_clock, once in a clean-clone CI run, for over 10 s): bounded
        watchdog = threading.Timer(TEARDOWN_LIMIT_S, _teardown_hung, (label, code))
        watchdog.daemon = True
        watchdog.start()
        arm_exit_alarm()
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        try:
            rclpy.try_shutdown()
        except Exception:      # noqa: BLE001
            pass
        watchdog.cancel()
    return int(code)


TEARDOWN_LIMIT_S = 3.0      # destroying the node and shutting rclpy down takes ~0.1 s
TEARDOWN_HARD_S = 6         # then the kernel ends the process (SIGALRM), whatever holds it


def arm_exit_alarm() -> None:
    """The node's work is done and said: whatever follows (destroying wait sets, the node, the
    DDS participant) ends within TEARDOWN_HARD_S, by SIGALRM with its default action -- the
    kernel's, which needs neither the GIL nor the main thread: a clean-clone CI run saw a
    sim_clock hang in native code after its last word with the GIL held, where the watchdog
    thread (TEARDOWN_LIMIT_S) could not run. `dct-sim run` takes such an end after a run that
    is done as done, with a warning (``run.TEARDOWN_SIGNAL``)."""
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    signal.alarm(TEARDOWN_HARD_S)


def _teardown_hung(label: str, code) -> None:
    print(f"{label}: shutting down its DDS participant took over {TEARDOWN_LIMIT_S:g} s "
          "(native code); exiting without waiting for it", file=sys.stderr, flush=True)
    os._exit(int(code) if isinstance(code, int) else 1)


def clock_cdr(stamp_ns: int) -> bytes:
    """A rosgraph_msgs/Clock message as CDR bytes (for ``publish_raw``)."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return b"\x00\x01\x00\x00" + _CLOCK_STRUCT.pack(sec, nsec)


_CLOCK_STRUCT = struct.Struct("<iI")


def ros_tcu_parameters(node) -> tuple[str, float]:
    """``tcu_node`` (the ROS-style TCU whose commands gate the run, docs/TCU_CONTRACT.md; ""
    none) and ``tcu_period_s`` (its control period, a multiple of the exchange step)."""
    from dct_sim.nodes.protocol import node_path
    from dct_sim.ros_params import node_parameter
    name = node_parameter(
        node, "tcu_node", "", "a ROS node name such as /tcu (empty: none)",
        lambda v: v == "" or node_path(v) is not None,
        "a TCU written the ordinary ROS 2 way (use_sim_time, a timer, no JOIN): the node whose "
        "commands, stamped at every tcu_period_s of sim time, the run waits for")
    period = node_parameter(node, "tcu_period_s", 0.01, "a positive number of seconds",
                            lambda v: v > 0, "the ROS-style TCU's control period (its timer)")
    return (node_path(name) if name else ""), period


def use_sim_time(node) -> None:
    """``use_sim_time`` true unless the user set it."""
    from rclpy.parameter import Parameter
    if "use_sim_time" not in getattr(node, "_parameter_overrides", {}):
        node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])


# --------------------------------------------------------------------------- heartbeats

class Heartbeat:
    """A daemon thread that calls ``beat()`` every ``period_s``, whatever the main thread does
    (a long physics step, a wait): the master tells a busy participant from a dead or stopped one
    by these, and a hung one by its progress (``protocol.culprit``). While ``pending()`` (optional,
    cheap) is true, ``due()`` is asked every :data:`EARLY_POLL_S` and True beats at once (a JOIN
    whose news changed); otherwise the thread sleeps whole periods (inside a run it wakes, and
    takes the GIL, only to beat)."""

    def __init__(self, beat: Callable[[], None], period_s: float,
                 due: Callable[[], bool] | None = None, pending: Callable[[], bool] | None = None):
        import threading
        self._beat, self._period, self._due, self._pending = beat, period_s, due, pending
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="heartbeat", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _loop(self) -> None:
        last = time.monotonic()
        try:
            while True:
                eager = self._pending is not None and self._pending()
                left = self._period - (time.monotonic() - last)
                if self._stop.wait(min(left, EARLY_POLL_S) if eager else max(left, 0.0)):
                    return
                if time.monotonic() - last >= self._period - 1e-3 or (eager and self._due()):
                    last = time.monotonic()
                    self._beat()
        except Exception:   # noqa: BLE001 - context shut down under us: the node is ending
            return

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)


# --------------------------------------------------------------------------- participants

def _node_base():
    from rclpy.node import Node
    return Node


class LockstepNode(_node_base()):  # type: ignore[misc]
    """A lockstep participant. Subclasses set ``role``, call ``add_input`` for every input topic
    and implement ``reset``, ``compute`` and optionally ``begin_run`` and ``ready``."""

    role = ""

    def __init__(self, node_name: str, sections: tuple[str, ...] = (), extra_params=()):
        super().__init__(node_name)
        import threading
        from dct_interfaces.msg import LockstepAck, LockstepTick, RunStatus
        from dct_sim import topics
        from dct_sim.nodes import protocol, validation
        from dct_sim.ros_params import declare_config, node_parameter
        self._topics = topics
        self.P = protocol
        self.physics = node_parameter(self, "physics", True, "true or false",
                                      description="false: skip the physics (benchmarks only)")
        self.config = declare_config(self, sections, extra=("physics", *extra_params)) \
            if sections else None
        use_sim_time(self)
        self._ack_msg = LockstepAck()
        self._ack_msg.participant = self.role
        self._ack_msg.lockstep = True
        self._ack_lock = threading.Lock()
        self._ack_pub = self.create_publisher(LockstepAck, topics.LOCKSTEP_ACK,
                                              topics.qos_for(topics.LOCKSTEP_ACK))
        import secrets
        self.token = secrets.token_hex(8)       # names this process in the roster
        self._tick_cls, self._status_cls = LockstepTick, RunStatus
        self._tick_sub = self.create_subscription(
            LockstepTick, topics.LOCKSTEP_TICK,
            lambda data, info=None: self._on_control(data, info, self._on_tick),
            topics.qos_for(topics.LOCKSTEP_TICK), raw=True)
        self.create_subscription(
            RunStatus, topics.RUN_STATUS,
            lambda data, info=None: self._on_control(data, info, self._on_status),
            topics.qos_for(topics.RUN_STATUS), raw=True)
        # a participant whose physics fails publishes a FAILED RunStatus of its own (the
        # diagnostic) instead of its outputs; sim_clock takes it over (docs/RELIABILITY.md)
        self._status_pub = self.create_publisher(RunStatus, topics.RUN_STATUS,
                                                 topics.qos_for(topics.RUN_STATUS))
        self._reject_log = validation.RejectLog(self.get_logger().warning)
        self._isfinite = math.isfinite
        self.failure: str | None = None       # the last numerical failure (diagnostic)
        self.flow = protocol.StepInputs(())
        self._decoders: dict[str, tuple] = {}   # topic -> (codec, float positions)
        self._input_topics: list[str] = []
        self._cold: set[str] = set()
        self._prestart: dict[int, list] = {}    # run -> [(topic, step, payload, prefix)]
        self._producers: dict[str, bytes] = {}  # input topic -> GUID prefix of its roster producer
        self._free_producers: dict[str, bytes] = {}   # the same for a free-running TCU (run_id 0)
        self._master = b""                      # GUID prefix of the run's sim_clock
        self._master_heard = 0.0                # when it last published (a status, a tick)
        self._master_lost: int | None = None    # run whose master went silent (heartbeat thread)
        self._allowed: set[bytes] = set()       # the master and the roster's processes
        self.foreign = 0                        # messages of outsiders dropped in this run
        self.foreign_last = ""
        self._foreign_log = None
        self._outputs: list = []                # [publish, kept (step, bytes), publisher, topic]
        self.spec = None                        # protocol.RunSpec of the current run
        self.run_id: int | None = None
        self.running = False
        self.h = 0.0
        self.k = 0                              # step being computed (the flow's current one)
        self.t_k = 0.0
        self.completed = -1                     # last step whose outputs went out
        self.rejected = 0
        self._ended_runs: list[int] = []
        self._not_ours_runs: set[int] = set()   # STARTs naming another process for our role
        self._spinner: Spinner | None = None
        self._run_wall0: float | None = None    # wall clock (monotonic) the run started at
        self._joined_unmatched = -1             # JOIN.step last sent (outputs not yet matched)
        self._renewal = rematch.ReaderRenewal(self, self.get_logger().warning)
        self._heartbeat = Heartbeat(self._beat, protocol.HEARTBEAT_PERIOD_S, self._join_due,
                                    self._join_pending)

    # -- inputs --------------------------------------------------------------------------
    def add_input(self, topic: str, msg_type, hot: bool = True):
        """Subscribe an input topic (raw bytes, fixed fields read in place by ``wire``).
        ``hot`` false: the input does not wake the node by itself -- it is taken when another
        input (the one that usually comes last in a step) does."""
        from dct_sim.nodes.wire import codec
        c = codec(msg_type)
        floats = tuple(i + 3 for i, (_, code, _) in enumerate(c.fixed) if code == "d")
        self._decoders[topic] = (c, floats)
        self._input_topics.append(topic)
        sub = self.create_subscription(
            msg_type, topic, lambda data, info=None, _t=topic: self._on_raw(_t, data, info),
            self._topics.qos_for(topic), raw=True)
        sub.hot = hot
        if not hot:
            self._cold.add(topic)
        return sub

    def reject(self, topic: str, why: str) -> None:
        """Count a rejected input message and warn (throttled, ``validation.RejectLog``)."""
        self.rejected += 1
        self._reject_log.note(topic, why)

    def value_problem(self, topic: str, fields: tuple) -> str | None:
        """Why the fixed fields of an input are unacceptable, or None (default: a float that is
        not finite; nodes add their own rules)."""
        c, floats = self._decoders[topic]
        isfinite = self._isfinite
        for i in floats:
            if not isfinite(fields[i]):
                return f"non-finite {c.fixed_names[i - 3]} ({fields[i]})"
        return None

    def foreign_message(self, topic: str, prefix: bytes, who: str | None = None) -> None:
        """A message of this run from a process outside the roster (``who``: the node, when
        the caller knows it): dropped, counted, named (throttled warning)."""
        from dct_sim.nodes import validation
        self.foreign += 1
        who = who or self.describe_publisher(topic, prefix)
        self.foreign_last = f"{who} ({topic})"
        if self._foreign_log is None:
            self._foreign_log = validation.RejectLog(self.get_logger().warning)
        self._foreign_log.note(topic, f"from {who}, not a participant of run {self.run_id} "
                               "(dropped: not in the roster)")

    def describe_publisher(self, topic: str, prefix: bytes) -> str:
        """The node behind a GUID prefix (from the ROS graph, looked up once it names the node:
        until then, at most once a second), else the prefix."""
        cache = self.__dict__.setdefault("_publisher_names", {})
        name, resolved, at = cache.get(prefix, (None, False, 0.0))
        now = time.monotonic()
        if not resolved and now - at >= 1.0:
            found = self.P.publisher_name(self, topic, prefix)
            name = found or name or f"publisher {prefix.hex() or 'unknown'}"
            if len(cache) < 64 or prefix in cache:
                cache[prefix] = (name, found is not None, now)
        return name or f"publisher {prefix.hex() or 'unknown'}"


    def _on_control(self, data, info, handler) -> None:
        from rclpy.serialization import deserialize_message
        cls = self._tick_cls if handler == self._on_tick else self._status_cls
        try:
            msg = deserialize_message(data, cls)
        except Exception:   # noqa: BLE001 - not a message of that type
            self.reject(cls.__name__, "malformed message")
            return
        handler(msg, self.P.guid_prefix(info))

    def _decoded(self, topic: str, data) -> tuple | None:
        """The fixed fields of an input, or None when it is malformed or its values are bad
        (then rejected: counted and warned about)."""
        try:
            fields = self._decoders[topic][0].decode_fixed(data)
        except ValueError as err:
            self.reject(topic, f"malformed message ({err})")
            return None
        why = self.value_problem(topic, fields)
        if why is not None:
            self.reject(topic, why)
            return None
        return fields

    def _free_from(self, topic: str, prefix: bytes) -> bool:
        """A run_id-0 message may be taken: its run named no free-running producer of
        ``topic``, or this is it (else: foreign, counted and named; issue 18 item 2)."""
        named = self._free_producers.get(topic)
        if named is None or prefix == named:
            return True
        self.foreign_message(topic, prefix)
        return False

    def free_input(self, topic: str, fields: tuple) -> bool:
        """A valid message outside the lockstep (``run_id`` 0): True if the node takes it (the
        actuator: a free-running TCU's command); default: no (it is rejected as no run's)."""
        return False

    def _on_raw(self, topic: str, data, info=None) -> None:
        fields = self._decoded(topic, data)
        if fields is None:
            return
        _, run_id, step = fields[0], fields[1], fields[2]
        prefix = self.P.guid_prefix(info)
        if run_id == 0 and (not self._free_from(topic, prefix) or self.free_input(topic, fields)):
            return
        if self.running and run_id == self.run_id:
            if prefix != self._producers.get(topic, prefix if not self._producers else None):
                self.foreign_message(topic, prefix)
                return
            if topic not in self.flow.topics:
                self.reject(topic, f"not an input of run {run_id} (its publisher is not in the roster)")
                return
            why = self._stamp_problem(fields[0], step)
            if why is None:
                why = self.flow.offer(topic, step, (fields, data), _same_fields)
            if why is not None:
                self.reject(topic, why)
                return
            if step == self.k:
                self._maybe_compute()
            return
        if step == 0 and run_id not in self._ended_runs and run_id != self.run_id:
            if fields[0] != 0:
                self.reject(topic, f"step 0 stamped {fields[0] * 1e-9:.9g} s (expected 0)")
                return
            held = self._prestart.setdefault(run_id, [])
            if len(self._prestart) > 4:
                del self._prestart[next(iter(self._prestart))]
            if len(held) < 16:
                held.append((topic, step, (fields, data), prefix))
            return
        if run_id == self.run_id:
            if step <= self.completed + 1 and prefix == self._producers.get(topic):
                return                         # the last step's outputs, after our part ended
            self.reject(topic, f"run_id {run_id}: that run has ended")
        else:
            self.reject(topic, f"run_id {run_id} step {step} is not the current run "
                        f"({self.run_id if self.running else 'none'})")

    def _stamp_problem(self, stamp_ns: int, step: int) -> str | None:
        want = int(round(step * self.h * 1e9))
        if abs(stamp_ns - want) > self.h * 0.5e9:
            when = "in the past" if stamp_ns < want else "in the future"
            return f"stamp {stamp_ns * 1e-9:.9g} s {when} of step {step} (t = {want * 1e-9:.9g} s)"
        return None

    # -- runs ----------------------------------------------------------------------------
    def _on_tick(self, msg, prefix: bytes = b"") -> None:
        P = self.P
        cmd = getattr(msg, "command", P.START)
        if cmd == P.START:
            if msg.run_id == self.run_id or msg.run_id in self._ended_runs:
                return                         # START repeated for a run we have (had)
            ids = P.parse_roster(msg.roster, msg.roster_ids)
            if ids.get(self.role, (b"", ""))[1] != self.token:
                free = P.parse_roster(msg.free_roster, msg.free_roster_ids)
                if free.get(self.role, (b"", ""))[1] == self.token:
                    self.free_run_started(msg.run_id, ids)   # we run free in it
                    return
                self._not_ours(msg.run_id, ids)  # a run that another process plays our role in
                return
            if not (msg.exchange_step_s > 0.0):
                self.reject(self._topics.LOCKSTEP_TICK, f"START with exchange step {msg.exchange_step_s}")
                return
            if self.running:
                if prefix != self._master:     # a second master while a run goes on
                    self.foreign_message(self._topics.LOCKSTEP_TICK, prefix)
                    return
                self._end_run(f"superseded by run {msg.run_id}")
            self._master, self._master_heard = prefix, time.monotonic()
            self._allowed = {prefix} | {p for p, _ in ids.values()}
            self._producers = {t: ids[r][0] for t, r in P.PRODUCER.items() if r in ids}
            free = P.parse_roster(msg.free_roster, msg.free_roster_ids)
            self._free_producers = {t: free[r][0] for t, r in P.PRODUCER.items() if r in free}
            self._start_run(P.RunSpec(msg.run_id, msg.exchange_step_s, msg.end_time_s,
                                      msg.end_after_lockup_s, tuple(msg.roster), msg.realtime,
                                      {r: p for r, (p, _) in ids.items()}))
            return
        if msg.run_id == self.run_id and prefix != self._master:
            self.foreign_message(self._topics.LOCKSTEP_TICK, prefix)
            return
        if prefix == self._master:
            self._master_heard = time.monotonic()
        if cmd == P.RESEND and msg.run_id == self.run_id:
            self._resend(msg.step)
        elif cmd == P.STOP and msg.run_id == self.run_id and self.running:
            self._end_run("stopped by sim_clock (STOP)")

    def free_run_started(self, run_id: int, ids: dict) -> None:
        """A START that names us free-running (``free_roster``), with the roster's processes
        ``ids`` ({role: (GUID prefix, token)}): default, nothing to do."""

    def _not_ours(self, run_id: int, ids: dict) -> None:
        """A START whose roster names another process for our role (or none): said once per
        run, so that a participant that never starts can be told from one that never heard."""
        if run_id in self._not_ours_runs or len(self._not_ours_runs) > 16:
            return
        self._not_ours_runs.add(run_id)
        if self.role in ids:
            self.get_logger().warning(
                f"START of run {run_id} names another {self.role} (token {ids[self.role][1]}, "
                f"ours {self.token}): not joining it")

    def _start_run(self, spec) -> None:
        self.spec, self.run_id, self.running = spec, spec.run_id, True
        self._run_wall0 = announce.run_started(self, spec.run_id, spec.exchange_step_s, spec.roster)
        self.h, self.k, self.t_k, self.completed, self.rejected = spec.exchange_step_s, 0, 0.0, -1, 0
        self.foreign, self.foreign_last = 0, ""
        for out in self._outputs:
            out[1].clear()
        self._await_readers(spec)
        self.flow.reset(spec.run_id, self.inputs_for(spec))
        self.reset()
        early = self._prestart.pop(spec.run_id, [])
        self._prestart.clear()
        self.begin_run()
        for topic, step, payload, prefix in early:
            if prefix != self._producers.get(topic):
                self.foreign_message(topic, prefix)
            elif topic in self.flow.topics:
                why = self.flow.offer(topic, step, payload, _same_fields)
                if why is not None:
                    self.reject(topic, why)
        self._maybe_compute()

    def _await_readers(self, spec, timeout_s: float = MATCH_TIMEOUT_S) -> None:
        """Until every output has matched the roster's readers of it (``protocol.consumers``),
        or ``timeout_s`` (then RESEND covers a late reader)."""
        deadline = time.monotonic() + timeout_s
        for _, _, pub, topic in self._outputs:
            want = self.P.consumers(topic, spec.roster)
            while pub.get_subscription_count() < want:
                if time.monotonic() > deadline:
                    self.get_logger().warning(
                        f"{topic}: {pub.get_subscription_count()} of {want} readers matched "
                        f"after {timeout_s:g} s; starting anyway")
                    return
                time.sleep(0.005)

    def inputs_for(self, spec) -> tuple[str, ...]:
        """Inputs this participant waits for in the run (default: the protocol's rule)."""
        return self.P.inputs_of(self.role, "tcu" in spec.roster)

    def _maybe_compute(self) -> None:
        flow = self.flow
        while self.running and flow.complete() and self.ready():
            k = self.k
            self.t_k = k * self.h
            try:
                final = self.compute(k, flow.have)
            except NumericalFailure as err:
                self._numerical_failure(str(err))
                return
            except (ArithmeticError, ValueError) as err:   # numpy's LinAlgError is a ValueError
                self._numerical_failure(
                    f"{type(err).__name__} in the {self.role} physics ({err}) at t = {self.t_k:.6g} s"
                    f" in phase {self.phase_name()}; inputs: {self.describe_inputs(flow.have)}")
                return
            if final:
                self._ack(self.completed)
                self._end_run("done (final step computed)")
                return
            flow.advance()
            self.k = flow.k

    def ready(self) -> bool:
        """Extra condition before ``compute`` (default: none)."""
        return True

    # -- outputs ---------------------------------------------------------------------------
    def add_output(self, msg_type, topic: str):
        """A raw publisher; returns ``send(bytes, step=None)`` (step: the message's, default the
        current ``k``), which publishes and keeps the bytes for a RESEND."""
        from collections import deque
        pub = self.create_publisher(msg_type, rematch.fault_hidden(topic) or topic,
                                    self._topics.qos_for(topic))
        kept = deque(maxlen=self.P.OUTPUT_HISTORY)       # (step, bytes), oldest first
        slot = [pub.handle.publish_raw, kept, pub, topic]
        self._outputs.append(slot)
        publish, keep = slot[0], kept.append

        def send(data: bytes, step: int | None = None) -> None:
            keep((self.k if step is None else step, data))
            publish(data)
        return send

    def _resend(self, from_step: int) -> None:
        """RESEND: publish again every kept output of a step >= ``from_step`` (the oldest step
        a roster member may lack, ``protocol.resend_from``), in order."""
        for publish, kept, *_ in self._outputs:
            for step, data in list(kept):
                if step >= from_step:
                    publish(data)

    # -- numerical failure -------------------------------------------------------------------
    def check_outputs(self, what: str, outputs, t_s: float, phase: int, inputs) -> None:
        """Raise :class:`NumericalFailure` if a float of the physics ``outputs`` is not
        finite: nothing of this step is published then."""
        from dct_sim.nodes.validation import nonfinite_fields, numerical_failure_text
        bad = nonfinite_fields(outputs)
        if bad:
            raise NumericalFailure(numerical_failure_text(what, bad, t_s, phase, inputs))

    def describe_inputs(self, inputs: dict) -> str:
        parts = []
        for topic, (fields, _) in inputs.items():
            c = self._decoders[topic][0]
            parts.append(f"{topic}: " + ", ".join(
                f"{n} = {v:.6g}" if isinstance(v, float) else f"{n} = {v}"
                for n, v in zip(c.fixed_names, fields[3:])))
        return "; ".join(parts)

    def phase(self) -> int:
        """Synchroniser phase of the current step (from PlantState, or the plant's own)."""
        held = self.flow.have.get(self._topics.PLANT_STATE)
        if held is not None:
            return held[0][self._decoders[self._topics.PLANT_STATE][0].index("phase")]
        return 0

    def phase_name(self) -> str:
        from dct_sim.nodes.validation import PHASES
        p = self.phase()
        return PHASES[p] if 0 <= p < len(PHASES) else str(p)

    def _numerical_failure(self, diagnostic: str) -> None:
        """Stop this run here: no output; a FAILED RunStatus with the diagnostic, which
        sim_clock takes over (and every participant ends the run on)."""
        from dct_interfaces.msg import RunStatus
        reason = f"numerical failure in {self.role} at step {self.k}: {diagnostic}"
        self.failure = reason
        self.get_logger().error(reason)
        m = RunStatus()
        m.run_id, m.step, m.sim_time_s = self.run_id, max(self.k, 0), self.t_k
        set_stamp(m.header, self.t_k)
        m.state, m.reason = RunStatus.STATE_FAILED, reason
        m.participants = list(self.spec.roster) if self.spec else []
        m.phase = self.phase()
        m.rejected_messages = self.rejected
        self._status_pub.publish(m)
        self._end_run(f"FAILED (numerical failure in {self.role})", error=True)

    # -- acknowledgements and heartbeats ------------------------------------------------------
    def _send_ack(self, kind: int, run_id: int, step: int, note: str = "") -> None:
        m = self._ack_msg
        with self._ack_lock:
            m.run_id, m.step, m.kind = run_id, max(step, 0), kind
            m.rejected_messages = self.rejected
            m.phase = self.phase() if self.running else 0
            m.note = note
            m.foreign_messages, m.foreign_publisher = self.foreign, self.foreign_last
            self.fill_ack(m)
            set_stamp(m.header, max(step, 0) * self.h)
            self._ack_pub.publish(m)

    def fill_ack(self, msg) -> None:
        """Add node-specific figures to a heartbeat/ACK (the plant: lateness)."""

    def _ack(self, step: int, note: str = "") -> None:
        self._send_ack(self.P.ACK, self.run_id, step, note or self.end_note())

    def end_note(self) -> str:
        return ""

    def _beat(self) -> None:
        if self.running:               # HEARTBEAT.step: steps completed = the next one to do
            self._send_ack(self.P.HEARTBEAT, self.run_id, self.completed + 1,
                           self.heartbeat_note())
            if time.monotonic() - self._master_heard > MASTER_LOST_AFTER_S:
                self._master_lost = self.run_id          # the main loop abandons the run
        else:                          # JOIN.step: outputs not yet matched to a full roster
            self._joined_unmatched = unmatched = self._unmatched()
            self._send_ack(self.P.JOIN, 0, unmatched, self.P.join_note(
                self.token, rematch.undiscovered(self, self._readers())))

    def _join_pending(self) -> bool:
        """Idle, and outputs were still unmatched at the last JOIN (the master starts a run
        only when every output is matched)."""
        return not self.running and self._joined_unmatched > 0

    def _join_due(self) -> bool:
        """A JOIN at once: the count of unmatched outputs changed (the master need not wait
        up to a heartbeat period for the news)."""
        return self._join_pending() and self._unmatched() != self._joined_unmatched

    def _unmatched(self) -> int:
        """Outputs not yet matched to every reader of a full roster, plus readers (the tick,
        each input) that have not matched a writer yet: discovery can lag seconds on one side
        under load, and a START or an input sent to a reader that has not matched its writer
        is lost. The master starts a run when every participant reports 0 (or, unmatched, 10 s later
        with every role present, 2 s with a partial roster)."""
        full = self.P.ROLES
        outputs = sum(1 for _, _, pub, topic in self._outputs
                      if pub.get_subscription_count() < self.P.consumers(topic, full))
        return outputs + sum(1 for sub in self._readers() if not rematch.matched(sub))

    def _readers(self) -> list:
        """The readers a run needs matched: the tick and every input."""
        return [self._tick_sub] + [s for s in self.subscriptions if hasattr(s, "hot")]

    def renew_lagging_readers(self) -> None:
        """Make anew each reader that matched no writer although the graph names one
        (:mod:`rematch`); from the spinning thread, outside the hot path."""
        due = self._renewal.due(self._readers)      # the list only when a check is due
        for old in due:
            new = self._renewal.renew(old)
            if old is self._tick_sub:
                self._tick_sub = new
            self.reader_renewed(old, new)
            if self._spinner is not None:
                self._spinner.replace(old, new)

    def reader_renewed(self, old, new) -> None:
        """A node that keeps a reader of its own in an attribute replaces it here."""

    def heartbeat_note(self) -> str:
        """A heartbeat's note: the readers that matched no writer (a stall message quotes it)."""
        return rematch.unmatched_note(self, self._readers())

    def _abandon_if_master_lost(self) -> None:
        lost, self._master_lost = self._master_lost, None
        if lost is not None and self.running and lost == self.run_id:
            self.get_logger().warning(
                f"run {lost}: no word from its sim_clock for "
                f"{time.monotonic() - self._master_heard:.0f} s (killed or hung?); run abandoned, "
                "waiting for a new one")
            self._end_run("abandoned (no word from its sim_clock)")

    def _end_run(self, outcome: str = "ended", error: bool = False) -> None:
        if self.running:
            announce.run_ended(self, self.run_id, self.completed + 1, self._run_wall0, outcome,
                               error=error)
        if self.run_id is not None and self.run_id not in self._ended_runs:
            self._ended_runs.append(self.run_id)
            del self._ended_runs[:-16]
        self.running = False
        self.flow.reset(None)
        for log in (self._reject_log, self._foreign_log):
            if log is not None:
                log.flush()
        self.reset()

    def _on_status(self, msg, prefix: bytes = b"") -> None:
        RS = self._status_cls
        if prefix == self._master:
            self._master_heard = time.monotonic()
        if msg.run_id == self.run_id and self.running and msg.state in (
                RS.STATE_DONE, RS.STATE_FAILED):
            if prefix not in self._allowed:
                self.foreign_message(self._topics.RUN_STATUS, prefix)
                return
            self._end_run("ended by sim_clock's " + ("DONE" if msg.state == RS.STATE_DONE
                                                     else "FAILED") + " status")

    def leave(self) -> None:
        try:
            self._send_ack(self.P.LEAVE, self.run_id or 0, 0)
        except Exception:   # noqa: BLE001 - context already gone
            pass

    # -- hooks -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the initial state (start and end of every run)."""

    def begin_run(self) -> None:
        """Called when a run starts, before any input is looked at (the plant publishes
        PlantState(0) here)."""

    def compute(self, k: int, inputs: dict) -> bool:
        """Compute step k from ``inputs`` (topic -> (fixed fields, bytes)), publish the outputs,
        set ``self.completed``; return True if this was the run's last step."""
        raise NotImplementedError

    # -- loop --------------------------------------------------------------------------------
    def step_subscriptions(self) -> list:
        """Subscriptions a hot wake-up takes besides the hot ones: every input (default)."""
        return [s for s in self.subscriptions if hasattr(s, "hot")]

    def _hot_ok(self) -> bool:
        """May the next wait be on the hot inputs only? Inside a run, while a hot input of the
        current step is missing: it usually comes last, and the wake-up it causes takes the cold
        ones too. Only cold inputs (or the node's own ``ready``) missing: wait on everything."""
        if not self.running:
            return False
        flow = self.flow
        have, cold = flow.have, self._cold
        for t in flow.topics:
            if t not in have and t not in cold:
                return True          # a hot input is still to come (the cold ones come first)
        return False

    def spin(self) -> int:
        spinner = Spinner(self)
        hot = [s for s in self.subscriptions if getattr(s, "hot", False)]
        spinner.set_hot(hot, self.step_subscriptions())
        spin_once = spinner.spin_once
        self._begin_spin(spinner)
        try:
            while True:
                if self._master_lost is not None:
                    self._abandon_if_master_lost()
                if self._hot_ok() and spin_once(HOT_TIMEOUT_S, True):
                    continue
                self.renew_lagging_readers()
                spin_once(IDLE_WAIT_S)
        finally:
            self._end_spin()
            spinner.destroy()

    def _begin_spin(self, spinner) -> None:
        self._spinner = spinner
        self._beat()
        self._heartbeat.start()
        announce.ready(self, self.role)

    def _end_spin(self) -> None:
        self._heartbeat.stop()
        self.leave()


def spin_together(nodes: list) -> None:
    """Several LockstepNodes of one process (a container) on one thread and one wait set:
    a message one of them publishes is taken by the next on the same thread, with no thread
    switch. Full waits only (the hot set of :class:`Spinner` is per node). Ends, like
    ``LockstepNode.spin``, by an exception (stop_spinning, shutdown)."""
    spinner = Spinner(nodes[0], nodes)
    for node in nodes:
        node._begin_spin(spinner)
    try:
        while True:
            for node in nodes:
                if node._master_lost is not None:
                    node._abandon_if_master_lost()
                node.renew_lagging_readers()
            spinner.spin_once(IDLE_WAIT_S)
    finally:
        for node in nodes:
            node._end_spin()
        spinner.destroy()


def _same_fields(a, b) -> bool:
    """Two inputs (fields, bytes) of one step are the same message: equal bytes (fields with a
    NaN, as a command's supply pressure may be, never compare equal)."""
    return a[1] == b[1]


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
