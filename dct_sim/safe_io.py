"""Bounded reading of user-named input files and early checks of user-named output files.

ROS-free, no dct_sim imports. Every function raises :class:`InputFileError` with one line
(``str(err)``) that names the file and what is wrong; callers turn it into their own error
type (``ConfigError``, ``UserError``), exit code 2.

* :func:`read_bounded_bytes` opens without blocking (a FIFO does not hang), refuses anything
  but a regular file (``/dev/zero``, a directory, a socket) before reading a byte, refuses a
  file larger than ``max_bytes`` from its size alone, and never reads more than
  ``max_bytes + 1`` bytes (a file that grows while it is read is refused too).
* :func:`decode_utf8` names the line and byte offset of the first invalid byte.
* :func:`check_output_file` checks, before anything runs, that a file can be created at a path
  (not a directory, parents creatable, a real probe write in the parent: ``os.access`` says yes
  to root and to read-only mounts); it creates missing parents, as ``--out`` does.
"""
from __future__ import annotations

import errno
import os
import stat
import tempfile
from pathlib import Path

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a named pipe (FIFO)"),
          (stat.S_ISSOCK, "a socket"))


class InputFileError(ValueError):
    """One line naming the file and the problem."""


def file_kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def read_bounded_bytes(path: str | os.PathLike, max_bytes: int) -> bytes:
    """The bytes of regular file ``path`` if it holds at most ``max_bytes`` (see module doc)."""
    p = os.fspath(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise InputFileError(f"{p}: no such file") from None
    except OSError as err:
        raise InputFileError(f"{p}: cannot open ({err.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputFileError(f"{p}: {file_kind(st.st_mode)}, not a regular file")
        if st.st_size > max_bytes:
            raise InputFileError(f"{p}: {st.st_size} bytes, more than the limit of "
                                 f"{max_bytes} bytes")
        chunks, total = [], 0
        while total <= max_bytes:
            try:
                b = os.read(fd, min(1 << 16, max_bytes + 1 - total))
            except OSError as err:
                raise InputFileError(f"{p}: cannot read ({err.strerror})") from None
            if not b:
                break
            chunks.append(b)
            total += len(b)
        if total > max_bytes:
            raise InputFileError(f"{p}: more than the limit of {max_bytes} bytes (it grew "
                                 "while being read)")
        return b"".join(chunks)
    finally:
        os.close(fd)


def decode_utf8(data: bytes, path: str | os.PathLike) -> str:
    """``data`` as UTF-8 text, or one line naming the line and offset of the first bad byte."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise InputFileError(f"{os.fspath(path)}: line {line}: not UTF-8 text (byte "
                             f"0x{data[err.start]:02x} at offset {err.start})") from None


def check_output_file(path: str | os.PathLike, option: str,
                      not_inside: str | os.PathLike | None = None,
                      create_parents: bool = True) -> Path:
    """Refuse an output file path that cannot be written, before anything runs (see module
    doc). ``option`` names it in the message (``--summary-json``); ``not_inside``: a directory
    the file must not be in (the bag being recorded); ``create_parents=False``: create
    nothing, probe the nearest existing ancestor instead. Returns the path."""
    p = Path(path)
    if not_inside is not None:
        outer = Path(not_inside).absolute()
        if p.absolute() == outer or outer in p.absolute().parents:
            raise InputFileError(f"{option} {p}: inside the bag directory {not_inside} "
                                 "(which the recorder creates); choose a path outside it")
    if p.is_dir():
        raise InputFileError(f"{option} {p}: is a directory (expected a file name)")
    if p.exists() and not p.is_file():
        raise InputFileError(f"{option} {p}: exists and is {file_kind(p.stat().st_mode)}")
    parent = p.absolute().parent
    if not create_parents:
        existing = parent
        while not existing.exists() and existing != existing.parent:
            existing = existing.parent
        if not existing.is_dir():
            raise InputFileError(f"{option} {p}: cannot create the directory {parent} "
                                 f"({os.strerror(errno.ENOTDIR)}: {existing})")
        parent = existing
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputFileError(f"{option} {p}: cannot create the directory {parent} "
                             f"({err.strerror})") from None
    try:
        if p.exists():
            with open(p, "ab"):         # writable, and its content untouched
                pass
        else:
            with tempfile.TemporaryFile(dir=parent):
                pass
    except OSError as err:
        where = p if p.exists() else parent
        reason = err.strerror or errno.errorcode.get(err.errno or 0, str(err))
        raise InputFileError(f"{option} {p}: cannot write {'it' if where == p else 'in ' + str(where)} "
                             f"({reason})") from None
    return p
