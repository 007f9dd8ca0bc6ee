"""`recorder` node: records the simulation's topics, serialized, into a rosbag2 MCAP bag.

    ros2 run dct_sim recorder --ros-args -p bag_path:=bags/run1 -p lockstep:=true

Parameters (all optional):

``bag_path`` (string)        bag directory to create; must not exist. Default
                             ``bags/run_<UTC date_time>``. Its last component names the file
                             (``<name>_0.mcap``), as with rosbag2.
``topics`` (string[])        topics to record; default /clock, the four lockstep data topics and
                             /dct/run/status. Types come from dct_sim.topics.
``lockstep`` (bool)          take part in the lockstep (default true): send LockstepAck JOIN
                             (participant "recorder") every ``join_period_s`` while idle and
                             HEARTBEAT inside a run, report PROGRESS p (every expected topic's
                             message of every step <= p is held) so that the plant never runs
                             more than ``protocol.FLOW_WINDOW`` steps ahead (nothing is lost),
                             and ACK the final step once all of it is held.
``expected_topics`` (string[])  topics that must have their step-k message before the ack;
                             default: the lockstep data topics among ``topics``. ``['']`` = none.
``compression`` (string)     zstd (default), lz4 or none: MCAP chunk compression.
``chunk_size`` (int)         bytes of messages per chunk (default 1 MiB).
``max_chunk_age_s`` (double) a chunk is written at the latest this long after its first
                             message (default 0.5), which bounds what a crash can lose.
``after_final`` (string)     ``exit`` (default): after acknowledging the final step,
                             keep recording until /dct/run/status reports the run DONE or FAILED
                             (or ``final_linger_s`` passes), close the bag and exit 0.
                             ``continue``: close the bag and start ``<bag_path>_2``, ``_3``, ...
                             for the next run.
``final_linger_s`` (double)  see ``after_final`` (default 1.0).
``join_period_s`` (double)   JOIN period while waiting (default 0.2).
``config_file`` (string)     the run's scenario file (default: the paper's, as every node): loaded
                             (a bad one: one line, exit 2) and named in every bag's metadata
                             (``custom_data``: ``config_file``, ``config_sha256``).
``tcu_node`` (string)        a TCU written the ordinary ROS 2 way (``dct-sim run --tcu-style ros``):
                             /dct/tcu/command messages of any other node (named through the ROS
                             graph) go to ``/dct/foreign/dct/tcu/command``, and a PlantState equal
                             to the one before (the plant's copies for that TCU's queue) is
                             recorded once. Default empty.
``queue_depth`` (int)        depth of the recorder's own subscription queues (default 2000;
                             keep_last, reliable, the topic's durability). Deeper than the
                             publishers' 100 so that a pause of the recorder (chunk compression,
                             a slow disk) does not drop messages in a free-running simulation.
                             The offered QoS written to the bag is the publishers' profile.

Log times in the bag are the messages' own stamps (simulated time: ``header.stamp``; /clock
its value), as rosbag2 records with ``use_sim_time``; publish times are the DDS source
timestamps (wall clock). The sequence field holds the publisher's sequence number.

The recorder runs on the nodes' wait-set loop (no executor): it wakes on a message, waits
``batch_s`` (4 ms; parameter ``batch_s``) so that the next messages come together, and takes
everything waiting, raw, straight into the MCAP writer; taking a step's four messages in costs
it ~135 us of CPU on this machine (``benchmarks/in_process.py``).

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
from dct_sim.nodes import announce, rematch
from dct_sim.nodes.common import MASTER_LOST_AFTER_S
from dct_sim.bags import cdr

PARTICIPANT = "recorder"
STATE_DONE = 2
STATE_FAILED = 3
KIND_JOIN, KIND_ACK, KIND_LEAVE = 0, 1, 2
DRAIN_BATCH = 2000        # messages taken per drain pass before timers and ticks get a turn
BATCH_S = 0.004           # after a wake-up, let the next messages arrive: each wake-up costs a
                          # wait, a sleep and a pass over every subscription (1 ms: 15-35 % more
                          # recorder CPU per step than 4 ms, docs/NODES.md); flow control holds
                          # the plant at protocol.FLOW_WINDOW steps, far more than 4 ms of steps
FOREIGN_PREFIX = "/dct/foreign"   # + topic: messages claiming the run from outside its roster
EARLY_MAX = 4096               # data messages held for their run's START (any beyond: written)
FREE_EARLY_MAX = 4096          # run_id-0 messages held before START names the free TCU (4 s at 1 kHz)


def default_bag_path() -> str:
    return str(Path("bags") / datetime.now(timezone.utc).strftime("run_%Y%m%d_%H%M%S"))


class Recorder:
    """The recorder: one rclpy node, one bag writer at a time."""

    def __init__(self, node, bag_path: str, topics: list[str], lockstep: bool,
                 expected_topics: list[str], compression: str = "zstd",
                 chunk_size: int = 1 << 20, max_chunk_age_s: float = 0.5,
                 after_final: str = "exit", final_linger_s: float = 1.0,
                 join_period_s: float = 0.2, queue_depth: int = 2000, batch_s: float = BATCH_S,
                 bag_metadata: dict[str, str] | None = None, tcu_node: str = ""):
        from dct_interfaces.msg import LockstepAck

        self.node = node
        self.bag_metadata = dict(bag_metadata or {})   # custom_data of every bag (config_file)
        self.run_wall0: float | None = None            # wall clock the current run started at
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
        self.batch_s = batch_s
        self.base_path = bag_path
        self.bag_index = 1
        self.writer = None
        self.ids: dict[str, int] = {}
        self._open_bag(bag_path)

        self._ack_cls = LockstepAck
        self.ack_pub = node.create_publisher(LockstepAck, T.LOCKSTEP_ACK, T.qos_for(T.LOCKSTEP_ACK))
        # raw subscriptions: bytes in, bytes out
        self.subs = []
        # the tick and the status first: a drain takes a START before the run's data
        listen = [T.LOCKSTEP_TICK] if lockstep else []
        listen += [T.RUN_STATUS] + [t for t in self.topics if t not in (T.LOCKSTEP_TICK,
                                                                          T.RUN_STATUS)]
        for topic in listen:
            cls = T.message_class(topic)
            spec = T.qos_spec(topic)
            qos = T.QosSpec(spec.reliability, spec.durability, "keep_last",
                            max(spec.depth, int(queue_depth))).to_profile()
            sub = node.create_subscription(
                cls, topic, self._make_callback(topic), qos, raw=True)
            self.subs.append((topic, cls, sub))
        self.subs_changed = False
        self.renewal = rematch.ReaderRenewal(node, node.get_logger().warning)
        # lockstep bookkeeping
        from dct_sim.nodes import protocol
        from dct_sim.nodes.wire import codec
        from dct_interfaces.msg import PlantState
        self.P = protocol
        self.tcu_node = protocol.node_path(tcu_node) if tcu_node else ""
        self._cmd_nodes = protocol.PublisherNodes(node, T.TCU_COMMAND) if self.tcu_node else None
        self._last_state = b""
        self._ps_codec = codec(PlantState)
        self._ps_final = self._ps_codec.index("final")
        self._ps_dofs = self._ps_codec.index("dof_count")
        self.run_id: int | None = None
        self.run_expected: frozenset = self.expected
        self.h = 0.0
        self.have: dict[int, set[str]] = {}      # step -> topics held (current run)
        self.progress = -1                        # every step <= progress is complete
        self.newest_step = -1                     # the newest PlantState's step
        self.sent_progress = -1
        self.final_step: int | None = None
        self.prestart: list = []                  # (topic, data, prefix, guid) of a run not started
        import secrets
        self.token = secrets.token_hex(8)         # names this process in the roster
        self.producers: dict[str, bytes] = {}     # topic -> GUID prefix of its roster producer
        self.free_producers: dict[str, bytes] = {}   # the same for a free-running TCU (run_id 0)
        self.free_early: list[tuple] = []         # run_id-0 messages before the first START
        self.early: list[tuple] = []              # data messages of a run not started yet
        self.foreign = 0
        self.failed: str | None = None            # why writing the bag failed
        self.run_failed: str | None = None        # the FAILED status of the current run
        self.finished_runs: set[int] = set()   # their late messages are not counted
        self.final_acked_at: float | None = None
        self.final_run: int | None = None
        self.master = b""                         # GUID prefix of the run's sim_clock
        self.status_from: set[bytes] = set()      # its statuses and the roster's (a FAILED)
        self.master_heard = 0.0                   # when it last published (a status, a tick)
        self.done = False           # finished (after_final=exit): main loop ends
        self.waiting = True
        self._finish_requested = False
        self.received = 0
        import threading
        self._ack_lock = threading.Lock()
        self.log.info(f"recording {', '.join(self.topics)} to {self.writer.path} "
                      f"({compression}); lockstep {'on' if lockstep else 'off'}"
                      + (f", waiting for {', '.join(sorted(self.expected))} each step"
                         if lockstep and self.expected else ""))

    # -- bag ----------------------------------------------------------------------------------
    def _open_bag(self, path: str) -> None:
        from dct_sim.bags.writer import BagWriter
        self.writer = BagWriter(path, compression=self.compression, chunk_size=self.chunk_size,
                                max_chunk_age_s=self.max_chunk_age_s,
                                custom_data={"recorder_topics": ",".join(self.topics),
                                             **self.bag_metadata})
        self.ids = {t: self.writer.add_topic(t, T.TOPIC_TYPES[t], [T.qos_spec(t)])
                    for t in self.topics}
        self.last_clock_ns = 0

    def close_bag(self, cut_short: str | None = None) -> None:
        """Finalize the bag; ``cut_short``: the run did not end normally (why), which the
        metadata then says, with what the bag holds of it."""
        if self.writer is None or self.writer.closed or self.failed is not None:
            return
        self._write_free_early()              # no START came to name the TCU: kept as they are
        self._write_early()                   # nor their run's: kept as they are
        meta = self.writer.close()
        if cut_short is not None:
            from dct_sim.bags.salvage import describe, mark_cut_short
            found = mark_cut_short(self.writer.path, cut_short, finalized=True)
            self.log.warning(f"bag {self.writer.path}: {describe(found)} ({cut_short})")
        self.log.info(f"bag {self.writer.path} closed: {meta.message_count} messages, "
                      f"{self.writer.chunks_written} chunks")

    def storage_failed(self, err: OSError) -> None:
        """Writing the bag failed (a full disk, a vanished volume): stop recording; what is on
        disk stays readable and metadata.yaml says what it holds (if it can still be written)."""
        from dct_sim.bags.salvage import describe, mark_cut_short
        why = (err.strerror or str(err)).lower()
        self.failed = why
        found = mark_cut_short(self.writer.path, why)
        self.log_run_end(f"bag cut short ({why})", "exiting", error=True)
        # the error line last: `dct-sim run` reads the recorder's last line for why it failed
        print(f"recorder: error: {why} writing {self.writer.path}; {describe(found)}",
              file=sys.stderr, flush=True)
        self.done = True

    # -- messages -----------------------------------------------------------------------------
    def _make_callback(self, topic: str):
        def callback(data, info=None):
            self._ingest(topic, data, info)
            self.drain()
        return callback

    def spin(self, keep_going) -> None:
        """The wait-set loop: wake on any message, let the step's others arrive (``batch_s``),
        take everything, report progress, keep the bag's chunks moving."""
        _rclpy, gc = _wait_set(self.node)
        handles = self._wake_handles()
        srvs = list(self.node.services)
        ws = _rclpy.WaitSet(len(handles), 1, 0, 0, len(srvs), 0, self.node.context.handle)
        try:
            while keep_going() and not self.done:
                if self.subs_changed:              # a reader made anew (renew_lagging_readers)
                    self.subs_changed = False
                    handles = self._wake_handles()
                ws.clear_entities()
                for h in handles:
                    ws.add_subscription(h)
                for srv in srvs:
                    ws.add_service(srv.handle)
                ws.add_guard_condition(gc.handle)
                ws.wait(int(0.1e9))
                if srvs and ws.get_ready_entities("service"):
                    _serve(srvs)
                if self.batch_s > 0:
                    time.sleep(self.batch_s)
                self.tend()
        finally:
            gc.destroy()

    def _wake_handles(self) -> list:
        """The readers whose messages wake the loop: all but /clock, which comes right after a
        PlantState (``--clock-rate``: up to one per step) and is taken with it, or at the wait's
        0.1 s timeout -- a wake-up per /clock cost 10 % of a run's stepping time
        (benchmarks/run_clock.py)."""
        return [sub.handle for topic, _, sub in self.subs if topic != T.CLOCK]

    def tend(self) -> None:
        """After a wake-up: take everything waiting, report progress, keep the bag's chunks
        moving; a storage error (a full disk) ends the recording (``storage_failed``)."""
        try:
            self.drain()
            self.report_progress()
            self.housekeeping()
        except OSError as err:
            self.storage_failed(err)

    def drain(self) -> int:
        """Take every message waiting on any subscription (much faster than one per wakeup)."""
        total = 0
        ingest = self._ingest
        while total < DRAIN_BATCH * 10:
            got = 0
            for topic, cls, sub in self.subs:
                take = sub.handle.take_message      # one thread: no `with handle` per take
                for _ in range(DRAIN_BATCH):
                    taken = take(cls, True)
                    if taken is None:
                        break
                    ingest(topic, taken[0], taken[1])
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
                tick = cdr.stamped_prefix(data)
            except cdr.CdrError as err:
                self.log.warning(f"malformed tick ignored: {err}")
                return
            if cid is not None:
                self._write(cid, tick.stamp_ns, data, info)
            guid = self.P.guid_prefix(info)
            if guid == self.master:
                self.master_heard = time.monotonic()
            self._on_tick(data, guid)
            return
        else:
            try:
                prefix = cdr.stamped_prefix(data)
                stamp = prefix.stamp_ns
            except cdr.CdrError:
                stamp = self.last_clock_ns
        guid = self.P.guid_prefix(info)
        if self._cmd_nodes is not None and topic == T.PLANT_STATE:
            if data == self._last_state:             # the plant's copies for the TCU's queue
                return
            self._last_state = data
        if self._cmd_nodes is not None and topic == T.TCU_COMMAND:
            who = self._cmd_nodes.node_of(self.P.endpoint_gid(info))
            if who is not None and who != self.tcu_node:   # not the ROS-style TCU of the run
                self._quarantine(topic, stamp, data, info, guid)
                return
        if topic == T.RUN_STATUS:
            if guid == self.master:
                self.master_heard = time.monotonic()
            if prefix is not None and self.lockstep and prefix.run_id == self.run_id and \
                    guid not in self.status_from:
                self._quarantine(topic, stamp, data, info, guid)   # never ends our run
                return
            self._on_status(data)
        if prefix is not None and self.lockstep and prefix.run_id == self.run_id and \
                topic in self.producers and guid != self.producers[topic]:
            self._quarantine(topic, stamp, data, info, guid)  # claims our run, not from its roster
            return
        if prefix is not None and prefix.run_id == 0 and self.lockstep and \
                self._free_held(topic, cid, stamp, data, info, guid):
            return
        if cid is not None and not self._held_for_start(topic, cid, stamp, data, info, guid,
                                                        prefix):
            self._write(cid, stamp, data, info)
        if prefix is not None and self.lockstep and topic in self.expected:
            if prefix.run_id == self.run_id:
                if topic in self.run_expected and self.final_run != self.run_id:
                    self._count(topic, data, prefix)
            elif prefix.run_id not in self.finished_runs and len(self.prestart) < 256:
                self.prestart.append((topic, data, prefix, guid))   # before its run's START

    def _held_for_start(self, topic: str, cid, stamp: int, data: bytes, info, guid: bytes,
                        prefix) -> bool:
        """A lockstep data message of a run that has not started here (its START not taken
        yet): which processes its roster names is not known yet, so it is held (up to
        EARLY_MAX) until that START: then the roster's are written and the others quarantined,
        as during the run (a copy from a foreign node would otherwise stand in the bag beside
        the real one). True when held."""
        if prefix is None or not self.lockstep or topic not in T.LOCKSTEP_DATA_TOPICS or \
                prefix.run_id in (0, self.run_id) or prefix.run_id in self.finished_runs or \
                len(self.early) >= EARLY_MAX:
            return False
        self.early.append((topic, cid, stamp, data, info, guid, prefix.run_id))
        return True

    def _write_early(self) -> None:
        """The messages held for their run's START (``_held_for_start``): those of the run now
        started from its roster on their topic, from elsewhere quarantined; those of any
        other run on their topic, as they came."""
        early, self.early = self.early, []
        for topic, cid, stamp, data, info, guid, run_id in early:
            if run_id == self.run_id and guid != self.producers.get(topic, guid):
                self._quarantine(topic, stamp, data, info, guid)
            else:
                self._write(cid, stamp, data, info)

    def _free_held(self, topic: str, cid, stamp: int, data: bytes, info, guid: bytes) -> bool:
        """A free-running message (run_id 0): before the first START, which TCU is the run's is
        not known yet: held (up to FREE_EARLY_MAX) until START names it; after it, one from
        another publisher is quarantined. True when it was taken care of here."""
        if self.run_id is None and len(self.free_early) < FREE_EARLY_MAX:
            self.free_early.append((topic, cid, stamp, data, info, guid))
            return True
        if guid != self.free_producers.get(topic, guid):
            self._quarantine(topic, stamp, data, info, guid)  # not the run's free-running TCU
            return True
        return False

    def _write_free_early(self) -> None:
        """The run_id-0 messages held before START: the named free TCU's (or, with none named,
        everyone's) on their topic, the others quarantined."""
        early, self.free_early = self.free_early, []
        for topic, cid, stamp, data, info, guid in early:
            if guid != self.free_producers.get(topic, guid):
                self._quarantine(topic, stamp, data, info, guid)
            elif cid is not None:
                self._write(cid, stamp, data, info)

    def _quarantine(self, topic: str, stamp: int, data: bytes, info, guid: bytes) -> None:
        """A message of the current run from a process outside its roster: kept, but on
        ``/dct/foreign<topic>``, so that the run's own topics hold only the run's messages."""
        self.foreign += 1
        name = FOREIGN_PREFIX + topic
        if self.writer is not None and not self.writer.closed:
            cid = self.writer.add_topic(name, T.TOPIC_TYPES[topic], [T.qos_spec(topic)])
            self._write(cid, stamp, data, info)

    def _count(self, topic: str, data: bytes, prefix) -> None:
        """Lockstep accounting: a message of the current run that the nodes would take as an
        input of its step (stamp t_k; PlantState with 14 or 15 DOF) counts towards PROGRESS; a
        foreign node's bad or out-of-step message is recorded all the same but never stands in
        for the real one."""
        step = prefix.step
        if step <= self.progress or abs(prefix.stamp_ns - step * self.h * 1e9) > self.h * 0.5e9:
            return
        if topic == T.PLANT_STATE:
            try:
                fields = self._ps_codec.decode_fixed(data)
            except ValueError:
                return
            if fields[self._ps_dofs] not in (14, 15):
                return
            if step > self.newest_step:
                self.newest_step = step
            if fields[self._ps_final]:
                self.final_step = step if self.final_step is None else min(self.final_step, step)
        got = self.have.get(step)
        if got is None:
            got = self.have[step] = set()
        got.add(topic)
        expected = self.run_expected
        p = self.progress
        while True:
            nxt = self.have.get(p + 1)
            if nxt is None or not nxt >= expected:
                break
            del self.have[p + 1]
            p += 1
        self.progress = p

    def _write(self, cid: int, stamp: int, data: bytes, info) -> None:
        if self.writer is None or self.writer.closed or self.failed is not None:
            return
        pub_ns = seq = 0
        if info:
            pub_ns = info.get("source_timestamp", 0) or 0
            seq = info.get("publication_sequence_number", 0) or 0
        self.writer.write(cid, stamp, data, pub_ns or stamp, seq)

    # -- lockstep -----------------------------------------------------------------------------
    def _on_tick(self, data: bytes, guid: bytes = b"") -> None:
        if not self.lockstep:
            return
        from rclpy.serialization import deserialize_message
        from dct_interfaces.msg import LockstepTick
        try:
            tick = deserialize_message(data, LockstepTick)
        except Exception:   # noqa: BLE001 - a malformed tick is not ours
            return
        if tick.command != self.P.START or tick.run_id in self.finished_runs \
                or tick.run_id == self.run_id:
            return
        ids = self.P.parse_roster(tick.roster, tick.roster_ids)
        if ids.get(PARTICIPANT, (b"", ""))[1] != self.token:
            return                             # not a run this recorder was chosen for
        if self.run_id is not None:
            if self.final_run == self.run_id or self.final_acked_at is not None:
                self._finish_run()
                if self.done:
                    return
            else:                              # a new master while our run never ended: never
                self.finished_runs.add(self.run_id)    # two runs in one bag
                why = f"run {self.run_id} never ended: run {tick.run_id} started (sim_clock " \
                    "restarted?)"
                self.close_bag(cut_short=why)
                self.log_run_end(f"cut short ({why})", "", error=True)
                self.bag_index += 1
                self._open_bag(f"{self.base_path}_{self.bag_index}")
                self.log.info(f"run {tick.run_id} goes to {self.writer.path}")
        self.run_id, self.h = tick.run_id, tick.exchange_step_s
        self.master, self.master_heard = guid, time.monotonic()
        self.status_from = {guid} | {p for p, _ in ids.values()}
        tcu_lockstep = "tcu" in tick.roster
        self.run_expected = frozenset(t for t in self.P.inputs_of("recorder", tcu_lockstep)
                                      if t in self.expected)
        self.have, self.progress, self.sent_progress, self.final_step = {}, -1, -1, None
        self.newest_step = -1
        self.producers = {t: ids[r][0] for t, r in self.P.PRODUCER.items() if r in ids}
        free = self.P.parse_roster(tick.free_roster, tick.free_roster_ids)
        self.free_producers = {t: free[r][0] for t, r in self.P.PRODUCER.items() if r in free}
        self._write_free_early()
        self._write_early()
        self.waiting = False
        self.run_wall0 = announce.run_started(self.node, tick.run_id, tick.exchange_step_s,
                                              tick.roster, f"recording to {self.writer.path}")
        late = self.unmatched_topics()
        if late:       # discovery: the writer may see this reader while it does not see the writer
            self.log.warning(f"run {tick.run_id} started before this recorder matched a writer "
                             f"on {', '.join(late)}: messages sent before it does are lost")
        early, self.prestart = self.prestart, []
        for topic, data, prefix, guid in early:
            if prefix.run_id == self.run_id and topic in self.run_expected and \
                    guid == self.producers.get(topic):
                self._count(topic, data, prefix)

    def report_progress(self) -> None:
        """After a drain: PROGRESS when it moved (flow control), the final ACK once the final
        step is complete."""
        if self.run_id is None or self.final_run == self.run_id:
            return
        # PROGRESS when it moved by PROGRESS_EVERY steps, or the plant (newest PlantState) is
        # half a window ahead of what it was last told: a message every few steps, not each
        if self.progress > self.sent_progress and (
                self.progress - self.sent_progress >= self.P.PROGRESS_EVERY
                or self.newest_step - self.sent_progress >= self.P.FLOW_WINDOW // 2):
            self.sent_progress = self.progress
            self.send(self.P.PROGRESS, self.progress)
        if self.final_step is not None and self.progress >= self.final_step:
            self.send(self.P.ACK, self.final_step)
            self.final_run = self.run_id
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
        elif st.state in (STATE_DONE, STATE_FAILED) and self.lockstep and st.run_id == self.run_id \
                and self.final_run != st.run_id and st.run_id not in self.finished_runs:
            # the run failed mid-way (a dead or failing participant): every completed step is
            # on file; keep recording for final_linger_s (sim_clock's own FAILED status comes
            # after a participant's), then close the bag as after a final tick -- saying so
            from rclpy.serialization import deserialize_message
            from dct_interfaces.msg import RunStatus
            try:
                reason = deserialize_message(data, RunStatus).reason
            except Exception:   # noqa: BLE001
                reason = ""
            if st.state == STATE_FAILED:
                self.run_failed = f"run {st.run_id} failed: {reason or 'no reason given'}"
            self.final_run = st.run_id
            self.final_acked_at = time.monotonic()
            self.writer.flush()

    def _finish_run(self) -> None:
        if self.run_id is not None:
            self.finished_runs.add(self.run_id)
        self.final_acked_at = None
        self._finish_requested = False
        failed, self.run_failed = self.run_failed, None
        outcome = f"bag cut short ({failed})" if failed else "done (final step recorded)"
        if self.after_final == "exit":
            self.close_bag(cut_short=failed)
            self.log_run_end(outcome, "exiting", error=failed is not None)
            self.done = True
            return
        self.close_bag(cut_short=failed)
        self.log_run_end(outcome, "waiting for the next run", error=failed is not None)
        self.bag_index += 1
        self._open_bag(f"{self.base_path}_{self.bag_index}")
        self.have.clear()
        self.progress = self.sent_progress = -1
        self.final_step = None
        self.run_id = None
        self.final_run = None
        self.waiting = True
        self.log.info(f"next run goes to {self.writer.path}")

    def log_run_end(self, outcome: str, then: str, error: bool = False) -> None:
        """The run's end line (steps held = complete in the bag), once per run."""
        if self.run_id is None or self.run_wall0 is None:
            return
        announce.run_ended(self.node, self.run_id, self.progress + 1, self.run_wall0, outcome,
                           f"bag {self.writer.path}" + (f"; {then}" if then else ""), error)
        self.run_wall0 = None

    def send(self, kind: int, step: int = 0, note: str = "") -> None:
        msg = self._ack_cls()
        msg.note = self.P.join_note(self.token, rematch.undiscovered(
            self.node, self.run_readers())) if kind == KIND_JOIN else note
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(
            int(round(max(step, 0) * self.h * 1e9)), 1_000_000_000)
        msg.run_id = self.run_id or 0
        msg.step = max(step, 0)
        msg.participant = PARTICIPANT
        msg.kind = kind
        msg.lockstep = self.lockstep
        with self._ack_lock:
            self.ack_pub.publish(msg)

    def unmatched_inputs(self) -> int:
        """The lockstep's data topics and the tick topic whose reader has not matched a writer
        yet (JOIN.step: the master starts a run when it is 0, or 10 s after the last JOIN, 2 s
        with a partial roster): a message published before this reader matched its writer
        would be missing from the bag (a START: never taken)."""
        return len(self.unmatched_topics())

    def unmatched_topics(self) -> list[str]:
        return [sub.topic_name for sub in self.run_readers() if not rematch.matched(sub)]

    def run_readers(self) -> list:
        """The readers a lockstep run needs matched: its data topics and the tick (START)."""
        if not self.lockstep:
            return []
        return [sub for topic, _, sub in self.subs
                if topic in self.expected or topic == T.LOCKSTEP_TICK]

    def renew_lagging_readers(self, now: float) -> None:
        """Make anew each reader that matched no writer although the graph names one
        (:mod:`dct_sim.nodes.rematch`); nothing waits on such a reader, so nothing is lost."""
        for old in self.renewal.due(self.run_readers, now):
            new = self.renewal.renew(old, now)
            self.subs = [(t, c, new if s is old else s) for t, c, s in self.subs]
            self.subs_changed = True

    def beat(self) -> None:
        """Heartbeat thread: JOIN while waiting for a run, HEARTBEAT (steps held) inside one."""
        if self.done:
            return
        if self.waiting or self.run_id is None:
            self.send(KIND_JOIN, self.unmatched_inputs())
        else:
            self.send(self.P.HEARTBEAT, self.progress + 1,
                      rematch.unmatched_note(self.node, self.run_readers()))

    def housekeeping(self) -> None:
        """Called from the main loop after every drain."""
        now = time.monotonic()
        if self.writer is not None and not self.writer.closed:
            self.writer.poll()
        self.renew_lagging_readers(now)
        if self.lockstep and self.run_id is not None and self.final_acked_at is None and \
                self.final_run != self.run_id and now - self.master_heard > MASTER_LOST_AFTER_S:
            # inside a run, its sim_clock silent (killed?): close the bag as cut short, saying so
            self.run_failed = (f"run {self.run_id}: no word from its sim_clock for "
                               f"{now - self.master_heard:.0f} s (killed or hung?)")
            self.log.warning(self.run_failed + "; closing the bag")
            self.final_run, self.final_acked_at = self.run_id, now
            self._finish_requested = True
        if self.final_acked_at is not None and (
                self._finish_requested or now - self.final_acked_at >= self.final_linger_s):
            self.drain()
            self._finish_run()


def _serve(srvs) -> None:
    for srv in srvs:
        while True:
            request, header = srv.handle.service_take_request(srv.srv_type.Request)
            if header is None:
                break
            srv.send_response(srv.callback(request, srv.srv_type.Response()), header)


def _wait_set(node):
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.signals import SignalHandlerGuardCondition
    return _rclpy, SignalHandlerGuardCondition(node.context)


def config_metadata(config_file: str) -> dict[str, str]:
    """What the bag's metadata says of the configuration: ``config_file`` (absolute path) and
    ``config_sha256`` (of every value the file loads to, ``study.definition.config_digest``).
    A bad file raises :class:`~dct_sim.schema.ConfigError` (one line, exit 2)."""
    from dct_sim.config import load_config
    from dct_sim.study.definition import config_digest
    path = Path(config_file).resolve()
    return {"config_file": str(path), "config_sha256": config_digest(load_config(path))}


def _string_list(value) -> list[str]:
    return [str(v) for v in (value or []) if str(v).strip()]


def _recorder_of(node) -> "Recorder":
    """The Recorder that node's parameters ask for: every parameter checked (type, range,
    finite) and no unknown override, else ConfigError / ValueError / BagError (one line)."""
    from dct_sim.config import default_scenario_path
    from dct_sim.ros_params import node_parameter, unknown_overrides
    from dct_sim.schema import ConfigError
    from dct_sim.nodes import protocol

    def p(name, default, expected, check=None):
        return node_parameter(node, name, default, expected, check)
    strings = "a list of topic names"
    bag_metadata = config_metadata(
        p("config_file", str(default_scenario_path()), "a path to a scenario YAML file",
          lambda v: bool(v)))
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
        max_chunk_age_s=p("max_chunk_age_s", 0.5, positive + " of seconds",
                          lambda v: v > 0),
        after_final=p("after_final", "exit", "exit or continue",
                      lambda v: v in ("exit", "continue")),
        final_linger_s=p("final_linger_s", 1.0, "a number of seconds >= 0",
                         lambda v: v >= 0),
        join_period_s=p("join_period_s", 0.2, positive + " of seconds", lambda v: v > 0),
        batch_s=p("batch_s", BATCH_S, "a number of seconds in [0, 0.1]",
                  lambda v: 0 <= v <= 0.1),
        queue_depth=p("queue_depth", 2000, "a positive integer", lambda v: v > 0),
        tcu_node=p("tcu_node", "", "a ROS node name such as /tcu (empty: none)",
                   lambda v: v == "" or protocol.node_path(v) is not None))
    declared = ["bag_path", "topics", "lockstep", "expected_topics", "config_file", *options]
    unknown = unknown_overrides(getattr(node, "_parameter_overrides", {}), declared)
    if unknown:
        raise ConfigError("node recorder: ROS parameter", unknown[0],
                          node._parameter_overrides[unknown[0]].value,
                          "a declared parameter (see docs/RECORDING.md)")
    return Recorder(node, bag_path, topics, lockstep, expected, **options,
                    bag_metadata=bag_metadata)


