"""Wall time of a 1,000-point `dct-sim sweep` of the paper scenario, and the speed-up from 1 to
2 local workers (target: 1,000 points in under 2 minutes on a 2-core machine).

    .venv/bin/python benchmarks/sweep.py [--points 1000] [--speedup-points 200] [--engine mean]

Each figure is one run of the real command line (`dct-sim sweep ... --workers N --quiet`) in a
fresh output directory, so process start-up, the worker pool, writing rows.jsonl, CSV, Parquet
and the plots are all inside the wall time. The study: crank angle (40 values over a turn)
x throttle (the rest of the points, 0.2..1.0). The speed-up is measured in the same run, on a
smaller study (``--speedup-points``) run with 1 worker and with 2 in turn (``--repeat`` times
each, interleaved so that a change of load hits both; the best of each), without plots.
The machine's load at the start is printed: other work on the cores slows every figure. The
CPU time of the command and its workers (getrusage of the children) is printed beside each wall
time: it does not grow with other load, and CPU / workers is the wall time on idle cores.
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DCT_SIM = Path(sys.executable).parent / "dct-sim"


def study(points: int) -> list[str]:
    crank = 40 if points >= 40 and points % 40 == 0 else 1
    return ["--param", f"scenario.initial_crank_angle_rad=0:6.2832:{crank}",
            "--param", f"scenario.throttle=0.2:1.0:{points // crank}"]


def timed_sweep(out: Path, points: int, workers: int, engine: str, plots: bool) -> float:
    argv = [str(DCT_SIM), "sweep", *study(points), "--engine", engine, "--workers", str(workers),
            "--out", str(out), "--quiet"] + ([] if plots else ["--no-plots"])
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(argv, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        sys.exit(f"benchmark: {' '.join(argv)} failed ({p.returncode}): {p.stderr.strip()}")
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    print(f"    {p.stdout.strip()}")
    print(f"    wall {wall:.1f} s, CPU {cpu:.1f} s (command + workers: {cpu / points * 1e3:.0f} ms "
          f"a point; on {workers} idle cores the wall would be about {cpu / workers:.0f} s)")
    return wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="dct-sim sweep: 1,000 points wall time, 1 -> 2 workers")
    ap.add_argument("--points", type=int, default=1000)
    ap.add_argument("--speedup-points", type=int, default=120)
    ap.add_argument("--repeat", type=int, default=2,
                    help="runs of each worker count for the speed-up (the best is taken)")
    ap.add_argument("--engine", choices=("mean", "harmonic"), default="mean")
    args = ap.parse_args(argv)
    cores = len(os.sched_getaffinity(0))
    print(f"cores {cores}, load average at start {os.getloadavg()[0]:.2f} "
          f"(other processes on the cores slow every figure)")
    with tempfile.TemporaryDirectory(prefix="dct-sweep-bench-") as tmp:
        tmp = Path(tmp)
        print(f"{args.points}-point sweep, {args.engine} engine, 2 workers, with plots:")
        wall = timed_sweep(tmp / "full", args.points, 2, args.engine, plots=True)
        verdict = "under" if wall < 120 else "OVER"
        print(f"  wall {wall:.1f} s ({args.points / wall:.1f} points/s): {verdict} the 120 s target")
        n = args.speedup_points
        print(f"speed-up on {n} points (no plots), 1 and 2 workers in turn, {args.repeat} times:")
        walls: dict[int, list[float]] = {1: [], 2: []}
        for i in range(args.repeat):
            for workers in (1, 2):                 # interleaved: a load change hits both
                walls[workers].append(timed_sweep(tmp / f"w{workers}-{i}", n, workers,
                                                  args.engine, plots=False))
        t1, t2 = min(walls[1]), min(walls[2])
        print(f"  best of {args.repeat}: 1 worker {t1:.1f} s, 2 workers {t2:.1f} s: "
              f"speed-up {t1 / t2:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
