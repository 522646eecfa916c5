"""bench/nmpc.py: the NMPC peer's model, its solutions' bounds and dynamics, its closed loop.

References are independent of the CasADi code: eq. (9) is walkerd's own
:func:`walkerd.control.model.derivative`, integrated here by a fine classical RK4 in plain
Python."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("casadi")

from nmpc import (
    RK4_STABILITY_LIMIT,
    Nmpc,
    NmpcControl,
    NmpcParams,
    NmpcState,
    held_for,
    ode,
    rk4_interval,
    rk4_substeps,
    stiffest_rate,
)

from walkerd.config import WalkerConfig, override
from walkerd.control.algorithm1 import Reason
from walkerd.control.guidance import Command, Mode
from walkerd.control.model import State, WalkerParams, derivative

P = WalkerParams(m=50.0, I=11.56, r=0.0616, b=0.34)  # Section V's walker


def reference(
    x0: np.ndarray, K: np.ndarray, F: float, T: float, h: float = 1e-4, p: WalkerParams = P
) -> np.ndarray:
    """``x0`` after ``T`` s with the gains and push held: eq. (9) of the walker ``p`` by
    walkerd's model, RK4 of step about ``h`` (s; ``T`` in whole steps), unsaturated."""
    x = [float(c) for c in x0]
    n = max(1, round(T / h))
    h = T / n
    for _ in range(n):

        def f(s: list[float]) -> tuple[float, ...]:
            return derivative(s[2], s[3], s[4], float(K[0]), float(K[1]), F, p)

        k1 = f(x)
        k2 = f([a + 0.5 * h * b for a, b in zip(x, k1, strict=True)])
        k3 = f([a + 0.5 * h * b for a, b in zip(x, k2, strict=True)])
        k4 = f([a + h * b for a, b in zip(x, k3, strict=True)])
        x = [
            a + h / 6.0 * (b + 2 * c + 2 * d + e)
            for a, b, c, d, e in zip(x, k1, k2, k3, k4, strict=True)
        ]
    return np.array(x)


states = st.tuples(
    st.floats(-5, 5),
    st.floats(-5, 5),
    st.floats(-math.pi, math.pi),
    st.floats(0.0, 0.4),
    st.floats(-0.3, 0.3),
)
gains = st.tuples(st.floats(0.0, 2.0), st.floats(0.0, 2.0))


@given(states, st.tuples(st.floats(0.0, 5.0), st.floats(0.0, 5.0)), st.floats(-20.0, 40.0))
def test_the_ode_is_eq_9_of_the_model(x: tuple, K: tuple, F: float) -> None:
    got = np.asarray(ode(P)(np.array(x), np.array(K), F)).ravel()
    want = derivative(x[2], x[3], x[4], K[0], K[1], F, P)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@settings(max_examples=20)
@given(states, gains, st.floats(0.0, 30.0))
def test_an_interval_matches_the_model_integrated_finely(x: tuple, K: tuple, F: float) -> None:
    x0, Kv = np.array(x), np.array(K)
    got = np.asarray(rk4_interval(P, 0.1, 4)(x0, Kv, F)).ravel()
    want = reference(x0, Kv, F, 0.1)
    # Gains up to 2 N m s/rad (what the torque bound admits at walking speed): h lambda
    # <= 0.7 for the 25 ms steps; RK4's error is then within 0.1 % of the change.
    np.testing.assert_array_less(np.abs(got - want), 1e-7 + 1e-3 * np.abs(want - x0))


def test_the_interval_converges_at_fourth_order() -> None:
    x0, K, F = np.array([0.0, 0.0, 0.3, 0.3, 0.1]), np.array([1.5, 0.4]), 10.0
    want = reference(x0, K, F, 0.1, h=2e-5)
    e4 = np.abs(np.asarray(rk4_interval(P, 0.1, 4)(x0, K, F)).ravel() - want).max()
    e8 = np.abs(np.asarray(rk4_interval(P, 0.1, 8)(x0, K, F)).ravel() - want).max()
    assert 10.0 < e4 / e8 < 24.0  # 2^4 = 16 for a fourth-order method


