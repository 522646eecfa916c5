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
``[project.scripts]`` in pyproject.toml, script ``walker-x`` at ``walkerd.launch:walker_x``,
which imports ``walkerd.cli.walker_x`` with Ctrl-C held (:mod:`walkerd.launch`) and runs its
``main``.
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
- 143: terminated (SIGTERM: ``kill``, ``timeout``, a cancelled job): stopped as on a Ctrl-C
  (:mod:`walkerd.io.interrupts`: worker processes stopped, runs kept), one line
  ``PROG: terminated``. (``walkerd run`` and ``walker-plant`` stop on it as ever.)

:func:`execute` handles errors in one place: a :class:`~walkerd.errors.WalkerdError` (every
walkerd error derives from it, :class:`CommandError` included) or firmware_protocol's
``ProtocolError`` / ``EncodeError`` gives the one line and 2. Commands raise; they do not
print their errors. ``PROG`` is the top-level program (``walkerd``, not ``walkerd demo``).
A Ctrl-C before the command runs (while it parses) is the same line and 130.

**Conventions** that :func:`standalone_parser` gives every console script's parser:
``--version`` prints ``PROG VERSION (commit HASH)`` (:mod:`walkerd.version`: the commit from
the build-time file ``walkerd/_commit.txt``, else from git in a checkout, else none); help
texts are plain text, ``walkerd``'s subcommands' included (:func:`plain`: a description taken
from a module docstring loses its reST markup). ``python -m walkerd.cli.manuals --out
DIR`` writes every command's man page and its bash and zsh completions from these same
parsers (:mod:`walkerd.cli.manuals`). A command that writes plots asks :func:`plots_wanted`:
without matplotlib it says so in one line and goes on as with ``--no-plots`` (exit 0).
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, NoReturn, TypeAlias

from firmware_protocol import EncodeError, ProtocolError
from walkerd.errors import WalkerdError
from walkerd.io.interrupts import Terminated, sigterm_raises
from walkerd.version import version_line

EXIT_OK = 0
EXIT_NOT_CLEAN = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # (128 + SIGTERM, as a shell reports a process SIGTERM ended)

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
        self.helps: dict[str, str] = {}
        """Each parser's one-line ``help`` as a subcommand (a man page's NAME line)."""

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        """``parser_class(prog=name, **kwargs)``, less the subcommand-only ``help`` (kept in
        :attr:`helps`) and ``aliases``."""
        summary = kwargs.pop("help", None)
        if isinstance(summary, str):
            self.helps[name] = plain(summary)
        kwargs.pop("aliases", None)
        parser = self.parser_class(prog=name, **kwargs)
        self.parsers.append(parser)
        return parser


