"""Watchdogs around the master and the bag (issue 10): a stopped sim_clock is named by
`dct-sim run` within seconds (it watches the master's status too), Ctrl-C pressed again and
again ends everything with no traceback and no orphan, and a full disk is reported as "no space
left on device" in one line with what the bag still holds."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from conftest import REPO, VENV_BIN, no_traceback
from test_nodes_support import alive as _alive, children_of as _kids, wait_until

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

DCT_SIM = str(VENV_BIN / "dct-sim")
SOAK = str(REPO / "config" / "scenario_soak.yaml")






def _started(run) -> bool:
    return "steps/s" in run.stderr() or not run.running()


def test_a_stopped_master_is_named(procs, tmp_path):
    run = procs.start([DCT_SIM, "run", "--config", SOAK, "--out", str(tmp_path / "bag")],
                      name="dct-sim-run")
    assert wait_until(lambda: _started(run), 120), run.describe()
    kids = _kids(run.pid)
    clock = [k for k, c in kids.items() if "dct-sim-sim_clock" in c]
    assert clock, kids
    os.kill(clock[0], signal.SIGSTOP)
    t0 = time.monotonic()
    try:
        code = run.wait(30)
    finally:
        os.kill(clock[0], signal.SIGCONT) if _alive(clock[0]) else None
    took = time.monotonic() - t0
    assert code == 1, run.describe()
    line = [x for x in run.stderr().splitlines() if x.startswith("dct-sim run: failed")]
    # its process state says so at once (a hung one: no status for 5 s, "hangs or was stopped")
    assert len(line) == 1 and f"sim_clock (process {clock[0]} stopped (SIGSTOP" in line[0], line
    assert took < 10, took
    assert wait_until(lambda: not any(_alive(k) for k in kids), 5.0), \
        {k: c for k, c in kids.items() if _alive(k)}
    assert no_traceback([run.stderr()])


@pytest.mark.parametrize("victim", ["engine", "recorder"])
def test_a_node_stopped_before_the_run_is_named(procs, tmp_path, victim):
    """Issue 18 item 4, the phase before START: sim_clock would only find the node missing
    when its 30 s join timeout ran out; `dct-sim run` sees the stopped process itself."""
    bag = tmp_path / "bag"
    run = procs.start([DCT_SIM, "run", "--out", str(bag)], name="dct-sim-run")
    found: list[int] = []

    def spawned() -> bool:
        found[:] = [k for k, c in _kids(run.pid).items() if f"dct-sim-{victim} " in c + " "]
        return bool(found) or not run.running()
    assert wait_until(spawned, 60, step=0.005) and found, run.describe()
    os.kill(found[0], signal.SIGSTOP)
    t0 = time.monotonic()
    try:
        code = run.wait(30)
    finally:
        os.kill(found[0], signal.SIGCONT) if _alive(found[0]) else None
    took = time.monotonic() - t0
    print(f"{victim} stopped before the run: dct-sim run ended {took:.2f} s later")
    assert code == 1, run.describe()
    line = [x for x in run.stderr().splitlines() if x.startswith("dct-sim run: failed")]
    # named before START by `dct-sim run`, or (had it joined and the run begun) by sim_clock
    assert len(line) == 1 and f"{victim} (process {found[0]} stopped (SIGSTOP" in line[0], line
    assert took < 10, took
    assert no_traceback([run.stderr()])
    # the bag never claims more than it holds: no run began, or it was cut short
    assert "(not written)" in line[0] or "cut short" in line[0], line[0]


def test_repeated_ctrl_c_ends_everything_without_traceback(procs, tmp_path):
    run = procs.start([DCT_SIM, "run", "--config", SOAK, "--out", str(tmp_path / "bag")],
                      name="dct-sim-run")
    assert wait_until(lambda: _started(run), 120), run.describe()
    kids = _kids(run.pid)
    for _ in range(5):                          # an impatient user
        os.kill(run.pid, signal.SIGINT)
        time.sleep(0.05)
    assert run.wait(10) == 130, run.describe()
    assert wait_until(lambda: not any(_alive(k) for k in kids), 5.0), \
        {k: c for k, c in kids.items() if _alive(k)}
    assert no_traceback([run.stderr(), run.stdout()])
    assert (tmp_path / "bag" / "metadata.yaml").is_file()


@pytest.fixture
def small_volume(tmp_path):
    """A 2 MiB tmpfs of our own (root only; skipped otherwise)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_full_disk_is_reported_in_one_line_and_the_bag_says_what_it_holds(procs, small_volume):
    out = small_volume / "bag"
    run = procs.start([DCT_SIM, "run", "--config", SOAK, "--quiet", "--out", str(out)],
                      name="dct-sim-run")
    assert run.wait(120) == 1, run.describe()
    line = [x for x in run.stderr().splitlines() if x.startswith("dct-sim run: failed")]
    assert len(line) == 1, run.stderr()
    assert "no space left on device" in line[0] and "recorder" in line[0], line[0]
    assert "recoverable messages" in line[0], line[0]
    assert no_traceback([run.stderr()])
    # what was written before stays readable, and the metadata does not claim more
    from dct_sim.bags.salvage import inspect_cut_short
    found = inspect_cut_short(out)
    assert found.messages > 0 and found.last_complete_step is not None, found
    text = (out / "metadata.yaml").read_text()
    assert "cut short" in text or "in progress" in text, text[:400]


