"""Kalman–Bucy covariance along a trajectory: Radau IIA on the packed Riccati equation (6).

The pieces every integrator of the judge shares (:func:`prepare`, :func:`cost_parts`,
:class:`Evaluation`), the right-hand sides of (6) and their Jacobians, and the Radau
integrator (:func:`radau_evaluation`). The judge itself, which chooses the integrator, is
:func:`fieldwatch.model.judge.evaluate`.

The Riccati equation (6) with ``G = Σ Cᵀ R⁻¹`` (Remark 1),

.. math:: \\dot Σ = A Σ + Σ A^T − Σ C(p)^T R^{-1} C(p) Σ + Q,\\quad Σ(t_0) = Σ_0,

is integrated together with the running integral of ``tr(MΣ)``, and the cost (4) or
(5) returned with its parts.

A team of m robots (``docs/model.md``, "A team of m robots") has the rank-m
sensor term ``Σ Hᵀ R⁻¹ H Σ`` in place of ``ΣCᵀR⁻¹CΣ``, with ``H`` the rows
``C(p_j)`` (:func:`riccati_rhs_team`), and the control cost summed over the
robots with their weights; the same integrator runs.

Radau: the state is the upper triangle of Σ plus the cost integral; the integrator is
Radau IIA (order 5, L-stable: the equation is stiff when the sensor is strong, case C has
K = 30) with the analytic Jacobian, at ``rtol = 1e-11`` by default, which gives relative
cost errors below 1e-8 on smooth paths. Σ is symmetric by construction; its positive
definiteness is checked at every output time. Its error control steps across the path's
knots, where a path from samples is only C¹ (``p''`` jumps, so the third derivative of Σ
does), and takes tiny steps at every knot: 27 s at rtol 1e-9 on a 200 s path of 20,000
knots, and its dense Jacobian of the n(n+1)/2 packed entries grows as n⁶.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from ..budget import OutOfTimeError, check_memory, one_line_out_of_memory, until
from ..errors import NonFiniteError, invalid
from .problem import Problem, as_array, as_float
from .symmetric import duplication, pack, packed_size, selection, trace_weights, unpack
from .trajectory import Trajectory, path_from_samples


def riccati_rhs(Sigma: np.ndarray, C: np.ndarray, A: np.ndarray, Q: np.ndarray, R: float):
    """Right-hand side of the Riccati equation (6).

    Parameters
    ----------
    Sigma : ndarray, shape (..., n, n)
    C : ndarray, shape (..., n)
        Basis row at the robot, ``C(p)``.
    A, Q : ndarray, shape (n, n)
    R : float

    Returns
    -------
    ndarray, shape (..., n, n)
        ``AΣ + ΣAᵀ − ΣCᵀR⁻¹CΣ + Q``.
    """
    SC = np.einsum("...ij,...j->...i", Sigma, C)  # Σ Cᵀ, shape (..., n)
    AS = A @ Sigma
    return AS + np.swapaxes(AS, -1, -2) - SC[..., :, None] * SC[..., None, :] / R + Q


def riccati_jacobian(Sigma: np.ndarray, C: np.ndarray, A: np.ndarray, R: float) -> np.ndarray:
    """Jacobian of the packed Riccati right-hand side w.r.t. the packed Σ, shape (m, m).

    ``dΣ̇ = F dΣ + dΣ Fᵀ`` with ``F = A − Σ CᵀR⁻¹C``; in row-major ``vec``
    form that is ``(F ⊗ I + I ⊗ F) vec(dΣ)``, mapped to packed coordinates
    with the duplication and selection matrices.
    """
    n = A.shape[0]
    F = A - np.outer(Sigma @ C, C) / R
    eye = np.eye(n)
    return selection(n) @ (np.kron(F, eye) + np.kron(eye, F)) @ duplication(n)


def riccati_rhs_team(
    Sigma: np.ndarray, H: np.ndarray, A: np.ndarray, Q: np.ndarray, R_inv: np.ndarray
) -> np.ndarray:
    """Right-hand side of the Riccati equation (6) for a team of m robots.

    Parameters
    ----------
    Sigma : ndarray, shape (..., n, n)
    H : ndarray, shape (..., m, n)
        The rows ``C(p_j)`` of the robots.
    A, Q : ndarray, shape (n, n)
    R_inv : ndarray, shape (m, m)
        Inverse of the sensors' noise covariance.

    Returns
    -------
    ndarray, shape (..., n, n)
        ``AΣ + ΣAᵀ − ΣHᵀR⁻¹HΣ + Q`` (the sensor term has rank m).
    """
    SH = np.einsum("...ij,...kj->...ik", Sigma, H)  # Σ Hᵀ, shape (..., n, m)
    AS = A @ Sigma
    update = SH @ R_inv @ np.swapaxes(SH, -1, -2)  # Σ Hᵀ R⁻¹ H Σ
    return AS + np.swapaxes(AS, -1, -2) - update + Q


def riccati_jacobian_team(
    Sigma: np.ndarray, H: np.ndarray, A: np.ndarray, R_inv: np.ndarray
) -> np.ndarray:
    """:func:`riccati_jacobian` for a team: ``F = A − Σ Hᵀ R⁻¹ H``."""
    n = A.shape[0]
    F = A - (Sigma @ H.T) @ R_inv @ H
    eye = np.eye(n)
    return selection(n) @ (np.kron(F, eye) + np.kron(eye, F)) @ duplication(n)


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Cost of a trajectory and the covariance along it.

    Attributes
    ----------
    cost : float
        ``J = control_cost + estimation_cost + terminal_cost``.
    control_cost : float
        ``w_u ∫ ½‖u‖² dt``.
    estimation_cost : float
        ``∫ tr(MΣ) dt`` for the running cost (4); 0 for the terminal cost (5).
    terminal_cost : float
        ``tr(MΣ(tf))`` for the terminal cost (5); 0 for the running cost (4).
    t : ndarray, shape (N,)
    p, u : ndarray, shape (N, 2), or (N, m, 2) for a team
    Sigma : ndarray, shape (N, n, n)
    trace_MSigma : ndarray, shape (N,)
        ``tr(MΣ(t))`` with the weighted M.
    min_eig_Sigma : float
        Smallest eigenvalue of Σ over the output times (> 0).
    nfev : int
        Right-hand-side evaluations of the integrator (the piecewise integrator: its
        evaluations of the sensor term ``S(t)``).
    integrator : str
        ``"radau"``, ``"piecewise"`` or ``"scalable"``: which integrator ran.
    error_estimate : float
        The piecewise integrator's estimate of the relative error of the cost (an upper
        estimate: its lower-order error estimates, the Σ defects carried on by the Möbius
        map's stretch, see :mod:`fieldwatch.model.riccati_piecewise`); NaN for Radau,
        which has none.
    """

    cost: float
    control_cost: float
    estimation_cost: float
    terminal_cost: float
    t: np.ndarray
    p: np.ndarray
    u: np.ndarray
    Sigma: np.ndarray
    trace_MSigma: np.ndarray
    min_eig_Sigma: float
    nfev: int
    integrator: str = "radau"
    error_estimate: float = float("nan")

    def parts(self) -> dict[str, float]:
        """The cost and its parts, as plain floats keyed as in ``solution.json``."""
        return {
            "cost": self.cost,
            "control_cost": self.control_cost,
            "estimation_cost": self.estimation_cost,
            "terminal_cost": self.terminal_cost,
        }


