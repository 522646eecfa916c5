"""walker-monitor's screen (walkerd.tuning.monitor.render): at 80 x 24 nothing wraps, the
header stays, numbers have fixed decimals and units."""

from __future__ import annotations

import fcntl
import math
import os
import re
import struct
import subprocess
import sys
import termios
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_protocol import load
from walkerd.tuning.monitor import (
    BusMonitor,
    decimals_for,
    fmt_value,
    json_short,
    render,
    signal_formats,
)

PROTO = load()
FORMATS = signal_formats(PROTO)
HEADER = "message"

finite = st.floats(-1e9, 1e9, allow_nan=False, allow_infinity=False)
any_float = st.floats(allow_nan=True, allow_infinity=True)
count = st.integers(0, 10**12)
word = st.text("ABCDEFGHIJKLMNOPQRSTUVWXYZ_", min_size=1, max_size=40)


def signal_value(sig: Any) -> st.SearchStrategy[Any]:
    if sig.choices:
        return st.sampled_from(list(sig.choices.values()))
    if float(sig.scale) == 1.0:
        return st.integers(-(2**31), 2**32)
    return any_float


@st.composite
def snapshots(draw: st.DrawFn) -> dict[str, Any]:
    """Any snapshot of the DBC's messages (a random subset), nodes, status and daemon."""
    names = draw(st.sets(st.sampled_from([m.name for m in PROTO.messages])))
    messages = {}
    for m in PROTO.messages:
        if m.name not in names:
            continue
        messages[m.name] = {
            "id": f"0x{m.frame_id:03X}",
            "count": draw(count),
            "rate_hz": draw(st.floats(0, 1e7)),
            "nominal_hz": 1.0 / m.cycle_time if m.cycle_time else None,
            "age_s": draw(st.none() | finite),
            "e2e_errors": draw(count),
            "lost": draw(count),
            "statuses": {},
            "signals": {s.name: draw(signal_value(s)) for s in m.signals},
        }
    nodes = {
        n: {"alive": draw(st.booleans()), "state": draw(st.none() | word), "age_s": None}
        for n in ("PC", "ENCODER", "FORCE", "BRAKE", "HMI", "IMU", "LOCALISER")
    }
    walkerd = draw(
        st.none()
        | st.fixed_dictionaries(
            {
                "mode": word,
                "fallback_reason": word,
                "passive_index": st.floats(-10, 10),
                "waypoint_index": st.integers(0, 255),
                "pose_uncertain": st.integers(0, 1),
                "speed_limiting": st.integers(0, 1),
                "passive_valid": st.integers(0, 1),
            }
        )
    )
    triple = st.lists(finite, min_size=3, max_size=3)
    daemon = draw(
        st.none()
        | st.fixed_dictionaries(
            {
                "mode": word,
                "reason": word,
                "K": st.none() | st.lists(finite, min_size=2, max_size=2),
                "pose": st.none() | triple,
                "speed": st.none() | st.lists(finite, min_size=2, max_size=2),
                "goal": st.none() | triple,
                "ticks": count,
                "overruns": count,
            }
        )
        | st.fixed_dictionaries({"error": st.text(max_size=200)})
    )
    return {
        "t": 0.0,
        "frames": draw(count),
        "messages": messages,
        "nodes": nodes,
        "walkerd": walkerd,
        "daemon_status": daemon,
        "e2e_errors": draw(count),
        "unknown_ids": draw(st.dictionaries(st.sampled_from(["0x7FF", "0x1ABCDE"]), count)),
        "error_frames": draw(count),
    }


@settings(max_examples=60, deadline=None)  # big snapshots: slow to draw
@given(snapshots(), st.integers(80, 240), st.integers(24, 80))
def test_the_screen_fits_and_keeps_its_header(
    snap: dict[str, Any], width: int, height: int
) -> None:
    lines = render(snap, FORMATS, width=width, height=height).split("\n")
    assert len(lines) <= height
    assert all(len(line) <= width for line in lines), max(lines, key=len)
    assert lines[0].startswith(HEADER)
    assert lines[-1].startswith("frames ") or lines[-1].startswith("  ")  # the totals, last
    assert any(line.startswith("walkerd: ") for line in lines)
    shown = sum(1 for line in lines if line.split(" ", 1)[0] in snap["messages"])
    more = re.search(r"\((\d+) more messages\)", "\n".join(lines))
    assert shown + (int(more.group(1)) if more else 0) == len(snap["messages"])


