"""Output files that are either complete or absent: written to a temporary name beside the
target and renamed into place (``os.replace``) only when the whole content is there.

:class:`DurableFile` is the daemon's kind: a small file (the pose snapshot) replaced whole
and fsync'ed every few ticks, from a background thread, whose write errors are logged once
and never raised; :meth:`DurableFile.read` reads such a file back with
:func:`walkerd.io.files.read_bounded_bytes` (bounded, never blocking).
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import structlog

from walkerd.io.files import FileError, read_bounded_bytes

log = structlog.get_logger("walkerd")


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    return write_with(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def temp_beside(path: Path) -> str:
    """A new empty file beside ``path`` under a hidden name of its own, made as ``open``
    makes a file (mode 0666 less the umask, where ``mkstemp``'s 0600 left the outputs
    unreadable to everyone else)."""
    for _ in range(100):
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}{path.suffix}"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return str(tmp)
    raise FileExistsError(errno.EEXIST, "no free temporary name beside it", str(path))


@contextlib.contextmanager
def written_together() -> Iterator[Callable[[str | Path, str], Path]]:
    """A set of files replaced together: ``stage(path, text)`` in the block writes ``text``
    to a temporary file beside ``path``; when the block ends without an error every one is
    renamed into place, and on any error (a full disk at the third file, a Ctrl-C) none is
    and the temporary files are removed: the files are all old or all new, never some of
    each (a rename, which needs no space, fails only with the folder gone)."""
    staged: list[tuple[str, Path]] = []

    def stage(path: str | Path, text: str) -> Path:
        path = Path(path)
        tmp = temp_beside(path)
        staged.append((tmp, path))
        Path(tmp).write_text(text, encoding="utf-8")
        return path

    try:
        yield stage
        for tmp, path in staged:
            os.replace(tmp, path)
    except BaseException:
        for tmp, _ in staged:
            with contextlib.suppress(OSError):  # (renamed already: gone)
                os.unlink(tmp)
        raise


def write_with(path: str | Path, writer: Callable[[str], object]) -> Path:
    """Call ``writer(tmp_path)`` then rename ``tmp_path`` to ``path``; on any failure the
    temporary file is removed and ``path`` is left as it was."""
    path = Path(path)
    tmp = temp_beside(path)
    try:
        writer(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def replace_durably(path: str | Path, data: bytes, tmp: str | Path) -> None:
    """Write ``data`` to ``tmp`` (one fixed name: a crash leaves at most that one file
    behind, rewritten next time), fsync it, rename it over ``path`` and fsync the folder:
    after a crash at any point, ``path`` holds the old or the new content, whole. Raises
    OSError (``tmp`` removed)."""
    path, tmp = Path(path), Path(tmp)
    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC | os.O_NOFOLLOW
    try:
        fd = os.open(tmp, flags, 0o600)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    dfd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def check_writable_dir(path: str | Path) -> Path:
    """``path`` if it is a folder this process may create files in; raises OSError."""
    p = Path(path)
    if not p.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, "not a directory", str(p))
    if not os.access(p, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, "not writable", str(p))
    return p


class DurableFile:
    """A small file replaced whole (:func:`replace_durably`) by a background thread, or in
    the caller's thread (``background=False``: tests, on the simulated clock). ``save``
    never raises and never blocks on the disk when in the background: a save waiting is
    replaced by a newer one. The first failure is logged (``event``_failed, once until a
    save succeeds again, then ``event``_recovered); the daemon never stops for it."""

    def __init__(self, path: str | Path, *, background: bool = False, event: str = "file") -> None:
        self.path = Path(path)
        self.tmp = self.path.with_name(f".{self.path.name}.tmp")
        self.event = event
        self.failures = 0
        self.writes = 0
        self.error: str | None = None
        self._pending: bytes | None = None
        self._cv = threading.Condition()
        self._closed = False
        self._thread: threading.Thread | None = None
        if background:
            self._thread = threading.Thread(target=self._run, name=f"walkerd-{event}", daemon=True)
            self._thread.start()

    def read(self, max_bytes: int) -> tuple[bytes | None, str | None]:
        """The file's content (``None``: no file) and why it could not be read (or None)."""
        if not os.path.lexists(self.path):
            return None, None
        try:
            return read_bounded_bytes(self.path, max_bytes, "state file"), None
        except FileError as exc:
            return None, exc.problem

    def save(self, data: bytes) -> None:
        """Replace the file's content with ``data`` (now, or soon in the background)."""
        if self._thread is None:
            self._write(data)
            return
        with self._cv:
            self._pending = data
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._closed:
                    self._cv.wait()
                data, self._pending = self._pending, None
                if data is None:
                    return
            self._write(data)

    def _write(self, data: bytes) -> None:
        try:
            replace_durably(self.path, data, self.tmp)
        except OSError as exc:
            self.failures += 1
            if self.error is None:
                self.error = f"{type(exc).__name__}: {exc}"
                log.error(f"{self.event}_failed", path=str(self.path), error=self.error)
            return
        self.writes += 1
        if self.error is not None:
            log.info(f"{self.event}_recovered", path=str(self.path), failures=self.failures)
            self.error = None

    def close(self, timeout: float = 2.0) -> None:
        """Write what is waiting, then stop the thread (at most ``timeout`` s)."""
        with self._cv:
            self._closed = True
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout)
