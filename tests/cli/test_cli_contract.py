"""The command line's contract (walkerd/cli/__init__.py): every command module has
``add_subparser``, its parser works standalone and under a subparsers action, every error is
one line ``PROG: message`` and exit 2, Ctrl-C is one line and 130, and every console script
is ``walkerd.cli.<its name>:main``."""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import signal
import subprocess
import sys
import time
import tomllib
import types
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

import walkerd.cli
import walkerd.launch as launch
from firmware_protocol import EncodeError, ProtocolError
from walkerd.cli import (
    EXIT_BAD_INPUT,
    EXIT_INTERRUPTED,
    CommandError,
    Standalone,
    execute,
    standalone_parser,
)
from walkerd.cli import walkerd as walkerd_cli
from walkerd.config import ConfigError
from walkerd.errors import WalkerdError

ROOT = Path(__file__).resolve().parents[2]
BUILD_TOOLS = {"manuals"}  # python -m walkerd.cli.NAME at build time, not a command
MODULES = sorted(
    m.name for m in pkgutil.iter_modules(walkerd.cli.__path__) if m.name not in BUILD_TOOLS
)
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]

# A console script's module: argv that parses (MISSING: a file that does not exist).
SCRIPT_ARGV = {
    "walker_sim": ["MISSING"],
    "walker_plant": ["--bus-interface", "virtual", "--bus-channel", "c", "--scenario", "MISSING"],
    "walker_tune": ["--param", "v_bar=0.3", "--config", "MISSING"],
    "walker_replay": ["MISSING"],
    "walker_monitor": ["--interface", "udp_multicast", "--channel", "x", "--duration", "0.1"],
    "walker_identify": ["MISSING"],
    "walker_config": ["dump", "MISSING"],
    "walkerd": ["check-config", "MISSING"],
}
# A walkerd subcommand's module: its argv under ``walkerd``.
SUBCOMMAND_ARGV = {
    "walkerd_run": ["run", "--config", "MISSING"],
    "walkerd_demo": ["demo", "--config", "MISSING", "--no-plots"],
    "walkerd_check_config": ["check-config", "MISSING"],
    "walkerd_control": ["status", "--socket", "MISSING"],
    "walkerd_replay": ["replay", "MISSING"],
}


def module(name: str) -> ModuleType:
    return importlib.import_module(f"walkerd.cli.{name}")


def prog(name: str) -> str:
    return name.replace("_", "-")


def real_argv(argv: list[str], tmp_path: Path) -> list[str]:
    return [str(tmp_path / "missing.yaml") if a == "MISSING" else a for a in argv]


def test_every_module_is_listed() -> None:
    assert set(MODULES) == set(SCRIPT_ARGV) | set(SUBCOMMAND_ARGV)
    assert {f"walkerd.cli.{m}" for m in SUBCOMMAND_ARGV} == {
        m.__name__ for m in walkerd_cli.SUBCOMMANDS
    }


@pytest.mark.parametrize("name", MODULES)
def test_every_module_has_add_subparser(name: str) -> None:
    mod = module(name)
    assert callable(mod.add_subparser)
    assert callable(getattr(mod, "main", None)) == (name in SCRIPT_ARGV)


@pytest.mark.parametrize("name", sorted(SCRIPT_ARGV))
def test_script_parser_standalone_and_as_a_subcommand(name: str, tmp_path: Path) -> None:
    mod = module(name)
    argv = real_argv(SCRIPT_ARGV[name], tmp_path)
    alone = standalone_parser(mod.add_subparser)
    assert alone.prog == prog(name)
    args = alone.parse_args(argv)
    if name != "walkerd":  # the dispatcher's func is its subcommand's
        assert args.func.__module__ == mod.__name__
    # The same add_subparser under a real subparsers action (cantools' contract).
    host = argparse.ArgumentParser(prog="host")
    mod.add_subparser(host.add_subparsers(dest="host_command", required=True))
    hosted = host.parse_args([prog(name), *argv])
    assert hosted.func is args.func
    assert vars(hosted) == {**vars(args), "host_command": prog(name)}


@pytest.mark.parametrize("name", sorted(SUBCOMMAND_ARGV))
def test_subcommand_parser_under_walkerd_and_standalone(name: str, tmp_path: Path) -> None:
    mod = module(name)
    argv = real_argv(SUBCOMMAND_ARGV[name], tmp_path)
    args = standalone_parser(walkerd_cli.add_subparser).parse_args(argv)
    assert args.func is mod.run and args.command == argv[0]
    shim = Standalone()
    mod.add_subparser(shim)
    assert argv[0] in [p.prog for p in shim.parsers]
    if len(shim.parsers) == 1:
        alone = standalone_parser(mod.add_subparser).parse_args(argv[1:])
        assert alone.func is mod.run


def test_control_subcommands_share_one_module() -> None:
    shim = Standalone()
    module("walkerd_control").add_subparser(shim)
    assert [p.prog for p in shim.parsers] == [
        "goal",
        "pose-fix",
        "status",
        "reset",
        "clear",
        "config",
    ]
    with pytest.raises(TypeError, match="6 commands"):
        standalone_parser(module("walkerd_control").add_subparser)


def entry(name: str) -> tuple[str, Callable[[list[str]], int], list[str]]:
    """(PROG, main, argv) for a script module or a walkerd subcommand module."""
    if name in SCRIPT_ARGV:
        return prog(name), module(name).main, SCRIPT_ARGV[name]
    return "walkerd", walkerd_cli.main, SUBCOMMAND_ARGV[name]


