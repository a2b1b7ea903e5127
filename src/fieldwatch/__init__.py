"""fieldwatch: trajectories for a sensing robot that keep a time-changing field well estimated.

Implements and extends Lan & Schwager, "A Variational Approach to Trajectory
Planning for Persistent Monitoring of Spatiotemporal Fields" (ACC 2014).
"""

from .errors import InputError as InputError
from .errors import ScenarioError as ScenarioError
from .errors import SolverError as SolverError
from .field import Domain as Domain
from .field import RBFBasis as RBFBasis
from .field import gram_quadrature as gram_quadrature
from .field import pointwise_variance as pointwise_variance
from .problem import Problem as Problem
from .riccati import Evaluation as Evaluation
from .riccati import evaluate as evaluate
from .trajectory import Path as Path
from .trajectory import path_from_callables as path_from_callables
from .trajectory import path_from_samples as path_from_samples

__version__ = "0.1.0"


def solve(problem_or_scenario, method: str = "auto", **options):
    """Solve a problem with a named method; returns a :class:`~fieldwatch.solution.Solution`.

    Parameters
    ----------
    problem_or_scenario : Problem, Scenario or str
        A :class:`Problem`, a :class:`~fieldwatch.scenario.Scenario`, or a
        built-in name or scenario file (loaded with
        :func:`~fieldwatch.scenario.load_scenario`).
    method : str
        One of :data:`fieldwatch.solvers.METHODS` (default ``"auto"``).
    **options
        ``tol``, ``max_nodes``, ``time_limit``, ``verbose``, ``progress``, as
        :func:`fieldwatch.solvers.solve` takes them.

    Examples
    --------
    ::

        sol = fieldwatch.solve("paper-a", time_limit=60)
        sol.success, sol.message, sol.cost
        sol.save("runs/mine")
    """
    from .scenario import Scenario, load_scenario
    from .solvers import solve as solve_scenario

    if isinstance(problem_or_scenario, Problem):
        scenario = Scenario(problem=problem_or_scenario)
    elif isinstance(problem_or_scenario, Scenario):
        scenario = problem_or_scenario
    else:
        scenario = load_scenario(problem_or_scenario)
    return solve_scenario(scenario, method=method, **options)
