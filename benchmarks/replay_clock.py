"""What `dct-sim replay --clock-rate HZ` costs against /clock at every recorded time.

    .venv/bin/python benchmarks/replay_clock.py [--runs 3] [--seconds 0.2] [--rate 0.2]
                                                [--rates 0,50,1000]

Writes a synthetic bag (``dct_sim.bags.synthetic``: ``--seconds`` of 0.1 ms steps, four data
topics), then replays it at ``--rate`` with each ``--clock-rate`` in turn (0: a /clock at every
recorded time, the default: 10,000 a second of recorded time), ``--runs`` times each, in turns, on a private
``ROS_DOMAIN_ID`` with localhost discovery and no subscriber. Prints per clock rate the median
CPU seconds of the replay process (user + system, ``os.wait4``), its wall seconds and the /clock
count it reports, and the CPU ratio against rate 0 from the same call.
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from dct_sim import rosenv  # noqa: E402


def replay_once(dct_sim: str, bag: Path, rate: float, clock_rate: float,
                env: dict) -> tuple[float, float, int]:
    t0 = time.monotonic()
    proc = subprocess.Popen([dct_sim, "replay", str(bag), "--rate", repr(rate),
                             "--clock-rate", repr(clock_rate)], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, env=env, text=True)
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        raise SystemExit(f"replay_clock.py: dct-sim replay exited {proc.returncode}: {out}")
    m = re.search(r"(\d+) /clock", out)
    return usage.ru_utime + usage.ru_stime, wall, int(m.group(1)) if m else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="CPU of dct-sim replay with /clock at a set rate "
                                             "against /clock at every recorded time")
    ap.add_argument("--runs", type=int, default=3, help="replays per clock rate (default 3)")
    ap.add_argument("--seconds", type=float, default=0.2, help="recorded time (default 0.2 s)")
    ap.add_argument("--rate", type=float, default=0.2,
                    help="playback rate (default 0.2: 40,000 recorded messages a second at "
                         "rate 1 is more than one Python process publishes)")
    ap.add_argument("--rates", default="0,50,1000",
                    help="clock rates in Hz, comma-separated (default 0,50,1000; 0: every time)")
    ap.add_argument("--dct-sim", default=str(Path(sys.executable).with_name("dct-sim")))
    args = ap.parse_args(argv)
    rates = [float(r) for r in args.rates.split(",")]
    if args.runs < 1 or args.seconds <= 0 or any(r < 0 for r in rates):
        ap.error("--runs >= 1, --seconds > 0 and rates >= 0")
    from dct_sim.bags.synthetic import SyntheticSpec, write_synthetic_bag
    env = rosenv.ros_child_env()
    domain = rosenv.pick_quiet_domain_id()            # held (locked) by this process
    env["ROS_DOMAIN_ID"] = str(domain)
    with tempfile.TemporaryDirectory(prefix="replay_clock-") as tmp:
        bag = Path(tmp) / "bag"
        write_synthetic_bag(bag, SyntheticSpec(duration_s=args.seconds))
        print(f"replay of {args.seconds:g} s (0.1 ms steps) at rate {args.rate:g} on ROS_DOMAIN_ID={domain}, "
              f"{args.runs} runs per clock rate in turns; load average {os.getloadavg()[0]:.1f}",
              flush=True)
        got: dict[float, list[tuple[float, float, int]]] = {r: [] for r in rates}
        for _ in range(args.runs):
            for r in rates:
                got[r].append(replay_once(args.dct_sim, bag, args.rate, r, env))
    base = statistics.median(c for c, _, _ in got[rates[0]])
    for r in rates:
        cpu = statistics.median(c for c, _, _ in got[r])
        wall = statistics.median(w for _, w, _ in got[r])
        clocks = got[r][-1][2]
        label = "every recorded time" if r == 0 else f"{r:g} Hz"
        print(f"/clock {label:>20}: CPU {cpu:.2f} s (x{cpu / base:.2f} of the first), wall "
              f"{wall:.2f} s, {clocks} /clock", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
