"""``--method auto`` (the default): the gradient method for the basin, the indirect to polish.

0. where the problem is small, the baseline patrols ``BASELINE_STARTS``
   (:mod:`fieldwatch.methods.baselines`): their paths join the gradient method's
   starts, and the answer must be at or below their J (if one is cheaper, it
   is returned, labelled not verified);
0'. where the horizon is long (``duration ≥ LONG_HORIZON``) and a loop can be
   (one robot, running cost, two to ``POLISH_MAX_N`` bases, no constraints), the periodic
   loop of least average cost (:mod:`fieldwatch.methods.periodic_gradient`,
   at least ``TURNPIKE_MIN_LAPS`` laps in the horizon), flown from p0: a
   *turnpike* start. A long horizon's optimum is a short transient into that
   loop, the loop repeated, and a final leg. That structure is used first
   (:mod:`fieldwatch.methods.turnpike`): the problem on a horizon k laps shorter
   (the gradient method from the loop, then multiple shooting of (16)), the laps
   inserted back, and one shooting Newton over the whole horizon: a PMP-verified
   answer whose work grows linearly with the horizon (paper-c: 36 s on a busy 2-core
   machine at commit a07e235). Where
   that fails, the loop flown from p0 becomes one more start of stage 1, whose
   descent finds the two legs;
1. :func:`~fieldwatch.methods.gradient.solve_gradient`: L-BFGS on the
   controls with the exact adjoint gradient, from the plain starts, on grids
   refined until the evaluator's J settles. Its cost per step grows like n²
   (diagonal A), so it runs at any size, and every accepted step lowers J;
   its verification is first order (the gradient vanishes).
2. Where the problem has no constraints, is small (``n ≤ POLISH_MAX_N``) and its
   horizon short enough for solve_bvp's mesh (``duration ≤ POLISH_MAX_DURATION``),
   its answer starts :func:`~fieldwatch.methods.indirect.polish`, which
   solves the necessary conditions (16) to solve_bvp's tolerance: a
   PMP-verified answer (Hamiltonian constant, ``u = −λ``, ``u(tf) = 0``).

The polished answer is returned when it verifies and costs no more than the
gradient one (to 1e-6 relative); otherwise the gradient answer, saying why
and which verification it has. The chosen path and every candidate of both
stages are in the diagnostics.

A team of robots (``problem.m > 1``) is solved by the gradient method, polished
as above on the team's necessary conditions (docs/model.md) where it has no
constraints and ``n ≤ POLISH_MAX_N``; the baselines plan for one robot.
"""

from __future__ import annotations

import dataclasses

from ..budget import Budget
from ..model.problem import Problem
from ..model.trajectory import path_from_samples
from .contract import Method, Options, Status
from .result import Solution
from .verify import COST_RTOL, VERIFY_RTOL, Progress, Stopwatch, no_progress

#: the PMP polish runs up to this many bases: its BVP has n(n+1) + 4 unknowns per
#: mesh node and an n⁴ Jacobian block
POLISH_MAX_N = 10
#: the PMP polish runs on horizons up to this long (s): solve_bvp's mesh grows with the
#: horizon; on paper-c (200 s) it reached 113k nodes and 4 GB and did not converge
POLISH_MAX_DURATION = 60.0
#: a horizon at least this long (s) gets a turnpike start (the periodic loop from p0)
LONG_HORIZON = 60.0
#: ... when the loop fits this many times in the horizon at least
TURNPIKE_MIN_LAPS = 8
#: the turnpike polish may use at most this fraction of the time left when it starts
TURNPIKE_POLISH_SHARE = 0.5
#: the periodic stage may use at most this fraction of the time limit
TURNPIKE_TIME_SHARE = 0.25
#: the baseline patrols whose paths also start the gradient method, when the problem
#: is small enough for them to be cheap (n ≤ BASELINE_MAX_N, horizon ≤ BASELINE_MAX_DURATION)
BASELINE_STARTS = ("best-spot", "greedy", "random-loops", "loop")
BASELINE_MAX_N = 25
BASELINE_MAX_DURATION = 60.0
#: none starts after this fraction of the time limit, and a running one is stopped at twice
#: it (its screening grid has up to 20,000 steps on a stiff problem: seconds per baseline)
BASELINE_TIME_SHARE = 0.25
#: before a polish, the gradient method's refinement stops when J moves less than
#: this (the polish, not the grid, then gives the last digits)
TOL_BEFORE_POLISH = 1e-4


