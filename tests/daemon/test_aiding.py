"""The sensors that aid the odometry (issue 10), through the daemon's loop against the
emulator on the simulated clock: the gyro (ImuData) lost and back, a walker without one,
pose fixes over CAN on a walker whose wheel radii are 7 % off, pose fixes over the control
socket (an implausible one, invalid ones, a consistent one: the Kalman correction), and an
uncertain pose made certain by a fix.

References are the emulator's truth (``run.emu.state``, its trace), the DBC (periods,
timeouts, scales) and independent arithmetic (numpy for the Kalman correction); the daemon's
own numbers are compared with them, not with numbers copied from a run. A twin run without
the command is the reference for "the estimate unchanged" (every run is deterministic).

(The rebase, the overconfident default and the uncounted rejections these tests found were
fixed: a pose made uncertain widens the fused covariance, ``odometry_scale_sigma`` is 1 %,
every rejected fix is counted.)"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from structlog.testing import capture_logs
from testkit import PROTO, Run, assert_always_safe, scenario, walk

from walkerd.config import WalkerConfig
from walkerd.control.localiser import Localiser
from walkerd.daemon.loop import EVENT_LEVELS
from walkerd.daemon.tick import CERTAIN_SIGMA_M, Command, CommandKind, DaemonState, Mode
from walkerd.io.control_socket import Request, Verb, parse
from walkerd.rig.faults import FaultSpec
from walkerd.sim.plant import PlantState
from walkerd.sim.scenario import PoseFixSpec, Scenario
from walkerd.sim.simulator import REST_SPEED

TICK = 0.01
IMU = PROTO.message("ImuData")
GYRO_PERIOD, GYRO_TIMEOUT = float(IMU.period_s), float(IMU.timeout_s)
FIX_MSG = PROTO.message("PoseFix")
FIX_XY_QUANTUM = float(FIX_MSG.signal("x").scale)  # m (16 mm)
CHI2_2DOF_99 = -2.0 * math.log(0.01)  # 9.21: a 2-d Gaussian's squared radius, 99 %
LOCALISER = PoseFixSpec(period_s=1.0, noise_m=0.05, noise_rad=0.02)


# -- the harness: snapshots of the daemon and the truth at chosen times -------------------


@dataclass(frozen=True)
class Snap:
    """The daemon's state and status object, and the true plant state, before the tick at
    ``t`` (an action runs before the first tick at or after its time)."""

    t: float
    state: DaemonState
    status: dict[str, Any]
    truth: PlantState

    @property
    def fused(self) -> Localiser:
        est = self.state.estimate
        assert est is not None and est.fused is not None
        return est.fused


@dataclass
class Probe:
    """Actions for :func:`walk`: snapshots at ``times``, and ``extra`` actions of their own
    (run after the snapshot of the same time)."""

    times: tuple[float, ...] = ()
    extra: dict[float, Callable[[Run], None]] = field(default_factory=dict)
    snaps: dict[float, Snap] = field(default_factory=dict)

    def actions(self) -> dict[float, Callable[[Run], None]]:
        acts: dict[float, Callable[[Run], None]] = {}
        for t in sorted({*self.times, *self.extra}):
            acts[t] = self._at(t)
        return acts

    def _at(self, t: float) -> Callable[[Run], None]:
        def act(run: Run) -> None:
            if t in self.times:
                loop = run.loop
                self.snaps[t] = Snap(
                    run.clock.now(), loop.state, loop.status(), copy.copy(run.emu.state)
                )
            if t in self.extra:
                self.extra[t](run)

        return act


def events(run: Run, name: str) -> list[tuple[float, dict[str, Any]]]:
    """Every ``name`` event of the run: its tick time and fields."""
    return [(o.t, f) for o in run.outs for n, f in o.events if n == name]


def position_error(fused: Localiser, truth: PlantState) -> float:
    p = fused.pose
    return math.hypot(p.x - truth.x, p.y - truth.y)


def final_position_error(run: Run) -> float:
    est = run.loop.state.estimate
    assert est is not None and est.fused is not None
    return position_error(est.fused, run.emu.state)


def path_length(run: Run) -> float:
    """The distance the walker truly travelled (the emulator's trace, every 10 ms), m."""
    tr = run.emu.trace()
    return float(np.sum(np.hypot(np.diff(tr["x"]), np.diff(tr["y"]))))


def assert_reached(run: Run) -> None:
    """The truth met the stop criterion and the daemon ended the walk in REACHED."""
    assert run.emu.reached_at is not None
    assert run.outs[-1].mode is Mode.REACHED, run.outs[-1]


def with_sensors(sc: Scenario, **changes: object) -> Scenario:
    return dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, **changes))


