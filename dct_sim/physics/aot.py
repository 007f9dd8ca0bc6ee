"""Compile the physics core ahead of time: ``python -m dct_sim.physics.aot [--force]``.

Every kernel with a declared signature (dct_sim.physics.jit) becomes a function of one
extension module, ``dct_sim/physics/_compiled``, built with numba's ahead-of-time compiler from
the same source the just-in-time path compiles; ``_compiled.digest`` records the digest of the
sources it was built from. ./setup.sh runs this; with the module current it does nothing. One
line on stdout: what was built (or why nothing was), and the time.
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings


def kernels() -> list:
    """Every kernel of the physics modules (importing them defines them)."""
    from dct_sim.physics import engine, hydraulics, jit, plant_core, synchroniser, vehicle  # noqa: F401
    return list(jit.KERNELS)


def build(force: bool = False) -> str:
    from dct_sim.physics import jit
    exported = [k for k in kernels() if k.signature]
    digest = jit.sources_digest()
    so = list(jit.HERE.glob(f"{jit.AOT_MODULE}.*.so"))
    if not force and so and jit.digest_path().is_file() and \
            jit.digest_path().read_text().strip() == digest:
        return f"physics core: {len(exported)} kernels compiled ahead of time, up to date"
    t0 = time.perf_counter()
    jit._load_numba()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")           # pycc's deprecation notice
        from numba.pycc import CC
        cc = CC(jit.AOT_MODULE)
        cc.output_dir = str(jit.HERE)
        cc.verbose = False
        for k in exported:
            cc.export(k.export_name, k.signature)(k.py_func)
        jit.digest_path().unlink(missing_ok=True)   # never a digest beside a half-built module
        cc.compile()
    jit.digest_path().write_text(digest + "\n")
    return (f"physics core: {len(exported)} kernels compiled ahead of time into "
            f"dct_sim/physics/{jit.AOT_MODULE} in {time.perf_counter() - t0:.1f} s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dct_sim.physics.aot",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--force", action="store_true", help="rebuild even if up to date")
    args = ap.parse_args(argv)
    print(build(args.force))
    return 0


if __name__ == "__main__":
    sys.exit(main())
