"""Logging: a start-up-to-stop run logs mode transitions, faults, rate-limited warnings and a
periodic health line, and nothing per tick."""

from __future__ import annotations

import dataclasses

from structlog.testing import capture_logs
from testkit import Run, scenario, walk

from walkerd.config import WalkerConfig
from walkerd.control.guidance import step as guidance_step
from walkerd.rig.faults import FaultSpec


def walk_now(*args, **kw) -> Run:
    """testkit.walk without the standing first (the log lines from start-up are counted)."""
    return walk(*args, stand_s=0.0, **kw)


def test_health_line_transitions_and_rate_limited_warnings(cfg: WalkerConfig) -> None:
    cfg = dataclasses.replace(cfg, daemon=dataclasses.replace(cfg.daemon, health_period_s=2.0))
    ref: list[Run] = []

    def guide(gs, t, *a, **k):
        out = guidance_step(gs, t, *a, **k)
        if 4.0 <= t < 6.0:
            ref[0].clock.charge(0.025)
        return out

    f = FaultSpec(
        kind="corrupt_crc", node="force", message="HandleForce", start_s=7.0, duration_s=0.05
    )
    with capture_logs() as logs:
        run = walk_now(
            scenario(faults=(f,)), cfg, until=10.0, env_guide=guide, actions={0.0: ref.append}
        )
    events = [e["event"] for e in logs]
    assert len(logs) < 40 and len(run.outs) > 700  # nothing per tick
    health = [e for e in logs if e["event"] == "health"]
    assert len(health) == 4  # at 2, 4, 6, 8 s
    h = health[1]
    for key in ("tick_rate_hz", "lateness_s", "exec_s", "cpu_s", "overruns", "frames"):
        assert key in h
    assert set(h["lateness_s"]) == {"p50", "p99", "max"}
    assert h["frames"]["EncoderData"]["received"] == 200
    assert h["frames"]["EncoderData"]["rejected"] == 0
    assert abs(h["tick_rate_hz"] - 100.0) < 1.0
    after = health[2]  # 4-6 s: every tick 25 ms late
    assert after["overruns"] > 100 and after["tick_rate_hz"] < 40
    warnings = [e for e in logs if e["event"] == "tick_overrun"]
    assert 1 <= len(warnings) <= 2  # rate-limited: once per 5 s
    assert "fault" in events and "fault_cleared" in events
    modes = [(e["from"], e["to"]) for e in logs if e["event"] == "mode"]
    assert modes[0] == ("STARTING", "STANDBY") and ("GUIDING", "FAULT") in modes
    assert events[-1] == "stopped"
