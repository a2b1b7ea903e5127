"""``fieldwatch team-size``: how many robots does a site need?

The scenario is solved for teams of ``m = 1 … M`` robots (the gradient method,
``docs/model.md``, "A team of m robots"), and ``J`` is reported against ``m``,
split into its estimation and control parts, with the marginal benefit of each
robot added, ``J(m − 1) − J(m)``.

Where the robots start (``starts``):

- ``"spread"`` (default): spread over the site, each at the weighted centroid of
  its part of the points that matter
  (:func:`fieldwatch.methods.starts.spread_points`), so that ``J`` measures what
  ``m`` robots keep estimated, not how far they travel first;
- ``"depot"``: all from the scenario's (first) start, ``m`` abreast along x, at
  ``max(1.5 min_separation, 1 % of the domain's diagonal)`` from each other (the
  row clipped into the domain).

Every team has the scenario's noise, weight and speed limit for each robot
(a scenario with per-robot lists is refused: the lists fit one team size).
"""

from __future__ import annotations

import csv
import os
import time
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..errors import invalid
from ..methods import Progress, accepted, get_method
from ..methods.starts import spread_points
from ..model.problem import Problem
from .scenario import Scenario

STARTS = ("spread", "depot")
#: at most this many robots
MAX_ROBOTS = 20
#: columns of team_size.csv
COLUMNS = ("robots", "cost", "estimation_cost", "control_cost", "terminal_cost",
           "marginal_benefit", "verified", "seconds")


@dataclass(frozen=True)
class TeamSizeRow:
    """One team size: its J and parts, the benefit of its last robot, how the solve went."""

    robots: int
    cost: float
    estimation_cost: float
    control_cost: float
    terminal_cost: float
    marginal_benefit: float
    verified: bool
    seconds: float
    message: str
    p0: list

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in COLUMNS}


def _single_value(problem: Problem, key: str) -> Any:
    value = getattr(problem, key)
    if value is None or np.ndim(value) == 0:
        return value
    raise invalid(
        key,
        f"is given per robot ({np.asarray(value).tolist()}); team-size varies the team's size, "
        "so it needs one value for every robot",
    )


def team_starts(problem: Problem, m: int, starts: str = "spread") -> np.ndarray:
    """Where ``m`` robots start, shape (m, 2) (see the module docstring)."""
    if starts not in STARTS:
        raise invalid("starts", f"must be one of {list(STARTS)}; got {starts!r}")
    if starts == "spread":
        return spread_points(problem, m)
    gap = max(1.5 * (problem.min_separation or 0.0), 0.01 * problem.domain.size)
    first = problem.P0[0]
    lo, hi = problem.domain.bounds[:, 0], problem.domain.bounds[:, 1]
    x = first[0] + gap * (np.arange(m) - (m - 1) / 2)
    shift = max(lo[0] - x.min(), 0.0) - max(x.max() - hi[0], 0.0)
    return np.column_stack([x + shift, np.full(m, first[1])])


def team_problem(problem: Problem, m: int, starts: str = "spread") -> Problem:
    """The scenario's problem for a team of ``m`` robots."""
    P0 = team_starts(problem, m, starts)
    return problem.replace(
        p0=P0[0] if m == 1 else P0,
        R=_single_value(problem, "R"),
        control_weight=_single_value(problem, "control_weight"),
        u_max=_single_value(problem, "u_max"),
        name=f"{problem.name}-{m}-robot{'s' * (m > 1)}",
    )


