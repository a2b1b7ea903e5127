"""Baselines and solvers side by side on one scenario (``fieldwatch compare``).

Every row is one method's trajectory, costed by the same evaluator: every
method of :data:`fieldwatch.methods.REGISTRY`, the baselines first, the
solvers (through :func:`fieldwatch.app.solve.solve_scenario`) after.
A method that raises or returns ``success=False`` is a row too, with its
message; it never stops the comparison. A team's rows (``p0`` of m robots) are
the team baselines, each robot patrolling its own part of the domain
(:data:`fieldwatch.methods.baselines.TEAM_BASELINES`), and the solvers; the
methods that plan for one robot only are rows with their refusal.

A periodic scenario (``[horizon] kind = "periodic"``) compares *rates*: the
average cost per unit time ρ of a patrol flown forever (:func:`compare_loops`).
The periodic method's loop is one row; each baseline's patrol is flown as a
closed loop (its polygon at its best constant speed, from the steady Σ:
:func:`fieldwatch.methods.periodic.closed_loop_rate`), or parked (stay,
best-spot: ``tr(M Σ∞(p))``); the cheapest baseline row is the baselines' best
closed loop.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ..errors import InputError
from ..methods import REGISTRY, baseline_names
from ..methods.patrols import run_baseline
from ..methods.result import COST_KEYS, Solution
from .scenario import Scenario

Progress = Callable[[str], None]


def solver_methods() -> tuple[str, ...]:
    """The solver methods of the registry, default first."""
    return tuple(n for n in REGISTRY if REGISTRY.kind(n) == "solver")


def all_methods() -> list[str]:
    """Baseline names, then solver methods: the default rows of a comparison."""
    return [*baseline_names(), *solver_methods()]


@dataclass(frozen=True)
class Row:
    """One method's result in a comparison.

    Attributes
    ----------
    method : str
    kind : {"baseline", "solver"}
    success : bool
        The baseline was evaluated, or the solver returned a verified solution.
    message : str
    cost, control_cost, estimation_cost, terminal_cost : float
        NaN when the method failed.
    wall_time : float
        Seconds, measured around the call.
    relative : float
        ``J / J_best`` over the successful rows (NaN for failures).
    """

    method: str
    kind: str
    success: bool
    message: str
    cost: float
    control_cost: float
    estimation_cost: float
    terminal_cost: float
    wall_time: float
    relative: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        """JSON-able: non-finite numbers become None."""
        out: dict[str, Any] = {}
        for key, value in self.__dict__.items():
            if isinstance(value, float) and not math.isfinite(value):
                value = None
            out[key] = value
        return out


def _row(method: str, kind: str, sol: Solution | None, message: str, seconds: float) -> Row:
    if sol is None or not sol.success:
        nan = math.nan
        return Row(method, kind, False, message, nan, nan, nan, nan, seconds)
    parts = sol.parts()
    return Row(method, kind, True, sol.message, *(parts[k] for k in COST_KEYS), seconds)


def check_methods(methods: Sequence[str] | None) -> list[str]:
    """The methods to compare (default: all), each known.

    Raises
    ------
    InputError
        An unknown or repeated name.
    """
    known = all_methods()
    if methods is None:
        return known
    methods = list(methods)
    if not methods:
        raise InputError(f"methods must name at least one of {known}", param="methods")
    for m in methods:
        if m not in known:
            raise InputError(
                f"methods: unknown method {m!r} (known: {', '.join(known)})", param="methods"
            )
    dup = sorted({m for m in methods if methods.count(m) > 1})
    if dup:
        raise InputError(f"methods: {', '.join(dup)} named more than once", param="methods")
    return methods


def compare(
    scenario: Scenario,
    methods: Sequence[str] | None = None,
    *,
    time_limit: float | None = None,
    progress: Progress | None = None,
) -> list[Row]:
    """Run each method on the scenario; one :class:`Row` per method, in the order given.

    Parameters
    ----------
    scenario : Scenario
    methods : sequence of str, optional
        Baseline names and solver methods (default :func:`all_methods`).
    time_limit : float, optional
        Seconds for each solver method, passed to
        :func:`fieldwatch.methods.solve` as its ``time_limit`` (no new attempt
        is started after it; the best verified answer so far is returned).
        Baselines have no limit: each search's cost is bounded by design.
    progress : callable, optional
        Receives one line as each method finishes.

    Raises
    ------
    InputError
        An unknown or repeated method, or ``time_limit`` not > 0.
    """
    from .solve import solve_scenario as solve

    if time_limit is not None and not (
        isinstance(time_limit, (int, float)) and not isinstance(time_limit, bool) and time_limit > 0
    ):
        raise InputError(f"time_limit must be a number > 0; got {time_limit!r}", param="time_limit")
    progress = progress or (lambda message: None)
    if scenario.periodic is not None:
        return compare_loops(scenario, methods, time_limit=time_limit, progress=progress)
    rows = []
    for m in check_methods(methods):
        kind = "baseline" if m in baseline_names() else "solver"
        start = time.perf_counter()
        try:
            if kind == "baseline":  # by name: a team's baselines too (methods.baselines)
                sol = run_baseline(scenario.problem, m)
            else:
                sol = solve(scenario, method=m, time_limit=time_limit)
            message = sol.message
        except Exception as exc:  # a failure is a row, never the end of the comparison
            sol, message = None, f"{type(exc).__name__}: {exc}"
        row = _row(m, kind, sol, message, time.perf_counter() - start)
        rows.append(row)
        outcome = f"J = {row.cost:.10g}" if row.success else f"failed: {row.message}"
        progress(f"{m}: {outcome} ({row.wall_time:.1f} s)")
    return with_relative(rows)


#: the rows of a periodic scenario's comparison by default: the baselines that patrol a
#: closed loop or park, and the periodic method
LOOP_METHODS = ("stay", "best-spot", "loop", "lawnmower", "random-loops", "periodic")


def compare_loops(
    scenario: Scenario,
    methods: Sequence[str] | None = None,
    *,
    time_limit: float | None = None,
    progress: Progress | None = None,
) -> list[Row]:
    """A periodic scenario's comparison: each patrol's average cost per unit time ρ.

    A row's ``cost`` is ρ, ``control_cost`` and ``estimation_cost`` its parts (per
    unit time). A baseline is run on the scenario's finite horizon to find its
    patrol (polygon and speed, or spot), which is then flown forever; a baseline
    without a closed loop (greedy) is a row with that message.
    """
    from .solve import solve_scenario

    progress = progress or (lambda message: None)
    known = [*LOOP_METHODS, "greedy", "auto"]
    methods = list(LOOP_METHODS if methods is None else methods)
    for m in methods:
        if m not in known:
            raise InputError(
                f"methods: {m!r} is not compared on a periodic scenario (known: "
                f"{', '.join(known)})",
                param="methods",
            )
    pr = scenario.problem
    rows = []
    for m in methods:
        kind = "baseline" if m in baseline_names() else "solver"
        start = time.perf_counter()
        rate, message = None, ""
        try:
            if kind == "solver":
                sol = solve_scenario(scenario, method=m, time_limit=time_limit)
                if sol.success:
                    T = sol.diagnostics["periodic"]["period"]
                    rate = {
                        "average_cost": sol.cost / T,
                        "control_rate": sol.control_cost / T,
                        "estimation_rate": sol.estimation_cost / T,
                    }
                message = sol.message
            else:
                sol = run_baseline(pr, m)
                rate, message = _patrol_rate(pr, sol)
        except Exception as exc:  # a failure is a row, never the end of the comparison
            message = f"{type(exc).__name__}: {exc}"
        seconds = time.perf_counter() - start
        if rate is None:
            nan = math.nan
            row = Row(m, kind, False, message, nan, nan, nan, nan, seconds)
        else:
            row = Row(
                m, kind, True, message, rate["average_cost"], rate["control_rate"],
                rate["estimation_rate"], 0.0, seconds,
            )  # fmt: skip
        rows.append(row)
        outcome = f"ρ = {row.cost:.10g}" if row.success else f"failed: {row.message}"
        progress(f"{m}: {outcome} ({row.wall_time:.1f} s)")
    return with_relative(rows)


def _patrol_rate(problem, sol: Solution):
    """(rate dict or None, message) of a baseline's patrol flown forever."""
    import numpy as np

    from ..methods.baselines import Loop, loop_path
    from ..methods.periodic import closed_loop_rate
    from ..methods.periodic_gradient import parking_rate

    d = sol.diagnostics or {}
    speed = float(d.get("speed", 0.0) or 0.0)
    if "vertices" in d and speed > 0:
        vertices = np.asarray(d["vertices"], dtype=float)
        loop = Loop(vertices[0], vertices)
        T = loop.perimeter / speed
        lap = loop_path(problem.replace(t0=0.0, tf=T, p0=vertices[0]), loop, speed)
        rate = closed_loop_rate(problem, lap)
        if not rate["converged"]:
            return None, f"Σ did not settle in {rate['laps']} laps of its loop"
        return rate, (
            f"its loop ({len(vertices)} vertices, perimeter {loop.perimeter:.4g}) at speed "
            f"{speed:.4g}, period {T:.4g}, flown forever"
        )
    if d.get("vertices") is not None or sol.method in ("stay", "best-spot"):
        where = np.asarray(sol.p[-1], dtype=float)
        rho = parking_rate(problem, where)
        rate = {"average_cost": rho, "control_rate": 0.0, "estimation_rate": rho}
        return rate, f"parked at ({where[0]:.6g}, {where[1]:.6g}) forever"
    return None, f"{sol.method} is not a closed loop (no rate per unit time)"


