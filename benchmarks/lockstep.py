"""Exchange steps per second of the data-driven lockstep with 5 participants: engine, actuator,
plant, tcu and the recorder (it takes every data message and reports PROGRESS for the flow
control), at a 0.1 ms exchange step, physics off and on, over real DDS between real processes
(target: 2,000 steps/s with the physics on).

    .venv/bin/python benchmarks/lockstep.py [--steps 2000] [--runs 3] [--fifth recorder|none]
                                            [--only on|off] [--exchange-step S]
                                            [--spin spinner|events|single|all]
                                            [--recorder-param NAME:=VALUE] [--profile DIR]

Physics off: every node runs with ``-p physics:=false`` (same messages, same handshake, the
physics step skipped). Physics on: the paper's scenario, cut at ``--steps`` steps by
``scenario.end_time_s``. The nodes are started once per mode (long-lived, as in a user's
terminals); each run is one ``sim_clock`` process, and the rate is the one it reports (steps
over the wall time from tick 0 to the last acknowledgement, start-up excluded).
``--profile DIR``: py-spy (if installed: $PY_SPY or on PATH) records every participant during the
first physics-on run into DIR/<node>.raw and prints the top frames (self time) per node
(DIR/summary.txt). Profiling slows the run down; its rate is not representative.

``--spin``: what spins the participants (sim_clock keeps its own loop in every case):
``spinner`` (default) the nodes' own wait-set loop (``dct_sim.nodes.common.Spinner``, the
recorder's loop); ``events`` ``rclpy.experimental.EventsExecutor``; ``single``
``rclpy.executors.SingleThreadedExecutor`` -- the same node classes, started through
``benchmarks/executor_node.py``, which replaces only their ``spin``. ``all``: the three in turns,
one run of each per round (``--runs`` rounds; the nodes restarted for every run), so that the
machine's load hits all alike; then the median per mechanism and its ratio to ``spinner``.
The CPU per step is each participant's utime + stime (/proc) from the run's first START tick
(this process listens to the ticks) to sim_clock's exit.
At the end every process started is checked to be gone (killed by PID otherwise).
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dct_sim import rosenv  # noqa: E402

RATE = re.compile(r"\[(\d+) steps in ([0-9.]+) s wall, (\d+) steps/s")
MECHANISMS = ("spinner", "events", "single")
EXECUTOR_NODE = ROOT / "benchmarks" / "executor_node.py"
STARTED: list[subprocess.Popen] = []     # every process this benchmark started


def start(name: str, params: list[str], env: dict, log_dir: Path, spin: str = "spinner"):
    """A node, in its own session; ``spin`` other than spinner: through executor_node.py."""
    if spin == "spinner" or name == "sim_clock":
        argv = [str(rosenv.node_executable(name, env))]
    else:
        argv = [sys.executable, str(EXECUTOR_NODE), spin, name]
    argv.append("--ros-args")
    for p in params:
        argv += ["-p", p]
    with open(log_dir / f"{name}.log", "wb") as log:
        proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
    STARTED.append(proc)
    return proc


def attach_profilers(nodes: list, names: list[str], profile: Path) -> list:
    """py-spy (``$PY_SPY`` or on PATH) attached to each running node (by pid: the venv's
    bootstrapper re-executes Python, so py-spy cannot start the node itself)."""
    spy = os.environ.get("PY_SPY") or shutil.which("py-spy")
    if not spy:
        print("  (--profile: py-spy not found; pip install py-spy, or set PY_SPY)")
        return []
    spies = []
    for p, name in zip(nodes, names):
        spies.append(subprocess.Popen(
            [spy, "record", "--nonblocking", "--format", "raw", "--rate", "250", "--pid",
             str(p.pid), "-o", str(profile / f"{name}.raw")], stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True))
    time.sleep(1.0)
    return spies


def summarize_profiles(profile: Path, top: int = 8) -> None:
    """Self time per frame, per node, into profile/summary.txt (and printed)."""
    import collections
    lines = []
    for raw in sorted(profile.glob("*.raw")):
        counts: collections.Counter = collections.Counter()
        total = 0
        for line in raw.read_text().splitlines():
            stack, _, n = line.rpartition(" ")
            if not n.isdigit():
                continue
            counts[stack.split(";")[-1] or "(native)"] += int(n)
            total += int(n)
        lines.append(f"{raw.stem}: {total} samples")
        for frame, n in counts.most_common(top):
            lines.append(f"  {100 * n / max(total, 1):5.1f} %  {frame}")
    text = "\n".join(lines)
    (profile / "summary.txt").write_text(text + "\n")
    print(text)


def cpu_seconds(pids: list[int]) -> float:
    """utime + stime of processes (and their reaped children), from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0
    for pid in pids:
        try:
            f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(f[11]) + int(f[12]) + int(f[13]) + int(f[14])
    return total / tick


