"""The pure controller core: no clock, no I/O, no globals.

Modules, in the order of the paper:

- :mod:`~walkerd.control.model`: walker model, eqs. (1)-(10).
- :mod:`~walkerd.control.flatness`: flat outputs to states and gains, eqs. (11)-(13), (21).
- :mod:`~walkerd.control.dubins`: shortest Dubins path and its waypoints.
- :mod:`~walkerd.control.trajectory`: polynomial flat outputs (14)-(15), the t_f search (16),
  the time transform (17)-(20).
- :mod:`~walkerd.control.algorithm1`: Algorithm 1, vectorised over the scaling candidates.
- ``walkerd/control/_replan.c``: their hot loops compiled (the fit, the t_f cost, the
  candidates' statistics), a C extension built with the package.
- :mod:`~walkerd.control.guidance`: waypoint switching, the stop criterion, holding a plan.
- :mod:`~walkerd.control.odometry`, :mod:`~walkerd.control.estimator`: dead reckoning from the
  accumulated wheel angles, and speeds timed by the encoder node's own counter.
- :mod:`~walkerd.control.reference`: a plain scalar transcription of the paper (tests, bench).

It imports numpy, the standard library and its own C extension only (and
:mod:`walkerd.errors`, which imports nothing); the adapters from the configuration are
:mod:`walkerd.daemon.env`'s.
"""
