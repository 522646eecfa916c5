"""The daemon's environment: what a tick needs besides its state and input, built once from
the configuration and the protocol. Here the configuration meets the pure core: the adapters
from config sections to the core's parameter objects live here and nowhere else.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from firmware_protocol import FallbackReason, Protocol
from firmware_protocol.e2e import COUNTER_MODULUS
from walkerd.config import ConfigError, RobotConfig, WalkerConfig
from walkerd.control.algorithm1 import Planner
from walkerd.control.estimator import Encoders, MotionLimits
from walkerd.control.fusion import FusionParams
from walkerd.control.guidance import Command as GuidanceCommand
from walkerd.control.guidance import GuidanceState
from walkerd.control.guidance import step as guidance_step
from walkerd.control.localiser import Wheels
from walkerd.control.model import WalkerParams
from walkerd.control.observer import ObserverParams
from walkerd.control.trajectory import TfRule

# Inputs watched for freshness, and the reason each gives when stale.
INPUTS: dict[str, FallbackReason] = {
    "EncoderData": FallbackReason.ENCODER_TIMEOUT,
    "HandleForce": FallbackReason.FORCE_TIMEOUT,
    "BrakeStatus": FallbackReason.BRAKE_STATUS_TIMEOUT,
}

GuideFn = Callable[..., tuple[GuidanceState, GuidanceCommand]]
"""The guidance step's signature (:func:`walkerd.control.guidance.step`; tests replace it)."""


def pc_sent(proto: Protocol) -> frozenset[str]:
    """The messages walkerd alone sends: the DBC's messages whose only sender is the PC.
    walkerd never hears its own frames (``receive_own_messages`` is off on every bus), so
    a frame of one of them on the bus comes from a second controller."""
    return frozenset(m.name for m in proto.messages if m.senders == ("PC",))


@dataclass(frozen=True)
class SpeedLimits:
    """The speed monitors' limits (the ``monitor`` section; ``limit_speed`` in tick.py)."""

    enabled: bool
    speed_mps: float  # overspeed above this, m/s
    band_mps: float  # excess over speed_mps at which the gains reach K_max, m/s
    rise_mps: float  # speed gained without push that is a runaway, m/s
    moving_mps: float  # without push, moving faster than this ...
    moving_s: float  # ... for this long is a runaway, s
    rate: float  # largest change of the monitor's gain, N m s/rad per s (inf: no ramp)
    quiet_s: float  # an episode ends after this long without acting, s
    F_min: float  # a push is |F| >= F_min, N
    K_max: float  # N m s/rad
    Kc: float  # the larger of the constant damping gains, N m s/rad


def speed_limits(cfg: WalkerConfig) -> SpeedLimits:
    """The monitors' limits from the config: the speed limit is ``overspeed_factor * v_bar``."""
    m, c, K_max = cfg.monitor, cfg.controller, cfg.brake.K_max
    return SpeedLimits(
        enabled=m.enabled,
        speed_mps=m.overspeed_factor * c.v_bar,
        band_mps=m.overspeed_band_mps,
        rise_mps=m.release_rise_mps,
        moving_mps=m.release_speed_mps,
        moving_s=m.release_time_s,
        rate=K_max / m.ramp_s if m.ramp_s > 0 else math.inf,
        quiet_s=m.quiet_s,
        F_min=c.F_min,
        K_max=K_max,
        Kc=max(c.Kc),
    )


def motion_limits(cfg: WalkerConfig) -> MotionLimits:
    """The encoder plausibility limits (``daemon`` section, at the ground) as wheel angles,
    with the wheel radius and half track of the ``robot`` section."""
    d, rb = cfg.daemon, cfg.robot
    return MotionLimits.at_ground(
        d.max_wheel_speed_mps, d.max_wheel_accel_mps2, d.max_pivot_rad, rb.r, rb.b
    )


def walker_params(c: RobotConfig) -> WalkerParams:
    """The model parameters of eqs. (4)-(10) from the ``robot`` section."""
    return WalkerParams(m=c.m, I=c.I, r=c.r, b=c.b)


def require_flatness(kind: str | None, source: str, key: str = "controller.kind") -> None:
    """The daemon runs Algorithm 1 only: a :class:`~walkerd.config.ConfigError` (``source``:
    the file, ``key``) for any other ``kind`` (``None``: not set, the config's)."""
    if kind not in (None, "flatness"):
        raise ConfigError(
            source,
            key,
            f"the daemon runs Algorithm 1 only (flatness), got {kind!r} (walker-sim runs it)",
        )


