"""HIL pacing: `dct-sim run --realtime` for 10 s of simulated time at a 1 kHz exchange step
(config/scenario_soak.yaml, exchange step 1 ms), with SCHED_FIFO and without, in the same run.

    .venv/bin/python benchmarks/realtime.py [--seconds 10] [--priority 50] [--runs 1]
                                            [--modes separate,compose]

For each mode it prints the periods, the late ones (a period is late when the plant has its
state for the next exchange step later than that step's wall-clock deadline t_0 + k H) as a
count and share, and the lateness p50 / p99 / max, from the run's summary. Target (issue 9):
fewer than 1 % late periods and p99 under 0.5 ms with SCHED_FIFO. Without the privilege
SCHED_FIFO needs (root, CAP_SYS_NICE), that mode is reported as not run. ``--modes``: every
node its own process (separate, the default) and/or all in one process (compose: `dct-sim run
--compose`), each mode with both schedulers, in turn.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def one(seconds: float, fifo: int | None, compose: bool = False) -> dict | str:
    dct_sim = str(Path(sys.executable).parent / "dct-sim")
    with tempfile.TemporaryDirectory(prefix="dct-bench-rt-") as tmp:
        summary = Path(tmp) / "s.json"
        argv = [dct_sim, "run", "--quiet", "--realtime", "--config",
                str(ROOT / "config" / "scenario_soak.yaml"), "--exchange-step", "0.001",
                "--out", str(Path(tmp) / "bag"), "--summary-json", str(summary)]
        if fifo is not None:
            argv += ["--sched-fifo", str(fifo)]
        if compose:
            argv += ["--compose"]
        env = dict(os.environ)
        # the soak scenario runs 10 s; a shorter one: end it earlier through a copy
        if seconds != 10.0:
            import yaml
            cfg = yaml.safe_load((ROOT / "config" / "scenario_soak.yaml").read_text())
            cfg["scenario"]["end_time_s"] = cfg["scenario"]["end_after_lockup_s"] = seconds
            cfg["include"] = {k: str(ROOT / "config" / v) for k, v in cfg["include"].items()}
            short = ROOT / "config" / f".bench_realtime_{os.getpid()}.yaml"
            short.write_text(yaml.safe_dump(cfg))
            argv[argv.index(str(ROOT / "config" / "scenario_soak.yaml"))] = str(short)
        try:
            proc = subprocess.run(argv, capture_output=True, text=True, env=env)
        finally:
            if seconds != 10.0:
                short.unlink(missing_ok=True)
        if proc.returncode != 0:
            return (proc.stderr.strip().splitlines() or ["failed"])[-1]
        return json.loads(summary.read_text())["realtime"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--priority", type=int, default=50)
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--modes", default="separate", metavar="LIST",
                    help="comma-separated: separate, compose (default: separate)")
    args = ap.parse_args()
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if not modes or any(m not in ("separate", "compose") for m in modes):
        print(f"realtime.py: --modes {args.modes}: expected a list of separate, compose",
              file=sys.stderr)
        return 2
    print(f"real-time benchmark: {args.seconds:g} s simulated at 1 kHz, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f}", flush=True)
    for i in range(args.runs):
        for mode, label, fifo in [(m, f"{m}, {lab}", f) for m in modes for lab, f in
                                  (("SCHED_FIFO", args.priority), ("default scheduler", None))]:
            rt = one(args.seconds, fifo, mode == "compose")
            if isinstance(rt, str):
                print(f"run {i + 1}, {label}: not run ({rt})", flush=True)
                continue
            n, late = max(rt["periods"], 1), rt["late_periods"]
            ok = late / n < 0.01 and rt["lateness_p99_s"] < 5e-4
            print(f"run {i + 1}, {label}: {late} of {n} periods late ({100 * late / n:.2f} %), "
                  f"lateness p50 {rt['lateness_p50_s'] * 1e3:.3f} ms, p99 "
                  f"{rt['lateness_p99_s'] * 1e3:.3f} ms, max {rt['lateness_max_s'] * 1e3:.3f} ms"
                  + (f"  (target < 1 % and p99 < 0.5 ms: {'met' if ok else 'NOT met'})"
                     if fifo is not None else ""), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
