"""Every command of README.md runs, as written, in a scratch directory (relative paths such as
bags/mean land there), in README order (plot and fft read the bags the run lines recorded).

What is taken from the README: every line of its ``sh`` code blocks and every inline code span
that starts with ``.venv/bin/dct-sim`` or ``ros2 run dct_sim``; ``./setup.sh && CMD`` is CMD.

* ``.venv/bin/dct-sim run ...``: run with ``--exchange-step 0.001`` added (the fast variant: 200
  lockstep steps instead of 2,000; every event of the scenario still happens); the quick
  start's bare ``.venv/bin/dct-sim run`` with ``--help`` (the next run line runs the same
  scenario in full);
* every other ``.venv/bin/dct-sim`` line: run exactly as written;
* ``ros2 run dct_sim dct-sim ARGS``: ros2cli has no wheels, so the file ``ros2 run`` executes,
  ``<prefix of dct_sim>/lib/dct_sim/dct-sim`` (``dct_sim.rosenv.node_executable``), is run with ARGS;
* ``ros2 run dct_sim <node>``: the node's ``lib/dct_sim/<node>`` must exist and be executable
  (started, a node waits for sim_clock: test_nodes.py runs them);
* the shell-only lines (``source``, ``cd``, ``colcon build``, ``pip install``, ``python -m pytest``)
  are not run here: no ROS install on this machine, and the test suite is what runs this test.
  They are listed, so a new kind of README line fails this test until it is handled.
"""
from __future__ import annotations

import re
import shlex
import subprocess
import time
from pathlib import Path

import pytest

from cli_support import run_cli
from conftest import REPO, VENV_BIN, no_traceback

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

README = REPO / "README.md"
NOT_RUN = ("source ", "cd ", "colcon build", "pip install", ".venv/bin/python -m pytest",
           "./setup.sh")


def readme_commands() -> list[str]:
    text = README.read_text()
    commands = []
    for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            line = re.sub(r"\s+#.*$", "", line).strip()
            if line:
                commands += [part.strip() for part in line.split("&&")]
    for span in re.findall(r"`([^`\n]+)`", re.sub(r"```.*?```", "", text, flags=re.S)):
        if span.startswith((".venv/bin/dct-sim", ".venv/lib/dct_sim/dct-sim", "ros2 run dct_sim")) \
                and "<" not in span \
                and span not in commands:
            commands.append(span)
    return commands


def test_readme_lists_the_commands_this_test_knows():
    cmds = readme_commands()
    dct = [c for c in cmds if c.startswith(".venv/bin/dct-sim ")]
    assert {c.split()[1] for c in dct} >= {"run", "plot", "fft", "eigen", "reference", "summary",
                                           "sweep", "doctor"}, dct
    assert "ros2 run dct_sim dct-sim doctor" in cmds
    unknown = [c for c in cmds if not c.startswith((".venv/bin/dct-sim", "ros2 run dct_sim",
                                                     ".venv/lib/dct_sim/", *NOT_RUN))]
    assert not unknown, f"README lines this test does not know how to run: {unknown}"


def _argv(cmd: str) -> tuple[list[str], str]:
    """(argv, how) for one README command."""
    from dct_sim.rosenv import node_executable
    words = shlex.split(cmd)
    if words[0] == ".venv/bin/dct-sim":
        argv = [str(VENV_BIN / "dct-sim"), *words[1:]]
        if words[1:] == ["run"]:
            # the quick start's bare run: the typical session's `run --engine mean ...` runs the
            # same scenario below; this one only shows its options (saves ~8 s of test time)
            return argv + ["--help"], "--help (the same run is done by the next run line)"
        if words[1] == "run" and "--exchange-step" not in words:
            return argv + ["--exchange-step", "0.001"], "fast variant (--exchange-step 0.001)"
        return argv, "as written"
    if words[0] == ".venv/lib/dct_sim/dct-sim":
        return [str(node_executable("dct-sim")), *words[1:]], "as written"
    if words[:3] == ["ros2", "run", "dct_sim"]:
        return [str(node_executable(words[3])), *words[4:]], "the file ros2 run executes"
    raise AssertionError(cmd)


