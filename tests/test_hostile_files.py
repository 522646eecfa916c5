"""Issue 11 item 12: hostile files give one line and exit 2, never a traceback or a hang.

Every reader of a file named by a user (config and scenario YAML, force CSV, tick recording,
CAN log) reads only a regular file, bounded in size, through :mod:`walkerd.io.files`; YAML
is bounded while composing (aliases expanded, depth, integer length); JSON lines are bounded
in length and nesting; JSON output is strict (no NaN, no Infinity)."""

from __future__ import annotations

import ast
import json
import math
import os
import subprocess
import sys
import threading
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from testkit import CFG, ROOT, scenario, walk

from walkerd.cli.walker_replay import main as walker_replay_main
from walkerd.cli.walker_sim import main as walker_sim_main
from walkerd.cli.walkerd import main as walkerd_main
from walkerd.config import MAX_YAML_NODES, ConfigError, read_yaml
from walkerd.io.files import (
    MAX_YAML_BYTES,
    FileError,
    null_nonfinite,
    open_regular,
    read_bounded,
)
from walkerd.sim import force
from walkerd.sim.report import report
from walkerd.sim.scenario import load_scenario
from walkerd.tuning.logs import LogError, is_recording, read_log

S_SHAPE = "start: [0.0, 0.0, 1.5707963]\ngoal: [6.0, 6.0, 1.5707963]\n"


def one_line(capsys: pytest.CaptureFixture[str], prog: str, *needles: str) -> str:
    """The command's stderr: exactly one line ``PROG: ...`` holding every needle."""
    _, err = capsys.readouterr()
    assert err.count("\n") == 1 and err.startswith(f"{prog}: "), err[:2000]
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err
    return err


def check_config(capsys: pytest.CaptureFixture[str], path: Path, *needles: str) -> str:
    assert walkerd_main(["check-config", str(path)]) == 2
    return one_line(capsys, "walkerd", str(path), *needles)


def no_hang(fn: Callable[[], Any], fifo: Path, timeout: float = 60.0) -> Any:
    """``fn()``, failing (not hanging) if it blocks on ``fifo``: a guard, not a timing."""
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn()
        except BaseException as exc:  # handed to the test
            box["error"] = exc

    th = threading.Thread(target=target, daemon=True)
    th.start()
    th.join(timeout)
    if th.is_alive():
        fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)  # release the blocked reader
        os.close(fd)
        pytest.fail(f"reading the FIFO {fifo} blocked")
    if "error" in box:
        raise box["error"]
    return box.get("value")


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    p = tmp_path / "fifo"
    os.mkfifo(p)
    return p


# -- configs and scenarios (the one YAML loader) ---------------------------------------------


