"""Shared fixtures of the firmware_protocol tests."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
# `pytest` from the repo root with --import-mode=importlib and no installed package: make
# firmware_protocol and this folder's helper modules (protocol_*.py) importable.
for path in (REPO, HERE):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

from firmware_protocol import Protocol, load  # noqa: E402


@pytest.fixture(scope="session")
def proto() -> Protocol:
    return load()
