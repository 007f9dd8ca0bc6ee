"""A recorded distributed run as the monolithic master's time series.

``series_from_bag(path)`` reads PlantState, EngineOutput, ActuatorOutput and ActuatorCommand
of one run (default: the last run in the bag) with :class:`dct_sim.bags.reader.BagReader` and
returns a structured array with :data:`dct_sim.cosim.SERIES_DTYPE` fields, one row per lockstep
step, filled exactly as ``dct_sim.cosim.simulate`` fills its rows (the DOF vectors in the open
15-DOF coordinates, gear2 taking the merged value after lockup), so that
``dct_sim.cosim.summarise`` and every analysis tool take either.

``time_s`` is ``step * h`` with h the macro step (``exchange_step_s``, else recovered from the
header stamps: the integer nanoseconds of one step, / 1e9), which is how the masters compute
t_k. A step that lacks one of the four messages ends the series there (a bag cut short).
``lockup_impulse_nm`` comes from PlantState when the message has that field, else it is 0.
The in-step event fields and peaks (``dct_sim.cosim.STEP_FIELDS``) are rebuilt from
PlantState's ``event_times_s``, ``event_kinds`` and ``step_peak_*`` with the same reduction as
the monolith (``dct_sim.cosim.event_row``), so a bag's summary equals the monolith's; a bag
without those fields gets them from the phase changes between steps (exchange-grid times).
A TCU outside the lockstep sends its commands with run_id 0 (docs/TCU_CONTRACT.md): then
``engage_command`` of step k is the command ActuatorOutput(k) says it applied (``command_*``:
the recorded run_id-0 command of that stamp and step), else the latest such command recorded
before ActuatorOutput(k) (the actuator uses the latest it received), and False before the first
one or with no TCU. A clock-gated ROS-style TCU (``--tcu-style ros``) is one of these; the run
status names it (``tcu``).
ROS-free (decodes with mcap_ros2 from the schemas in the bag).
"""
from __future__ import annotations

import os

import numpy as np

from dct_sim import topics as T
from dct_sim.physics import powertrain as pt

_PLANT_SCALARS = ("sleeve_position_m", "sleeve_velocity_m_s", "sleeve_force_n", "cone_torque_nm",
                  "chamfer_torque_nm", "sync_torque_nm", "slip_speed_rad_s", "cone_stuck",
                  "locked", "engine_speed_rad_s", "vehicle_resistance_torque_nm")
_ACTUATOR_SCALARS = ("chamber1_pressure_pa", "chamber2_pressure_pa", "supply_pressure_pa",
                     "piston_force_n", "force_velocity_gradient_n_s_m", "engage_solenoid_on",
                     "release_solenoid_on")
_TOPICS = T.LOCKSTEP_DATA_TOPICS
ENGINE_NAMES = {0: "mean", 1: "harmonic"}


class SeriesError(ValueError):
    """The bag holds no complete lockstep step (one line for the user)."""


def _stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def read_run(path: str | os.PathLike, run_id: int | None = None,
             exchange_step_s: float | None = None, verify: bool = False,
             allow_partial: bool = False) -> dict:
    """``{"run_id", "steps": {topic: {step: msg}}, "runs": [run ids in order]}``.

    A message is taken as the nodes take it (``dct_sim.nodes.validation``): the first one of
    each (run, topic, step) whose values are valid and, when ``exchange_step_s`` is given, whose
    stamp is that step's time and which was recorded while its step or the one before was
    the current one (the last /clock recorded before it, when /clock is in the bag: a node
    takes only inputs of its current step or the next one; if no message of that step was,
    the first valid one). Anything else on the topics (a foreign node's bad messages, which
    the recorder records as well) is skipped. The default run is the last one that has a
    complete step 0.

    ``verify``: open the bag with :func:`dct_sim.bags.verify.open_bag` (CRCs, records,
    schemas; refused in one line, or read up to its first damage with ``allow_partial``);
    else leniently (what ``dct-sim run`` does with the bag it has just recorded). Any read
    problem is a :class:`SeriesError` (one line)."""
    from dct_sim.bags.reader import BagReadError
    try:
        return _read_run(path, run_id, exchange_step_s, verify, allow_partial)
    except BagReadError as err:
        raise SeriesError(str(err)) from None
    except AttributeError as err:       # a message definition that lacks a field we read
        raise SeriesError(f"{path}: a recorded message lacks a field this dct_sim reads "
                          f"({err})") from None


