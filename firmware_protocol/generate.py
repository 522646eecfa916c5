"""Regenerate the C codec and the reference page from ``walker.dbc``.

``python -m firmware_protocol.generate``          write ``firmware_protocol/c/walker.{h,c}``,
                                                  ``walker_protocol.h``, ``docs/protocol.md``
``python -m firmware_protocol.generate --check``  exit 1 if any of them is out of date
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import cgen, docgen
from .database import Protocol

REPO = Path(__file__).resolve().parent.parent
DOC_PATH = REPO / "docs" / "protocol.md"


def outputs(protocol: Protocol) -> dict[Path, str]:
    """Every generated file, by path, with the contents it must have."""
    files = {cgen.C_DIR / name: text for name, text in cgen.c_sources(protocol).items()}
    files[DOC_PATH] = docgen.render(protocol)
    return files


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m firmware_protocol.generate")
    parser.add_argument("--check", action="store_true", help="only report stale files")
    args = parser.parse_args(argv)
    stale = []
    for path, text in outputs(Protocol()).items():
        if path.exists() and path.read_text() == text:
            continue
        stale.append(path)
        if not args.check:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
    for path in stale:
        verb = "stale" if args.check else "wrote"
        print(f"{verb}: {path.relative_to(REPO)}")
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