def team_size(
    scenario: Scenario,
    max_robots: int = 6,
    *,
    starts: str = "spread",
    method: str = "gradient",
    time_limit: float | None = None,
    progress: Progress | None = None,
) -> list[TeamSizeRow]:
    """Solve the scenario for ``m = 1 … max_robots`` robots; one row per team size.

    Parameters
    ----------
    scenario : Scenario
    max_robots : int
        ``M``, 1 to ``MAX_ROBOTS``.
    starts : {"spread", "depot"}
    method : str
        A solver that takes teams (:meth:`~fieldwatch.methods.Method.accepts`; auto
        polishes ``m = 1`` with the indirect method).
    time_limit : float, optional
        Seconds for each team size.
    progress : callable, optional

    Raises
    ------
    InputError
        ``max_robots`` not a whole number in 1..``MAX_ROBOTS``, an unknown ``starts``,
        a method that does not take teams, per-robot lists in the scenario.
    """
    if isinstance(max_robots, bool) or not isinstance(max_robots, (int, np.integer)) or not (
        1 <= max_robots <= MAX_ROBOTS
    ):
        raise invalid("max_robots", f"must be a whole number 1 to {MAX_ROBOTS}; got {max_robots!r}")
    if scenario.periodic is not None:
        raise invalid("scenario", "is periodic; team-size solves finite horizons")
    say = progress or (lambda line: None)
    chosen = get_method(method)
    problems = [team_problem(scenario.problem, m, starts) for m in range(1, max_robots + 1)]
    if chosen.kind != "solver":
        raise invalid("method", f"must be a solver; {method!r} is a {chosen.kind} method")
    for pr in problems:  # every team size, before any work
        accepted(pr, method)
    rows: list[TeamSizeRow] = []
    for pr in problems:
        say(f"team-size: {pr.m} robot{'s' * (pr.m > 1)} from {np.round(pr.P0, 3).tolist()}")
        start = time.perf_counter()
        sol = chosen.solve(pr, time_limit=time_limit, progress=progress)
        previous = rows[-1].cost if rows else float("nan")
        rows.append(TeamSizeRow(
            robots=pr.m,
            cost=sol.cost,
            estimation_cost=sol.estimation_cost,
            control_cost=sol.control_cost,
            terminal_cost=sol.terminal_cost,
            marginal_benefit=previous - sol.cost,
            verified=bool(sol.success),
            seconds=time.perf_counter() - start,
            message=sol.message,
            p0=pr.P0.tolist(),
        ))
    return rows


def table_lines(name: str, rows: list[TeamSizeRow]) -> list[str]:
    """The table ``fieldwatch team-size`` prints."""
    out = [
        f"{name}: J against the number of robots (the gradient method)",
        f"  {'robots':>6}  {'J':>14}  {'estimation':>14}  {'control':>10}  "
        f"{'benefit of the last':>19}  verified",
    ]
    for r in rows:
        gain = "" if r.robots == 1 else f"{r.marginal_benefit:.6g}"
        if r.robots > 1 and np.isfinite(r.marginal_benefit) and rows[0].cost:
            gain += f" ({100 * r.marginal_benefit / rows[0].cost:.2f} %)"
        out.append(
            f"  {r.robots:>6}  {r.cost:>14.8g}  {r.estimation_cost + r.terminal_cost:>14.8g}  "
            f"{r.control_cost:>10.5g}  {gain:>19}  {'yes' if r.verified else 'NO'}"
        )
    return out


def write_table(path: str | os.PathLike, rows: list[TeamSizeRow]) -> None:
    """``team_size.csv``: one row per team size (``COLUMNS``)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([repr(v) if isinstance(v, float) else v for v in r.as_dict().values()])


def plot_team_size(name: str, rows: list[TeamSizeRow]):
    """J against m, stacked estimation + control, and each robot's marginal benefit."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 4.0), layout="constrained")
    ax, bx = fig.subplots(1, 2)
    m = np.array([r.robots for r in rows])
    est = np.array([r.estimation_cost + r.terminal_cost for r in rows])
    ctl = np.array([r.control_cost for r in rows])
    ax.bar(m, est, color="C0", label="estimation", gid="estimation")
    ax.bar(m, ctl, bottom=est, color="C1", label="control", gid="control")
    for r in rows:
        ax.text(r.robots, r.cost, f"{r.cost:.5g}" + ("" if r.verified else " (not verified)"),
                ha="center", va="bottom", fontsize="small")
    ax.set_xlabel("robots m")
    ax.set_ylabel("J")
    ax.set_xticks(m)
    ax.set_ylim(0, 1.12 * max(r.cost for r in rows))
    ax.legend(loc="lower left")
    ax.set_title("J = estimation + control", fontsize="medium")
    gain = np.array([r.marginal_benefit for r in rows[1:]])
    if gain.size:
        bx.bar(m[1:], gain, color="C2", gid="benefit")
        bx.axhline(0.0, color="k", lw=0.8)
        bx.set_xticks(m[1:])
    else:
        bx.text(0.5, 0.5, "one robot only", ha="center", va="center", transform=bx.transAxes)
    bx.set_xlabel("robots m")
    bx.set_ylabel("J(m − 1) − J(m)")
    bx.set_title("benefit of the m-th robot", fontsize="medium")
    fig.suptitle(f"{name}: how many robots?")
    return fig


def write_team_size(out_dir: str | os.PathLike, name: str, rows: list[TeamSizeRow]) -> list:
    """``team_size.csv`` and ``team_size.png`` in ``out_dir``; their paths."""
    out = FilePath(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise invalid("out", f"cannot create {str(out)!r}: {exc}") from None
    table, picture = out / "team_size.csv", out / "team_size.png"
    write_table(table, rows)
    plot_team_size(name, rows).savefig(picture, dpi=100)
    return [table, picture]