def _read_run(path, run_id, exchange_step_s, verify, allow_partial) -> dict:
    from dct_sim.bags.reader import BagReader
    from dct_sim.nodes.validation import stamp_problem, value_problem
    if verify:
        from dct_sim.bags.verify import open_bag
        reader = open_bag(path, allow_partial=allow_partial)
    else:
        reader = BagReader(path)
    by_run: dict[int, dict[str, dict[int, object]]] = {}
    skipped = 0
    early: dict[tuple, bool] = {}        # (run, topic, step) held by a message recorded early
    clock_step = None                    # step of the last /clock recorded (macro step known)
    free_commands: list[tuple[int, object]] = []   # (file position, command) of run_id 0
    position: dict[tuple, int] = {}      # (run, step) -> file position of its ActuatorOutput
    statuses: dict[int, object] = {}     # run -> its last RunStatus
    running_ns: dict[int, int] = {}      # run -> wall time of its first RUNNING status
    ended_ns: dict[int, int] = {}        # run -> wall time of its last status that has one
    want = _TOPICS + (T.RUN_STATUS,) + ((T.CLOCK,) if exchange_step_s is not None else ())
    for index, (bag_msg, msg) in enumerate(reader.decoded(want)):
        topic = bag_msg.topic
        if topic == T.CLOCK:
            c = msg.clock
            clock_step = round((int(c.sec) * 1_000_000_000 + int(c.nanosec)) * 1e-9
                               / exchange_step_s)
            continue
        if topic == T.RUN_STATUS:
            run = int(msg.run_id)
            statuses[run] = msg
            if bag_msg.publish_time_ns != bag_msg.log_time_ns:   # sim_clock's send time (wall)
                if int(msg.state) == 1 and run not in running_ns:           # STATE_RUNNING
                    running_ns[run] = int(bag_msg.publish_time_ns)
                if int(msg.state) >= 1:                     # RUNNING, DONE, FAILED
                    ended_ns[run] = int(bag_msg.publish_time_ns)
            continue
        if topic == T.TCU_COMMAND and int(msg.run_id) == 0:
            # a TCU outside the lockstep: the actuator takes the latest one it received
            if value_problem(topic, msg) is None:
                free_commands.append((index, msg))
            else:
                skipped += 1
            continue
        step = int(msg.step)
        if value_problem(topic, msg) is not None or (
                exchange_step_s is not None and stamp_problem(msg, step, exchange_step_s) is not None):
            skipped += 1
            continue
        in_step = clock_step is None or step - clock_step <= 1   # not recorded too early
        per_topic = by_run.setdefault(int(msg.run_id), {t: {} for t in _TOPICS})
        held = per_topic[topic].get(step)
        if held is None or (early.get((int(msg.run_id), topic, step)) and in_step):
            if topic == T.ACTUATOR_OUTPUT:
                position[(int(msg.run_id), step)] = index
        if held is None:
            per_topic[topic][step] = msg          # the first one wins...
            if not in_step:
                early[(int(msg.run_id), topic, step)] = True
        elif early.get((int(msg.run_id), topic, step)) and in_step:
            per_topic[topic][step] = msg          # ...unless it came steps ahead of its time
            del early[(int(msg.run_id), topic, step)]
            skipped += 1
        else:
            skipped += 1
    by_run.pop(0, None)                  # run id 0 is no run (free-running commands only)
    if not by_run:
        raise SeriesError(f"{path}: no PlantState/EngineOutput/ActuatorOutput/ActuatorCommand "
                          "messages in the bag")
    runs = list(by_run)
    if run_id is None:
        complete = [r for r in runs if all(0 in by_run[r][t] for t in _TOPICS)]
        run_id = (complete or runs)[-1]
    if run_id not in by_run:
        raise SeriesError(f"{path}: no run {run_id} in the bag (runs: {runs})")
    return {"run_id": run_id, "steps": by_run[run_id], "runs": runs,
            "truncated": reader.truncated, "skipped": skipped,
            "truncation_reason": reader.truncation_reason, "metadata": reader.metadata,
            "free_commands": free_commands, "status": statuses.get(run_id),
            "position": {k: i for (r, k), i in position.items() if r == run_id},
            "wall_time_s": (ended_ns[run_id] - running_ns[run_id]) * 1e-9
            if run_id in running_ns and run_id in ended_ns else None}


