"""FFT of the sleeve relative vibration: known tones are found within the stated resolution."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dct_sim.analysis import fft
from dct_sim.analysis import vibration as vib
from dct_sim.bags.synthetic import SyntheticSpec, write_synthetic_bag
from dct_sim.bags.writer import BagWriter
from dct_sim import topics as T

DCT_SIM = str(Path(sys.executable).parent / "dct-sim")
ORDER2_HZ = 2 * 182.0 / (2 * math.pi)          # firing order 2 of an I4 at 182 rad/s


def test_spectrum_finds_known_tones_within_resolution():
    fs, dur = 10_000.0, 0.085
    t = np.arange(int(fs * dur)) / fs
    tones = [(429.0, 1.0), (1027.0, 0.5), (1788.0, 0.3), (57.9, 0.8)]
    x = 3.0 + 40 * t - 200 * t**2 + sum(a * np.sin(2 * np.pi * f * t + 0.3) for f, a in tones)
    # the trend is removed as the analysis does (quadratic), then the spectrum
    x = x - np.polyval(np.polyfit(t, x, 2), t)
    spec = fft.spectrum(t, x)
    assert spec.resolution_hz == pytest.approx(1 / dur, rel=0.01)
    peaks = fft.find_peaks(spec, max_peaks=10)
    for f, a in tones:
        near = min(peaks, key=lambda p: abs(p[0] - f))
        assert abs(near[0] - f) <= spec.resolution_hz, (f, near)
        assert near[1] == pytest.approx(a, rel=0.1), (f, near)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("fftbags")
    mean = root / "mean"
    harm = root / "harmonic"
    write_synthetic_bag(mean, SyntheticSpec(duration_s=0.2))
    write_synthetic_bag(harm, SyntheticSpec(
        duration_s=0.2, engine_model="harmonic",
        sync_tones=[(429.0, 4e-4), (1027.0, 2e-4), (ORDER2_HZ, 3e-4)]))
    return mean, harm


def test_bag_analysis_windows_and_peaks(bags):
    mean, harm = bags
    res = fft.analyse(str(mean), ["sync", "indexing"])
    sync, idx = res["windows"]["sync"], res["windows"]["indexing"]
    assert (sync["start_s"], sync["end_s"]) == pytest.approx((0.055, 0.140), abs=1e-9)
    assert (idx["start_s"], idx["end_s"]) == pytest.approx((0.147, 0.170), abs=1e-9)
    assert res["engine_model"] == "mean" and res["orders"] is None
    for w, tones in ((sync, [(429.0, 4e-4), (1027.0, 2e-4)]), (idx, [(1788.0, 3e-4)])):
        assert w["resolution_hz"] == pytest.approx(1 / (w["end_s"] - w["start_s"]), rel=0.01)
        for f, a in tones:
            p = min(w["peaks"], key=lambda p: abs(p["freq_hz"] - f))
            assert abs(p["freq_hz"] - f) <= w["resolution_hz"]
            # amplitude in micrometres at R_I
            assert p["amplitude"] == pytest.approx(a * res["pitch_radius_m"] * 1e6, rel=0.1)
            assert p["nearest"]["kind"] == "mode"       # mean engine: no firing orders
    hres = fft.analyse(str(harm), ["sync"])
    assert hres["engine_model"] == "harmonic" and hres["orders"]
    low = [p for p in hres["windows"]["sync"]["peaks"] if p["freq_hz"] < 500]
    p = min(low, key=lambda p: abs(p["freq_hz"] - ORDER2_HZ))
    assert abs(p["freq_hz"] - ORDER2_HZ) <= hres["windows"]["sync"]["resolution_hz"]
    assert p["nearest"]["kind"] == "order" and p["nearest"]["name"] == "order 2"
    assert abs(p["nearest"]["offset_hz"]) <= hres["windows"]["sync"]["resolution_hz"]


def test_short_window_is_extended_but_never_past_lockup(tmp_path):
    bag = tmp_path / "short"
    sched = ((0.0, 0), (0.050, 1), (0.052, 2), (0.055, 3), (0.140, 4), (0.143, 5),
             (0.147, 6), (0.150, 7))
    write_synthetic_bag(bag, SyntheticSpec(duration_s=0.17, schedule=sched))
    series = vib.load_plant_series(bag)
    w = vib.analysis_window(series, "indexing", min_duration_s=0.02)
    assert w.extended and w.note
    assert w.end_s <= 0.150 + 1e-9                           # not past lockup
    assert w.duration_s == pytest.approx(0.02, abs=2e-4)
    assert (w.phase_start_s, w.phase_end_s) == pytest.approx((0.147, 0.150), abs=1e-9)


def test_cli_json_shape_and_user_errors(bags, tmp_path):
    mean, _ = bags
    out = subprocess.run([DCT_SIM, "fft", str(mean), "--json", "--out", str(tmp_path / "o")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    for name in ("sync", "indexing"):
        w = data["windows"][name]
        assert {"start_s", "end_s", "resolution_hz", "peaks"} <= set(w)
        for p in w["peaks"]:
            assert {"freq_hz", "amplitude", "nearest"} <= set(p)
            assert {"kind", "name", "freq_hz"} <= set(p["nearest"])
            assert p["nearest"]["kind"] in ("mode", "order")
    assert (tmp_path / "o" / "fft.json").is_file()
    assert (tmp_path / "o" / "spectrum_sync.csv").is_file()
    # a bag without plant states, and no bag at all: one line, no traceback
    empty = tmp_path / "empty"
    w = BagWriter(empty)
    w.add_topic(T.CLOCK, T.TOPIC_TYPES[T.CLOCK])
    w.close()
    for bag in (empty, tmp_path / "nothing"):
        r = subprocess.run([DCT_SIM, "fft", str(bag)], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 2
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("dct-sim fft: error:"), r.stderr
