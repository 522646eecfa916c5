"""The controllers the simulator can run, behind one small interface.

:func:`walkerd.sim.simulator.simulate` runs any object that satisfies :class:`Controller`:

- ``start(route, start)`` -> the controller's state for a walk along ``route`` (waypoints,
  goal last; poses ``(x, y, theta)`` in m, m, rad) from the pose ``start``;
- ``step(state, t, meas, force, replan, sigma)`` -> ``(state, Command)``: one controller
  sample at time ``t`` (s) with the pose and speeds the localiser estimates (``meas``, a
  :class:`~walkerd.control.model.State`), the measured push ``force`` (N, the mean of the
  sensor's samples since the last tick), ``replan`` (the config's replan period has passed)
  and ``sigma`` (the pose estimate's 1 sigma, m). The
  :class:`~walkerd.control.guidance.Command` carries the gains ``(K_r, K_l)`` (N m s/rad,
  before the brakes' calibration: the simulator divides by it), a
  :class:`~walkerd.control.guidance.Mode` (``REACHED`` stops the user's push: the stop
  criterion) and an :class:`~walkerd.control.algorithm1.Reason` (the trace's columns);
- ``report(state)`` -> :class:`ControllerReport`: the counts the run's summary carries.

The state is the controller's own (any immutable object); the simulator only passes it back.
Two controllers ship: :class:`FlatnessGuidance` (Algorithm 1 with the route guidance,
:mod:`walkerd.control.guidance`: the daemon's controller) and :class:`PathFollowerControl`
(the hybrid bang-bang path follower, :mod:`walkerd.control.path_follower`).
:func:`controller_for` picks one by ``kind`` (the scenario's ``controller.kind``, else the
config's); ``simulate(sc, cfg, controller=obj)`` runs ``obj`` whatever ``kind`` says.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, TypeVar

from walkerd.config import ConfigError, WalkerConfig, validate_path_follower
from walkerd.control import guidance, path_follower
from walkerd.control.algorithm1 import Planner
from walkerd.control.guidance import Command, GuidanceState, RouteLimits
from walkerd.control.model import State

Pose = tuple[float, float, float]
S = TypeVar("S")

KINDS = ("flatness", "path_follower")
"""The values of ``controller.kind`` (config and scenario)."""


@dataclass(frozen=True)
class ControllerReport:
    """What a run's summary says of its controller: plans made (``replans``), routes
    replanned from the pose (``reroutes``), whether it stopped at the goal line with the pose
    not known to ``path.arrival_sigma_m`` (``arrived_uncertain``), and the disturbance it
    estimated at the end (N, N m; ``None`` for a controller that estimates none)."""

    replans: int = 0
    reroutes: int = 0
    arrived_uncertain: bool = False
    disturbance_force_N: float | None = None
    disturbance_moment_Nm: float | None = None


class Controller(Protocol[S]):
    """A controller the simulator runs (module docstring)."""

    def start(self, route: tuple[Pose, ...], start: Pose) -> S:
        """The state at the start of a walk along ``route`` from ``start``."""
        ...

    def step(
        self, state: S, t: float, meas: State, force: float, replan: bool, sigma: float
    ) -> tuple[S, Command]:
        """One sample at ``t`` (s): the new state and the command."""
        ...

    def report(self, state: S) -> ControllerReport:
        """The summary's counts of the walk so far."""
        ...


@dataclass(frozen=True)
class FlatnessGuidance:
    """Algorithm 1 with the route guidance (:func:`walkerd.control.guidance.step`)."""

    kind: ClassVar[str] = "flatness"
    planner: Planner
    path: RouteLimits

    def start(self, route: tuple[Pose, ...], start: Pose) -> GuidanceState:
        return GuidanceState.with_route(route, start, self.path.turning_radius)

    def step(
        self,
        state: GuidanceState,
        t: float,
        meas: State,
        force: float,
        replan: bool,
        sigma: float,
    ) -> tuple[GuidanceState, Command]:
        return guidance.step(state, t, meas, force, replan, self.planner, self.path, sigma)

    def report(self, state: GuidanceState) -> ControllerReport:
        return ControllerReport(
            replans=state.replans,
            reroutes=state.reroutes,
            arrived_uncertain=state.arrived_uncertain,
            disturbance_force_N=state.disturbance.force,
            disturbance_moment_Nm=state.disturbance.moment,
        )


