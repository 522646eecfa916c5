"""The README's layout section matches the tree: every path it names exists, and every module
of walkerd's packages is named there (the commands by their package: one module per command,
named for it, which tests/cli checks)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LISTED_BY_PACKAGE = {"walkerd/cli"}  # one module per command: checked in tests/cli


def _layout_block() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Layout\n", 1)[1]
    return section.split("```", 2)[1]


def _named_paths() -> set[str]:
    """Paths the block names: top-level entries, and ``name.py`` under the last package."""
    named: set[str] = set()
    package = ""
    for line in _layout_block().splitlines():
        if not line.strip():
            continue
        head = line.split("  ", 1)[0] if not line.startswith(" ") else ""
        for top in re.findall(r"[\w.]+(?:/[\w.]*)*", head):
            if "/" in top or top.endswith(".py"):
                named.add(top.rstrip("/"))
                if top.endswith("/"):
                    package = top.rstrip("/")
        body = line if line.startswith(" ") else line[len(head) :]
        for mod in re.findall(r"\b(\w+\.py)\b", body):
            if package:
                named.add(f"{package}/{mod}")
    return named


def test_every_named_path_exists() -> None:
    missing = sorted(p for p in _named_paths() if not (ROOT / p).exists())
    assert not missing, f"README layout names what the tree does not have: {missing}"


def test_every_module_is_named() -> None:
    named = _named_paths()
    unnamed = []
    for f in sorted((ROOT / "walkerd").rglob("*.py")):
        rel = f.relative_to(ROOT).as_posix()
        pkg = f.parent.relative_to(ROOT).as_posix()
        if f.name in ("__init__.py", "__main__.py"):
            if pkg != "walkerd" and pkg not in named:
                unnamed.append(pkg + "/")
            continue
        if rel not in named and pkg not in LISTED_BY_PACKAGE:
            unnamed.append(rel)
    assert not unnamed, f"modules the README layout does not name: {unnamed}"
