"""Synthetic simulation messages with known content, for tests, benchmarks and demos.

Serialization is done with the rosbags library from the .msg definitions (no ROS needed), so
the bytes are exactly what a ROS publisher of these types sends (CDR, little endian).

:func:`synthetic_run` produces one lockstep run: for every step k a PlantState whose phase
walks through the engagement (neutral, detent, free fly, blocking, unblocking, free fly to the
hub, indexing, locked) and whose gear2 - sync2 angle is a known trend plus known tones, and
the EngineOutput, ActuatorOutput and ActuatorCommand of the same step, plus /clock.
"""
from __future__ import annotations

import functools
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Iterator

from dct_sim import topics as T

# phase schedule (s): the paper's Fig. 6 timeline, roughly
SCHEDULE = ((0.0, 0), (0.050, 1), (0.052, 2), (0.055, 3), (0.140, 4), (0.143, 5),
            (0.147, 6), (0.170, 7))
DOF_OPEN = ["engine", "flywheel", "clutch_drum", "gear1", "clutch2", "gear2", "sync2",
            "final_drive", "shaft1", "shaft2", "shaft3", "shaft4", "differential", "hub", "vehicle"]
DOF_CLOSED = DOF_OPEN[:5] + ["gear2_sync2"] + DOF_OPEN[7:]


@dataclass
class SyntheticSpec:
    duration_s: float = 0.2
    dt_s: float = 1e-4
    run_id: int = 1
    engine_model: str = "mean"                       # mean | harmonic
    engine_speed_rad_s: float = 182.0
    # (freq_hz, amplitude_rad) added to gear2 - sync2 in each window
    sync_tones: list = field(default_factory=lambda: [(429.0, 4e-4), (1027.0, 2e-4)])
    indexing_tones: list = field(default_factory=lambda: [(1788.0, 3e-4)])
    initial_slip_rad_s: float = 12.0
    schedule: tuple = SCHEDULE


