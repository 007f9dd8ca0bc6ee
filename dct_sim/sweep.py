"""`dct-sim sweep`: a parameter study on the monolithic reference (docs/SWEEP.md).

The study (``--param KEY=SPEC`` and/or ``--study FILE``) becomes a list of points
(``dct_sim.study.definition``), each point one ``dct_sim.cosim.simulate`` run and one row
(``dct_sim.study.point``), run by local worker processes (``--workers``) or on a Dask cluster
(``--scheduler``), written to a resumable output directory (``dct_sim.study.output``).

Exit codes: 0 every point has a row (failed points included: their ``error`` says why),
1 some points were lost (worker died; rerun to do them), 2 bad study, options or output
directory, 130 interrupted (the finished rows are kept; rerun to resume).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from dct_sim.errors import UserError


def add_arguments(parser) -> None:
    parser.add_argument("--param", action="append", default=[], metavar="KEY=SPEC",
                        help="a parameter and its values (repeatable): KEY is a configuration "
                             "key such as scenario.throttle; SPEC is START:STOP:N, A,B,C, "
                             "uniform(LOW,HIGH) or normal(MEAN,STD)")
    parser.add_argument("--study", default=None, metavar="FILE",
                        help="a YAML study file (docs/SWEEP.md); --param adds to / overrides it")
    parser.add_argument("--samples", type=int, default=None, metavar="N",
                        help="draws of the random parameters (per grid point)")
    parser.add_argument("--seed", type=int, default=None, metavar="S",
                        help="seed of the random draws (default 0)")
    parser.add_argument("--config", default=None, metavar="FILE",
                        help="scenario file (default: the study file's, else config/scenario_paper.yaml)")
    parser.add_argument("--engine", choices=("mean", "harmonic"), default=None,
                        help="engine model (default: the scenario's engine_model)")
    from dct_sim.options import add_exchange_step_argument
    add_exchange_step_argument(parser, "exchange (coupling) step in s (default: the scenario's "
                                       "exchange_step_s)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output directory (created; a rerun of the same study resumes it)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="local worker processes (default: the number of cores)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="run on this Dask distributed scheduler instead of local processes")
    parser.add_argument("--connect-timeout", type=float, default=5.0, metavar="S",
                        help="seconds to wait for the Dask scheduler to answer (default 5)")
    parser.add_argument("--force", action="store_true",
                        help="replace the results of a different study in --out")
    parser.add_argument("--no-plots", action="store_true", help="write the tables only")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    from dct_sim.study import execute, output
    from dct_sim.study.definition import StudyError, make_study, points
    try:
        study = make_study(args.param, args.study, args.config, args.engine, args.exchange_step,
                           args.seed, args.samples)
        if args.workers is not None and args.workers < 1:
            raise StudyError(f"--workers {args.workers}: expected at least 1")
        if args.workers is not None and args.scheduler:
            raise StudyError("--workers and --scheduler: give one (the cluster has its workers)")
        out = Path(args.out)
        output.check(out, study, args.force)
        if not args.connect_timeout > 0:
            raise StudyError(f"--connect-timeout {args.connect_timeout}: expected a positive number")
        client = execute.connect(args.scheduler, args.connect_timeout) if args.scheduler else None
        output.prepare(out, study, args.force)
    except StudyError as err:
        raise UserError(str(err)) from None
    todo_all = points(study)
    done = output.read_rows(out)
    todo = [p for p in todo_all if p["point_id"] not in done]
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else \
        f"{args.workers or execute.default_workers()} local worker(s)"
    note = f" ({len(done)} already done, resuming)" if done else ""
    print(f"dct-sim sweep: {len(todo_all)} points over {', '.join(study.keys)}; "
          f"{len(todo)} to run on {where}{note}", file=sys.stderr)
    t0 = time.perf_counter()
    lost, failed = 0, 0
    if todo:
        if args.scheduler:
            results = execute.run_dask(todo, study.config_path, study.engine, study.exchange_step_s,
                                       client, study.digest())
        else:
            results = execute.run_local(todo, study.config_path, study.engine,
                                        study.exchange_step_s,
                                        args.workers or execute.default_workers())
        log = output.RowLog(out)
        bar = _bar(len(todo), args.quiet)
        try:
            for point, row in results:
                if row is None:
                    lost += 1
                else:
                    log.append(row)
                    done[row["point_id"]] = row
                    failed += bool(row.get("error"))
                bar.update(1)
                if failed or lost:
                    bar.set_postfix_str(f"{failed} failed" + (f", {lost} lost" if lost else ""),
                                        refresh=False)
        except StudyError as err:
            raise UserError(str(err)) from None
        except KeyboardInterrupt:
            bar.close()
            print(f"dct-sim sweep: interrupted; {len(done)} of {len(todo_all)} rows kept in "
                  f"{out / output.ROWS_FILE} (rerun the same command to resume)", file=sys.stderr)
            return 130
        finally:
            bar.close()
            log.close()
            close = getattr(results, "close", None)
            if close is not None:
                close()
    if client is not None:
        client.close()
    wall = time.perf_counter() - t0
    rows = list(done.values())
    written = output.write_results(out, study, rows, plots=not args.no_plots)
    failed_all = sum(1 for r in rows if r.get("error"))
    print(f"{len(rows)} of {len(todo_all)} points in {out / output.CSV_FILE} and "
          f"{out / output.PARQUET_FILE}"
          + (f", {len(written['plots'])} plots in {out / output.PLOTS_DIR}" if written["plots"] else "")
          + f"; {failed_all} failed (see their error column)" * bool(failed_all)
          + f"; ran {len(todo)} in {wall:.1f} s")
    if lost:
        print(f"dct-sim sweep: {lost} points lost (a worker died or the cluster went away); "
              "rerun the same command to run them", file=sys.stderr)
        return 1
    return 0


def _bar(total: int, quiet: bool):
    from tqdm import tqdm
    return tqdm(total=total, file=sys.stderr, disable=quiet, unit="run", desc="sweep",
                mininterval=0.5, dynamic_ncols=True)
