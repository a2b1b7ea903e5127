"""An evaluator that scales: the cost of a trajectory at O(n²) per step.

Same inputs and output (:class:`~fieldwatch.model.riccati.Evaluation`) as
:func:`fieldwatch.model.judge.evaluate`, the judge, whose Radau integrator needs the
dense (m+1)×(m+1) Jacobian of the packed Riccati equation (``m = n(n+1)/2``,
so O(n⁶) per factorisation) and cannot run at n = 100.

Here the Riccati equation (6)

.. math:: \\dot Σ = A Σ + Σ A^T − (Σ C^T)(Σ C^T)^T / R + Q,\\quad Σ(t_0) = Σ_0,

with the running integral ``İ = tr(MΣ)``, is integrated as the full (n, n)
matrix by the explicit Dormand–Prince 8(5,3) method (``DOP853``) with its
7th-order dense output at the requested times. One right-hand side costs

- the rank-one sensor term ``ΣCᵀ`` and its outer product: O(n²);
- ``AΣ``: O(n²) for a diagonal ``A`` (a row scaling), O(n³) for a dense one;
- ``tr(MΣ) = Σ_ij M_ij Σ_ij``: O(n²).

Why this and not the alternatives:

- It is independent of the judge (implicit Radau IIA, order 5, Newton on the
  packed Jacobian) and of the gradient method's discrete Kalman filter
  (Strang splitting with exact exponentials and a rank-one update): an
  explicit 8th-order Runge–Kutta with its own error control shares no
  discretisation with either.
- The Hamiltonian (Davison–Maki) form ``Σ = X Y⁻¹`` linearises the equation,
  but every value of ``tr(MΣ)`` it needs (the cost integrand, at quadrature
  nodes) costs a solve with ``Y``: O(n³) per node even for a diagonal ``A``.
  Its growth rates ``±μ``, ``μ² ≈ a² + q‖C‖²/R``, equal the closed-loop
  decay rate the Riccati form is stiff with, so it is no cure for stiffness.
- Stiffness: the Jacobian ``dΣ ↦ F dΣ + dΣ Fᵀ``, ``F = A − ΣCᵀC/R``, has
  spectral radius ``ρ ≤ 2(‖A‖₂ + CΣCᵀ/R)``. A large ``Σ0`` gives a large
  ``ρ`` only during the initial transient, where ``Σ`` falls like
  ``1/(t‖C‖²/R)`` and the stable step grows with ``t``. A strong sensor
  (small ``R``, large ``K``) keeps ``ρ ≈ 2‖C‖√(q/R)`` throughout: steps are
  then bounded by stability, ``h ≲ 6/ρ``, and the cost grows like
  ``ρ (tf − t0)``. Measured on paper-c over 10 s (n = 3): R = 10 (the
  paper's) 0.4 s, 5 times faster than the judge; R = 1e-2 3 s; R = 1e-4 20 s;
  R = 1e-6 110 s (all within 1e-13 of the judge's J). ``max_steps`` stops
  such a run early with a message naming the stiffness. A huge ``Σ0`` with
  a strong sensor (Σ0 = 1e6, R ≤ 1e-4) defeats it: trial stages overshoot
  below zero, where (6) blows up, and the step size collapses; that is a
  RuntimeError saying so. (An extrapolated
  linearly implicit Euler with Lyapunov solves was tried as a stiff
  alternative and dropped: with the Jacobian frozen over a step and the
  stiff sensor term varying in time it lost accuracy, 1e-7 at rtol 1e-11,
  and was slower.)

A team (``problem.m > 1``) has the rank-m term ``ΣHᵀR⁻¹HΣ`` (H: the rows
``C(p_j)``) in place of the rank-one one, O(n² m) per right-hand side.

Σ is symmetric to rounding in the integrator (every stage is symmetric; BLAS
sums do not keep it bitwise) and symmetrised at the output times, where its
positive definiteness is checked, and ``deadline`` (a :func:`time.perf_counter` value) is
checked at every right-hand side.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.integrate import DOP853

from ..budget import OutOfTimeError
from ..errors import NonFiniteError, invalid
from .problem import Problem
from .riccati import Evaluation, Setup, evaluation, prepare
from .trajectory import Trajectory

#: stability boundary of DOP853 on the negative real axis is about 6.4
_STABLE_H_RHO = 6.0


class DeadlineError(OutOfTimeError):
    """The evaluator's ``deadline`` passed before the integration ended.

    An :class:`~fieldwatch.budget.OutOfTimeError`, as the judge's: whoever
    handles a time limit in one evaluator handles it in both.
    """


def evaluate_scalable(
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
    max_steps: int | None = None,
) -> Evaluation:
    """Cost (4) or (5) of a trajectory, with Σ(t) from the Riccati equation (6).

    Drop-in for :func:`fieldwatch.model.judge.evaluate` at O(n²) per step
    (diagonal ``A``) or O(n³) (dense ``A``), memory O(n² · len(t_eval)). Parameters, return
    and errors as that (no ``integrator``; no memory check, so no TooLargeError), and:

    Parameters
    ----------
    max_steps : int, optional
        Most integrator steps allowed (a strong sensor makes the steps small,
        see the module docstring); None for no limit.

    Raises
    ------
    InputError
        ``max_steps`` is not a positive integer or None.
    DeadlineError
        ``deadline`` passed (an :class:`~fieldwatch.budget.OutOfTimeError`).
    RuntimeError
        The integrator needed more than ``max_steps`` steps.
    """
    run = prepare(problem, path, p, u, t_eval=t_eval, rtol=rtol, atol=atol, start_tol=start_tol)
    if max_steps is not None and (isinstance(max_steps, bool) or not int(max_steps) >= 1):
        raise invalid("max_steps", f"must be a positive integer or None; got {max_steps!r}")
    return scalable_evaluation(problem, run, deadline, max_steps)


def scalable_evaluation(
    problem: Problem, run: Setup, deadline: float | None = None, max_steps: int | None = None
) -> Evaluation:
    """:func:`evaluate_scalable` on the arguments :func:`~fieldwatch.model.riccati.prepare`
    checked (and ``max_steps``, by :func:`evaluate_scalable`): the judge's
    ``integrator="scalable"``."""
    path = run.path
    n = problem.n
    nn = n * n
    A, Q, R, M = problem.A, problem.Q, problem.R, problem.M
    a_diag = np.diag(A).copy()
    diagonal_A = not np.any(A - np.diag(a_diag))
    norm_A = float(np.max(np.abs(a_diag))) if diagonal_A else float(np.linalg.norm(A, 2))
    t0, tf = problem.t0, problem.tf
    rho_max = [0.0]  # largest stiffness bound seen
    team = problem.m > 1  # a team of m robots: H = rows C(p_j), the sensor term has rank m
    R_inv = problem.R_inv if team else None

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        if deadline is not None and time.perf_counter() > deadline:
            raise DeadlineError(
                f"scalable Riccati evaluation stopped at its deadline at t = {t:.6g} "
                f"of [{t0:.6g}, {tf:.6g}]"
            )
        Sigma = y[:nn].reshape(n, n)
        C = problem.C(path.p(t))
        AS = a_diag[:, None] * Sigma if diagonal_A else A @ Sigma
        dy = np.empty(nn + 1)
        dS = dy[:nn].reshape(n, n)
        np.add(AS, AS.T, out=dS)  # AΣ + ΣAᵀ, exactly symmetric
        if team:  # C is H, shape (m, n): − ΣHᵀ R⁻¹ HΣ (rank m)
            SH = Sigma @ C.T
            G = SH @ R_inv
            dS -= G @ SH.T
            rho = 2.0 * (norm_A + float(np.trace(C @ G)))  # tr(HΣHᵀR⁻¹) bounds its norm
        else:
            SC = Sigma @ C  # Σ Cᵀ
            dS -= np.multiply.outer(SC, SC / R)  # − ΣCᵀ R⁻¹ CΣ (rank one)
            rho = 2.0 * (norm_A + float(C @ SC) / R)
        dS += Q
        dy[nn] = np.vdot(M, Sigma)  # tr(MΣ), M and Σ symmetric
        if rho > rho_max[0]:
            rho_max[0] = rho
        return dy

    t_out, t_int, atol = run.t_out, run.t_int, run.atol
    y0 = np.concatenate([problem.Sigma0.reshape(-1), [0.0]])
    atol_vec = np.concatenate([np.full(nn, atol), [atol * max(problem.duration, 1.0)]])
    solver = DOP853(rhs, t0, y0, tf, rtol=run.rtol, atol=atol_vec, max_step=run.max_step)
    with np.errstate(over="ignore", invalid="ignore"):  # rejected trial stages may overflow
        Y = _march(solver, t_int, max_steps, rho_max)
    if not np.all(np.isfinite(Y)):
        raise NonFiniteError(
            "scalable Riccati integration overflowed: Sigma or ∫ tr(M Sigma) dt is not finite"
        )

    k = t_out.size
    Sigma_all = Y[:, :nn].reshape(-1, n, n)
    Sigma_all = 0.5 * (Sigma_all + np.swapaxes(Sigma_all, 1, 2))
    return evaluation(
        problem,
        path,
        t_int[:k],
        Sigma_all,
        np.einsum("ij,kij->k", M, Sigma_all[:k]),
        Y[-1, nn],
        np.vdot(M, Sigma_all[-1]),
        nfev=int(solver.nfev),
        integrator="scalable",
        what="scalable Riccati integration",
    )


def _march(solver: DOP853, t_int: np.ndarray, max_steps: int | None, rho_max: list[float]):
    """Step ``solver`` to its end; the state at ``t_int`` from each step's dense output.

    Returns the states, shape (len(t_int), size). Counts the steps limited by
    stability (``h ρ`` near DOP853's boundary) for the ``max_steps`` message.
    """
    Y = np.empty((t_int.size, solver.n))
    j = 0
    steps = stiff = 0
    while solver.status == "running":
        rho_max[0] = 0.0
        t_prev = solver.t
        message = solver.step()
        if solver.status == "failed":
            raise RuntimeError(
                f"scalable Riccati integration failed at t = {solver.t:.6g}: {message} "
                f"(stiffness bound rho = {rho_max[0]:.3g}; a strong sensor with a large "
                f"Sigma0 makes the explicit steps overshoot; use integrator='piecewise')"
            )
        steps += 1
        h = solver.t - t_prev
        if h * rho_max[0] > 0.5 * _STABLE_H_RHO:
            stiff += 1
        if max_steps is not None and steps > max_steps:
            raise RuntimeError(
                f"scalable Riccati integration needs more than max_steps = {max_steps} steps "
                f"(at t = {solver.t:.6g}; {stiff} of them limited by stiffness, "
                f"stiffness bound rho = {rho_max[0]:.3g}: a strong sensor, small R or large K)"
            )
        k = j + int(np.searchsorted(t_int[j:], solver.t, side="right"))
        if k > j:
            dense = solver.dense_output()
            Y[j:k] = dense(t_int[j:k]).T
            if t_int[k - 1] == solver.t:
                Y[k - 1] = solver.y
            j = k
    if j < t_int.size:  # outputs at the very end (rounding of the last step)
        Y[j:] = solver.y
    return Y
