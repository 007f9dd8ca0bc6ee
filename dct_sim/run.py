"""`dct-sim run`: the distributed co-simulation, every node its own OS process, recorded.

Starts engine, actuator, plant, tcu, recorder and sim_clock, each in its own process group:
forks of this process that run the ``main()`` of their ``ros2 run`` executables after their
shared imports were done once here (``--node-start fork``, the default, ``dct_sim.node_fork``),
or those executables themselves (``--node-start exec``, ``dct_sim.rosenv.node_executable``;
``--compose``: one process), with localhost discovery
and a private ``ROS_DOMAIN_ID`` unless ROS_DOMAIN_ID is set; shows progress from
/dct/run/status; when sim_clock ends, waits for the recorder to close the bag, stops the other
nodes, prints the engagement summary (``dct_sim.reference.format_summary``) and writes it with
``--summary-json`` in the format of ``dct-sim reference``'s summary.json
(``dct_sim.bags.summary.bag_summary``, the code path of ``dct-sim summary BAG``).

Exit codes: 0 done (and lockup reached), 1 a node failed or no lockup, 2 bad arguments,
configuration or output path (refused before any node starts), 3 numerical failure (a node's
physics went non-finite: the run stops with the diagnostic, as ``dct-sim reference``), 130 /
143 interrupted by SIGINT / SIGTERM (every child is stopped: SIGINT to its process group,
SIGKILL after a grace period; the recorder finalizes the bag on SIGINT). Faults:
docs/RELIABILITY.md.
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

_T_IMPORT = time.monotonic()

from dct_sim.errors import UserError  # noqa: E402

PARTICIPANTS = ("engine", "actuator", "plant", "tcu", "recorder")
STOP_GRACE_S = 2.0
COMPOSED_STOP_GRACE_S = 8.0     # --compose: the container stops sim_clock, then lets the recorder close
FIFO_NODES = ("engine", "actuator", "plant", "tcu", "sim_clock")
MASTER_SILENCE_S = 5.0          # sim_clock publishes its status every 0.5 s
MASTER_FIRST_STATUS_S = 60.0    # ... once it has started: under load (load average 20 on two
                                # cores) its imports alone took over 5 s; stopped: named at once
CRASH_SIGNALS = (signal.SIGSEGV, signal.SIGBUS, signal.SIGABRT, signal.SIGILL)
DEAD_GRACE_S = 3.0              # a child exited: sim_clock (watching its pid) ends the run
RUN_SETTLE_S = 0.05             # sim_clock's settle_s under `dct-sim run` (0.3 s by hand)
PHASES = ("neutral", "detent", "free_fly_ring", "blocking", "unblocking", "free_fly_hub",
          "indexing", "locked")


def add_arguments(parser) -> None:
    parser.add_argument("--engine", choices=("mean", "harmonic"), default=None,
                        help="engine model (default: the scenario's engine_model)")
    parser.add_argument("--config", default=None, metavar="FILE",
                        help="scenario file (default: config/scenario_paper.yaml)")
    parser.add_argument("--out", default=None, metavar="bags/NAME",
                        help="bag directory to create (default: bags/<timestamp>-<engine>); "
                             "must not exist (see --force)")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing bag at --out (only a bag directory: "
                             "metadata.yaml and .mcap files)")
    parser.add_argument("--summary-json", default=None, metavar="FILE",
                        help="write the engagement summary here (format of dct-sim reference)")
    parser.add_argument("--realtime", action="store_true",
                        help="HIL: pace the exchange steps at wall time; late periods and their "
                             "lateness (p50/p99/max) go into the summary")
    parser.add_argument("--sched-fifo", type=int, nargs="?", const=50, default=None,
                        metavar="PRIO",
                        help="run the nodes of the step (engine, actuator, plant, tcu, sim_clock) "
                             "under SCHED_FIFO at this priority and the recorder 10 below it "
                             "(default 50; needs root or CAP_SYS_NICE); with --realtime it keeps "
                             "the periods on time")
    from dct_sim.options import add_exchange_step_argument
    add_exchange_step_argument(parser, "exchange (coupling) step between the nodes in s "
                                       "(default: the scenario's)")
    parser.add_argument("--tcu", choices=("ours", "free", "external"), default="ours",
                        help="ours: our tcu node in the lockstep (default); free: our tcu "
                             "free-running at --tcu-rate on the wall clock; external: start no TCU "
                             "and wait for yours to join (lockstep or free-running, "
                             "docs/TCU_CONTRACT.md)")
    parser.add_argument("--tcu-style", choices=("dct", "ros"), default="dct",
                        help="with --tcu external: dct: your TCU joins our protocol (JOIN, "
                             "heartbeats; default); ros: an unmodified ROS 2 node "
                             "(use_sim_time, a timer on sim time, /dct/plant/state in, "
                             "/dct/tcu/command out): /clock advances by --tcu-period (or "
                             "--clock-period) and the run waits at every --tcu-period for its "
                             "command stamped with that time (docs/TCU_CONTRACT.md, \"the ordinary ROS 2 way\")")
    parser.add_argument("--tcu-period", type=float, default=None, metavar="S",
                        help="--tcu-style ros: the TCU's control period, a multiple of the "
                             "exchange step (default 0.01 s)")
    parser.add_argument("--tcu-node", default=None, metavar="/NAME",
                        help="--tcu-style ros: the ROS node whose commands are used (default "
                             "/tcu); any other node's are counted and ignored")
    parser.add_argument("--clock-period", type=float, default=None, metavar="S",
                        help="--tcu-style ros: /clock period, a multiple of the exchange step "
                             "that divides --tcu-period (default: --tcu-period; finer is "
                             "smoother sim time, but a TCU that falls behind may then read an "
                             "older state, docs/TCU_CONTRACT.md)")
    parser.add_argument("--clock-rate", type=float, default=None, metavar="HZ",
                        help="/clock at HZ of wall time during the run, published by the plant "
                             "after its state (sim time: its last step), so that a use_sim_time "
                             "node (a free-running TCU, a viewer) sees sim time advance "
                             "smoothly; default: sim_clock's, every 0.5 s. Not with "
                             "--tcu-style ros (its /clock follows --clock-period)")
    parser.add_argument("--tcu-queue-depth", type=int, default=None, metavar="N",
                        help="--tcu-style ros: depth of your TCU's /dct/plant/state "
                             "subscription (default 10, as create_subscription(..., 10)): the "
                             "state of each period goes out N times, so that a TCU that has "
                             "fallen behind still reads it (docs/TCU_CONTRACT.md)")
    parser.add_argument("--tcu-rate", type=float, default=1000.0, metavar="HZ",
                        help="command rate of the free-running TCU (default 1000)")
    parser.add_argument("--join-timeout", type=float, default=30.0, metavar="S",
                        help="how long to wait for every participant to join (default 30 s; "
                             "with --tcu external, for your TCU)")
    parser.add_argument("--node-start", choices=("exec", "fork"), default=None,
                        help="fork (default): import what the nodes share once, then fork each "
                             "node from this process, running the main() of its executable "
                             "(faster on 2 cores, docs/NODES.md); exec: start each installed "
                             "executable, as ros2 run does")
    parser.add_argument("--compose", action="store_true",
                        help="run every node as its own rclpy Node in ONE process (the "
                             "`container` executable, like a ROS 2 component container): "
                             "no process start-up per node, messages delivered inside the "
                             "process; the bag equals the separate-process run's")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument("--verbose", action="store_true",
                        help="print where the seconds of the command went (start-up, discovery, "
                             "run, bag close, summary)")


class _Interrupted(Exception):
    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


_spawn = {"busy": False, "pending": None}   # a signal while a child is being started waits


def _on_signal(signum, frame):
    if _spawn["busy"]:                  # raising inside Popen would lose the child: an orphan
        _spawn["pending"] = signum
        return
    raise _Interrupted(signum)


class NodeSet:
    """The child processes of one run, each in its own process group."""

    def __init__(self, env: dict, log_dir: Path, preexec=None):
        self.env, self.log_dir = env, log_dir
        self.entries: dict[str, str] = {}     # node -> module:function: forked (node_fork)
        self.preexec = preexec or {}          # node name -> function run in the child
        self.children: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        self.host: dict[str, str] = {}        # --compose: node -> the child that runs it

    def start_container(self, members: list[str], argv: list[str]) -> None:
        """--compose: one child, under sim_clock's name, runs every node of ``members``."""
        self.start("sim_clock", argv)
        for n in members:
            if n != "sim_clock":
                self.host[n] = "sim_clock"
                self.logs[n] = self.logs["sim_clock"]

    def proc(self, name: str):
        """The process that runs node ``name`` (its own, or its container)."""
        return self.children[self.host.get(name, name)]

    def start(self, name: str, argv: list[str]) -> None:
        log = self.log_dir / f"{name}.log"
        _spawn["busy"] = True           # until the child is in self.children (stop() sees it)
        try:
            from dct_sim import node_fork
            if name in self.entries and node_fork.fork_safe():
                self.children[name] = node_fork.ForkedChild(node_fork.fork_node(
                    name, self.entries[name], argv, self.env, log, self.preexec.get(name)))
            else:
                with open(log, "wb") as fh:
                    self.children[name] = subprocess.Popen(
                        argv, env=self.env, stdin=subprocess.DEVNULL, stdout=fh,
                        stderr=subprocess.STDOUT, start_new_session=True,
                        preexec_fn=self.preexec.get(name))
            self.logs[name] = log
        finally:
            _spawn["busy"] = False
        if _spawn["pending"] is not None:
            signum, _spawn["pending"] = _spawn["pending"], None
            raise _Interrupted(signum)

    def poll(self) -> dict[str, int]:
        codes = {n: p.returncode for n, p in self.children.items() if p.poll() is not None}
        codes.update({n: codes[h] for n, h in self.host.items() if h in codes})
        return codes

    def stop(self, names=None, grace_s: float = STOP_GRACE_S) -> None:
        """SIGINT to each group, SIGKILL to whatever is left after ``grace_s`` (a container:
        COMPOSED_STOP_GRACE_S at least, for its recorder to close the bag)."""
        names = list(self.children) if names is None else \
            list(dict.fromkeys(self.host.get(n, n) for n in names))
        if self.host:
            grace_s = max(grace_s, COMPOSED_STOP_GRACE_S)
        for n in names:
            # a stopped process takes no SIGINT until it is continued: it gets no grace period
            self._signal(n, signal.SIGKILL if _stopped(n, self) else signal.SIGINT)
        deadline = time.monotonic() + grace_s
        for n in names:
            p = self.children[n]
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for n in names:
            self._signal(n, signal.SIGKILL, even_if_done=True)
            try:
                self.children[n].wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                pass

    def signal(self, names, sig: int) -> None:
        """``sig`` to the groups of ``names`` that still run (no waiting); nodes in a container
        are left to it (it ends them when its run is over)."""
        for n in names:
            if n not in self.host:
                self._signal(n, sig)

    def _signal(self, name: str, sig: int, even_if_done: bool = False) -> None:
        p = self.children[name]
        if p.returncode is not None and not even_if_done:
            return
        try:
            os.killpg(p.pid, sig)       # the group of a child we started (pgid == pid)
        except (ProcessLookupError, PermissionError):
            pass

    def run_wall_s(self) -> float | None:
        """The run's wall time as sim_clock reports it (the plant's first to last state), from its
        last line."""
        try:
            text = self.logs["sim_clock"].read_text(errors="replace")
        except (KeyError, OSError):
            return None
        m = re.findall(r"\[\d+ steps in ([0-9.]+) s wall", text)
        return float(m[-1]) if m else None

    def final_progress(self, h: float, end: "RunEnd | None" = None) -> str | None:
        """The run's last progress line, from sim_clock's own last line (its last status may not
        reach us: it exits right after publishing it); with ``end``, its percent (100 % when
        done)."""
        try:
            text = self.logs["sim_clock"].read_text(errors="replace")
        except (KeyError, OSError):
            return None
        m = re.findall(r"run \d+ (done|FAILED): .*\[(\d+) steps in ([0-9.]+) s wall, (\d+) steps/s",
                       text)
        if not m:
            return None
        state, steps, wall, rate = m[-1]
        t_s = (int(steps) - 1) * h
        share = "" if end is None else f" ({end.percent(t_s, state == 'done'):5.1f} %)"
        return (f"  {state}: t = {t_s * 1e3:7.1f} ms{share}, {steps} steps in "
                f"{float(wall):.3f} s, {int(rate):7d} steps/s")

    def master_said(self, pattern: str) -> bool:
        """sim_clock's log has a line matching ``pattern`` (its own words: "ready as sim_clock",
        "run N started")."""
        try:
            text = self.logs["sim_clock"].read_text(errors="replace")
        except (KeyError, OSError):
            return False
        return re.search(pattern, text) is not None

    def final_reason(self) -> str:
        """sim_clock's own last word from its log ("sim_clock: run N FAILED: <reason> [...]"),
        for when its last status did not reach us (it exits right after publishing it)."""
        try:
            text = self.logs["sim_clock"].read_text(errors="replace")
        except (KeyError, OSError):
            return ""
        for line in reversed(text.splitlines()):
            m = re.match(r"sim_clock: run \d+ (?:FAILED|done): (.*?)(?: \[\d+ steps in .*)?$", line)
            if m:
                return m.group(1)
        return ""

    def tail(self, name: str, lines: int = 5) -> str:
        try:
            text = self.logs[name].read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join("    " + t for t in text[-lines:])


