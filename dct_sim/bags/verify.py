"""The verifying bag reader: every analysis command opens its bags through :func:`open_bag`.

``open_bag(path, allow_partial=False)`` verifies a bag before a single message is used and
returns a :class:`~dct_sim.bags.reader.BagReader` limited to what was verified:

* ``metadata.yaml`` (when present): a regular file of at most 16 MiB, UTF-8, YAML, the rosbag2
  layout, storage ``mcap``, every listed file present; when the file is complete, its message
  count must equal the file's;
* each ``.mcap`` file: a regular file, the MCAP magic, profile ``ros2``; every record parsed
  (no record may claim more bytes than the file has); every chunk's CRC (``uncompressed_crc``,
  after decompressing it; the ``mcap`` library's ``validate_crcs``), the data-section CRC
  (DataEnd) and the summary-section CRC (Footer); the footer present (else the file was cut
  short); the summary's message count equal to the messages read;
* schemas: encoding ``ros2msg``, parsed by ``mcap_ros2`` into a decoder; channels: encoding
  ``cdr``, a known schema, and on the topics dct_sim knows (``dct_sim.topics.TOPIC_TYPES``)
  that topic's type; the first message of every channel decodes with its schema.

Problems come in two kinds. *Damage* (a bad CRC, undecompressable or unparsable chunk data, a
file cut short, a summary that disagrees, broken metadata.yaml): refused with
:class:`BagCorruptError`, one line naming the file and what is wrong; with
``allow_partial=True`` the bag is read up to the first damage instead (every chunk before it
verified, everything from it on skipped; a broken metadata.yaml is ignored and the .mcap files
of the directory read) and one warning line says exactly what was skipped: chunks, messages,
and the last complete lockstep step (a step with all four of PlantState, EngineOutput,
ActuatorOutput, ActuatorCommand). *Foreign* content (not MCAP, not ROS 2, a wrong type on a
known topic, a schema that cannot be parsed, messages that do not decode): always refused,
``--allow-partial`` cannot make sense of it.

Use from a command (``fft``, ``plot``, ``replay``; ``summary`` should do the same)::

    from dct_sim.bags.verify import BagCorruptError, open_bag
    reader = open_bag(args.bag, allow_partial=args.allow_partial)   # BagReader
    # or: series_from_bag(args.bag, verify=True, allow_partial=args.allow_partial)

and add ``--allow-partial`` with :func:`add_allow_partial_argument`. ``BagCorruptError`` is a
``BagReadError``, so code that already turns ``BagReadError`` into one line keeps doing so.
Results are cached per process (path, size, mtime), so a bag read twice is verified and
warned about once. ROS-free.
"""
from __future__ import annotations

import contextlib
import io
import os
import stat
import struct
import sys
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from dct_sim.bags.reader import BagCorruptError, BagReadError, BagReader

MAX_METADATA_BYTES = 16 << 20
MAX_CHUNK_UNCOMPRESSED_BYTES = 256 << 20        # a chunk claiming more is damaged (rosbag2: ~1 MB)
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4               # opcode, length, 2 offsets, crc
_MAGIC = b"\x89MCAP0\r\n"
ALLOW_PARTIAL_HELP = ("analyse a damaged or cut-short bag up to its first damage, with a "
                      "warning saying what was skipped (default: refuse it)")


def add_allow_partial_argument(parser) -> None:
    parser.add_argument("--allow-partial", action="store_true", help=ALLOW_PARTIAL_HELP)


@dataclass
class FileCheck:
    path: Path
    size: int = 0
    good_until: int = 0              # bytes verified from the start (reading stops there)
    complete: bool = False           # footer and end magic read
    chunks_ok: int = 0
    chunks_total: int | None = None  # from the summary's chunk index, when readable
    messages_ok: int = 0
    messages_total: int | None = None  # from the summary's statistics, when readable
    damage: str | None = None        # first damage (one line, without the file name)
    data_complete: bool = False      # DataEnd read before the damage: no chunk skipped


