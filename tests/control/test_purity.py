"""The controller core is pure: no clock, no I/O, no threads, no CAN, no logging, no globals."""

from __future__ import annotations

import ast
from pathlib import Path

import walkerd.control

FORBIDDEN = {
    "time",
    "datetime",
    "threading",
    "asyncio",
    "socket",
    "select",
    "os",
    "sys",
    "io",
    "pathlib",
    "logging",
    "structlog",
    "can",
    "random",
    "subprocess",
    "signal",
    "firmware_protocol",
    "walkerd.io",
    "walkerd.sim",
}
CONTROL = Path(walkerd.control.__file__).parent


def imported(tree: ast.AST) -> set[str]:
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_control_imports_nothing_impure() -> None:
    files = sorted(CONTROL.glob("*.py"))
    assert len(files) >= 7
    for f in files:
        bad = {
            n
            for n in imported(ast.parse(f.read_text()))
            if n in FORBIDDEN
            or n.split(".")[0] in FORBIDDEN
            or any(n.startswith(x + ".") for x in FORBIDDEN)
        }
        assert not bad, f"{f.name} imports {bad}"


def test_control_has_no_global_statements_or_mutable_module_state() -> None:
    for f in sorted(CONTROL.glob("*.py")):
        tree = ast.parse(f.read_text())
        assert not any(isinstance(n, ast.Global | ast.Nonlocal) for n in ast.walk(tree)), f
        for node in tree.body:
            if isinstance(node, ast.Assign | ast.AnnAssign):
                value = node.value
                assert not isinstance(value, ast.List | ast.Dict | ast.Set), (
                    f"{f.name}:{node.lineno} module-level mutable container"
                )
