"""`dct-sim reference`: the paper's scenario in one process, no ROS.

Writes DIR/timeseries.npz (one array per field, units in the names) and DIR/summary.json.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dct_sim.errors import UserError


def add_arguments(parser) -> None:
    parser.add_argument("--engine", choices=("mean", "harmonic"), default=None,
                        help="engine model (default: the scenario's engine_model)")
    parser.add_argument("--config", default=None, metavar="FILE",
                        help="scenario file (default: config/scenario_paper.yaml)")
    from dct_sim.options import add_exchange_step_argument
    add_exchange_step_argument(parser, "exchange (coupling) step in s (default: the scenario's "
                                       "exchange_step_s)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def write_result(result, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    series = result.series
    arrays = {name: series[name] for name in series.dtype.names}
    np.savez_compressed(out / "timeseries.npz", **arrays)
    summary = result.summary()
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def run_context(config, summary: dict) -> dict:
    """What a single run's summary line needs beyond the summary: the run's tooth landing
    offset (``config``'s; None when the configuration is not known) and the shipped
    engagement study that covers the run (``dct_sim.study.engagement.covering_study``)."""
    if config is None:
        return {"landing_offset_rad": None, "study": None}
    from dct_sim.study.engagement import covering_study
    return {"landing_offset_rad": config.synchroniser.chamfer.hub_initial_offset_rad,
            "study": covering_study(config, summary["engine"], summary["exchange_step_s"])}


def engagement_lines(summary: dict, context: dict | None = None) -> list[str]:
    """The engagement torque line: this run's figure, named as one landing and crank phase of a
    distribution, and the p95 of that distribution when a study covers the run."""
    import math
    context = context or {}
    off = context.get("landing_offset_rad")
    where = "landing offset " + ("not recorded" if off is None else f"{off * 1e3:+.2f} mrad")
    crank = summary.get("initial_crank_angle_rad")
    if crank is not None:
        where += f", crank phase {math.degrees(crank):.1f} deg" + \
            (" (no effect: mean engine)" if summary.get("engine") == "mean" else "")
    lines = [f"  peak engagement torque {summary['peak_engagement_torque_nm']:.1f} Nm "
             f"(dog-flank impact) at this landing: {where}"]
    study = context.get("study")
    if study:
        q = study["engagement_torque_nm"]
        lo, hi = q["p95_ci95"]
        grid = f"{study['landings']} landings" + (f" x {study['crank_phases']} crank phases"
                                                  if study["crank_phases"] > 1 else "")
        lines.append(f"                         p95 over landings {q['p95']:.0f} Nm [{lo:.0f}, {hi:.0f}], "
                     f"worst {q['worst']:.0f} Nm ({grid}), see `dct-sim study engagement`")
    else:
        lines.append("                         one landing of a distribution: for its p95 over "
                     "landings see `dct-sim study engagement`")
    return lines


#: moments that share a word elsewhere, told apart where they are printed
EVENT_NOTES = {"lockup_s": "  (dog engagement: phase LOCKED; not the DOF merge, "
                           "which ends the run end_after_lockup_s later)"}


def format_summary(summary: dict, context: dict | None = None) -> str:
    """The summary as text; ``context`` (:func:`run_context`) names the run's landing offset
    and the study that covers it."""
    lines = [f"engine {summary['engine']}, {summary['sim_time_s'] * 1e3:.1f} ms simulated in "
             f"{summary['wall_time_s']:.2f} s wall (exchange step {summary['exchange_step_s']:g} s)"]
    for key, value in summary["events"].items():
        shown = "never" if value is None else f"{value * 1e3:8.2f} ms"
        lines.append(f"  {key:22s} {shown}" + EVENT_NOTES.get(key, ""))
    lines.append(f"  stick-slip episodes    {summary['stick_slip_episodes']}")
    if "sync_cone_torque_nm" in summary:
        lines.append(f"  sync torque (eq. 4)    {summary['sync_cone_torque_nm']:.2f} Nm (cone slipping, "
                     "sleeve blocked at the ring: median)")
        lines.append(f"  ring-bump torque       {summary['peak_ring_bump_torque_nm']:.1f} Nm (peak, cone + "
                     "chamfer, as the sleeve strikes the ring)")
    else:
        lines.append(f"  peak sync torque       {summary['peak_sync_torque_nm']:.1f} Nm (cone, sleeve at the ring)")
    if "peaks_from" in summary:
        lines.append(f"  peaks from             {summary['peaks_from']}")
    if "peak_engagement_torque_nm" in summary:
        lines.append(f"  peak indexing torque   {summary['peak_indexing_torque_nm']:.1f} Nm (gear chamfers)")
        lines.extend(engagement_lines(summary, context))
        lines.append(f"  peak contact force     {summary['peak_ring_contact_force_n']:.0f} N at the ring, "
                     f"{summary['peak_hub_contact_force_n']:.0f} N at the gear (second bump)")
        lines.append(f"  peak piston force      {summary['peak_piston_force_n']:.0f} N")
    if "peak_sleeve_force_n" in summary:
        lines.append(f"  peak sleeve force      {summary['peak_sleeve_force_n']:.0f} N (axial, any phase)")
    lines.append(f"  lockup impulse         {summary['lockup_impulse_nm']:.1f} Nm (momentum jump at the merge / step: not a torque)")
    return "\n".join(lines)


def run(args) -> int:
    from dct_sim.config import load_config
    from dct_sim.cosim import print_progress, simulate
    config = load_config(args.config)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a directory")
    if args.exchange_step is not None and not (0 < args.exchange_step <= 1e-2):
        raise UserError(f"--exchange-step {args.exchange_step}: expected a step in (0, 0.01] s")
    from dct_sim.config import step_count_problem
    h = args.exchange_step if args.exchange_step is not None else config.scenario.exchange_step_s
    if step_count_problem(config.scenario.end_time_s, h):
        raise UserError(f"--exchange-step {h}: expected "
                        f"{step_count_problem(config.scenario.end_time_s, h)}")
    from dct_sim.safe_io import InputFileError, check_output_file
    try:                                # writable before the run, not after it
        for name in ("timeseries.npz", "summary.json"):
            check_output_file(out / name, "--out", create_parents=False)
    except InputFileError as err:
        raise UserError(str(err)) from None
    try:
        # non-finite values are detected and reported (FloatingPointError below): numpy's
        # overflow warnings on the way there would only add lines
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            result = simulate(config, args.engine, args.exchange_step,
                              progress=None if args.quiet else print_progress)
    except FloatingPointError as err:
        raise UserError(f"numerical failure: {err}", code=3) from None
    summary = write_result(result, out)
    print(format_summary(summary, run_context(config, summary)))
    print(f"wrote {out / 'timeseries.npz'} and {out / 'summary.json'}")
    return 0 if summary["events"]["lockup_s"] is not None else 1
