"""`dct-sim report BAG --out FILE.html`: one self-contained HTML page of a recorded run.

The page holds the engagement summary (``dct_sim.bags.summary.bag_summary``: the numbers of
``dct-sim summary BAG --json``, also embedded as JSON in ``<script type="application/json"
id="dct-summary">``), the events timeline, the paper's Figs. 6-14 (``dct_sim.analysis.plots``),
the spectra's peaks (``dct_sim.analysis.fft``), the bag's completeness
(``dct_sim.bags.verify``, metadata.yaml), the run's parameters (what the bag records, and the
configuration the reference ran with) and the comparison with the monolithic reference
(``dct_sim.cosim.simulate`` at the bag's engine model and exchange step, as ``dct-sim run`` is
checked against it). Figures are PNGs embedded as base64 ``data:`` URIs: the page references
nothing outside itself (no scripts, fonts, styles or images from elsewhere).

The bag does not record the configuration file it was run with: the reference runs
``--config`` (default: the paper's scenario), and the page warns when the values the bag does
record (engine model, throttle) disagree with it.

Exit codes: 0 written; 2 a damaged, foreign or missing bag (one line, as ``dct-sim plot``) or
bad arguments; 1 a bag that holds no readable run (as ``dct-sim summary``).
"""
from __future__ import annotations

import dataclasses
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from dct_sim.errors import UserError

from dct_sim.analysis.report_html import FIGURE_CAPTIONS, TIMELINE_PNG, png_data_uri  # noqa: F401,E501


@dataclasses.dataclass
class Report:
    bag: str
    summary: dict                    # bag_summary(...).summary: `dct-sim summary --json`
    bag_summary: Any                 # dct_sim.bags.summary.BagSummary
    fft: dict                        # fft.analyse result (spectra stripped)
    figures: dict[str, bytes]        # file name -> PNG bytes (TIMELINE_PNG first)
    phases: list[tuple[float, str]]  # (time_s, phase entered)
    completeness: dict
    recorded: dict                   # parameters the bag records
    config: dict                     # flattened configuration the reference ran with
    config_source: str
    config_warnings: list[str]
    comparison: dict


