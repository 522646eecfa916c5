"""The simulator's sensors keep the protocol's timing (walker.dbc, the one source of truth):
the encoder and force nodes are sampled together, at their common period."""

from __future__ import annotations

from firmware_protocol import load
from walkerd.sim import simulator


def test_encoders_and_force_share_the_period_the_simulator_samples_at() -> None:
    proto = load()
    enc, force = proto.message("EncoderData"), proto.message("HandleForce")
    # The simulator samples both nodes on one grid: the DBC must keep them equal.
    assert enc.period_s == force.period_s == simulator.SENSOR_PERIOD_S
    assert 0.0 < simulator.SENSOR_PERIOD_S <= 0.1