def polishable(problem: Problem) -> bool:
    """The indirect polish takes the problem: no constraints, ``n ≤ POLISH_MAX_N``, a
    horizon up to ``POLISH_MAX_DURATION``."""
    return (
        not problem.has_constraints
        and problem.n <= POLISH_MAX_N
        and problem.duration <= POLISH_MAX_DURATION
    )


def solve_auto(
    problem: Problem,
    *,
    tol: float = 1e-6,
    max_nodes: int | None = None,
    time_limit: float | Budget | None = None,
    progress: Progress | None = None,
    gradient_options: dict | None = None,
) -> Solution:
    """The gradient method for the basin, then the indirect method to polish it.

    Where the problem is small, the baseline patrols ``BASELINE_STARTS`` run
    first: their paths join the gradient method's starts, and an answer
    costlier than one of them gives way to it (returned not verified).

    Parameters
    ----------
    problem : Problem
    tol, max_nodes
        For the indirect polish (solve_bvp).
    time_limit : float or Budget, optional
        Seconds for both stages together (one :class:`~fieldwatch.budget.Budget`,
        shared): the gradient method gets all of it, the polish what is left (a
        running solve_bvp is stopped when it is up).
    progress : callable, optional
    gradient_options : dict, optional
        Keyword arguments for :func:`~fieldwatch.methods.gradient.solve_gradient`.

    Returns
    -------
    Solution
        ``method="auto"``; ``diagnostics["path"]`` says which stage's answer
        it is, ``diagnostics["gradient"]`` and ``diagnostics["polish"]`` hold
        both stages' records, ``diagnostics["baselines"]`` the baselines' J.
    """
    from . import gradient

    progress = progress or no_progress
    clock = Stopwatch()
    budget = Budget.of(time_limit)
    if problem.m > 1:
        return _team(problem, budget, progress, gradient_options, clock, tol, max_nodes)
    baselines = _baselines(problem, budget, progress)
    turnpike, turnpike_record, loop = _turnpike(problem, budget, progress)
    if loop is not None:
        seed = int((gradient_options or {}).get("seed") or 0)
        shot = _turnpike_polish(problem, loop, budget, progress, turnpike_record, clock, seed)
        if shot is not None:
            return shot
    progress("auto: the gradient method (L-BFGS, adjoint gradient) for the basin")
    options = dict(gradient_options or {})
    options.setdefault("time_limit", budget)
    options.setdefault(
        "extra_starts",
        [(f"baseline {b.method}", path_from_samples(b.t, b.p, b.u)) for b in baselines] + turnpike,
    )
    can_polish = polishable(problem)
    if can_polish:
        options.setdefault("tol", TOL_BEFORE_POLISH)
    first = gradient.solve_gradient(problem, progress=progress, **options)
    diagnostics: dict = {
        "gradient": _stage_record(first),
        "baselines": {b.method: b.cost for b in baselines},
        "turnpike": turnpike_record,
    }

    def finish(sol: Solution, path: str, message: str) -> Solution:
        diagnostics["path"] = path
        # the basin search's candidates, as every method lists them
        diagnostics["candidates"] = first.diagnostics.get("candidates", [])
        diagnostics["chosen"] = first.diagnostics.get("chosen")
        diagnostics["levels"] = first.diagnostics.get("levels", [])
        diagnostics["optima"] = first.diagnostics.get("optima", [])
        return dataclasses.replace(
            sol,
            method="auto",
            message=message,
            diagnostics=diagnostics,
            wall_time=clock.elapsed,
        )

    diagnostics["polish"] = None
    cheaper = [b for b in baselines if not b.cost >= first.cost]  # NaN J: any baseline
    if cheaper:  # a start descended to it, so only discretisation error or a cut can do this
        b = min(cheaper, key=lambda b: b.cost)
        return finish(
            dataclasses.replace(b, success=False, status=Status.NOT_VERIFIED),
            f"baseline {b.method} (cheaper than the gradient answer)",
            f"best found, optimality not verified: the baseline {b.method!r} (J = "
            f"{b.cost:.10g}) is cheaper than the gradient method's answer ({first.message})",
        )
    return _polish_stage(
        problem, first, budget, finish, diagnostics, tol=tol, max_nodes=max_nodes, progress=progress
    )


