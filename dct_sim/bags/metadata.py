"""rosbag2 ``metadata.yaml`` (format version 9) and offered-QoS serialization.

The layout is what rosbag2 (kilted) writes, so ``ros2 bag info``, the rosbags library and
other rosbag2 tools read our bags:

.. code-block:: yaml

    rosbag2_bagfile_information:
      version: 9
      storage_identifier: mcap
      duration: {nanoseconds: N}
      starting_time: {nanoseconds_since_epoch: N}
      message_count: N
      topics_with_message_count:
        - topic_metadata: {name, type, serialization_format: cdr,
                           offered_qos_profiles: [ {history: keep_last, depth, reliability, ...} ],
                           type_description_hash: RIHS01_...}
          message_count: N
      compression_format: ""      # rosbag2-level (file/message) compression: none. The MCAP
      compression_mode: ""        # chunks are compressed inside the storage (custom_data says how)
      relative_file_paths: [<name>_0.mcap]
      files: [{path, starting_time, duration, message_count}]
      custom_data: {...}
      ros_distro: kilted

Versions < 9 wrote ``offered_qos_profiles`` as a YAML string with integer enums; the parser
here accepts both. In the MCAP channel metadata the profiles are always a YAML string.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import yaml

from dct_sim.topics import QosSpec

VERSION = 9
ROS_DISTRO = "kilted"
# rmw's RMW_DURATION_INFINITE, as rosbag2 writes it for "no deadline/lifespan/lease"
INFINITE = {"sec": 9223372036, "nsec": 854775807}

_HISTORY = {1: "keep_last", 2: "keep_all", 0: "system_default"}
_RELIABILITY = {1: "reliable", 2: "best_effort", 0: "system_default"}
_DURABILITY = {1: "transient_local", 2: "volatile", 0: "system_default"}


_Dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)   # libyaml when available


class MetadataError(ValueError):
    """metadata.yaml missing, unreadable or not a rosbag2 bag description."""


def qos_profile_dict(spec: QosSpec) -> dict[str, Any]:
    """One offered QoS profile as rosbag2 v9 serializes it."""
    return {
        "history": spec.history,
        "depth": int(spec.depth),
        "reliability": spec.reliability,
        "durability": spec.durability,
        "deadline": dict(INFINITE),
        "lifespan": dict(INFINITE),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(INFINITE),
        "avoid_ros_namespace_conventions": False,
    }


def qos_yaml_string(specs: list[QosSpec]) -> str:
    """The ``offered_qos_profiles`` value of an MCAP channel's metadata (a YAML string)."""
    if not specs:
        return ""
    return yaml.safe_dump([qos_profile_dict(s) for s in specs], default_flow_style=False,
                          sort_keys=False).rstrip("\n")


def _enum(value: Any, table: dict[int, str], default: str) -> str:
    if isinstance(value, int):
        return table.get(value, default)
    if isinstance(value, str):
        return value.lower()
    return default


def parse_qos(value: Any) -> list[QosSpec]:
    """Offered QoS profiles from metadata.yaml (list) or channel metadata (YAML string)."""
    if not value:
        return []
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as err:
            raise MetadataError(f"offered_qos_profiles is not YAML: {err}") from None
    if not isinstance(value, list):
        raise MetadataError("offered_qos_profiles is not a list")
    out = []
    for item in value:
        if not isinstance(item, dict):
            raise MetadataError("offered_qos_profiles entry is not a mapping")
        out.append(QosSpec(
            reliability=_enum(item.get("reliability"), _RELIABILITY, "reliable"),
            durability=_enum(item.get("durability"), _DURABILITY, "volatile"),
            history=_enum(item.get("history"), _HISTORY, "keep_last"),
            depth=int(item.get("depth", 0) or 0),
        ))
    return out


@dataclasses.dataclass
class TopicInfo:
    name: str
    type: str
    serialization_format: str = "cdr"
    offered_qos_profiles: list[QosSpec] = dataclasses.field(default_factory=list)
    type_description_hash: str = ""
    message_count: int = 0


@dataclasses.dataclass
class FileInfo:
    path: str
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0