def queue(cmd: Command) -> Callable[[Run], None]:
    """An action that queues ``cmd`` for the next tick, as the control socket does."""
    return lambda run: run.loop._commands.append(cmd)


def request(line: str) -> Callable[[Run], None]:
    """An action that hands the control socket's request ``line`` to the loop's handler (as
    ``ControlServer.poll`` does): the request's answer must be ok."""

    def act(run: Run) -> None:
        req = parse(line)
        assert isinstance(req, Request), req
        assert run.loop._handle(req) == {"ok": True}

    return act


# -- 1. the gyro lost mid-walk -------------------------------------------------------------

T_GYRO, DUR_GYRO = 3.0, 2.0  # in the S-shape's first turn (some 0.3 rad in the window)


def test_gyro_loss_is_no_fault_the_heading_follows_the_odometry(
    cfg: WalkerConfig, default_structlog: None
) -> None:
    """The IMU node silent for 2 s mid-walk: ``gyro_lost`` (a warning) once its last frame is
    older than ImuData's timeout, no fault, still GUIDING; meanwhile the fused heading turns
    as the wheel odometry's does (the walker is turning: a heading held for want of gyro
    samples would not); ``gyro_restored`` at its first frame after the window; the status
    says ``lost`` in between; the walk reaches the goal."""
    T, DUR = T_GYRO, DUR_GYRO
    fault = FaultSpec(kind="silent", node="imu", start_s=T, duration_s=DUR)
    a, b = T + GYRO_TIMEOUT + 2 * TICK, T + DUR  # lost by a; still lost before the tick at b
    probe = Probe(times=(T - 0.5, T, a, T + 1.0, b, T + DUR + 0.5))
    with capture_logs() as logs:
        run = walk(
            scenario(faults=(fault,)),
            cfg,
            until=80.0,
            stop_at_rest=True,
            actions=probe.actions(),
        )
    s = probe.snaps

    # The last frame before the window is read at the tick at T at the latest (at T - 4 ms
    # by the DBC's phase): stale one timeout after the tick it was read in.
    lost = events(run, "gyro_lost")
    assert len(lost) == 1, lost
    t_lost, fields = lost[0]
    assert T - GYRO_PERIOD + GYRO_TIMEOUT < t_lost <= T + GYRO_TIMEOUT + TICK + 1e-9, t_lost
    assert fields["heading"] == "odometry" and fields["last"] <= T + 1e-9
    restored = events(run, "gyro_restored")
    assert len(restored) == 1, restored
    assert T + DUR < restored[0][0] <= T + DUR + GYRO_PERIOD + TICK + 1e-9, restored
    assert EVENT_LEVELS["gyro_lost"] == "warning"
    assert any(e["event"] == "gyro_lost" and e["log_level"] == "warning" for e in logs)

    # No fault, no fault reason: the walk guides on through the outage.
    assert not [o for o in run.outs if o.mode is Mode.FAULT or o.faults]
    window = run.between(T - 1.0, T + DUR + 1.0)
    assert window and all(o.mode is Mode.GUIDING for o in window)

    # The status object.
    assert s[T - 0.5].status["gyro"] == "ok"
    assert s[a].status["gyro"] == "lost" and s[T + 1.0].status["gyro"] == "lost"
    assert s[T + DUR + 0.5].status["gyro"] == "ok"

    # The heading from a to b: the fused one turns as the odometry's does (no gyro sample
    # came in between: a heading from the gyro alone would not have moved).
    odo_turn = s[b].state.estimate.odometry.theta - s[a].state.estimate.odometry.theta
    fused_turn = s[b].fused.pose.theta - s[a].fused.pose.theta
    true_turn = s[b].truth.theta - s[a].truth.theta
    assert abs(true_turn) > 0.1 and abs(odo_turn - true_turn) < 0.01 * abs(true_turn)
    assert fused_turn == pytest.approx(odo_turn, abs=1e-3)
    # ... and stays near the truth: off by what it had at T, plus the turn it missed in the
    # timeout before the loss (no gyro sample, and the odometry's heading not yet used).
    missed = abs(s[a].truth.theta - s[T].truth.theta)
    err_T = abs(s[T].fused.pose.theta - s[T].truth.theta)
    for t in (a, T + 1.0, b):
        assert abs(s[t].fused.pose.theta - s[t].truth.theta) <= err_T + missed + 0.003, t
    assert_reached(run)
    assert_always_safe(run, cfg)


