"""Many simulations at once: in this process, on local worker processes, or on a Dask cluster.

An :class:`Executor` calls one picklable function on every task and hands each result to
``done`` in the calling thread as it finishes, in any order. walker-tune's sweeps
(:mod:`walkerd.tuning.sweep`) and walker-sim's suites (:mod:`walkerd.sim.suite`) run on
them. Ctrl-C is handled here, once: the terminal sends SIGINT to the whole foreground process
group, so the workers are started with SIGINT blocked and only this process sees it; it then
cancels what has not started and stops its workers before the ``KeyboardInterrupt``
propagates (one line and exit 130 in the command, no traceback from each worker, no worker
left behind). SIGTERM is the same stop (:mod:`walkerd.io.interrupts`); a local worker whose
sweep was killed outright (SIGKILL) ends with it (:func:`die_with_parent`).
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import multiprocessing
import os
import signal
import threading
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import resource_tracker
from typing import Any, Protocol, TypeVar

from walkerd.errors import WalkerdError

T = TypeVar("T")
R = TypeVar("R")

CLUSTER_EXTRA = "pip install walkerd[cluster]"
"""What the Dask executor needs installed."""
CONNECT_TIMEOUT_S = 10.0
"""How long to try to reach a Dask scheduler, s."""
CONNECT_MARGIN_S = 5.0
"""Beyond :data:`CONNECT_TIMEOUT_S`, how long the client may take to finish its handshake, s."""
WORKERS_TIMEOUT_S = 30.0
"""How long a scheduler without workers is given for a first one to join, and mid-sweep
(every worker gone) for one to join again, s."""
POLL_S = 0.1
"""How often :func:`gather` looks for finished runs while none is ready, s."""
WORKERS_CHECK_S = 1.0
"""How often :func:`gather` asks the scheduler how many workers it has while no run
finishes, s (also how long it waits for the answer)."""
DASK_LOGGERS = ("distributed", "tornado", "bokeh")
"""The loggers (with their children) of distributed and of what it runs on."""


class ExecutorError(WalkerdError, RuntimeError):
    """The machinery failed (a worker died, the cluster is unreachable or lost a run): one
    line. A task that fails is the task's own result, never this."""


class Executor(Protocol):
    """Where the runs are done: :meth:`map` calls ``fn`` on every task and ``done(result)``
    in the calling thread as each finishes, in any order; it raises :class:`ExecutorError`
    when the machinery fails, and on any exception (Ctrl-C included) stops its workers
    before it propagates. ``fn`` must not raise."""

    def map(
        self, fn: Callable[[T], R], tasks: Sequence[T], done: Callable[[R], object]
    ) -> None: ...

    def describe(self) -> str: ...


def one_blas_thread() -> None:
    """One BLAS thread per worker (inherited by workers started after this): the planner's
    small matrices gain nothing from threads, and N workers x N BLAS threads spin the cores
    for nothing."""
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


@contextlib.contextmanager
def sigint_held() -> Iterator[None]:
    """Hold SIGINT (blocked, not ignored) in this thread while it starts worker processes or
    the threads that start them: they inherit it blocked (a signal mask survives ``fork`` and
    ``exec``), so Ctrl-C reaches only this process, which stops the workers itself. A Ctrl-C
    meanwhile is pending, and delivered (KeyboardInterrupt) when the hold ends.

    multiprocessing's resource tracker is started first: starting it unblocks SIGINT in the
    thread that starts it (a Dask cluster's loop thread would, and its workers then inherit
    SIGINT unblocked)."""
    resource_tracker.ensure_running()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


PR_SET_PDEATHSIG = 1
"""Linux's ``prctl`` option: a signal to this process when its parent dies (``prctl(2)``)."""


