"""The dog-flank engagement torque over the tooth landing positions (ROS-free).

Where a sleeve tooth lands on the gear's dog teeth at first hub contact
(``synchroniser.chamfer.hub_initial_offset_rad``) is, in a real shift, a matter of chance. The
impact torque of one engagement depends on it, and on the phase of the 1.8 kHz indexing ringing
when the gear reaches a flank, so sharply that a 0.1 % change of the supply pressure can double
it (docs/VALIDATION.md, section 4): one run's figure is ill-conditioned, as the paper says of its
own ("developed numerically and heavily dependent on the time step", Section 5.1). The
engineering quantity is the distribution over the landing positions, and its worst case is the
design load. That worst case is a well-conditioned output, converged in the step size.

    arr = over_landing_positions(load_config(), "mean", n=12)
    arr["peak_engagement_torque_nm"].max()
"""
from __future__ import annotations

import math

import numpy as np

LANDING_KEY = "synchroniser.chamfer.hub_initial_offset_rad"
DEFAULT_POSITIONS = 12

RESULT_DTYPE = np.dtype([("hub_initial_offset_rad", "f8"), ("peak_engagement_torque_nm", "f8"),
                         ("lockup_s", "f8")])


def landing_offsets(config, n: int = DEFAULT_POSITIONS) -> np.ndarray:
    """``n`` landing offsets (rad) evenly spread over one hub pitch: the mid-points of ``n``
    equal cells of (-pi/z, pi/z), z = ``chamfer.hub_teeth``."""
    if n < 1:
        raise ValueError(f"landing positions: {n} (expected at least 1)")
    half_pitch = math.pi / config.synchroniser.chamfer.hub_teeth
    return -half_pitch + 2.0 * half_pitch * (np.arange(n) + 0.5) / n


def over_landing_positions(config, engine: str | None = None, n: int = DEFAULT_POSITIONS,
                           macro_step_s: float | None = None) -> np.ndarray:
    """One monolithic run per landing offset (:func:`landing_offsets`): a structured array of
    ``RESULT_DTYPE`` (``lockup_s`` NaN where the sleeve did not lock)."""
    from dct_sim.cosim import simulate
    from dct_sim.study.point import configure
    out = np.zeros(n, RESULT_DTYPE)
    for i, offset in enumerate(landing_offsets(config, n)):
        summary = simulate(configure(config, {LANDING_KEY: float(offset)}), engine,
                           macro_step_s).summary()
        lockup = summary["events"]["lockup_s"]
        out[i] = (offset, summary["peak_engagement_torque_nm"],
                  math.nan if lockup is None else lockup)
    return out


def worst_case_nm(results: np.ndarray) -> float:
    """The largest engagement torque over the landing positions (the design load)."""
    return float(np.max(results["peak_engagement_torque_nm"]))
