"""Shared test fixtures: a private ROS domain for the session, child processes that are always
cleaned up, and an in-process rclpy observer.

* At start-up (``pytest_configure``, before any test module is imported) this session takes a
  free ``ROS_DOMAIN_ID`` (:func:`dct_sim.rosenv.pick_quiet_domain_id`: a lock file per id, so two
  suites running at once get different ids, and no domain where other DDS participants run), sets it in ``os.environ`` together with
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (forced: tests never talk beyond this machine) and an
  ``AMENT_PREFIX_PATH`` that includes this venv. Every child process inherits them.
* ``procs`` (and ``module_procs``): start child processes, each in its own process group, and
  at teardown stop every group they started (SIGINT, then SIGTERM, then SIGKILL), also when the
  test failed. Only the processes started here are ever signalled.
* ``ros_observer``: an rclpy node in this process, on its own context, for waiting on the graph
  or on messages.
"""
from __future__ import annotations

import atexit
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import pytest

from dct_sim import rosenv

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent

_session: dict = {}


def pytest_configure(config: pytest.Config) -> None:
    _session["config"] = config
    if "domain_id" in _session:
        return
    domain_id = rosenv.pick_quiet_domain_id()      # a free lock and no DDS participant on it
    _session["domain_id"] = domain_id
    os.environ.update(rosenv.ros_child_env(domain_id=domain_id))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_STATIC_PEERS", None)   # no unicast peers beyond this machine either


def pytest_unconfigure(config: pytest.Config) -> None:
    domain_id = _session.pop("domain_id", None)
    if domain_id is not None:
        rosenv.release_domain_id(domain_id)
    if _session.get("hung_observers"):       # see RosObserver.close
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(int(_session.get("exitstatus", 1)) or 1)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _session["exitstatus"] = exitstatus


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """A failure is printed when it happens, not only at the end: a session that CI stops at
    its time limit still shows what failed before."""
    if report.failed and os.environ.get("CI"):
        config = _session.get("config")
        reporter = config.pluginmanager.get_plugin("terminalreporter") if config else None
        if reporter is not None:
            reporter.write_line("")
            reporter.write_line(f"FAILED ({report.when}) {report.nodeid}:")
            reporter.write_line(report.longreprtext[-6000:])


def pytest_report_header(config: pytest.Config) -> str:
    return (f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} (private to this session), "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}")


@pytest.fixture(scope="session")
def ros_domain_id() -> int:
    """The session's private ROS_DOMAIN_ID (already in os.environ)."""
    assert os.environ.get("ROS_DOMAIN_ID") == str(_session["domain_id"])
    assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
    return _session["domain_id"]


# --------------------------------------------------------------------------------------------
# child processes

class Child:
    """A child process started in a new process group (``pgid == pid``).

    The leader is not reaped until :meth:`ChildProcesses.cleanup` has signalled its group, so its
    pid (and process group id) cannot be reused by an unrelated process meanwhile.
    """

    def __init__(self, popen: subprocess.Popen, argv: Sequence[str], out: Path, err: Path):
        self.popen, self.argv, self.stdout_path, self.stderr_path = popen, list(argv), out, err
        self.pid = popen.pid
        self.started = time.monotonic()
        self._status: int | None = None

    # --- state without reaping
    def returncode(self) -> int | None:
        """Exit code (negative: killed by that signal), or None while running. Does not reap."""
        if self._status is None:
            try:
                info = os.waitid(os.P_PID, self.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT)
            except ChildProcessError:   # already reaped
                self._status = self.popen.returncode if self.popen.returncode is not None else -1
                return self._status
            if info is None or info.si_pid == 0:
                return None
            self._status = (info.si_status if info.si_code == os.CLD_EXITED
                            else -info.si_status)
        return self._status

    def running(self) -> bool:
        return self.returncode() is None

    def wait(self, timeout: float) -> int | None:
        """Wait up to ``timeout`` s for the leader to exit; its exit code or None."""
        deadline = time.monotonic() + timeout
        while True:
            code = self.returncode()
            if code is not None or time.monotonic() >= deadline:
                return code
            time.sleep(0.01)

    def signal_group(self, sig: int) -> None:
        """Send ``sig`` to this child's process group (harmless if it is gone)."""
        if self.popen.returncode is not None:   # reaped: the id may belong to someone else now
            return
        try:
            os.killpg(self.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def stop(self, sig: int = signal.SIGINT, timeout: float = 5.0) -> int | None:
        """Send ``sig`` to the group and wait up to ``timeout`` s for the leader to exit."""
        self.signal_group(sig)
        return self.wait(timeout)

    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace")

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def describe(self) -> str:
        return (f"{' '.join(self.argv)} (pid {self.pid}, exit {self.returncode()})\n"
                f"--- stdout ---\n{self.stdout()[-3000:]}\n--- stderr ---\n{self.stderr()[-3000:]}")


_all_groups: set[int] = set()   # for the atexit safety net only


class ChildProcesses:
    """Starts children in their own process groups and always stops them (see module doc)."""

    #: teardown: each signal in turn, with the seconds the group leader gets to exit after it
    STOP_SEQUENCE = ((signal.SIGINT, 3.0), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0))

    def __init__(self, log_dir: Path):
        self.log_dir = log_dir
        self.children: list[Child] = []
        self.stop_sequence = self.STOP_SEQUENCE

    def start(self, argv: Sequence[str | os.PathLike], *, env: Mapping[str, str] | None = None,
              extra_env: Mapping[str, str] | None = None, cwd: str | os.PathLike | None = None,
              name: str | None = None) -> Child:
        """Start ``argv`` with :func:`rosenv.ros_child_env` of ``env`` (default os.environ)."""
        argv = [os.fspath(a) for a in argv]
        child_env = rosenv.ros_child_env(env)
        if extra_env:
            child_env.update(extra_env)
        n = len(self.children)
        stem = f"{n:02d}-{name or Path(argv[0]).name}"
        self.log_dir.mkdir(parents=True, exist_ok=True)
        out, err = self.log_dir / f"{stem}.out", self.log_dir / f"{stem}.err"
        with open(out, "wb") as fo, open(err, "wb") as fe:
            popen = subprocess.Popen(argv, env=child_env, cwd=cwd, stdin=subprocess.DEVNULL,
                                     stdout=fo, stderr=fe, start_new_session=True)
        child = Child(popen, argv, out, err)
        self.children.append(child)
        _all_groups.add(child.pid)
        return child

    def python(self, *args: str | os.PathLike, **kwargs) -> Child:
        """Start this venv's Python with ``args``."""
        return self.start([sys.executable, *args], **kwargs)

    def cleanup(self) -> list[str]:
        """Stop every group started here; returns a note for each that needed more than SIGINT."""
        notes = []
        for child in self.children:
            if child.running():
                for sig, grace in self.stop_sequence:
                    child.signal_group(sig)
                    if child.wait(grace) is not None:
                        break
                    notes.append(f"{child.argv[0]} (pid {child.pid}) ignored {sig.name}")
            # stragglers of the group (grandchildren) whatever the leader did
            child.signal_group(signal.SIGKILL)
            try:
                child.popen.wait(timeout=5)
            except subprocess.TimeoutExpired:
                notes.append(f"{child.argv[0]} (pid {child.pid}) could not be reaped")
            _all_groups.discard(child.pid)
        self.children.clear()
        return notes


