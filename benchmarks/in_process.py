"""What our own code costs per exchange step, with no DDS peer: a participant's path from the
input callback to the publish, and the recorder's intake of one step's four messages into MCAP.

    .venv/bin/python benchmarks/in_process.py [--steps 20000] [--compression none|zstd]

Both run in this one process on a real rclpy node (a private ROS_DOMAIN_ID, loopback, shared
memory, nobody else on the domain), fed pre-serialized messages stamped (run, k) as the
lockstep sends them:

* engine: ``EngineNode`` with ``physics:=false``; each PlantState(k) goes to the input
  callback, which decodes and checks it, computes and publishes EngineOutput(k) (to no reader:
  ``publish_raw`` alone is timed too and printed beside);
* recorder: ``Recorder._ingest`` of PlantState, EngineOutput, ActuatorOutput and ActuatorCommand
  of step k (roster check, lockstep accounting, MCAP write) and ``report_progress``.

Subtract these from ``benchmarks/lockstep.py``'s CPU per participant and step to see what the
middleware (take, wait, deliveries, wake-ups) costs; ``benchmarks/transport_floor.py`` measures
that floor directly.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dct_sim import rosenv  # noqa: E402

RUN_ID, H = 7, 1e-4


def messages(msg_class, steps: int) -> list[bytes]:
    """Serialized messages of one type for steps 0..steps-1 (zeros; 15 DOF, 15-element arrays)."""
    from dct_sim.nodes.wire import codec
    c = codec(msg_class)
    fixed = tuple(15 if name == "dof_count" else (False if code == "?" else 0 if code not in "df"
                                                   else 0.0) for name, code, _ in c.fixed)
    tail = tuple(["d"] * 15 if kind == "strings" else [0.0] * 15 if kind == "array" else ""
                 for _, kind, _, _ in c.tail)
    return [c.encode(int(round(k * H * 1e9)), RUN_ID, k, fixed, tail) for k in range(steps)]


def timed(fn, n: int) -> tuple[float, float]:
    """(wall, CPU) seconds per call of fn(i), i = 0..n-1."""
    t, c = time.perf_counter(), time.process_time()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - t) / n, (time.process_time() - c) / n


def engine(steps: int) -> None:
    from dct_interfaces.msg import PlantState
    from dct_sim.nodes import protocol as P
    from dct_sim.nodes.engine import EngineNode
    import rclpy
    rclpy.init(args=["in_process", "--ros-args", "-p", "physics:=false"])
    node = EngineNode()
    try:
        node._await_readers = lambda spec, timeout_s=0.0: None      # no reader will come
        node._start_run(P.RunSpec(RUN_ID, H, 1e3, 1.0, ("engine", "plant"), False, {}))
        data = messages(PlantState, steps)
        info = {"publisher_gid": {"data": [0] * 24}, "source_timestamp": 0}
        callback = next(s for s in node.subscriptions if hasattr(s, "hot")).callback
        wall, cpu = timed(lambda k: callback(data[k], info), steps)
        if node.completed != steps - 1:
            raise SystemExit(f"in_process: the engine completed {node.completed + 1} of {steps} steps")
        publish = node._outputs[0][0]
        pub_wall, _ = timed(lambda k: publish(data[0]), steps)
        print(f"engine: {wall * 1e6:.1f} us wall, {cpu * 1e6:.1f} us CPU per step (input "
              f"callback to publish); publish_raw alone {pub_wall * 1e6:.1f} us")
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def recorder(steps: int, compression: str) -> None:
    import rclpy
    from dct_sim import topics as T
    from dct_sim.nodes.recorder import Recorder
    rclpy.init()
    node = rclpy.create_node("in_process_recorder")
    tmp = tempfile.mkdtemp(prefix="dct-bench-in-process-")
    try:
        rec = Recorder(node, os.path.join(tmp, "bag"), list(T.DEFAULT_RECORDED_TOPICS), True,
                       list(T.LOCKSTEP_DATA_TOPICS), compression=compression)
        rec.run_id, rec.h, rec.run_expected, rec.waiting = RUN_ID, H, rec.expected, False
        rec.master_heard = time.monotonic() + 1e6                   # no master: never lost
        data = [(t, messages(T.message_class(t), steps)) for t in T.LOCKSTEP_DATA_TOPICS]
        info = {"publisher_gid": {"data": [0] * 24}, "source_timestamp": 5,
                "publication_sequence_number": 1}

        def step(k: int) -> None:
            for topic, msgs in data:
                rec._ingest(topic, msgs[k], info)
            rec.report_progress()
        wall, cpu = timed(step, steps)
        if rec.progress != steps - 1:
            raise SystemExit(f"in_process: the recorder holds {rec.progress + 1} of {steps} steps")
        rec.close_bag()
        print(f"recorder ({compression}): {wall * 1e6:.1f} us wall, {cpu * 1e6:.1f} us CPU per "
              "step (four messages taken in, counted, written to MCAP)")
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--compression", choices=("none", "zstd", "lz4"), default="zstd",
                    help="the recorder's chunk compression (dct-sim run: zstd)")
    args = ap.parse_args()
    if args.steps < 10:
        ap.error("--steps: at least 10")
    env = rosenv.ros_child_env(domain_id=rosenv.pick_free_domain_id())
    os.environ.update({k: v for k, v in env.items() if k.startswith(("ROS_", "FASTDDS_"))})
    print(f"in-process cost per exchange step, {args.steps} steps, "
          f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')}")
    engine(args.steps)
    recorder(args.steps, args.compression)
    return 0


if __name__ == "__main__":
    sys.exit(main())
