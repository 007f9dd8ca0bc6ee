"""The installation: node executables found as `ros2 run` finds them, nodes that start and stop,
`dct-sim --help` and `dct-sim doctor`."""
from __future__ import annotations

import ast
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import REPO, VENV_BIN, no_traceback
from dct_sim import doctor, rosenv

JOIN_TIMEOUT_S = 30.0     # start-up on a busy 2-core machine: python, rclpy, DDS discovery
SIGINT_DEADLINE_S = 1.0   # the node contract (docs): end within 1 s of SIGINT
SIGINT_SLACK_S = 2.0      # allowance for a loaded machine on top of the contract


def setup_py_nodes() -> dict[str, str]:
    """``NODES`` from setup.py, read with ast (setup.py is never imported)."""
    tree = ast.parse((REPO / "setup.py").read_text())
    for stmt in tree.body:
        targets = [stmt.target] if isinstance(stmt, ast.AnnAssign) else getattr(stmt, "targets", [])
        if any(isinstance(t, ast.Name) and t.id == "NODES" for t in targets):
            return ast.literal_eval(stmt.value)
    raise AssertionError("setup.py has no NODES")


NODES = setup_py_nodes()


def ros2_run_path(package: str, executable: str) -> Path:
    """What `ros2 run PACKAGE EXECUTABLE` runs: get_package_prefix + lib/PACKAGE/EXECUTABLE."""
    from ament_index_python.packages import get_package_prefix
    return Path(get_package_prefix(package)) / "lib" / package / executable


def test_nodes_list():
    assert NODES, "setup.py NODES is empty"
    for name, entry in NODES.items():
        assert name.isidentifier(), name
        module, _, func = entry.partition(":")
        assert module.startswith("dct_sim.") and func, entry


def test_installed_console_scripts_match_setup_py():
    """An edit of NODES needs ./setup.sh (the console scripts come from the install)."""
    assert doctor.node_entry_points() == NODES, "installed dct_sim is stale: run ./setup.sh"
    for name in NODES:
        script = VENV_BIN / f"dct-sim-{name}"
        assert os.access(script, os.X_OK), script


def test_ament_index_resolves_both_packages(monkeypatch):
    """With AMENT_PREFIX_PATH=<venv> (nothing else) both packages resolve, as the issue asks."""
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    monkeypatch.setenv("AMENT_PREFIX_PATH", sys.prefix)
    for package in ("dct_sim", "dct_interfaces"):
        assert Path(get_package_prefix(package)) == Path(sys.prefix)
    share = Path(get_package_share_directory("dct_sim"))
    assert (share / "package.xml").read_text() == (REPO / "package.xml").read_text()
    for yaml in sorted((REPO / "config").glob("*.yaml")):
        assert (share / "config" / yaml.name).read_text() == yaml.read_text(), (
            f"share/dct_sim/config/{yaml.name} stale: run ./setup.sh")


@pytest.mark.parametrize("node", sorted(NODES))
def test_node_executable_where_ros2_run_looks(node, monkeypatch):
    monkeypatch.setenv("AMENT_PREFIX_PATH", sys.prefix)
    path = ros2_run_path("dct_sim", node)
    assert path.is_file() and os.access(path, os.X_OK), f"{path}: run ./setup.sh"
    assert rosenv.node_executable(node) == path
    with open(path, "rb") as f:
        assert f.readline().startswith(b"#!/bin/sh")
    subprocess.run(["sh", "-n", str(path)], check=True)


def test_node_executable_missing_is_one_line_error():
    with pytest.raises(rosenv.NodeNotFoundError) as info:
        rosenv.node_executable("no_such_node")
    assert "\n" not in str(info.value) and "no_such_node" in str(info.value)


def _module_exists(entry: str) -> bool:
    try:
        return importlib.util.find_spec(entry.partition(":")[0]) is not None
    except ImportError:
        return False


