"""Reading files that may be hostile: regular files only, bounded in size; bounded JSON.

Every reader of a file named by a user goes through here (configs and scenarios,
:mod:`walkerd.config`; force tables, :mod:`walkerd.sim.force`; tick recordings,
:mod:`walkerd.io.recorder`; CAN logs, :mod:`walkerd.tuning.logs`), so that each refuses the
same things the same way, with one line naming the file:

- anything but a regular file (a FIFO would block the reader forever, a device like
  ``/dev/zero`` never ends, a directory is not data): the file is opened without blocking
  (``O_NONBLOCK``, which opening a FIFO honours) and checked with ``fstat`` on the open
  descriptor, so there is no window between the check and the read;
- a file larger than its reader's bound (checked before reading, and again while reading,
  so a file that grows is cut at the bound, never read whole);
- bytes that are not UTF-8, for the text readers;
- a JSON text nested deeper than :data:`MAX_JSON_DEPTH` (checked before parsing: the
  decoder recurses, and 100 000 brackets are a ``RecursionError``).

This module imports only :mod:`walkerd.errors`, so :mod:`walkerd.config` may use it.
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from walkerd.errors import WalkerdError

KiB = 1 << 10
MiB = 1 << 20

MAX_YAML_BYTES = 1 * MiB
"""A config or scenario file: the shipped config is 6 KiB."""
MAX_CSV_BYTES = 32 * MiB
"""A force table: 150 s at 1 kHz of ``t,F`` rows is about 3 MiB."""
MAX_JSON_LINE_BYTES = 1 * MiB
"""One line of a tick recording: a tick is some 250 bytes, the header some 2 KiB."""
MAX_CAN_LOG_BYTES = 1024 * MiB
"""A CAN log (candump, ASC, BLF): an hour of the walker bus is about 100 MiB as candump."""
MAX_JSON_DEPTH = 32
"""Nesting of arrays and objects in one JSON text: a recording needs four."""


class FileError(WalkerdError, ValueError):
    """A file that is not read: missing, unreadable, not a regular file, too large, not
    UTF-8, or nested too deeply. ``str()`` is one line, ``PATH: PROBLEM``."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path, self.problem = str(path), problem
        super().__init__(f"{path}: {problem}")


_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def open_regular(path: str | Path, what: str, max_bytes: int | None = None) -> IO[bytes]:
    """``path`` opened for binary reading, if it is a regular file of at most ``max_bytes``
    bytes (``None``: any size); else :class:`FileError` naming ``what`` it should be."""
    flags = os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC
    try:
        fd = os.open(path, flags)
    except FileNotFoundError as exc:
        raise FileError(path, f"cannot read file: no such file (a {what} was expected)") from exc
    except OSError as exc:
        raise FileError(path, f"cannot read file: {exc.strerror or exc}") from exc
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise FileError(path, f"the {what} is {_kind(st.st_mode)}, not a regular file")
        if max_bytes is not None and st.st_size > max_bytes:
            raise FileError(path, _too_large(what, max_bytes, st.st_size))
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def _too_large(what: str, max_bytes: int, size: int | None = None) -> str:
    got = f"{size} bytes" if size is not None else "larger"
    return f"the {what} is too large ({got}; at most {max_bytes} bytes)"


def read_bounded_bytes(path: str | Path, max_bytes: int, what: str) -> bytes:
    """The content of the regular file ``path``, at most ``max_bytes`` bytes; else
    :class:`FileError` (``what``: the kind of file, for the message)."""
    with open_regular(path, what, max_bytes) as fh:
        try:
            data = fh.read(max_bytes + 1)
        except OSError as exc:
            raise FileError(path, f"cannot read file: {exc.strerror or exc}") from exc
    if len(data) > max_bytes:
        raise FileError(path, _too_large(what, max_bytes))
    return data


def decode_utf8(data: bytes, path: str | Path, what: str) -> str:
    """``data`` as UTF-8 text; :class:`FileError` at the first byte that is not."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FileError(path, f"the {what} is not UTF-8 text (byte {exc.start})") from exc


def read_bounded(path: str | Path, max_bytes: int, what: str) -> str:
    """The UTF-8 text of the regular file ``path``, at most ``max_bytes`` bytes; else
    :class:`FileError`."""
    return decode_utf8(read_bounded_bytes(path, max_bytes, what), path, what)


def bounded_lines(
    fh: IO[bytes], path: str | Path, what: str, max_line: int = MAX_JSON_LINE_BYTES
) -> Iterator[tuple[int, str]]:
    """``(line number from 1, text)`` of each line of ``fh``, each at most ``max_line``
    bytes and UTF-8; else :class:`FileError` naming the line."""
    n = 0
    while True:
        try:
            raw = fh.readline(max_line + 1)
        except OSError as exc:
            raise FileError(path, f"cannot read file: {exc.strerror or exc}") from exc
        if not raw:
            return
        n += 1
        if len(raw) > max_line:
            raise FileError(path, f"line {n}: longer than {max_line} bytes")
        yield n, decode_utf8(raw, path, f"{what} (line {n})")


_JSON_TOKEN = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"|[\[\]{}]')


def json_depth_exceeds(text: str, max_depth: int) -> bool:
    """Whether the JSON ``text`` nests arrays and objects deeper than ``max_depth`` (brackets
    inside strings do not count)."""
    if text.count("[") + text.count("{") <= max_depth:
        return False
    depth = 0
    for m in _JSON_TOKEN.finditer(text):
        tok = m.group()
        if tok in "[{":
            depth += 1
            if depth > max_depth:
                return True
        elif tok in "]}":
            depth -= 1
    return False


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def loads_json(
    text: str,
    path: str | Path,
    line: int | None = None,
    max_depth: int = MAX_JSON_DEPTH,
    *,
    strict: bool = False,
) -> Any:
    """One JSON text (line ``line`` of ``path``, for the message), nested at most
    ``max_depth`` deep; else :class:`FileError`. ``NaN`` and ``Infinity`` are read (a
    recording may hold them) unless ``strict`` (a file walkerd writes strict JSON to);
    output is strict (``allow_nan=False``)."""
    prefix = f"line {line}: " if line is not None else ""
    if json_depth_exceeds(text, max_depth):
        raise FileError(path, f"{prefix}JSON nested deeper than {max_depth}")
    try:
        return json.loads(text, parse_constant=_no_constant) if strict else json.loads(text)
    except ValueError as exc:  # JSONDecodeError, and the int digit limit
        raise FileError(path, f"{prefix}invalid JSON: {exc}") from exc


def null_nonfinite(obj: Any) -> Any:
    """``obj`` with every NaN or infinite float (numpy's too) replaced by ``None``, through
    mappings, lists and tuples: for values that may legitimately be non-finite (a passive
    index while not guiding, a value read from a bus or a file), before strict output
    (``json.dumps(..., allow_nan=False)``). Finite numbers are returned unchanged."""
    if isinstance(obj, float):  # numpy.float64 is a float
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: null_nonfinite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [null_nonfinite(v) for v in obj]
    if hasattr(obj, "dtype") and hasattr(obj, "item") and getattr(obj, "ndim", 1) == 0:
        return null_nonfinite(obj.item())  # a numpy scalar other than float64
    return obj
