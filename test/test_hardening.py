"""Issue 10 hardening: parameters that mean what they say (read-only after start) and the
domain choice that looks at the graph. Real node processes, real services, private domain.

(The config/argument batch is in test_hardening_config.py, the bag corruptions in
test_bag_corruption.py.)
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import no_traceback
from test_nodes_support import node_argv, wait_joined

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

DCT_SIM = str(Path(sys.executable).parent / "dct-sim")


def _set(observer, node_name: str, params):
    """One real rcl_interfaces/srv/SetParameters call; the list of SetParametersResult."""
    from rcl_interfaces.srv import SetParameters
    client = observer.node.create_client(SetParameters, f"/{node_name}/set_parameters")
    try:
        assert client.wait_for_service(timeout_sec=10.0), f"/{node_name}/set_parameters"
        future = client.call_async(SetParameters.Request(parameters=[p.to_parameter_msg()
                                                                     for p in params]))
        assert observer.spin_until(future.done, 10.0), "no answer from set_parameters"
        return future.result().results
    finally:
        observer.node.destroy_client(client)


def _get(observer, node_name: str, names):
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    client = observer.node.create_client(GetParameters, f"/{node_name}/get_parameters")
    try:
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(GetParameters.Request(names=list(names)))
        assert observer.spin_until(future.done, 10.0)
        return [parameter_value_to_python(v) for v in future.result().values]
    finally:
        observer.node.destroy_client(client)


@pytest.mark.parametrize("name", ["sim_clock", "plant"])
def test_parameter_set_on_a_running_node_is_refused_read_only(procs, ros_observer, name):
    """`ros2 param set` of a valid and of an invalid value: both refused with the reason,
    the value unchanged; the description says how to change it."""
    from rcl_interfaces.srv import DescribeParameters
    from rclpy.parameter import Parameter
    extra = ["participants:=[nobody]"] if name == "sim_clock" else []
    child = procs.start(node_argv(name, *extra), name=name)
    if name == "sim_clock":
        assert ros_observer.spin_until(lambda: "/sim_clock" in ros_observer.node_names(), 60)
    else:
        assert name in wait_joined(ros_observer, [name], 60), child.describe()
    own = "heartbeat_timeout_s" if name == "sim_clock" else "physics"
    before = _get(ros_observer, name, ["scenario.exchange_step_s", own])
    attempts = [
        Parameter("scenario.exchange_step_s", Parameter.Type.DOUBLE, 2e-4),      # valid value
        Parameter("scenario.exchange_step_s", Parameter.Type.DOUBLE, -1.0),      # invalid value
        Parameter("scenario.exchange_step_s", Parameter.Type.STRING, "fast"),    # wrong type
        Parameter(own, Parameter.Type.DOUBLE, 5.0) if name == "sim_clock" else
        Parameter(own, Parameter.Type.BOOL, False),
    ]
    for p in attempts:
        (res,) = _set(ros_observer, name, [p])
        assert not res.successful, (p.name, p.value)
        assert "read-only" in res.reason and p.name in res.reason, res.reason
    assert _get(ros_observer, name, ["scenario.exchange_step_s", own]) == before
    client = ros_observer.node.create_client(DescribeParameters,
                                             f"/{name}/describe_parameters")
    try:
        assert client.wait_for_service(timeout_sec=10.0)
        fut = client.call_async(DescribeParameters.Request(names=["scenario.exchange_step_s"]))
        assert ros_observer.spin_until(fut.done, 10.0)
        (desc,) = fut.result().descriptors
        assert desc.read_only and "restart the node" in desc.description
    finally:
        ros_observer.node.destroy_client(client)
    assert child.running(), child.describe()         # the refusal did not disturb the node
    assert no_traceback([child.stderr(), child.stdout()])


# ------------------------------------------------------------------ 2. domain choice that looks

def _free_ids(n: int) -> list[int]:
    from dct_sim import rosenv
    ids = [rosenv.pick_free_domain_id() for _ in range(n)]
    for d in ids:
        rosenv.release_domain_id(d)
    return ids


def _foreign_node(procs, domain_id: int):
    """A node started by hand on ``domain_id`` (no dct_sim lock), with its ports up."""
    from conftest import wait_for
    from dct_sim import rosenv
    child = procs.start(node_argv("tcu"), extra_env={"ROS_DOMAIN_ID": str(domain_id)},
                        name=f"foreign-tcu-{domain_id}")
    assert wait_for(lambda: rosenv.domain_ports_in_use(domain_id), 30), child.describe()
    return child


def test_automatic_domain_skips_a_domain_with_a_foreign_node(procs):
    from dct_sim import rosenv
    busy, quiet = _free_ids(2)
    assert not rosenv.domain_ports_in_use(busy) and not rosenv.domain_ports_in_use(quiet)
    foreign = _foreign_node(procs, busy)
    skipped = []
    with pytest.raises(RuntimeError, match="has DDS participants"):   # the only candidate
        rosenv.pick_quiet_domain_id([busy], on_busy=lambda d, p: skipped.append((d, p)))
    assert [d for d, _p in skipped] == [busy], skipped
    for _ in range(10):                 # the search starts at a random candidate
        t0 = time.perf_counter()
        got = rosenv.pick_quiet_domain_id([busy, quiet])
        cost_s = time.perf_counter() - t0
        rosenv.release_domain_id(got)
        assert got == quiet
    assert skipped[0][1] == rosenv.domain_ports_in_use(busy)
    assert "skipped" in rosenv.skipped_domain_note(busy, skipped[0][1])
    print(f"pick_quiet_domain_id over a busy and a quiet domain: {cost_s * 1e3:.2f} ms")
    assert cost_s < 0.1                              # no graph probe on this path
    # the graph names what is there (given time: a fresh participant may take ~2 s to see it)
    assert "/tcu" in rosenv.describe_domain_users(busy, skipped[0][1], wait_s=5.0)
    # and once the foreign node is gone the domain is quiet again
    foreign.stop()
    from conftest import wait_for
    assert wait_for(lambda: not rosenv.domain_ports_in_use(busy), 10)
    again = rosenv.pick_quiet_domain_id([busy])
    rosenv.release_domain_id(again)
    assert again == busy


def _descendants(pid: int) -> dict[int, str]:
    """pid -> command line of every live descendant of ``pid`` (from /proc)."""
    out, todo = {}, [pid]
    while todo:
        p = todo.pop()
        try:
            kids = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            continue
        for k in map(int, kids):
            try:
                out[k] = Path(f"/proc/{k}/cmdline").read_bytes().decode(errors="replace")
            except OSError:
                continue
            todo.append(k)
    return out


def _kill_leftovers(snapshot: dict[int, str]) -> list[str]:
    """SIGKILL the processes of ``snapshot`` still alive with the same command line (nodes
    `dct-sim run` started in their own sessions); their names."""
    left = []
    for pid, cmd in snapshot.items():
        try:
            if Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace") != cmd:
                continue                  # gone, and the pid reused
            os.kill(pid, signal.SIGKILL)
            left.append(cmd.split("\0")[1] if "\0" in cmd else cmd)
        except (OSError, ProcessLookupError):
            continue
    return left


def test_user_given_domain_with_foreign_nodes_gets_a_warning(procs, tmp_path):
    (busy,) = _free_ids(1)
    _foreign_node(procs, busy)
    from conftest import wait_for
    run = procs.start([DCT_SIM, "run", "--out", str(tmp_path / "bag"), "--quiet"],
                      extra_env={"ROS_DOMAIN_ID": str(busy)}, name="dct-sim-run")
    nodes: dict[int, str] = {}
    try:
        assert wait_for(lambda: "ROS_DOMAIN_ID=" in run.stderr() and
                        "warning" in run.stderr(), 30), run.describe()
        # every node started (the nodes have sessions of their own): then interrupt
        assert wait_for(lambda: len(nodes.update(_descendants(run.pid)) or nodes) >= 6, 30), \
            (run.describe(), nodes)
        run.stop(signal.SIGINT, timeout=15)
    finally:
        leftovers = _kill_leftovers(nodes)
    lines = [x for x in run.stderr().splitlines() if "warning" in x]
    assert len(lines) == 1, run.describe()
    assert f"ROS_DOMAIN_ID={busy} already has other ROS/DDS participants" in lines[0]
    assert "UDP ports" in lines[0] and "unset ROS_DOMAIN_ID" in lines[0]
    assert no_traceback([run.stderr(), run.stdout()])
    print(f"left behind by dct-sim run after SIGINT (killed here): {leftovers or 'none'}")


def test_a_parameter_override_needing_years_of_steps_is_refused_at_start(procs):
    """The step-count bound of the configuration files holds for `-p` overrides too."""
    child = procs.start(node_argv("sim_clock", "scenario.end_time_s:=1.0e9",
                                  "participants:=[nobody]"), name="sim_clock")
    assert child.wait(60) == 2, child.describe()
    err = [x for x in child.stderr().splitlines() if x.strip() and "RTPS_TRANSPORT_SHM" not in x]
    assert len(err) == 1 and "scenario.exchange_step_s" in err[0] and "steps" in err[0], err
    assert no_traceback([child.stderr(), child.stdout()])


@pytest.mark.parametrize("after_s", [0.3, 1.0, 2.0, 3.0])
def test_ctrl_c_during_start_up_leaves_no_orphan_and_no_traceback(procs, tmp_path, after_s):
    """SIGINT while `dct-sim run` imports, checks or starts its nodes (each in its own
    session, out of reach of a group signal): exit 130, one line, every node gone. (A SIGINT
    inside Popen used to lose that child; one during the parser's imports, a traceback.)"""
    run = procs.start([DCT_SIM, "run", "--out", str(tmp_path / "bag"), "--quiet"],
                      name="dct-sim-run")
    seen: dict[int, str] = {}
    t0 = time.monotonic()
    while time.monotonic() - t0 < after_s:
        seen.update(_descendants(run.pid))
        time.sleep(0.01)
    run.signal_group(signal.SIGINT)
    while run.running() and time.monotonic() - t0 < after_s + 15:
        seen.update(_descendants(run.pid))
        time.sleep(0.01)
    code = run.wait(1)
    time.sleep(0.3)
    left = _kill_leftovers(seen)
    assert code == 130, run.describe()
    assert left == [], f"orphans after SIGINT at {after_s} s: {left}"
    assert no_traceback([run.stderr(), run.stdout()]), run.describe()
    assert "interrupted" in run.stderr().strip().splitlines()[-1], run.describe()
