"""walker-tune's journal (``OUT/runs.jsonl``) and ``--resume``: every finished run is on the
disk as it finishes, a sweep stopped after k runs keeps k, ``--resume`` does only the rest and
its outputs are the bytes of a sweep never stopped; a line cut short is ignored, a journal of
another sweep or an unreadable one refused in one line.

Most tests run the command with a stand-in executor (:class:`Fake`: each run's metrics made
up from its candidate and scenario, NaN and infinities among them, nothing simulated); the
``slow`` ones walk for real, on local processes and on a Dask LocalCluster."""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import fcntl
import itertools
import json
import math
import os
import shutil
import signal
import struct
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from testkit import SHORT_WALK

from walkerd.cli import walker_tune
from walkerd.config import WalkerConfig
from walkerd.io.interrupts import Terminated, sigterm_raises
from walkerd.sim import parallel
from walkerd.tuning import sweep
from walkerd.tuning.progress import Progress
from walkerd.version import version

OUTPUTS = ("results.csv", "per_scenario.csv", "summary.md", "best.yaml")
V_BARS = "v_bar=0.22,0.25,0.28,0.31"
RUNS = 4 * 3  # the Fake sweep's: 4 candidates x 3 scenarios
CANDIDATES = "the candidates (--param, --random, --seed)"


def fake_run(task: sweep.Task) -> sweep.Run:
    """A made-up run of ``task``: candidate 1 is infinitely rough on ``a``, candidate 2 has a
    NaN heading error on ``b``, candidate 3 fails on ``c``, candidate 0 never guides on
    ``b`` (no passive index); floats that do not print short (``/ 3``, ``/ 7``)."""
    i, cfg, sc, _ = task
    v, name = cfg.controller.v_bar, sc.name
    if (i, name) == (3, "c"):
        return sweep.Run(i, name, {"ok": False, "error": "RuntimeError: boom"}, 0.01, 0.0)
    m: dict[str, Any] = {
        "ok": True,
        "reached": name != "c" or i != 1,
        "goal_error_m": 0.01 * (i + 1) + 0.1 / 3,
        "heading_error_rad": math.nan if (i, name) == (2, "b") else v / 7,
        "speed_error_mps": abs(v - 0.27),
        "min_passive_index": None if (i, name) == (0, "b") else 0.1 + v / 3,
        "torque_roughness_Nmps": math.inf if (i, name) == (1, "a") else 0.5 * v,
        "time_s": 10.0 + v + ord(name),
    }
    return sweep.Run(i, name, m, 0.1 + i / 3, 1.0 / 3 + ord(name) / 7)


@dataclass
class Fake:
    """An executor of :func:`fake_run`, the last task first; with ``stop_after`` k, it
    raises ``error`` once k runs are done (a Ctrl-C, or the machinery failing). ``calls``:
    the number of tasks each ``map`` was given."""

    stop_after: int | None = None
    error: Callable[[], BaseException] = KeyboardInterrupt
    calls: list[int] = field(default_factory=list)

    def map(self, fn: Any, tasks: Sequence[Any], done: Callable[[Any], object]) -> None:
        self.calls.append(len(tasks))
        for n, t in enumerate(reversed(tasks)):
            if n == self.stop_after:
                raise self.error()
            done(fake_run(t))

    def describe(self) -> str:
        return "made-up runs"


def lost_worker() -> BaseException:
    return parallel.ExecutorError("a worker process failed: BrokenProcessPool: gone.")


@pytest.fixture
def scenarios(tmp_path: Path) -> list[Path]:
    out = []
    for name, f, length in (("a", 10.0, 1.5), ("b", 5.0, 1.2), ("c", 8.0, 1.0)):
        p = tmp_path / f"{name}.yaml"
        p.write_text(SHORT_WALK.format(name=name, f=f, length=length))
        out.append(p)
    return out


@dataclass
class Tune:
    """walker-tune with a :class:`Fake` executor, on the same scenarios and --out."""

    scenarios: list[Path]
    out: Path
    capsys: pytest.CaptureFixture[str]
    monkeypatch: pytest.MonkeyPatch

    def __call__(self, fake: Fake, *extra: str, param: str = V_BARS) -> tuple[int, str, str]:
        self.monkeypatch.setattr(walker_tune, "executor_for", lambda _args: fake)
        argv = ["--param", param, *[x for s in self.scenarios for x in ("--scenario", str(s))]]
        code = walker_tune.main([*argv, "--out", str(self.out), "--no-plots", *extra])
        out, err = self.capsys.readouterr()
        return code, out, err

    @property
    def journal(self) -> Path:
        return self.out / sweep.JOURNAL

    def outputs(self) -> dict[str, bytes]:
        return {name: (self.out / name).read_bytes() for name in OUTPUTS}

    def journal_lines(self) -> list[str]:
        return self.journal.read_text().splitlines()


