"""The tests' shared kit: one copy of what many test files need.

``tests/conftest.py`` puts this folder on ``sys.path`` (with ``--import-mode=importlib`` a
test cannot import a conftest), as ``tests/protocol/conftest.py`` does for its
``protocol_*.py`` helpers; a test writes ``from testkit import ...``. The fixtures of
``tests/conftest.py`` (``cfg``, ``proto``, ``env``, ``planner``, ``ports``) are built from it.

- :data:`CFG`, :data:`PROTO`: the default config and the protocol, the very objects the
  ``cfg`` and ``proto`` fixtures give, for module-level use (hypothesis strategies,
  parametrize lists, helpers); :func:`environment`: the daemon's ``Env`` of the two.
- :data:`PAPER_WALKER`: the walker of the paper's Section V, for the model's own tests.
- :data:`ROOT`, :func:`scenario`: the repository and its scenario files.
- :func:`port_pair`: two ports on a fresh channel of python-can's virtual bus.
- :func:`walk`, :class:`Run`: the two-port virtual rig (:func:`walkerd.rig.pair.build_pair`,
  the daemon's loop and the plant emulator) on the simulated clock, exact to the tick.
- :func:`assert_safe_gains`, :func:`assert_safe_tick`, :func:`assert_always_safe`,
  :func:`assert_passive`: the "always safe" assertions.
- :func:`meter`, :func:`call_json`: a free CPU meter for the pure tick step; a command's
  ``main`` run with ``--json``.
- :func:`plan_situations`: hypothesis's states, targets ahead, pushes and yaw moments for
  the planner's property tests.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import uuid
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import pytest
from hypothesis import strategies as st

from firmware_protocol import Protocol, load
from walkerd.config import WalkerConfig, load_config
from walkerd.control.model import WalkerParams
from walkerd.daemon.env import Env
from walkerd.daemon.loop import Loop
from walkerd.daemon.tick import Mode, TickOutput
from walkerd.io.bus import CanPort, open_bus
from walkerd.io.clock import SimClock
from walkerd.rig.emulator import PlantEmulator
from walkerd.rig.pair import build_pair
from walkerd.sim.scenario import Scenario, load_scenario
from walkerd.sim.simulator import REST_SPEED

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
SHORT_WALK = """name: {name}
start: [0.0, 0.0, 1.5707963267948966]
goal: [0.0, {length}, 1.5707963267948966]
force: {{profile: paper, f_p: {f}}}
duration_s: 30
stand_s: 0
"""
"""A short straight walk's scenario (``.format(name=, f=N, length=m)``): a push of ``f`` N,
``length`` m ahead."""

CFG: WalkerConfig = load_config()
PROTO: Protocol = load()
BRAKE_FAULTS = PROTO.message("BrakeStatus").fault_flags
"""The brake node's fault flags (walker.dbc)."""
# The walker of the paper's Section V, written out (independent of the config's loading).
PAPER_WALKER = WalkerParams(m=50.0, I=11.56, r=0.0616, b=0.34)

T = TypeVar("T")


@functools.cache
def environment() -> Env:
    """The daemon's environment for :data:`CFG` and :data:`PROTO` (built once)."""
    return Env.build(CFG, PROTO)


def scenario(name: str = "s-shape", **changes: object) -> Scenario:
    """``scenarios/NAME.yaml``, with ``changes`` replaced."""
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    return dataclasses.replace(sc, **changes) if changes else sc


@contextmanager
def port_pair(prefix: str = "test") -> Iterator[tuple[CanPort, CanPort]]:
    """Two ports on a fresh channel of python-can's in-process virtual bus (closed after)."""
    channel = f"{prefix}-{uuid.uuid4().hex}"
    a, b = CanPort(open_bus("virtual", channel)), CanPort(open_bus("virtual", channel))
    try:
        yield a, b
    finally:
        a.close()
        b.close()


# -- the two-port virtual rig ----------------------------------------------------------------


@dataclass
class Run:
    loop: Loop
    emu: PlantEmulator
    clock: SimClock
    outs: list[TickOutput] = field(default_factory=list)

    def between(self, t0: float, t1: float) -> list[TickOutput]:
        return [o for o in self.outs if t0 <= o.t < t1]

    def first(self, pred: Callable[[TickOutput], bool], after: float = 0.0) -> TickOutput | None:
        return next((o for o in self.outs if o.t >= after and pred(o)), None)


STAND_S = 10.0
"""The rig walks' standing time before the scenario starts, s (:func:`walk`): the gyro's bias
known to 1.6e-4 rad/s, some 3 cm at the end of the S-shape."""


