"""Start a node as a fork of `dct-sim run`, its imports already done.

Every node process spends ~0.45 s of CPU importing rclpy, numpy, scipy and its own modules
before it does anything, and `dct-sim run` starts six at once, on a machine that may have two
cores. :func:`preload` imports all of that once in `dct-sim run`; :func:`fork_node` then forks
each node, and the child runs the same ``main()`` as ``ros2 run dct_sim <node>`` (the console
script's entry point, from the installed metadata) without importing anything again.

The child is set up as the started executable would be: its own session and process group,
stdin from /dev/null, stdout and stderr to its log, only the descriptors 0-2, the child
environment, Python's default SIGINT/SIGTERM handling, ``sys.argv`` as the executable would see
it, a fresh ``random`` seed, and as its process title (``ps``, ``/proc/<pid>/cmdline``) the
console script (``dct-sim-plant``).

Forking is safe only before this process has created a DDS participant: the DDS library's
threads would not be in the child, and the locks they held would stay locked. `dct-sim run`
forks before it starts its status watcher, and never after :func:`mark_dds_used`.
"""
from __future__ import annotations

import importlib
import os
import signal
import sys
import time
from pathlib import Path
from typing import Callable, Mapping

# what the nodes import, at module level or while they construct (one missing is only slower)
PRELOAD = (
    "numpy", "scipy.linalg", "rclpy", "rclpy.node", "rclpy.executors", "rclpy.serialization",
    "rclpy.signals", "rclpy.qos", "rclpy.parameter", "rosgraph_msgs.msg", "dct_interfaces.msg",
    "mcap.writer", "setproctitle", "dct_sim.nodes.engine", "dct_sim.nodes.actuator",
    "dct_sim.nodes.plant", "dct_sim.nodes.tcu", "dct_sim.nodes.recorder", "dct_sim.nodes.sim_clock",
    "dct_sim.nodes.wire", "dct_sim.nodes.protocol", "dct_sim.nodes.validation",
    "dct_sim.physics.plant", "dct_sim.physics.engine", "dct_sim.physics.hydraulics",
    "dct_sim.physics.tcu", "dct_sim.bags.writer", "dct_sim.bags.salvage", "dct_sim.cosim",
)
CONSOLE_PREFIX = "dct-sim-"
_dds_used = False


def mark_dds_used() -> None:
    """This process has created a DDS participant: fork no node from it any more."""
    global _dds_used
    _dds_used = True


def fork_safe() -> bool:
    return not _dds_used and hasattr(os, "fork")


def entry_points() -> dict[str, str]:
    """node -> ``module:function`` of its console script ``dct-sim-<node>`` (setup.py's NODES,
    as installed)."""
    from importlib.metadata import entry_points as installed
    return {ep.name[len(CONSOLE_PREFIX):]: ep.value
            for ep in installed(group="console_scripts") if ep.name.startswith(CONSOLE_PREFIX)}


def preload(modules=PRELOAD) -> None:
    """Import what the nodes need (a module that fails to import is left to the node, which
    then reports it as it would when started as an executable)."""
    for name in modules:
        try:
            importlib.import_module(name)
        except Exception:   # noqa: BLE001
            pass


def fork_node(name: str, entry: str, argv: list[str], env: Mapping[str, str], log: Path,
              preexec: Callable[[], None] | None = None) -> int:
    """Fork a child that runs ``entry`` (``module:function``) as node ``name`` with ``argv``
    (``argv[0]`` the executable it stands for) and ``env``, output to ``log``; returns its pid.
    The child never returns here: it exits with the node's exit code."""
    module, func = entry.split(":")
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        devnull = os.open(os.devnull, os.O_RDONLY)
    except OSError:
        os.close(fd)
        raise
    sys.stdout.flush()      # else the child would write the parent's buffered text to its log
    sys.stderr.flush()
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        pid = os.fork()
    except BaseException:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        os.close(fd)
        os.close(devnull)
        raise
    if pid:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        os.close(fd)
        os.close(devnull)
        return pid
    code = 1
    try:
        os.setsid()
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.dup2(devnull, 0)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        _close_fds_from(3)
        sys.argv = [CONSOLE_PREFIX + name, *argv[1:]]
        _set_title(name, sys.argv)      # first: it needs the memory of argv and environ intact
        os.environ.clear()
        os.environ.update(env)
        import random
        random.seed()
        if preexec is not None:
            preexec()
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        main = getattr(importlib.import_module(module), func)
        try:
            result = main()
            code = result if isinstance(result, int) else 0
        except SystemExit as ex:
            code = ex.code if isinstance(ex.code, int) else (0 if ex.code is None else 1)
    except BaseException:   # noqa: BLE001 - into the log, as the executable would print it
        import traceback
        traceback.print_exc()
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def _set_title(name: str, argv: list[str]) -> None:
    """``ps`` shows the node: its console script as the command line (setproctitle; only the
    name, since rcl names the node's log file after it), ``dct-<node>`` as the 15-character
    name ``top`` shows."""
    try:
        import setproctitle
        setproctitle.setproctitle(argv[0])
    except ImportError:
        pass
    try:
        Path("/proc/self/comm").write_text(("dct-" + name)[:15])
    except OSError:
        pass


def _close_fds_from(lowest: int) -> None:
    """Close every inherited descriptor >= ``lowest`` (the parent's files, locks and pipes)."""
    try:
        fds = [int(f) for f in os.listdir("/proc/self/fd")]
    except OSError:
        fds = list(range(lowest, 1024))
    for f in fds:
        if f >= lowest:
            try:
                os.close(f)
            except OSError:
                pass


class ForkedChild:
    """What `dct-sim run` uses of :class:`subprocess.Popen`, for a forked node."""

    def __init__(self, pid: int):
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:        # reaped elsewhere: its code is lost
                self.returncode = 1
                return self.returncode
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        import subprocess
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(f"{CONSOLE_PREFIX}node pid {self.pid}", timeout)
            time.sleep(0.005)
        return self.returncode
