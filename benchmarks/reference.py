"""Wall time and real-time factor of the monolithic reference scenario.

    .venv/bin/python benchmarks/reference.py [--repeat N] [--vs CHECKOUT] [--rounds R]

For both engines, in the same run: the scheme before the multi-rate exchange (exchange step
1e-4 s, torque and force held, coupling ``derivative``), the default (``scenario.exchange_step_s``
with the multi-rate tables), and the default with every internal step halved (plant sub-steps,
hydraulic sub-step) as in the convergence study (tools/validate.py). Real-time factor =
simulated time / wall time (target >= 1). Each figure is the best of N runs in this process, so
machine noise inflates none of them; the process CPU time of the same run is printed beside it
(less sensitive to other load on a shared machine). Config loading is timed separately; model
construction (matrix exponentials, engine tables) is inside the wall time.

``--vs CHECKOUT`` compares this tree's physics with another checkout's (e.g. a ``git worktree``
of the previous release), side by side: each round runs this script once on each tree, in
turns, in fresh processes (the other tree's ``dct_sim`` first on PYTHONPATH), and the table
gives each case's best wall and CPU time over the rounds and their ratio old / new.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.append(str(Path(__file__).resolve().parent.parent))   # after PYTHONPATH: --vs puts the other tree first

from dct_sim.config import load_config  # noqa: E402
from dct_sim.cosim import simulate  # noqa: E402


def _cases(cfg):
    sc = cfg.scenario
    halved = cfg.replace_scenario(plant_max_sub_step_s=sc.plant_max_sub_step_s * 0.5,
                                  plant_input_sub_step_s=sc.plant_input_sub_step_s * 0.5)
    halved = dataclasses.replace(halved, hydraulics=dataclasses.replace(
        cfg.hydraulics, sub_step_s=cfg.hydraulics.sub_step_s * 0.5))
    cases = []
    for label, c, h, coupling in (("before (1e-4 s, held)", cfg, 1e-4, "derivative"),
                                  ("default", cfg, sc.exchange_step_s, "tables"),
                                  ("default, steps / 2", halved, sc.exchange_step_s, "tables")):
        cases += [(label, engine, c, h, coupling) for engine in ("mean", "harmonic")]
    return cases


def measure(config_path, repeat: int) -> list[dict]:
    """Each case's best wall and CPU time over ``repeat`` runs in this process."""
    rows = []
    for label, engine, c, h, coupling in _cases(load_config(config_path)):
        best, best_cpu = None, None
        for _ in range(repeat):
            c0 = time.process_time()
            r = simulate(c, engine, h, coupling=coupling)
            cpu = time.process_time() - c0
            best = r if best is None or r.wall_time_s < best.wall_time_s else best
            best_cpu = cpu if best_cpu is None else min(best_cpu, cpu)
        rows.append({"case": label, "engine": engine, "exchange_step_s": h,
                     "sub_step_s": c.scenario.plant_max_sub_step_s, "coupling": coupling,
                     "sim_s": float(best.series["time_s"][-1]), "steps": len(best.series),
                     "wall_s": best.wall_time_s, "cpu_s": best_cpu})
    return rows


def _print_table(rows) -> None:
    print(f"{'case':22s} {'engine':9s} {'exchange':>9s} {'sub-step':>9s} {'coupling':>10s} "
          f"{'sim (s)':>8s} {'wall (s)':>9s} {'RTF':>6s} {'cpu (s)':>8s} {'RTF cpu':>8s} "
          f"{'steps/s':>8s}")
    for r in rows:
        print(f"{r['case']:22s} {r['engine']:9s} {r['exchange_step_s']:9.2g} {r['sub_step_s']:9.2g} "
              f"{r['coupling']:>10s} {r['sim_s']:8.4f} {r['wall_s']:9.3f} {r['sim_s'] / r['wall_s']:6.2f} "
              f"{r['cpu_s']:8.3f} {r['sim_s'] / r['cpu_s']:8.2f} {r['steps'] / r['wall_s']:8.0f}")


def _run_tree(tree: Path | None, args) -> list[dict]:
    """This script in a fresh process on ``tree``'s dct_sim (None: this tree)."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(tree)] + [p for p in [env.get("PYTHONPATH")] if p])
    cmd = [sys.executable, str(Path(__file__).resolve()), "--repeat", str(args.repeat), "--json"]
    if args.config:
        cmd += ["--config", args.config]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        where = tree or "this tree"
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise SystemExit(f"reference.py: the run on {where} failed: {last}")
    return json.loads(done.stdout)


def compare(args) -> int:
    other = Path(args.vs).resolve()
    if not (other / "dct_sim" / "cosim.py").is_file():
        print(f"reference.py: --vs {args.vs}: not a dct_sim checkout (no dct_sim/cosim.py)",
              file=sys.stderr)
        return 2
    best: dict = {}
    for rnd in range(args.rounds):
        for side, tree in (("old", other), ("new", None)):
            print(f"round {rnd + 1}/{args.rounds}: {side} ({tree or 'this tree'})", file=sys.stderr)
            for r in _run_tree(tree, args):
                key = (r["case"], r["engine"], side)
                b = best.setdefault(key, dict(r))
                b["wall_s"], b["cpu_s"] = min(b["wall_s"], r["wall_s"]), min(b["cpu_s"], r["cpu_s"])
    print(f"this tree against {other}: best of {args.rounds} rounds x {args.repeat} runs; "
          "RTF = simulated / wall time; ratio = old / new")
    print(f"{'case':22s} {'engine':9s} {'old wall':>9s} {'new wall':>9s} {'old RTF':>8s} "
          f"{'new RTF':>8s} {'wall x':>7s} {'old cpu':>8s} {'new cpu':>8s} {'cpu x':>6s}")
    for label, engine, *_ in _cases(load_config(args.config)):
        o, n = best[(label, engine, "old")], best[(label, engine, "new")]
        print(f"{label:22s} {engine:9s} {o['wall_s']:9.3f} {n['wall_s']:9.3f} "
              f"{o['sim_s'] / o['wall_s']:8.2f} {n['sim_s'] / n['wall_s']:8.2f} "
              f"{o['wall_s'] / n['wall_s']:7.1f} {o['cpu_s']:8.3f} {n['cpu_s']:8.3f} "
              f"{o['cpu_s'] / n['cpu_s']:6.1f}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="monolithic reference: wall time and real-time factor")
    ap.add_argument("--repeat", type=int, default=3, help="runs per case; the best is reported")
    ap.add_argument("--config", default=None)
    ap.add_argument("--vs", metavar="CHECKOUT", help="compare with another checkout's physics, side by side")
    ap.add_argument("--rounds", type=int, default=2, help="with --vs: rounds of (old, new) in turn")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    if args.vs:
        return compare(args)
    t0 = time.perf_counter()
    cfg = load_config(args.config)
    t_load = time.perf_counter() - t0
    rows = measure(args.config, args.repeat)
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"config load {t_load * 1e3:.0f} ms")
    _print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
