"""Provenance of a benchmark run: which code, which numpy and which BLAS kernel measured it.

Every benchmark in ``bench/`` stores :func:`provenance` under the key ``"provenance"`` of its
JSON, so that two results can be compared knowing whether the commit, numpy or the BLAS
kernel differed. The benchmarks are scripts (``python bench/bench_x.py``), so this module is
imported from the script's directory, which Python puts first on ``sys.path``.

Nothing here raises: what cannot be found (no git, not a checkout, no OpenBLAS) is ``None``.

The BLAS kernel is the one chosen at run time: an OpenBLAS built with ``DYNAMIC_ARCH`` picks
its kernel for the CPU it finds (or as ``OPENBLAS_CORETYPE`` forces), which can differ from
the target named in numpy's build configuration. It is read with ``threadpoolctl`` when that
is installed, else from the loaded OpenBLAS library itself (``*openblas_get_corename*``).
"""

from __future__ import annotations

import ctypes
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# OpenBLAS's query functions under the names its builds export them: plain, and the
# scipy-openblas wheels numpy ships (``scipy_`` prefix, ``64_`` suffix for 64-bit integers).
_OPENBLAS_NAMES = [(p + "openblas_get_", s) for p in ("", "scipy_") for s in ("", "64_")]


def provenance(root: Path = ROOT) -> dict[str, Any]:
    """``git_commit``, ``git_dirty``, ``python``, ``numpy`` and ``blas`` of this run.

    ``git_commit`` is the checked-out commit of ``root`` (40 hex digits) and ``git_dirty``
    whether its working tree differs from it (tracked changes or untracked files); both are
    ``None`` without git or outside a checkout.
    """
    commit = _git(root, "rev-parse", "HEAD")
    status = _git(root, "status", "--porcelain")
    return {
        "git_commit": commit or None,
        "git_dirty": None if status is None else status != "",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "blas": blas(),
    }


def blas() -> dict[str, Any]:
    """numpy's BLAS: the library numpy was built against (``name``, ``version``, its build
    ``config`` string) and what runs now (``kernel``, ``threads``, read by ``runtime_from``),
    plus ``OPENBLAS_CORETYPE`` if set."""
    out: dict[str, Any] = {
        "name": None,
        "version": None,
        "config": None,
        "kernel": None,
        "threads": None,
        "runtime_from": None,
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE"),
    }
    build = _numpy_build_blas()
    out["name"], out["version"] = build.get("name"), build.get("version")
    out["config"] = build.get("openblas configuration")
    runtime = _threadpoolctl_blas() or _openblas_library()
    if runtime:
        out.update(runtime)
    return out


def _git(root: Path, *args: str) -> str | None:
    """Output of ``git args`` in ``root``, stripped; ``None`` when git fails or is missing."""
    try:
        done = subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def _numpy_build_blas() -> dict[str, Any]:
    """The ``blas`` entry of numpy's build configuration, or ``{}``."""
    try:
        config = np.show_config(mode="dicts")
    except Exception:  # older numpy: no mode argument; the same data in np.__config__
        config = getattr(getattr(np, "__config__", None), "CONFIG", None)
    if not isinstance(config, dict):
        return {}
    entry = config.get("Build Dependencies", {}).get("blas", {})
    return dict(entry) if isinstance(entry, dict) else {}


def _threadpoolctl_blas() -> dict[str, Any] | None:
    """Kernel and threads of the first BLAS threadpoolctl finds, or ``None``."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return None
    try:
        libs = [lib for lib in threadpool_info() if lib.get("user_api") == "blas"]
    except Exception:
        return None
    if not libs:
        return None
    lib = libs[0]
    return {
        "kernel": lib.get("architecture"),
        "threads": lib.get("num_threads"),
        "runtime_from": f"threadpoolctl ({lib.get('internal_api')}, {lib.get('filepath')})",
    }


def _openblas_library() -> dict[str, Any] | None:
    """Kernel and threads asked of the OpenBLAS loaded in this process (Linux), or ``None``."""
    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:
        return None
    paths = sorted(
        {line.split()[-1] for line in maps.splitlines() if "openblas" in line.rsplit("/", 1)[-1]}
    )
    for path in paths:
        try:  # RTLD_NOLOAD: only a library that is already loaded
            lib = ctypes.CDLL(path, mode=getattr(os, "RTLD_NOLOAD", 0) | os.RTLD_LAZY)
        except OSError:
            continue
        for head, tail in _OPENBLAS_NAMES:
            corename = getattr(lib, f"{head}corename{tail}", None)
            threads = getattr(lib, f"{head}num_threads{tail}", None)
            if corename is None:
                continue
            corename.restype = ctypes.c_char_p
            name = corename()
            n = None
            if threads is not None:
                threads.restype = ctypes.c_int
                n = int(threads())
            return {
                "kernel": name.decode() if name else None,
                "threads": n,
                "runtime_from": f"{head}corename{tail} in {path}",
            }
    return None
