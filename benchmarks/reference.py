"""Wall time and real-time factor of the monolithic reference scenario.

    .venv/bin/python benchmarks/reference.py [--repeat N]

For both engines at the default steps and at the halved steps of the convergence study
(tools/validate.py). Real-time factor = simulated time / wall time (target >= 1). Each figure
is the best of N runs in this process, so machine noise inflates none of them; the process CPU
time of the same run is printed beside it (less sensitive to other load on a shared machine).
Config loading is timed separately; model construction (matrix exponentials, engine tables) is
inside the wall time.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from dct_sim.config import load_config  # noqa: E402
from dct_sim.cosim import simulate  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="monolithic reference: wall time and real-time factor")
    ap.add_argument("--repeat", type=int, default=3, help="runs per case; the best is reported")
    ap.add_argument("--config", default=None)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    cfg = load_config(args.config)
    t_load = time.perf_counter() - t0
    sc = cfg.scenario
    cases = []
    for factor in (1.0, 0.5):
        c = cfg.replace_scenario(macro_step_s=sc.macro_step_s * factor,
                                 plant_max_sub_step_s=sc.plant_max_sub_step_s * factor)
        c = dataclasses.replace(c, hydraulics=dataclasses.replace(
            c.hydraulics, sub_step_s=cfg.hydraulics.sub_step_s * factor))
        cases += [(engine, c) for engine in ("mean", "harmonic")]
    print(f"config load {t_load * 1e3:.0f} ms")
    print(f"{'engine':9s} {'macro step':>10s} {'sub-step':>9s} {'sim (s)':>8s} {'wall (s)':>9s} "
          f"{'RTF':>6s} {'cpu (s)':>8s} {'RTF cpu':>8s} {'steps/s':>8s}")
    for engine, c in cases:
        best, best_cpu = None, None
        for _ in range(args.repeat):
            c0 = time.process_time()
            r = simulate(c, engine)
            cpu = time.process_time() - c0
            best = r if best is None or r.wall_time_s < best.wall_time_s else best
            best_cpu = cpu if best_cpu is None else min(best_cpu, cpu)
        sim_t = float(best.series["time_s"][-1])
        steps = len(best.series)
        print(f"{engine:9s} {c.scenario.macro_step_s:10.2g} {c.scenario.plant_max_sub_step_s:9.2g} "
              f"{sim_t:8.4f} {best.wall_time_s:9.3f} {sim_t / best.wall_time_s:6.2f} "
              f"{best_cpu:8.3f} {sim_t / best_cpu:8.2f} {steps / best.wall_time_s:8.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
