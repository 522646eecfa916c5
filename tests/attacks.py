"""The attacks of issue 11 on the virtual bus: the S-shape of Section V walked through the
daemon and the emulator (:func:`testkit.walk`, the simulated clock, exact to the tick) with
one attack from a scenario file's ``faults:`` (written next to the test, loaded with
:func:`walkerd.sim.scenario.load_scenario` as ``walker-plant --scenario`` would).

:func:`attack` samples the true pose (the emulator's plant) against the daemon's belief (its
odometry) at :data:`SAMPLE_AT`, so that a test can tell whether bad frames were integrated.
Used by ``tests/daemon/test_frame_integrity.py`` and ``tests/daemon/test_plausibility.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from testkit import CFG, SCENARIOS, Run, walk

from walkerd.daemon.tick import Mode, TickOutput
from walkerd.sim.scenario import Scenario, load_scenario

ATTACK_AT = 10.0
"""The attacks' start, s of scenario time: the walker is guiding at about 0.26 m/s by then."""
GOAL = (6.0, 6.0)
"""The S-shape's goal (m)."""
SAMPLE_AT = tuple(ATTACK_AT + dt for dt in (-0.01, 0.5, 2.0, 5.0, 10.0))
"""When the true pose is compared with the believed one, s."""
REACHED_NEAR_M = 0.1
"""A REACHED declared with the walker farther than this from the goal is "far" (m): the
clean S-shape reaches it 0.049 m off, the issue's attacks up to 14 m off."""


@dataclass(frozen=True)
class PoseError:
    """The believed pose against the true one at one time: distance (m), heading (rad,
    true minus believed)."""

    position: float
    heading: float


@dataclass
class Attack:
    """An attacked walk and its samples (:data:`SAMPLE_AT`)."""

    run: Run
    errors: dict[float, PoseError] = field(default_factory=dict)

    def first_fault(self, after: float = ATTACK_AT - 0.5) -> TickOutput | None:
        """The first FAULT tick after ``after`` (s)."""
        return self.run.first(lambda o: o.mode is Mode.FAULT, after=after)

    def first_reason(self, reason: str) -> TickOutput | None:
        """The first tick with ``reason`` among its faults (or as its reason)."""
        return self.run.first(lambda o: o.reason == reason or reason in o.faults)

    def reached_distance(self) -> float | None:
        """The true distance (m) from the goal at the first REACHED tick, None if none."""
        first = self.run.first(lambda o: o.mode is Mode.REACHED)
        if first is None:
            return None
        tr = self.run.emu.trace()
        i = min(int(np.searchsorted(tr["t"], first.t)), len(tr["t"]) - 1)
        return math.hypot(tr["x"][i] - GOAL[0], tr["y"][i] - GOAL[1])

    def events(self, name: str) -> list[tuple[float, dict[str, Any]]]:
        """Every event ``name``: its tick time and fields."""
        return [(o.t, f) for o in self.run.outs for n, f in o.events if n == name]


def attack_scenario(tmp: Path, *faults: Mapping[str, Any]) -> Scenario:
    """``scenarios/s-shape.yaml`` with ``faults:``, as a scenario file in ``tmp``."""
    text = (SCENARIOS / "s-shape.yaml").read_text()
    path = tmp / "attack.yaml"
    path.write_text(text + yaml.safe_dump({"faults": [dict(f) for f in faults]}))
    return load_scenario(path, CFG)


def brake_fault_from(t0: float) -> dict[float, Callable[[Run], None]]:
    """An action for :func:`walk`: from ``t0`` (s) the brake node reports ``fault_servo_r``
    (a genuine servo fault, for a spoofer to hide)."""

    def act(run: Run) -> None:
        emu = run.emu
        signals = emu._signals

        def faulty(name: str, tau: float) -> dict[str, float | int | str]:
            sig = signals(name, tau)
            if name == "BrakeStatus":
                sig["fault_servo_r"] = 1
            return sig

        emu._signals = faulty  # type: ignore[method-assign]

    return {t0: act}


def attack(
    tmp: Path,
    *faults: Mapping[str, Any],
    until: float = 80.0,
    actions: dict[float, Callable[[Run], None]] | None = None,
) -> Attack:
    """The S-shape with ``faults`` until at rest at the goal or ``until`` (s)."""
    errors: dict[float, PoseError] = {}

    def sample(t: float) -> Callable[[Run], None]:
        def act(run: Run) -> None:
            st, est = run.emu.state, run.loop.state.estimate
            assert est is not None
            o = est.odometry
            errors[t] = PoseError(math.hypot(st.x - o.x, st.y - o.y), st.theta - o.theta)

        return act

    acts = {t: sample(t) for t in SAMPLE_AT}
    acts.update(actions or {})
    run = walk(attack_scenario(tmp, *faults), CFG, until=until, actions=acts, stop_at_rest=True)
    return Attack(run, errors)
