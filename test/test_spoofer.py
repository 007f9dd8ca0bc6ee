"""A spoofer changes nothing (issue 18 item 3): a foreign process on the run's (user-given)
domain that sniffs every /dct/* topic and re-publishes a mutated copy of each message it hears
(inputs, ticks -- START, RESEND, STOP --, JOIN/ACK/heartbeats, statuses, commands): the run
completes, exit 0, and its events equal a clean run's (lockstep: the monolith's, bit for bit).
The spoofer is plain rclpy and dct_interfaces (no dct_sim), a real process."""
from __future__ import annotations

import json
import re
import textwrap

import pytest

from bag_check import read_bag
from conftest import VENV_BIN, no_traceback
from dct_sim.config import load_config
from dct_sim.cosim import simulate
from test_nodes_support import paper_scenario_lasting, start_foreign_script

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

DCT_SIM = str(VENV_BIN / "dct-sim")

SPOOFER = textwrap.dedent('''
    """Sniffs every /dct/* topic; re-publishes each message mutated, at once."""
    import collections
    import math
    import random
    import rclpy
    from rclpy.serialization import deserialize_message, serialize_message
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy
    from dct_interfaces.msg import (ActuatorCommand, ActuatorOutput, EngineOutput, LockstepAck,
                                    LockstepTick, PlantState, RunStatus)

    VOLATILE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    TOPICS = {"/dct/plant/state": PlantState, "/dct/engine/output": EngineOutput,
              "/dct/actuator/output": ActuatorOutput, "/dct/tcu/command": ActuatorCommand,
              "/dct/lockstep/tick": LockstepTick, "/dct/lockstep/ack": LockstepAck,
              "/dct/run/status": RunStatus}
    rng = random.Random(7)

    def mutate(msg):
        """Every number off a little (steps and run ids kept, so they claim the real run),
        booleans flipped, strings kept (the roles and tokens they name)."""
        for name in msg.get_fields_and_field_types():
            value = getattr(msg, name)
            if name in ("run_id", "step", "header", "participant", "roster", "roster_ids",
                        "free_roster", "free_roster_ids", "note", "kind", "command"):
                continue
            if isinstance(value, bool):
                setattr(msg, name, not value)
            elif isinstance(value, float) and math.isfinite(value):
                setattr(msg, name, value * (1.0 + rng.uniform(0.05, 0.5)) + 1.0)
        return msg

    class Spoofer(Node):
        def __init__(self):
            super().__init__("spoofer")
            self.pubs, self.sent = {}, 0
            self.own, self.own_set = collections.deque(maxlen=20000), set()
            for topic, cls in TOPICS.items():
                qos = LATCHED if topic == "/dct/run/status" else VOLATILE
                self.pubs[topic] = self.create_publisher(cls, topic, qos)
                self.create_subscription(cls, topic, lambda m, t=topic, c=cls: self.raw(t, c, m),
                                         qos, raw=True)
            print("up", flush=True)

        def raw(self, topic, cls, data):
            # its own copy, heard back (DDS may pad a payload to a multiple of 4 bytes)
            if bytes(data).rstrip(b"\\0") in self.own_set:
                return
            try:
                msg = deserialize_message(data, cls)
            except Exception:       # rclpy under load, rarely (the same bytes parse later)
                return
            self.echo(topic, msg)

        def echo(self, topic, msg):
            copy = mutate(msg)
            data = serialize_message(copy).rstrip(b"\\0")
            if len(self.own) == self.own.maxlen:
                self.own_set.discard(self.own[0])
            self.own.append(data)
            self.own_set.add(data)
            try:
                self.pubs[topic].publish(copy)
            except Exception:       # rclpy shut down (SIGINT) while a callback ran: done
                return
            self.sent += 1

    def main():
        rclpy.init()
        node = Spoofer()
        try:
            rclpy.spin(node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except Exception:           # SIGINT shut the context down mid-spin
            pass
        finally:
            print(f"sent {node.sent}", flush=True)
            node.destroy_node()
            rclpy.try_shutdown()

    main()
''')


@pytest.mark.parametrize("mode", ["lockstep", "free-running"])
def test_a_spoofer_of_every_topic_changes_nothing(procs, tmp_path, mode):
    spoofer = start_foreign_script(procs, tmp_path, SPOOFER, "spoofer")
    bag, summary = tmp_path / "bag", tmp_path / "summary.json"
    config = paper_scenario_lasting(tmp_path, 2.0)
    free = ["--tcu", "free", "--realtime"] if mode == "free-running" else []
    run = procs.start([DCT_SIM, "run", "--quiet", "--config", str(config), "--out", str(bag),
                       "--summary-json", str(summary), *free],
                      name="dct-sim-run")                # on the session's domain: shared
    code = run.wait(180)
    spoofer.stop()
    assert code == 0, run.describe() + spoofer.describe()
    sent = int(re.search(r"sent (\d+)", spoofer.stdout()).group(1))
    assert sent > 100, spoofer.stdout()
    got = json.loads(summary.read_text())
    ref = json.loads(json.dumps(simulate(load_config(config)).summary()))
    if mode == "lockstep":             # deterministic: the monolith's events, bit for bit
        assert got["events"] == ref["events"]
        assert got["stick_slip_episodes"] == ref["stick_slip_episodes"]
    else:
        # our TCU on the wall clock: the same course, shifted by the lateness of its commands
        # (tens of ms on two cores with the spoofer's traffic), and never one of the
        # spoofer's commands applied: those have the release solenoid on (flipped), ours never
        assert got["tcu"] == "tcu (free-running)"
        assert got["events"]["lockup_s"] is not None, got["events"]
        assert abs(got["events"]["lockup_s"] - ref["events"]["lockup_s"]) < 0.05, got["events"]
        outputs = read_bag(bag).messages["/dct/actuator/output"]
        assert outputs and not any(m.release_solenoid_on for m in outputs)
    assert no_traceback([run.stderr(), spoofer.stderr()]), run.stderr() + spoofer.stderr()
    warned = [x for x in run.stderr().splitlines() if "spoofer" in x]
    assert warned, run.stderr()                   # named: the domain's other node, its statuses
    print(f"{mode}: spoofer re-published {sent} mutated messages; run exit 0, events as "
          f"clean; {len(warned)} lines name it")
