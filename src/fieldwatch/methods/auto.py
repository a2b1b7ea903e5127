"""``--method auto`` (the default): a list of stages, each deciding whether it applies.

auto is :data:`STAGES`, run in order on one shared record of the solve (:class:`_Solve`),
with every threshold in one :class:`Policy` (:data:`POLICY`). A stage either applies
(``applies(solve)`` returns None) and runs, or is skipped with its reason, which
``diagnostics["stages"]`` lists. A stage that settles the answer ends the list.

1. **baselines** (one robot, ``n ≤ baseline_max_n``, a horizon up to
   ``baseline_max_duration``): the patrols ``baseline_starts``
   (:mod:`fieldwatch.methods.baselines`). Their paths join the gradient method's starts,
   and the answer must be at or below their J. None starts after ``baseline_time_share``
   of the time limit, and a running one is stopped at twice that.
2. **periodic loop** (one robot, a horizon of ``long_horizon`` or more): the loop of least
   average cost (:mod:`fieldwatch.methods.periodic_gradient`) that fits at least
   ``turnpike_min_laps`` times in the horizon, within ``turnpike_time_share`` of the time.
   A long horizon's optimum is a short transient into that loop, the loop repeated, and a
   final leg.
3. **turnpike** (a verified loop that parking does not beat): that structure used first
   (:mod:`fieldwatch.methods.turnpike`): the problem on a horizon k laps shorter, the laps
   inserted back, one shooting Newton over the whole horizon; a PMP-verified answer whose
   work grows linearly with the horizon. It gets ``turnpike_polish_share`` of the time
   left. Where it fails, the loop flown from p0 is one more start of the gradient method,
   whose descent finds the two legs.
4. **gradient**: :func:`~fieldwatch.methods.gradient.solve_gradient`, L-BFGS on the
   controls with the exact adjoint gradient, from the start library and the starts above,
   on grids refined until the evaluator's J settles (to ``tol_before_polish`` where a
   polish follows). Its verification is first order.
5. **baseline bound**: a baseline cheaper than the gradient answer is returned instead,
   labelled not verified (a start descended to it, so only discretisation error or a cut
   can do this).
6. **polish**: where the problem has no constraints, ``n ≤ polish_max_n`` and a horizon up
   to ``polish_max_duration`` (:meth:`Policy.polish_refusal`), the gradient answer starts
   :func:`~fieldwatch.methods.indirect.polish`, which solves the necessary conditions (16)
   to solve_bvp's tolerance. It is kept when it verifies and costs no more than the
   gradient answer (to ``COST_RTOL``); otherwise the gradient answer, saying why.

A team of robots (``problem.m > 1``) runs the same list: the baselines, the loop and the
turnpike plan for one robot and are skipped, and the polish solves the team's necessary
conditions (docs/model.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..budget import Budget
from ..model.problem import Problem
from ..model.trajectory import path_from_samples
from .contract import Method, Options, Status
from .result import Solution
from .verify import COST_RTOL, VERIFY_RTOL, Progress, Stopwatch, no_progress


@dataclass(frozen=True)
class Policy:
    """Every threshold auto decides by.

    Attributes
    ----------
    polish_max_n : int
        The PMP polish runs up to this many bases: its BVP has n(n+1) + 4 unknowns per mesh
        node and an n⁴ Jacobian block.
    polish_max_duration : float
        ... on horizons up to this long (s): solve_bvp's mesh grows with the horizon; on
        paper-c (200 s) it reached 113k nodes and 4 GB and did not converge.
    long_horizon : float
        A horizon at least this long (s) gets the periodic loop and the turnpike ...
    turnpike_min_laps : int
        ... when the loop fits this many times in the horizon at least.
    turnpike_polish_share : float
        The turnpike may use at most this fraction of the time left when it starts.
    turnpike_time_share : float
        The periodic loop may use at most this fraction of the time limit.
    baseline_starts : tuple of str
        The baseline patrols whose paths also start the gradient method ...
    baseline_max_n, baseline_max_duration : int, float
        ... where the problem is small enough for them to be cheap.
    baseline_time_share : float
        None starts after this fraction of the time limit, and a running one is stopped
        at twice it (its screening grid has up to 20,000 steps on a stiff problem).
    tol_before_polish : float
        Before a polish, the gradient method's refinement stops when J moves less than
        this (the polish, not the grid, then gives the last digits).
    """

    polish_max_n: int = 10
    polish_max_duration: float = 60.0
    long_horizon: float = 60.0
    turnpike_min_laps: int = 8
    turnpike_polish_share: float = 0.5
    turnpike_time_share: float = 0.25
    baseline_starts: tuple[str, ...] = ("best-spot", "greedy", "random-loops", "loop")
    baseline_max_n: int = 25
    baseline_max_duration: float = 60.0
    baseline_time_share: float = 0.25
    tol_before_polish: float = 1e-4

    def polish_refusal(self, problem: Problem, team: str = "") -> tuple[str, str] | None:
        """Why the indirect polish does not take ``problem``: ``(path, reason)`` for the
        diagnostics and the message; None where it does."""
        tag = f"{team}, " if team else ""
        if problem.has_constraints:
            why = (
                "the team's conditions are for the unconstrained problem (a separation is a "
                "state constraint)"
                if team
                else "eq. (16) is for the unconstrained problem"
            )
            return f"gradient ({tag}constraints: no PMP polish)", why
        if problem.n > self.polish_max_n:
            return (
                f"gradient ({tag}n = {problem.n} > {self.polish_max_n}: no PMP polish)",
                f"n = {problem.n} bases is beyond the indirect method's size "
                f"(n ≤ {self.polish_max_n})",
            )
        if problem.duration > self.polish_max_duration:
            return (
                f"gradient ({tag}horizon {problem.duration:g} s > "
                f"{self.polish_max_duration:g} s: no PMP polish)",
                f"a {problem.duration:g} s horizon is beyond the indirect method's mesh "
                f"(≤ {self.polish_max_duration:g} s)",
            )
        return None


#: auto's thresholds
POLICY = Policy()


def polishable(problem: Problem, policy: Policy | None = None) -> bool:
    """The indirect polish takes the problem (:meth:`Policy.polish_refusal`)."""
    return (policy or POLICY).polish_refusal(problem) is None


# --------------------------------------------------------------------------- the solve


@dataclass
class _Solve:
    """What the stages share: the problem and its settings, and what each stage found."""

    problem: Problem
    policy: Policy
    budget: Budget
    progress: Progress
    clock: Stopwatch
    tol: float
    max_nodes: int | None
    gradient_options: dict
    baselines: list[Solution] = field(default_factory=list)
    turnpike_starts: list = field(default_factory=list)
    turnpike_record: dict | None = None
    loop: Solution | None = None
    first: Solution | None = None
    diagnostics: dict[str, Any] = field(default_factory=dict)
    answer: Solution | None = None

    @property
    def team(self) -> str:
        """A team's name in paths and messages ("" for one robot)."""
        return f"a team of {self.problem.m} robots" if self.problem.m > 1 else ""

    def finish(self, sol: Solution, path: str, message: str) -> None:
        """The answer: ``sol`` as auto's, with the path taken and the diagnostics."""
        self.diagnostics["path"] = path
        self.answer = dataclasses.replace(sol, method="auto", message=message,
                                          diagnostics=self.diagnostics,
                                          wall_time=self.clock.elapsed)  # fmt: skip


