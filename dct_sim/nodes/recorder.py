"""`recorder` node: records the simulation's topics, serialized, into a rosbag2 MCAP bag.

    ros2 run dct_sim recorder --ros-args -p bag_path:=bags/run1 -p lockstep:=true

Parameters (all optional):

``bag_path`` (string)        bag directory to create; must not exist. Default
                             ``bags/run_<UTC date_time>``. Its last component names the file
                             (``<name>_0.mcap``), as with rosbag2.
``topics`` (string[])        topics to record; default /clock, the four lockstep data topics and
                             /dct/run/status. Types come from dct_sim.topics.
``lockstep`` (bool)          take part in the lockstep (default true): send LockstepAck JOIN
                             (participant "recorder") every ``join_period_s`` until the first
                             tick, and acknowledge tick k only once every expected topic's
                             message stamped k is held, so that nothing is lost.
``expected_topics`` (string[])  topics that must have their step-k message before the ack;
                             default: the lockstep data topics among ``topics``. ``['']`` = none.
``compression`` (string)     zstd (default), lz4 or none: MCAP chunk compression.
``chunk_size`` (int)         bytes of messages per chunk (default 1 MiB).
``max_chunk_age_s`` (double) a chunk is written at the latest this long after its first
                             message (default 1.0), which bounds what a crash can lose.
``after_final`` (string)     ``exit`` (default): after acknowledging the tick with ``final`` set,
                             keep recording until /dct/run/status reports the run DONE or FAILED
                             (or ``final_linger_s`` passes), close the bag and exit 0.
                             ``continue``: close the bag and start ``<bag_path>_2``, ``_3``, ...
                             for the next run.
``final_linger_s`` (double)  see ``after_final`` (default 1.0).
``join_period_s`` (double)   JOIN period while waiting (default 0.2).
``queue_depth`` (int)        depth of the recorder's own subscription queues (default 2000;
                             keep_last, reliable, the topic's durability). Deeper than the
                             publishers' 100 so that a pause of the recorder (chunk compression,
                             a slow disk) does not drop messages in a free-running simulation.
                             The offered QoS written to the bag is the publishers' profile.

Log times in the bag are the messages' own stamps (simulated time: ``header.stamp``; /clock
its value), as rosbag2 records with ``use_sim_time``; publish times are the DDS source
timestamps (wall clock). The sequence field holds the publisher's sequence number.

SIGINT/SIGTERM: the bag is finalized (summary, index, metadata.yaml) and the node exits 0 within
about a second. After SIGKILL every completed chunk can still be read (dct_sim.bags.reader).
"""
from __future__ import annotations

import signal
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from dct_sim import topics as T
from dct_sim.nodes.common import shutdown_node
from dct_sim.bags import cdr

PARTICIPANT = "recorder"
STATE_DONE = 2
STATE_FAILED = 3
KIND_JOIN, KIND_ACK, KIND_LEAVE = 0, 1, 2
DRAIN_BATCH = 2000        # messages taken per drain pass before timers and ticks get a turn


def default_bag_path() -> str:
    return str(Path("bags") / datetime.now(timezone.utc).strftime("run_%Y%m%d_%H%M%S"))


