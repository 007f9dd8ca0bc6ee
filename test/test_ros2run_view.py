"""The `ros2 run` user's view (docs/NODES.md, "Running by hand"): every node started by hand, one
by one, takes `config_file`, and logs through the ROS logger one line when it is ready (role,
domain, what it waits for), one when a run starts and one when it ends; every bag holds the
run's first and last /clock; `replay` logs start, progress (at most every 2 s) and end. Real
processes on the session's private domain; the bag read back with the `mcap` library."""
from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from conftest import REPO, no_traceback
from test_nodes_support import (PARTICIPANTS, participants_param, run_clock, start_node,
                                start_recorder)

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

CONFIG = REPO / "config" / "scenario_paper.yaml"
RUN_ID = 424242
H = 1e-3
END_S = 0.02                       # 21 steps: far shorter than the 0.5 s status/clock period
LOGLINE = re.compile(r"^\[(INFO|WARN|ERROR)\] \[(\d+\.\d+)\] \[([^\]]+)\]: (.*)$", re.M)


def log_lines(text: str, node: str) -> list[tuple[str, float, str]]:
    """(level, wall time, message) of every ROS logger line of ``node`` in ``text``."""
    return [(lvl, float(t), msg) for lvl, t, who, msg in LOGLINE.findall(text) if who == node]


def messages(text: str, node: str) -> list[str]:
    return [m for _, _, m in log_lines(text, node)]


def one(lines: list[str], pattern: str) -> re.Match:
    found = [m for m in (re.fullmatch(pattern, line) for line in lines) if m]
    assert len(found) == 1, f"{pattern!r} in {lines}"
    return found[0]


@pytest.fixture(scope="module")
def by_hand(module_procs, ros_domain_id, tmp_path_factory):
    """A short run as a user starts it: each node by hand with the same config_file, then
    sim_clock. Returns the children, sim_clock's output and the bag."""
    cfg = f"config_file:={CONFIG}"
    bag = tmp_path_factory.mktemp("by_hand") / "run1"
    nodes = {name: start_node(module_procs, name, cfg) for name in PARTICIPANTS}
    nodes["recorder"] = start_recorder(module_procs, bag, cfg)
    code, out, err = run_clock(module_procs, cfg, f"run_id:={RUN_ID}",
                               participants_param(PARTICIPANTS + ("recorder",)),
                               f"scenario.exchange_step_s:={H}", f"scenario.end_time_s:={END_S}")
    assert code == 0, out + err
    assert nodes["recorder"].wait(20) == 0, nodes["recorder"].describe()
    for name in PARTICIPANTS:                  # long-lived: they wait for the next run
        assert nodes[name].running(), nodes[name].describe()
        assert nodes[name].stop() == 0, nodes[name].describe()
    return nodes, out, err, bag


@pytest.mark.parametrize("role", PARTICIPANTS)
def test_participant_logs_ready_start_end(by_hand, ros_domain_id, role):
    nodes, *_ = by_hand
    text = nodes[role].stderr()
    lines = messages(text, role)
    ready = lines.index(f"joined as {role}, waiting for sim_clock's START on domain "
                        f"{ros_domain_id}")
    start = lines.index(one(lines, rf"run {RUN_ID} started: exchange step 0\.001 s, roster "
                                   r"engine, actuator, plant, tcu, recorder").group(0))
    end = one(lines, rf"run {RUN_ID} ended: done \(final step computed\), (\d+) steps in "
                     r"([0-9.]+) s wall; waiting for the next run")
    assert ready < start < lines.index(end.group(0))
    assert int(end.group(1)) == round(END_S / H) + 1 and float(end.group(2)) > 0
    assert len(lines) <= 6, lines              # nothing per step
    assert no_traceback([text])