def _latest_free_commands(run: dict, steps: int, any_run: bool = False) -> dict[int, object]:
    """Step -> the run_id-0 command in force for it: the one its ActuatorOutput says it applied
    (stamp and step, ``command_*``), else the latest one recorded before the step's
    ActuatorOutput (the actuator uses the latest command it received; the recorder may write a
    command and the ActuatorOutput that took it in either order)."""
    free, position = run["free_commands"], run["position"]
    outputs = run["steps"][T.ACTUATOR_OUTPUT]
    by_id: dict[tuple[int, int], object] = {}
    for _, msg in free:
        by_id.setdefault((_stamp_ns(msg), int(msg.step)), msg)
    out, i, latest = {}, 0, None
    for k in range(steps):
        if k not in position:
            break
        while i < len(free) and free[i][0] < position[k]:
            latest = free[i][1]
            i += 1
        a = outputs.get(k)
        if a is not None and getattr(a, "command_valid", False) and \
                (any_run or int(getattr(a, "command_run_id", 1)) == 0):
            s = a.command_stamp
            used = by_id.get((int(s.sec) * 1_000_000_000 + int(s.nanosec), int(a.command_step)))
            if used is not None:
                out[k] = used
                continue
        if latest is not None:
            out[k] = latest
    return out


def macro_step_from_stamps(plant_steps: dict) -> float:
    ks = sorted(plant_steps)
    if len(ks) < 2:
        raise SeriesError("one step only: pass exchange_step_s")
    diffs = [(_stamp_ns(plant_steps[b]) - _stamp_ns(plant_steps[a])) / (b - a)
             for a, b in zip(ks, ks[1:])]
    return round(float(np.median(diffs))) / 1e9


