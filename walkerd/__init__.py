"""walkerd: the controller daemon of a passive walk-assist robot.

``walkerd.control`` is the pure core (the paper's planner), ``walkerd.sim`` the plant and the
closed-loop simulator, ``walkerd.config`` the validated configuration.
"""

__version__ = "0.1.0"
