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

BOOT_ENV = "WALKERD_VCAN_VM_BOOT"
"""Set to 1 (as .ci/socketcan does) to run the tests that boot the QEMU guest."""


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
def boot_allowed() -> None:
    """Skip unless booting the guest was asked for (then its pieces must be there)."""
    if os.environ.get(BOOT_ENV) != "1":
        pytest.skip(f"boots a QEMU guest: set {BOOT_ENV}=1 (.ci/socketcan does)")
    if shutil.which("qemu-system-x86_64") is None:
        pytest.fail(f"{BOOT_ENV}=1 but qemu-system-x86_64 is missing "
                    "(apt-get install qemu-system-x86)")