@dataclass(frozen=True)
class Stage:
    """One step of auto: ``applies(solve)`` is None where it runs, else why it does not;
    ``run(solve)`` may settle the answer (``solve.finish``), which ends the list."""

    name: str
    applies: Callable[[_Solve], str | None]
    run: Callable[[_Solve], None]


def solve_auto(
    problem: Problem,
    *,
    tol: float = 1e-6,
    max_nodes: int | None = None,
    time_limit: float | Budget | None = None,
    progress: Progress | None = None,
    gradient_options: dict | None = None,
    policy: Policy | None = None,
) -> Solution:
    """Run :data:`STAGES` on ``problem`` (module docstring).

    Parameters
    ----------
    problem : Problem
    tol, max_nodes
        For the indirect polish (solve_bvp).
    time_limit : float or Budget, optional
        Seconds for every stage together (one :class:`~fieldwatch.budget.Budget`, shared):
        the gradient method gets all that is left, the polish what is left after it.
    progress : callable, optional
    gradient_options : dict, optional
        Keyword arguments for :func:`~fieldwatch.methods.gradient.solve_gradient` (its
        ``seed`` also seeds the turnpike).
    policy : Policy, optional
        The thresholds (default :data:`POLICY`).

    Returns
    -------
    Solution
        ``method="auto"``; ``diagnostics["path"]`` says which stage's answer it is,
        ``diagnostics["stages"]`` which stages ran and why the others did not,
        ``diagnostics["gradient"]``, ``["polish"]``, ``["turnpike"]`` the stages' records,
        ``diagnostics["baselines"]`` the baselines' J.
    """
    solve = _Solve(
        problem=problem, policy=policy or POLICY, budget=Budget.of(time_limit),
        progress=progress or no_progress, clock=Stopwatch(), tol=tol, max_nodes=max_nodes,
        gradient_options=dict(gradient_options or {}),
    )  # fmt: skip
    ran: list[dict[str, Any]] = []
    for stage in STAGES:
        why = stage.applies(solve)
        ran.append({"stage": stage.name, "ran": why is None, "why": why})
        if why is None:
            stage.run(solve)
        if solve.answer is not None:
            break
    solve.answer.diagnostics["stages"] = ran
    return solve.answer


