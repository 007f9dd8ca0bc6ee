"""Load and validate a scenario file and the model files it includes.

A scenario file (e.g. ``config/scenario_paper.yaml``) has two top-level keys:

``include``  maps each model section to a YAML file, relative to the scenario file;
``scenario`` holds the run itself (initial speeds, throttle, timing, step sizes).

Everything is validated into typed records before anything runs; the first problem raises
:class:`~dct_sim.schema.ConfigError` naming the file, the key, the value and what was expected.

Limits on what is read (one line each, exit 2; docs/RELIABILITY.md, "hostile inputs"):

* only regular files (``/dev/zero``, a FIFO or a directory is refused before a byte is read),
  at most :data:`MAX_CONFIG_BYTES` each (refused from the size alone), UTF-8 (the line of the
  first bad byte is named);
* YAML nested at most :data:`MAX_NESTING` deep, no aliases (``*name``: no exponential
  expansion), no duplicate key in a mapping (the key and both lines are named), integers of
  at most 64 bits;
* ``include:`` files inside the scenario file's own folder (after resolving symlinks); a file
  outside is refused without being opened, so an error never shows another file's contents;
* at most :data:`MAX_STEPS` steps of any step size in the configuration (every field named
  ``*_step_s``: the coupling step and the internal sub-steps) over ``end_time_s``;
* cross-field checks (:func:`_check_consistency`): the engine speed matches the wheel speed
  through 3rd gear, and the run ends after the actuation starts (else nothing would move).
"""
from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path
from typing import Any

import yaml

from dct_sim.schema import ConfigError, build, spec
from dct_sim.physics.engine import EngineParams
from dct_sim.physics.hydraulics import HydraulicsParams
from dct_sim.physics.powertrain import PowertrainParams
from dct_sim.physics.synchroniser import SynchroniserParams
from dct_sim.physics.vehicle import VehicleParams

SECTIONS = {
    "powertrain": PowertrainParams,
    "synchroniser": SynchroniserParams,
    "hydraulics": HydraulicsParams,
    "engine": EngineParams,
    "vehicle": VehicleParams,
}


@dataclasses.dataclass(frozen=True)
class ScenarioParams:
    """The run: what is engaged, initial state, timing and coupling steps."""
    engine_model: str = spec(choices=("mean", "harmonic"), doc="engine model")
    throttle: float = spec("1", minimum=0.0, maximum=1.0, doc="throttle opening, 0..1")
    initial_engine_speed_rad_s: float = spec("rad/s", positive=True)
    initial_wheel_speed_rad_s: float = spec("rad/s", positive=True)
    initial_crank_angle_rad: float = spec("rad", nonnegative=True)
    shift_command_time_s: float = spec("s", nonnegative=True, doc="TCU energises the solenoid")
    release_after_lockup_s: float = spec("s", nonnegative=True, doc="TCU de-energises after lockup")
    end_time_s: float = spec("s", positive=True, doc="run ends at this simulated time at the latest")
    end_after_lockup_s: float = spec("s", nonnegative=True, doc="or this long after lockup")
    exchange_step_s: float = spec("s", positive=True, maximum=1e-2,
                                  doc="coupling (lockstep exchange) step between the subsystems")
    plant_max_sub_step_s: float = spec("s", positive=True, maximum=1e-3,
                                       doc="largest internal step of the plant where an event "
                                           "may fall or the sleeve moves")
    plant_input_sub_step_s: float = spec("s", positive=True, maximum=1e-3,
                                         doc="largest plant sub-step in a quiet phase while the "
                                             "engine torque or piston force table varies")
    target_gear: int = spec(minimum=1, maximum=7)

    @property
    def macro_step_s(self) -> float:
        """Deprecated name of :attr:`exchange_step_s` (read-only alias)."""
        return self.exchange_step_s

    def validate(self):
        if self.end_time_s <= self.shift_command_time_s:
            return ("end_time_s", self.end_time_s,
                    f"a time after shift_command_time_s ({self.shift_command_time_s} s)")
        if self.plant_max_sub_step_s > self.plant_input_sub_step_s:
            return ("plant_max_sub_step_s", self.plant_max_sub_step_s,
                    f"at most plant_input_sub_step_s ({self.plant_input_sub_step_s} s)")
        if self.plant_max_sub_step_s > self.exchange_step_s:
            return ("plant_max_sub_step_s", self.plant_max_sub_step_s,
                    f"at most exchange_step_s ({self.exchange_step_s} s)")
        if self.exchange_step_s > self.end_time_s:
            return ("exchange_step_s", self.exchange_step_s,
                    f"at most end_time_s ({self.end_time_s} s)")
        return None