def test_every_readme_command_runs(tmp_path):
    from dct_sim.rosenv import node_executable
    ran = []
    for cmd in readme_commands():
        if cmd.startswith(NOT_RUN):
            continue
        words = shlex.split(cmd)
        if words[:3] == ["ros2", "run", "dct_sim"] and words[3] != "dct-sim":
            exe = node_executable(words[3])                # a node: it is there, executable
            assert exe.is_file(), cmd
            ran.append((cmd, "executable present"))
            continue
        argv, how = _argv(cmd)
        t0 = time.monotonic()
        p = run_cli(argv, timeout=300, cwd=tmp_path)
        print(f"{time.monotonic() - t0:6.1f} s  {cmd}  ({how})")
        assert p.returncode == 0, f"{cmd} ({how}): exit {p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}"
        assert no_traceback([p.stdout, p.stderr]), cmd
        ran.append((cmd, how))
    names = {c.split()[1] for c, _ in ran if c.startswith(".venv/bin/dct-sim")}
    assert {"run", "plot", "fft", "eigen", "reference", "summary", "sweep"} <= names, ran
    # what the session's commands wrote, where the README says
    assert (tmp_path / "bags" / "mean" / "metadata.yaml").is_file()
    assert (tmp_path / "out" / "mean.json").is_file() and (tmp_path / "out" / "ref" / "summary.json").is_file()
    assert any((tmp_path / "out" / "figures").glob("*.png"))
    assert (tmp_path / "out" / "sweep" / "results.parquet").is_file()


def test_ros2_run_dct_sim_in_a_colcon_style_install(tmp_path):
    """`ros2 run dct_sim dct-sim` in a workspace: setup.py installed the way colcon's
    ament_python build does (egg_info, build, install --prefix with setup.cfg's script dir),
    lib/dct_sim/dct-sim runs the command line; and the wrapper setup.py generates for that path
    runs it too when it is the file there (no console script beside it, no <prefix>/bin)."""
    import os
    import sys
    build, prefix = tmp_path / "build", tmp_path / "install"
    build.mkdir()
    p = subprocess.run([sys.executable, "setup.py", "-q", "egg_info", "--egg-base", str(build),
                        "build", "--build-base", str(build / "build"), "install", "--prefix",
                        str(prefix), "--record", str(tmp_path / "record.txt"),
                        "--single-version-externally-managed"],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    site = next(prefix.glob("lib/python3*/site-packages"))
    env = {**os.environ, "PYTHONPATH": str(site)}
    lib = prefix / "lib" / "dct_sim"
    assert not (prefix / "bin" / "dct-sim").exists()        # colcon: scripts in lib/dct_sim
    for exe in (lib / "dct-sim", _as_wrapper(lib, tmp_path)):
        out = subprocess.run([str(exe), "--help"], cwd=tmp_path, env=env, capture_output=True,
                             text=True, timeout=60)
        assert out.returncode == 0 and "usage: dct-sim" in out.stdout, (exe, out.stderr)
        assert "summary" in out.stdout and "sweep" in out.stdout


def _as_wrapper(lib: Path, tmp_path: Path) -> Path:
    """A copy of the install's lib/dct_sim with setup.py's dct-sim wrapper as lib/dct_sim/dct-sim."""
    import shutil
    other = tmp_path / "other" / "lib" / "dct_sim"
    shutil.copytree(lib, other)
    shutil.copy(REPO / "build" / "ros2_run_wrappers" / "dct-sim", other / "dct-sim")
    assert "ros2 run dct_sim dct-sim" in (other / "dct-sim").read_text()
    return other / "dct-sim"