# -- 2. no gyro at all (the paper's walker) ----------------------------------------------------


def test_a_walker_without_a_gyro_never_loses_one_and_reaches_the_goal(cfg: WalkerConfig) -> None:
    """``sensors.gyro: null`` (no IMU node, the paper's walker): no ImuData frame, never a
    ``gyro_lost`` event (a gyro never heard is not lost), status ``gyro: none``, the fused
    heading is the odometry's, and the walk reaches the goal."""
    probe = Probe(times=(10.0,))
    run = walk(
        with_sensors(scenario(), gyro=None),
        cfg,
        until=80.0,
        stop_at_rest=True,
        actions=probe.actions(),
    )
    assert run.loop.status()["frames"]["ImuData"].get("ok", 0) == 0
    assert not events(run, "gyro_lost") and not events(run, "gyro_restored")
    assert probe.snaps[10.0].status["gyro"] == "none"
    assert run.loop.status()["gyro"] == "none"
    for est in (probe.snaps[10.0].state.estimate, run.loop.state.estimate):
        assert est is not None and est.fused is not None
        assert est.fused.pose.theta == pytest.approx(est.odometry.theta, abs=1e-6)
    assert not [o for o in run.outs if o.mode is Mode.FAULT]
    assert_reached(run)
    assert_always_safe(run, cfg)


# -- 3. pose fixes over CAN on a walker whose radii are 7 % off ------------------------------


def radii_7pct(fixes: bool) -> Scenario:
    """Table I's walker: both wheel radii 7 % below the model, no gyro, no calibration;
    with an external localiser's fix every second (5 cm, 0.02 rad) or without."""
    sc = scenario("realistic/table1-radii-7pct-posefix")
    assert (sc.plant.r_scale_r, sc.plant.r_scale_l) == (0.93, 0.93) and sc.sensors.gyro is None
    assert sc.sensors.pose_fix == LOCALISER
    return sc if fixes else with_sensors(sc, pose_fix=None)


@pytest.fixture(scope="module")
def radii_runs(cfg: WalkerConfig) -> dict[str, Run]:
    """The walk with and without pose fixes (stopped at rest after REACHED)."""
    return {
        name: walk(radii_7pct(name == "fixes"), cfg, until=70.0, stop_at_rest=True)
        for name in ("fixes", "none")
    }


@pytest.mark.slow  # two whole walks (shared with the next tests)
def test_pose_fixes_over_can_are_fused(radii_runs: dict[str, Run], cfg: WalkerConfig) -> None:
    """Each PoseFix frame read is one ``pose_fix`` (fused) or ``pose_fix_rejected`` event;
    the counters (state and status) agree with the events; nearly all are taken."""
    run = radii_runs["fixes"]
    got = run.loop.status()
    read = got["frames"]["PoseFix"]["ok"]
    accepted, rejected = events(run, "pose_fix"), events(run, "pose_fix_rejected")
    assert read >= 30  # a fix a second over a walk of more than 30 s
    assert len(accepted) + len(rejected) == read
    assert all(f["source"] == "can" for _, f in accepted + rejected)
    assert all(f["why"] == "implausible" for _, f in rejected)
    assert all(f["d2"] <= cfg.estimator.fix_gate for _, f in accepted)
    assert all(f["d2"] > cfg.estimator.fix_gate for _, f in rejected)
    a = run.loop.state.aiding
    assert (a.fixes_accepted, a.fixes_rejected) == (len(accepted), len(rejected))
    assert got["pose_fixes"] == {"accepted": len(accepted), "rejected": len(rejected)}
    assert len(accepted) >= 0.9 * read
    assert got["pose_sigma"] is not None and got["gyro"] == "none"
    none = radii_runs["none"].loop.status()
    assert none["pose_fixes"] == {"accepted": 0, "rejected": 0}
    assert not events(radii_runs["none"], "pose_fix")
    for r in radii_runs.values():
        assert_always_safe(r, cfg)


