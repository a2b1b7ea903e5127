"""Sweeps: many independent solves of one scenario, on Dask distributed.

A sweep file (:mod:`.sweep_spec`) gives the runs: the product of its axes' values
(the points, each a scenario with those keys overridden) and its seeds.

:func:`run_sweep` sends the runs to a ``dask.distributed.Client`` (by default
a local cluster of process workers, one thread each: IPOPT is not
thread-safe) and writes, under the sweep directory ``DIR``:

- ``runs/<key>/``: one run directory per finished run (as ``fieldwatch solve``
  writes it, :meth:`~fieldwatch.methods.result.Solution.save`, atomically),
  ``<key>`` a hash of the run's settings (the point's whole scenario, the
  method, its options, the seed); a run that failed gets ``failure.json``
  there instead, with its reason. A run counts as done only once written,
  and a sweep started again skips every key written (failures too, unless
  ``retry_failed``): an interrupted sweep, or one whose workers died, runs
  only what is missing. The client writes them, so workers need no shared disk.
- ``results.csv``, ``best.csv``, ``optima.csv``, ``summary.png``
  (:mod:`.sweep_results`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import shutil
import socket
import sys
import tempfile
import time
import uuid
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path as FilePath
from typing import Any

from .. import interrupts
from ..errors import invalid
from ..rundir import default_out, replace_file, write_run_dir
from . import sweep_results
from .scenario import parse_scenario
from .solve import solve_scenario
from .sweep_progress import SweepProgress
from .sweep_spec import Sweep, SweepRun, load_sweep, parse_sweep, run_key

__all__ = [
    "Sweep",
    "SweepResult",
    "SweepRun",
    "execute",
    "load_sweep",
    "local_client",
    "parse_sweep",
    "run_key",
    "run_sweep",
    "sweep_command",
]

#: marks a sweep directory (only such a directory, or an empty one, is written into), with
#: the hash of the sweep that owns it
SWEEP_MARKER = ".fieldwatch-sweep"
MARKER_TEXT = "A fieldwatch sweep directory; another sweep is refused here unless --force.\n"
#: a failed run's record in its run directory
FAILURE_FILE = "failure.json"
#: the lock file of the process writing a sweep directory (its pid)
LOCK_FILE = ".fieldwatch-sweep.lock"
#: the files a sweep writes at its top
RESULT_FILES = ("sweep.toml", "results.csv", "best.csv", "optima.csv", "summary.png")

# --------------------------------------------------------------------------- one run (on a worker)


def execute(run: SweepRun, method: str, options: Mapping[str, Any]) -> dict[str, Any]:
    """Solve one run (this is what a worker does); never raises for a failing solve.

    Returns
    -------
    dict
        ``{"solution": Solution, "seconds": s}`` or ``{"failure": reason, "seconds": s}``.
    """
    start = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # overflow warnings of a failing run: its reason says
            scenario = parse_scenario(run.scenario_toml, source=f"run {run.key}")
            # as `fieldwatch solve` does: a periodic scenario's bounds, every answer checked
            # against the scenario's bounds
            solution = solve_scenario(
                scenario,
                method=method,
                tol=options.get("tol"),
                max_nodes=options.get("max_nodes"),
                time_limit=options.get("time_limit"),
                seed=run.seed,
            )
    except Exception as exc:  # a failing run is a row with its reason, not a crash of the sweep
        return {"failure": f"{type(exc).__name__}: {exc}", "seconds": time.perf_counter() - start}
    return {"solution": solution, "seconds": time.perf_counter() - start}


# --------------------------------------------------------------------------- the sweep directory


def sweep_hash(sweep: Sweep) -> str:
    """What a sweep asks, hashed: its runs' keys (each the hash of a run's scenario, method,
    options and seed) and ``optima_rtol``. The sweep file's comments, order and name do not
    change it; any change to what would be computed does."""
    text = json.dumps({"runs": sorted(r.key for r in sweep.runs), "optima_rtol": sweep.optima_rtol})
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _marked_hash(target: FilePath) -> str | None:
    """The hash a sweep directory's marker holds (None: a marker written before the hash)."""
    try:
        text = (target / SWEEP_MARKER).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    for line in text.splitlines():
        if line.startswith("sweep = "):
            return line.split("=", 1)[1].strip()
    return None


