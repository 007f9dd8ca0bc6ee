"""Configuration records <-> ROS 2 parameters, for every dct_sim node.

A node declares

* ``config_file`` (string, default :func:`dct_sim.config.default_scenario_path`): the scenario
  file; its value (after ``--ros-args -p config_file:=...`` / ``--params-file``) is loaded with
  :func:`dct_sim.config.load_config`;
* every field of the configuration sections it uses, flattened with dots under the section
  name, with the loaded file's values as defaults, e.g. ``synchroniser.cone.mean_radius_m`` or
  ``scenario.exchange_step_s``. A list of lists (a table such as ``engine.mean_map.torque_nm``)
  becomes one array parameter per row, ``engine.mean_map.torque_nm.0``, ``...torque_nm.1``, ...

so ``-p name:=value`` and ``--params-file`` override any of them. The parameter values are then
put back into the records through :func:`dct_sim.schema.build`, so the same validation as for
the YAML files applies; the first problem raises :class:`~dct_sim.schema.ConfigError` naming the
parameter (one line, ``dct_sim.nodes.common`` turns it into exit code 2). A parameter override
that names no declared parameter is refused the same way (a typo must not be ignored silently).

Parameters are declared with ``dynamic_typing`` so that ``-p scenario.end_time_s:=1`` (an
integer) reaches the schema, which accepts integers for float fields and refuses the reverse.

Every parameter declared here is **read-only** (``ParameterDescriptor.read_only``): the values
are read once, at start-up, into the configuration the node runs with, so a later
``ros2 param set`` could never take effect. rclpy then refuses the set (``successful: false``,
reason ``Trying to set a read-only parameter: NAME.``) instead of answering "successful" and
ignoring it; the descriptor's description says how to change it (restart the node with
``-p NAME:=VALUE`` or ``--params-file``). Tested with a real node and a real SetParameters
call: ``test/test_hardening.py::test_parameter_set_on_a_running_node_is_refused_read_only``.
"""
from __future__ import annotations

import array
import copy
import math
import dataclasses
from pathlib import Path
from typing import Any, Iterable, Iterator

from dct_sim.schema import ConfigError, build, to_dict

CONFIG_FILE = "config_file"

#: configuration sections each node reads (``scenario`` is ``dct_sim.config.ScenarioParams``)
NODE_SECTIONS: dict[str, tuple[str, ...]] = {
    "engine": ("engine", "scenario"),
    "actuator": ("hydraulics",),
    "plant": ("powertrain", "synchroniser", "vehicle", "scenario"),
    "tcu": ("scenario",),
    "sim_clock": ("scenario",),
}

#: deprecated parameter name -> its new name (``-p scenario.macro_step_s:=...`` still works)
ALIASES = {"scenario.macro_step_s": "scenario.exchange_step_s"}

#: parameters rclpy itself declares or reads; never reported as unknown overrides
_ROS_OWN = ("use_sim_time", "start_type_description_service")
_ROS_OWN_PREFIXES = ("qos_overrides.",)


# --------------------------------------------------------------------------- flattening

def _deep_lists(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _deep_lists(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_deep_lists(v) for v in value]
    return value


def record_dict(record: Any) -> dict:
    """Plain nested dict/list view of a record (tuples at every depth become lists)."""
    return _deep_lists(to_dict(record))


def _is_table(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, list) for v in value)


def flatten(mapping: dict, prefix: str) -> Iterator[tuple[str, tuple, Any]]:
    """``(parameter name, path in mapping, value)`` for every leaf of a record's dict view."""
    for key, value in mapping.items():
        name = f"{prefix}.{key}"
        if isinstance(value, dict):
            for sub in flatten(value, name):
                yield sub[0], (key,) + sub[1], sub[2]
        elif _is_table(value):
            for i, row in enumerate(value):
                yield f"{name}.{i}", (key, i), row
        else:
            yield name, (key,), value


def _set_path(mapping: Any, path: tuple, value: Any) -> None:
    for key in path[:-1]:
        mapping = mapping[key]
    mapping[path[-1]] = value


def plain(value: Any) -> Any:
    """A ROS parameter value as the schema expects it (arrays become lists)."""
    if isinstance(value, (array.array, tuple)):
        return list(value)
    if hasattr(value, "tolist"):          # numpy arrays from some rclpy versions
        return value.tolist()
    return value


def section_parameters(config, sections: Iterable[str]) -> list[tuple[str, tuple, tuple, Any]]:
    """``(name, section, path, default)`` for every parameter of ``sections`` of ``config``."""
    out = []
    for section in sections:
        record = getattr(config, section)
        for name, path, value in flatten(record_dict(record), section):
            out.append((name, section, path, value))
    return out