@pytest.mark.parametrize("name", MODULES)
def test_bad_input_is_one_line_and_exit_2(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Real commands on a file that does not exist (or a refused bus interface)."""
    p, main, argv = entry(name)
    argv = real_argv(argv, tmp_path)
    assert main(argv) == EXIT_BAD_INPUT
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and err.endswith("\n")
    assert err.startswith(f"{p}: ")
    assert "missing.yaml" in err or "not allowed" in err


@pytest.mark.parametrize(
    ("name", "argv", "needle"),
    [
        (
            "walker_plant",
            [
                "--bus-interface",
                "virtual",
                "--bus-channel",
                "c",
                "--scenario",
                "S",
                "--duration",
                "0",
            ],
            "--duration must be > 0",
        ),
        ("walker_tune", [], "nothing to sweep"),
        ("walker_tune", ["--param", "speed=1"], "NAME one of"),
        ("walker_identify", ["LOG", "--straight", "LOG"], "--straight and --length go together"),
        ("walker_sim", ["S", "--no-plots", "--out", "FILE/sub"], ": cannot write output: "),
        ("walker_config", ["write", "FILE/sub.yaml"], "sub.yaml: cannot write: "),
    ],
)
def test_command_errors_are_one_line_and_exit_2(
    name: str, argv: list[str], needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "file").write_text("not a directory\n")
    subst = {
        "S": str(ROOT / "scenarios" / "push-pull-push.yaml"),
        "LOG": str(tmp_path / "walk.log"),
        "FILE/sub": str(tmp_path / "file" / "sub"),
        "FILE/sub.yaml": str(tmp_path / "file" / "sub.yaml"),
    }
    assert module(name).main([subst.get(a, a) for a in argv]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"{prog(name)}: ") and needle in err


def raise_from_command(
    name: str, exc: BaseException, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> tuple[str, Callable[[list[str]], int], list[str]]:
    """Make the command that ``name``'s argv selects raise ``exc``."""
    p, main, argv = entry(name)
    argv = real_argv(argv, tmp_path)
    parser = (
        standalone_parser(module(name).add_subparser)
        if name in SCRIPT_ARGV
        else standalone_parser(walkerd_cli.add_subparser)
    )
    func = parser.parse_args(argv).func
    owner = sys.modules[func.__module__]

    def boom(args: argparse.Namespace) -> int:
        raise exc

    monkeypatch.setattr(owner, func.__name__, boom)
    return p, main, argv


@pytest.mark.parametrize("name", MODULES)
def test_interrupt_is_one_line_and_exit_130(
    name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    p, main, argv = raise_from_command(name, KeyboardInterrupt(), monkeypatch, tmp_path)
    assert main(argv) == EXIT_INTERRUPTED
    out, err = capsys.readouterr()
    assert out == "" and err == f"{p}: interrupted\n"


@pytest.mark.parametrize(
    "exc",
    [
        WalkerdError("some resource: gone"),
        ConfigError("f.yaml", "a.b", "must be > 0"),
        CommandError("--x must be positive"),
        ProtocolError("walker.dbc: bad"),
        EncodeError("K_r: out of range"),
    ],
)
@pytest.mark.parametrize("name", ["walker_sim", "walkerd_demo", "walker_config"])
def test_every_error_kind_is_one_line_and_exit_2(
    name: str,
    exc: Exception,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    p, main, argv = raise_from_command(name, exc, monkeypatch, tmp_path)
    assert main(argv) == EXIT_BAD_INPUT
    assert capsys.readouterr().err == f"{p}: {exc}\n"


def test_other_exceptions_are_not_swallowed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _, main, argv = raise_from_command("walker_sim", RuntimeError("bug"), monkeypatch, tmp_path)
    with pytest.raises(RuntimeError, match="bug"):
        main(argv)


def test_execute_returns_the_commands_code() -> None:
    ap = argparse.ArgumentParser(prog="t")
    ap.set_defaults(func=lambda args: 1)
    assert execute(ap, []) == 1


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_console_scripts_point_to_their_module(
    script: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``walker-x`` is ``walkerd.launch:walker_x``, which launches ``walkerd.cli.walker_x``."""
    name = script.replace("-", "_")
    assert SCRIPTS[script] == f"walkerd.launch:{name}"
    launched: list[str] = []
    monkeypatch.setattr(launch, "launch", lambda module: launched.append(module) or 0)
    assert getattr(launch, name)() == 0 and launched == [name]
    mod = importlib.import_module(f"walkerd.cli.{name}")
    assert standalone_parser(mod.add_subparser).prog == script


def test_a_ctrl_c_while_a_command_imports_is_one_line_and_130(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """SIGINT while the command's module is imported (sent amid the import): held until the
    import is done, then the one line and 130, as anywhere in a command; the command does
    not run."""
    real = importlib.import_module
    ran: list[str] = []

    def importing(name: str) -> object:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # (it would have landed by now)
        mod = real(name)
        return types.SimpleNamespace(main=lambda: ran.append(name) or 0, real=mod)

    monkeypatch.setattr(launch, "importlib", types.SimpleNamespace(import_module=importing))
    assert launch.launch("walker_config") == 130
    assert ran == [] and capsys.readouterr().err == "walker-config: interrupted\n"


def test_every_script_module_is_a_console_script() -> None:
    assert {prog(m) for m in SCRIPT_ARGV} == set(SCRIPTS)


@pytest.mark.parametrize("name", sorted(SCRIPT_ARGV))
def test_python_dash_m_runs_the_module(name: str) -> None:
    r = subprocess.run(
        [sys.executable, "-m", f"walkerd.cli.{name}", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0 and r.stdout.startswith(f"usage: {prog(name)} ")
