"""Record the monolith's series of the paper scenario (both engines; default settings and every
internal step halved) into one compressed .npz, the recorded results that
test/test_compiled_core.py holds the compiled physics core to, field by field, bit for bit.

    .venv/bin/python tools/record_series.py --out test/data/monolith_series.npz

test/data/monolith_series.npz was written by the pure-Python physics of 97eda8a (the release
before the compiled core): ``PYTHONPATH=<checkout of 97eda8a> .venv/bin/python
tools/record_series.py --out test/data/monolith_series.npz``.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np


def cases(cfg):
    """(name, config) of the recorded cases: the default settings and every step halved."""
    return (("default", cfg), ("halved", cfg.with_internal_steps_scaled(0.5)))


def record(engines=("mean", "harmonic")) -> dict:
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate
    out = {}
    for name, cfg in cases(load_config(None)):
        for engine in engines:
            out[f"{name}_{engine}"] = simulate(cfg, engine).series
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="the .npz to write")
    args = ap.parse_args(argv)
    import dct_sim
    try:
        commit = subprocess.run(["git", "-C", str(Path(dct_sim.__file__).parent), "rev-parse",
                                 "--short", "HEAD"], capture_output=True, text=True,
                                check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    series = record()
    np.savez_compressed(args.out, commit=np.array(commit), **series)
    print(f"{args.out}: {', '.join(f'{k} ({len(v)} rows)' for k, v in series.items())}, "
          f"physics of {commit} ({Path(dct_sim.__file__).parent})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