@one_line_out_of_memory("the evaluator's Riccati integration")
def radau_evaluation(problem: Problem, run: Setup, deadline: float | None = None) -> Evaluation:
    """The judge's Radau IIA integrator, on the arguments :func:`prepare` checked.

    Call :func:`fieldwatch.model.judge.evaluate` (``integrator="radau"``), whose parameters
    and errors these are; ``deadline`` is checked within one evaluation of the right-hand
    side or the Jacobian, and the memory needed is :func:`memory_estimate`.
    """
    path = run.path
    n = problem.n
    packed = packed_size(n)
    outputs = run.outputs
    check_memory(
        memory_estimate(n, outputs),
        f"the evaluator's Riccati integration (n = {n}: {packed + 1:,} states, a dense "
        f"{packed + 1:,}² Jacobian, {outputs:,} output times)",
        "the evaluator integrates the full covariance; use fewer basis functions",
    )
    A, Q, R, M = problem.A, problem.Q, problem.R, problem.M
    w = trace_weights(M)
    reached = [problem.t0]  # the latest time integrated, for a time-limit message
    if problem.m > 1:  # a team: the rank-m sensor term Σ Hᵀ R⁻¹ H Σ
        R_inv = problem.R_inv

        def sensor_rhs(Sigma, t):
            return riccati_rhs_team(Sigma, problem.H(path.p(t)), A, Q, R_inv)

        def sensor_jac(Sigma, t):
            return riccati_jacobian_team(Sigma, problem.H(path.p(t)), A, R_inv)
    else:

        def sensor_rhs(Sigma, t):
            return riccati_rhs(Sigma, problem.C(path.p(t)), A, Q, R)

        def sensor_jac(Sigma, t):
            return riccati_jacobian(Sigma, problem.C(path.p(t)), A, R)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        reached[0] = max(reached[0], t)
        Sigma = unpack(y[:packed], n)
        dy = np.empty(packed + 1)
        dy[:packed] = pack(sensor_rhs(Sigma, t))
        dy[packed] = w @ y[:packed]
        return dy

    def jac(t: float, y: np.ndarray) -> np.ndarray:
        J = np.zeros((packed + 1, packed + 1))
        J[:packed, :packed] = sensor_jac(unpack(y[:packed], n), t)
        J[packed, :packed] = w
        return J

    t_out, t_int, atol = run.t_out, run.t_int, run.atol
    y0 = np.concatenate([pack(problem.Sigma0), [0.0]])
    try:
        sol = solve_ivp(
            until(rhs, deadline),
            (problem.t0, problem.tf),
            y0,
            method="Radau",
            t_eval=t_int,
            jac=until(jac, deadline),
            rtol=run.rtol,
            atol=np.concatenate([np.full(packed, atol), [atol * max(problem.duration, 1.0)]]),
            max_step=run.max_step,
        )
    except OutOfTimeError:
        raise OutOfTimeError(
            f"the evaluator's Riccati integration stopped by the time limit at "
            f"t = {reached[0]:.6g} of [{problem.t0:g}, {problem.tf:g}]"
        ) from None
    if sol.status != 0:
        raise RuntimeError(f"Riccati integration failed: {sol.message}")
    if not np.all(np.isfinite(sol.y)):
        raise NonFiniteError(
            "Riccati integration overflowed: Sigma or ∫ tr(M Sigma) dt is not finite"
        )

    k = t_out.size
    return evaluation(
        problem,
        path,
        sol.t[:k],
        unpack(sol.y[:packed].T, n),
        sol.y[:packed, :k].T @ w,
        float(sol.y[packed, -1]),
        float(w @ sol.y[:packed, -1]),
        nfev=int(sol.nfev),
        integrator="radau",
    )


