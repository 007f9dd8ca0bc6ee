"""Progress that tells the truth, and statuses believed only from the run's own master
(issues 17.7, 18.1, 18.4): `dct-sim run`'s progress reaches 100 % exactly once and never repeats
a line; a foreign process publishing bogus RunStatus messages on the run's domain changes
nothing and is named; a sim_clock stopped as the run reaches lockup is named within seconds,
and the bag's metadata says what it holds."""
from __future__ import annotations

import io
import json
import os
import re
import signal
import sys
import textwrap
import time

import pytest

from conftest import VENV_BIN, no_traceback
from test_nodes_support import alive as _alive, children_of as _kids, wait_until

DCT_SIM = str(VENV_BIN / "dct-sim")
STEP = "0.0002"            # the paper's scenario in ~1,040 steps: several progress lines
PERCENT = re.compile(r"\(\s*([0-9.]+) %\)")


# ------------------------------------------------------------------------- the pure parts

def test_run_end_percent_never_reaches_100_before_done():
    from dct_sim.run import LOCKED, RunEnd
    end = RunEnd(0.4, 0.05)
    assert end.percent(0.1) == pytest.approx(25.0)            # before lockup: of end_time_s
    end.note(0.15, LOCKED)
    end.note(0.18, LOCKED)                                    # the first one bounds it
    assert end.end_s() == pytest.approx(0.2)
    assert end.percent(0.15) == pytest.approx(75.0)
    assert end.percent(0.2) == 99.9 and end.percent(0.3) == 99.9
    assert end.percent(0.2, done=True) == 100.0
    end.note(float("nan"), LOCKED)
    assert end.end_s() == pytest.approx(0.2)


