"""Helpers for the node, lockstep, run and foreign-TCU tests (no tests here).

Every process is started through conftest's ``procs``/``module_procs`` (own process group,
always stopped at teardown) with the ``ros2 run`` executables (``rosenv.node_executable``).
"""
from __future__ import annotations

import re
import time
from pathlib import Path

from dct_sim import rosenv

NODES = ("engine", "actuator", "plant", "tcu", "sim_clock")
PARTICIPANTS = ("engine", "actuator", "plant", "tcu")
RATE = re.compile(r"\[(\d+) steps in ([0-9.]+) s wall, (\d+) steps/s(?:, (\d+) late periods)?; [0-9.]+ s from START\]")


def node_argv(name: str, *params: str) -> list[str]:
    argv = [str(rosenv.node_executable(name)), "--ros-args"]
    for p in params:
        argv += ["-p", p]
    return argv


def start_node(procs, name: str, *params: str, label: str | None = None):
    return procs.start(node_argv(name, *params), name=label or name)


def start_recorder(procs, bag: Path, *params: str):
    return start_node(procs, "recorder", f"bag_path:={bag}", *params)


def participants_param(names) -> str:
    return "participants:=[" + ",".join(names) + "]"


def run_clock(procs, *params: str, timeout: float = 120.0):
    """Start sim_clock, wait for it; (exit code, stdout, stderr)."""
    clock = start_node(procs, "sim_clock", *params)
    code = clock.wait(timeout)
    if code is None:
        raise AssertionError(f"sim_clock did not finish in {timeout} s:\n{clock.describe()}")
    return code, clock.stdout(), clock.stderr()


def wait_joined(observer, names, timeout: float = 30.0) -> set[str]:
    """Wait (with an in-process observer) until every name has sent a JOIN."""
    from dct_interfaces.msg import LockstepAck
    from dct_sim import topics as T
    seen: set[str] = set()

    def cb(msg):
        if msg.kind == 0:
            seen.add(msg.participant)
    sub = observer.node.create_subscription(LockstepAck, T.LOCKSTEP_ACK, cb,
                                            T.qos_for(T.LOCKSTEP_ACK))
    try:
        observer.spin_until(lambda: set(names) <= seen, timeout)
    finally:
        observer.node.destroy_subscription(sub)
    return seen


def wait_until(predicate, timeout: float, step: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(step)
    return True


def children_of(pid: int) -> dict[int, str]:
    """Child processes of ``pid`` (from /proc): pid -> command line."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            out[int(entry.name)] = cmd
    return out


def alive(pid: int) -> bool:
    """Running (not gone, not a zombie)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def start_foreign_script(procs, tmp_path: Path, text: str, name: str):
    """A plain-rclpy script (its text) started as a process; returns once it prints "up"."""
    import sys
    script = tmp_path / f"{name}.py"
    script.write_text(text)
    child = procs.start([sys.executable, str(script)], name=name)
    assert wait_until(lambda: "up" in child.stdout() or not child.running(), 60), \
        child.describe()
    return child


def paper_scenario_lasting(tmp_path: Path, seconds: float) -> Path:
    """A copy of the shipped config whose paper scenario runs on to ``seconds`` (past lockup):
    long enough for a foreign process to have discovered every node, whatever the load."""
    from test_reliability import _config_copy

    def longer(files):
        files["scenario_paper.yaml"]["scenario"].update(end_time_s=seconds,
                                                        end_after_lockup_s=seconds)
    return _config_copy(tmp_path, longer)