def die_with_parent(parent: int) -> None:
    """A local worker's initializer: SIGTERM to the worker when the process ``parent`` that
    started it dies, by SIGKILL too (``PR_SET_PDEATHSIG``; where there is none, nothing), and
    out at once if it has died already. A killed sweep had left its idle workers behind for
    good."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:
        os._exit(0)


@dataclass(frozen=True)
class InProcess:
    """Every run in this process, one after the other (``--jobs 1``)."""

    def map(self, fn: Callable[[T], R], tasks: Sequence[T], done: Callable[[R], object]) -> None:
        for t in tasks:
            done(fn(t))

    def describe(self) -> str:
        return "this process"


@dataclass(frozen=True)
class LocalProcesses:
    """``jobs`` spawned worker processes on this machine (the default executor); tasks are
    submitted in the order given (put the longest first, so the workers end together)."""

    jobs: int

    def map(self, fn: Callable[[T], R], tasks: Sequence[T], done: Callable[[R], object]) -> None:
        one_blas_thread()
        pool = ProcessPoolExecutor(
            max_workers=max(1, min(self.jobs, len(tasks))),
            mp_context=multiprocessing.get_context("spawn"),
            initializer=die_with_parent,
            initargs=(os.getpid(),),
        )
        try:
            with sigint_held():  # the workers start as tasks are submitted
                futures = [pool.submit(fn, t) for t in tasks]
            for fut in as_completed(futures):
                done(_result(fut))
        except BaseException:
            _stop(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    def describe(self) -> str:
        return f"{self.jobs} local processes"


def _result(fut: Future[R]) -> R:
    """A run's result; a worker that died is an :class:`ExecutorError`."""
    try:
        return fut.result()
    except Exception as exc:  # fn never raises: this is the pool failing
        raise ExecutorError(f"a worker process failed: {type(exc).__name__}: {exc}") from exc


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and terminate the workers (what Python 3.14's
    ``ProcessPoolExecutor.terminate_workers`` does; before it, the pool's processes are
    only in its private ``_processes``)."""
    procs = dict(getattr(pool, "_processes", None) or {})
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs.values():
        with contextlib.suppress(ValueError, ProcessLookupError):
            if proc.is_alive():
                proc.terminate()
    for proc in procs.values():
        with contextlib.suppress(ValueError):
            proc.join(5.0)


def distributed_module() -> Any:
    """``dask.distributed``, imported only now (an optional extra)."""
    try:
        import distributed
    except ImportError:
        raise ExecutorError(f"--executor dask needs dask.distributed: {CLUSTER_EXTRA}") from None
    return distributed


@dataclass(frozen=True)
class DaskCluster:
    """The runs as tasks on a Dask cluster: the scheduler at ``scheduler`` (``tcp://HOST:PORT``),
    or, without one, a ``LocalCluster`` started for the runs on 127.0.0.1 (``workers``
    single-threaded worker processes, no more than the tasks, no dashboard; ``announce``
    says so) and closed after them. The wait is bounded (:func:`gather`) and distributed's
    loggers are quiet meanwhile (:func:`quiet_dask_logs`). The workers need the same walkerd
    (and numpy, for the same floats) and every file a scenario names (a force CSV) at the
    same path."""

    scheduler: str | None = None
    workers: int = 2
    announce: Callable[[str], object] = lambda _msg: None

    def map(self, fn: Callable[[T], R], tasks: Sequence[T], done: Callable[[R], object]) -> None:
        if not tasks:
            return
        distributed = distributed_module()
        with contextlib.ExitStack() as stack:
            address = self.scheduler
            if address is None:
                workers = max(1, min(self.workers, len(tasks)))
                one_blas_thread()
                with sigint_held(), warnings.catch_warnings():
                    # Dask's scheduler serves a few HTTP routes even without the dashboard,
                    # on 8787 or, when that is taken, another port, warning about it.
                    warnings.filterwarnings("ignore", "Port .* is already in use")
                    cluster = distributed.LocalCluster(
                        n_workers=workers,
                        threads_per_worker=1,
                        processes=True,
                        host="127.0.0.1",
                        dashboard_address=None,
                        silence_logs=logging.ERROR,
                    )
                    stack.callback(cluster.close)  # before a Ctrl-C held meanwhile lands
                address = cluster.scheduler_address
                self.announce(
                    f"no --scheduler: started a local Dask cluster at {address} "
                    f"({workers} worker processes)"
                )
            # The client logs a lost scheduler as tracebacks: the ExecutorError says it.
            stack.enter_context(quiet_dask_logs())
            client = connect(distributed, address)
            stack.callback(client.close)
            futures = client.map(fn, list(tasks), pure=False)
            stack.callback(client.cancel, futures)  # first on the way out: nothing left running
            gather(distributed, client, address, futures, done)

    def describe(self) -> str:
        where = self.scheduler or f"a local cluster of {self.workers} processes"
        return f"Dask ({where})"


def connect(distributed: Any, address: str) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address`` with at least one worker, in
    bounded time; else :class:`ExecutorError`, one line. Dask's own ``timeout`` bounds the
    TCP connect, not the handshake after it: something else listening there (a silent
    socket, the dashboard's HTTP port) would hang the sweep with no word, so the client is
    made in a thread given :data:`CONNECT_TIMEOUT_S` plus a margin (a thread still waiting
    then is a daemon: it ends with the process). A scheduler without workers would run
    nothing: :data:`WORKERS_TIMEOUT_S` for a first one to join."""
    made: list[Any] = []
    failed: list[BaseException] = []

    def attempt() -> None:
        try:
            made.append(distributed.Client(address, timeout=CONNECT_TIMEOUT_S))
        except BaseException as exc:  # reported below, whatever it is
            failed.append(exc)

    worker = threading.Thread(target=attempt, name="dask-connect", daemon=True)
    worker.start()
    worker.join(CONNECT_TIMEOUT_S + CONNECT_MARGIN_S)
    if failed:
        raise ExecutorError(
            f"cannot reach the Dask scheduler at {address}: {connect_failure(failed[0], address)}"
        ) from None
    if not made:
        raise ExecutorError(
            f"cannot reach the Dask scheduler at {address}: no answer within "
            f"{CONNECT_TIMEOUT_S + CONNECT_MARGIN_S:g} s (is it a Dask scheduler's address? "
            "the dashboard's port is not)"
        )
    client = made[0]
    try:
        client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
    except Exception:
        client.close()
        raise ExecutorError(
            f"the Dask scheduler at {address} has no workers (none joined within "
            f"{WORKERS_TIMEOUT_S:g} s)"
        ) from None
    return client


def connect_failure(exc: BaseException, address: str) -> str:
    """Why a client could not be made, in words: a secure scheme without Dask's TLS
    configuration, the network's own error (refused, timed out, closed), or an answer that is
    not a Dask scheduler's (another service on that port: its bytes read as a Dask message
    give errors as odd as a 3 EiB allocation)."""
    why = " ".join(str(exc).split()) or type(exc).__name__
    if address.startswith(("tls://", "wss://")) and "ssl_context" in why:
        return (
            "a tls:// or wss:// scheduler needs the TLS certificates set in Dask's "
            "configuration (distributed.comm.tls)"
        )
    if isinstance(exc, OSError | TimeoutError) or type(exc).__name__ == "CommClosedError":
        return why
    return (
        "what answers there is not a Dask scheduler (another service on that port, or "
        f"another protocol?): {one_line(exc)}"
    )


def one_line(exc: BaseException) -> str:
    """``Type: message`` of ``exc``, its whitespace (newlines included) collapsed."""
    return " ".join(f"{type(exc).__name__}: {exc}".split())


def _silent(_record: logging.LogRecord) -> bool:
    return False


@contextlib.contextmanager
def quiet_dask_logs() -> Iterator[None]:
    """Nothing from distributed's loggers in the block (what goes wrong is the
    :class:`ExecutorError`'s one line): a filter on each of them, which drops their records
    before they reach a handler or propagate, and on the stream handlers distributed gives
    them (for a child logger made meanwhile). A filter, not a level: a ``LocalCluster``
    sets and restores its handlers' levels when it starts and closes."""
    loggers = [
        logger
        for name, logger in list(logging.root.manager.loggerDict.items())
        if name.split(".")[0] in DASK_LOGGERS and isinstance(logger, logging.Logger)
    ]
    silenced: dict[int, logging.Logger | logging.Handler] = {}
    for logger in loggers:
        silenced[id(logger)] = logger
        silenced.update((id(h), h) for h in logger.handlers)
    for f in silenced.values():
        f.addFilter(_silent)
    try:
        yield
    finally:
        for f in silenced.values():
            f.removeFilter(_silent)


def cluster_workers(client: Any) -> int | None:
    """How many workers the client's scheduler has; None when it does not answer within
    :data:`WORKERS_CHECK_S`."""
    try:
        return len(client.nthreads(callback_timeout=WORKERS_CHECK_S))
    except Exception:  # unreachable or slow: the caller's bound still runs
        return None


def gather(
    distributed: Any,
    client: Any,
    address: str,
    futures: Sequence[Any],
    done: Callable[[Any], object],
) -> None:
    """``done(result)`` of every future as it finishes, in bounded time: a cluster without
    workers for :data:`WORKERS_TIMEOUT_S` (every worker died, none joined since) would keep
    the runs waiting for ever, and is an :class:`ExecutorError`, as is a lost run (one line
    each)."""
    pending = distributed.as_completed(futures)
    left = len(futures)
    seen = time.monotonic()  # when a run last finished or a worker was last seen
    checked = seen
    while not pending.is_empty():
        batch = pending.next_batch(block=False)
        for fut in batch:
            try:
                result = fut.result()
            except Exception as exc:  # fn never raises: the cluster lost the run
                raise ExecutorError(f"the Dask cluster failed a run: {one_line(exc)}") from exc
            done(result)
        left -= len(batch)
        now = time.monotonic()
        if batch:
            seen = checked = now
            continue
        if now - checked >= WORKERS_CHECK_S:
            n = cluster_workers(client)
            checked = time.monotonic()
            if n:
                seen = checked
            elif checked - seen >= WORKERS_TIMEOUT_S:
                state = "had no workers" if n == 0 else "not answered"
                raise ExecutorError(
                    f"the Dask scheduler at {address} has {state} for {WORKERS_TIMEOUT_S:g} s "
                    f"({left} of {len(futures)} runs not done)"
                )
        time.sleep(POLL_S)


def local_executor(jobs: int) -> Executor:
    """This process (``jobs == 1``) or ``jobs`` local worker processes."""
    return InProcess() if jobs == 1 else LocalProcesses(jobs)
