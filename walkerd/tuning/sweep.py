"""Parameter sweeps: candidates from ``--param`` specs, each run on every scenario in the
closed-loop simulator (:mod:`walkerd.sim.simulator`, deterministic), in parallel, scored and
ranked with :mod:`walkerd.tuning.metrics`, and the outputs (``results.csv``,
``per_scenario.csv``, ``summary.md``, ``best.yaml``, the front plots) written. The command is
:mod:`walkerd.cli.walker_tune`.

**The journal** (:class:`Journal`, ``OUT/runs.jsonl``): each run is appended as it finishes,
one JSON line written at once (one ``write``: a killed process loses nothing written;
``fsync`` at most every :data:`FSYNC_S`), so that a sweep that fails part-way (a lost cluster,
Ctrl-C, a kill) keeps its finished runs and ``--resume`` runs only the rest. The first line
is the sweep's identity (:func:`identity`: digests of the base config, the parameter specs,
the candidates and the scenarios, the target speed, the passive floor and walkerd's version)
and its fingerprint; then one line per run; after the outputs are written, a last line says
the sweep finished. Strict JSON: a float is its ``repr`` (exact), a NaN or infinity is
``{"$float": "nan"}`` (``"inf"``, ``"-inf"``). A last line without its newline (cut short by
a kill) is ignored, and cut off before the next append. Kept runs and new ones fill the same
tables, so a resumed sweep's outputs are the bytes of an uninterrupted one's.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import fcntl
import hashlib
import importlib
import io
import itertools
import json
import math
import os
import stat
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from walkerd.config import ConfigError, WalkerConfig, as_dict, override, to_yaml
from walkerd.errors import WalkerdError
from walkerd.io.atomic import written_together
from walkerd.io.files import MAX_JSON_LINE_BYTES, FileError, loads_json, open_regular
from walkerd.io.interrupts import stop_deferred
from walkerd.sim.parallel import (
    CLUSTER_EXTRA,
    WORKERS_TIMEOUT_S,
    Executor,
    InProcess,
)
from walkerd.sim.scenario import ForceSpec, PlantSpec, Scenario, SensorSpec
from walkerd.sim.simulator import simulate
from walkerd.tuning import metrics as mt
from walkerd.tuning.progress import Progress
from walkerd.version import version

PARAMS = {
    "v_bar": "controller.v_bar",
    "w_bar": "controller.w_bar",
    "p_min": "controller.p_min",
    "p_max": "controller.p_max",
    "rho_d": "controller.rho_d",
    "rho_i": "controller.rho_i",
    "alpha": "controller.alpha",
    "turning_radius": "path.turning_radius",
    "Kc": "controller.Kc",
    "replan_period": "controller.replan_period_s",
}
"""Sweepable parameters and their config keys (``Kc`` sets both wheels)."""

MAX_CANDIDATES = 100_000
"""The most candidates one sweep may have (a grid's product, ``--random N``, a ``LO:HI:N``):
beyond, the candidates alone would fill the memory long before the runs end."""


Task = tuple[int, WalkerConfig, Scenario, float]
"""One run: candidate index, its config, a scenario, the target speed."""

Metrics = dict[str, Any]
"""One run's metrics (:func:`walkerd.tuning.metrics.scenario_metrics`), with ``ok``."""


class SweepError(WalkerdError, ValueError):
    """A ``--param`` spec, a candidate set or a sweep that cannot be used (one line)."""


EPILOG = f"""parameters (--param NAME=SPEC, repeatable): {", ".join(PARAMS)}
  SPEC is a list V1,V2,... (grid and random: chosen from), LO:HI (random: uniform), or
  LO:HI:N (N evenly spaced values). The numbers must be finite, a parameter given once and
  its values differ (LO:HI:N with LO = HI is refused for N > 1; N = 1 is the value LO).
  Parameters not given keep the --config value. A sweep has at most {MAX_CANDIDATES:,}
  candidates (the grid's product, --random N).

scenarios: --scenario FILE (repeatable, walker-sim scenarios), default the built-in suite on
  the Section V S-shape: force 2, 10 and 20 N, push-pull-push, plant m and I
  +30 % and -30 %, 3 % wheel slip (right), 0.5 N force noise.

metrics (worst case over the scenarios): goal_error_m, heading_error_rad, speed_error_mps
  (mean over scenarios of |mean guided speed - target|), min_passive_index,
  torque_roughness_Nmps (total variation of the brake torques per second), time_s; reached
  (scenarios that met the stop criterion). score = sum of metric / scale (scales:
  {", ".join(f"{k} {v:g}" for k, v in mt.SCALES.items())}), the passive index counting only
  below --p-floor (finite, 0 or more), + {mt.MISS_PENALTY:g} per scenario not reached
  (--target-speed: finite, above 0 m/s). Ranked by score; the Pareto
  front is the set no candidate beats on every metric.

executors (--executor): local (default) runs --jobs spawned processes on this machine (1:
  in this process); dask runs every run as a task on the Dask scheduler at --scheduler
  ADDRESS (tcp://HOST:PORT; its workers need the same walkerd and numpy, and the files
  the scenarios name, at the same paths; --jobs is refused: the cluster's workers do the
  runs), or without --scheduler on a local cluster started for the sweep on 127.0.0.1 with
  --jobs worker processes (no more than the runs). Either gives the same tables. A cluster
  left without workers for {WORKERS_TIMEOUT_S:g} s mid-sweep stops the sweep (exit 2).
  dask needs the extra: {CLUSTER_EXTRA}.

--json prints {{candidates, failed, best: {{candidate, params, score, ...}}, front, files,
  runs, cpu_s (the runs' CPU time summed over the workers), walk_s (simulated time walked,
  summed exactly: the same for any executor)}}.
"""


def standard_suite(base: Scenario, cfg: WalkerConfig) -> list[Scenario]:
    """The built-in scenarios (see --help)."""
    rb = cfg.robot

    def v(name: str, **kw: Any) -> Scenario:
        return dataclasses.replace(base, name=name, **kw)

    return [
        v("force-2N", force=ForceSpec(profile="paper", f_p=2.0)),
        v("force-10N", force=ForceSpec(profile="paper", f_p=10.0)),
        v("force-20N", force=ForceSpec(profile="paper", f_p=20.0)),
        v("push-pull-push", force=ForceSpec(profile="push-pull-push", f_p=10.0)),
        v("plant+30%", plant=PlantSpec(m=1.3 * rb.m, I=1.3 * rb.I)),
        v("plant-30%", plant=PlantSpec(m=0.7 * rb.m, I=0.7 * rb.I)),
        v("slip-3%", plant=PlantSpec(slip_r=0.03)),
        v("noise-0.5N", sensors=SensorSpec(force_noise_N=0.5, seed=1)),
    ]


S_SHAPE = Scenario(
    start=(0.0, 0.0, math.pi / 2), goal=(6.0, 6.0, math.pi / 2), name="s-shape", duration_s=150.0
)


def parse_spec(text: str) -> tuple[str, list[float] | tuple[float, float]]:
    """``NAME=V1,V2`` -> list; ``NAME=LO:HI`` -> range; ``NAME=LO:HI:N`` -> list. The
    numbers must be finite and a list's values differ (so ``LO:HI:N`` with ``LO == HI``
    is refused for ``N > 1``, and is ``[LO]`` for ``N == 1``); raises :class:`SweepError`."""
    name, sep, spec = text.partition("=")
    name = name.strip()
    if not sep or name not in PARAMS:
        raise SweepError(
            f"--param {text!r}: expected NAME=SPEC with NAME one of {', '.join(PARAMS)}"
        )
    bad = SweepError(f"--param {text!r}: SPEC must be V1,V2,... or LO:HI (LO < HI) or LO:HI:N")
    ranged = ":" in spec
    try:
        numbers = [float(p) for p in (spec.split(":") if ranged else spec.split(",")) if p.strip()]
    except ValueError:
        raise bad from None
    if not numbers:
        raise bad
    if not all(math.isfinite(x) for x in numbers):
        raise SweepError(f"--param {text!r}: every number must be finite")
    if not ranged:
        values = numbers
    elif len(numbers) == 2 and numbers[0] < numbers[1]:
        return name, (numbers[0], numbers[1])
    elif len(numbers) == 3 and numbers[0] <= numbers[1] and numbers[2].is_integer():
        lo, hi, n = numbers[0], numbers[1], int(numbers[2])
        if not 1 <= n <= MAX_CANDIDATES:
            raise SweepError(f"--param {text!r}: N must be 1 to {MAX_CANDIDATES:,}")
        values = [float(x) for x in np.linspace(lo, hi, n)]
    else:
        raise bad
    if len(set(values)) != len(values):
        raise SweepError(
            f"--param {text!r}: the values must differ"
            + (" (LO:HI:N with N > 1 needs LO < HI)" if ranged else "")
        )
    return name, values


def candidates(specs: dict[str, Any], random_n: int | None, seed: int) -> list[dict[str, float]]:
    """Every combination of the value lists (``random_n`` None), or ``random_n`` samples
    (seeded, ``seed >= 0``): uniform in a range, a random choice from a list; at most
    :data:`MAX_CANDIDATES`, else :class:`SweepError`."""
    if seed < 0:
        raise SweepError(f"--seed must be at least 0, got {seed}")
    if random_n is None:
        ranges = [k for k, s in specs.items() if isinstance(s, tuple)]
        if ranges:
            raise SweepError(
                f"a grid needs value lists, not ranges ({', '.join(ranges)}): "
                "use LO:HI:N, or --random N"
            )
        names = list(specs)
        count = math.prod(len(specs[n]) for n in names)
        if count > MAX_CANDIDATES:
            raise SweepError(
                f"the grid has {count:,} candidates, more than the {MAX_CANDIDATES:,} a sweep "
                "may have: fewer values, or --random N"
            )
        return [
            dict(zip(names, combo, strict=True))
            for combo in itertools.product(*(specs[n] for n in names))
        ]
    if not 1 <= random_n <= MAX_CANDIDATES:
        raise SweepError(f"--random must be 1 to {MAX_CANDIDATES:,}, got {random_n}")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(random_n):
        c = {}
        for n, s in specs.items():
            c[n] = float(rng.uniform(*s)) if isinstance(s, tuple) else float(rng.choice(s))
        out.append(c)
    return out


def check_scoring(target_speed: float, p_floor: float) -> None:
    """Refuse a target speed (m/s) that is not finite and positive, or a passive-index floor
    that is not finite and at least 0 (:class:`SweepError`): every score would be NaN, or
    the penalty silently nothing."""
    if not (math.isfinite(target_speed) and target_speed > 0):
        raise SweepError(f"--target-speed must be a finite speed above 0 m/s, got {target_speed}")
    if not (math.isfinite(p_floor) and p_floor >= 0):
        raise SweepError(f"--p-floor must be a finite passive index of 0 or more, got {p_floor}")


def candidate_config(base: WalkerConfig, params: dict[str, float]) -> WalkerConfig:
    """``base`` with a candidate's parameters; raises :class:`ConfigError` if invalid."""
    changes = {PARAMS[k]: ([v, v] if k == "Kc" else v) for k, v in params.items()}
    return override(base, changes, "<candidate>")


@dataclass(frozen=True)
class Run:
    """One finished run: its candidate and scenario, its metrics, the CPU time the run took
    in the thread that ran it (``time.thread_time``, s) and the simulated time walked
    (``rest_time_s``: from the first push to rest, s; 0 for a failed run)."""

    candidate: int
    scenario: str
    metrics: Metrics
    cpu_s: float
    walk_s: float


def evaluate(task: Task) -> Run:
    """One candidate on one scenario (in a worker); never raises."""
    i, cfg, sc, target = task
    c0 = time.thread_time()
    try:
        res = simulate(sc, cfg)
        m = {"ok": True, **mt.scenario_metrics(res.summary, res.trace, target)}
        walk = float(cast(float, res.summary["rest_time_s"]))
    except Exception as exc:  # a candidate that breaks the simulator is a result, not a crash
        m, walk = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}, 0.0
    return Run(i, sc.name, m, time.thread_time() - c0, walk)


