"""The engagement as a distribution: peaks over a grid of tooth landings x crank phases (ROS-free).

One monolithic run (``dct_sim.cosim.simulate``, through the sweep's ``study.point.run_point``)
per grid point: landing offset ``synchroniser.chamfer.hub_initial_offset_rad`` at the
mid-points of ``n_landings`` equal cells of one hub pitch
(``dct_sim.analysis.engagement.landing_offsets``) times crank phase at t = 0
``scenario.initial_crank_angle_rad`` at k pi / ``n_phases`` over one firing interval
(``dct_sim.analysis.engagement.crank_phases``). Of each quantity (:data:`QUANTITIES`, the peaks
of ``dct_sim.cosim.summarise``) the statistics of ``dct_sim.analysis.engagement.bootstrap``
(median, p95, p99, worst, each with its 95 % bootstrap interval), and their convergence in the
sample: each half grid (every other landing, every other crank phase) against the whole.

Output directory: ``summary.json`` (the grid, steps, command and wall time, and per quantity
of :data:`QUANTITIES` at the top level the statistics of :func:`study_summary`),
``grid.parquet`` (one row per grid point), ``engagement.png`` (heat maps over landing x crank
phase and the distributions).
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from dct_sim.analysis import engagement as eg

#: summary.json quantity -> the run summary's key (dct_sim.cosim.summarise)
QUANTITIES = {
    "engagement_torque_nm": "peak_engagement_torque_nm",
    "indexing_torque_nm": "peak_indexing_torque_nm",
    "ring_contact_force_n": "peak_ring_contact_force_n",
    "hub_contact_force_n": "peak_hub_contact_force_n",
}
LABELS = {
    "engagement_torque_nm": "engagement (dog-flank) torque (Nm)",
    "indexing_torque_nm": "indexing torque (Nm)",
    "ring_contact_force_n": "ring contact force, first bump (N)",
    "hub_contact_force_n": "gear-chamfer contact force, second bump (N)",
}
STEP_KEYS = ("scenario.plant_input_sub_step_s", "scenario.plant_max_sub_step_s",
             "hydraulics.sub_step_s", "scenario.exchange_step_s")
SUMMARY_FILE, PARQUET_FILE, FIGURE_FILE = "summary.json", "grid.parquet", "engagement.png"
SCHEMA = "dct_sim engagement study 1"


def step_params(config, halved: bool) -> dict[str, float]:
    """The four steps of a grid point: the configuration's, or every one halved (internal
    steps by ``SimConfig.with_internal_steps_scaled(0.5)``, the exchange step by half)."""
    c = config.with_internal_steps_scaled(0.5) if halved else config
    h = config.scenario.exchange_step_s * (0.5 if halved else 1.0)
    return {"scenario.plant_input_sub_step_s": c.scenario.plant_input_sub_step_s,
            "scenario.plant_max_sub_step_s": c.scenario.plant_max_sub_step_s,
            "hydraulics.sub_step_s": c.hydraulics.sub_step_s,
            "scenario.exchange_step_s": h}


def grid_points(config, n_landings: int, n_phases: int, halved: bool = False,
                overrides: dict | None = None) -> list[dict]:
    """The grid as study points (``{"point_id", "params", "landing_index", "phase_index"}``),
    the crank phase varying fastest; ``overrides`` (configuration key -> value) in every point."""
    steps = {**(overrides or {}), **step_params(config, halved)}
    pts = []
    for i, offset in enumerate(eg.landing_offsets(config, n_landings)):
        for j, phase in enumerate(eg.crank_phases(n_phases)):
            pts.append({"point_id": len(pts), "landing_index": i, "phase_index": j,
                        "params": {eg.LANDING_KEY: float(offset), eg.CRANK_KEY: float(phase),
                                   **steps}})
    return pts


def values(rows: list[dict], quantity: str, mask: Iterable[bool] | None = None) -> np.ndarray:
    key = QUANTITIES[quantity]
    sel = rows if mask is None else [r for r, m in zip(rows, mask) if m]
    return np.asarray([r[key] for r in sel], float)


def study_summary(rows: list[dict], n_landings: int, n_phases: int, resamples: int,
                  seed: int) -> dict:
    """Per quantity the statistics with their intervals, and the convergence in the sample.

    ``rows``: the finished grid points (without error), each with ``landing_index`` and
    ``phase_index``. Convergence: the half grids (even landing indices: every other landing;
    even phase indices) against the whole grid; a statistic is ``within`` when the half grid's
    estimate lies inside the whole grid's 95 % interval, i.e. doubling the sample moved it by
    less than that interval."""
    out: dict[str, Any] = {}
    halves = {}
    if n_landings >= 2:
        halves["landings_halved"] = [r["landing_index"] % 2 == 0 for r in rows]
    if n_phases >= 2:
        halves["crank_phases_halved"] = [r["phase_index"] % 2 == 0 for r in rows]
    for q in QUANTITIES:
        full = eg.bootstrap(values(rows, q), resamples, seed)
        conv = {}
        for name, mask in halves.items():
            half = eg.bootstrap(values(rows, q, mask), resamples, seed)
            entry = {"n": half["n"]}
            for stat in ("median", "p95", "p99", "worst"):
                lo, hi = full[f"{stat}_ci95"]
                entry[stat] = half[stat]
                entry[f"{stat}_ci95"] = half[f"{stat}_ci95"]
                entry[f"{stat}_change"] = full[stat] - half[stat]
                entry[f"{stat}_within"] = bool(lo <= half[stat] <= hi)
            conv[name] = entry
        full["convergence"] = conv
        out[q] = full
    return out


def converged(summary: dict, stats=("p95", "worst")) -> bool:
    """Every half grid of every quantity within the whole grid's interval for ``stats``."""
    return all(c[f"{s}_within"] for q in QUANTITIES for c in summary[q]
               ["convergence"].values() for s in stats)


