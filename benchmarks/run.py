"""Benchmark: fieldwatch's solvers against the paper's method by hand and a plain direct NLP.

    python benchmarks/run.py                     # everything, writes benchmarks/RESULTS.md
    python benchmarks/run.py --scenarios paper-a --repeats 1 --no-baselines

For each scenario (the paper's cases A, B, C and two larger ones,
``benchmarks/scenarios/grid-3x3.toml`` and ``grid-5x5.toml``) it measures the
time to a verified solution and its J for

- every fieldwatch solver in ``fieldwatch.methods.solver_names()`` (the registry's methods of
  kind ``"solver"``: auto, gradient, direct, indirect), through
  ``fieldwatch.app.solve.solve_scenario``, which verifies its own answer. The periodic
  method (kind ``"periodic"``) is left out: it solves a periodic scenario (the loop of
  least average cost, ``benchmarks/periodic.py``), not these finite horizons; the
  baselines are run apart (below);
- reference (a), the paper's method as a user would write it: ``solve_bvp`` on
  eq. (16), finite-difference Jacobians, the paper's guess and mesh
  (``references.paper_bvp``);
- reference (b), a plain trapezoidal CasADi/IPOPT transcription started from
  the robot held at p0 (``references.trapezoid_nlp``);

and, once per scenario, J of every baseline patrol (``fieldwatch.methods.baselines``).

Every run happens in a forked child of this process (same interpreter, same
imported libraries), timed inside the child around the call alone, so that a
run over its time budget can be stopped and one that exhausts memory cannot
take the benchmark down. Times are medians over repeats; a run slower than
``--repeat-below`` seconds is not repeated.

Budgets: each run gets ``--budget`` seconds unless :data:`BUDGETS` names its
scenario and method (paper-c's auto and direct runs need minutes to verify;
runs that have never finished in minutes are capped short and reported as
capped). One default run is planned to finish in under 25 minutes on 2 cores;
``--deadline`` enforces it: a run gets its budget, or less when what is left
of the deadline (less the baselines' reserve and :data:`MIN_BUDGET` for each
run still to do) is less, and such a run is reported as trimmed.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import math
import multiprocessing as mp
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "src"))

import casadi  # noqa: E402  (imported before forking, so no child pays for it)
import references  # noqa: E402
import scipy  # noqa: E402

import fieldwatch.methods as solvers  # noqa: E402

# every solver module imported before forking, so that every run uses the code of the commit
# recorded at the start, even if the working tree changes while the benchmark runs; but not
# the JAX ones (gradient, periodic_gradient): JAX adds ≈ 0.3 GB of address space to every
# child, and under the 4 GB address-space limit ref-a on paper-b then fails to allocate
# (MemoryError) where it used to reach solve_bvp's mesh cap. A fieldwatch run's child imports
# them before its clock starts (JAX_MODULES).
import fieldwatch.methods.auto  # noqa: E402, F401
import fieldwatch.methods.direct  # noqa: E402, F401
import fieldwatch.methods.indirect  # noqa: E402, F401
from fieldwatch.app.scenario import load_scenario  # noqa: E402
from fieldwatch.app.solve import solve_scenario  # noqa: E402
from fieldwatch.methods.baselines import BASELINES  # noqa: E402
from fieldwatch.methods.patrols import run_baseline  # noqa: E402

SCENARIOS = {
    "paper-a": "paper-a",
    "paper-b": "paper-b",
    "paper-c": "paper-c",
    "grid-3x3": str(HERE / "scenarios" / "grid-3x3.toml"),
    "grid-5x5": str(HERE / "scenarios" / "grid-5x5.toml"),
}
#: the paper's mesh for its method (bvp4c/bvp5c mesh points); the grids are not in the paper
PAPER_NODES = {"paper-a": 1000, "paper-b": 5000, "paper-c": 5000}
DEFAULT_NODES = 1000
REF_A, REF_B = "ref-a: paper by hand", "ref-b: trapezoid NLP"
#: imported inside a fieldwatch run's child, before its clock starts (see the imports above)
JAX_MODULES = ("fieldwatch.methods.gradient", "fieldwatch.methods.periodic_gradient")
#: fraction of the run's budget passed to fieldwatch as its own time_limit
FIELDWATCH_LIMIT = 0.75
#: seconds kept for each run still to do when the deadline trims a budget
MIN_BUDGET = 10.0


@dataclass(frozen=True)
class Budget:
    """A run's time budget (seconds) and why it is that."""

    seconds: float
    why: str
    #: shorter than the run would need: it is not expected to verify, and is reported as capped
    capped: bool = False
    #: fieldwatch's own time_limit, when less than FIELDWATCH_LIMIT × seconds
    time_limit: float | None = None
    #: the run's memory limit (GB; 0: none), when not ``--memory-gb``
    memory_gb: float | None = None