class StatusWatcher:
    """An rclpy node in this process that follows /dct/run/status -- the statuses of our own
    sim_clock only: the process ``master_pid`` (the pid its GUID prefix carries,
    ``protocol.from_process``). Anyone else's status is counted and named (``foreign``,
    :meth:`foreign_news`), never shown as progress, and never ends, pauses or fails the run."""

    def __init__(self, master_pid: int | None = None, end: "RunEnd | None" = None,
                 _keep: "StatusWatcher | None" = None):
        """``_keep`` (:meth:`renew`): a watcher whose counts and statuses carry over."""
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.serialization import deserialize_message
        from rclpy.signals import SignalHandlerOptions
        from dct_interfaces.msg import RunStatus
        from dct_sim import topics
        from dct_sim.nodes import protocol
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("dct_sim_run_watcher", context=self.context,
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.master_pid = master_pid
        self.end = end
        self.last = None
        self.last_at = 0.0                 # when ``last`` arrived
        self.final = None                  # the last DONE/FAILED status (it has the reason)
        self.rediscover: tuple[list[str], str] | None = None   # sim_clock asks: start again
        self.first_running: tuple[float, int] | None = None
        self.end_wall: float | None = None
        self.heard = time.monotonic()
        self.foreign = 0                   # statuses from other publishers, ignored
        self._outsiders: dict[bytes, tuple[float, str | None]] = {}   # prefix -> (seen, name)
        self.RS = RunStatus
        self._protocol, self._topic = protocol, topics.RUN_STATUS
        self._deserialize = deserialize_message
        self.node.create_subscription(RunStatus, topics.RUN_STATUS, self._on_raw,
                                      topics.qos_for(topics.RUN_STATUS), raw=True)
        if _keep is not None:
            for name in ("last", "last_at", "final", "first_running", "end_wall", "heard",
                         "foreign", "_outsiders", "rediscover", "renewals"):
                setattr(self, name, getattr(_keep, name))
        else:
            self.renewals = 0

    def _on_raw(self, data, info) -> None:
        prefix = self._protocol.guid_prefix(info)
        if self.master_pid is not None and not self._protocol.from_process(prefix,
                                                                            self.master_pid):
            self.foreign += 1
            self._outsiders.setdefault(prefix, (time.monotonic(), None))
            return
        try:
            msg = self._deserialize(data, self.RS)
        except Exception:   # noqa: BLE001 - cannot be our sim_clock's
            return
        self._on_status(msg)

    def _on_status(self, msg) -> None:
        self.last = msg
        now = time.monotonic()
        self.heard = self.last_at = now
        if self.end is not None:
            self.end.note(msg.sim_time_s, msg.phase)
        if msg.state == self.RS.STATE_RUNNING and self.first_running is None:
            self.first_running = (now, msg.step)
        if msg.state == self.RS.STATE_WAITING and msg.reason:
            self.rediscover = self._protocol.parse_rediscover(msg.reason) or self.rediscover
        if msg.state in (self.RS.STATE_DONE, self.RS.STATE_FAILED):
            self.final = msg
            if self.end_wall is None:
                self.end_wall = now

    def foreign_news(self, now: float, wait_s: float = 3.0) -> list[str]:
        """A warning per publisher of statuses that are not our sim_clock's, once: as soon as
        the graph names it, or after ``wait_s`` with its GUID prefix."""
        out = []
        for prefix, (seen, said) in list(self._outsiders.items()):
            if said is not None:
                continue
            name = self._protocol.publisher_name(self.node, self._topic, prefix)
            if name is None and now - seen < wait_s:
                continue
            name = name or f"publisher {prefix.hex() or 'unknown'}"
            self._outsiders[prefix] = (seen, name)
            out.append(f"dct-sim run: warning: ignored a run status from {name} "
                       f"({self._topic}): not this run's sim_clock (process {self.master_pid})")
        return out

    def foreign_summary(self) -> str | None:
        if not self.foreign:
            return None
        names = [self._protocol.publisher_name(self.node, self._topic, p) or n or
                 f"publisher {p.hex()}" for p, (_, n) in self._outsiders.items()]
        return (f"dct-sim run: ignored {self.foreign} run statuses from outside this run: "
                + ", ".join(names[:4]) + (", ..." if len(names) > 4 else ""))

    def spin(self, timeout_s: float) -> None:
        self.executor.spin_once(timeout_sec=timeout_s)

    def new_master(self, pid: int) -> None:
        """A sim_clock started again before any run: its statuses only, and nothing of the old
        one's (its FAILED on SIGINT would end the progress and the run's wall time)."""
        self.master_pid = pid
        self.heard = time.monotonic()            # the new master's silence counts from now
        self.last = self.final = self.end_wall = self.rediscover = None

    def deaf_for(self, now: float, master_alive: bool) -> float:
        """Seconds without a status from our sim_clock while its process lives and has said
        it started a run (it publishes one every 0.5 s): this watcher's reader may be the one
        that never learnt of the master's writer (one-sided discovery); 0 otherwise."""
        if not master_alive or self.final is not None:
            return 0.0
        return now - self.heard

    def renew(self) -> None:
        """A new DDS participant for this watcher (the same subscription): every other
        participant discovers it afresh."""
        self.close()
        self.__init__(self.master_pid, self.end, _keep=self)
        self.heard = time.monotonic()            # its silence counts from now
        self.renewals += 1

    def master_silent(self, now: float, limit_s: float = MASTER_SILENCE_S) -> float | None:
        """Seconds since sim_clock's last status, if more than ``limit_s`` (it publishes one
        every 0.5 s while waiting and running), else None."""
        quiet = now - self.heard
        if self.last is None:              # not one status yet: still starting up
            limit_s = max(limit_s, MASTER_FIRST_STATUS_S)
        return quiet if quiet > limit_s and self.final is None else None

    def close(self) -> None:
        import rclpy
        try:
            self.executor.shutdown(timeout_sec=0.5)
            self.node.destroy_node()
        finally:
            if self.context.ok():
                rclpy.shutdown(context=self.context)


def _container_argv(plan: dict, env: dict, log_dir: Path) -> list[str]:
    """--compose: the container executable, the nodes of ``plan`` and a parameters file with a
    section per node (``-p`` would reach every node of the process)."""
    import yaml
    from dct_sim.rosenv import node_executable
    sections = {}
    for name, params in plan.items():
        values = {}
        for p in params:
            key, _, value = p.partition(":=")
            values[key] = yaml.safe_load(value) if value else ""
        sections[name] = {"ros__parameters": values}
    path = log_dir / "container_params.yaml"
    path.write_text(yaml.safe_dump(sections, sort_keys=False))
    return [str(node_executable("container", env)), *plan, "--ros-args", "--params-file",
            str(path)]


def ros_tcu_options(args, h: float) -> tuple[str, float, int, float] | None:
    """``--tcu-style ros`` and its options, checked: (node, period, queue depth, clock period)
    or None (UserError)."""
    from dct_sim.nodes.protocol import gate_every, node_path
    if getattr(args, "tcu_style", "dct") != "ros":
        for opt, value in (("--tcu-period", args.tcu_period), ("--tcu-node", args.tcu_node),
                           ("--tcu-queue-depth", args.tcu_queue_depth),
                           ("--clock-period", args.clock_period)):
            if value is not None:
                raise UserError(f"{opt}: applies to --tcu-style ros only")
        return None
    if args.tcu != "external":
        raise UserError(f"--tcu-style ros: needs --tcu external (your ROS 2 node is the TCU; "
                        f"--tcu {args.tcu} starts ours)")
    period = 0.01 if args.tcu_period is None else args.tcu_period
    if not (math.isfinite(period) and period > 0) or gate_every(period, h) is None:
        raise UserError(f"--tcu-period {period:g}: expected a positive multiple of the "
                        f"exchange step ({h:g} s)")
    node = node_path(args.tcu_node or "/tcu")
    if node is None:
        raise UserError(f"--tcu-node {args.tcu_node!r}: expected a ROS node name such as /tcu "
                        "or /ns/my_tcu")
    depth = 10 if args.tcu_queue_depth is None else args.tcu_queue_depth
    if not 1 <= depth <= 100:
        raise UserError(f"--tcu-queue-depth {depth}: expected 1..100")
    clock = period if args.clock_period is None else args.clock_period
    c = gate_every(clock, h) if math.isfinite(clock) else None
    if c is None or gate_every(period, h) % c:
        raise UserError(f"--clock-period {clock:g}: expected a multiple of the exchange step "
                        f"({h:g} s) that divides --tcu-period ({period:g} s)")
    return node, float(period), depth, float(clock)


def _argv(name: str, env: dict, params: list[str]) -> list[str]:
    from dct_sim.rosenv import node_executable
    argv = [str(node_executable(name, env)), "--ros-args"]
    for p in params:
        argv += ["-p", p]
    return argv


LOCKED = PHASES.index("locked")
CLOCK_RATE_MAX_HZ = 10_000.0    # --clock-rate: the plant's /clock at most this often


class RunEnd:
    """Where the run ends, as far as the statuses tell (``cosim.RunClock``): at ``end_time_s``,
    or ``end_after_lockup_s`` after lockup, whichever comes first. The lockup is bounded from
    above by the first status in phase ``locked``, so the end taken here is never before the
    real one: a running percent never overshoots; only the run's last line says 100 %."""

    def __init__(self, end_time_s: float, end_after_lockup_s: float):
        self.end_time_s, self.after_lockup_s = end_time_s, end_after_lockup_s
        self.locked_by_s: float | None = None

    def note(self, sim_time_s: float, phase: int) -> None:
        if phase == LOCKED and self.locked_by_s is None and math.isfinite(sim_time_s):
            self.locked_by_s = sim_time_s

    def end_s(self) -> float:
        if self.locked_by_s is None:
            return self.end_time_s
        return min(self.end_time_s, self.locked_by_s + self.after_lockup_s)

    def percent(self, sim_time_s: float, done: bool = False) -> float:
        """100 for the done run; else below 100 (99.9 at most, as printed)."""
        if done:
            return 100.0
        return max(0.0, min(sim_time_s / max(self.end_s(), 1e-12) * 100.0, 99.9))


class ProgressPrinter:
    """Progress lines on ``stream``: on a terminal one line updated in place (carriage
    return); in a log a line per change, never the same line twice."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        try:
            self.tty = self.stream.isatty()
        except (AttributeError, ValueError):
            self.tty = False
        self.shown: str | None = None
        self.open = False                  # a terminal line not yet ended

    def show(self, line: str) -> None:
        if line == self.shown:
            return
        self.shown = line
        if self.tty:
            self.stream.write("\r" + line + "\x1b[K")
            self.open = True
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def finish(self, line: str | None = None) -> None:
        """The last line (if any), and the terminal line ended."""
        if line is not None:
            self.show(line)
        if self.open:
            self.stream.write("\n")
            self.stream.flush()
            self.open = False

    def say(self, text: str) -> None:
        """Another message (a warning): on its own line, the progress line goes on below it."""
        self.finish()
        self.shown = None
        print(text, file=self.stream, flush=True)


def _progress(watcher: StatusWatcher, end: RunEnd) -> str | None:
    m = watcher.last
    if m is None:
        return None
    if m.state == watcher.RS.STATE_WAITING:
        return f"  waiting for participants ({', '.join(m.participants) or 'none yet'})"
    rate = ""
    if watcher.first_running is not None:
        t0, k0 = watcher.first_running
        dt = (watcher.end_wall or watcher.last_at) - t0
        if dt > 0 and m.step > k0:
            rate = f"{(m.step - k0) / dt:7.0f} steps/s"
    phase = PHASES[m.phase] if m.phase < len(PHASES) else str(m.phase)
    extra = f"  late periods {m.late_periods}" if m.late_periods else ""
    return (f"  t = {m.sim_time_s * 1e3:7.1f} ms  ({end.percent(m.sim_time_s):5.1f} %)"
            f"  {rate}  phase {phase}{extra}")


class Timeline:
    """Where the seconds of the command go (``--verbose``)."""

    def __init__(self, t0: float):
        self.t0 = self.last = t0
        self.parts: list[tuple[str, float]] = []

    def mark(self, what: str) -> None:
        now = time.monotonic()
        self.parts.append((what, now - self.last))
        self.last = now

    def once(self, what: str) -> None:
        """:meth:`mark`, unless ``what`` was marked already."""
        if all(what != w for w, _ in self.parts):
            self.mark(what)

    def lines(self) -> list[str]:
        total = self.last - self.t0
        return [f"  {what:<44s} {dt:6.2f} s" for what, dt in self.parts] + \
            [f"  {'total (after the interpreter and imports)':<44s} {total:6.2f} s"]


def _preexec_fifo(priority: int):
    def apply():
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    return apply


def run(args) -> int:
    from dct_sim import rosenv
    from dct_sim.config import load_config
    timeline = Timeline(_T_IMPORT)
    timeline.mark("imports (dct_sim, rclpy not yet)")
    config_path = Path(args.config).resolve() if args.config else None
    config = load_config(config_path)               # refuse a bad config before anything runs
    sc = config.scenario
    engine = args.engine or sc.engine_model
    h = args.exchange_step if args.exchange_step is not None else sc.exchange_step_s
    if not (0 < h <= 1e-2):
        raise UserError(f"--exchange-step {h}: expected a step in (0, 0.01] s")
    if h > sc.end_time_s:
        raise UserError(f"--exchange-step {h}: expected at most end_time_s ({sc.end_time_s} s)")
    from dct_sim.config import step_count_problem
    if step_count_problem(sc.end_time_s, h):
        raise UserError(f"--exchange-step {h}: expected {step_count_problem(sc.end_time_s, h)}")
    if not (0 < args.tcu_rate <= 1e5):
        raise UserError(f"--tcu-rate {args.tcu_rate}: expected a rate in (0, 100000] Hz")
    ros_tcu = ros_tcu_options(args, h)         # (node, period, depth, clock) or None
    clock_rate = getattr(args, "clock_rate", None)
    if clock_rate is not None:
        if ros_tcu:
            raise UserError("--clock-rate: not with --tcu-style ros (its /clock advances by "
                            "--clock-period of sim time)")
        if not (math.isfinite(clock_rate) and 0 < clock_rate <= CLOCK_RATE_MAX_HZ):
            raise UserError(f"--clock-rate {clock_rate:g}: expected a rate in "
                            f"(0, {CLOCK_RATE_MAX_HZ:g}] Hz")
    if not (args.join_timeout > 0):
        raise UserError(f"--join-timeout {args.join_timeout}: expected a positive number of s")
    if args.sched_fifo is not None:
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        if not lo <= args.sched_fifo <= hi:
            raise UserError(f"--sched-fifo {args.sched_fifo}: expected a priority in {lo}..{hi}")
        try:                                        # permitted? try on ourselves, then undo
            old_policy = os.sched_getscheduler(0)
            old_param = os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.sched_fifo))
            os.sched_setscheduler(0, old_policy, old_param)
        except PermissionError:
            raise UserError("--sched-fifo: not permitted (needs root, CAP_SYS_NICE or an rtprio "
                            "limit in /etc/security/limits.conf); run without it") from None
    out = Path(args.out) if args.out else \
        Path("bags") / f"{datetime.now().strftime('%Y%m%d-%H%M%S')}-{engine}"
    replace = check_output_path(out, getattr(args, "force", False))   # before any node starts
    summary_path = Path(args.summary_json) if args.summary_json else None
    if summary_path is not None:
        check_summary_path(summary_path, out)
    timeline.mark("configuration and output checks")

    domain_id = None
    if os.environ.get("ROS_DOMAIN_ID", "").strip():
        print(f"dct-sim run: ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} (from the environment)",
              file=sys.stderr)
        busy = None if args.tcu == "external" else \
            rosenv.busy_domain_warning(os.environ["ROS_DOMAIN_ID"].strip())   # issue 10.2
        if busy:                        # (--tcu external: the user's TCU is meant to be there)
            print(f"dct-sim run: warning: {busy}", file=sys.stderr)
        env = rosenv.ros_child_env()
    else:
        try:                            # a free lock, and no DDS participant on the domain
            domain_id = rosenv.pick_quiet_domain_id(on_busy=lambda d, ports: print(
                f"dct-sim run: {rosenv.skipped_domain_note(d, ports)}", file=sys.stderr))
        except RuntimeError as err:
            raise UserError(str(err), code=1) from None
        env = rosenv.ros_child_env(domain_id=domain_id)
        print(f"dct-sim run: ROS_DOMAIN_ID={domain_id} (private to this run; set ROS_DOMAIN_ID "
              "to choose one)", file=sys.stderr)
    started = [n for n in ("engine", "actuator", "plant", "tcu", "recorder", "sim_clock")
               if not (n == "tcu" and args.tcu == "external")]
    participants = [n for n in PARTICIPANTS if not (n == "tcu" and ros_tcu)]
    for node in started:
        rosenv.node_executable(node, env)           # one line if something is not installed

    if args.compose and args.node_start is not None:
        raise UserError("--compose runs every node in one process: --node-start does not apply")
    args.node_start = args.node_start or ("exec" if args.compose else "fork")
    cfg = [f"config_file:={config_path or ''}"] if config_path else []
    step = [f"scenario.exchange_step_s:={h!r}"]
    plan = {
        "engine": cfg + [f"scenario.engine_model:={engine}"],
        "actuator": cfg,
        "plant": cfg,
        "tcu": cfg + ([] if args.tcu == "ours" else
                             ["lockstep:=false", f"rate_hz:={float(args.tcu_rate)!r}"]),
        "recorder": cfg + [f"bag_path:={out}"],      # the bag's metadata names the config
        "sim_clock": cfg + step + ["participants:=[" + ",".join(participants) + "]",
                                   f"realtime:={'true' if args.realtime else 'false'}",
                                   f"participant_timeout_s:={float(args.join_timeout)!r}",
                                   # the participants are known and START waits until they
                                   # all match: no margin for late newcomers is needed
                                   f"settle_s:={RUN_SETTLE_S!r}"],
    }
    plan = {n: plan[n] for n in started}
    if getattr(args, "clock_rate", None) is not None:     # the plant's /clock (its module doc)
        for n in ("plant", "sim_clock"):
            if n in plan:
                plan[n] = plan[n] + [f"clock_rate_hz:={float(args.clock_rate)!r}"]
        for n in ("engine", "actuator", "plant", "tcu", "sim_clock"):  # the lockstep reads its
            if n in plan:                                    # times from the messages: a
                plan[n] = plan[n] + ["use_sim_time:=false"]  # /clock would only wake them
    if ros_tcu:             # docs/TCU_CONTRACT.md, "the ordinary ROS 2 way"
        gated = [f"tcu_node:={ros_tcu[0]}", f"tcu_period_s:={ros_tcu[1]!r}"]
        for n in ("actuator", "plant", "sim_clock"):
            plan[n] = plan[n] + gated
        plan["recorder"] = plan["recorder"] + [f"tcu_node:={ros_tcu[0]}"]
        plan["plant"] = plan["plant"] + [f"tcu_queue_depth:={ros_tcu[2]}",
                                         f"clock_period_s:={ros_tcu[3]!r}"]
        for n in ("engine", "actuator", "plant", "sim_clock"):   # /clock at every step would
            plan[n] = plan[n] + ["use_sim_time:=false"]           # wake each of them
    if replace:
        _remove_bag(out)                            # --force, and it is a bag
    old_env = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                              rosenv.DDS_PROFILE[0])}
    os.environ.update({k: env[k] for k in old_env if k in env})
    log_dir = Path(tempfile.mkdtemp(prefix="dct-sim-run-"))
    # SCHED_FIFO for the step's critical path; the recorder (48 steps of slack, chunk
    # compression in bursts) a little lower, so it runs whenever they sleep and never delays one
    fifo = None
    if args.sched_fifo:
        fifo = {n: _preexec_fifo(args.sched_fifo) for n in FIFO_NODES}
        fifo["recorder"] = _preexec_fifo(max(args.sched_fifo - 10, 1))
    nodes = NodeSet(env, log_dir, fifo)
    old_handlers = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    watcher = None
    restarted: set[str] = set()          # nodes started again after a crash in start-up
    rediscovered = False                 # producers started again for a one-sided discovery
    t_start = time.monotonic()
    try:
        def start(name: str) -> None:
            params = plan[name]
            if name == "sim_clock":                  # it watches the participants' processes
                params = params + ["participant_pids:=[" + ",".join(
                    f"{n}={p.pid}" for n, p in nodes.children.items() if n != "sim_clock")
                    + "]"]
            nodes.start(name, _argv(name, env, params))

        timeline.mark("domain choice")
        from dct_sim import node_fork
        if args.node_start == "fork" and node_fork.fork_safe() and not args.compose:
            nodes.entries = {n: e for n, e in node_fork.entry_points().items() if n in plan}
            node_fork.preload()                      # then each node is a fork of this process
            timeline.mark("the nodes' imports, once (--node-start fork)")
        if args.compose:
            nodes.start_container(list(plan), _container_argv(plan, env, log_dir))
        else:
            for name in plan:
                start(name)
        timeline.mark("node processes started")
        node_fork.mark_dds_used()                  # a restart after this is an executable
        end = RunEnd(sc.end_time_s, sc.end_after_lockup_s)
        watcher = StatusWatcher(nodes.children["sim_clock"].pid, end)
        timeline.mark("status watcher (rclpy import and init)")
        printer = ProgressPrinter()
        last_line = 0.0
        said_at: list[float] = []            # when sim_clock's log had its last word
        failure = None
        died_at = None
        waited_tcu = False
        tcu_missing_since = None
        released: list[str] = []
        while True:
            watcher.spin(0.05)
            codes = nodes.poll()
            crashed = [n for n, c in codes.items() if -c in CRASH_SIGNALS and n != "recorder"
                       and n not in restarted and n not in released]
            if crashed and not nodes.host and watcher.first_running is None and (
                    watcher.last is None or watcher.last.state == watcher.RS.STATE_WAITING):
                # a crash in native code (the DDS library) while starting up, before any run:
                # nothing is lost; start it again, once, and sim_clock with it (it watches pids)
                failure = _restart_crashed(nodes, crashed, start, watcher)
                if failure is not None:
                    break
                restarted.update(crashed)
                continue
            ask, watcher.rediscover = watcher.rediscover, None
            if ask is not None and not rediscovered and not nodes.host and \
                    watcher.first_running is None and all(r in plan for r in ask[0]):
                # a reader that never learnt of a joined writer (one-sided DDS discovery):
                # a new writer process is discovered afresh; nothing was recorded yet
                rediscovered = True
                failure = _restart_for_discovery(nodes, ask[0], ask[1], start, watcher)
                if failure is not None:
                    break
                continue
            if "sim_clock" in codes:
                break
            for warning in watcher.foreign_news(time.monotonic()):
                printer.say(warning)
            failure = _master_stuck(nodes, said_at)
            if failure is None and watcher.first_running is None:
                failure = _stopped_before_start(nodes)  # sim_clock names them once running
                if failure is not None and nodes.master_said(MASTER_STARTED):
                    failure = None     # it has (its log): sim_clock names it; the watcher is deaf
            if failure is not None:
                break
            if not released and watcher.final is not None and \
                    watcher.final.state == watcher.RS.STATE_DONE and \
                    (nodes.final_progress(h) or "").lstrip().startswith("done"):
                # our sim_clock has said "done" (its log, not only a status anyone could send):
                # the participants are idle; they stop while sim_clock and the recorder finish
                released = [n for n in nodes.children if n not in ("sim_clock", "recorder")]
                nodes.signal(released, signal.SIGINT)
            dead = {n: c for n, c in codes.items()
                    if (n != "recorder" or c != 0) and n not in released}
            if dead and died_at is None:
                died_at = time.monotonic()           # sim_clock sees it too, names it and ends
            if dead and time.monotonic() - died_at > DEAD_GRACE_S:
                failure = _child_failure(dead, watcher)    # it did not: say it ourselves
                break
            now = time.monotonic()
            hung = watcher.master_silent(now)
            if hung is not None and nodes.final_reason():
                hung = None                          # it has said its last word: it is ending
            if hung is not None:
                failure = (f"sim_clock (no run status for {hung:.1f} s although its process "
                           "lives: it hangs or was stopped)")
                break
            tcu_missing = args.tcu == "external" and watcher.last is not None and \
                watcher.last.state == watcher.RS.STATE_WAITING and \
                (ros_tcu[0] if ros_tcu else "tcu") not in watcher.last.participants and \
                (not ros_tcu or set(participants) <= set(watcher.last.participants))
            if ros_tcu:                  # looked for once ours have joined: missing 2 s then
                tcu_missing_since = (tcu_missing_since or now) if tcu_missing else None
                tcu_missing = tcu_missing and now - tcu_missing_since > 2.0
            if tcu_missing and not waited_tcu and now - t_start > 3.0:
                waited_tcu = True
                printer.say((f"dct-sim run: waiting for your TCU node {ros_tcu[0]} (use_sim_time"
                             " true, reading /dct/plant/state and /clock, publishing "
                             "/dct/tcu/command" if ros_tcu else
                             "dct-sim run: waiting for your TCU to join as \"tcu\" (")
                            + f"; docs/TCU_CONTRACT.md; up to {args.join_timeout:g} s) on "
                            f"ROS_DOMAIN_ID={env.get('ROS_DOMAIN_ID', 0)}")
            if watcher.last is not None:
                timeline.once("node start-up, until sim_clock's first status")
            if watcher.first_running is not None:
                timeline.once("discovery: every participant joined")
            if not args.quiet and now - last_line >= 0.5:
                last_line = now
                line = _progress(watcher, end)
                if line:
                    printer.show(line)
        if watcher.first_running is not None:
            timeline.once("discovery: every participant joined")
        timeline.mark("run (lockstep), until sim_clock ended")
        if failure is not None:
            nodes.stop(["sim_clock"], grace_s=1.0)  # it says FAILED; the recorder closes the bag
        # sim_clock is done (or something failed): let the recorder close the bag (after a
        # failed run it does so final_linger_s after the FAILED status; SIGINT closes it too)
        clock_code = nodes.poll().get("sim_clock")
        if clock_code == -TEARDOWN_SIGNAL and \
                (nodes.final_progress(h) or "").lstrip().startswith("done"):
            clock_code = 0         # done, then its teardown hung: _forgive_teardown_alarms
        if clock_code == 0 and failure is None:
            wait_s = 10.0          # a run done: the recorder writes its last messages
        elif watcher.first_running is None:
            wait_s = 0.0           # failed before a run began: the recorder waits for a START
        else:
            wait_s = 0.0 if clock_code is not None and clock_code < 0 else 3.0
        deadline = time.monotonic() + wait_s
        stuck_recorder = None
        while "recorder" not in nodes.poll() and time.monotonic() < deadline:
            watcher.spin(0.02)
            stuck_recorder = _stopped("recorder", nodes)
            if stuck_recorder is not None:           # it will never close the bag itself
                failure = failure or f"recorder ({stuck_recorder} while closing the bag)"
                break
        deadline = time.monotonic() + (0.0 if clock_code is not None and clock_code < 0 else
                                       0.5)         # sim_clock's last status may be in flight
        while watcher.final is None and time.monotonic() < deadline:
            watcher.spin(0.02)
        # the last line: a short run has no other
        printer.finish(None if args.quiet else nodes.final_progress(h, end))
        if watcher.foreign_summary():
            printer.say(watcher.foreign_summary())
        codes = nodes.poll()
        nodes.stop()
        _forgive_teardown_alarms(codes, watcher, nodes, printer, h)
        if stuck_recorder is not None:               # killed now: what did it leave?
            codes["recorder"] = nodes.proc("recorder").returncode
        timeline.mark("bag closed, nodes stopped")
        wall = nodes.run_wall_s()
        if wall is None:                             # its own figure, else what we saw
            wall = (watcher.end_wall or time.monotonic()) - \
                (watcher.first_running[0] if watcher.first_running else t_start)
        status = watcher.final or watcher.last
    except _Interrupted as sig:
        _stop_on_signal(nodes)
        name = "SIGINT" if sig.signum == signal.SIGINT else "SIGTERM"
        print(f"dct-sim run: interrupted ({name}); every node stopped; bag {out} "
              f"{'kept' if out.exists() else 'not written'}", file=sys.stderr)
        return 130 if sig.signum == signal.SIGINT else 143
    except BaseException:
        nodes.stop()          # an error of this command's own: no node outlives it (by PID)
        raise
    finally:
        for s, handler in old_handlers.items():
            signal.signal(s, handler)
        if watcher is not None:
            try:
                watcher.close()
            except Exception:   # noqa: BLE001
                pass
        for k, v in old_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        if domain_id is not None:
            rosenv.release_domain_id(domain_id)
    code = _report(args, nodes, codes, status, out, engine, h, wall, summary_path, log_dir,
                   failure)
    if code == 0 and not restarted:   # the node logs are named only when something failed
        import shutil
        shutil.rmtree(log_dir, ignore_errors=True)
    timeline.mark("summary from the bag")
    if args.verbose:
        print("where the time went:", file=sys.stderr)
        for line in timeline.lines():
            print(line, file=sys.stderr)
    return code


def _stop_on_signal(nodes) -> None:
    """Ctrl-C (again and again): stop every child; further signals only hurry it up."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)
    nodes.stop()


def _restart_crashed(nodes, crashed: list[str], start, watcher) -> str | None:
    """Restart nodes that crashed before any run began (their logs kept as <name>.crash.log),
    and sim_clock after them with the new pids. None, or the failure if that was not possible
    (sim_clock had started a run meanwhile)."""
    for name in crashed:
        code = nodes.proc(name).returncode
        log = nodes.logs[name]
        kept = log.with_suffix(".crash.log")
        try:
            log.replace(kept)
        except OSError:
            kept = log
        print(f"dct-sim run: warning: {name} crashed while starting (killed by signal {-code}, "
              f"in native code: the DDS library; log {kept}); starting it again, once",
              file=sys.stderr, flush=True)
    if "sim_clock" not in crashed:
        nodes.stop(["sim_clock"], grace_s=2.0)
    if not _start_again(nodes, crashed, start, watcher):
        return (", ".join(f"{n} (killed by signal {-nodes.proc(n).returncode})"
                          for n in crashed) + ", just as the run started")
    return None


def _restart_for_discovery(nodes, roles: list[str], why: str, start, watcher) -> str | None:
    """sim_clock asked (before any run): a joined member's reader has discovered no writer of
    ``roles`` (one-sided DDS discovery under load, issue 17 item 4). Stop those nodes and
    sim_clock, start them again once (sim_clock last, with the new pids). None, or the failure
    if a run began meanwhile."""
    print(f"dct-sim run: warning: {why}; starting {', '.join(roles)} again, once",
          file=sys.stderr, flush=True)
    stopping = list(dict.fromkeys([r for r in roles if r != "sim_clock"] + ["sim_clock"]))
    for name in stopping:                        # their logs kept as <name>.rediscovered.log
        try:
            nodes.logs[name].replace(nodes.logs[name].with_suffix(".rediscovered.log"))
        except (KeyError, OSError):
            pass
    nodes.stop(stopping, grace_s=2.0)
    if not _start_again(nodes, stopping, start, watcher):
        return f"{', '.join(roles)} (started again for discovery just as the run started)"
    return None


def _start_again(nodes, names: list[str], start, watcher) -> bool:
    """Start ``names`` again (sim_clock last: it watches the others' pids) unless a run began
    meanwhile or the recorder ended (False)."""
    watcher.spin(0.05)
    if watcher.first_running is not None or "recorder" in nodes.poll():
        return False
    for name in [n for n in names if n != "sim_clock"] + ["sim_clock"]:
        start(name)
    watcher.new_master(nodes.children["sim_clock"].pid)
    return True


MASTER_EXIT_S = 10.0            # sim_clock said its last word: it exits within this


def _stopped(name: str, nodes) -> str | None:
    """"process P stopped (SIGSTOP, ...)" if node ``name``'s process is stopped, else None."""
    from dct_sim.nodes.sim_clock import process_state
    child = nodes.children.get(nodes.host.get(name, name))
    if child is None or child.returncode is not None:
        return None
    why = process_state(child.pid)
    return f"process {child.pid} {why}" if why is not None and why != "exited" else None


def _stopped_before_start(nodes) -> str | None:
    """The failure if a node's process is stopped before any run began: sim_clock would only
    find it missing (or never started) when its join timeout ran out."""
    stopped = [f"{name} ({why} before the run started)" for name in nodes.children
               if name != "sim_clock" and (why := _stopped(name, nodes)) is not None]
    return "; ".join(stopped) or None


TEARDOWN_SIGNAL = signal.SIGALRM   # a node's own teardown bound (common.arm_exit_alarm)
MASTER_READY = r"\[sim_clock\]: ready as sim_clock"        # its log (announce.ready)
MASTER_STARTED = r"\[sim_clock\]: run \d+ started"         # its log (announce.run_started)
WATCHER_DEAF_S = 2.0         # no status from a running sim_clock this long: the watcher renewed
WATCHER_RENEW_MAX = 2


def _forgive_teardown_alarms(codes: dict, watcher, nodes, printer, h: float) -> None:
    """A run that is done (our sim_clock's DONE, its last word in its log): a node ended by its
    own teardown alarm had done all its work and hung in the DDS library afterwards; counted as
    exit 0, with a warning."""
    done = (nodes.final_progress(h) or "").lstrip().startswith("done")   # its own last word
    hung = [n for n, c in codes.items() if c == -TEARDOWN_SIGNAL]
    if not (done and hung):
        return
    for n in hung:
        codes[n] = 0
    printer.say(f"dct-sim run: warning: {', '.join(hung)} hung in the DDS library's teardown "
                "after the run was done and ended by its own alarm (the run and its bag are "
                "complete)")


def _master_stuck(nodes, said_at: list[float]) -> str | None:
    """The failure if sim_clock's process is stopped (at once), or it said its last word
    (its log) but has not exited ``MASTER_EXIT_S`` later; else None."""
    stopped = _stopped("sim_clock", nodes)
    ended = bool(nodes.final_reason())
    if stopped is not None:
        return f"sim_clock ({stopped}" + (" after its last word" if ended else "") + ")"
    if ended and not said_at:
        said_at.append(time.monotonic())
    if said_at and time.monotonic() - said_at[0] > MASTER_EXIT_S:
        return (f"sim_clock (said its last word, then did not exit for {MASTER_EXIT_S:g} s: "
                "it hangs)")
    return None


def _child_failure(dead: dict, watcher) -> str:
    st = watcher.final or watcher.last
    where = f" at step {st.step} (t = {st.sim_time_s:.6g} s)" if st is not None and \
        st.state == watcher.RS.STATE_RUNNING else ""
    who = "; ".join(f"{n} ({'killed by signal ' + str(-c) if c < 0 else 'exited with ' + str(c)}"
                    f"{where})" for n, c in dead.items())
    return who + (f": {st.reason}" if st is not None and st.reason else "")


def check_summary_path(path: Path, out: Path | None = None) -> None:
    """``--summary-json``: refused before anything starts if it cannot be written (a
    directory, not a file, parents that cannot be created, no write permission, inside the
    bag ``out``): ``dct_sim.safe_io.check_output_file``."""
    from dct_sim.safe_io import InputFileError, check_output_file
    try:
        check_output_file(path, "--summary-json", not_inside=out)
    except InputFileError as err:
        raise UserError(str(err)) from None


def check_output_path(out: Path, force: bool) -> bool:
    """Refuse a bag path that cannot be written, before anything starts (UserError, exit 2).
    True if ``out`` is an existing bag that ``--force`` allows to replace."""
    replace = False
    if out.exists() or out.is_symlink():
        if not force:
            raise UserError(f"--out {out}: already exists (choose another name, or --force to "
                            "replace that bag; a bag is never overwritten without it)")
        if not out.is_dir() or out.is_symlink():
            raise UserError(f"--out {out}: exists and is not a bag directory (not replaced, "
                            "even with --force)")
        others = sorted(p.name for p in out.iterdir()
                        if not (p.is_file() and (p.name == "metadata.yaml" or
                                                 p.suffix == ".mcap")))
        if others:
            raise UserError(f"--out {out}: exists and is not a bag directory (holds "
                            f"{', '.join(others[:3])}{', ...' if len(others) > 3 else ''}); "
                            "not replaced, even with --force")
        replace = True
    parent = out.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"--out {out}: cannot create the directory {parent} "
                        f"({err.strerror})") from None
    try:                                # a real write: os.access says yes to root, and to
        with tempfile.TemporaryFile(dir=parent):   # read-only mounts
            pass
    except OSError as err:
        raise UserError(f"--out {out}: cannot write in {parent} ({err.strerror})") from None
    return replace


