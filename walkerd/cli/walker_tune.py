"""``walker-tune``: sweep controller parameters over scenarios, rank the candidates, write the
best as a config.

Candidates are a grid (every combination of the ``--param`` values) or ``--random N`` samples
(seeded); each runs every scenario in the closed-loop simulator (walkerd.sim.simulator,
deterministic), in parallel over ``--jobs`` processes, or on a Dask cluster (``--executor
dask [--scheduler ADDRESS]``). Metrics and the score are documented
in walkerd/tuning/metrics.py and docs/tuning.md. ``--out DIR`` receives ``results.csv`` (one
row per candidate), ``per_scenario.csv``, ``summary.md``, ``front.png`` and ``best.yaml`` (the
best candidate as a complete config: ``walkerd check-config`` accepts it).

Nothing finished is lost: each run is appended to the journal ``--out/runs.jsonl`` as it
finishes (its first line the sweep's fingerprint: base config, parameter specs, candidates,
scenarios, target speed, passive floor, walkerd's version). A sweep that stopped part-way
(Ctrl-C, a lost cluster, a kill) goes on with the same command and ``--resume``: only the
runs not in the journal are done, and the outputs are those of a sweep never stopped (a
journal of another sweep, or unreadable, is refused). Without ``--resume``, an ``--out``
holding the journal of an unfinished sweep is refused (remove the journal, or give another
``--out``); a finished sweep's journal is replaced.

Exit codes: 0 every candidate ran; 1 some candidate was invalid or failed (listed in the
outputs; the best is the best of the rest); 2 nothing could be ranked (bad arguments, config or
scenario, every candidate invalid, ``--executor dask`` without dask.distributed, a scheduler
out of reach or lost, a cluster left without workers, an ``--out`` that cannot be written, a
journal that cannot be resumed: checked before any run), with one line on stderr (once runs
are kept: how many, and ``--resume``); 130 interrupted (Ctrl-C: the workers are stopped, one
line ``walker-tune: interrupted``, with the runs kept in the journal and ``--resume``; nothing
else written); 143 terminated (SIGTERM: the same, ``walker-tune: terminated``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from walkerd.cli import (
    EXIT_NOT_CLEAN,
    EXIT_OK,
    CommandError,
    Subparsers,
    fail,
    plots_wanted,
    run_script,
    stop_code,
    stopped,
    writing,
)
from walkerd.config import WalkerConfig, load_config
from walkerd.io.atomic import check_writable_dir
from walkerd.io.files import null_nonfinite
from walkerd.sim.parallel import (
    DaskCluster,
    Executor,
    ExecutorError,
    distributed_module,
    local_executor,
)
from walkerd.sim.scenario import Scenario, load_scenario
from walkerd.tuning.sweep import (
    EPILOG,
    JOURNAL,
    S_SHAPE,
    Journal,
    candidates,
    check_scoring,
    format_result,
    parse_spec,
    result,
    run_sweep,
    say,
    standard_suite,
    write_outputs,
)

PROG = "walker-tune"
DEFAULT_JOBS = min(2, os.cpu_count() or 1)
"""``--jobs`` when not given: 2, or fewer cores."""


def add_subparser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """``walker-tune --param NAME=SPEC ... [--random N] [--scenario FILE] [--out DIR] ...``."""
    p = subparsers.add_parser(
        PROG,
        help="sweep controller parameters over scenarios",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=SPEC",
        help="a parameter to sweep (see below); repeatable",
    )
    p.add_argument(
        "--random", type=int, metavar="N", help="N random candidates instead of the grid"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of --random (default 0)")
    p.add_argument(
        "--scenario",
        action="append",
        type=Path,
        default=[],
        metavar="FILE",
        help="walker-sim scenario (repeatable; default the built-in suite)",
    )
    p.add_argument("--config", type=Path, help="base config (default: built-in values)")
    p.add_argument(
        "--target-speed",
        type=float,
        default=0.27,
        help="walking speed aimed for, m/s, above 0 (default 0.27, the paper's pace)",
    )
    p.add_argument(
        "--p-floor",
        type=float,
        default=0.05,
        help="passive index below which the score is penalised, 0 or more (default 0.05)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        help=f"worker processes, no more than the runs (default: {DEFAULT_JOBS}, 2 or fewer "
        "cores); with --executor dask and no --scheduler, the local cluster's workers (with "
        "--scheduler, refused: the cluster's workers do the runs)",
    )
    p.add_argument(
        "--executor",
        choices=("local", "dask"),
        default="local",
        help="where the runs are done: local processes (default) or a Dask cluster",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="with --executor dask: the scheduler (tcp://HOST:PORT); default a local cluster "
        "on 127.0.0.1 started for the sweep",
    )
    p.add_argument(
        "--out", type=Path, default=Path("out/tune"), help="output directory (default out/tune)"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help=f"go on with the sweep whose journal (--out/{JOURNAL}) is there: its runs are not "
        "done again (give the same arguments: a journal of another sweep is refused); "
        "without a journal, the whole sweep. Without --resume, an --out holding an "
        "unfinished sweep's journal is refused",
    )
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


SCHEDULER_ADDRESS = re.compile(
    r"(?:(?:tcp|tls|ws|wss)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9][A-Za-z0-9._-]*):([0-9]{1,5})"
)
"""A Dask scheduler's address another machine can reach: HOST:PORT, with a network
transport's scheme (``inproc://`` lives in one process, ``ucx://`` needs its own stack)."""


