"""Tuning tools: a technician's laptop on the walker's bus, or offline from logs.

One command per module, each a thin ``main(argv) -> int`` over the library modules here:

- :mod:`.sweep` (``walker-tune``): controller parameters over scenarios, ranked.
- :mod:`.replay_log` (``walker-replay``): a CAN log or tick recording through the controller
  offline, compared with the commands that were sent.
- :mod:`.monitor` (``walker-monitor``): a live view of the bus, with ``--record``.
- :mod:`.identify` (``walker-identify``): m, I and the force offset by least squares.
- :mod:`.config_tool` (``walker-config``): dump, validate, diff, write configs.

Library: :mod:`.logs` (reading and writing CAN logs and recordings), :mod:`.capture`
(recording a bus, and emulator-made logs), :mod:`.reconstruct` (tick inputs from a bus log),
:mod:`.identification`, :mod:`.metrics`, :mod:`.monitoring`, :mod:`.progress`,
:mod:`.output` (atomic file output). Exit codes everywhere: 0 done, 1 the job ran but its
result is not clean (divergence, gaps, a candidate failed), 2 nothing could be done (bad
input, unreadable log), with one line on stderr.

See ``docs/tuning.md``.
"""