@atexit.register
def _kill_leftover_groups() -> None:   # only if a teardown could not run (e.g. pytest crashed)
    for pgid in list(_all_groups):
        try:
            os.killpg(pgid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


@pytest.fixture
def procs(tmp_path: Path):
    """Start child processes; all are stopped at teardown, also when the test fails."""
    manager = ChildProcesses(tmp_path / "procs")
    try:
        yield manager
    finally:
        manager.cleanup()


@pytest.fixture(scope="module")
def module_procs(tmp_path_factory: pytest.TempPathFactory):
    """As ``procs``, for module-scoped fixtures."""
    manager = ChildProcesses(tmp_path_factory.mktemp("module_procs"))
    try:
        yield manager
    finally:
        manager.cleanup()


# --------------------------------------------------------------------------------------------
# in-process rclpy

class RosObserver:
    """An rclpy node on a private context, spun on demand."""

    def __init__(self, name: str):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context, start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate: Callable[[], bool], timeout: float, step: float = 0.05) -> bool:
        deadline = time.monotonic() + timeout
        while True:
            if predicate():
                return True
            if time.monotonic() >= deadline:
                return False
            self.executor.spin_once(timeout_sec=step)

    def node_names(self) -> set[str]:
        """Fully qualified names of the other nodes in the graph."""
        me = self.node.get_fully_qualified_name()
        names = {(ns.rstrip("/") + "/" + n) for n, ns in self.node.get_node_names_and_namespaces()}
        return names - {me}

    def close(self, timeout_s: float = 20.0) -> None:
        """Destroy the node and shut its context down, in at most ``timeout_s``. Fast DDS can
        deadlock inside this process (two of its threads waiting for each other's mutex when a
        remote writer goes away while a participant announcement is due: eProsima/Fast-DDS
        #6502, seen once in CI here); a teardown that waited for it would hang the suite until
        CI's limit. Then the observer is left as it is, the session says so and ends with
        os._exit (the interpreter's exit would wait for the same threads)."""
        import threading

        import rclpy

        def close_now():
            try:
                self.executor.shutdown(timeout_sec=1.0)
                self.node.destroy_node()
            finally:
                if self.context.ok():
                    rclpy.shutdown(context=self.context)
        closer = threading.Thread(target=close_now, name="observer-close", daemon=True)
        closer.start()
        closer.join(timeout_s)
        if closer.is_alive():
            _session.setdefault("hung_observers", []).append(self.node.get_name())
            raise RuntimeError(
                f"ROS observer {self.node.get_name()} did not close within {timeout_s:g} s: the "
                "DDS library in the test process is deadlocked (eProsima/Fast-DDS#6502); the "
                "session ends at once after its summary")


@pytest.fixture(scope="module")
def ros_observer(ros_domain_id: int):
    observer = RosObserver(f"dct_test_observer_{os.getpid()}")
    try:
        yield observer
    finally:
        observer.close()


def wait_for(predicate: Callable[[], bool], timeout: float, step: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() >= deadline:
            return False
        time.sleep(step)
    return True


def no_traceback(texts: Iterable[str]) -> bool:
    return not any("Traceback (most recent call last)" in t for t in texts)