def scheduler_address_ok(address: str) -> bool:
    """Whether ``address`` has the form of :data:`SCHEDULER_ADDRESS`, its port 1-65535."""
    m = SCHEDULER_ADDRESS.fullmatch(address)
    return m is not None and 1 <= int(m.group(1)) <= 65535


def out_creatable(out: Path) -> None:
    """Refuse (:class:`CommandError`, before any run) an ``--out`` that could not be made a
    folder: a file on its path, or a nearest existing folder that is not writable."""
    nearest = out
    while not (nearest.exists() or nearest.is_symlink()) and nearest != nearest.parent:
        nearest = nearest.parent
    try:
        check_writable_dir(nearest)
    except OSError as exc:
        where = "" if nearest == out else f"{nearest}: "
        raise CommandError(f"{out}: cannot write output: {where}{exc.strerror}") from None


def parse_specs(params: Sequence[str]) -> dict[str, Any]:
    """The ``--param`` specs by name; a name given twice is refused."""
    specs: dict[str, Any] = {}
    for text in params:
        name, spec = parse_spec(text)
        if name in specs:
            raise CommandError(f"--param {name} is given twice: give each parameter once")
        specs[name] = spec
    return specs


def inputs(
    args: argparse.Namespace,
) -> tuple[WalkerConfig, dict[str, Any], list[Scenario], list[dict[str, float]]]:
    """The base config, the parameter specs, the scenarios and the candidates, checked in the
    order the errors are reported (the arguments, then ``--out``, then the scenarios)."""
    base = load_config(args.config)
    specs = parse_specs(args.param)
    if not specs:
        raise CommandError("nothing to sweep: give at least one --param NAME=SPEC")
    if args.random is not None and args.random < 1:
        raise CommandError("--random must be at least 1")
    cands = candidates(specs, args.random, args.seed)
    check_scoring(args.target_speed, args.p_floor)
    if args.jobs is not None and args.jobs < 1:
        raise CommandError("--jobs must be at least 1")
    if args.scheduler is not None and args.executor != "dask":
        raise CommandError("--scheduler is for --executor dask")
    if args.scheduler is not None and not scheduler_address_ok(args.scheduler):
        raise CommandError(
            f"--scheduler wants HOST:PORT, or tcp:// tls:// ws:// wss:// before it, "
            f"got {args.scheduler!r}"
        )
    if args.scheduler is not None and args.jobs is not None:
        raise CommandError("--jobs is not for --scheduler: the cluster's workers do the runs")
    out_creatable(args.out)
    scenarios = [load_scenario(p, base) for p in args.scenario] or standard_suite(S_SHAPE, base)
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise CommandError(f"scenario names must differ: {names}")
    return base, specs, scenarios, cands


def executor_for(args: argparse.Namespace) -> Executor:
    """``--executor``: local processes, or Dask (checked to be installed now, not after the
    scenarios have been read)."""
    jobs = args.jobs if args.jobs is not None else DEFAULT_JOBS
    if args.executor == "dask":
        distributed_module()
        return DaskCluster(args.scheduler, jobs, announce=say)
    return local_executor(jobs)


def with_note(message: object, journal: Journal) -> str:
    """``message``, and when the journal holds runs, how many and ``--resume`` (after the
    message's own full stop, if it has one: ``pending.: 3 of`` read badly)."""
    note = journal.note()
    return f"{str(message).rstrip('.')}: {note}" if note else str(message)


def run(args: argparse.Namespace) -> int:
    """Sweep, rank, write the outputs, print the result; 1 when some candidate failed."""
    base, specs, scenarios, cands = inputs(args)
    executor = executor_for(args)
    journal = Journal(args.out / JOURNAL, resume=args.resume)
    try:
        sweep = run_sweep(
            base,
            specs,
            cands,
            scenarios,
            target_speed=args.target_speed,
            p_floor=args.p_floor,
            executor=executor,
            progress=False if args.quiet or args.json else None,
            journal=journal,
        )
        try:
            with writing(args.out):
                files = write_outputs(sweep, args.out, plots_wanted(PROG, args.no_plots))
                journal.finish()
        except CommandError as exc:
            raise CommandError(with_note(exc, journal)) from exc
    except ExecutorError as exc:  # the machinery failed part-way: say what is kept
        raise ExecutorError(with_note(exc, journal)) from exc
    except KeyboardInterrupt as exc:  # (a Ctrl-C, or SIGTERM: Terminated)
        fail(PROG, with_note(stopped(exc), journal))
        return stop_code(exc)
    if args.json:
        print(json.dumps(null_nonfinite(result(sweep, files)), allow_nan=False))
    else:
        print(format_result(sweep, files))
    return EXIT_NOT_CLEAN if sweep.failed else EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """The ``walker-tune`` console script."""
    return run_script(add_subparser, argv)


if __name__ == "__main__":
    sys.exit(main())
