"""A TCU written the ordinary ROS 2 way (examples/ros_style_tcu.py: use_sim_time, a 10 ms timer
on sim time, the latest PlantState, commands stamped with sim time; no JOIN, no heartbeat)
under `dct-sim run --tcu external --tcu-style ros` (issue 21, docs/TCU_CONTRACT.md, "the
ordinary ROS 2 way"): the run is clock-gated, two runs give the same bag, the result is our
own TCU's shift started at the TCU's first period, another node's commands are ignored and
named, and a TCU that stops answering is named within the stall timeout."""
from __future__ import annotations

import dataclasses
import json
import shutil
import sys

import numpy as np
import pytest

from conftest import REPO, VENV_BIN, no_traceback, wait_for
from dct_sim.config import load_config
from dct_sim.cosim import simulate

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

DCT_SIM = str(VENV_BIN / "dct-sim")
H_NS, PERIOD_NS = 1_000_000, 10_000_000       # the scenario's exchange step, --tcu-period

# another node publishing commands on the TCU's topic, on the TCU's grid: never to be used
INTRUDER = '''
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from dct_interfaces.msg import ActuatorCommand
rclpy.init()
node = Node("intruder", parameter_overrides=[Parameter("use_sim_time", value=True)])
pub = node.create_publisher(ActuatorCommand, "/dct/tcu/command", 10)
def tick():
    cmd = ActuatorCommand(target_gear=4, engage_solenoid_on=False, supply_pressure_pa=float("nan"))
    cmd.header.stamp = node.get_clock().now().to_msg()
    pub.publish(cmd)
    print("sent to", pub.get_subscription_count(), flush=True)   # readers matched on its side
node.create_timer(0.01, tick)
print("intruder ready", flush=True)
try:
    rclpy.spin(node)
except BaseException:
    pass
'''

# the example, but silent from t = 50 ms on (a TCU that hangs or stops answering)
def _quiet_tcu(tmp_path):
    text = (REPO / "examples" / "ros_style_tcu.py").read_text()
    text = text.replace('super().__init__("tcu"', 'super().__init__("quiet_tcu"')
    text = text.replace("        ps = self.latest\n", "        ps = self.latest\n"
                        "        if t >= 0.05:\n            return\n", 1)
    assert "quiet_tcu" in text and "t >= 0.05" in text
    path = tmp_path / "quiet_tcu.py"
    path.write_text(text)
    return path


def _run(procs, tmp_path, name: str, *extra: str):
    summary = tmp_path / f"{name}.json"
    run = procs.start([DCT_SIM, "run", "--tcu", "external", "--tcu-style", "ros", "--quiet",
                       "--out", str(tmp_path / name), "--summary-json", str(summary), *extra],
                      name=f"dct-sim-run-{name}")
    return run, summary


def _commands(bag) -> int:
    from dct_sim.bags.reader import BagReader
    return sum(1 for _ in BagReader(bag).decoded(("/dct/tcu/command",)))


def _gates(bag):
    """Per gate step: (stamp of the command applied, step of the state the example used)."""
    from dct_sim.bags.reader import BagReader
    out, clocks = {}, []
    for bm, msg in BagReader(bag).decoded(("/dct/actuator/output", "/clock")):
        if bm.topic == "/clock":
            clocks.append(int(msg.clock.sec) * 1_000_000_000 + int(msg.clock.nanosec))
            continue
        k = int(msg.step)
        if k % 10 == 0 and k > 0 and k not in out:
            s = msg.command_stamp
            out[k] = (int(s.sec) * 1_000_000_000 + int(s.nanosec), int(msg.command_step))
    return out, clocks


