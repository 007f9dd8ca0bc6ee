"""Monolithic co-simulation master: the lockstep loop of docs/ARCHITECTURE.md in one process.

``simulate(config)`` returns a :class:`Result` whose ``series`` is a structured numpy array with
one row per exchange step (FMPy style: named fields, SI units in the names). The ROS nodes run
the same subsystem calls in the same order, so the two agree bit for bit at the same exchange
step and coupling.

Multi-rate exchange (coupling ``"tables"``, the default): the engine sends its torque over the
crank angle the step will cover, the actuator its piston force predicted over the step; the
plant integrates the exchange step in its own sub-steps, evaluating both at each sub-step, and
reports the transitions inside the step at its sub-step resolution (``event_times_s``,
``event_kinds``) and the peaks over its sub-steps. Each row carries those reduced to fixed
fields (first time of each event kind in the step, breakaways at the ring, the peaks), so that
:func:`events` / :func:`summarise` are at the plant's internal resolution, not the exchange grid,
for a series from :func:`simulate` and one rebuilt from a bag alike.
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
from dct_sim.physics.plant import BLOCKING, EVENT_CONE_SLIP, EVENT_CONE_STICK, EVENT_NAMES, \
    FREE_FLY_HUB, INDEXING, LOCKED, NEUTRAL, PHASE_NAMES, STEP_PEAK_OUTPUTS, UNBLOCKING, Plant, \
    PlantInputs, PlantOutputs
from dct_sim.physics.tcu import ReferenceTcu, TcuInputs, TcuParams, tcu_params  # noqa: F401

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
#: per row, the transitions inside the step that ended at the row's time (PlantOutputs
#: event_times_s / event_kinds reduced by :func:`event_row`): the first time of each kind in the
#: step (NaN: none), the cone breakaways at the ring, and the peaks over the plant's sub-steps
#: (PlantOutputs STEP_PEAK_OUTPUTS, as PlantState carries them)
EVENT_TIME_FIELDS = tuple(f"event_{name}_s" for name in EVENT_NAMES)
STEP_FIELDS = tuple((name, float) for name in EVENT_TIME_FIELDS) + (
    ("ring_breakaways", np.int16),) + tuple((name, float) for name in STEP_PEAK_OUTPUTS)
SERIES_DTYPE = np.dtype(list(SCALAR_FIELDS) + list(DOF_FIELDS) + list(STEP_FIELDS))
#: every in-step event of a run (Result.events)
EVENT_DTYPE = np.dtype([("step", np.int64), ("time_s", float), ("kind", np.uint8)])
COUPLINGS = ("tables", "derivative", "zoh")

_PEAKS_START = len(PlantOutputs._fields) - len(STEP_PEAK_OUTPUTS)
assert PlantOutputs._fields[_PEAKS_START:] == STEP_PEAK_OUTPUTS

EVENT_KEYS = ("solenoid_on_s", "sleeve_move_start_s", "ring_contact_s", "sync_complete_s",
              "unblock_s", "ring_release_s", "indexing_start_s", "lockup_s")


@dataclasses.dataclass(frozen=True)
class Result:
    engine: str
    exchange_step_s: float            # the exchange step
    wall_time_s: float
    series: np.ndarray
    events: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, EVENT_DTYPE))
    coupling: str = "tables"

    @property
    def macro_step_s(self) -> float:
        """Deprecated name of :attr:`exchange_step_s` (one more release)."""
        return self.exchange_step_s

    def summary(self) -> dict:
        return summarise(self.series, self.engine, self.exchange_step_s, self.wall_time_s)


def event_row(times, kinds, phase_at_start: int) -> tuple:
    """One step's events reduced to the row fields of STEP_FIELDS without the peaks: the
    first time of each kind (NaN: none) and the cone breakaways at the ring (stuck -> slipping
    with the sleeve still at the ring: the phase after the sub-step is blocking or unblocking).
    ``phase_at_start``: the phase at the start of the step (the previous row's)."""
    first = [math.nan] * len(EVENT_NAMES)
    breakaways = 0
    phase = phase_at_start
    for t, kind in zip(times, kinds):
        kind = int(kind)
        if math.isnan(first[kind]):
            first[kind] = float(t)
        if kind < EVENT_CONE_STICK:
            phase = kind
        elif kind == EVENT_CONE_SLIP and phase in (BLOCKING, UNBLOCKING):
            breakaways += 1
    return (*first, breakaways)


_OPEN_FROM_CLOSED = np.array([i if i < pt.SYNC2 else i - 1 for i in range(len(pt.DOF_NAMES_OPEN))])


def open_vector(values: np.ndarray, locked: bool) -> np.ndarray:
    """15-DOF view of a plant vector: after lockup gear2 and sync2 both take the merged value."""
    return values[_OPEN_FROM_CLOSED] if locked else values


class RunClock:
    """When does the run end: at end_time_s, or end_after_lockup_s after lockup."""

    def __init__(self, config: SimConfig, exchange_step_s: float):
        sc = config.scenario
        self._set(exchange_step_s, sc.end_time_s, sc.end_after_lockup_s)

    @classmethod
    def from_times(cls, exchange_step_s: float, end_time_s: float, end_after_lockup_s: float):
        """The same clock from the values a START tick carries (the plant node)."""
        clock = cls.__new__(cls)
        clock._set(exchange_step_s, end_time_s, end_after_lockup_s)
        return clock

    def _set(self, h: float, end_time_s: float, end_after_lockup_s: float) -> None:
        self.h = h
        self.n_max = int(math.floor(end_time_s / h + 1e-9))
        self.after_lockup = end_after_lockup_s
        self.lockup_step: int | None = None

    def finished(self, k: int, locked: bool) -> bool:
        if locked and self.lockup_step is None:
            self.lockup_step = k
        if self.lockup_step is not None and (k - self.lockup_step) * self.h >= self.after_lockup - 1e-12:
            return True
        return k >= self.n_max


def simulate(config: SimConfig, engine_model: str | None = None, exchange_step_s: float | None = None,
             progress: Callable[[float, float, int, str], None] | None = None,
             coupling: str = "tables", *, macro_step_s: float | None = None) -> Result:
    """Run the scenario in one process; ``progress(sim_t, fraction, steps_per_s, phase)``.
    ``exchange_step_s``: the exchange step (default ``scenario.exchange_step_s``).

    ``coupling``: ``"tables"`` (the default, the multi-rate exchange): the engine's torque over
    crank angle and the actuator's predicted force over the step, with the force/velocity
    sensitivity; ``"derivative"``: torque and force held over the step, the force corrected
    with the sensitivity (the scheme before the multi-rate exchange); ``"zoh"``: torque and
    force held (plain zero-order hold, the baseline).
    """
    if macro_step_s is not None:            # the exchange step's deprecated keyword
        import warnings
        warnings.warn("simulate(macro_step_s=...) is deprecated: use exchange_step_s",
                      DeprecationWarning, stacklevel=2)
        exchange_step_s = exchange_step_s or macro_step_s
    if coupling not in COUPLINGS:
        raise ValueError(f"coupling {coupling!r}: expected one of {', '.join(COUPLINGS)}")
    use_gradient = coupling != "zoh"
    use_tables = coupling == "tables"
    sc = config.scenario
    engine_model = engine_model or sc.engine_model
    h = exchange_step_s or sc.exchange_step_s
    config = plant_config(config, h)
    h_table = h if use_tables else 0.0       # the subsystems make tables for this horizon
    plant, actuator = Plant(config), Actuator(config.hydraulics)
    engine, tcu = make_engine(config.engine, engine_model), ReferenceTcu(tcu_params(config))
    clock = RunClock(config, h)
    rows: list[tuple] = []
    ev_rows: list[tuple] = []
    p_state, p_out = plant.initial()
    phase_before = p_out.phase
    a_state, e_state, t_state = actuator.initial(p_out.sleeve_position_m), engine.initial(), tcu.initial()
    wall0 = last_report = time.perf_counter()
    _check_finite("plant state", p_out, 0.0, p_out.phase, ())
    k = 0
    while True:
        t_k = k * h
        t_state, cmd = tcu.step(t_state, TcuInputs(t_k, p_out.locked), h)
        e_in = EngineInputs(p_out.engine_speed_rad_s, p_out.engine_crank_angle_rad, sc.throttle)
        e_state, e_out = engine.step(e_state, e_in, h_table)
        _check_finite("engine output", e_out, t_k, p_out.phase, e_in)
        a_in = ActuatorInputs(t_k, p_out.sleeve_position_m, cmd.engage_solenoid_on,
                              cmd.release_solenoid_on, cmd.supply_pressure_pa)
        a_state, a_out = actuator.step(a_state, a_in, h_table)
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
                     a_out.release_solenoid_on, cmd.engage_solenoid_on, *q.tolist(), *w.tolist(),
                     *event_row(p_out.event_times_s, p_out.event_kinds, phase_before),
                     *p_out[_PEAKS_START:]))
        ev_rows.extend((k, t, kind) for t, kind in zip(p_out.event_times_s, p_out.event_kinds))
        phase_before = p_out.phase
        if clock.finished(k, p_out.locked):
            break
        p_in = plant_inputs(e_out, a_out, use_gradient)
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
                  np.array(ev_rows, dtype=EVENT_DTYPE), coupling)