#: old scenario key -> new one; the old key still loads (one deprecation line on stderr)
DEPRECATED_SCENARIO_KEYS = {"macro_step_s": "exchange_step_s"}


def _rename_deprecated(scenario: Any, source: str) -> Any:
    """``scenario`` mapping with deprecated keys renamed (a one-line note on stderr each)."""
    if not isinstance(scenario, dict):
        return scenario
    out = dict(scenario)
    for old, new in DEPRECATED_SCENARIO_KEYS.items():
        if old in out:
            if new in out:
                raise ConfigError(source, f"scenario.{old}", out[old],
                                  f"no such key beside scenario.{new} (deprecated name of it)")
            out[new] = out.pop(old)
            import sys
            print(f"{source}: scenario.{old} is deprecated, read as scenario.{new}",
                  file=sys.stderr)
    return out


@dataclasses.dataclass(frozen=True)
class SimConfig:
    source: str
    scenario: ScenarioParams
    powertrain: PowertrainParams
    synchroniser: SynchroniserParams
    hydraulics: HydraulicsParams
    engine: EngineParams
    vehicle: VehicleParams

    def replace_scenario(self, **changes: Any) -> "SimConfig":
        for old, new in DEPRECATED_SCENARIO_KEYS.items():
            if old in changes:
                changes[new] = changes.pop(old)
        return dataclasses.replace(self, scenario=dataclasses.replace(self.scenario, **changes))

    def with_internal_steps_scaled(self, factor: float) -> "SimConfig":
        """Every internal step (the plant's sub-steps, quiet and fine, and the hydraulic
        sub-step) times ``factor``; the exchange step unchanged: the convergence studies' knob."""
        sc = self.scenario
        cfg = self.replace_scenario(plant_max_sub_step_s=sc.plant_max_sub_step_s * factor,
                                    plant_input_sub_step_s=sc.plant_input_sub_step_s * factor)
        return dataclasses.replace(cfg, hydraulics=dataclasses.replace(
            self.hydraulics, sub_step_s=self.hydraulics.sub_step_s * factor))


def config_dir() -> Path:
    """Where the shipped config lives: $DCT_SIM_CONFIG_DIR, the source tree, or share/dct_sim."""
    env = os.environ.get("DCT_SIM_CONFIG_DIR")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent.parent / "config"
    if (here / "scenario_paper.yaml").is_file():
        return here
    import sys
    return Path(sys.prefix) / "share" / "dct_sim" / "config"


def default_scenario_path() -> Path:
    return config_dir() / "scenario_paper.yaml"


#: limits on configuration files (module doc); generous for any real configuration
MAX_CONFIG_BYTES = 1 << 20          # 1 MiB per file (the shipped ones are < 6 kB)
MAX_NESTING = 32                    # YAML collections inside collections (shipped: 4)
MAX_INT = 2 ** 63 - 1               # integers: 64-bit, as ROS parameters
MAX_STEPS = 10_000_000              # steps of any *_step_s over end_time_s (paper: 40 000)


try:                                          # libyaml's parser: ~10x faster than PyYAML's
    from yaml.cyaml import CParser as _CParser
except ImportError:                           # PyYAML built without libyaml
    _CParser = None


