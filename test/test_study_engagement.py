"""`dct-sim study engagement`: the engagement peaks over tooth landing x crank phase.

The bootstrap (intervals hold their estimate, shrink with the sample), the study on a 4 x 3
grid (every grid point a real monolithic run: the Parquet row of a point equals a direct
`simulate` of it; summary.json's statistics and intervals; the figure), bad arguments (one
line, exit 2), and the single run's summary lines that say what the run is."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cli_support import run_cli
from conftest import VENV_BIN, no_traceback
from dct_sim.analysis import engagement as eg
from dct_sim.config import load_config
from dct_sim.cosim import simulate
from dct_sim.study import engagement as es

DCT_SIM = str(VENV_BIN / "dct-sim")
STATS = ("median", "p95", "p99", "worst")


def study(*args, timeout=240):
    p = run_cli([DCT_SIM, "study", "engagement", *map(str, args)], timeout=timeout)
    assert no_traceback([p.stdout, p.stderr]), p.stderr
    return p


def test_bootstrap_intervals_hold_the_estimate_and_shrink_with_the_sample():
    rng = np.random.default_rng(3)
    widths = {s: [] for s in STATS}
    for n in (50, 400, 3200):
        b = eg.bootstrap(rng.normal(200.0, 40.0, n), resamples=1000, seed=1)
        assert b["n"] == n
        assert b["median"] <= b["p95"] <= b["p99"] <= b["worst"]
        for s in STATS:
            lo, hi = b[f"{s}_ci95"]
            assert lo <= b[s] <= hi, (n, s, lo, b[s], hi)
            widths[s].append(hi - lo)
        assert b["worst_ci95"][1] == b["worst"]           # one-sided: a resample never exceeds it
    for s in ("median", "p95", "p99"):
        assert widths[s][0] > widths[s][1] > widths[s][2], (s, widths[s])
    # seeded: the same sample gives the same interval
    v = rng.normal(size=50)
    assert eg.bootstrap(v, 500, seed=4) == eg.bootstrap(v, 500, seed=4)


def test_grid_is_the_landing_offsets_times_the_crank_phases():
    cfg = load_config()
    pts = es.grid_points(cfg, 4, 3)
    assert len(pts) == 12 and [p["point_id"] for p in pts] == list(range(12))
    offsets = sorted({p["params"][eg.LANDING_KEY] for p in pts})
    assert offsets == sorted(eg.landing_offsets(cfg, 4).tolist())
    assert sorted({p["params"][eg.CRANK_KEY] for p in pts}) == [0.0, math.pi / 3, 2 * math.pi / 3]
    halved = es.grid_points(cfg, 4, 3, halved=True)[0]["params"]
    full = pts[0]["params"]
    for key in es.STEP_KEYS:
        assert halved[key] == pytest.approx(full[key] / 2)


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "eng"
    p = study("--landings", 4, "--crank-phases", 3, "--out", out, "--workers", 2,
              "--resamples", 500)
    assert p.returncode == 0, p.stderr
    return out, p


def test_small_study_statistics_intervals_and_outputs(small_study):
    out, p = small_study
    s = json.loads((out / "summary.json").read_text())
    assert (s["engine"], s["landings"], s["crank_phases"], s["runs_ok"]) == ("harmonic", 4, 3, 12)
    for q in ("engagement_torque_nm", "indexing_torque_nm", "ring_contact_force_n",
              "hub_contact_force_n"):
        st = s[q]
        assert st["median"] <= st["p95"] <= st["p99"] <= st["worst"]
        for k in STATS:
            lo, hi = st[f"{k}_ci95"]
            assert lo <= st[k] <= hi, (q, k)
        assert set(st["convergence"]) == {"landings_halved", "crank_phases_halved"}
        assert st["convergence"]["landings_halved"]["n"] == 6
        assert es.LABELS[q] in p.stdout
    # sane physics: the ring bump does not depend on where the teeth land; torques of the order
    # of the docs' single runs (docs/VALIDATION.md: 30 .. 350 Nm)
    ring = s["ring_contact_force_n"]
    assert 500 < ring["median"] == ring["worst"] < 3000
    assert 20 < s["engagement_torque_nm"]["worst"] < 2000
    assert "convergence in the sample" in p.stdout and "p95 and worst case" in p.stdout
    assert "12 runs" in p.stdout and (out / "engagement.png").stat().st_size > 10_000
    assert "engagement: " in p.stderr                  # the progress bar


def test_small_study_parquet_rows_are_the_monoliths_runs(small_study):
    import pyarrow.parquet as pq
    out, _p = small_study
    t = pq.read_table(out / "grid.parquet").to_pylist()
    assert len(t) == 12 and all(r["error"] is None for r in t)
    r = next(r for r in t if r["landing_index"] == 1 and r["phase_index"] == 2)
    cfg = load_config()
    from dct_sim.study.point import configure
    direct = simulate(configure(cfg, {eg.LANDING_KEY: r[eg.LANDING_KEY],
                                      eg.CRANK_KEY: r[eg.CRANK_KEY]}), "harmonic").summary()
    assert r[eg.LANDING_KEY] == eg.landing_offsets(cfg, 4)[1]
    for q, key in es.QUANTITIES.items():
        assert r[key] == direct[key], q
    s = json.loads((out / "summary.json").read_text())
    assert s["engagement_torque_nm"]["worst"] == \
        max(x["peak_engagement_torque_nm"] for x in t)


@pytest.mark.parametrize("args, culprit", [
    (["--landings", "0"], "--landings 0"),
    (["--crank-phases", "-2"], "--crank-phases -2"),
    (["--landings", "1", "--crank-phases", "1"], "one run is no distribution"),
    (["--engine", "mean"], "--crank-phases 24 with --engine mean"),
    (["--workers", "0"], "--workers 0"),
    (["--resamples", "5"], "--resamples 5"),
    (["--compare", "/nonexistent/study"], "--compare /nonexistent/study"),
    (["--set", "synchroniser.contact.hub_stiffnes_n_m=1"], "did you mean synchroniser.contact.hub_stiffness_n_m"),
    (["--set", "synchroniser.contact.hub_stiffness_n_m=-1"], "hub_stiffness_n_m = -1"),
    (["--set", "scenario.initial_crank_angle_rad=1"], "the study sets it"),
    (["--landings", "x"], "--landings: invalid int value"),
])
def test_bad_arguments_one_line_exit_2(args, culprit, tmp_path):
    from dct_sim.cli import main
    import contextlib
    import io
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) if "x" in args else \
            contextlib.nullcontext():
        code = main(["study", "engagement", "--out", str(tmp_path / "o"), *args])
    if "x" not in args:
        assert code == 2
    text = err.getvalue().strip().splitlines()
    assert culprit in text[-1] and "Traceback" not in err.getvalue()


def test_bad_out_and_compare_grid_from_the_command_line(small_study, tmp_path):
    afile = tmp_path / "file"
    afile.write_text("x")
    p = study("--landings", 4, "--crank-phases", 3, "--out", afile)
    assert p.returncode == 2 and "--out" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    out, _ = small_study
    p = study("--landings", 6, "--crank-phases", 3, "--compare", out, "--out", tmp_path / "o")
    assert p.returncode == 2 and "another grid" in p.stderr
    assert study("--help").stdout.count("--crank-phases") >= 1


# ------------------------------------------------------------------- a single run's summary

def test_summary_names_the_landing_crank_phase_and_both_sync_torques(small_study):
    from dct_sim.reference import format_summary, run_context
    cfg = load_config()
    summ = simulate(cfg, "harmonic").summary()
    # eq. 4 at the sleeve force while synchronising: f_d F R_C / sin(alpha), 8.68 Nm nominal
    assert 8.0 < summ["sync_cone_torque_nm"] < 9.5
    assert summ["peak_ring_bump_torque_nm"] == summ["peak_sync_torque_nm"] > 2 * summ["sync_cone_torque_nm"]
    assert summ["initial_crank_angle_rad"] == pytest.approx(cfg.scenario.initial_crank_angle_rad)
    text = format_summary(summ, {"landing_offset_rad": 0.0, "study": None})
    assert f"sync torque (eq. 4)    {summ['sync_cone_torque_nm']:.2f} Nm" in text
    assert f"ring-bump torque       {summ['peak_ring_bump_torque_nm']:.1f} Nm" in text
    assert "at this landing: landing offset +0.00 mrad, crank phase 120.0 deg" in text
    assert "see `dct-sim study engagement`" in text and "p95 over landings" in text
    # a study that covers the run: its p95 quoted, read from the study's summary.json
    out, _ = small_study
    covering = es.covering_study(cfg, "harmonic", summ["exchange_step_s"], [out / "summary.json"])
    assert covering is not None
    p95 = covering["engagement_torque_nm"]["p95"]
    text = format_summary(summ, {"landing_offset_rad": 0.0, "study": covering})
    assert f"p95 over landings {p95:.0f} Nm" in text and "4 landings x 3 crank phases" in text
    # ... and none for another engine, exchange step or configuration
    assert es.covering_study(cfg, "mean", summ["exchange_step_s"], [out / "summary.json"]) is None
    assert es.covering_study(cfg, "harmonic", 5e-4, [out / "summary.json"]) is None
    other = cfg.replace_scenario(throttle=0.7)
    assert es.covering_study(other, "harmonic", summ["exchange_step_s"], [out / "summary.json"]) is None
    moved = cfg.replace_scenario(initial_crank_angle_rad=0.3)       # another point of the grid
    assert es.covering_study(moved, "harmonic", summ["exchange_step_s"], [out / "summary.json"])
    ctx = run_context(cfg, summ)
    assert ctx["landing_offset_rad"] == cfg.synchroniser.chamfer.hub_initial_offset_rad


def test_a_bags_summary_names_its_landing_from_the_recorded_config(tmp_path):
    """`dct-sim summary` / `dct-sim run`: the landing offset is the recorded scenario file's
    (metadata config_file, if it still loads to config_sha256), and the shipped study of the
    run's engine and step is quoted; a changed or missing file: the landing is not known."""
    from dct_sim.bags.metadata import BagMetadata
    from dct_sim.bags.summary import recorded_context
    from dct_sim.config import default_scenario_path
    from dct_sim.reference import format_summary
    from dct_sim.study.definition import config_digest
    cfg = load_config()
    summ = simulate(cfg, "mean").summary()
    good = {"config_file": str(default_scenario_path()), "config_sha256": config_digest(cfg)}
    for name, custom in (("good", good), ("changed", dict(good, config_sha256="0" * 64)),
                         ("none", {})):
        (tmp_path / name).mkdir()
        BagMetadata(topics=[], files=[], custom_data=custom).write(tmp_path / name)
    ctx = recorded_context(tmp_path / "good", summ)
    assert ctx["landing_offset_rad"] == cfg.synchroniser.chamfer.hub_initial_offset_rad
    assert ctx["study"] == es.covering_study(cfg, "mean", summ["exchange_step_s"])
    if ctx["study"] is not None:        # the shipped study is current (next test)
        text = format_summary(summ, ctx)
        p95 = ctx["study"]["engagement_torque_nm"]["p95"]
        assert f"p95 over landings {p95:.0f} Nm" in text and "(192 landings)" in text
    for name in ("changed", "none"):
        ctx = recorded_context(tmp_path / name, summ)
        assert ctx == {"landing_offset_rad": None, "study": None}
        assert "landing offset not recorded" in format_summary(summ, ctx)


def test_the_shipped_studies_are_of_this_model_and_configuration():
    """docs/engagement_study/ holds what the commands of docs/VALIDATION.md write for the shipped
    scenario; after a change to dct_sim/physics/, dct_sim/cosim.py or config/ the summaries stop
    quoting them, and this test says to rerun them."""
    cfg = load_config()
    for path in es.SHIPPED_STUDIES:
        s = es.read_summary(path)
        stale = "rerun the commands of docs/VALIDATION.md section 4 into docs/engagement_study/"
        assert s["model_digest"] == es.model_digest(), f"{path}: other model sources; {stale}"
        assert s["config_digest"] == es.comparable_digest(cfg), f"{path}: other config; {stale}"
        assert es.covering_study(cfg, s["engine"], cfg.scenario.exchange_step_s) == s
        assert s["command"].startswith("dct-sim study engagement") and s["runs_failed"] == 0
