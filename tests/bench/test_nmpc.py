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

from nmpc import Nmpc, NmpcControl, NmpcParams, ode, rk4_interval

from walkerd.config import WalkerConfig
from walkerd.control.algorithm1 import Reason
from walkerd.control.guidance import Mode
from walkerd.control.model import State, WalkerParams, derivative

P = WalkerParams(m=50.0, I=11.56, r=0.0616, b=0.34)  # Section V's walker


def reference(x0: np.ndarray, K: np.ndarray, F: float, T: float, h: float = 1e-4) -> np.ndarray:
    """``x0`` after ``T`` s with the gains and push held: eq. (9) by walkerd's model, RK4 of
    step ``h`` (s), unsaturated."""
    x = [float(c) for c in x0]
    for _ in range(round(T / h)):

        def f(s: list[float]) -> tuple[float, ...]:
            return derivative(s[2], s[3], s[4], float(K[0]), float(K[1]), F, P)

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
    assert np.abs(sol.X[1:, 4]).max() <= prm.w_bar + tol  # |w| <= w_bar after the first node
    wr = (sol.X[:-1, 3] + P.b * sol.X[:-1, 4]) / P.r
    wl = (sol.X[:-1, 3] - P.b * sol.X[:-1, 4]) / P.r
    assert np.abs(sol.U[:, 0] * wr).max() <= prm.torque_max + tol
    assert np.abs(sol.U[:, 1] * wl).max() <= prm.torque_max + tol
    np.testing.assert_allclose(sol.X[0], state, atol=1e-9)
    np.testing.assert_allclose(sol.U[: prm.hold], np.repeat(sol.U[:1], prm.hold, axis=0))
    # The prediction is eq. (9) under its own gains: re-integrated by the model (coarser
    # reference step: 40 intervals).
    x = np.asarray(state, dtype=float)
    for k in range(prm.horizon):
        x = reference(x, sol.U[k], F, prm.dt, h=1e-3)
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
