"""The judge: the cost (4) or (5) of any trajectory, and the one place its integrator is chosen.

Every answer fieldwatch returns is re-costed here from the trajectory alone
(a :class:`~fieldwatch.model.trajectory.Trajectory`, or samples), by the Riccati
equation (6) with ``G = Σ Cᵀ R⁻¹`` (Remark 1),

.. math:: \\dot Σ = A Σ + Σ A^T − Σ C(p)^T R^{-1} C(p) Σ + Q,\\quad Σ(t_0) = Σ_0,

and the running integral of ``tr(MΣ)``. Three integrators, each independent of the
methods' own discretisations (:attr:`~fieldwatch.model.riccati.Evaluation.integrator` says
which ran):

- ``"piecewise"`` (:mod:`fieldwatch.model.riccati_piecewise`): never steps across a
  knot; (6) as the Möbius image of its linear Hamiltonian system, sixth-order Magnus
  transition matrices over every knot interval at once, with an error estimate. Its
  2n×2n products grow as n³ per interval.
- ``"scalable"`` (:mod:`fieldwatch.model.riccati_scalable`): explicit DOP853 on the full
  Σ, O(n²) per step for a diagonal ``A``: the one for many basis functions.
- ``"radau"`` (:mod:`fieldwatch.model.riccati`): Radau IIA on the packed Σ with its dense
  Jacobian, O(n⁶) per factorisation; a reference for small n.

``"auto"`` (:func:`choose_integrator`): piecewise up to :data:`PIECEWISE_MAX_N` basis
functions, scalable above.
"""

from __future__ import annotations

from typing import Any

from threadpoolctl import threadpool_limits

from ..errors import invalid
from .problem import Problem
from .riccati import Evaluation, prepare, radau_evaluation
from .riccati_piecewise import piecewise_evaluation
from .riccati_scalable import scalable_evaluation
from .trajectory import Trajectory

#: the values of ``evaluate(..., integrator=)``
INTEGRATORS = ("auto", "piecewise", "scalable", "radau")
#: ``"auto"`` takes the piecewise integrator up to this many basis functions, the scalable
#: one above (measured, ``benchmarks/EVALUATOR.md``: piecewise was the faster on every path
#: tried up to n = 25; the scalable evaluator's O(n²) step is the one that reaches n = 100)
PIECEWISE_MAX_N = 12


def choose_integrator(problem: Problem) -> str:
    """``"piecewise"`` up to :data:`PIECEWISE_MAX_N` basis functions, else ``"scalable"``."""
    return "piecewise" if problem.n <= PIECEWISE_MAX_N else "scalable"


def evaluate(
    problem: Problem,
    path: Trajectory | Any,
    p: Any = None,
    u: Any = None,
    *,
    t_eval: Any = None,
    rtol: float = 1e-11,
    atol: float | None = None,
    start_tol: float = 1e-6,
    deadline: float | None = None,
    integrator: str = "auto",
) -> Evaluation:
    """Cost (4) or (5) of a trajectory, with Σ(t) from the Riccati equation (6).

    Parameters
    ----------
    problem : Problem
    path : Trajectory or array_like, shape (N,)
        A :class:`~fieldwatch.model.trajectory.Trajectory`, or sample times ``t`` (then
        ``p`` and optionally ``u`` are the samples; see
        :mod:`fieldwatch.model.trajectory` for how ``u`` is obtained from ``p``).
    p : array_like, shape (N, 2) or (N, m, 2), optional
        A team's samples carry a robot axis (``m = problem.m``).
    u : array_like, shape (N, 2) or (N, m, 2), optional
    t_eval : array_like, optional
        Output times; default the path's knots.
    rtol, atol : float
        Integrator tolerances; ``atol`` defaults to ``rtol`` times the scale
        of Σ0 and Q/|A|.
    start_tol : float
        Allowed distance (relative to the domain's diagonal) between the
        path's start and ``p0``, and between its ends and ``t0``, ``tf``.
    deadline : float, optional
        A ``time.perf_counter()`` value (e.g. a :class:`~fieldwatch.budget.Budget`'s
        ``final``) past which the integration is stopped (within one right-hand side, or
        one chunk of knot intervals for the piecewise integrator).
    integrator : {"auto", "piecewise", "scalable", "radau"}
        ``"auto"``: :func:`choose_integrator`.

    Returns
    -------
    Evaluation

    Raises
    ------
    InputError
        ``problem`` is not a :class:`~fieldwatch.model.problem.Problem`; the
        trajectory does not span ``[t0, tf]`` or does not start at ``p0``;
        ``rtol``, ``atol`` or ``start_tol`` is not a finite number > 0 (>= 0);
        ``t_eval`` is not strictly increasing within ``[t0, tf]`` (give or
        take ``start_tol``: times just outside are clipped to the ends); ``integrator``
        is not one of :data:`INTEGRATORS`.
    RuntimeError
        The integrator failed, or Σ lost positive definiteness.
    NonFiniteError
        Σ or the cost overflowed (a ``RuntimeError``).
    OutOfTimeError
        ``deadline`` passed (a ``RuntimeError``).
    TooLargeError
        The integration would need more memory than the machine has; raised before
        allocating (a ``RuntimeError``).
    """
    if not isinstance(problem, Problem):
        raise invalid("problem", f"must be a fieldwatch.Problem; got {type(problem).__name__}")
    if integrator not in INTEGRATORS:
        raise invalid(
            "integrator", f"must be one of {', '.join(INTEGRATORS)}; got {integrator!r}"
        )
    if integrator == "auto":
        integrator = choose_integrator(problem)
    integrate = {"piecewise": piecewise_evaluation, "scalable": scalable_evaluation,
                 "radau": radau_evaluation}[integrator]  # fmt: skip
    # one BLAS thread: the integrators' products are small (n² to (2n)² entries), and on a
    # busy machine BLAS threads only contend (n = 100, 2,001 samples, load 8: 68 s -> 7 s)
    with threadpool_limits(1):
        run = prepare(problem, path, p, u, t_eval=t_eval, rtol=rtol, atol=atol, start_tol=start_tol)
        return integrate(problem, run, deadline)
