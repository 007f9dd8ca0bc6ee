"""`dct-sim run` end to end: every node its own process, summary equal to `dct-sim reference`'s
(same format, same events), an existing bag refused, Ctrl-C stops every child (exit 130)."""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from conftest import VENV_BIN, no_traceback
from dct_sim.config import load_config
from dct_sim.cosim import simulate
from test_nodes_support import alive as _alive, children_of, wait_until


def _children_of(pid: int) -> list[int]:
    return list(children_of(pid))

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

DCT_SIM = str(VENV_BIN / "dct-sim")
SOAK = Path(__file__).resolve().parents[1] / "config" / "scenario_soak.yaml"   # a 10 s run


RUN_ONLY = ("wall_time_s", "tcu")     # what only a distributed run says (timing, who drove it)


def without_wall(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in RUN_ONLY}


def test_run_default_scenario_matches_reference(procs, tmp_path):
    out, summary = tmp_path / "bags" / "paper", tmp_path / "summary.json"
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}   # its own domain
    child = procs.start([DCT_SIM, "run", "--out", str(out), "--summary-json", str(summary)],
                        env=env, name="dct-sim-run")
    assert child.wait(240) == 0, child.describe()
    assert "ROS_DOMAIN_ID=" in child.stderr() and "private to this run" in child.stderr()
    assert "steps/s" in child.stderr() and "done: t =" in child.stderr()  # progress lines
    got = json.loads(summary.read_text())
    ref = simulate(load_config()).summary()
    assert set(got) == set(ref) | {"tcu"} and got["tcu"] == "tcu (lockstep)"
    assert without_wall(got) == json.loads(json.dumps(without_wall(ref)))
    assert "lockup_s" in child.stdout() and (out / "metadata.yaml").is_file()
    assert no_traceback([child.stdout(), child.stderr()])


def test_run_harmonic_engine(procs, tmp_path):
    """Also with the nodes started as their executables (--node-start exec, as ros2 run does;
    the default test above forks them), and with /clock at a set wall rate (--clock-rate,
    issue 21 item 3): the plant publishes it, sim time never goes back and ends at the last
    state, the rate is the one asked for, and the result is the monolith's all the same."""
    summary = tmp_path / "harmonic.json"
    child = procs.start([DCT_SIM, "run", "--engine", "harmonic", "--exchange-step", "0.0005",
                         "--out", str(tmp_path / "h"), "--summary-json", str(summary), "--quiet",
                         "--node-start", "exec", "--clock-rate", "50"], name="dct-sim-run")
    assert child.wait(240) == 0, child.describe()
    got = json.loads(summary.read_text())
    ref = simulate(load_config(), "harmonic", 0.0005).summary()
    assert got["engine"] == "harmonic"
    assert without_wall(got) == json.loads(json.dumps(without_wall(ref)))

    from dct_sim import topics as T
    from dct_sim.bags.reader import BagReader
    bag = BagReader(tmp_path / "h")
    clocks = [(m.publish_time_ns, m.log_time_ns) for m in bag.messages([T.CLOCK])]
    states = [m.log_time_ns for m in bag.messages([T.PLANT_STATE])]
    sim = [ns for _, ns in clocks]
    assert sim == sorted(sim) and sim[0] == 0 and sim[-1] == states[-1], sim[-3:]
    rated = clocks[1:-1]                 # the plant's at 50 Hz (first: START's, last: the end)
    assert len(rated) >= 5, len(rated)
    span_s = (rated[-1][0] - rated[0][0]) * 1e-9         # wall, as the recorder received them
    steps = (rated[-1][1] - rated[0][1]) // 500_000       # exchange steps between them
    n = len(rated) - 1
    print(f"/clock: {len(clocks)} messages, {n / span_s:.1f} Hz over {span_s:.2f} s of wall "
          f"time, {steps} steps")
    # at most once a period (a step that takes longer delays the next one: no bursts)
    assert n <= 50.0 * span_s * 1.1 + 2, (n, span_s)
    assert n >= 0.5 * min(steps, 50.0 * span_s), (n, span_s, steps)