@dataclass
class BagCheck:
    path: Path
    files: list[FileCheck] = field(default_factory=list)
    damage: list[str] = field(default_factory=list)     # "file: problem" lines
    foreign: list[str] = field(default_factory=list)
    metadata_problem: str | None = None
    metadata_count: int | None = None
    steps: dict[int, dict[str, set[int]]] = field(default_factory=dict)   # run -> topic -> steps
    stamps: dict[tuple[int, int], int] = field(default_factory=dict)      # (run, step) -> ns

    @property
    def ok(self) -> bool:
        return not self.damage and not self.foreign

    def last_complete_step(self) -> tuple[int, int, float | None] | None:
        """(run id, last step k with steps 0..k complete on all four topics, t_k in s) of
        the run with the most complete steps; None if no step is complete."""
        from dct_sim.topics import LOCKSTEP_DATA_TOPICS as _TOPICS
        best = None
        for run, per_topic in self.steps.items():
            n = 0
            while all(n in per_topic.get(t, ()) for t in _TOPICS):
                n += 1
            if n and (best is None or n > best[1] + 1):
                stamp = self.stamps.get((run, n - 1))
                best = (run, n - 1, None if stamp is None else stamp * 1e-9)
        return best

    def refusal(self) -> str:
        """The one line of a refused bag."""
        first = (self.foreign or self.damage)[0]
        more = len(self.foreign) + len(self.damage) - 1
        line = first + (f" (and {more} more problem{'s' if more > 1 else ''})" if more else "")
        if not self.foreign:
            line += "; refused (--allow-partial analyses " + self._kept() + ")"
        else:
            line += "; not a bag dct_sim can analyse"
        return line

    def _kept(self) -> str:
        ok = sum(f.messages_ok for f in self.files)
        last = self.last_complete_step()
        tail = (f", last complete step {last[1]}" + (f" at t = {last[2]:.4f} s" if last[2]
                                                    is not None else "")
                if last else ", no complete step")
        return f"the {ok} verified messages before the damage{tail}"

    def warning(self) -> str:
        """The one warning line of a bag analysed with ``allow_partial``."""
        parts = [self.path.as_posix() + ": analysing part of the bag only"]
        if self.metadata_problem:
            parts.append(f"metadata.yaml ignored ({self.metadata_problem})")
        for f in self.files:
            if f.damage is None:
                continue
            skipped_chunks = ("an unknown number of (no summary)" if f.chunks_total is None
                              else str(max(f.chunks_total - f.chunks_ok, 0)))
            if f.messages_total is not None:
                skipped_msgs = f"{max(f.messages_total - f.messages_ok, 0)} message(s) (per " \
                               "the summary)"
            elif self.metadata_count is not None and len(self.files) == 1:
                skipped_msgs = (f"{max(self.metadata_count - f.messages_ok, 0)} message(s) "
                                "(per metadata.yaml)")
            else:
                skipped_msgs = "an unknown number of messages"
            if f.data_complete or f.good_until >= f.size:
                parts.append(f"{f.path.name}: {f.damage}; every chunk verified, nothing skipped")
            else:
                parts.append(f"{f.path.name}: {f.damage}; skipped from byte {f.good_until} of "
                             f"{f.size}: {skipped_chunks} chunk(s), {skipped_msgs}")
        parts.append("kept " + self._kept().replace(" before the damage", ""))
        return "; ".join(parts)


# ------------------------------------------------------------------------------ checking

def _regular(path: Path) -> str | None:
    try:
        st = os.stat(path)
    except OSError as err:
        return f"cannot read ({err.strerror})"
    if not stat.S_ISREG(st.st_mode):
        from dct_sim.safe_io import file_kind
        return f"{file_kind(st.st_mode)}, not a bag file"
    return None


