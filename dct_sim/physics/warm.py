"""Check the physics core and load it: ``python -m dct_sim.physics.warm``; and the loaders
the nodes call while they are built.

./setup.sh runs it after ``python -m dct_sim.physics.aot``: it runs the monolith of the paper
scenario for both engines, which calls every kernel the way the nodes do, and says how each was
compiled (ahead of time; or, where that module is missing or stale, just in time into numba's
on-disk cache, so that no node pays a compilation). Prints one line.
"""
from __future__ import annotations

import argparse
import sys
import time


def load_engine(engine, speed_rad_s: float, throttle: float, dt: float) -> None:
    """Load an engine model's kernels now (one step from its initial state, result dropped), so
    that a node's first step of a run does not pay it."""
    from dct_sim.physics.engine import EngineInputs
    engine.step(engine.initial(), EngineInputs(speed_rad_s, 0.0, throttle), dt)


def load_actuator(actuator, dt: float) -> None:
    """The same for the actuator: two steps, the second with the sleeve moving (force table)."""
    from dct_sim.physics.hydraulics import ActuatorInputs
    state, _ = actuator.step(actuator.initial(), ActuatorInputs(0.0, 0.0, True, False), dt)
    actuator.step(state, ActuatorInputs(dt, 1e-6, True, False), dt)


def load_plant(plant, dt: float) -> None:
    """The same for the plant: one step from its initial state with a force table."""
    from dct_sim.physics.plant import PlantInputs
    state, out = plant.initial()
    plant.step(state, PlantInputs(0.0, 0.0, force_table_step_s=dt, force_table_n=(0.0, 0.0)), dt)


def warm() -> dict[str, str]:
    """Run both engines once; {kernel: "aot" | "jit"} of the kernels Python called."""
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate
    from dct_sim.physics import jit
    cfg = load_config(None)
    for model in ("mean", "harmonic"):
        simulate(cfg, model)
    return {k.export_name: k.compiled_by for k in jit.KERNELS if k.compiled_by}


def main(argv=None) -> int:
    argparse.ArgumentParser(prog="python -m dct_sim.physics.warm",
                            description=__doc__.split("\n\n")[0]).parse_args(argv)
    t0 = time.perf_counter()
    how = warm()
    jit = sorted(k for k, v in how.items() if v == "jit")
    print(f"physics core: {len(how)} kernels called, {len(how) - len(jit)} ahead of time"
          + (f", {len(jit)} just in time ({', '.join(jit)})" if jit else "")
          + f", in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