@pytest.mark.parametrize(
    ("m", "I", "r"),
    [
        (20.0, 11.56, 0.0616),
        (5.0, 3.0, 0.0616),
        (50.0, 11.56, 0.03),
        (30.0, 11.56, 0.07),
        (50.0, 1.0, 0.0616),
        (20.0, 3.0, 0.04),
    ],
)
def test_the_substeps_keep_rk4_stable_for_any_walker_the_config_takes(
    cfg: WalkerConfig, m: float, I: float, r: float
) -> None:
    """Full braking from walking speed, walkers lighter, smaller-wheeled or yaw-stiffer than
    Section V's (4 substeps of 0.1 s predicted v = 5.6 m/s after 0.1 s at 20 kg): with the
    substeps from the stiffest rate the interval stays finite, the speed within ``[0, v0]``,
    and matches the model integrated finely."""
    c = override(cfg, {"robot.m": m, "robot.I": I, "robot.r": r}, "<test>")
    prm = NmpcParams.from_config(c)
    p, K_max, v0 = prm.walker, prm.K_max, 0.3
    n = rk4_substeps(p, K_max, prm.dt)
    lam = stiffest_rate(p, K_max)
    assert prm.dt / n * lam <= 0.6 * RK4_STABILITY_LIMIT
    h_fine = min(1e-4, 0.05 / lam)
    phi = rk4_interval(p, prm.dt, n)
    for x0, K in (
        ([0.0, 0.0, 0.0, v0, 0.0], [K_max, K_max]),  # both wheels: v decays, w stays 0
        ([0.0, 0.0, 0.3, v0, 0.15], [K_max, 0.0]),  # one wheel, turning
        ([0.0, 0.0, 0.3, v0, -0.15], [0.0, K_max]),
    ):
        got = np.asarray(phi(np.array(x0), np.array(K), 0.0)).ravel()
        want = reference(np.array(x0), np.array(K), 0.0, prm.dt, h=h_fine, p=p)
        assert np.all(np.isfinite(got))
        if K[0] == K[1]:
            assert 0.0 <= got[3] <= v0
        np.testing.assert_allclose(got, want, atol=0.02 * v0)
    # The NMPC's own intervals take those substeps (the hold's, 1/n of it, fewer or as many).
    nm = Nmpc(prm) if (m, I, r) == (20.0, 11.56, 0.0616) else None
    if nm is not None:
        assert nm.substeps == [rk4_substeps(p, K_max, float(h)) for h in nm.steps]
        assert nm.substeps[-1] == n


def test_the_stiffest_rate_is_the_largest_over_the_gains() -> None:
    """:func:`stiffest_rate` against the eigenvalues of eq. (9)'s speed matrix on a grid."""
    for p in (P, WalkerParams(m=20.0, I=1.0, r=0.04, b=0.34)):
        M = np.diag([p.m, p.I])
        B = np.array([[1.0, p.b], [1.0, -p.b]])
        worst = 0.0
        for Kr in np.linspace(0.0, 5.0, 11):
            for Kl in np.linspace(0.0, 5.0, 11):
                S = B.T @ np.diag([Kr, Kl]) @ B / p.r**2
                worst = max(worst, float(np.linalg.eigvals(np.linalg.solve(M, S)).real.max()))
        assert worst == pytest.approx(stiffest_rate(p, 5.0), rel=1e-9)


@pytest.fixture(scope="module")
def nmpc(cfg: WalkerConfig) -> Nmpc:
    return Nmpc(NmpcParams.from_config(cfg))


@settings(max_examples=6)
@given(
    st.floats(0.1, 0.32),
    st.floats(-0.15, 0.15),
    st.floats(2.0, 20.0),
    st.floats(-0.8, 0.8),
    st.floats(1.0, 4.0),
)
def test_a_solution_keeps_its_bounds_and_its_model(
    nmpc: Nmpc, v: float, w: float, F: float, bearing: float, dist: float
) -> None:
    prm = nmpc.prm
    nmpc.reset()
    state = State(0.0, 0.0, 0.5, v, w)
    target = (dist * math.cos(0.5 + bearing), dist * math.sin(0.5 + bearing), 0.5 + bearing)
    sol = nmpc.solve(state, F, target, (0.08, 0.08), 0.0)
    assert sol.success, sol.status
    tol = 1e-6
    assert sol.U.min() >= -tol and sol.U.max() <= prm.K_max + tol
    assert 0.0 <= sol.K_r <= prm.K_max and 0.0 <= sol.K_l <= prm.K_max
    # |w| <= w_bar after the first node, but for the soft bound's excess (lambda / (2 q_w)).
    assert np.abs(sol.X[1:, 4]).max() <= prm.w_bar + 1e-4
    assert np.abs(sol.S).max() <= 1e-4
    wr = (sol.X[:-1, 3] + P.b * sol.X[:-1, 4]) / P.r
    wl = (sol.X[:-1, 3] - P.b * sol.X[:-1, 4]) / P.r
    assert np.abs(sol.U[:, 0] * wr).max() <= prm.torque_max + tol
    assert np.abs(sol.U[:, 1] * wl).max() <= prm.torque_max + tol
    np.testing.assert_allclose(sol.X[0], state, atol=1e-9)
    n = nmpc.n_hold
    assert nmpc.times[n] == pytest.approx(prm.hold_s)
    np.testing.assert_allclose(sol.U[:n], np.repeat(sol.U[:1], n, axis=0))
    # The prediction is eq. (9) under its own gains: re-integrated by the model (coarser
    # reference step: 40 intervals).
    x = np.asarray(state, dtype=float)
    for k in range(nmpc.N):
        x = reference(x, sol.U[k], F, float(nmpc.steps[k]), h=1e-3)
        np.testing.assert_allclose(sol.X[k + 1], x, atol=2e-4, err_msg=f"node {k + 1}")