def setup_errors() -> tuple:
    """What a bad parameter, an existing bag or an unknown topic raises: one line each."""
    from dct_sim.bags.writer import BagError
    return (ValueError, BagError)


class RecorderNode:
    """The recorder node: its rclpy node, the Recorder behind it and its heartbeat, as a unit
    that ``main()`` and a container (dct_sim.nodes.container) both run: construct, ``spin()``
    (an exit code), ``destroy_node()`` (drains, closes the bag honestly, says LEAVE)."""

    def __init__(self, keep_going=lambda: True):
        import rclpy
        self.node = rclpy.create_node("recorder")
        self._keep_going = keep_going
        try:
            self.rec = _recorder_of(self.node)
        except Exception:
            self.node.destroy_node()
            raise

    def get_name(self) -> str:
        return self.node.get_name()

    def spin(self) -> int:
        import rclpy
        from dct_sim.nodes.common import Heartbeat, stopping
        rec = self.rec
        heartbeat = Heartbeat(rec.beat, rec.join_period_s)
        rec.beat()
        heartbeat.start()
        announce.ready(self.node, "recorder",
                       f"sim_clock's START (recording to {rec.writer.path})", joined=rec.lockstep)
        try:
            rec.spin(lambda: self._keep_going() and not stopping() and rclpy.ok())
        finally:
            heartbeat.stop()
        return 1 if rec.failed is not None else 0

    def destroy_node(self) -> None:
        rec = self.rec
        try:
            rec.drain()
        except Exception:  # noqa: BLE001 - the context may be gone; keep what we have
            pass
        open_run = rec.lockstep and rec.run_id is not None and rec.final_run != rec.run_id \
            and rec.run_id not in rec.finished_runs
        rec.close_bag(cut_short=f"recorder stopped (SIGINT/SIGTERM) during run {rec.run_id}"
                      if open_run else rec.run_failed)
        if open_run and rec.failed is None:
            rec.log_run_end("stopped (SIGINT/SIGTERM)", "exiting", error=True)
        try:
            rec.send(KIND_LEAVE)
            time.sleep(0.05)       # let DDS deliver it before the participant goes away
        except Exception:  # noqa: BLE001
            pass
        self.node.destroy_node()


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from dct_sim.rosenv import default_ros_environment
    from dct_sim.nodes.common import report_crashes
    default_ros_environment()
    report_crashes()
    argv = list(sys.argv if argv is None else argv)
    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    unit = None
    rc = 0
    try:
        try:
            unit = RecorderNode(lambda: stop["signal"] is None)
        except setup_errors() as err:  # bad parameters, bag exists, unknown topic: one line
            print(f"recorder: error: {err}", file=sys.stderr)
            return 2
        rc = unit.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if unit is not None:
            unit.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        for sig, handler in old.items():
            signal.signal(sig, handler)
    return rc


if __name__ == "__main__":
    sys.exit(main())
