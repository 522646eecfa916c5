"""The pure controller core: no clock, no I/O, no globals.

Modules, in the order of the paper:

- :mod:`~walkerd.control.model`: walker model, eqs. (1)-(10).
- :mod:`~walkerd.control.flatness`: flat outputs to states and gains, eqs. (11)-(13), (21).
- :mod:`~walkerd.control.dubins`: shortest Dubins path and its waypoints.
- :mod:`~walkerd.control.trajectory`: polynomial flat outputs (14)-(15), the t_f search (16),
  the time transform (17)-(20).
- :mod:`~walkerd.control.algorithm1`: Algorithm 1 and the guidance step.
"""