class _Loader(*((yaml.composer.Composer, _CParser, yaml.constructor.SafeConstructor,
                 yaml.resolver.Resolver) if _CParser is not None else (yaml.SafeLoader,))):
    """Safe loader that also reads YAML 1.2 floats such as 1e9 and 1.4e9 as numbers
    (PyYAML's YAML 1.1 rules would silently make them strings), and enforces the limits of
    the module doc (nesting, aliases, duplicate keys, integer size). The events come from
    libyaml where PyYAML has it (every node reads its configuration at start-up: the pure-Python
    parser took ~0.15 s of it); composing them stays in Python, for the checks below."""

    if _CParser is not None:
        def __init__(self, stream):
            _CParser.__init__(self, stream)
            yaml.constructor.SafeConstructor.__init__(self)
            yaml.resolver.Resolver.__init__(self)
            yaml.composer.Composer.__init__(self)

    source = "?"
    _depth = 0

    def _refuse(self, node_or_event, what, value, expected):
        mark = getattr(node_or_event, "start_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "?"
        raise ConfigError(self.source, f"{where}{': ' + what if what else ''}", value, expected)

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            self._refuse(event, "", f"*{event.anchor}", "no YAML aliases (write the value out)")
        self._depth += 1
        try:
            if self._depth > MAX_NESTING:
                self._refuse(self.peek_event(), "", "<nesting>",
                             f"collections nested at most {MAX_NESTING} deep")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            first: dict = {}
            for key_node, _value in node.value:
                if isinstance(key_node, yaml.ScalarNode):
                    k = (key_node.tag, key_node.value)
                    if k in first:
                        self._refuse(key_node, key_node.value, "<duplicate key>",
                                     f"each key once in a mapping (first at line {first[k]})")
                    first[k] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)

    def construct_bounded_int(self, node):
        digits = node.value.lstrip("+-").replace("_", "")
        if len(digits) > 24:            # before converting: int() of a huge string is slow
            self._refuse(node, "", f"<integer of {len(digits)} digits>",
                         f"an integer of at most 64 bits (|n| <= {MAX_INT})")
        value = self.construct_yaml_int(node)
        if abs(value) > MAX_INT:
            self._refuse(node, "", value, f"an integer of at most 64 bits (|n| <= {MAX_INT})")
        return value


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"""),
    list("-+0123456789."))
_Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_bounded_int)


def _read_yaml(path: Path, source: str) -> Any:
    from dct_sim.safe_io import InputFileError, decode_utf8, read_bounded_bytes
    try:
        text = decode_utf8(read_bounded_bytes(path, MAX_CONFIG_BYTES), path)
    except InputFileError as err:
        detail = str(err).split(": ", 1)[1] if str(err).startswith(f"{path}: ") else str(err)
        if detail == "no such file":
            raise ConfigError(source, "file", str(path), "an existing YAML file") from None
        raise ConfigError(source, "file", str(path), f"a readable YAML file ({detail})") from None
    loader = _Loader(text)
    loader.source = str(path)
    try:
        return loader.get_single_data()
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark else "?"
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        if "nesting depth" in problem:      # libyaml's own limit (1000), above ours
            raise ConfigError(str(path), where, "<nesting>",
                              f"collections nested at most {MAX_NESTING} deep") from None
        raise ConfigError(str(path), where, problem, "valid YAML") from None
    except RecursionError:              # not reached with MAX_NESTING; never a traceback
        raise ConfigError(str(path), "?", "<nesting>", "less deeply nested YAML") from None
    finally:
        loader.dispose()


def _include_path(folder: Path, name: str, source: str, key: str) -> Path:
    """``folder / name`` if it stays inside ``folder`` (symlinks resolved); never opened
    otherwise, so no error can show another file's contents."""
    if "\0" in name:
        raise ConfigError(source, key, name, "a file name")
    candidate = folder / name
    root = folder.resolve()
    try:
        candidate.resolve().relative_to(root)
    except ValueError:
        raise ConfigError(source, key, name, f"a file inside the scenario's folder {root} "
                          "(an include may not leave it)") from None
    return candidate


