"""A participant killed mid-run (SIGKILL): sim_clock fails the run within heartbeat_timeout_s,
naming the dead node and the step it was on; the live ones, which only wait, are not blamed."""
from __future__ import annotations

import re
import signal
import time

import pytest

from conftest import no_traceback
from test_nodes_support import PARTICIPANTS, participants_param, start_node

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")


def test_dead_participant_is_named(procs, ros_observer):
    from dct_interfaces.msg import RunStatus
    from dct_sim import topics as T
    nodes = {n: start_node(procs, n) for n in PARTICIPANTS}
    states = []
    sub = ros_observer.node.create_subscription(RunStatus, T.RUN_STATUS, states.append,
                                                T.qos_for(T.RUN_STATUS))
    try:
        clock = start_node(procs, "sim_clock", participants_param(PARTICIPANTS),
                           "heartbeat_timeout_s:=1.0", "scenario.exchange_step_s:=0.0001",
                           "scenario.end_time_s:=5.0", "scenario.end_after_lockup_s:=5.0")
        assert ros_observer.spin_until(
            lambda: any(s.state == RunStatus.STATE_RUNNING for s in states), 60), clock.describe()
        time.sleep(0.5)
        nodes["actuator"].signal_group(signal.SIGKILL)
        t_kill = time.monotonic()
        assert ros_observer.spin_until(
            lambda: any(s.state == RunStatus.STATE_FAILED for s in states), 10), clock.describe()
        detected = time.monotonic() - t_kill
        assert clock.wait(10) == 1, clock.describe()
    finally:
        ros_observer.node.destroy_subscription(sub)
    failed = [s for s in states if s.state == RunStatus.STATE_FAILED][-1]
    assert "actuator (no heartbeat for" in failed.reason, failed.reason
    # sim_clock's own account: the silence it measured when it gave up, just past the 1 s
    # timeout (a heartbeat every 0.2 s); what this process saw adds DDS and scheduling on two
    # busy cores (2.05 s once in a clean-clone CI run, against ~1.2 s usually)
    quiet = float(re.search(r"no heartbeat for ([0-9.]+) s", failed.reason).group(1))
    print(f"actuator killed: sim_clock gave up after {quiet:.1f} s of silence; FAILED seen "
          f"{detected:.2f} s after the kill")
    assert 1.0 <= quiet <= 2.0, failed.reason          # within 1 s of its timeout
    assert detected < 3.0, f"failure noticed after {detected:.2f} s"
    assert f"step {failed.step}" in failed.reason
    for name in ("engine", "plant", "tcu"):          # alive, only waiting: never blamed
        assert f"{name} (" not in failed.reason, failed.reason
    assert failed.reason in clock.stderr()
    for name in ("engine", "plant", "tcu"):
        assert nodes[name].running(), nodes[name].describe()    # they wait for the next run
    assert no_traceback([clock.stderr()] + [nodes[n].stderr() for n in ("engine", "plant", "tcu")])
