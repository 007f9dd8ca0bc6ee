"""A foreign TCU, written here with plain rclpy and dct_interfaces only (no dct_sim), following
docs/TCU_CONTRACT.md, replaces our tcu node and completes a shift: once as a lockstep
participant (JOIN/ACK, deterministic: the result equals our TCU's run), once outside the
lockstep (``lockstep`` false, commands at its own rate, the actuator uses the latest)."""
from __future__ import annotations

import re
import sys
import textwrap

import pytest

from conftest import no_traceback
from test_nodes_support import participants_param, run_clock, start_node

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

FOREIGN_TCU = textwrap.dedent('''
    """Minimal foreign TCU: energise the engage solenoid from t = 0, release 20 ms after lockup."""
    import sys
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy
    from dct_interfaces.msg import ActuatorCommand, LockstepAck, PlantState

    DATA = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    LOCKSTEP = sys.argv[1] == "lockstep"

    class ForeignTcu(Node):
        def __init__(self):
            super().__init__("foreign_tcu")
            self.cmd_pub = self.create_publisher(ActuatorCommand, "/dct/tcu/command", DATA)
            self.ack_pub = self.create_publisher(LockstepAck, "/dct/lockstep/ack", DATA)
            self.create_subscription(PlantState, "/dct/plant/state", self.on_state, DATA)
            self.create_timer(0.2, self.join)
            if not LOCKSTEP:
                self.create_timer(0.001, self.free_running)
            self.lockup_t = None
            self.last_t = 0.0
            self.commands = 0

        def join(self):
            ack = LockstepAck(participant="tcu", kind=LockstepAck.KIND_JOIN, lockstep=LOCKSTEP)
            self.ack_pub.publish(ack)

        def command(self, t):
            if self.lockup_t is None:
                return True
            return t < self.lockup_t + 0.02

        def publish(self, run_id, step, stamp, engage):
            cmd = ActuatorCommand(run_id=run_id, step=step)
            cmd.header.stamp = stamp
            cmd.shift_direction = ActuatorCommand.SHIFT_ENGAGE if engage else ActuatorCommand.SHIFT_NONE
            cmd.target_gear = 4
            cmd.engage_solenoid_on = engage
            cmd.release_solenoid_on = False
            cmd.supply_pressure_pa = float("nan")
            self.cmd_pub.publish(cmd)
            self.commands += 1

        def on_state(self, msg):
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            if msg.step == 0:
                self.lockup_t = None
            if msg.locked and self.lockup_t is None:
                self.lockup_t = t
            self.last_t = t
            if LOCKSTEP:
                self.publish(msg.run_id, msg.step, msg.header.stamp, self.command(t))
                self.ack_pub.publish(LockstepAck(header=msg.header, run_id=msg.run_id, step=msg.step,
                                                 participant="tcu", kind=LockstepAck.KIND_ACK,
                                                 lockstep=True))

        def free_running(self):
            self.publish(0, 0, self.get_clock().now().to_msg(), self.command(self.last_t))

    rclpy.init()
    node = ForeignTcu()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        print(f"commands sent: {node.commands}", flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
''')

OURS = ("engine", "actuator", "plant")


@pytest.fixture
def foreign_tcu_file(tmp_path):
    path = tmp_path / "foreign_tcu.py"
    path.write_text(FOREIGN_TCU)
    return path


def test_foreign_tcu_in_lockstep_completes_a_shift(procs, foreign_tcu_file, tmp_path):
    assert "dct_sim" not in FOREIGN_TCU
    for name in OURS:
        start_node(procs, name)
    bag = tmp_path / "foreign"
    from test_nodes_support import start_recorder
    rec = start_recorder(procs, bag)
    tcu = procs.start([sys.executable, str(foreign_tcu_file), "lockstep"], name="foreign_tcu")
    code, out, err = run_clock(procs, participants_param(OURS + ("tcu", "recorder")),
                               "scenario.exchange_step_s:=0.001")
    assert code == 0, out + err + tcu.describe()
    assert re.search(r"s after the DOF merge \(15 to 14 DOF at 0\.1\d+ s\)", out), out
    assert rec.wait(20) == 0, rec.describe()
    # deterministic: identical to the monolithic run with our reference TCU (same law)
    import numpy as np
    from dct_sim.bags.series import series_from_bag
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate
    series = series_from_bag(bag)
    mono = simulate(load_config(), exchange_step_s=0.001).series
    # up to the release (lockup + 20 ms, where the two laws' time arithmetic may differ by one
    # step: ours compares floats k*h, this one integer nanoseconds)
    n = int(np.flatnonzero(mono["locked"])[0]) + 19
    assert len(series) >= n
    for field in ("sleeve_position_m", "phase", "engage_command", "chamber1_pressure_pa",
                  "speed_gear2_rad_s"):
        assert np.array_equal(series[field][:n], mono[field][:n]), field
    tcu.stop()
    assert no_traceback([tcu.stderr(), out, err])


def test_foreign_tcu_outside_the_lockstep(procs, foreign_tcu_file):
    for name in OURS:
        start_node(procs, name)
    tcu = procs.start([sys.executable, str(foreign_tcu_file), "free"], name="foreign_tcu")
    code, out, err = run_clock(procs, participants_param(OURS + ("tcu",)),
                               "scenario.exchange_step_s:=0.001")
    assert code == 0, out + err + tcu.describe()
    assert re.search(r"s after the DOF merge \(15 to 14 DOF at 0\.\d+ s\)", out), out
    tcu.stop()
    assert "commands sent" in tcu.stdout()
