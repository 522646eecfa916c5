"""The rig: everything that plays the walker's firmware over a CAN bus.

- :mod:`.emulator`: the encoder, force and brake nodes around the plant of :mod:`walkerd.sim`.
- :mod:`.faults`: fault injection on what those nodes send (a scenario's ``faults:``).
- :mod:`.pair`: the daemon loop and the emulator on one fresh virtual channel.
- :mod:`.demo`: ``walkerd demo``'s walk through that pair, its trace and summary.
- :mod:`.capture`: emulator-made CAN logs and recordings (for the tuning tools and tests).
"""
