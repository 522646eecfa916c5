"""walkerd: the controller daemon of a passive walk-assist robot.

The layers, each importing only those above it:

- ``walkerd.errors``: the one exception base; ``walkerd.config``: the validated configuration.
- ``walkerd.control``: the pure core (the paper's planner and the state estimator): numpy and
  the standard library only.
- ``walkerd.sim``: the plant and the closed-loop simulator, with no bus.
- ``walkerd.io``: the world (CAN port, clocks, sd_notify, control socket, recorder).
- ``walkerd.daemon``: the tick step and the real-time loop.
- ``walkerd.rig``: the firmware nodes played over a bus (emulator, faults, the demo).
- ``walkerd.tuning``: the tuning tools' libraries; ``walkerd.cli``: every command.
"""

__version__ = "0.1.0"