@pytest.mark.slow
def test_pose_fixes_bound_the_estimate_on_a_walker_with_wrong_radii(
    radii_runs: dict[str, Run],
) -> None:
    """At the end (the walker at rest), with fixes the estimate is within what one fix
    alone gives of the truth: the 99 % radius of the fix's position noise (the localiser's
    noise and the DBC's 16 mm quantisation, per axis) plus the odometry's drift over one fix
    period at the walk's top speed (the radii's 7.5 % over-reading). Without fixes the
    odometry over-reads the path by about that 7.5 %; with them it is several times better."""
    fix, none = radii_runs["fixes"], radii_runs["none"]
    for r in (fix, none):
        assert abs(r.emu.state.v) < REST_SPEED
    over_read = 1.0 / 0.93 - 1.0  # distance the model's radius reads per true distance, -1
    sigma_axis = math.hypot(LOCALISER.noise_m, FIX_XY_QUANTUM / math.sqrt(12.0))
    v_top = float(np.max(np.abs(fix.emu.trace()["v"])))
    bound = math.sqrt(CHI2_2DOF_99) * sigma_axis + LOCALISER.period_s * v_top * over_read
    err_fix, err_none = final_position_error(fix), final_position_error(none)
    assert err_fix <= bound, (err_fix, bound)
    assert err_none >= 0.5 * over_read * path_length(none), (err_none, path_length(none))
    assert err_fix <= err_none / 4.0, (err_fix, err_none)
    assert_reached(fix)


@pytest.mark.slow
def test_an_honest_localisers_fixes_are_all_taken_and_the_sigma_is_honest(
    radii_runs: dict[str, Run],
) -> None:
    """The localiser states at least its true noise (DBC's log2 scale rounds 0.05 m up to
    0.0625 m), so with a consistent estimate its fixes fall inside the 99.9 % gate: none
    rejected; the truth at the end within the 99 % radius of the stated position sigma."""
    run = radii_runs["fixes"]
    assert not events(run, "pose_fix_rejected")
    sigma_xy = run.loop.status()["pose_sigma"][0]
    assert final_position_error(run) <= math.sqrt(CHI2_2DOF_99) * sigma_xy


# -- 4. pose fixes over the control socket -----------------------------------------------------


@pytest.mark.parametrize(
    ("line", "want"),
    [
        ("pose-fix 1.5 -2 0.25 0.05 0.02", Request(Verb.POSE_FIX, (1.5, -2.0, 0.25), (0.05, 0.02))),
        ("POSE-FIX 0 0 0 0 0", Request(Verb.POSE_FIX, (0.0, 0.0, 0.0), (0.0, 0.0))),
        ("pose-fix 1 2 3 nan 0.02", "pose-fix: values must be finite"),
        ("pose-fix 1 2 3 0.05 inf", "pose-fix: values must be finite"),
        ("pose-fix nan 2 3 0.05 0.02", "pose-fix: values must be finite"),
        ("pose-fix 1 -inf 3 0.05 0.02", "pose-fix: values must be finite"),
        ("pose-fix 1 2 3 -0.05 0.02", "pose-fix: the sigmas must not be negative"),
        ("pose-fix 1 2 3 0.05 -1e-9", "pose-fix: the sigmas must not be negative"),
        ("pose-fix 1 2 3 0.05", "pose-fix takes X Y THETA SIGMA_XY SIGMA_THETA"),
        ("pose-fix 1 2 3 0.05 0.02 7", "pose-fix takes X Y THETA SIGMA_XY SIGMA_THETA"),
        ("pose-fix 1 2 three 0.05 0.02", "pose-fix: not numbers"),
    ],
)
def test_the_control_socket_parses_pose_fix(line: str, want: Request | str) -> None:
    got = parse(line)
    if isinstance(want, Request):
        assert got == want
    else:
        assert isinstance(got, str) and got.startswith(want), got


T_SPOOF, T_INVALID, T_FIX = 3.0, 4.0, 5.0
INVALID_FIXES = (
    ((math.nan, 0.0, 0.0), (0.05, 0.02)),
    ((0.0, 0.0, 0.0), (-0.05, 0.02)),
    ((0.0, 0.0, 0.0), (0.05, -0.02)),
    ((0.0, 0.0, 0.0), (math.inf, 0.02)),
    ((0.0, math.inf, 0.0), (0.05, 0.02)),
)


