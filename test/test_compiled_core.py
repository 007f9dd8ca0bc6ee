"""The compiled physics core (dct_sim/physics/jit.py) against the pure-Python physics it replaced.

test/data/monolith_series.npz holds the monolith's series of the paper scenario written by the
pure-Python physics of 97eda8a (tools/record_series.py says how): the compiled kernels must give
the same floats, field by field, for both engines at the default settings and with every
internal step halved.
"""
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from dct_sim.config import load_config
from dct_sim.cosim import simulate
from dct_sim.physics import jit

RECORDED = Path(__file__).parent / "data" / "monolith_series.npz"


@pytest.fixture(scope="module")
def recorded():
    with np.load(RECORDED) as data:
        return {k: data[k] for k in data.files}


def _differences(got: np.ndarray, want: np.ndarray) -> list[str]:
    bad = []
    for name in want.dtype.names:
        a, b = got[name], want[name]
        if a.dtype.kind == "f":
            same = np.array_equal(a, b, equal_nan=True) and \
                np.array_equal(np.signbit(a), np.signbit(b))
        else:
            same = np.array_equal(a, b)
        if not same:
            bad.append(name)
    return bad


@pytest.mark.parametrize("engine", ["mean", "harmonic"])
@pytest.mark.parametrize("case", ["default", "halved"])
def test_series_equal_the_pure_python_physics_bit_for_bit(recorded, case, engine):
    cfg = load_config(None)
    cfg = cfg if case == "default" else cfg.with_internal_steps_scaled(0.5)
    want = recorded[f"{case}_{engine}"]
    got = simulate(cfg, engine).series
    assert got.dtype == want.dtype and len(got) == len(want)
    assert _differences(got, want) == [], \
        f"fields differ from the pure-Python physics ({recorded['commit']})"


def test_the_hot_loops_run_ahead_of_time_compiled_code_without_numba():
    """./setup.sh built the ahead-of-time module from the current sources: a run uses it for
    every kernel Python calls, and never imports numba (or LLVM)."""
    code = ("import sys; from dct_sim.config import load_config; from dct_sim.cosim import "
            "simulate; from dct_sim.physics import jit; simulate(load_config(None), 'harmonic'); "
            "print(sorted({k.compiled_by for k in jit.KERNELS if k.compiled_by}), "
            "'numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={k: v for k, v in os.environ.items() if k != "DCT_SIM_KERNELS"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["['aot']", "False"], out.stdout


def test_the_just_in_time_path_gives_the_same_floats(recorded):
    """The same source compiled by numba at run time (the path taken when the ahead-of-time
    module is missing or older than the sources) gives the recorded series too."""
    code = ("import sys, numpy as np; from dct_sim.config import load_config; from dct_sim.cosim "
            "import simulate; from dct_sim.physics import jit; np.save(sys.argv[1], "
            "simulate(load_config(None), 'harmonic').series); "
            "print(sorted({k.compiled_by for k in jit.KERNELS if k.compiled_by}))")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "series.npy"
        out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                             text=True, env={**os.environ, "DCT_SIM_KERNELS": "jit"}, timeout=600)
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == "['jit']"
        assert _differences(np.load(path), recorded["default_harmonic"]) == []


def test_a_stale_ahead_of_time_module_is_not_used(monkeypatch):
    """A kernel source edited after ./setup.sh: the digest differs and the module is ignored
    (just-in-time compilation instead), so stale machine code never runs."""
    monkeypatch.setattr(jit, "_aot", {})
    monkeypatch.setattr(jit, "sources_digest", lambda: "0" * 64)
    assert jit.aot_module() is None
