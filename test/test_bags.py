"""Bag format (ROS-free): our writer/reader, rosbag2 conventions, and the rosbags/mcap readers."""
from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from dct_sim import topics as T
from dct_sim.bags import cdr, msgdefs
from dct_sim.bags.metadata import BagMetadata, parse_qos, qos_yaml_string
from dct_sim.bags.reader import BagReader
from dct_sim.bags.synthetic import SyntheticSpec, make, synthetic_run, typestore, write_synthetic_bag
from dct_sim.bags.writer import BagError, BagWriter

DELIM = "=" * 80 + "\n"


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory) -> tuple[Path, BagMetadata]:
    path = tmp_path_factory.mktemp("bags") / "syn"
    meta = write_synthetic_bag(path, SyntheticSpec(duration_s=0.05))
    return path, meta


def test_full_definition_has_every_dependency_once_like_rosbag2():
    text = msgdefs.full_definition("dct_interfaces/msg/PlantState")
    assert text.startswith(Path(msgdefs.find_definition_file(
        "dct_interfaces/msg/PlantState")).read_text())
    assert text.count(DELIM + "MSG: std_msgs/Header\n") == 1
    assert text.count(DELIM + "MSG: builtin_interfaces/Time\n") == 1
    clock = msgdefs.full_definition("rosgraph_msgs/msg/Clock")
    assert clock.count(DELIM + "MSG: builtin_interfaces/Time\n") == 1
    assert "std_msgs" not in clock


def test_type_hash_matches_rosbags_rihs01():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    for name in sorted(set(T.TOPIC_TYPES.values())):
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(msgdefs.full_definition(name), name))
        assert msgdefs.type_hash(name) == store.hash_rihs01(name), name


@settings(max_examples=60, deadline=None)
@given(frame=st.text(max_size=13), run_id=st.integers(0, 2**32 - 1),
       step=st.integers(0, 2**64 - 1), sec=st.integers(0, 2**31 - 1),
       nsec=st.integers(0, 999_999_999))
def test_cdr_prefix_reads_header_run_and_step(frame, run_id, step, sec, nsec):
    store = typestore()
    hdr = make("std_msgs/msg/Header", stamp=make("builtin_interfaces/msg/Time", sec=sec,
                                                  nanosec=nsec), frame_id=frame)
    for type_name in ("dct_interfaces/msg/EngineOutput", "dct_interfaces/msg/PlantState",
                      "dct_interfaces/msg/RunStatus"):
        data = bytes(store.serialize_cdr(make(type_name, header=hdr, run_id=run_id, step=step),
                                         type_name))
        p = cdr.stamped_prefix(data)
        assert (p.stamp_ns, p.run_id, p.step) == (sec * 10**9 + nsec, run_id, step)
    status = make("dct_interfaces/msg/RunStatus", header=hdr, run_id=run_id, step=step,
                  sim_time_s=0.5, state=2)
    s = cdr.run_status(bytes(store.serialize_cdr(status, "dct_interfaces/msg/RunStatus")))
    assert (s.run_id, s.step, s.sim_time_s, s.state) == (run_id, step, 0.5, 2)