class StartWatch:
    """A listener of the lockstep's ticks and acknowledgements in this process (own rclpy
    context, own thread): each participant's CPU seconds when a run's first START arrives (or,
    if this listener has not matched the new sim_clock in time, the first in-run
    acknowledgement: the recorder's PROGRESS comes every ``PROGRESS_EVERY`` steps), so that the
    CPU per step leaves out the seconds sim_clock spends gathering its participants."""

    def __init__(self):
        import threading
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from dct_interfaces.msg import LockstepAck, LockstepTick
        from dct_sim import topics
        from dct_sim.nodes.protocol import JOIN, LEAVE, START
        self._rclpy, self._start_cmd, self._idle_kinds = rclpy, START, (JOIN, LEAVE)
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("lockstep_benchmark_watch", context=self.context)
        self.node.create_subscription(LockstepTick, topics.LOCKSTEP_TICK, self._on_tick,
                                      topics.qos_for(topics.LOCKSTEP_TICK))
        self.node.create_subscription(LockstepAck, topics.LOCKSTEP_ACK, self._on_ack,
                                      topics.qos_for(topics.LOCKSTEP_ACK))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.pids: list[int] = []
        self.at_start: list[float] | None = None
        self._seen: set[int] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def arm(self, pids: list[int]) -> None:
        self.pids, self.at_start = list(pids), None

    def _on_tick(self, msg) -> None:
        if msg.command == self._start_cmd and msg.run_id not in self._seen:
            self._started(msg.run_id)

    def _on_ack(self, msg) -> None:
        if msg.kind not in self._idle_kinds and msg.run_id not in self._seen:
            self._started(msg.run_id)

    def _started(self, run_id: int) -> None:
        self._seen.add(run_id)
        if self.at_start is None and self.pids:
            self.at_start = [cpu_seconds([pid]) for pid in self.pids]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def stop(procs: list[subprocess.Popen]) -> None:
    """SIGINT to each process group, SIGKILL by PID to what is left after 5 s."""
    for p in procs:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + 5
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            print(f"  (pid {p.pid} {' '.join(map(str, p.args[:4]))} ignored SIGINT for 5 s: "
                  "killed)", flush=True)
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait()


def left_over() -> list[int]:
    """PIDs of started processes still running (after stopping them once more)."""
    stop([p for p in STARTED if p.poll() is None])
    return [p.pid for p in STARTED if p.poll() is None or Path(f"/proc/{p.pid}").exists()]


