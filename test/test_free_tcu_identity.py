"""A free-running TCU's commands (``run_id`` 0) are taken only from the TCU that JOINed
(issue 18 item 2): sim_clock's START names it (``LockstepTick.free_roster``); a second publisher
of run_id-0 commands is counted and named, its commands never reach the actuator, and the
recorder keeps them apart (on ``/dct/foreign/dct/tcu/command``).

The spoofer here (plain rclpy) is strong: it publishes "release" commands stamped one second
ahead of the plant, so that, were they taken, our TCU's commands would all go back in time and
be rejected: the shift would never happen."""
from __future__ import annotations

import json
import textwrap

import pytest

from bag_check import STATE_DONE, read_bag
from conftest import VENV_BIN, no_traceback
from dct_sim.config import load_config
from dct_sim.cosim import simulate
from test_nodes_support import paper_scenario_lasting, start_foreign_script, wait_until

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

DCT_SIM = str(VENV_BIN / "dct-sim")

SPOOFER = textwrap.dedent('''
    """Publishes run_id-0 release commands, stamped 1 s ahead of the latest plant state (before
    and after the run too)."""
    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy
    from dct_interfaces.msg import ActuatorCommand, PlantState

    QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

    class Spoofer(Node):
        def __init__(self):
            super().__init__("spoofer")
            self.pub = self.create_publisher(ActuatorCommand, "/dct/tcu/command", QOS)
            self.create_subscription(PlantState, "/dct/plant/state", self.on_state, QOS)
            self.latest, self.sent, self.said = None, 0, False
            self.create_timer(0.002, self.spoof, clock=Clock(clock_type=ClockType.STEADY_TIME))
            print("up", flush=True)

        def on_state(self, ps):
            self.latest = ps

        def spoof(self):
            if not self.said and self.pub.get_subscription_count() > 0:
                self.said = True
                print("ready", flush=True)
            cmd = ActuatorCommand(run_id=0, step=self.sent, target_gear=3,
                                  engage_solenoid_on=False, release_solenoid_on=True,
                                  supply_pressure_pa=float("nan"))
            if self.latest is not None:
                cmd.header.stamp = self.latest.header.stamp
            cmd.header.stamp.sec += 1
            cmd.shift_direction = ActuatorCommand.SHIFT_DISENGAGE
            self.pub.publish(cmd)
            self.sent += 1

    def main():
        rclpy.init()
        node = Spoofer()
        try:
            rclpy.spin(node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            print(f"sent {node.sent}", flush=True)
            node.destroy_node()
            rclpy.try_shutdown()

    main()
''')


def test_free_running_commands_only_from_the_tcu_that_joined(procs, tmp_path):
    spoofer = start_foreign_script(procs, tmp_path, SPOOFER, "spoofer")
    bag, summary = tmp_path / "bag", tmp_path / "summary.json"
    config = paper_scenario_lasting(tmp_path, 2.0)         # 2 s at wall pace
    run = procs.start([DCT_SIM, "run", "--tcu", "free", "--realtime", "--quiet", "--config",
                       str(config), "--out", str(bag), "--summary-json", str(summary)],
                      name="dct-sim-run")
    assert run.wait(180) == 0, run.describe() + spoofer.describe()
    assert wait_until(lambda: "ready" in spoofer.stdout() or not spoofer.running(), 5)
    assert spoofer.running(), spoofer.describe()
    spoofer.stop()
    assert no_traceback([run.stderr(), spoofer.stderr()])
    got = json.loads(summary.read_text())
    ref = simulate(load_config(config)).summary()
    assert got["tcu"] == "tcu (free-running)"
    # our TCU's commands drove the shift (the spoofer's would have stopped it)
    assert got["events"]["lockup_s"] is not None, got["events"]
    assert abs(got["events"]["lockup_s"] - ref["events"]["lockup_s"]) < 0.01, got["events"]
    contents = read_bag(bag)
    commands = contents.messages["/dct/tcu/command"]
    theirs = [(c.header.stamp.sec, c.header.stamp.nanosec) for c in commands if c.release_solenoid_on]
    assert commands and not theirs, (len(commands), len(theirs), theirs[:3], theirs[-3:])
    # counted and named in the run's last status
    done = [s for s in contents.statuses() if s.state == STATE_DONE]
    assert done and done[-1].foreign_messages > 0, [s.foreign_messages for s in done]
    assert any("spoofer" in p for p in done[-1].foreign_publishers), \
        list(done[-1].foreign_publishers)
    # the recorder kept apart those it received (whether its reader matched the spoofer's
    # writer during the 0.4 s run is up to discovery): only the spoofer's are there
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(next(bag.glob("*.mcap")), "rb") as fh:
        kept = [m for *_, m in make_reader(fh, decoder_factories=[DecoderFactory()])
                .iter_decoded_messages(topics=["/dct/foreign/dct/tcu/command"])]
    assert all(m.release_solenoid_on and m.target_gear == 3 for m in kept), len(kept)
    print(f"spoofer: {done[-1].foreign_messages} dropped by the nodes, {len(kept)} kept apart")