@dataclass(frozen=True)
class FixRuns:
    """The twin runs, their probes, and the consistent fix sent: pose (m, m, rad), sigma."""

    base: Run
    spoofed: Run
    base_probe: Probe
    probe: Probe
    fix: tuple[tuple[float, float, float], tuple[float, float]]


@pytest.fixture(scope="module")
def fix_runs(cfg: WalkerConfig) -> FixRuns:
    """The S-shape (gyro, no localiser) twice: as is, and with control-socket pose fixes: at
    T_SPOOF one 5 m off the estimate with sigma 0.01 (a spoof), at T_INVALID invalid ones
    (as only a direct command can bring: the socket refuses them), at T_FIX a consistent one
    (0.8 sigma off on each axis, with the estimate's own sigma: a Kalman gain near 1/2)."""
    times = (T_SPOOF, T_FIX, T_FIX + TICK, T_FIX + 1.0)
    sent: list[tuple[tuple[float, float, float], tuple[float, float]]] = []

    def spoof(run: Run) -> None:
        p = run.loop.state.estimate.fused.pose  # type: ignore[union-attr]
        request(f"pose-fix {p.x + 5.0!r} {p.y!r} {p.theta!r} 0.01 0.01")(run)

    def invalid(run: Run) -> None:
        for pose, sigma in INVALID_FIXES:
            queue(Command(CommandKind.POSE_FIX, pose, sigma))(run)

    def consistent(run: Run) -> None:
        p = run.loop.state.estimate.fused.pose  # type: ignore[union-attr]
        sxy, sth = p.sigma_xy, p.sigma_theta
        pose = (p.x + 0.8 * sxy, p.y - 0.8 * sxy, p.theta + 0.8 * sth)
        sent.append((pose, (sxy, sth)))
        request("pose-fix " + " ".join(repr(v) for v in (*pose, sxy, sth)))(run)

    base_probe = Probe(times=times)
    probe = Probe(times=times, extra={T_SPOOF: spoof, T_INVALID: invalid, T_FIX: consistent})
    base = walk(scenario(), cfg, until=T_FIX + 1.5, actions=base_probe.actions())
    spoofed = walk(scenario(), cfg, until=T_FIX + 1.5, actions=probe.actions())
    assert len(sent) == 1
    return FixRuns(base, spoofed, base_probe, probe, sent[0])


def test_an_implausible_fix_is_rejected_and_changes_nothing(
    fix_runs: FixRuns, cfg: WalkerConfig
) -> None:
    """A fix 5 m off with sigma 0.01 (a spoofed localiser): ``pose_fix_rejected``, why
    ``implausible`` (its d2 far beyond the gate), a warning; counted in the status; and the
    estimate and every decision as in the run without it, bit for bit."""
    rejected = events(fix_runs.spoofed, "pose_fix_rejected")
    spoof = [(t, f) for t, f in rejected if f["why"] == "implausible"]
    assert len(spoof) == 1
    t, f = spoof[0]
    assert t == pytest.approx(T_SPOOF) and f["source"] == "command"
    assert f["d2"] > 1000 * cfg.estimator.fix_gate
    assert f["sigma"] == [0.01, 0.01]
    assert EVENT_LEVELS["pose_fix_rejected"] == "warning"
    # Before the consistent fix, the twin runs are the same: estimate, guidance, gains.
    base, spoofed = fix_runs.base_probe.snaps[T_FIX], fix_runs.probe.snaps[T_FIX]
    assert spoofed.state.estimate == base.state.estimate
    assert spoofed.state.guidance.index == base.state.guidance.index
    same = [(o.t, o.mode, o.K_r, o.K_l) for o in fix_runs.base.outs if o.t < T_FIX]
    assert [(o.t, o.mode, o.K_r, o.K_l) for o in fix_runs.spoofed.outs if o.t < T_FIX] == same
    assert spoofed.status["pose_fixes"] == {"accepted": 0, "rejected": 1 + len(INVALID_FIXES)}
    assert fix_runs.probe.snaps[T_SPOOF].status["pose_fixes"] == {"accepted": 0, "rejected": 0}
    assert not [o for o in fix_runs.spoofed.outs if o.mode is Mode.FAULT]
    assert_always_safe(fix_runs.spoofed, cfg)


