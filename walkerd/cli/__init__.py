"""walkerd's command line: one module per console script and per ``walkerd`` subcommand.

==========================  ===================================  ===========================
command                     module (``walkerd.cli.``)            library
==========================  ===================================  ===========================
``walkerd``                 :mod:`.walkerd` (the dispatcher)
``walkerd run``             :mod:`.walkerd_run`                  walkerd.daemon.loop
``walkerd demo``            :mod:`.walkerd_demo`                 walkerd.rig.demo
``walkerd check-config``    :mod:`.walkerd_check_config`         walkerd.config
``walkerd goal`` ...        :mod:`.walkerd_control` (``goal``,   walkerd.io.control_socket
                            ``status``, ``reset``, ``clear``,
                            ``config``)
``walkerd replay``          :mod:`.walkerd_replay`               walkerd.daemon.replay
``walker-sim``              :mod:`.walker_sim`                   walkerd.sim.simulator
``walker-plant``            :mod:`.walker_plant`                 walkerd.rig.emulator
``walker-tune``             :mod:`.walker_tune`                  walkerd.tuning.sweep
``walker-replay``           :mod:`.walker_replay`                walkerd.tuning.log_replay
``walker-monitor``          :mod:`.walker_monitor`               walkerd.tuning.monitor
``walker-identify``         :mod:`.walker_identify`              walkerd.tuning.identify
``walker-config``           :mod:`.walker_config`                walkerd.config
==========================  ===================================  ===========================

**The contract** (cantools' ``subparsers/*.py``). Every command module defines
``add_subparser(subparsers)``, which calls ``subparsers.add_parser(NAME, ...)``, adds its
arguments and ``set_defaults(func=run)``; ``run(args) -> int`` does the job and returns the
exit code. A module whose command is a console script also defines ``main(argv=None) -> int``
as ``run_script(add_subparser, argv)``: :class:`Standalone` stands in for argparse's
subparsers action and makes ``NAME`` a top-level parser, so the same ``add_subparser`` serves
``walkerd SUBCOMMAND`` and a script of its own. The console scripts are
``[project.scripts]`` in pyproject.toml, script ``walker-x`` at ``walkerd.cli.walker_x:main``.
Command modules parse, wire and print; the work is in the library named in the table.

**Exit codes**, the same for every command (each module's docstring says what 1 means for it):

- 0: done;
- 1: the job ran but its result is not clean (a demo that missed its goal, a divergence or a
  gap in a replay, a failed sweep candidate, differing configs with ``--exit-code``);
- 2: bad input (arguments, config, scenario, log, an unavailable bus or socket, an output that
  cannot be written): one line ``PROG: message`` on stderr (argparse's own usage errors also
  exit 2, in argparse's words);
- 130: interrupted (Ctrl-C): one line ``PROG: interrupted`` on stderr. (For ``walkerd run``
  and ``walker-plant``, SIGINT is a stop like SIGTERM, and Ctrl-C ends ``walker-monitor``'s
  watch: those end normally.)

:func:`execute` handles errors in one place: a :class:`~walkerd.errors.WalkerdError` (every
walkerd error derives from it, :class:`CommandError` included) or firmware_protocol's
``ProtocolError`` / ``EncodeError`` gives the one line and 2. Commands raise; they do not
print their errors. ``PROG`` is the top-level program (``walkerd``, not ``walkerd demo``).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeAlias

from firmware_protocol import EncodeError, ProtocolError
from walkerd.errors import WalkerdError

EXIT_OK = 0
EXIT_NOT_CLEAN = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130

ERRORS = (WalkerdError, ProtocolError, EncodeError)
"""What :func:`execute` reports as one line and exit code 2."""

Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser] | Standalone"
"""What ``add_subparser`` adds its command to: argparse's subparsers action, or
:class:`Standalone` for a console script."""

AddSubparser: TypeAlias = "Callable[[Subparsers], object]"
"""A command module's ``add_subparser(subparsers)``."""


class CommandError(WalkerdError):
    """A command's own one-line refusal: arguments that argparse let through but the command
    cannot use, a daemon's refusal, an output that cannot be written."""


class Standalone:
    """Stands in for argparse's subparsers action: :meth:`add_parser` makes a top-level
    parser, so that a command's ``add_subparser`` builds a console script's parser."""

    def __init__(self, parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser):
        self.parser_class = parser_class
        self.parsers: list[argparse.ArgumentParser] = []

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        """``parser_class(prog=name, **kwargs)``, less the subcommand-only ``help`` and
        ``aliases``."""
        kwargs.pop("help", None)
        kwargs.pop("aliases", None)
        parser = self.parser_class(prog=name, **kwargs)
        self.parsers.append(parser)
        return parser


def standalone_parser(
    add_subparser: AddSubparser,
    parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser,
) -> argparse.ArgumentParser:
    """The top-level parser of a command module that adds one command."""
    shim = Standalone(parser_class)
    add_subparser(shim)
    if len(shim.parsers) != 1:
        raise TypeError(f"add_subparser added {len(shim.parsers)} commands, not one")
    return shim.parsers[0]


def fail(prog: str, message: object) -> None:
    """Print ``PROG: message`` on stderr, one line."""
    print(f"{prog}: {message}", file=sys.stderr)


def execute(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse ``argv``, run ``args.func(args)`` and return its exit code; errors and Ctrl-C
    as in the module docstring."""
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ERRORS as exc:
        fail(parser.prog, exc)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        fail(parser.prog, "interrupted")
        return EXIT_INTERRUPTED


def run_script(
    add_subparser: AddSubparser,
    argv: Sequence[str] | None = None,
    parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser,
) -> int:
    """A console script's ``main``: :func:`execute` on the module's standalone parser."""
    return execute(standalone_parser(add_subparser, parser_class), argv)


@contextmanager
def writing(where: object = None, what: str = "cannot write output") -> Iterator[None]:
    """Turn an ``OSError`` in the block into :class:`CommandError`
    ``[WHERE: ]WHAT: strerror``."""
    try:
        yield
    except OSError as exc:
        prefix = "" if where is None else f"{where}: "
        raise CommandError(f"{prefix}{what}: {exc.strerror or exc}") from exc
