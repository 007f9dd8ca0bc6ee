"""`dct-sim summary BAG`: the summary of a recorded run equals the one `dct-sim run` printed and
wrote, for a lockstep bag, a bag cut short (said so: complete false, one warning line) and a
bag recorded with a TCU outside the lockstep (its commands carry run_id 0); one line and a
non-zero exit for a missing, corrupt or foreign bag."""
from __future__ import annotations

import json
import shutil
import sys

import pytest

from cli_support import run_cli
from conftest import REPO, VENV_BIN, no_traceback
from test_foreign_tcu import FOREIGN_TCU
from test_nodes_support import participants_param, run_clock, start_node, start_recorder

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

DCT_SIM = str(VENV_BIN / "dct-sim")
H = 1e-4                          # the paper scenario's step: 2,000 steps, several chunks
H_FAST = 0.001                    # a coarse step for the free-running run (every event happens)


def summary(*args, check=True):
    p = run_cli([DCT_SIM, "summary", *map(str, args)], timeout=120)
    assert no_traceback([p.stdout, p.stderr]), p.stderr
    if check:
        assert p.returncode == 0, p.stderr
    return p


@pytest.fixture(scope="module")
def lockstep_run(module_procs, tmp_path_factory):
    """A bag recorded by `dct-sim run`, its --summary-json and its stdout."""
    d = tmp_path_factory.mktemp("lockstep")
    bag, js = d / "bag", d / "run.json"
    child = module_procs.start([DCT_SIM, "run", "--out", str(bag), "--summary-json", str(js),
                                "--quiet", "--exchange-step", repr(H)], name="dct-sim-run")
    assert child.wait(240) == 0, child.describe()
    return bag, json.loads(js.read_text()), child.stdout()


def test_summary_of_a_lockstep_bag_equals_the_runs(lockstep_run):
    bag, ran, run_stdout = lockstep_run
    got = json.loads(summary(bag, "--json").stdout)
    assert set(got) == set(ran)                        # same schema, no "complete" key
    assert {k: v for k, v in got.items() if k != "wall_time_s"} == \
        {k: v for k, v in ran.items() if k != "wall_time_s"}
    # wall time: an estimate from the RunStatus send times in the bag (statuses every 0.5 s)
    assert got["wall_time_s"] is None or 0 <= got["wall_time_s"] <= ran["wall_time_s"] + 1.0
    assert ran["events"]["lockup_s"] is not None
    text = summary(bag).stdout
    # every event, stick-slip, peak and impulse line the run printed
    for line in run_stdout.splitlines()[1:12]:
        assert line in text, (line, text)
    assert "TCU lockstep" in text and "INCOMPLETE" not in text


def test_summary_of_a_bag_cut_short(lockstep_run, tmp_path):
    bag, ran, _ = lockstep_run
    cut = tmp_path / "cut"
    shutil.copytree(bag, cut)
    (mcap,) = cut.glob("*.mcap")
    # as a crash leaves it: cut 100 bytes into a chunk (it, the later chunks, the summary
    # section and the footer lost): the latest chunk whose loss costs steps of the run (how
    # the steps fall into chunks depends on the run's timing)
    from mcap.reader import make_reader
    from dct_sim.bags.series import series_from_bag
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate, summarise
    data = mcap.read_bytes()
    with open(mcap, "rb") as fh:
        starts = sorted(c.chunk_start_offset for c in make_reader(fh).get_summary().chunk_indexes)
    full = simulate(load_config(), exchange_step_s=H).series
    for start in reversed(starts):
        mcap.write_bytes(data[: start + 100])
        try:
            n = len(series_from_bag(cut, exchange_step_s=H))
        except ValueError:                 # nothing whole before this chunk
            continue
        if n < len(full):
            break
    else:
        pytest.fail(f"no chunk of {bag} holds run steps ({starts})")
    p = summary(cut, "--json")
    got = json.loads(p.stdout)
    assert got["complete"] is False
    assert any("cut short" in why for why in got["incomplete"]), got["incomplete"]
    warning = [x for x in p.stderr.splitlines() if x.strip()]
    assert len(warning) == 1 and "incomplete" in warning[0] and "steps read" in warning[0]
    # the steps that were read: a prefix of the run, summarised as the reference would be
    assert 0 < n < len(full) and got["steps_read"] == n
    assert got["sim_time_s"] == pytest.approx((n - 1) * H)
    ref = json.loads(json.dumps(summarise(full[:n], "mean", H, 0.0)))
    assert got["events"] == ref["events"] and got["peak_sync_torque_nm"] == ref["peak_sync_torque_nm"]
    assert "INCOMPLETE" in summary(cut).stdout