def test_invalid_fixes_are_rejected_as_invalid(fix_runs: FixRuns) -> None:
    """A non-finite pose or sigma, a negative sigma (a direct command: the control socket
    refuses them before): ``pose_fix_rejected`` with why ``invalid``, nothing fused (the
    estimate before the consistent fix is the twin's)."""
    invalid = [(t, f) for t, f in events(fix_runs.spoofed, "pose_fix_rejected") if t > T_SPOOF]
    assert len(invalid) == len(INVALID_FIXES)
    assert all(t == pytest.approx(T_INVALID) and f["why"] == "invalid" for t, f in invalid)
    base, spoofed = fix_runs.base_probe.snaps[T_FIX], fix_runs.probe.snaps[T_FIX]
    assert spoofed.state.estimate == base.state.estimate
    assert spoofed.status["pose_fixes"]["accepted"] == 0


def test_a_consistent_fix_moves_the_estimate_by_the_kalman_correction(
    fix_runs: FixRuns, cfg: WalkerConfig
) -> None:
    """A fix about 1 sigma off: ``pose_fix``; its correction is the Kalman filter's
    ``P H' (H P H' + R)^-1 nu`` (numpy, from the covariance before), its d2 ``nu' S^-1 nu``;
    the new pose lies between the estimate and the fix (closer to the fix in the metric of
    the fix's own noise, and not past it); after the tick the estimate is the twin's moved
    by that correction (the same odometry step on top); the status counts it."""
    (fx, fy, fth), (sxy, sth) = fix_runs.fix
    before = fix_runs.probe.snaps[T_FIX].fused.pose
    taken = events(fix_runs.spoofed, "pose_fix")
    assert len(taken) == 1
    t, f = taken[0]
    assert t == pytest.approx(T_FIX) and f["source"] == "command"

    C = np.array(before.cov)
    nu = np.array([fx - before.x, fy - before.y, math.remainder(fth - before.theta, math.tau)])
    R = np.diag([sxy**2, sxy**2, sth**2])
    S = C[:3, :3] + R
    gain = C[:, :3] @ np.linalg.inv(S)
    corr = gain @ nu
    assert f["d2"] == pytest.approx(float(nu @ np.linalg.solve(S, nu)), rel=1e-9)
    assert f["d2"] <= cfg.estimator.fix_gate
    assert f["correction"] == pytest.approx(corr[:3].tolist(), rel=1e-6, abs=1e-12)

    # Between the estimate and the fix: the residual after the update is R S^-1 nu, whose
    # R^-1 norm is below nu's, and the correction goes towards the fix, not past it.
    c = np.array(f["correction"])
    Ri = np.linalg.inv(R)
    residual = nu - c
    assert residual @ Ri @ residual < nu @ Ri @ nu
    assert c @ Ri @ nu > 0.0 and c @ Ri @ c < c @ Ri @ nu + 1e-18
    assert np.linalg.norm(c[:2]) > 0.1 * np.linalg.norm(nu[:2])  # a gain near 1/2: it moved

    # After the tick: the twin's estimate moved by the correction.
    base = fix_runs.base_probe.snaps[T_FIX + TICK].fused.pose
    after = fix_runs.probe.snaps[T_FIX + TICK].fused.pose
    moved = np.subtract(after.pose(), base.pose())
    assert moved == pytest.approx(c, abs=1e-5)
    assert after.sigma_xy < base.sigma_xy
    status = fix_runs.probe.snaps[T_FIX + 1.0].status
    assert status["pose_fixes"] == {"accepted": 1, "rejected": 1 + len(INVALID_FIXES)}
    assert_always_safe(fix_runs.spoofed, cfg)


# -- 5. an uncertain pose made certain by a fix ---------------------------------------------

T_REBASE = 5.0  # the encoder node's counts jump (a restart): a rebase, the pose uncertain
T_CERTAIN = 8.0  # the fix (IMPLAUSIBLE_MOTION has cleared by then: fault_clear_s after)
REBASE = FaultSpec(
    kind="glitch", node="encoder", message="EncoderData", start_s=T_REBASE, counts=500_000
)


