"""The numbers the validation checks read (dct_sim.analysis.checks), measured by running the model.

Each group of measurements makes only the runs it needs, so that a check can be run, and made to
fail by a mutation of the configuration, without the whole of tools/validate.py:

    m = measure(load_config(), groups_for(["actuation", "stick_slip"]))
    validation_checks(m, partial=True)

A quantity the run does not show (an event that never happens) is NaN, so the check that reads
it fails instead of the measurement raising. Monolithic runs only (dct_sim.cosim.simulate). ROS-free.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from dct_sim.analysis import eigen
from dct_sim.cosim import EVENT_KEYS, EVENT_TIME_FIELDS, events, simulate
from dct_sim.physics import plant as pl
from dct_sim.physics import powertrain as pt

#: exchange step of the run whose rows the waveform checks (pressure rise, torque balance,
#: indexing spectrum) read: rows 1 ms apart cannot show the 1.8 kHz indexing line
WAVEFORM_EXCHANGE_S = 1e-4
#: the chamber pressure has risen when it is this far from the exhaust towards the supply
PRESSURE_RISE_FRACTION = 0.5

#: Table 2 modes (state, mode number as printed) that each fitted parameter sets
#: (docs/POWERTRAIN.md "What was fitted"); r3 sets none of them (see there)
FITTED_MODES = {
    "r4": (("open", 11),),                         # the freewheeling 4th-gear pair, 1788 Hz
    "fd2": (("open", 12), ("closed", 8)),
    "jsh": tuple((s, k) for s in ("open", "closed") for k in (13, 14, 15)),
}

GROUPS = {
    "eigen": ("open_freq_within", "open_freq_median", "open_damping_within",
              "closed_freq_within", "closed_freq_median", "closed_damping_within",
              *(f"fitted_{p}_error" for p in FITTED_MODES)),
    "timeline": ("actuation_s", "initial_displacement_s", "ring_release_s",
                 "blocking_sleeve_travel_m", "ring_chamfer_depth_m", "cone_before_nm",
                 "chamfer_before_nm", "indexing_freq_hz"),
    "stick_slip": ("stick_slip_harmonic", "stick_slip_mean", "stick_span_harmonic_s",
                   "stick_span_mean_s"),
    "convergence": ("event_change", "sync_peak_change", "ring_force_peak_change",
                    "hub_force_peak_change", "piston_peak_change"),
    "engagement": ("engagement_worst_change",),
}
NAN = math.nan


def groups_for(keys) -> tuple:
    """The groups that measure ``keys`` (measurement names)."""
    return tuple(g for g, names in GROUPS.items() if set(names) & set(keys))


def with_steps(cfg, sub_input, sub, hyd):
    """``cfg`` with the plant's quiet and event sub-steps and the hydraulic sub-step set."""
    cfg = cfg.replace_scenario(plant_input_sub_step_s=sub_input, plant_max_sub_step_s=sub)
    return dataclasses.replace(cfg, hydraulics=dataclasses.replace(cfg.hydraulics, sub_step_s=hyd))


def step_levels(cfg, factors=(1.0, 0.5)):
    """The internal steps (``with_steps`` arguments) scaled by each factor."""
    base = (cfg.scenario.plant_input_sub_step_s, cfg.scenario.plant_max_sub_step_s,
            cfg.hydraulics.sub_step_s)
    return [tuple(v * f for v in base) for f in factors]


# ----------------------------------------------------------------------------------- eigen

def mode_errors(cfg) -> dict:
    """state -> relative frequency error of each Table 2 mode (mode number -> error) and the
    damping matches (list of bool)."""
    from dct_sim.analysis.checks import damping_matches
    out = {}
    for state, locked in (("open", False), ("closed", True)):
        res = eigen.damped_modes(pt.build_matrices(cfg.powertrain, locked=locked))
        paper = eigen.PAPER_TABLE2[state]
        out[state] = ({i + 3: (m["freq_hz"] - f) / f for i, (m, (f, _z)) in enumerate(zip(res["modes"], paper))},
                      [damping_matches(m["damping_ratio"], z) for m, (_f, z) in zip(res["modes"], paper)])
    return out


def eigen_measurements(cfg) -> dict:
    m = {}
    errs = mode_errors(cfg)
    for state, (freq, damping) in errs.items():
        a = np.abs(list(freq.values()))
        m[f"{state}_freq_within"] = int(np.sum(a <= 0.10))
        m[f"{state}_freq_median"] = float(np.median(a))
        m[f"{state}_damping_within"] = int(sum(damping))
    for name, modes in FITTED_MODES.items():
        m[f"fitted_{name}_error"] = max(abs(errs[s][0][k]) for s, k in modes)
    return m


# -------------------------------------------------------------------------------- timeline