def mode(physics: bool, steps: int, runs: int, fifth: str, env: dict, work: Path,
         profile: Path | None, h: float = 1e-4, recorder_params=(),
         spin: str = "spinner", settle_s: float = 3.0,
         watch: StartWatch | None = None) -> list[float]:
    off = [] if physics else ["physics:=false"]
    participants = ["engine", "actuator", "plant", "tcu"] + ([fifth] if fifth != "none" else [])
    nodes = [start(n, off, env, work, spin) for n in participants[:4]]
    rates = []
    cpu_per_step = mode.cpu_per_step = []
    mode.each_per_step = []
    spies = []
    try:
        for i in range(runs):
            rec = None
            if fifth == "recorder":        # one bag per run
                bag = work / f"bag-{physics}-{spin}-{i}"
                shutil.rmtree(bag, ignore_errors=True)
                rec = start("recorder", [f"bag_path:={bag}", "compression:=none",
                                         *recorder_params], env, work, spin)
            if profile is not None and i == 0:
                time.sleep(3.0)            # started (imports, parameters) before attaching
                spies = attach_profilers(nodes + ([rec] if rec else []),
                                         participants, profile)
            params = ["participants:=[" + ",".join(participants) + "]",
                      f"scenario.exchange_step_s:={h!r}",
                      f"scenario.end_time_s:={(steps - 0.5) * h!r}",
                      "scenario.end_after_lockup_s:=1.0"]
            pids = [p.pid for p in nodes] + ([rec.pid] if rec else [])
            time.sleep(settle_s)           # the recorder's start-up is not a step's cost
            cpu0 = cpu_seconds(pids)
            each0 = [cpu_seconds([pid]) for pid in pids]
            if watch is not None:
                watch.arm(pids)
            clock = start("sim_clock", params, env, work)
            clock.wait(timeout=600)
            cpu1 = cpu_seconds(pids)
            each1 = [cpu_seconds([pid]) for pid in pids]
            text = (work / "sim_clock.log").read_text()
            m = RATE.search(text)
            if clock.returncode != 0 or not m:
                raise SystemExit(f"lockstep benchmark: error: sim_clock failed (exit "
                                 f"{clock.returncode}) with --spin {spin}; its log ends:\n"
                                 + text[-3000:])
            rates.append(float(m.group(1)) / float(m.group(2)))
            if rec is not None:
                try:
                    rec.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    stop([rec])
            if spies:
                for spy in spies:
                    spy.send_signal(signal.SIGINT)
                for spy in spies:
                    try:
                        spy.wait(timeout=20)
                    except subprocess.TimeoutExpired:
                        spy.kill()
                spies = []
                summarize_profiles(profile)
            since = "sim_clock's start: includes its few seconds of joining"
            if watch is not None and watch.at_start is not None:
                each0, cpu0, since = watch.at_start, sum(watch.at_start), "the run's START"
            per_step = (cpu1 - cpu0) / float(m.group(1))
            cpu_per_step.append(per_step)
            mode.each_per_step.append([(b - a) / float(m.group(1)) for a, b in zip(each0, each1)])
            print(f"  {spin}: physics {'on ' if physics else 'off'} run {i + 1}: {m.group(1)} steps in "
                  f"{m.group(2)} s = {rates[-1]:.0f} steps/s; participants' CPU "
                  f"{per_step * 1e6:.0f} us per step (from {since})", flush=True)
            print("    per participant, us per step: " + ", ".join(
                f"{name} {(b - a) / float(m.group(1)) * 1e6:.0f}"
                for name, a, b in zip(participants, each0, each1)), flush=True)
    finally:
        stop(nodes)
    return rates


def positive(kind):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {kind.__name__}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
        return value
    return parse