def test_run_refuses_existing_bag(procs, tmp_path):
    out = tmp_path / "exists"
    out.mkdir()
    child = procs.start([DCT_SIM, "run", "--out", str(out)], name="dct-sim-run")
    assert child.wait(60) == 2
    lines = [x for x in child.stderr().splitlines() if x.strip()]
    assert len(lines) == 1 and "already exists" in lines[0]


def test_forked_nodes_look_like_their_executables(procs, tmp_path):
    """--node-start fork (the default): every node is a child in its own session, named in ps
    as its console script, stdin /dev/null, and holding none of the command's files (the
    domain lock above all: a node that outlived the command would keep the domain taken)."""
    from dct_sim import rosenv
    child = procs.start([DCT_SIM, "run", "--config", str(SOAK), "--out", str(tmp_path / "f"),
                         "--node-start", "fork"], name="dct-sim-run")
    assert wait_until(lambda: "steps/s" in child.stderr() or not child.running(), 120), \
        child.describe()
    kids = children_of(child.pid)
    names = {}
    for pid, cmd in kids.items():
        assert cmd.startswith("dct-sim-"), (pid, cmd)
        name = cmd.split()[0][len("dct-sim-"):]
        names[name] = pid
        assert Path(f"/proc/{pid}/comm").read_text().strip() == ("dct-" + name)[:15], cmd
        assert os.getsid(pid) == pid and os.getpgid(pid) == pid, (pid, cmd)
        assert os.readlink(f"/proc/{pid}/fd/0") == os.devnull, (pid, cmd)
        held = [os.readlink(f"/proc/{pid}/fd/{fd}") for fd in os.listdir(f"/proc/{pid}/fd")]
        locks = [f for f in held if f.startswith(str(rosenv.LOCK_DIR))]
        assert not locks, (cmd, locks)
    assert set(names) == {"engine", "actuator", "plant", "tcu", "recorder", "sim_clock"}, kids
    os.kill(child.pid, signal.SIGINT)
    assert child.wait(10) == 130, child.describe()
    assert no_traceback([child.stderr()])


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupt_stops_every_child(procs, tmp_path, sig, code):
    out = tmp_path / "interrupted"
    child = procs.start([DCT_SIM, "run", "--config", str(SOAK), "--out", str(out)],
                        name="dct-sim-run")
    assert wait_until(lambda: "steps/s" in child.stderr() or not child.running(), 120), \
        child.describe()
    assert child.running(), child.describe()
    # the run's own python process: the console script may have re-executed itself
    kids = _children_of(child.pid)
    assert len(kids) >= 6, kids
    t0 = time.monotonic()
    os.kill(child.pid, sig)
    assert child.wait(5) == code, child.describe()
    assert wait_until(lambda: not any(_alive(k) for k in kids), 3.0 - (time.monotonic() - t0))
    gone = time.monotonic() - t0
    assert gone < 3.0
    print(f"{sig.name}: exit {code} and every child gone {gone:.2f} s after the signal")
    assert "interrupted" in child.stderr()
    assert no_traceback([child.stderr()])
    assert (out / "metadata.yaml").is_file()        # the recorder finalized the bag
    # ... readable by the mcap library, summary and all, every recorded step whole
    from bag_check import read_bag
    bag = read_bag(out)
    assert bag.finalized
    (run_id,) = bag.run_ids()
    complete = bag.complete_steps(run_id)
    assert complete and complete == set(range(len(complete)))
    custom = bag.metadata["rosbag2_bagfile_information"].get("custom_data") or {}
    assert "recording" not in custom


def test_dead_node_reported_in_one_line(procs, tmp_path):
    out = tmp_path / "dead"
    child = procs.start([DCT_SIM, "run", "--config", str(SOAK), "--out", str(out)],
                        name="dct-sim-run")
    assert wait_until(lambda: "steps/s" in child.stderr() or not child.running(), 120), \
        child.describe()
    plant = [k for k in _children_of(child.pid)
             if b"dct-sim-plant" in Path(f"/proc/{k}/cmdline").read_bytes()]
    assert plant, _children_of(child.pid)
    os.kill(plant[0], signal.SIGKILL)
    assert child.wait(30) == 1, child.describe()
    first = [x for x in child.stderr().splitlines() if x.startswith("dct-sim run: failed")]
    assert first, child.stderr()
    assert "plant" in first[0] and "step" in first[0] and str(out) in first[0], first[0]
    assert no_traceback([child.stderr()])
