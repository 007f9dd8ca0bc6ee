"""Wall time and real-time factor of the monolithic reference scenario.

    .venv/bin/python benchmarks/reference.py [--repeat N]

For both engines, in the same run: the scheme before the multi-rate exchange (exchange step
1e-4 s, torque and force held, coupling ``derivative``), the default (``scenario.exchange_step_s``
with the multi-rate tables), and the default with every internal step halved (plant sub-steps,
hydraulic sub-step) as in the convergence study (tools/validate.py). Real-time factor =
simulated time / wall time (target >= 1). Each figure is the best of N runs in this process, so
machine noise inflates none of them; the process CPU time of the same run is printed beside it
(less sensitive to other load on a shared machine). Config loading is timed separately; model
construction (matrix exponentials, engine tables) is inside the wall time.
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
    halved = cfg.replace_scenario(plant_max_sub_step_s=sc.plant_max_sub_step_s * 0.5,
                                  plant_input_sub_step_s=sc.plant_input_sub_step_s * 0.5)
    halved = dataclasses.replace(halved, hydraulics=dataclasses.replace(
        cfg.hydraulics, sub_step_s=cfg.hydraulics.sub_step_s * 0.5))
    for label, c, h, coupling in (("before (1e-4 s, held)", cfg, 1e-4, "derivative"),
                                  ("default", cfg, sc.exchange_step_s, "tables"),
                                  ("default, steps / 2", halved, sc.exchange_step_s, "tables")):
        cases += [(label, engine, c, h, coupling) for engine in ("mean", "harmonic")]
    print(f"config load {t_load * 1e3:.0f} ms")
    print(f"{'case':22s} {'engine':9s} {'exchange':>9s} {'sub-step':>9s} {'coupling':>10s} "
          f"{'sim (s)':>8s} {'wall (s)':>9s} {'RTF':>6s} {'cpu (s)':>8s} {'RTF cpu':>8s} "
          f"{'steps/s':>8s}")
    for label, engine, c, h, coupling in cases:
        best, best_cpu = None, None
        for _ in range(args.repeat):
            c0 = time.process_time()
            r = simulate(c, engine, h, coupling=coupling)
            cpu = time.process_time() - c0
            best = r if best is None or r.wall_time_s < best.wall_time_s else best
            best_cpu = cpu if best_cpu is None else min(best_cpu, cpu)
        sim_t = float(best.series["time_s"][-1])
        steps = len(best.series)
        print(f"{label:22s} {engine:9s} {h:9.2g} {c.scenario.plant_max_sub_step_s:9.2g} "
              f"{coupling:>10s} {sim_t:8.4f} {best.wall_time_s:9.3f} {sim_t / best.wall_time_s:6.2f} "
              f"{best_cpu:8.3f} {sim_t / best_cpu:8.2f} {steps / best.wall_time_s:8.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