@settings(max_examples=40, deadline=None)
@given(snapshots())
def test_passive_index_has_three_decimals(snap: dict[str, Any]) -> None:
    text = render(snap, FORMATS, width=80, height=24)
    w = snap["walkerd"]
    if w is None:
        assert "no ControllerStatus seen" in text
        return
    shown = re.search(r"passive index (\S+),", text.replace("\n  ", " "))
    assert shown and re.fullmatch(r"-?\d+\.\d{3}", shown.group(1))
    assert abs(float(shown.group(1)) - w["passive_index"]) <= 0.0005


@given(st.floats(1e-9, 1e3))
def test_decimals_resolve_the_dbc_scale(scale: float) -> None:
    d = decimals_for(scale)
    assert 0 <= d <= 5
    if 1e-5 <= scale < 1:
        assert 10.0**-d <= scale * (1 + 1e-9)  # one unit in the last place resolves a step
        assert d == 0 or 10.0 ** -(d - 1) > scale  # and one decimal fewer would not
    if scale >= 1:
        assert d == 0


def test_signal_formats_come_from_the_dbc() -> None:
    assert FORMATS[("HandleForce", "force")] == (2, "N")
    assert FORMATS[("ControllerStatus", "passive_index")] == (3, "")
    assert FORMATS[("BrakeCommand", "K_r")] == (5, "N.m.s/rad")
    for m in PROTO.messages:
        for s in m.signals:
            d, unit = FORMATS[(m.name, s.name)]
            assert unit == (s.unit or "")
            assert d == (0 if s.scale >= 1 else min(5, math.ceil(-math.log10(s.scale) - 1e-9)))


@given(st.floats(-1e6, 1e6), st.integers(0, 5))
def test_fmt_value_is_fixed_decimals_and_unit(v: float, d: int) -> None:
    text = fmt_value(v, d, "m/s")
    number, unit = text.rsplit(" ", 1)
    assert unit == "m/s"
    assert number == f"{v:.{d}f}"
    assert len(number.partition(".")[2]) == d


def test_a_live_snapshot_at_80_by_24() -> None:
    """A snapshot the monitor made from real frames: every message, a heartbeat each."""
    mon = BusMonitor(PROTO)
    enc = PROTO.message("HandleForce")
    t = 0.0
    for m in PROTO.messages:
        data = bytes(m.length)
        mon.feed(t, m.frame_id, data)
        t += 0.001
    mon.feed(t, enc.frame_id, bytes(enc.length))
    snap = mon.snapshot(t)
    snap["walkerd"] = {"mode": "GUIDING", "fallback_reason": "NONE", "passive_index": 0.408}
    snap["daemon_status"] = {
        "mode": "GUIDING",
        "reason": "none",
        "K": [0.0123456, 0.02],
        "pose": [1.0, 2.0, 0.5],
        "speed": [0.3, -0.05],
        "goal": None,
        "ticks": 1234,
        "overruns": 0,
    }
    text = render(snap, FORMATS, width=80, height=24)
    lines = text.split("\n")
    assert len(lines) <= 24 and all(len(line) <= 80 for line in lines)
    assert "passive index 0.408," in text
    assert "K 0.0123 0.0200 N.m.s/rad" in text and "v 0.30 m/s w -0.05 rad/s" in text
    assert "pose 1.000 2.000 m 0.500 rad" in text.replace("\n  ", " ")


def test_json_short_of_an_unanswered_socket() -> None:
    assert json_short({"error": "no daemon at /run/x"}) == "error no daemon at /run/x"


def test_live_view_on_an_80_by_24_terminal() -> None:
    """walker-monitor on a pseudo-terminal of 80 x 24: every frame it draws (from the cursor's
    home) is at most 24 lines of at most 80 columns, the header first."""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    argv = ["--interface", "virtual", "--channel", "pty", "--duration", "2.0", "--interval", "0.3"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "walkerd.cli.walker_monitor", *argv],
        stdin=subprocess.DEVNULL,
        stdout=slave,
        stderr=subprocess.PIPE,
        env=env,
    )
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # the slave's last holder has gone
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert proc.wait(timeout=60) == 0
    text = b"".join(chunks).decode().replace("\r\n", "\n")
    frames = text.split("\x1b[H")[1:]
    assert frames, text
    *drawn, last = frames
    drawn.append(last[: last.index("\x1b[J")])  # then the final snapshot, printed below
    for frame in drawn:
        lines = re.sub(r"\x1b\[[JK]", "", frame).split("\n")
        assert len(lines) <= 24 and all(len(line) <= 80 for line in lines)
        assert lines[0].startswith(HEADER)