@dataclass(frozen=True)
class PathFollowerControl:
    """The hybrid bang-bang path follower (:mod:`walkerd.control.path_follower`)."""

    kind: ClassVar[str] = "path_follower"
    params: path_follower.FollowerParams
    path: RouteLimits

    def start(self, route: tuple[Pose, ...], start: Pose) -> path_follower.FollowerState:
        return path_follower.FollowerState.with_route(route, start, self.path.turning_radius)

    def step(
        self,
        state: path_follower.FollowerState,
        t: float,
        meas: State,
        force: float,
        replan: bool,
        sigma: float,
    ) -> tuple[path_follower.FollowerState, Command]:
        del replan  # the follower plans nothing: it steers on the path's error every sample
        return path_follower.step(state, t, meas, force, self.params, self.path, sigma)

    def report(self, state: path_follower.FollowerState) -> ControllerReport:
        return ControllerReport(
            replans=0, reroutes=state.reroutes, arrived_uncertain=state.guide.arrived_uncertain
        )


def controller_for(cfg: WalkerConfig, kind: str | None = None) -> Controller[Any]:
    """The controller of ``kind`` (``None``: the config's ``controller.kind``) built from
    ``cfg``; a :class:`~walkerd.config.ConfigError` for an unknown kind."""
    from walkerd.daemon.env import planner_for  # (env imports the daemon's modules)

    kind = cfg.controller.kind if kind is None else kind
    if kind == "flatness":
        return FlatnessGuidance(planner_for(cfg), cfg.path)
    if kind == "path_follower":
        return PathFollowerControl(follower_params(cfg), cfg.path)
    raise ConfigError(
        "<controller>", "controller.kind", f"must be one of {list(KINDS)}, got {kind!r}"
    )


def follower_params(cfg: WalkerConfig) -> path_follower.FollowerParams:
    """The path follower's parameters from ``cfg`` (its ``path_follower`` section, the
    controller's ``Kc``, ``F_min``, ``v_min``, ``v_bar`` and the brakes' ``K_max``);
    ``K_brake`` from ``turn_radius_m`` (:func:`~walkerd.control.path_follower.brake_gain`).
    A :class:`~walkerd.config.ConfigError` if they do not make a follower
    (:func:`~walkerd.config.validate_path_follower`)."""
    validate_path_follower(cfg, "<controller>")
    pf, c, b = cfg.path_follower, cfg.controller, cfg.robot.b
    K_max = cfg.brake.K_max
    K_brake = (
        min(path_follower.brake_gain(c.Kc[0], pf.turn_radius_m, b), K_max),
        min(path_follower.brake_gain(c.Kc[1], pf.turn_radius_m, b), K_max),
    )
    return path_follower.FollowerParams(
        Kc=c.Kc,
        K_brake=K_brake,
        K_max=K_max,
        F_min=c.F_min,
        v_min=c.v_min,
        v_bar=c.v_bar,
        approach_distance_m=pf.approach_distance_m,
        follow_distance_m=pf.follow_distance_m,
        approach_angle_rad=pf.approach_angle_rad,
        follow_gain_per_m=pf.follow_gain_per_m,
        approach_band_rad=pf.approach_band_rad,
        follow_band_rad=pf.follow_band_rad,
        lead_s=pf.lead_s,
        speed_band_mps=pf.speed_band_mps,
        speed_gain_factor=pf.speed_gain_factor,
    )