@dataclass(frozen=True, eq=False)
class Setup:
    """What an evaluator checks and derives before integrating (:func:`prepare`).

    Attributes
    ----------
    path : Trajectory
    t_out : ndarray
        Output times, in ``[t0, tf]`` (times just outside clipped and merged).
    t_int : ndarray
        ``t_out``, ending at ``tf``: the times the integration reports.
    rtol, atol : float
        Tolerances; ``atol`` defaults to ``rtol`` times the scale of Σ0 and Q/|A|.
    max_step : float
        At most a twentieth of the horizon and four knot spacings of the path.
    outputs : int
        Output times counted for a memory estimate (the given ones, and tf).
    """

    path: Trajectory
    t_out: np.ndarray
    t_int: np.ndarray
    rtol: float
    atol: float
    max_step: float
    outputs: int


def prepare(
    problem: Problem, path: Trajectory | Any, p: Any, u: Any, *, t_eval, rtol, atol, start_tol
) -> Setup:
    """Validate an evaluator's arguments and derive its output times and tolerances.

    Shared by every integrator of :func:`fieldwatch.model.judge.evaluate`, whose parameters
    these are.
    """
    rtol = as_float(rtol, "rtol", positive=True)
    atol = None if atol is None else as_float(atol, "atol", positive=True)
    start_tol = as_float(start_tol, "start_tol", nonneg=True)
    if t_eval is not None:
        t_eval = _check_t_eval(problem, t_eval, start_tol)
    if not isinstance(path, Trajectory):
        path = path_from_samples(path, p, u)
    elif p is not None or u is not None:
        raise TypeError("pass samples (t, p[, u]) or a Trajectory, not both")
    _check_span(problem, path, start_tol)
    t_out = path.knots if t_eval is None else as_array(t_eval, "t_eval").reshape(-1)
    outputs = t_out.size + 1
    t_out = np.unique(np.clip(t_out, problem.t0, problem.tf))  # ends just outside: merged
    ends_at_tf = t_out.size > 0 and t_out[-1] == problem.tf
    t_int = t_out if ends_at_tf else np.append(t_out, problem.tf)
    scale = max(
        float(np.max(np.abs(problem.Sigma0))),
        float(np.max(np.abs(problem.Q))) / max(float(np.max(np.abs(problem.A))), 1e-3),
    )
    return Setup(
        path=path,
        t_out=t_out,
        t_int=t_int,
        rtol=rtol,
        atol=rtol * scale if atol is None else atol,
        max_step=float(min(problem.duration / 20, 4.0 * np.median(np.diff(path.knots)))),
        outputs=outputs,
    )


def cost_parts(
    problem: Problem, path: Trajectory, integral: float, trace_tf: float
) -> tuple[float, float, float]:
    """Control, estimation and terminal cost of (4)/(5), checked finite.

    ``integral`` is ``∫ tr(MΣ) dt`` and ``trace_tf`` is ``tr(MΣ(tf))``; the
    control cost is ``w_u ∫ ½‖u‖² dt`` of ``path`` (a team's: ``Σ_j w_j ∫ ½‖u_j‖² dt``).

    Raises
    ------
    NonFiniteError
        Their sum overflowed.
    """
    running = problem.cost == "running"
    if problem.m > 1:
        control = float(problem.weights @ path.control_energies())
    else:
        control = problem.control_weight * path.control_energy()
    estimation = float(integral) if running else 0.0
    terminal = 0.0 if running else float(trace_tf)
    if not np.isfinite(control + estimation + terminal):
        raise NonFiniteError(
            f"the cost overflowed: control {control:.6g} + estimation {estimation:.6g} "
            f"+ terminal {terminal:.6g} is not finite"
        )
    return control, estimation, terminal


