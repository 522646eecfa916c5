"""The command line: ``python3 tools/vcan_vm ...`` (see the package's docstring)."""

from __future__ import annotations

import sys
from pathlib import Path


def _main() -> int:
    if not __package__:
        # Run as a folder: Python put this folder itself first on sys.path. Its parent
        # instead (tools/, no package) makes the tool importable under its own name.
        sys.path[0] = str(Path(__file__).resolve().parent.parent)
    from vcan_vm.cli import main

    return main()


if __name__ == "__main__":
    sys.exit(_main())
