"""Wall time of the distributed paper scenario (`dct-sim run`, every node its own process)
against the monolithic master (`dct_sim.cosim.simulate`), in the same run, same exchange step.

    .venv/bin/python benchmarks/scenario.py [--engine mean|harmonic] [--exchange-step S]
                                            [--runs 3] [--vs OTHER/.venv/bin/dct-sim]
                                            [--modes separate,compose]

Per run it prints the monolith's wall time, the distributed run's lockstep part (what `dct-sim
run` reports as wall_time_s: START to DONE), its real-time factor (simulated / wall time), the
ratio to the monolith, and the whole command's wall time; then the medians against the targets
(issue 9): real-time factor >= 1, at most 2x the monolith, whole command <= 4 s.
``--vs``: another installation's `dct-sim` (e.g. a checkout of the version before a change)
run alternately with this one at its own default step, the ratio printed per pair.
``--modes separate,compose``: each round runs `dct-sim run` once per mode, in turn (separate:
every node its own process; compose: `--compose`, every node in one process), and the medians
are printed per mode against issue 17's targets (lockstep real-time factor >= 1.5 separate,
>= 3 composed; whole command <= 3 s).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def clean_env() -> dict:
    """Our environment without what this installation's ROS wheels put in it (library and
    ament paths, the bootstrapper's flag): another installation must find its own."""
    drop = {"LD_LIBRARY_PATH", "AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH", "PYTHONPATH",
            "VIRTUAL_ENV", "_ROS_WHEELS_BOOTSTRAP_COMPLETE"}
    return {k: v for k, v in os.environ.items() if k not in drop}


def run_command(dct_sim: str, engine: str, step: list[str], env=None) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory(prefix="dct-bench-scenario-") as tmp:
        summary = Path(tmp) / "summary.json"
        t0 = time.perf_counter()
        proc = subprocess.run([dct_sim, "run", "--quiet", "--engine", engine, *step,
                               "--out", str(Path(tmp) / "bag"), "--summary-json", str(summary)],
                              capture_output=True, text=True, env=env)
        total = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"{dct_sim} run failed ({proc.returncode}):\n{proc.stdout}{proc.stderr}")
        return total, json.loads(summary.read_text())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--engine", choices=("mean", "harmonic"), default="mean")
    ap.add_argument("--exchange-step", dest="step", type=float, default=None)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--node-start", choices=("exec", "fork"), default=None,
                    help="passed to dct-sim run (default: its own default, exec)")
    ap.add_argument("--vs", default=None, metavar="DCT_SIM",
                    help="another dct-sim executable to run alternately (its own defaults)")
    ap.add_argument("--modes", default=None, metavar="LIST",
                    help="comma-separated: separate, compose (one run of each per round, in turn)")
    args = ap.parse_args()
    if args.modes:
        return compare_modes(args)
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate
    config = load_config()
    h = args.step or config.scenario.exchange_step_s
    dct_sim = str(Path(sys.executable).parent / "dct-sim")
    print(f"scenario benchmark: engine {args.engine}, exchange step {h:g} s, {os.cpu_count()} "
          f"CPUs, load average {os.getloadavg()[0]:.2f}", flush=True)
    rtf, ratio, whole, vs_ratio = [], [], [], []
    for i in range(args.runs):
        mono = simulate(config, args.engine, h)
        steps, sim_s = len(mono.series), float(mono.series["time_s"][-1])
        start = ["--node-start", args.node_start] if args.node_start else []
        total, dist = run_command(dct_sim, args.engine, ["--exchange-step", repr(h), *start])
        same = {k: v for k, v in dist.items() if k not in ("wall_time_s", "tcu")} == json.loads(
            json.dumps({k: v for k, v in mono.summary().items() if k != "wall_time_s"}))
        rtf.append(sim_s / dist["wall_time_s"])
        ratio.append(dist["wall_time_s"] / mono.wall_time_s)
        whole.append(total)
        line = (f"run {i + 1}: {steps} steps, {sim_s * 1e3:.1f} ms simulated; monolithic "
                f"{mono.wall_time_s:.3f} s; distributed lockstep {dist['wall_time_s']:.3f} s "
                f"(real-time factor {rtf[-1]:.2f}, {ratio[-1]:.2f}x the monolith, "
                f"{steps / dist['wall_time_s']:.0f} steps/s); whole `dct-sim run` {total:.2f} s; "
                f"summaries equal: {same}")
        if args.vs:
            other, odist = run_command(args.vs, args.engine, [], clean_env())
            vs_ratio.append(other / total)
            line += (f"\n       --vs {args.vs}: whole command {other:.2f} s, lockstep "
                     f"{odist['wall_time_s']:.3f} s for {odist['sim_time_s'] * 1e3:.1f} ms "
                     f"(real-time factor {odist['sim_time_s'] / odist['wall_time_s']:.3f}); "
                     f"whole-command ratio other/this {vs_ratio[-1]:.2f}")
        print(line, flush=True)
    med = statistics.median
    print(f"median: real-time factor {med(rtf):.2f} (target >= 1: "
          f"{'met' if med(rtf) >= 1 else 'NOT met'}), {med(ratio):.2f}x the monolith (target "
          f"<= 2: {'met' if med(ratio) <= 2 else 'NOT met'}), whole command {med(whole):.2f} s "
          f"(target <= 4 s: {'met' if med(whole) <= 4 else 'NOT met'})"
          + (f"; whole command other/this {med(vs_ratio):.2f}" if vs_ratio else ""))
    return 0


