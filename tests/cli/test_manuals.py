"""``python -m walkerd.cli.manuals --out DIR``: a man page and bash and zsh completions for
every console script, from the scripts' own parsers."""

from __future__ import annotations

import argparse
import importlib
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from walkerd.cli import standalone_parser
from walkerd.cli.manuals import SCRIPTS, main, roff_safe, walk

PROGS = [s.replace("_", "-") for s in SCRIPTS]


@pytest.fixture(scope="module")
def out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("share")
    assert main(["--out", str(d)]) == 0
    return d


def parser(prog: str) -> argparse.ArgumentParser:
    mod = importlib.import_module(f"walkerd.cli.{prog.replace('-', '_')}")
    return standalone_parser(mod.add_subparser)


def roff_text(page: str) -> str:
    """The page's words: roff's escapes and font changes undone."""
    text = re.sub(r"\\f[BIRP]|\\,|\\/", "", page)
    return text.replace("\\-", "-").replace("\\(aq", "'")


def test_one_page_and_two_completions_per_command(out: Path) -> None:
    assert sorted(p.name for p in (out / "man" / "man1").iterdir()) == sorted(
        f"{p}.1" for p in PROGS
    )
    assert sorted(p.name for p in (out / "bash-completion" / "completions").iterdir()) == sorted(
        PROGS
    )
    assert sorted(p.name for p in (out / "zsh" / "vendor-completions").iterdir()) == sorted(
        f"_{p}" for p in PROGS
    )


@pytest.mark.parametrize("prog", PROGS)
def test_man_page_has_every_option(prog: str, out: Path) -> None:
    page = (out / "man" / "man1" / f"{prog}.1").read_text()
    sections = re.findall(r"^\.SH (\S+)", page, re.MULTILINE)
    assert sections[:2] == ["NAME", "SYNOPSIS"] and any(s == "OPTIONS" for s in sections)
    text = roff_text(page)
    name_line = text.split(".SH NAME\n", 1)[1].splitlines()[0]
    assert name_line.startswith(f"{prog} - ") and len(name_line) > len(prog) + 5
    for p in walk(parser(prog)):
        for action in p._actions:
            for opt in action.option_strings:
                if opt not in ("-h", "--help"):
                    assert opt in text, (p.prog, opt)
    assert "--version" in text and "``" not in text


@pytest.mark.parametrize("prog", PROGS)
def test_man_page_renders_without_warnings(prog: str, out: Path) -> None:
    if shutil.which("groff") is None:
        pytest.skip("no groff")
    r = subprocess.run(
        ["groff", "-man", "-Tutf8", "-ww", str(out / "man" / "man1" / f"{prog}.1")],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 0 and r.stderr == ""
    shown = re.sub(".\x08", "", r.stdout)  # overstruck bold
    assert shown.startswith(f"{prog.upper()}(1)") and "SYNOPSIS" in shown


def test_man_l_renders(out: Path) -> None:
    if shutil.which("man") is None:
        pytest.skip("no man")
    r = subprocess.run(
        ["man", "-l", str(out / "man" / "man1" / "walkerd.1")],
        capture_output=True,
        text=True,
        timeout=30,
        env={"MANWIDTH": "80", "MANPAGER": "cat", "PAGER": "cat", "PATH": "/usr/bin:/bin"},
    )
    assert r.returncode == 0 and "walkerd - " in r.stdout and "check-config" in r.stdout


@pytest.mark.parametrize("prog", PROGS)
def test_bash_completion_parses(prog: str, out: Path) -> None:
    script = out / "bash-completion" / "completions" / prog
    r = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr


def complete(out: Path, prog: str, words: list[str]) -> list[str]:
    """What bash offers for ``prog WORDS`` (the last word being completed)."""
    func = "_shtab_" + prog.replace("-", "_")
    script = out / "bash-completion" / "completions" / prog
    line = [prog, *words]
    quoted = " ".join(f"'{w}'" for w in line)
    cmd = (
        f"source '{script}'; COMP_WORDS=({quoted}); COMP_CWORD={len(words)}; "
        f"{func} '{prog}' '{line[-1]}' '{line[-2]}'; "
        "printf '%s\\n' \"${COMPREPLY[@]}\""
    )
    r = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    return r.stdout.split()


def test_bash_completes_subcommands_and_options(out: Path) -> None:
    sub = next(a for a in parser("walkerd")._actions if isinstance(a, argparse._SubParsersAction))
    assert sorted(complete(out, "walkerd", [""])) == sorted(sub.choices)
    assert "--no-plots" in complete(out, "walker-sim", ["--no"])
    check = sub.choices["check-config"]
    longs = [o for a in check._actions for o in a.option_strings if o.startswith("--")]
    assert sorted(complete(out, "walkerd", ["check-config", "--"])) == sorted(longs)


def test_zsh_completion_parses(out: Path) -> None:
    if shutil.which("zsh") is None:
        pytest.skip("no zsh")
    for prog in PROGS:
        script = out / "zsh" / "vendor-completions" / f"_{prog}"
        r = subprocess.run(["zsh", "-n", str(script)], capture_output=True, text=True)
        assert r.returncode == 0, (prog, r.stderr)


def test_the_commands_do_not_import_the_build_tools() -> None:
    """shtab and argparse-manpage are for the build: no command imports them."""
    code = (
        "import sys\n"
        + "".join(f"import walkerd.cli.{m}\n" for m in SCRIPTS)
        + "print(sorted(m for m in ('shtab', 'argparse_manpage') if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stderr


def test_roff_safe_escapes_text_that_roff_would_read_as_requests() -> None:
    page = ".TH X\n.SH NAME\n.csv, .trc\n'quoted\nplain .x\n.TP\n"
    assert roff_safe(page) == ".TH X\n.SH NAME\n\\&.csv, .trc\n\\&'quoted\nplain .x\n.TP\n"


def test_pages_are_reproducible(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With SOURCE_DATE_EPOCH (reproducible builds) the pages carry its date, byte for byte."""
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")  # 2023-11-14 UTC
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["--out", str(a)]) == 0 and main(["--out", str(b)]) == 0
    for f in sorted(a.rglob("*")):
        if f.is_file():
            assert f.read_bytes() == (b / f.relative_to(a)).read_bytes(), f
    assert '"2023\\-11\\-14"' in (a / "man" / "man1" / "walkerd.1").read_text().splitlines()[0]
