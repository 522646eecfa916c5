"""The daemon: the pure tick step and the real-time loop around it.

- :mod:`.env`: what a tick needs besides its state and input, built once from the config and
  the protocol (the only place the config meets the pure core).
- :mod:`.tick`: the tick as a pure step ``(DaemonState, TickInput) -> (DaemonState, TickOutput)``.
- :mod:`.loop`: the real-time loop, the only place time advances; :mod:`.stats` its timing
  windows, counters and rate limit.
- :mod:`.recording`: tick types as the recorder's plain records; :mod:`.replay`: replaying a
  tick recording through the same step, bit for bit.
"""