def _team(
    problem: Problem, budget: Budget, progress: Progress, options, clock, tol=1e-6, max_nodes=None
) -> Solution:
    """A team of robots: the gradient method (no baselines: they patrol for one robot), then,
    where the team has no constraints and ``n ≤ POLISH_MAX_N``, the indirect polish on the
    team's necessary conditions (docs/model.md), kept by the one-robot rule: when it
    verifies and costs no more than the gradient answer (to ``COST_RTOL``)."""
    from . import gradient

    can_polish = polishable(problem)
    progress(
        f"auto: a team of {problem.m} robots: the gradient method"
        + (", then the PMP polish" if can_polish else " (no PMP polish)")
    )
    options = dict(options or {})
    options.setdefault("time_limit", budget)
    if can_polish:
        options.setdefault("tol", TOL_BEFORE_POLISH)
    first = gradient.solve_gradient(problem, progress=progress, **options)
    diagnostics = dict(first.diagnostics)
    diagnostics.update(gradient=_stage_record(first), baselines={}, polish=None)
    team = f"a team of {problem.m} robots"

    def finish(sol: Solution, path: str, message: str) -> Solution:
        diagnostics["path"] = path
        return dataclasses.replace(
            sol, method="auto", message=message, diagnostics=diagnostics, wall_time=clock.elapsed
        )

    return _polish_stage(
        problem, first, budget, finish, diagnostics, tol=tol, max_nodes=max_nodes,
        progress=progress, team=team,
    )  # fmt: skip


def _polish_stage(
    problem: Problem,
    first: Solution,
    budget: Budget,
    finish,
    diagnostics: dict,
    *,
    tol: float,
    max_nodes: int | None,
    progress: Progress,
    team: str = "",
) -> Solution:
    """Stage 2 for one robot and a team alike: the indirect polish of the gradient answer
    ``first``, or why there is none (not re-costed, constraints, ``n > POLISH_MAX_N``, a
    horizon past ``POLISH_MAX_DURATION``, the time used up). The polished answer is kept
    when it verifies and costs no more than ``first`` (to ``COST_RTOL``). ``finish(sol,
    path, message)`` builds the result; ``team`` names a team in its path and messages."""
    from . import indirect

    tag = f"{team}, " if team else ""
    if not first.cost == first.cost:  # NaN: no re-costed trajectory to polish
        return finish(first, f"gradient ({tag}not re-costed)", first.message)
    if problem.has_constraints:
        why = (
            "the team's conditions are for the unconstrained problem (a separation is a "
            "state constraint)"
            if team
            else "eq. (16) is for the unconstrained problem"
        )
        return finish(
            first,
            f"gradient ({tag}constraints: no PMP polish)",
            f"{first.message}; not polished: {why}",
        )
    if problem.n > POLISH_MAX_N:
        return finish(
            first,
            f"gradient ({tag}n = {problem.n} > {POLISH_MAX_N}: no PMP polish)",
            f"{first.message}; not polished: n = {problem.n} bases is beyond the "
            f"indirect method's size (n ≤ {POLISH_MAX_N})",
        )
    if problem.duration > POLISH_MAX_DURATION:
        return finish(
            first,
            f"gradient ({tag}horizon {problem.duration:g} s > {POLISH_MAX_DURATION:g} s: "
            "no PMP polish)",
            f"{first.message}; not polished: a {problem.duration:g} s horizon is beyond the "
            f"indirect method's mesh (≤ {POLISH_MAX_DURATION:g} s)",
        )
    if budget.expired():
        return finish(
            first,
            f"gradient ({tag}time limit: no polish)",
            f"{first.message}; not polished: the time limit of {budget.limit:g} s was used up",
        )
    whose = "the team's" if team else "the"
    progress(f"auto: polishing {whose} gradient answer with the indirect method (solve_bvp)")
    polished = indirect.polish(
        problem, first, tol=tol, max_nodes=max_nodes, time_limit=budget, progress=progress
    )
    diagnostics["polish"] = _stage_record(polished)
    if polished.success and polished.cost <= first.cost * (1 + COST_RTOL):
        rel = abs(polished.cost - first.cost) / abs(first.cost)
        return finish(
            polished,
            "gradient -> indirect polish" + (f" ({team})" if team else ""),
            f"PMP-verified: gradient J = {first.cost:.10g} polished to J = "
            f"{polished.cost:.10g} ({rel:.1e} relative)",
        )
    if polished.success:
        why = f"the polish found a costlier point (J = {polished.cost:.10g})"
    elif polished.status is Status.TIME_LIMIT:
        why = f"the polish was stopped by the time limit of {budget.limit:g} s"
    else:
        why = "the polish did not converge"
    return finish(first, f"gradient ({tag}polish rejected)", f"{first.message}; {why}")


