"""`dct-sim run` beside CPU load: does every run complete, equal to the monolith?

    .venv/bin/python benchmarks/under_load.py [--runs N] [--exchange-step S] [--engine E]

Starts one busy-loop process per core (``--burners``, default 2: this machine's cores), then
runs N ``dct-sim run --quiet --force`` one after another beside them, each on its own private
``ROS_DOMAIN_ID`` (``dct-sim run`` picks a free one) with localhost discovery. For each run it
prints whether it completed (exit 0) with a summary equal to the monolith's
(``dct_sim.cosim.simulate`` at the same exchange step: events, peaks, every field but the wall
time and the TCU label, as ``test/test_run.py`` compares), its real-time factor (simulated time /
the run's ``wall_time_s``) and, when it failed, its failure line. Last line:
``K of N completed equal to the monolith, none stalled`` (or how many stalled).
Exit 0 when all N did. The busy loops are started and ended by their PID, also on failure or
Ctrl-C; a run that hangs past ``--timeout`` is interrupted (SIGINT, then SIGKILL).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from dct_sim import rosenv  # noqa: E402

RUN_ONLY = ("wall_time_s", "tcu")        # what only a distributed run says (timing, who drove it)
BUSY_LOOP = "while True: pass"


def comparable(summary: dict) -> dict:
    """A summary without what only a distributed run says, JSON-normalised."""
    return json.loads(json.dumps({k: v for k, v in summary.items() if k not in RUN_ONLY}))


def reference_summary(engine: str | None, exchange_step_s: float | None,
                      config: str | None) -> dict:
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate
    cfg = load_config(config)
    return comparable(simulate(cfg, engine or cfg.scenario.engine_model, exchange_step_s).summary())


def start_burners(count: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", BUSY_LOOP], stdin=subprocess.DEVNULL)
            for _ in range(count)]


def stop(procs: list[subprocess.Popen]) -> None:
    """End the processes we started, by PID."""
    for p in procs:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
    for p in procs:
        p.wait()


def run_env() -> dict[str, str]:
    """Localhost discovery; no ROS_DOMAIN_ID, so that `dct-sim run` takes a private one."""
    env = rosenv.ros_child_env()
    env.pop("ROS_DOMAIN_ID", None)
    return env


def run_once(dct_sim: str, out: Path, extra: list[str], timeout_s: float) -> tuple[int, str, dict | None]:
    """One `dct-sim run`: (exit code, stderr, summary or None)."""
    summary = out.with_suffix(".json")
    summary.unlink(missing_ok=True)
    proc = subprocess.Popen([dct_sim, "run", "--quiet", "--force", "--out", str(out),
                             "--summary-json", str(summary), *extra],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=run_env())
    try:
        _, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)              # `dct-sim run` stops every node it started
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        err = f"timed out after {timeout_s:g} s\n{err}"
    got = json.loads(summary.read_text()) if proc.returncode == 0 and summary.is_file() else None
    return proc.returncode, err, got


def failure_line(stderr: str) -> str:
    lines = [x for x in stderr.splitlines() if "failed" in x or "stalled" in x or "timed out" in x]
    return (lines or [x for x in stderr.splitlines() if x.strip()][-1:] or ["(no output)"])[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description="dct-sim run N times beside busy-loop processes: completed, equal to the "
                    "monolith, RTF of each")
    ap.add_argument("--runs", type=int, default=10, help="runs, one after another (default 10)")
    ap.add_argument("--burners", type=int, default=2,
                    help="busy-loop processes beside the runs (default 2: one per core here)")
    ap.add_argument("--exchange-step", type=float, default=None, metavar="S",
                    help="exchange step of every run (default: the scenario's)")
    ap.add_argument("--engine", choices=("mean", "harmonic"), default=None)
    ap.add_argument("--config", default=None, help="scenario file (default: the paper's)")
    ap.add_argument("--timeout", type=float, default=300.0, metavar="S",
                    help="a run still going after this long is interrupted (default 300 s)")
    ap.add_argument("--out", default=None, help="directory for the bags (default: a temporary one)")
    ap.add_argument("--dct-sim", default=str(Path(sys.executable).with_name("dct-sim")),
                    help="the dct-sim command (default: the one beside this Python)")
    args = ap.parse_args(argv)
    if args.runs < 1 or args.burners < 0:
        ap.error("--runs must be at least 1 and --burners at least 0")
    extra = []
    if args.exchange_step is not None:
        extra += ["--exchange-step", repr(args.exchange_step)]
    if args.engine:
        extra += ["--engine", args.engine]
    if args.config:
        extra += ["--config", args.config]
    ref = reference_summary(args.engine, args.exchange_step, args.config)
    tmp = None if args.out else tempfile.TemporaryDirectory(prefix="under_load-")
    out_dir = Path(args.out or tmp.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    print(f"{args.runs} runs of dct-sim run {' '.join(extra)} beside {args.burners} busy loops; "
          f"load average before: {os.getloadavg()[0]:.1f}", flush=True)
    burners = start_burners(args.burners)
    good = stalled = recovered = 0
    try:
        for i in range(1, args.runs + 1):
            t0 = time.monotonic()
            code, err, got = run_once(args.dct_sim, out_dir / f"run_{i}", extra, args.timeout)
            took = time.monotonic() - t0
            again = [x for x in err.splitlines() if "again, once" in x]
            recovered += bool(again)
            if again:                  # a restart in start-up (a crash, a one-sided discovery)
                print(f"run {i}: {again[0]}", flush=True)
            if got is not None and comparable(got) == ref:
                good += 1
                rtf = got["sim_time_s"] / got["wall_time_s"] if got.get("wall_time_s") else 0.0
                print(f"run {i}: completed, equal to the monolith, RTF {rtf:.2f} "
                      f"(command {took:.1f} s)", flush=True)
                continue
            stalled += "stalled" in err or "timed out" in err
            what = "completed but DIFFERS from the monolith" if got is not None else \
                f"FAILED (exit {code})"
            print(f"run {i}: {what} (command {took:.1f} s): {failure_line(err)}", flush=True)
    finally:
        stop(burners)
        if tmp is not None:
            tmp.cleanup()
    print(f"{good} of {args.runs} completed equal to the monolith, "
          + ("none stalled" if not stalled else f"{stalled} stalled")
          + f"; {recovered} with a node started again in start-up; load average after: "
          f"{os.getloadavg()[0]:.1f}", flush=True)
    return 0 if good == args.runs else 1


if __name__ == "__main__":
    sys.exit(main())