def rebuild(config, sections: Iterable[str], values: dict[str, Any], source: str):
    """``config`` with ``sections`` rebuilt from parameter ``values`` (name -> value) and
    validated; unknown names are ignored here (see :func:`unknown_overrides`)."""
    from dct_sim.config import SECTIONS, ScenarioParams
    classes = dict(SECTIONS, scenario=ScenarioParams)
    changes = {}
    for section in sections:
        record = getattr(config, section)
        mapping = record_dict(record)
        template = copy.deepcopy(mapping)
        for name, path, _default in flatten(template, section):
            if name in values:
                _set_path(mapping, path, plain(values[name]))
        changes[section] = build(classes[section], mapping, source, section)
    return dataclasses.replace(config, **changes)


def unknown_overrides(overrides: Iterable[str], declared: Iterable[str]) -> list[str]:
    known = set(declared)
    return sorted(n for n in overrides if n not in known and n not in _ROS_OWN
                  and not n.startswith(_ROS_OWN_PREFIXES))


# --------------------------------------------------------------------------- rclpy side

START_ONLY_NOTE = ("read-only: read once at start-up; to change it restart the node with "
                   "-p NAME:=VALUE or --params-file")


def start_only_descriptor(description: str = ""):
    """Descriptor of a parameter that takes effect at start only: read-only (a later set is
    refused with the reason) and dynamically typed (the schema checks the type)."""
    from rcl_interfaces.msg import ParameterDescriptor
    text = f"{description} ({START_ONLY_NOTE})" if description else START_ONLY_NOTE
    return ParameterDescriptor(dynamic_typing=True, read_only=True, description=text)



def declare_config(node, sections: Iterable[str], extra: Iterable[str] = ()):
    """Declare ``config_file`` and the parameters of ``sections`` on ``node``; return the
    validated :class:`~dct_sim.config.SimConfig` with every override applied.

    ``extra``: names of the node's own parameters (declared by the caller before or after),
    so that overrides of them are not reported as unknown."""
    from dct_sim.config import default_scenario_path, load_config
    sections = tuple(sections)
    path = node.declare_parameter(CONFIG_FILE, str(default_scenario_path()),
                                  start_only_descriptor("scenario file (config/scenario_paper.yaml)")).value
    if not isinstance(path, str) or not path:
        raise ConfigError(f"node {node.get_name()}: ROS parameter", CONFIG_FILE, path,
                          "a path to a scenario YAML file")
    config = load_config(Path(path))
    params = section_parameters(config, sections)
    overrides = getattr(node, "_parameter_overrides", {})
    names = {name for name, *_ in params}
    for old, new in ALIASES.items():      # a deprecated name sets the new parameter (and
        if old in overrides and new in names and new not in overrides:    # `param get` says so)
            overrides[new] = overrides[old]
    declared = node.declare_parameters("", [(name, default, start_only_descriptor()) for name, _s, _p, default
                                            in params])
    values = {p.name: p.value for p in declared}
    overridden = {name for name, _s, _p, default in params if plain(values[name]) != default}
    unknown = unknown_overrides(overrides, [CONFIG_FILE, *values, *extra, *ALIASES])
    if unknown:
        name = unknown[0]
        raise ConfigError(f"node {node.get_name()}: ROS parameter", name,
                          plain(overrides[name].value),
                          "a declared parameter (see `ros2 param list`, docs/NODES.md)")
    source = f"{path} (node {node.get_name()} with ROS parameter overrides)" if overridden else path
    config = rebuild(config, sections, values, source)
    if overridden:                      # the step-count bound too (config.check_step_counts)
        from dct_sim.config import check_step_counts
        check_step_counts(dataclasses.replace(config, source=source))
    return config


def node_parameter(node, name: str, default: Any, expected: str, check=None, description=""):
    """Declare one of a node's own parameters and return its value, refusing a bad one with a
    :class:`ConfigError` (``check(value) -> bool``; ``default``'s type is required, except that
    an int is accepted for a float)."""
    value = plain(node.declare_parameter(name, default, start_only_descriptor(description)).value)
    ok = True
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if ok:
            value = float(value)
            ok = math.isfinite(value)          # NaN and infinity are never a valid setting
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, str):
        ok = isinstance(value, str)
    elif isinstance(default, list):
        ok = isinstance(value, list)
    if ok and check is not None:
        ok = bool(check(value))
    if not ok:
        raise ConfigError(f"node {node.get_name()}: ROS parameter", name, value, expected)
    return value
