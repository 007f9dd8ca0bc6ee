"""One dct_sim lockstep participant spun by an rclpy executor instead of its own wait-set loop
(``Spinner`` / the recorder's loop): for ``benchmarks/lockstep.py --spin`` only.

    .venv/bin/python benchmarks/executor_node.py events|single NODE [--ros-args ...]

NODE is engine, actuator, plant, tcu or recorder. The node is the real one (same class, same
parameters, same raw subscriptions and messages); only its ``spin`` is replaced:

* ``events``: ``rclpy.experimental.EventsExecutor`` (C++), ``single``:
  ``rclpy.executors.SingleThreadedExecutor``;
* every raw subscription callback is re-bound so that the node gets the message info (the
  publisher's gid, which the nodes check against the run's roster): see :func:`bind` -- with
  ``events`` the info is made up (the kilted EventsExecutor cannot pass it), so that variant
  trusts every message;
* the executor spins with ``spin_once(timeout)`` in the shape of the nodes' own loops, which do
  their periodic work between waits (a participant: abandon a run whose master went silent; the
  recorder: drain, progress, chunk housekeeping, the stop request of a signal); the recorder
  keeps its batching (a wake-up waits ``batch_s``, then everything waiting is drained).
  Not ``executor.spin()``: in the kilted wheel (rclpy 9.1.2) ``EventsExecutor.spin()`` burns a
  whole core even with nothing to do, never runs a timer, and SIGINT/SIGTERM do not end it (the
  process must be killed); ``spin_once(timeout)`` waits, runs timers and returns;
* SIGINT/SIGTERM end the loop as they end the nodes' own (KeyboardInterrupt / Terminated between
  waits; the recorder's handler via ``keep_going``); ``lockstep.py`` kills by PID what is left.
"""
from __future__ import annotations

import importlib
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MECHANISMS = ("events", "single")
NODES = ("engine", "actuator", "plant", "tcu", "recorder")


def make_executor(kind: str, context):
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=context)


def bind(kind: str, sub, callback, sender) -> None:
    """Re-bind a raw subscription so that the executor calls ``callback(data, info)``.

    ``single``: a callback of exactly two parameters, so that the executor passes the message
    info (the nodes' own take ``(data, info=None)``, which an executor calls with the data only).
    ``events``: the kilted EventsExecutor fails on any callback that takes the info
    (``SystemError: null argument to internal routine`` in ``spin_once``, raw or not), so the
    callback gets the data only and the info is made up: ``sender()`` names the publisher the
    node expects (the run's producer of the topic, or its master): the roster checks pass
    without being able to catch an outsider."""
    if kind == "events":
        def made_up() -> dict:
            return {"publisher_gid": {"data": sender()}, "source_timestamp": time.time_ns(),
                    "publication_sequence_number": 0}
        sub.callback = lambda data: callback(data, made_up())
    else:
        sub.callback = lambda data, info: callback(data, info)


def participant_spin(kind: str):
    """``LockstepNode.spin`` on an executor, in the loop's shape (the master-lost check between
    waits)."""
    def spin(self) -> int:
        from dct_sim.nodes.common import IDLE_WAIT_S
        for sub in self.subscriptions:
            if sub.raw:
                bind(kind, sub, sub.callback,
                     lambda t=sub.topic_name: self._producers.get(t, self._master))
        executor = make_executor(kind, self.context)
        executor.add_node(self)
        spin_once = executor.spin_once
        self._beat()
        self._heartbeat.start()
        try:
            while True:
                if self._master_lost is not None:
                    self._abandon_if_master_lost()
                spin_once(timeout_sec=IDLE_WAIT_S)
        finally:
            self._heartbeat.stop()
            self.leave()
            executor.shutdown(timeout_sec=1.0)
    return spin


def recorder_spin(kind: str):
    """``Recorder.spin`` on an executor: the same batching and the same work per wake-up (the
    callback takes the message that woke it after ``batch_s``; then everything waiting is
    drained, progress reported, chunks kept moving)."""
    def spin(self, keep_going) -> None:
        def on_message(topic):
            def callback(data, info) -> None:
                if self.batch_s > 0:
                    time.sleep(self.batch_s)
                self._ingest(topic, data, info)
            return callback

        for topic, _, sub in self.subs:
            bind(kind, sub, on_message(topic),
                 lambda t=topic: self.producers.get(t, self.master) if self.lockstep else b"")
        executor = make_executor(kind, self.node.context)
        executor.add_node(self.node)
        spin_once = executor.spin_once
        try:
            while keep_going() and not self.done:
                spin_once(timeout_sec=0.1)
                self.tend()
        finally:
            executor.shutdown(timeout_sec=1.0)
    return spin


def main(argv: list[str]) -> int:
    if len(argv) < 2 or argv[0] not in MECHANISMS or argv[1] not in NODES:
        print(f"executor_node: error: usage: executor_node.py {'|'.join(MECHANISMS)} "
              f"{'|'.join(NODES)} [--ros-args ...] (got {' '.join(argv[:2]) or 'nothing'})",
              file=sys.stderr)
        return 2
    kind, name = argv[0], argv[1]
    if name == "recorder":
        from dct_sim.nodes import recorder
        recorder.Recorder.spin = recorder_spin(kind)
    else:
        from dct_sim.nodes import common
        common.LockstepNode.spin = participant_spin(kind)
    sys.argv = [name, *argv[2:]]
    return importlib.import_module(f"dct_sim.nodes.{name}").main() or 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
