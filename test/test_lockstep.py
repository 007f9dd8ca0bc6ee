"""Lockstep over real DDS between real processes: shuffled start order, equality with the
monolithic master at the same macro step (bit for bit), two runs identical with long-lived nodes,
a missing participant named, real-time mode with its overrun count (test_lockstep_dead.py: a
participant killed mid-run)."""
from __future__ import annotations

import random
import signal
import time

import numpy as np
import pytest

from conftest import no_traceback
from dct_sim.bags.series import series_from_bag
from dct_sim.config import load_config
from dct_sim.cosim import simulate, summarise
from test_nodes_support import (PARTICIPANTS, RATE, participants_param, run_clock, start_node,
                                start_recorder)

pytest.importorskip("dct_interfaces.msg", reason="dct_interfaces not built (run ./setup.sh)")

H = 2e-4                     # exchange step of the short runs (not the 1 ms default)
SHORT = (f"scenario.exchange_step_s:={H}", "scenario.end_after_lockup_s:=0.005")


@pytest.fixture(scope="module")
def nodes(module_procs):
    """engine, actuator, plant, tcu started in a shuffled order (printed), kept for the module."""
    order = list(PARTICIPANTS)
    seed = random.randrange(1 << 30)
    random.Random(seed).shuffle(order)
    print(f"start order (seed {seed}): {order}")
    children = {}
    for name in order:
        children[name] = start_node(module_procs, name)
        time.sleep(random.Random(seed + len(children)).uniform(0.0, 0.7))
    return children


def assert_alive(nodes):
    for name, child in nodes.items():
        assert child.running(), child.describe()


def recorded_run(module_procs, tmp_path, name, *clock_params):
    bag = tmp_path / name
    rec = start_recorder(module_procs, bag)
    code, out, err = run_clock(module_procs, participants_param(PARTICIPANTS + ("recorder",)),
                               *clock_params)
    assert code == 0, out + err
    assert rec.wait(20) == 0, rec.describe()
    return series_from_bag(bag, with_info=True), out


def test_distributed_equals_monolithic_bit_for_bit(nodes, module_procs, tmp_path):
    (series, info), out = recorded_run(module_procs, tmp_path, "dist_default")
    assert_alive(nodes)
    mono = simulate(load_config()).series
    assert info["exchange_step_s"] == load_config().scenario.exchange_step_s
    assert len(series) == len(mono), out
    differ = [n for n in mono.dtype.names
              if not np.array_equal(series[n], mono[n], equal_nan=series[n].dtype.kind == "f")]
    assert not differ, f"fields differing from the monolithic run: {differ}"
    s_d = summarise(series, "mean", info["exchange_step_s"], 0.0)
    s_m = summarise(mono, "mean", info["exchange_step_s"], 0.0)
    assert s_d["events"] == s_m["events"] and s_d["events"]["lockup_s"] is not None
    assert s_d == s_m


def test_two_runs_identical_and_nodes_serve_the_next_run(nodes, module_procs, tmp_path):
    (a, _), _ = recorded_run(module_procs, tmp_path, "run_a", *SHORT)
    (b, _), _ = recorded_run(module_procs, tmp_path, "run_b", *SHORT)
    assert_alive(nodes)
    assert a.tobytes() == b.tobytes()
    mono = simulate(load_config().replace_scenario(end_after_lockup_s=0.005), exchange_step_s=H).series
    assert a.tobytes() == mono.tobytes()


def test_repeated_final_tick_when_lockup_ends_the_run(nodes, module_procs, tmp_path):
    # end_after_lockup_s = 0: the lockup step itself is the last one, known only after it
    (s, _), out = recorded_run(module_procs, tmp_path, "run_lockup_end", *SHORT,
                               "scenario.end_after_lockup_s:=0.0")
    mono = simulate(load_config().replace_scenario(end_after_lockup_s=0.0), exchange_step_s=H).series
    assert s.tobytes() == mono.tobytes()
    assert "0 s after the DOF merge" in out


def test_missing_participant_is_named(nodes, module_procs):
    code, out, err = run_clock(module_procs,
                               participants_param(PARTICIPANTS + ("gearbox_ecu",)),
                               "participant_timeout_s:=3.0", *SHORT)
    assert code == 1
    assert "participants missing" in err and "gearbox_ecu" in err, err
    assert "engine" not in err.split("missing")[1].split("(joined")[0]
    assert no_traceback([out, err])


def test_realtime_short_run_reports_late_periods(nodes, module_procs):
    code, out, err = run_clock(module_procs, participants_param(PARTICIPANTS), "realtime:=true",
                               "scenario.exchange_step_s:=0.001", "scenario.end_time_s:=0.3")
    assert code == 0, out + err
    m = RATE.search(out)
    assert m and m.group(4) is not None, out
    steps, wall, late = int(m.group(1)), float(m.group(2)), int(m.group(4))
    n = len(simulate(load_config(), exchange_step_s=0.001).series)   # lockup ends it
    assert steps == n
    assert wall >= (n - 1) * 0.001                    # paced at wall time, never ahead of it
    assert 0 <= late <= steps
    print(f"real time, 1 kHz, {steps} steps: {late} late periods, wall {wall:.3f} s")