@dataclasses.dataclass
class BagMetadata:
    topics: list[TopicInfo]
    files: list[FileInfo]
    storage_identifier: str = "mcap"
    version: int = VERSION
    compression_format: str = ""
    compression_mode: str = ""
    custom_data: dict[str, str] = dataclasses.field(default_factory=dict)
    ros_distro: str = ROS_DISTRO

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self.files)

    @property
    def starting_time_ns(self) -> int:
        counted = [f for f in self.files if f.message_count]
        return min((f.starting_time_ns for f in counted), default=0)

    @property
    def duration_ns(self) -> int:
        counted = [f for f in self.files if f.message_count]
        if not counted:
            return 0
        end = max(f.starting_time_ns + f.duration_ns for f in counted)
        return end - self.starting_time_ns

    def topic(self, name: str) -> TopicInfo | None:
        return next((t for t in self.topics if t.name == name), None)

    def to_dict(self) -> dict[str, Any]:
        def qos(t: TopicInfo):
            profiles = [qos_profile_dict(s) for s in t.offered_qos_profiles]
            return profiles if self.version >= 9 else qos_yaml_string(t.offered_qos_profiles)

        return {"rosbag2_bagfile_information": {
            "version": self.version,
            "storage_identifier": self.storage_identifier,
            "duration": {"nanoseconds": self.duration_ns},
            "starting_time": {"nanoseconds_since_epoch": self.starting_time_ns},
            "message_count": self.message_count,
            "topics_with_message_count": [
                {"topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": qos(t),
                    "type_description_hash": t.type_description_hash,
                }, "message_count": t.message_count}
                for t in self.topics],
            "compression_format": self.compression_format,
            "compression_mode": self.compression_mode,
            "relative_file_paths": [f.path for f in self.files],
            "files": [
                {"path": f.path,
                 "starting_time": {"nanoseconds_since_epoch": f.starting_time_ns},
                 "duration": {"nanoseconds": f.duration_ns},
                 "message_count": f.message_count}
                for f in self.files],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": self.ros_distro,
        }}

    def to_yaml(self) -> str:
        return yaml.dump(self.to_dict(), Dumper=_Dumper, default_flow_style=False,
                         sort_keys=False)

    def write(self, bag_dir: str | os.PathLike, sync: bool = True) -> Path:
        """Write ``bag_dir/metadata.yaml`` atomically (a reader never sees half a file).

        ``sync=False`` skips the fsync (interim rewrites while recording: an fsync can stall
        the recorder for tens of ms; a crash of the process alone loses nothing either way).
        """
        path = Path(bag_dir) / "metadata.yaml"
        tmp = path.with_name("metadata.yaml.tmp")
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(self.to_yaml())
            if sync:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
        return path

    @classmethod
    def from_dict(cls, data: Any) -> "BagMetadata":
        try:
            info = data["rosbag2_bagfile_information"]
            version = int(info["version"])
            topics = []
            for entry in info.get("topics_with_message_count") or []:
                tm = entry["topic_metadata"]
                topics.append(TopicInfo(
                    name=str(tm["name"]), type=str(tm["type"]),
                    serialization_format=str(tm.get("serialization_format", "cdr")),
                    offered_qos_profiles=parse_qos(tm.get("offered_qos_profiles")),
                    type_description_hash=str(tm.get("type_description_hash", "") or ""),
                    message_count=int(entry.get("message_count", 0))))
            files = []
            for f in info.get("files") or []:
                files.append(FileInfo(
                    path=str(f["path"]),
                    starting_time_ns=int(f["starting_time"]["nanoseconds_since_epoch"]),
                    duration_ns=int(f["duration"]["nanoseconds"]),
                    message_count=int(f["message_count"])))
            if not files:   # versions < 5 have only relative_file_paths and totals
                paths = info.get("relative_file_paths") or []
                for i, p in enumerate(paths):
                    files.append(FileInfo(
                        path=str(p),
                        starting_time_ns=int(info["starting_time"]["nanoseconds_since_epoch"]),
                        duration_ns=int(info["duration"]["nanoseconds"]),
                        message_count=int(info["message_count"]) if i == 0 else 0))
            return cls(
                topics=topics, files=files,
                storage_identifier=str(info.get("storage_identifier", "")),
                version=version,
                compression_format=str(info.get("compression_format", "") or ""),
                compression_mode=str(info.get("compression_mode", "") or ""),
                custom_data={str(k): str(v) for k, v in (info.get("custom_data") or {}).items()},
                ros_distro=str(info.get("ros_distro", "") or ""))
        except (KeyError, TypeError, ValueError) as err:
            raise MetadataError(f"not a rosbag2 metadata.yaml: {err!r}") from None

    @classmethod
    def load(cls, bag_dir: str | os.PathLike) -> "BagMetadata":
        path = Path(bag_dir) / "metadata.yaml"
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as err:
            raise MetadataError(f"{path}: {err.strerror or err}") from None
        except UnicodeDecodeError as err:
            raise MetadataError(f"{path}: not UTF-8 text (byte offset {err.start})") from None
        try:
            data = yaml.safe_load(text)
        except (yaml.YAMLError, RecursionError) as err:
            mark = getattr(err, "problem_mark", None)
            raise MetadataError(f"{path}: not YAML" + (f" (line {mark.line + 1})" if mark
                                                       else "")) from None
        try:
            return cls.from_dict(data)
        except MetadataError as err:
            raise MetadataError(f"{path}: {err}") from None
