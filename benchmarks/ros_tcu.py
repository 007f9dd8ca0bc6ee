"""What the clock-gated lockstep of a TCU written the ordinary ROS 2 way costs (issue 21):
`dct-sim run` (our tcu node in the data-driven lockstep) against `dct-sim run --tcu external
--tcu-style ros` with examples/ros_style_tcu.py (an rclpy node on the SingleThreadedExecutor, a
10 ms timer on sim time), the paper scenario, run in turns.

    .venv/bin/python benchmarks/ros_tcu.py [--runs 3] [--exchange-step S] [--tcu-period S]
                                           [--tcu-queue-depth N] [--clock-period S]

The example TCU is started once (long-lived, as a user's terminal) on a private domain; each run
is one whole `dct-sim run --quiet`. Per run it prints the steps, the lockstep's wall time (what
`dct-sim run` reports as wall_time_s: the plant's first to last state), steps/s, the whole
command's wall time, the CPU seconds of the command and its nodes (this process's reaped
children) and, for the ROS-style run, the TCU's CPU seconds during it (/proc) and the skew: at
each multiple of the TCU period, the step of the state the TCU computed its command from (the
example puts it in the command's ``step``; ActuatorOutput.command_step records the command
applied) behind the step it was for -- 0 when the TCU read the state of its timer's time;
``--tcu-queue-depth 1`` sends the state once (no copies) and shows what a TCU that has fallen
behind reads then. Then the medians and the ratios ros / ours. Every process started is stopped
at the end (by PID).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dct_sim import rosenv  # noqa: E402

DCT_SIM = str(Path(sys.executable).with_name("dct-sim"))


def cpu_of(pid: int) -> float:
    """utime + stime of a running process (s)."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def one_run(env: dict, extra: list[str], tcu_pid: int | None, period: float = 0.0) -> dict:
    with tempfile.TemporaryDirectory(prefix="dct-bench-ros-tcu-") as tmp:
        summary = Path(tmp) / "summary.json"
        cpu0, tcu0 = children_cpu(), (cpu_of(tcu_pid) if tcu_pid else 0.0)
        t0 = time.perf_counter()
        proc = subprocess.run([DCT_SIM, "run", "--quiet", *extra, "--out", str(Path(tmp) / "bag"),
                               "--summary-json", str(summary)], capture_output=True, text=True,
                              env=env)
        total = time.perf_counter() - t0
        if proc.returncode != 0:       # said, and left out of the figures (a loaded machine)
            print(f"  dct-sim run {' '.join(extra)} failed ({proc.returncode}): "
                  f"{(proc.stderr.strip().splitlines() or [''])[-1][:300]}", flush=True)
            return None
        s = json.loads(summary.read_text())
        skew = gate_skews(Path(tmp) / "bag", s["exchange_step_s"], period) if period else []
        steps = round(s["sim_time_s"] / s["exchange_step_s"]) + 1
        return {"steps": steps, "lockstep_s": s["wall_time_s"],
                "rate": steps / s["wall_time_s"], "command_s": total,
                "cpu_s": children_cpu() - cpu0,
                "tcu_cpu_s": (cpu_of(tcu_pid) - tcu0) if tcu_pid else 0.0, "tcu": s["tcu"],
                "skew": skew}


def gate_skews(bag: Path, h: float, period: float) -> list[int]:
    """Per multiple of the TCU period: its step minus the step of the state its command used."""
    from dct_sim.bags.reader import BagReader
    m, seen, out = round(period / h), set(), []
    for _, msg in BagReader(bag).decoded(("/dct/actuator/output",)):
        k = int(msg.step)
        if k > 0 and k % m == 0 and k not in seen and msg.command_valid:
            seen.add(k)
            out.append(k - int(msg.command_step))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--exchange-step", type=float, default=None)
    ap.add_argument("--tcu-period", type=float, default=None)
    ap.add_argument("--tcu-queue-depth", type=int, default=None)
    ap.add_argument("--clock-period", type=float, default=None)
    args = ap.parse_args()
    domain = rosenv.pick_quiet_domain_id()
    env = rosenv.ros_child_env(domain_id=domain)
    step = ["--exchange-step", repr(args.exchange_step)] if args.exchange_step else []
    ros = ["--tcu", "external", "--tcu-style", "ros", *step]
    if args.tcu_period:
        ros += ["--tcu-period", repr(args.tcu_period)]
    if args.tcu_queue_depth:
        ros += ["--tcu-queue-depth", str(args.tcu_queue_depth)]
    if args.clock_period:
        ros += ["--clock-period", repr(args.clock_period)]
    tcu = subprocess.Popen([sys.executable, str(ROOT / "examples" / "ros_style_tcu.py")],
                           env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, start_new_session=True)
    results: dict[str, list[dict]] = {"ours": [], "ros": []}
    try:
        print(f"ROS_DOMAIN_ID={domain}; {args.runs} rounds, ours then ros each round; "
              f"load average {os.getloadavg()[0]:.1f}", flush=True)
        print(f"{'run':<10}{'steps':>6}{'lockstep s':>11}{'steps/s':>9}{'command s':>10}"
              f"{'cpu s':>7}{'tcu cpu s':>10}", flush=True)
        for i in range(args.runs):
            for mode, extra, pid in (("ours", step, None), ("ros", ros, tcu.pid)):
                r = one_run(env, extra, pid, (args.tcu_period or 0.01) if pid else 0.0)
                if r is None:
                    continue
                results[mode].append(r)
                print(f"{mode} {i + 1:<5}{r['steps']:>6}{r['lockstep_s']:>11.3f}{r['rate']:>9.0f}"
                      f"{r['command_s']:>10.2f}{r['cpu_s']:>7.2f}{r['tcu_cpu_s']:>10.2f}"
                      + (f"   skew: max {max(r['skew'])} steps, {sum(1 for x in r['skew'] if x)}"
                         f" of {len(r['skew'])} periods late" if r["skew"] else ""), flush=True)
    finally:
        try:
            os.killpg(tcu.pid, signal.SIGTERM)
            tcu.wait(timeout=5)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(tcu.pid, signal.SIGKILL)
        rosenv.release_domain_id(domain)

    def med(mode, key):
        return statistics.median(r[key] for r in results[mode]) if results[mode] else math.nan
    print("medians:")
    for key, what in (("rate", "steps/s"), ("lockstep_s", "lockstep s"),
                      ("command_s", "whole command s"), ("cpu_s", "CPU s (command + nodes)")):
        print(f"  {what:<26} ours {med('ours', key):8.3f}   ros {med('ros', key):8.3f}   "
              f"ros/ours {med('ros', key) / med('ours', key):.2f}")
    print(f"  {'CPU s of the ROS-style TCU':<26} {med('ros', 'tcu_cpu_s'):8.3f} during its run")
    skews = [x for r in results["ros"] for x in r["skew"]]
    print(f"  skew over every period of every ros run: max {max(skews, default=0)} steps, "
          f"{sum(1 for x in skews if x)} of {len(skews)} periods read an older state")
    return 0


if __name__ == "__main__":
    sys.exit(main())
