#!/usr/bin/env python3
"""Size the powertrain dampers against Table 2's damping column (rerunnable).

    .venv/bin/python tools/fit_damping.py            # prints the fit and the YAML lines

The dampers stay where docs/POWERTRAIN.md places them (each across its spring; C_WC across
drum - clutch2). Free: the eight Table 1 coefficients except C_WC (a physical drag law, Yuan,
kept as printed), within 1/20..20 x their Table 1 values. Objective: the squared log-ratio
ours/paper of every mode's damping ratio, both states, except the three rows of the
axle / flywheel-drum crossing (open modes 6 and 7, closed mode 7: in the paper the axle mode
lies at 229-231 Hz between the flywheel-drum mode's 233 (open) and 225 Hz (closed), so the
rows swap between the states; in this model, with Table 1's K_AX and J_DIFF, it sits at 250 Hz
above both, so index-wise those rows compare different modes), plus a weak pull (0.05 per
log unit) towards Table 1. Every damping ratio of Table 2 is therefore *fitted*, none predicted.
"""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dct_sim.analysis import eigen  # noqa: E402
from dct_sim.analysis.checks import damping_matches  # noqa: E402
from dct_sim.physics import powertrain as pt  # noqa: E402

FREE = ("c_flywheel_nm_s_rad", "c_gear1_nm_s_rad", "c_gear2_nm_s_rad", "c_final_drive1_nm_s_rad",
        "c_final_drive2_nm_s_rad", "c_differential_nm_s_rad", "c_propshaft_nm_s_rad", "c_tyre_nm_s_rad")
TABLE1 = {"c_flywheel_nm_s_rad": 2.0, "c_gear1_nm_s_rad": 0.0044, "c_gear2_nm_s_rad": 0.0052,
          "c_final_drive1_nm_s_rad": 0.01, "c_final_drive2_nm_s_rad": 0.023,
          "c_differential_nm_s_rad": 0.1, "c_propshaft_nm_s_rad": 0.25, "c_tyre_nm_s_rad": 4.0}
CROSSING = {("open", 3), ("open", 4), ("closed", 4)}     # list index = mode number - 3


def zetas(params):
    return {state: [d["damping_ratio"] for d in eigen.damped_modes(pt.build_matrices(params, locked))["modes"]]
            for state, locked in eigen.STATES}


def main() -> int:
    params, _ = eigen.load_powertrain()
    c0 = np.array([TABLE1[n] for n in FREE])

    def with_c(logc):
        return dataclasses.replace(params, **{n: float(v) for n, v in zip(FREE, np.exp(logc))})

    def residuals(logc):
        z = zetas(with_c(logc))
        r = [np.log(z[s][i] * 100 / eigen.PAPER_TABLE2[s][i][1])
             for s, _ in eigen.STATES for i in range(13) if (s, i) not in CROSSING]
        return np.array(r + list(0.05 * (logc - np.log(c0))))

    sol = least_squares(residuals, np.log(c0), bounds=(np.log(c0 / 20), np.log(c0 * 20)))
    c = [float(f"{v:.2g}") for v in np.exp(sol.x)]           # two significant digits
    fitted = dataclasses.replace(params, **dict(zip(FREE, c)))
    z = zetas(fitted)
    for s, _ in eigen.STATES:
        ok = [damping_matches(z[s][i], eigen.PAPER_TABLE2[s][i][1]) for i in range(13)]
        print(f"{s}: {sum(ok)} of 13 match; " + " ".join(
            f"{i + 3}:{z[s][i] * 100:.3f}/{eigen.PAPER_TABLE2[s][i][1]:g}{'' if ok[i] else '*'}" for i in range(13)))
    print("\n# YAML (config/powertrain.yaml):")
    for n, v in zip(FREE, c):
        print(f"{n}: {v:g}    # fitted by tools/fit_damping.py ({v / TABLE1[n]:.2f} x Table 1's {TABLE1[n]:g})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
