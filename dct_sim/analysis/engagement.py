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
CRANK_KEY = "scenario.initial_crank_angle_rad"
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


def crank_phases(n: int) -> np.ndarray:
    """``n`` crank phases at t = 0 (rad, ``scenario.initial_crank_angle_rad``) evenly over one
    firing interval of the four-cylinder four-stroke engine (pi rad of crank): k pi / n."""
    if n < 1:
        raise ValueError(f"crank phases: {n} (expected at least 1)")
    return np.arange(n) * math.pi / n


def over_landing_positions(config, engine: str | None = None, n: int = DEFAULT_POSITIONS,
                           exchange_step_s: float | None = None) -> np.ndarray:
    """One monolithic run per landing offset (:func:`landing_offsets`): a structured array of
    ``RESULT_DTYPE`` (``lockup_s`` NaN where the sleeve did not lock)."""
    from dct_sim.cosim import simulate
    from dct_sim.study.point import configure
    out = np.zeros(n, RESULT_DTYPE)
    for i, offset in enumerate(landing_offsets(config, n)):
        summary = simulate(configure(config, {LANDING_KEY: float(offset)}), engine,
                           exchange_step_s).summary()
        lockup = summary["events"]["lockup_s"]
        out[i] = (offset, summary["peak_engagement_torque_nm"],
                  math.nan if lockup is None else lockup)
    return out


def worst_case_nm(results: np.ndarray) -> float:
    """The largest engagement torque over the landing positions (the design load)."""
    return float(np.max(results["peak_engagement_torque_nm"]))


# ------------------------------------------------------------------ statistics over a sample

#: the statistics of a distribution of peaks: name -> quantile (``worst``: the maximum)
STATISTICS = {"median": 0.5, "p95": 0.95, "p99": 0.99, "worst": 1.0}
BOOTSTRAP_RESAMPLES = 2000
CI_LEVEL = 0.95


def statistics(values) -> dict[str, float]:
    """median, p95, p99 (linear interpolation between order statistics, numpy's default) and
    worst (the maximum) of ``values``."""
    v = np.asarray(values, float)
    if v.size == 0:
        raise ValueError("statistics of an empty sample")
    q = np.quantile(v, [STATISTICS[k] for k in STATISTICS])
    return {k: float(x) for k, x in zip(STATISTICS, q)}


def bootstrap(values, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0,
              level: float = CI_LEVEL) -> dict:
    """Each statistic of :data:`STATISTICS` with its percentile-bootstrap interval:
    ``{"median": x, "median_ci95": [lo, hi], ...}`` (``ci95`` for the default level), from
    ``resamples`` resamples with replacement of ``values`` (seeded: the same sample gives the
    same interval). The worst case's bootstrap interval is one-sided by construction (a resample
    never exceeds the sample's maximum): its upper end is the sample's worst case, and its
    width says how much the worst case rests on a few points, not how much higher the true
    one may be."""
    v = np.asarray(values, float)
    est = statistics(v)
    rng = np.random.default_rng(seed)
    draws = v[rng.integers(0, v.size, size=(resamples, v.size))]
    q = np.quantile(draws, [STATISTICS[k] for k in STATISTICS], axis=1)     # (stat, resample)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(q, [alpha, 1.0 - alpha], axis=1)
    tag = f"ci{round(level * 100)}"
    out: dict = {"n": int(v.size)}
    for i, k in enumerate(STATISTICS):
        out[k] = est[k]
        out[f"{k}_{tag}"] = [float(lo[i]), float(hi[i])]
    return out
