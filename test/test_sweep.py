"""`dct-sim sweep`: study definitions -> points, one row per point (a failing point is a row with
its error), CSV and Parquet read back equal to direct runs, plots, a resumable output, and the
same rows from local processes, a dask LocalCluster and a scheduler + worker started as
separate processes on 127.0.0.1."""
from __future__ import annotations

import csv
import json
import math
import os
import sys
import time
from pathlib import Path

import pytest

from cli_support import run_cli
from conftest import VENV_BIN, no_traceback, wait_for
from dct_sim.study.definition import StudyError, make_study, parse_spec, points
from dct_sim.study.point import run_point

DCT_SIM = str(VENV_BIN / "dct-sim")
H = "0.001"                    # coarse macro step: ~30 ms a run
STUDY = ["--param", "scenario.throttle=0.3:0.9:3",
         "--param", "hydraulics.supply_pressure_pa=1.1e6,1e300",       # 1e300: numerical failure
         "--param", "synchroniser.cone.friction_dynamic=0.09,2.5"]     # 2.5: refused by the schema
N_POINTS = 12


def sweep(*args, check=True, timeout=180):
    p = run_cli([DCT_SIM, "sweep", "--exchange-step", H, *map(str, args)], timeout=timeout)
    assert no_traceback([p.stdout, p.stderr]), p.stderr
    if check:
        assert p.returncode == 0, p.stderr
    return p


# ------------------------------------------------------------------------------ definitions

def test_specs_grid_list_and_random():
    assert parse_spec("k", "0:1:3").values == (0.0, 0.5, 1.0)
    assert parse_spec("k", "1:4:4").values == (1, 2, 3, 4)                 # integers stay ints
    assert parse_spec("k", "linspace(0, 2, 3)").values == (0.0, 1.0, 2.0)
    assert parse_spec("k", "1, 2.5").values == (1.0, 2.5)
    assert parse_spec("k", "mean,harmonic").values == ("mean", "harmonic")
    assert parse_spec("k", "1.1e6").values == (1.1e6,)
    assert parse_spec("k", {"grid": [0, 1, 2]}).values == (0.0, 1.0)
    u = parse_spec("k", "uniform(0.08, 0.12)")
    assert (u.kind, u.args) == ("uniform", (0.08, 0.12))
    assert parse_spec("k", {"normal": [0.008, 0.0005]}).args == (0.008, 0.0005)
    for bad in ("0:1", "a:b:3", "0:1:0", "uniform(1,0)", "normal(0,-1)", "1,,2", "0:1:2.5"):
        with pytest.raises(StudyError):
            parse_spec("k", bad)


def test_points_product_and_seeded_samples():
    study = make_study(["scenario.throttle=0.2,0.4", "scenario.initial_crank_angle_rad=0:3:4",
                        "synchroniser.cone.friction_dynamic=uniform(0.08,0.1)"], samples=3,
                       seed=7)
    pts = points(study)
    assert len(pts) == 2 * 4 * 3 and [p["point_id"] for p in pts] == list(range(24))
    assert pts[0]["params"]["scenario.throttle"] == 0.2 and pts[-1]["params"]["scenario.throttle"] == 0.4
    mu = [p["params"]["synchroniser.cone.friction_dynamic"] for p in pts]
    assert all(0.08 <= m < 0.1 for m in mu) and len(set(mu)) == 24
    assert points(study) == pts                                             # same seed, same points
    other = make_study(["scenario.throttle=0.2,0.4", "scenario.initial_crank_angle_rad=0:3:4",
                        "synchroniser.cone.friction_dynamic=uniform(0.08,0.1)"], samples=3, seed=8)
    assert points(other) != pts and other.digest() != study.digest()


def test_study_file_and_command_line(tmp_path):
    f = tmp_path / "study.yaml"
    f.write_text("seed: 3\nsamples: 2\nparameters:\n"
                 "  scenario.throttle: [0.2, 0.5]\n"
                 "  synchroniser.cone.oil_viscosity_pa_s: {normal: [0.008, 0.0005]}\n")
    study = make_study(["scenario.throttle=0.7"], str(f))                  # the option wins
    assert [p.key for p in study.params] == ["scenario.throttle",
                                             "synchroniser.cone.oil_viscosity_pa_s"]
    assert len(points(study)) == 2 and study.seed == 3
    with pytest.raises(StudyError, match="swept and also fixed"):
        make_study(["scenario.engine_model=mean,harmonic"], engine="mean")
    for bad, why in ((["scenario.throtle=0.2"], "did you mean scenario.throttle"),
                     (["engine.mean_map.torque_nm.0=1"], "is a list"),
                     (["nope.key=1"], "no such configuration key"),
                     (["scenario.throttle"], "expected KEY=SPEC"),
                     (["scenario.throttle=uniform(0,1)"], "--samples")):
        with pytest.raises(StudyError, match=why.replace("(", r"\(")):
            make_study(bad)