def planner_for(cfg: WalkerConfig) -> Planner:
    """Algorithm 1's configuration compiled for the hot path (built once)."""
    c = cfg.controller
    n = np.arange(1, c.n_max + 1, dtype=float)
    window = np.linspace(0.0, c.window_s, c.window_samples)
    return Planner(
        params=walker_params(cfg.robot),
        v_bar=c.v_bar,
        w_bar=c.w_bar,
        F_min=c.F_min,
        v_min=c.v_min,
        Kc=c.Kc,
        K_max=cfg.brake.K_max,
        p_min=c.p_min,
        p_max=c.p_max,
        beta=c.beta,
        n_max=c.n_max,
        alpha=c.alpha,
        tf_grid=c.tf_grid,
        window=window,
        window_e=np.exp(-window / c.alpha),
        rule=TfRule.gauss_legendre(c.quadrature_nodes),
        s_decrease=c.rho_d**n,
        s_increase=c.rho_i**n,
        v_min_kc_ratio=c.v_min_kc_ratio,
        force_tau=c.force_filter_s,
        K_rate=c.K_rate_max,
        yaw_hold=c.yaw_hold,
        observer=None
        if c.observer_s is None
        else ObserverParams(
            tau=c.observer_s,
            max_force=c.observer_max_N,
            max_moment=c.observer_max_Nm,
            torque_max=cfg.brake.torque_max_Nm,
        ),
    )


def wheels_for(cfg: WalkerConfig) -> Wheels:
    """The odometry's geometry: the ``calibration`` section's radii and half track, the
    model's (``robot``) where it has none."""
    cal, rb = cfg.calibration, cfg.robot
    return Wheels(cal.r_r or rb.r, cal.r_l or rb.r, cal.b or rb.b)


def fusion_params(cfg: WalkerConfig) -> FusionParams:
    """The pose estimate's noise models from the ``estimator`` section."""
    e = cfg.estimator
    return FusionParams(
        gyro_noise=e.gyro_noise_radps,
        bias_sigma=e.gyro_bias_sigma_radps,
        bias_walk=e.gyro_bias_walk_radps2,
        still_s=e.still_s,
        odo_scale_sigma=e.odometry_scale_sigma,
        odo_yaw_sigma=e.odometry_yaw_sigma_radpm,
        fix_gate=e.fix_gate,
    )


def brake_gains(cfg: WalkerConfig) -> tuple[float, float]:
    """Each brake's torque per commanded gain over the nominal (``calibration``): the gains
    sent are the wanted ones divided by it."""
    return cfg.calibration.brake_gain_r, cfg.calibration.brake_gain_l


@dataclass(frozen=True)
class Env:
    """What a tick needs besides its state and input: fixed by config and protocol."""

    cfg: WalkerConfig
    planner: Planner
    encoders: Encoders
    timeouts: Mapping[str, float]
    pc_sent: frozenset[str]  # messages only walkerd sends (:func:`pc_sent`): never input
    limits: SpeedLimits  # the speed monitors' (:func:`speed_limits`)
    motion: MotionLimits  # the encoder plausibility limits (:func:`motion_limits`)
    brake_faults: tuple[str, ...]  # BrakeStatus's fault flags (MessageDef.fault_flags)
    guide: GuideFn = guidance_step
    fusion: FusionParams | None = None  # the pose estimate's (:func:`fusion_params`)
    wheels: Wheels | None = None  # the odometry's geometry (:func:`wheels_for`)
    odometry: WalkerParams | None = None  # the model with the odometry's half track
    gyro_timeout: float = 0.05  # ImuData's timeout in walker.dbc, s
    gyro_period: float = 0.01  # ImuData's period in walker.dbc, s
    brake_gain: tuple[float, float] = (1.0, 1.0)  # :func:`brake_gains`

    @classmethod
    def build(cls, cfg: WalkerConfig, proto: Protocol, guide: GuideFn = guidance_step) -> Env:
        require_flatness(cfg.controller.kind, "config")
        enc = proto.message("EncoderData")
        counts = enc.signal("counts_r")
        imu = proto.message("ImuData")
        planner = planner_for(cfg)
        geo = wheels_for(cfg)
        r = planner.params.r
        return cls(
            cfg=cfg,
            planner=planner,
            encoders=Encoders(
                counts_per_rev=int(counts.attributes["CountsPerRev"]),
                period=enc.period_s,
                window=cfg.daemon.speed_window_frames,
                delta=counts.delta,
                counter_modulus=COUNTER_MODULUS,
                scale=(geo.r_r / r, geo.r_l / r),
            ),
            timeouts={n: proto.message(n).timeout_s for n in INPUTS},
            pc_sent=pc_sent(proto),
            limits=speed_limits(cfg),
            motion=motion_limits(cfg),
            guide=guide,
            fusion=fusion_params(cfg),
            wheels=Wheels(r, r, geo.b),  # (angles scaled by Encoders.scale: the model's r)
            odometry=dataclasses.replace(planner.params, b=geo.b),
            gyro_timeout=imu.timeout_s,
            gyro_period=imu.period_s,
            brake_gain=brake_gains(cfg),
            brake_faults=proto.message("BrakeStatus").fault_flags,
        )