_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`([^`]+)`")
_LITERAL = re.compile(r"``(.+?)``", re.DOTALL)
_STRONG = re.compile(r"\*\*(\S(?:.*?\S)?)\*\*", re.DOTALL)
_LITERAL_BLOCK = re.compile(r"(\S)::$", re.MULTILINE)


def _role_text(m: re.Match[str]) -> str:
    """What a reST role shows: ``:mod:`.x``` is ``x``, ``:class:`~a.B``` is ``B``,
    ``:ref:`title <target>``` is ``title``."""
    inner = m.group(1)
    if inner.endswith(">") and " <" in inner:
        return inner[: inner.rindex(" <")]
    if inner.startswith("~"):
        return inner[1:].rsplit(".", 1)[-1]
    return inner.lstrip(".")


def plain(text: str) -> str:
    """``text`` less its reST inline markup: roles (``:mod:`x```), inline literals
    (double backquotes), strong emphasis (``**x**``) and a literal block's ``::``."""
    text = _ROLE.sub(_role_text, text)
    text = _LITERAL.sub(r"\1", text)
    text = _STRONG.sub(r"\1", text)
    return _LITERAL_BLOCK.sub(r"\1:", text)


def plain_help(parser: argparse.ArgumentParser) -> None:
    """Make ``parser``'s texts plain (:func:`plain`), its subcommands' too: description,
    epilog, every argument's and subcommand's help."""
    if parser.description:
        parser.description = plain(parser.description)
    if parser.epilog:
        parser.epilog = plain(parser.epilog)
    for action in parser._actions:
        if isinstance(action.help, str):
            action.help = plain(action.help)
        if isinstance(action, argparse._SubParsersAction):
            for choice in action._choices_actions:
                if isinstance(choice.help, str):
                    choice.help = plain(choice.help)
            for sub in dict.fromkeys(action.choices.values()):  # aliases share a parser
                plain_help(sub)


class VersionAction(argparse.Action):
    """``--version``: print :func:`walkerd.version.version_line` for the parser's prog
    (computed when asked: no git call to build a parser) and exit 0."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS) -> None:
        super().__init__(
            option_strings,
            dest=dest,
            default=argparse.SUPPRESS,
            nargs=0,
            help="print the version (and the commit it was built from) and exit",
        )

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: object,
        option_string: str | None = None,
    ) -> NoReturn:
        print(version_line(parser.prog))
        parser.exit(EXIT_OK)


def standalone_parser(
    add_subparser: AddSubparser,
    parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser,
) -> argparse.ArgumentParser:
    """The top-level parser of a command module that adds one command, with ``--version``
    and plain help texts (:func:`plain_help`)."""
    shim = Standalone(parser_class)
    add_subparser(shim)
    if len(shim.parsers) != 1:
        raise TypeError(f"add_subparser added {len(shim.parsers)} commands, not one")
    parser = shim.parsers[0]
    if "--version" not in parser._option_string_actions:
        parser.add_argument("--version", action=VersionAction)
    plain_help(parser)
    return parser


def fail(prog: str, message: object) -> None:
    """Print ``PROG: message`` on stderr, one line."""
    print(f"{prog}: {message}", file=sys.stderr)


def execute(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse ``argv``, run ``args.func(args)`` and return its exit code; errors and Ctrl-C
    as in the module docstring."""
    try:
        with sigterm_raises():
            args = parser.parse_args(argv)
            return int(args.func(args))
    except ERRORS as exc:
        fail(parser.prog, exc)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        fail(parser.prog, stopped(exc))
        return stop_code(exc)


def stopped(exc: KeyboardInterrupt) -> str:
    """What stopped the command, for its one line: ``terminated`` (SIGTERM) or
    ``interrupted`` (Ctrl-C)."""
    return "terminated" if isinstance(exc, Terminated) else "interrupted"


def stop_code(exc: KeyboardInterrupt) -> int:
    """The exit code of a command stopped by ``exc``: 143 (SIGTERM) or 130 (Ctrl-C)."""
    return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED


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


PLOTS_EXTRA = "pip install 'walkerd[plots]'"


def add_log_options(p: argparse.ArgumentParser) -> None:
    """The options of a command that reads a CAN log (walker-replay, walker-identify):
    ``--reorder-window-s`` and ``--verbose`` (:mod:`walkerd.tuning.logs`)."""
    from walkerd.tuning.logs import REORDER_WINDOW_S  # (only these commands load it)

    p.add_argument(
        "--reorder-window-s",
        type=float,
        default=REORDER_WINDOW_S,
        metavar="S",
        help="sort frames logged out of time order by up to S seconds (default "
        f"{REORDER_WINDOW_S:g}: two processes' frames timestamped on receive); a larger "
        "step back is an error",
    )
    p.add_argument("--verbose", action="store_true", help="print every gap, not only per message")


def plots_wanted(prog: str, no_plots: bool) -> bool:
    """Whether a command that writes plots should: not with ``--no-plots``; not without
    matplotlib (the ``plots`` extra), which is said in one line ``PROG: plots need matplotlib
    (...); wrote no plots`` on stderr, the command then going on as with ``--no-plots``."""
    if no_plots:
        return False
    try:
        importlib.import_module("matplotlib")
    except ImportError:
        fail(prog, f"plots need matplotlib ({PLOTS_EXTRA}); wrote no plots")
        return False
    return True