def _load_metadata(bag_dir: Path):
    from dct_sim.bags.metadata import BagMetadata
    from dct_sim.safe_io import InputFileError, decode_utf8, read_bounded_bytes
    import yaml
    path = bag_dir / "metadata.yaml"
    try:
        text = decode_utf8(read_bounded_bytes(path, MAX_METADATA_BYTES), path)
    except InputFileError as err:
        raise ValueError(str(err).replace(f"{path}: ", "", 1)) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        raise ValueError(f"not YAML ({getattr(err, 'problem', None) or 'syntax error'}"
                         + (f" at line {mark.line + 1}" if mark else "") + ")") from None
    except RecursionError:
        raise ValueError("not YAML (nested too deeply)") from None
    if not isinstance(data, dict) or not isinstance(data.get("rosbag2_bagfile_information"),
                                                    dict):
        raise ValueError("not a rosbag2 metadata.yaml (no rosbag2_bagfile_information mapping)")
    info = data["rosbag2_bagfile_information"]
    declared = info.get("message_count")
    rel = info.get("relative_file_paths")
    try:
        meta = BagMetadata.from_dict(data)
        meta.declared_count = int(declared) if declared is not None else None
        meta.relative_paths = [str(r) for r in rel] if isinstance(rel, list) else None
    except Exception as err:                            # noqa: BLE001 - any shape of garbage
        raise ValueError(str(err).splitlines()[0][:200]) from None
    if meta.storage_identifier not in ("mcap", ""):
        raise ValueError(f"storage {meta.storage_identifier!r} is not supported (only mcap)")
    return meta


def _summary_crc_problem(fh, size: int) -> str | None:
    """The Footer's summary CRC against the bytes it covers (the StreamReader does not check
    it); None if fine or not present."""
    if size < len(_MAGIC) * 2 + _FOOTER_BYTES:
        return None
    fh.seek(size - len(_MAGIC) - _FOOTER_BYTES)
    tail = fh.read(_FOOTER_BYTES + len(_MAGIC))
    if tail[0] != 0x02 or tail[-len(_MAGIC):] != _MAGIC:
        return None
    summary_start, _offsets, crc = struct.unpack_from("<QQI", tail, 9)
    if crc == 0 or summary_start == 0 or summary_start > size:
        return None
    fh.seek(summary_start)
    covered = fh.read(size - len(_MAGIC) - 4 - summary_start)
    if zlib.crc32(covered) != crc:
        return "summary section: CRC mismatch (the summary is damaged)"
    return None


