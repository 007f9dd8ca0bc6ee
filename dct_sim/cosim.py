"""Monolithic co-simulation master: the lockstep loop of docs/ARCHITECTURE.md in one process.

``simulate(config)`` returns a :class:`Result` whose ``series`` is a structured numpy array with
one row per macro step (FMPy style: named fields, SI units in the names). The ROS nodes run the
same subsystem calls in the same order, so the two agree bit for bit at the same macro step.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from typing import Callable

import numpy as np

from dct_sim.config import SimConfig
from dct_sim.physics import powertrain as pt
from dct_sim.physics.engine import EngineInputs, make_engine
from dct_sim.physics.hydraulics import Actuator, ActuatorInputs
from dct_sim.physics.numerics import nonfinite_fields, numerical_failure_text
from dct_sim.physics.plant import BLOCKING, EXTRA_OUTPUTS, FREE_FLY_HUB, INDEXING, LOCKED, \
    NEUTRAL, PHASE_NAMES, UNBLOCKING, Plant, PlantInputs, PlantOutputs
from dct_sim.physics.tcu import ReferenceTcu, TcuInputs, TcuParams

SCALAR_FIELDS = (
    ("step", np.int64), ("time_s", float), ("phase", np.int8),
    ("sleeve_position_m", float), ("sleeve_velocity_m_s", float), ("sleeve_force_n", float),
    ("cone_torque_nm", float), ("chamfer_torque_nm", float), ("sync_torque_nm", float),
    ("slip_speed_rad_s", float), ("cone_stuck", bool), ("locked", bool),
    ("engine_torque_nm", float), ("engine_speed_rad_s", float), ("crank_angle_rad", float),
    ("vehicle_resistance_torque_nm", float), ("lockup_impulse_nm", float),
    ("chamber1_pressure_pa", float), ("chamber2_pressure_pa", float),
    ("supply_pressure_pa", float), ("piston_force_n", float),
    ("force_velocity_gradient_n_s_m", float),
    ("engage_solenoid_on", bool), ("release_solenoid_on", bool), ("engage_command", bool),
)
DOF_FIELDS = tuple((f"angle_{n}_rad", float) for n in pt.DOF_NAMES_OPEN) + \
    tuple((f"speed_{n}_rad_s", float) for n in pt.DOF_NAMES_OPEN)
SERIES_DTYPE = np.dtype(list(SCALAR_FIELDS) + list(DOF_FIELDS))
# plant outputs the ROS messages do not carry (yet): one row per macro step, beside the series
EXTRA_DTYPE = np.dtype([(name, float) for name in EXTRA_OUTPUTS])
_EXTRA_START = len(PlantOutputs._fields) - len(EXTRA_OUTPUTS)
assert PlantOutputs._fields[_EXTRA_START:] == EXTRA_OUTPUTS

EVENT_KEYS = ("solenoid_on_s", "sleeve_move_start_s", "ring_contact_s", "sync_complete_s",
              "unblock_s", "ring_release_s", "indexing_start_s", "lockup_s")


@dataclasses.dataclass(frozen=True)
class Result:
    engine: str
    macro_step_s: float
    wall_time_s: float
    series: np.ndarray
    extra: np.ndarray | None = None        # EXTRA_DTYPE rows, aligned with series

    def summary(self, substep_peaks: bool = False) -> dict:
        """The run's summary. By default from the series alone, so that it equals the summary
        `dct-sim run` makes from its bag (the ROS messages do not carry the sub-step peaks yet);
        ``substep_peaks=True``: the peaks are maxima over the plant sub-steps (``extra``), the
        physical, step-converged figures (docs/VALIDATION.md)."""
        return summarise(self.series, self.engine, self.macro_step_s, self.wall_time_s,
                         self.extra if substep_peaks else None)


_OPEN_FROM_CLOSED = np.array([i if i < pt.SYNC2 else i - 1 for i in range(len(pt.DOF_NAMES_OPEN))])


def open_vector(values: np.ndarray, locked: bool) -> np.ndarray:
    """15-DOF view of a plant vector: after lockup gear2 and sync2 both take the merged value."""
    return values[_OPEN_FROM_CLOSED] if locked else values


def tcu_params(config: SimConfig) -> TcuParams:
    sc = config.scenario
    return TcuParams(sc.shift_command_time_s, sc.release_after_lockup_s, sc.target_gear)


class RunClock:
    """When does the run end: at end_time_s, or end_after_lockup_s after lockup."""

    def __init__(self, config: SimConfig, macro_step_s: float):
        sc = config.scenario
        self.h = macro_step_s
        self.n_max = int(math.floor(sc.end_time_s / macro_step_s + 1e-9))
        self.after_lockup = sc.end_after_lockup_s
        self.lockup_step: int | None = None

    def finished(self, k: int, locked: bool) -> bool:
        if locked and self.lockup_step is None:
            self.lockup_step = k
        if self.lockup_step is not None and (k - self.lockup_step) * self.h >= self.after_lockup - 1e-12:
            return True
        return k >= self.n_max


def simulate(config: SimConfig, engine_model: str | None = None, macro_step_s: float | None = None,
             progress: Callable[[float, float, int, str], None] | None = None,
             coupling: str = "derivative") -> Result:
    """Run the scenario in one process; ``progress(sim_t, fraction, steps_per_s, phase)``.

    ``coupling="derivative"`` passes the actuator's force/velocity sensitivity to the plant
    (the default, as the nodes do); ``"zoh"`` holds the piston force constant over a step.
    """
    if coupling not in ("derivative", "zoh"):
        raise ValueError(f"coupling {coupling!r}: expected 'derivative' or 'zoh'")
    use_gradient = coupling == "derivative"
    sc = config.scenario
    engine_model = engine_model or sc.engine_model
    h = macro_step_s or sc.macro_step_s
    if sc.plant_max_sub_step_s > h:
        config = config.replace_scenario(plant_max_sub_step_s=h)
    plant, actuator = Plant(config), Actuator(config.hydraulics)
    engine, tcu = make_engine(config.engine, engine_model), ReferenceTcu(tcu_params(config))
    clock = RunClock(config, h)
    rows: list[tuple] = []
    extra: list[tuple] = []
    p_state, p_out = plant.initial()
    a_state, e_state, t_state = actuator.initial(p_out.sleeve_position_m), engine.initial(), tcu.initial()
    wall0 = last_report = time.perf_counter()
    _check_finite("plant state", p_out, 0.0, p_out.phase, ())
    k = 0
    while True:
        t_k = k * h
        t_state, cmd = tcu.step(t_state, TcuInputs(t_k, p_out.locked), h)
        e_in = EngineInputs(p_out.engine_speed_rad_s, p_out.engine_crank_angle_rad, sc.throttle)
        e_state, e_out = engine.step(e_state, e_in, h)
        _check_finite("engine output", e_out, t_k, p_out.phase, e_in)
        a_in = ActuatorInputs(t_k, p_out.sleeve_position_m, cmd.engage_solenoid_on,
                              cmd.release_solenoid_on, cmd.supply_pressure_pa)
        a_state, a_out = actuator.step(a_state, a_in, h)
        _check_finite("actuator output", a_out, t_k, p_out.phase, a_in)
        q = open_vector(p_out.angle_rad, p_out.locked)
        w = open_vector(p_out.speed_rad_s, p_out.locked)
        rows.append((k, t_k, p_out.phase, p_out.sleeve_position_m, p_out.sleeve_velocity_m_s,
                     p_out.sleeve_force_n, p_out.cone_torque_nm, p_out.chamfer_torque_nm,
                     p_out.sync_torque_nm, p_out.slip_speed_rad_s, p_out.cone_stuck, p_out.locked,
                     e_out.torque_nm, p_out.engine_speed_rad_s, p_out.engine_crank_angle_rad,
                     p_out.vehicle_resistance_torque_nm, p_out.lockup_impulse_nm,
                     a_out.chamber1_pressure_pa, a_out.chamber2_pressure_pa,
                     a_out.supply_pressure_pa, a_out.piston_force_n,
                     a_out.force_velocity_gradient_n_s_m, a_out.engage_solenoid_on,
                     a_out.release_solenoid_on, cmd.engage_solenoid_on, *q.tolist(), *w.tolist()))
        extra.append(p_out[_EXTRA_START:])
        if clock.finished(k, p_out.locked):
            break
        p_in = PlantInputs(e_out.torque_nm, a_out.piston_force_n,
                           a_out.force_velocity_gradient_n_s_m if use_gradient else 0.0,
                           a_out.sleeve_velocity_m_s)
        p_state, p_out = plant.step(p_state, p_in, h)
        # the plant node makes the same check on the state it would publish next
        _check_finite("plant state", p_out, (k + 1) * h, p_out.phase, p_in)
        k += 1
        if progress is not None and (k & 255) == 0:
            now = time.perf_counter()
            if now - last_report >= 0.5:
                last_report = now
                progress(t_k, k / clock.n_max, int(k / (now - wall0)), PHASE_NAMES[p_out.phase])
    wall = time.perf_counter() - wall0
    return Result(engine_model, h, wall, np.array(rows, dtype=SERIES_DTYPE),
                  np.array(extra, dtype=EXTRA_DTYPE))


def _check_finite(what: str, outputs, t_s: float, phase: int, inputs) -> None:
    """FloatingPointError with the diagnostic the nodes give (dct_sim.physics.numerics) if a
    float of ``outputs`` is not finite."""
    bad = nonfinite_fields(outputs)
    if bad:
        raise FloatingPointError(numerical_failure_text(what, bad, t_s, phase, inputs))


def _first_time(series: np.ndarray, mask: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(series["time_s"][idx[0]]) if idx.size else None


def events(series: np.ndarray) -> dict:
    phase = series["phase"]
    blocking = phase == BLOCKING
    return {
        "solenoid_on_s": _first_time(series, series["engage_solenoid_on"]),
        "sleeve_move_start_s": _first_time(series, phase > NEUTRAL),
        "ring_contact_s": _first_time(series, phase >= BLOCKING),
        "sync_complete_s": _first_time(series, (blocking & series["cone_stuck"]) | (phase == UNBLOCKING)),
        "unblock_s": _first_time(series, phase >= UNBLOCKING),
        "ring_release_s": _first_time(series, phase >= FREE_FLY_HUB),
        "indexing_start_s": _first_time(series, phase == INDEXING),
        "lockup_s": _first_time(series, phase == LOCKED),
    }


def stick_slip_episodes(series: np.ndarray) -> int:
    """Breakaways of the stuck cone (stuck -> slipping) while the sleeve is at the ring."""
    at_ring = (series["phase"] == BLOCKING) | (series["phase"] == UNBLOCKING)
    stuck = series["cone_stuck"] & at_ring
    return int(np.count_nonzero(stuck[:-1] & ~stuck[1:] & at_ring[1:]))


def summarise(series: np.ndarray, engine: str, macro_step_s: float, wall_time_s: float,
              extra: np.ndarray | None = None) -> dict:
    """Events, stick-slip and the physical peaks of the engagement.

    With ``extra`` (the monolith's EXTRA_DTYPE rows) the peaks are maxima over the plant
    sub-steps; without (a bag, or ``Result.summary()``) they are maxima of the macro-step means
    of the series (``peaks_from`` says which).
    ``peak_sync_torque_nm``: cone (+ chamfer) torque on gear2 while the sleeve is at the ring
    (blocking and unblocking: the synchronising torque); ``peak_indexing_torque_nm``: the
    gear-chamfer torque while indexing;
    ``peak_engagement_torque_nm``: the dog-flank impact torque (the paper's lockup spike);
    ``peak_ring_contact_force_n`` / ``peak_hub_contact_force_n``: axial contact force on the
    sleeve at the ring chamfers (first bump) and at the gear chamfers (second bump);
    ``peak_piston_force_n``: the actuator force applied to the sleeve.
    ``lockup_impulse_nm`` is kept for compatibility: gear2's momentum jump at the merge divided
    by the macro step, not a torque (about 0: the merge happens at zero relative speed).
    """
    phase = series["phase"]
    n = len(series)
    ring = (phase == BLOCKING) | (phase == UNBLOCKING)
    hub = phase == INDEXING
    if extra is not None and len(extra) == n and n > 1:
        # row k+1 holds the step [t_k, t_k+1]; attribute it to the phase it started in
        sync = np.r_[0.0, extra["sync_torque_peak_nm"][1:]]
        contact = np.r_[0.0, extra["contact_force_peak_n"][1:]]
        engage = extra["engagement_torque_peak_nm"]
        piston = extra["piston_force_applied_peak_n"]
        start_phase = np.r_[phase[0], phase[:-1]]
        ring = (start_phase == BLOCKING) | (start_phase == UNBLOCKING)
        hub = start_phase == INDEXING
        source = "sub-step maxima"
    else:
        sync = np.abs(series["sync_torque_nm"])
        contact = np.where(ring | hub, series["sleeve_force_n"], 0.0)
        engage = np.where(phase == LOCKED, np.abs(series["sync_torque_nm"]), 0.0)
        piston = series["piston_force_n"]
        source = "macro-step means"

    def peak(values, mask=None):
        v = values if mask is None else values[mask]
        return float(np.max(v)) if len(v) else 0.0

    impulse = series["lockup_impulse_nm"]
    return {
        "engine": engine,
        "sim_time_s": float(series["time_s"][-1]),
        "wall_time_s": wall_time_s,
        "macro_step_s": macro_step_s,
        "events": events(series),
        "stick_slip_episodes": stick_slip_episodes(series),
        "peak_sync_torque_nm": peak(sync, ring),
        "peak_indexing_torque_nm": peak(sync, hub),
        "peak_engagement_torque_nm": peak(engage),
        "peak_ring_contact_force_n": peak(contact, ring),
        "peak_hub_contact_force_n": peak(contact, hub),
        "peak_piston_force_n": peak(piston),
        "peaks_from": source,
        "lockup_impulse_nm": float(np.max(impulse)) if len(impulse) else 0.0,
    }


def print_progress(sim_t: float, fraction: float, steps_per_s: int, phase: str) -> None:
    print(f"  t = {sim_t * 1e3:7.1f} ms  ({min(fraction, 1) * 100:5.1f} %)  "
          f"{steps_per_s:7d} steps/s  phase {phase}", file=sys.stderr, flush=True)
