"""Man pages and shell completions of every console script, from the commands' own parsers.

``python -m walkerd.cli.manuals --out DIR`` builds each console script's parser as the script
does (:func:`walkerd.cli.standalone_parser` on its module's ``add_subparser``: ``walkerd``
with every subcommand) and writes, in the layout of ``/usr/share``:

- ``DIR/man/man1/PROG.1``: the man page (argparse-manpage): NAME, SYNOPSIS, DESCRIPTION,
  OPTIONS (per subcommand for ``walkerd``), the epilog as COMMENTS;
- ``DIR/bash-completion/completions/PROG``: the bash completion (shtab);
- ``DIR/zsh/vendor-completions/_PROG``: the zsh completion (shtab).

A build step, not a runtime one: shtab and argparse-manpage (the ``test`` extra) are imported
here only, never by a command. The page's date is ``SOURCE_DATE_EPOCH``'s when set
(reproducible builds), its source line ``walkerd VERSION``.

Exit codes: 0 written; 2 the output directory cannot be written (one line on stderr).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from walkerd.cli import (
    EXIT_OK,
    AddSubparser,
    Standalone,
    Subparsers,
    run_script,
    standalone_parser,
    writing,
)
from walkerd.version import version

SCRIPTS = (
    "walkerd",
    "walker_sim",
    "walker_plant",
    "walker_tune",
    "walker_replay",
    "walker_monitor",
    "walker_identify",
    "walker_config",
)
"""The modules (``walkerd.cli.NAME``) of the console scripts of pyproject's
``[project.scripts]``, script ``NAME`` with ``-`` for ``_``."""

MANUAL = "walkerd manual"
SHELLS = {"bash": "bash-completion/completions/{prog}", "zsh": "zsh/vendor-completions/_{prog}"}
MAN_PAGE = "man/man1/{prog}.1"


@dataclass(frozen=True)
class Command:
    """A console script: its name, one-line summary and parser."""

    prog: str
    summary: str
    parser: argparse.ArgumentParser


def command(add_subparser: AddSubparser) -> Command:
    """The console script ``add_subparser`` makes: its parser as the script builds it and
    the one-line ``help`` it gives as a subcommand."""
    shim = Standalone()
    add_subparser(shim)
    parser = standalone_parser(add_subparser)
    return Command(parser.prog, shim.helps.get(parser.prog) or "", parser)


def commands() -> list[Command]:
    """Every console script (:data:`SCRIPTS`)."""
    return [command(importlib.import_module(f"walkerd.cli.{m}").add_subparser) for m in SCRIPTS]


def walk(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """``parser`` and its subcommands' parsers, depth first."""
    found = [parser]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):
                found += walk(sub)
    return found


def mark_paths(parser: argparse.ArgumentParser) -> None:
    """Have the completions offer files for the ``Path`` arguments (directories for those
    whose metavar is ``DIR``), in ``parser`` and its subcommands (shtab's ``complete``)."""
    import shtab

    for p in walk(parser):
        for action in p._actions:
            if action.type is Path:
                kind = shtab.DIRECTORY if action.metavar == "DIR" else shtab.FILE
                setattr(action, "complete", kind)  # noqa: B010 (shtab reads this attribute)


ROFF_MACROS = frozenset(
    {"TH", "SH", "SS", "TP", "PP", "P", "LP", "IP", "RS", "RE", "B", "I", "BR", "IR", "RB"}
    | {"RI", "BI", "IB", "SM", "SB", "br", "sp", "nf", "fi", "in", "ad", "na", "UR", "UE"}
)
"""The requests and man macros argparse-manpage writes (a line starting with another
``.NAME`` is text)."""


def roff_safe(page: str) -> str:
    """``page`` with the text lines that roff would read as requests (a line of help text
    starting with ``.`` or ``'``, e.g. ``.csv, .trc``) escaped with ``\\&``."""
    lines = []
    for line in page.split("\n"):
        macro = line[1:].split(" ", 1)[0]
        if line.startswith("'") or (line.startswith(".") and macro not in ROFF_MACROS):
            line = "\\&" + line
        lines.append(line)
    return "\n".join(lines)


def man_page(cmd: Command) -> str:
    """The roff man page of ``cmd`` (argparse-manpage)."""
    from argparse_manpage.manpage import Manpage  # type: ignore[import-untyped]

    page = Manpage(cmd.parser)
    page.description = cmd.summary
    page.source = f"walkerd {version()}"
    page.manual = MANUAL
    return roff_safe(str(page))


def completion(cmd: Command, shell: str) -> str:
    """The ``shell`` (bash, zsh) completion script of ``cmd`` (shtab)."""
    import shtab

    mark_paths(cmd.parser)
    return str(shtab.complete(cmd.parser, shell=shell))


def write_all(out: Path) -> list[Path]:
    """Write every command's man page and completions under ``out``; return the files."""
    written = []
    for cmd in commands():
        files = {MAN_PAGE: man_page(cmd)}
        files |= {path: completion(cmd, shell) for shell, path in SHELLS.items()}
        for pattern, text in files.items():
            path = out / pattern.format(prog=cmd.prog)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
            written.append(path)
    return written


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``python -m walkerd.cli.manuals --out DIR``."""
    p = subparsers.add_parser(
        "walkerd-manuals",
        help="write the man pages and shell completions",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="DIR",
        help="where to write man/, bash-completion/ and zsh/ (e.g. debian/walkerd/usr/share)",
    )
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Write the files, print how many."""
    with writing(args.out):
        files = write_all(args.out)
    print(f"wrote {len(files)} files under {args.out}")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m walkerd.cli.manuals``."""
    return run_script(add_subparser, argv)


if __name__ == "__main__":
    sys.exit(main())