def with_relative(rows: list[Row]) -> list[Row]:
    """The rows with ``relative = J / J_best`` filled in."""
    costs = [r.cost for r in rows if r.success]
    best = min(costs) if costs else math.nan
    out = []
    for r in rows:
        rel = r.cost / best if r.success and best != 0 else math.nan
        out.append(Row(**{**r.__dict__, "relative": rel}))
    return out


def best_row(rows: Sequence[Row]) -> Row | None:
    """The successful row of lowest J, or None."""
    ok = [r for r in rows if r.success]
    return min(ok, key=lambda r: r.cost) if ok else None


def format_table(scenario_name: str, rows: Sequence[Row], quantity: str = "J") -> str:
    """A plain-text table: J (or ``quantity``, e.g. ρ per unit time), its parts, wall time,
    relative to the best."""
    lines = [
        f"scenario {scenario_name}",
        f"  {'method':13s} {'kind':8s} {quantity:>14s} {'control':>12s} {'estimation':>14s} "
        f"{'terminal':>12s} {'time/s':>8s} {'vs best':>9s}",
    ]
    for r in rows:
        if r.success:
            rel = "best" if r.relative == 1.0 else f"{100 * (r.relative - 1):+.3f}%"
            lines.append(
                f"  {r.method:13s} {r.kind:8s} {r.cost:14.6f} {r.control_cost:12.6f} "
                f"{r.estimation_cost:14.6f} {r.terminal_cost:12.6f} {r.wall_time:8.1f} {rel:>9s}"
            )
        else:
            lines.append(
                f"  {r.method:13s} {r.kind:8s} {'failed':>14s} {'':12s} {'':14s} {'':12s} "
                f"{r.wall_time:8.1f} {'':9s}"
            )
    failed = [r for r in rows if not r.success]
    for r in failed:
        lines.append(f"  {r.method} failed: {r.message}")
    return "\n".join(lines)