def test_recorder_takes_config_file_and_logs_its_run(by_hand, ros_domain_id):
    nodes, _out, _err, bag = by_hand
    lines = messages(nodes["recorder"].stderr(), "recorder")
    assert f"joined as recorder, waiting for sim_clock's START (recording to {bag}) on domain " \
        f"{ros_domain_id}" in lines
    one(lines, rf"run {RUN_ID} started: .*; recording to {re.escape(str(bag))}")
    end = one(lines, rf"run {RUN_ID} ended: done \(final step recorded\), (\d+) steps in "
                     rf"[0-9.]+ s wall; bag {re.escape(str(bag))}; exiting")
    assert int(end.group(1)) == round(END_S / H) + 1
    custom = yaml.safe_load((bag / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]["custom_data"]
    from dct_sim.config import load_config
    from dct_sim.study.definition import config_digest
    assert custom["config_file"] == str(CONFIG.resolve())
    assert custom["config_sha256"] == config_digest(load_config(CONFIG))


def test_sim_clock_logs_ready_start_and_its_end_line(by_hand, ros_domain_id):
    _nodes, out, err, _bag = by_hand
    lines = messages(err, "sim_clock")
    assert f"ready as sim_clock, waiting for engine, actuator, plant, tcu, recorder to join on " \
        f"domain {ros_domain_id}" in lines
    one(lines, rf"run {RUN_ID} started: exchange step 0\.001 s, roster engine, actuator, plant, "
               rf"tcu, recorder; ends at {END_S:g} s or [0-9.]+ s after the DOF merge")
    # its end line stays the one `dct-sim run` and the tests read (stdout when done)
    assert re.search(rf"^sim_clock: run {RUN_ID} done: .*\[{round(END_S / H) + 1} steps in "
                     r"[0-9.]+ s wall", out, re.M), out


def test_short_run_bag_has_first_and_last_clock(by_hand):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    _nodes, _out, _err, bag = by_hand
    clocks, states = [], []
    with open(next(Path(bag).glob("*.mcap")), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, msg in reader.iter_decoded_messages(
                topics=["/clock", "/dct/plant/state"]):
            if channel.topic == "/clock":
                clocks.append(msg.clock.sec * 10**9 + msg.clock.nanosec)
            elif msg.run_id == RUN_ID:
                states.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    assert len(clocks) >= 2, clocks
    assert clocks[0] == 0                          # published with START
    assert clocks[-1] == max(states) == round(round(END_S / H) * H * 1e9)   # the run's end time
    assert clocks == sorted(clocks)


def test_recorder_refuses_a_bad_config_file_in_one_line(procs, tmp_path):
    rec = start_recorder(procs, tmp_path / "bag", f"config_file:={tmp_path / 'missing.yaml'}")
    assert rec.wait(30) == 2, rec.describe()
    err = rec.stderr().strip().splitlines()
    assert len(err) == 1 and err[0].startswith("recorder: error: ") and "missing.yaml" in err[0], err
    assert no_traceback([rec.stderr()])


def test_replay_logs_start_progress_end(by_hand, procs):
    _nodes, _out, _err, bag = by_hand
    rate = 0.004                       # 0.02 s recorded -> ~5 s of wall time: two progress lines
    rp = start_node(procs, "replay", f"bag_path:={bag}", f"rate:={rate}",
                    f"config_file:={CONFIG}")
    assert rp.wait(60) == 0, rp.describe()
    lines = log_lines(rp.stderr(), "replay")
    text = [m for _, _, m in lines]
    start = one(text, rf"replay of {re.escape(str(bag))} started: (\d+) messages on (\d+) "
                      rf"topics, rate {rate:g}, /clock from the stamps")
    end = one(text, rf"replay of {re.escape(str(bag))} ended: done, (\d+) messages, (\d+) "
                    r"/clock in ([0-9.]+) s wall")
    assert end.group(1) == start.group(1)
    progress = [(t, m) for _, t, m in lines if m.startswith("played ")]
    assert 1 <= len(progress) <= float(end.group(3)) / 2.0 + 1, progress
    times = [t for t, _ in progress]
    assert all(b - a >= 1.99 for a, b in zip(times, times[1:])), times
    for _, m in progress:
        assert re.fullmatch(rf"played [0-9.]+ s of recorded time, \d+ of "
                            rf"{start.group(1)} messages", m), m
    assert not [m for lvl, _, m in lines if lvl != "INFO"], lines   # same config: no warning
    assert no_traceback([rp.stderr()])