def test_summary_of_a_bag_whose_recorder_was_killed(procs, tmp_path):
    """The real thing: the recorder SIGKILLed mid-run (metadata.yaml still says the recording
    is in progress, the file has no summary section): the steps on disk are summarised."""
    import os
    import signal
    from conftest import wait_for
    from dct_sim.bags.metadata import BagMetadata
    from test_reliability import _node_pid
    out = tmp_path / "killed"
    soak = REPO / "config" / "scenario_soak.yaml"          # 10 s: long enough to kill it in
    run = procs.start([DCT_SIM, "run", "--config", str(soak), "--out", str(out), "--quiet"],
                      name="dct-sim-run")

    def chunk_on_disk():                 # the recorder rewrites metadata.yaml per chunk
        try:
            meta = BagMetadata.load(out)
        except Exception:                # noqa: BLE001  (not there yet, or being rewritten)
            return False
        done = meta.topic("/dct/actuator/output")     # steps of the run in complete chunks
        return "recording" in meta.custom_data and done is not None and done.message_count > 50
    assert wait_for(chunk_on_disk, 90), run.describe()
    assert run.running(), run.describe()               # a 10 s run: ended early means it failed
    os.killpg(_node_pid(run.pid, "recorder"), signal.SIGKILL)
    assert run.wait(30) == 1, run.describe()
    p = summary(out, "--json")
    got = json.loads(p.stdout)
    assert got["complete"] is False
    # dct-sim run saw its recorder die and said so in metadata.yaml (dct_sim.bags.salvage)
    assert any("recording was cut short (recorder killed by signal 9)" in why
               for why in got["incomplete"]), got
    assert len([x for x in p.stderr.splitlines() if x.strip()]) == 1
    from dct_sim.bags.series import series_from_bag
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate, summarise
    config = load_config(soak)
    h = config.scenario.exchange_step_s
    n = len(series_from_bag(out, exchange_step_s=h))
    assert 0 < n < 100_000
    # the reference's same steps (deterministic: a prefix of the whole run)
    full = simulate(config.replace_scenario(end_time_s=(n + 1) * h)).series
    assert len(full) > n
    ref = json.loads(json.dumps(summarise(full[:n], "mean", h, 0.0)))
    assert got["events"] == ref["events"] and got["sim_time_s"] == ref["sim_time_s"]


def test_summary_of_a_bag_with_a_free_running_tcu(procs, tmp_path):
    script = tmp_path / "foreign_tcu.py"
    script.write_text(FOREIGN_TCU)
    ours = ("engine", "actuator", "plant")
    for name in ours:
        start_node(procs, name)
    bag = tmp_path / "free"
    # the recorder waits for the lockstep data of each step, not for the TCU's commands
    rec = start_recorder(procs, bag, "expected_topics:=[/dct/plant/state,/dct/engine/output,"
                         "/dct/actuator/output]")
    tcu = procs.start([sys.executable, str(script), "free"], name="foreign_tcu")
    code, out, err = run_clock(procs, participants_param(ours + ("recorder",)),
                               f"scenario.exchange_step_s:={H_FAST}")
    assert code == 0, out + err + tcu.describe()
    assert rec.wait(20) == 0, rec.describe()
    from dct_sim.bags.series import series_from_bag
    series, info = series_from_bag(bag, with_info=True)
    assert info["tcu"] == "free-running"
    assert series["engage_command"].any()        # the run_id-0 commands were found
    got = json.loads(summary(bag, "--json").stdout)
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate
    ref = simulate(load_config(), exchange_step_s=H_FAST).summary()
    assert set(got) == set(ref) | {"tcu"} and got["tcu"] == "tcu (free-running)"
    assert got["events"]["lockup_s"] is not None
    # the actuator's solenoid follows the first command after its 50 ms delay
    assert got["events"]["solenoid_on_s"] == pytest.approx(0.05, abs=0.02)
    assert "TCU free-running" in summary(bag).stdout


def test_summary_refuses_missing_corrupt_and_foreign_bags(tmp_path):
    (tmp_path / "corrupt").mkdir()
    (tmp_path / "corrupt" / "x_0.mcap").write_bytes(b"\x89MCAP0\r\n" + b"garbage" * 100)
    (tmp_path / "foreign").mkdir()
    from dct_sim.bags.writer import BagWriter
    from dct_sim import topics as T
    w = BagWriter(tmp_path / "foreign" / "b")
    w.add_topic(T.CLOCK, T.TOPIC_TYPES[T.CLOCK], [T.DATA_QOS])
    w.close()
    (tmp_path / "notes.txt").write_text("not a bag")
    for path in (tmp_path / "missing", tmp_path / "corrupt", tmp_path / "foreign" / "b",
                 tmp_path / "notes.txt"):
        p = summary(path, check=False)
        lines = [x for x in p.stderr.splitlines() if x.strip()]
        assert p.returncode == 1 and len(lines) == 1, (path, p.stderr)
        assert lines[0].startswith("dct-sim summary: error:") and str(path.name) in lines[0]
        assert p.stdout == ""
