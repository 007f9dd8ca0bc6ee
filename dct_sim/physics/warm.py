"""Compile the physics core once, into numba's on-disk cache: ``python -m dct_sim.physics.warm``.

./setup.sh runs it, so that no node or run pays the compilation (tens of seconds on 2 cores);
with the cache current it takes about a second. It runs the monolith of the paper scenario for
both engines, which calls every kernel with the argument types the nodes use (their Python
entry points cast every argument). Prints one line: what was compiled or loaded, and the time.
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


def warm() -> list[str]:
    """Run both engines once; the names of the kernels that now hold machine code."""
    from dct_sim.config import load_config
    from dct_sim.cosim import simulate
    from dct_sim.physics import engine, hydraulics, plant_core, synchroniser, vehicle
    cfg = load_config(None)
    for model in ("mean", "harmonic"):
        simulate(cfg, model)
    kernels = []
    for module in (plant_core, hydraulics, synchroniser, vehicle, engine):
        for name, obj in vars(module).items():
            if getattr(obj, "signatures", None) and getattr(obj, "__module__", "") == module.__name__:
                kernels.append(f"{module.__name__.rsplit('.', 1)[1]}.{name}")
    return kernels


def main(argv=None) -> int:
    argparse.ArgumentParser(prog="python -m dct_sim.physics.warm",
                            description=__doc__.split("\n\n")[0]).parse_args(argv)
    t0 = time.perf_counter()
    kernels = warm()
    print(f"physics core: {len(kernels)} kernels compiled or loaded from the cache in "
          f"{time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
