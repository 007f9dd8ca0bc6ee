"""The floor under the lockstep: the same five processes, topics, message types, QoS and
deliveries as a step of the data-driven lockstep, with nothing else -- no physics, no
validation, no roster, no heartbeats, no bag -- to measure what rclpy + Fast DDS alone cost here,
and, run alternately with ``benchmarks/lockstep.py --only off``, how much our protocol adds.

    .venv/bin/python benchmarks/transport_floor.py [--steps 4000] [--runs 3] [--best-effort]
                                                   [--vs-lockstep]

Per step, as in docs/NODES.md: the plant publishes PlantState (4 readers: engine, tcu, actuator,
recorder); engine and tcu answer (EngineOutput, ActuatorCommand); the actuator answers when it
holds PlantState and the command; the plant publishes the next PlantState when it holds both
outputs and the recorder's PROGRESS (LockstepAck, every 16 steps) is at most 48 steps behind.
Each process is a bare loop over one rcl wait set with raw takes and raw publishes of one
pre-serialized message (same sizes as the nodes'). Same environment as the nodes
(``rosenv.apply_dds_defaults``: loopback, shared memory), a private ROS_DOMAIN_ID.
``--vs-lockstep``: each run is followed by one ``benchmarks/lockstep.py --only off`` run of the
same step count, and the ratio is printed per pair.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dct_sim import rosenv  # noqa: E402
from dct_sim import topics as T  # noqa: E402
from lockstep import cpu_seconds, stop  # noqa: E402  (benchmarks/lockstep.py, beside this file)

FLOW_WINDOW, PROGRESS_EVERY = 48, 16
ROLES = ("engine", "tcu", "actuator", "recorder", "plant")     # the plant last: it starts the run
PUBLISHES = {"plant": T.PLANT_STATE, "engine": T.ENGINE_OUTPUT, "tcu": T.TCU_COMMAND,
             "actuator": T.ACTUATOR_OUTPUT, "recorder": T.LOCKSTEP_ACK}
TAKES = {"plant": (T.ENGINE_OUTPUT, T.ACTUATOR_OUTPUT, T.LOCKSTEP_ACK),
         "engine": (T.PLANT_STATE,), "tcu": (T.PLANT_STATE,),
         "actuator": (T.PLANT_STATE, T.TCU_COMMAND),
         "recorder": (T.PLANT_STATE, T.ENGINE_OUTPUT, T.ACTUATOR_OUTPUT, T.TCU_COMMAND)}
READERS = {topic: sum(topic in t for t in TAKES.values()) for topic in PUBLISHES.values()}
RATE = re.compile(r"FLOOR (\d+) steps in ([0-9.]+) s")
LOCKSTEP_RATE = re.compile(r"physics off run 1: (\d+) steps in ([0-9.]+) s = (\d+) steps/s")


def sample_bytes(msg_class) -> bytes:
    """One serialized message with the nodes' sizes: 15 elements in every sequence."""
    from rclpy.serialization import serialize_message
    msg = msg_class()
    for name, typ in msg_class.get_fields_and_field_types().items():
        if typ.startswith("sequence<string"):
            setattr(msg, name, [f"dof{i:02d}" for i in range(15)])
        elif typ.startswith("sequence<double") or typ.startswith("sequence<float"):
            setattr(msg, name, [0.0] * 15)
    return serialize_message(msg)


