"""``--method auto``: the direct solver finds the basin, the indirect solver polishes it.

1. :func:`~fieldwatch.solvers.direct.solve_direct` from several plain starts,
   keeping the lowest verified cost (IPOPT needs no costate guess and is not
   lost by a poor one);
2. where the problem has no active constraints, the direct answer (with its
   costates from IPOPT's multipliers, and alternatively with costates swept
   anew) starts :func:`~fieldwatch.solvers.indirect.polish`, which solves the
   necessary conditions (16) to solve_bvp's tolerance: a PMP-verified answer
   (Hamiltonian constant, ``u = −λ``, ``u(tf) = 0``).

The polished answer is returned when it verifies and costs no more than the
direct one (to 1e-6 relative); otherwise the direct answer, saying why. The
chosen path and every candidate of both stages are in the diagnostics.
"""

from __future__ import annotations

import dataclasses

from ..budget import Budget
from ..problem import Problem
from ..solution import Solution
from .common import COST_RTOL, STATUS_TIME_LIMIT, Progress, Stopwatch, no_progress


def solve_auto(
    problem: Problem,
    *,
    tol: float = 1e-6,
    max_nodes: int | None = None,
    time_limit: float | Budget | None = None,
    progress: Progress | None = None,
    direct_options: dict | None = None,
) -> Solution:
    """Direct collocation for the basin, then the indirect method to polish it.

    Parameters
    ----------
    problem : Problem
    tol, max_nodes
        For the indirect polish (solve_bvp).
    time_limit : float or Budget, optional
        Seconds for both stages together (one :class:`~fieldwatch.budget.Budget`,
        shared): the direct solver gets all of it, the polish what is left (a
        running solve_bvp is stopped when it is up). The direct answer is
        returned, verified, when no time is left to polish.
    progress : callable, optional
    direct_options : dict, optional
        Keyword arguments for :func:`~fieldwatch.solvers.direct.solve_direct`.

    Returns
    -------
    Solution
        ``method="auto"``; ``diagnostics["path"]`` says which stage's answer
        it is, ``diagnostics["direct"]`` and ``diagnostics["polish"]`` hold
        both stages' records.
    """
    from .direct import solve_direct
    from .indirect import polish

    progress = progress or no_progress
    clock = Stopwatch()
    budget = Budget.of(time_limit)
    progress("auto: direct collocation (IPOPT) for the basin")
    options = dict(direct_options or {})
    options.setdefault("time_limit", budget)
    direct = solve_direct(problem, progress=progress, **options)
    diagnostics: dict = {"direct": _stage_record(direct)}

    def finish(sol: Solution, path: str, message: str) -> Solution:
        diagnostics["path"] = path
        # the basin search's candidates, as every method lists them
        diagnostics["candidates"] = direct.diagnostics.get("candidates", [])
        diagnostics["chosen"] = direct.diagnostics.get("chosen")
        return dataclasses.replace(
            sol,
            method="auto",
            message=message,
            diagnostics=diagnostics,
            wall_time=clock.elapsed,
        )

    if not direct.success:
        diagnostics["polish"] = None
        return finish(direct, "direct (failed)", f"direct solver failed: {direct.message}")
    if problem.has_constraints:
        diagnostics["polish"] = None
        return finish(
            direct,
            "direct (constraints: no PMP polish)",
            f"{direct.message}; not polished: eq. (16) is for the unconstrained problem",
        )
    if budget.expired():
        diagnostics["polish"] = None
        return finish(
            direct,
            "direct (time limit: no polish)",
            f"{direct.message}; not polished: the time limit of {budget.limit:g} s was used up",
        )
    progress("auto: polishing the direct answer with the indirect method (solve_bvp)")
    polished = polish(
        problem, direct, tol=tol, max_nodes=max_nodes, time_limit=budget, progress=progress
    )
    diagnostics["polish"] = _stage_record(polished)
    if polished.success and polished.cost <= direct.cost * (1 + COST_RTOL):
        rel = abs(polished.cost - direct.cost) / abs(direct.cost)
        return finish(
            polished,
            "direct -> indirect polish",
            f"PMP-verified: direct J = {direct.cost:.10g} polished to J = "
            f"{polished.cost:.10g} ({rel:.1e} relative)",
        )
    if polished.success:
        why = f"the polish found a costlier point (J = {polished.cost:.10g})"
    elif polished.status == STATUS_TIME_LIMIT:
        why = f"the polish was stopped by the time limit of {budget.limit:g} s"
    else:
        why = "the polish did not converge"
    return finish(direct, "direct (polish rejected)", f"{direct.message}; {why}")


def _stage_record(sol: Solution) -> dict:
    return {
        "method": sol.method,
        "success": bool(sol.success),
        "message": sol.message,
        "cost": sol.cost,
        "wall_time": sol.wall_time,
        "verification": sol.verification,
        "candidates": sol.diagnostics.get("candidates", []),
    }
