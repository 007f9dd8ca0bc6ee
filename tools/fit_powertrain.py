#!/usr/bin/env python3
"""Fit the powertrain quantities the paper does not give against Table 2 (rerunnable).

Fitted: r3 (with gamma_FD1 = 4.55 / r3, the hard scenario constraint 182/40), r4, gamma_FD2 and
J_SH within Table 1's rounding (0.0007 printed to four decimals: [0.00065, 0.00075)); for two
placements of Table 1's K_C2 / K_S2 values on input shaft 2 / output shaft 2:

  table1     K_C2 = 870000 on input shaft 2, K_S2 = 470000 on output shaft 2 (labels as printed)
  exchanged  470000 on input shaft 2, 870000 on output shaft 2

Everything else is Table 1. The objective is a trimmed least squares: the sum over both
states of the squared relative errors of the 11 best-matching of the 13 non-rigid modes
(the target allows two misses per state), a hinge that keeps those 11 within 9 %, with the ratios held in their typical ranges
(r3 1.2-1.5, r4 0.85-1.15, final drives 3-4.5, r4/r3 0.7-0.8, 3rd->4th overall step 1.15-1.5).

Usage: .venv/bin/python tools/fit_powertrain.py [--base config/powertrain.yaml] [--free-ratio]
        [--fit-states open|closed|open,closed] [--placement table1|exchanged|both]
  --free-ratio  also shows the fit with the 4.55 constraint dropped (diagnostic only).
  --fit-states  hold-out check: fit on one state's modes only, the other's are predictions.
Prints the candidates and the YAML lines to paste into config/powertrain.yaml.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import differential_evolution, minimize

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dct_sim.analysis import eigen  # noqa: E402
from dct_sim.physics import powertrain as pt  # noqa: E402

OVERALL_3RD = 182.0 / 40.0
K_HIGH, K_LOW = 870000.0, 470000.0
BOUNDS = {"ratio_gear3": (1.2, 1.5), "ratio_gear4": (0.85, 1.15),
          "ratio_final_drive2": (3.0, 4.5), "j_propshaft_quarter_kg_m2": (0.00065, 0.00075)}


def params_for(base: pt.PowertrainParams, x, placement: str, overall: float | None = OVERALL_3RD,
               fd1: float | None = None) -> pt.PowertrainParams:
    r3, r4, fd2, jsh = x[:4]
    kin, kout = (K_HIGH, K_LOW) if placement == "table1" else (K_LOW, K_HIGH)
    return dataclasses.replace(
        base, ratio_gear3=float(r3), ratio_gear4=float(r4), ratio_final_drive2=float(fd2),
        ratio_final_drive1=float(overall / r3 if overall is not None else fd1),
        j_propshaft_quarter_kg_m2=float(jsh), k_input_shaft2_nm_rad=kin,
        k_output_shaft2_nm_rad=kout)


def errors(p: pt.PowertrainParams) -> dict:
    res = eigen.analyse(p)
    return {s: np.array(eigen.compare(res[s], s)["errors"]) for s, _ in eigen.STATES}


def penalty(p: pt.PowertrainParams) -> float:
    q = p.ratio_gear4 / p.ratio_gear3
    step = pt.overall_ratio_gear3(p) / pt.overall_ratio_gear4(p)
    bad = max(0.0, 0.7 - q) + max(0.0, q - 0.8) + max(0.0, 1.15 - step) + max(0.0, step - 1.5)
    bad += max(0.0, 3.0 - p.ratio_final_drive1) + max(0.0, p.ratio_final_drive1 - 4.5)
    return 10.0 * bad


FIT_STATES = ("open", "closed")       # --fit-states: the Table 2 states the objective sees


def objective(p: pt.PowertrainParams) -> float:
    s = 0.0
    for state, e in errors(p).items():
        if state not in FIT_STATES:
            continue
        a = np.sort(np.abs(e))
        s += float(np.sum(a[:eigen.TARGET_WITHIN] ** 2))
        s += 100.0 * max(0.0, a[eigen.TARGET_WITHIN - 1] - 0.09) ** 2   # keep 11 within 9 %
    return s + penalty(p)


def fit(base, placement, seed=1):
    names = list(BOUNDS)
    bounds = [BOUNDS[n] for n in names]

    def f(x):
        return objective(params_for(base, x, placement))
    r = differential_evolution(f, bounds, seed=seed, tol=1e-10, maxiter=200, popsize=20,
                               polish=False)
    r = minimize(f, r.x, method="Nelder-Mead", bounds=bounds,
                 options={"xatol": 1e-6, "fatol": 1e-12, "maxiter": 4000})
    return params_for(base, r.x, placement), float(r.fun)


def fit_free_ratio(base, placement, seed=1):
    """Diagnostic: gamma_FD1 free too (overall 3rd-gear ratio not held at 4.55)."""
    bounds = [(1.0, 1.6), (0.85, 1.3), (2.5, 5.0), (0.00065, 0.00075), (2.5, 5.0)]

    def pf(x):
        return params_for(base, x, placement, overall=None, fd1=x[4])

    def f(x):
        return objective(pf(x))
    r = differential_evolution(f, bounds, seed=seed, tol=1e-10, maxiter=200, popsize=20)
    return pf(r.x)


def summary(p: pt.PowertrainParams, label: str) -> str:
    out = [f"== {label}",
           f"   r3 = {p.ratio_gear3:.4f}  r4 = {p.ratio_gear4:.4f}  gamma_FD1 = "
           f"{p.ratio_final_drive1:.4f}  gamma_FD2 = {p.ratio_final_drive2:.4f}  "
           f"J_SH = {p.j_propshaft_quarter_kg_m2:.6f}",
           f"   K input shaft 2 = {p.k_input_shaft2_nm_rad:.0f}, output shaft 2 = "
           f"{p.k_output_shaft2_nm_rad:.0f};  overall 3rd = {pt.overall_ratio_gear3(p):.3f}, "
           f"4th = {pt.overall_ratio_gear4(p):.3f} (step {pt.overall_ratio_gear3(p) / pt.overall_ratio_gear4(p):.3f}), "
           f"r4/r3 = {p.ratio_gear4 / p.ratio_gear3:.3f}, penalty {penalty(p):.3g}"]
    res = eigen.analyse(p)
    for s, _ in eigen.STATES:
        c = eigen.compare(res[s], s)
        f = " ".join(f"{d['freq_hz']:.0f}" for d in res[s]["modes"])
        e = " ".join(f"{x * 100:+.1f}" for x in c["errors"])
        out.append(f"   {s:6s} f  [Hz]: {f}")
        out.append(f"   {s:6s} err [%]: {e}")
        out.append(f"   {s:6s} {c['within']}/13 within 10 %, median {c['median'] * 100:.2f} %, "
                   f"{'PASS' if c['passed'] else 'FAIL'}")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", default=str(ROOT / "config" / "powertrain.yaml"))
    ap.add_argument("--free-ratio", action="store_true")
    ap.add_argument("--fit-states", default="open,closed",
                    help="Table 2 states the fit sees (hold-out check: --fit-states open fits the "
                         "freewheeling state only; the synchronised state's 13 modes are then predictions)")
    ap.add_argument("--placement", choices=("table1", "exchanged", "both"), default="both")
    args = ap.parse_args(argv)
    global FIT_STATES
    FIT_STATES = tuple(x.strip() for x in args.fit_states.split(","))
    if not set(FIT_STATES) <= {"open", "closed"} or not FIT_STATES:
        ap.error("--fit-states: open, closed or open,closed")
    print(f"fitted on: {', '.join(FIT_STATES)}; every other state's modes are predictions")
    base, _ = eigen.load_powertrain(args.base)
    results = {}
    for placement in (("table1", "exchanged") if args.placement == "both" else (args.placement,)):
        p, fun = fit(base, placement)
        results[placement] = (p, fun)
        print(summary(p, f"placement {placement}: trimmed LSQ objective {fun:.5f}"))
        if args.free_ratio:
            print(summary(fit_free_ratio(base, placement),
                          f"placement {placement}, diagnostic with gamma_FD1 free"))
    best = min(results, key=lambda k: results[k][1])
    p = results[best][0]
    print(f"\nbest placement: {best}; YAML values (rounded as written to config):")
    print(f"k_input_shaft2_nm_rad: {p.k_input_shaft2_nm_rad:.0f}")
    print(f"k_output_shaft2_nm_rad: {p.k_output_shaft2_nm_rad:.0f}")
    print(f"j_propshaft_quarter_kg_m2: {p.j_propshaft_quarter_kg_m2:.6f}")
    print(f"ratio_gear3: {p.ratio_gear3:.3f}")
    print(f"ratio_gear4: {p.ratio_gear4:.3f}")
    print(f"ratio_final_drive1: {OVERALL_3RD / round(p.ratio_gear3, 3):.6f}   # 4.55 / ratio_gear3")
    print(f"ratio_final_drive2: {p.ratio_final_drive2:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
