"""walker-tune's executors: a sweep on a Dask cluster (a LocalCluster on loopback) gives
exactly the local executor's tables; dask.distributed is optional and imported only when
asked for."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from testkit import call_json

from walkerd.cli.walker_tune import main
from walkerd.sim import parallel
from walkerd.tuning import sweep

SHORT = """name: {name}
start: [0.0, 0.0, 1.5707963267948966]
goal: [0.0, {length}, 1.5707963267948966]
force: {{profile: paper, f_p: {f}}}
duration_s: 30
stand_s: 0
"""


@pytest.fixture
def scenarios(tmp_path: Path) -> list[Path]:
    """Two short straight walks (about 0.3 s of CPU each)."""
    out = []
    for name, f, length in (("straight-10N", 10.0, 1.5), ("straight-5N", 5.0, 1.2)):
        p = tmp_path / f"{name}.yaml"
        p.write_text(SHORT.format(name=name, f=f, length=length))
        out.append(p)
    return out


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """A Dask LocalCluster bound to loopback over TCP: two single-threaded workers in
    threads, no dashboard; its scheduler's address."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        host="127.0.0.1",
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        protocol="tcp://",  # (threads default to the in-process transport)
        dashboard_address=None,
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        yield cluster.scheduler_address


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
    # The same walks, so the same simulated time to the float (its order of summation aside).
    assert dask["walk_s"] == pytest.approx(local["walk_s"], rel=1e-12)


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


def _tune_on(scheduler: str, scenario: Path, out: Path, capsys: pytest.CaptureFixture[str]):
    return call_json(
        main,
        capsys,
        "--param",
        "v_bar=0.25",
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