# --------------------------------------------------------------------------- the stages


def _one_robot(solve: _Solve) -> str | None:
    return f"{solve.team}: it plans for one robot" if solve.team else None


def _baselines_apply(solve: _Solve) -> str | None:
    pr, po = solve.problem, solve.policy
    if solve.team:
        return _one_robot(solve)
    if pr.n > po.baseline_max_n or pr.duration > po.baseline_max_duration:
        return (f"n = {pr.n}, horizon {pr.duration:g} s: beyond n ≤ {po.baseline_max_n}, "
                f"{po.baseline_max_duration:g} s")  # fmt: skip
    return None


def _run_baselines(solve: _Solve) -> None:
    """The baseline patrols of ``baseline_starts`` that fit the time."""
    from .patrols import run_baseline

    budget, po, say = solve.budget, solve.policy, solve.progress
    out = []
    stop = (
        None if budget.limit is None else budget.start + 2 * po.baseline_time_share * budget.limit
    )
    for name in po.baseline_starts:
        if budget.limit is not None and budget.elapsed > po.baseline_time_share * budget.limit:
            break
        say(f"auto: baseline {name} (a start, and a bound the answer must meet)")
        try:
            out.append(run_baseline(solve.problem, name, rtol=VERIFY_RTOL, deadline=stop))
        except (RuntimeError, ValueError) as exc:  # a baseline is a start, not a requirement
            say(f"auto: baseline {name} failed ({type(exc).__name__}: {exc})")
    if solve.problem.layout is not None:  # a site: a path through an obstacle is no bound
        for b in [b for b in out if b.status is Status.NOT_VERIFIED]:
            say(f"auto: baseline {b.method} dropped ({b.message})")
        out = [b for b in out if b.status is not Status.NOT_VERIFIED]
    solve.baselines = out


def _loop_applies(solve: _Solve) -> str | None:
    if solve.team:
        return _one_robot(solve)
    if solve.problem.duration < solve.policy.long_horizon:
        return f"a horizon under {solve.policy.long_horizon:g} s"
    return None


