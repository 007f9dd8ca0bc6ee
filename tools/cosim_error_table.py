"""Exchange-step co-simulation error table for docs/VALIDATION.md section 6.

For each exchange step H (default 0.1 .. 2 ms) and both engines it runs the monolithic master
(``dct_sim.cosim.simulate``, which the lockstep nodes reproduce bit for bit at the same exchange
step and coupling) and compares it with a fine monolithic run (``--fine`` s, default 1e-5 s,
multi-rate tables):

* every event time (sleeve move ... lockup): |t_H - t_fine| per event, the largest and which;
* the sleeve displacement trace: RMS of x_H(t_k) - x_fine(t_k) over the common exchange times
  (the fine grid holds every t_k = k H);
* the stick-slip episodes (cone breakaways at the ring) and the peak synchroniser torque;

for the multi-rate exchange (``tables``: the engine's torque over crank angle and the actuator's
predicted force over the step, with the force/velocity sensitivity) beside plain zero-order hold
(``zoh``: torque and force held over the step) and the scheme before the tables
(``derivative``: held, with the sensitivity). Events are at the plant's sub-step resolution in
every case (in-step events), so the table measures the coupling error, not the exchange grid.

``--distributed`` also runs each step as `dct-sim run` (every node its own process) and checks
that the recorded series equals the monolith's (tables coupling) bit for bit.

Prints markdown tables and the command that made them.

    .venv/bin/python tools/cosim_error_table.py [--steps 1e-4 2e-4 ...] [--fine 1e-5]
                                                [--engines mean harmonic] [--distributed]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEFAULT_STEPS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3)
CANDIDATES = (5e-4, 1e-3, 2e-3)     # issue 9: the default is the largest of these that meets the target
PHASES = 12                         # crank phases at t = 0 over one firing interval (docs/VALIDATION.md §3)
COUPLINGS = ("tables", "zoh", "derivative")
TARGET_S = 0.3e-3          # issue 9: every event within 0.3 ms of the fine monolith


def trace_rms(series: np.ndarray, fine: np.ndarray, h: float, h_fine: float) -> float:
    ratio = h / h_fine
    stride = int(round(ratio))
    if abs(stride - ratio) > 1e-9:
        raise ValueError(f"exchange step {h} is not a multiple of the fine step {h_fine}")
    n = min(len(series), (len(fine) - 1) // stride + 1)
    d = series["sleeve_position_m"][:n] - fine["sleeve_position_m"][: (n - 1) * stride + 1: stride]
    return float(np.sqrt(np.mean(d * d)))


def event_errors(events: dict, fine_events: dict) -> dict:
    """|t - t_fine| per event (inf: present in one run only); solenoid_on_s is left out (it is
    the TCU's command time plus the solenoid delay, on every grid)."""
    out = {}
    for k, t_f in fine_events.items():
        if k == "solenoid_on_s":
            continue
        t = events.get(k)
        if t is None and t_f is None:
            continue
        out[k] = float("inf") if (t is None) != (t_f is None) else abs(t - t_f)
    return out


def distributed(engine: str, h: float, tmp: Path):
    from dct_sim.bags.series import series_from_bag
    out = tmp / f"bag-{engine}-{h:g}"
    summary = tmp / f"summary-{engine}-{h:g}.json"
    dct_sim = str(Path(sys.executable).parent / "dct-sim")
    proc = subprocess.run([dct_sim, "run", "--quiet", "--engine", engine, "--exchange-step",
                           repr(h), "--out", str(out), "--summary-json", str(summary)],
                          capture_output=True, text=True)
    if proc.returncode not in (0, 1) or not summary.exists():
        raise SystemExit(f"dct-sim run --exchange-step {h} failed:\n{proc.stdout}{proc.stderr}")
    return series_from_bag(out, exchange_step_s=h), json.loads(summary.read_text())


def fmt(x: float | None, unit: float, digits: int = 2) -> str:
    if x is None:
        return "n/a"
    if x == float("inf"):
        return "missing"
    return f"{x / unit:.{digits}f}" if unit == 1e-3 else f"{x / unit:.3g}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=float, nargs="+", default=list(DEFAULT_STEPS))
    ap.add_argument("--fine", type=float, default=1e-5)
    ap.add_argument("--engines", nargs="+", choices=("mean", "harmonic"), default=["mean", "harmonic"])
    ap.add_argument("--no-phase-sweep", action="store_true",
                    help="skip the harmonic engine's crank-phase sweep at the candidate steps")
    ap.add_argument("--distributed", action="store_true",
                    help="also `dct-sim run` each step and compare bit for bit (needs ROS)")
    args = ap.parse_args()
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate
    config = load_config()
    t0 = time.perf_counter()
    rows, per_event, fines = [], [], {}
    with tempfile.TemporaryDirectory(prefix="dct-cosim-error-") as tmp:
        for engine in args.engines:
            fine = simulate(config, engine, args.fine)
            f_sum = fine.summary()
            fines[engine] = f_sum
            for h in args.steps:
                row = {"engine": engine, "h": h}
                for coupling in COUPLINGS:
                    r = simulate(config, engine, h, coupling=coupling)
                    s = r.summary()
                    errs = event_errors(s["events"], f_sum["events"])
                    worst = max(errs, key=errs.get)
                    row[coupling] = dict(steps=len(r.series), max=errs[worst], worst=worst,
                                         lock=errs.get("lockup_s"),
                                         rms=trace_rms(r.series, fine.series, h, args.fine),
                                         ss=s["stick_slip_episodes"], peak=s["peak_sync_torque_nm"],
                                         wall=r.wall_time_s)
                    per_event.append((engine, h, coupling, errs))
                    if coupling == "tables" and args.distributed:
                        series, _ = distributed(engine, h, Path(tmp))
                        row["same"] = len(series) == len(r.series) and \
                            series.tobytes() == r.series.tobytes()
                rows.append(row)
                print(f"  {engine} H = {h:g} s done", file=sys.stderr, flush=True)
    sweep = []
    if not args.no_phase_sweep:
        import math
        for i in range(PHASES):
            phase = i * math.pi / PHASES
            c = config.replace_scenario(initial_crank_angle_rad=phase)
            f_sum = simulate(c, "harmonic", args.fine).summary()
            cells = [f_sum["stick_slip_episodes"]]
            for h in CANDIDATES:
                s = simulate(c, "harmonic", h).summary()
                errs = event_errors(s["events"], f_sum["events"])
                cells.append((max(errs.values()), s["stick_slip_episodes"]))
            sweep.append((phase, cells))
            print(f"  phase {math.degrees(phase):.0f} deg done", file=sys.stderr, flush=True)
    cmd = ".venv/bin/python tools/cosim_error_table.py" + (
        "" if list(args.steps) == list(DEFAULT_STEPS) else " --steps " + " ".join(f"{h:g}" for h in args.steps)) + (
        "" if args.fine == 1e-5 else f" --fine {args.fine:g}") + (
        "" if args.engines == ["mean", "harmonic"] else " --engines " + " ".join(args.engines)) + (
        " --distributed" if args.distributed else "") + (" --no-phase-sweep" if args.no_phase_sweep else "")
    print(f"Command: `{cmd}` ({time.perf_counter() - t0:.0f} s on this machine). Reference: the "
          f"monolith at an exchange step of {args.fine:g} s (multi-rate tables); its stick-slip "
          "episodes / peak sync torque: " + ", ".join(
              f"{e} {fines[e]['stick_slip_episodes']} / {fines[e]['peak_sync_torque_nm']:.2f} Nm"
              for e in args.engines) + f". Target: every event within {TARGET_S * 1e3:g} ms.\n")
    print("`tables`: the multi-rate exchange (engine torque over crank angle, actuator force "
          "predicted over the step, force/velocity sensitivity); `zoh`: torque and force held over "
          "the exchange step (no sensitivity). Event errors in ms, sleeve RMS in um, peak sync "
          "torque in Nm.\n")
    dist = " | distributed = monolithic" if args.distributed else ""
    print("| engine | exchange step (s) | steps | max event error | worst event | sleeve RMS "
          "| stick-slip | peak sync torque | within target | ZOH: max event error | ZOH: worst event "
          f"| ZOH: sleeve RMS | ZOH: stick-slip | ZOH: peak sync torque{dist} |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|" + ("---|" if dist else ""))
    for row in rows:
        t, z = row["tables"], row["zoh"]
        cells = [row["engine"], f"{row['h']:g}", str(t["steps"]), fmt(t["max"], 1e-3), t["worst"],
                 fmt(t["rms"], 1e-6), str(t["ss"]), f"{t['peak']:.2f}",
                 "yes" if t["max"] <= TARGET_S else "NO",
                 fmt(z["max"], 1e-3), z["worst"], fmt(z["rms"], 1e-6), str(z["ss"]), f"{z['peak']:.2f}"]
        if dist:
            cells.append("yes" if row.get("same") else "NO")
        print("| " + " | ".join(cells) + " |")
    if sweep:
        import math
        print(f"\nHarmonic engine, crank phase at t = 0 swept over one firing interval (as in section 3), "
              f"at the candidate exchange steps: max event error against the {args.fine:g} s monolith "
              "of the same phase (ms) / stick-slip episodes (the fine run's in the second column).\n")
        print("| crank phase (deg) | fine: stick-slip | " + " | ".join(f"{h:g} s" for h in CANDIDATES) + " |")
        print("|---|---|" + "---|" * len(CANDIDATES))
        for phase, cells in sweep:
            print(f"| {math.degrees(phase):.0f} | {cells[0]} | " +
                  " | ".join(f"{fmt(e, 1e-3)} / {ss}" for e, ss in cells[1:]) + " |")
        within = [sum(cells[1 + j][0] <= TARGET_S for _, cells in sweep) for j in range(len(CANDIDATES))]
        same = [sum(cells[1 + j][1] == cells[0] for _, cells in sweep) for j in range(len(CANDIDATES))]
        print("| within target / same stick-slip | | " + " | ".join(
            f"{w} of {len(sweep)} / {m} of {len(sweep)}" for w, m in zip(within, same)) + " |")
    keys = list(per_event[0][3])
    print("\nPer event: |t - t_fine| (ms); `derivative` is the scheme before the tables (torque and "
          "force held, force corrected with the sensitivity).\n")
    print("| engine | exchange step (s) | coupling | " + " | ".join(keys) + " |")
    print("|---|---|---|" + "---|" * len(keys))
    for engine, h, coupling, errs in per_event:
        print(f"| {engine} | {h:g} | {coupling} | " +
              " | ".join(fmt(errs.get(k), 1e-3) for k in keys) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
