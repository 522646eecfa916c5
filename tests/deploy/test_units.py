"""The systemd units: systemd-analyze verify and security, the user, the network file.

Run in the fast suite where ``systemd-analyze`` exists (Debian's ``systemd`` package; PID 1
need not be systemd), skipped with the reason otherwise.
"""

from __future__ import annotations

import configparser
import gzip
import re
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SYSTEMD = REPO / "systemd"
UNIT = SYSTEMD / "walkerd.service"
EXEC = "/opt/walkerd/venv/bin/walkerd"
MAX_EXPOSURE = 2.0

needs_analyze = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None,
    reason="systemd-analyze not found (apt-get install systemd)",
)


def unit_entries(path: Path) -> dict[str, list[tuple[str, str]]]:
    """section -> [(key, value)] in order, repeated keys kept (systemd's syntax)."""
    out: dict[str, list[tuple[str, str]]] = {}
    section = None
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("["):
            section = line.strip("[]")
            out.setdefault(section, [])
            continue
        key, _, value = line.partition("=")
        assert section is not None, f"{path.name}: {line!r} before any section"
        out[section].append((key.strip(), value.strip()))
    return out


def values(entries: dict[str, list[tuple[str, str]]], section: str, key: str) -> list[str]:
    return [v for k, v in entries.get(section, []) if k == key]


def one(entries: dict[str, list[tuple[str, str]]], section: str, key: str) -> str:
    vs = values(entries, section, key)
    assert len(vs) == 1, f"[{section}] {key}= set {len(vs)} times"
    return vs[0]


def fake_root(tmp_path: Path) -> Path:
    """A root with the host's own units, ours, and a stand-in for the venv's walkerd."""
    root = tmp_path / "root"
    shutil.copytree("/lib/systemd/system", root / "lib/systemd/system", symlinks=True)
    (root / "etc/systemd/system").mkdir(parents=True)
    shutil.copy(UNIT, root / "etc/systemd/system" / UNIT.name)
    exe = root / EXEC.lstrip("/")
    exe.parent.mkdir(parents=True)
    exe.write_text("#!/bin/sh\n")
    exe.chmod(0o755)
    return root


@needs_analyze
def test_systemd_analyze_verify_is_clean(tmp_path: Path) -> None:
    root = fake_root(tmp_path)
    r = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", f"--root={root}", UNIT.name],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0 and r.stdout + r.stderr == "", r.stdout + r.stderr


@needs_analyze
def test_systemd_analyze_verify_catches_a_typo(tmp_path: Path) -> None:
    """The check above would see a bad key (verify exits 0 but prints it)."""
    root = fake_root(tmp_path)
    unit = root / "etc/systemd/system" / UNIT.name
    unit.write_text(unit.read_text().replace("WatchdogSec=", "WatchdogSecs="))
    r = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", f"--root={root}", UNIT.name],
        capture_output=True,
        text=True,
    )
    assert "Unknown key 'WatchdogSecs'" in r.stdout + r.stderr


