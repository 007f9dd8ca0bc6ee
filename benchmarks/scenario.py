"""Wall time of the distributed reference scenario (`dct-sim run`, every node its own process)
against the monolithic master (`dct_sim.cosim.simulate`), in the same run, same macro step.

    .venv/bin/python benchmarks/scenario.py [--engine mean|harmonic] [--macro-step S] [--runs 1]

Prints both wall times and their ratio twice: for the lockstep run alone (tick 0 to the last
acknowledgement, what `dct-sim run` reports as wall_time_s) and for the whole command
(process start-up, discovery, bag and summary included). Target: within 5x.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--engine", choices=("mean", "harmonic"), default="mean")
    ap.add_argument("--macro-step", type=float, default=None)
    ap.add_argument("--runs", type=int, default=1)
    args = ap.parse_args()
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate
    config = load_config()
    h = args.macro_step or config.scenario.macro_step_s
    dct_sim = str(Path(sys.executable).parent / "dct-sim")
    print(f"scenario benchmark: engine {args.engine}, macro step {h:g} s, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f}")
    for i in range(args.runs):
        mono = simulate(config, args.engine, h)
        steps = len(mono.series)
        with tempfile.TemporaryDirectory(prefix="dct-bench-scenario-") as tmp:
            summary = Path(tmp) / "summary.json"
            t0 = time.perf_counter()
            proc = subprocess.run([dct_sim, "run", "--quiet", "--engine", args.engine,
                                   "--macro-step", repr(h), "--out", str(Path(tmp) / "bag"),
                                   "--summary-json", str(summary)],
                                  capture_output=True, text=True)
            total = time.perf_counter() - t0
            if proc.returncode != 0:
                print(proc.stdout + proc.stderr)
                return 1
            dist = json.loads(summary.read_text())
        same = {k: v for k, v in dist.items() if k != "wall_time_s"} == json.loads(json.dumps(
            {k: v for k, v in mono.summary().items() if k != "wall_time_s"}))
        print(f"run {i + 1}: {steps} steps; monolithic {mono.wall_time_s:.3f} s; distributed "
              f"lockstep {dist['wall_time_s']:.3f} s ({dist['wall_time_s'] / mono.wall_time_s:.1f}x, "
              f"{steps / dist['wall_time_s']:.0f} steps/s), whole `dct-sim run` {total:.2f} s "
              f"({total / mono.wall_time_s:.1f}x); summaries equal: {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
