"""``benchmarks/lockstep.py --spin all``: the lockstep's participants spun by our Spinner, by
rclpy's EventsExecutor and by its SingleThreadedExecutor, one short run each (real nodes, real
DDS): a figure for every mechanism, and no process left behind."""
from __future__ import annotations

import os
import re
import signal
import uuid
from pathlib import Path

from conftest import REPO, wait_for

TAG = "DCT_TEST_BENCH_EXECUTORS"      # marks every process of this test (inherited)
MECHANISMS = ("spinner", "events", "single")


def tagged(tag: str) -> list[int]:
    """PIDs of the processes carrying this test's tag in their environment."""
    mark = f"{TAG}={tag}".encode()
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            if mark in (proc / "environ").read_bytes().split(b"\0"):
                pids.append(int(proc.name))
        except OSError:
            continue
    return pids


def test_every_mechanism_gets_a_figure_and_no_process_is_left(procs):
    tag = uuid.uuid4().hex
    bench = procs.python(REPO / "benchmarks" / "lockstep.py", "--spin", "all", "--only", "off",
                         "--steps", "30", "--runs", "1", "--settle", "0.3",
                         extra_env={TAG: tag}, name="lockstep-bench")
    try:
        rc = bench.wait(timeout=150)
        out = bench.stdout()
        assert rc == 0, bench.describe()
        for spin in MECHANISMS:
            line = re.search(rf"^physics off {spin} *: +(\d+) steps/s .*CPU per step: (.*)$",
                             out, re.M)
            assert line, f"no figure for {spin}:\n{out}"
            assert int(line.group(1)) > 0
            figures = dict(re.findall(r"(\w+) (\d+) us", line.group(2)))
            assert set(figures) >= {"engine", "actuator", "plant", "tcu", "recorder", "all"}, line
            assert int(figures["all"]) > 0
        for spin in ("events", "single"):
            assert re.search(rf"^physics off {spin} */ spinner: steps/s x[0-9.]+, CPU per step "
                             r"x[0-9.]+", out, re.M), out
        assert "processes left running: 0" in out, out
        assert wait_for(lambda: not tagged(tag), 5.0), f"left behind: {tagged(tag)}"
    finally:
        for pid in tagged(tag):           # only this test's own processes, by PID
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_bad_option_is_one_line(procs):
    bench = procs.python(REPO / "benchmarks" / "lockstep.py", "--spin", "asyncio")
    assert bench.wait(timeout=30) == 2
    assert "invalid choice: 'asyncio'" in bench.stderr()
    assert "Traceback" not in bench.stderr()
