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