def compare(summary: dict, baseline: dict) -> dict:
    """quantity -> statistic -> relative change of ``summary`` against ``baseline`` (two
    summary.json of the same grid, e.g. at the halved steps against the default ones)."""
    out = {}
    for q in QUANTITIES:
        a, b = summary[q], baseline[q]
        out[q] = {s: (a[s] - b[s]) / b[s] if b[s] else (0.0 if a[s] == b[s] else math.inf)
                  for s in ("median", "p95", "p99", "worst")}
    return out


# ------------------------------------------------------------------------------- outputs

def table(summary: dict) -> str:
    """The statistics as a text table (what the command prints)."""
    lines = [f"{'quantity':44s} {'median':>22s} {'p95':>22s} {'p99':>22s} {'worst':>22s}"]
    for q in QUANTITIES:
        s = summary[q]
        cells = [f"{s[k]:8.1f} [{s[k + '_ci95'][0]:6.1f},{s[k + '_ci95'][1]:6.1f}]"
                 for k in ("median", "p95", "p99", "worst")]
        lines.append(f"{LABELS[q]:44s} " + " ".join(f"{c:>22s}" for c in cells))
    lines.append("(in brackets the 95 % bootstrap interval; the worst case's is one-sided: its "
                 "upper end is the sample's maximum)")
    return "\n".join(lines)


def convergence_lines(summary: dict) -> list[str]:
    lines = []
    for q in QUANTITIES:
        for name, c in summary[q]["convergence"].items():
            full = summary[q]
            parts = []
            for s in ("p95", "worst"):
                lo, hi = full[f"{s}_ci95"]
                rel = c[f"{s}_change"] / full[s] * 100 if full[s] else 0.0
                parts.append(f"{s} {c[s]:.1f} -> {full[s]:.1f} ({c[f'{s}_change']:+.1f}, {rel:+.1f} %; "
                             f"interval [{lo:.1f}, {hi:.1f}]: "
                             + ("within" if c[f"{s}_within"] else "OUTSIDE") + ")")
            lines.append(f"  {q:22s} {name.replace('_', ' '):20s} {c['n']:5d} -> "
                         f"{full['n']:5d} points: " + "; ".join(parts))
    return lines


def comparison_lines(changes: dict) -> list[str]:
    lines = [f"  {'quantity':22s} " + " ".join(f"{s:>9s}" for s in ("median", "p95", "p99", "worst"))]
    for q, ch in changes.items():
        lines.append(f"  {q:22s} " + " ".join(f"{ch[s] * 100:+8.2f}%" for s in ch))
    return lines


