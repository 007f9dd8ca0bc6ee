"""Several dct_sim nodes in one process, the way a ROS 2 component container runs components:

    ros2 run dct_sim container engine actuator plant tcu recorder sim_clock --ros-args ...

Each is its own rclpy Node (its own name, parameters and topics: ``ros2 node list`` shows them
all) on the one context of the process, so they share one DDS participant and Fast DDS delivers
their messages to each other inside the process. Each node spins its own loop in a thread of its
own (sim_clock in the main thread, which takes SIGINT/SIGTERM as the standalone sim_clock does);
the physics kernels release the GIL while they compute. Parameters go to one node by name with a
parameters file (``--ros-args --params-file FILE``, a section per node name); ``-p name:=value``
applies to every node of the process, as with any ROS 2 container.

The container ends when sim_clock's run is over and the recorder has closed its bag (or, without
sim_clock, on SIGINT/SIGTERM, exit 0 as each node on its own); its exit code is sim_clock's (else
the first non-zero of the others). A node that fails is named in one line and ends the container.
"""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
import time

#: the nodes a container can hold: name -> (module, node class)
COMPOSABLE = {
    "engine": ("dct_sim.nodes.engine", "EngineNode"),
    "actuator": ("dct_sim.nodes.actuator", "ActuatorNode"),
    "plant": ("dct_sim.nodes.plant", "PlantNode"),
    "tcu": ("dct_sim.nodes.tcu", "TcuNode"),
    "recorder": ("dct_sim.nodes.recorder", "RecorderNode"),
    "sim_clock": ("dct_sim.nodes.sim_clock", "SimClock"),
}
RECORDER_CLOSE_S = 15.0     # after sim_clock's end, how long the recorder may take to close its bag
JOIN_S = 2.0                # after shutdown, how long each node's thread may take to end


def parse_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """(node names, the ROS arguments for rclpy: the program name and --ros-args ...)."""
    ours, ros = argv[1:], []
    if "--ros-args" in ours:
        i = ours.index("--ros-args")
        ours, ros = ours[:i], ours[i:]
    ap = argparse.ArgumentParser(
        prog="container", description=__doc__.split("\n\n")[0].rstrip(":"),
        epilog="nodes: " + ", ".join(COMPOSABLE) + ". ROS arguments follow --ros-args.")
    ap.add_argument("nodes", nargs="+", metavar="NODE", help="the nodes to run, each once")
    names = ap.parse_args(ours).nodes
    unknown = [n for n in names if n not in COMPOSABLE]
    if unknown:
        ap.error(f"unknown node {unknown[0]!r} (expected one of {', '.join(COMPOSABLE)})")
    if len(set(names)) != len(names):
        ap.error("each node may be named once")
    return names, [argv[0]] + ros


def _stopping() -> bool:
    from dct_sim.nodes.common import stopping
    return stopping()


class _Group:
    """The lockstep participants of the container, spun together on one thread
    (common.spin_together): it stands in for them as one member."""

    def __init__(self, members: list):
        self.members = members
        self.name = "+".join(m.name for m in members)

    def spin(self) -> int:
        from dct_sim.nodes.common import spin_together
        spin_together([m.node for m in self.members])
        return 0

    def destroy_node(self) -> None:
        for m in self.members:
            m.node.destroy_node()


class _Member:
    """One node of the container and the thread that spins it."""

    def __init__(self, name: str, node):
        self.name, self.node = name, node
        self.code: int | None = None
        self.error: str | None = None
        self.thread: threading.Thread | None = None

    def spin(self, context) -> None:
        from rclpy.executors import ExternalShutdownException
        from dct_sim.nodes.common import Terminated
        try:
            self.code = int(self.node.spin() or 0)
        except (ExternalShutdownException, KeyboardInterrupt, Terminated):
            self.code = getattr(self.node, "interrupted_code", 0)
        except Exception as err:  # noqa: BLE001 - named in one line, and the container ends
            if context.ok() and not _stopping():
                self.error = f"{type(err).__name__}: {err}"
                self.code = 1
                print(f"container: {self.name} failed: {self.error}", file=sys.stderr,
                      flush=True)
                if threading.current_thread() is not threading.main_thread():
                    os.kill(os.getpid(), signal.SIGTERM)   # sim_clock, in the main thread, stops
            else:                 # the context was shut down under it: the container is ending
                self.code = 0

    def start(self, context) -> None:
        self.thread = threading.Thread(target=self.spin, args=(context,), name=self.name,
                                       daemon=True)
        self.thread.start()

    def alive(self) -> bool:
        return self.thread is not None and self.thread.is_alive()