def plant_config(config: SimConfig, exchange_step_s: float) -> SimConfig:
    """The configuration the plant runs with at an exchange step: its internal steps at most
    the exchange step (the monolith and the plant node both build the plant from this)."""
    h = exchange_step_s
    if config.scenario.plant_max_sub_step_s > h:
        config = config.replace_scenario(plant_max_sub_step_s=h)
    if config.scenario.plant_input_sub_step_s > h:
        config = config.replace_scenario(plant_input_sub_step_s=h)
    return config


def plant_inputs(e_out, a_out, use_gradient: bool = True) -> PlantInputs:
    """The plant's inputs of step k from the engine's and the actuator's outputs of step k
    (the tables pass through as they are; empty ones mean held values)."""
    return PlantInputs(e_out.torque_nm, a_out.piston_force_n,
                       a_out.force_velocity_gradient_n_s_m if use_gradient else 0.0,
                       a_out.sleeve_velocity_m_s,
                       e_out.table_crank_angle_start_rad, e_out.table_crank_angle_step_rad,
                       tuple(e_out.table_torque_nm), a_out.force_table_step_s,
                       tuple(a_out.force_table_n))


def _check_finite(what: str, outputs, t_s: float, phase: int, inputs) -> None:
    """FloatingPointError with the diagnostic the nodes give (dct_sim.physics.numerics) if a
    float of ``outputs`` is not finite."""
    bad = nonfinite_fields(outputs)
    if bad:
        raise FloatingPointError(numerical_failure_text(what, bad, t_s, phase, inputs))