def test_a_failing_point_is_a_row():
    pts = {"ok": {"scenario.throttle": 0.5}, "schema": {"scenario.throttle": 1.5},
           "numerical": {"hydraulics.supply_pressure_pa": 1e300}}
    from dct_sim.config import default_scenario_path
    rows = {k: run_point({"point_id": 0, "params": v}, str(default_scenario_path()), None, 1e-3)
            for k, v in pts.items()}
    assert rows["ok"]["error"] is None and rows["ok"]["events.lockup_s"] is not None
    assert rows["schema"]["error"].startswith("bad value:") and "scenario.throttle" in rows["schema"]["error"]
    assert rows["numerical"]["error"].startswith("numerical failure: non-finite")
    assert "events.lockup_s" not in rows["numerical"]


# ------------------------------------------------------------------------------ the command

def _reference_row(params: dict) -> dict:
    """The summary of the same point run directly (no sweep machinery)."""
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate
    from dct_sim.study.point import configure, flatten
    return flatten(simulate(configure(load_config(), params), None, float(H)).summary())


def _check_results(out: Path, n: int = N_POINTS):
    import pyarrow.parquet as pq
    table = pq.read_table(out / "results.parquet").to_pylist()
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["point_id"] for r in table] == list(range(n))
    assert [int(r["point_id"]) for r in rows] == list(range(n))
    keys = ["scenario.throttle", "hydraulics.supply_pressure_pa", "synchroniser.cone.friction_dynamic"]
    assert list(rows[0])[:4] == ["point_id", *keys]
    for pq_row, csv_row in zip(table, rows):
        params = {k: pq_row[k] for k in keys}
        assert float(csv_row["scenario.throttle"]) == pq_row["scenario.throttle"]
        if params["synchroniser.cone.friction_dynamic"] > 1:
            assert "bad value" in pq_row["error"] and "friction_dynamic" in csv_row["error"]
            assert pq_row["events.lockup_s"] is None and csv_row["events.lockup_s"] == ""
        elif params["hydraulics.supply_pressure_pa"] > 1e100:
            assert pq_row["error"].startswith("numerical failure")
        else:
            assert pq_row["error"] is None and csv_row["error"] == ""
            ref = _reference_row(params)
            for k in ("events.lockup_s", "events.sync_complete_s", "stick_slip_episodes",
                      "peak_sync_torque_nm", "lockup_impulse_nm", "sim_time_s"):
                assert pq_row[k] == ref[k], k
                assert float(csv_row[k]) == ref[k], k               # CSV keeps full precision
            assert pq_row["wall_time_s"] > 0 and pq_row["engine"] == "mean"
    return table


def test_sweep_local_resume_and_changed_study(tmp_path):
    out = tmp_path / "study"
    p = sweep(*STUDY, "--workers", "2", "--out", out)
    assert f"{N_POINTS} points" in p.stderr and "sweep:" in p.stderr       # header, progress bar
    assert "9 failed" in p.stdout                  # 3 ran, 6 refused, 3 numerical
    _check_results(out)
    plots = sorted(x.name for x in (out / "plots").iterdir())
    assert plots == ["hydraulics.supply_pressure_pa.png", "scenario.throttle.png",
                     "synchroniser.cone.friction_dynamic.png"]
    assert all((out / "plots" / x).stat().st_size > 5000 for x in plots)

    # resume: a rerun runs nothing; a study cut short (lines lost, one cut mid-line) runs the rest
    assert "0 to run" in sweep(*STUDY, "--out", out, "--quiet", "--no-plots").stderr
    lines = (out / "rows.jsonl").read_text().splitlines()
    (out / "rows.jsonl").write_text("\n".join(lines[:5]) + "\n" + lines[5][:20])
    p = sweep(*STUDY, "--out", out, "--quiet", "--no-plots")
    assert f"{N_POINTS - 5} to run" in p.stderr and "5 already done" in p.stderr
    assert p.stderr.count("\n") == 1                                       # --quiet: no bar
    _check_results(out)

    # another study in the same directory: refused in one line, then --force replaces it
    other = [STUDY[0], "scenario.throttle=0.4", *STUDY[2:]]
    p = sweep(*other, "--out", out, check=False)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "different study" in p.stderr
    assert "changed: parameters" in p.stderr
    sweep(*other, "--out", out, "--force", "--quiet", "--no-plots")
    assert len((out / "rows.jsonl").read_text().splitlines()) == 4


