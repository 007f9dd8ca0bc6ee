"""`dct-sim study engagement`: the engagement as a distribution over tooth landing x crank phase.

``dct_sim.study.engagement`` defines the grid and the statistics; the points run as the sweep's
do (``dct_sim.study.execute.run_local``: local worker processes, one ``dct_sim.cosim.simulate``
each). Writes DIR/summary.json, DIR/grid.parquet and DIR/engagement.png and prints the table.

Exit codes: 0 every grid point ran, 1 some points failed (their ``error`` is in grid.parquet;
the statistics are of the others) or were lost, 2 bad arguments, 130 interrupted.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from dct_sim.errors import UserError

DEFAULT_LANDINGS, DEFAULT_PHASES = 48, 24
MAX_POINTS = 100_000


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="study", metavar="STUDY")
    sub.required = True
    p = sub.add_parser(
        "engagement", help="peaks of the engagement over tooth landing x crank phase, with "
                           "bootstrap intervals, convergence in the sample, Parquet and a figure",
        description="Run the monolith over a grid of tooth landing offsets (one hub pitch) x "
                    "crank phases at t = 0 (one firing interval) and report, for the engagement "
                    "(dog-flank) torque, the indexing torque and both contact-force bumps, the "
                    "median, p95, p99 and worst case with 95 % bootstrap intervals, and whether "
                    "halving the sample moves p95 and the worst case by more than the interval "
                    "(docs/VALIDATION.md).")
    p.add_argument("--landings", type=int, default=DEFAULT_LANDINGS, metavar="N",
                   help=f"landing offsets over one hub pitch (default {DEFAULT_LANDINGS})")
    p.add_argument("--crank-phases", type=int, default=DEFAULT_PHASES, metavar="M",
                   help=f"crank phases at t = 0 over one firing interval (default {DEFAULT_PHASES}; "
                        "1 with the mean engine, whose torque does not depend on it)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output directory: summary.json, grid.parquet, engagement.png")
    p.add_argument("--engine", choices=("mean", "harmonic"), default="harmonic",
                   help="engine model (default harmonic: the crank phase matters only there)")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="scenario file (default config/scenario_paper.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a configuration value for every grid point (repeatable; KEY as in "
                        "dct-sim sweep, e.g. synchroniser.contact.hub_stiffness_n_m=3e8): the "
                        "sensitivity of the distribution to it")
    p.add_argument("--steps-halved", action="store_true",
                   help="every step halved: the exchange step and the internal ones "
                        "(plant sub-steps, hydraulic sub-step)")
    p.add_argument("--compare", default=None, metavar="DIR",
                   help="another study's output (same grid, e.g. without --steps-halved): print "
                        "and record the relative change of each statistic against it")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: the number of cores)")
    p.add_argument("--resamples", type=int, default=2000, metavar="B",
                   help="bootstrap resamples (default 2000)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="bootstrap seed (default 0)")
    p.add_argument("--no-plot", action="store_true", help="no figure")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _check(args):
    from dct_sim.study import engagement as es
    for name, v, low in (("--landings", args.landings, 1), ("--crank-phases", args.crank_phases, 1),
                         ("--resamples", args.resamples, 100)):
        if v < low:
            raise UserError(f"{name} {v}: expected at least {low}")
    if args.landings * args.crank_phases > MAX_POINTS:
        raise UserError(f"--landings {args.landings} x --crank-phases {args.crank_phases}: "
                        f"{args.landings * args.crank_phases} runs, more than {MAX_POINTS}")
    if args.landings * args.crank_phases < 2:
        raise UserError("--landings 1 x --crank-phases 1: one run is no distribution "
                        "(use dct-sim reference)")
    if args.engine == "mean" and args.crank_phases > 1:
        raise UserError(f"--crank-phases {args.crank_phases} with --engine mean: the mean "
                        "engine's torque does not depend on the crank phase, so the phases would "
                        "be copies of one run; give --crank-phases 1")
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers {args.workers}: expected at least 1")
    if args.seed < 0:
        raise UserError(f"--seed {args.seed}: expected a non-negative integer")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a directory")
    baseline = None
    if args.compare is not None:
        try:
            baseline = es.read_summary(Path(args.compare))
        except OSError as err:
            raise UserError(f"--compare {args.compare}: {err.strerror or err}") from None
        except ValueError as err:
            raise UserError(f"--compare {args.compare}: {str(err).splitlines()[0]}") from None
        grid = (baseline.get("engine"), baseline.get("landings"), baseline.get("crank_phases"))
        if grid != (args.engine, args.landings, args.crank_phases):
            raise UserError(f"--compare {args.compare}: another grid ({grid[0]} engine, "
                            f"{grid[1]} x {grid[2]}); this one is {args.engine}, "
                            f"{args.landings} x {args.crank_phases}")
    return out, baseline


def run(args) -> int:
    out, baseline = _check(args)
    from dct_sim.config import default_scenario_path, load_config
    from dct_sim.analysis import engagement as eg
    from dct_sim.study import engagement as es
    from dct_sim.study import execute
    config_path = str(Path(args.config).resolve() if args.config else default_scenario_path())
    config = load_config(config_path)                  # a bad file: one line (ConfigError)
    overrides = _overrides(args.set, config)
    pts = es.grid_points(config, args.landings, args.crank_phases, args.steps_halved, overrides)
    from dct_sim.study.point import configure
    configure(config, pts[0]["params"])                # a value refused: one line, before the run
    workers = args.workers or execute.default_workers()
    print(f"dct-sim study engagement: {args.engine} engine, {args.landings} landings x "
          f"{args.crank_phases} crank phases = {len(pts)} runs"
          + (" at every step halved" if args.steps_halved else "")
          + f" on {workers} local worker(s)", file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    by_id = {p["point_id"]: p for p in pts}
    rows, lost = [], 0
    t0 = time.perf_counter()
    results = execute.run_local(pts, config_path, args.engine, None, workers)
    from tqdm import tqdm
    bar = tqdm(total=len(pts), file=sys.stderr, disable=args.quiet, unit="run",
               desc="engagement", mininterval=0.5, dynamic_ncols=True)
    try:
        for point, row in results:
            if row is None:
                lost += 1
            else:
                p = by_id[row["point_id"]]
                row["landing_index"], row["phase_index"] = p["landing_index"], p["phase_index"]
                rows.append(row)
            bar.update(1)
    except KeyboardInterrupt:
        bar.close()
        print(f"dct-sim study engagement: interrupted after {len(rows)} of {len(pts)} runs; "
              "nothing written", file=sys.stderr)
        return 130
    finally:
        bar.close()
        results.close()
    wall = time.perf_counter() - t0
    ok = [r for r in rows if not r.get("error")]
    failed = [r for r in rows if r.get("error")]
    if len(ok) < 2:
        first = failed[0]["error"] if failed else "no run finished"
        raise UserError(f"{len(ok)} of {len(pts)} runs finished ({first})", code=1)
    ok.sort(key=lambda r: r["point_id"])
    stats = es.study_summary(ok, args.landings, args.crank_phases, args.resamples, args.seed)
    steps = es.step_params(config, args.steps_halved)
    summary = {
        "schema": es.SCHEMA,
        "command": "dct-sim study engagement " + " ".join(_argv(args)),
        "engine": args.engine, "landings": args.landings, "crank_phases": args.crank_phases,
        "runs": len(pts), "runs_ok": len(ok), "runs_failed": len(failed), "runs_lost": lost,
        "runs_without_lockup": sum(1 for r in ok if r.get("events.lockup_s") is None),
        "steps_halved": bool(args.steps_halved), "overrides": overrides,
        "exchange_step_s": steps["scenario.exchange_step_s"],
        "steps": steps,
        "config": args.config or "config/scenario_paper.yaml (default)",
        "config_digest": es.comparable_digest(configure(config, overrides) if overrides else config),
        "model_digest": es.model_digest(),
        "landing_key": eg.LANDING_KEY, "crank_key": eg.CRANK_KEY,
        "landing_offsets_rad": [float(x) for x in eg.landing_offsets(config, args.landings)],
        "crank_phases_rad": [float(x) for x in eg.crank_phases(args.crank_phases)],
        "bootstrap": {"resamples": args.resamples, "seed": args.seed, "level": eg.CI_LEVEL,
                      "method": "percentile, resampling grid points with replacement"},
        "wall_time_s": round(wall, 2), "workers": workers,
        "quantities": list(es.QUANTITIES),
        **stats,                # per quantity: median, p95, p99, worst, their *_ci95, convergence
    }
    summary["converged_in_sample"] = es.converged(summary)
    changes = None
    if baseline is not None:
        changes = es.compare(summary, baseline)
        summary["compared_with"] = {"path": str(Path(args.compare)),
                                    "command": baseline.get("command"),
                                    "relative_change": changes,
                                    "max_change_p95_worst": max(
                                        abs(c[s]) for c in changes.values() for s in ("p95", "worst"))}
    es.write_summary(out / es.SUMMARY_FILE, summary)
    es.write_parquet(out / es.PARQUET_FILE, rows)
    if not args.no_plot:
        es.write_figure(out / es.FIGURE_FILE, ok, summary, args.landings, args.crank_phases)
    print(f"{args.engine} engine, {args.landings} landings x {args.crank_phases} crank phases, "
          f"{len(ok)} runs" + (", every step halved" if args.steps_halved else "")
          + f" ({wall:.1f} s on {workers} worker(s))")
    print(es.table(summary))
    print("convergence in the sample (half grid -> whole grid; within: the half grid's figure "
          "lies in the whole grid's 95 % interval):")
    for line in es.convergence_lines(summary):
        print(line)
    print("p95 and worst case " + ("converged in the sample: every half grid within the interval"
                                   if summary["converged_in_sample"] else
                                   "NOT converged in the sample: see OUTSIDE above"))
    if changes is not None:
        print(f"relative change against {args.compare} ({baseline.get('command')}):")
        for line in es.comparison_lines(changes):
            print(line)
    if failed or lost:
        print(f"dct-sim study engagement: {len(failed)} runs failed, {lost} lost (their error "
              f"in {out / es.PARQUET_FILE}); statistics of the {len(ok)} others", file=sys.stderr)
    print(f"wrote {out / es.SUMMARY_FILE}, {out / es.PARQUET_FILE}"
          + ("" if args.no_plot else f", {out / es.FIGURE_FILE}"))
    return 1 if failed or lost else 0


def _overrides(items: list[str], config) -> dict:
    """``--set KEY=VALUE`` -> {key: value} (the sweep's key names and value parsing)."""
    from dct_sim.analysis import engagement as eg
    from dct_sim.study.definition import StudyError, check_key, parse_spec, sweepable_keys
    known = sweepable_keys(config)
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        try:
            if not sep or not key or not text.strip():
                raise StudyError(f"{item!r}: expected KEY=VALUE")
            check_key(key, known, "--set ")
            if key in (eg.LANDING_KEY, eg.CRANK_KEY) or key.endswith("_sub_step_s") or \
                    key == "scenario.exchange_step_s":
                raise StudyError(f"--set {key}: the study sets it (grid or --steps-halved)")
            values = parse_spec(key, text.strip()).values
            if values is None or len(values) != 1:
                raise StudyError(f"--set {item}: expected one value")
        except StudyError as err:
            raise UserError(str(err)) from None
        out[key] = values[0]
    return out


def _argv(args) -> list[str]:
    """The options that decide the result, as a command line (recorded in summary.json)."""
    a = [f"--landings {args.landings}", f"--crank-phases {args.crank_phases}",
         f"--engine {args.engine}"]
    if args.config:
        a.append(f"--config {args.config}")
    a += [f"--set {item}" for item in args.set]
    if args.steps_halved:
        a.append("--steps-halved")
    if args.compare:
        a.append(f"--compare {args.compare}")
    if args.resamples != 2000 or args.seed:
        a.append(f"--resamples {args.resamples} --seed {args.seed}")
    return a + [f"--out {args.out}"]