@pytest.mark.parametrize("hang", ["sleeps", "holds-the-gil"])
def test_a_node_whose_dds_teardown_hangs_still_exits(tmp_path, hang):
    """`main_entry` bounds the teardown (destroy_node, rclpy shutdown): a DDS participant whose
    shutdown hangs in native code (seen twice: a forked sim_clock, 10 s after its last word) is
    left behind after TEARDOWN_LIMIT_S with one line, and the node's exit code stands. The hang
    is made here by a shutdown that sleeps; the node, rclpy and DDS are real. A hang in native
    code that holds the GIL (a C sleep through ctypes.PyDLL) stops that watchdog thread too:
    then the kernel ends the process at TEARDOWN_HARD_S (SIGALRM, common.arm_exit_alarm)."""
    script = tmp_path / "hung_teardown.py"
    hang_code = "time.sleep(60)" if hang == "sleeps" else "ctypes.PyDLL(None).sleep(60)"
    script.write_text(textwrap.dedent('''
        import ctypes, sys, time
        import rclpy
        from dct_sim.nodes.common import main_entry

        class Quick:
            def __init__(self):
                self.node = rclpy.create_node("quick")
            def spin(self):
                return 7
            def get_name(self):
                return "quick"
            def destroy_node(self):
                self.node.destroy_node()

        rclpy.try_shutdown = lambda *a, **k: HANG    # the hang
        sys.exit(main_entry(Quick, []))
    ''').replace("HANG", hang_code))
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60)
    took = time.monotonic() - t0
    assert took < 20, took
    if hang == "holds-the-gil":
        assert p.returncode == -signal.SIGALRM, (p.returncode, p.stderr)
        assert "Traceback" not in p.stderr, p.stderr
        return
    assert p.returncode == 7, p.stderr
    lines = [x for x in p.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "quick: shutting down its DDS participant took over" in lines[0], \
        p.stderr


@pytest.mark.parametrize("last_word, forgiven", [
    ("sim_clock: run 7 done: final step done [205 steps in 0.700 s wall, 293 steps/s; 0.8 s "
     "from START]", True),
    ("sim_clock: run 7 FAILED: run stalled at step 3 [4 steps in 5.0 s wall, 1 steps/s; 5 s "
     "from START]", False),
])
def test_a_teardown_alarm_after_a_done_run_counts_as_done(tmp_path, last_word, forgiven):
    """`dct-sim run`'s reading of a node ended by its own teardown alarm (the test above): after
    our sim_clock's "done" (its log) the node had finished its work: exit 0 and one warning;
    after a failure it stays a failure."""
    import io

    from dct_sim import run as R
    nodes = R.NodeSet({}, tmp_path)
    nodes.logs["sim_clock"] = tmp_path / "sim_clock.log"
    nodes.logs["sim_clock"].write_text(last_word + "\n")
    stream = io.StringIO()
    codes = {"sim_clock": -signal.SIGALRM, "plant": 0, "recorder": 0}
    R._forgive_teardown_alarms(codes, None, nodes, R.ProgressPrinter(stream), 0.001)
    if forgiven:
        assert codes["sim_clock"] == 0
        assert "sim_clock hung in the DDS library's teardown after the run was done" in \
            stream.getvalue()
    else:
        assert codes["sim_clock"] == -signal.SIGALRM and stream.getvalue() == ""