def load_config(path: str | os.PathLike | None = None) -> SimConfig:
    """Load a scenario file (default: the paper's scenario) and every model file it includes."""
    path = Path(path) if path is not None else default_scenario_path()
    top = _read_yaml(path, str(path))
    source = str(path)
    if not isinstance(top, dict):
        raise ConfigError(source, "(top level)", top, "a mapping with keys include, scenario")
    for key in top:
        if key not in ("include", "scenario"):
            raise ConfigError(source, str(key), top[key], "no such key (known: include, scenario)")
    include = top.get("include")
    if not isinstance(include, dict):
        raise ConfigError(source, "include", include if include is not None else "<missing>",
                          "a mapping of section -> file (" + ", ".join(SECTIONS) + ")")
    records: dict[str, Any] = {}
    for key in include:
        if key not in SECTIONS:
            raise ConfigError(source, f"include.{key}", include[key],
                              "no such section (known: " + ", ".join(SECTIONS) + ")")
    for section, cls in SECTIONS.items():
        if section not in include:
            raise ConfigError(source, f"include.{section}", "<missing>", "a YAML file name")
        name = include[section]
        if not isinstance(name, str):
            raise ConfigError(source, f"include.{section}", name, "a YAML file name")
        section_path = _include_path(path.parent, name, source, f"include.{section}")
        records[section] = build(cls, _read_yaml(section_path, source), str(section_path))
    if "scenario" not in top:
        raise ConfigError(source, "scenario", "<missing>", "a mapping (ScenarioParams)")
    scenario = build(ScenarioParams, _rename_deprecated(top["scenario"], source), source, "scenario")
    _check_consistency(scenario, records, source)
    return SimConfig(source=source, scenario=scenario, **records)


def step_count_problem(end_time_s: float, step_s: float) -> str | None:
    """What ``step_s`` should be when ``end_time_s / step_s`` exceeds :data:`MAX_STEPS`
    (an "expected ..." text), else None."""
    n = end_time_s / step_s
    if n > MAX_STEPS:
        return (f"a step giving at most {MAX_STEPS:.0e} steps to end_time_s = {end_time_s:g} s "
                f"(this one gives {n:.3g}), i.e. at least {end_time_s / MAX_STEPS:.3g} s")
    return None


def _step_fields(record: Any, prefix: str) -> list[tuple[str, float]]:
    """(dotted name, value) of every ``*_step_s`` field of a record, nested ones included."""
    out = []
    for f in dataclasses.fields(record):
        v = getattr(record, f.name)
        if dataclasses.is_dataclass(v):
            out += _step_fields(v, f"{prefix}.{f.name}")
        elif f.name.endswith("_step_s") and isinstance(v, (int, float)):
            out.append((f"{prefix}.{f.name}", float(v)))
    return out


def check_step_counts(config: "SimConfig") -> None:
    """The step-count bound of :func:`load_config` on a whole configuration, e.g. after ROS
    parameter overrides (a node given ``-p scenario.end_time_s:=1e9``); raises
    :class:`ConfigError`. (The other cross-section checks are for configuration files: a
    node may be run short on purpose, e.g. by benchmarks/lockstep.py.)"""
    _check_steps(config.scenario, {s: getattr(config, s) for s in SECTIONS}, config.source)


def _check_steps(scenario: ScenarioParams, records: dict, source: str) -> None:
    end = scenario.end_time_s
    for name, step in _step_fields(scenario, "scenario") + [
            item for sec, rec in records.items() for item in _step_fields(rec, sec)]:
        problem = step_count_problem(end, step) if step > 0 else None
        if problem:
            raise ConfigError(source, name, step, problem)


def _check_consistency(scenario: ScenarioParams, records: dict, source: str) -> None:
    """Checks that span sections: the number of steps of every step size, the run ending after
    the actuation, the engine speed matching wheel speed x 3rd-gear ratio."""
    _check_steps(scenario, records, source)
    end = scenario.end_time_s
    actuation_s = scenario.shift_command_time_s + getattr(records["hydraulics"],
                                                          "solenoid_delay_s", 0.0)
    if end <= actuation_s:
        raise ConfigError(source, "scenario.end_time_s", end,
                          f"a time after the actuation at shift_command_time_s + "
                          f"hydraulics.solenoid_delay_s = {actuation_s:g} s (else the sleeve "
                          "never moves)")
    from dct_sim.physics.powertrain import overall_ratio_gear3
    expected = scenario.initial_wheel_speed_rad_s * overall_ratio_gear3(records["powertrain"])
    if abs(scenario.initial_engine_speed_rad_s - expected) > 0.005 * expected:
        raise ConfigError(source, "scenario.initial_engine_speed_rad_s", scenario.initial_engine_speed_rad_s,
                          f"initial_wheel_speed_rad_s x the 3rd-gear overall ratio (powertrain "
                          f"ratio_gear3 x ratio_final_drive1 = {expected / scenario.initial_wheel_speed_rad_s:.4g}) "
                          f"= {expected:.2f} rad/s (within 0.5 %), since 3rd gear is engaged")