def median(values):
    return sorted(values)[len(values) // 2]


def compare(physics: bool, runs: dict, participants: list[str]) -> None:
    """Median steps/s and CPU per step per participant of every mechanism, and the ratios to
    the spinner's (--spin all)."""
    label = "on " if physics else "off"
    base = runs.get("spinner")
    for spin, (rates, each) in runs.items():
        cpu = [median([e[j] for e in each]) for j in range(len(participants))]
        line = (f"physics {label} {spin:8s}: {median(rates):5.0f} steps/s (median of "
                f"{len(rates)}), CPU per step: " + ", ".join(
                    f"{n} {c * 1e6:.0f} us" for n, c in zip(participants, cpu))
                + f", all {sum(cpu) * 1e6:.0f} us")
        print(line)
        if base is not None and spin != "spinner":
            b_cpu = [median([e[j] for e in base[1]]) for j in range(len(participants))]
            print(f"physics {label} {spin:8s} / spinner: steps/s x{median(rates) / median(base[0]):.2f}, "
                  f"CPU per step x{sum(cpu) / sum(b_cpu):.2f} (" + ", ".join(
                      f"{n} x{c / b:.2f}" for n, c, b in zip(participants, cpu, b_cpu) if b > 0)
                  + ")")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=positive(int), default=2000)
    ap.add_argument("--runs", type=positive(int), default=3,
                    help="runs per mode (with --spin all: rounds of one run per mechanism)")
    ap.add_argument("--fifth", choices=("recorder", "none"), default="recorder")
    ap.add_argument("--profile", type=Path, default=None)
    ap.add_argument("--only", choices=("on", "off"), default=None)
    ap.add_argument("--spin", choices=(*MECHANISMS, "all"), default="spinner",
                    help="what spins the participants (default spinner: the nodes' own loop)")
    ap.add_argument("--recorder-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="a ROS parameter for the recorder, e.g. batch_s:=0.001 (repeatable)")
    ap.add_argument("--exchange-step", type=positive(float), default=1e-4,
                    help="exchange step in s (default 1e-4; the target is stated at 1e-4)")
    ap.add_argument("--settle", type=positive(float), default=3.0, metavar="S",
                    help="seconds between starting the nodes and the run (their start-up CPU is "
                         "not counted; default 3)")
    args = ap.parse_args()
    if args.profile and args.spin != "spinner":
        ap.error("--profile goes with --spin spinner only")
    for param in args.recorder_param:
        if ":=" not in param:
            ap.error(f"--recorder-param {param!r}: expected NAME:=VALUE")
    try:
        return bench(args)
    except (rosenv.NodeNotFoundError, subprocess.TimeoutExpired) as err:
        print(f"lockstep benchmark: error: {err}", file=sys.stderr)
        return 1
    finally:
        left = left_over()
        print(f"processes left running: {len(left)}" + (f" (pids {left})" if left else ""),
              flush=True)


def bench(args) -> int:
    domain = rosenv.pick_free_domain_id()
    env = rosenv.ros_child_env(domain_id=domain)
    os.environ.update(env)                 # this process listens to the ticks (StartWatch)
    work = Path(tempfile.mkdtemp(prefix="dct-bench-lockstep-"))
    if args.profile:
        args.profile.mkdir(parents=True, exist_ok=True)
    mechanisms = MECHANISMS if args.spin == "all" else (args.spin,)
    participants = ["engine", "actuator", "plant", "tcu"] + (
        [args.fifth] if args.fifth != "none" else [])
    print(f"lockstep benchmark: {len(participants)} participants ({', '.join(participants)})"
          f", {args.steps} steps of {args.exchange_step:g} s per run, spun by "
          f"{', '.join(mechanisms)}, {os.cpu_count()} CPUs, ROS_DOMAIN_ID={domain}, "
          f"load average {os.getloadavg()[0]:.2f}", flush=True)
    results = {}
    ok = False
    watch = StartWatch()
    try:
        for physics in (False, True):
            if args.only and args.only != ("on" if physics else "off"):
                continue
            runs = results[physics] = {m: ([], []) for m in mechanisms}
            rounds = args.runs if len(mechanisms) > 1 else 1
            for _ in range(rounds):
                for spin in mechanisms:
                    rates = mode(physics, args.steps, args.runs if rounds == 1 else 1,
                                 args.fifth, env, work, args.profile if physics else None,
                                 args.exchange_step, args.recorder_param, spin, args.settle,
                                 watch)
                    runs[spin][0].extend(rates)
                    runs[spin][1].extend(mode.each_per_step)
        ok = True
    finally:
        watch.close()
        if ok:
            shutil.rmtree(work, ignore_errors=True)
        else:
            print(f"lockstep benchmark: the nodes' logs are kept in {work}", file=sys.stderr)
    for physics, runs in results.items():
        if len(mechanisms) == 1:
            rates = runs[mechanisms[0]][0]
            print(f"physics {'on ' if physics else 'off'}: best {max(rates):.0f} steps/s, "
                  f"median {median(rates):.0f} steps/s over {len(rates)} runs"
                  + (f" (target >= 2000 with physics on: "
                     f"{'met' if median(rates) >= 2000 else 'NOT met'})" if physics else ""))
        compare(physics, runs, participants)
    return 0


if __name__ == "__main__":
    sys.exit(main())
