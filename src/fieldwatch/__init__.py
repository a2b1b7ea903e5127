"""fieldwatch: trajectories for a sensing robot that keep a time-changing field well estimated.

Implements and extends Lan & Schwager, "A Variational Approach to Trajectory
Planning for Persistent Monitoring of Spatiotemporal Fields" (ACC 2014).

Three rings, each importing only inward:

- :mod:`fieldwatch.model`: the mathematics (field, problem, evaluator, conditions, filter);
- :mod:`fieldwatch.methods`: the solvers and baselines behind one contract;
- :mod:`fieldwatch.app`: scenario files, run directories, command line, pictures.

Below them, shared by all: :mod:`.errors`, :mod:`.budget` (time and memory),
:mod:`.interrupts` (signals) and :mod:`.rundir` (run directories written safely).
"""

import importlib
from typing import TYPE_CHECKING, Any

#: the public names, each from the module that defines it; imported when first used, so
#: that ``import fieldwatch`` (and the command line's start) costs nothing until then
_PUBLIC = {
    "InputError": "errors",
    "ScenarioError": "errors",
    "SolverError": "errors",
    "REGISTRY": "methods",
    "Solution": "methods",
    "Status": "methods",
    "load_solution": "methods.result",
    "Domain": "model.field",
    "RBFBasis": "model.field",
    "gram_quadrature": "model.field",
    "pointwise_variance": "model.field",
    "Problem": "model.problem",
    "Evaluation": "model.riccati",
    "evaluate": "model.judge",
    "Trajectory": "model.trajectory",
    "path_from_callables": "model.trajectory",
    "path_from_samples": "model.trajectory",
}
_SUBPACKAGES = ("model", "methods", "app")

__all__ = [*_PUBLIC, "solve", "__version__"]

if TYPE_CHECKING:  # for type checkers and editors: the same names, imported eagerly
    from .errors import InputError as InputError
    from .errors import ScenarioError as ScenarioError
    from .errors import SolverError as SolverError
    from .methods import REGISTRY as REGISTRY
    from .methods import Solution as Solution
    from .methods import Status as Status
    from .methods.result import load_solution as load_solution
    from .model.field import Domain as Domain
    from .model.field import RBFBasis as RBFBasis
    from .model.field import gram_quadrature as gram_quadrature
    from .model.field import pointwise_variance as pointwise_variance
    from .model.judge import evaluate as evaluate
    from .model.problem import Problem as Problem
    from .model.riccati import Evaluation as Evaluation
    from .model.trajectory import Trajectory as Trajectory
    from .model.trajectory import path_from_callables as path_from_callables
    from .model.trajectory import path_from_samples as path_from_samples


def __getattr__(name: str) -> Any:
    """The public names and the three rings, imported on first use (PEP 562)."""
    if name in _PUBLIC:
        value = getattr(importlib.import_module(f".{_PUBLIC[name]}", __name__), name)
        globals()[name] = value
        return value
    if name in _SUBPACKAGES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'fieldwatch' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_PUBLIC, *_SUBPACKAGES})


__version__ = "0.1.0"


def solve(problem_or_scenario, method: str = "auto", **options) -> "Solution":
    """Solve a problem with a named method; returns a :class:`~fieldwatch.methods.result.Solution`.

    Parameters
    ----------
    problem_or_scenario : Problem, Scenario or str
        A :class:`Problem`, a :class:`~fieldwatch.app.scenario.Scenario`, or a
        built-in name or scenario file (loaded with
        :func:`~fieldwatch.app.scenario.load_scenario`). A scenario's own
        ``[solver]`` and ``[guess]`` settings are used.
    method : str
        A name in :data:`fieldwatch.REGISTRY` (default ``"auto"``): a solver
        or a baseline patrol.
    **options
        ``tol``, ``max_nodes``, ``time_limit``, ``verbose``, ``progress``, ``seed``
        (:func:`fieldwatch.app.solve.solve_scenario`).

    Raises
    ------
    InputError
        Unknown method or option, a value out of range, or a bad scenario.

    Examples
    --------
    ::

        sol = fieldwatch.solve("paper-a", time_limit=60)
        sol.success, sol.message, sol.cost
        sol.save("runs/mine")
    """
    import inspect

    from .app.scenario import Scenario, load_scenario
    from .app.solve import solve_scenario
    from .errors import InputError
    from .model.problem import Problem

    params = inspect.signature(solve_scenario).parameters
    known = [k for k, v in params.items()
             if k not in ("scenario", "method") and v.kind is v.KEYWORD_ONLY]  # fmt: skip
    open_ended = any(v.kind is v.VAR_KEYWORD for v in params.values())
    unknown = [] if open_ended else sorted(set(options) - set(known))
    if unknown:  # named here, in solve's words: not as solve_scenario's TypeError
        raise InputError(
            f"fieldwatch.solve: unknown option {unknown[0]!r}; the options are {', '.join(known)}",
            param=unknown[0],
        )
    if isinstance(problem_or_scenario, Problem):
        scenario = Scenario(problem=problem_or_scenario)
    elif isinstance(problem_or_scenario, Scenario):
        scenario = problem_or_scenario
    else:
        scenario = load_scenario(problem_or_scenario)
    return solve_scenario(scenario, method=method, **options)