def series_from_bag(path: str | os.PathLike, exchange_step_s: float | None = None,
                    run_id: int | None = None, with_info: bool = False,
                    verify: bool = False, allow_partial: bool = False):
    """The run's series (see module doc); with ``with_info`` also
    ``{"run_id", "engine", "exchange_step_s", "steps", "truncated"}``. ``verify``,
    ``allow_partial``: see :func:`read_run` (an analysis command passes ``verify=True``)."""
    run = read_run(path, run_id, exchange_step_s, verify, allow_partial)
    steps = run["steps"]
    plant, engine, actuator, command = (steps[t] for t in _TOPICS)
    # the TCU: a lockstep participant (commands of the run), free-running (run_id 0) or none
    tcu = "lockstep" if command else "free-running" if run["free_commands"] else "none"
    label = str(getattr(run["status"], "tcu", "") or "")
    gated = label.startswith("tcu (clock-gated")
    if gated:                                   # a ROS-style TCU: its run_id is its own affair
        tcu = label[len("tcu ("):-1]            # "clock-gated: /tcu every 0.01 s"
        run["free_commands"] = [(-1, m) for _, m in sorted(command.items())] + \
            run["free_commands"]
        command = {}
    n = 0
    while n in plant and n in engine and n in actuator and (n in command or tcu != "lockstep"):
        n += 1
    if tcu != "lockstep":
        command = _latest_free_commands(run, n, any_run=gated)
    if n == 0:
        missing = [t for t in _TOPICS if 0 not in steps[t] and (t != T.TCU_COMMAND or
                                                                tcu == "lockstep")]
        raise SeriesError(f"{path}: step 0 of run {run['run_id']} incomplete "
                          f"(missing {', '.join(missing)})")
    h = exchange_step_s if exchange_step_s is not None else macro_step_from_stamps(
        {k: plant[k] for k in range(n)})
    series = np.zeros(n, dtype=_dtype())
    names_open = pt.DOF_NAMES_OPEN
    angle_cols = [f"angle_{d}_rad" for d in names_open]
    speed_cols = [f"speed_{d}_rad_s" for d in names_open]
    has_impulse = hasattr(plant[0], "lockup_impulse_nm")
    has_events = hasattr(plant[0], "event_kinds")
    has_peaks = hasattr(plant[0], "step_peak_piston_force_n")
    from dct_sim.cosim import EVENT_TIME_FIELDS, event_row, open_vector
    from dct_sim.physics.plant import BLOCKING, INDEXING, LOCKED, STEP_PEAK_OUTPUTS, UNBLOCKING
    phase_before = plant[0].phase
    for k in range(n):
        ps, eo, ao, cmd = plant[k], engine[k], actuator[k], command.get(k)
        row = series[k]
        row["step"], row["time_s"], row["phase"] = k, k * h, ps.phase
        for name in _PLANT_SCALARS:
            row[name] = getattr(ps, name)
        row["lockup_impulse_nm"] = ps.lockup_impulse_nm if has_impulse else 0.0
        row["crank_angle_rad"] = ps.engine_crank_angle_rad
        row["engine_torque_nm"] = eo.torque_nm
        for name in _ACTUATOR_SCALARS:
            row[name] = getattr(ao, name)
        row["engage_command"] = cmd.engage_solenoid_on if cmd is not None else False
        q = open_vector(np.asarray(ps.angle_rad, dtype=float), bool(ps.locked))
        w = open_vector(np.asarray(ps.speed_rad_s, dtype=float), bool(ps.locked))
        for i in range(len(names_open)):
            row[angle_cols[i]] = q[i]
            row[speed_cols[i]] = w[i]
        # in-step events and peaks, reduced exactly as dct_sim.cosim.simulate does
        if has_events:
            times, kinds = list(ps.event_times_s), list(ps.event_kinds)
        else:         # an older bag: the phase/stuck changes seen at the step's end only
            times, kinds = _grid_events(k * h, plant[k - 1] if k else None, ps)
        if has_peaks:
            for name in STEP_PEAK_OUTPUTS:
                row[name] = getattr(ps, name)
        else:         # an older bag: the step means, by the phase at the step's end
            ring, hub = ps.phase in (BLOCKING, UNBLOCKING), ps.phase == INDEXING
            sync = 0.0 if row["lockup_impulse_nm"] > 0 else abs(ps.sync_torque_nm)
            row["step_peak_sync_torque_nm"] = sync if ring else 0.0
            row["step_peak_sleeve_force_n"] = ps.sleeve_force_n
            row["step_peak_indexing_torque_nm"] = sync if hub else 0.0
            row["step_peak_engagement_torque_nm"] = sync if ps.phase == LOCKED else 0.0
            row["step_peak_ring_contact_force_n"] = ps.sleeve_force_n if ring else 0.0
            row["step_peak_hub_contact_force_n"] = ps.sleeve_force_n if hub else 0.0
            row["step_peak_piston_force_n"] = ao.piston_force_n
        fields = event_row(times, kinds, phase_before)
        for name, value in zip(EVENT_TIME_FIELDS + ("ring_breakaways",), fields):
            row[name] = value
        phase_before = ps.phase
    if not with_info:
        return series
    info = {"run_id": run["run_id"], "engine": ENGINE_NAMES.get(int(engine[0].model), "?"),
            "exchange_step_s": h, "steps": n, "truncated": run["truncated"],
            "runs": run["runs"], "tcu": tcu, "read": run}
    return series, info


def _grid_events(t_s: float, before, ps) -> tuple[list, list]:
    """Events of a message without in-step events: the phase and stuck changes between the
    previous state and this one, at this state's time."""
    if before is None:
        return [], []
    times, kinds = [], []
    if ps.phase != before.phase:
        times.append(t_s)
        kinds.append(int(ps.phase))
    if bool(ps.cone_stuck) != bool(before.cone_stuck):
        times.append(t_s)
        kinds.append(8 if ps.cone_stuck else 9)
    return times, kinds


def _dtype():
    from dct_sim.cosim import SERIES_DTYPE
    return SERIES_DTYPE
