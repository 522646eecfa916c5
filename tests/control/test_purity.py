"""The controller core is pure: no clock, no I/O, no threads, no CAN, no logging, no globals.

Checked twice: each file's own imports (statically), and what importing every module of the
package really loads (``sys.modules`` of a fresh interpreter: also what the imports import)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import textwrap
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
# Nothing of these may be in sys.modules after importing all of walkerd.control: the daemon's
# configuration and I/O libraries, and the layers below the core.
NOT_LOADED = (
    "yaml",
    "can",
    "cantools",
    "structlog",
    "firmware_protocol",
    "walkerd.config",
    "walkerd.io",
    "walkerd.daemon",
    "walkerd.sim",
    "walkerd.rig",
    "walkerd.tuning",
    "walkerd.cli",
)
# In a fresh interpreter: import every module of walkerd.control (found by pkgutil), one by
# one, noting which forbidden modules each import brought in; print that as JSON.
PROBE = textwrap.dedent(
    """
    import importlib, json, pkgutil, sys
    import walkerd.control as pkg
    bad = tuple(sys.argv[1:])
    def loaded():
        return {m for m in sys.modules if m in bad or m.startswith(tuple(b + "." for b in bad))}
    found, seen = {}, loaded()
    found["walkerd.control"] = sorted(seen)
    names = sorted(m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."))
    for name in names:
        importlib.import_module(name)
        now = loaded()
        found[name] = sorted(now - seen)
        seen = now
    print(json.dumps({"modules": names, "found": found}))
    """
)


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


def test_importing_all_of_control_loads_nothing_impure() -> None:
    """Not only the direct imports: whatever they import in turn (a fresh interpreter, so
    nothing the test session loaded counts)."""
    r = subprocess.run(
        [sys.executable, "-c", PROBE, *NOT_LOADED],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=CONTROL.parents[1],
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.splitlines()[-1])
    files = {f"walkerd.control.{f.stem}" for f in CONTROL.glob("*.py") if f.stem != "__init__"}
    assert files <= set(out["modules"]), out["modules"]  # every module imported
    # Each import with what it brought in (a package's submodules left out).
    offenders = {
        name: [m for m in mods if m.rpartition(".")[0] not in mods]
        for name, mods in out["found"].items()
        if mods
    }
    assert not offenders, "importing walkerd.control loads " + "; ".join(
        f"{name}: {', '.join(mods)}" for name, mods in offenders.items()
    )
