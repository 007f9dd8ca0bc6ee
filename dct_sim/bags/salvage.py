"""What a bag that was cut short still holds, and saying so in its metadata.yaml.

A recorder that is killed, hangs or runs out of disk leaves an MCAP file without a footer and a
metadata.yaml that says "recording: in progress". :func:`inspect_cut_short` reads the file
record by record (every completed chunk, CRCs checked, up to the first damaged or missing byte)
and counts what can be recovered; :func:`mark_cut_short` writes that into metadata.yaml
(``custom_data``: ``recording: cut short (<why>)`` for a file that was never finalized, or
``run: cut short (<why>)`` for a finalized file of a run that did not end normally;
``recoverable_messages``, ``last_complete_step``, ``run_id``), so that the bag never claims to
be more complete than it is. ROS-free.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from dct_sim import topics as T
from dct_sim.bags import cdr

DATA_TOPICS = T.LOCKSTEP_DATA_TOPICS


@dataclass
class Salvage:
    messages: int                 # recoverable messages (in completed, intact chunks)
    per_topic: dict
    run_id: int | None            # the last run in the file
    last_complete_step: int | None  # of that run: every data topic present up to it
    stopped_at: str               # why reading stopped ("end of file", or what was damaged)


def inspect_cut_short(bag_dir: str | os.PathLike) -> Salvage:
    """Count what a bag's MCAP file still holds, reading it as a stream."""
    from mcap.stream_reader import StreamReader
    from mcap.records import Channel, Message
    bag = Path(bag_dir)
    files = sorted(bag.glob("*.mcap"))
    per_topic: dict[str, int] = {}
    steps: dict[int, dict[int, set]] = {}
    runs: list[int] = []
    channels: dict[int, str] = {}
    count = 0
    stopped = "end of file"
    for path in files:
        with open(path, "rb") as fh:
            try:
                for record in StreamReader(fh, skip_magic=False, emit_chunks=False,
                                           validate_crcs=True).records:
                    if isinstance(record, Channel):
                        channels[record.id] = record.topic
                    elif isinstance(record, Message):
                        topic = channels.get(record.channel_id, "?")
                        per_topic[topic] = per_topic.get(topic, 0) + 1
                        count += 1
                        if topic in DATA_TOPICS:
                            try:
                                p = cdr.stamped_prefix(record.data)
                            except cdr.CdrError:
                                continue
                            if p.run_id == 0:      # no run: a free-running/ROS-style TCU's
                                continue           # commands (run_id 0)
                            if p.run_id not in steps:
                                steps[p.run_id] = {}
                                runs.append(p.run_id)
                            steps[p.run_id].setdefault(p.step, set()).add(topic)
            except Exception as err:   # noqa: BLE001 - a cut or damaged file ends the stream
                stopped = f"{path.name}: {type(err).__name__}: {str(err)[:120] or 'truncated'}"
    run = runs[-1] if runs else None
    last = None
    if run is not None:
        by_step = steps[run]
        wanted = {t for s in by_step.values() for t in s}
        k = 0
        while k in by_step and by_step[k] >= wanted:
            last = k
            k += 1
    return Salvage(count, per_topic, run, last, stopped)


def mark_cut_short(bag_dir: str | os.PathLike, why: str, finalized: bool = False) -> Salvage:
    """Write what :func:`inspect_cut_short` finds into the bag's metadata.yaml; return it.
    ``finalized``: the file itself is complete (the recorder closed it) and only the run was cut
    short: then ``run: cut short (...)``; else ``recording: cut short (...)``."""
    from dct_sim.bags.metadata import BagMetadata
    bag = Path(bag_dir)
    found = inspect_cut_short(bag)
    meta_path = bag / "metadata.yaml"
    try:
        meta = BagMetadata.load(bag)
    except Exception:   # noqa: BLE001 - no usable metadata: write a minimal one below
        meta = None
    custom = {
        ("run" if finalized else "recording"):
            f"cut short ({why})" + ("" if finalized else "; the counts are the recoverable messages"),
        "recoverable_messages": str(found.messages),
        "last_complete_step": "none" if found.last_complete_step is None
        else str(found.last_complete_step),
        "run_id": "none" if found.run_id is None else str(found.run_id),
        "read_until": found.stopped_at,
    }
    if meta is not None:
        meta.custom_data = {**(meta.custom_data or {}), **custom}
        for t in meta.topics:
            t.message_count = found.per_topic.get(t.name, 0)
        for f in meta.files:
            f.message_count = found.messages
        try:
            meta.write(bag)
        except OSError:
            pass                        # no space even for that: the old file stays
    else:
        try:
            import yaml
            meta_path.write_text(yaml.safe_dump({"rosbag2_bagfile_information": {
                "version": 9, "storage_identifier": "mcap", "custom_data": custom}}))
        except OSError:
            pass
    return found


def describe(found: Salvage) -> str:
    step = "no complete step" if found.last_complete_step is None else \
        f"last complete step {found.last_complete_step}"
    return f"cut short: {found.messages} recoverable messages, {step}"