def progress(line: str) -> None:
    print(f"dct-sim report: {line}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------- reading the bag
def verified_bag(bag: str, allow_partial: bool):
    """The verified bag's check (``open_bag``: one line for a damaged or foreign one)."""
    from dct_sim.bags.reader import BagReadError
    from dct_sim.bags.verify import open_bag
    try:
        return open_bag(bag, allow_partial=allow_partial).check
    except BagReadError as err:
        raise UserError(str(err)) from None


def read_summary(bag: str):
    from dct_sim.bags.summary import SummaryError, bag_summary
    try:
        return bag_summary(bag)
    except SummaryError as err:
        raise UserError(str(err), code=1) from None


def completeness(check, result) -> dict:
    """What the bag holds and whether it is whole: verify's check, metadata.yaml, the run."""
    from dct_sim.bags.metadata import BagMetadata, MetadataError
    meta = None
    if check.path.is_dir():
        try:
            meta = BagMetadata.load(check.path)
        except MetadataError:
            meta = None                 # check.metadata_problem says why
    last = check.last_complete_step()
    return {
        "verified": check.ok,
        "problems": list(check.foreign) + list(check.damage),
        "metadata_problem": check.metadata_problem,
        "run_complete": result.complete,
        "run_problems": list(result.problems),
        "last_complete_step": None if last is None else {"run_id": last[0], "step": last[1],
                                                         "time_s": last[2]},
        "files": [{"name": f.path.name, "size_bytes": f.size, "complete": f.complete,
                   "chunks_ok": f.chunks_ok, "chunks_total": f.chunks_total,
                   "messages_ok": f.messages_ok, "messages_total": f.messages_total,
                   "damage": f.damage} for f in check.files],
        "topics": [] if meta is None else [(t.name, t.type, t.message_count) for t in meta.topics],
        "custom_data": {} if meta is None else dict(meta.custom_data),
    }


def recorded_parameters(summary: dict, result, read: dict) -> dict:
    """The run's parameters as the bag records them (the messages of step 0, the last status)."""
    from dct_sim import topics as T
    steps = read["steps"]
    engine0 = steps[T.ENGINE_OUTPUT].get(0)
    status = read["status"]
    out = {
        "run_id": result.run_id, "engine model": summary["engine"],
        "exchange step [s]": summary["exchange_step_s"], "steps": result.steps,
        "simulated time [s]": float(f"{summary['sim_time_s']:.9g}"), "TCU": result.tcu,
        "throttle": None if engine0 is None else float(engine0.throttle),
    }
    if status is not None:
        out["last status"] = _status_line(status)
        out["participants"] = ", ".join(status.participants)
        out["TCU (status)"] = status.tcu
    return out


def _status_line(status) -> str:
    from dct_sim.bags.summary import STATE_NAMES
    state = STATE_NAMES.get(int(status.state), str(status.state))
    return f"{state} at step {status.step}" + (f" ({status.reason})" if status.reason else "")


# ---------------------------------------------------------------------------- configuration
def flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    """``{"scenario.throttle": 0.5, ...}`` of a configuration (dataclasses, dicts, lists)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for key, item in value.items():
            out.update(flatten(item, f"{prefix}.{key}" if prefix else str(key)))
        return out
    if isinstance(value, (list, tuple)) and any(dataclasses.is_dataclass(v) or isinstance(v, dict)
                                                for v in value):
        out = {}
        for i, item in enumerate(value):
            out.update(flatten(item, f"{prefix}[{i}]"))
        return out
    return {prefix: value}


def config_warnings(cfg, recorded: dict) -> list[str]:
    """Where the bag's recorded values disagree with the configuration of the reference."""
    out = []
    throttle = recorded.get("throttle")
    if throttle is not None and not math.isclose(throttle, cfg.scenario.throttle, rel_tol=1e-12):
        out.append(f"the bag's throttle {throttle:g} is not scenario.throttle "
                   f"{cfg.scenario.throttle:g} of {cfg.source}: the bag was recorded with "
                   "another configuration (give it with --config)")
    return out


# ---------------------------------------------------------------------------- the reference
def compare_with_reference(cfg, summary: dict, bag_series) -> dict:
    """The monolith at the bag's engine and exchange step against the bag (summary, events,
    every field of every step)."""
    import json

    from dct_sim.cosim import simulate
    ref = simulate(cfg, summary["engine"], summary["exchange_step_s"])
    ref_summary = json.loads(json.dumps(ref.summary()))
    skip = ("wall_time_s", "tcu", "complete", "incomplete", "steps_read")
    same_summary = ({k: v for k, v in summary.items() if k not in skip}
                    == {k: v for k, v in ref_summary.items() if k not in skip})
    events = []
    for key, t_bag in summary["events"].items():
        t_ref = ref_summary["events"].get(key)
        diff = None if t_bag is None or t_ref is None else t_bag - t_ref
        events.append({"event": key, "bag_s": t_bag, "reference_s": t_ref, "diff_s": diff})
    peaks = [{"key": k, "bag": summary[k], "reference": ref_summary[k],
              "diff": summary[k] - ref_summary[k]}
             for k in summary if k.startswith(("peak_", "lockup_impulse"))
             and isinstance(summary[k], (int, float)) and k in ref_summary]
    return {"engine": ref.engine, "exchange_step_s": ref.exchange_step_s,
            "reference_wall_s": ref.wall_time_s, "same_summary": same_summary,
            "events": events, "peaks": peaks, **series_differences(bag_series, ref.series)}


def series_differences(bag, ref) -> dict:
    """Steps compared, fields that differ (largest |difference| first), bit-for-bit or not."""
    import numpy as np
    n = min(len(bag), len(ref))
    fields = [f for f in ref.dtype.names if f in (bag.dtype.names or ())]
    differing = []
    for name in fields:
        a, b = np.asarray(bag[name][:n], float), np.asarray(ref[name][:n], float)
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        if not same.all():
            first = int(np.flatnonzero(~same)[0])
            worst = float(np.nanmax(np.abs(a - b))) if np.isfinite(a - b).any() else math.nan
            differing.append({"field": name, "first_step": first, "max_abs_diff": worst})
    differing.sort(key=lambda d: (d["first_step"], -(d["max_abs_diff"] or 0)))
    return {"steps_bag": len(bag), "steps_reference": len(ref), "steps_compared": n,
            "fields_compared": len(fields), "differing_fields": differing,
            "bit_for_bit": not differing and len(bag) == len(ref)}


# ---------------------------------------------------------------------------- figures
def figure_pngs(runs, results, config: str | None, phases, events: dict) -> dict[str, bytes]:
    """The events timeline and the figure set of ``dct-sim plot``, as PNG bytes."""
    from dct_sim.analysis import plots
    with tempfile.TemporaryDirectory(prefix="dct-report-") as tmp:
        out = Path(tmp)
        paths = [timeline_figure(phases, events, runs[0].t_s[-1], out)]
        paths += plots.draw_figures(runs, results, out, config)
        return {p.name: p.read_bytes() for p in paths}


def timeline_figure(phases, events: dict, end_s: float, out: Path) -> Path:
    """Phases as coloured bands over simulated time, the summary's events marked."""
    from dct_sim.analysis.plots import _mpl
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(10, 2.8))
    bounds = [t for t, _ in phases[1:]] + [end_s]
    for i, ((t0, name), t1) in enumerate(zip(phases, bounds)):
        ax.broken_barh([(t0 * 1e3, max(t1 - t0, 1e-9) * 1e3)], (0, 1), color=f"C{i % 10}",
                       alpha=0.35)
        ax.text((t0 + t1) / 2 * 1e3, 0.5, name, ha="center", va="center", fontsize=7,
                rotation=90 if (t1 - t0) < 0.08 * end_s else 0)
    for k, (key, t) in enumerate((k, t) for k, t in events.items() if t is not None):
        ax.axvline(t * 1e3, color="k", lw=0.7, ls=":")
        ax.text(t * 1e3, 1.02 + 0.22 * (k % 3), key.removesuffix("_s"), fontsize=6,
                ha="center", va="bottom")
    ax.set_xlim(0, end_s * 1e3)
    ax.set_ylim(0, 1.8)
    ax.set_yticks([])
    ax.set_xlabel("simulated time [ms]")
    ax.set_title("phases and events", fontsize=9, loc="left")
    fig.tight_layout()
    path = out / TIMELINE_PNG
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------- the command
def collect(bag: str, config: str | None, allow_partial: bool) -> Report:
    from dct_sim.analysis import fft, plots
    from dct_sim.analysis.plots import PHASE_SHORT
    from dct_sim.bags.series import SeriesError, series_from_bag
    from dct_sim.config import load_config

    check = verified_bag(bag, allow_partial)    # a refused bag: its one line, nothing before
    progress(f"{bag}: verified; reading the run")
    result = read_summary(bag)
    summary = result.summary
    try:
        bag_series, info = series_from_bag(bag, exchange_step_s=summary["exchange_step_s"],
                                           run_id=result.run_id, with_info=True)
    except SeriesError as err:
        raise UserError(str(err), code=1) from None
    cfg = load_config(config)
    recorded = recorded_parameters(summary, result, info["read"])
    progress("vibration windows and spectra")
    runs, results = plots.load_runs([bag], config, allow_partial)
    phases = [(t, PHASE_SHORT.get(p, str(p))) for t, p in runs[0].phase_changes()]
    progress("drawing the figures")
    figures = figure_pngs(runs, results, config, phases, summary["events"])
    progress(f"running the monolithic reference ({summary['engine']} engine, exchange step "
             f"{summary['exchange_step_s']:g} s, {cfg.source})")
    t0 = time.monotonic()
    comparison = compare_with_reference(cfg, summary, bag_series)
    progress(f"reference done in {time.monotonic() - t0:.1f} s")
    return Report(bag=str(bag), summary=summary, bag_summary=result,
                  fft=fft._public(results[0]), figures=figures, phases=phases,
                  completeness=completeness(check, result), recorded=recorded,
                  config=flatten({k: v for k, v in vars(cfg).items() if k != "source"}),
                  config_source=cfg.source, config_warnings=config_warnings(cfg, recorded),
                  comparison=comparison)


