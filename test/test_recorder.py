"""The recorder node in real processes over real DDS (private domain, localhost discovery).

A synthetic lockstep master/publisher process (dct_sim.bags.synthetic publish) stands in for
sim_clock and the participants; it waits for the recorder's JOIN and for its ACK of every step.
"""
from __future__ import annotations

import json
import signal
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
import yaml

from conftest import no_traceback, wait_for
from dct_sim import rosenv
from dct_sim import topics as T
from dct_sim.bags.metadata import BagMetadata
from dct_sim.bags.reader import BagReader

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")


def start_recorder(procs, bag: Path, *params: str):
    argv = [rosenv.node_executable("recorder"), "--ros-args", "-p", f"bag_path:={bag}"]
    for p in params:
        argv += ["-p", p]
    return procs.start(argv, name="recorder")


def start_publisher(procs, report: Path, *args: str):
    return procs.python("-m", "dct_sim.bags.synthetic", "publish", "--report", str(report),
                        *args, name="publisher")


def durable_count(bag: Path) -> int:
    """Messages on disk per the recorder's metadata.yaml (0 before it exists)."""
    try:
        return BagMetadata.load(bag).message_count
    except Exception:  # noqa: BLE001 - not written yet
        return 0


def decoded_counts(bag: Path) -> tuple[Counter, dict[str, list[int]]]:
    """Decode every message with the mcap library's ROS 2 decoder (mcap_ros2)."""
    from mcap.stream_reader import StreamReader
    from mcap.records import Channel, Message, Schema
    from mcap_ros2.decoder import DecoderFactory
    factory = DecoderFactory()
    counts: Counter = Counter()
    steps: dict[str, list[int]] = {}
    schemas, channels, decoders = {}, {}, {}
    mcap = next(bag.glob("*.mcap"))
    with open(mcap, "rb") as fh:
        try:
            for rec in StreamReader(fh).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                    decoders[rec.id] = factory.decoder_for(rec.message_encoding,
                                                           schemas[rec.schema_id])
                elif isinstance(rec, Message):
                    ch = channels[rec.channel_id]
                    msg = decoders[rec.channel_id](rec.data)
                    counts[ch.topic] += 1
                    if hasattr(msg, "step"):
                        steps.setdefault(ch.topic, []).append(int(msg.step))
        except Exception:  # noqa: BLE001 - a killed recorder's file ends mid-record
            pass
    return counts, steps


def test_lockstep_run_bag_counts_equal_published(procs, tmp_path, ros_domain_id):
    bag = tmp_path / "run1"
    rec = start_recorder(procs, bag)
    pub = start_publisher(procs, tmp_path / "pub.json", "--steps", "1500", "--lockstep",
                          "--participant", "recorder")
    assert pub.wait(60) == 0, pub.describe()
    assert rec.wait(10) == 0, rec.describe()      # exits by itself after the final step + DONE
    report = json.loads((tmp_path / "pub.json").read_text())
    assert report["ok"] and report["steps"] == 1500

    counts, steps = decoded_counts(bag)
    for topic, n in report["published"].items():
        assert counts[topic] == n, topic
    for topic in T.LOCKSTEP_DATA_TOPICS:
        assert steps[topic] == list(range(1500)), topic
    assert counts[T.RUN_STATUS] >= 1

    # metadata.yaml agrees with the file
    meta = BagMetadata.load(bag)
    assert {t.name: t.message_count for t in meta.topics if t.message_count} == dict(counts)
    assert meta.message_count == sum(counts.values())
    from mcap.reader import make_reader
    with open(bag / "run1_0.mcap", "rb") as fh:
        stats = make_reader(fh).get_summary().statistics
    assert meta.starting_time_ns == stats.message_start_time == 0
    assert meta.duration_ns == stats.message_end_time - stats.message_start_time
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert "recording" not in (info["custom_data"] or {})
    assert no_traceback([rec.stderr(), pub.stderr()])

    # and the rosbags library (the independent checker's) reads all of it
    from rosbags.highlevel import AnyReader
    n = Counter()
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n[conn.topic] += 1
    assert n == counts


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_mid_run_finalizes_a_readable_bag(procs, tmp_path, ros_domain_id, sig):
    bag = tmp_path / "cut"
    rec = start_recorder(procs, bag)
    start_publisher(procs, tmp_path / "pub.json", "--steps", "200000", "--lockstep",
                    "--participant", "recorder", "--step-timeout", "30")
    assert wait_for(lambda: durable_count(bag) > 1000, 30), rec.describe()
    t0 = time.monotonic()
    code = rec.stop(sig, timeout=5)
    took = time.monotonic() - t0
    assert code == 0, rec.describe()
    assert took < 1.5, f"recorder took {took:.2f} s to exit"
    assert no_traceback([rec.stderr()])
    from mcap.reader import make_reader
    with open(bag / "cut_0.mcap", "rb") as fh:
        summary = make_reader(fh).get_summary()        # finalized: summary and footer present
    counts, steps = decoded_counts(bag)
    meta = BagMetadata.load(bag)
    assert meta.message_count == sum(counts.values()) == summary.statistics.message_count
    # lockstep: every step the recorder acknowledged is complete in the bag
    n = len(steps[T.PLANT_STATE])
    for topic in T.LOCKSTEP_DATA_TOPICS:
        assert steps[topic][:n - 1] == list(range(n - 1))