def test_ros_style_tcu_is_clock_gated_deterministic_and_alone(procs, tmp_path):
    from dct_sim.bags.series import series_from_bag
    script = tmp_path / "ros_style_tcu.py"
    shutil.copy(REPO / "examples" / "ros_style_tcu.py", script)   # as a user copies it
    tcu = procs.start([sys.executable, str(script)], name="ros_style_tcu")
    run1, sum1 = _run(procs, tmp_path, "bag1")
    assert run1.wait(180) == 0, run1.describe() + tcu.describe()
    # run 2: the same TCU process (sim time goes back to 0), and an intruder on its topic
    intruder_py = tmp_path / "intruder.py"
    intruder_py.write_text(INTRUDER)
    intruder = procs.start([sys.executable, str(intruder_py)], name="intruder")
    assert wait_for(lambda: "intruder ready" in intruder.stdout(), 60), intruder.describe()
    run2, sum2 = _run(procs, tmp_path, "bag2")
    assert run2.wait(180) == 0, run2.describe() + tcu.describe()
    assert tcu.running(), tcu.describe()                     # it serves the next run too
    assert no_traceback([run1.stderr(), run2.stderr(), tcu.stderr()])
    got1, got2 = json.loads(sum1.read_text()), json.loads(sum2.read_text())
    assert got1["tcu"] == "tcu (clock-gated: /tcu every 0.01 s)"

    # deterministic: the same events and the same series, step by step, in both runs
    assert got1["events"] == got2["events"]
    s1, s2 = (series_from_bag(tmp_path / b, exchange_step_s=1e-3) for b in ("bag1", "bag2"))
    recorded = [_commands(tmp_path / b) for b in ("bag1", "bag2")]
    # engage_command is read from the recorded commands: DDS discovery between a process that
    # was already running (the TCU) and the new recorder is one-sided for seconds at times,
    # and then the recorder gets none of them (docs/TCU_CONTRACT.md); the actuator's side is
    # in ActuatorOutput (checked below)
    names = [n for n in s1.dtype.names if n != "engage_command" or all(recorded)]
    assert len(s1) == len(s2) and all(np.array_equal(s1[n], s2[n], equal_nan=True)
                                      for n in names)
    # the intruder's commands were ignored (same series) and, when they reached the actuator
    # (its writer matched both readers: the actuator's and the recorder's), named
    if max((int(t.split()[-1]) for t in intruder.stdout().splitlines() if t.startswith("sent")),
           default=0) >= 2:
        assert "ignored" in run2.stderr() and "/intruder" in run2.stderr(), run2.stderr()

    # gated: /clock at t = 0, every 10 ms and the last step; at every 10 ms the command stamped
    # with that time, computed from the state of that time (the example puts the state's step
    # in its command)
    for bag in ("bag1", "bag2"):
        gates, clocks = _gates(tmp_path / bag)
        last = len(s1) - 1
        assert sorted(set(clocks)) == [k * H_NS for k in range(last + 1) if k % 10 == 0 or k == last]
        assert gates and all(stamp == k * H_NS and used == k for k, (stamp, used) in gates.items()), \
            gates

    # our own TCU's result with its shift command at the TCU's first timer tick (10 ms; the
    # timer of a node started at sim time 0 first fires one period later): every event equal;
    # against our TCU at t = 0 the shift runs 10 ms (one period) later
    cfg = load_config()
    delayed = dataclasses.replace(cfg, scenario=dataclasses.replace(
        cfg.scenario, shift_command_time_s=PERIOD_NS * 1e-9))
    ref = json.loads(json.dumps(simulate(delayed).summary()))
    assert got1["events"] == ref["events"]
    assert got1["stick_slip_episodes"] == ref["stick_slip_episodes"]
    ours = simulate(cfg).summary()["events"]
    assert 0 < got1["events"]["lockup_s"] - ours["lockup_s"] <= 0.0101
    tcu.stop()
    intruder.stop()


def test_a_ros_style_tcu_that_stops_answering_is_named(procs, tmp_path):
    tcu = procs.start([sys.executable, str(_quiet_tcu(tmp_path))], name="quiet_tcu")
    run, _ = _run(procs, tmp_path, "bag", "--tcu-node", "/quiet_tcu")
    code = run.wait(180)
    assert code not in (None, 0), run.describe()
    err = run.stderr()
    line = [t for t in err.splitlines() if t.startswith("dct-sim run: failed")]
    assert len(line) == 1, err
    assert "TCU node /quiet_tcu sent no command stamped 0.05 s" in line[0], line[0]
    assert no_traceback([err])
    tcu.stop()


@pytest.mark.parametrize("args, culprit", [
    (["--tcu-period", "0.0015"], "--tcu-period 0.0015: expected a positive multiple of the "
                                 "exchange step (0.001 s)"),
    (["--tcu-node", "9bad"], "--tcu-node '9bad'"),
    (["--clock-rate", "50"], "--clock-rate: not with --tcu-style ros"),
])
def test_bad_ros_style_options_are_refused_in_one_line(tmp_path, args, culprit):
    from cli_support import run_cli
    r = run_cli([DCT_SIM, "run", "--tcu", "external", "--tcu-style", "ros", *args,
                 "--out", str(tmp_path / "bag")], timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and culprit in r.stderr, r.stderr
    assert not (tmp_path / "bag").exists()
