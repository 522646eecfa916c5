"""The daemon's environment: what a tick needs besides its state and input, built once from
the configuration and the protocol. Here the configuration meets the pure core: the adapters
from config sections to the core's parameter objects live here and nowhere else.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from firmware_protocol import FallbackReason, Protocol
from walkerd.config import RobotConfig, WalkerConfig
from walkerd.control.algorithm1 import Planner
from walkerd.control.estimator import Encoders
from walkerd.control.guidance import Command as GuidanceCommand
from walkerd.control.guidance import GuidanceState
from walkerd.control.guidance import step as guidance_step
from walkerd.control.model import WalkerParams
from walkerd.control.trajectory import TfRule

# Inputs watched for freshness, and the reason each gives when stale.
INPUTS: dict[str, FallbackReason] = {
    "EncoderData": FallbackReason.ENCODER_TIMEOUT,
    "HandleForce": FallbackReason.FORCE_TIMEOUT,
    "BrakeStatus": FallbackReason.BRAKE_STATUS_TIMEOUT,
}

GuideFn = Callable[..., tuple[GuidanceState, GuidanceCommand]]
"""The guidance step's signature (:func:`walkerd.control.guidance.step`; tests replace it)."""


def walker_params(c: RobotConfig) -> WalkerParams:
    """The model parameters of eqs. (4)-(10) from the ``robot`` section."""
    return WalkerParams(m=c.m, I=c.I, r=c.r, b=c.b)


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
    )


@dataclass(frozen=True)
class Env:
    """What a tick needs besides its state and input: fixed by config and protocol."""

    cfg: WalkerConfig
    planner: Planner
    encoders: Encoders
    timeouts: Mapping[str, float]
    guide: GuideFn = guidance_step

    @classmethod
    def build(cls, cfg: WalkerConfig, proto: Protocol, guide: GuideFn = guidance_step) -> Env:
        enc = proto.message("EncoderData")
        counts = enc.signal("counts_r")
        return cls(
            cfg=cfg,
            planner=planner_for(cfg),
            encoders=Encoders(
                counts_per_rev=int(counts.attributes["CountsPerRev"]),
                period=enc.period_s,
                window=cfg.daemon.speed_window_frames,
                delta=counts.delta,
            ),
            timeouts={n: proto.message(n).timeout_s for n in INPUTS},
            guide=guide,
        )