def write_parquet(path: Path, rows: list[dict]) -> None:
    """Every grid point (failed ones with their error), ordered by point id."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from dct_sim.study.output import _column
    rows = sorted(rows, key=lambda r: r["point_id"])
    cols: dict[str, None] = {}
    for r in rows:
        for k in r:
            cols.setdefault(k, None)
    pq.write_table(pa.table({c: _column([r.get(c) for r in rows]) for c in cols}), path)


def write_figure(path: Path, rows: list[dict], summary: dict, n_landings: int,
                 n_phases: int) -> None:
    """Heat maps of each quantity over landing offset x crank phase (top) and its
    distribution with median, p95 and worst (bottom)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    offsets = [summary["landing_offsets_rad"][0], summary["landing_offsets_rad"][-1]]
    phases = [math.degrees(p) for p in summary["crank_phases_rad"]]
    fig, axes = plt.subplots(2, len(QUANTITIES), figsize=(4.2 * len(QUANTITIES), 7.0),
                             squeeze=False)
    for col, q in enumerate(QUANTITIES):
        grid = np.full((n_landings, n_phases), np.nan)
        for r in rows:
            grid[r["landing_index"], r["phase_index"]] = r[QUANTITIES[q]]
        ax = axes[0, col]
        dp = (phases[1] - phases[0]) if len(phases) > 1 else 180.0
        dl = (offsets[1] - offsets[0]) / max(1, n_landings - 1) if n_landings > 1 else 0.1
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis",
                       extent=(phases[0] - dp / 2, phases[-1] + dp / 2,
                               (offsets[0] - dl / 2) * 1e3, (offsets[1] + dl / 2) * 1e3))
        fig.colorbar(im, ax=ax, shrink=0.85)
        ax.set_title(LABELS[q], fontsize=8)
        ax.set_xlabel("crank phase at t = 0 (deg)", fontsize=7)
        ax.set_ylabel("landing offset (mrad)", fontsize=7)
        ax.tick_params(labelsize=7)
        s = summary[q]
        ax = axes[1, col]
        v = values(rows, q)
        ax.hist(v, bins=min(40, max(5, len(v) // 10)), color="0.6")
        for stat, style in (("median", ":"), ("p95", "--"), ("p99", "-."), ("worst", "-")):
            ax.axvline(s[stat], color="C3", linestyle=style, linewidth=1,
                       label=f"{stat} {s[stat]:.0f}")
            lo, hi = s[f"{stat}_ci95"]
            if stat in ("p95", "worst"):
                ax.axvspan(lo, hi, color="C3", alpha=0.12)
        ax.legend(fontsize=6)
        ax.set_xlabel(LABELS[q], fontsize=7)
        ax.set_ylabel("grid points", fontsize=7)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"{summary['engine']} engine, {n_landings} landings x {n_phases} crank phases "
                 f"({len(rows)} runs" + (", steps halved" if summary["steps_halved"] else "")
                 + "); shaded: 95 % bootstrap intervals of p95 and worst", fontsize=9)
    fig.subplots_adjust(left=0.05, right=0.98, bottom=0.07, top=0.92, hspace=0.35, wspace=0.3)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def write_summary(path: Path, summary: dict) -> None:
    path.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")


def read_summary(path: Path) -> dict:
    """A summary.json of this command (or the directory holding one); ValueError if not."""
    p = Path(path)
    if p.is_dir():
        p = p / SUMMARY_FILE
    try:
        data = json.loads(p.read_text())
    except (ValueError, UnicodeDecodeError):
        data = None
    if not isinstance(data, dict) or data.get("schema") != SCHEMA or \
            not all(isinstance(data.get(q), dict) for q in QUANTITIES):
        raise ValueError(f"{p}: not a summary.json of dct-sim study engagement")
    return data


# ------------------------------------------------- the study a single run is set beside

def model_digest() -> str:
    """sha256 of the model's sources (dct_sim/physics/*.py and dct_sim/cosim.py): a study
    recorded with another model is not quoted beside a run of this one."""
    import hashlib
    pkg = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for path in sorted((pkg / "physics").glob("*.py")) + [pkg / "cosim.py"]:
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


def comparable_digest(config) -> str:
    """The configuration's digest with landing offset and crank phase set to 0: the same for
    every run that a study over landings and crank phases covers."""
    from dct_sim.study.definition import config_digest
    from dct_sim.study.point import configure
    return config_digest(configure(config, {eg.LANDING_KEY: 0.0, eg.CRANK_KEY: 0.0}))


#: the studies of the shipped scenario, one per engine, as the command wrote them (their
#: ``command`` field; docs/VALIDATION.md); a single run's summary quotes the p95 of the one that
#: covers the run
SHIPPED_DIR = Path(__file__).resolve().parent.parent.parent / "docs" / "engagement_study"
SHIPPED_STUDIES = (SHIPPED_DIR / "harmonic.json", SHIPPED_DIR / "mean.json")


def covering_study(config, engine: str, exchange_step_s: float,
                   paths: Iterable[Path] | None = None) -> dict | None:
    """The first study summary of ``paths`` (default :data:`SHIPPED_STUDIES`) that covers a run
    of ``config`` with ``engine`` at ``exchange_step_s``: the same configuration but for
    landing offset and crank phase, the same engine and steps, the same model sources
    (:func:`model_digest`). None if none does."""
    try:
        digest = comparable_digest(config)
    except Exception:   # noqa: BLE001  (a configuration no study could cover)
        return None
    for path in SHIPPED_STUDIES if paths is None else paths:
        try:
            study = read_summary(path)
        except (OSError, ValueError):
            continue
        step = study.get("exchange_step_s")
        if (study.get("engine") == engine and not study.get("steps_halved")
                and not study.get("overrides")
                and isinstance(step, (int, float)) and exchange_step_s is not None
                and abs(step - exchange_step_s) <= 1e-9 * step
                and study.get("config_digest") == digest
                and study.get("model_digest") == model_digest()):
            return study
    return None
