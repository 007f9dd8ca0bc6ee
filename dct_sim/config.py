"""Load and validate a scenario file and the model files it includes.

A scenario file (e.g. ``config/scenario_paper.yaml``) has two top-level keys:

``include``  maps each model section to a YAML file, relative to the scenario file;
``scenario`` holds the run itself (initial speeds, throttle, timing, step sizes).

Everything is validated into typed records before anything runs; the first problem raises
:class:`~dct_sim.schema.ConfigError` naming the file, the key, the value and what was expected.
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


class _Loader(yaml.SafeLoader):
    """Safe loader that also reads YAML 1.2 floats such as 1e9 and 1.4e9 as numbers
    (PyYAML's YAML 1.1 rules would silently make them strings)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"""),
    list("-+0123456789."))


def _read_yaml(path: Path, source: str) -> Any:
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(source, "file", str(path), "an existing YAML file") from None
    except OSError as err:
        raise ConfigError(source, "file", str(path), f"a readable file ({err.strerror})") from None
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark else "?"
        raise ConfigError(str(path), where, getattr(err, "problem", str(err)), "valid YAML") from None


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
        section_path = (path.parent / name)
        records[section] = build(cls, _read_yaml(section_path, source), str(section_path))
    if "scenario" not in top:
        raise ConfigError(source, "scenario", "<missing>", "a mapping (ScenarioParams)")
    scenario = build(ScenarioParams, _rename_deprecated(top["scenario"], source), source, "scenario")
    _check_consistency(scenario, records, source)
    return SimConfig(source=source, scenario=scenario, **records)


def _check_consistency(scenario: ScenarioParams, records: dict, source: str) -> None:
    """Checks that span sections: the engine speed must match wheel speed x 3rd-gear ratio."""
    from dct_sim.physics.powertrain import overall_ratio_gear3
    expected = scenario.initial_wheel_speed_rad_s * overall_ratio_gear3(records["powertrain"])
    if abs(scenario.initial_engine_speed_rad_s - expected) > 0.005 * expected:
        raise ConfigError(source, "scenario.initial_engine_speed_rad_s", scenario.initial_engine_speed_rad_s,
                          f"initial_wheel_speed_rad_s x the 3rd-gear overall ratio = {expected:.2f} rad/s "
                          "(within 0.5 %), since 3rd gear is engaged")
