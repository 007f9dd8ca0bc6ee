"""What `dct-sim run --clock-rate HZ` costs against sim_clock's /clock every 0.5 s.

    .venv/bin/python benchmarks/run_clock.py [--runs 3] [--rates 0,100,1000] [--exchange-step S]

Runs the default scenario with each clock rate in turn (0: no --clock-rate, the default),
``--runs`` times each, in turns (``dct-sim run --quiet --force``, each on its own private
``ROS_DOMAIN_ID`` with localhost discovery). Prints per clock rate the median stepping wall time
(the summary's ``wall_time_s``) and real-time factor, the /clock messages in the bag, their rate
of wall time (as the recorder received them), and the wall ratio against the first rate from
the same call.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def run_once(dct_sim: str, out: Path, rate: float, extra: list[str]) -> tuple[float, float, int, float]:
    summary = out.with_suffix(".json")
    argv = [dct_sim, "run", "--quiet", "--force", "--out", str(out), "--summary-json",
            str(summary), *extra] + (["--clock-rate", repr(rate)] if rate > 0 else [])
    proc = subprocess.run(argv, capture_output=True, text=True, stdin=subprocess.DEVNULL)
    if proc.returncode != 0:
        raise SystemExit(f"run_clock.py: {' '.join(argv)} exited {proc.returncode}: "
                         f"{proc.stderr.strip().splitlines()[-1:]}")
    s = json.loads(summary.read_text())
    from dct_sim import topics as T
    from dct_sim.bags.reader import BagReader
    walls = [m.publish_time_ns for m in BagReader(out).messages([T.CLOCK])][1:-1]
    hz = (len(walls) - 1) / ((walls[-1] - walls[0]) * 1e-9) if len(walls) > 2 else 0.0
    return s["wall_time_s"], s["sim_time_s"], len(walls) + 2, hz


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="stepping wall time of dct-sim run with /clock at a "
                                             "set wall rate against the default /clock")
    ap.add_argument("--runs", type=int, default=3, help="runs per clock rate (default 3)")
    ap.add_argument("--rates", default="0,100,1000",
                    help="clock rates in Hz, comma-separated (default 0,100,1000; 0: the default "
                         "/clock, sim_clock's every 0.5 s)")
    ap.add_argument("--exchange-step", type=float, default=None, metavar="S")
    ap.add_argument("--dct-sim", default=str(Path(sys.executable).with_name("dct-sim")))
    args = ap.parse_args(argv)
    try:
        rates = [float(r) for r in args.rates.split(",")]
    except ValueError:
        ap.error(f"--rates {args.rates!r}: expected numbers separated by commas")
    if args.runs < 1 or any(r < 0 for r in rates):
        ap.error("--runs >= 1 and rates >= 0")
    extra = [] if args.exchange_step is None else ["--exchange-step", repr(args.exchange_step)]
    print(f"dct-sim run (default scenario{', ' + ' '.join(extra) if extra else ''}), "
          f"{args.runs} runs per clock rate in turns; load average {os.getloadavg()[0]:.1f}",
          flush=True)
    got: dict[float, list] = {r: [] for r in rates}
    with tempfile.TemporaryDirectory(prefix="run_clock-") as tmp:
        for i in range(args.runs):
            for r in rates:
                got[r].append(run_once(args.dct_sim, Path(tmp) / f"r{i}_{r:g}", r, extra))
    base = statistics.median(w for w, *_ in got[rates[0]])
    for r in rates:
        wall = statistics.median(w for w, *_ in got[r])
        sim = got[r][0][1]
        clocks = statistics.median(c for _, _, c, _ in got[r])
        hz = statistics.median(h for *_, h in got[r])
        label = "default (0.5 s)" if r == 0 else f"{r:g} Hz"
        print(f"/clock {label:>16}: stepping {wall:.3f} s (x{wall / base:.2f} of the first), "
              f"RTF {sim / wall:.2f}, {clocks:.0f} /clock in the bag"
              + (f", {hz:.1f} Hz of wall time" if r else ""), flush=True)
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
