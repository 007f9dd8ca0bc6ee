"""`dct-sim replay` in a real process; a subscriber in this process compares with the bag."""
from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import pytest

from conftest import no_traceback
from dct_sim import topics as T
from dct_sim.bags.reader import BagReader
from dct_sim.bags.synthetic import SyntheticSpec, synthetic_run, typestore, write_synthetic_bag

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")
DCT_SIM = str(Path(sys.executable).parent / "dct-sim")


def subscribe_raw(observer, topics):
    got: dict[str, list[bytes]] = {t: [] for t in topics}
    subs = []
    for t in topics:
        subs.append(observer.node.create_subscription(
            T.message_class(t), t, got[t].append, T.qos_for(t), raw=True))
    return got, subs


def same_payload(got: bytes, sent: bytes) -> bool:
    """DDS may pad a serialized payload to a multiple of 4 bytes; the content is identical."""
    return got[:len(sent)] == sent and not got[len(sent):].strip(b"\0") and len(got) - len(sent) < 4


def run_replay(procs, bag: Path, *args: str):
    return procs.start([DCT_SIM, "replay", str(bag), "--wait-subscribers", "15",
                        *args], name="replay")


def test_replay_republishes_what_was_recorded(procs, tmp_path, ros_observer):
    bag = tmp_path / "rec"
    write_synthetic_bag(bag, SyntheticSpec(duration_s=0.03))   # 300 steps
    expected = {t: [] for t in T.LOCKSTEP_DATA_TOPICS}
    stamps = []
    for m in BagReader(bag).messages():
        if m.topic in expected:
            expected[m.topic].append(m.data)
        if not stamps or m.log_time_ns > stamps[-1]:
            stamps.append(m.log_time_ns)
    from rosgraph_msgs.msg import Clock
    got, subs = subscribe_raw(ros_observer, T.LOCKSTEP_DATA_TOPICS)
    clocks: list[int] = []
    subs.append(ros_observer.node.create_subscription(
        Clock, T.CLOCK, lambda c: clocks.append(c.clock.sec * 10**9 + c.clock.nanosec),
        T.qos_for(T.CLOCK)))
    try:
        rp = run_replay(procs, bag, "--rate", "0.02")     # 30 ms recorded -> 1.5 s
        done = lambda: (all(len(got[t]) == len(expected[t]) for t in expected)  # noqa: E731
                        and len(clocks) >= len(stamps))
        ros_observer.spin_until(lambda: done() or not rp.running(), 30)
        ros_observer.spin_until(done, 3)
        assert rp.wait(10) == 0, rp.describe()
        for t in expected:
            assert len(got[t]) == len(expected[t]), t
            assert all(same_payload(g, e) for g, e in zip(got[t], expected[t])), t  # in order
        assert clocks == stamps                        # /clock from the recorded stamps
        assert "replayed 1200 messages on 4 topics, 300 /clock" in rp.stdout()
        assert no_traceback([rp.stderr()])
    finally:
        for s in subs:
            ros_observer.node.destroy_subscription(s)


def test_replay_of_a_rosbags_written_bag_with_topic_filter(procs, tmp_path, ros_observer):
    from rosbags.rosbag2 import StoragePlugin, Writer
    store = typestore()
    bag = tmp_path / "foreign"
    msgs = list(synthetic_run(SyntheticSpec(duration_s=0.005)))
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {t: w.add_connection(t, T.TOPIC_TYPES[t], typestore=store)
                 for t in (T.PLANT_STATE, T.ENGINE_OUTPUT)}
        for ns, m in msgs:
            for t, c in conns.items():
                w.write(c, ns, m[t])
    got, subs = subscribe_raw(ros_observer, [T.PLANT_STATE, T.ENGINE_OUTPUT])
    try:
        rp = run_replay(procs, bag, "--rate", "0", "--topics", T.PLANT_STATE)
        ros_observer.spin_until(lambda: len(got[T.PLANT_STATE]) == len(msgs), 30)
        assert rp.wait(10) == 0, rp.describe()
        sent = [m[T.PLANT_STATE] for _, m in msgs]
        assert len(got[T.PLANT_STATE]) == len(sent)
        assert all(same_payload(g, e) for g, e in zip(got[T.PLANT_STATE], sent))
        ros_observer.spin_until(lambda: False, 0.3)
        assert got[T.ENGINE_OUTPUT] == []
    finally:
        for s in subs:
            ros_observer.node.destroy_subscription(s)


