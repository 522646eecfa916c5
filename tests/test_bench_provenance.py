"""bench/provenance.py: what every benchmark records of the code, numpy and BLAS it ran on."""

from __future__ import annotations

import importlib.util
import platform
import re
import shutil
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
KEYS = {"git_commit", "git_dirty", "python", "numpy", "blas"}
BLAS_KEYS = {"name", "version", "config", "kernel", "threads", "runtime_from", "openblas_coretype"}


def load_provenance() -> ModuleType:
    """bench/provenance.py by path (bench/ is scripts, not a package)."""
    spec = importlib.util.spec_from_file_location("bench_provenance", ROOT / "bench/provenance.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def prov() -> ModuleType:
    return load_provenance()


def test_keys_and_the_running_versions(prov: ModuleType) -> None:
    p = prov.provenance()
    assert set(p) == KEYS
    assert p["numpy"] == np.__version__
    assert p["python"] == platform.python_version()
    assert set(p["blas"]) == BLAS_KEYS
    assert p["blas"]["name"] == np.show_config(mode="dicts")["Build Dependencies"]["blas"]["name"]


def test_openblas_kernel_is_the_one_running(prov: ModuleType) -> None:
    """With OpenBLAS on Linux, the kernel is read from the loaded library (or threadpoolctl)."""
    b = prov.blas()
    if sys.platform != "linux" or "openblas" not in str(b["name"]).lower():
        pytest.skip("numpy's BLAS is not OpenBLAS on Linux")
    assert isinstance(b["kernel"], str) and b["kernel"]
    assert isinstance(b["threads"], int) and b["threads"] >= 1


def test_git_commit_of_this_checkout(prov: ModuleType) -> None:
    p = prov.provenance()
    assert p["git_commit"] is None or re.fullmatch(r"[0-9a-f]{40}", p["git_commit"])
    assert p["git_dirty"] is None or isinstance(p["git_dirty"], bool)
    if shutil.which("git") and (ROOT / ".git").exists():
        assert p["git_commit"] is not None and isinstance(p["git_dirty"], bool)


def test_no_git_is_null_not_an_error(prov: ModuleType, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", "")
    p = prov.provenance()
    assert p["git_commit"] is None and p["git_dirty"] is None
    assert p["numpy"] == np.__version__


def test_outside_a_checkout_is_null(
    prov: ModuleType, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    p = prov.provenance(tmp_path)
    assert p["git_commit"] is None and p["git_dirty"] is None


def test_openblas_coretype_is_recorded(prov: ModuleType, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Haswell")
    assert prov.blas()["openblas_coretype"] == "Haswell"
