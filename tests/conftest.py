"""Shared fixtures and the hypothesis profile (deterministic: CI and developers see the same
examples).

Fixtures (session-scoped unless said): ``cfg`` (the default config), ``proto`` (the
protocol), ``env`` (the daemon's environment of the two), ``planner`` (Algorithm 1's
configuration), ``ports`` (function-scoped: two ports on a fresh virtual channel). The rest
of the shared kit (the two-port virtual rig ``walk``, the "always safe" assertions) is in
``testkit.py``, importable from every test file (this folder is put on ``sys.path`` here).
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import structlog
from hypothesis import HealthCheck, settings

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:  # testkit.py, as tests/protocol does for protocol_*.py
    sys.path.insert(0, str(HERE))

import testkit  # noqa: E402

from firmware_protocol import Protocol  # noqa: E402
from walkerd.config import WalkerConfig  # noqa: E402
from walkerd.control.algorithm1 import Planner  # noqa: E402
from walkerd.daemon.env import Env, planner_for  # noqa: E402
from walkerd.io.bus import CanPort  # noqa: E402

settings.register_profile(
    "walkerd",
    deadline=None,
    derandomize=True,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("walkerd")


@pytest.fixture(scope="session")
def cfg() -> WalkerConfig:
    return testkit.CFG


@pytest.fixture(scope="session")
def proto() -> Protocol:
    return testkit.PROTO


@pytest.fixture(scope="session")
def env() -> Env:
    return testkit.environment()


@pytest.fixture(scope="session")
def planner(cfg: WalkerConfig) -> Planner:
    return planner_for(cfg)


@pytest.fixture
def ports() -> Iterator[tuple[CanPort, CanPort]]:
    """Two ports on a fresh virtual channel: e.g. the emulator's and the test's (the 'PC')."""
    with testkit.port_pair("ports") as pair:
        yield pair


@pytest.fixture
def restore_structlog() -> Iterator[None]:
    """A test that configures structlog (``walkerd run`` and ``walkerd demo`` point it at the
    test's own stream, closed once the test ends) leaves back what was there before."""
    saved = structlog.get_config()
    yield
    structlog.configure(**saved)


@pytest.fixture
def default_structlog(restore_structlog: None) -> None:
    """structlog as by default (every level: another test may have silenced it below errors,
    and ``capture_logs`` keeps the filter), and afterwards what was there before."""
    structlog.reset_defaults()
