"""`dct-sim run`: the distributed co-simulation, every node its own OS process, recorded.

Starts engine, actuator, plant, tcu, recorder and sim_clock (the ``ros2 run`` executables,
``dct_sim.rosenv.node_executable``), each in its own process group, with localhost discovery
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
import os
import signal
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

from dct_sim.cli import UserError

PARTICIPANTS = ("engine", "actuator", "plant", "tcu", "recorder")
STOP_GRACE_S = 2.0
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
                        help="pace the simulated clock at wall time (HIL); overruns are counted")
    parser.add_argument("--macro-step", type=float, default=None, metavar="S",
                        help="coupling step in s (default: the scenario's macro_step_s)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


class _Interrupted(Exception):
    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _on_signal(signum, frame):
    raise _Interrupted(signum)


class NodeSet:
    """The child processes of one run, each in its own process group."""

    def __init__(self, env: dict, log_dir: Path):
        self.env, self.log_dir = env, log_dir
        self.children: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}

    def start(self, name: str, argv: list[str]) -> None:
        log = self.log_dir / f"{name}.log"
        with open(log, "wb") as fh:
            self.children[name] = subprocess.Popen(
                argv, env=self.env, stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT,
                start_new_session=True)
        self.logs[name] = log

    def poll(self) -> dict[str, int]:
        return {n: p.returncode for n, p in self.children.items() if p.poll() is not None}

    def stop(self, names=None, grace_s: float = STOP_GRACE_S) -> None:
        """SIGINT to each group, SIGKILL to whatever is left after ``grace_s``."""
        names = list(self.children) if names is None else list(names)
        for n in names:
            self._signal(n, signal.SIGINT)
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

    def _signal(self, name: str, sig: int, even_if_done: bool = False) -> None:
        p = self.children[name]
        if p.returncode is not None and not even_if_done:
            return
        try:
            os.killpg(p.pid, sig)       # the group of a child we started (pgid == pid)
        except (ProcessLookupError, PermissionError):
            pass

    def tail(self, name: str, lines: int = 5) -> str:
        try:
            text = self.logs[name].read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join("    " + t for t in text[-lines:])


class StatusWatcher:
    """An rclpy node in this process that follows /dct/run/status."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from dct_interfaces.msg import RunStatus
        from dct_sim import topics
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("dct_sim_run_watcher", context=self.context,
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.last = None
        self.final = None                  # the last DONE/FAILED status (it has the reason)
        self.first_running: tuple[float, int] | None = None
        self.end_wall: float | None = None
        self.RS = RunStatus
        self.node.create_subscription(RunStatus, topics.RUN_STATUS, self._on_status,
                                      topics.qos_for(topics.RUN_STATUS))

    def _on_status(self, msg) -> None:
        self.last = msg
        now = time.monotonic()
        if msg.state == self.RS.STATE_RUNNING and self.first_running is None:
            self.first_running = (now, msg.step)
        if msg.state in (self.RS.STATE_DONE, self.RS.STATE_FAILED):
            self.final = msg
            if self.end_wall is None:
                self.end_wall = now

    def spin(self, timeout_s: float) -> None:
        self.executor.spin_once(timeout_sec=timeout_s)

    def close(self) -> None:
        import rclpy
        try:
            self.executor.shutdown(timeout_sec=0.5)
            self.node.destroy_node()
        finally:
            if self.context.ok():
                rclpy.shutdown(context=self.context)


def _argv(name: str, env: dict, params: list[str]) -> list[str]:
    from dct_sim.rosenv import node_executable
    argv = [str(node_executable(name, env)), "--ros-args"]
    for p in params:
        argv += ["-p", p]
    return argv


def _progress(watcher: StatusWatcher, n_max: int, h: float) -> str | None:
    m = watcher.last
    if m is None:
        return None
    if m.state == watcher.RS.STATE_WAITING:
        return f"  waiting for participants ({', '.join(m.participants) or 'none yet'})"
    rate = ""
    if watcher.first_running is not None:
        t0, k0 = watcher.first_running
        dt = time.monotonic() - t0
        if dt > 0 and m.step > k0:
            rate = f"{(m.step - k0) / dt:7.0f} steps/s"
    phase = PHASES[m.phase] if m.phase < len(PHASES) else str(m.phase)
    extra = f"  overruns {m.overruns}" if m.overruns else ""
    return (f"  t = {m.sim_time_s * 1e3:7.1f} ms  ({min(m.step / max(n_max, 1), 1) * 100:5.1f} %)"
            f"  {rate}  phase {phase}{extra}")


def run(args) -> int:
    from dct_sim import rosenv
    from dct_sim.config import load_config
    config_path = Path(args.config).resolve() if args.config else None
    config = load_config(config_path)               # refuse a bad config before anything runs
    sc = config.scenario
    engine = args.engine or sc.engine_model
    h = args.macro_step if args.macro_step is not None else sc.macro_step_s
    if not (0 < h <= 1e-2):
        raise UserError(f"--macro-step {h}: expected a step in (0, 0.01] s")
    if h > sc.end_time_s:
        raise UserError(f"--macro-step {h}: expected at most end_time_s ({sc.end_time_s} s)")
    out = Path(args.out) if args.out else \
        Path("bags") / f"{datetime.now().strftime('%Y%m%d-%H%M%S')}-{engine}"
    replace = check_output_path(out, getattr(args, "force", False))   # before any node starts
    summary_path = Path(args.summary_json) if args.summary_json else None

    domain_id = None
    if os.environ.get("ROS_DOMAIN_ID", "").strip():
        print(f"dct-sim run: ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} (from the environment)",
              file=sys.stderr)
        env = rosenv.ros_child_env()
    else:
        domain_id = rosenv.pick_free_domain_id()
        env = rosenv.ros_child_env(domain_id=domain_id)
        print(f"dct-sim run: ROS_DOMAIN_ID={domain_id} (private to this run; set ROS_DOMAIN_ID "
              "to choose one)", file=sys.stderr)
    for node in ("engine", "actuator", "plant", "tcu", "recorder", "sim_clock"):
        rosenv.node_executable(node, env)           # one line if something is not installed

    cfg = [f"config_file:={config_path or ''}"] if config_path else []
    step = [f"scenario.macro_step_s:={h!r}"]
    if sc.plant_max_sub_step_s > h:
        step.append(f"scenario.plant_max_sub_step_s:={h!r}")
    plan = {
        "engine": cfg + [f"scenario.engine_model:={engine}"],
        "actuator": cfg,
        "plant": cfg,
        "tcu": cfg,
        "recorder": [f"bag_path:={out}"],
        "sim_clock": cfg + step + ["participants:=[" + ",".join(PARTICIPANTS) + "]",
                                   f"realtime:={'true' if args.realtime else 'false'}"],
    }
    if replace:
        _remove_bag(out)                            # --force, and it is a bag
    old_env = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ.update({k: env[k] for k in old_env if k in env})
    log_dir = Path(tempfile.mkdtemp(prefix="dct-sim-run-"))
    nodes = NodeSet(env, log_dir)
    old_handlers = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    watcher = None
    t_start = time.monotonic()
    try:
        watcher = StatusWatcher()
        for name, params in plan.items():
            nodes.start(name, _argv(name, env, params))
        from dct_sim.cosim import RunClock
        n_max = RunClock(config, h).n_max
        last_line = 0.0
        failed: dict[str, int] = {}
        died_at = None
        while True:
            watcher.spin(0.1)
            codes = nodes.poll()
            failed = {n: c for n, c in codes.items() if c != 0}
            if "sim_clock" in codes:
                break
            if failed:
                # a node died: sim_clock notices (ack_timeout_s) and says which and where
                died_at = died_at or time.monotonic()
                if time.monotonic() - died_at > 5.0:
                    break
            now = time.monotonic()
            if not args.quiet and now - last_line >= 0.5:
                last_line = now
                line = _progress(watcher, n_max, h)
                if line:
                    print(line, file=sys.stderr, flush=True)
        # sim_clock is done (or something failed): let the recorder close the bag (after a
        # failed run it does so final_linger_s after the FAILED status; SIGINT closes it too)
        clock_code = nodes.poll().get("sim_clock")
        # (sim_clock killed: no FAILED status will come; SIGINT closes the bag at once)
        deadline = time.monotonic() + (10.0 if clock_code == 0 else
                                       0.0 if clock_code is not None and clock_code < 0 else 3.0)
        while "recorder" not in nodes.poll() and time.monotonic() < deadline:
            watcher.spin(0.05)
        deadline = time.monotonic() + (0.0 if clock_code is not None and clock_code < 0 else
                                       1.0)         # sim_clock's last status may be in flight
        while watcher.final is None and time.monotonic() < deadline:
            watcher.spin(0.05)
        codes = nodes.poll()
        nodes.stop()
        wall = (watcher.end_wall or time.monotonic()) - \
            (watcher.first_running[0] if watcher.first_running else t_start)
        status = watcher.final or watcher.last
    except _Interrupted as sig:
        nodes.stop()
        name = "SIGINT" if sig.signum == signal.SIGINT else "SIGTERM"
        print(f"dct-sim run: interrupted ({name}); every node stopped; bag {out} "
              f"{'kept' if out.exists() else 'not written'}", file=sys.stderr)
        return 130 if sig.signum == signal.SIGINT else 143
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
    return _report(args, nodes, codes, status, out, engine, h, wall, summary_path, log_dir)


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


def _report(args, nodes, codes, status, out, engine, h, wall, summary_path, log_dir) -> int:
    from dct_sim.reference import format_summary
    failed = {n: c for n, c in codes.items() if c != 0}
    if failed or codes.get("sim_clock") is None:
        reason = status.reason if status is not None and status.reason else ""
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
        if not out.exists():
            bag = f"bag {out} (not written)"
        elif "recorder" in dead:
            bag = f"bag {out} (cut short: the completed chunks are readable)"
        else:
            bag = f"bag {out}"
        print(f"dct-sim run: failed: {who}" + (f": {reason}" if reason else "") + f"; {bag}; "
              f"node logs in {log_dir}", file=sys.stderr)
        for n, c in failed.items():
            tail = nodes.tail(n) if c > 0 and n != "sim_clock" else ""
            if tail:
                print(f"  last lines of {n} ({nodes.logs[n]}):\n{tail}", file=sys.stderr)
        return 3 if numerical else 1
    from dct_sim.bags.summary import SummaryError, bag_summary   # as `dct-sim summary BAG`
    try:
        summary = bag_summary(out, macro_step_s=h, engine=engine, wall_time_s=wall,
                              run_id=status.run_id if status is not None else None).summary
    except SummaryError as err:
        raise UserError(f"cannot read the recorded bag: {err}", code=1) from None
    print(format_summary(summary))
    if args.realtime and status is not None:
        print(f"  real-time overruns     {status.overruns}")
    if status is not None and status.rejected_messages:
        print(f"  rejected inputs        {status.rejected_messages} (bad or stale messages, "
              "ignored; see the node logs)")
    print(f"bag {out}")
    if summary_path is not None:
        summary_path.parent.mkdir(parents=True, exist_ok=True)
        summary_path.write_text(json.dumps(summary, indent=2) + "\n")
        print(f"wrote {summary_path}")
    return 0 if summary["events"]["lockup_s"] is not None else 1
