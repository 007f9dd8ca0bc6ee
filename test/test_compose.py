"""Composed nodes: `dct-sim run --compose` runs every node as its own rclpy Node in one process
(the `container` executable) and records the same bag as the separate-process run; the
container shows each node under its own name and ends cleanly on SIGINT."""
from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest

from conftest import VENV_BIN, no_traceback, wait_for
from dct_sim.bags.series import series_from_bag
from dct_sim.config import load_config
from dct_sim.cosim import simulate

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

DCT_SIM = str(VENV_BIN / "dct-sim")
CONTAINER = str(VENV_BIN.parent / "lib" / "dct_sim" / "container")


def _run(procs, out, *extra):
    summary = out.with_suffix(".json")
    child = procs.start([DCT_SIM, "run", "--quiet", "--out", str(out), "--summary-json",
                         str(summary), *extra], name="dct-sim-run")
    assert child.wait(240) == 0, child.describe()
    assert no_traceback([child.stdout(), child.stderr()])
    return series_from_bag(out), json.loads(summary.read_text())


def _differing(a: np.ndarray, b: np.ndarray) -> list[str]:
    return [n for n in b.dtype.names
            if not np.array_equal(a[n], b[n], equal_nan=a[n].dtype.kind == "f")]


@pytest.mark.parametrize("engine", ["harmonic"])
def test_composed_bag_equals_the_separate_process_bag(procs, tmp_path, engine):
    composed, s_c = _run(procs, tmp_path / "composed", "--compose", "--engine", engine)
    separate, s_s = _run(procs, tmp_path / "separate", "--engine", engine)
    assert len(composed) == len(separate) > 100
    assert _differing(composed, separate) == []
    mono = simulate(load_config(), engine).series
    assert _differing(composed, mono) == []
    drop = ("wall_time_s",)
    assert {k: v for k, v in s_c.items() if k not in drop} == \
        {k: v for k, v in s_s.items() if k not in drop}


def test_container_names_each_node_and_ends_on_sigint(procs, ros_observer):
    names = ["engine", "actuator", "plant", "tcu"]
    child = procs.start([CONTAINER, *names], name="container")
    assert wait_for(lambda: not child.running() or
                    {f"/{n}" for n in names} <= ros_observer.node_names(), 60), child.describe()
    assert ros_observer.spin_until(lambda: {f"/{n}" for n in names} <= ros_observer.node_names(),
                                   30), ros_observer.node_names()
    os.kill(child.pid, signal.SIGINT)
    assert child.wait(10) == 0, child.describe()
    assert no_traceback([child.stdout(), child.stderr()])


def test_container_refuses_an_unknown_node(procs):
    child = procs.start([CONTAINER, "engine", "gearbox"], name="container")
    assert child.wait(30) == 2, child.describe()
    assert "unknown node 'gearbox'" in child.stderr()
    assert no_traceback([child.stdout(), child.stderr()])


def test_composed_run_swaps_in_an_external_tcu(procs, tmp_path):
    """--compose --tcu external: the container runs no TCU, and a user's TCU (the lockstep
    example, its own process) takes its place; the events are our TCU's."""
    from test_examples import _run_external
    got, _ = _run_external(procs, tmp_path, "lockstep_tcu.py", "--compose")
    ref = simulate(load_config()).summary()
    assert got["tcu"] == "tcu (lockstep)"
    assert got["events"] == json.loads(json.dumps(ref["events"]))
