"""Shared pieces of the deployment tests: paths, and tools/vcan-vm loaded as a module."""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import shutil
import types
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
VCAN_VM = REPO / "tools" / "vcan-vm"
SYSTEMD = REPO / "systemd"
DEPLOY = REPO / "deploy"

SLOW_ENV = "WALKERD_SLOW_DEPLOY_TESTS"
"""Set to 1 (as .ci/socketcan does) to run the tests that boot the QEMU guest or install
into a throwaway chroot (minutes, not seconds)."""


def load_vcan_vm() -> types.ModuleType:
    """The tool as a module (its file has no .py suffix)."""
    loader = importlib.machinery.SourceFileLoader("vcan_vm_tool", str(VCAN_VM))
    spec = importlib.util.spec_from_loader("vcan_vm_tool", loader)
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def vcan_vm() -> types.ModuleType:
    return load_vcan_vm()


@pytest.fixture
def slow_deploy() -> None:
    """Skip unless the slow deployment tests were asked for."""
    if os.environ.get(SLOW_ENV) != "1":
        pytest.skip(f"slow (a guest or a chroot install): set {SLOW_ENV}=1 (.ci/socketcan does)")


@pytest.fixture
def boot_allowed(slow_deploy: None) -> None:
    """Skip unless booting the guest was asked for (then its pieces must be there)."""
    if shutil.which("qemu-system-x86_64") is None:
        pytest.fail(
            f"{SLOW_ENV}=1 but qemu-system-x86_64 is missing (apt-get install qemu-system-x86)"
        )