MODE_ARGS = {"separate": [], "compose": ["--compose"]}
MODE_TARGET_RTF = {"separate": 1.5, "compose": 3.0}


def compare_modes(args) -> int:
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    bad = [m for m in modes if m not in MODE_ARGS]
    if bad or not modes:
        print(f"scenario.py: --modes {args.modes}: expected a list of "
              f"{', '.join(MODE_ARGS)}", file=sys.stderr)
        return 2
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate
    config = load_config()
    h = args.step or config.scenario.exchange_step_s
    dct_sim = str(Path(sys.executable).parent / "dct-sim")
    mono = simulate(config, args.engine, h)
    steps, sim_s = len(mono.series), float(mono.series["time_s"][-1])
    ref = json.loads(json.dumps({k: v for k, v in mono.summary().items() if k != "wall_time_s"}))
    print(f"scenario benchmark: engine {args.engine}, exchange step {h:g} s ({steps} steps, "
          f"{sim_s * 1e3:.1f} ms), modes {', '.join(modes)} in turn, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f}; monolith {mono.wall_time_s:.3f} s", flush=True)
    got: dict = {m: {"rtf": [], "whole": []} for m in modes}
    for i in range(args.runs):
        for m in modes:
            total, dist = run_command(dct_sim, args.engine,
                                      ["--exchange-step", repr(h), *MODE_ARGS[m]])
            same = {k: v for k, v in dist.items() if k not in ("wall_time_s", "tcu")} == ref
            got[m]["rtf"].append(sim_s / dist["wall_time_s"])
            got[m]["whole"].append(total)
            print(f"round {i + 1} {m:8s}: lockstep {dist['wall_time_s']:.3f} s (real-time "
                  f"factor {got[m]['rtf'][-1]:.2f}, {steps / dist['wall_time_s']:.0f} steps/s); "
                  f"whole command {total:.2f} s; summary equal to the monolith: {same}",
                  flush=True)
    med = statistics.median
    for m in modes:
        r, w = med(got[m]["rtf"]), med(got[m]["whole"])
        print(f"median {m:8s}: real-time factor {r:.2f} (min {min(got[m]['rtf']):.2f}, max "
              f"{max(got[m]['rtf']):.2f}; target >= {MODE_TARGET_RTF[m]:g}: "
              f"{'met' if r >= MODE_TARGET_RTF[m] else 'NOT met'}), whole command {w:.2f} s "
              f"(target <= 3 s: {'met' if w <= 3 else 'NOT met'})")
    if len(modes) > 1:
        a, b = modes[0], modes[1]
        print(f"{b} / {a}: real-time factor x{med(got[b]['rtf']) / med(got[a]['rtf']):.2f}, "
              f"whole command x{med(got[b]['whole']) / med(got[a]['whole']):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
