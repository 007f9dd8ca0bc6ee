"""Read rosbag2 MCAP bags: ours, and those of other rosbag2 tools (ros2 bag, rosbags, ...).

:class:`BagReader` accepts a bag directory (with or without ``metadata.yaml``) or a single
``.mcap`` file. Messages are read with the ``mcap`` library's streaming reader, in file order,
so a file that was cut short (recorder killed) still yields every complete chunk; the reader
then sets :attr:`BagReader.truncated`. :meth:`BagReader.decoded` decodes with
``mcap_ros2`` from the schemas stored in the file (no ROS installation needed).

This reader is lenient: it reads what it can (the recorder's own bookkeeping and ``dct-sim
run``'s summary of a bag it just recorded use it so). Analysis of a bag a user names goes
through :func:`dct_sim.bags.verify.open_bag`, which verifies CRCs, records, schemas and
metadata first and refuses a damaged bag in one line (or, with ``allow_partial``, limits this
reader to the verified part with ``byte_limits``).
"""
from __future__ import annotations

import contextlib
import io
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


class BagCorruptError(BagReadError):
    """A bag that is damaged, cut short or foreign (``dct_sim.bags.verify``): one line."""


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
    """``files``: read these instead of those metadata.yaml lists (metadata.yaml not read);
    ``byte_limits``: read each listed file only up to that offset (the verified part);
    ``validate_crcs``: check chunk CRCs while reading (a mismatch ends the file there, as a
    cut would: use :func:`dct_sim.bags.verify.open_bag` to be told)."""

    def __init__(self, path: str | os.PathLike, files: list[Path] | None = None,
                 byte_limits: dict[Path, int] | None = None, validate_crcs: bool = False):
        p = Path(path)
        if not p.exists():
            raise BagReadError(f"{p}: no such bag")
        self.metadata: BagMetadata | None = None
        self.byte_limits = dict(byte_limits or {})
        self.validate_crcs = validate_crcs
        self.check = None                   # the BagCheck when opened by verify.open_bag
        if files is not None:
            self.path = p if p.is_dir() else p.parent
            files = [Path(f) for f in files]
        elif p.is_dir():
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
            with open(path, "rb") as raw:
                limit = self.byte_limits.get(path)
                fh = io.BytesIO(raw.read(limit)) if limit is not None else raw
                reader = StreamReader(fh, emit_chunks=False, validate_crcs=self.validate_crcs)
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
                try:                    # (the vendored rosidl parser prints its errors)
                    with contextlib.redirect_stderr(io.StringIO()):
                        dec = factory.decoder_for(ch.message_encoding, sch)
                except Exception as err:        # noqa: BLE001 - a schema that does not parse
                    raise BagCorruptError(f"{self.path}: the schema of {ch.topic} cannot be "
                                          f"parsed ({type(err).__name__})") from None
                if dec is None:
                    raise BagReadError(
                        f"cannot decode {ch.topic}: encoding {ch.message_encoding!r}, "
                        f"schema {sch.encoding if sch else None!r}")
                decoders[ch.id] = dec
            try:
                obj = dec(msg.data)
            except Exception as err:            # noqa: BLE001 - garbage of any shape
                raise BagCorruptError(
                    f"{self.path}: a {ch.topic} message (log time {msg.log_time} ns, sequence "
                    f"{msg.sequence}) does not decode with its schema "
                    f"({type(err).__name__}: {str(err)[:120]})") from None
            yield (BagMessage(ch.topic, sch.name if sch else "", msg.log_time, msg.publish_time,
                              msg.sequence, msg.data), obj)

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
