"""Typed parameter records and their validation.

Every parameter record is a frozen dataclass whose fields are declared with :func:`spec`.
:func:`build` turns a plain mapping (parsed YAML) into such a record and refuses, with one
:class:`ConfigError` line naming the file, the key, the value and what was expected:
missing keys, unknown keys, wrong types, non-finite numbers and out-of-range values.
Nested records and lists of floats are supported. ROS-free.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, Mapping


class ConfigError(ValueError):
    """A bad parameter. ``str(err)`` is one line: ``file: key = value: expected ...``."""

    def __init__(self, source: str, key: str, value: Any, expected: str):
        self.source, self.key, self.value, self.expected = source, key, value, expected
        super().__init__(f"{source}: {key} = {_short_repr(value)}: expected {expected}")


def _short_repr(value: Any, limit: int = 120) -> str:
    """``repr(value)``, cut to ``limit`` characters (one bounded line, whatever was read)."""
    try:
        text = repr(value)
    except ValueError:                  # e.g. an int too long for str()
        return f"<{type(value).__name__}>"
    return text if len(text) <= limit else f"{text[:limit - 20]}... ({len(text)} chars)"


def spec(unit: str = "", *, positive: bool = False, nonnegative: bool = False,
         minimum: float | None = None, maximum: float | None = None,
         min_length: int = 0, choices: tuple = (), doc: str = "") -> Any:
    """Declare a parameter field. ``unit`` is documentation; the bounds are checked."""
    return dataclasses.field(metadata=dict(unit=unit, positive=positive, nonnegative=nonnegative,
                                           minimum=minimum, maximum=maximum,
                                           min_length=min_length, choices=choices, doc=doc))


def _describe(ftype: Any) -> str:
    origin = typing.get_origin(ftype)
    if origin in (list, tuple):
        (inner, *_rest) = typing.get_args(ftype) or (Any,)
        return f"a list of {_describe(inner)}"
    if dataclasses.is_dataclass(ftype):
        return f"a mapping ({ftype.__name__})"
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(
        ftype, str(ftype))


def _check_scalar(ftype: Any, value: Any, source: str, key: str, meta: Mapping[str, Any]) -> Any:
    if ftype is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, value, "true or false")
        return value
    if ftype is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, value, "a string")
        if meta.get("choices") and value not in meta["choices"]:
            raise ConfigError(source, key, value, "one of " + ", ".join(map(str, meta["choices"])))
        return value
    if ftype in (float, int):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, key, value, _describe(ftype))
        if ftype is int and not isinstance(value, int):
            raise ConfigError(source, key, value, "an integer")
        if isinstance(value, int) and abs(value) > 2 ** 63 - 1:   # float(value) would overflow
            raise ConfigError(source, key, value, "an integer of at most 64 bits")
        if not math.isfinite(value):
            raise ConfigError(source, key, value, "a finite number")
        unit = f" {meta['unit']}" if meta.get("unit") else ""
        if meta.get("positive") and not value > 0:
            raise ConfigError(source, key, value, f"a positive number{unit}")
        if meta.get("nonnegative") and not value >= 0:
            raise ConfigError(source, key, value, f"a number >= 0{unit}")
        lo, hi = meta.get("minimum"), meta.get("maximum")
        if lo is not None and value < lo or hi is not None and value > hi:
            rng = f"in [{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
            raise ConfigError(source, key, value, f"a number {rng}{unit}")
        return ftype(value)
    raise TypeError(f"unsupported parameter type {ftype!r} for {key}")


def _convert(ftype: Any, value: Any, source: str, key: str, meta: Mapping[str, Any]) -> Any:
    if dataclasses.is_dataclass(ftype):
        return build(ftype, value, source, key)
    origin = typing.get_origin(ftype)
    if origin in (list, tuple):
        (inner, *_rest) = typing.get_args(ftype)
        if not isinstance(value, list):
            raise ConfigError(source, key, value, _describe(ftype))
        if len(value) < meta.get("min_length", 0):
            raise ConfigError(source, key, value,
                              f"{_describe(ftype)} with at least {meta['min_length']} entries")
        return tuple(_convert(inner, v, source, f"{key}[{i}]", meta) for i, v in enumerate(value))
    return _check_scalar(ftype, value, source, key, meta)


def build(cls: type, mapping: Any, source: str, prefix: str = "") -> Any:
    """Build dataclass ``cls`` from ``mapping``; every problem raises :class:`ConfigError`."""
    where = prefix or "(top level)"
    if not isinstance(mapping, Mapping):
        raise ConfigError(source, where, mapping, f"a mapping ({cls.__name__})")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in mapping:
        if key not in fields:
            raise ConfigError(source, f"{prefix}.{key}" if prefix else str(key), mapping[key],
                              f"no such key (known: {', '.join(fields)})")
    values = {}
    for name, field in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name not in mapping:
            raise ConfigError(source, key, "<missing>", _describe(hints[name]))
        values[name] = _convert(hints[name], mapping[name], source, key, field.metadata)
    record = cls(**values)
    check = getattr(record, "validate", None)
    if check is not None:
        problem = check()
        if problem:
            bad_key, value, expected = problem
            raise ConfigError(source, f"{prefix}.{bad_key}" if prefix else bad_key, value, expected)
    return record


def to_dict(record: Any) -> dict:
    """Plain-dict view of a record (tuples become lists), e.g. for JSON or ROS parameters."""
    out = {}
    for f in dataclasses.fields(record):
        v = getattr(record, f.name)
        if dataclasses.is_dataclass(v):
            v = to_dict(v)
        elif isinstance(v, tuple):
            v = list(v)
        out[f.name] = v
    return out