@functools.lru_cache(maxsize=None)
def typestore():
    """A rosbags typestore with the simulation's types, from our .msg definitions."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from dct_sim.bags.msgdefs import full_definition
    store = get_typestore(Stores.EMPTY)
    for name in sorted(set(T.TOPIC_TYPES.values())):
        store.register(get_types_from_msg(full_definition(name), name))
    return store


def make(type_name: str, **values):
    """A message of ``type_name`` with ``values`` set and every other field at its default.

    Fields in ``values`` that the type does not have are ignored, so the generator keeps
    working while the message definitions evolve.
    """
    import numpy as np
    from rosbags.interfaces import Nodetype
    store = typestore()
    cls = store.types[type_name]
    _, fields = store.fielddefs[type_name]
    kwargs = {}
    for name, (kind, detail) in fields:
        if name in values:
            val = values[name]
            if kind in (Nodetype.SEQUENCE, Nodetype.ARRAY):
                sub_kind, sub = detail[0]
                if sub_kind == Nodetype.BASE and sub[0] not in ("string", "wstring"):
                    val = np.asarray(val, dtype=_NP[sub[0]])
            kwargs[name] = val
        else:
            kwargs[name] = _default(store, kind, detail)
    return cls(**kwargs)


_NP = {"bool": "bool", "int8": "int8", "uint8": "uint8", "byte": "uint8", "char": "uint8",
       "int16": "int16", "uint16": "uint16", "int32": "int32", "uint32": "uint32",
       "int64": "int64", "uint64": "uint64", "float32": "float32", "float64": "float64"}


def _default(store, kind, detail):
    import numpy as np
    from rosbags.interfaces import Nodetype
    if kind == Nodetype.BASE:
        typ = detail[0]
        if typ in ("string", "wstring"):
            return ""
        if typ == "bool":
            return False
        return 0.0 if typ.startswith("float") else 0
    if kind == Nodetype.NAME:
        return make(detail)
    sub_kind, sub = detail[0]
    if kind == Nodetype.SEQUENCE:
        if sub_kind == Nodetype.BASE and sub[0] not in ("string", "wstring"):
            return np.zeros(0, dtype=_NP[sub[0]])
        return []
    n = detail[1]
    if sub_kind == Nodetype.BASE and sub[0] not in ("string", "wstring"):
        return np.zeros(n, dtype=_NP[sub[0]])
    return [_default(store, sub_kind, sub) for _ in range(n)]


def phase_at(spec: SyntheticSpec, t: float) -> int:
    phase = 0
    for start, p in spec.schedule:
        if t + 1e-12 >= start:
            phase = p
    return phase


def _span(spec: SyntheticSpec, phase: int) -> tuple[float, float]:
    starts = [s for s, p in spec.schedule]
    for i, (s, p) in enumerate(spec.schedule):
        if p == phase:
            return s, starts[i + 1] if i + 1 < len(starts) else spec.duration_s
    raise ValueError(phase)


def relative_angle(spec: SyntheticSpec, t: float) -> float:
    """gear2 - sync2 [rad] at t: slip integral (linear decay over blocking) + tones."""
    b0, b1 = _span(spec, 3)
    i0, i1 = _span(spec, 6)
    s0 = spec.initial_slip_rad_s
    if t < b0:
        rel = s0 * t
    elif t < b1:
        tau = t - b0
        rel = s0 * b0 + s0 * tau - 0.5 * s0 / (b1 - b0) * tau * tau
    else:
        rel = s0 * b0 + 0.5 * s0 * (b1 - b0)
    if b0 <= t < b1:
        rel += sum(a * math.sin(2 * math.pi * f * t) for f, a in spec.sync_tones)
    if i0 <= t < i1:
        rel += sum(a * math.sin(2 * math.pi * f * t) for f, a in spec.indexing_tones)
    return rel


def synthetic_run(spec: SyntheticSpec | None = None) -> Iterator[tuple[int, dict[str, bytes]]]:
    """Yields (stamp_ns, {topic: serialized message}) for every step of the run."""
    spec = spec or SyntheticSpec()
    store = typestore()
    ty = store.types
    Time = ty["builtin_interfaces/msg/Time"]
    Header = ty["std_msgs/msg/Header"]
    Clock = ty["rosgraph_msgs/msg/Clock"]
    import numpy as np

    def Plant(**kw):
        return make(T.TOPIC_TYPES[T.PLANT_STATE], **kw)

    def Engine(**kw):
        return make(T.TOPIC_TYPES[T.ENGINE_OUTPUT], **kw)

    def Act(**kw):
        return make(T.TOPIC_TYPES[T.ACTUATOR_OUTPUT], **kw)

    def Cmd(**kw):
        return make(T.TOPIC_TYPES[T.TCU_COMMAND], **kw)

    steps = int(round(spec.duration_s / spec.dt_s))
    harmonic = spec.engine_model == "harmonic"
    we0 = spec.engine_speed_rad_s
    for k in range(steps):
        t = k * spec.dt_s
        ns = int(round(t * 1e9))
        stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        header = Header(stamp=stamp, frame_id="")
        phase = phase_at(spec, t)
        locked = phase == 7
        we = we0 + (30.0 * math.sin(2 * math.pi * 2 * we0 / (2 * math.pi) * t) if harmonic else 0.0)
        crank = (we0 * t) % (4 * math.pi)
        sync2_angle = 40.0 * 4.0 * t
        rel = relative_angle(spec, t)
        if locked:
            names = DOF_CLOSED
            angles = np.full(14, 0.0)
            speeds = np.full(14, 0.0)
            angles[5] = sync2_angle + rel
            speeds[5] = 160.0
        else:
            names = DOF_OPEN
            angles = np.zeros(15)
            speeds = np.zeros(15)
            angles[5] = sync2_angle + rel
            angles[6] = sync2_angle
            speeds[6] = 160.0
            speeds[5] = 160.0 + spec.initial_slip_rad_s
        angles[0] = we0 * t
        speeds[0] = we
        sleeve = min(8e-3, max(0.0, (t - 0.05) * 0.05))
        plant = Plant(
            header=header, run_id=spec.run_id, step=k, dof_count=len(names), dof_names=names,
            angle_rad=angles, speed_rad_s=speeds, sleeve_position_m=sleeve,
            sleeve_velocity_m_s=0.0, sleeve_force_n=100.0 if phase else 0.0,
            phase=phase, cone_torque_nm=20.0 if phase == 3 else 0.0,
            chamfer_torque_nm=10.0 if phase in (4, 6) else 0.0,
            sync_torque_nm=20.0 if phase == 3 else (10.0 if phase in (4, 6) else 0.0),
            slip_speed_rad_s=0.0 if locked else spec.initial_slip_rad_s,
            cone_stuck=False, locked=locked, engine_speed_rad_s=we,
            engine_crank_angle_rad=crank, vehicle_resistance_torque_nm=50.0)
        engine = Engine(header=header, run_id=spec.run_id, step=k, model=1 if harmonic else 0,
                        torque_nm=326.0, crank_angle_rad=crank, speed_rad_s=we, throttle=0.5)
        act = Act(header=header, run_id=spec.run_id, step=k, chamber1_pressure_pa=1e6,
                  chamber2_pressure_pa=1e4, supply_pressure_pa=1.1e6, exhaust_pressure_pa=1e4,
                  piston_force_n=100.0, force_position_gradient_n_m=-1e3,
                  sleeve_position_m=sleeve, engage_solenoid_on=True, release_solenoid_on=False)
        cmd = Cmd(header=header, run_id=spec.run_id, step=k, shift_direction=1, target_gear=4,
                  engage_solenoid_on=True, release_solenoid_on=False, supply_pressure_pa=0.0)
        yield ns, {
            T.CLOCK: bytes(store.serialize_cdr(Clock(clock=stamp), T.TOPIC_TYPES[T.CLOCK])),
            T.PLANT_STATE: bytes(store.serialize_cdr(plant, T.TOPIC_TYPES[T.PLANT_STATE])),
            T.ENGINE_OUTPUT: bytes(store.serialize_cdr(engine, T.TOPIC_TYPES[T.ENGINE_OUTPUT])),
            T.ACTUATOR_OUTPUT: bytes(store.serialize_cdr(act, T.TOPIC_TYPES[T.ACTUATOR_OUTPUT])),
            T.TCU_COMMAND: bytes(store.serialize_cdr(cmd, T.TOPIC_TYPES[T.TCU_COMMAND])),
        }


def write_synthetic_bag(path, spec: SyntheticSpec | None = None, compression: str = "zstd"):
    """Write a synthetic run as a bag with our writer; returns the final metadata."""
    from dct_sim.bags.writer import BagWriter
    spec = spec or SyntheticSpec()
    w = BagWriter(path, compression=compression)
    ids = {t: w.add_topic(t, T.TOPIC_TYPES[t], [T.qos_spec(t)]) for t in
           (T.CLOCK,) + T.LOCKSTEP_DATA_TOPICS}
    for ns, msgs in synthetic_run(spec):
        for topic, data in msgs.items():
            w.write(ids[topic], ns, data)
    return w.close()


# -- a synthetic publisher process (a stand-in for sim_clock + the participants) -------------
def publish_main(argv: list[str] | None = None) -> int:
    """``python -m dct_sim.bags.synthetic publish ...``: publish a synthetic run over ROS.

    With ``--lockstep`` it acts as master and every data publisher of the data-driven lockstep
    (``dct_sim.nodes.protocol``): waits for a JOIN from each ``--participant``, sends START, then
    publishes each step's four data messages (serialized), never more than
    ``protocol.FLOW_WINDOW`` steps ahead of the slowest participant's PROGRESS (or heartbeat),
    waits until every participant holds the last step, then RunStatus DONE. Without ``--lockstep`` it publishes at
    ``--rate`` messages/s. Writes what it published (counts per topic, timings) as JSON to
    ``--report``.
    """
    import argparse
    import json
    import signal

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    ap = argparse.ArgumentParser(prog="python -m dct_sim.bags.synthetic publish")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--dt", type=float, default=1e-4)
    ap.add_argument("--run-id", type=int, default=1)
    ap.add_argument("--engine", choices=("mean", "harmonic"), default="mean")
    ap.add_argument("--lockstep", action="store_true")
    ap.add_argument("--participant", action="append", default=[])
    ap.add_argument("--rate", type=float, default=0.0, help="free run: messages/s (0 = flat out)")
    ap.add_argument("--report", help="write a JSON report here")
    ap.add_argument("--join-timeout", type=float, default=20.0)
    ap.add_argument("--step-timeout", type=float, default=10.0)
    ap.add_argument("--no-status", action="store_true", help="do not publish RunStatus")
    ap.add_argument("--hold", type=float, default=0.5, help="stay up this long at the end (s)")
    ap.add_argument("--pregenerate", action="store_true",
                    help="serialize every step before publishing (benchmarks: measure only "
                         "the transport); default: serialize each step as it is published")
    args = ap.parse_args(argv)

    from dct_interfaces.msg import LockstepTick, RunStatus
    from rosgraph_msgs.msg import Clock

    spec = SyntheticSpec(duration_s=args.steps * args.dt, dt_s=args.dt, run_id=args.run_id,
                         engine_model=args.engine)
    # --pregenerate: serialize everything up front, so that only the transport is measured
    steps = list(synthetic_run(spec))[:args.steps] if args.pregenerate else synthetic_run(spec)
    stop = {"sig": None}
    signal.signal(signal.SIGTERM, lambda s, f: stop.update(sig=s))
    signal.signal(signal.SIGINT, lambda s, f: stop.update(sig=s))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("synthetic_publisher")
    data_topics = list(T.LOCKSTEP_DATA_TOPICS)
    pubs = {t: node.create_publisher(T.message_class(t), t, T.qos_for(t)) for t in data_topics}
    clock_pub = node.create_publisher(Clock, T.CLOCK, T.qos_for(T.CLOCK))
    tick_pub = node.create_publisher(LockstepTick, T.LOCKSTEP_TICK, T.qos_for(T.LOCKSTEP_TICK))
    status_pub = node.create_publisher(RunStatus, T.RUN_STATUS, T.qos_for(T.RUN_STATUS))
    joined: set[str] = set()
    acked: dict[str, int] = {}

    from dct_interfaces.msg import LockstepAck

    from dct_sim.nodes import protocol as P

    tokens: dict[str, str] = {}

    def on_ack(msg):
        if msg.kind == P.JOIN:
            joined.add(msg.participant)
            tokens[msg.participant] = msg.note
        elif msg.run_id == args.run_id and msg.kind in (P.ACK, P.PROGRESS, P.HEARTBEAT):
            done = int(msg.step) - (1 if msg.kind == P.HEARTBEAT else 0)
            acked[msg.participant] = max(acked.get(msg.participant, -1), done)

    node.create_subscription(LockstepAck, T.LOCKSTEP_ACK, on_ack, T.qos_for(T.LOCKSTEP_ACK))
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    report = {"published": {t: 0 for t in [T.CLOCK] + data_topics}, "steps": 0,
              "run_id": args.run_id, "ok": False}

    def status(state, step, reason=""):
        if args.no_status:
            return
        m = RunStatus()
        m.run_id = args.run_id
        m.step = step
        m.sim_time_s = step * args.dt
        m.state = state
        m.reason = reason
        m.participants = sorted(joined)
        status_pub.publish(m)

    rc = 0
    try:
        want = set(args.participant)
        deadline = time.monotonic() + args.join_timeout
        if args.lockstep:
            while not want <= joined and time.monotonic() < deadline and stop["sig"] is None:
                ex.spin_once(timeout_sec=0.05)
            if not want <= joined:
                raise SystemExit(f"participants never joined: {sorted(want - joined)}")
        else:
            # free run: wait until every data topic has a subscriber
            while time.monotonic() < deadline and stop["sig"] is None and not all(
                    p.get_subscription_count() for p in pubs.values()):
                ex.spin_once(timeout_sec=0.05)
            time.sleep(0.5)
        status(1, 0)
        period = (len(data_topics) + 1) / args.rate if args.rate > 0 else 0.0
        t0 = time.perf_counter()
        next_t = t0
        for k, (ns, msgs) in enumerate(steps):
            if stop["sig"] is not None:
                break
            final = k == args.steps - 1
            clk = Clock()
            clk.clock.sec, clk.clock.nanosec = divmod(ns, 1_000_000_000)
            clock_pub.publish(clk)
            report["published"][T.CLOCK] += 1
            if args.lockstep and k == 0:
                tick = LockstepTick()
                tick.run_id, tick.step, tick.exchange_step_s = args.run_id, 0, args.dt
                tick.end_time_s, tick.end_after_lockup_s = args.steps * args.dt, 1.0
                # the roster: the participants (by their JOIN token) and this process as the
                # producer of every data topic (its own publishers' GUID prefix)
                own = next((bytes(e.endpoint_gid[:12]) for e in
                            node.get_publishers_info_by_topic(T.PLANT_STATE)
                            if e.node_name == node.get_name()), b"")
                producers = [r for r in ("plant", "engine", "actuator", "tcu") if r not in want]
                tick.command, tick.roster = P.START, sorted(want) + producers
                tick.roster_ids = [P.roster_id(b"\0" * 12, tokens.get(r, "")) for r in sorted(want)] \
                    + [P.roster_id(own, "synthetic") for _ in producers]
                tick_pub.publish(tick)
            if args.lockstep:                      # flow control: the recorder's PROGRESS
                step_deadline = time.monotonic() + args.step_timeout
                while any(acked.get(p, -1) < k - P.FLOW_WINDOW for p in want):
                    ex.spin_once(timeout_sec=0.01)
                    if time.monotonic() > step_deadline or stop["sig"] is not None:
                        raise SystemExit(f"step {k}: no progress from "
                                         f"{sorted(p for p in want if acked.get(p, -1) < k - P.FLOW_WINDOW)}")
            for t in data_topics:
                pubs[t].publish(msgs[t])
                report["published"][t] += 1
            report["steps"] = k + 1
            if args.lockstep and final:
                step_deadline = time.monotonic() + args.step_timeout
                while any(acked.get(p, -1) < k for p in want):
                    ex.spin_once(timeout_sec=0.01)
                    if time.monotonic() > step_deadline or stop["sig"] is not None:
                        raise SystemExit(f"step {k}: not held by "
                                         f"{sorted(p for p in want if acked.get(p, -1) < k)}")
            elif period:
                # pace without spinning: the recorder shares the machine's cores
                next_t += period
                ahead = next_t - time.perf_counter()
                if ahead > 0.0005:
                    time.sleep(ahead)
        elapsed = time.perf_counter() - t0
        report["elapsed_s"] = elapsed
        total = sum(report["published"].values())
        report["msgs_per_s"] = total / elapsed if elapsed > 0 else 0.0
        report["steps_per_s"] = report["steps"] / elapsed if elapsed > 0 else 0.0
        report["ok"] = report["steps"] == args.steps
        status(2, max(0, report["steps"] - 1), "synthetic run complete")
        end = time.monotonic() + args.hold
        while time.monotonic() < end and stop["sig"] is None:
            ex.spin_once(timeout_sec=0.05)
    except SystemExit as err:
        report["error"] = str(err)
        print(f"synthetic publisher: {err}", file=sys.stderr)
        rc = 1
    finally:
        if args.report:
            with open(args.report, "w") as fh:
                json.dump(report, fh, indent=1)
        node.destroy_node()
        rclpy.shutdown()
    return rc


if __name__ == "__main__":
    import sys as _sys
    if len(_sys.argv) > 1 and _sys.argv[1] == "publish":
        _sys.exit(publish_main(_sys.argv[2:]))
    print("usage: python -m dct_sim.bags.synthetic publish [--help]", file=_sys.stderr)
    _sys.exit(2)