def _run_loop(solve: _Solve) -> None:
    """A long horizon's turnpike start: the loop of least average cost, flown from p0, and
    a record of the periodic stage (its status, T, ρ, seconds, message)."""
    from ..errors import InputError
    from .periodic import tiled_loop
    from .periodic_gradient import check_periodic_problem, solve_periodic_gradient

    problem, po, budget, say = solve.problem, solve.policy, solve.budget, solve.progress
    if problem.n > po.polish_max_n:  # its loop is polished by Newton on (16): full-space
        solve.turnpike_record = {
            "success": False,
            "message": f"no loop sought: n = {problem.n} bases is beyond the periodic "
            f"method's Newton polish (n ≤ {po.polish_max_n})",
        }
        return
    try:
        check_periodic_problem(problem)
    except InputError as exc:
        solve.turnpike_record = {"success": False, "message": f"no loop sought: {exc}"}
        return
    share = None if budget.limit is None else po.turnpike_time_share * budget.left()
    say("auto: a long horizon: the periodic loop of least average cost (turnpike start)")
    clock = Stopwatch()
    loop = solve_periodic_gradient(
        problem,
        period_bounds=(problem.duration / 1000, problem.duration / po.turnpike_min_laps),
        time_limit=share,
        progress=say,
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
    solve.turnpike_record = record
    if not loop.success or record["parked"]:
        say(f"auto: no verified loop ({loop.message}); no turnpike start")
        return
    T = float(record["period"])
    path = tiled_loop(loop.t, loop.p, loop.u, problem.t0, problem.tf, start=problem.p0)
    name = f"turnpike (loop T = {T:.4g} s, ρ = {record['average_cost']:.8g})"
    solve.turnpike_starts = [(name, path)]
    solve.loop = loop


def _turnpike_applies(solve: _Solve) -> str | None:
    return None if solve.loop is not None else "no verified loop"


def _run_turnpike(solve: _Solve) -> None:
    """The long horizon solved through its turnpike
    (:func:`~fieldwatch.methods.turnpike.solve_turnpike`), PMP-verified; where it fails (the
    reason in ``record["shooting"]``) the gradient stage runs instead."""
    from .turnpike import solve_turnpike

    loop, record, budget, say = solve.loop, solve.turnpike_record, solve.budget, solve.progress
    parked = (loop.verification or {}).get("parked_average_cost")
    if parked is not None and parked < record["average_cost"] * (1 - COST_RTOL):
        record["shooting"] = {
            "success": False,
            "message": "not tried: parking costs less per unit time than the loop, so the "
            "long horizon's turnpike is a parked robot, not the loop",
        }
        return
    say("auto: the turnpike: a short problem, the loop's laps inserted, multiple shooting")
    # under a time limit the turnpike gets a share of what is left, so that a failure
    # leaves the fallback time to run
    share = (budget if budget.limit is None
             else Budget.of(solve.policy.turnpike_polish_share * budget.left()))  # fmt: skip
    seed = int(solve.gradient_options.get("seed") or 0)
    sol = solve_turnpike(solve.problem, loop, budget=share, progress=say, seed=seed)
    record["shooting"] = {
        "success": bool(sol.success),
        "message": sol.message,
        "cost": sol.cost,
        "wall_time": sol.wall_time,
        **sol.diagnostics.get("turnpike", {}),
    }
    if not sol.success:
        say(f"auto: {sol.message}; the gradient method over the whole horizon instead")
        return
    solve.diagnostics = {
        "turnpike": record,
        "gradient": None,
        "polish": _stage_record(sol),
        "baselines": {},
        "candidates": [],
    }
    solve.finish(
        sol,
        "periodic loop -> turnpike -> multiple shooting",
        f"{sol.message}; through the turnpike of the loop T = {record['period']:.6g} s, "
        f"ρ = {record['average_cost']:.10g} (the least average cost found); other "
        "structures were not searched (method='gradient' searches from many starts)",
    )


def _always(solve: _Solve) -> None:
    return None


def _run_gradient(solve: _Solve) -> None:
    from . import gradient

    problem, say = solve.problem, solve.progress
    can_polish = solve.policy.polish_refusal(problem) is None
    if solve.team:
        say(f"auto: {solve.team}: the gradient method"
            + (", then the PMP polish" if can_polish else " (no PMP polish)"))  # fmt: skip
    else:
        say("auto: the gradient method (L-BFGS, adjoint gradient) for the basin")
    options = dict(solve.gradient_options)
    options.setdefault("time_limit", solve.budget)
    if not solve.team:
        starts = [(f"baseline {b.method}", path_from_samples(b.t, b.p, b.u))
                  for b in solve.baselines]  # fmt: skip
        options.setdefault("extra_starts", starts + solve.turnpike_starts)
    if can_polish:
        options.setdefault("tol", solve.policy.tol_before_polish)
    first = gradient.solve_gradient(problem, progress=say, **options)
    solve.first = first
    solve.diagnostics = {
        **first.diagnostics,
        "gradient": _stage_record(first),
        "baselines": {b.method: b.cost for b in solve.baselines},
        "turnpike": solve.turnpike_record,
        "polish": None,
    }


def _bound_applies(solve: _Solve) -> str | None:
    return None if solve.baselines else "no baseline ran"


def _run_bound(solve: _Solve) -> None:
    first = solve.first
    cheaper = [b for b in solve.baselines if not b.cost >= first.cost]  # NaN J: any baseline
    if not cheaper:
        return
    b = min(cheaper, key=lambda b: b.cost)
    solve.finish(
        dataclasses.replace(b, success=False, status=Status.NOT_VERIFIED),
        f"baseline {b.method} (cheaper than the gradient answer)",
        f"best found, optimality not verified: the baseline {b.method!r} (J = "
        f"{b.cost:.10g}) is cheaper than the gradient method's answer ({first.message})",
    )


def _run_polish(solve: _Solve) -> None:
    """The indirect polish of the gradient answer, or why there is none (not re-costed,
    :meth:`Policy.polish_refusal`, the time used up), for one robot and a team alike."""
    from . import indirect

    first, team, budget = solve.first, solve.team, solve.budget
    tag = f"{team}, " if team else ""
    if not first.cost == first.cost:  # NaN: no re-costed trajectory to polish
        solve.finish(first, f"gradient ({tag}not re-costed)", first.message)
        return
    refusal = solve.policy.polish_refusal(solve.problem, team)
    if refusal is not None:
        path, why = refusal
        solve.finish(first, path, f"{first.message}; not polished: {why}")
        return
    if budget.expired():
        solve.finish(
            first,
            f"gradient ({tag}time limit: no polish)",
            f"{first.message}; not polished: the time limit of {budget.limit:g} s was used up",
        )
        return
    whose = "the team's" if team else "the"
    solve.progress(f"auto: polishing {whose} gradient answer with the indirect method (solve_bvp)")
    polished = indirect.polish(solve.problem, first, tol=solve.tol, max_nodes=solve.max_nodes,
                               time_limit=budget, progress=solve.progress)  # fmt: skip
    solve.diagnostics["polish"] = _stage_record(polished)
    if polished.success and polished.cost <= first.cost * (1 + COST_RTOL):
        rel = abs(polished.cost - first.cost) / abs(first.cost)
        solve.finish(
            polished,
            "gradient -> indirect polish" + (f" ({team})" if team else ""),
            f"PMP-verified: gradient J = {first.cost:.10g} polished to J = "
            f"{polished.cost:.10g} ({rel:.1e} relative)",
        )
        return
    if polished.success:
        why = f"the polish found a costlier point (J = {polished.cost:.10g})"
    elif polished.status is Status.TIME_LIMIT:
        why = f"the polish was stopped by the time limit of {budget.limit:g} s"
    else:
        why = "the polish did not converge"
    solve.finish(first, f"gradient ({tag}polish rejected)", f"{first.message}; {why}")


#: auto, in order (module docstring)
STAGES: tuple[Stage, ...] = (
    Stage("baselines", _baselines_apply, _run_baselines),
    Stage("periodic loop", _loop_applies, _run_loop),
    Stage("turnpike", _turnpike_applies, _run_turnpike),
    Stage("gradient", _always, _run_gradient),
    Stage("baseline bound", _bound_applies, _run_bound),
    Stage("polish", _always, _run_polish),
)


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
