"""Damped free vibration of the powertrain (Section 4, Table 2), and `dct-sim eigen`.

The first-order form of J q'' + C q' + K q = 0,

    [ I  0 ] d [q ]   [  0   I ] [q ]
    [ 0  J ] --[q'] = [ -K  -C ] [q'],
             dt

is solved with ``scipy.linalg.eig``. The number of rigid-body modes is the dimension of K's
null space (2 open, 1 closed); their 2 n_rb eigenvalues are the smallest in magnitude (zeros,
plus one real eigenvalue for the wet-clutch drag between the freewheeling pair and the rest
when C_WC is in C). Every other conjugate pair lambda = -zeta w_n +/- i w_d is a mode: damped
natural frequency w_d / 2 pi (Hz) and damping ratio zeta = -Re(lambda) / |lambda|.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import scipy.linalg

from dct_sim.physics.powertrain import Matrices, PowertrainParams, build_matrices  # noqa: F401

# Table 2 of the paper: (damped natural frequency in Hz, damping ratio in %) of modes 3..15.
PAPER_TABLE2 = {
    "open": ((6, 0.26), (34, 1.26), (99, 0.07), (229, 0.19), (233, 0.48), (429, 0.06),
             (1027, 0.01), (1563, 0.99), (1788, 0.02), (1965, 0.01), (2970, 1.78),
             (4085, 2.21), (4801, 2.37)),
    "closed": ((6, 0.2), (34, 1.26), (98, 0.06), (225, 0.44), (231, 0.15), (325, 0.16),
               (737, 0.01), (1274, 0.02), (1569, 0.99), (1926, 0.01), (2970, 1.78),
               (4085, 2.21), (4801, 2.37)),
}
PAPER_RIGID_BODY_MODES = {"open": 2, "closed": 1}
TARGET_TOLERANCE = 0.10     # a mode "matches" within 10 % of Table 2
TARGET_WITHIN = 11          # ... at least 11 of the 13 in each state
TARGET_MEDIAN = 0.03        # ... and the median relative error at most 3 %
TARGET_DAMPING_WITHIN = 9   # damping ratio within 30 % or Table 2's rounding for >= 9 of 13 (reported)
STATES = (("open", False), ("closed", True))


def rigid_body_count(m: Matrices, rtol: float = 1e-10) -> int:
    """Dimension of K's null space (generalised eigenvalues of (K, J) that are ~0)."""
    w2 = scipy.linalg.eigh(m.K, m.J, eigvals_only=True)
    return int(np.sum(np.abs(w2) <= rtol * np.max(np.abs(w2))))


def damped_modes(m: Matrices) -> dict:
    """{"rigid_body_modes": n, "modes": [{"freq_hz", "damping_ratio", "natural_freq_hz"}, ...],
    "rigid_body_eigenvalues": [...]} with the modes in ascending damped frequency."""
    m = m if isinstance(m, Matrices) else build_matrices(m)
    n = m.J.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-m.K, -m.C]])
    B = np.block([[np.eye(n), np.zeros((n, n))], [np.zeros((n, n)), m.J]])
    lam = scipy.linalg.eig(A, B, right=False)
    lam = lam[np.argsort(np.abs(lam))]
    n_rb = rigid_body_count(m)
    rigid, rest = lam[:2 * n_rb], lam[2 * n_rb:]
    modes = []
    scale = np.max(np.abs(rest)) if rest.size else 1.0
    osc = rest[rest.imag > 1e-9 * scale]
    for z in osc:
        wn = abs(z)
        modes.append({"freq_hz": float(z.imag / (2 * math.pi)),
                      "damping_ratio": float(-z.real / wn),
                      "natural_freq_hz": float(wn / (2 * math.pi))})
    real = np.sort(rest[np.abs(rest.imag) <= 1e-9 * scale].real)[::-1]
    for a, b in zip(real[0::2], real[1::2]):          # overdamped pairs, if any
        wn = math.sqrt(a * b)
        modes.append({"freq_hz": 0.0, "damping_ratio": float(-(a + b) / (2 * wn)),
                      "natural_freq_hz": float(wn / (2 * math.pi))})
    modes.sort(key=lambda d: (d["freq_hz"], d["natural_freq_hz"]))
    return {"rigid_body_modes": n_rb, "modes": modes,
            "rigid_body_eigenvalues": [complex(z) for z in rigid]}


def compare(result: dict, state: str) -> dict:
    """Relative errors against Table 2 (index-wise, both ascending) and the target verdict."""
    paper = PAPER_TABLE2[state]
    ours = [d["freq_hz"] for d in result["modes"]]
    errors = [(f - fp) / fp for f, (fp, _z) in zip(ours, paper)]
    a = np.abs(errors)
    within = int(np.sum(a <= TARGET_TOLERANCE))
    median = float(np.median(a)) if a.size else float("inf")
    ok = (len(ours) == len(paper) and within >= TARGET_WITHIN and median <= TARGET_MEDIAN
          and result["rigid_body_modes"] == PAPER_RIGID_BODY_MODES[state])
    from dct_sim.analysis.checks import damping_matches
    zs = [d["damping_ratio"] for d in result["modes"]]
    damping_errors = [(z * 100 - zp) / zp for z, (_fp, zp) in zip(zs, paper)]
    damping_ok = [damping_matches(z, zp) for z, (_fp, zp) in zip(zs, paper)]
    return {"errors": errors, "within": within, "median": median, "passed": bool(ok),
            "damping_errors": damping_errors, "damping_ok": damping_ok}


def analyse(params: PowertrainParams) -> dict:
    """Both states: {"open": damped_modes(...), "closed": ...}."""
    return {state: damped_modes(build_matrices(params, locked)) for state, locked in STATES}