@pytest.mark.parametrize("node", sorted(NODES))
def test_node_starts_and_ends_on_sigint(node, procs, ros_observer, tmp_path):
    """Run lib/dct_sim/<node> as `ros2 run dct_sim <node> --ros-args` would, from a shell whose
    PATH has no venv in it; it joins the ROS graph, and SIGINT to its process group ends it."""
    if not _module_exists(NODES[node]):
        pytest.skip(f"{NODES[node]} not written yet")
    exe = ros2_run_path("dct_sim", node)
    before = ros_observer.node_names()
    env = dict(os.environ, PATH="/usr/bin:/bin", HOME=str(tmp_path))
    # cwd: whatever a node writes by default (bags/...) lands in the test's own folder
    child = procs.start([exe, "--ros-args", "-r", f"__node:=dct_test_{node}"], env=env,
                        cwd=tmp_path, name=node)
    joined = ros_observer.spin_until(
        lambda: bool(ros_observer.node_names() - before) or not child.running(), JOIN_TIMEOUT_S)
    if not child.running():
        # a node may refuse to start without its arguments: then with a one-line error
        code = child.returncode()
        assert code != 0 or not joined, f"{node} ended by itself with exit 0\n{child.describe()}"
        assert no_traceback([child.stderr(), child.stdout()]), child.describe()
        pytest.skip(f"{node} ends without arguments (exit {code}): "
                    f"{child.stderr().strip().splitlines()[-1:] or ['']}")
    assert joined, f"{node} did not join the ROS graph within {JOIN_TIMEOUT_S} s\n{child.describe()}"
    t0 = time.monotonic()
    code = child.stop(signal.SIGINT, timeout=SIGINT_DEADLINE_S + SIGINT_SLACK_S)
    took = time.monotonic() - t0
    assert code is not None, f"{node} still running {took:.1f} s after SIGINT\n{child.describe()}"
    assert code in (0, -signal.SIGINT, 128 + signal.SIGINT), (
        f"{node} exit code {code} after SIGINT\n{child.describe()}")
    assert no_traceback([child.stderr(), child.stdout()]), child.describe()


def _dct_sim(*args: str, env: dict | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([str(VENV_BIN / "dct-sim"), *args], capture_output=True, text=True,
                          timeout=timeout, env=rosenv.ros_child_env(env), stdin=subprocess.DEVNULL)


def test_cli_help():
    result = _dct_sim("--help")
    assert result.returncode == 0, result.stderr
    assert "doctor" in result.stdout
    assert _dct_sim("doctor", "--help").returncode == 0


def test_cli_unknown_command_is_an_error():
    result = _dct_sim("no-such-command")
    assert result.returncode == 2
    assert "Traceback" not in result.stderr


def test_doctor_passes():
    result = _dct_sim("doctor")
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    assert not [line for line in lines if line.startswith("FAIL")], result.stdout
    for name in ("rclpy import", "rmw", "dct_interfaces messages", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                 "ROS_DOMAIN_ID", "ament index: dct_sim", "ament index: dct_interfaces",
                 "node executables", "rclpy context"):
        assert any(line.startswith("PASS") and f"  {name}  " in line + "  " for line in lines), (
            f"no PASS line for {name!r}\n{result.stdout}")


def test_doctor_json():
    result = _dct_sim("doctor", "--json")
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(result.stdout)
    assert report["ok"] is True
    assert {c["status"] for c in report["checks"]} <= {"PASS", "WARN", "INFO"}
    rmw = next(c for c in report["checks"] if c["name"] == "rmw")
    assert "rmw_fastrtps_cpp" in rmw["detail"]


def test_doctor_fails_on_a_bad_domain_id():
    result = _dct_sim("doctor", "--json", "--no-context", env=dict(os.environ, ROS_DOMAIN_ID="x"))
    assert result.returncode == 1, result.stdout + result.stderr
    report = json.loads(result.stdout)
    assert report["ok"] is False
    assert [c["name"] for c in report["checks"] if c["status"] == "FAIL"] == ["ROS_DOMAIN_ID"]


def test_doctor_warns_when_discovery_leaves_the_machine():
    """A user's explicit choice is reported, and doctor then creates no node (no traffic)."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    result = _dct_sim("doctor", "--json", env=env)
    report = json.loads(result.stdout)
    by_name = {c["name"]: c for c in report["checks"]}
    assert by_name["ROS_AUTOMATIC_DISCOVERY_RANGE"]["status"] == "WARN"
    assert by_name["rclpy context"]["status"] == "INFO"   # skipped
