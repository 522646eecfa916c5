"""walker-tune's executors: a sweep on a Dask cluster (a LocalCluster on loopback) gives
exactly the local executor's tables; dask.distributed is optional and imported only when
asked for."""

from __future__ import annotations

import contextlib
import logging
import socket
import subprocess
import sys
import threading
import time
import types
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from testkit import call_json

from walkerd.cli.walker_tune import main
from walkerd.sim import parallel
from walkerd.tuning import sweep
from walkerd.tuning.progress import Progress


@pytest.fixture
def scenarios(walks: list[Path]) -> list[Path]:
    """This module's scenarios: the two short walks (conftest)."""
    return walks


@pytest.mark.slow  # 2 x 4 closed-loop walks, and local worker processes
def test_dask_sweep_equals_the_local_sweep_exactly(
    scenarios: list[Path], scheduler: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--param", "v_bar=0.22,0.3", *[x for s in scenarios for x in ("--scenario", s)]]
    code_l, local, _ = call_json(
        main, capsys, *common, "--jobs", "2", "--out", tmp_path / "local", "--no-plots"
    )
    code_d, dask, err = call_json(
        main,
        capsys,
        *common,
        "--executor",
        "dask",
        "--scheduler",
        scheduler,
        "--out",
        tmp_path / "dask",
        "--no-plots",
    )
    assert code_l == code_d == 0, err
    for name in ("results.csv", "per_scenario.csv", "summary.md", "best.yaml"):
        assert (tmp_path / "dask" / name).read_text() == (tmp_path / "local" / name).read_text()
    for key in ("candidates", "failed", "best", "front", "runs"):
        assert dask[key] == local[key]
    assert dask["runs"] == 4 and dask["cpu_s"] > 0
    # The same walks, so the same simulated time, to the bit (whatever order runs finish in).
    assert dask["walk_s"] == local["walk_s"]


@pytest.mark.slow  # two closed-loop walks and a cluster
def test_library_sweep_on_the_cluster_equals_this_process(
    scenarios: list[Path], scheduler: str
) -> None:
    """One candidate, one short walk: in this process and as a Dask task, the same metrics."""
    from walkerd.config import load_config
    from walkerd.sim.scenario import load_scenario

    cfg = load_config(None)
    sc = [load_scenario(scenarios[1], cfg)]
    cands = [{"v_bar": 0.25}]
    here, there = (
        sweep.run_sweep(
            cfg, {"v_bar": [0.25]}, cands, sc, target_speed=0.27, p_floor=0.05, executor=ex
        )
        for ex in (parallel.InProcess(), parallel.DaskCluster(scheduler))
    )
    assert there.per == here.per and there.rows == here.rows
    assert there.walk_s == here.walk_s > 0


def test_without_distributed_dask_is_one_line_and_exit_2(
    scenarios: list[Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed: ImportError
    code, r, err = call_json(
        main,
        capsys,
        "--param",
        "v_bar=0.25",
        "--scenario",
        scenarios[0],
        "--executor",
        "dask",
        "--out",
        tmp_path / "t",
    )
    assert code == 2 and r == {}
    assert err == (
        "walker-tune: --executor dask needs dask.distributed: pip install walkerd[cluster]\n"
    )
    assert not (tmp_path / "t").exists()


def test_walkerd_never_imports_distributed_by_itself() -> None:
    code = (
        "import sys, walkerd.cli.walker_tune, walkerd.tuning.sweep, walkerd.sim.simulator; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('distributed', 'dask')))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    ).stdout
    assert out.strip() == "[]"


def test_scheduler_without_dask_executor_is_refused(
    scenarios: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = call_json(
        main,
        capsys,
        "--param",
        "v_bar=0.25",
        "--scenario",
        scenarios[0],
        "--scheduler",
        "tcp://127.0.0.1:8786",
        "--out",
        tmp_path / "t",
    )
    assert code == 2 and err == "walker-tune: --scheduler is for --executor dask\n"


def test_unreachable_scheduler_is_one_line_and_exit_2(
    scenarios: list[Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    pytest.importorskip("distributed")
    monkeypatch.setattr(parallel, "CONNECT_TIMEOUT_S", 1.0)
    code, _, err = call_json(
        main,
        capsys,
        "--param",
        "v_bar=0.25",
        "--scenario",
        scenarios[0],
        "--executor",
        "dask",
        "--scheduler",
        "tcp://127.0.0.1:9",  # the discard port: nothing listens
        "--out",
        tmp_path / "t",
    )
    assert code == 2, err
    assert err.startswith("walker-tune: cannot reach the Dask scheduler at tcp://127.0.0.1:9")
    assert err.count("\n") == 1 and not (tmp_path / "t").exists()


def _tune_on(
    scheduler: str,
    scenario: Path,
    out: Path,
    capsys: pytest.CaptureFixture[str],
    v_bar: str = "0.25",
):
    return call_json(
        main,
        capsys,
        "--param",
        f"v_bar={v_bar}",
        "--scenario",
        scenario,
        "--executor",
        "dask",
        "--scheduler",
        scheduler,
        "--out",
        out,
    )


def test_a_silent_listener_is_one_line_and_exit_2_not_a_hang(
    scenarios: list[Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Something that takes the connection and never answers (a wrong port: a stuck
    service, the dashboard's HTTP): Dask's timeout bounds the connect, not its handshake;
    walker-tune still gives up in bounded time, with one line."""
    pytest.importorskip("distributed")
    monkeypatch.setattr(parallel, "CONNECT_TIMEOUT_S", 1.0)
    monkeypatch.setattr(parallel, "CONNECT_MARGIN_S", 1.0)
    with socket.create_server(("127.0.0.1", 0)) as silent:  # listens; never reads or writes
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        t0 = time.monotonic()
        code, _, err = _tune_on(address, scenarios[0], tmp_path / "t", capsys)
        waited = time.monotonic() - t0
    assert code == 2, err
    assert err.startswith(f"walker-tune: cannot reach the Dask scheduler at {address}: ")
    assert err.count("\n") == 1 and not (tmp_path / "t").exists()
    assert waited < 60.0  # (a bound on a hang, not a timing measurement)


def test_another_service_on_the_port_is_named_as_not_a_scheduler(
    scenarios: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A web server on the port (a dashboard's, any HTTP service): its answer, read as a
    Dask message, gave an error as odd as a 3 EiB allocation; now one line saying that
    what answers is not a Dask scheduler."""
    pytest.importorskip("distributed")
    with socket.create_server(("127.0.0.1", 0)) as web:
        address = f"tcp://127.0.0.1:{web.getsockname()[1]}"

        def answer() -> None:
            with contextlib.suppress(OSError):
                while True:
                    conn, _ = web.accept()
                    with conn:
                        conn.recv(100)
                        conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")

        threading.Thread(target=answer, daemon=True).start()
        code, _, err = _tune_on(address, scenarios[0], tmp_path / "t", capsys)
    assert code == 2, err
    assert err.startswith(
        f"walker-tune: cannot reach the Dask scheduler at {address}: what answers there is "
        "not a Dask scheduler"
    ), err
    assert err.count("\n") == 1 and not (tmp_path / "t").exists()


def test_a_scheduler_without_workers_is_one_line_and_exit_2(
    scenarios: list[Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr(parallel, "WORKERS_TIMEOUT_S", 1.0)
    with distributed.LocalCluster(
        host="127.0.0.1", n_workers=0, processes=False, protocol="tcp://", dashboard_address=None
    ) as empty:
        address = empty.scheduler_address
        code, _, err = _tune_on(address, scenarios[0], tmp_path / "t", capsys)
    assert code == 2, err
    assert (
        err
        == f"walker-tune: the Dask scheduler at {address} has no workers (none joined within 1 s)\n"
    )
    assert not (tmp_path / "t").exists()


@pytest.mark.parametrize(
    "address",
    ["inproc://x", "ucx://127.0.0.1:8786", "http://127.0.0.1:8787", "host", "h:99999", ""],
)
def test_a_scheduler_address_of_the_wrong_form_is_refused_at_once(
    scenarios: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], address: str
) -> None:
    code, _, err = _tune_on(address, scenarios[0], tmp_path / "t", capsys)
    assert code == 2
    assert err == (
        "walker-tune: --scheduler wants HOST:PORT, or tcp:// tls:// ws:// wss:// before it, "
        f"got {address!r}\n"
    )


@pytest.fixture
def lone_cluster() -> Iterator[Any]:
    """A LocalCluster of its own on loopback over TCP (one single-threaded worker in a
    thread, no dashboard), for a test that takes its workers or its scheduler away."""
    distributed = pytest.importorskip("distributed")
    with warnings.catch_warnings():  # (the HTTP routes' port 8787 taken by another cluster)
        warnings.filterwarnings("ignore", "Port .* is already in use")
        cluster = distributed.LocalCluster(
            host="127.0.0.1",
            n_workers=1,
            threads_per_worker=1,
            processes=False,
            protocol="tcp://",
            dashboard_address=None,
        )
    with cluster:
        yield cluster


def _map_in_thread(
    executor: parallel.Executor, tasks: list[float], done: Callable[[object], object]
) -> BaseException | None:
    """``executor.map(time.sleep, tasks, done)`` given 60 s: what it raised (None: nothing);
    still waiting then fails the test (it would hang for ever)."""
    raised: list[BaseException | None] = []

    def go() -> None:
        try:
            executor.map(time.sleep, tasks, done)
            raised.append(None)
        except BaseException as exc:
            raised.append(exc)

    t = threading.Thread(target=go, daemon=True)
    t.start()
    t.join(60.0)
    assert raised, "the executor still waits on a cluster that cannot run anything"
    return raised[0]


def test_workers_all_gone_mid_sweep_stop_it_in_bounded_time(
    lone_cluster: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every worker dies after the first run: the runs left can never start; the sweep
    stops with one line once the cluster has had no worker for WORKERS_TIMEOUT_S."""
    monkeypatch.setattr(parallel, "WORKERS_TIMEOUT_S", 1.0)
    monkeypatch.setattr(parallel, "WORKERS_CHECK_S", 0.2)
    got: list[object] = []

    def done(r: object) -> None:
        got.append(r)
        if len(got) == 1:
            lone_cluster.scale(0)

    address = lone_cluster.scheduler_address
    exc = _map_in_thread(parallel.DaskCluster(address), [0.2] * 4, done)
    assert isinstance(exc, parallel.ExecutorError)
    assert str(exc).startswith(f"the Dask scheduler at {address} has had no workers for 1 s (")
    assert "\n" not in str(exc) and len(got) < 4


def _dask_records(caplog: pytest.LogCaptureFixture) -> list[str]:
    """What distributed logged (under pytest its loggers propagate to the root's capture,
    and have no stream handler of their own)."""
    return [
        f"{r.name}: {r.getMessage()}" for r in caplog.records if r.name.startswith("distributed")
    ]


def test_a_lost_scheduler_is_one_line_and_no_dask_log(
    lone_cluster: Any, caplog: pytest.LogCaptureFixture
) -> None:
    """The scheduler goes away mid-sweep: one line (Dask's message has a newline), and no
    traceback from distributed's client logged meanwhile or while it closes."""
    caplog.set_level(logging.WARNING)
    got: list[object] = []

    def done(r: object) -> None:
        got.append(r)
        if len(got) == 1:
            lone_cluster.close()

    exc = _map_in_thread(parallel.DaskCluster(lone_cluster.scheduler_address), [0.2] * 4, done)
    assert isinstance(exc, parallel.ExecutorError), exc
    assert str(exc).startswith("the Dask cluster failed a run: ")
    assert "\n" not in str(exc)
    time.sleep(0.5)  # (anything the client's loop thread still had to say)
    assert _dask_records(caplog) == []


@pytest.mark.slow  # closed-loop walks on a cluster
def test_walker_tune_losing_its_scheduler_is_one_line_and_exit_2(
    scenarios: list[Path],
    lone_cluster: Any,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    caplog: pytest.LogCaptureFixture,
) -> None:
    """The command's view of a scheduler dying after the first run: exit 2, one line, which
    says how many runs the journal keeps (the outputs are not written)."""
    caplog.set_level(logging.WARNING)
    advance = Progress.advance

    def advance_then_lose_the_scheduler(bar: Progress, n: int = 1) -> None:
        advance(bar, n)
        if bar.done == 1:
            lone_cluster.close()

    monkeypatch.setattr(Progress, "advance", advance_then_lose_the_scheduler)
    code, r, err = _tune_on(
        lone_cluster.scheduler_address, scenarios[1], tmp_path / "t", capsys, "0.22,0.26,0.3"
    )
    assert code == 2 and r == {}
    assert err.startswith("walker-tune: the Dask cluster failed a run: ") and err.count("\n") == 1
    journal = tmp_path / "t" / sweep.JOURNAL
    kept = len(journal.read_text().splitlines()) - 1  # (the sweep's identity first)
    assert kept >= 1 and err.endswith(
        f": {kept} of 3 runs kept in {journal}: run the same command with --resume to go on\n"
    )
    assert _dask_records(caplog) == [] and [p.name for p in journal.parent.iterdir()] == [
        sweep.JOURNAL
    ]


class _StartedError(Exception):
    """What the stand-in LocalCluster raises, its arguments in hand."""


def test_a_local_cluster_has_no_more_workers_than_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """--jobs 500 for one run starts one worker process, not 500."""
    asked: dict[str, Any] = {}

    def local_cluster(**kw: Any) -> None:
        asked.update(kw)
        raise _StartedError

    monkeypatch.setattr(
        parallel, "distributed_module", lambda: types.SimpleNamespace(LocalCluster=local_cluster)
    )
    with pytest.raises(_StartedError):
        parallel.DaskCluster(None, 500).map(time.sleep, [0.0], lambda _r: None)
    assert asked["n_workers"] == 1 and asked["host"] == "127.0.0.1"
    with pytest.raises(_StartedError):
        parallel.DaskCluster(None, 2).map(time.sleep, [0.0] * 5, lambda _r: None)
    assert asked["n_workers"] == 2


def test_jobs_with_a_scheduler_is_refused(
    scenarios: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--jobs sets local workers: with --scheduler it would be silently ignored."""
    code, _, err = call_json(
        main,
        capsys,
        "--param",
        "v_bar=0.25",
        "--scenario",
        scenarios[0],
        "--executor",
        "dask",
        "--scheduler",
        "tcp://127.0.0.1:8786",
        "--jobs",
        "3",
        "--out",
        tmp_path / "t",
    )
    assert code == 2
    assert err == (
        "walker-tune: --jobs is not for --scheduler: the cluster's workers do the runs\n"
    )