def _first_time(series: np.ndarray, mask: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(series["time_s"][idx[0]]) if idx.size else None


def _first_event(series: np.ndarray, kinds) -> float | None:
    """Earliest in-step time of any of ``kinds`` in the first row that has one."""
    t = np.fmin.reduce([series[EVENT_TIME_FIELDS[k]] for k in kinds], axis=0)
    idx = np.flatnonzero(~np.isnan(t))
    return float(t[idx[0]]) if idx.size else None


def events(series: np.ndarray) -> dict:
    """Event times at the plant's internal resolution (the in-step event fields), except
    ``solenoid_on_s`` (the actuator's active solenoid, on the exchange grid). A series without
    the in-step fields (an older one) falls back to :func:`grid_events`."""
    if EVENT_TIME_FIELDS[0] not in (series.dtype.names or ()):
        return grid_events(series)
    phases = range(LOCKED + 1)
    return {
        "solenoid_on_s": _first_time(series, series["engage_solenoid_on"]),
        "sleeve_move_start_s": _first_event(series, phases[NEUTRAL + 1:]),
        "ring_contact_s": _first_event(series, phases[BLOCKING:]),
        "sync_complete_s": _first_event(series, (EVENT_CONE_STICK, UNBLOCKING)),
        "unblock_s": _first_event(series, phases[UNBLOCKING:]),
        "ring_release_s": _first_event(series, phases[FREE_FLY_HUB:]),
        "indexing_start_s": _first_event(series, (INDEXING,)),
        "lockup_s": _first_event(series, (LOCKED,)),
    }


def grid_events(series: np.ndarray) -> dict:
    """Event times as the first row (exchange-grid time) where the state shows them."""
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
    """Breakaways of the stuck cone (stuck -> slipping) while the sleeve is at the ring, at the
    plant's internal resolution (``ring_breakaways`` of the rows)."""
    if "ring_breakaways" in (series.dtype.names or ()):
        return int(np.sum(series["ring_breakaways"]))
    at_ring = (series["phase"] == BLOCKING) | (series["phase"] == UNBLOCKING)
    stuck = series["cone_stuck"] & at_ring
    return int(np.count_nonzero(stuck[:-1] & ~stuck[1:] & at_ring[1:]))


def summarise(series: np.ndarray, engine: str, exchange_step_s: float, wall_time_s: float) -> dict:
    """Events, stick-slip and the physical peaks of the engagement, from the series alone (so
    that ``dct-sim run``'s summary from its bag equals the monolith's).

    The peaks are maxima over the plant's internal sub-steps (the rows' ``step_peak_*``
    fields, PlantOutputs.STEP_PEAK_OUTPUTS), each over the sub-steps of its phase(s):
    ``peak_sync_torque_nm``: cone (+ chamfer) torque on gear2 while the sleeve is at the ring
    (blocking and unblocking: the synchronising torque); ``peak_indexing_torque_nm``: cone +
    gear-chamfer torque while indexing; ``peak_engagement_torque_nm``: the dog-flank impact
    torque (the paper's lockup spike); ``peak_sleeve_force_n``: the axial sleeve force in any
    phase; ``peak_ring_contact_force_n`` / ``peak_hub_contact_force_n``: the contact force at
    the ring chamfers (first bump) and at the gear chamfers (second bump);
    ``peak_piston_force_n``: the actuator force applied to the sleeve (within the pressure
    bound). An older series without those fields gives the maxima of the step means of its
    phase rows (``peaks_from`` says which).
    ``lockup_impulse_nm``: gear2's momentum jump at the merge divided by the exchange step,
    not a torque (about 0: the merge happens at zero relative speed on the flank).
    ``initial_crank_angle_rad``: the crank phase at t = 0 (first row's engine angle, wrapped);
    ``sync_cone_torque_nm``: the synchronising torque of eq. 4, the median |cone torque| of
    the rows blocking with the cone slipping (f_d F R_C / sin alpha at the sleeve force, plus
    the viscous part); ``peak_ring_bump_torque_nm``: the peak of ``peak_sync_torque_nm``'s
    window, which the ring-contact bump sets (its old name kept).
    """
    impulse = series["lockup_impulse_nm"]

    def peak(values, mask=None):
        v = values if mask is None else values[mask]
        return float(np.max(v)) if len(v) else 0.0

    if "step_peak_piston_force_n" in (series.dtype.names or ()):
        peaks = {
            "peak_sync_torque_nm": peak(series["step_peak_sync_torque_nm"]),
            "peak_indexing_torque_nm": peak(series["step_peak_indexing_torque_nm"]),
            "peak_engagement_torque_nm": peak(series["step_peak_engagement_torque_nm"]),
            "peak_sleeve_force_n": peak(series["step_peak_sleeve_force_n"]),
            "peak_ring_contact_force_n": peak(series["step_peak_ring_contact_force_n"]),
            "peak_hub_contact_force_n": peak(series["step_peak_hub_contact_force_n"]),
            "peak_piston_force_n": peak(series["step_peak_piston_force_n"]),
            "peaks_from": "sub-step maxima",
        }
    else:
        phase = series["phase"]
        ring = (phase == BLOCKING) | (phase == UNBLOCKING)
        hub = phase == INDEXING
        sync = np.abs(series["sync_torque_nm"])
        force = series["sleeve_force_n"]
        peaks = {
            "peak_sync_torque_nm": peak(sync, ring),
            "peak_indexing_torque_nm": peak(sync, hub),
            "peak_engagement_torque_nm": peak(np.where(impulse > 0, 0.0, sync), phase == LOCKED),
            "peak_sleeve_force_n": peak(force),
            "peak_ring_contact_force_n": peak(force, ring),
            "peak_hub_contact_force_n": peak(force, hub),
            "peak_piston_force_n": peak(series["piston_force_n"]),
            "peaks_from": "exchange-step means",
        }
    phase = series["phase"]
    slipping = (phase == BLOCKING) & ~series["cone_stuck"]
    return {
        "engine": engine,
        "sim_time_s": float(series["time_s"][-1]),
        "wall_time_s": wall_time_s,
        "exchange_step_s": exchange_step_s,
        "macro_step_s": exchange_step_s,      # its deprecated name, for one more release
        "events": events(series),
        "stick_slip_episodes": stick_slip_episodes(series),
        **peaks,
        "lockup_impulse_nm": float(np.max(impulse)) if len(impulse) else 0.0,
        # what the run was: the crank phase at t = 0 (the engine angle of the first row)
        "initial_crank_angle_rad": float(series["crank_angle_rad"][0]) if len(series) else 0.0,
        # the synchronising torque of eq. 4 (cone slipping, sleeve blocked at the ring: median of
        # the rows' cone torque), apart from the ring-contact bump's peak (peak_sync_torque_nm,
        # kept under its old name too)
        "sync_cone_torque_nm": float(np.median(np.abs(series["cone_torque_nm"][slipping])))
        if np.any(slipping) else 0.0,
        "peak_ring_bump_torque_nm": peaks["peak_sync_torque_nm"],
    }


def print_progress(sim_t: float, fraction: float, steps_per_s: int, phase: str) -> None:
    print(f"  t = {sim_t * 1e3:7.1f} ms  ({min(fraction, 1) * 100:5.1f} %)  "
          f"{steps_per_s:7d} steps/s  phase {phase}", file=sys.stderr, flush=True)