def _check_file(path: Path, check: BagCheck, decoders: dict) -> FileCheck:
    from mcap.records import (Channel, Chunk, DataEnd, Footer, Header, Message, MessageIndex,
                              Schema)
    from mcap.stream_reader import StreamReader, breakup_chunk, get_chunk_data_stream

    from dct_sim import topics as T
    from dct_sim.bags import cdr
    DATA_TOPICS = T.LOCKSTEP_DATA_TOPICS

    fc = FileCheck(path)
    name = path.as_posix()
    problem = _regular(path)
    if problem:
        check.foreign.append(f"{name}: {problem}")
        return fc
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    seen_first: set[int] = set()

    def foreign(text: str) -> None:
        if len(check.foreign) < 20:
            check.foreign.append(f"{name}: {text}")

    def channel_problem(ch: Channel) -> str | None:
        sch = schemas.get(ch.schema_id)
        if ch.message_encoding != "cdr":
            return f"topic {ch.topic}: message encoding {ch.message_encoding!r} (a ROS 2 bag has cdr)"
        if sch is None:
            return f"topic {ch.topic}: refers to schema {ch.schema_id}, which the file lacks"
        want = T.TOPIC_TYPES.get(ch.topic)
        if want is not None and sch.name != want:
            return (f"topic {ch.topic}: type {sch.name!r}, expected {want} (a wrong message "
                    "type on a dct_sim topic)")
        return None

    def schema_problem(sch: Schema) -> str | None:
        if sch.encoding != "ros2msg":
            return f"schema {sch.id} ({sch.name!r}): encoding {sch.encoding!r}, expected ros2msg"
        if (path, sch.id) not in decoders:
            from mcap_ros2.decoder import DecoderFactory
            try:                    # the vendored rosidl parser prints its errors: silenced
                with contextlib.redirect_stderr(io.StringIO()), \
                        contextlib.redirect_stdout(io.StringIO()):
                    decoders[(path, sch.id)] = DecoderFactory().decoder_for("cdr", sch)
            except Exception as err:                    # noqa: BLE001 - any parser failure
                return (f"schema {sch.id} ({sch.name!r}): the definition cannot be parsed "
                        f"({_short(err)})")
        return None

    with open(path, "rb") as fh:
        fc.size = os.fstat(fh.fileno()).st_size
        try:
            from mcap.reader import make_reader
            summary = make_reader(fh).get_summary()
        except Exception:                               # noqa: BLE001 - damaged summary
            summary = None
        if summary is not None:
            fc.chunks_total = len(summary.chunk_indexes)
            if summary.statistics is not None:
                fc.messages_total = summary.statistics.message_count
        fh.seek(0)
        reader = StreamReader(fh, emit_chunks=True, validate_crcs=True,
                              record_size_limit=max(fc.size, 1))
        records = iter(reader.records)
        data_ended = False
        last_chunk: dict = {}            # offset -> (channel, log time) of the last chunk
        while True:
            start = fh.tell()
            try:
                rec = next(records)
            except StopIteration:
                fc.good_until = fc.size
                break
            except Exception as err:                    # noqa: BLE001 - see the branches
                fc.good_until = start
                fc.damage = _record_problem(err, start, fc.size, data_ended)
                if fc.damage is None:
                    foreign("not an MCAP file (bad magic)")
                break
            if isinstance(rec, Header):
                if rec.profile not in ("ros2",):
                    foreign(f"MCAP profile {rec.profile!r}, not a ROS 2 bag (ros2)")
                    break
                continue
            if isinstance(rec, DataEnd):
                data_ended = fc.data_complete = True
                continue
            if isinstance(rec, Footer):
                fc.complete = True
                continue
            if isinstance(rec, MessageIndex):   # outside every CRC: checked against the chunk
                wrong = [e for e in rec.records
                         if last_chunk.get(e[1]) != (rec.channel_id, e[0])]
                n_chan = sum(1 for c, _t in last_chunk.values() if c == rec.channel_id)
                if wrong or len(rec.records) != n_chan:
                    fc.good_until, fc.damage = start, (
                        f"message index at byte {start} (after chunk {fc.chunks_ok}): "
                        f"{len(wrong) or abs(len(rec.records) - n_chan)} entr"
                        f"{'y' if (len(wrong) or abs(len(rec.records) - n_chan)) == 1 else 'ies'} "
                        "that match no message of the chunk (damaged)")
                    break
                fc.good_until = fh.tell()
                continue
            inner = [rec]
            if isinstance(rec, Chunk):
                if rec.uncompressed_size > MAX_CHUNK_UNCOMPRESSED_BYTES:
                    fc.good_until, fc.damage = start, (
                        f"chunk {fc.chunks_ok + 1} at byte {start}: claims "
                        f"{rec.uncompressed_size} uncompressed bytes (damaged)")
                    break
                try:
                    inner = breakup_chunk(rec, validate_crc=True)
                    raw = get_chunk_data_stream(rec)[0]._stream.getvalue()
                    last_chunk = _message_offsets(raw)
                    header = _chunk_header_problem(rec, len(raw), last_chunk)
                except Exception as err:                # noqa: BLE001
                    fc.good_until = start
                    what = ("CRC mismatch (its data is corrupted)"
                            if type(err).__name__ == "CRCValidationError" else
                            f"data cannot be decompressed or parsed ({_short(err)})")
                    fc.damage = f"chunk {fc.chunks_ok + 1} at byte {start}: {what}"
                    break
                if header:
                    fc.good_until = start
                    fc.damage = f"chunk {fc.chunks_ok + 1} at byte {start}: {header} (damaged)"
                    break
            bad = None
            for r in inner:
                if isinstance(r, Schema):
                    if r.id not in schemas:
                        schemas[r.id] = r
                        bad = bad or schema_problem(r)
                elif isinstance(r, Channel):
                    if r.id not in channels:
                        channels[r.id] = r
                        bad = bad or channel_problem(r)
                elif isinstance(r, Message):
                    ch = channels.get(r.channel_id)
                    if ch is None:
                        bad = bad or f"a message on channel {r.channel_id}, which the file lacks"
                        continue
                    if r.channel_id not in seen_first:
                        seen_first.add(r.channel_id)
                        dec = decoders.get((path, ch.schema_id))
                        try:
                            if dec is not None:
                                dec(r.data)
                        except Exception as err:        # noqa: BLE001
                            bad = bad or (f"topic {ch.topic}: its first message does not "
                                          f"decode with its schema ({_short(err)})")
                    fc.messages_ok += 1
                    if ch.topic in DATA_TOPICS:
                        try:
                            p = cdr.stamped_prefix(r.data)
                        except cdr.CdrError:
                            continue
                        check.steps.setdefault(p.run_id, {}).setdefault(ch.topic, set()).add(p.step)
                        if ch.topic == T.PLANT_STATE:
                            check.stamps[(p.run_id, p.step)] = p.stamp_ns
            if bad:
                foreign(bad)
            if isinstance(rec, Chunk):
                fc.chunks_ok += 1
            fc.good_until = fh.tell()
        if fc.damage is None and fc.complete:
            crc = _summary_crc_problem(fh, fc.size)
            if crc:
                fc.damage = crc
            elif fc.messages_total is not None and fc.messages_total != fc.messages_ok:
                fc.damage = (f"the summary counts {fc.messages_total} messages, the chunks hold "
                             f"{fc.messages_ok}")
        elif fc.damage is None and not check.foreign:
            fc.damage = f"cut short at byte {fc.size} (no footer: the recording did not finish)"
    if fc.damage:
        check.damage.append(f"{name}: {fc.damage}")
    return fc