def test_replay_loop_stops_cleanly_on_sigint(procs, tmp_path):
    bag = tmp_path / "loop"
    write_synthetic_bag(bag, SyntheticSpec(duration_s=0.002))
    rp = procs.start([DCT_SIM, "replay", str(bag), "--loop", "--rate", "0.01"], name="replay")
    time.sleep(2.0)
    assert rp.running(), rp.describe()
    t0 = time.monotonic()
    code = rp.stop(signal.SIGINT, timeout=5)
    assert code == 130 and time.monotonic() - t0 < 1.5, rp.describe()
    assert no_traceback([rp.stderr()])


def test_replay_user_errors_are_one_line(procs, tmp_path):
    bag = tmp_path / "e"
    write_synthetic_bag(bag, SyntheticSpec(duration_s=0.001))
    for args in ([str(tmp_path / "missing")], [str(bag), "--topics", "/nope"]):
        rp = procs.start([DCT_SIM, "replay", *args], name="replay")
        assert rp.wait(20) == 2, rp.describe()
        lines = rp.stderr().strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("dct-sim replay: error:"), rp.describe()


def test_replay_clock_at_a_set_rate(procs, tmp_path, ros_observer):
    """Issue 21 item 3: `--clock-rate 50` gives /clock at 50 Hz of wall time (measured within
    10 %), sim time never going back and advancing with the playback rate, and the bag's last
    time at the end; the data messages are all there."""
    bag = tmp_path / "rec"
    write_synthetic_bag(bag, SyntheticSpec(duration_s=0.03))   # 300 steps of 0.1 ms
    last_ns = max(m.log_time_ns for m in BagReader(bag).messages())
    from rosgraph_msgs.msg import Clock
    got, subs = subscribe_raw(ros_observer, T.LOCKSTEP_DATA_TOPICS)
    clocks: list[tuple[float, int]] = []
    subs.append(ros_observer.node.create_subscription(
        Clock, T.CLOCK, lambda c: clocks.append((time.monotonic(),
                                                 c.clock.sec * 10**9 + c.clock.nanosec)),
        T.qos_for(T.CLOCK)))
    try:
        rp = run_replay(procs, bag, "--rate", "0.01", "--clock-rate", "50")   # 30 ms -> 3 s
        ros_observer.spin_until(lambda: not rp.running(), 60)
        ros_observer.spin_until(lambda: clocks and clocks[-1][1] == last_ns, 3)
        assert rp.wait(10) == 0, rp.describe()
    finally:
        for s in subs:
            ros_observer.node.destroy_subscription(s)
    values = [ns for _, ns in clocks]
    assert values == sorted(values) and values[-1] == last_ns, values[-5:]
    assert all(len(v) > 0 for v in got.values())
    steady = [t for t, ns in clocks[1:-1]]                   # the grid, without the last one
    rate_hz = (len(steady) - 1) / (steady[-1] - steady[0])
    span_s = (values[-2] - values[0]) * 1e-9
    print(f"/clock: {len(clocks)} messages, {rate_hz:.1f} Hz of wall time, "
          f"{span_s * 1e3:.1f} ms of recorded time")
    assert abs(rate_hz - 50.0) < 5.0, rate_hz
    assert 0.02 < span_s <= 0.03 + 1e-9, span_s         # it follows the recorded time
    assert no_traceback([rp.stderr()])


def test_replay_clock_rate_refuses_bad_values(procs, tmp_path):
    bag = tmp_path / "rec"
    write_synthetic_bag(bag, SyntheticSpec(duration_s=0.01))
    for args in (["--clock-rate", "-1"], ["--clock-rate", "50", "--rate", "0"]):
        rp = procs.start([DCT_SIM, "replay", str(bag), *args], name="replay")
        assert rp.wait(30) == 2, rp.describe()
        lines = [x for x in rp.stderr().splitlines() if x.strip()]
        assert len(lines) == 1 and "clock rate" in lines[0], lines
