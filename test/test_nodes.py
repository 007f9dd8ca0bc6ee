"""The node executables: `ros2 run` lookup, parameters (config records <-> ROS parameters, one-line
errors with exit 2), clean exit on SIGINT/SIGTERM. Real processes, private domain."""
from __future__ import annotations

import ast
import math
import signal
import time
from pathlib import Path

import pytest

from conftest import REPO, no_traceback
from dct_sim import rosenv
from dct_sim.config import load_config
from dct_sim.ros_params import NODE_SECTIONS, flatten, rebuild, record_dict, section_parameters
from dct_sim.schema import ConfigError
from test_nodes_support import NODES, node_argv, wait_joined

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")


def setup_nodes() -> dict:
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.AnnAssign) and getattr(node.target, "id", "") == "NODES":
            return ast.literal_eval(node.value)
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "NODES" for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError("NODES not found in setup.py")


def test_ros2_run_lookup_covers_every_node():
    nodes = setup_nodes()
    assert set(NODES) <= set(nodes)
    for name, entry in nodes.items():
        exe = rosenv.node_executable(name)            # <prefix>/lib/dct_sim/<name>
        assert exe.parent.name == "dct_sim" and exe.parent.parent.name == "lib"
        module = entry.split(":")[0]
        assert (REPO / (module.replace(".", "/") + ".py")).is_file(), entry


# ------------------------------------------------------------------ parameters (no processes)

def test_every_section_flattens_and_rebuilds_identically():
    config = load_config()
    for node, sections in NODE_SECTIONS.items():
        params = section_parameters(config, sections)
        names = [p[0] for p in params]
        assert len(names) == len(set(names))
        assert all(n.split(".")[0] in sections for n in names)
        values = {name: default for name, _s, _p, default in params}
        assert rebuild(config, sections, values, "test") == config, node


def test_tables_become_one_parameter_per_row():
    config = load_config()
    names = {n for n, _p, _v in flatten(record_dict(config.engine), "engine")}
    rows = len(config.engine.mean_map.torque_nm)
    assert {f"engine.mean_map.torque_nm.{i}" for i in range(rows)} <= names
    assert "engine.mean_map.torque_nm" not in names


def test_override_is_validated_and_named():
    config = load_config()
    ok = rebuild(config, ("synchroniser",), {"synchroniser.cone.mean_radius_m": 0.05}, "x")
    assert ok.synchroniser.cone.mean_radius_m == 0.05
    with pytest.raises(ConfigError) as err:
        rebuild(config, ("synchroniser",), {"synchroniser.cone.mean_radius_m": -1.0}, "src")
    assert err.value.key == "synchroniser.cone.mean_radius_m"
    with pytest.raises(ConfigError) as err:
        rebuild(config, ("scenario",), {"scenario.end_time_s": math.nan}, "src")
    assert err.value.key == "scenario.end_time_s"
    with pytest.raises(ConfigError):                  # an integer field given a float
        rebuild(config, ("scenario",), {"scenario.target_gear": 4.5}, "src")
    # an int for a float field is fine (what `-p x:=1` gives)
    assert rebuild(config, ("scenario",), {"scenario.end_time_s": 1}, "s").scenario.end_time_s == 1.0


# ------------------------------------------------------------------ processes

@pytest.mark.parametrize("name,param,key", [
    ("plant", "synchroniser.cone.mean_radius_m:=-1.0", "synchroniser.cone.mean_radius_m"),
    ("sim_clock", "scenario.end_time_s:=-0.1", "scenario.end_time_s"),
    ("engine", "scenario.engine_model:=diesel", "scenario.engine_model"),
    ("actuator", "hydraulics.supply_pressue_pa:=1.0", "hydraulics.supply_pressue_pa"),
    ("tcu", "config_file:=/nonexistent/scenario.yaml", "file"),
    ("sim_clock", "ack_timeout_s:=0.0", "ack_timeout_s"),
])
def test_bad_parameter_one_line_exit_2(procs, name, param, key):
    child = procs.start(node_argv(name, param), name=name)
    assert child.wait(60) == 2, child.describe()
    err = [line for line in child.stderr().strip().splitlines()
           if line.strip() and "RTPS_TRANSPORT_SHM" not in line]
    assert len(err) == 1 and key in err[0], child.describe()
    assert no_traceback([child.stderr(), child.stdout()])


@pytest.mark.parametrize("name,sig", [("engine", signal.SIGTERM), ("plant", signal.SIGINT),
                                      ("actuator", signal.SIGTERM), ("tcu", signal.SIGINT)])
def test_clean_exit_within_1s(procs, ros_observer, name, sig):
    child = procs.start(node_argv(name), name=name)
    assert name in wait_joined(ros_observer, [name], 60), child.describe()
    t0 = time.monotonic()
    child.signal_group(sig)
    code = child.wait(3.0)
    elapsed = time.monotonic() - t0
    assert code == 0, child.describe()
    assert elapsed < 1.0, f"{name} took {elapsed:.2f} s to exit on {sig.name}"
    assert no_traceback([child.stderr(), child.stdout()])


def test_sim_clock_interrupted_exit_code(procs):
    child = procs.start(node_argv("sim_clock", "participants:=[nobody]"), name="sim_clock")
    time.sleep(3.0)                                  # in WAITING
    t0 = time.monotonic()
    child.signal_group(signal.SIGTERM)
    assert child.wait(3.0) == 143, child.describe()
    assert time.monotonic() - t0 < 1.0
    assert no_traceback([child.stderr()])


def test_parameters_answer_ros2_param_get_while_idle(procs, ros_observer):
    """`ros2 param get /plant scenario.exchange_step_s` (the parameter services work; the old name
    `scenario.macro_step_s` still sets it at start)."""
    from rclpy.parameter_client import AsyncParameterClient
    child = procs.start(node_argv("plant", "scenario.macro_step_s:=0.0002",
                                  "scenario.plant_max_sub_step_s:=1e-05"), name="plant")
    assert "plant" in wait_joined(ros_observer, ["plant"], 60), child.describe()
    assert ros_observer.spin_until(lambda: "/plant" in ros_observer.node_names(), 10)  # node list
    client = AsyncParameterClient(ros_observer.node, "plant")
    assert client.wait_for_services(timeout_sec=10.0)
    future = client.get_parameters(["scenario.exchange_step_s", "use_sim_time", "config_file"])
    assert ros_observer.spin_until(future.done, 10.0)
    values = future.result().values
    assert values[0].double_value == 0.0002
    assert values[1].bool_value is True
    assert values[2].string_value.endswith("scenario_paper.yaml")