def evaluation(
    problem: Problem,
    path: Trajectory,
    t: np.ndarray,
    Sigma: np.ndarray,
    trace_MSigma: np.ndarray,
    integral: float,
    trace_tf: float,
    *,
    nfev: int,
    integrator: str,
    error_estimate: float = float("nan"),
    what: str = "Riccati integration",
) -> Evaluation:
    """The :class:`Evaluation` an integrator returns, Σ checked positive definite.

    ``Sigma`` is Σ at the times the integration reported (:attr:`Setup.t_int`: the output
    times ``t``, then ``tf``), ``trace_MSigma`` is ``tr(MΣ)`` at ``t``; ``integral`` and
    ``trace_tf`` as in :func:`cost_parts`. ``what`` names the integration in the message.

    Raises
    ------
    RuntimeError
        Σ lost positive definiteness at one of those times.
    NonFiniteError
        The cost overflowed (:func:`cost_parts`).
    """
    eig_min = float(np.min(np.linalg.eigvalsh(Sigma)[:, 0]))
    if not eig_min > 0:
        raise RuntimeError(
            f"{what} lost positive definiteness of Sigma "
            f"(smallest eigenvalue {eig_min:.3g}); tighten rtol"
        )
    control, estimation, terminal = cost_parts(problem, path, integral, trace_tf)
    return Evaluation(
        cost=control + estimation + terminal,
        control_cost=control,
        estimation_cost=estimation,
        terminal_cost=terminal,
        t=t,
        p=path.p(t),
        u=path.u(t),
        Sigma=Sigma[: t.size],
        trace_MSigma=trace_MSigma,
        min_eig_Sigma=eig_min,
        nfev=nfev,
        integrator=integrator,
        error_estimate=error_estimate,
    )


def memory_estimate(n: int, outputs: int) -> float:
    """Bytes :func:`radau_evaluation` needs for ``n`` basis functions and ``outputs`` output times.

    The Jacobian is built from Kronecker products (``3 n⁴`` doubles) and the
    duplication and selection matrices (``2 n² k``, ``k = n(n+1)/2``); Radau keeps it and a
    real and a complex LU factor of ``I/h − J`` (``≈ 6 (k + 1)²`` doubles);
    the output holds ``k + 1`` values and Σ (``n²``) per time.
    """
    k = packed_size(n)
    return 8.0 * (3 * n**4 + 2 * n**2 * k + 6 * (k + 1) ** 2 + outputs * (k + 1 + 2 * n**2))


def _check_t_eval(problem: Problem, t_eval: Any, start_tol: float) -> np.ndarray:
    """Output times: 1-D, strictly increasing, in ``[t0, tf]`` give or take ``start_tol``."""
    t = as_array(t_eval, "t_eval").reshape(-1)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0])
        raise invalid(
            "t_eval", f"must be strictly increasing; t_eval[{k}] = {t[k]} is followed by {t[k + 1]}"
        )
    tol = start_tol * max(problem.duration, 1.0)
    if t.size and (t[0] < problem.t0 - tol or t[-1] > problem.tf + tol):
        raise invalid(
            "t_eval",
            f"must lie in the horizon [t0, tf] = [{problem.t0}, {problem.tf}]; "
            f"it spans [{t[0]}, {t[-1]}]",
        )
    return t


def _check_span(problem: Problem, path: Trajectory, start_tol: float) -> None:
    """The trajectory must run from t0 to tf and start at p0 (one path per robot)."""
    if path.m != problem.m:
        raise invalid(
            "trajectory",
            f"must have one path per robot ({problem.m} robots, p0 of shape "
            f"{problem.p0.shape}); it has {path.m}",
        )
    tscale = start_tol * max(problem.duration, 1.0)
    if abs(path.t0 - problem.t0) > tscale or abs(path.tf - problem.tf) > tscale:
        raise invalid(
            "trajectory",
            f"must span the horizon [t0, tf] = [{problem.t0}, {problem.tf}]; "
            f"it spans [{path.t0}, {path.tf}]",
        )
    start = path.p(path.t0)
    if np.linalg.norm(start - problem.p0) > start_tol * problem.domain.size:
        raise invalid(
            "trajectory",
            f"must start at p0 = {problem.p0.tolist()}; it starts at {start.tolist()}",
        )
