"""The command-line conventions every console script shares (walkerd/cli/__init__.py):
``--version``, argparse's usage errors, plain help texts, and plots that need matplotlib."""

from __future__ import annotations

import importlib
import os
import re
import shutil
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from walkerd import version as wv
from walkerd.cli import EXIT_BAD_INPUT, EXIT_OK, plain, plots_wanted, standalone_parser
from walkerd.cli.manuals import SCRIPTS, walk

ROOT = Path(__file__).resolve().parents[2]
CONSOLE_SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
VERSION_LINE = re.compile(
    r"^(?P<prog>[a-z-]+) (?P<version>\S+)( \(commit (?P<commit>[0-9a-f]{4,40})\))?$"
)


def git(*args: str, cwd: Path = ROOT) -> str | None:
    """An independent reference: git's own answer, or None without git or a work tree."""
    if shutil.which("git") is None:
        return None
    r = subprocess.run(["git", "-C", str(cwd), *args], capture_output=True, text=True)
    return r.stdout.strip() if r.returncode == 0 else None


def expected_commit() -> str | None:
    """What --version must show: the build-time file's commit, else this checkout's HEAD (the
    package directory is the top of the work tree here), else none."""
    from_file = wv.commit_from_file()
    if from_file:
        return from_file
    if git("rev-parse", "--show-toplevel") == str(ROOT):
        return git("rev-parse", "--short", "HEAD")
    return None


def check_version_line(line: str, prog: str) -> None:
    m = VERSION_LINE.match(line)
    assert m, line
    assert m["prog"] == prog
    assert m["version"] == metadata.version("walkerd")
    assert m["commit"] == expected_commit()


def test_scripts_are_pyprojects() -> None:
    assert {s.replace("_", "-") for s in SCRIPTS} == set(CONSOLE_SCRIPTS)


