"""The example TCUs of examples/ (plain rclpy, copied out of the repository as a user would),
driven through `dct-sim run --tcu external`: the lockstep one gives exactly our TCU's events
(same strategy), the free-running one completes a shift in real time; the summary says which
TCU drove the run (issue 12, docs/TCU_CONTRACT.md)."""
from __future__ import annotations

import json
import shutil
import sys

import pytest

from conftest import REPO, VENV_BIN, no_traceback
from dct_sim.config import load_config
from dct_sim.cosim import simulate

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

DCT_SIM = str(VENV_BIN / "dct-sim")


@pytest.mark.parametrize("example", ["lockstep_tcu.py", "free_running_tcu.py", "ros_style_tcu.py"])
def test_example_is_plain_rclpy_and_short(example):
    text = (REPO / "examples" / example).read_text()
    assert "dct_sim" not in text.replace("dct-sim run", "")
    assert len(text.splitlines()) < 80


def test_ros_style_example_is_a_tutorial_node():
    """Written as the ROS 2 tutorials teach (issue 21): a Node class and main(), use_sim_time,
    a 10 ms timer on sim time, a subscription holding the latest state, commands stamped with
    the current sim time -- and nothing of our protocol (no JOIN, heartbeat, run id, tick)."""
    text = (REPO / "examples" / "ros_style_tcu.py").read_text()
    assert 40 <= len(text.splitlines()) <= 80
    for needed in ("class RosStyleTcu(Node)", "def main():", '"use_sim_time", value=True',
                   "create_timer(PERIOD_S", "PERIOD_S = 0.01", "create_subscription(PlantState",
                   "self.latest = msg", "self.get_clock().now()", "header.stamp = now.to_msg()"):
        assert needed in text, needed
    for protocol in ("LockstepAck", "LockstepTick", "/dct/lockstep", "run_id", "STEADY_TIME"):
        assert protocol not in text, protocol


def _run_external(procs, tmp_path, example: str, *extra: str) -> tuple[dict, object]:
    script = tmp_path / example
    shutil.copy(REPO / "examples" / example, script)          # as a user copies it
    tcu = procs.start([sys.executable, str(script)], name=example)
    summary = tmp_path / "summary.json"
    run = procs.start([DCT_SIM, "run", "--tcu", "external", "--quiet", "--out",
                       str(tmp_path / "bag"), "--summary-json", str(summary), *extra],
                      name="dct-sim-run")
    assert run.wait(120) == 0, run.describe() + tcu.describe()
    assert tcu.running(), tcu.describe()                      # it serves the next run too
    tcu.stop()
    assert no_traceback([run.stderr(), tcu.stderr()])
    return json.loads(summary.read_text()), run


def test_lockstep_example_gives_our_tcus_events(procs, tmp_path):
    got, run = _run_external(procs, tmp_path, "lockstep_tcu.py")
    ref = simulate(load_config()).summary()
    assert got["tcu"] == "tcu (lockstep)"
    assert got["events"] == json.loads(json.dumps(ref["events"]))
    assert got["stick_slip_episodes"] == ref["stick_slip_episodes"]


def test_free_running_example_completes_a_shift_in_real_time(procs, tmp_path):
    got, run = _run_external(procs, tmp_path, "free_running_tcu.py", "--realtime")
    ref = simulate(load_config()).summary()
    assert got["tcu"] == "tcu (free-running)"
    assert got["events"]["lockup_s"] is not None
    # its first command reaches the actuator once both sides have matched, within a few ms of
    # wall time when the machine is quiet (0.15 s once in a clean-clone CI run: a real-time run
    # waits for nobody); from the solenoid on, the engagement runs the reference's course
    ev, rev = got["events"], ref["events"]
    print(f"solenoid on at {ev['solenoid_on_s']:.3f} s (reference {rev['solenoid_on_s']:.3f} s)")
    assert ev["solenoid_on_s"] - rev["solenoid_on_s"] < 0.5, ev
    assert abs((ev["lockup_s"] - ev["solenoid_on_s"]) -
               (rev["lockup_s"] - rev["solenoid_on_s"])) < 0.01, (ev, rev)
    assert got["realtime"]["periods"] > 0