def _construct(names: list[str]) -> list[_Member]:
    """The nodes, built in order; the lockstep participants among them become one member
    spun on one thread (sim_clock, the recorder and a free-running TCU keep their own)."""
    from dct_sim.nodes.common import LockstepNode
    members, together = [], []
    for name in names:
        module, cls = COMPOSABLE[name]
        node = getattr(importlib.import_module(module), cls)()
        if isinstance(node, LockstepNode) and getattr(node, "lockstep", True):
            together.append(_Member(name, node))
        else:
            members.append(_Member(name, node))
    if together:
        members.insert(0, _Member("+".join(m.name for m in together), _Group(together)))
    return members


def _wait(members: list[_Member], until: float | None, clock_done: bool) -> None:
    """Until every thread ended, one failed, the deadline passed or (sim_clock done) the
    recorder closed its bag."""
    while until is None or time.monotonic() < until:
        if any(m.error for m in members):
            return
        waiting = [m for m in members if m.alive() and (not clock_done or m.name == "recorder")]
        if not waiting:
            return
        waiting[0].thread.join(0.05)


class _Signals:
    """SIGINT raises KeyboardInterrupt and SIGTERM Terminated in the main thread (as sim_clock's
    own_signals), except while the nodes are being built: then the signal waits until they are
    (raised inside rclpy's constructors it left half-made objects). A mask is not enough here:
    the DDS library's threads, started before, would take the signal for the main thread."""

    def __init__(self):
        self.building = True
        self.pending: int | None = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum, frame):
        if self.building:
            self.pending = self.pending or signum
            return
        self._raise(signum)

    @staticmethod
    def _raise(signum):
        from dct_sim.nodes.common import Terminated
        raise KeyboardInterrupt() if signum == signal.SIGINT else Terminated()

    def built(self) -> None:
        self.building = False
        if self.pending is not None:
            self._raise(self.pending)

    @staticmethod
    def ignore() -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)


def main(argv: list[str] | None = None) -> int:
    names, ros_argv = parse_args(list(sys.argv if argv is None else argv))
    from dct_sim.nodes.common import Terminated, report_crashes
    from dct_sim.rosenv import apply_dds_defaults
    apply_dds_defaults(os.environ)
    report_crashes()
    signals = _Signals()
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from dct_sim.nodes.recorder import setup_errors
    from dct_sim.schema import ConfigError
    try:
        rclpy.init(args=ros_argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as err:  # noqa: BLE001 - rcl could not parse the command line
        print(f"container: error: bad ROS arguments ({str(err).splitlines()[0]})",
              file=sys.stderr, flush=True)
        return 2
    context = rclpy.get_default_context()
    members: list[_Member] = []
    code = 0
    try:
        try:
            members = _construct(names)
        except (ConfigError, *setup_errors()) as err:
            print(f"container: error: {err}", file=sys.stderr, flush=True)
            return 2
        clock = next((m for m in members if m.name == "sim_clock"), None)
        try:
            signals.built()
            for m in members:
                if m is not clock:
                    m.start(context)
            if clock is not None:
                clock.spin(context)                   # SIGINT/SIGTERM: it stops the run
                _wait(members, time.monotonic() + RECORDER_CLOSE_S, clock_done=True)
            else:
                _wait(members, None, clock_done=False)
        except (KeyboardInterrupt, Terminated):
            code = 0              # as the nodes on their own: SIGINT/SIGTERM ends them cleanly
        if any(m.error for m in members):
            code = 1                                  # named when it happened
        elif clock is not None and clock.code is not None:
            code = clock.code
        elif code == 0:
            code = next((m.code for m in members if m.code), 0) or 0
    finally:
        signals.ignore()
        _stop(members)
        try:
            rclpy.try_shutdown()
        except Exception:  # noqa: BLE001
            pass
    return int(code)


def _stop(members: list[_Member]) -> None:
    """End every node's loop (not the context under their waits), then destroy the nodes."""
    from dct_sim.nodes.common import stop_spinning
    stop_spinning()
    for m in members:
        if m.thread is not None:
            m.thread.join(JOIN_S)
    for m in members:
        if not m.alive():
            try:
                m.node.destroy_node()
            except Exception:  # noqa: BLE001 - already gone
                pass


if __name__ == "__main__":
    sys.exit(main())
