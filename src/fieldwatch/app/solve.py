"""A scenario solved with its own ``[solver]`` and ``[guess]`` settings."""

from __future__ import annotations

from ..budget import Budget
from ..methods import Progress, Solution, get_method
from .scenario import Scenario


def solve_scenario(
    scenario: Scenario,
    *,
    method: str = "auto",
    tol: float | None = None,
    max_nodes: int | None = None,
    time_limit: float | Budget | None = None,
    verbose: bool = False,
    progress: Progress | None = None,
) -> Solution:
    """Solve a scenario with the named method (:data:`fieldwatch.methods.REGISTRY`).

    Arguments given here override the scenario's ``[solver]`` settings
    (``tol``, ``max_nodes``, ``initial_nodes``); the scenario's ``[guess]``
    goes to the methods that take one. ``time_limit`` (seconds, or a
    :class:`~fieldwatch.budget.Budget`) bounds everything from here on:
    building, solving and verifying return within it plus its ``slack``.

    Raises
    ------
    InputError
        Unknown method, or a setting out of range (before any work).
    """
    chosen = get_method(method)
    settings = dict(scenario.solver)
    if tol is not None:
        settings["tol"] = tol
    if max_nodes is not None:
        settings["max_nodes"] = max_nodes
    return chosen.solve(
        scenario.problem,
        guess=scenario.guess,
        tol=settings.get("tol"),
        max_nodes=settings.get("max_nodes"),
        initial_nodes=settings.get("initial_nodes"),
        time_limit=time_limit,
        verbose=verbose,
        progress=progress,
    )