def test_sigkill_leaves_every_completed_chunk_readable(procs, tmp_path, ros_domain_id):
    bag = tmp_path / "killed"
    rec = start_recorder(procs, bag, "chunk_size:=16384", "max_chunk_age_s:=0.2")
    start_publisher(procs, tmp_path / "pub.json", "--steps", "200000", "--lockstep",
                    "--participant", "recorder", "--step-timeout", "30")
    assert wait_for(lambda: durable_count(bag) > 2000, 30), rec.describe()
    rec.stop(signal.SIGKILL, timeout=5)
    durable = BagMetadata.load(bag)            # rewritten after every chunk
    reader = BagReader(bag)
    got = Counter()
    steps: dict[str, list[int]] = {}
    for m, msg in reader.decoded():
        got[m.topic] += 1
        if hasattr(msg, "step"):
            steps.setdefault(m.topic, []).append(int(msg.step))
    assert reader.truncated
    assert sum(got.values()) >= durable.message_count > 2000
    for t in durable.topics:
        assert got[t.name] >= t.message_count
    for topic in T.LOCKSTEP_DATA_TOPICS:     # complete and in order, no holes
        assert steps[topic] == list(range(len(steps[topic])))


def test_idle_recorder_exits_cleanly_and_joins(procs, tmp_path, ros_observer):
    from dct_interfaces.msg import LockstepAck
    seen = []
    sub = ros_observer.node.create_subscription(
        LockstepAck, T.LOCKSTEP_ACK, seen.append, T.qos_for(T.LOCKSTEP_ACK))
    try:
        bag = tmp_path / "idle"
        rec = start_recorder(procs, bag, "join_period_s:=0.1")
        assert ros_observer.spin_until(
            lambda: any(m.kind == 0 and m.participant == "recorder" and m.lockstep
                        for m in seen), 20), rec.describe()
        t0 = time.monotonic()
        assert rec.stop(signal.SIGINT, timeout=5) == 0
        assert time.monotonic() - t0 < 1.5
        ros_observer.spin_until(lambda: any(m.kind == 2 for m in seen), 2)
        assert any(m.kind == 2 and m.participant == "recorder" for m in seen)  # LEAVE
        assert no_traceback([rec.stderr()])
        assert BagMetadata.load(bag).message_count == 0
        assert BagReader(bag).count() == {}
    finally:
        ros_observer.node.destroy_subscription(sub)


def test_existing_bag_is_a_one_line_error(procs, tmp_path):
    bag = tmp_path / "exists"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("x")
    rec = start_recorder(procs, bag)
    assert rec.wait(20) == 2
    err = rec.stderr().strip().splitlines()
    assert err and "already exists" in err[-1]
    assert no_traceback([rec.stderr()])


def test_after_final_continue_records_each_run_into_its_own_bag(procs, tmp_path, ros_domain_id):
    bag = tmp_path / "series"
    rec = start_recorder(procs, bag, "after_final:=continue", "final_linger_s:=0.3")
    for run_id in (11, 12):
        pub = start_publisher(procs, tmp_path / f"pub{run_id}.json", "--steps", "300",
                              "--lockstep", "--participant", "recorder", "--run-id", str(run_id))
        assert pub.wait(60) == 0, pub.describe() + rec.describe()
    assert wait_for(lambda: durable_count(tmp_path / "series_2") >= 1500, 10), rec.describe()
    assert rec.running()
    assert rec.stop(signal.SIGINT, timeout=5) == 0
    for path, run_id in ((bag, 11), (tmp_path / "series_2", 12)):
        counts, steps = decoded_counts(path)
        assert all(counts[t] == 300 for t in T.LOCKSTEP_DATA_TOPICS), (path, counts)
        assert steps[T.PLANT_STATE] == list(range(300))
        runs = {o.run_id for m, o in BagReader(path).decoded([T.PLANT_STATE])}
        assert runs == {run_id}