@pytest.mark.parametrize("t", [math.nan, math.inf, -math.inf])
def test_a_non_finite_time_solves_cold_within_bounds(nmpc: Nmpc, t: float) -> None:
    """After a warm solve, a time that is not finite cannot shift the warm start: the solve
    starts cold (as the first of a walk) and its gains keep their bounds."""
    nmpc.reset()
    state = State(0.0, 0.0, 0.5, 0.25, 0.0)
    target = (2.0 * math.cos(0.5), 2.0 * math.sin(0.5), 0.5)
    assert nmpc.solve(state, 10.0, target, (0.08, 0.08), 0.0).success
    sol = nmpc.solve(state, 10.0, target, (0.08, 0.08), t)
    assert sol.success, sol.status
    assert 0.0 <= sol.K_r <= nmpc.prm.K_max and 0.0 <= sol.K_l <= nmpc.prm.K_max
    nmpc.reset()
    cold = nmpc.solve(state, 10.0, target, (0.08, 0.08), 0.0)
    assert (sol.K_r, sol.K_l, sol.iterations) == (cold.K_r, cold.K_l, cold.iterations)


def test_the_controller_damps_without_a_push_and_holds_between_replans(
    cfg: WalkerConfig, nmpc: Nmpc
) -> None:
    ctl = NmpcControl(nmpc, cfg.path, cfg.controller.Kc, cfg.controller.F_min)
    route = ((0.0, 3.0, math.pi / 2),)
    s = ctl.start(route, (0.0, 0.0, math.pi / 2))
    meas = State(0.0, 0.0, math.pi / 2, 0.25, 0.0)
    s, cmd = ctl.step(s, 0.0, meas, 0.05, True, 0.0)  # below F_min
    assert (cmd.K_r, cmd.K_l) == cfg.controller.Kc
    assert (cmd.mode, cmd.reason, cmd.replanned) == (Mode.DAMP, Reason.LOW_FORCE, False)
    assert s.solves == ()
    s, cmd = ctl.step(s, 0.25, meas, 10.0, True, 0.0)
    assert cmd.replanned and cmd.mode is Mode.GUIDE and len(s.solves) == 1
    held = (cmd.K_r, cmd.K_l)
    s, cmd = ctl.step(s, 0.3, meas, 10.0, False, 0.0)
    assert (cmd.K_r, cmd.K_l) == held and cmd.reason is Reason.HOLDING and not cmd.replanned
    at_goal = State(0.0, 3.01, math.pi / 2, 0.25, 0.0)  # past the goal line, on it
    s, cmd = ctl.step(s, 0.5, at_goal, 10.0, True, 0.0)
    assert cmd.mode is Mode.REACHED and (cmd.K_r, cmd.K_l) == cfg.controller.Kc
    assert ctl.report(s).replans == 1


@pytest.mark.slow
def test_the_closed_loop_reaches_the_s_shape_goal(cfg: WalkerConfig) -> None:
    """The NMPC in walker-sim (sensors, localiser, the stop criterion of walkerd), 4 Hz."""
    from pathlib import Path

    from walkerd.sim.scenario import load_scenario
    from walkerd.sim.simulator import simulate

    root = Path(__file__).resolve().parents[2]
    sc = load_scenario(root / "scenarios/s-shape.yaml")
    ctl = NmpcControl.from_config(cfg)
    res = simulate(sc, cfg, controller=ctl)
    s = res.summary
    assert s["reached"] and not s["arrived_uncertain"]
    assert s["goal_error_m"] <= 0.1  # Section V's bound for walkerd (tests/sim/test_section_v)
    assert s["min_gain"] >= 0.0 and s["max_brake_power_W"] <= 1e-9  # passive
    # |w| <= w_bar holds at the predicted nodes; the plant between them is within 5 %.
    assert s["max_abs_w_radps"] <= 1.05 * cfg.controller.w_bar
    assert s["path_deviation_max_m"] <= 0.25
    assert 0.24 <= s["mean_speed_mps"] <= 0.30