@needs_analyze
def test_security_exposure_at_most_2() -> None:
    r = subprocess.run(
        ["systemd-analyze", "security", "--offline=true", "--no-pager", str(UNIT)],
        capture_output=True,
        text=True,
    )
    m = re.search(r"Overall exposure level for walkerd\.service: (\d+\.\d+)", r.stdout)
    assert m, r.stdout + r.stderr
    exposure = float(m.group(1))
    print(f"walkerd.service exposure {exposure}")
    assert exposure <= MAX_EXPOSURE, r.stdout
    r = subprocess.run(
        [
            "systemd-analyze",
            "security",
            "--offline=true",
            "--no-pager",
            f"--threshold={int(MAX_EXPOSURE * 10)}",
            str(UNIT),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0


def test_service_settings() -> None:
    e = unit_entries(UNIT)
    s = "Service"
    assert one(e, s, "Type") == "notify"
    assert one(e, s, "NotifyAccess") == "main"
    assert one(e, s, "WatchdogSec")
    assert one(e, s, "Restart") == "on-failure"
    assert int(one(e, "Unit", "StartLimitBurst")) > 0
    assert one(e, "Unit", "StartLimitIntervalSec")
    exec_start = one(e, s, "ExecStart").split()
    assert exec_start[:2] == [EXEC, "run"]
    assert exec_start[2:] == [
        "--config",
        "/etc/walkerd/walkerd.yaml",
        "--bus-interface",
        "socketcan",
        "--bus-channel",
        "can0",
        "--state-dir",
        "/var/lib/walkerd",
    ]
    # The pose snapshot's directory is the unit's StateDirectory= (issue 11, item 8).
    assert one(e, s, "StateDirectory") == "walkerd"
    assert one(e, s, "LogsDirectory") == "walkerd"
    # Real time by systemd, no capability left, RestrictRealtime= off (it forbids FIFO).
    assert one(e, s, "CPUSchedulingPolicy") == "fifo"
    assert 1 <= int(one(e, s, "CPUSchedulingPriority")) <= 99
    assert values(e, s, "CapabilityBoundingSet") == [""]
    assert values(e, s, "AmbientCapabilities") in ([], [""])
    assert values(e, s, "RestrictRealtime") in ([], ["no"])
    # Its own user, hardening.
    assert one(e, s, "User") == "walkerd"
    for key in (
        "NoNewPrivileges",
        "PrivateTmp",
        "ProtectHome",
        "PrivateDevices",
        "MemoryDenyWriteExecute",
        "LockPersonality",
        "RestrictSUIDSGID",
    ):
        assert one(e, s, key) == "yes", key
    assert one(e, s, "ProtectSystem") == "strict"
    assert one(e, s, "RestrictAddressFamilies").split() == ["AF_CAN", "AF_UNIX"]
    assert values(e, s, "SystemCallFilter")[0] == "@system-service"
    assert one(e, s, "RuntimeDirectory") == "walkerd"  # /run/walkerd/control.sock
    # The link set-up stays out of the daemon: no ip(8), no CAP_NET_ADMIN.
    text = UNIT.read_text()
    assert "ExecStartPre" not in text and "CAP_NET_ADMIN" not in one(e, s, "CapabilityBoundingSet")
    assert "ip link" not in "".join(v for _, v in e[s])
    # Ordered after can0 is configured.
    assert "sys-subsystem-net-devices-can0.device" in one(e, "Unit", "BindsTo")
    assert "systemd-networkd-wait-online@can0.service" in " ".join(values(e, "Unit", "After"))


def network_keys() -> dict[str, set[str]] | None:
    """The [CAN] and [Link] keys systemd.network(5) documents here, None without it."""
    man = Path("/usr/share/man/man5/systemd.network.5.gz")
    if not man.is_file():
        return None
    text = gzip.decompress(man.read_bytes()).decode(errors="replace")
    keys: dict[str, set[str]] = {}
    section = None
    for line in text.splitlines():
        m = re.match(r'\.SH "\[([A-Za-z\\-]+)\] SECTION OPTIONS"', line)
        if m:
            section = m.group(1).upper()  # the man page writes [LINK], [CAN]
        for key in re.findall(r"\\fI([A-Za-z]+)=\\fR", line):
            if section:
                keys.setdefault(section, set()).add(key)
    return keys


def test_can0_network() -> None:
    cp = configparser.ConfigParser(strict=True, interpolation=None)
    cp.optionxform = str  # type: ignore[assignment,method-assign]
    cp.read(SYSTEMD / "80-can0.network")
    assert cp["Match"]["Name"] == "can0"
    assert cp["CAN"]["BitRate"] == "500K"  # walker.dbc's Baudrate
    assert cp["CAN"]["RestartSec"] not in ("0", "infinity")  # bus-off recovery on
    from firmware_protocol import load

    assert load().bitrate == 500_000
    documented = network_keys()
    if documented is None:
        pytest.skip("no systemd.network(5) man page to check the keys against")
    for section in ("Link", "CAN"):
        unknown = set(cp[section]) - documented.get(section.upper(), set())
        assert not unknown, f"[{section}] keys networkd does not know: {unknown}"


@pytest.mark.skipif(
    shutil.which("systemd-sysusers") is None,
    reason="systemd-sysusers not found (apt-get install systemd)",
)
def test_sysusers_creates_the_user(tmp_path: Path) -> None:
    (tmp_path / "etc").mkdir()
    subprocess.run(
        ["systemd-sysusers", f"--root={tmp_path}", str(SYSTEMD / "walkerd.sysusers")],
        check=True,
        capture_output=True,
    )
    passwd = (tmp_path / "etc/passwd").read_text().splitlines()
    user = [line.split(":") for line in passwd if line.startswith("walkerd:")]
    assert len(user) == 1
    _, _, uid, gid, _, home, shell = user[0]
    assert int(uid) < 1000 and home == "/nonexistent" and shell.endswith("nologin")
    assert f"walkerd:x:{gid}:" in (tmp_path / "etc/group").read_text()


def test_install_scripts_parse() -> None:
    for script in ("install.sh", "uninstall.sh"):
        path = REPO / "deploy" / script
        assert path.stat().st_mode & 0o111, f"{script} is not executable"
        subprocess.run(["bash", "-n", str(path)], check=True)
