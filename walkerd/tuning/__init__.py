"""Tuning tools' libraries: a technician's laptop on the walker's bus, or offline from logs.

Libraries only, one module per tool; the commands are thin modules in :mod:`walkerd.cli`
(``walker-x`` is ``walkerd.cli.walker_x``):

- :mod:`.sweep` (``walker-tune``): controller parameters over scenarios, in parallel, ranked;
  the result tables, ``summary.md`` and ``best.yaml``.
- :mod:`.log_replay` (``walker-replay``): a CAN log or tick recording through the controller
  offline, compared with the commands that were sent; the comparison outputs.
- :mod:`.monitor` (``walker-monitor``): what the live view of a bus shows, and its loop.
- :mod:`.identify` (``walker-identify``): m, I and the force offset by least squares; the
  config fragment.

Shared: :mod:`.logs` (reading and writing CAN logs and recordings), :mod:`.metrics` (the
sweep's metrics, score and Pareto front), :mod:`.plots`, :mod:`.progress` (a progress bar on
stderr). ``walker-config`` needs no library of its own (:mod:`walkerd.config`). Exit codes
and error handling are the command line's (:mod:`walkerd.cli`). See ``docs/tuning.md``.
"""