@pytest.fixture
def tune(
    scenarios: list[Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> Tune:
    return Tune(scenarios, tmp_path / "tune", capsys, monkeypatch)


@pytest.fixture
def uninterrupted(tune: Tune) -> tuple[int, str, dict[str, bytes]]:
    """The sweep never stopped: its exit code, printed result and outputs (then removed, so
    the test's sweep writes into the same --out: the printed paths are the same)."""
    code, out, err = tune(Fake())
    assert code == 1 and err == "", err  # candidate 3 failed on c
    files = tune.outputs()
    shutil.rmtree(tune.out)
    return code, out, files


def kept_line(k: int, out: Path, total: int = RUNS) -> str:
    return (
        f"{k} of {total} runs kept in {out / sweep.JOURNAL}: run the same command with "
        "--resume to go on"
    )


# -- the journal as runs finish ------------------------------------------------------------------


def test_every_run_is_in_the_journal_as_soon_as_it_finishes(
    cfg: WalkerConfig, tmp_path: Path
) -> None:
    path = tmp_path / "out" / sweep.JOURNAL
    seen: list[int] = []

    @dataclass(frozen=True)
    class Watching:
        def map(self, fn: Any, tasks: Sequence[Any], done: Callable[[Any], object]) -> None:
            for t in tasks:
                done(fake_run(t))
                seen.append(len(path.read_bytes().splitlines()))  # (the header first)

        def describe(self) -> str:
            return "watching"

    scs = [dataclasses.replace(sweep.S_SHAPE, name=n) for n in "abc"]
    cands = [{"v_bar": 0.22}, {"v_bar": 0.25}]
    s = sweep.run_sweep(
        cfg,
        {"v_bar": [0.22, 0.25]},
        cands,
        scs,
        target_speed=0.27,
        p_floor=0.05,
        executor=Watching(),
        journal=sweep.Journal(path),
    )
    assert seen == [2, 3, 4, 5, 6, 7] and s.runs == 6
    back = sweep.read_journal(path)
    assert back.total == 6 and not back.finished
    assert len(back.runs) == 6 and _nan_equal(back.runs, s.per)


def _nan_equal(runs: dict[sweep.RunKey, sweep.Run], per: dict[int, dict[str, Any]]) -> bool:
    """The runs' metrics are ``per``'s, a NaN equal to a NaN."""
    return all(
        json.dumps(sweep.to_json(r.metrics)) == json.dumps(sweep.to_json(per[i][n]))
        for (i, n), r in runs.items()
    )


def test_nothing_is_written_before_the_first_run_finishes(tune: Tune) -> None:
    code, out, err = tune(Fake(stop_after=0))
    assert (code, out, err) == (130, "", "walker-tune: interrupted\n")
    assert not tune.out.exists()
    code, out, err = tune(Fake(stop_after=0, error=lost_worker))
    assert (code, out) == (2, "")
    assert err == "walker-tune: a worker process failed: BrokenProcessPool: gone.\n"
    assert not tune.out.exists()


# -- stopped after k runs, resumed: the bytes of a sweep never stopped ----------------------------


@pytest.mark.parametrize("k", [1, 5, RUNS - 1])
def test_interrupted_after_k_runs_keeps_k_and_resumes_to_the_same_bytes(
    k: int, tune: Tune, uninterrupted: tuple[int, str, dict[str, bytes]]
) -> None:
    code, out, err = tune(Fake(stop_after=k))
    assert (code, out) == (130, "")
    assert err == f"walker-tune: interrupted: {kept_line(k, tune.out)}\n"
    assert len(tune.journal_lines()) == 1 + k  # the identity, then one line per run
    assert sorted(p.name for p in tune.out.iterdir()) == [sweep.JOURNAL]  # nothing else

    fake = Fake()
    code, out, err = tune(fake, "--resume")
    assert fake.calls == [RUNS - k]  # only the runs not kept
    assert (code, out, err) == (uninterrupted[0], uninterrupted[1], "")
    assert tune.outputs() == uninterrupted[2]
    assert json.loads(tune.journal_lines()[-1]) == {"finished": True, "runs": RUNS}


def test_a_lost_worker_says_what_is_kept_and_resume_finishes(
    tune: Tune, uninterrupted: tuple[int, str, dict[str, bytes]]
) -> None:
    code, out, err = tune(Fake(stop_after=4, error=lost_worker))
    assert (code, out) == (2, "")
    assert err == (
        # (the note after the message's own full stop)
        f"walker-tune: a worker process failed: BrokenProcessPool: gone: {kept_line(4, tune.out)}\n"
    )
    assert len(tune.journal_lines()) == 1 + 4
    code, out, err = tune(Fake(), "--resume")
    assert (code, out) == uninterrupted[:2] and tune.outputs() == uninterrupted[2]


def test_stopped_twice_resumed_twice(
    tune: Tune, uninterrupted: tuple[int, str, dict[str, bytes]]
) -> None:
    assert tune(Fake(stop_after=3))[0] == 130
    code, _, err = tune(Fake(stop_after=4, error=lost_worker), "--resume")
    assert code == 2 and err.endswith(f": {kept_line(7, tune.out)}\n")
    fake = Fake()
    code, out, _ = tune(fake, "--resume")
    assert fake.calls == [RUNS - 7]
    assert (code, out) == uninterrupted[:2] and tune.outputs() == uninterrupted[2]


def test_a_last_line_cut_short_is_ignored_and_cut_off(
    tune: Tune, uninterrupted: tuple[int, str, dict[str, bytes]]
) -> None:
    assert tune(Fake(stop_after=6))[0] == 130
    data = tune.journal.read_bytes()
    tune.journal.write_bytes(data[:-25])  # the 6th run's line, killed in its write
    assert len(sweep.read_journal(tune.journal).runs) == 5
    fake = Fake()
    code, out, err = tune(fake, "--resume")
    assert fake.calls == [RUNS - 5] and err == ""
    assert (code, out) == uninterrupted[:2] and tune.outputs() == uninterrupted[2]
    back = sweep.read_journal(tune.journal)  # every line whole again: the cut one gone
    assert len(back.runs) == RUNS and back.finished
    assert tune.journal.read_bytes().startswith(data[: data.rindex(b"\n", 0, len(data) - 1)])


def test_a_cut_multibyte_character_or_a_cut_first_line_is_ignored(tune: Tune) -> None:
    assert tune(Fake(stop_after=2))[0] == 130
    whole = tune.journal.read_bytes()
    tune.journal.write_bytes(whole + '{"run": [0, "é'.encode()[:-1])  # half a character
    assert len(sweep.read_journal(tune.journal).runs) == 2
    tune.journal.write_bytes(whole[:40])  # not even the first line: nothing kept
    back = sweep.read_journal(tune.journal)
    assert back.identity is None and back.runs == {}
    fake = Fake()
    assert tune(fake, "--resume")[0] == 1 and fake.calls == [RUNS]


def test_outputs_that_cannot_be_written_keep_the_runs_for_resume(
    tune: Tune, uninterrupted: tuple[int, str, dict[str, bytes]]
) -> None:
    (tune.out / "results.csv").mkdir(parents=True)  # results.csv cannot be replaced
    code, out, err = tune(Fake())
    assert (code, out) == (2, "")
    assert err.startswith(f"walker-tune: {tune.out}: cannot write output: ")
    assert err.endswith(f": {kept_line(RUNS, tune.out)}\n") and err.count("\n") == 1
    (tune.out / "results.csv").rmdir()
    code, _, err = tune(Fake())  # without --resume: refused, the runs kept
    assert code == 2 and err == (
        f"walker-tune: {tune.journal} holds all {RUNS} runs of a sweep whose outputs were not "
        "written: write them with --resume (and its arguments), or remove the journal, or "
        "give another --out\n"
    )
    fake = Fake()
    code, out, err = tune(fake, "--resume")
    assert fake.calls == []  # nothing to run: the outputs are written
    assert (code, out) == uninterrupted[:2] and tune.outputs() == uninterrupted[2]


def test_outputs_are_replaced_all_or_none(tune: Tune, monkeypatch: pytest.MonkeyPatch) -> None:
    """A sweep that cannot write its third output (the disk full by then) into the folder of
    a finished sweep leaves that sweep's outputs there, every one as it was (the first two
    were new and the rest old), and no temporary file."""
    assert tune(Fake())[0] == 1
    before = tune.outputs()

    def disk_full(_sweep: sweep.Sweep) -> str:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(sweep, "summary_md", disk_full)
    code, out, err = tune(Fake(), param="v_bar=0.2,0.3")
    assert (code, out) == (2, "") and "No space left on device" in err
    assert tune.outputs() == before
    assert sorted(p.name for p in tune.out.iterdir()) == sorted([*OUTPUTS, sweep.JOURNAL])


@pytest.mark.parametrize("resume", [[], ["--resume"]])
def test_a_journal_that_is_a_symbolic_link_is_refused_before_any_run(
    tune: Tune, resume: list[str]
) -> None:
    """The journal is written without following a link: refused at the start, not after
    the runs (whose result it then could not keep)."""
    tune.out.mkdir()
    (tune.out / "real").touch()
    tune.journal.symlink_to("real")
    fake = Fake()
    code, out, err = tune(fake, *resume)
    assert (code, out, fake.calls) == (2, "", [])
    assert err == f"walker-tune: {tune.journal}: is a symbolic link: give another --out\n"


def test_resuming_a_finished_sweep_runs_nothing(
    tune: Tune, uninterrupted: tuple[int, str, dict[str, bytes]]
) -> None:
    tune(Fake())
    before = tune.journal.read_bytes()
    fake = Fake()
    code, out, _ = tune(fake, "--resume")
    assert fake.calls == [] and tune.journal.read_bytes() == before
    assert (code, out) == uninterrupted[:2] and tune.outputs() == uninterrupted[2]


def test_resume_without_a_journal_runs_the_whole_sweep(
    tune: Tune, uninterrupted: tuple[int, str, dict[str, bytes]]
) -> None:
    fake = Fake()
    code, out, err = tune(fake, "--resume")
    assert fake.calls == [RUNS]
    assert err == f"walker-tune: --resume: no runs kept in {tune.out}: every run is to be done\n"
    assert (code, out) == uninterrupted[:2] and tune.outputs() == uninterrupted[2]


# -- refused, in one line, before any run ------------------------------------------------------


@pytest.mark.parametrize(
    "change, differing",
    [
        (["--target-speed", "0.3"], "--target-speed 0.27 there, 0.3 here"),
        (["--p-floor", "0.1"], "--p-floor 0.05 there, 0.1 here"),
        (["--param", "v_bar=0.22,0.25"], "the --param specs, " + CANDIDATES),
        (["--param", "alpha=1.0,1.5"], "the --param specs, " + CANDIDATES),
    ],
)
def test_a_journal_of_another_sweep_is_refused_in_one_line(
    change: list[str], differing: str, tune: Tune
) -> None:
    assert tune(Fake(stop_after=3))[0] == 130
    before = tune.journal.read_bytes()
    fake = Fake()
    param = change[1] if change[0] == "--param" else V_BARS
    extra = [] if change[0] == "--param" else change
    code, out, err = tune(fake, *extra, "--resume", param=param)
    assert (code, out, fake.calls) == (2, "", [])
    assert err == (
        f"walker-tune: {tune.journal}: --resume: the journal is of another sweep (differing: "
        f"{differing}): give the arguments it was started with, or another --out\n"
    )
    assert tune.journal.read_bytes() == before


def test_other_scenarios_or_config_are_another_sweep(
    tune: Tune, scenarios: list[Path], tmp_path: Path
) -> None:
    assert tune(Fake(stop_after=3))[0] == 130
    scenarios[2].write_text(SHORT_WALK.format(name="c", f=8.0, length=1.1))  # another goal
    code, _, err = tune(Fake(), "--resume")
    assert code == 2 and "(differing: the scenarios (--scenario))" in err
    scenarios[2].write_text(SHORT_WALK.format(name="c", f=8.0, length=1.0))
    config = tmp_path / "walkerd.yaml"
    config.write_text("controller: {alpha: 1.2}\n")
    code, _, err = tune(Fake(), "--resume", "--config", str(config))
    assert code == 2 and "(differing: the base config (--config))" in err
    assert tune(Fake(), "--resume")[0] == 1  # the sweep it was


def test_a_force_table_counts_by_its_content_not_its_name(
    tune: Tune, scenarios: list[Path], tmp_path: Path
) -> None:
    """A scenario's CSV force table renamed (the same bytes) is the same sweep; other
    content is another."""
    walk = SHORT_WALK.format(name="c", f=8.0, length=1.0)
    csv_walk = walk.replace("{profile: paper, f_p: 8.0}", "{profile: csv, file: %s}")
    assert csv_walk != walk
    (tmp_path / "push.csv").write_text("t,F\n0,8\n10,9\n")
    scenarios[2].write_text(csv_walk % "push.csv")
    assert tune(Fake(stop_after=3))[0] == 130
    (tmp_path / "push.csv").rename(tmp_path / "renamed.csv")
    scenarios[2].write_text(csv_walk % "renamed.csv")
    (tmp_path / "other.csv").write_text("t,F\n0,8\n10,9.5\n")
    scenarios[2].write_text(csv_walk % "other.csv")
    code, _, err = tune(Fake(), "--resume")
    assert code == 2 and "(differing: the scenarios (--scenario))" in err
    scenarios[2].write_text(csv_walk % "renamed.csv")
    assert tune(Fake(), "--resume")[0] == 1


def test_another_walkerd_version_is_another_sweep(
    tune: Tune, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert tune(Fake(stop_after=3))[0] == 130
    monkeypatch.setattr(sweep, "version", lambda: "99.0")
    code, _, err = tune(Fake(), "--resume")
    assert code == 2 and f"(differing: walkerd's version {version()} there, 99.0 here)" in err


def test_edited_code_is_another_sweep(tune: Tune, monkeypatch: pytest.MonkeyPatch) -> None:
    """walkerd's version is the same for every commit: the code's own digest tells them apart."""
    assert tune(Fake(stop_after=3))[0] == 130
    monkeypatch.setattr(sweep, "code_digest", lambda: "0" * 64)
    code, _, err = tune(Fake(), "--resume")
    assert code == 2 and "(differing: walkerd's code (its sources))" in err


def test_the_code_digest_follows_every_source_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pkg = tmp_path / "pkg_for_digest"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "kernel.c").write_text("int f(void) { return 1; }\n")
    (pkg / "walker.dbc").write_text('VERSION "1"\n')
    (pkg / "notes.txt").write_text("not code")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(sweep, "CODE_PACKAGES", ("pkg_for_digest",))
    first = sweep.code_digest()
    assert sweep.code_digest() == first
    (pkg / "notes.txt").write_text("still not code")
    assert sweep.code_digest() == first
    seen = {first}
    for name, text in (
        ("sub/kernel.c", "int f(void) { return 2; }\n"),
        ("walker.dbc", 'VERSION "2"\n'),
        ("__init__.py", "X = 1\n"),
        ("sub/new.py", ""),
    ):
        (pkg / name).write_text(text)
        seen.add(sweep.code_digest())
    assert len(seen) == 5  # each edit another digest


def held(path: Path) -> Iterator[None]:
    """``path`` locked as another walker-tune holds its journal (another open file: flock
    locks of two opens conflict, in one process too)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        yield
    finally:
        os.close(fd)


def test_a_second_walker_tune_on_a_held_journal_is_refused_and_the_runs_kept(tune: Tune) -> None:
    assert tune(Fake(stop_after=5))[0] == 130
    before = tune.journal.read_bytes()
    with contextlib.contextmanager(held)(tune.journal):
        fake = Fake()
        code, out, err = tune(fake, "--resume")
        assert (code, out, fake.calls) == (2, "", [])
        assert err == (
            f"walker-tune: {tune.journal}: another walker-tune is writing this journal: wait for "
            "it to end, or give another --out\n"
        )
    assert tune.journal.read_bytes() == before
    assert tune(Fake(), "--resume")[0] == 1  # once it is free


def test_two_sweeps_into_one_new_journal_do_not_mix(tmp_path: Path) -> None:
    """Two sweeps started on an --out with no journal yet: the first to finish a run makes the
    journal and holds it; the other, at its first run, is refused and writes nothing."""
    path = tmp_path / sweep.JOURNAL
    run = sweep.Run(0, "a", {"ok": False, "error": "E"}, 0.0, 0.0)
    first, second, third = sweep.Journal(path), sweep.Journal(path), sweep.Journal(path)
    first.start({"sweep": 1}, 2)
    second.start({"sweep": 2}, 2)
    third.start({"sweep": 3}, 2)
    first.record(run)
    with pytest.raises(sweep.SweepError, match="another walker-tune is writing this journal"):
        second.record(dataclasses.replace(run, candidate=1))
    first.close()  # (its process ended: the lock is free, the journal stays)
    with pytest.raises(sweep.SweepError, match="wrote this journal while this sweep ran"):
        third.record(dataclasses.replace(run, candidate=1))
    kept = sweep.read_journal(path)
    assert kept.identity == {"sweep": 1} and list(kept.runs) == [(0, "a")]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("to", ["main thread", "other thread"])
def test_a_ctrl_c_amid_a_write_comes_after_it_and_the_count_is_the_disks(
    to: str, sig: signal.Signals, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SIGINT (or SIGTERM, as the commands take it: :class:`Terminated`) amid the first run's
    line (the journal made, its parts written one by one), delivered to the main thread or to
    another (the kernel gives a process's signal to any thread not blocking it; Python acts on
    it in the main thread): KeyboardInterrupt once the line is whole on the disk, and the
    count of runs kept is the journal's."""
    path = tmp_path / sweep.JOURNAL
    journal = sweep.Journal(path)
    journal.start({"sweep": 1}, 2)
    idle = threading.Event()
    other = threading.Thread(target=idle.wait)
    other.start()
    real_write, sent = os.write, []

    def write(fd: int, data: bytes) -> int:
        if os.readlink(f"/proc/self/fd/{fd}") == str(path) and not sent:
            sent.append(fd)
            signal.pthread_kill(
                threading.main_thread().ident if to == "main thread" else other.ident,  # type: ignore[arg-type]
                sig,
            )
            time.sleep(0.05)  # (taken by now, by whichever thread)
        return real_write(fd, data[:7])  # (7 bytes at a time: the rest in more writes)

    monkeypatch.setattr(os, "write", write)
    stop = Terminated if sig == signal.SIGTERM else KeyboardInterrupt
    try:
        with sigterm_raises(), pytest.raises(stop):
            journal.record(sweep.Run(0, "a", {"ok": False, "error": "E"}, 0.0, 0.0))
    finally:
        monkeypatch.undo()
        idle.set()
        other.join()
    assert sent and journal.count == 1
    journal.close()
    kept = sweep.read_journal(path)
    assert kept.identity == {"sweep": 1} and list(kept.runs) == [(0, "a")]
    assert len(path.read_text().splitlines()) == 1 + journal.count


def test_without_resume_an_unfinished_sweeps_journal_is_refused_and_kept(tune: Tune) -> None:
    assert tune(Fake(stop_after=5))[0] == 130
    before = tune.journal.read_bytes()
    for param in (V_BARS, "v_bar=0.3"):  # the same sweep, or another
        fake = Fake()
        code, out, err = tune(fake, param=param)
        assert (code, out, fake.calls) == (2, "", [])
        assert err == (
            f"walker-tune: {tune.journal} holds 5 of {RUNS} runs of an unfinished sweep: go on "
            "with it with --resume (and its arguments), or remove the journal, or give "
            "another --out\n"
        )
        assert tune.journal.read_bytes() == before


def test_without_resume_a_finished_sweeps_journal_is_replaced(tune: Tune) -> None:
    assert tune(Fake())[0] == 1
    fake = Fake()
    code, _, err = tune(fake, param="v_bar=0.22,0.25")
    assert (code, err, fake.calls) == (0, "", [6])
    back = sweep.read_journal(tune.journal)
    assert back.total == 6 and len(back.runs) == 6 and back.finished


OK_RUN = (
    '{"run": [0, "a"], "metrics": {"ok": true, "reached": true, "goal_error_m": 0.125, '
    '"heading_error_rad": 0.25, "speed_error_mps": 0.0625, "min_passive_index": null, '
    '"torque_roughness_Nmps": 1.5, "time_s": 12.0}, "cpu_s": 0.5, "walk_s": 12.0}'
)
"""A journal line of a run that reached, as the journal writes it."""


def test_a_whole_run_line_is_read(tune: Tune) -> None:
    """:data:`OK_RUN`, the line the cases below spoil, is a run (kept: not run again)."""
    assert tune(Fake(stop_after=1))[0] == 130
    header = tune.journal_lines()[0]
    tune.journal.write_text(f"{header}\n{OK_RUN}\n")
    fake = Fake()
    assert tune(fake, "--resume")[0] == 1 and fake.calls == [RUNS - 1]


@pytest.mark.parametrize(
    "text, problem",
    [
        ("hello\n", "line 1: not a JSON line"),
        ('{"a": 1}\n', "line 1: not a walker-tune journal's first line"),
        ('{"walker_tune_journal": 2}\n', "line 1: journal format 2 (this walker-tune reads 1)"),
        ("HEADER\nnot json\n", "line 2: not a JSON line"),
        ('HEADER\n{"run": [0, "a"], "metrics": {"ok": true}}\n', "line 2: not a run"),
        ("HEADER\nRUN\nRUN\n", "line 3: candidate 3 on c twice"),
        ("HEADER\n" + "[" * 100 + "]" * 100 + "\n", "line 2: not a JSON line"),
        # Strict: the journal writes {"$float": "nan"}, never a bare NaN.
        ("HEADER\n" + OK_RUN.replace("0.125", "NaN") + "\n", "line 2: not a JSON line"),
        ("HEADER\n" + OK_RUN.replace("true", '"yes"', 2) + "\n", "line 2: not a run"),
        ("HEADER\n" + OK_RUN.replace("0.125", '"0.125"') + "\n", "line 2: not a run"),
        ("HEADER\n" + OK_RUN.replace('"cpu_s": 0.5', '"cpu_s": -0.5') + "\n", "line 2: not a run"),
        (
            'HEADER\n{"finished": true, "runs": 1}\nRUN\n',
            "line 3: a line after the line that ends the sweep",
        ),
    ],
)
def test_an_unreadable_journal_is_refused_in_one_line(text: str, problem: str, tune: Tune) -> None:
    assert tune(Fake(stop_after=1))[0] == 130
    header, run = tune.journal_lines()
    tune.journal.write_text(text.replace("HEADER", header).replace("RUN", run))
    fake = Fake()
    code, out, err = tune(fake, "--resume")
    assert (code, out, fake.calls) == (2, "", [])
    assert err == (
        f"walker-tune: {tune.journal}: {problem}: not a walker-tune journal that can be "
        "resumed (remove it, or give another --out)\n"
    )


def test_a_journal_that_is_not_a_file_is_refused_in_one_line(tune: Tune) -> None:
    tune.journal.mkdir(parents=True)
    code, _, err = tune(Fake(), "--resume")
    assert code == 2
    assert err == (
        f"walker-tune: {tune.journal}: the sweep journal is a directory, not a regular file\n"
    )


# -- floats: to the bit, NaN and infinities included ---------------------------------------------


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_every_float_reads_back_to_the_bit(x: float) -> None:
    text = json.dumps(sweep.to_json({"v": x, "l": [x, None, True]}), allow_nan=False)
    back = sweep.from_json(json.loads(text))
    if math.isnan(x):
        assert math.isnan(back["v"]) and math.isnan(back["l"][0])
    else:
        assert _bits(back["v"]) == _bits(x) and _bits(back["l"][0]) == _bits(x)
    assert back["l"][1:] == [None, True]


def test_nonfinite_metrics_are_strict_json_and_read_back(tmp_path: Path) -> None:
    path = tmp_path / sweep.JOURNAL
    j = sweep.Journal(path)
    j.start({"x": 1}, 1)
    metrics = {
        "ok": True,
        "reached": False,
        "goal_error_m": math.inf,
        "heading_error_rad": math.nan,
        "speed_error_mps": -math.inf,
        "min_passive_index": None,
        "torque_roughness_Nmps": 0.1 + 0.2,
        "time_s": 5e-324,
    }
    j.record(sweep.Run(0, "a", metrics, 1 / 3, math.nan))
    j.close()
    for line in path.read_text().splitlines():
        json.loads(line, parse_constant=lambda c: pytest.fail(f"not strict JSON: {c}"))
    (run,) = sweep.read_journal(path).runs.values()
    m = run.metrics
    assert m["goal_error_m"] == math.inf and m["speed_error_mps"] == -math.inf
    assert math.isnan(m["heading_error_rad"]) and math.isnan(run.walk_s)
    assert m["torque_roughness_Nmps"] == 0.1 + 0.2 and m["time_s"] == 5e-324
    assert run.cpu_s == 1 / 3 and m["min_passive_index"] is None and m["reached"] is False


def test_the_sums_are_the_same_bits_whatever_order_and_whatever_was_kept(
    cfg: WalkerConfig, tmp_path: Path
) -> None:
    """0.1 + 0.2 + 0.3 is not 0.3 + 0.2 + 0.1 in floats: walk_s and cpu_s are summed in the
    tasks' order, the runs kept in a journal and the runs done since alike."""
    walks = {"a": 0.1, "b": 0.2, "c": 0.3}
    scs = [dataclasses.replace(sweep.S_SHAPE, name=n) for n in walks]

    @dataclass(frozen=True)
    class Ordered:
        order: tuple[int, ...]
        stop_after: int | None = None

        def map(self, fn: Any, tasks: Sequence[Any], done: Callable[[Any], object]) -> None:
            for n, k in enumerate(j for j in self.order if j < len(tasks)):
                if n == self.stop_after:
                    raise KeyboardInterrupt
                i, _, sc, _ = tasks[k]
                done(sweep.Run(i, sc.name, fake_run(tasks[k]).metrics, 0.1, walks[sc.name]))

        def describe(self) -> str:
            return "ordered"

    def run(ex: Any, path: Path, resume: bool) -> sweep.Sweep:
        return sweep.run_sweep(
            cfg,
            {"v_bar": [0.25]},
            [{"v_bar": 0.25}],
            scs,
            target_speed=0.27,
            p_floor=0.05,
            executor=ex,
            journal=sweep.Journal(path, resume=resume),
        )

    totals = set()
    for n, (order, k) in enumerate(itertools.product(itertools.permutations(range(3)), range(3))):
        path = tmp_path / f"{n}" / sweep.JOURNAL
        with pytest.raises(KeyboardInterrupt):
            run(Ordered(order, stop_after=k), path, False)
        s = run(Ordered(tuple(reversed(order))), path, True)
        totals.add((s.walk_s, s.cpu_s))
    assert totals == {(math.fsum(walks.values()), math.fsum([0.1] * 3))}


# -- for real: closed-loop walks, local processes and a Dask cluster ------------------------------


def _stop_at(monkeypatch: pytest.MonkeyPatch, k: int) -> None:
    """A Ctrl-C once the bar has counted k runs (in the calling thread, as a real one)."""
    advance = Progress.advance

    def advance_then_interrupt(bar: Progress, n: int = 1) -> None:
        advance(bar, n)
        if bar.done == k:
            raise KeyboardInterrupt

    monkeypatch.setattr(Progress, "advance", advance_then_interrupt)


def _comparable(result: dict[str, Any], out: Path) -> dict[str, Any]:
    """A --json result less what differs between any two sweeps (the CPU time) and where
    its files are."""
    return {
        **{k: v for k, v in result.items() if k not in ("cpu_s", "files")},
        "files": [Path(f).relative_to(out).as_posix() for f in result["files"]],
    }


@pytest.mark.slow  # 3 sweeps of 2 candidates x 2 walks on local processes
@pytest.mark.parametrize("executor", ["local", "dask"])
def test_for_real_interrupted_and_resumed_equals_uninterrupted(
    executor: str,
    walks: list[Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    request: pytest.FixtureRequest,
) -> None:
    argv = ["--param", "v_bar=0.22,0.3", *[x for s in walks for x in ("--scenario", str(s))]]
    argv += ["--no-plots", "--json"]
    if executor == "dask":
        argv += ["--executor", "dask", "--scheduler", request.getfixturevalue("scheduler")]
    else:
        argv += ["--jobs", "2"]

    def tune(out: Path, *extra: str) -> tuple[int, dict[str, Any], str]:
        code = walker_tune.main([*argv, "--out", str(out), *extra])
        o, e = capsys.readouterr()
        return code, (json.loads(o) if o.strip() else {}), e

    ref = tmp_path / "ref"
    code_ref, r_ref, _ = tune(ref)
    assert code_ref == 0
    out = tmp_path / "out"
    with monkeypatch.context() as m:
        _stop_at(m, 2)
        code, r, err = tune(out)
    assert (code, r) == (130, {})
    lines = (out / sweep.JOURNAL).read_text().splitlines()
    k = len(lines) - 1
    assert k >= 2 and err == f"walker-tune: interrupted: {kept_line(k, out, 4)}\n"
    code, r, err = tune(out, "--resume")
    assert code == 0 and err == ""
    assert _comparable(r, out) == _comparable(r_ref, ref) and r["walk_s"] == r_ref["walk_s"]
    for name in OUTPUTS:
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    back = sweep.read_journal(out / sweep.JOURNAL)
    assert len(back.runs) == 4 and back.finished