def _remove_bag(out: Path) -> None:
    for p in out.iterdir():
        p.unlink()
    out.rmdir()


def _bag_state(out: Path, recorder_code: int | None, nodes, failure: str | None = None,
               done_seen: bool = False) -> str:
    """What the bag holds, for the failure line (and in its metadata.yaml): finalized with the
    run cut short, or -- the recorder died -- cut short with what can be recovered. A finalized
    bag whose metadata does not yet say the run was cut short (the recorder had all of it but
    the master's last word) is marked so, with ``failure`` as the reason -- unless its master's
    DONE reached us (``done_seen``) and the bag holds the whole run with it."""
    from dct_sim.bags.salvage import describe, inspect_cut_short, mark_cut_short
    if not out.exists():
        return f"bag {out} (not written)"
    if recorder_code is not None:
        said = nodes.tail("recorder", 1).strip()
        why = said if "error:" in said else (
            f"recorder killed by signal {-recorder_code}" if recorder_code < 0
            else f"recorder exited with {recorder_code}")
        if "error:" in said:          # it said why itself (e.g. no space left on device)
            return f"bag {out} ({said.split('error: ', 1)[1]})"
        if failure and failure.startswith("recorder"):
            why = f"{failure}; killed"
        return f"bag {out} ({describe(mark_cut_short(out, why))}; {why})"
    if failure is not None and done_seen and not _says_cut_short(out) and _bag_complete(out):
        return f"bag {out} (finalized and complete: the run had ended, DONE recorded)"
    found = inspect_cut_short(out) if failure is None or _says_cut_short(out) else \
        mark_cut_short(out, f"run failed: {failure}", finalized=True)
    step = "no complete step" if found.last_complete_step is None else \
        f"complete up to step {found.last_complete_step}"
    return f"bag {out} (finalized, the run cut short: {step})"


