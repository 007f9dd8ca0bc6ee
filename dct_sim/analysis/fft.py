"""`dct-sim fft BAG`: spectra of the sleeve relative vibration (paper Figs. 13/14) and their peaks.

For each window (``sync`` = blocking phase, ``indexing``; see :mod:`dct_sim.analysis.vibration`)
the relative vibration is detrended (polynomial, default order 3), multiplied by a Hann window
(scipy.signal.get_window), zero-padded (8x, to place peaks between bins; this does not improve
resolution) and transformed. Amplitudes are single-sided and scaled by the window's coherent
gain, so a sinusoid of amplitude A reads A. The frequency resolution reported is 1/T (T the
window length): two tones closer than that are not separated, and a tone is located within it.

Peaks (scipy.signal.find_peaks) are searched below and above 500 Hz separately (``--split``,
as the paper's Figs. 13/14: the firing orders below are far stronger than the modes above);
in each band those above ``--threshold`` x the band's largest, at least one resolution apart
and above 1.5 resolutions (below that is trend residue) are matched to the nearest candidate
source:

* eigen-modes of the open-synchroniser powertrain (15 DOF) from ``dct_sim.analysis.eigen``,
  named ``mode N`` in the paper's Table 2 numbering (ascending, rigid-body modes included);
* engine firing orders, when the recorded engine model is harmonic (EngineOutput.model):
  order n at n * w_e / 2 pi, n = multiples of (cylinders / 2), w_e the mean engine speed in
  the window, up to the split frequency (500 Hz).

The offset (peak minus candidate) is reported; a match is "within resolution" when
|offset| <= resolution.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

from dct_sim.errors import UserError

# The paper's Table 2, open synchroniser (3rd engaged, 4th freewheeling) - used only when
# dct_sim.analysis.eigen cannot be used, and then flagged as such.
PAPER_TABLE2_OPEN_HZ = [0.0, 0.0, 6, 34, 99, 229, 233, 429, 1027, 1563, 1788, 1965, 2970, 4085, 4801]


@dataclasses.dataclass
class Spectrum:
    freq_hz: Any
    amplitude: Any
    resolution_hz: float
    bin_hz: float
    sample_rate_hz: float
    samples: int


def spectrum(t_s, x, window: str = "hann", pad_factor: int = 8) -> Spectrum:
    """Single-sided amplitude spectrum of ``x`` sampled at ``t_s`` (resampled if uneven)."""
    import numpy as np
    from scipy import signal

    t_s = np.asarray(t_s, float)
    x = np.asarray(x, float)
    if t_s.size < 8:
        raise UserError(f"too few samples for a spectrum ({t_s.size})")
    dt = float(np.median(np.diff(t_s)))
    if dt <= 0:
        raise UserError("sample times are not increasing")
    if np.max(np.abs(np.diff(t_s) - dt)) > 1e-3 * dt:
        grid = t_s[0] + dt * np.arange(int(round((t_s[-1] - t_s[0]) / dt)) + 1)
        x = np.interp(grid, t_s, x)
        t_s = grid
    n = x.size
    x = signal.detrend(x, type="constant")
    w = signal.get_window(window, n, fftbins=False)
    nfft = 1 << int(math.ceil(math.log2(n * max(1, pad_factor))))
    spec = np.fft.rfft(x * w, nfft)
    amp = np.abs(spec) * 2.0 / w.sum()
    amp[0] /= 2.0
    freq = np.fft.rfftfreq(nfft, dt)
    return Spectrum(freq, amp, 1.0 / (n * dt), float(freq[1] - freq[0]), 1.0 / dt, n)


def find_peaks(spec: Spectrum, max_peaks: int = 10, threshold: float = 0.05,
               fmin_hz: float | None = None, split_hz: float | None = 500.0
               ) -> list[tuple[float, float]]:
    """[(freq_hz, amplitude)], strongest first, with parabolic interpolation between bins.

    With ``split_hz`` the spectrum is searched in two bands (below and above it, as the paper's
    Figs. 13/14), each with ``threshold`` relative to its own largest peak and up to
    ``max_peaks`` peaks: the engine orders below 500 Hz are far stronger than the modes above,
    which a single threshold would hide.
    """
    import numpy as np

    if fmin_hz is None:
        fmin_hz = 1.5 * spec.resolution_hz
    nyq = spec.sample_rate_hz / 2
    if split_hz and fmin_hz < split_hz < nyq:
        bands = [(fmin_hz, split_hz), (split_hz, nyq + spec.bin_hz)]
    else:
        bands = [(fmin_hz, nyq + spec.bin_hz)]
    out: list[tuple[float, float]] = []
    for lo_hz, hi_hz in bands:
        out += _band_peaks(spec, lo_hz, hi_hz, max_peaks, threshold)
    out.sort(key=lambda p: -p[1])
    return out[:max_peaks * len(bands)]


def _band_peaks(spec: Spectrum, lo_hz: float, hi_hz: float, max_peaks: int,
                threshold: float) -> list[tuple[float, float]]:
    import numpy as np
    from scipy import signal

    amp = spec.amplitude
    lo = int(np.searchsorted(spec.freq_hz, lo_hz))
    hi = int(np.searchsorted(spec.freq_hz, hi_hz))
    if hi - lo < 3:
        return []
    region = amp[lo:hi]
    top = float(region.max())
    if top <= 0:
        return []
    distance = max(1, int(spec.resolution_hz / spec.bin_hz))
    idx, _ = signal.find_peaks(region, height=threshold * top, distance=distance,
                               prominence=threshold * top)
    out = []
    for i in idx + lo:
        f, a = float(spec.freq_hz[i]), float(amp[i])
        if 0 < i < amp.size - 1:
            y0, y1, y2 = amp[i - 1], amp[i], amp[i + 1]
            den = y0 - 2 * y1 + y2
            if den < 0:
                d = 0.5 * (y0 - y2) / den
                f = float(spec.freq_hz[i] + d * spec.bin_hz)
                a = float(y1 - 0.25 * (y0 - y2) * d)
        out.append((f, a))
    out.sort(key=lambda p: -p[1])
    return out[:max_peaks]


# -- candidate sources --------------------------------------------------------------------------
def _freq_of(item: Any) -> float | None:
    for key in ("freq_hz", "frequency_hz", "damped_freq_hz", "damped_frequency_hz",
                "natural_freq_hz", "natural_frequency_hz", "f_hz", "hz"):
        v = item.get(key) if isinstance(item, dict) else getattr(item, key, None)
        if isinstance(v, (int, float)):
            return float(v)
    if isinstance(item, (tuple, list)) and item and isinstance(item[0], (int, float)):
        return float(item[0])
    if isinstance(item, (int, float)):
        return float(item)
    try:
        return float(item)
    except (TypeError, ValueError):
        return None


def eigen_modes(config_path: str | None = None, locked: bool = False
                ) -> tuple[list[tuple[str, float]], str]:
    """[(name, damped freq_hz)] of the powertrain, and where they came from.

    Names follow the paper's Table 2 numbering: rigid-body modes first (mode 1, 2 open).
    """
    try:
        from dct_sim.analysis import eigen  # the eigen-analysis (dct-sim eigen)
        if hasattr(eigen, "load_powertrain"):
            params, src = eigen.load_powertrain(config_path)
        else:
            from dct_sim.config import load_config
            cfg = load_config(config_path)
            params, src = cfg.powertrain, cfg.source
        res = eigen.damped_modes(eigen.build_matrices(params, locked))
        if isinstance(res, dict):
            n_rb = int(res.get("rigid_body_modes", 0))
            items = list(res.get("modes", []))
        else:
            n_rb, items = 0, list(res)
        freqs = sorted(f for f in (_freq_of(m) for m in items) if f is not None)
        out = [(f"mode {n_rb + i + 1}", f) for i, f in enumerate(freqs) if f > 0]
        if not out:
            raise RuntimeError("no oscillating modes")
        return out, (f"dct_sim.analysis.eigen, {'closed' if locked else 'open'} synchroniser "
                     f"({src})")
    except Exception as err:  # noqa: BLE001
        note = (f"eigen-modes not available from dct_sim.analysis.eigen ({type(err).__name__}: "
                f"{err}); using the paper's Table 2 (open synchroniser) instead")
        return [(f"mode {i + 1}", float(f)) for i, f in enumerate(PAPER_TABLE2_OPEN_HZ)
                if f > 0], note


def engine_cylinders(config_path: str | None = None) -> int:
    try:
        from dct_sim.config import load_config
        cfg = load_config(config_path)
        order = getattr(getattr(cfg.engine, "harmonic", None), "firing_order", None)
        if order:
            return len(order)
        n = getattr(cfg.engine, "cylinders", None)
        if isinstance(n, int) and n > 0:
            return n
    except Exception:  # noqa: BLE001
        pass
    return 4


def order_candidates(engine_speed_rad_s: float, cylinders: int, fmax_hz: float
                     ) -> list[tuple[str, float]]:
    base = cylinders / 2.0
    rev_hz = engine_speed_rad_s / (2 * math.pi)
    out = []
    k = 1
    while rev_hz > 0 and k * base * rev_hz <= fmax_hz and k < 1000:
        n = k * base
        out.append((f"order {n:g}", n * rev_hz))
        k += 1
    return out


def nearest(freq_hz: float, modes: list[tuple[str, float]], orders: list[tuple[str, float]]
            ) -> dict[str, Any] | None:
    best = None
    for kind, cands in (("mode", modes), ("order", orders)):
        for name, f in cands:
            if f <= 0:
                continue
            off = freq_hz - f
            if best is None or abs(off) < abs(best["offset_hz"]):
                best = {"kind": kind, "name": name, "freq_hz": round(f, 3),
                        "offset_hz": round(off, 3)}
    return best


# -- the analysis -------------------------------------------------------------------------------
def analyse(bag: str, windows: list[str], config: str | None = None, units: str = "um",
            min_window_s: float = 0.02, detrend_order: int = 3, max_peaks: int = 6,
            threshold: float = 0.05, split_hz: float | None = 500.0, run_id: int | None = None, with_spectra: bool = False,
            orders: str = "auto", allow_partial: bool = False) -> dict[str, Any]:
    import numpy as np

    from dct_sim.analysis import vibration as vib

    try:
        series = vib.load_plant_series(bag, run_id, allow_partial=allow_partial)
    except vib.AnalysisError as err:
        raise UserError(str(err)) from None
    try:
        radius, radius_src = vib.pitch_radius_m(config) if units == "um" else (None, "")
    except vib.AnalysisError as err:
        raise UserError(str(err)) from None
    modes, modes_src = eigen_modes(config, locked=False)
    use_orders = (orders == "on") or (orders == "auto" and series.engine_model == "harmonic")
    cyl = engine_cylinders(config)
    result: dict[str, Any] = {
        "bag": str(bag), "run_id": series.run_id, "engine_model": series.engine_model,
        "quantity": ("sleeve relative vibration R_I*(theta_gear2 - theta_sync2 - trend)"
                     if units == "um" else "theta_gear2 - theta_sync2 - trend"),
        "amplitude_unit": "um" if units == "um" else "rad",
        "pitch_radius_m": radius, "pitch_radius_source": radius_src or None,
        "modes_source": modes_src,
        "orders": ("firing orders, multiples of %g" % (cyl / 2)) if use_orders else None,
        "windows": {},
    }
    for name in windows:
        try:
            win = vib.analysis_window(series, name, min_window_s)
            t, v, _ = vib.relative_vibration(series, win, radius, detrend_order)
        except vib.AnalysisError as err:
            result["windows"][name] = {"error": str(err)}
            continue
        if units == "um":
            v = v * 1e6
        spec = spectrum(t, v)
        peaks = find_peaks(spec, max_peaks=max_peaks, threshold=threshold, split_hz=split_hz)
        mask = (series.t_s >= win.start_s) & (series.t_s < win.end_s)
        we = float(np.mean(series.engine_speed_rad_s[mask])) if mask.any() else float("nan")
        # firing orders are candidates below the split (500 Hz): the torque harmonics of the
        # engine model above that are negligible, and dense high orders would match anything
        ords = (order_candidates(we, cyl, min(split_hz or math.inf, spec.sample_rate_hz / 2))
                if use_orders else [])
        entry: dict[str, Any] = {
            "start_s": round(win.start_s, 6), "end_s": round(win.end_s, 6),
            "resolution_hz": round(spec.resolution_hz, 4),
            "bin_hz": round(spec.bin_hz, 4), "sample_rate_hz": round(spec.sample_rate_hz, 3),
            "samples": spec.samples, "extended": win.extended,
            "engine_speed_rad_s": round(we, 3),
            "rms": float(np.sqrt(np.mean(np.square(v)))),
            "peaks": [],
        }
        if win.note:
            entry["note"] = win.note
        for f, a in peaks:
            near = nearest(f, modes, ords)
            if near is not None:
                near["within_resolution"] = abs(near["offset_hz"]) <= spec.resolution_hz
            entry["peaks"].append({"freq_hz": round(f, 3), "amplitude": float(f"{a:.6g}"),
                                   "nearest": near})
        if with_spectra:
            entry["_spectrum"] = spec
            entry["_signal"] = (t, v)
        result["windows"][name] = entry
    return result


def _print_report(res: dict[str, Any], out=sys.stdout) -> None:
    unit = res["amplitude_unit"]
    print(f"bag {res['bag']}  run {res['run_id']}  engine model {res['engine_model']}", file=out)
    print(f"quantity: {res['quantity']} [{unit}]"
          + (f", R_I = {res['pitch_radius_m']} m" if res.get("pitch_radius_m") else ""), file=out)
    print(f"modes: {res['modes_source']}", file=out)
    if res.get("orders"):
        print(f"orders: {res['orders']}", file=out)
    for name, w in res["windows"].items():
        if "error" in w:
            print(f"\n[{name}] {w['error']}", file=out)
            continue
        print(f"\n[{name}] {w['start_s']:.4f}-{w['end_s']:.4f} s, {w['samples']} samples at "
              f"{w['sample_rate_hz']:.0f} Hz, resolution {w['resolution_hz']:.2f} Hz, "
              f"rms {w['rms']:.4g} {unit}, mean engine speed {w['engine_speed_rad_s']:.1f} rad/s",
              file=out)
        if w.get("note"):
            print(f"  note: {w['note']}", file=out)
        print(f"  {'freq [Hz]':>10} {'amplitude':>12}  nearest", file=out)
        for p in w["peaks"]:
            n = p["nearest"]
            near = (f"{n['name']} ({n['kind']}) at {n['freq_hz']:.1f} Hz, offset "
                    f"{n['offset_hz']:+.1f} Hz" + ("" if n["within_resolution"] else
                                                   " (beyond resolution)")) if n else "-"
            print(f"  {p['freq_hz']:>10.1f} {p['amplitude']:>12.4g}  {near}", file=out)


def _public(res: dict[str, Any]) -> dict[str, Any]:
    out = dict(res)
    out["windows"] = {k: {kk: vv for kk, vv in v.items() if not kk.startswith("_")}
                      for k, v in res["windows"].items()}
    return out


def _write_out(res: dict[str, Any], out_dir: Path) -> None:
    import numpy as np
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "fft.json").write_text(json.dumps(_public(res), indent=2) + "\n")
    for name, w in res["windows"].items():
        spec = w.get("_spectrum")
        if spec is None:
            continue
        np.savetxt(out_dir / f"spectrum_{name}.csv",
                   np.column_stack([spec.freq_hz, spec.amplitude]), delimiter=",",
                   header=f"freq_hz,amplitude_{res['amplitude_unit']}", comments="")
        t, v = w["_signal"]
        np.savetxt(out_dir / f"vibration_{name}.csv", np.column_stack([t, v]), delimiter=",",
                   header=f"t_s,vibration_{res['amplitude_unit']}", comments="")


def add_arguments(parser) -> None:
    parser.add_argument("bag", help="bag directory (or .mcap file)")
    parser.add_argument("--window", choices=("sync", "indexing", "both"), default="both",
                        help="analysis window: blocking (sync), indexing, or both (default)")
    parser.add_argument("--out", metavar="DIR", help="write fft.json and spectrum/vibration CSVs")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--config", help="scenario file for R_I, eigen-modes and cylinders "
                                         "(default: the paper's scenario)")
    parser.add_argument("--units", choices=("um", "rad"), default="um",
                        help="vibration as arc length at R_I in micrometres (default) or rad")
    parser.add_argument("--min-window", type=float, default=0.02, metavar="S",
                        help="extend windows shorter than this (s, default 0.02)")
    parser.add_argument("--detrend-order", type=int, default=3, metavar="N",
                        help="polynomial trend removed from the relative angle (default 3)")
    parser.add_argument("--peaks", type=int, default=6,
                        help="peaks reported per band and window (default 6)")
    parser.add_argument("--threshold", type=float, default=0.05,
                        help="peaks below this fraction of the band's largest are ignored")
    parser.add_argument("--split", type=float, default=500.0, metavar="HZ",
                        help="search peaks below and above HZ separately (default 500, as the "
                             "paper's Figs. 13/14; 0 = one band)")
    parser.add_argument("--orders", choices=("auto", "on", "off"), default="auto",
                        help="match firing orders: auto = when the engine model is harmonic")
    parser.add_argument("--run-id", type=int, help="run to analyse (default: the longest)")
    from dct_sim.bags.verify import add_allow_partial_argument
    add_allow_partial_argument(parser)


def run(args) -> int:
    windows = ["sync", "indexing"] if args.window == "both" else [args.window]
    if not 0 < args.threshold < 1:
        raise UserError("--threshold must be between 0 and 1")
    if args.out:                        # writable before the analysis, not after it
        from dct_sim.safe_io import InputFileError, check_output_file
        try:
            check_output_file(Path(args.out) / "fft.json", "--out", create_parents=False)
        except InputFileError as err:
            raise UserError(str(err)) from None
    res = analyse(args.bag, windows, config=args.config, units=args.units,
                  min_window_s=args.min_window, detrend_order=args.detrend_order,
                  max_peaks=args.peaks, threshold=args.threshold, run_id=args.run_id,
                  split_hz=args.split or None,
                  with_spectra=bool(args.out), orders=args.orders,
                  allow_partial=args.allow_partial)
    if args.out:
        _write_out(res, Path(args.out))
    if args.json:
        print(json.dumps(_public(res), indent=2))
    else:
        _print_report(res)
        if args.out:
            print(f"\nwrote {os.path.join(args.out, 'fft.json')} and CSVs")
    ok = [w for w in res["windows"].values() if "error" not in w]
    if not ok:
        errors = "; ".join(w["error"] for w in res["windows"].values())
        raise UserError(errors)
    return 0
