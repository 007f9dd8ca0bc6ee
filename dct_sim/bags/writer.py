"""Write a rosbag2 bag directory ``<dir>/metadata.yaml`` + ``<dir>/<name>_0.mcap``.

The MCAP file follows the rosbag2 storage plugin's conventions: profile ``ros2``, one
``ros2msg`` schema per type with the full definition text, channels with ``cdr`` encoding and
metadata ``offered_qos_profiles`` (YAML string) and ``topic_type_hash`` (RIHS01), chunked and
compressed (zstd by default, or lz4, or none), message indexes, summary with statistics,
chunk indexes and summary offsets, and a ``rosbag2`` metadata record holding the same text as
``metadata.yaml``.

Crash safety: the writer decides chunk boundaries itself (by size, and by age so that a slow
run does not hold data in memory for long) and writes each completed chunk straight to the
file descriptor (no user-space buffer), so after SIGKILL a streaming MCAP reader yields every
completed chunk. ``metadata.yaml`` is written when the bag opens and rewritten (atomically, at
most every ``metadata_period_s``) with the counts of the messages on disk, so after a crash it
may count fewer messages than the file holds, never more; :meth:`BagWriter.close` writes the
summary and the final ``metadata.yaml``.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, IndexType, Writer

from dct_sim import __version__
from dct_sim.bags import msgdefs
from dct_sim.bags.metadata import BagMetadata, FileInfo, TopicInfo, qos_yaml_string
from dct_sim.topics import QosSpec

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
DEFAULT_CHUNK_SIZE = 1024 * 1024
# message record overhead inside a chunk: opcode(1)+length(8)+channel(2)+sequence(4)+2 times(16)
_RECORD_OVERHEAD = 31


class BagError(Exception):
    """The bag cannot be created or written (path exists, disk error, bad topic)."""


class _DirectFile:
    """A write-only file with no user-space buffering: every write reaches the kernel."""

    def __init__(self, path: Path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


@dataclass
class _Channel:
    id: int
    topic: TopicInfo
    durable: int = 0        # messages on disk
    pending: int = 0        # messages in the open chunk
    first_ns: int | None = None
    last_ns: int | None = None


class BagWriter:
    """Append serialized messages to a new rosbag2 MCAP bag.

    ``bag_dir`` must not exist yet (or be an empty directory); its last component names the
    storage file ``<name>_0.mcap``, as rosbag2 does.
    """

    def __init__(self, bag_dir: str | os.PathLike, compression: str = "zstd",
                 chunk_size: int = DEFAULT_CHUNK_SIZE, max_chunk_age_s: float = 1.0,
                 custom_data: dict[str, str] | None = None, metadata_period_s: float = 0.5):
        if compression not in COMPRESSIONS:
            raise BagError(f"compression must be one of {', '.join(COMPRESSIONS)}, "
                           f"not {compression!r}")
        self.path = Path(bag_dir)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f"{self.path} already exists; choose a new bag name")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise BagError(f"cannot create {self.path}: {err.strerror}") from None
        self.file_name = f"{self.path.name}_0.mcap"
        self.file_path = self.path / self.file_name
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.max_chunk_age_s = float(max_chunk_age_s)
        self._custom = {"writer": f"dct_sim {__version__}",
                        "mcap_chunk_compression": compression, **(custom_data or {})}
        self._file = _DirectFile(self.file_path)
        self._mcap = Writer(
            self._file,
            chunk_size=1 << 62,            # chunk boundaries are ours (see _flush_chunk)
            compression=COMPRESSIONS[compression],
            index_types=IndexType.ALL,
            repeat_channels=True, repeat_schemas=True,
            use_chunking=True, use_statistics=True, use_summary_offsets=True,
            enable_crcs=True)
        self._mcap.start(profile="ros2", library=f"dct_sim/{__version__}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        self._by_id: dict[int, _Channel] = {}
        self._pending_bytes = 0
        self._chunk_opened = 0.0
        self.chunks_written = 0
        self.closed = False
        self.metadata_period_s = float(metadata_period_s)
        self._metadata_written = 0.0
        self._metadata_stale = False
        self._write_metadata()

    # -- topics -----------------------------------------------------------------------------
    def add_topic(self, topic: str, type_name: str, qos: list[QosSpec] | None = None,
                  definition: str | None = None, type_hash: str | None = None) -> int:
        """Register a topic (once); returns the channel id to pass to :meth:`write`."""
        if topic in self._channels:
            ch = self._channels[topic]
            if ch.topic.type != type_name:
                raise BagError(f"{topic} already registered with type {ch.topic.type}")
            return ch.id
        if definition is None:
            try:
                definition = msgdefs.full_definition(type_name)
            except msgdefs.DefinitionNotFound as err:
                raise BagError(str(err)) from None
        if type_hash is None:
            type_hash = msgdefs.type_hash(type_name)
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            schema_id = self._mcap.register_schema(type_name, "ros2msg", definition.encode())
            self._schemas[type_name] = schema_id
        qos = list(qos or [])
        meta = {"offered_qos_profiles": qos_yaml_string(qos)}
        if type_hash:
            meta["topic_type_hash"] = type_hash
        cid = self._mcap.register_channel(topic, "cdr", schema_id, meta)
        info = TopicInfo(name=topic, type=type_name, offered_qos_profiles=qos,
                         type_description_hash=type_hash or "")
        ch = _Channel(cid, info)
        self._channels[topic] = ch
        self._by_id[cid] = ch
        return cid

    def channel_id(self, topic: str) -> int | None:
        ch = self._channels.get(topic)
        return ch.id if ch else None

    # -- messages ---------------------------------------------------------------------------
    def write(self, channel_id: int, log_time_ns: int, data: bytes,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Append one serialized message. Flushes a chunk when it is full."""
        ch = self._by_id[channel_id]
        if self._pending_bytes == 0:
            self._chunk_opened = time.monotonic()
        self._mcap.add_message(channel_id, log_time_ns, data,
                               log_time_ns if publish_time_ns is None else publish_time_ns,
                               sequence & 0xFFFFFFFF)
        ch.pending += 1
        if ch.first_ns is None or log_time_ns < ch.first_ns:
            ch.first_ns = log_time_ns
        if ch.last_ns is None or log_time_ns > ch.last_ns:
            ch.last_ns = log_time_ns
        self._pending_bytes += len(data) + _RECORD_OVERHEAD
        if self._pending_bytes >= self.chunk_size:
            self._flush_chunk()

    def poll(self) -> bool:
        """Flush the open chunk if it is older than ``max_chunk_age_s``, and bring metadata.yaml
        up to date; call it periodically."""
        flushed = False
        if self._pending_bytes and time.monotonic() - self._chunk_opened >= self.max_chunk_age_s:
            self._flush_chunk()
            flushed = True
        if self._metadata_stale and (time.monotonic() - self._metadata_written
                                     >= self.metadata_period_s):
            self._write_metadata()
        return flushed

    def flush(self) -> None:
        """Write the open chunk now (e.g. at the end of a run or before a risky operation)."""
        if self._pending_bytes:
            self._flush_chunk()

    def _flush_chunk(self) -> None:
        self._mcap.flush()
        self._pending_bytes = 0
        self.chunks_written += 1
        for ch in self._channels.values():
            ch.durable += ch.pending
            ch.pending = 0
        self._metadata_stale = True
        if time.monotonic() - self._metadata_written >= self.metadata_period_s:
            self._write_metadata()

    # -- counts and metadata ----------------------------------------------------------------
    def counts(self) -> dict[str, int]:
        """Messages written per topic (on disk or in the open chunk)."""
        return {t: ch.durable + ch.pending for t, ch in self._channels.items()}

    def metadata(self, durable_only: bool = False) -> BagMetadata:
        topics = []
        total = 0
        first = None
        last = None
        for ch in self._channels.values():
            n = ch.durable if durable_only else ch.durable + ch.pending
            t = TopicInfo(**{**ch.topic.__dict__, "message_count": n})
            topics.append(t)
            total += n
            if n and ch.first_ns is not None:
                first = ch.first_ns if first is None else min(first, ch.first_ns)
                last = ch.last_ns if last is None else max(last, ch.last_ns)
        custom = dict(self._custom)
        if not self.closed:
            custom["recording"] = "in progress: counts are those of the completed chunks"
        f = FileInfo(self.file_name, first or 0, (last - first) if total else 0, total)
        return BagMetadata(topics=topics, files=[f], custom_data=custom)

    def _write_metadata(self) -> None:
        # while recording, counts are those of the messages on disk (durable); at most every
        # metadata_period_s, without fsync (see BagMetadata.write)
        self.metadata(durable_only=True).write(self.path, sync=False)
        self._metadata_written = time.monotonic()
        self._metadata_stale = False

    def close(self) -> BagMetadata:
        """Write the last chunk, the summary and the final metadata.yaml."""
        if self.closed:
            return self.metadata()
        self._mcap.flush()
        for ch in self._channels.values():
            ch.durable += ch.pending
            ch.pending = 0
        self._pending_bytes = 0
        self.closed = True
        meta = self.metadata()
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": _inner_yaml(meta)})
        self._mcap.finish()
        self._file.fsync()
        self._file.close()
        meta.write(self.path)
        return meta

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _inner_yaml(meta: BagMetadata) -> str:
    import yaml
    return yaml.safe_dump(meta.to_dict()["rosbag2_bagfile_information"],
                          default_flow_style=False, sort_keys=False).rstrip("\n")
