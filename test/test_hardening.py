"""Issue 10 hardening: parameters that mean what they say (read-only after start) and the
domain choice that looks at the graph. Real node processes, real services, private domain.

(The config/argument batch is in test_hardening_config.py, the bag corruptions in
test_bag_corruption.py.)
"""
from __future__ import annotations

import os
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
    own = "ack_timeout_s" if name == "sim_clock" else "physics"
    before = _get(ros_observer, name, ["scenario.macro_step_s", own])
    attempts = [
        Parameter("scenario.macro_step_s", Parameter.Type.DOUBLE, 2e-4),      # valid value
        Parameter("scenario.macro_step_s", Parameter.Type.DOUBLE, -1.0),      # invalid value
        Parameter("scenario.macro_step_s", Parameter.Type.STRING, "fast"),    # wrong type
        Parameter(own, Parameter.Type.DOUBLE, 5.0) if name == "sim_clock" else
        Parameter(own, Parameter.Type.BOOL, False),
    ]
    for p in attempts:
        (res,) = _set(ros_observer, name, [p])
        assert not res.successful, (p.name, p.value)
        assert "read-only" in res.reason and p.name in res.reason, res.reason
    assert _get(ros_observer, name, ["scenario.macro_step_s", own]) == before
    client = ros_observer.node.create_client(DescribeParameters,
                                             f"/{name}/describe_parameters")
    try:
        assert client.wait_for_service(timeout_sec=10.0)
        fut = client.call_async(DescribeParameters.Request(names=["scenario.macro_step_s"]))
        assert ros_observer.spin_until(fut.done, 10.0)
        (desc,) = fut.result().descriptors
        assert desc.read_only and "restart the node" in desc.description
    finally:
        ros_observer.node.destroy_client(client)
    assert child.running(), child.describe()         # the refusal did not disturb the node
    assert no_traceback([child.stderr(), child.stdout()])
