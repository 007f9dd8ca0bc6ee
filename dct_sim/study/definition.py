"""A study definition -> its points.

A parameter is any scalar configuration key, named as the ROS parameters are
(``dct_sim.ros_params``): ``scenario.throttle``, ``hydraulics.supply_pressure_pa``,
``synchroniser.cone.friction_coefficient``, ... Its values are given by a SPEC:

* ``START:STOP:N``            N values evenly spaced from START to STOP (both included);
* ``A,B,C`` or ``A``          an explicit list (numbers, true/false or words such as ``harmonic``);
* ``uniform(LOW,HIGH)``       a random sample, uniform in [LOW, HIGH);
* ``normal(MEAN,STD)``        a random sample, normal.

In a YAML study file a SPEC may also be a list (``[A, B]``) or a mapping (``{grid: [START, STOP,
N]}``, ``{values: [...]}``, ``{uniform: [LOW, HIGH]}``, ``{normal: [MEAN, STD]}``).

Points: the Cartesian product of the grid and list parameters (in the order given, the last one
varying fastest); with random parameters, ``samples`` draws of them for every grid point, from
``numpy.random.default_rng(seed)`` in point order, so the same study always gives the same
points. Every problem raises :class:`StudyError` (one line). ROS-free.
"""
from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import os
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

RANDOM_KINDS = ("uniform", "normal")
FILE_KEYS = ("config", "engine", "exchange_step_s", "seed", "samples", "parameters")


class StudyError(ValueError):
    """A bad study definition (one line for the user, exit code 2)."""


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    key: str
    kind: str                  # "values" | "uniform" | "normal"
    values: tuple = ()         # kind "values": the list (a grid is expanded into it)
    args: tuple = ()           # random kinds: (low, high) or (mean, std)

    @property
    def is_random(self) -> bool:
        return self.kind in RANDOM_KINDS

    def as_json(self) -> dict:
        return {"key": self.key, "kind": self.kind, "values": list(self.values),
                "args": list(self.args)}