class Recorder:
    """The recorder: one rclpy node, one bag writer at a time."""

    def __init__(self, node, bag_path: str, topics: list[str], lockstep: bool,
                 expected_topics: list[str], compression: str = "zstd",
                 chunk_size: int = 1 << 20, max_chunk_age_s: float = 1.0,
                 after_final: str = "exit", final_linger_s: float = 1.0,
                 join_period_s: float = 0.2, queue_depth: int = 2000):
        from dct_interfaces.msg import LockstepAck

        self.node = node
        self.log = node.get_logger()
        unknown = [t for t in topics if t not in T.TOPIC_TYPES]
        if unknown:
            raise ValueError(f"unknown topics {unknown} (known: {', '.join(T.ALL_TOPICS)})")
        if after_final not in ("exit", "continue"):
            raise ValueError(f"after_final must be exit or continue, not {after_final!r}")
        self.topics = list(dict.fromkeys(topics))
        self.lockstep = lockstep
        self.expected = frozenset(t for t in expected_topics if t in self.topics)
        missing = [t for t in expected_topics if t not in self.topics]
        if missing:
            raise ValueError(f"expected_topics {missing} are not recorded (add them to topics)")
        self.compression = compression
        self.chunk_size = chunk_size
        self.max_chunk_age_s = max_chunk_age_s
        self.after_final = after_final
        self.final_linger_s = final_linger_s
        self.join_period_s = join_period_s
        self.base_path = bag_path
        self.bag_index = 1
        self.writer = None
        self.ids: dict[str, int] = {}
        self._open_bag(bag_path)

        self._ack_cls = LockstepAck
        self.ack_pub = node.create_publisher(LockstepAck, T.LOCKSTEP_ACK, T.qos_for(T.LOCKSTEP_ACK))
        # raw subscriptions: bytes in, bytes out
        self.subs = []
        listen = list(self.topics)
        if lockstep and T.LOCKSTEP_TICK not in listen:
            listen.append(T.LOCKSTEP_TICK)
        if T.RUN_STATUS not in listen:
            listen.append(T.RUN_STATUS)
        for topic in listen:
            cls = T.message_class(topic)
            spec = T.qos_spec(topic)
            qos = T.QosSpec(spec.reliability, spec.durability, "keep_last",
                            max(spec.depth, int(queue_depth))).to_profile()
            sub = node.create_subscription(
                cls, topic, self._make_callback(topic), qos, raw=True)
            self.subs.append((topic, cls, sub))
        # lockstep bookkeeping
        self.run_id: int | None = None
        self.have: dict[tuple[int, int], set[str]] = {}
        self.pending: dict[tuple[int, int], tuple[bool, int]] = {}  # unacked tick -> (final, stamp)
        self.acked = 0
        self.last_acked_step = -1         # in self.run_id; steps are acknowledged in order
        self.tick_step, self.tick_h = -1, 0.0    # the last tick of self.run_id
        self.finished_runs: set[int] = set()   # their late ticks are ignored
        self._last_tick = 0.0
        self.final_acked_at: float | None = None
        self.final_run: int | None = None
        self.done = False           # finished (after_final=exit): main loop ends
        self.waiting = True
        self._finish_requested = False
        self._last_join = 0.0
        self.received = 0
        self.log.info(f"recording {', '.join(self.topics)} to {self.writer.path} "
                      f"({compression}); lockstep {'on' if lockstep else 'off'}"
                      + (f", waiting for {', '.join(sorted(self.expected))} each step"
                         if lockstep and self.expected else ""))

    # -- bag ----------------------------------------------------------------------------------
    def _open_bag(self, path: str) -> None:
        from dct_sim.bags.writer import BagWriter
        self.writer = BagWriter(path, compression=self.compression, chunk_size=self.chunk_size,
                                max_chunk_age_s=self.max_chunk_age_s,
                                custom_data={"recorder_topics": ",".join(self.topics)})
        self.ids = {t: self.writer.add_topic(t, T.TOPIC_TYPES[t], [T.qos_spec(t)])
                    for t in self.topics}
        self.last_clock_ns = 0

    def close_bag(self) -> None:
        if self.writer is not None and not self.writer.closed:
            meta = self.writer.close()
            self.log.info(f"bag {self.writer.path} closed: {meta.message_count} messages, "
                          f"{self.writer.chunks_written} chunks")

    # -- messages -----------------------------------------------------------------------------
    def _make_callback(self, topic: str):
        def callback(data, info=None):
            self._ingest(topic, data, info)
            self.drain()
        return callback

    def drain(self) -> int:
        """Take every message waiting on any subscription (much faster than one per wakeup)."""
        total = 0
        while total < DRAIN_BATCH * 10:
            got = 0
            for topic, cls, sub in self.subs:
                handle = sub.handle
                for _ in range(DRAIN_BATCH):
                    with handle:
                        taken = handle.take_message(cls, True)
                    if taken is None:
                        break
                    self._ingest(topic, taken[0], taken[1])
                    got += 1
            total += got
            if not got:
                break
        return total

    def _ingest(self, topic: str, data: bytes, info) -> None:
        self.received += 1
        cid = self.ids.get(topic)
        prefix = None
        if topic == T.CLOCK:
            try:
                stamp = cdr.stamp_ns(data)
            except cdr.CdrError:
                stamp = self.last_clock_ns
            self.last_clock_ns = max(self.last_clock_ns, stamp)
        elif topic == T.LOCKSTEP_TICK:
            try:
                tick = cdr.lockstep_tick(data)
            except cdr.CdrError as err:
                self.log.warning(f"malformed tick ignored: {err}")
                return
            stamp = tick.stamp_ns
            if cid is not None:
                self._write(cid, stamp, data, info)
            self._on_tick(tick)
            return
        else:
            try:
                prefix = cdr.stamped_prefix(data)
                stamp = prefix.stamp_ns
            except cdr.CdrError:
                stamp = self.last_clock_ns
        if topic == T.RUN_STATUS:
            self._on_status(data)
        if cid is not None:
            self._write(cid, stamp, data, info)
        if prefix is not None and topic in self.expected and self._admissible(topic, data, prefix):
            key = (prefix.run_id, prefix.step)
            got = self.have.get(key)
            if got is None:
                got = self.have[key] = set()
            got.add(topic)
            if key in self.pending and got >= self.expected:
                self._ack(key)

    def _admissible(self, topic: str, data: bytes, prefix) -> bool:
        """Would the nodes take this message as an input of its step? Only then does it count
        towards the recorder's ACK, so that a foreign node's bad or out-of-step message (which
        is recorded all the same) never stands in for the real one: the current or next step
        of the current run (or step 0 of a new run), stamp t_k, valid values
        (dct_sim.nodes.validation; decoded only here, in lockstep, a few messages a step)."""
        if not self.lockstep:
            return True
        run, step = prefix.run_id, prefix.step
        if run in self.finished_runs:
            return False
        if run == self.run_id:
            if not 0 <= step - self.tick_step <= 1:
                return False
            h = self.tick_h
        elif step == 0:
            h = 0.0                       # a new run's first step: stamp 0 exactly
        else:
            return False
        from dct_sim.nodes.validation import stamp_ns_problem, value_problem
        if stamp_ns_problem(prefix.stamp_ns, step, h) is not None:
            return False
        from rclpy.serialization import deserialize_message
        try:
            msg = deserialize_message(data, T.message_class(topic))
        except Exception:   # noqa: BLE001 - undecodable: not an input anyone would take
            return False
        return value_problem(topic, msg) is None

    def _write(self, cid: int, stamp: int, data: bytes, info) -> None:
        if self.writer is None or self.writer.closed:
            return
        pub_ns = seq = 0
        if info:
            pub_ns = info.get("source_timestamp", 0) or 0
            seq = info.get("publication_sequence_number", 0) or 0
        self.writer.write(cid, stamp, data, pub_ns or stamp, seq)

    # -- lockstep -----------------------------------------------------------------------------
    def _on_tick(self, tick: cdr.TickFields) -> None:
        if not self.lockstep or tick.run_id in self.finished_runs:
            return
        if self.run_id is not None and tick.run_id != self.run_id:
            if self.final_run == self.run_id or self.final_acked_at is not None:
                self._finish_run()
                if self.done:
                    return
            # a new run: forget the old run's bookkeeping
            self.have = {k: v for k, v in self.have.items() if k[0] == tick.run_id}
            self.pending.clear()
            self.last_acked_step = -1
        self.run_id = tick.run_id
        self.tick_step, self.tick_h = tick.step, tick.macro_step_s
        self.waiting = False
        self._last_tick = time.monotonic()
        key = (tick.run_id, tick.step)
        self.pending[key] = (tick.final, tick.stamp_ns)
        # a tick repeated for a step already acknowledged (sim_clock re-sends the last step with
        # ``final`` when the end is known only after it): its messages are held, ack again
        if tick.step <= self.last_acked_step or self.have.get(key, set()) >= self.expected:
            self._ack(key)

    def _ack(self, key: tuple[int, int]) -> None:
        final, stamp = self.pending.pop(key, (False, 0))
        self.have.pop(key, None)
        msg = self._ack_cls()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        msg.run_id = key[0]
        msg.step = key[1]
        msg.participant = PARTICIPANT
        msg.kind = KIND_ACK
        msg.lockstep = True
        self.ack_pub.publish(msg)
        self.acked += 1
        if key[0] == self.run_id:
            self.last_acked_step = max(self.last_acked_step, key[1])
        if final:
            self.final_run = key[0]
            self.final_acked_at = time.monotonic()
            self.writer.flush()

    def _on_status(self, data: bytes) -> None:
        try:
            st = cdr.run_status(data)
        except cdr.CdrError:
            return
        if st.state in (STATE_DONE, STATE_FAILED) and self.final_run == st.run_id \
                and self.final_acked_at is not None:
            # record this status message first (the caller writes it), then finish
            self._finish_requested = True
        elif st.state == STATE_FAILED and self.lockstep and st.run_id == self.run_id \
                and self.final_run != st.run_id and st.run_id not in self.finished_runs:
            # the run failed mid-way (a dead or failing participant): every completed step is
            # on file; keep recording for final_linger_s (sim_clock's own FAILED status comes
            # after a participant's), then close the bag as after a final tick
            self.final_run = st.run_id
            self.final_acked_at = time.monotonic()
            self.writer.flush()

    def _finish_run(self) -> None:
        if self.run_id is not None:
            self.finished_runs.add(self.run_id)
        self.final_acked_at = None
        self._finish_requested = False
        if self.after_final == "exit":
            self.close_bag()
            self.done = True
            return
        self.close_bag()
        self.bag_index += 1
        self._open_bag(f"{self.base_path}_{self.bag_index}")
        self.have.clear()
        self.pending.clear()
        self.last_acked_step = -1
        self.run_id = None
        self.final_run = None
        self.waiting = True
        self.log.info(f"next run goes to {self.writer.path}")

    def send(self, kind: int) -> None:
        msg = self._ack_cls()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.run_id = self.run_id or 0
        msg.participant = PARTICIPANT
        msg.kind = kind
        msg.lockstep = self.lockstep
        self.ack_pub.publish(msg)

    def housekeeping(self) -> None:
        """Called from the main loop between executor wakeups."""
        now = time.monotonic()
        # JOIN while waiting for a run, and as a heartbeat inside a run whenever no tick came
        # for a JOIN period (sim_clock tells a dead participant from one waiting for inputs)
        if (self.waiting or now - self._last_tick >= self.join_period_s) \
                and now - self._last_join >= self.join_period_s and not self.done:
            self._last_join = now
            self.send(KIND_JOIN)
        if self.writer is not None and not self.writer.closed:
            self.writer.poll()
        if self.final_acked_at is not None and (
                getattr(self, "_finish_requested", False)
                or now - self.final_acked_at >= self.final_linger_s):
            self.drain()
            self._finish_run()