def to_json(results: dict) -> dict:
    return {state: {"rigid_body_modes": int(r["rigid_body_modes"]),
                    "modes": [{"freq_hz": d["freq_hz"], "damping_ratio": d["damping_ratio"]}
                              for d in r["modes"]]}
            for state, r in results.items()}


# ---- configuration -----------------------------------------------------------------------------
def _config_dir() -> Path:
    try:
        from dct_sim.config import config_dir
        return Path(config_dir())
    except Exception:  # noqa: BLE001 - other sections may not import; use the source tree
        return Path(__file__).resolve().parent.parent.parent / "config"


def _read_yaml(path: Path):
    """The configuration loader's bounded, checked read (dct_sim.config: regular files, size,
    UTF-8, nesting, duplicate keys, ...)."""
    from dct_sim.config import _read_yaml as read_config_yaml
    return read_config_yaml(path, str(path))


def load_powertrain(path: str | Path | None = None) -> tuple[PowertrainParams, str]:
    """PowertrainParams from a scenario file (its ``include.powertrain``) or a powertrain file.

    Only the powertrain section is read and validated, so the eigen-analysis works whatever
    state the other sections are in. Default: the paper's scenario, else config/powertrain.yaml.
    """
    from dct_sim.schema import ConfigError, build
    if path is None:
        scen = _config_dir() / "scenario_paper.yaml"
        path = scen if scen.is_file() else _config_dir() / "powertrain.yaml"
    path = Path(path)
    data = _read_yaml(path)
    if isinstance(data, dict) and "include" in data:
        inc = data["include"]
        name = inc.get("powertrain") if isinstance(inc, dict) else None
        if not isinstance(name, str):
            raise ConfigError(str(path), "include.powertrain",
                              name if name is not None else "<missing>", "a YAML file name")
        from dct_sim.config import _include_path
        path = _include_path(path.parent, name, str(path), "include.powertrain")
        data = _read_yaml(path)
    return build(PowertrainParams, data, str(path)), str(path)


# ---- command line ------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE",
                        help="scenario file (its powertrain include is used) or a powertrain "
                             "file; default: the paper's scenario")
    parser.add_argument("--json", action="store_true",
                        help='print {"open": {"rigid_body_modes": n, "modes": [{"freq_hz", '
                             '"damping_ratio"}, ...]}, "closed": {...}}')
    parser.add_argument("--check", action="store_true",
                        help="exit with status 1 if either state misses the Table 2 target")


def format_report(results: dict, source: str = "") -> str:
    lines = []
    if source:
        try:
            source = str(Path(source).resolve().relative_to(Path.cwd()))
        except ValueError:
            pass
        lines.append(f"powertrain: {source}")
    all_ok = True
    for state, locked in STATES:
        r = results[state]
        cmp = compare(r, state)
        all_ok &= cmp["passed"]
        title = "4th gear synchronised (14 DOF)" if locked else "4th gear freewheeling (15 DOF)"
        lines.append("")
        lines.append(f"{state}: 3rd gear engaged, {title}")
        rb = ", ".join(f"{z.real:.3g}" if abs(z.imag) < 1e-12 else f"{z:.3g}"
                       for z in r["rigid_body_eigenvalues"])
        lines.append(f"  rigid-body modes: {r['rigid_body_modes']} "
                     f"(paper {PAPER_RIGID_BODY_MODES[state]}); their eigenvalues [1/s]: {rb}")
        lines.append(f"  {'mode':>4}  {'ours f (Hz)':>11}  {'paper f':>7}  {'error %':>8}  "
                     f"{'ours zeta %':>11}  {'paper zeta %':>12}  {'zeta error %':>12}")
        for k, (d, (fp, zp), e, ez, zok) in enumerate(zip(r["modes"], PAPER_TABLE2[state], cmp["errors"],
                                                          cmp["damping_errors"], cmp["damping_ok"])):
            flag = ("" if abs(e) <= TARGET_TOLERANCE else "  *") + ("" if zok else "  z")
            lines.append(f"  {k + 3:>4}  {d['freq_hz']:11.1f}  {fp:7g}  {e * 100:+8.1f}  "
                         f"{d['damping_ratio'] * 100:11.3f}  {zp:12g}  {ez * 100:+12.0f}{flag}")
        lines.append(f"  {cmp['within']} of {len(cmp['errors'])} within "
                     f"{TARGET_TOLERANCE * 100:.0f} % (target >= {TARGET_WITHIN}), median error "
                     f"{cmp['median'] * 100:.2f} % (target <= {TARGET_MEDIAN * 100:.0f} %): "
                     f"{'PASS' if cmp['passed'] else 'FAIL'}")
        lines.append(f"  damping: {sum(cmp['damping_ok'])} of {len(cmp['damping_ok'])} within 30 % or "
                     f"Table 2's rounding (target >= {TARGET_DAMPING_WITHIN}; z = no)")
    lines.append("")
    lines.append(f"Table 2 target: {'PASS' if all_ok else 'FAIL'} (* = outside "
                 f"{TARGET_TOLERANCE * 100:.0f} %)")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    params, source = load_powertrain(getattr(args, "config", None))
    results = analyse(params)
    if getattr(args, "json", False):
        print(json.dumps(to_json(results), indent=2))
    else:
        print(format_report(results, source))
    if getattr(args, "check", False):
        return 0 if all(compare(results[s], s)["passed"] for s, _ in STATES) else 1
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dct_sim.analysis.eigen",
                                     description="damped natural frequencies and damping "
                                                 "ratios vs the paper's Table 2")
    add_arguments(parser)
    args = parser.parse_args(argv)
    from dct_sim.schema import ConfigError
    try:
        return run(args)
    except ConfigError as err:
        import sys
        print(f"eigen: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