def _owned_by(target: FilePath, sweep: Sweep) -> bool:
    """Whether the sweep directory ``target`` is this sweep's: its marker's hash is the
    sweep's, or (a marker without a hash) every run it holds is one of the sweep's runs."""
    marked = _marked_hash(target)
    if marked is not None:
        return marked == sweep_hash(sweep)
    keys = {r.key for r in sweep.runs}
    runs = target / "runs"
    held = os.listdir(runs) if runs.is_dir() and not runs.is_symlink() else []
    return all(k in keys for k in held if not k.startswith("."))


def check_sweep_dir(
    out: str | os.PathLike, sweep: Sweep | None = None, *, force: bool = False
) -> FilePath:
    """Resolve ``out`` and check it before any work; nothing is created here.

    Refused (InputError naming ``--out``): the current directory or a parent of it,
    anything but a new path, an empty directory or a sweep directory; with ``sweep``,
    another sweep's directory (unless ``force``: it is then replaced as a whole), and a
    layout the sweep cannot write into: ``runs`` or a run's directory that is not a
    directory, a results file that is not a file, a directory without write permission.
    """
    shown = str(out)
    try:
        target = FilePath(out).resolve()
        cwd = FilePath.cwd().resolve()
    except (OSError, ValueError, RuntimeError) as exc:
        raise invalid("--out", f"{shown!r} is not a usable path: {exc}") from None
    if target == cwd or target in cwd.parents:
        raise invalid("--out", f"{shown!r} is the current directory or one of its parents")
    if not os.path.lexists(target):
        return target
    if target.is_symlink() or not target.is_dir():
        raise invalid("--out", f"{shown!r} exists and is not a directory")
    entries = [e for e in os.listdir(target) if e != LOCK_FILE]  # a crashed sweep's lock
    if entries and SWEEP_MARKER not in entries:
        raise invalid(
            "--out", f"{shown!r} holds files that are not a fieldwatch sweep; give a new "
            "or empty directory, or an earlier sweep's"
        )
    if not os.access(target, os.W_OK | os.X_OK):
        raise invalid("--out", f"{shown!r} is a sweep directory without write permission")
    if sweep is None or not entries:
        return target
    if not _owned_by(target, sweep):
        if not force:
            raise invalid(
                "--out", f"{shown!r} holds another sweep's results; give another --out, or "
                "--force to replace that sweep as a whole"
            )
        return target
    if force:
        return target
    for name in RESULT_FILES:
        path = target / name
        if os.path.lexists(path) and (path.is_symlink() or not path.is_file()):
            raise invalid("--out", f"{shown!r}: {name} is not a file; the sweep writes it")
    runs = target / "runs"
    if os.path.lexists(runs):
        if runs.is_symlink() or not runs.is_dir():
            raise invalid("--out", f"{shown!r}: runs is not a directory; the runs go there")
        for run in sweep.runs:
            d = runs / run.key
            if os.path.lexists(d) and (d.is_symlink() or not d.is_dir()):
                raise invalid("--out", f"{shown!r}: runs/{run.key} is not a run directory")
    return target


class SweepLock:
    """One writer per sweep directory: ``.fieldwatch-sweep.lock`` holds the owner's pid.

    Taken with ``O_EXCL`` (one process wins); a lock whose process is gone (not
    running, or a new process under its pid: its start time differs) is stale and
    taken over. Released on exit, whatever the exit.
    """

    def __init__(self, target: FilePath, shown: str):
        self.path = target / LOCK_FILE
        self.shown = shown

    def __enter__(self) -> SweepLock:
        me = {"pid": os.getpid(), "host": socket.gethostname(), "start": _start_time(os.getpid())}
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                text, owner = self._owner()
                if owner is not None and self._alive(owner):
                    raise invalid(
                        "--out", f"{self.shown!r} is being written by another sweep (process "
                        f"{owner.get('pid')} on {owner.get('host')}); wait for it, or give "
                        "another --out"
                    ) from None
                with contextlib.suppress(OSError):  # stale: its process is gone
                    if self.path.read_text(encoding="utf-8") == text:
                        self.path.unlink()
                continue
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(json.dumps(me) + "\n")
            return self
        raise invalid("--out", f"{self.shown!r}: cannot take its lock file {LOCK_FILE}")

    def __exit__(self, *exc) -> None:
        with interrupts.deferred(), contextlib.suppress(OSError):
            self.path.unlink()

    def _owner(self) -> tuple[str, dict | None]:
        try:
            text = self.path.read_text(encoding="utf-8")
            owner = json.loads(text)
        except (OSError, ValueError):
            return "", None  # unreadable, or half-written by a process killed at once
        return text, owner if isinstance(owner, dict) else None

    @staticmethod
    def _alive(owner: dict) -> bool:
        pid = owner.get("pid")
        if not isinstance(pid, int) or pid <= 0:
            return False
        if owner.get("host") != socket.gethostname():
            return True  # another machine's process: it cannot be checked from here
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            pass  # another user's process
        start = _start_time(pid)
        return start is None or owner.get("start") in (None, start)