#: budgets by scenario and method where ``--budget`` (120 s) is not right, with the times
#: they are based on (measured on the 2-core benchmark machine, 2026-12-13 to 2026-12-17).
#: The plan: paper-a and paper-b ≈ 2 min with repeats, paper-c ≤ 15 min, the grids ≈ 7 min,
#: the baselines ≈ 1.5 min; the 25-minute deadline is the guard.
BUDGETS: dict[str, dict[str, Budget]] = {
    "paper-c": {
        "auto": Budget(
            300,
            "≈ 135 s when it was written (a6cede2): the periodic loop of least average cost "
            "(at most a quarter of the time limit), flown from p0 as a turnpike start, then "
            "the gradient method to 8000 steps; no PMP polish past 60 s (the old polish's "
            "solve_bvp mesh reached 113k nodes and 3.9 GB)",
        ),
        "gradient": Budget(
            180,
            "capped: from plain starts alone it ran 406 s to a NOT_VERIFIED answer "
            "(EVALUATOR.md's run, an older stopping rule); the time limit stops it and it "
            "returns its best path, not verified",
            capped=True,
            time_limit=135,
        ),
        "direct": Budget(
            240,
            "verified in 126 s on 2026-12-13 (load ≈ 1.3), 38 s of it the evaluator's check "
            "(Radau then; the piecewise integrator now); on 2026-12-17 at load ≈ 5 a 135 s "
            "time limit stopped IPOPT short of convergence (last iterate J = 109075.7647)",
        ),
        "indirect": Budget(
            60,
            "capped: its first candidate (held at p0) fails in ≈ 110 s (solve_bvp directly, "
            "by continuation in tf, then in R), the other five would follow; the time limit "
            "stops it after the continuation in tf",
            capped=True,
            time_limit=20,
        ),
        REF_A: Budget(
            30,
            "capped: measured apart, solve_bvp stops after 113 s with its 50 000-node mesh cap "
            "exceeded",
            capped=True,
        ),
        REF_B: Budget(
            30,
            "capped: measured apart, it did not return in 320 s with IPOPT's own wall-time "
            "limit at 280 s",
            capped=True,
        ),
    },
    "grid-3x3": {
        "direct": Budget(
            40,
            "capped: IPOPT takes 5–8 s per iteration here (n = 9); the first of 11 starts had "
            "not converged after 17 iterations (100 s); the time limit stops IPOPT at 20 s",
            capped=True,
            time_limit=20,
        ),
        "indirect": Budget(
            90,
            "its first candidate fails in ≈ 37 s, the second verifies by ≈ 55 s; the time limit "
            "(45 s) stops it after that one (at load ≈ 5 on 2026-12-17 the first took all 45 s)",
            time_limit=45,
        ),
        REF_A: Budget(30, "out of its 4 GB within 15–52 s in earlier runs"),
        REF_B: Budget(30, "capped: timed out at 55 s in the previous run", capped=True),
    },
    "grid-5x5": {
        "direct": Budget(
            20,
            "capped: building the NLP (n = 25: 325 covariance states) took over 200 s, before "
            "IPOPT's first iteration; since 2026-12-17 it refuses at once (its memory estimate, "
            "7.8 GiB, over the 3 GiB allowed)",
            capped=True,
        ),
        "indirect": Budget(
            30,
            "capped: timed out at 55 s in an earlier run; since 2026-12-17 it refuses at once "
            "(its memory estimate, 12 GiB, over the 3 GiB allowed)",
            capped=True,
        ),
        REF_A: Budget(15, "out of its 4 GB within 5 s"),
        REF_B: Budget(15, "capped: timed out at 105 s in the previous run", capped=True),
    },
}
MACHINE: dict[str, str] = {}  # filled at the start, so the load average is the starting one