def rebased_walk(
    cfg: WalkerConfig, sigma: tuple[float, float], until: float = T_CERTAIN + 2.0
) -> tuple[Run, Probe]:
    """The S-shape with the encoder counts jumping at T_REBASE for good (as a node that
    restarted and counts from elsewhere): a rebase, the pose uncertain; at T_CERTAIN a
    control-socket fix at the true pose with ``sigma``."""

    def fix(run: Run) -> None:
        st = run.emu.state
        request(f"pose-fix {st.x!r} {st.y!r} {st.theta!r} {sigma[0]!r} {sigma[1]!r}")(run)

    probe = Probe(times=(T_CERTAIN - 0.5, T_CERTAIN + 1.0), extra={T_CERTAIN: fix})
    run = walk(scenario(faults=(REBASE,)), cfg, until=until, actions=probe.actions())
    return run, probe


def assert_rebased(run: Run, probe: Probe) -> float:
    """The rebase made the pose uncertain (an event, the status, the ticks): its time."""
    rebase = events(run, "encoder_rebase")
    assert len(rebase) == 1 and T_REBASE <= rebase[0][0] < T_REBASE + 0.5
    t_unc = rebase[0][0]
    assert events(run, "pose_uncertain") == [(t_unc, {"cause": "rebase"})]
    assert probe.snaps[T_CERTAIN - 0.5].status["pose_uncertain"] is True
    assert all(o.pose_uncertain for o in run.between(t_unc, T_CERTAIN))
    return t_unc


def test_an_accepted_fix_makes_an_uncertain_pose_certain(cfg: WalkerConfig) -> None:
    """After an encoder rebase (pose uncertain), a fix at the truth with 2 cm: taken,
    ``pose_certain`` by ``command``, the status bit and every tick's ``pose_uncertain``
    cleared from that tick on, the position known to CERTAIN_SIGMA_M."""
    run, probe = rebased_walk(cfg, (0.02, 0.01))
    assert_rebased(run, probe)
    assert [t for t, _ in events(run, "pose_fix")] == [pytest.approx(T_CERTAIN)]
    certain = events(run, "pose_certain")
    assert certain == [(pytest.approx(T_CERTAIN), {"by": "command"})]
    assert not any(o.pose_uncertain for o in run.between(T_CERTAIN, math.inf))
    after = probe.snaps[T_CERTAIN + 1.0]
    assert after.status["pose_uncertain"] is False
    assert after.status["pose_sigma"][0] <= CERTAIN_SIGMA_M
    assert position_error(after.fused, after.truth) < 0.05
    assert_always_safe(run, cfg)


def test_after_a_rebase_a_coarse_fix_does_not_make_the_pose_certain(cfg: WalkerConfig) -> None:
    """A fix of 0.5 m (1 sigma) cannot know the position to CERTAIN_SIGMA_M (0.1 m): after a
    rebase it is taken, but the pose stays uncertain."""
    run, probe = rebased_walk(cfg, (0.5, 0.3))
    assert_rebased(run, probe)
    assert events(run, "pose_fix")  # taken (it agrees with the estimate)
    assert not events(run, "pose_certain")
    assert probe.snaps[T_CERTAIN + 1.0].status["pose_uncertain"] is True


def test_after_an_encoder_restart_that_lost_motion_the_fixes_bring_the_pose_back(
    cfg: WalkerConfig,
) -> None:
    """The encoder node silent for 2 s (ENCODER_TIMEOUT; the walker pushed on at Kc), then
    its counts jump (it restarted): the motion of the silence is lost, the pose uncertain.
    The localiser's fixes (every second, 5 cm) bring it back: taken, ``pose_certain``, the
    estimate within the fixes' noise of the truth."""
    silent = FaultSpec(kind="silent", node="encoder", start_s=T_REBASE - 2.0, duration_s=2.0)
    sc = with_sensors(scenario(faults=(silent, REBASE)), pose_fix=LOCALISER)
    probe = Probe(times=(T_REBASE + 0.5, T_REBASE + 8.0))
    run = walk(sc, cfg, until=T_REBASE + 8.5, actions=probe.actions())
    lost = probe.snaps[T_REBASE + 0.5]
    assert lost.state.pose_uncertain and position_error(lost.fused, lost.truth) > 0.2
    assert [t for t, _ in events(run, "pose_fix") if t > T_REBASE]
    assert events(run, "pose_certain")
    end = probe.snaps[T_REBASE + 8.0]
    assert position_error(end.fused, end.truth) < 3.0 * LOCALISER.noise_m