def _turnpike(
    problem: Problem, budget: Budget, progress: Progress
) -> tuple[list, dict | None, Solution | None]:
    """A long horizon's turnpike start: the loop of least average cost, flown from p0.

    Returns the start (``[(name, Trajectory)]``, empty when there is none), a
    record of the periodic stage (None where the horizon is short): its status,
    period T, average cost ρ, seconds and message, and the verified loop (or None).
    """
    from ..errors import InputError
    from .periodic import tiled_loop
    from .periodic_gradient import check_periodic_problem, solve_periodic_gradient

    if problem.duration < LONG_HORIZON:
        return [], None, None
    if problem.n > POLISH_MAX_N:  # its loop is polished by Newton on (16): full-space
        return (
            [],
            {
                "success": False,
                "message": f"no loop sought: n = {problem.n} bases is beyond the periodic "
                f"method's Newton polish (n ≤ {POLISH_MAX_N})",
            },
            None,
        )
    try:
        check_periodic_problem(problem)
    except InputError as exc:
        return [], {"success": False, "message": f"no loop sought: {exc}"}, None
    share = None if budget.limit is None else TURNPIKE_TIME_SHARE * budget.left()
    progress("auto: a long horizon: the periodic loop of least average cost (turnpike start)")
    clock = Stopwatch()
    loop = solve_periodic_gradient(
        problem,
        period_bounds=(problem.duration / 1000, problem.duration / TURNPIKE_MIN_LAPS),
        time_limit=share,
        progress=progress,
    )
    periodic = loop.diagnostics.get("periodic") or {}
    record = {
        "success": bool(loop.success),
        "message": loop.message,
        "period": periodic.get("period"),
        "average_cost": periodic.get("average_cost"),
        "parked": bool(periodic.get("parked", False)),
        "seconds": clock.elapsed,
    }
    if not loop.success or record["parked"]:
        progress(f"auto: no verified loop ({loop.message}); no turnpike start")
        return [], record, None
    T = float(record["period"])
    path = tiled_loop(loop.t, loop.p, loop.u, problem.t0, problem.tf, start=problem.p0)
    name = f"turnpike (loop T = {T:.4g} s, ρ = {record['average_cost']:.8g})"
    return [(name, path)], record, loop


