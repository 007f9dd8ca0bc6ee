"""One study point -> one row: its parameters, the engagement summary figures, the error.

:func:`run_point` never raises for a bad point: a value the schema refuses, a numerical
failure or any other exception of the simulation becomes the row's ``error`` text, with the
figures left empty. The summary is ``dct_sim.cosim.summarise``'s, whatever keys it has, nested
dicts flattened with dots (``events.lockup_s``). Runs in a worker process (local pool or Dask
worker): the base configuration is loaded once per process. ROS-free.
"""
from __future__ import annotations

import functools
import time
from typing import Any

ERROR = "error"
POINT_ID = "point_id"
RUN_WALL = "point_wall_time_s"      # the whole point: configuration, simulation, summary


@functools.lru_cache(maxsize=8)
def base_config(config_path: str):
    from dct_sim.config import load_config
    return load_config(config_path)


def configure(config, params: dict[str, Any]):
    """``config`` with ``params`` (configuration key -> value) applied and validated as a
    scenario file would be (``ConfigError`` naming the key and the value)."""
    from dct_sim.ros_params import rebuild
    sections = tuple(dict.fromkeys(k.split(".", 1)[0] for k in params))
    changed = rebuild(config, sections, params, f"{config.source} (study point)")
    from dct_sim import config as config_module
    check = getattr(config_module, "_check_consistency", None)   # the checks across sections
    if check is not None:
        check(changed.scenario, {s: getattr(changed, s) for s in config_module.SECTIONS},
              changed.source)
    return changed


def flatten(mapping: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        elif isinstance(value, (list, tuple)):
            out[name] = repr(list(value))      # a list figure: one text cell
        else:
            out[name] = value
    return out


def run_point(point: dict, config_path: str, engine: str | None = None,
              exchange_step_s: float | None = None) -> dict:
    """The row of ``point`` (``{"point_id", "params"}``, see ``definition.points``)."""
    import numpy as np
    from dct_sim.cosim import simulate
    from dct_sim.schema import ConfigError
    t0 = time.perf_counter()
    row: dict[str, Any] = {POINT_ID: point["point_id"], **point["params"]}
    try:
        config = configure(base_config(config_path), point["params"])
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            result = simulate(config, engine, exchange_step_s)
        row.update(flatten(result.summary()))
        row[ERROR] = None
    except ConfigError as err:
        row[ERROR] = f"bad value: {err}"
    except FloatingPointError as err:
        row[ERROR] = f"numerical failure: {err}"
    except Exception as err:   # noqa: BLE001  (a failing point is a row, not the study's end)
        row[ERROR] = f"{type(err).__name__}: {err}"
    row[RUN_WALL] = time.perf_counter() - t0
    return row