# -- the journal ------------------------------------------------------------------------------

JOURNAL = "runs.jsonl"
"""The journal's name in the output folder (``--out``)."""
JOURNAL_FORMAT = 1
"""The journal's format: its first line's ``walker_tune_journal``."""
FSYNC_S = 1.0
"""The journal is fsync'ed at most this often while runs finish (s), and when closed: a killed
process loses nothing written (every line is written at once), a power cut this much at most."""
NONFINITE = "$float"
"""The key of a NaN or an infinity in the journal, ``{"$float": "nan"}`` (``"inf"``, ``"-inf"``):
strict JSON has no such numbers."""
IDENTITY_LABELS = {
    "config": "the base config (--config)",
    "params": "the --param specs",
    "candidates": "the candidates (--param, --random, --seed)",
    "scenarios": "the scenarios (--scenario)",
    "target_speed": "--target-speed",
    "p_floor": "--p-floor",
    "walkerd": "walkerd's version",
    "code": "walkerd's code (its sources)",
    "numpy": "numpy's version",
}
"""The parts of a sweep's :func:`identity`, as a refusal names them."""

RunKey = tuple[int, str]
"""A run's candidate index and scenario name."""


def to_json(v: Any) -> Any:
    """``v`` as strict JSON data: tuples as lists, a NaN or an infinity as
    ``{"$float": "nan"}`` (:data:`NONFINITE`); finite floats are kept (JSON writes their
    ``repr``: they read back to the bit)."""
    if isinstance(v, float) and not math.isfinite(v):
        return {NONFINITE: repr(float(v))}
    if not isinstance(v, float) and hasattr(v, "item") and getattr(v, "ndim", None) == 0:
        return to_json(v.item())  # a numpy scalar (numpy.float64 is a float)
    if isinstance(v, dict):
        return {str(k): to_json(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [to_json(x) for x in v]
    return v


def from_json(v: Any) -> Any:
    """The data :func:`to_json` made, back (tuples as lists)."""
    if isinstance(v, dict):
        if v.keys() == {NONFINITE} and v[NONFINITE] in ("nan", "inf", "-inf"):
            return float(v[NONFINITE])
        return {k: from_json(x) for k, x in v.items()}
    if isinstance(v, list):
        return [from_json(x) for x in v]
    return v


def _digest(v: Any) -> str:
    text = json.dumps(to_json(v), sort_keys=True, allow_nan=False, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _scenario_basis(sc: Scenario) -> dict[str, Any]:
    """What of a scenario determines its runs: every field but where its files were found
    and what they are called (a force table counts by its content, read when the scenario
    was loaded)."""
    d = dataclasses.asdict(sc)
    d.pop("base_dir", None)
    if isinstance(d.get("force_table"), dict):
        d["force_table"].pop("source", None)
        d["force"].pop("file", None)
    return d


CODE_PACKAGES = ("walkerd", "firmware_protocol")
"""The packages whose sources a sweep's runs execute (:func:`code_digest`)."""
CODE_SUFFIXES = (".py", ".c", ".dbc")


def code_digest() -> str:
    """SHA-256 of the sources of :data:`CODE_PACKAGES` as imported (every ``.py``, ``.c`` and
    ``.dbc`` file, by its path in its package and its bytes): walkerd's version alone is the
    same for every commit and for an edited checkout, whose runs a resumed sweep must not mix."""
    h = hashlib.sha256()
    for name in CODE_PACKAGES:
        top = Path(importlib.import_module(name).__file__ or "").parent
        for f in sorted(p for p in top.rglob("*") if p.suffix in CODE_SUFFIXES and p.is_file()):
            rel = f"{name}/{f.relative_to(top).as_posix()}".encode()
            h.update(len(rel).to_bytes(4, "little") + rel)
            data = f.read_bytes()
            h.update(len(data).to_bytes(8, "little") + data)
    return h.hexdigest()


def identity(
    base: WalkerConfig,
    specs: dict[str, Any],
    cands: list[dict[str, float]],
    scenarios: list[Scenario],
    target_speed: float,
    p_floor: float,
) -> dict[str, Any]:
    """What determines a sweep's outputs (:data:`IDENTITY_LABELS`): digests (SHA-256) of the
    base config, the parameter specs in their order, the candidates, the scenarios and the
    code that runs them (:func:`code_digest`); the target speed, the passive floor, walkerd's
    and numpy's versions as they are. Not the executor: every executor gives the same runs."""
    spec_list = [
        [k, {"range": list(v)} if isinstance(v, tuple) else {"values": list(v)}]
        for k, v in specs.items()
    ]
    return {
        "config": _digest(as_dict(base)),
        "params": _digest(spec_list),
        "candidates": _digest(cands),
        "scenarios": _digest([_scenario_basis(s) for s in scenarios]),
        "target_speed": target_speed,
        "p_floor": p_floor,
        "walkerd": version(),
        "code": code_digest(),
        "numpy": np.__version__,
    }


def differences(theirs: dict[str, Any], ours: dict[str, Any]) -> str:
    """What differs between two identities, in words (``--target-speed 0.27 there, 0.3 here``)."""
    out = []
    for k in [*ours, *(k for k in theirs if k not in ours)]:
        a, b = theirs.get(k), ours.get(k)
        if a == b:
            continue
        label = IDENTITY_LABELS.get(k, k)
        if k in ("target_speed", "p_floor"):
            out.append(f"{label} {a!r} there, {b!r} here")
        elif k in ("walkerd", "numpy"):
            out.append(f"{label} {a} there, {b} here")
        else:
            out.append(label)
    return ", ".join(out) or "its fingerprint"


@dataclass
class JournalContents:
    """A journal read back (:func:`read_journal`): its sweep's identity and fingerprint
    (``None``: not even its first line is whole: nothing kept), its number of runs, the runs
    kept, the bytes of its whole lines and whether its sweep finished (outputs written)."""

    identity: dict[str, Any] | None
    fingerprint: str | None
    total: int
    runs: dict[RunKey, Run]
    size: int
    finished: bool


def _refused(path: Path, line: int, problem: str) -> SweepError:
    return SweepError(
        f"{path}: line {line}: {problem}: not a walker-tune journal that can be resumed "
        "(remove it, or give another --out)"
    )


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _metrics_whole(m: Any) -> bool:
    """Whether ``m`` has what ranking a run needs: ``ok``, then the metrics (``reached`` a
    bool, each ranked metric a number; ``min_passive_index`` may be null: never guided) or
    the error."""
    if not isinstance(m, dict) or not isinstance(m.get("ok"), bool):
        return False
    if m["ok"]:
        return isinstance(m.get("reached"), bool) and all(
            _number(m.get(k)) or (k == "min_passive_index" and k in m and m[k] is None)
            for k in mt.RANKED
        )
    return isinstance(m.get("error"), str)


def _run_record(rec: Any) -> Run | None:
    """The run of a journal line, None if it is not one."""
    if not isinstance(rec, dict) or not isinstance(rec.get("run"), list) or len(rec["run"]) != 2:
        return None
    (i, name), metrics = rec["run"], from_json(rec.get("metrics"))
    cpu, walk = from_json(rec.get("cpu_s")), from_json(rec.get("walk_s"))
    if not (isinstance(i, int) and not isinstance(i, bool) and i >= 0 and isinstance(name, str)):
        return None
    if not (_metrics_whole(metrics) and _number(cpu) and _number(walk)):
        return None
    if cpu < 0.0 or walk < 0.0:  # (NaN: a time not measured)
        return None
    return Run(i, name, metrics, float(cpu), float(walk))


def read_journal(path: Path) -> JournalContents:
    """The journal at ``path``, a last line without its newline (cut short) ignored; a file
    that is not a regular file is a :class:`~walkerd.io.files.FileError`, a line that is not
    a journal's a :class:`SweepError` (one line each)."""
    header: dict[str, Any] | None = None
    runs: dict[RunKey, Run] = {}
    size, n, finished = 0, 0, False
    with open_regular(path, "sweep journal") as fh:
        while True:
            try:
                raw = fh.readline(MAX_JSON_LINE_BYTES + 1)
            except OSError as exc:
                raise FileError(path, f"cannot read file: {exc.strerror or exc}") from exc
            n += 1
            if len(raw) > MAX_JSON_LINE_BYTES:
                raise _refused(path, n, f"longer than {MAX_JSON_LINE_BYTES} bytes")
            if not raw.endswith(b"\n"):
                break  # the end, or a line cut short by a kill: ignored
            try:  # (strict: the journal writes a non-finite float {"$float": "nan"})
                rec = loads_json(raw.decode("utf-8"), path, strict=True)
            except (UnicodeDecodeError, FileError):
                raise _refused(path, n, "not a JSON line") from None
            if finished:
                raise _refused(path, n, "a line after the line that ends the sweep")
            if header is None:
                if not isinstance(rec, dict) or "walker_tune_journal" not in rec:
                    raise _refused(path, n, "not a walker-tune journal's first line")
                if rec["walker_tune_journal"] != JOURNAL_FORMAT:
                    raise _refused(
                        path,
                        n,
                        f"journal format {rec['walker_tune_journal']!r} "
                        f"(this walker-tune reads {JOURNAL_FORMAT})",
                    )
                ok = (
                    isinstance(rec.get("fingerprint"), str)
                    and isinstance(rec.get("identity"), dict)
                    and isinstance(rec.get("runs"), int)
                )
                if not ok:
                    raise _refused(path, n, "a first line without the sweep's identity")
                header = rec
            elif isinstance(rec, dict) and rec.get("finished") is True:
                finished = True
            else:
                run = _run_record(rec)
                if run is None:
                    raise _refused(path, n, "not a run")
                if (run.candidate, run.scenario) in runs:
                    raise _refused(path, n, f"candidate {run.candidate} on {run.scenario} twice")
                runs[run.candidate, run.scenario] = run
            size += len(raw)
    if header is None:
        return JournalContents(None, None, 0, {}, 0, False)
    return JournalContents(
        from_json(header["identity"]), header["fingerprint"], header["runs"], runs, size, finished
    )


def _sync_folder(folder: Path) -> None:
    """``fsync`` of ``folder`` (its entries on the disk), where the system allows it."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


class Journal:
    """A sweep's journal at ``path`` (``OUT/runs.jsonl``, module docstring). :meth:`start`
    reads what an earlier sweep kept (``resume``), or checks there is nothing it would lose;
    :meth:`record` appends each run as it finishes (the file is made at the first);
    :meth:`finish` marks the sweep finished once its outputs are written; :meth:`note` says
    what is kept, for a failure's one line."""

    def __init__(self, path: Path, *, resume: bool = False) -> None:
        self.path = Path(path)
        self.resume = resume
        self.total = 0
        """The sweep's runs."""
        self.count = 0
        """The runs the journal holds (kept from before, and recorded since)."""
        self._header = ""
        self._size = 0  # the bytes of the whole lines kept: the rest is cut off at the first write
        self._fd: int | None = None  # open, and locked (:meth:`_lock`), from the first hold
        self._written = False  # whether this sweep has written to the journal yet
        self._synced = 0.0
        self._finished = False

    def _lock(self, fd: int) -> None:
        """Hold the journal ``fd`` for this sweep alone (``flock``, exclusive; released when
        the file is closed or the process ends): a second walker-tune on the same ``--out``
        would cut the file back to what it saw and write its runs among ours. Refused in one
        line (:class:`SweepError`) while another holds it."""
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise SweepError(
                f"{self.path}: another walker-tune is writing this journal: wait for it to end, "
                "or give another --out"
            ) from None
        self._fd = fd

    def start(self, ident: dict[str, Any], total: int) -> dict[RunKey, Run]:
        """Begin the sweep of identity ``ident`` (:func:`identity`) and ``total`` runs: the
        runs kept (with ``resume``: those of the journal there, whose fingerprint must be
        ``ident``'s; none when there is no journal). Without ``resume``, a journal holding
        runs of a sweep not finished (outputs not written) is refused; a finished sweep's is
        replaced at the first run. Raises :class:`SweepError` (or
        :class:`~walkerd.io.files.FileError`), one line."""
        if self.path.is_symlink():  # (written with O_NOFOLLOW: refused now, not after runs)
            raise SweepError(f"{self.path}: is a symbolic link: give another --out")
        fingerprint = _digest(ident)
        self.total = total
        header = {
            "walker_tune_journal": JOURNAL_FORMAT,
            "fingerprint": fingerprint,
            "runs": total,
            "identity": to_json(ident),
        }
        self._header = json.dumps(header, allow_nan=False) + "\n"
        try:
            return self._start(fingerprint, ident)
        except BaseException:
            self.close()
            raise

    def _start(self, fingerprint: str, ident: dict[str, Any]) -> dict[RunKey, Run]:
        """:meth:`start`'s checks, the journal held (:meth:`_lock`) while it is read."""
        with contextlib.suppress(OSError):  # (a regular file is held; anything else is
            if stat.S_ISREG(os.lstat(self.path).st_mode):  # refused by read_journal)
                flags = os.O_WRONLY | os.O_APPEND | os.O_CLOEXEC | os.O_NOFOLLOW
                self._lock(os.open(self.path, flags))
        old = read_journal(self.path) if os.path.lexists(self.path) else None
        kept: dict[RunKey, Run] = {}
        if old is None or old.identity is None:
            if self.resume:
                say(f"--resume: no runs kept in {self.path.parent}: every run is to be done")
        elif not self.resume:
            if old.runs and not old.finished:  # (else nothing to lose: replaced at the first run)
                n, total = len(old.runs), old.total
                what = (
                    f"{n} of {total} runs of an unfinished sweep: go on with it"
                    if n < total
                    else f"all {total} runs of a sweep whose outputs were not written: write them"
                )
                raise SweepError(
                    f"{self.path} holds {what} with --resume (and its arguments), or remove the "
                    "journal, or give another --out"
                )
        elif old.fingerprint != fingerprint:
            raise SweepError(
                f"{self.path}: --resume: the journal is of another sweep (differing: "
                f"{differences(old.identity, ident)}): give the arguments it was started "
                "with, or another --out"
            )
        else:
            kept, self._size, self._finished = old.runs, old.size, old.finished
        self.count = len(kept)
        return kept

    def _append(self, text: str, runs: int = 0) -> None:
        """Append ``text`` (whole lines, ``runs`` of them runs) in one write and count them;
        raises OSError (nothing of it kept). A Ctrl-C or SIGTERM meanwhile waits for it
        (:func:`~walkerd.io.interrupts.stop_deferred`): the journal, made at the first run, is
        never left without its first lines, and :attr:`count` is always the runs on the
        disk."""
        with stop_deferred():
            self._write(text)
            self.count += runs

    def _write(self, text: str) -> None:
        """:meth:`_append`'s work."""
        if self._fd is None:  # (no journal when the sweep started, or closed since: held now)
            self.path.parent.mkdir(parents=True, exist_ok=True)
            flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_CLOEXEC | os.O_NOFOLLOW
            self._lock(os.open(self.path, flags, 0o644))
            assert self._fd is not None
            _sync_folder(self.path.parent)  # (the journal's name too survives a power cut)
            if os.fstat(self._fd).st_size != self._size:  # another sweep wrote it meanwhile
                self.close()
                raise SweepError(
                    f"{self.path}: another walker-tune wrote this journal while this sweep "
                    "ran: give another --out"
                )
        if not self._written:
            os.ftruncate(self._fd, self._size)  # a line cut short; a finished sweep's journal
            if self._size == 0:
                text = self._header + text
            self._written = True
        data = memoryview(text.encode())
        try:
            while data:
                data = data[os.write(self._fd, data) :]
        except BaseException:  # (a full disk, a Ctrl-C between two parts): no half line
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, self._size)
            raise
        self._size += len(text.encode())
        now = time.monotonic()
        if now - self._synced >= FSYNC_S:
            os.fsync(self._fd)
            self._synced = now

    def record(self, run: Run) -> None:
        """Append ``run`` (one line, written at once); :class:`SweepError` if it cannot be."""
        line = {
            "run": [run.candidate, run.scenario],
            "metrics": to_json(run.metrics),
            "cpu_s": to_json(run.cpu_s),
            "walk_s": to_json(run.walk_s),
        }
        try:
            self._append(json.dumps(line, allow_nan=False) + "\n", runs=1)
        except OSError as exc:
            kept = self.note() or "no run kept"
            raise SweepError(
                f"{self.path}: cannot write the journal: {exc.strerror or exc}; {kept}"
            ) from exc

    def close(self) -> None:
        """Flush the journal to the disk and close it (it stays)."""
        if self._fd is not None:
            fd, self._fd = self._fd, None
            try:
                with contextlib.suppress(OSError):  # (written: only a power cut could lose it)
                    os.fsync(fd)
            finally:
                os.close(fd)

    def finish(self) -> None:
        """Mark the sweep finished (call once its outputs are written): a sweep without
        ``--resume`` may then replace the journal. Raises OSError."""
        if self._finished or not self.count:
            return
        try:
            self._append(json.dumps({"finished": True, "runs": self.count}, allow_nan=False) + "\n")
        finally:
            self.close()
        self._finished = True

    def note(self) -> str | None:
        """``K of N runs kept in PATH: ...--resume...``, for a failure's one line; None when
        the journal holds no run."""
        if not self.count:
            return None
        return (
            f"{self.count} of {self.total} runs kept in {self.path}: run the same command "
            "with --resume to go on"
        )


@dataclass
class Sweep:
    """A finished sweep: one row per candidate (``ok``, the parameters, the aggregates or
    ``error``; ranked rows also ``rank``), every run's metrics, the candidates' configs, the
    ranking (best first), the Pareto front, and what the runs cost."""

    rows: list[dict[str, Any]]
    per: dict[int, dict[str, Metrics]]
    configs: dict[int, WalkerConfig]
    names: list[str]
    params: list[str]
    ranked: list[dict[str, Any]]
    front: list[int]
    target_speed: float
    p_floor: float
    runs: int = 0
    cpu_s: float = 0.0
    walk_s: float = 0.0
    """The runs done, their CPU time summed over the workers (s) and the simulated time
    walked (s), both summed exactly (``math.fsum``: the same whatever order runs finish in)."""

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The rows of invalid or failed candidates."""
        return [r for r in self.rows if not r["ok"]]

    @property
    def best(self) -> dict[str, Any]:
        """The best-ranked row."""
        return self.ranked[0]


def plan(
    base: WalkerConfig, cands: list[dict[str, float]], scenarios: list[Scenario], target: float
) -> tuple[list[dict[str, Any]], dict[int, WalkerConfig], list[Task]]:
    """One row per candidate, the valid candidates' configs and their runs (an invalid config
    is a row with ``ok`` false, not an error)."""
    rows: list[dict[str, Any]] = []
    configs: dict[int, WalkerConfig] = {}
    tasks: list[Task] = []
    for i, params in enumerate(cands):
        row: dict[str, Any] = {"candidate": i, **params}
        try:
            configs[i] = candidate_config(base, params)
            tasks += [(i, configs[i], sc, target) for sc in scenarios]
            row["ok"] = True
        except ConfigError as exc:
            row.update(ok=False, error=f"invalid: {exc.key}: {exc.problem}")
        rows.append(row)
    return rows, configs, tasks


def say(message: str) -> None:
    """A note on stderr, as ``walker-tune: message``."""
    print(f"walker-tune: {message}", file=sys.stderr, flush=True)


def rank(
    rows: list[dict[str, Any]],
    per: dict[int, dict[str, Metrics]],
    names: list[str],
    p_floor: float,
) -> list[dict[str, Any]]:
    """Aggregate each valid candidate's runs into its row (a failed run fails the candidate)
    and rank by score; raises :class:`SweepError` when no candidate can be ranked."""
    for row in rows:
        i = row["candidate"]
        if not row["ok"]:
            continue
        # (in the scenarios' order: runs finish in any order)
        bad = [f"{n}: {per[i][n]['error']}" for n in names if n in per[i] and not per[i][n]["ok"]]
        if bad:
            row.update(ok=False, error="failed: " + "; ".join(bad))
        else:
            row.update(mt.aggregate([per[i][n] for n in names], p_floor))
    ok = sorted((r for r in rows if r["ok"]), key=lambda r: (r["score"], r["candidate"]))
    for position, r in enumerate(ok, start=1):
        r["rank"] = position
    if not ok:
        failed = [r for r in rows if not r["ok"]]
        raise SweepError(
            "no candidate could be ranked: "
            + "; ".join(f"#{r['candidate']} {r['error']}" for r in failed[:3])
        )
    return ok


def run_sweep(
    base: WalkerConfig,
    specs: dict[str, Any],
    cands: list[dict[str, float]],
    scenarios: list[Scenario],
    *,
    target_speed: float,
    p_floor: float,
    executor: Executor | None = None,
    progress: bool | None = None,
    journal: Journal | None = None,
) -> Sweep:
    """Every candidate on every scenario with ``executor`` (default this process), ranked
    (``progress``: the bar's ``enabled``). With ``journal``, each run is appended to it as it
    finishes, and the runs it kept (:meth:`Journal.start`) are not run again: the same
    :class:`Sweep` to the bit. The journal is closed on the way out, whatever happens."""
    check_scoring(target_speed, p_floor)
    executor = executor if executor is not None else InProcess()
    names = [s.name for s in scenarios]
    rows, configs, tasks = plan(base, cands, scenarios, target_speed)
    per: dict[int, dict[str, Metrics]] = {i: {} for i in configs}
    costs: dict[RunKey, tuple[float, float]] = {}
    kept: dict[RunKey, Run] = {}
    if journal is not None:
        ident = identity(base, specs, cands, scenarios, target_speed, p_floor)
        kept = journal.start(ident, len(tasks))
        planned = {(i, sc.name) for i, _, sc, _ in tasks}
        stray = next((k for k in kept if k not in planned), None)
        if stray is not None:
            raise SweepError(
                f"{journal.path}: holds a run this sweep does not have (candidate {stray[0]} "
                f"on {stray[1]}): remove it, or give another --out"
            )

    def keep(r: Run) -> None:
        per[r.candidate][r.scenario] = r.metrics
        costs[r.candidate, r.scenario] = (r.cpu_s, r.walk_s)

    for r in kept.values():
        keep(r)
    todo = [t for t in tasks if (t[0], t[2].name) not in kept]
    label = f"runs ({len(configs)} candidates x {len(scenarios)} scenarios"
    label += f"; {len(kept)} more kept in the journal)" if kept else ")"
    try:
        with Progress(len(todo), label, enabled=progress) as bar:

            def done(r: Run) -> None:
                if journal is not None:
                    journal.record(r)  # first: what is counted as done is on the disk
                keep(r)
                bar.advance()

            if todo:
                executor.map(evaluate, todo, done)
    finally:
        if journal is not None:
            journal.close()
    # Summed in the tasks' order, exactly rounded: the same bits whatever order runs finish in.
    in_order = [costs[i, sc.name] for i, _, sc, _ in tasks]
    ok = rank(rows, per, names, p_floor)
    return Sweep(
        rows,
        per,
        configs,
        names,
        list(specs),
        ok,
        mt.pareto_front(ok),
        target_speed,
        p_floor,
        runs=len(tasks),
        cpu_s=math.fsum(c for c, _ in in_order),
        walk_s=math.fsum(w for _, w in in_order),
    )


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def results_csv(sweep: Sweep) -> str:
    """``results.csv``: one row per candidate, floats as ``repr``."""
    cols = [
        "candidate",
        "rank",
        "ok",
        *sweep.params,
        "score",
        "reached",
        "scenarios",
        *mt.RANKED,
        "error",
    ]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(cols)
    for r in sorted(sweep.rows, key=lambda r: r["candidate"]):
        w.writerow([r.get(c, "") if not isinstance(r.get(c), float) else repr(r[c]) for c in cols])
    return buf.getvalue()


PER_SCENARIO_COLUMNS = ("ok", "reached", *mt.RANKED, "error")
"""The metric columns of ``per_scenario.csv``."""


def per_scenario_csv(sweep: Sweep) -> str:
    """``per_scenario.csv``: one row per run."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["candidate", "scenario", *PER_SCENARIO_COLUMNS])
    for i in sorted(sweep.per):
        for n in sweep.names:
            m = sweep.per[i].get(n, {})
            w.writerow([i, n, *(m.get(c, "") for c in PER_SCENARIO_COLUMNS)])
    return buf.getvalue()


def summary_md(sweep: Sweep) -> str:
    """``summary.md``: the settings, the 20 best candidates and the failures."""
    rows, ok, params, front, failed = (
        sweep.rows,
        sweep.ranked,
        sweep.params,
        sweep.front,
        sweep.failed,
    )
    md = [
        f"# walker-tune: {len(rows)} candidates x {len(sweep.names)} scenarios",
        "",
        f"Scenarios: {', '.join(sweep.names)}. Target speed {sweep.target_speed:g} m/s, passive "
        f"floor {sweep.p_floor:g}. Metrics are worst cases over the scenarios (speed error: "
        "mean); score and metrics as in docs/tuning.md.",
        "",
        f"**{len(failed)} of {len(rows)} candidates invalid or failed**"
        if failed
        else "All candidates ran.",
        "",
        "| rank | candidate | "
        + " | ".join(params)
        + " | score | reached | "
        + " | ".join(mt.RANKED)
        + " | front |",
        "|" + "---|" * (len(params) + len(mt.RANKED) + 5),
    ]
    for r in ok[:20]:
        md.append(
            f"| {r['rank']} | {r['candidate']} | "
            + " | ".join(_fmt(r[p]) for p in params)
            + f" | {r['score']:.3f} | {r['reached']}/{r['scenarios']} | "
            + " | ".join(_fmt(r[k]) for k in mt.RANKED)
            + f" | {'yes' if r['candidate'] in front else ''} |"
        )
    if len(ok) > 20:
        md.append(f"\n({len(ok) - 20} more in results.csv)")
    for r in failed:
        md.append(f"\n- candidate {r['candidate']}: {r['error']}")
    md += ["", f"Best: candidate {sweep.best['candidate']} (best.yaml)."]
    return "\n".join(md) + "\n"


def write_outputs(sweep: Sweep, out: Path, plots: bool) -> list[str]:
    """Write the tables, ``summary.md``, ``best.yaml`` and (``plots``) ``front.png`` into
    ``out``, together (:func:`~walkerd.io.atomic.written_together`: on a failure, a full disk,
    the files there stay those of the sweep before, all of them); the files written. Raises
    ``OSError``."""
    out.mkdir(parents=True, exist_ok=True)
    best = sweep.best
    with written_together() as stage:
        files = [str(stage(out / "results.csv", results_csv(sweep)))]
        files.append(str(stage(out / "per_scenario.csv", per_scenario_csv(sweep))))
        files.append(str(stage(out / "summary.md", summary_md(sweep))))
        header = (
            f"walker-tune best candidate #{best['candidate']}, score {best['score']:.4f}\n"
            + ", ".join(f"{p} = {best[p]:g}" for p in sweep.params)
        )
        best_cfg = sweep.configs[best["candidate"]]
        files.append(str(stage(out / "best.yaml", to_yaml(best_cfg, header))))
        if plots:  # (replaced first, whole: on its failure the tables are not)
            from walkerd.tuning.plots import front_plot

            files.append(str(front_plot(sweep.ranked, out, sweep.front, best["candidate"])))
    return files


def result(sweep: Sweep, files: list[str]) -> dict[str, Any]:
    """The ``--json`` object: counts, the best candidate, the front, the files written."""
    best = sweep.best
    return {
        "candidates": len(sweep.rows),
        "failed": len(sweep.failed),
        "best": {
            k: best[k]
            for k in ("candidate", "score", *sweep.params, *mt.RANKED, "reached", "scenarios")
        },
        "front": sweep.front,
        "files": files,
        "runs": sweep.runs,
        "cpu_s": sweep.cpu_s,
        "walk_s": sweep.walk_s,
    }


def format_result(sweep: Sweep, files: list[str]) -> str:
    """The printed result: counts and front, the best candidate, the files written."""
    best = sweep.best
    return "\n".join(
        [
            f"{len(sweep.rows)} candidates x {len(sweep.names)} scenarios; "
            f"{len(sweep.failed)} invalid or failed; Pareto front {sweep.front}",
            f"best: #{best['candidate']} score {best['score']:.3f}: "
            + ", ".join(f"{k}={best[k]:g}" for k in sweep.params),
            f"{sweep.runs} runs: {sweep.walk_s:.0f} s walked in {sweep.cpu_s:.1f} s of CPU "
            f"({sweep.walk_s / sweep.cpu_s if sweep.cpu_s > 0 else math.inf:.0f} s per CPU s)",
            "wrote " + ", ".join(files),
        ]
    )
