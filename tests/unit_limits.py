"""The unit's real-time limits, read from systemd/walkerd.service, and a command line that
applies them to a process without systemd (util-linux's prlimit, chrt and setpriv), for the
tests that run the real daemon under them: tests/deploy/test_unit_limits.py (this machine)
and tests/socketcan/test_hardening.py (the tools/vcan_vm guest, as root there).

The order is systemd's: limits and SCHED_FIFO set while privileged, then the privileges
dropped (``setpriv``: another uid if asked, no capabilities, no new privileges), then exec.
"""

from __future__ import annotations

import re
import resource
import shutil
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
UNIT = ROOT / "systemd" / "walkerd.service"
TOOLS = ("prlimit", "chrt", "setpriv")

_USEC = {"": 1, "us": 1, "usec": 1, "ms": 1000, "msec": 1000, "s": 10**6, "sec": 10**6}
_USEC |= {"m": 60 * 10**6, "min": 60 * 10**6}
_BYTES = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}


def systemd_usec(text: str) -> int:
    """A systemd time span (``2s``, ``500ms``, ``1s 500ms``; a bare number: microseconds, the
    default unit of ``LimitRTTIME=``), in microseconds."""
    parts = re.findall(r"(\d+(?:\.\d+)?)\s*([a-z]*)", text.strip())
    if not parts or "".join(n + u for n, u in parts) != re.sub(r"\s", "", text):
        raise ValueError(f"not a time span: {text!r}")
    return int(sum(float(n) * _USEC[u] for n, u in parts))


def systemd_bytes(text: str) -> int:
    """A systemd size (``512M``, ``8K``, bytes, ``infinity``), in bytes."""
    if text == "infinity":
        return resource.RLIM_INFINITY
    m = re.fullmatch(r"(\d+)([KMGT]?)", text.strip())
    if m is None:
        raise ValueError(f"not a size: {text!r}")
    return int(m.group(1)) * _BYTES[m.group(2)]


def soft_hard(text: str, parse: Callable[[str], int]) -> tuple[int, int]:
    soft, _, hard = text.partition(":")
    return parse(soft), parse(hard or soft)


@dataclass(frozen=True)
class UnitLimits:
    """``LimitRTTIME=`` (us) and ``LimitMEMLOCK=`` (bytes), soft and hard; the FIFO priority."""

    rttime_us: tuple[int, int]
    memlock_bytes: tuple[int, int]
    fifo_priority: int


def unit_limits(path: Path = UNIT) -> UnitLimits:
    """The limits the unit sets (each must be there exactly once)."""
    found: dict[str, list[str]] = {}
    for line in path.read_text().splitlines():
        key, sep, value = line.strip().partition("=")
        if sep and not key.startswith(("#", ";")):
            found.setdefault(key, []).append(value.strip())
    for key in ("LimitRTTIME", "LimitMEMLOCK", "CPUSchedulingPriority", "CPUSchedulingPolicy"):
        assert len(found.get(key, [])) == 1, f"{path.name}: {key}= set {found.get(key)}"
    assert found["CPUSchedulingPolicy"] == ["fifo"]
    return UnitLimits(
        soft_hard(found["LimitRTTIME"][0], systemd_usec),
        soft_hard(found["LimitMEMLOCK"][0], systemd_bytes),
        int(found["CPUSchedulingPriority"][0]),
    )


def missing_tools() -> list[str]:
    return [t for t in TOOLS if shutil.which(t) is None]


def fifo_allowed() -> bool:
    """Whether this process may start a SCHED_FIFO child (root, or RLIMIT_RTPRIO)."""
    return shutil.which("chrt") is not None and (
        subprocess.run(["chrt", "--fifo", "1", "true"], capture_output=True).returncode == 0
    )


def hardened(
    argv: list[str],
    *,
    rttime_us: tuple[int, int] | None = None,
    memlock_bytes: tuple[int, int] | None = None,
    fifo_priority: int | None = None,
    user: int | None = None,
) -> list[str]:
    """``argv`` under the limits, SCHED_FIFO (reset on fork, as
    ``CPUSchedulingResetOnFork=yes``), then without capabilities or new privileges (as
    ``CapabilityBoundingSet=``, ``NoNewPrivileges=yes``), as ``user`` (uid = gid) if given."""
    cmd = ["prlimit"]
    if rttime_us is not None:
        cmd.append(f"--rttime={rttime_us[0]}:{rttime_us[1]}")
    if memlock_bytes is not None:
        cmd.append(f"--memlock={memlock_bytes[0]}:{memlock_bytes[1]}")
    cmd.append("--")
    if fifo_priority is not None:
        cmd += ["chrt", "--fifo", "--reset-on-fork", str(fifo_priority)]
    cmd.append("setpriv")
    if user is not None:
        cmd += [f"--reuid={user}", f"--regid={user}", "--clear-groups"]
    cmd += ["--no-new-privs", "--inh-caps=-all", "--bounding-set=-all", "--", *argv]
    return cmd


def proc_status(pid: int) -> dict[str, str]:
    """/proc/PID/status as a mapping (``VmLck``, ``NoNewPrivs``, ``CapEff``, ...)."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        out[key] = value.strip()
    return out


def proc_limit(pid: int, name: str) -> tuple[str, str]:
    """Soft and hard value of a limit of /proc/PID/limits (``Max realtime timeout``)."""
    for line in Path(f"/proc/{pid}/limits").read_text().splitlines():
        if line.startswith(name):
            soft, hard = line[len(name) :].split()[:2]
            return soft, hard
    raise KeyError(name)
