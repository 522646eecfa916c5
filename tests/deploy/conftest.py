"""Shared pieces of the deployment tests: paths, and the tools/vcan_vm package loaded."""

from __future__ import annotations

import importlib
import importlib.util
import os
import shutil
import sys
import types
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
VCAN_VM = REPO / "tools" / "vcan_vm"
"""The guest tool's package folder; ``python3 tools/vcan_vm ...`` runs it."""
SYSTEMD = REPO / "systemd"
DEPLOY = REPO / "deploy"

SLOW_ENV = "WALKERD_SLOW_DEPLOY_TESTS"
"""Set to 1 (as .ci/socketcan does) to run the tests that boot the QEMU guest or install
into a throwaway chroot (minutes, not seconds)."""


def load_vcan_vm() -> types.ModuleType:
    """The tool's package, ``vcan_vm``, with its modules (kernel, initramfs, guest, cli).

    tools/ is no package and not on sys.path: the package is loaded from its folder.
    """
    if "vcan_vm" not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            "vcan_vm", VCAN_VM / "__init__.py", submodule_search_locations=[str(VCAN_VM)]
        )
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules["vcan_vm"] = module
        spec.loader.exec_module(module)
    for name in ("failure", "kernel", "initramfs", "guest", "cli"):
        importlib.import_module(f"vcan_vm.{name}")
    return sys.modules["vcan_vm"]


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
