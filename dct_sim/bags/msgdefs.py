"""Full ``ros2msg`` message definitions and RIHS01 type hashes, from the installed .msg files.

rosbag2 stores, for every topic type, the type's own ``.msg`` text followed by each dependency
(depth first, each once) preceded by an 80-character ``=`` line and ``MSG: pkg/Type``; MCAP
readers (Foxglove, ``mcap_ros2``, rosbags) build their decoders from that text.  This module
produces the same text from ``share/<pkg>/msg/<Type>.msg`` found through the ament index
(``AMENT_PREFIX_PATH``), the Python prefix (pip-installed ROS wheels put ``share/`` there) and
finally this repository's ``dct_interfaces/msg`` source folder.  No ROS import is needed.
"""
from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path

from dct_sim.topics import split_type_name

DELIMITER = "=" * 80 + "\n"

PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})

# A field line: optional leading spaces, a type (with an optional array suffix and an
# optional string bound), then a name. Comments and constants are handled by the caller.
_FIELD_TYPE = re.compile(r"^\s*([A-Za-z][A-Za-z0-9_/]*)(?:<=\d+)?(?:\[[^\]]*\])?\s+\S")

_REPO_ROOT = Path(__file__).resolve().parents[2]


class DefinitionNotFound(LookupError):
    """No .msg file for a type."""


def _prefixes() -> list[Path]:
    seen: list[Path] = []
    for entry in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if entry:
            seen.append(Path(entry))
    for entry in (sys.prefix, sys.base_prefix):
        seen.append(Path(entry))
    out: list[Path] = []
    for p in seen:
        if p not in out:
            out.append(p)
    return out


def find_definition_file(type_name: str, ext: str = ".msg") -> Path:
    """Path of ``<prefix>/share/<pkg>/<ns>/<Type><ext>`` for the first prefix that has it."""
    pkg, ns, name = split_type_name(type_name)
    for prefix in _prefixes():
        candidate = prefix / "share" / pkg / ns / f"{name}{ext}"
        if candidate.is_file():
            return candidate
    candidate = _REPO_ROOT / pkg / ns / f"{name}{ext}"
    if candidate.is_file():
        return candidate
    raise DefinitionNotFound(
        f"no {ext} file for {type_name} (looked in share/{pkg}/{ns}/ of "
        f"{', '.join(str(p) for p in _prefixes())} and {_REPO_ROOT / pkg / ns})")


def dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text, as written (``pkg/Type``), sorted, unique."""
    deps: set[str] = set()
    for line in text.splitlines():
        code = line.split("#", 1)[0]
        if not code.strip():
            continue
        m = _FIELD_TYPE.match(code)
        if not m:
            continue
        # constants: "type NAME = value" (also matches the field regex): skip them
        if "=" in code.split(None, 2)[-1] and re.match(r"^\s*\S+\s+[A-Za-z0-9_]+\s*=", code):
            continue
        typ = m.group(1)
        if typ in PRIMITIVE_TYPES:
            continue
        if typ == "Header" and package != "std_msgs":
            typ = "std_msgs/Header"
        deps.add(typ if "/" in typ else f"{package}/{typ}")
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def _load(type_name: str) -> str:
    return find_definition_file(type_name).read_text(encoding="utf-8")


@functools.lru_cache(maxsize=None)
def full_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition text of ``type_name`` as rosbag2 writes it."""
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise DefinitionNotFound(f"recursion too deep resolving {type_name}")
        text = _load(name)
        pkg = split_type_name(name)[0]
        result = text
        for dep in dependencies(text, pkg):
            key = _canonical(dep)
            if key in seen:
                continue
            seen.add(key)
            result += "\n" + DELIMITER + f"MSG: {dep}\n" + append(dep, depth - 1)
        return result

    return append(type_name, 50)


def _canonical(name: str) -> str:
    pkg, ns, typ = split_type_name(name)
    return f"{pkg}/{ns}/{typ}"


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type hash (REP 2011) of ``type_name``; "" if it cannot be had.

    Taken from the ``<Type>.json`` type description that rosidl generates next to the .msg;
    without one (interfaces not built yet), computed from the .msg texts with the rosbags
    library, which implements the same algorithm.
    """
    want = _canonical(type_name)
    try:
        data = json.loads(find_definition_file(type_name, ".json").read_text(encoding="utf-8"))
        for entry in data.get("type_hashes", []):
            if entry.get("type_name") == want:
                return str(entry.get("hash_string", ""))
    except (DefinitionNotFound, OSError, ValueError):
        pass
    try:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(full_definition(type_name), want))
        return str(store.hash_rihs01(want))
    except Exception:   # noqa: BLE001 - a missing hash must never stop a recording
        return ""