class _Tty(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize("tty", [True, False])
def test_progress_printer_updates_one_terminal_line_and_never_repeats_in_a_log(tty):
    from dct_sim.run import ProgressPrinter
    stream = _Tty() if tty else io.StringIO()
    p = ProgressPrinter(stream)
    for line in ("a", "a", "b", "b", "b"):
        p.show(line)
    p.say("warning: x")
    p.show("c")
    p.finish("done")
    if tty:
        assert stream.getvalue() == "\ra\x1b[K\rb\x1b[K\nwarning: x\n\rc\x1b[K\rdone\x1b[K\n"
    else:
        assert stream.getvalue() == "a\nb\nwarning: x\nc\ndone\n"


# ----------------------------------------------------------------------- real runs

def _progress_lines(stderr: str) -> list[str]:
    return [x for x in stderr.splitlines() if x.startswith("  t =") or x.startswith("  done:")
            or x.startswith("  FAILED:") or x.startswith("  waiting for")]


def _assert_truthful_progress(stderr: str) -> list[float]:
    lines = _progress_lines(stderr)
    assert len(lines) == len(set(lines)), lines                 # never the same line twice
    percents = [float(m.group(1)) for x in lines if (m := PERCENT.search(x))]
    assert percents.count(100.0) == 1 and percents[-1] == 100.0, lines
    assert percents == sorted(percents), lines                  # it only goes forward
    assert lines[-1].startswith("  done:"), lines
    return percents


SPOOFER = textwrap.dedent('''
    """A foreign process (plain rclpy): bogus RunStatus messages on /dct/run/status, with the
    run id it sniffs, until stopped."""
    import itertools, time
    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from dct_interfaces.msg import RunStatus

    QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    rclpy.init()
    node = rclpy.create_node("status_spoofer")
    pub = node.create_publisher(RunStatus, "/dct/run/status", QOS)
    run = [0]
    node.create_subscription(RunStatus, "/dct/run/status",
                             lambda m: run.__setitem__(0, m.run_id or run[0]), QOS)
    bogus = itertools.cycle([
        (RunStatus.STATE_RUNNING, 1.1665446657695748e30, 7),
        (RunStatus.STATE_RUNNING, float("nan"), 7),
        (RunStatus.STATE_FAILED, 66.6, 3),
        (RunStatus.STATE_DONE, 77.7, 7)])
    sent = 0
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.02)
            state, t, phase = next(bogus)
            m = RunStatus(run_id=run[0], step=123456789, sim_time_s=t, state=state, phase=phase,
                          reason="spoofed", participants=["engine"])
            pub.publish(m)
            sent += 1
            if sent % 50 == 0:
                print("sent", sent, "run", run[0], flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        print("sent", sent, flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
''')


def test_statuses_from_a_foreign_process_are_ignored_and_named(procs, tmp_path):
    from dct_sim import rosenv
    assert "dct_sim" not in SPOOFER
    domain = rosenv.pick_free_domain_id()            # held until the end: the run's, by hand
    try:
        script = tmp_path / "spoofer.py"
        script.write_text(SPOOFER)
        spoofer = procs.start([sys.executable, str(script)], name="status_spoofer",
                              extra_env={"ROS_DOMAIN_ID": str(domain)})
        assert wait_until(lambda: rosenv.domain_ports_in_use(domain) or not spoofer.running(),
                          30), spoofer.describe()
        summary = tmp_path / "summary.json"
        run = procs.start([DCT_SIM, "run", "--exchange-step", STEP, "--out", str(tmp_path / "b"),
                           "--summary-json", str(summary)],
                          extra_env={"ROS_DOMAIN_ID": str(domain)}, name="dct-sim-run")
        code = run.wait(240)
        spoofer.stop()
    finally:
        rosenv.release_domain_id(domain)
    err = run.stderr()
    assert code == 0, run.describe()
    assert "sent" in spoofer.stdout() and int(spoofer.stdout().split()[-1]) > 50, \
        spoofer.describe()
    # its progress never shows the bogus times, and is the truth about our run
    lines = _progress_lines(err)
    assert not any("nan" in x or "e+" in x or "1166544" in x for x in lines), lines
    percents = _assert_truthful_progress(err)
    assert len(percents) >= 3, lines
    times = [float(m.group(1)) for x in lines if (m := re.search(r"t =\s*([0-9.]+) ms", x))]
    assert max(times) <= 400.0, times
    # named: a warning names the foreign publisher
    named = [x for x in err.splitlines() if "warning: ignored a run status from" in x]
    assert named and all("node /status_spoofer" in x for x in named), err
    assert re.search(r"ignored \d+ run statuses from outside this run: node /status_spoofer",
                     err), err
    # and the run is the reference's
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate
    got = json.loads(summary.read_text())
    ref = simulate(load_config(), exchange_step_s=float(STEP)).summary()
    assert got["events"] == json.loads(json.dumps(ref["events"]))
    assert no_traceback([err, run.stdout()])


def test_a_master_stopped_at_lockup_is_named_and_the_bag_says_so(procs, tmp_path):
    from test_reliability import _config_copy
    bag = tmp_path / "bag"

    def longer_tail(files):        # 0.2 s after lockup, not 0.05 s: time to stop it there
        files["scenario_paper.yaml"]["scenario"]["end_after_lockup_s"] = 0.2
    config = _config_copy(tmp_path, longer_tail)
    run = procs.start([DCT_SIM, "run", "--config", str(config), "--exchange-step", STEP,
                       "--out", str(bag)], name="dct-sim-run")
    assert wait_until(lambda: "phase locked" in run.stderr() or not run.running(), 180), \
        run.describe()
    kids = _kids(run.pid)
    clock = [k for k, c in kids.items() if "sim_clock" in c]
    assert clock and run.running(), (kids, run.describe())
    os.kill(clock[0], signal.SIGSTOP)
    t0 = time.monotonic()
    try:
        code = run.wait(30)
    finally:
        if _alive(clock[0]):
            os.kill(clock[0], signal.SIGCONT)
    took = time.monotonic() - t0
    err = run.stderr()
    print(f"dct-sim run ended {took:.2f} s after sim_clock was stopped")
    assert code == 1, run.describe()
    assert took < 10, (took, err)
    failed = [x for x in err.splitlines() if x.startswith("dct-sim run: failed")]
    assert len(failed) == 1 and f"sim_clock (process {clock[0]} stopped" in failed[0], failed
    lines = _progress_lines(err)
    assert len(lines) == len(set(lines)), lines
    import yaml
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    custom = meta.get("custom_data") or {}
    if "after its last word" in failed[0]:
        # stopped between its DONE and its exit (the case of issue 18): the run was whole
        print("stopped after sim_clock's last word")
        assert "finalized and complete" in failed[0], failed
        assert "run" not in custom and "recording" not in custom, custom
        assert _assert_truthful_progress(err)
    else:
        # stopped before its DONE: the bag is finalized and says the run was cut short
        print("stopped before sim_clock's last word")
        assert not any("(100.0 %)" in x for x in lines), lines
        assert custom.get("run", "").startswith("cut short") and "sim_clock" in custom["run"], \
            custom
        assert custom["last_complete_step"] != "none", custom
        assert "finalized, the run cut short" in failed[0], failed
    assert wait_until(lambda: not any(_alive(k) for k in kids), 5.0), \
        {k: c for k, c in kids.items() if _alive(k)}
    assert no_traceback([err])