def write_atomically(path: Path, text: str) -> None:
    """A reader (a browser reloading the page) never sees half a file."""
    import os
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def add_arguments(parser) -> None:
    parser.add_argument("bag", metavar="BAG", help="bag directory (or one .mcap file)")
    parser.add_argument("--out", required=True, metavar="FILE.html",
                        help="the HTML file to write (self-contained: figures embedded)")
    parser.add_argument("--config", metavar="FILE",
                        help="scenario the run was made with, for the reference, R_I and the "
                             "eigen-modes (the bag does not record it; default: the paper's "
                             "scenario)")
    from dct_sim.bags.verify import add_allow_partial_argument
    add_allow_partial_argument(parser)


def run(args) -> int:
    from dct_sim.analysis.report_html import render
    from dct_sim.safe_io import InputFileError, check_output_file
    try:                                # writable before the analysis, not after it
        check_output_file(args.out, "--out", create_parents=False)
    except InputFileError as err:
        raise UserError(str(err)) from None
    report = collect(args.bag, args.config, args.allow_partial)
    text = render(report)
    try:
        write_atomically(Path(args.out), text)
    except OSError as err:
        raise UserError(f"--out {args.out}: {err.strerror or err}") from None
    progress(f"wrote {args.out} ({len(text.encode()) / 1024:.0f} kB, "
             f"{len(report.figures)} figures)")
    print(args.out)
    return 0