def trapezoid_intervals(tf: float) -> int:
    """Steps of reference (b): h = 0.02 up to tf = 20, at most 4000 steps (h = 0.05 on case C)."""
    return int(min(4000, round(50 * tf)))


# --------------------------------------------------------------------------- runs


def _child(conn, memory_gb: float, job: tuple) -> None:
    try:
        if memory_gb > 0:
            limit = int(memory_gb * 2**30)
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        out = _execute(*job)
        # the child's peak resident memory (KiB on Linux)
        out["max_rss_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
        out["memory_gb"] = memory_gb
        conn.send(out)
    except MemoryError:
        conn.send({"outcome": "out of memory", "message": f"over the {memory_gb:g} GB limit"})
    except BaseException as exc:  # report anything, never hang the parent
        conn.send(
            {
                "outcome": "error",
                "message": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(limit=6),
            }
        )
    finally:
        conn.close()


def _execute(
    kind: str,
    name: str,
    scenario_ref: str,
    budget: float,
    rtol: float | None = None,
    time_limit: float | None = None,
) -> dict[str, Any]:
    """One timed run inside the child."""
    scenario = load_scenario(scenario_ref)
    pr = scenario.problem
    if kind == "fieldwatch":
        for module in JAX_MODULES:  # imports excluded from the time, as for every method
            importlib.import_module(module)
    start = time.perf_counter()
    if kind == "fieldwatch":
        options = {}
        if "time_limit" in inspect.signature(solve_scenario).parameters:
            # the solver's own limit, so that it returns its best verified answer in the budget
            limit = FIELDWATCH_LIMIT * budget
            options["time_limit"] = limit if time_limit is None else min(time_limit, limit)
        sol = solve_scenario(scenario, method=name, **options)
        seconds = time.perf_counter() - start
        out = {
            "outcome": "verified" if sol.success else "not converged",
            "message": sol.message,
            "time": seconds,
            "time_limit": options.get("time_limit"),
        }
        label = _verification(sol.verification or {})
        if label:
            out["verification"] = label
        if sol.success:
            out.update(cost=sol.cost, end=sol.p[-1].tolist())
        return out
    if kind == "baseline":
        sol = run_baseline(pr, name, rtol=rtol)
        return {
            "outcome": "evaluated",
            "message": sol.message,
            "time": time.perf_counter() - start,
            "cost": sol.cost,
        }
    if name == REF_A:
        if scenario.guess is None:
            return {"outcome": "error", "message": "the scenario has no [guess]", "time": 0.0}
        nodes = PAPER_NODES.get(pr.name, DEFAULT_NODES)
        out = references.paper_bvp(pr, scenario.guess, nodes=nodes)
    else:
        # IPOPT stops itself a little before the budget, so its last iterate is reported
        out = references.trapezoid_nlp(
            pr, intervals=trapezoid_intervals(pr.tf), max_wall_time=0.9 * budget
        )
    out["time"] = time.perf_counter() - start
    return out


def _verification(figures: dict) -> str | None:
    """What the answer's verification was: the gradient method names it (``first-order``);
    a solve_bvp answer on (16) is ``pmp``; IPOPT's is ``kkt`` (its NLP's conditions)."""
    if figures.get("kind"):
        return str(figures["kind"])
    if "bvp_nodes" in figures:
        return "pmp"
    if "ipopt_status" in figures:
        return "kkt"
    return None


def run_once(job: tuple, budget: float, memory_gb: float) -> dict[str, Any]:
    """Run ``job`` in a forked child; stop it after ``budget`` seconds."""
    ctx = mp.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(send, memory_gb, job))
    wall = time.perf_counter()
    proc.start()
    send.close()
    try:
        if recv.poll(budget):
            try:
                result = recv.recv()
            except EOFError:
                proc.join(10)
                result = {
                    "outcome": "crashed",
                    "message": f"the child exited with code {proc.exitcode} without a result",
                }
        else:
            result = {"outcome": "timed out", "message": f"stopped after the {budget:g} s budget"}
            result["time"] = budget
    finally:
        if proc.is_alive():
            proc.terminate()
            proc.join(5)
        if proc.is_alive():
            proc.kill()
            proc.join()
        recv.close()
    result.setdefault("time", time.perf_counter() - wall)
    return result


