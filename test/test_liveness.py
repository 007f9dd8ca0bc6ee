"""Liveness that does not cry wolf (issue 9): a healthy run completes with four observers on
every topic (what `ros2 topic echo` does) and two CPU-burning processes beside it; a TCU that
really hangs (alive: its heartbeats go on, it stops answering) is named within seconds, and the
participants that only wait for it are not blamed."""
from __future__ import annotations

import json
import sys
import textwrap
import time

import pytest

from conftest import VENV_BIN, no_traceback
from dct_sim.config import load_config
from dct_sim.cosim import simulate

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

DCT_SIM = str(VENV_BIN / "dct-sim")

OBSERVER = textwrap.dedent('''
    """Subscribes to every simulation topic, as `ros2 topic echo` would (default QoS readers)."""
    import sys, time
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
    from rclpy.executors import ExternalShutdownException
    from rosgraph_msgs.msg import Clock
    from dct_interfaces.msg import (ActuatorCommand, ActuatorOutput, EngineOutput, LockstepAck,
                                    LockstepTick, PlantState, RunStatus)
    TOPICS = {"/clock": Clock, "/dct/plant/state": PlantState, "/dct/engine/output": EngineOutput,
              "/dct/actuator/output": ActuatorOutput, "/dct/tcu/command": ActuatorCommand,
              "/dct/lockstep/ack": LockstepAck, "/dct/lockstep/tick": LockstepTick,
              "/dct/run/status": RunStatus}
    rclpy.init()
    node = rclpy.create_node(f"observer_{sys.argv[1]}")
    count = [0]
    for topic, cls in TOPICS.items():
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if topic == "/dct/run/status"
                         else DurabilityPolicy.VOLATILE)
        node.create_subscription(cls, topic, lambda m: count.__setitem__(0, count[0] + 1), qos)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        print(f"observed {count[0]}", flush=True)
''')

BURNER = "import time\\nt = time.time()\\nwhile time.time() - t < 90: pass\\n"

HUNG_TCU = textwrap.dedent('''
    """A lockstep TCU that answers until step 40, then hangs in its control code: its heartbeat
    timer goes on (wall clock), it never answers again."""
    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy
    from dct_interfaces.msg import ActuatorCommand, LockstepAck, PlantState
    QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    rclpy.init()
    node = rclpy.create_node("stuck_tcu")
    cmd_pub = node.create_publisher(ActuatorCommand, "/dct/tcu/command", QOS)
    ack_pub = node.create_publisher(LockstepAck, "/dct/lockstep/ack", QOS)
    state = {"run": 0, "done": 0}
    def beat():
        kind = LockstepAck.KIND_HEARTBEAT if state["run"] else LockstepAck.KIND_JOIN
        ack_pub.publish(LockstepAck(participant="tcu", kind=kind, lockstep=True,
                                    run_id=state["run"], step=state["done"]))
    def on_state(ps):
        state["run"] = ps.run_id
        if ps.step > 40:
            return                                   # hung: no answer, ever
        cmd = ActuatorCommand(run_id=ps.run_id, step=ps.step, target_gear=4,
                              engage_solenoid_on=True, supply_pressure_pa=float("nan"))
        cmd.header.stamp = ps.header.stamp
        cmd_pub.publish(cmd)
        state["done"] = ps.step + 1
    node.create_subscription(PlantState, "/dct/plant/state", on_state, QOS)
    node.create_timer(0.2, beat, clock=Clock(clock_type=ClockType.STEADY_TIME))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
''')


def test_healthy_run_completes_with_observers_and_cpu_load(procs, tmp_path):
    obs = tmp_path / "observer.py"
    obs.write_text(OBSERVER)
    observers = [procs.start([sys.executable, str(obs), str(i)], name=f"observer{i}")
                 for i in range(4)]
    burners = [procs.start([sys.executable, "-c", BURNER], name=f"burner{i}") for i in range(2)]
    time.sleep(1.0)
    summary = tmp_path / "summary.json"
    run = procs.start([DCT_SIM, "run", "--quiet", "--out", str(tmp_path / "bag"),
                       "--summary-json", str(summary)], name="dct-sim-run")
    code = run.wait(180)
    for b in burners:
        b.stop()
    assert code == 0, run.describe()
    got = json.loads(summary.read_text())
    ref = simulate(load_config()).summary()
    assert got["events"] == json.loads(json.dumps(ref["events"]))
    for o in observers:
        o.stop()
        assert int(o.stdout().split("observed ")[1]) > 0, o.describe()   # attached: they saw it
    assert no_traceback([run.stderr()])


def test_a_hung_tcu_is_named_and_the_waiting_ones_are_not(procs, tmp_path):
    tcu_file = tmp_path / "stuck_tcu.py"
    tcu_file.write_text(HUNG_TCU)
    tcu = procs.start([sys.executable, str(tcu_file)], name="stuck_tcu")
    t0 = time.monotonic()
    run = procs.start([DCT_SIM, "run", "--tcu", "external", "--quiet", "--out",
                       str(tmp_path / "bag")], name="dct-sim-run")
    assert run.wait(120) == 1, run.describe()
    took = time.monotonic() - t0
    line = [x for x in run.stderr().splitlines() if x.startswith("dct-sim run: failed")]
    assert len(line) == 1, run.stderr()
    assert "tcu made no progress" in line[0] and "on step 41" in line[0], line[0]
    assert "alive, but it hangs" in line[0], line[0]
    for name in ("engine", "actuator", "plant", "recorder"):
        assert f"{name} made no progress" not in line[0]
    assert took < 30, took                         # start-up + stall_timeout_s (5 s) + teardown
    assert tcu.running()
    assert no_traceback([run.stderr()])