def test_sweep_interrupted_keeps_its_rows_and_resumes(procs, tmp_path):
    import signal
    out = tmp_path / "int"
    study = ["--param", "scenario.throttle=0.2:1.0:16"]             # default step: ~0.2 s a run
    child = procs.start([DCT_SIM, "sweep", *study, "--out", str(out), "--quiet", "--workers", "2"],
                        name="dct-sim-sweep")
    rows = out / "rows.jsonl"
    assert wait_for(lambda: rows.is_file() and rows.read_text().count("\n") >= 2, 60), \
        child.describe()
    child.popen.send_signal(signal.SIGINT)       # the command only, as Ctrl-C reaches it first
    assert child.wait(30) == 130, child.describe()
    kept = rows.read_text().count("\n")
    assert 2 <= kept < 16 and f"{kept} of 16 rows kept" in child.stderr()
    assert no_traceback([child.stderr(), child.stdout()])
    p = run_cli([DCT_SIM, "sweep", *study, "--out", str(out), "--quiet", "--no-plots"],
                timeout=120)
    assert p.returncode == 0 and f"{16 - kept} to run" in p.stderr, p.stderr
    import pyarrow.parquet as pq
    table = pq.read_table(out / "results.parquet")
    assert table.column("point_id").to_pylist() == list(range(16))
    assert None not in table.column("events.lockup_s").to_pylist()


@pytest.mark.parametrize("args,why", [
    (["--param", "nope.key=1"], "no such configuration key"),
    (["--param", "scenario.throttle=1:2"], "expected START:STOP:N"),
    (["--param", "scenario.throttle=0.5", "--workers", "0"], "--workers"),
    ([], "no parameter to sweep"),
])
def test_sweep_refuses_bad_studies_in_one_line(tmp_path, args, why):
    p = sweep(*args, "--out", tmp_path / "x", check=False)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and why in p.stderr, p.stderr
    assert not (tmp_path / "x").exists()


def test_sweep_on_a_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    from dct_sim.study import execute
    study = make_study(STUDY[1::2], exchange_step_s=float(H))
    pts = points(study)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                                  host="127.0.0.1", dashboard_address="127.0.0.1:0") as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        got = dict((p["point_id"], row) for p, row in
                   execute.run_dask(pts, study.config_path, None, float(H),
                                    cluster.scheduler_address, study.digest()))
    assert sorted(got) == list(range(N_POINTS))
    local = dict((p["point_id"], row) for p, row in
                 execute.run_local(pts, study.config_path, None, float(H), 1))
    for i in range(N_POINTS):
        a, b = got[i], local[i]
        assert {k: v for k, v in a.items() if "wall" not in k} == \
               {k: v for k, v in b.items() if "wall" not in k}


def test_sweep_on_a_scheduler_and_worker_started_by_hand(procs, tmp_path):
    pytest.importorskip("distributed")
    sched_file = tmp_path / "scheduler.json"
    scheduler = procs.start([sys.executable, "-m", "distributed.cli.dask_scheduler",
                             "--host", "127.0.0.1", "--port", "0",
                             "--dashboard-address", "127.0.0.1:0", "--no-show",
                             "--scheduler-file", str(sched_file)], name="dask-scheduler")
    assert wait_for(lambda: sched_file.is_file() and sched_file.stat().st_size > 0, 60), \
        scheduler.describe()
    time.sleep(0.2)
    address = json.loads(sched_file.read_text())["address"]
    assert address.startswith("tcp://127.0.0.1:")
    worker = procs.start([sys.executable, "-m", "distributed.cli.dask_worker", address,
                          "--host", "127.0.0.1", "--nworkers", "1", "--nthreads", "2",
                          "--dashboard-address", "127.0.0.1:0", "--no-nanny"],
                         name="dask-worker")
    out = tmp_path / "cluster"
    p = sweep(*STUDY, "--scheduler", address, "--out", out)
    assert f"on Dask scheduler {address}" in p.stderr
    _check_results(out)
    assert scheduler.running() and worker.running()
    # the cluster gone: one line, exit 2
    scheduler.stop()
    worker.stop()
    p = sweep(*STUDY, "--scheduler", address, "--out", tmp_path / "gone", "--connect-timeout",
              "1", check=False, timeout=60)
    assert p.returncode == 2 and "cannot connect to a Dask scheduler" in p.stderr
    assert p.stderr.count("\n") == 1 and not (tmp_path / "gone").exists()


def test_the_study_file_of_docs_sweep_md(tmp_path):
    """The example study file in docs/SWEEP.md parses into the points it describes."""
    import re
    from conftest import REPO
    text = (REPO / "docs" / "SWEEP.md").read_text()
    (example,) = [b for b in re.findall(r"```yaml\n(.*?)```", text, flags=re.S) if "parameters:" in b]
    d = tmp_path / "studies"
    d.mkdir()
    (d / "study.yaml").write_text(example)
    (tmp_path / "config").symlink_to(REPO / "config")     # its config: ../config/scenario_paper.yaml
    study = make_study(study_file=str(d / "study.yaml"))
    assert study.engine == "harmonic" and study.seed == 42 and study.samples == 100
    assert study.config_path == str((REPO / "config" / "scenario_paper.yaml").resolve())
    pts = points(study)
    assert len(pts) == 3 * 12 * 100
    mu = [p["params"]["synchroniser.cone.friction_dynamic"] for p in pts]
    assert 0.08 <= min(mu) and max(mu) < 0.10