class Deadline:
    """The whole benchmark's time limit: later runs get what is left, or are skipped."""

    def __init__(self, seconds: float):
        self.start = time.perf_counter()
        self.seconds = seconds

    @property
    def left(self) -> float:
        return self.seconds - (time.perf_counter() - self.start)


def measure(
    job,
    *,
    repeats: int,
    repeat_below: float,
    memory_gb: float,
    log,
    deadline,
    reserve: float = 0.0,
    planned: Budget | None = None,
):
    """Repeated runs of one job (a run's budget is ``job[3]``); the summary keeps every run's
    outcome. ``reserve`` seconds of the deadline are kept for later work; ``planned`` is the
    run's budget before the deadline trimmed it (an entry of :data:`BUDGETS`, or the default
    with no reason given), recorded with it."""
    runs = []
    budget = job[3]
    planned_seconds = planned.seconds if planned is not None else budget
    if planned is not None and planned.memory_gb is not None:
        memory_gb = planned.memory_gb
    for _ in range(max(repeats, 1)):
        allowed = min(budget, deadline.left - reserve)
        if allowed < 5:
            if not runs:
                runs.append(
                    {
                        "outcome": "skipped",
                        "message": "the benchmark's deadline had passed",
                        "time": 0.0,
                    }
                )
            break
        r = run_once((*job[:3], allowed, *job[4:]), allowed, memory_gb)
        if allowed < planned_seconds - 1 and r["outcome"] == "timed out":
            r["message"] += f" (trimmed from {planned_seconds:g} s by the benchmark's deadline)"
        elif planned is not None and planned.capped and r["outcome"] == "timed out":
            r["message"] += f" ({planned.why})"
        runs.append(r)
        log(
            f"    {job[1]}: {r['outcome']}, {r['time']:.1f} s"
            + (f", J = {r['cost']:.10g}" if "cost" in r else "")
        )
        if r["outcome"] not in ("verified", "evaluated") or r["time"] > repeat_below:
            break
    good = [r for r in runs if r["outcome"] in ("verified", "evaluated")]
    base = good[-1] if good else runs[-1]
    summary = dict(base)
    summary["repeats"] = len(runs)
    summary["budget"] = budget
    summary["planned_budget"] = planned_seconds
    summary["memory_gb"] = memory_gb
    if planned is not None and planned.why:
        summary["budget_why"] = planned.why
        summary["capped"] = planned.capped
    summary["times"] = [r["time"] for r in runs]
    summary["median_time"] = statistics.median(r["time"] for r in (good or runs))
    if len({r["outcome"] for r in runs}) > 1:
        summary["outcomes"] = [r["outcome"] for r in runs]
        summary["other_runs"] = [r for r in runs if r is not base]  # e.g. a repeat that failed
    return summary


# --------------------------------------------------------------------------- report


def machine() -> dict[str, str]:
    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        commit = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain", "--", "src"],
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
        if commit and dirty:
            commit += " (with uncommitted changes under src/)"
    except OSError:
        commit = "?"
    return {
        "cpu": cpu,
        "cores": str(os.cpu_count()),
        "load": " ".join(f"{x:.2f}" for x in os.getloadavg()),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "casadi": casadi.__version__,
        "commit": commit or "?",
        "platform": platform.platform(),
    }


def _fmt_j(r: dict) -> str:
    return f"{r['cost']:.4f}" if "cost" in r and r["cost"] is not None else "—"


def _budget(r: dict) -> str:
    text = f"{r['budget']:.0f}"
    if r.get("capped"):
        text += " (capped)"
    elif r.get("planned_budget") is not None and r["budget"] < r["planned_budget"] - 1:
        text += f" (trimmed from {r['planned_budget']:.0f})"
    return text


def _memory(r: dict) -> str:
    if r.get("max_rss_gb") is None:
        return "—"
    limit = r.get("memory_gb")
    return f"{r['max_rss_gb']:.1f}" + (f" of {limit:g}" if limit else " (no limit)")


def _outcome(r: dict) -> str:
    text = r["outcome"]
    if r.get("verification") and r["outcome"] == "verified":
        text += f" ({r['verification']})"
    if "outcomes" in r:
        text += " (" + ", ".join(r["outcomes"]) + ")"
    return text


