"""Shared fixtures and the hypothesis profile (deterministic: CI and developers see the same
examples)."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, settings

from walkerd.config import WalkerConfig, load_config
from walkerd.control.algorithm1 import Planner
from walkerd.daemon.env import planner_for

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
    return load_config()


@pytest.fixture(scope="session")
def planner(cfg: WalkerConfig) -> Planner:
    return planner_for(cfg)
