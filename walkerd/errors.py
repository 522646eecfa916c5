"""walkerd's exceptions: one base, so that every command catches one thing and prints one line.

Every error that walkerd raises for bad input or an unavailable resource derives from
:class:`WalkerdError`, and its ``str()`` is one line that names the file, key or resource and
the problem. The tree (each also derives from the builtin shown, for callers that catch it)::

    WalkerdError
     +-- ConfigError           walkerd.config           a config or scenario file (ValueError)
     |    +-- SuiteError       walkerd.sim.suite        a scenario suite or its targets file
     +-- DubinsError           walkerd.control.dubins   no route to that goal (ValueError)
     +-- ExecutorError         walkerd.sim.parallel     worker processes or a Dask cluster failed
     |                                                  (RuntimeError)
     +-- BusError              walkerd.io.bus           the CAN bus cannot be opened (RuntimeError)
     +-- ControlError          walkerd.io.control_socket  the control socket (RuntimeError)
     +-- RecordingError        walkerd.io.recorder      a tick recording (ValueError)
     +-- FileError             walkerd.io.files         a file refused before parsing (ValueError)
     +-- LogError              walkerd.tuning.logs      a CAN log (ValueError)
     |    +-- StepBackError    walkerd.tuning.logs      a time step back beyond the reorder window
     +-- IdentificationError   walkerd.tuning.identify  too little excitation in a log (ValueError)
     |    +-- Refused          walkerd.tuning.calibration  a calibration estimate the logs
     |                                                  do not allow
     +-- SweepError            walkerd.tuning.sweep     a --param spec or candidate set (ValueError)
     +-- CommandError          walkerd.cli              a command's own refusal (arguments,
                                                        a daemon's refusal, an unwritable output)

A stop is no error: ``Terminated (walkerd.io.interrupts)``, SIGTERM in a command, is a
``KeyboardInterrupt``, as Ctrl-C's is, so that every path that stops cleanly on one stops on
the other (the command's one line says ``terminated``, exit 143).

:mod:`firmware_protocol` is shared with the firmware and knows nothing of walkerd: its
``ProtocolError`` and ``EncodeError`` stand alone, and the command line catches them beside
:class:`WalkerdError` (:mod:`walkerd.cli`). This module imports nothing, so the pure core
may use it.
"""

from __future__ import annotations


class WalkerdError(Exception):
    """Bad input or an unavailable resource; ``str()`` is one line."""