def test_metadata_agrees_with_file_and_mcap_summary(synthetic_bag):
    from mcap.reader import make_reader
    path, meta = synthetic_bag
    on_disk = BagMetadata.load(path)
    assert on_disk.to_dict() == meta.to_dict()
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["syn_0.mcap"]
    with open(path / "syn_0.mcap", "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        stats = summary.statistics
        counts = {summary.channels[c].topic: n for c, n in stats.channel_message_counts.items()}
        assert summary.chunk_indexes and all(ci.compression == "zstd"
                                             for ci in summary.chunk_indexes)
        for ch in summary.channels.values():
            sch = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "cdr" and sch.encoding == "ros2msg"
            assert sch.name == T.TOPIC_TYPES[ch.topic]
            assert sch.data.decode() == msgdefs.full_definition(sch.name)
            assert parse_qos(ch.metadata["offered_qos_profiles"]) == [T.qos_spec(ch.topic)]
            assert ch.metadata["topic_type_hash"] == msgdefs.type_hash(sch.name)
        rosbag2_meta = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        assert len(rosbag2_meta) == 1
    assert info["message_count"] == stats.message_count == sum(counts.values())
    for t in info["topics_with_message_count"]:
        assert t["message_count"] == counts[t["topic_metadata"]["name"]]
        assert t["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
    assert info["starting_time"]["nanoseconds_since_epoch"] == stats.message_start_time
    assert info["duration"]["nanoseconds"] == stats.message_end_time - stats.message_start_time


def test_every_message_decodes_with_mcap_ros2_and_rosbags(synthetic_bag):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    path, meta = synthetic_bag
    steps = Counter()
    with open(path / "syn_0.mcap", "rb") as fh:
        for _, ch, _, msg in make_reader(fh, decoder_factories=[DecoderFactory()]
                                         ).iter_decoded_messages():
            if ch.topic != T.CLOCK:
                assert msg.step == steps[ch.topic]
            steps[ch.topic] += 1
    assert sum(steps.values()) == meta.message_count
    n = Counter()
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n[conn.topic] += 1
    assert n == steps


def test_reader_reads_a_rosbags_written_bag(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    store = typestore()
    path = tmp_path / "foreign"
    msgs = list(synthetic_run(SyntheticSpec(duration_s=0.003)))
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection(T.PLANT_STATE, T.TOPIC_TYPES[T.PLANT_STATE], typestore=store)
        for ns, m in msgs:
            w.write(conn, ns, m[T.PLANT_STATE])
    reader = BagReader(path)
    assert reader.topics()[T.PLANT_STATE].type == T.TOPIC_TYPES[T.PLANT_STATE]
    got = [(m.log_time_ns, m.data) for m in reader.messages()]
    assert got == [(ns, m[T.PLANT_STATE]) for ns, m in msgs]
    assert [o.step for _, o in reader.decoded()] == list(range(len(msgs)))


def test_truncated_file_yields_every_complete_chunk(tmp_path):
    path = tmp_path / "cut"
    w = BagWriter(path, chunk_size=4096, metadata_period_s=0.0)
    cid = w.add_topic(T.ENGINE_OUTPUT, T.TOPIC_TYPES[T.ENGINE_OUTPUT], [T.DATA_QOS])
    runs = list(synthetic_run(SyntheticSpec(duration_s=0.02)))
    for ns, m in runs:
        w.write(cid, ns, m[T.ENGINE_OUTPUT])
    assert w.chunks_written >= 5
    durable = BagMetadata.load(path).message_count      # counts of completed chunks
    assert 0 < durable < len(runs)
    # simulate a crash: drop the writer without closing it (its open chunk is lost)
    size = (path / "cut_0.mcap").stat().st_size
    copy = tmp_path / "crashed" / "cut"
    copy.mkdir(parents=True)
    shutil.copy(path / "cut_0.mcap", copy / "cut_0.mcap")
    shutil.copy(path / "metadata.yaml", copy / "metadata.yaml")
    for cut in (size, size - 1, size // 2):
        with open(copy / "cut_0.mcap", "r+b") as fh:
            fh.truncate(cut)
        reader = BagReader(copy)
        steps = [o.step for _, o in reader.decoded()]
        assert steps == list(range(len(steps)))
        if cut == size:
            assert len(steps) == durable
        assert reader.truncated
    w.close()


def test_writer_refuses_existing_bag_and_bad_compression(tmp_path):
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "x").write_text("")
    with pytest.raises(BagError):
        BagWriter(tmp_path / "b")
    with pytest.raises(BagError):
        BagWriter(tmp_path / "c", compression="gzip")


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_other_compressions_read_back(tmp_path, compression):
    meta = write_synthetic_bag(tmp_path / compression, SyntheticSpec(duration_s=0.005),
                               compression=compression)
    assert sum(BagReader(tmp_path / compression).count().values()) == meta.message_count


def test_qos_parsing_accepts_v8_strings_and_v9_lists():
    v9 = qos_yaml_string([T.STATUS_QOS])
    assert parse_qos(v9) == [T.STATUS_QOS]
    v8 = ("- history: 1\n  depth: 10\n  reliability: 1\n  durability: 1\n  deadline: {sec: 0, "
          "nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n  liveliness: 1\n  liveliness_lease_duration:"
          " {sec: 0, nsec: 0}\n  avoid_ros_namespace_conventions: false")
    assert parse_qos(v8) == [T.STATUS_QOS]