def _t(value):
    return NAN if value is None else value


def pressure_rise_s(series, hydraulics) -> float:
    """First time either chamber's pressure is PRESSURE_RISE_FRACTION of the way from the
    exhaust to the supply pressure (linear between rows); NaN if it never is."""
    level = hydraulics.exhaust_pressure_pa + PRESSURE_RISE_FRACTION * (
        hydraulics.supply_pressure_pa - hydraulics.exhaust_pressure_pa)
    p = np.maximum(series["chamber1_pressure_pa"], series["chamber2_pressure_pa"])
    above = np.flatnonzero(p >= level)
    if not above.size:
        return NAN
    k = int(above[0])
    if k == 0:
        return float(series["time_s"][0])
    t0, t1, p0, p1 = series["time_s"][k - 1], series["time_s"][k], p[k - 1], p[k]
    return float(t0 + (level - p0) / (p1 - p0) * (t1 - t0))


def dominant_frequency_hz(t, x, fmin=200.0):
    """Strongest spectral line above fmin of a detrended, Hann-windowed signal (zero-padded),
    and the resolution 1/T."""
    from scipy import signal
    x = signal.detrend(np.asarray(x, float), type="linear") * np.hanning(len(x))
    n = 1 << int(math.ceil(math.log2(len(x) * 16)))
    spec = np.abs(np.fft.rfft(x, n))
    freq = np.fft.rfftfreq(n, t[1] - t[0])
    band = freq >= fmin
    return float(freq[band][np.argmax(spec[band])]), 1.0 / (t[-1] - t[0])


def timeline_measurements(cfg, mean_run=None, waveform_run=None) -> dict:
    """Events of the mean-engine run at the default exchange step; the waveform quantities
    (chamber pressure rise, sleeve travel while blocking, torque balance, indexing line) from
    the rows of a run exchanging every WAVEFORM_EXCHANGE_S. Runs what is not given."""
    mean_run = mean_run or simulate(cfg, "mean")
    e = events(mean_run.series)
    s = (waveform_run or simulate(cfg, "mean", WAVEFORM_EXCHANGE_S)).series
    m = {"actuation_s": pressure_rise_s(s, cfg.hydraulics),
         "ring_release_s": _t(e["ring_release_s"]),
         "ring_chamfer_depth_m": cfg.synchroniser.chamfer.ring_chamfer_depth_m}
    m["initial_displacement_s"] = _t(e["ring_contact_s"]) - m["actuation_s"]
    m.update(_blocking_measurements(s))
    m.update(_indexing_measurements(s))
    return m


def _blocking_measurements(s) -> dict:
    m = dict.fromkeys(("blocking_sleeve_travel_m", "cone_before_nm", "chamfer_before_nm"), NAN)
    e = events(s)
    if e["ring_contact_s"] is None:
        return m
    blocking = (s["phase"] == pl.BLOCKING) & (s["time_s"] > e["ring_contact_s"] + 0.01)
    if blocking.any():
        m["blocking_sleeve_travel_m"] = float(np.ptp(s["sleeve_position_m"][blocking]))
    if e["sync_complete_s"] is not None:
        i_sync = int(np.flatnonzero(s["time_s"] >= e["sync_complete_s"])[0])
        if i_sync >= 20:
            m["cone_before_nm"] = float(np.mean(s["cone_torque_nm"][i_sync - 20:i_sync - 5]))
            m["chamfer_before_nm"] = float(np.mean(s["chamfer_torque_nm"][i_sync - 20:i_sync - 5]))
    return m


def _indexing_measurements(s) -> dict:
    idx = np.flatnonzero(s["phase"] == pl.INDEXING)
    if not idx.size:
        return {"indexing_freq_hz": NAN}
    flank = np.flatnonzero(s["step_peak_engagement_torque_nm"] > 0)
    i0 = int(idx[0])
    i1 = int(flank[0]) if flank.size else len(s)
    if i1 - i0 < 4:
        return {"indexing_freq_hz": NAN}
    gear = s[f"speed_{pt.DOF_NAMES_OPEN[pt.GEAR2]}_rad_s"][i0:i1]
    return {"indexing_freq_hz": dominant_frequency_hz(s["time_s"][i0:i1], gear, fmin=300.0)[0]}


# ------------------------------------------------------------------------------ stick-slip

def stick_span_s(series) -> float:
    """Time from the cone's first stick to its last stick before the ring is released (the
    stick-slip that holds up unblocking, Fig. 11); NaN if the cone never sticks."""
    t = series[EVENT_TIME_FIELDS[pl.EVENT_CONE_STICK]]
    release = _t(events(series)["ring_release_s"])
    sticks = t[~np.isnan(t) & ~(t > release)]
    return float(sticks[-1] - sticks[0]) if sticks.size else NAN


