"""A scenario solved with its own ``[solver]`` and ``[guess]`` settings."""

from __future__ import annotations

from ..budget import Budget
from ..errors import InputError
from ..methods import REGISTRY, Progress, Solution, get_method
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
    goes to the methods that take one. A periodic scenario (``[horizon] kind =
    "periodic"``) is solved by the ``periodic`` method (what ``"auto"`` picks
    there), with its period bounds. ``time_limit`` (seconds, or a
    :class:`~fieldwatch.budget.Budget`) bounds everything from here on:
    building, solving and verifying return within it plus its ``slack``.

    Raises
    ------
    InputError
        Unknown method, or a setting out of range (before any work); a
        finite-horizon method asked to solve a periodic scenario.
    """
    periodic = {}
    if scenario.periodic is not None:
        if method == "auto":
            method = "periodic"
        if method in REGISTRY and REGISTRY.kind(method) != "periodic":
            raise InputError(
                f"a periodic scenario is solved by method 'periodic' (or 'auto'); got {method!r}",
                param="method",
            )
        periodic["period_bounds"] = scenario.period_bounds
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
        **periodic,
    )
