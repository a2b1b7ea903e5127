"""Solvers: one module per method, each returning a :class:`~fieldwatch.solution.Solution`.

- :mod:`.indirect`: the necessary conditions (16) as a BVP (``scipy.integrate.solve_bvp``)
- :mod:`.direct`: Radau collocation NLP (CasADi + IPOPT)
- :mod:`.gradient`: L-BFGS on the controls, adjoint gradient in JAX (any size)
- :mod:`.auto`: gradient for the basin, indirect to polish (the default)
- :mod:`.periodic`: the periodic loop of least average cost (persistent monitoring)
- :mod:`.common`: verification shared by every method
"""

from __future__ import annotations

from ..budget import Budget
from ..errors import InputError
from ..scenario import Scenario
from ..solution import Solution
from .common import Progress

METHODS = ("auto", "gradient", "direct", "indirect")


def solve(
    scenario: Scenario,
    *,
    method: str = "auto",
    tol: float | None = None,
    max_nodes: int | None = None,
    time_limit: float | Budget | None = None,
    verbose: bool = False,
    progress: Progress | None = None,
) -> Solution:
    """Solve a scenario with the named method, using its ``[solver]`` and ``[guess]`` settings.

    Arguments given here override the scenario's. ``verbose`` prints IPOPT's
    own log (the direct method). ``time_limit`` (seconds, or a
    :class:`~fieldwatch.budget.Budget`) bounds everything from here on:
    building, solving and verifying return within it plus its ``slack``.
    """
    settings = dict(scenario.solver)
    if tol is not None:
        settings["tol"] = tol
    if max_nodes is not None:
        settings["max_nodes"] = max_nodes
    checks = (
        ("tol", settings.get("tol")),
        ("max_nodes", settings.get("max_nodes")),
        ("time_limit", time_limit),
    )
    for key, value in checks:  # before any work, whichever method
        if value is not None and not isinstance(value, Budget) and not value > 0:
            raise InputError(f"{key} must be > 0; got {value!r}", param=key)
    if method == "indirect":
        from .indirect import solve_indirect

        return solve_indirect(
            scenario.problem,
            guess=scenario.guess,
            tol=settings.get("tol", 1e-6),
            initial_nodes=settings.get("initial_nodes"),
            max_nodes=settings.get("max_nodes"),
            time_limit=time_limit,
            progress=progress,
        )
    if method == "gradient":
        from .gradient import DEFAULT_TOL, solve_gradient

        return solve_gradient(
            scenario.problem,
            tol=settings.get("tol", DEFAULT_TOL),
            time_limit=time_limit,
            progress=progress,
        )
    if method == "direct":
        from .direct import solve_direct

        return solve_direct(
            scenario.problem, time_limit=time_limit, verbose=verbose, progress=progress
        )
    if method == "auto":
        from .auto import solve_auto

        return solve_auto(
            scenario.problem,
            tol=settings.get("tol", 1e-6),
            max_nodes=settings.get("max_nodes"),
            time_limit=time_limit,
            progress=progress,
        )
    raise InputError(f"method must be one of {list(METHODS)}; got {method!r}", param="method")
