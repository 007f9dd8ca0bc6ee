"""The compiled physics core (dct_sim/physics/jit.py) against the pure-Python physics it replaced.

test/data/monolith_series.npz holds the monolith's series of the paper scenario written by the
pure-Python physics of 97eda8a (tools/record_series.py says how): the compiled kernels must give
the same floats, field by field, for both engines at the default settings and with every
internal step halved.
"""
from pathlib import Path

import numpy as np
import pytest

from dct_sim.config import load_config
from dct_sim.cosim import simulate
from dct_sim.physics import hydraulics, plant_core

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


def test_the_hot_loops_are_compiled():
    """After a run the kernels hold machine code (not the interpreted fallback that
    NUMBA_DISABLE_JIT=1 would give)."""
    simulate(load_config(None), "harmonic")
    for kernel in (plant_core.advance, hydraulics.force_table, hydraulics.through_switchings):
        assert kernel.signatures, f"{kernel.py_func.__name__} was not compiled"