def test_a_turn_faster_than_w_bar_is_brought_down_not_infeasible(nmpc: Nmpc) -> None:
    """Starting at ``|w| = 0.6 > w_bar``, the hard bound made the problem infeasible (the
    controller then applied Kc); the soft bound returns a best effort that slows the turn."""
    nmpc.reset()
    w0 = 0.6
    sol = nmpc.solve(State(0.0, 0.0, 0.0, 0.25, w0), 10.0, (3.0, 0.0, 0.0), (0.08, 0.08), 0.0)
    assert sol.success, sol.status
    w = np.abs(sol.X[:, 4])
    assert w[1] < w0
    over = np.flatnonzero(w > nmpc.prm.w_bar + 1e-4)
    assert np.all(np.diff(w[: over[-1] + 2]) < 0.0)  # |w| falls until it is within w_bar
    assert w[-1] <= nmpc.prm.w_bar + 1e-4
    assert np.abs(sol.X[1:, 4] - sol.S).max() <= nmpc.prm.w_bar + 1e-6  # w - e within w_bar


def test_a_non_finite_sample_moves_no_waypoint_on(cfg: WalkerConfig, nmpc: Nmpc) -> None:
    """An infinite estimate is past every waypoint's line: it must damp (Kc) without
    advancing the route, and the next finite step steer to the waypoint it would have
    without it."""
    route = ((1.5, 0.0, 0.0), (3.0, 0.0, 0.0), (4.5, 0.0, 0.0))
    samples = [State(0.0, 0.0, 0.0, 0.25, 0.0), State(0.12, 0.0, 0.0, 0.25, 0.0)]
    bad = State(math.inf, 0.0, 0.0, 0.25, 0.0)

    def walk(states: list[State]) -> list[tuple[NmpcState, Command]]:
        ctl = NmpcControl(nmpc, cfg.path, cfg.controller.Kc, cfg.controller.F_min)
        s = ctl.start(route, (0.0, 0.0, 0.0))
        out = []
        for i, meas in enumerate(states):
            s, cmd = ctl.step(s, 0.25 * i, meas, 10.0, True, 0.0)
            out.append((s, cmd))
        return out

    with_bad = walk([samples[0], bad, samples[1]])
    s_bad, cmd_bad = with_bad[1]
    assert (cmd_bad.mode, cmd_bad.reason) == (Mode.DAMP, Reason.NON_FINITE_INPUT)
    assert (cmd_bad.K_r, cmd_bad.K_l) == cfg.controller.Kc
    assert s_bad.guide.index == 0 and not s_bad.guide.reached
    s_next, cmd_next = with_bad[2]
    _, cmd_ref = walk([samples[0], samples[1]])[1]
    assert cmd_next.index == cmd_ref.index == 0 and s_next.guide.target == route[0]
    assert cmd_next.mode is Mode.GUIDE and cmd_next.replanned
    # It steers to that waypoint as a walk's first solve does (cold: the bad sample dropped
    # the warm start and the gains, so from Kc).
    nmpc.reset()
    cold = nmpc.solve(samples[1], 10.0, route[0], cfg.controller.Kc, 0.5)
    assert (cmd_next.K_r, cmd_next.K_l) == (cold.K_r, cold.K_l)


def test_the_prediction_holds_the_gains_for_the_period_stepped_at(cfg: WalkerConfig) -> None:
    """The first gains are applied for a step period at least the replan period (0.25 s):
    the prediction holds them that long, not a fixed 0.3 s."""
    assert held_for(0.25, 0.25) == 0.25
    assert held_for(0.1, 0.25) == pytest.approx(0.3)
    assert held_for(1.0, 0.25) == 1.0
    assert held_for(0.01, 0.25) == pytest.approx(0.25)
    assert NmpcParams.from_config(cfg).hold_s == 0.25
    assert NmpcParams.from_config(cfg, 1.0).hold_s == 1.0


def test_a_walk_stepped_at_1_hz_reaches_its_goal(cfg: WalkerConfig) -> None:
    """Scenario period 1.0 s: with the prediction holding the gains 0.3 s the NMPC turned
    at 0.41 rad/s and ended 2.9 m from this goal; holding them 1.0 s, as applied, it reaches
    it. Built for the scenario, and built for the default period (it then takes the hold
    from the time between its steps)."""
    from walkerd.sim.scenario import ControllerSpec, Scenario
    from walkerd.sim.simulator import simulate

    sc = Scenario(
        start=(0.0, 0.0, math.pi / 2),
        goal=(2.0, 2.0, 0.0),
        duration_s=25.0,
        stand_s=2.0,
        controller=ControllerSpec(period_s=1.0),
    )
    for ctl in (NmpcControl.from_config(cfg, sc), NmpcControl.from_config(cfg)):
        res = simulate(sc, cfg, controller=ctl)
        s = res.summary
        nm = ctl.nmpc  # the solver it ran last
        assert nm.prm.hold_s == 1.0 and nm.times[nm.n_hold] == pytest.approx(1.0)
        assert s["reached"] and float(s["goal_error_m"]) <= 0.1  # type: ignore[arg-type]
        assert float(s["max_abs_w_radps"]) <= 1.05 * cfg.controller.w_bar  # type: ignore[arg-type]
