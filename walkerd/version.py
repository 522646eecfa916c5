"""walkerd's version and the commit it was built from, for every command's ``--version``.

The version is the installed distribution's (``importlib.metadata``; ``walkerd.__version__``
when walkerd runs from a source tree that is not installed). The commit is, in order:

1. the first line of ``walkerd/_commit.txt`` (:data:`COMMIT_FILE`), which a package build
   writes (``git rev-parse --short HEAD > walkerd/_commit.txt`` before building the wheel or
   the .deb; the file is not in git: it is listed in .gitignore);
2. ``git rev-parse --short HEAD`` when the ``walkerd`` package directory sits at the top of a
   git work tree (an editable install or a checkout; never the commit of some unrelated
   repository a site-packages directory happens to be inside);
3. none.

No error when git is missing or the directory is not a work tree.
"""

from __future__ import annotations

import subprocess
from functools import cache
from importlib import metadata, resources
from importlib.resources.abc import Traversable
from pathlib import Path

import walkerd

DISTRIBUTION = "walkerd"
COMMIT_FILE = "_commit.txt"
"""The build-time commit file inside the ``walkerd`` package (read with importlib.resources)."""

GIT_TIMEOUT_S = 2.0


def version() -> str:
    """The installed distribution's version, else ``walkerd.__version__``."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return walkerd.__version__


def commit_from_file(package: Traversable | None = None) -> str | None:
    """The commit written at build time (:data:`COMMIT_FILE` in ``package``, by default the
    installed ``walkerd``), or None."""
    root = resources.files(walkerd) if package is None else package
    try:
        text = root.joinpath(COMMIT_FILE).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    first = text.strip().splitlines()[0].strip() if text.strip() else ""
    return first or None


def _git(cwd: Path, *args: str) -> str | None:
    try:
        r = subprocess.run(
            ["git", "-C", str(cwd), *args],
            capture_output=True,
            text=True,
            timeout=GIT_TIMEOUT_S,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    out = r.stdout.strip()
    return out if r.returncode == 0 and out else None


def commit_from_git(package_dir: Path) -> str | None:
    """``git rev-parse --short HEAD`` of the work tree whose top holds ``package_dir``, or
    None (no git, not a work tree, or ``package_dir`` deeper inside another tree)."""
    top = _git(package_dir, "rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != package_dir.resolve().parent:
        return None
    return _git(package_dir, "rev-parse", "--short", "HEAD")


@cache
def commit() -> str | None:
    """The commit walkerd was built from (the build-time file, else git), or None."""
    return commit_from_file() or commit_from_git(Path(walkerd.__file__).parent)


def version_line(prog: str) -> str:
    """``PROG VERSION (commit HASH)``, or ``PROG VERSION`` when the commit is not known."""
    c = commit()
    return f"{prog} {version()}" + (f" (commit {c})" if c else "")