def as_json(scenario_name: str, rows: Sequence[Row]) -> dict[str, Any]:
    """One JSON-able object: the scenario, the best method and every row."""
    best = best_row(rows)
    return {
        "scenario": scenario_name,
        "best": best.method if best is not None else None,
        "rows": [r.as_dict() for r in rows],
    }


def plot(scenario_name: str, rows: Sequence[Row], filename: str) -> None:
    """A bar chart of J (control and estimation parts stacked) and of J relative to the best.

    Baselines are grey and solvers blue in the right panel, the best green; failed
    methods get an empty, labelled slot. Uses Matplotlib's Agg backend.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r.method for r in rows]
    x = range(len(rows))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(max(8.0, 1.3 * len(rows) + 4), 4.2))
    try:
        bottom = [0.0] * len(rows)
        for key, label in (
            ("estimation_cost", "estimation"),
            ("terminal_cost", "terminal"),
            ("control_cost", "control"),
        ):
            vals = [getattr(r, key) if r.success else 0.0 for r in rows]
            if any(vals):
                ax1.bar(x, vals, bottom=bottom, label=label)
                bottom = [b + v for b, v in zip(bottom, vals, strict=True)]
        ax1.set_ylabel("J")
        ax1.legend(fontsize=8)
        rel = [100 * (r.relative - 1) if r.success else 0.0 for r in rows]
        colours = [
            "tab:green"
            if r.success and r.relative == 1.0
            else ("tab:blue" if r.kind == "solver" else "tab:gray")
            for r in rows
        ]
        ax2.bar(x, rel, color=colours)
        best = best_row(rows)
        if best is not None:
            ax2.annotate(
                "best",
                (names.index(best.method), 0),
                ha="center",
                va="bottom",
                fontsize=8,
                color="tab:green",
            )
        ax2.set_ylabel("J above the best (%)")
        for ax in (ax1, ax2):
            ax.set_xticks(list(x), names, rotation=35, ha="right", fontsize=8)
        for i, r in enumerate(rows):
            if not r.success:
                for ax in (ax1, ax2):
                    ax.annotate("failed", (i, 0), ha="center", va="bottom", fontsize=8, color="red")
        fig.suptitle(f"{scenario_name}: baselines and solvers")
        fig.tight_layout()
        fig.savefig(filename, dpi=120)
    finally:
        plt.close(fig)