def walk(
    sc: Scenario,
    cfg: WalkerConfig,
    until: float,
    *,
    env_guide=None,
    actions: dict[float, Callable[[Run], None]] | None = None,
    stop_at_rest: bool = False,
    record: str | None = None,
    stand_s: float = STAND_S,
) -> Run:
    """Run the daemon loop against the emulator until ``until`` (s) of simulated time.

    ``actions[t](run)`` runs before the first tick at or after ``t``; ``env_guide``
    replaces the guidance step; ``record`` is a tick recording to write. The walker stands
    ``stand_s`` (s) before the scenario starts at ``t = 0`` (the clock starts at
    ``-stand_s``): the daemon learns the gyro's bias, as it does on a walker parked before a
    walk."""
    clock = SimClock(-stand_s)
    outs: list[TickOutput] = []
    loop, emu = build_pair(
        sc,
        cfg,
        clock,
        PROTO,
        guide=env_guide,
        record=record,
        on_tick=outs.append,
        stand_s=stand_s,
    )
    clock.hooks.append(emu.advance_to)
    run = Run(loop, emu, clock, outs)
    pending = sorted((actions or {}).items())

    def stop() -> bool:
        while pending and clock.now() >= pending[0][0]:
            pending.pop(0)[1](run)
        return (
            stop_at_rest
            and emu.reached_at is not None
            and abs(emu.state.v) < REST_SPEED
            and bool(outs)
            and outs[-1].mode is Mode.REACHED
        )

    try:
        loop.run(stop=stop, until=until, origin=0.0)
    finally:
        loop.port.close()
        emu.port.close()
    return run


# -- the "always safe" assertions ------------------------------------------------------------


def assert_safe_gains(
    K_r: float, K_l: float, K_max: float, Kc: tuple[float, float], *, kc: bool
) -> None:
    """One command's gains: finite, ``0 <= K <= K_max``, and exactly ``Kc`` when ``kc``
    (the controller is not guiding)."""
    assert math.isfinite(K_r) and math.isfinite(K_l), (K_r, K_l)
    assert 0.0 <= K_r <= K_max and 0.0 <= K_l <= K_max, (K_r, K_l, K_max)
    if kc:
        assert (K_r, K_l) == Kc, (K_r, K_l, Kc)


def assert_safe_tick(out: TickOutput, cfg: WalkerConfig) -> None:
    """One tick of the daemon: safe gains, ``Kc`` and brake mode DAMP outside GUIDING (or,
    while a speed monitor acts, equal gains from ``Kc`` up to ``K_max``), brake mode GUIDE
    while guiding."""
    guiding = out.mode is Mode.GUIDING
    if out.speed_limiting:
        assert_safe_gains(out.K_r, out.K_l, cfg.brake.K_max, cfg.controller.Kc, kc=False)
        assert out.K_r == out.K_l and out.K_r >= min(cfg.controller.Kc), (out.t, out.K_r, out.K_l)
    else:
        assert_safe_gains(out.K_r, out.K_l, cfg.brake.K_max, cfg.controller.Kc, kc=not guiding)
    assert out.brake_mode == ("GUIDE" if guiding else "DAMP"), (out.t, out.mode, out.brake_mode)


def assert_always_safe(run: Run, cfg: WalkerConfig) -> None:
    """A whole walk: every tick safe, and the commands never absent longer than the brake
    node's timeout (it never fell back on its own after the boot)."""
    for o in run.outs:
        assert_safe_tick(o, cfg)
    assert all(src == "command" for *_, src in run.emu.gain_log[1:])
    assert not run.emu.brake_fallback


def assert_passive(min_gain: float, max_forward_torque: float, max_brake_power: float) -> None:
    """Passive throughout: gains never negative, brake torque never forward, power never in."""
    assert min_gain >= 0.0, min_gain
    assert max_forward_torque <= 0.0, max_forward_torque
    assert max_brake_power <= 0.0, max_brake_power


def assert_summary_passive(summary: Mapping[str, Any]) -> None:
    """:func:`assert_passive` of a walker-sim (or ``walkerd demo``) summary."""
    assert_passive(
        summary["min_gain"], summary["max_forward_torque_Nm"], summary["max_brake_power_W"]
    )


# -- small helpers ---------------------------------------------------------------------------


def meter(fn: Callable[[], T]) -> tuple[T, float]:
    """The pure tick step's CPU meter, free: ``fn()`` costs nothing."""
    return fn(), 0.0


def call_json(
    main: Callable[[list[str]], int], capsys: pytest.CaptureFixture[str], *argv: object
) -> tuple[int, dict, str]:
    """A command's ``main(argv + ["--json"])``: exit code, the JSON it printed ({} if none),
    stderr."""
    code = main([str(a) for a in argv] + ["--json"])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if out.strip() else {}), err


def plan_situations(min_distance_m: float = 0.2) -> st.SearchStrategy[tuple[float, ...]]:
    """``(heading, v, w, distance, bearing, heading change, F, M)``: a state (rad, m/s, rad/s)
    at the origin, a target ``distance`` (m, at least ``min_distance_m``) ahead at
    ``bearing`` (rad) with the heading changed by ``heading change`` (rad), a push ``F`` (N)
    and a yaw moment ``M`` (N m): the planner's inputs for its property tests."""
    return st.tuples(
        st.floats(-math.pi, math.pi),
        st.floats(0.03, 0.6),
        st.floats(-0.3, 0.3),
        st.floats(min_distance_m, 8.0),
        st.floats(-1.3, 1.3),
        st.floats(-1.6, 1.6),
        st.floats(0.1, 40.0),
        st.floats(-3.0, 3.0),
    )