def _bag_complete(out: Path) -> bool:
    """The bag holds a whole run, its master's DONE included (``dct-sim summary``'s test)."""
    from dct_sim.bags.summary import SummaryError, bag_summary
    try:
        return bag_summary(out).complete
    except SummaryError:
        return False


def _says_cut_short(out: Path) -> bool:
    """The bag's metadata says why the run was cut short (a SIGINT from us to the recorder is
    no reason: that is our stopping it, after the failure)."""
    from dct_sim.bags.metadata import BagMetadata
    try:
        custom = BagMetadata.load(out).custom_data or {}
    except Exception:   # noqa: BLE001 - no usable metadata: mark it
        return False
    notes = [str(custom.get(k, "")) for k in ("run", "recording")]
    return any(n.startswith("cut short") and not n.startswith("cut short (recorder stopped (SIG")
               for n in notes)


def _report(args, nodes, codes, status, out, engine, h, wall, summary_path, log_dir,
            failure: str | None = None) -> int:
    from dct_sim.reference import format_summary
    failed = {n: c for n, c in codes.items() if c != 0}
    if failure is not None:
        from dct_sim.bags.summary import STATE_DONE
        bag = _bag_state(out, failed.get("recorder"), nodes, failure,
                         status is not None and status.state == STATE_DONE)
        print(f"dct-sim run: failed: {failure}; {bag}; node logs in {log_dir}", file=sys.stderr)
        return 1
    if failed or codes.get("sim_clock") is None:
        reason = status.reason if status is not None and status.reason else \
            nodes.final_reason()
        dead = {n: c for n, c in failed.items() if n != "sim_clock"}
        clock_code = codes.get("sim_clock")
        if clock_code is not None and clock_code < 0:
            dead["sim_clock"] = clock_code             # the master itself was killed
        who = ", ".join(f"{n} ({'killed by signal ' + str(-c) if c < 0 else 'exit ' + str(c)})"
                        for n, c in dead.items()) or ("sim_clock" if failed else
                                                      "sim_clock did not finish")
        numerical = codes.get("sim_clock") == 3 and not dead
        if numerical:
            who = reason.split(":")[0]              # "numerical failure in <node> at step k"
            reason = reason[len(who) + 1:].strip()
        bag = _bag_state(out, dead.get("recorder"), nodes)
        print(f"dct-sim run: failed: {who}" + (f": {reason}" if reason else "") + f"; {bag}; "
              f"node logs in {log_dir}", file=sys.stderr)
        for n, c in failed.items():
            tail = nodes.tail(n) if c > 0 and n != "sim_clock" else ""
            if tail:
                print(f"  last lines of {n} ({nodes.logs[n]}):\n{tail}", file=sys.stderr)
        return 3 if numerical else 1
    from dct_sim.bags.summary import SummaryError, bag_summary   # as `dct-sim summary BAG`
    try:
        summary = bag_summary(out, exchange_step_s=h, engine=engine, wall_time_s=wall,
                              run_id=status.run_id if status is not None else None).summary
    except SummaryError as err:
        raise UserError(f"cannot read the recorded bag: {err}", code=1) from None
    if args.realtime and status is not None:
        summary["realtime"] = {
            "late_periods": int(status.late_periods), "periods": int(status.step),
            "lateness_p50_s": status.lateness_p50_s, "lateness_p99_s": status.lateness_p99_s,
            "lateness_max_s": status.lateness_max_s,
            "sched_fifo_priority": args.sched_fifo}
    from dct_sim.bags.summary import recorded_context
    print(format_summary(summary, recorded_context(out, summary)))
    print(f"  TCU                    {summary['tcu']}")
    if args.realtime and status is not None:
        rt = summary["realtime"]
        print(f"  real time              {rt['late_periods']} of {rt['periods']} periods late; "
              f"lateness p50 {rt['lateness_p50_s'] * 1e3:.3f} ms, p99 "
              f"{rt['lateness_p99_s'] * 1e3:.3f} ms, max {rt['lateness_max_s'] * 1e3:.3f} ms"
              + (f" (SCHED_FIFO {args.sched_fifo})" if args.sched_fifo else ""))
    if status is not None and status.foreign_messages:      # e.g. another node's commands
        who = ", ".join(list(status.foreign_publishers)[:4]) or "publishers not named"
        print(f"dct-sim run: warning: ignored {status.foreign_messages} messages from outside "
              f"the run: {who}", file=sys.stderr)
    if status is not None and status.rejected_messages:
        print(f"  rejected inputs        {status.rejected_messages} (bad or stale messages, "
              "ignored; see the node logs)")
    print(f"bag {out}")
    if summary_path is not None:
        summary_path.parent.mkdir(parents=True, exist_ok=True)
        summary_path.write_text(json.dumps(summary, indent=2) + "\n")
        print(f"wrote {summary_path}")
    return 0 if summary["events"]["lockup_s"] is not None else 1
