"""A scenario solved with its own ``[solver]`` and ``[guess]`` settings."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .. import interrupts
from ..budget import Budget
from ..errors import InputError
from ..methods import REGISTRY, Progress, Solution, accepted
from ..methods.contract import Options, Status
from ..methods.second_order import with_second_order
from ..methods.verify import no_progress
from ..model.problem import Problem
from .scenario import Scenario

#: a returned quantity may exceed its bound by this fraction (round-off), no more
BOUND_RTOL = 1e-6
#: under a time limit the method gets all but this share of it; the second-order check
#: (methods/second_order) and a saddle's escape have the rest
SECOND_ORDER_SHARE = 0.1


def solve_scenario(
    scenario: Scenario,
    *,
    method: str = "auto",
    tol: float | None = None,
    max_nodes: int | None = None,
    time_limit: float | Budget | None = None,
    verbose: bool = False,
    progress: Progress | None = None,
    seed: int | None = None,
) -> Solution:
    """Solve a scenario with the named method (:data:`fieldwatch.methods.REGISTRY`).

    Arguments given here override the scenario's ``[solver]`` settings
    (``tol``, ``max_nodes``, ``initial_nodes``); the scenario's ``[guess]``
    goes to the methods that take one. A periodic scenario (``[horizon] kind =
    "periodic"``) is solved by the ``periodic`` method (what ``"auto"`` picks
    there), with its period bounds. ``time_limit`` (seconds, or a
    :class:`~fieldwatch.budget.Budget`) bounds everything from here on:
    building, solving and verifying return within it plus its ``slack``.
    ``seed`` seeds a method's random starts.

    Every answer that is verified to first order gets its second-order check
    (:func:`~fieldwatch.methods.second_order.with_second_order`:
    ``verification["second_order"]``, a saddle escaped), then every answer is checked
    against every bound the scenario sets
    (:func:`bound_failures`) before it is returned, so before anything is
    written: a verified answer that breaks one is returned not verified, the
    bound named.

    Raises
    ------
    InputError
        Unknown method, or a setting out of range (before any work); a
        finite-horizon method asked to solve a periodic scenario, or a team's.
    """
    extra: dict = {}
    if scenario.periodic is not None:
        if scenario.problem.m > 1:  # once, with the reason: no method plans a team's loop
            raise InputError(
                f"a periodic scenario is one robot's loop; p0 holds {scenario.problem.m} "
                "robots. Give one robot's p0, or a finite horizon (tf) for the team",
                param="p0",
            )
        if method == "auto":
            method = "periodic"
        if method in REGISTRY and REGISTRY.kind(method) != "periodic":
            raise InputError(
                f"a periodic scenario is solved by method 'periodic' (or 'auto'); got {method!r}",
                param="method",
            )
        extra["period_bounds"] = scenario.period_bounds
    chosen = accepted(scenario.problem, method)
    settings = dict(scenario.solver)
    if tol is not None:
        settings["tol"] = tol
    if max_nodes is not None:
        settings["max_nodes"] = max_nodes
    if seed is not None:
        extra["seed"] = seed
    if not isinstance(time_limit, Budget):
        Options(time_limit=time_limit)  # refused here as the method would: InputError
    budget = Budget.of(time_limit)  # one clock for the method and its second-order check
    # the method stops SECOND_ORDER_SHARE of the limit early: the check's time
    method_budget = budget
    if budget.limit is not None:
        method_budget = Budget((1 - SECOND_ORDER_SHARE) * budget.limit, budget.start)
    solution = chosen.solve(
        scenario.problem,
        guess=scenario.guess,
        tol=settings.get("tol"),
        max_nodes=settings.get("max_nodes"),
        initial_nodes=settings.get("initial_nodes"),
        time_limit=method_budget,
        verbose=verbose,
        progress=progress,
        **extra,
    )
    interrupts.check()  # a signal native code swallowed ends the solve here, not later
    solution = with_second_order(
        scenario.problem, solution, kind=chosen.kind, escape=chosen.name == "auto",
        period_bounds=scenario.period_bounds,
        budget=budget, progress=progress or no_progress,
    )  # fmt: skip
    interrupts.check()
    return within_bounds(scenario.problem, solution, scenario.period_bounds)


def bound_failures(
    problem: Problem,
    solution: Solution,
    period_bounds: tuple[float, float] | None = None,
    rtol: float = BOUND_RTOL,
) -> list[str]:
    """Each bound the scenario sets that the returned trajectory breaks, one line each.

    The period (``diagnostics["periodic"]["period"]`` and the lap's span ``t[-1] − t[0]``)
    within ``period_bounds``; else the horizon ``[t0, tf]``; every sample's speed within
    ``u_max`` (per robot); with ``stay_in_domain``, every sample inside the domain;
    with ``min_separation``, every pair of robots that far apart at every sample.
    """
    t = np.asarray(solution.t, dtype=float)
    if t.size < 2:
        return []
    out = []
    if period_bounds is not None:
        lo, hi = period_bounds
        per = (solution.diagnostics or {}).get("periodic") or {}
        for what, T in (("period", per.get("period")), ("lap", float(t[-1] - t[0]))):
            if T is not None and not lo * (1 - rtol) <= float(T) <= hi * (1 + rtol):
                out.append(f"the {what} T = {float(T):.6g} lies outside [period_min, period_max]"
                           f" = [{lo:g}, {hi:g}]")  # fmt: skip
    else:
        span = max(abs(problem.tf - problem.t0), 1.0)
        if abs(t[0] - problem.t0) > rtol * span or abs(t[-1] - problem.tf) > rtol * span:
            out.append(f"the trajectory spans [{t[0]:.6g}, {t[-1]:.6g}], not the horizon "
                       f"[t0, tf] = [{problem.t0:g}, {problem.tf:g}]")  # fmt: skip
    m = problem.m
    p = np.asarray(solution.p, dtype=float).reshape(t.size, m, 2)
    u = np.asarray(solution.u, dtype=float).reshape(t.size, m, 2)
    limits = problem.speed_limits
    if limits is not None:
        speed = np.linalg.norm(u, axis=2).max(axis=0)
        for j in np.nonzero(speed > limits * (1 + rtol))[0]:
            who = "the robot" if m == 1 else f"robot {j + 1}"
            out.append(f"{who} reaches speed {speed[j]:.6g} > u_max = {limits[j]:g}")
    if problem.stay_in_domain:
        tol = rtol * problem.domain.size
        outside = ~problem.domain.contains(p.reshape(-1, 2), tol=tol)
        if outside.any():
            out.append(f"{int(outside.sum())} samples of the path lie outside the domain")
    if problem.min_separation is not None and m > 1:
        i, j = np.triu_indices(m, 1)
        least = float(np.linalg.norm(p[:, i] - p[:, j], axis=2).min())
        if least < problem.min_separation * (1 - rtol):
            out.append(f"two robots come {least:.6g} apart, closer than min_separation = "
                       f"{problem.min_separation:g}")  # fmt: skip
    return out


def within_bounds(
    problem: Problem, solution: Solution, period_bounds: tuple[float, float] | None = None
) -> Solution:
    """``solution``, or, where it breaks a bound (:func:`bound_failures`), the same answer
    not verified, its message naming the bound: never an out-of-bounds answer as verified."""
    failures = bound_failures(problem, solution, period_bounds)
    if not failures:
        return solution
    verification = {**solution.verification, "bound_failures": failures}
    status = Status.NOT_VERIFIED if solution.success else solution.status
    return replace(
        solution,
        success=False,
        status=status,
        message="not verified: " + "; ".join(failures) + f" (the method said: {solution.message})",
        verification=verification,
    )