def _start_time(pid: int) -> int | None:
    """A process's start time in clock ticks since boot (Linux ``/proc``), else None."""
    try:
        with open(f"/proc/{pid}/stat", encoding="utf-8") as f:
            return int(f.read().rsplit(")", 1)[1].split()[19])
    except (OSError, ValueError, IndexError):
        return None


def _clear(target: FilePath) -> None:
    """Empty a sweep directory but for its lock and marker (``--force``): moved aside, then
    removed (the marker is rewritten next: an interrupted clear leaves a sweep directory)."""
    aside = FilePath(tempfile.mkdtemp(prefix=".fieldwatch-old.", dir=target))
    with interrupts.deferred():
        for name in os.listdir(target):
            if name not in (LOCK_FILE, SWEEP_MARKER, aside.name):
                os.rename(target / name, aside / name)
    shutil.rmtree(aside, ignore_errors=True)


def _write_text(path: FilePath, text: str) -> None:
    """Write a file whole (:func:`~fieldwatch.rundir.replace_file`)."""
    replace_file(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def check_workers(workers: Any, scheduler: Any = None) -> int | None:
    """``--workers`` checked (a whole number >= 1; not with ``--scheduler``), and capped at
    the cores this process may use (a local cluster's workers are processes on them)."""
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise invalid("--workers", f"must be a whole number >= 1; got {workers!r}")
    if scheduler is not None:
        raise invalid("--workers", "is for the local cluster; with --scheduler the cluster "
                      "has its own workers")
    return min(workers, available_cores())


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _settings(sweep: Sweep, run: SweepRun) -> dict[str, Any]:
    return {
        "sweep": sweep.name,
        "key": run.key,
        "point": run.point,
        "values": run.values,
        "seed": run.seed,
        "method": sweep.method,
        "options": sweep.options,
    }


def _write_run(out: FilePath, sweep: Sweep, run: SweepRun, result: Mapping[str, Any]) -> None:
    """The run directory of a finished run: the solution, or its failure record."""
    target = out / "runs" / run.key
    settings = _settings(sweep, run)
    sol = result.get("solution")
    if sol is not None and sol.t is not None and sol.t.size > 1 and math.isfinite(sol.cost):
        diagnostics = {**sol.diagnostics, "sweep": {**settings, "seconds": result["seconds"]}}
        replace(sol, diagnostics=diagnostics).save(target, run.scenario_toml)
        return
    if sol is not None:  # no trajectory re-costed (a time limit): the status and the message
        status = sweep_results.status_name(sol.status)
        reason = f"no re-costed trajectory: {sol.message}"
    else:
        status, reason = "failed", result["failure"]
    record = {**settings, "status": status, "reason": reason, "seconds": result["seconds"]}

    def fill(tmp: FilePath) -> None:
        (tmp / FAILURE_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
        (tmp / "scenario.toml").write_text(run.scenario_toml, encoding="utf-8")

    write_run_dir(target, fill)


def read_record(out: FilePath, run: SweepRun) -> dict[str, Any] | None:
    """What the sweep directory holds for a run: ``solution.json``'s or ``failure.json``'s dict."""
    d = out / "runs" / run.key
    for name in ("solution.json", FAILURE_FILE):
        try:
            record = json.loads((d / name).read_text(encoding="utf-8"))
        except FileNotFoundError:
            continue
        except (OSError, ValueError):
            return None  # unreadable: run again
        if isinstance(record, dict):
            record["_file"] = name
            return record
    return None


# --------------------------------------------------------------------------- running


@dataclass
class SweepResult:
    """What :func:`run_sweep` did and found.

    Attributes
    ----------
    out : Path
        The sweep directory.
    rows : list of dict
        One per run (``results.csv``).
    best : list of dict
        One per point (``best.csv``).
    optima : list of dict
        The distinct local optima of each point, with counts (``optima.csv``).
    computed : int
        Runs solved by this call.
    skipped : int
        Runs found already written (not solved again).
    missing : dict
        Key -> why, for runs with nothing written (lost workers, interruption).
    files : list of Path
    """

    out: FilePath
    rows: list[dict[str, Any]]
    best: list[dict[str, Any]]
    optima: list[dict[str, Any]]
    computed: int
    skipped: int
    missing: dict[str, str] = field(default_factory=dict)
    files: list[FilePath] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return not self.missing

    @property
    def failed(self) -> int:
        return sum(r["status"] == "failed" for r in self.rows)


def local_client(workers: int | None = None):
    """A ``dask.distributed.Client`` on a local cluster of process workers, one thread each
    (``workers``, at most the cores: :func:`check_workers`; default the cores)."""
    from dask.distributed import Client, LocalCluster

    workers = check_workers(workers)
    cluster = LocalCluster(
        n_workers=workers or available_cores(),
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    return Client(cluster)


def run_sweep(
    sweep: Sweep | str | os.PathLike,
    out: str | os.PathLike,
    *,
    client=None,
    workers: int | None = None,
    retry_failed: bool = False,
    progress: bool | Any = True,
    on_run: Callable[[SweepRun, dict[str, Any]], None] | None = None,
    force: bool = False,
) -> SweepResult:
    """Run a sweep's missing runs on Dask and write its results.

    Parameters
    ----------
    sweep : Sweep or path
        A :class:`Sweep` or a sweep file.
    out : path
        The sweep directory (new, empty, or an earlier sweep's).
    client : dask.distributed.Client, optional
        Where the runs go (``Client("tcp://host:8786")`` for a running
        cluster). Default: a local cluster of ``workers`` process workers,
        closed at the end.
    workers : int, optional
        Workers of the default local cluster (default, and at most: the cores).
    retry_failed : bool
        Run failed runs again (by default a failure record counts as done).
    progress : bool or text stream
        One updating line on stderr (or the stream given); False for none.
    on_run : callable, optional
        ``on_run(run, row)`` after each run is written (its row of results.csv).
    force : bool
        Replace another sweep's directory as a whole (by default it is refused).

    The sweep directory is marked with the sweep's hash (:func:`sweep_hash`): another
    sweep is refused there. One process writes it at a time (:class:`SweepLock`).
    Everything is checked (:func:`check_sweep_dir`, ``workers``) before anything is
    created.

    Returns
    -------
    SweepResult
        Also on an interruption (KeyboardInterrupt) the results of what is
        written are saved before it propagates.

    Raises
    ------
    InputError
        A bad sweep file or sweep directory, before any work.
    """
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    if client is None:
        workers = check_workers(workers)
    target = check_sweep_dir(out, sweep, force=force)
    target.mkdir(parents=True, exist_ok=True)
    with SweepLock(target, str(out)):
        check_sweep_dir(out, sweep, force=force)  # again, now that no other writer can change it
        for old in target.glob(".fieldwatch-old.*"):  # what an interrupted --force left
            shutil.rmtree(old, ignore_errors=True)
        if force:
            _clear(target)
        (target / "runs").mkdir(exist_ok=True)
        _write_text(target / SWEEP_MARKER, f"{MARKER_TEXT}sweep = {sweep_hash(sweep)}\n")
        _write_text(target / "sweep.toml", sweep.text)
        return _run_locked(sweep, target, client, workers, retry_failed, progress, on_run)


def _run_locked(sweep, target, client, workers, retry_failed, progress, on_run) -> SweepResult:
    todo = []
    for run in sweep.runs:
        record = read_record(target, run)
        if record is None or (retry_failed and record["_file"] == FAILURE_FILE):
            todo.append(run)
    skipped = len(sweep.runs) - len(todo)
    bar = SweepProgress(progress, len(sweep.runs), skipped)
    missing: dict[str, str] = {}
    computed = 0
    own = client is None and bool(todo)
    if own:
        client = local_client(workers)
    try:
        if todo:
            computed = _run_all(client, sweep, target, todo, bar, missing, on_run)
    except BaseException:
        for run in todo:
            if read_record(target, run) is None:
                missing.setdefault(run.key, "not run: the sweep was stopped")
        raise
    finally:
        bar.close()
        if own:
            _close(client)
        with interrupts.deferred():
            result = _finish(sweep, target, computed, skipped, missing)
    return result


def _run_all(client, sweep, target, todo, bar, missing, on_run) -> int:
    """Submit the runs, write each as it finishes; returns how many were written."""
    from dask.distributed import CancelledError, KilledWorker

    futures = {}
    tag = uuid.uuid4().hex[:8]  # Dask keys of this call only (a cancelled key may linger)
    for run in todo:
        fut = client.submit(
            execute, run, sweep.method, sweep.options, key=f"fieldwatch-run-{run.key}-{tag}"
        )
        futures[fut] = run
    pending = set(futures)
    computed = 0
    try:
        while pending:
            done = [f for f in pending if f.done()]
            if not done:
                if client.status in ("closing", "closed"):
                    raise RuntimeError("the Dask client was closed (scheduler lost?)")
                bar.show(running=min(len(pending), _threads(client)), waiting=len(pending))
                time.sleep(0.2)
                continue
            for fut in done:
                pending.discard(fut)
                run = futures.pop(fut)
                try:
                    result = fut.result()
                except KilledWorker as exc:
                    missing[run.key] = f"lost: its workers died ({exc})"
                    bar.lost += 1
                    continue
                except CancelledError:
                    missing[run.key] = "lost: cancelled (scheduler lost?)"
                    bar.lost += 1
                    continue
                except Exception as exc:  # execute() catches the solve's: this is Dask's
                    missing[run.key] = f"lost: {type(exc).__name__}: {exc}"
                    bar.lost += 1
                    continue
                finally:
                    fut.release()
                _write_run(target, sweep, run, result)
                computed += 1
                row = sweep_results.row(sweep, run, read_record(target, run))
                bar.finished(row["status"] == "failed", result["seconds"])
                bar.show(running=min(len(pending), _threads(client)), waiting=len(pending))
                if on_run is not None:
                    on_run(run, row)
    except BaseException:  # stopped: what is still queued or running is not wanted
        with contextlib.suppress(Exception):
            client.cancel(list(pending))
        raise
    return computed


def _threads(client) -> int:
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # a lost scheduler: the loop finds out
        return 1


def _close(client) -> None:
    cluster = getattr(client, "cluster", None)
    try:
        client.close()
    finally:
        if cluster is not None:
            cluster.close()


def _finish(sweep, target, computed, skipped, missing) -> SweepResult:
    rows = []
    for run in sweep.runs:
        record = read_record(target, run)
        rows.append(sweep_results.row(sweep, run, record, missing.get(run.key)))
    best = sweep_results.best_rows(sweep, rows)
    optima = sweep_results.optima_rows(sweep, rows)
    files = sweep_results.write_all(sweep, target, rows, best, optima)
    return SweepResult(
        out=target, rows=rows, best=best, optima=optima, computed=computed, skipped=skipped,
        missing={k: v for k, v in missing.items()}, files=files,
    )


# --------------------------------------------------------------------------- the command


def sweep_command(
    file: str,
    out: str | None = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = False,
    quiet: bool = False,
    force: bool = False,
) -> SweepResult:
    """``fieldwatch sweep FILE``: run it, print the report on stdout; returns the result.

    ``--workers`` beyond the cores is capped at them (one line on stderr says so);
    ``force`` replaces another sweep's directory as a whole.

    Raises
    ------
    InputError
        A bad sweep file, ``--out`` or ``--workers`` (before any work).
    RuntimeError
        The scheduler at ``scheduler`` cannot be reached.
    """
    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    sweep = load_sweep(file, progress=None if quiet else say)
    default = out is None
    out = out if out is not None else os.path.join("sweeps", sweep.name)
    capped = check_workers(workers, scheduler)
    with default_out(default, "sweeps/<name>"):
        check_sweep_dir(out, sweep, force=force)
    if capped is not None and capped < workers:
        print(f"fieldwatch: --workers {workers} capped at the {capped} cores of this machine "
              "(a cluster: --scheduler)", file=sys.stderr)  # fmt: skip
        workers = capped
    # a lost scheduler is reported in the summary, not by the client's reconnection tracebacks
    log = logging.getLogger("distributed.client")
    level = log.level
    log.setLevel(logging.CRITICAL)
    client = None
    try:
        if scheduler is not None:
            from dask.distributed import Client

            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise RuntimeError(
                    f"cannot reach the Dask scheduler at {scheduler!r}: {exc}"
                ) from None
        result = run_sweep(
            sweep, out, client=client, workers=workers, retry_failed=retry_failed,
            progress=not quiet, force=force,
        )
    finally:
        if client is not None:
            client.close()
        log.setLevel(level)
    print("\n".join(sweep_results.report(sweep, result)))
    return result