@dataclasses.dataclass(frozen=True)
class Study:
    config_path: str           # absolute path of the scenario file
    config_sha256: str         # hash of the loaded configuration (every section's values)
    engine: str | None         # engine model override (None: the scenario's)
    exchange_step_s: float | None
    seed: int
    samples: int | None
    params: tuple[ParamSpec, ...]

    def identity(self) -> dict:
        """What makes two studies the same (the resumable output compares this)."""
        return {"config_sha256": self.config_sha256, "engine": self.engine,
                "exchange_step_s": self.exchange_step_s, "seed": self.seed, "samples": self.samples,
                "parameters": [p.as_json() for p in self.params]}

    def digest(self) -> str:
        text = json.dumps(self.identity(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    @property
    def keys(self) -> list[str]:
        return [p.key for p in self.params]


# ------------------------------------------------------------------------------ SPEC parsing

def _scalar(text: str, where: str) -> Any:
    """A value as YAML reads it (1.1e6 a number, true a bool, harmonic a word)."""
    from dct_sim.config import _Loader
    text = text.strip()
    if not text:
        raise StudyError(f"{where}: empty value")
    try:
        value = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError:
        raise StudyError(f"{where}: {text!r} is not a value") from None
    if not isinstance(value, (int, float, str, bool)):
        raise StudyError(f"{where}: {text!r} is not a single value")
    return value


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise StudyError(f"{where}: {value!r} is not a finite number")
    return value


def grid(start: Any, stop: Any, n: Any, where: str) -> tuple:
    """N values from START to STOP; integers if START, STOP and every step are integers."""
    a, b = _number(start, where), _number(stop, where)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise StudyError(f"{where}: N = {n!r} is not a whole number >= 1 (START:STOP:N)")
    if n == 1 and a != b:
        raise StudyError(f"{where}: N = 1 needs START = STOP (or give one value)")
    values = np.linspace(a, b, n).tolist()
    if isinstance(a, int) and isinstance(b, int) and all(float(v).is_integer() for v in values):
        return tuple(int(v) for v in values)
    return tuple(float(v) for v in values)


_RANDOM_RE = re.compile(r"^\s*(uniform|normal)\s*\(\s*([^,()]+)\s*,\s*([^,()]+)\s*\)\s*$")
_GRID_RE = re.compile(r"^\s*linspace\s*\(\s*([^,()]+),([^,()]+),([^,()]+)\)\s*$")


def _random(kind: str, args: list, where: str) -> tuple:
    if len(args) != 2:
        raise StudyError(f"{where}: {kind} takes two numbers ({'LOW, HIGH' if kind == 'uniform' else 'MEAN, STD'})")
    a, b = (float(_number(v, where)) for v in args)
    if kind == "uniform" and not a < b:
        raise StudyError(f"{where}: uniform({a:g}, {b:g}) needs LOW < HIGH")
    if kind == "normal" and not b > 0:
        raise StudyError(f"{where}: normal({a:g}, {b:g}) needs STD > 0")
    return a, b


def parse_spec(key: str, spec: Any, where: str = "") -> ParamSpec:
    """One parameter's SPEC (a string, or a list / mapping from a study file)."""
    where = f"{where}{key}" if where else key
    if isinstance(spec, str):
        m = _RANDOM_RE.match(spec)
        if m:
            kind = m.group(1)
            return ParamSpec(key, kind, args=_random(kind, [_scalar(m.group(2), where),
                                                             _scalar(m.group(3), where)], where))
        m = _GRID_RE.match(spec)
        parts = [m.group(i) for i in (1, 2, 3)] if m else spec.split(":")
        if len(parts) == 3:
            start, stop, n = (_scalar(p, where) for p in parts)
            return ParamSpec(key, "values", values=grid(start, stop, n, where))
        if len(parts) != 1:
            raise StudyError(f"{where}: {spec!r}: expected START:STOP:N, A,B,C, "
                             "uniform(LOW,HIGH) or normal(MEAN,STD)")
        return ParamSpec(key, "values", values=_values([_scalar(v, where) for v in spec.split(",")],
                                                       where))
    if isinstance(spec, list):
        return ParamSpec(key, "values", values=_values(spec, where))
    if isinstance(spec, dict) and len(spec) == 1:
        (kind, args), = spec.items()
        if kind in RANDOM_KINDS and isinstance(args, list):
            return ParamSpec(key, kind, args=_random(kind, args, where))
        if kind == "grid" and isinstance(args, list) and len(args) == 3:
            return ParamSpec(key, "values", values=grid(*args, where))
        if kind == "values" and isinstance(args, list):
            return ParamSpec(key, "values", values=_values(args, where))
    if isinstance(spec, (int, float, bool)) and not isinstance(spec, dict):
        return ParamSpec(key, "values", values=_values([spec], where))
    raise StudyError(f"{where}: {spec!r}: expected START:STOP:N, a list, {{grid: [START, STOP, N]}}, "
                     "{uniform: [LOW, HIGH]} or {normal: [MEAN, STD]}")


def _values(values: list, where: str) -> tuple:
    if not values:
        raise StudyError(f"{where}: no values")
    for v in values:
        if not isinstance(v, (int, float, str, bool)):
            raise StudyError(f"{where}: {v!r} is not a single value")
        if isinstance(v, float) and not math.isfinite(v):
            raise StudyError(f"{where}: {v!r} is not a finite number")
    numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
    if numbers and len(numbers) == len(values) and any(isinstance(v, float) for v in numbers):
        return tuple(float(v) for v in values)      # one type per column (1, 2.5 -> floats)
    return tuple(values)


def parse_assignment(text: str) -> tuple[str, str]:
    """``KEY=SPEC`` from the command line."""
    key, sep, spec = text.partition("=")
    if not sep or not key.strip() or not spec.strip():
        raise StudyError(f"--param {text!r}: expected KEY=SPEC, e.g. scenario.throttle=0.2:1.0:5")
    return key.strip(), spec.strip()


# ------------------------------------------------------------------------------ the study

def sweepable_keys(config) -> dict[str, Any]:
    """Every configuration key (ROS parameter name) -> its value in ``config``."""
    from dct_sim.config import SECTIONS
    from dct_sim.ros_params import section_parameters
    return {name: default for name, _s, _p, default
            in section_parameters(config, ("scenario", *SECTIONS))}


def config_digest(config) -> str:
    text = json.dumps(sweepable_keys(config), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def check_key(key: str, known: dict[str, Any], where: str) -> None:
    if key not in known:
        close = difflib.get_close_matches(key, list(known), n=1)
        hint = f" (did you mean {close[0]}?)" if close else \
            " (a configuration key such as scenario.throttle; see docs/NODES.md)"
        raise StudyError(f"{where}{key}: no such configuration key{hint}")
    if isinstance(known[key], (list, tuple)):
        raise StudyError(f"{where}{key}: is a list; only single values can be swept")


def read_study_file(path: str | os.PathLike) -> dict:
    from dct_sim.config import _Loader
    p = Path(path)
    try:
        data = yaml.load(p.read_text(), Loader=_Loader)
    except OSError as err:
        raise StudyError(f"--study {p}: cannot read ({err.strerror})") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        raise StudyError(f"--study {p}: not valid YAML"
                         + (f" (line {mark.line + 1})" if mark else "")) from None
    if not isinstance(data, dict):
        raise StudyError(f"--study {p}: expected a mapping with keys {', '.join(FILE_KEYS)}")
    if "macro_step_s" in data:          # the exchange step's former name (one more release)
        if "exchange_step_s" in data:
            raise StudyError(f"--study {p}: macro_step_s and exchange_step_s: give one "
                             "(macro_step_s is the deprecated name)")
        print(f"dct-sim: warning: --study {p}: macro_step_s is deprecated: use exchange_step_s",
              file=sys.stderr)
        data["exchange_step_s"] = data.pop("macro_step_s")
    for k in data:
        if k not in FILE_KEYS:
            raise StudyError(f"--study {p}: {k}: no such key (known: {', '.join(FILE_KEYS)})")
    params = data.get("parameters") or {}
    if not isinstance(params, dict):
        raise StudyError(f"--study {p}: parameters: expected a mapping KEY: SPEC")
    if data.get("config") is not None:
        if not isinstance(data["config"], str):
            raise StudyError(f"--study {p}: config: expected a file name")
        data["config"] = str((p.parent / data["config"]).resolve())
    return data


def make_study(assignments: list[str] = (), study_file: str | None = None,
               config_path: str | None = None, engine: str | None = None,
               exchange_step_s: float | None = None, seed: int | None = None,
               samples: int | None = None) -> Study:
    """The study of the command-line options (they win over the study file's values)."""
    from dct_sim.config import default_scenario_path, load_config
    data = read_study_file(study_file) if study_file else {}
    where_file = f"--study {study_file}: parameters." if study_file else ""
    config_path = config_path or data.get("config") or str(default_scenario_path())
    config = load_config(config_path)                  # ConfigError: one line, exit 2
    known = sweepable_keys(config)
    specs: dict[str, ParamSpec] = {}
    for key, spec in (data.get("parameters") or {}).items():
        check_key(str(key), known, where_file)
        specs[str(key)] = parse_spec(str(key), spec, where_file)
    for text in assignments:
        key, spec = parse_assignment(text)
        check_key(key, known, "--param ")
        specs[key] = parse_spec(key, spec, "--param ")
    if not specs:
        raise StudyError("no parameter to sweep: give --param KEY=SPEC or a --study file")
    engine = engine or data.get("engine")
    if engine is not None and engine not in ("mean", "harmonic"):
        raise StudyError(f"engine {engine!r}: expected mean or harmonic")
    h = exchange_step_s if exchange_step_s is not None else data.get("exchange_step_s")
    if h is not None and (isinstance(h, bool) or not isinstance(h, (int, float))
                          or not 0 < h <= 1e-2):
        raise StudyError(f"exchange step {h!r}: expected a step in (0, 0.01] s")
    for fixed, key in ((engine, "scenario.engine_model"), (h, "scenario.exchange_step_s")):
        if fixed is not None and key in specs:
            raise StudyError(f"{key} is swept and also fixed ({fixed}): give one of the two")
    seed = seed if seed is not None else data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise StudyError(f"seed {seed!r}: expected a whole number >= 0")
    samples = samples if samples is not None else data.get("samples")
    random = [s for s in specs.values() if s.is_random]
    if random and samples is None:
        raise StudyError(f"{random[0].key} is random: give the number of draws (--samples N)")
    if samples is not None:
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            raise StudyError(f"samples {samples!r}: expected a whole number >= 1")
        if not random:
            raise StudyError("--samples needs a random parameter (uniform(...) or normal(...))")
    return Study(str(Path(config_path).resolve()), config_digest(config), engine,
                 None if h is None else float(h), seed, samples, tuple(specs.values()))


def points(study: Study) -> list[dict]:
    """``[{"point_id": i, "params": {key: value}}]`` in a fixed order (see module doc)."""
    axes = [s for s in study.params if not s.is_random]
    random = [s for s in study.params if s.is_random]
    rng = np.random.default_rng(study.seed)
    out = []
    for combo in itertools.product(*(s.values for s in axes)):
        fixed = dict(zip((s.key for s in axes), combo))
        for _ in range(study.samples if random else 1):
            values = dict(fixed)
            for s in random:
                a, b = s.args
                values[s.key] = float(rng.uniform(a, b) if s.kind == "uniform"
                                      else rng.normal(a, b))
            out.append({"point_id": len(out),
                        "params": {k: values[k] for k in study.keys}})
    return out
