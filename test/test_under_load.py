"""No stall under CPU load: the lockstep recovers a lost message whatever step it was of.

The protocol rules (ROS-free): a RESEND asks for every output from the oldest step a roster
member may lack (the recorder lags up to FLOW_WINDOW steps behind the others), and a re-sent
copy of a step its receiver is past is ignored, not rejected. Then the short version of
``benchmarks/under_load.py``: real `dct-sim run` processes beside two busy loops, each run
compared with the monolith."""
from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from conftest import no_traceback
from dct_sim.nodes import protocol as P

ROOT = Path(__file__).resolve().parents[1]
ROSTER = ("engine", "actuator", "plant", "tcu", "recorder")


def test_resend_starts_at_the_recorders_missing_step_not_at_the_producers_newest():
    # the step-0 stall: every producer at FLOW_WINDOW, the recorder lacks a message of step 0
    completed = {"engine": 48, "actuator": 48, "plant": 48, "tcu": 48, "recorder": -1}
    assert P.resend_from(ROSTER, completed, None) == 0
    # the plant needs the inputs of the step after its last PlantState: that step itself
    completed = {"engine": 8, "actuator": 8, "plant": 9, "tcu": 9, "recorder": 9}
    assert P.resend_from(ROSTER, completed, None) == 9
    # who has finished the run needs nothing
    completed = {"engine": 30, "actuator": 30, "plant": 30, "tcu": 30, "recorder": 12}
    assert P.resend_from(ROSTER, completed, 30) == 13
    assert P.resend_from(ROSTER, {n: 30 for n in ROSTER}, 30) == 0


def test_outputs_kept_reach_back_past_the_flow_window():
    # the plant publishes PlantState(k + 1) once PROGRESS >= k - FLOW_WINDOW: the recorder may
    # lack step PROGRESS + 1 while the newest is PROGRESS + FLOW_WINDOW + 1
    assert P.OUTPUT_HISTORY >= P.FLOW_WINDOW + 1


def test_a_resent_past_step_is_ignored_a_far_future_one_refused():
    same = lambda a, b: a == b   # noqa: E731
    flow = P.StepInputs((P.ENGINE_OUTPUT,))
    flow.reset(7, (P.ENGINE_OUTPUT,))
    for k in range(5):
        assert flow.offer(P.ENGINE_OUTPUT, k, ("e", k), same) is None
        assert flow.complete()
        flow.advance()
    assert flow.k == 5
    assert flow.offer(P.ENGINE_OUTPUT, 0, ("e", 0), same) is None       # a RESEND of step 0
    assert flow.offer(P.ENGINE_OUTPUT, 4, ("e", 4), same) is None
    assert not flow.complete()                                          # nothing taken for 5
    assert flow.offer(P.ENGINE_OUTPUT, 5, ("e", 5), same) is None
    assert "a second, different message" in flow.offer(P.ENGINE_OUTPUT, 5, ("x", 5), same)
    assert "too far in the future" in flow.offer(P.ENGINE_OUTPUT, 5 + P.PENDING_LIMIT + 1,
                                                 ("e", 99), same)


def test_runs_beside_two_busy_loops_complete_equal_to_the_monolith(procs, tmp_path):
    pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")
    bench = procs.python(str(ROOT / "benchmarks" / "under_load.py"), "--runs", "2",
                         "--out", str(tmp_path / "bags"), name="under_load")
    assert bench.wait(900) == 0, bench.describe()
    out = bench.stdout()
    runs = re.findall(r"^run (\d+): completed, equal to the monolith, RTF ([0-9.]+)", out, re.M)
    assert [r[0] for r in runs] == ["1", "2"] and all(float(r[1]) > 0 for r in runs), out
    assert "beside 2 busy loops" in out
    assert re.search(r"^2 of 2 completed equal to the monolith, none stalled; [0-2] with a node "
                     r"started again in start-up; load average after: [0-9.]+$", out.strip(),
                     re.M), out
    assert no_traceback([out, bench.stderr()])
