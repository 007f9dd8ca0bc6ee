"""`dct-sim plot`: the paper's figure set is produced, for one run and for mean vs harmonic."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from dct_sim.analysis.plots import make_figures
from dct_sim.bags.synthetic import SyntheticSpec, write_synthetic_bag

DCT_SIM = str(Path(sys.executable).parent / "dct-sim")
FIGURES = ["fig06_sleeve_torque.png", "fig07_speeds_slip.png", "fig08_stick_slip.png",
           "fig12_relative_vibration.png", "fig13_spectra.png", "fig14_spectra_below_500hz.png"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("plotbags")
    write_synthetic_bag(root / "mean", SyntheticSpec(duration_s=0.19))
    write_synthetic_bag(root / "harmonic", SyntheticSpec(
        duration_s=0.19, engine_model="harmonic",
        sync_tones=[(429.0, 4e-4), (2 * 182.0 / (2 * math.pi), 3e-4)]))
    return root / "mean", root / "harmonic"


def _is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_single_run_figures(runs, tmp_path):
    paths = make_figures([str(runs[0])], tmp_path / "one")
    assert [p.name for p in paths] == FIGURES
    assert all(_is_png(p) for p in paths)


def test_compare_cli_writes_every_figure(runs, tmp_path):
    out = tmp_path / "both"
    r = subprocess.run([DCT_SIM, "plot", str(runs[0]), "--compare", str(runs[1]),
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    for name in FIGURES:
        assert _is_png(out / name), name
    r = subprocess.run([DCT_SIM, "plot", str(tmp_path / "missing"), "--out", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