def test_config_with_a_400_digit_int(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("daemon:\n  health_period_s: " + "9" * 400 + "\n")
    check_config(capsys, f, "line 2", "integer")


def test_config_with_a_5000_digit_int(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("daemon:\n  health_period_s: " + "9" * 5000 + "\n")
    err = check_config(capsys, f, "line 2", "integer")
    assert len(err) < 200


def test_config_that_is_not_utf8(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "c.yaml"
    f.write_bytes(b"robot:\n  m: \xff\xfe\n")
    check_config(capsys, f, "not UTF-8")


def test_config_of_100k_nested_brackets(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("a: " + "[" * 100_000 + "]" * 100_000 + "\n")
    check_config(capsys, f, "nested deeper")


def bomb_list(levels: int = 8, width: int = 9) -> str:
    """A YAML alias bomb: ``width ** (levels + 1)`` scalars from a few hundred bytes."""
    items = ["&a0 [" + ", ".join(["x"] * width) + "]"]
    items += [f"&a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]" for i in range(1, levels + 1)]
    return "[" + ", ".join(items) + "]"


def alias_bomb() -> str:
    return "robot:\n  m: " + bomb_list() + "\n"


def test_alias_bomb_is_refused_early_in_bounded_memory(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """8 levels of 9 aliases (48 s and 1.1 GB before, then a 254 MB error line): refused
    while composing, once the expanded count passes MAX_YAML_NODES, in a few MB."""
    f = tmp_path / "bomb.yaml"
    f.write_text(alias_bomb())
    assert MAX_YAML_NODES * 1000 < 9**9
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError, match="aliases expanded") as info:
            read_yaml(f)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 16 * 2**20, peak
    assert "\n" not in str(info.value) and len(str(info.value)) < 200
    check_config(capsys, f, "aliases expanded")


def test_a_few_aliases_are_still_yaml(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("controller:\n  Kc: &kc [0.08, 0.08]\n  v_bar: 0.3\n")
    assert read_yaml(f)["controller"]["Kc"] == [0.08, 0.08]


@pytest.mark.parametrize(
    ("text", "line", "key", "first"),
    [
        ("brake:\n  torque_max_Nm: 4.0\n  torque_max_Nm: 40.0\n", 3, "torque_max_Nm", 2),
        ("controller:\n  K_max: 5\nbrake: {}\ncontroller:\n  K_max: 9\n", 4, "controller", 1),
        ("path: {turning_radius: 2, turning_radius: 3}\n", 1, "turning_radius", 1),
    ],
)
def test_a_key_given_twice_is_refused(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    text: str,
    line: int,
    key: str,
    first: int,
) -> None:
    """PyYAML keeps a repeated key's last value: a second safety limit further down a file
    would silently win. Refused in a config and in a scenario, naming both lines."""
    f = tmp_path / "c.yaml"
    f.write_text(text)
    check_config(capsys, f, f"line {line}: key {key!r} given twice", f"first at line {first}")
    sc = tmp_path / "s.yaml"
    sc.write_text(f"{S_SHAPE}duration_s: 10\nduration_s: 20\n")
    with pytest.raises(ConfigError, match="line 4: key 'duration_s' given twice"):
        load_scenario(sc)


def test_a_merged_key_may_be_overridden(tmp_path: Path) -> None:
    """YAML's merge (``<<``) brings keys in that the mapping itself may override."""
    f = tmp_path / "c.yaml"
    f.write_text("x: &base {v_bar: 0.2, F_min: 2.0}\ncontroller:\n  <<: *base\n  v_bar: 0.25\n")
    assert read_yaml(f)["controller"] == {"v_bar": 0.25, "F_min": 2.0}


def test_a_fifo_as_config_does_not_hang(fifo: Path) -> None:
    """The real command: it hung in ``open`` before; now one line, exit 2."""
    r = subprocess.run(
        [sys.executable, "-m", "walkerd", "check-config", str(fifo)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "FIFO" in r.stderr and str(fifo) in r.stderr


@pytest.mark.parametrize("what", ["directory", "device", "too large", "missing"])
def test_other_files_that_are_not_configs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], what: str
) -> None:
    f = {
        "directory": tmp_path,
        "device": Path("/dev/zero"),
        "too large": tmp_path / "big.yaml",
        "missing": tmp_path / "nope.yaml",
    }[what]
    if what == "too large":
        f.write_text("#" * MAX_YAML_BYTES + "\n")
    needle = {
        "directory": "a directory, not a regular file",
        "device": "a character device, not a regular file",
        "too large": "too large",
        "missing": "no such file",
    }[what]
    check_config(capsys, f, needle)


def test_scenarios_share_the_bounded_loader(tmp_path: Path, fifo: Path) -> None:
    f = tmp_path / "bomb.yaml"
    f.write_text(S_SHAPE + "name: " + bomb_list() + "\n")
    with pytest.raises(ConfigError, match="aliases expanded"):
        load_scenario(f)
    with pytest.raises(ConfigError, match="FIFO"):
        no_hang(lambda: load_scenario(fifo), fifo)


# -- force tables -----------------------------------------------------------------------------


def csv_scenario(tmp_path: Path, csv: str) -> Path:
    f = tmp_path / "csv.yaml"
    f.write_text(S_SHAPE + f"force:\n  profile: csv\n  file: {csv}\n")
    return f


def demo(capsys: pytest.CaptureFixture[str], sc: Path, out: Path, *needles: str) -> str:
    argv = ["demo", "--scenario", str(sc), "--no-plots", "--json", "--out", str(out)]
    assert walkerd_main(argv) == 2
    return one_line(capsys, "walkerd", *needles)


def test_demo_with_a_missing_force_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sc = csv_scenario(tmp_path, "missing.csv")
    demo(capsys, sc, tmp_path / "out", "missing.csv", "force.file", "no such file")


def test_demo_with_a_binary_force_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "bin.csv").write_bytes(bytes(range(256)) * 4)
    sc = csv_scenario(tmp_path, "bin.csv")
    demo(capsys, sc, tmp_path / "out", "bin.csv", "force.file", "not UTF-8")


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("t,F\n1,2,3\n4\n", "unreadable CSV"),
        ("a,b\n1,2\n", "header"),
        ("t,F\n0,nan\n", "non-finite"),
        ("t,F\n1,0\n0,1\n", "increase"),
        ("", "unreadable CSV"),
    ],
)
def test_bad_force_tables_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str, needle: str
) -> None:
    (tmp_path / "f.csv").write_text(content)
    assert walker_sim_main([str(csv_scenario(tmp_path, "f.csv")), "--no-plots"]) == 2
    one_line(capsys, "walker-sim", "force.file", needle)


def test_force_tables_are_regular_and_bounded(
    tmp_path: Path, fifo: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with pytest.raises(FileError, match="FIFO"):
        no_hang(lambda: force.TableForce.from_csv(fifo), fifo)
    big = tmp_path / "big.csv"
    big.write_text("t,F\n" + "".join(f"{i},1\n" for i in range(100)))
    assert force.TableForce.from_csv(big).t[-1] == 99.0
    monkeypatch.setattr(force, "MAX_CSV_BYTES", 100)
    with pytest.raises(FileError, match="too large"):
        force.TableForce.from_csv(big)


# -- goals no route reaches -------------------------------------------------------------------


FAR = "start: [0.0, 0.0, 1.5707963]\ngoal: [99999.0, 6.0, 1.5707963]\n"


def test_a_goal_1e5_m_away_in_walker_sim_and_demo(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sc = tmp_path / "far.yaml"
    sc.write_text(FAR)
    assert walker_sim_main([str(sc), "--no-plots"]) == 2
    one_line(capsys, "walker-sim", f"{sc}: goal: ", "workspace")
    demo(capsys, sc, tmp_path / "out", f"{sc}: goal: ", "workspace")


def test_a_goal_in_a_huge_workspace_without_a_route(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Within ``workspace_m`` but too far for the planner: the DubinsError (a WalkerdError)
    is caught by the scenario's check, naming the key, before any run."""
    sc, cfg = tmp_path / "far.yaml", tmp_path / "big.yaml"
    sc.write_text(FAR)
    cfg.write_text("path: {workspace_m: 100000.0}\n")
    assert walker_sim_main([str(sc), "--config", str(cfg), "--no-plots"]) == 2
    one_line(capsys, "walker-sim", f"{sc}: goal: no route", "legs")


# -- tick recordings --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> list[str]:
    """The lines of a genuine tick recording: the first second of the S-shape."""
    path = tmp_path_factory.mktemp("rec") / "walk.jsonl"
    walk(scenario(), CFG, until=1.0, record=str(path))
    lines = path.read_text().splitlines()
    assert len(lines) > 50
    return lines


def rec_file(tmp_path: Path, header: Any, ticks: list[str]) -> Path:
    f = tmp_path / "r.jsonl"
    head = header if isinstance(header, str) else json.dumps(header)
    f.write_text(head + "\n" + "".join(t + "\n" for t in ticks))
    return f


def replay_fails(capsys: pytest.CaptureFixture[str], f: Path, *needles: str) -> str:
    assert walkerd_main(["replay", str(f)]) == 2
    return one_line(capsys, "walkerd", str(f), *needles)


def test_replay_of_a_genuine_recording_is_identical(
    tmp_path: Path, recording: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    f = rec_file(tmp_path, recording[0], recording[1:])
    assert walkerd_main(["replay", str(f)]) == 0
    assert json.loads(capsys.readouterr().out)["identical"] is True


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (lambda h: {**h, "config": 5}, "config: must be a mapping"),
        (lambda h: {k: v for k, v in h.items() if k != "config"}, "no 'config'"),
        (lambda h: {**h, "config": {"robot": 3}}, "robot: must be a mapping"),
        (lambda h: {**h, "config": {"daemon": {"tick_period_s": 1.0}}}, "tick_period_s"),
        (lambda h: {**h, "goal": [1.0, 2.0]}, "goal: must be [x, y, theta]"),
        (lambda h: {**h, "goal": [1.0, None, 2.0]}, "goal: must be [x, y, theta]"),
        (lambda h: {**h, "route": [None]}, "route[0]: must be"),
        (lambda h: {**h, "route": [[1e308, 0.0, 0.0]]}, "route[0]: |x|"),
        (lambda h: {**h, "route": 7}, "route: must be a list"),
        (lambda h: [h], "not a walkerd recording"),
    ],
)
def test_replay_of_a_bad_header(
    tmp_path: Path,
    recording: list[str],
    capsys: pytest.CaptureFixture[str],
    change: Callable[[dict[str, Any]], Any],
    needle: str,
) -> None:
    f = rec_file(tmp_path, change(json.loads(recording[0])), recording[1:20])
    replay_fails(capsys, f, needle)


def _tick(recording: list[str], **changes: Any) -> str:
    d = json.loads(recording[10])
    d.update(changes)
    return json.dumps(d)


@pytest.mark.parametrize(
    ("line", "needle"),
    [
        (lambda r: _tick(r, commands=[["goal", [1.0, 2.0]]]), "line 3: commands: pose"),
        (lambda r: _tick(r, commands=[None]), "line 3: commands: each must be"),
        (lambda r: _tick(r, commands=[["goal", [float("nan"), 0.0, 0.0]]]), "commands: pose"),
        (lambda r: _tick(r, t=None), "line 3: t: must be a finite number"),
        (lambda r: _tick(r, t=10**400), "line 3: t: must be a finite number"),
        (lambda r: '{"t": ' + "9" * 5000 + "}", "line 3: invalid JSON"),
        (lambda r: _tick(r, frames=[[1 << 40, "00"]]), "frames: id out of range"),
        (lambda r: _tick(r, frames=[[256, "zz"]]), "line 3: "),
        (lambda r: _tick(r, out=None), "out: must hold"),
        (lambda r: _tick(r, costs=[-1.0]), "costs"),
        (lambda r: "[" * 100_000 + "]" * 100_000, "line 3: JSON nested deeper"),
        (lambda r: '"' + "a" * (2 << 20) + '"', "line 3: longer than"),
        (lambda r: "{not json", "line 3: invalid JSON"),
    ],
)
def test_replay_of_a_bad_tick(
    tmp_path: Path,
    recording: list[str],
    capsys: pytest.CaptureFixture[str],
    line: Callable[[list[str]], str],
    needle: str,
) -> None:
    f = rec_file(tmp_path, recording[0], [recording[1], line(recording), *recording[2:5]])
    replay_fails(capsys, f, needle)


def test_replay_of_deeply_nested_header(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = rec_file(tmp_path, "[" * 100_000 + "]" * 100_000, [])
    replay_fails(capsys, f, "line 1: JSON nested deeper")


def test_replay_of_non_utf8(
    tmp_path: Path, recording: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "r.jsonl"
    f.write_bytes(recording[0].encode() + b"\n\xff\xfe\n")
    replay_fails(capsys, f, "not UTF-8")


def test_an_empty_recording_is_no_ticks_not_identical(
    tmp_path: Path, recording: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    f = rec_file(tmp_path, recording[0], [])
    err = replay_fails(capsys, f, "no ticks")
    assert err == f"walkerd: {f}: no ticks\n"
    empty = tmp_path / "empty.jsonl"
    empty.write_bytes(b"")
    replay_fails(capsys, empty, "empty file")


def test_replay_process_of_an_empty_recording(tmp_path: Path, recording: list[str]) -> None:
    """The real command in a process: exit 2 and the one line, nothing on stdout."""
    f = rec_file(tmp_path, recording[0], [])
    r = subprocess.run(
        [sys.executable, "-m", "walkerd", "replay", str(f)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert (r.returncode, r.stdout, r.stderr) == (2, "", f"walkerd: {f}: no ticks\n")


def test_replay_of_a_fifo_and_a_directory(
    tmp_path: Path, fifo: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert no_hang(lambda: walkerd_main(["replay", str(fifo)]), fifo) == 2
    one_line(capsys, "walkerd", "FIFO")
    assert walkerd_main(["replay", str(tmp_path)]) == 2
    one_line(capsys, "walkerd", "directory")


# -- CAN logs ---------------------------------------------------------------------------------


def test_can_logs_are_regular_files(tmp_path: Path, fifo: Path, capsys: Any) -> None:
    log = tmp_path / "fifo.log"
    os.mkfifo(log)
    assert no_hang(lambda: is_recording(log), log) is False
    with pytest.raises(LogError, match="FIFO") as info:
        no_hang(lambda: read_log(log), log)
    assert "\n" not in str(info.value)
    assert no_hang(lambda: walker_replay_main([str(fifo)]), fifo) == 2
    one_line(capsys, "walker-replay", "FIFO")
    with pytest.raises(LogError, match="character device"):
        read_log("/dev/zero")


def test_a_bad_recording_header_in_walker_replay(
    tmp_path: Path, recording: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    header = {**json.loads(recording[0]), "goal": [1.0, 2.0]}
    f = rec_file(tmp_path, header, recording[1:20])
    assert walker_replay_main([str(f)]) == 2
    one_line(capsys, "walker-replay", "goal: must be [x, y, theta]")


# -- the shared reader ------------------------------------------------------------------------


def test_read_bounded(tmp_path: Path, fifo: Path) -> None:
    f = tmp_path / "a.txt"
    f.write_text("héllo")
    assert read_bounded(f, 6, "text") == "héllo"
    with pytest.raises(FileError, match="too large"):
        read_bounded(f, 5, "text")
    with pytest.raises(FileError, match="FIFO"):
        no_hang(lambda: open_regular(fifo, "text"), fifo)
    with pytest.raises(FileError, match="no such file"):
        read_bounded(tmp_path / "nope", 10, "text")


# -- strict JSON output -----------------------------------------------------------------------

JSON_WRITERS = [
    *sorted((ROOT / "walkerd/cli").glob("*.py")),
    ROOT / "walkerd/sim/report.py",
    *sorted((ROOT / "walkerd/tuning").glob("*.py")),
]


def test_every_command_writes_strict_json() -> None:
    """Every ``json.dumps`` that prints or writes a command's output has allow_nan=False."""
    loose = []
    for path in JSON_WRITERS:
        for node in ast.walk(ast.parse(path.read_text())):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr in ("dumps", "dump")
                and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "json"
            ):
                strict = any(
                    k.arg == "allow_nan"
                    and isinstance(k.value, ast.Constant)
                    and k.value.value is False
                    for k in node.keywords
                )
                if not strict:
                    loose.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not loose, f"json.dumps without allow_nan=False: {loose}"


def strict_loads(text: str) -> Any:
    def refuse(name: str) -> None:
        raise AssertionError(f"non-strict JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def test_a_nan_in_a_summary_is_null(capsys: pytest.CaptureFixture[str]) -> None:
    summary = {"min_passive_index": math.nan, "max_speed_mps": 0.1 + 0.2, "x": [math.inf, 1.0]}
    report(summary, "h", None, False, True)
    got = strict_loads(capsys.readouterr().out)
    assert got == {"min_passive_index": None, "max_speed_mps": 0.1 + 0.2, "x": [None, 1.0]}


def test_a_recorded_nan_in_a_divergence_is_null(
    tmp_path: Path, recording: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    d = json.loads(recording[10])
    d["out"] = {**d["out"], "K_r": math.nan}
    f = rec_file(tmp_path, recording[0], [*recording[1:10], json.dumps(d)])
    assert walkerd_main(["replay", str(f)]) == 1
    res = strict_loads(capsys.readouterr().out)
    assert res["identical"] is False and res["first_divergence"]["recorded"]["K_r"] is None


def test_null_nonfinite_keeps_finite_values_exactly() -> None:
    x = [0.1 + 0.2, -0.0, 5e-324, 1.7976931348623157e308, 3, True, "nan", None]
    assert null_nonfinite(x) == x
    assert [repr(v) for v in null_nonfinite(x)] == [repr(v) for v in x]
    assert null_nonfinite({"a": (math.nan, -math.inf), "b": np.float32("nan")}) == {
        "a": [None, None],
        "b": None,
    }
    assert null_nonfinite(np.float64(2.5)) == 2.5