def _string_list(value) -> list[str]:
    return [str(v) for v in (value or []) if str(v).strip()]


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from dct_sim.cli import default_ros_environment
    default_ros_environment()
    argv = list(sys.argv if argv is None else argv)
    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    rec = None
    rc = 0
    try:
        node = rclpy.create_node("recorder")
        try:
            # every parameter checked (type, range, finite) and no unknown override: a bad one
            # is one line and exit 2, like the other nodes (dct_sim.ros_params.node_parameter)
            from dct_sim.ros_params import node_parameter, unknown_overrides
            from dct_sim.schema import ConfigError

            def p(name, default, expected, check=None):
                return node_parameter(node, name, default, expected, check)
            strings = "a list of topic names"
            bag_path = p("bag_path", "", "a bag directory path (or empty: the default)") \
                or default_bag_path()
            topics = _string_list(p("topics", list(T.DEFAULT_RECORDED_TOPICS), strings,
                                    lambda v: all(isinstance(x, str) for x in v)))
            lockstep = p("lockstep", True, "true or false")
            exp_param = p("expected_topics", ["auto"], strings + " (or ['auto'])",
                          lambda v: all(isinstance(x, str) for x in v))
            expected = ([t for t in T.LOCKSTEP_DATA_TOPICS if t in topics]
                        if list(exp_param) == ["auto"] else _string_list(exp_param))
            positive = "a positive number"
            options = dict(
                compression=p("compression", "zstd", "zstd, lz4 or none",
                              lambda v: v in ("zstd", "lz4", "none")),
                chunk_size=p("chunk_size", 1 << 20, "a positive integer (bytes)", lambda v: v > 0),
                max_chunk_age_s=p("max_chunk_age_s", 1.0, positive + " of seconds",
                                  lambda v: v > 0),
                after_final=p("after_final", "exit", "exit or continue",
                              lambda v: v in ("exit", "continue")),
                final_linger_s=p("final_linger_s", 1.0, "a number of seconds >= 0",
                                 lambda v: v >= 0),
                join_period_s=p("join_period_s", 0.2, positive + " of seconds", lambda v: v > 0),
                queue_depth=p("queue_depth", 2000, "a positive integer", lambda v: v > 0))
            declared = ["bag_path", "topics", "lockstep", "expected_topics", *options]
            unknown = unknown_overrides(getattr(node, "_parameter_overrides", {}), declared)
            if unknown:
                raise ConfigError("node recorder: ROS parameter", unknown[0],
                                  node._parameter_overrides[unknown[0]].value,
                                  "a declared parameter (see docs/RECORDING.md)")
            rec = Recorder(node, bag_path, topics, lockstep, expected, **options)
        except Exception as err:  # bad parameters, bag exists, unknown topic: one line
            from dct_sim.bags.writer import BagError
            if isinstance(err, (ValueError, BagError)):
                print(f"recorder: error: {err}", file=sys.stderr)
                return 2
            raise
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while stop["signal"] is None and not rec.done and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
            rec.drain()
            rec.housekeeping()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if rec is not None:
            try:
                rec.drain()
            except Exception:  # noqa: BLE001 - the context may be gone; keep what we have
                pass
            rec.close_bag()
            try:
                rec.send(KIND_LEAVE)
                time.sleep(0.05)       # let DDS deliver it before the participant goes away
            except Exception:  # noqa: BLE001
                pass
        shutdown_node(node, old)
    return rc


if __name__ == "__main__":
    sys.exit(main())
