"""The wheel is self-contained: installed alone into a fresh venv outside the checkout (the
dependencies from a wheelhouse of constraints.txt's versions, no matplotlib), ``walkerd demo``
finds its scenario, ``walkerd check-config`` the shipped configuration, walker-sim writes its
trace and says in one line that plots need matplotlib, and every command has ``--version``
with the commit the wheel was built from."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from .artifacts import REPO, built_wheel, wheelhouse

COMMANDS = ("walkerd", "walker-sim", "walker-plant", "walker-tune", "walker-replay")
COMMANDS += ("walker-monitor", "walker-identify", "walker-config")
VERSION = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]


@pytest.fixture(scope="module")
def fresh_venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A venv in a temporary folder with only the wheel and its pinned dependencies."""
    wheel = built_wheel(tmp_path_factory.mktemp("dist"))
    venv = tmp_path_factory.mktemp("fresh") / "venv"
    subprocess.run([sys._base_executable, "-m", "venv", str(venv)], check=True)  # type: ignore[attr-defined]
    subprocess.run(
        [
            *(str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--no-index"),
            *("--disable-pip-version-check", "--find-links", str(wheelhouse())),
            *("-c", str(REPO / "constraints.txt"), str(wheel)),
        ],
        check=True,
    )
    return venv


def run(venv: Path, *cmd: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(venv / "bin" / cmd[0]), *cmd[1:]],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=600,
        env={"PATH": f"{venv / 'bin'}:/usr/bin:/bin", "HOME": str(cwd), "LANG": "C.UTF-8"},
        check=False,
    )


def test_the_wheel_carries_the_data_and_the_license(tmp_path: Path) -> None:
    wheel = built_wheel(tmp_path.parent / "dist-check")
    names = set(zipfile.ZipFile(wheel).namelist())
    top = REPO / "scenarios"
    repo_files = [p.relative_to(top) for p in top.rglob("*") if p.is_file()]
    assert repo_files
    missing = [str(p) for p in repo_files if f"walkerd/data/scenarios/{p}" not in names]
    assert not missing, f"scenarios not in the wheel: {missing}"
    for f in ("walkerd.service", "80-can0.network", "walkerd.sysusers"):
        assert f"walkerd/data/systemd/{f}" in names
    assert "walkerd/data/config/walkerd.yaml" in names
    # the compiled hot path of a replan (walkerd/control/_replan.c): a platform wheel
    assert any(n.startswith("walkerd/control/_replan.") and n.endswith(".so") for n in names)
    c_files = [p.name for p in (REPO / "firmware_protocol" / "c").iterdir()]
    assert all(f"firmware_protocol/c/{n}" in names for n in c_files), c_files
    assert f"walkerd-{VERSION}.dist-info/licenses/LICENSE" in names
    # The commit file names the checkout's HEAD (or is absent outside git).
    head = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    if head:
        commit = zipfile.ZipFile(wheel).read("walkerd/_commit.txt").decode().strip()
        assert commit.split("-")[0] == head


@pytest.mark.slow
def test_the_fresh_venv_finds_everything(fresh_venv: Path, tmp_path: Path) -> None:
    py = fresh_venv / "bin" / "python"
    where = subprocess.run(
        [str(py), "-c", "from walkerd import resources as r; print(r.default_config());"
         "print(r.scenario()); print(r.c_sources_dir()); import matplotlib"],
        capture_output=True, text=True, cwd=tmp_path, check=False,
    )  # fmt: skip
    config, scenario, c_dir = where.stdout.split()
    assert "ModuleNotFoundError: No module named 'matplotlib'" in where.stderr  # not installed
    site = str(fresh_venv / "lib")
    assert config.startswith(site) and scenario.startswith(site) and c_dir.startswith(site)
    assert (Path(c_dir) / "walker.c").read_bytes() == (
        REPO / "firmware_protocol" / "c" / "walker.c"
    ).read_bytes()

    r = run(fresh_venv, "walkerd", "check-config", config, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow
def test_walkerd_demo_runs_from_the_wheel(fresh_venv: Path, tmp_path: Path) -> None:
    r = run(fresh_venv, "walkerd", "demo", "--json", "--out", "demo", cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    summary = json.loads(r.stdout)
    assert summary["reached"] is True, summary


@pytest.mark.slow
def test_walker_sim_without_matplotlib_says_so_in_one_line(
    fresh_venv: Path, tmp_path: Path
) -> None:
    scenario = subprocess.run(
        [str(fresh_venv / "bin" / "python"), "-c",
         "from walkerd import resources; print(resources.scenario('s-shape-20N.yaml'))"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    r = run(fresh_venv, "walker-sim", scenario, "--out", "sim", cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    said = [line for line in (r.stdout + r.stderr).splitlines() if "matplotlib" in line]
    assert len(said) == 1, r.stdout + r.stderr
    traces = list((tmp_path / "sim").glob("*.csv"))
    assert traces, sorted(p.name for p in (tmp_path / "sim").iterdir())
    with traces[0].open() as f:
        assert len(list(csv.reader(f))) > 100
    assert not list((tmp_path / "sim").glob("*.png"))


@pytest.mark.slow
def test_every_command_has_version(fresh_venv: Path, tmp_path: Path) -> None:
    files = list((fresh_venv / "lib").glob("python3*/site-packages/walkerd/_commit.txt"))
    wheel_commit = files[0].read_text().strip() if files else None
    for cmd in COMMANDS:
        r = run(fresh_venv, cmd, "--version", cwd=tmp_path)
        assert r.returncode == 0, (cmd, r.stdout + r.stderr)
        line = r.stdout.strip()
        assert line.startswith(f"{cmd} {VERSION}"), line
        if wheel_commit:
            assert f"(commit {wheel_commit})" in line, line
