"""Lockstep steps per second with 5 participants: engine, actuator, plant, tcu and the recorder
(the fifth subscriber: it takes every data message and acknowledges each step), physics off
and on, over real DDS between real processes.

    .venv/bin/python benchmarks/lockstep.py [--steps 2000] [--runs 3] [--fifth recorder|none]
                                            [--profile DIR]

Physics off: every node runs with ``-p physics:=false`` (same messages, same handshake, the
physics step skipped). Physics on: the paper's scenario, cut at ``--steps`` steps by
``scenario.end_time_s``. The nodes are started once per mode (long-lived, as in a user's
terminals); each run is one ``sim_clock`` process, and the rate is the one it reports (steps
over the wall time from tick 0 to the last acknowledgement, start-up excluded).
``--profile DIR``: py-spy (if installed, $PY_SPY or on PATH) records every node of the physics-on
runs into DIR/<node>.txt (top functions).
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


def start(name: str, params: list[str], env: dict, log_dir: Path, profile: Path | None = None):
    argv = [str(rosenv.node_executable(name, env)), "--ros-args"]
    for p in params:
        argv += ["-p", p]
    if profile is not None:
        spy = os.environ.get("PY_SPY") or shutil.which("py-spy")
        if spy:
            argv = [spy, "record", "--format", "raw", "--rate", "200", "-o",
                    str(profile / f"{name}.raw"), "--"] + argv
    log = open(log_dir / f"{name}.log", "wb")
    return subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)


def stop(procs: list[subprocess.Popen]) -> None:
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
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def mode(physics: bool, steps: int, runs: int, fifth: str, env: dict, work: Path,
         profile: Path | None) -> list[float]:
    h = 1e-4
    off = [] if physics else ["physics:=false"]
    participants = ["engine", "actuator", "plant", "tcu"] + ([fifth] if fifth != "none" else [])
    nodes = [start(n, off, env, work, profile) for n in participants[:4]]
    if fifth == "recorder":
        nodes.append(start("recorder", [f"bag_path:={work / ('bag-' + str(physics))}",
                                        "after_final:=continue", "compression:=none"], env, work,
                           profile))
    rates = []
    try:
        for i in range(runs):
            params = ["participants:=[" + ",".join(participants) + "]",
                      f"scenario.end_time_s:={(steps - 0.5) * h!r}",
                      "scenario.end_after_lockup_s:=1.0"]
            clock = start("sim_clock", params, env, work)
            clock.wait(timeout=600)
            text = (work / "sim_clock.log").read_text()
            m = RATE.search(text)
            if clock.returncode != 0 or not m:
                raise SystemExit(f"sim_clock failed ({clock.returncode}):\n{text}")
            rates.append(float(m.group(1)) / float(m.group(2)))
            print(f"  physics {'on ' if physics else 'off'} run {i + 1}: {m.group(1)} steps in "
                  f"{m.group(2)} s = {rates[-1]:.0f} steps/s", flush=True)
    finally:
        stop(nodes)
    return rates


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--fifth", choices=("recorder", "none"), default="recorder")
    ap.add_argument("--profile", type=Path, default=None)
    ap.add_argument("--only", choices=("on", "off"), default=None)
    args = ap.parse_args()
    domain = rosenv.pick_free_domain_id()
    env = rosenv.ros_child_env(domain_id=domain)
    work = Path(tempfile.mkdtemp(prefix="dct-bench-lockstep-"))
    if args.profile:
        args.profile.mkdir(parents=True, exist_ok=True)
    print(f"lockstep benchmark: {4 + (args.fifth != 'none')} participants "
          f"({'engine, actuator, plant, tcu' + (', ' + args.fifth if args.fifth != 'none' else '')})"
          f", {args.steps} steps per run, {os.cpu_count()} CPUs, ROS_DOMAIN_ID={domain}, "
          f"load average {os.getloadavg()[0]:.2f}", flush=True)
    results = {}
    for physics in (False, True):
        if args.only and args.only != ("on" if physics else "off"):
            continue
        results[physics] = mode(physics, args.steps, args.runs, args.fifth, env, work,
                                args.profile if physics else None)
    for physics, rates in results.items():
        print(f"physics {'on ' if physics else 'off'}: best {max(rates):.0f} steps/s, "
              f"median {sorted(rates)[len(rates) // 2]:.0f} steps/s over {len(rates)} runs")
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
