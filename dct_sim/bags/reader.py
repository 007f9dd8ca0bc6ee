"""Read rosbag2 MCAP bags: ours, and those of other rosbag2 tools (ros2 bag, rosbags, ...).

:class:`BagReader` accepts a bag directory (with or without ``metadata.yaml``) or a single
``.mcap`` file. Messages are read with the ``mcap`` library's streaming reader, in file order,
so a file that was cut short (recorder killed) still yields every complete chunk; the reader
then sets :attr:`BagReader.truncated`. :meth:`BagReader.decoded` decodes with
``mcap_ros2`` from the schemas stored in the file (no ROS installation needed).
"""
from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from dct_sim.bags.metadata import BagMetadata, MetadataError, parse_qos
from dct_sim.topics import QosSpec


class BagReadError(Exception):
    """Not a bag, or a bag this reader cannot read (one-line message for the user)."""


@dataclass
class TopicRecord:
    name: str
    type: str
    message_encoding: str
    schema_encoding: str
    schema_text: str
    offered_qos_profiles: list[QosSpec] = field(default_factory=list)
    type_hash: str = ""


@dataclass
class BagMessage:
    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


class BagReader:
    def __init__(self, path: str | os.PathLike):
        p = Path(path)
        if not p.exists():
            raise BagReadError(f"{p}: no such bag")
        self.metadata: BagMetadata | None = None
        if p.is_dir():
            self.path = p
            if (p / "metadata.yaml").exists():
                try:
                    self.metadata = BagMetadata.load(p)
                except MetadataError as err:
                    raise BagReadError(str(err)) from None
                if self.metadata.storage_identifier not in ("mcap", ""):
                    raise BagReadError(
                        f"{p}: storage {self.metadata.storage_identifier!r} is not supported "
                        "(only mcap)")
                files = [p / Path(f.path).name for f in self.metadata.files]
            else:
                files = sorted(p.glob("*.mcap"))
            if not files:
                raise BagReadError(f"{p}: no .mcap file in the bag")
        else:
            self.path = p.parent
            files = [p]
        missing = [f for f in files if not f.is_file()]
        if missing:
            raise BagReadError(f"{missing[0]}: listed in metadata.yaml but missing")
        self.files: list[Path] = files
        self.truncated = False
        self.truncation_reason = ""
        self._topics: dict[str, TopicRecord] | None = None

    # -- topics -----------------------------------------------------------------------------
    def topics(self) -> dict[str, TopicRecord]:
        """Topics with their types, QoS and schemas (read from the MCAP records)."""
        if self._topics is None:
            self._topics = {}
            for _ in self._records(want_messages=False):
                pass
        return self._topics

    def _records(self, want_messages: bool = True, topics: set[str] | None = None
                 ) -> Iterator[tuple[Channel, Schema | None, Message]]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        collect = self._topics if self._topics is not None else {}
        for path in self.files:
            with open(path, "rb") as fh:
                reader = StreamReader(fh, emit_chunks=False)
                try:
                    for rec in reader.records:
                        if isinstance(rec, Schema):
                            schemas[rec.id] = rec
                        elif isinstance(rec, Channel):
                            channels[rec.id] = rec
                            if rec.topic not in collect:
                                sch = schemas.get(rec.schema_id)
                                collect[rec.topic] = TopicRecord(
                                    name=rec.topic,
                                    type=sch.name if sch else "",
                                    message_encoding=rec.message_encoding,
                                    schema_encoding=sch.encoding if sch else "",
                                    schema_text=sch.data.decode("utf-8", "replace") if sch else "",
                                    offered_qos_profiles=_safe_qos(
                                        rec.metadata.get("offered_qos_profiles", "")),
                                    type_hash=rec.metadata.get("topic_type_hash", ""))
                        elif isinstance(rec, Message):
                            if not want_messages:
                                continue
                            ch = channels.get(rec.channel_id)
                            if ch is None:
                                continue
                            if topics is not None and ch.topic not in topics:
                                continue
                            yield ch, schemas.get(ch.schema_id), rec
                except (McapError, EOFError, ValueError, OSError, struct.error) as err:
                    # a file cut short by a crash: everything before the cut has been yielded
                    self.truncated = True
                    self.truncation_reason = f"{path.name}: {err}"
        self._topics = collect

    # -- messages ---------------------------------------------------------------------------
    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Serialized messages in file order."""
        want = set(topics) if topics is not None else None
        for ch, sch, msg in self._records(True, want):
            yield BagMessage(ch.topic, sch.name if sch else "", msg.log_time, msg.publish_time,
                             msg.sequence, msg.data)

    def decoded(self, topics: Iterable[str] | None = None) -> Iterator[tuple[BagMessage, object]]:
        """(message, decoded object) pairs, decoded with mcap_ros2 from the stored schemas."""
        from mcap_ros2.decoder import DecoderFactory
        factory = DecoderFactory()
        decoders: dict[int, object] = {}
        want = set(topics) if topics is not None else None
        for ch, sch, msg in self._records(True, want):
            dec = decoders.get(ch.id)
            if dec is None:
                dec = factory.decoder_for(ch.message_encoding, sch)
                if dec is None:
                    raise BagReadError(
                        f"cannot decode {ch.topic}: encoding {ch.message_encoding!r}, "
                        f"schema {sch.encoding if sch else None!r}")
                decoders[ch.id] = dec
            yield (BagMessage(ch.topic, sch.name if sch else "", msg.log_time, msg.publish_time,
                              msg.sequence, msg.data), dec(msg.data))

    def count(self, topics: Iterable[str] | None = None) -> dict[str, int]:
        """Messages per topic, counted by reading the file(s)."""
        out: dict[str, int] = {}
        for m in self.messages(topics):
            out[m.topic] = out.get(m.topic, 0) + 1
        return out


def _safe_qos(text: str) -> list[QosSpec]:
    try:
        return parse_qos(text)
    except MetadataError:
        return []
