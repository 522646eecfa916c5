"""The firmware_protocol tests' path set-up; their ``proto`` fixture is the shared one
(tests/conftest.py)."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
# `pytest` from the repo root with --import-mode=importlib and no installed package: make
# firmware_protocol and this folder's helper modules (protocol_*.py) importable.
for path in (REPO, HERE):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))
