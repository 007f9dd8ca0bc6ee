"""`dct-sim plot BAG [--compare BAG2] --out DIR`: the paper's figure set (Figs. 6-14) as PNGs.

Files written (``<a>`` = the first bag's engine model, e.g. mean; with ``--compare`` both runs
are overlaid, first bag solid, second dashed):

* ``fig06_sleeve_torque.png``      sleeve displacement [mm] and synchroniser torque [Nm]
                                   (total, cone, chamfer)   - paper Figs. 6 / 9
* ``fig07_speeds_slip.png``        target-gear hub (gear2) and sleeve (sync2) speeds [rad/s],
                                   slip speed [rad/s]       - Figs. 7 / 10
* ``fig08_stick_slip.png``         slip speed close-up at the end of speed synchronisation,
                                   cone-stuck intervals shaded - Figs. 8 / 11
* ``fig12_relative_vibration.png`` sleeve relative vibration in the sync and indexing windows
                                   (one row per run)        - Fig. 12
* ``fig13_spectra.png``            its amplitude spectra (log scale), peaks and eigen-modes
                                   marked - Fig. 13
* ``fig14_spectra_below_500hz.png`` the < 500 Hz close-up with firing orders marked  - Fig. 14

Time axes are simulated time in ms; phase changes of the first run are marked by dotted lines
labelled with the phase entered.
"""
from __future__ import annotations

import os
from pathlib import Path

from dct_sim.errors import UserError

PHASE_SHORT = {0: "neutral", 1: "detent", 2: "free fly", 3: "blocking", 4: "unblocking",
               5: "free fly hub", 6: "indexing", 7: "locked"}


def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _label(series, i: int) -> str:
    return f"{series.engine_model or 'run'} engine" if series.engine_model else f"run {i + 1}"


def _mark_phases(ax, series, label: bool = True) -> None:
    changes = series.phase_changes()[1:]
    ymax = ax.get_ylim()[1]
    lo, hi = ax.get_xlim()
    for t, p in changes:
        if not lo <= t * 1e3 <= hi:
            continue
        ax.axvline(t * 1e3, color="0.5", lw=0.7, ls=":", zorder=0)
        if label:
            ax.text(t * 1e3, ymax, " " + PHASE_SHORT.get(p, str(p)), rotation=90, va="top",
                    ha="left", fontsize=7, color="0.35")


def _styles(n: int):
    return [dict(ls="-"), dict(ls="--")][:n]


def fig_sleeve_torque(plt, runs, out: Path) -> Path:
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for i, (s, st) in enumerate(zip(runs, _styles(len(runs)))):
        lab = _label(s, i)
        a.plot(s.t_s * 1e3, s.sleeve_position_m * 1e3, color="C0", label=lab, **st)
        b.plot(s.t_s * 1e3, s.sync_torque_nm, color="C3", label=f"total ({lab})", **st)
        if i == 0:
            b.plot(s.t_s * 1e3, s.cone_torque_nm, color="C1", lw=0.8, label="cone", **st)
            b.plot(s.t_s * 1e3, s.chamfer_torque_nm, color="C2", lw=0.8, label="chamfer", **st)
    a.set_ylabel("sleeve displacement [mm]")
    a.set_title("(a) sleeve displacement")
    b.set_ylabel("synchroniser torque [Nm]")
    b.set_xlabel("time [ms]")
    b.set_title("(b) effective synchroniser torque")
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        _mark_phases(ax, runs[0], label=ax is a)
    fig.tight_layout()
    path = out / "fig06_sleeve_torque.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def fig_speeds(plt, runs, out: Path) -> Path:
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for i, (s, st) in enumerate(zip(runs, _styles(len(runs)))):
        lab = _label(s, i)
        a.plot(s.t_s * 1e3, s.gear2_speed_rad_s, color="C0", label=f"hub / target gear ({lab})", **st)
        a.plot(s.t_s * 1e3, s.sync2_speed_rad_s, color="C1", label=f"sleeve ({lab})", **st)
        b.plot(s.t_s * 1e3, s.slip_speed_rad_s, color="C3", label=lab, **st)
    a.set_ylabel("speed [rad/s]")
    a.set_title("(a) synchroniser hub and sleeve speeds")
    b.set_ylabel("slip speed [rad/s]")
    b.set_xlabel("time [ms]")
    b.set_title("(b) synchroniser relative (slip) speed, gear2 - sync2")
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        _mark_phases(ax, runs[0], label=ax is a)
    fig.tight_layout()
    path = out / "fig07_speeds_slip.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _stick_slip_window(s) -> tuple[float, float]:
    import numpy as np
    from dct_sim.analysis.vibration import PHASE_BLOCKING, phase_span
    span = phase_span(s, PHASE_BLOCKING)
    if span is None:
        return float(s.t_s[0]), float(s.t_s[-1])
    b0, b1 = span
    stuck = np.flatnonzero(s.cone_stuck & (s.t_s >= b0) & (s.t_s <= b1 + 0.01))
    if stuck.size:
        start = max(b0, float(s.t_s[stuck[0]]) - 0.005)
    else:
        start = b1 - 0.25 * (b1 - b0)
    return start, min(float(s.t_s[-1]), b1 + 0.005)