def report(
    results: dict, settings: dict, info: dict, fw_methods: list[str], notes: list[str]
) -> str:
    lines = [
        "# Benchmark results",
        "",
        f"Written by `python benchmarks/run.py{settings['argv']}` on "
        f"{settings['date']} ({settings['elapsed']:.0f} s in all).",
        "",
        f"Machine: {info['cpu']}, {info['cores']} cores (shared; load average at start "
        f"{info['load']}); {info['platform']}; Python {info['python']}, NumPy {info['numpy']}, "
        f"SciPy {info['scipy']}, CasADi {info['casadi']}; fieldwatch at commit {info['commit']}.",
        "",
        f"Settings: up to {settings['repeats']} repeats per run (times are medians; runs "
        f"slower than {settings['repeat_below']:g} s are not repeated); each run's time budget "
        f"is {settings['budget']:g} s unless the `BUDGETS` table of `benchmarks/run.py` sets "
        'another (listed under "Budgets" below; "capped" marks a budget set shorter than '
        "the run would need), or less when what is left of the "
        f"{settings['deadline']:g} s deadline is less (the budget column); "
        f"{settings['memory_gb']:g} GB of memory per run unless the budgets table sets another. "
        "Baselines' J re-costed at evaluator "
        f"rtol {settings['baseline_rtol']}.",
        "",
    ]
    notes = list(notes)
    short = sorted(
        {
            sc
            for sc, res in results.items()
            for r in res["runs"].values()
            if r["outcome"] == "timed out"
            and r.get("budget", settings["budget"])
            < r.get("planned_budget", settings["budget"]) - 1
        },
        key=list(results).index,
    )
    if short:
        notes.append(
            f"On {', '.join(short)} runs timed out with less than their planned budget: the "
            f"deadline ({settings['deadline']:g} s for the whole benchmark, to stay under 25 "
            "minutes) trimmed it. For full budgets run "
            "`python benchmarks/run.py --deadline 2400` (about 40 minutes)."
        )
    lines += [f"- {n}" for n in notes]
    if notes:
        lines.append("")
    lines += [
        "## Time to a verified solution, and its J",
        "",
        "J is always the evaluator's (`fieldwatch.model.judge.evaluate` on the returned "
        "trajectory). "
        "ΔJ is J minus the best verified fieldwatch J on the scenario. The speed ratio is the "
        "reference's time over the fieldwatch method's (above 1: fieldwatch is faster).",
        "",
        "| scenario | n | method | outcome | J | ΔJ | time (s) | runs | budget (s) "
        "| peak memory (GB) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for sc, res in results.items():
        best = res.get("fieldwatch_best")
        for name, r in res["runs"].items():
            dj = (
                f"{r['cost'] - best:+.4f}"
                if best is not None and r.get("cost") is not None
                else "—"
            )
            lines.append(
                f"| {sc} | {res['n']} | {name} | {_outcome(r)} | {_fmt_j(r)} | {dj} | "
                f"{r['median_time']:.1f} | {r['repeats']} | {_budget(r)} | {_memory(r)} |"
            )
    lines += [
        "",
        "## Reference time / fieldwatch time, and J differences",
        "",
        "Each cell: the reference's time to a verified solution over the fieldwatch "
        "method's, then J(reference) − J(fieldwatch). A reference that did not reach a verified "
        "solution shows how it ended and its time instead.",
        "",
        "| scenario | reference | " + " | ".join(f"vs {m}" for m in fw_methods) + " |",
        "|---|---|" + "---|" * len(fw_methods),
    ]
    for sc, res in results.items():
        for ref in (REF_A, REF_B):
            r = res["runs"].get(ref)
            if r is None:
                continue
            cells = []
            for m in fw_methods:
                f = res["runs"].get(m)
                f_ok, r_ok = (
                    f is not None and f["outcome"] == "verified",
                    r["outcome"] == "verified",
                )
                if not f_ok and not r_ok:
                    cells.append(
                        f"neither (reference {r['outcome']}, fieldwatch "
                        f"{f['outcome'] if f else 'not run'})"
                    )
                elif not f_ok:
                    cells.append(
                        f"fieldwatch {f['outcome'] if f else 'not run'}; reference "
                        f"verified in {r['median_time']:.1f} s"
                    )
                elif not r_ok:
                    cells.append(
                        f"reference {r['outcome']} after {r['median_time']:.1f} s; "
                        f"fieldwatch verified in {f['median_time']:.1f} s"
                    )
                else:
                    cells.append(
                        f"{r['median_time'] / f['median_time']:.2f}×, "
                        f"ΔJ = {r['cost'] - f['cost']:+.4f}"
                    )
            lines.append(f"| {sc} | {ref} | " + " | ".join(cells) + " |")
    if any("baselines" in res for res in results.values()):
        names = list(BASELINES)
        lines += [
            "",
            "## Baseline patrols (one run each)",
            "",
            "J of each baseline of `fieldwatch.methods.baselines`; the last column says whether "
            "the best "
            "verified solver J (fieldwatch or reference) is at or below every baseline's.",
            "",
            "| scenario | " + " | ".join(names) + " | best solver J | solver ≤ all baselines |",
            "|---|" + "---|" * len(names) + "---|---|",
        ]
        for sc, res in results.items():
            if "baselines" not in res:
                continue
            b = res["baselines"]
            cells = [
                f"{_fmt_j(b[n])} ({b[n]['median_time']:.0f} s)"
                if b[n].get("cost") is not None
                else b[n]["outcome"]
                for n in names
            ]
            solved = [
                r["cost"]
                for r in res["runs"].values()
                if r["outcome"] == "verified" and r.get("cost") is not None
            ]
            bcosts = [b[n]["cost"] for n in names if b[n].get("cost") is not None]
            best = min(solved) if solved else None
            ok = "—" if best is None or not bcosts else ("yes" if best <= min(bcosts) else "**no**")
            lines.append(
                f"| {sc} | " + " | ".join(cells) + f" | {best:.4f} | {ok} |"
                if best is not None
                else f"| {sc} | " + " | ".join(cells) + " | — | — |"
            )
    failures = [
        (sc, name, r)
        for sc, res in results.items()
        for group in ("runs", "baselines")
        for name, r in res.get(group, {}).items()
        if r["outcome"] not in ("verified", "evaluated")
    ]
    failures += [  # a repeat that failed where another succeeded
        (sc, f"{name} (one of its repeats)", other)
        for sc, res in results.items()
        for name, r in res["runs"].items()
        if r["outcome"] in ("verified", "evaluated")
        for other in r.get("other_runs", [])
        if other["outcome"] not in ("verified", "evaluated")
    ]
    lines += ["", "## What failed, and how", ""]
    if not failures:
        lines.append("Nothing failed.")
    for sc, name, r in failures:
        msg = " ".join(r.get("message", "").split())
        if len(msg) > 400:
            msg = msg[:400] + " … (in full in RESULTS.json)"
        seconds = r.get("median_time", r.get("time", 0.0))
        lines.append(f"- **{sc}, {name}**: {r['outcome']} after {seconds:.1f} s — {msg}")
    planned = [
        (sc, name, r)
        for sc, res in results.items()
        for name, r in res["runs"].items()
        if r.get("budget_why")
    ]
    if planned:
        lines += [
            "",
            "## Budgets",
            "",
            f"Runs not listed here get {settings['budget']:g} s (`--budget`).",
            "",
            "| scenario | method | budget (s) | fieldwatch's time_limit (s) | why |",
            "|---|---|---|---|---|",
        ]
        lines += [
            f"| {sc} | {name} | {r['planned_budget']:.0f} | "
            + (f"{r['time_limit']:.0f}" if r.get("time_limit") else "—")
            + f" | {r['budget_why']} |"
            for sc, name, r in planned
        ]
    lines += [
        "",
        "## The set-ups",
        "",
        "- **fieldwatch methods**: `fieldwatch.app.solve.solve_scenario(scenario, method=m)` "
        "with default settings and no hand-set guess (the scenario's `[guess]` is one "
        "candidate among its own), and `time_limit` = "
        f"{FIELDWATCH_LIMIT:g} × the budget unless the budgets table sets another (it then "
        "stops IPOPT or L-BFGS, or starts no new solve_bvp attempt, and returns its best "
        "verified answer so far; auto gives its periodic and baseline stages a quarter of it "
        "each); the time includes its verification. The outcome column names the "
        "verification: `pmp` (the necessary conditions (16) solved and checked), "
        "`first-order` (the gradient method's: the projected gradient vanishes and J settled "
        "under grid refinement), `kkt` (the direct method's: IPOPT converged, the evaluator's J "
        "agrees with the NLP's). The periodic method is not run "
        "here (a periodic scenario's loop, not a finite horizon: see PERIODIC.md).",
        f"- **{REF_A}**: `scipy.integrate.solve_bvp` on eq. (16) with full n×n matrices "
        "flattened into the state, finite-difference Jacobians (no `fun_jac`), the scenario's "
        "constant `[guess]` (the paper's for A, B, C; paper-b style for the grids: p at the "
        "nearest centre, λ = 0, Σ = 200 I, Λ = 0.1 everywhere) on the paper's mesh "
        f"({PAPER_NODES['paper-a']} points for A, {PAPER_NODES['paper-b']} for B and C, "
        f"{DEFAULT_NODES} for the grids), with fieldwatch's tolerance (1e-6) and mesh cap "
        "(50 000) so that both answers are equally accurate. Verified as fieldwatch's are: "
        "the evaluator's J within 1e-6 of its own, Σ ≻ 0.",
        f"- **{REF_B}**: CasADi `SX` (one `Function` mapped over the nodes, as CasADi's "
        "examples write it), states [p, vec Σ] and controls u at N + 1 nodes, "
        "trapezoidal defects and cost, h = 0.02 (h = 0.05 on paper-c), IPOPT defaults, "
        "started from the robot held at p0 with Σ integrated along it. Verified when IPOPT "
        "converges and the evaluator's J along its trajectory is within "
        f"{references.TRAPEZOID_COST_RTOL:g} of the NLP's (the transcription's own O(h²) error).",
        "- Time is measured inside a forked child around the call alone (imports excluded) and "
        "includes the check of the answer.",
        "",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS))
    parser.add_argument(
        "--methods",
        nargs="*",
        default=None,
        help="fieldwatch methods (default: all of fieldwatch.methods.solver_names(); none: the "
        "references alone)",
    )
    parser.add_argument("--no-references", action="store_true")
    parser.add_argument("--no-baselines", action="store_true")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--repeat-below", type=float, default=10.0, help="repeat only runs faster than this (s)"
    )
    parser.add_argument(
        "--budget", type=float, default=120.0, help="seconds per run not named in BUDGETS"
    )
    parser.add_argument(
        "--baseline-budget", type=float, default=300.0, help="seconds per baseline run"
    )
    parser.add_argument("--memory-gb", type=float, default=4.0, help="memory per run (0: none)")
    parser.add_argument(
        "--deadline", type=float, default=1500.0, help="seconds for the whole benchmark (25 min)"
    )
    parser.add_argument(
        "--baseline-scenarios",
        nargs="+",
        default=["paper-a", "paper-b", "paper-c"],
        choices=list(SCENARIOS),
        help="where to run the baselines (default the paper's cases)",
    )
    parser.add_argument(
        "--baseline-rtol",
        type=float,
        default=1e-9,
        help="evaluator tolerance for the baselines' J (default 1e-9; the evaluator's is 1e-11)",
    )
    parser.add_argument(
        "--baseline-reserve",
        type=float,
        default=100.0,
        help="seconds of the deadline kept for the baselines",
    )
    parser.add_argument("--out", default=str(HERE / "RESULTS.md"))
    parser.add_argument(
        "--from-json",
        metavar="FILE",
        help="only re-write the Markdown report from a RESULTS.json of an earlier run",
    )
    args = parser.parse_args(argv)
    if args.from_json:
        doc = json.loads(Path(args.from_json).read_text(encoding="utf-8"))
        fw = doc["settings"].get("fieldwatch_methods") or [
            m
            for m in solvers.solver_names()
            if any(m in r["runs"] for r in doc["results"].values())
        ]
        text = report(doc["results"], doc["settings"], doc["machine"], fw, doc.get("notes", []))
        Path(args.out).write_text(text, encoding="utf-8")
        print(f"wrote {args.out} from {args.from_json}")
        return 0

    started = time.perf_counter()
    MACHINE.update(machine())
    fw_methods = list(solvers.solver_names() if args.methods is None else args.methods)
    notes = []
    missing = [m for m in ("direct", "auto") if m not in solvers.solver_names()]
    if missing:
        notes.append(
            f"fieldwatch methods available in this run: {', '.join(solvers.solver_names())}. "
            f"{' and '.join(missing)} {'is' if len(missing) == 1 else 'are'} not yet wired into "
            "`fieldwatch.methods.solve`; re-run `python benchmarks/run.py` once "
            f"{'it is' if len(missing) == 1 else 'they are'} to add "
            f"{'its' if len(missing) == 1 else 'their'} rows."
        )

    def log(message: str) -> None:
        print(f"[{time.perf_counter() - started:7.1f} s] {message}", flush=True)

    deadline = Deadline(args.deadline)
    kw = {
        "repeats": args.repeats,
        "repeat_below": args.repeat_below,
        "memory_gb": args.memory_gb,
        "log": log,
        "deadline": deadline,
    }
    results: dict[str, Any] = {}
    names = [*fw_methods, *([] if args.no_references else [REF_A, REF_B])]
    jobs_left = len(args.scenarios) * len(names)
    baseline_jobs = 0 if args.no_baselines else len(args.baseline_scenarios) * len(BASELINES)
    reserve = args.baseline_reserve if baseline_jobs else 0.0

    def budget_now(planned: float, later: int, keep: float) -> float:
        """The planned budget, or what is left of the deadline after ``keep`` seconds and
        MIN_BUDGET for each of the ``later`` runs, when that is less."""
        return max(min(planned, deadline.left - keep - MIN_BUDGET * later), MIN_BUDGET)

    for sc in args.scenarios:  # the solvers and the references first, scenario by scenario
        ref = SCENARIOS[sc]
        n = load_scenario(ref).problem.n
        log(f"{sc} (n = {n})")
        runs: dict[str, Any] = {}
        for name in names:
            kind = "fieldwatch" if name in fw_methods else "reference"
            planned = BUDGETS.get(sc, {}).get(name) or Budget(args.budget, "")
            jobs_left -= 1
            b = budget_now(planned.seconds, jobs_left, reserve)
            job = (kind, name, ref, b, None, planned.time_limit)
            runs[name] = measure(job, reserve=reserve, planned=planned, **kw)
            if kind == "fieldwatch":  # the limit it was given, also when it was stopped
                limit = FIELDWATCH_LIMIT * runs[name]["budget"]
                runs[name].setdefault("time_limit", min(limit, planned.time_limit or limit))
        fw = [runs[m]["cost"] for m in fw_methods if runs[m]["outcome"] == "verified"]
        results[sc] = {"n": n, "runs": runs, "fieldwatch_best": min(fw) if fw else None}
        _write(args, results, fw_methods, notes, started)  # the table so far
    if baseline_jobs:  # then the baselines, where asked
        bkw = {**kw, "repeats": 1}
        for sc in args.baseline_scenarios:
            if sc not in results:
                results[sc] = {"n": load_scenario(SCENARIOS[sc]).problem.n, "runs": {}}
            log(f"{sc}: baselines")
            ref = SCENARIOS[sc]
            results[sc]["baselines"] = {}
            for bname in BASELINES:
                baseline_jobs -= 1
                b = budget_now(args.baseline_budget, baseline_jobs, 0.0)
                job = ("baseline", bname, ref, b, args.baseline_rtol)
                planned = Budget(args.baseline_budget, "")
                results[sc]["baselines"][bname] = measure(job, planned=planned, **bkw)
            _write(args, results, fw_methods, notes, started)
    log(f"done; wrote {args.out}")
    return 0


def _write(args, results, fw_methods, notes, started) -> None:
    argv = sys.argv[1:]
    settings = {
        "argv": (" " + " ".join(argv)) if argv else "",
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "elapsed": time.perf_counter() - started,
        "repeats": args.repeats,
        "repeat_below": args.repeat_below,
        "budget": args.budget,
        "deadline": args.deadline,
        "baseline_rtol": f"{args.baseline_rtol:.0e}".replace("e-0", "e-")
        if args.baseline_rtol is not None
        else "1e-11",
        "memory_gb": args.memory_gb,
    }
    info = MACHINE
    Path(args.out).write_text(report(results, settings, info, fw_methods, notes), encoding="utf-8")
    raw = Path(args.out).with_suffix(".json")
    settings["fieldwatch_methods"] = fw_methods
    doc = _finite({"settings": settings, "machine": info, "notes": notes, "results": results})
    raw.write_text(json.dumps(doc, indent=1, default=str) + "\n", encoding="utf-8")


def _finite(obj: Any) -> Any:
    """JSON-safe: non-finite floats become None."""
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


if __name__ == "__main__":
    sys.exit(main())