@pytest.mark.parametrize("name", SCRIPTS)
def test_version_from_main(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    main = importlib.import_module(f"walkerd.cli.{name}").main
    with pytest.raises(SystemExit) as ei:
        main(["--version"])
    assert ei.value.code == EXIT_OK
    out, err = capsys.readouterr()
    assert err == "" and out.endswith("\n") and out.count("\n") == 1
    check_version_line(out.rstrip("\n"), name.replace("_", "-"))


def test_version_from_the_installed_scripts() -> None:
    """Every console script of .venv/bin, at once (each imports its command's libraries)."""
    bindir = Path(sys.executable).parent
    missing = [s for s in CONSOLE_SCRIPTS if not (bindir / s).exists()]
    if missing:
        pytest.skip(f"not installed in {bindir}: {missing}")
    procs = {
        s: subprocess.Popen(
            [str(bindir / s), "--version"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd="/",
        )
        for s in CONSOLE_SCRIPTS
    }
    for script, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0 and err == "", (script, err)
        check_version_line(out.rstrip("\n"), script)


def test_version_line_without_commit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(wv, "commit", lambda: None)
    assert wv.version_line("walker-sim") == f"walker-sim {metadata.version('walkerd')}"


def test_commit_file(tmp_path: Path) -> None:
    assert wv.commit_from_file(tmp_path) is None
    (tmp_path / wv.COMMIT_FILE).write_text("")
    assert wv.commit_from_file(tmp_path) is None
    (tmp_path / wv.COMMIT_FILE).write_text("abc1234\nsomething else\n")
    assert wv.commit_from_file(tmp_path) == "abc1234"


@pytest.mark.skipif(shutil.which("git") is None, reason="no git")
def test_commit_from_git_only_at_the_top_of_a_work_tree(tmp_path: Path) -> None:
    pkg = tmp_path / "repo" / "walkerd"
    pkg.mkdir(parents=True)
    assert wv.commit_from_git(pkg) is None  # not a work tree
    repo = pkg.parent
    env = {
        **os.environ,
        "GIT_AUTHOR_NAME": "t",
        "GIT_AUTHOR_EMAIL": "t@t",
        "GIT_COMMITTER_NAME": "t",
        "GIT_COMMITTER_EMAIL": "t@t",
    }
    for cmd in (["init", "-q"], ["commit", "-q", "--allow-empty", "-m", "x"]):
        subprocess.run(["git", "-C", str(repo), *cmd], check=True, env=env)
    head = git("rev-parse", "--short", "HEAD", cwd=repo)
    assert head and wv.commit_from_git(pkg) == head
    deeper = repo / "venv" / "site-packages" / "walkerd"  # an install inside someone's tree
    deeper.mkdir(parents=True)
    assert wv.commit_from_git(deeper) is None


def test_commit_from_git_without_git(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))  # no git on the PATH
    assert wv.commit_from_git(ROOT / "walkerd") is None


@pytest.mark.parametrize("name", SCRIPTS)
def test_usage_errors_print_the_usage_line(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    main = importlib.import_module(f"walkerd.cli.{name}").main
    prog = name.replace("_", "-")
    with pytest.raises(SystemExit) as ei:
        main(["--no-such-option"])
    assert ei.value.code == EXIT_BAD_INPUT
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith(f"usage: {prog} ")
    assert err[-1].startswith(f"{prog}: error: ")  # walkerd: its COMMAND is missing first


def test_walker_plant_missing_arguments_print_the_usage_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from walkerd.cli.walker_plant import main

    with pytest.raises(SystemExit) as ei:
        main(["--bus-interface", "virtual"])
    assert ei.value.code == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith("usage: walker-plant ")
    assert "walker-plant: error: the following arguments are required: --bus-channel" in err


MARKUP = re.compile(r"``|:[a-z]+(:[a-z]+)?:`|\*\*")


@pytest.mark.parametrize("name", SCRIPTS)
def test_help_texts_are_plain(name: str) -> None:
    """No reST markup in any --help, the subcommands' included."""
    parser = standalone_parser(importlib.import_module(f"walkerd.cli.{name}").add_subparser)
    for p in walk(parser):
        text = p.format_help()
        assert not MARKUP.search(text), (p.prog, MARKUP.search(text))


@pytest.mark.parametrize(
    ("rst", "text"),
    [
        ("``walker-sim`` runs", "walker-sim runs"),
        (":mod:`walkerd.rig.emulator`", "walkerd.rig.emulator"),
        (":mod:`.walkerd_run`", "walkerd_run"),
        (":class:`~walkerd.rig.emulator.PlantEmulator`", "PlantEmulator"),
        (":py:func:`f`", "f"),
        (":ref:`the tuning guide <tuning>`", "the tuning guide"),
        ("**The contract** (x)", "The contract (x)"),
        ("an example::\n\n    walker-sim X", "an example:\n\n    walker-sim X"),
        ("*.yaml and DIR/*.csv", "*.yaml and DIR/*.csv"),
        ("a ``multi\nline`` literal", "a multi\nline literal"),
    ],
)
def test_plain(rst: str, text: str) -> None:
    assert plain(rst) == text


PLAIN = st.text(st.characters(blacklist_characters="`*:"))


@given(PLAIN)
def test_plain_keeps_text_without_markup(s: str) -> None:
    assert plain(s) == s


@given(PLAIN, PLAIN, PLAIN)
def test_plain_removes_literals_and_roles(a: str, b: str, c: str) -> None:
    word = "x" + b.replace("\n", " ") + "x"
    out = plain(f"{a}``{word}``{c} :mod:`{word}`")
    assert out == f"{a}{word}{c} {word}" and "``" not in out


def test_plots_wanted(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    assert plots_wanted("walker-sim", no_plots=True) is False
    assert capsys.readouterr().err == ""
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib: ImportError
    assert plots_wanted("walker-sim", no_plots=False) is False
    assert capsys.readouterr().err == (
        "walker-sim: plots need matplotlib (pip install 'walkerd[plots]'); wrote no plots\n"
    )
    assert plots_wanted("walker-sim", no_plots=True) is False
    assert capsys.readouterr().err == ""


SHORT = """\
name: short
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
stand_s: 0
duration_s: 0.5
"""

NO_MATPLOTLIB = (
    "import sys; sys.modules['matplotlib'] = None; "
    "from walkerd.cli.walker_sim import main; sys.exit(main(sys.argv[1:]))"
)


def test_walker_sim_without_matplotlib_writes_its_csvs_and_exits_0(tmp_path: Path) -> None:
    sc = tmp_path / "short.yaml"
    sc.write_text(SHORT)
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-c", NO_MATPLOTLIB, str(sc), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert r.returncode == EXIT_OK, r.stderr
    assert r.stderr == (
        "walker-sim: plots need matplotlib (pip install 'walkerd[plots]'); wrote no plots\n"
    )
    assert sorted(p.name for p in out.iterdir()) == ["summary.json", "trace.csv"]
    assert f"wrote {out}/trace.csv, summary.json\n" in r.stdout


def test_walker_sim_no_plots_does_not_ask_for_matplotlib(tmp_path: Path) -> None:
    sc = tmp_path / "short.yaml"
    sc.write_text(SHORT)
    r = subprocess.run(
        [sys.executable, "-c", NO_MATPLOTLIB, str(sc), "--out", str(tmp_path / "o"), "--no-plots"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert r.returncode == EXIT_OK and r.stderr == ""
