"""Finiteness checks of physics records and the numerical-failure diagnostic.

One text for the monolithic master (``dct_sim.cosim``) and the nodes: what went non-finite,
the simulated time, the phase and the inputs of the step.
"""
from __future__ import annotations

import math

from dct_sim.physics.phases import PHASE_NAMES

_isfinite = math.isfinite
_ndarray = __import__("numpy").ndarray

_FIELDS: dict[type, tuple[str, ...]] = {}


def _field_names(record) -> tuple[str, ...]:
    cls = type(record)
    names = _FIELDS.get(cls)
    if names is None:
        if hasattr(record, "_fields"):                       # NamedTuple
            names = tuple(record._fields)
        else:                                                # dataclass
            import dataclasses
            names = tuple(f.name for f in dataclasses.fields(record))
        names = _FIELDS[cls] = names
    return names


def nonfinite_fields(record) -> list[str]:
    """Names of the non-finite float fields (or float array fields) of a physics outputs
    record (a NamedTuple or dataclass) -- what a node checks before it publishes."""
    if isinstance(record, tuple):     # NamedTuple fast path: all floats finite, arrays finite
        total = 0.0
        for v in record:
            if isinstance(v, float):                         # float and numpy float64
                total += v
            elif type(v) is _ndarray:
                if v.dtype.kind == "f":
                    total += float(v.sum())
            elif hasattr(v, "dtype") and v.dtype.kind == "f":
                total += float(v.sum())
        if _isfinite(total):
            return []
    bad = []
    for name in _field_names(record):
        v = getattr(record, name)
        if isinstance(v, float):
            if not _isfinite(v):
                bad.append(name)
        elif hasattr(v, "dtype"):                            # numpy array
            if v.dtype.kind == "f" and not _np_all_finite(v):
                bad.append(name)
    return bad


def _np_all_finite(v) -> bool:
    # sum() is inf/nan if any entry is (or if finite entries overflow: then look closer)
    total = float(v.sum())
    if _isfinite(total):
        return True
    import numpy as np
    return bool(np.isfinite(v).all())


PHASES = PHASE_NAMES


def describe_record(record) -> str:
    """``name=value, ...`` of a physics inputs record (NamedTuple) or a message's float fields."""
    if hasattr(record, "_fields") or hasattr(record, "__dataclass_fields__"):
        items = [(n, getattr(record, n)) for n in _field_names(record)]
    else:
        items = list(record)
    out = []
    for name, v in items:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            out.append(f"{name}={v}")
        else:
            out.append(f"{name}={v:.6g}")
    return ", ".join(out)


def numerical_failure_text(what: str, bad: list[str], t_s: float, phase: int, inputs) -> str:
    """The diagnostic of a numerical failure, the same in ``dct_sim.cosim`` and the nodes:
    what went non-finite, the simulated time, the phase and the inputs of the step."""
    name = PHASES[phase] if 0 <= phase < len(PHASES) else str(phase)
    return (f"non-finite {what} ({', '.join(bad)}) at t = {t_s:.6g} s in phase {name}; "
            f"inputs: {describe_record(inputs)}")


