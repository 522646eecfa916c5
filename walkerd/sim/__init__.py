"""The simulated walker, with no bus: the plant (:mod:`.plant`), the user's force
(:mod:`.force`), scenarios (:mod:`.scenario`), the closed-loop simulator (:mod:`.simulator`),
its outputs (:mod:`.report`) and plots (:mod:`.plots`). ``walker-sim`` is
:mod:`walkerd.cli.walker_sim`; the firmware nodes over a bus are in :mod:`walkerd.rig`."""
