"""Ways to damage a bag, for test_bag_corruption.py (no tests here). Each takes a pristine bag
directory and writes a damaged copy; the mcap library locates the records to hit."""
from __future__ import annotations

import shutil
from pathlib import Path

from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Channel, Message, Schema
from mcap.writer import Writer


def copy_bag(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return next(dst.glob("*.mcap"))


def chunk_spans(mcap: Path) -> list[tuple[int, int, int]]:
    """(start offset, length, offset of the compressed data) of every chunk."""
    with open(mcap, "rb") as fh:
        summary = make_reader(fh).get_summary()
    out = []
    for ci in summary.chunk_indexes:
        header = 1 + 8 + 8 + 8 + 8 + 4 + 4 + len(ci.compression) + 8
        out.append((ci.chunk_start_offset, ci.chunk_length, ci.chunk_start_offset + header))
    return out


def flip_bits(path: Path, offset: int, count: int = 3) -> None:
    with open(path, "r+b") as fh:
        for i in range(count):
            fh.seek(offset + 7 * i)
            b = fh.read(1)
            fh.seek(offset + 7 * i)
            fh.write(bytes([b[0] ^ 0x10]))


def overwrite(path: Path, offset: int, data: bytes) -> None:
    with open(path, "r+b") as fh:
        fh.seek(offset)
        fh.write(data)


def rewrite(src_mcap: Path, dst_mcap: Path, schema_edit=None, channel_type: dict | None = None,
            profile: str = "ros2") -> None:
    """Copy an MCAP file record by record with a valid structure and valid CRCs, but with
    ``schema_edit(name, data) -> (name, data)`` applied to every schema, and the topics of
    ``channel_type`` (topic -> type name of another schema in the file) pointed at that
    schema: content that is wrong while every CRC is right."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    with open(src_mcap, "rb") as fh:
        for rec in StreamReader(fh).records:
            if isinstance(rec, Schema):
                schemas.setdefault(rec.id, rec)
            elif isinstance(rec, Channel):
                channels.setdefault(rec.id, rec)
            elif isinstance(rec, Message):
                messages.append(rec)
    with open(dst_mcap, "wb") as out:
        w = Writer(out)
        w.start(profile=profile, library="test")
        new_schema: dict[int, int] = {}
        by_name: dict[str, int] = {}
        for sid, s in schemas.items():
            name, data = (schema_edit(s.name, s.data) if schema_edit else (s.name, s.data))
            new_schema[sid] = w.register_schema(name, s.encoding, data)
            by_name[s.name] = new_schema[sid]
        new_channel: dict[int, int] = {}
        for cid, c in channels.items():
            sid = new_schema[c.schema_id]
            if channel_type and c.topic in channel_type:
                sid = by_name[channel_type[c.topic]]
            new_channel[cid] = w.register_channel(c.topic, c.message_encoding, sid, c.metadata)
        for m in messages:
            w.add_message(new_channel[m.channel_id], m.log_time, m.data, m.publish_time,
                          m.sequence)
        w.finish()
