"""The benchmark peers' tests: ``bench/`` (scripts beside each other, not a package) is put
on ``sys.path``, as running ``python bench/bench_peers.py`` does."""

from __future__ import annotations

import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "bench"
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))