def _message_offsets(raw: bytes) -> dict[int, tuple[int, int]]:
    """offset -> (channel id, log time) of every Message record in decompressed chunk data."""
    out = {}
    off, n = 0, len(raw)
    while off + 9 <= n:
        opcode = raw[off]
        (length,) = struct.unpack_from("<Q", raw, off + 1)
        if opcode == 0x05 and off + 9 + 14 <= n:       # Message: channel u16, seq u32, log u64
            channel, _seq, log_time = struct.unpack_from("<HIQ", raw, off + 9)
            out[off] = (channel, log_time)
        off += 9 + length
    return out


def _chunk_header_problem(chunk, size: int, messages: dict) -> str | None:
    """The chunk record's own fields (outside its CRC) against its data."""
    if chunk.uncompressed_size != size:
        return f"its header says {chunk.uncompressed_size} uncompressed bytes, the data has {size}"
    if messages:
        times = [t for _c, t in messages.values()]
        if (chunk.message_start_time, chunk.message_end_time) != (min(times), max(times)):
            return "its header's message times do not match its messages"
    return None


def _record_problem(err: Exception, start: int, size: int, data_ended: bool) -> str | None:
    """One line for a record that could not be read at ``start``; None: not MCAP at all."""
    kind = type(err).__name__
    if kind == "InvalidMagic":
        return None if start == 0 else f"bad end magic at byte {start} (damaged)"
    if kind == "CRCValidationError":
        return "data section: CRC mismatch (a record outside the chunks is damaged)"
    if kind in ("EndOfFile", "EOFError") or (isinstance(err, struct.error) and start < size):
        return (f"cut short at byte {size} (a record from byte {start} is incomplete"
                + (": the summary" if data_ended else ": the recording did not finish") + ")")
    if kind == "RecordLengthLimitExceeded":
        return f"record at byte {start} claims more bytes than the file has (damaged)"
    return f"unreadable record at byte {start} ({_short(err)})"


def _short(err: BaseException) -> str:
    text = (str(err).splitlines() or [""])[0]
    text = f"{type(err).__name__}: {text}" if text else type(err).__name__
    return text if len(text) <= 160 else text[:150] + "..."