def _turnpike_polish(
    problem: Problem,
    loop: Solution,
    budget: Budget,
    progress: Progress,
    record: dict,
    clock,
    seed: int = 0,
) -> Solution | None:
    """Stage 0'': the long horizon solved through its turnpike
    (:func:`~fieldwatch.methods.turnpike.solve_turnpike`: a short problem, the loop's laps
    inserted, multiple shooting of (16)), PMP-verified; None (and the reason in
    ``record["shooting"]``) when it fails, and the gradient method runs instead."""
    from .turnpike import solve_turnpike

    parked = (loop.verification or {}).get("parked_average_cost")
    if parked is not None and parked < record["average_cost"] * (1 - COST_RTOL):
        record["shooting"] = {
            "success": False,
            "message": "not tried: parking costs less per unit time than the loop, so the "
            "long horizon's turnpike is a parked robot, not the loop",
        }
        return None
    progress("auto: the turnpike: a short problem, the loop's laps inserted, multiple shooting")
    # under a time limit the turnpike gets half of what is left, so that a failure leaves
    # the fallback time to run
    share = budget if budget.limit is None else Budget.of(TURNPIKE_POLISH_SHARE * budget.left())
    sol = solve_turnpike(problem, loop, budget=share, progress=progress, seed=seed)
    record["shooting"] = {
        "success": bool(sol.success),
        "message": sol.message,
        "cost": sol.cost,
        "wall_time": sol.wall_time,
        **sol.diagnostics.get("turnpike", {}),
    }
    if not sol.success:
        progress(f"auto: {sol.message}; the gradient method over the whole horizon instead")
        return None
    diagnostics = {
        "path": "periodic loop -> turnpike -> multiple shooting",
        "turnpike": record,
        "gradient": None,
        "polish": _stage_record(sol),
        "baselines": {},
        "candidates": [],
    }
    return dataclasses.replace(
        sol,
        method="auto",
        message=(
            f"{sol.message}; through the turnpike of the loop T = {record['period']:.6g} s, "
            f"ρ = {record['average_cost']:.10g} (the least average cost found); other "
            "structures were not searched (method='gradient' searches from many starts)"
        ),
        diagnostics=diagnostics,
        wall_time=clock.elapsed,
    )


def _baselines(problem: Problem, budget: Budget, progress: Progress) -> list[Solution]:
    """The baseline patrols of ``BASELINE_STARTS`` that fit the problem and the time."""
    from .patrols import run_baseline

    if problem.n > BASELINE_MAX_N or problem.duration > BASELINE_MAX_DURATION:
        return []
    out = []
    stop = None if budget.limit is None else budget.start + 2 * BASELINE_TIME_SHARE * budget.limit
    for name in BASELINE_STARTS:
        if budget.limit is not None and budget.elapsed > BASELINE_TIME_SHARE * budget.limit:
            break
        progress(f"auto: baseline {name} (a start, and a bound the answer must meet)")
        try:
            out.append(run_baseline(problem, name, rtol=VERIFY_RTOL, deadline=stop))
        except (RuntimeError, ValueError) as exc:  # a baseline is a start, not a requirement
            progress(f"auto: baseline {name} failed ({type(exc).__name__}: {exc})")
    if problem.layout is not None:  # a site: a path through an obstacle is no bound
        for b in [b for b in out if b.status is Status.NOT_VERIFIED]:
            progress(f"auto: baseline {b.method} dropped ({b.message})")
        out = [b for b in out if b.status is not Status.NOT_VERIFIED]
    return out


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


def _run(problem: Problem, options: Options) -> Solution:
    return solve_auto(
        problem,
        tol=options.get("tol", 1e-6),
        max_nodes=options.max_nodes,
        time_limit=options.time_limit,
        progress=options.progress,
        gradient_options=None if options.seed is None else {"seed": options.seed},
    )


METHODS = {
    "auto": Method(
        name="auto",
        kind="solver",
        summary="the default: the gradient method from many starts, polished by the indirect",
        needs=("tol", "max_nodes", "time_limit", "progress", "seed"),
        run=_run,
        teams=True,
    )
}