def child(role: str, steps: int, qos_name: str) -> int:
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    rclpy.init()
    node = rclpy.create_node(f"floor_{role}")
    spec = T.DATA_QOS if qos_name == "reliable" else T.QosSpec(reliability="best_effort")
    qos = spec.to_profile()
    out_topic = PUBLISHES[role]
    pub = node.create_publisher(T.message_class(out_topic), out_topic, qos)
    data = sample_bytes(T.message_class(out_topic))
    publish = pub.handle.publish_raw
    subs = [node.create_subscription(T.message_class(t), t, lambda m: None, qos, raw=True)
            for t in TAKES[role]]
    handles = [(s.handle, s.msg_type) for s in subs]
    counts = [0] * len(subs)
    ws = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, node.context.handle)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and (
            pub.get_subscription_count() < READERS[out_topic]
            or any(s.get_publisher_count() < 1 for s in subs)):
        time.sleep(0.01)
    print("MATCHED", flush=True)
    done, progress, t0 = 0, -1, None
    if role == "plant":
        time.sleep(1.0)                       # everyone matched (each waits for its own)
        t0 = time.perf_counter()
        publish(data)                         # PlantState(0)
    last = steps if role != "plant" else steps - 1
    try:
        while done < last + (role != "plant"):
            ws.clear_entities()
            for h, _ in handles:
                ws.add_subscription(h)
            ws.wait(2_000_000_000)
            for i, (h, mt) in enumerate(handles):
                while h.take_message(mt, True) is not None:
                    counts[i] += 1
            if role == "plant":
                progress = counts[2] * PROGRESS_EVERY - 1
                while done < last and counts[0] > done and counts[1] > done \
                        and progress >= done - FLOW_WINDOW:
                    done += 1
                    publish(data)             # PlantState(done)
                if done >= last and counts[0] >= steps and counts[1] >= steps:
                    break
            elif role == "recorder":
                held = min(counts)
                while done + PROGRESS_EVERY <= held:
                    done += PROGRESS_EVERY
                    publish(data)
                if held >= steps:
                    break
            else:
                held = min(counts)
                while done < held:
                    done += 1
                    publish(data)
    finally:
        if role == "plant" and t0 is not None:
            print(f"FLOOR {steps} steps in {time.perf_counter() - t0:.4f} s", flush=True)
        time.sleep(0.3)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def one_run(steps: int, qos_name: str) -> tuple[float, dict[str, float]]:
    """(steps/s, CPU seconds per step of each role) of one run."""
    env = rosenv.ros_child_env(domain_id=rosenv.pick_free_domain_id())
    procs = []
    try:
        for role in ROLES:
            procs.append(subprocess.Popen(
                [sys.executable, __file__, "--child", role, "--steps", str(steps), "--qos", qos_name],
                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                start_new_session=True))
        plant = procs[-1]
        cpu0 = None
        for line in plant.stdout:
            if line.startswith("MATCHED"):
                time.sleep(0.9)
                cpu0 = [cpu_seconds([p.pid]) for p in procs]
            m = RATE.search(line)
            if m:
                cpu1 = [cpu_seconds([p.pid]) for p in procs]
                n, wall = int(m.group(1)), float(m.group(2))
                each = {role: (b - a) / n for role, a, b in zip(ROLES, cpu0 or [0] * 5, cpu1)}
                return n / wall, each
        raise SystemExit("transport floor: the plant ended without a rate:\n" + plant.stdout.read())
    finally:
        stop(procs)


def lockstep_off(steps: int) -> float:
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "lockstep.py"), "--runs", "1",
                           "--only", "off", "--steps", str(steps)], capture_output=True, text=True)
    m = LOCKSTEP_RATE.search(proc.stdout)
    if not m:
        raise SystemExit(f"benchmarks/lockstep.py gave no rate ({proc.returncode}):\n{proc.stdout}{proc.stderr}")
    return float(m.group(3))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--best-effort", action="store_true", help="best-effort QoS instead of ours")
    ap.add_argument("--vs-lockstep", action="store_true",
                    help="alternate each run with one benchmarks/lockstep.py --only off run")
    ap.add_argument("--child", choices=ROLES, help=argparse.SUPPRESS)
    ap.add_argument("--qos", default="reliable", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        signal.signal(signal.SIGINT, lambda *a: sys.exit(0))
        return child(args.child, args.steps, args.qos)
    qos_name = "best_effort" if args.best_effort else "reliable"
    print(f"transport floor: 5 processes, {args.steps} steps per run, QoS {qos_name}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    rates, ratios = [], []
    for i in range(args.runs):
        rate, each = one_run(args.steps, qos_name)
        rates.append(rate)
        line = (f"run {i + 1}: floor {rate:.0f} steps/s, {sum(each.values()) * 1e6:.0f} us CPU per "
                "step (" + ", ".join(f"{r} {c * 1e6:.0f}" for r, c in each.items()) + ")")
        if args.vs_lockstep:
            ours = lockstep_off(args.steps)
            ratios.append(ours / rate)
            line += f"; lockstep (physics off) {ours:.0f} steps/s = {ours / rate:.2f} of the floor"
        print(line, flush=True)
    print(f"median floor {statistics.median(rates):.0f} steps/s"
          + (f"; lockstep / floor median {statistics.median(ratios):.2f}" if ratios else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