def stick_slip_measurements(runs) -> dict:
    """From the runs of both engines at the shipped crank phase ({"mean": Result, "harmonic": ...})."""
    m = {}
    for name in ("mean", "harmonic"):
        m[f"stick_slip_{name}"] = runs[name].summary()["stick_slip_episodes"]
        m[f"stick_span_{name}_s"] = stick_span_s(runs[name].series)
    return m


# ----------------------------------------------------------------------------- convergence

PEAK_OF = {"sync_peak_change": "peak_sync_torque_nm", "ring_force_peak_change": "peak_ring_contact_force_n",
           "hub_force_peak_change": "peak_hub_contact_force_n", "piston_peak_change": "peak_piston_force_n"}


def convergence_changes(pairs) -> dict:
    """The largest relative change of each event time (but the solenoid's) and each peak between
    the summaries of the default and the halved steps, over ``pairs`` [(default, halved), ...]."""
    worst = dict.fromkeys(("event_change", *PEAK_OF), 0.0)
    keys = [k for k in EVENT_KEYS if k != "solenoid_on_s"]
    for d, h in pairs:
        for k in keys:
            a, b = d["events"][k], h["events"][k]
            change = math.inf if a is None or b is None else abs(a - b) / b
            worst["event_change"] = max(worst["event_change"], change)
        for name, key in PEAK_OF.items():
            worst[name] = max(worst[name], abs(d[key] - h[key]) / abs(h[key]) if h[key] else math.inf)
    return worst


def convergence_measurements(cfg, engines=("mean", "harmonic"), default_runs=None) -> dict:
    """Default against every internal step halved, per engine (``default_runs``: the default
    runs already made, by engine)."""
    default, halved = step_levels(cfg)
    pairs = []
    for engine in engines:
        d = (default_runs or {}).get(engine) or simulate(with_steps(cfg, *default), engine)
        pairs.append((d.summary(), simulate(with_steps(cfg, *halved), engine).summary()))
    return convergence_changes(pairs)


def engagement_measurements(cfg, engines=("mean", "harmonic"), landings=None) -> dict:
    """Change of the worst-case engagement torque over ``landings`` tooth landing positions
    (dct_sim.analysis.engagement) from the default to the halved internal steps, and each
    engine's worst case at the default steps."""
    from dct_sim.analysis import engagement as eg
    n = landings or eg.DEFAULT_POSITIONS
    m, change = {}, 0.0
    for engine in engines:
        worst = [eg.worst_case_nm(eg.over_landing_positions(with_steps(cfg, *steps), engine, n))
                 for steps in step_levels(cfg)]
        change = max(change, abs(worst[0] - worst[1]) / worst[1] if worst[1] else math.inf)
        m[f"engagement_worst_nm_{engine}"] = worst[0]
    m["engagement_worst_change"] = change
    return m


def measure(cfg, groups=tuple(GROUPS), engines=("mean", "harmonic"), landings=None) -> dict:
    """The measurements of ``groups`` (keys of GROUPS). ``engines``: the engines of the
    convergence groups (both in the validation; one is cheaper and still fails a mutation
    that breaks convergence); ``landings``: landing positions of the engagement group."""
    m = {}
    runs = {}
    if {"timeline", "stick_slip"} & set(groups) or "convergence" in groups:
        needed = set(engines if "convergence" in groups else ()) | \
            ({"mean"} if "timeline" in groups else set()) | \
            ({"mean", "harmonic"} if "stick_slip" in groups else set())
        runs = {name: simulate(cfg, name) for name in sorted(needed)}
    if "eigen" in groups:
        m.update(eigen_measurements(cfg))
    if "timeline" in groups:
        m.update(timeline_measurements(cfg, runs["mean"]))
    if "stick_slip" in groups:
        m.update(stick_slip_measurements(runs))
    if "convergence" in groups:
        m.update(convergence_measurements(cfg, engines, runs))
    if "engagement" in groups:
        m.update(engagement_measurements(cfg, engines, landings))
    return m


def check_inputs() -> dict:
    """Check key -> the measurement names it reads."""
    from dct_sim.analysis.checks import validation_checks
    every = {k: NAN for names in GROUPS.values() for k in names}
    return {c.key: c.inputs for c in validation_checks(every)}


def run_checks(cfg, keys=None, engines=("mean", "harmonic"), landings=None) -> list:
    """The checks ``keys`` (all by default) on ``cfg``, making only the runs they need."""
    from dct_sim.analysis.checks import validation_checks
    inputs = check_inputs()
    keys = list(inputs) if keys is None else list(keys)
    m = measure(cfg, groups_for([k for key in keys for k in inputs[key]]), engines, landings)
    return [c for c in validation_checks(m, partial=True) if c.key in keys]
