"""structlog set-up: JSON lines on stdout for journald, or console rendering for people.

Called once by the command line; the library only ever calls ``structlog.get_logger``.

Under systemd each line can carry its syslog priority as a ``<N>`` prefix (sd-daemon(3);
journald strips it with ``SyslogLevelPrefix=yes``, its default, set explicitly in the unit),
so that ``journalctl -u walkerd -p warning`` shows the warnings and faults: debug 7, info 6,
warning 4, error 3, critical 2 (:data:`PRIORITY`). :func:`wants_prefix` decides from the
config (``daemon.log_priority_prefix``: auto, always, never) and from what it is given of the
environment: ``auto`` turns it on when ``JOURNAL_STREAM`` names the stream the lines go to,
as systemd.exec(5) documents for a service whose output is connected to the journal.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Mapping
from typing import Any, Literal, TextIO

import structlog

PRIORITY = {"debug": 7, "info": 6, "warning": 4, "error": 3, "critical": 2}
"""syslog priority of each structlog level (sd-daemon(3)'s SD_DEBUG ... SD_CRIT)."""
_ALIASES = {"warn": "warning", "exception": "error", "fatal": "critical"}

PrefixMode = Literal["auto", "always", "never"]


def wants_prefix(
    mode: PrefixMode, journal_stream: str | None, fd_id: tuple[int, int] | None
) -> bool:
    """Whether lines get a ``<N>`` prefix: ``always``, ``never``, or for ``auto`` whether
    ``journal_stream`` (the value of ``$JOURNAL_STREAM``, ``DEVICE:INODE``) is the stream the
    lines go to (``fd_id``: its ``(st_dev, st_ino)``, None when unknown)."""
    if mode != "auto":
        return mode == "always"
    if not journal_stream or fd_id is None:
        return False
    dev, _, ino = journal_stream.partition(":")
    try:
        return (int(dev), int(ino)) == fd_id
    except ValueError:
        return False


def stream_id(stream: TextIO) -> tuple[int, int] | None:
    """``(st_dev, st_ino)`` of the file behind ``stream``, None if it has none."""
    try:
        st = os.fstat(stream.fileno())
    except (OSError, ValueError, AttributeError):  # io.UnsupportedOperation is an OSError
        return None
    return st.st_dev, st.st_ino


class PriorityPrefix:
    """A renderer wrapper: the rendered line with the syslog priority of its level in front."""

    def __init__(self, renderer: Any) -> None:
        self.renderer = renderer

    def __call__(self, logger: Any, method_name: str, event_dict: Any) -> str:
        level = str(event_dict.get("level", method_name)).lower()
        level = _ALIASES.get(level, level)
        line = self.renderer(logger, method_name, event_dict)
        return f"<{PRIORITY.get(level, 6)}>{line}"


def configure(
    fmt: Literal["json", "console"] = "json",
    stream: TextIO | None = None,
    level: int = logging.INFO,
    *,
    priority_prefix: bool = False,
) -> None:
    """Route walkerd's structured events to ``stream`` (stdout) as JSON or console text;
    ``priority_prefix``: each line starts with ``<N>``, its syslog priority."""
    renderer: Any = (
        structlog.processors.JSONRenderer()
        if fmt == "json"
        else structlog.dev.ConsoleRenderer(colors=False)
    )
    if priority_prefix:
        renderer = PriorityPrefix(renderer)
    structlog.configure(
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            structlog.processors.format_exc_info,
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(level),
        logger_factory=structlog.PrintLoggerFactory(stream or sys.stdout),
        cache_logger_on_first_use=False,
    )


def configure_for(
    fmt: Literal["json", "console"],
    mode: PrefixMode,
    environ: Mapping[str, str],
    stream: TextIO | None = None,
) -> bool:
    """:func:`configure` for a daemon: the prefix as :func:`wants_prefix` decides from
    ``environ`` (the process environment, passed in); whether it is on."""
    out = stream or sys.stdout
    on = wants_prefix(mode, environ.get("JOURNAL_STREAM"), stream_id(out))
    configure(fmt, out, priority_prefix=on)
    return on


def silence(level: int = logging.ERROR) -> None:
    """Drop every event below ``level`` (the demo's simulated runs, benchmarks)."""
    structlog.configure(
        wrapper_class=structlog.make_filtering_bound_logger(level),
        logger_factory=structlog.PrintLoggerFactory(sys.stderr),
    )