def fig_stick_slip(plt, runs, out: Path) -> Path:
    import numpy as np
    fig, ax = plt.subplots(1, 1, figsize=(8, 4))
    t0, t1 = _stick_slip_window(runs[0])
    for i, (s, st) in enumerate(zip(runs, _styles(len(runs)))):
        m = (s.t_s >= t0) & (s.t_s <= t1)
        ax.plot(s.t_s[m] * 1e3, s.slip_speed_rad_s[m], color=f"C{3 + i}", label=_label(s, i), **st)
        stuck = s.cone_stuck & m
        if stuck.any():
            edges = np.flatnonzero(np.diff(np.concatenate([[0], stuck.astype(int), [0]])))
            for k in range(0, len(edges) - 1, 2):
                lo = s.t_s[edges[k]] * 1e3
                hi = s.t_s[min(edges[k + 1], len(s.t_s) - 1)] * 1e3
                ax.axvspan(lo, hi, color=f"C{3 + i}", alpha=0.12,
                           label="cone stuck" if k == 0 else None)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlim(t0 * 1e3, t1 * 1e3)
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("slip speed [rad/s]")
    ax.set_title("stick-slip in the cone clutch at the end of speed synchronisation")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _mark_phases(ax, runs[0])
    fig.tight_layout()
    path = out / "fig08_stick_slip.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def fig_vibration(plt, runs, results, out: Path) -> Path:
    n = len(runs)
    fig, axes = plt.subplots(n, 2, figsize=(10, 3.4 * n), squeeze=False)
    letters = "abcdefgh"
    for i, (s, res) in enumerate(zip(runs, results)):
        for j, name in enumerate(("sync", "indexing")):
            ax = axes[i][j]
            w = res["windows"].get(name, {})
            title = f"({letters[2 * i + j]}) {_label(s, i)}, during " \
                    f"{'synchronisation' if name == 'sync' else 'indexing'}"
            if "_signal" not in w:
                ax.text(0.5, 0.5, w.get("error", "no data"), ha="center", va="center",
                        fontsize=8, wrap=True, transform=ax.transAxes)
            else:
                t, v = w["_signal"]
                ax.plot(t * 1e3, v, lw=0.8, color=f"C{i}")
                ax.axhline(0, color="k", lw=0.5)
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("time [ms]")
            ax.set_ylabel(f"relative vibration [{'µm' if res['amplitude_unit'] == 'um' else 'rad'}]")
            ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out / "fig12_relative_vibration.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _fig_spectra(plt, runs, results, out: Path, fmax: float | None, name: str,
                 modes) -> Path:
    import numpy as np
    fig, axes = plt.subplots(2, 1, figsize=(9, 7))
    unit = results[0]["amplitude_unit"]
    for j, wname in enumerate(("sync", "indexing")):
        ax = axes[j]
        top = fmax
        for i, (s, res, st) in enumerate(zip(runs, results, _styles(len(runs)))):
            w = res["windows"].get(wname, {})
            spec = w.get("_spectrum")
            if spec is None:
                continue
            hi = top or spec.sample_rate_hz / 2
            m = spec.freq_hz <= hi
            ax.plot(spec.freq_hz[m], spec.amplitude[m], lw=0.8, color=f"C{i}",
                    label=f"{_label(s, i)} (resolution {spec.resolution_hz:.1f} Hz)", **st)
            for p in w["peaks"]:
                if p["freq_hz"] <= hi:
                    near = p["nearest"]
                    tag = near["name"] if near and near.get("within_resolution") else ""
                    ax.annotate(f"{p['freq_hz']:.0f} Hz\n{tag}", (p["freq_hz"], p["amplitude"]),
                                fontsize=6, ha="center", va="bottom", color=f"C{i}")
            if fmax is not None and res.get("orders"):
                we = w.get("engine_speed_rad_s", float("nan"))
                if np.isfinite(we):
                    from dct_sim.analysis.fft import engine_cylinders, order_candidates
                    for oname, f in order_candidates(we, engine_cylinders(), hi):
                        ax.axvline(f, color=f"C{i}", lw=0.6, ls="-.", alpha=0.5)
                        ax.text(f, 0, oname, rotation=90, fontsize=6, va="bottom", color=f"C{i}")
            top = hi
        if fmax is None and ax.lines:
            # full range: log amplitude, so the modes above 500 Hz show beside the orders below
            ymax = max(float(np.nanmax(line.get_ydata())) for line in ax.lines)
            if ymax > 0:
                ax.set_yscale("log")
                ax.set_ylim(ymax * 1e-5, ymax * 3)
        if top is not None:
            for mname, f in modes:
                if 0 < f <= top:
                    ax.axvline(f, color="0.6", lw=0.6, ls=":")
                    ax.text(f, ax.get_ylim()[1], "$\\omega_{n%s}$" % mname.replace("mode ", ""),
                            rotation=90, fontsize=7, va="top", color="0.4")
            ax.set_xlim(0, top)
        ax.set_title(f"FFT of the sleeve relative vibration during "
                     f"{'synchronisation' if wname == 'sync' else 'indexing'}"
                     + (f" (< {fmax:.0f} Hz)" if fmax else ""), fontsize=9)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel(f"amplitude [{'µm' if unit == 'um' else 'rad'}]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    path = out / name
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def load_runs(bags: list[str], config: str | None = None, allow_partial: bool = False):
    """(plant series, fft.analyse result with spectra) of each bag, every bag verified and read."""
    from dct_sim.analysis import fft
    from dct_sim.analysis import vibration as vib

    runs, results = [], []
    for b in bags:
        try:
            runs.append(vib.load_plant_series(b, allow_partial=allow_partial))
        except vib.AnalysisError as err:
            raise UserError(str(err)) from None
        results.append(fft.analyse(b, ["sync", "indexing"], config=config, with_spectra=True,
                                   allow_partial=allow_partial))
    return runs, results


def draw_figures(runs, results, out: Path, config: str | None = None) -> list[Path]:
    """The figure set (module doc) of runs already read (:func:`load_runs`) into ``out``."""
    from dct_sim.analysis import fft
    modes, _ = fft.eigen_modes(config, locked=False)
    plt = _mpl()
    return [
        fig_sleeve_torque(plt, runs, out),
        fig_speeds(plt, runs, out),
        fig_stick_slip(plt, runs, out),
        fig_vibration(plt, runs, results, out),
        _fig_spectra(plt, runs, results, out, None, "fig13_spectra.png", modes),
        _fig_spectra(plt, runs, results, out, 500.0, "fig14_spectra_below_500hz.png", modes),
    ]


def make_figures(bags: list[str], out_dir: str | os.PathLike, config: str | None = None,
                 allow_partial: bool = False) -> list[Path]:
    runs, results = load_runs(bags, config, allow_partial)   # everything read before writing
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"cannot create {out}: {err.strerror}") from None
    return draw_figures(runs, results, out, config)


def add_arguments(parser) -> None:
    parser.add_argument("bag", help="bag directory (or .mcap file)")
    parser.add_argument("--compare", metavar="BAG2",
                        help="overlay a second run (e.g. harmonic engine over mean engine)")
    parser.add_argument("--out", required=True, metavar="DIR", help="directory for the PNGs")
    parser.add_argument("--config", help="scenario file for R_I and eigen-modes "
                                         "(default: the paper's scenario)")
    from dct_sim.bags.verify import add_allow_partial_argument
    add_allow_partial_argument(parser)


def run(args) -> int:
    bags = [args.bag] + ([args.compare] if args.compare else [])
    from dct_sim.safe_io import InputFileError, check_output_file
    try:                                # writable before the analysis, not after it
        check_output_file(Path(args.out) / "fig06_sleeve_torque.png", "--out", create_parents=False)
    except InputFileError as err:
        raise UserError(str(err)) from None
    paths = make_figures(bags, args.out, config=args.config, allow_partial=args.allow_partial)
    for p in paths:
        print(p)
    return 0
