"""What every solver does with its answer: re-cost it with the evaluator and verify it.

A solver's own cost is never trusted: :func:`verify_trajectory` re-computes
``J`` from the returned trajectory alone with :func:`fieldwatch.model.judge.evaluate`
and records how well the two agree, together with checks every optimum must
pass (``u(tf) ≈ 0`` for the unconstrained problem, Σ positive definite,
constraints respected).

Time limits: every method takes a :class:`~fieldwatch.budget.Budget` (or
seconds) and verifies until its ``final`` (the deadline plus the grace).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..budget import Budget, OutOfTimeError, TooLargeError
from ..model.judge import evaluate
from ..model.problem import Problem
from ..model.riccati import Evaluation
from ..model.team import least_separation
from ..model.trajectory import path_from_samples

Progress = Callable[[str], None]

__all__ = [
    "COST_RTOL",
    "VERIFY_RTOL",
    "Budget",
    "OutOfTimeError",
    "Progress",
    "Stopwatch",
    "TooLargeError",
    "no_progress",
    "verify_trajectory",
]

#: relative agreement required between a solver's cost and the evaluator's
COST_RTOL = 1e-6

#: the evaluator's tolerance when it verifies a solver's answer: two orders
#: looser than its default (1e-11) and still far inside COST_RTOL (paper-c's 200 s
#: direct answer: J at rtol 1e-9 and 1e-11 agree to 1.8e-12 relative, in 40 s
#: instead of 120 s)
VERIFY_RTOL = 1e-9


def no_progress(message: str) -> None:
    """Default progress sink: discard."""


@dataclass
class Stopwatch:
    """Wall-clock timer: ``elapsed`` seconds since creation."""

    start: float = 0.0

    def __post_init__(self) -> None:
        self.start = time.perf_counter()

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.start


def check_speed_limit(
    problem: Problem, speed: np.ndarray, figures: dict, failures: list, *, rtol: float
) -> None:
    """Record ``speed_limit_excess`` (relative) and a failure when it exceeds ``rtol``."""
    if problem.u_max is None:
        return
    excess = float(speed.max() / problem.u_max - 1.0)
    figures["speed_limit_excess"] = excess
    if excess > rtol:
        failures.append(f"speed {speed.max():.6g} exceeds u_max = {problem.u_max:g}")


def check_team_limits(
    problem: Problem,
    t: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    speed: np.ndarray,
    figures: dict,
    failures: list,
    *,
    rtol: float,
) -> None:
    """A team's constraints on its path, recorded in ``figures`` and ``failures``: each
    robot's speed limit (``speed`` of shape (N, m); ``speed_limit_excess``, relative) and
    the minimum separation (``least_separation`` on the path,
    :func:`~fieldwatch.model.team.least_separation`: 16 points per step), each
    allowed ``rtol`` relative."""
    limits = problem.speed_limits
    if limits is not None:
        ratio = speed / limits[None, :]
        figures["speed_limit_excess"] = float(ratio.max() - 1.0)
        if ratio.max() - 1.0 > rtol:
            j = int(np.argmax(ratio.max(axis=0)))
            failures.append(f"robot {j + 1}'s speed exceeds its u_max = {limits[j]:g}")
    if problem.min_separation is not None:

        dmin = least_separation(problem, t, p, u)
        figures["min_separation"] = problem.min_separation
        figures["least_separation"] = dmin
        if not dmin >= problem.min_separation * (1.0 - rtol):
            failures.append(
                f"two robots come {dmin:.6g} apart on the path, closer than min_separation = "
                f"{problem.min_separation:g}"
            )


def verify_trajectory(
    problem: Problem,
    t: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    solver_cost: float,
    *,
    deadline: float | None = None,
) -> tuple[Evaluation, dict[str, Any], list[str]]:
    """Re-cost a solver's trajectory and check it.

    Parameters
    ----------
    problem : Problem
    t : ndarray, shape (N,)
    p, u : ndarray, shape (N, 2), or (N, m, 2) for a team
        The trajectory as returned (u at the samples; the path is the cubic
        Hermite spline through them, see :mod:`fieldwatch.model.trajectory`).
    solver_cost : float
        The solver's own value of J.
    deadline : float, optional
        ``time.perf_counter()`` value at which the evaluator is stopped
        (a budget's ``final``).

    Returns
    -------
    evaluation : Evaluation
        The evaluator's verdict, to be reported as the cost.
    figures : dict
        ``cost_solver``, ``cost_evaluator``, ``cost_relative_error``,
        ``u_tf_norm``, ``max_speed``, ``min_eig_Sigma``, ``evaluator_integrator``
        (which ran), ``evaluator_error_estimate`` (the piecewise integrator's
        relative error estimate of the cost, when it ran); for a team ``robots``,
        ``max_speed_per_robot``, ``u_tf_norm_per_robot`` (``u_tf_norm`` and
        ``max_speed`` are the largest), each robot's speed limit and the separation
        on the path (:func:`~fieldwatch.model.team.least_separation`: 16 points
        per step); and, where the problem
        has them, constraint figures.
    failures : list of str
        Checks that failed (empty when all passed).

    Raises
    ------
    OutOfTimeError
        The evaluator was stopped at ``deadline``.
    """
    ev = evaluate(problem, path_from_samples(t, p, u), rtol=VERIFY_RTOL, deadline=deadline)
    rel = abs(solver_cost - ev.cost) / max(abs(ev.cost), np.finfo(float).tiny)
    speed = np.linalg.norm(u, axis=-1)  # (N,) for one robot, (N, m) for a team
    figures: dict[str, Any] = {
        "cost_solver": float(solver_cost),
        "cost_evaluator": ev.cost,
        "cost_relative_error": float(rel),
        "u_tf_norm": float(np.max(speed[-1])),
        "max_speed": float(speed.max()),
        "min_eig_Sigma": ev.min_eig_Sigma,
        "evaluator_integrator": ev.integrator,
    }
    if np.isfinite(ev.error_estimate):  # the piecewise integrator's own estimate
        figures["evaluator_error_estimate"] = float(ev.error_estimate)
    team = problem.m > 1
    if team:
        figures.update(
            robots=problem.m,
            max_speed_per_robot=speed.max(axis=0).tolist(),
            u_tf_norm_per_robot=speed[-1].tolist(),
        )
    failures = []
    if not rel <= COST_RTOL:
        failures.append(
            f"solver cost {solver_cost:.10g} and evaluator cost {ev.cost:.10g} differ by "
            f"{rel:.2e} relative (> {COST_RTOL:g})"
        )
    if not ev.min_eig_Sigma > 0:
        failures.append("Sigma is not positive definite")
    if team:
        check_team_limits(problem, t, p, u, speed, figures, failures, rtol=1e-6)
    else:
        check_speed_limit(problem, speed, figures, failures, rtol=1e-6)
    if problem.stay_in_domain:
        inside = problem.domain.contains(ev.p.reshape(-1, 2), tol=1e-6 * problem.domain.size)
        figures["outside_domain_samples"] = int(np.sum(~inside))
        if not np.all(inside):
            failures.append(f"{int(np.sum(~inside))} samples lie outside the domain")
    if problem.layout is not None:  # obstacles, the fence: the whole spline
        from .obstacles import check_path

        check_path(problem, t, p, u, figures, failures)
    return ev, figures, failures


#: relative drift of the Hamiltonian allowed in a PMP-verified solution
HAMILTONIAN_RTOL = 1e-4


def verify_pmp(
    problem: Problem,
    nc: Any,
    t: np.ndarray,
    y: np.ndarray,
    solver_cost: float,
    *,
    deadline: float | None = None,
) -> tuple[Evaluation, dict[str, Any], list[str], np.ndarray]:
    """The checks of a solution of the necessary conditions (16), whichever method solved
    them (the indirect method's ``solve_bvp``, the turnpike's multiple shooting).

    ``y`` (shape (d, N)) is the state ``(Σ, p, Λ, λ)`` of
    ``nc`` (:class:`~fieldwatch.model.pmp.NecessaryConditions`) at the times ``t``; the
    control is ``nc.control(λ)``. Besides :func:`verify_trajectory`'s figures and checks:
    ``hamiltonian_relative_drift`` (``(max H − min H) / max |H|`` over the samples, at most
    :data:`HAMILTONIAN_RTOL`: H is constant along an extremal of an autonomous problem) and
    ``u(tf) = 0`` (``λ(tf) = 0``, the free end's transversality; within ``1e-6`` of the
    fastest speed, at least 1).

    Returns
    -------
    evaluation, figures, failures
        As :func:`verify_trajectory`.
    H : ndarray, shape (N,)
        The Hamiltonian at the samples.
    """
    _, p, _, lam = nc.layout.split(y)
    u = nc.control(lam)
    ev, figures, failures = verify_trajectory(problem, t, p, u, solver_cost, deadline=deadline)
    H = nc.hamiltonian(y)
    drift = float((H.max() - H.min()) / max(np.max(np.abs(H)), np.finfo(float).tiny))
    figures["hamiltonian_relative_drift"] = drift
    if not drift <= HAMILTONIAN_RTOL:
        failures.append(f"Hamiltonian drifts by {drift:.2e} relative (> {HAMILTONIAN_RTOL:g})")
    if not figures["u_tf_norm"] <= 1e-6 * max(figures["max_speed"], 1.0):
        who = " (largest of the robots')" if problem.m > 1 else ""
        failures.append(f"u(tf) = {figures['u_tf_norm']:.3g}{who} is not ~0")
    return ev, figures, failures, H
