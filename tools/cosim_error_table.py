"""Macro-step co-simulation error table for docs/VALIDATION.md.

For each macro step h (default 1e-5 .. 1e-3 s) it runs the scenario distributed (`dct-sim run`,
every node its own process, recorded) and compares it with a fine monolithic run
(``dct_sim.cosim.simulate`` at ``--fine`` s, default 1e-5 s):

* event times (solenoid on ... lockup): the largest |t_h - t_fine| over the events, and the
  lockup time error;
* the sleeve displacement trace: RMS of x_h(t_k) - x_fine(t_k) over the common steps (the fine
  grid holds every t_k = k h);
* whether the distributed run equals the monolithic one at the same h bit for bit;
* what the derivative coupling buys: the same errors for plain zero-order-hold coupling (the
  actuator's d(force)/d(velocity) set to 0; monolithic, which equals distributed bit for bit).

Prints a markdown table.

    .venv/bin/python tools/cosim_error_table.py [--steps 1e-5 2e-5 ...] [--fine 1e-5]
                                                [--engine mean] [--monolithic-only]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEFAULT_STEPS = (1e-5, 2e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3)


def trace_rms(series: np.ndarray, fine: np.ndarray, h: float, h_fine: float) -> float:
    ratio = h / h_fine
    stride = int(round(ratio))
    if abs(stride - ratio) > 1e-9:
        raise ValueError(f"macro step {h} is not a multiple of the fine step {h_fine}")
    n = min(len(series), (len(fine) - 1) // stride + 1)
    d = series["sleeve_position_m"][:n] - fine["sleeve_position_m"][: (n - 1) * stride + 1: stride]
    return float(np.sqrt(np.mean(d * d)))


def event_errors(events: dict, fine_events: dict) -> tuple[float, float | None]:
    errs = [abs(events[k] - fine_events[k]) for k in fine_events
            if events.get(k) is not None and fine_events[k] is not None]
    missing = [k for k in fine_events if (events.get(k) is None) != (fine_events[k] is None)]
    lock = None if events.get("lockup_s") is None or fine_events["lockup_s"] is None else \
        abs(events["lockup_s"] - fine_events["lockup_s"])
    return (float("inf") if missing else max(errs, default=0.0)), lock


def zoh_simulate(config, engine, h):
    """Monolithic run with plain zero-order-hold coupling of the piston force."""
    from dct_sim.cosim import simulate
    from dct_sim.physics import hydraulics
    original = hydraulics.Actuator.velocity_gradient_n_s_m
    hydraulics.Actuator.velocity_gradient_n_s_m = lambda self, state: 0.0
    try:
        return simulate(config, engine, h)
    finally:
        hydraulics.Actuator.velocity_gradient_n_s_m = original


def distributed(engine: str, h: float, tmp: Path):
    from dct_sim.bags.series import series_from_bag
    out = tmp / f"bag-{h:g}"
    summary = tmp / f"summary-{h:g}.json"
    dct_sim = str(Path(sys.executable).parent / "dct-sim")
    proc = subprocess.run([dct_sim, "run", "--quiet", "--engine", engine, "--macro-step",
                           repr(h), "--out", str(out), "--summary-json", str(summary)],
                          capture_output=True, text=True)
    if proc.returncode not in (0, 1) or not summary.exists():
        raise SystemExit(f"dct-sim run --macro-step {h} failed:\n{proc.stdout}{proc.stderr}")
    return series_from_bag(out, macro_step_s=h), json.loads(summary.read_text())


def fmt(x: float | None, unit: float, digits: int = 3) -> str:
    if x is None:
        return "n/a"
    if x == float("inf"):
        return "missing event"
    return f"{x / unit:.{digits}g}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=float, nargs="+", default=list(DEFAULT_STEPS))
    ap.add_argument("--fine", type=float, default=1e-5)
    ap.add_argument("--engine", choices=("mean", "harmonic"), default="mean")
    ap.add_argument("--monolithic-only", action="store_true",
                    help="skip the distributed runs (the bit-for-bit column says n/a)")
    args = ap.parse_args()
    from dct_sim.config import load_config
    from dct_sim.cosim import events, simulate
    config = load_config()
    fine = simulate(config, args.engine, args.fine).series
    fine_events = events(fine)
    rows = []
    with tempfile.TemporaryDirectory(prefix="dct-cosim-error-") as tmp:
        for h in args.steps:
            mono = simulate(config, args.engine, h).series
            zoh = zoh_simulate(config, args.engine, h).series
            if args.monolithic_only:
                series, same = mono, None
            else:
                series, _summary = distributed(args.engine, h, Path(tmp))
                same = len(series) == len(mono) and series.tobytes() == mono.tobytes()
            ev_max, ev_lock = event_errors(events(series), fine_events)
            zev_max, zev_lock = event_errors(events(zoh), fine_events)
            rows.append((h, len(series), ev_max, ev_lock, trace_rms(series, fine, h, args.fine),
                         same, zev_max, zev_lock, trace_rms(zoh, fine, h, args.fine)))
            print(f"  h = {h:g} s done", file=sys.stderr, flush=True)
    print(f"Co-simulation error against a monolithic run at {args.fine:g} s "
          f"(engine {args.engine}; `tools/cosim_error_table.py`). Coupling: piston force with its "
          f"velocity gradient (first-order), and plain zero-order hold for comparison.\n")
    print("| macro step (s) | steps | max event error (ms) | lockup error (ms) | sleeve RMS (um) "
          "| distributed = monolithic (bit for bit) | ZOH: max event error (ms) "
          "| ZOH: lockup error (ms) | ZOH: sleeve RMS (um) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for h, n, ev, lock, rms, same, zev, zlock, zrms in rows:
        print(f"| {h:g} | {n} | {fmt(ev, 1e-3)} | {fmt(lock, 1e-3)} | {fmt(rms, 1e-6)} | "
              f"{'n/a' if same is None else ('yes' if same else 'NO')} | {fmt(zev, 1e-3)} | "
              f"{fmt(zlock, 1e-3)} | {fmt(zrms, 1e-6)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
