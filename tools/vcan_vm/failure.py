"""The tool's name and usage line, and how it stops (its one error type, and die())."""

from __future__ import annotations

import sys
from typing import NoReturn

PROG = "vcan-vm"
"""The tool's name, first on each of its own lines on stderr."""

USAGE = "python3 tools/vcan_vm"
"""How the tool is run, in its usage line and in the hints it prints."""


class MissingError(Exception):
    """A piece the tool needs is not there: one line for the user."""


def die(msg: str, code: int = 125) -> NoReturn:
    print(f"{PROG}: {msg}", file=sys.stderr)
    sys.exit(code)