def verify_bag(path: str | os.PathLike) -> BagCheck:
    """Check a bag directory or ``.mcap`` file (module doc); never raises for bad content."""
    p = Path(path)
    check = BagCheck(p)
    if not p.exists():
        check.foreign.append(f"{p.as_posix()}: no such bag")
        return check
    files: list[Path]
    if p.is_dir():
        files = sorted(p.glob("*.mcap"))
        if (p / "metadata.yaml").exists() or (p / "metadata.yaml").is_symlink():
            try:
                meta = _load_metadata(p)
            except ValueError as err:
                check.metadata_problem = str(err)
                check.damage.append(f"{(p / 'metadata.yaml').as_posix()}: {err}")
            else:
                listed = [p / Path(f.path).name for f in meta.files]
                for extra in (meta.relative_paths or []):     # what rosbag2 itself opens
                    if p / Path(extra).name not in listed:
                        listed.append(p / Path(extra).name)
                missing = [f for f in listed if not f.exists()]
                if missing:
                    check.damage.append(f"{missing[0].as_posix()}: listed in metadata.yaml "
                                        "but missing")
                files = [f for f in listed if f.exists()] or files
                check.metadata_count = meta.message_count
                if meta.declared_count not in (None, meta.message_count):
                    check.damage.append(f"{(p / 'metadata.yaml').as_posix()}: message_count "
                                        f"{meta.declared_count} is not the sum over its files "
                                        f"({meta.message_count}): it counts wrong")
        if not files:
            check.foreign.append(f"{p.as_posix()}: no .mcap file in the bag")
            return check
    else:
        files = [p]
    decoders: dict = {}
    for f in files:
        fc = _check_file(f, check, decoders)
        check.files.append(fc)
        if fc.damage is not None or check.foreign:
            break                       # later files would leave a gap: not read
    if (check.metadata_count is not None and len(check.files) == len(files)
            and all(f.complete and f.damage is None for f in check.files)):
        held = sum(f.messages_ok for f in check.files)
        if held != check.metadata_count:
            check.damage.append(f"{(p / 'metadata.yaml').as_posix()}: counts "
                                f"{check.metadata_count} messages, the files hold {held}")
    return check


_cache: dict[tuple, BagCheck] = {}
_warned: set[tuple] = set()


def _key(path: Path) -> tuple:
    parts = [str(path.resolve())]
    for q in ([path] + (sorted(path.iterdir()) if path.is_dir() else [])):
        try:
            st = q.stat()
            parts.append((q.name, st.st_size, st.st_mtime_ns))
        except OSError:
            parts.append((q.name, None))
    return tuple(parts)


def open_bag(path: str | os.PathLike, allow_partial: bool = False,
             warn: Callable[[str], None] | None = None) -> BagReader:
    """A :class:`BagReader` of a verified bag (module doc). Raises :class:`BagCorruptError`
    (one line) for a damaged bag unless ``allow_partial``, and for a foreign one always;
    with ``allow_partial`` warns once (``warn``, default: a ``dct-sim: warning:`` line on
    stderr) and reads only what was verified."""
    p = Path(path)
    try:
        key = _key(p)
    except OSError as err:
        raise BagCorruptError(f"{p}: cannot read ({err.strerror})") from None
    check = _cache.get(key)
    if check is None:
        check = _cache[key] = verify_bag(p)
    if check.foreign or (check.damage and not allow_partial):
        raise BagCorruptError(check.refusal())
    files = [f.path for f in check.files]
    limits = {f.path: f.good_until for f in check.files if f.damage is not None}
    if check.damage and key not in _warned:
        _warned.add(key)
        (warn or (lambda line: print(f"dct-sim: warning: {line}", file=sys.stderr)))(
            check.warning())
    try:
        reader = BagReader(p, files=files, byte_limits=limits, validate_crcs=True)
    except BagReadError as err:
        raise BagCorruptError(str(err)) from None
    reader.check = check
    return reader
