"""structlog set-up: JSON lines on stdout for journald, or console rendering for people.

Called once by the command line; the library only ever calls ``structlog.get_logger``.
"""

from __future__ import annotations

import logging
import sys
from typing import Literal, TextIO

import structlog


def configure(
    fmt: Literal["json", "console"] = "json",
    stream: TextIO | None = None,
    level: int = logging.INFO,
) -> None:
    """Route walkerd's structured events to ``stream`` (stdout) as JSON or console text."""
    renderer = (
        structlog.processors.JSONRenderer()
        if fmt == "json"
        else structlog.dev.ConsoleRenderer(colors=False)
    )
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


def silence(level: int = logging.ERROR) -> None:
    """Drop every event below ``level`` (the demo's simulated runs, benchmarks)."""
    structlog.configure(
        wrapper_class=structlog.make_filtering_bound_logger(level),
        logger_factory=structlog.PrintLoggerFactory(sys.stderr),
    )
