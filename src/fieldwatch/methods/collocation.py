"""Radau collocation of the monitoring problem as a CasADi/IPOPT nonlinear program.

The pieces of the direct method (:mod:`fieldwatch.methods.direct` drives them):
the optimal control problem, cost (4) or (5) with ``ṗ = u`` and the Riccati
equation (6), becomes an NLP on a mesh of intervals ``[t_k, t_k + h_k]``:

- **States** ``x = [p (2), pack(Σ) (k)]`` (upper triangle of Σ,
  :mod:`fieldwatch.model.symmetric`), **control** ``u`` at the Radau points. In each
  interval ``x`` is the degree-``d`` polynomial through its values at ``τ = 0``
  and the ``d`` Radau IIA points (``τ_d = 1``, shared with the next interval),
  and the dynamics hold at the Radau points. Radau IIA is L-stable and
  stiffly accurate, which the Riccati equation needs when the sensor is
  strong (case C, K = 30); the trapezoidal rule is not, and once
  ``h ΣCᵀR⁻¹CΣ`` dominates its step equation has only negative roots.
- **Σ stays positive definite**: the diagonal of Σ is bounded below by a
  small positive number at every node. The implicit stage equations of the
  quadratic Riccati right-hand side have, besides the physical root, a
  spurious one with negative variances (the trapezoidal transcription's
  negative cost came from such a root); the bounds exclude that branch and
  are inactive at the physical solution. Positive definiteness of the answer
  is checked twice: on the NLP's nodes (smallest eigenvalue) and by the
  evaluator, which integrates eq. (6) anew along the returned path. The
  alternative ``form="information"`` carries ``P = Σ⁻¹`` instead
  (``Ṗ = −PA − AᵀP − PQP + CᵀR⁻¹C``, cost ``tr(MP⁻¹)``, which grows without
  bound as P turns singular); on case C it converged less often, so it is
  not the default. A Cholesky factor would make Σ ⪰ 0 structural but its
  equation needs ``L⁻¹``.
- **The path is C¹**: ``ṗ`` is continuous across interval boundaries (one
  extra equality per boundary). The returned samples (the nodes, with
  ``u = ṗ`` of the collocation polynomial) then define, through the cubic
  Hermite spline the evaluator builds, *exactly* the NLP's piecewise-cubic
  path (``d = 3``), and the Radau quadrature integrates ``½‖u‖²`` and
  ``tr(MΣ)`` exactly on it: the NLP's cost and the evaluator's differ only
  by the collocation error of Σ, which the mesh controls.
- **Constraints** hold on the whole path, not only at the nodes: the speed
  limit ``‖u‖ ≤ u_max`` on the Bernstein coefficients of ``ṗ`` in each
  interval, the domain on those of ``p`` (a polynomial lies in the convex
  hull of its Bernstein coefficients).
- **Costates** from IPOPT's multipliers of the collocation equations: with
  the defect ``g_j = Σ_r C_rj x_r − h f(x_j, u_j)``, the Lagrangian term
  ``μ_jᵀ g_j`` is the quadrature ``h B_j λ_jᵀ (f_j − ẋ_j)`` of
  ``∫ λᵀ(f − ẋ) dt``, so ``λ(t_j) = −μ_j / (B_j s)`` with ``s`` the
  objective's scale factor; the packed multiplier of an off-diagonal entry
  of Σ is ``2 Λ_ij`` (``tr(Σ̇Λ)`` counts it twice). They converge as
  ``O(h³)`` for ``d = 3``.

A team of ``m`` robots (``docs/model.md``, "A team of m robots") has the state
``x = [p_1 … p_m (2m), pack(Σ)]`` and the controls ``u_1 … u_m`` (2m), the
Riccati term ``ΣHᵀR⁻¹HΣ`` and the control cost ``Σ_j ½ w_j ‖u_j‖²``; each robot's
speed limit and the domain hold on its Bernstein coefficients as above, and a
minimum separation holds at every node with a margin, ``‖p_i − p_j‖ ≥ 1.001 d_min``
(``SEPARATION_MARGIN``; a path constraint at the nodes only: the returned path is
checked between them).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..budget import (
    Budget,
    OutOfTimeError,
    check_memory,
    is_out_of_memory,
    one_line_out_of_memory,
    out_of_memory,
)
from ..interrupts import guard
from ..model.judge import evaluate
from ..model.pmp import NecessaryConditions
from ..model.problem import Problem
from ..model.riccati import riccati_rhs
from ..model.symmetric import pack, packed_size, triu, unpack
from ..model.trajectory import Trajectory
from .obstacles import active as obstacles_active
from .obstacles import casadi_margins, length_scale
from .verify import Progress, Stopwatch

#: IPOPT return statuses counted as converged
CONVERGED = ("Solve_Succeeded",)

#: lower bound on the diagonal of Σ (or of P = Σ⁻¹), relative to the scale of Σ
SIGMA_FLOOR = 1e-8

#: a team's separation is held at the nodes as ``‖p_i − p_j‖ ≥ s' = SEPARATION_MARGIN d_min``
#: (the gradient method's ``s'``), so that the path between the nodes keeps ``d_min``
#: (checked on the returned path; paper-a, two robots, 50 intervals: 5.99991 for
#: d_min = 6 held at the nodes exactly)
SEPARATION_MARGIN = 1.001

#: NLP state for the covariance: Σ itself, or the information matrix P = Σ⁻¹
FORMS = ("covariance", "information")

#: memory per nonzero of the constraint Jacobian and the Lagrangian's Hessian: CasADi's
#: functions and IPOPT/MUMPS's matrices (measured 600–650 bytes, build and first IPOPT
#: iterations, on paper-a with 64,000 intervals and paper-c with 8,000)
BYTES_PER_NONZERO = 700.0
#: seconds per nonzero to build the NLP (``ca.nlpsol``; measured 0.6–1.2e-5 on 2 cores)
BUILD_SECONDS_PER_NONZERO = 1.2e-5


# --------------------------------------------------------------------------- the scheme


@dataclass(frozen=True, eq=False)
class RadauScheme:
    """Radau IIA collocation of degree ``d`` on the unit interval.

    Attributes
    ----------
    degree : int
    tau : ndarray, shape (d + 1,)
        ``0`` followed by the Radau points (the last is 1).
    C : ndarray, shape (d + 1, d)
        ``h ẋ(τ_j) = Σ_r x(τ_r) C[r, j − 1]`` for ``j = 1..d``.
    B : ndarray, shape (d,)
        Quadrature weights at the Radau points (exact to degree ``2d − 2``).
    dx0 : ndarray, shape (d + 1,)
        ``h ẋ(0) = Σ_r x(τ_r) dx0[r]``.
    bern : ndarray, shape (d + 1, d + 1)
        Bernstein coefficients of ``x`` from its node values.
    bern_dot : ndarray, shape (d, d + 1)
        Bernstein coefficients of ``h ẋ`` (degree ``d − 1``) from the node values.
    """

    degree: int
    tau: np.ndarray
    C: np.ndarray
    B: np.ndarray
    dx0: np.ndarray
    bern: np.ndarray
    bern_dot: np.ndarray

    def lagrange(self, s: np.ndarray) -> np.ndarray:
        """Lagrange basis on the nodes at points ``s``: shape (k,) -> (k, d + 1)."""
        s = np.asarray(s, dtype=float)[:, None]
        L = np.ones((s.shape[0], self.degree + 1))
        for r, tau_r in enumerate(self.tau):
            for q, tq in enumerate(self.tau):
                if q != r:
                    L[:, r] *= (s[:, 0] - tq) / (tau_r - tq)
        return L


def radau_scheme(degree: int) -> RadauScheme:
    """Coefficients of Radau IIA collocation of the given degree (CasADi's)."""
    points = ca.collocation_points(degree, "radau")
    C, _, B = ca.collocation_coeff(points)
    tau = np.concatenate([[0.0], points])
    d = degree
    # derivative of the Lagrange basis at τ = 0
    dx0 = np.zeros(d + 1)
    for r in range(d + 1):
        others = np.delete(tau, r)
        poly = np.poly1d(others, r=True) / np.prod(tau[r] - others)
        dx0[r] = poly.deriv()(0.0)
    V = np.array([[math.comb(d, i) * s**i * (1 - s) ** (d - i) for i in range(d + 1)] for s in tau])
    bern = np.linalg.inv(V)
    bern_dot = d * (bern[1:] - bern[:-1])
    return RadauScheme(
        degree=d,
        tau=tau,
        C=np.array(C),
        B=np.array(B).ravel(),
        dx0=dx0,
        bern=bern,
        bern_dot=bern_dot,
    )


# --------------------------------------------------------------------------- transcription


def _robots(problem: Problem) -> int:
    """Entries of the positions (and of the controls) in the NLP state: ``2m``."""
    return 2 * problem.m


def _casadi_C(problem: Problem, p: ca.SX) -> ca.SX:
    """Basis row ``C(p)`` as a (1, n) CasADi expression."""
    b = problem.basis
    q = b.centres
    d2 = (p[0] - q[:, 0]) ** 2 + (p[1] - q[:, 1]) ** 2  # (n, 1)
    return (b.K * ca.exp(-d2 / (2.0 * b.sigma**2))).T


def _sym_unpack(v: ca.SX, n: int) -> ca.SX:
    """Symmetric (n, n) SX matrix from its packed upper triangle."""
    i, j = triu(n)
    S = ca.SX(n, n)
    for k, (a, b) in enumerate(zip(i, j, strict=True)):
        S[a, b] = v[k]
        S[b, a] = v[k]
    return S


def _sym_pack(S: ca.SX) -> ca.SX:
    i, j = triu(S.shape[0])
    return ca.vertcat(*[S[a, b] for a, b in zip(i, j, strict=True)])


def _casadi_rhs(problem: Problem, x: ca.SX, u: ca.SX, form: str) -> ca.SX:
    """``[ṗ, pack(Σ̇)]`` (covariance form) or ``[ṗ, pack(Ṗ)]`` (information form, P = Σ⁻¹).

    Eq. (6), ``Σ̇ = AΣ + ΣAᵀ − ΣCᵀR⁻¹CΣ + Q``, is equivalent for ``P = Σ⁻¹``
    (``Ṗ = −P Σ̇ P``) to ``Ṗ = −PA − AᵀP − PQP + CᵀR⁻¹C``.
    """
    n = problem.n
    if problem.m > 1:
        return _casadi_rhs_team(problem, x, u, form)
    S = _sym_unpack(x[2:], n)
    A = ca.DM(np.asarray(problem.A))
    Q = ca.DM(np.asarray(problem.Q))
    C = _casadi_C(problem, x[:2])
    if form == "covariance":
        h = S @ C.T  # Σ Cᵀ
        dS = A @ S + S @ A.T - (h @ h.T) / problem.R + Q
    else:
        dS = -S @ A - A.T @ S - S @ Q @ S + (C.T @ C) / problem.R
    return ca.vertcat(u, _sym_pack(dS))


def _casadi_rhs_team(problem: Problem, x: ca.SX, u: ca.SX, form: str) -> ca.SX:
    """:func:`_casadi_rhs` for a team: ``ΣHᵀR⁻¹HΣ`` (or ``HᵀR⁻¹H``) with rows ``C(p_j)``."""
    m2 = _robots(problem)
    S = _sym_unpack(x[m2:], problem.n)
    A = ca.DM(np.asarray(problem.A))
    Q = ca.DM(np.asarray(problem.Q))
    H = ca.vertcat(*[_casadi_C(problem, x[2 * j : 2 * j + 2]) for j in range(problem.m)])
    Ri = ca.DM(np.asarray(problem.R_inv))
    if form == "covariance":
        G = S @ H.T  # Σ Hᵀ
        dS = A @ S + S @ A.T - G @ Ri @ G.T + Q
    else:
        dS = -S @ A - A.T @ S - S @ Q @ S + H.T @ Ri @ H
    return ca.vertcat(u, _sym_pack(dS))


def _casadi_trace(problem: Problem, s: ca.SX, form: str) -> ca.SX:
    """``tr(MΣ)`` from the packed state: Σ itself, or ``P = Σ⁻¹``."""
    M = np.asarray(problem.M)
    if form == "covariance":
        i, j = triu(problem.n)
        return ca.dot(ca.DM(np.where(i == j, 1.0, 2.0) * M[i, j]), s)
    return ca.trace(ca.solve(_sym_unpack(s, problem.n), ca.DM(M)))


def to_state(Sigma: np.ndarray, form: str) -> np.ndarray:
    """Packed NLP state from Σ: shape (..., n, n) -> (..., k)."""
    return pack(Sigma if form == "covariance" else np.linalg.inv(Sigma))


def from_state(s: np.ndarray, n: int, form: str) -> np.ndarray:
    """Σ from the packed NLP state: shape (..., k) -> (..., n, n)."""
    S = unpack(s, n)
    return S if form == "covariance" else np.linalg.inv(S)


def costate_from_state(Pi: np.ndarray, Sigma: np.ndarray, form: str) -> np.ndarray:
    """Costate Λ of Σ from the costate Π of the NLP state (both (..., n, n)).

    ``tr(Ṗ Π) = −tr(P Σ̇ P Π) = tr(Σ̇ Λ)`` gives ``Λ = −P Π P`` for ``P = Σ⁻¹``.
    """
    if form == "covariance":
        return Pi
    P = np.linalg.inv(Sigma)
    return -P @ Pi @ P


def costate_to_state(Lam: np.ndarray, Sigma: np.ndarray, form: str) -> np.ndarray:
    """Inverse of :func:`costate_from_state`: ``Π = −Σ Λ Σ``."""
    return Lam if form == "covariance" else -Sigma @ Lam @ Sigma


@dataclass(frozen=True)
class NLPSize:
    """Size of the collocation NLP, estimated before it is built (:func:`nlp_size`).

    Attributes
    ----------
    intervals, variables, constraints : int
    jacobian_nonzeros, hessian_nonzeros : int
        Of the constraint Jacobian and of the Lagrangian's Hessian (lower triangle).
    memory : float
        Bytes, ``BYTES_PER_NONZERO`` per nonzero.
    build_seconds : float
        ``BUILD_SECONDS_PER_NONZERO`` per nonzero.
    """

    intervals: int
    variables: int
    constraints: int
    jacobian_nonzeros: int
    hessian_nonzeros: int
    memory: float
    build_seconds: float

    def __str__(self) -> str:
        return (
            f"{self.intervals:,} interval{'s' if self.intervals != 1 else ''}, "
            f"{self.variables:,} variables, "
            f"{self.jacobian_nonzeros + self.hessian_nonzeros:,} Jacobian and Hessian nonzeros"
        )


def nlp_size(problem: Problem, intervals: int, degree: int) -> NLPSize:
    """Estimate the NLP of :func:`transcribe` without building it.

    Per interval and Radau point: the defect of p (2 rows, ``d + 2`` nonzeros
    each) and of each entry ``(a, b)`` of Σ, which depends on its own value
    at the ``d + 1`` nodes and, through ``ΣCᵀR⁻¹CΣ``, on rows a and b of Σ
    and on p (at most ``d + 2n + 1``); the C¹ condition (2 rows of ``d + 2``).
    The Hessian couples every pair of Σ's entries at a node (``k(k + 1)/2``),
    Σ with p (``2m``), p and u (5). Exact for one basis function (paper-a),
    an overestimate by < 10 % for three (paper-c).
    """
    n, N, d = problem.n, int(intervals), int(degree)
    k = packed_size(n)  # entries of Σ per node
    r = _robots(problem)  # 2 for one robot; a team's 2m (its Hessian: an estimate)
    nx = r + k
    jac = N * d * (r * (d + 2) + k * (d + 2 * n + r - 1)) + (N - 1) * r * (d + 2)
    hess = N * (d * (k * (k + 1) // 2 + r * k + r * r + 1) + 6 * r) + r
    nnz = jac + hess
    return NLPSize(
        intervals=N,
        variables=nx * (N + 1) + nx * N * (d - 1) + r * N * d,
        constraints=nx * d * N + r * (N - 1),
        jacobian_nonzeros=jac,
        hessian_nonzeros=hess,
        memory=BYTES_PER_NONZERO * nnz,
        build_seconds=BUILD_SECONDS_PER_NONZERO * nnz,
    )


def check_nlp(problem: Problem, intervals: int, degree: int, budget: Budget | None) -> NLPSize:
    """Refuse an NLP that would not fit in memory, or not be built in the time left.

    Raises
    ------
    TooLargeError
        :func:`nlp_size`'s memory exceeds :func:`fieldwatch.budget.memory_limit`.
    OutOfTimeError
        Building it, and as long again for IPOPT's first iterations, would
        take more than what is left of ``budget``.
    """
    size = nlp_size(problem, intervals, degree)
    what = f"the collocation NLP ({size})"
    check_memory(
        size.memory,
        what,
        "a shorter horizon, a weaker or smoother sensor (a coarser mesh), or fewer basis functions",
    )
    if budget is not None and 2 * size.build_seconds > budget.left():
        left = max(budget.left(), 0.0)
        raise OutOfTimeError(
            f"{what} would take about {size.build_seconds:.3g} s to build and as long to "
            f"start solving, more than the {left:.3g} s left of the time limit of "
            f"{budget.limit:g} s; not built"
        )
    return size


@dataclass(eq=False)
class Transcription:
    """The NLP of one problem on one mesh, with its IPOPT solver.

    Decision vector ``w = [vec(Xb), vec(Xi), vec(U)]``: boundary states
    ``Xb`` (nx, N + 1), interior collocation states ``Xi`` (nx, N (d − 1))
    and controls ``U`` (2, N d) at the Radau points (column-major ``vec``).
    Constraints ``g = [defects (nx d N), C¹ (2 (N − 1)), speed, domain]``.
    """

    problem: Problem
    mesh: np.ndarray
    scheme: RadauScheme
    obj_scale: float
    solver: Any
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    n_defect: int
    form: str = "covariance"
    callback: Any = None

    @property
    def N(self) -> int:
        return self.mesh.size - 1

    @property
    def nx(self) -> int:
        return _robots(self.problem) + packed_size(self.problem.n)

    def node_times(self) -> np.ndarray:
        """Times of the nodes, shape (N, d + 1)."""
        h = np.diff(self.mesh)
        return self.mesh[:-1, None] + h[:, None] * self.scheme.tau

    def split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Node states ``X`` (N, d + 1, nx) and controls ``U`` (N, d, 2) from ``w``."""
        N, d, nx = self.N, self.scheme.degree, self.nx
        a = nx * (N + 1)
        b = a + nx * N * (d - 1)
        Xb = w[:a].reshape(N + 1, nx)
        Xi = w[a:b].reshape(N, d - 1, nx)
        U = w[b:].reshape(N, d, _robots(self.problem))
        X = np.concatenate([Xb[:-1, None], Xi, Xb[1:, None]], axis=1)
        return X, U

    def join(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`split`."""
        Xb = np.concatenate([X[:, 0], X[-1:, -1]], axis=0)
        return np.concatenate([Xb.ravel(), X[:, 1:-1].ravel(), U.ravel()])

    def guess(self, path: Trajectory, deadline: float | None = None) -> np.ndarray:
        """Decision vector along ``path``, with Σ integrated along it (eq. (6)).

        ``deadline`` (perf_counter) stops the integration (OutOfTimeError)."""
        T = self.node_times()
        d = self.scheme.degree
        flat = np.concatenate([T[:, :-1].ravel(), [T[-1, -1]]])
        ev = evaluate(self.problem, path, t_eval=flat, rtol=1e-8, deadline=deadline)
        Sig = to_state(ev.Sigma, self.form)
        S_nodes = np.concatenate([Sig[:-1].reshape(self.N, d, -1), Sig[(d)::d][:, None]], axis=1)
        r = _robots(self.problem)
        X = np.concatenate([path.p(T.ravel()).reshape(T.shape + (r,)), S_nodes], axis=-1)
        U = path.u(T[:, 1:].ravel()).reshape(self.N, d, r)
        return self.join(X, U)


def transcribe(
    problem: Problem,
    mesh: np.ndarray,
    scheme: RadauScheme,
    *,
    obj_scale: float,
    ipopt: dict[str, Any],
    form: str = "covariance",
    progress: Progress | None = None,
    budget: Budget | None = None,
) -> Transcription:
    """Build the collocation NLP and its IPOPT solver.

    Its size is checked first (:func:`check_nlp`): an NLP that would not fit
    in memory, or not be built within ``budget``, is refused before anything
    is allocated.

    Parameters
    ----------
    problem : Problem
    mesh : ndarray, shape (N + 1,)
        Interval boundaries from t0 to tf.
    scheme : RadauScheme
    obj_scale : float
        The NLP minimises ``obj_scale · J`` (keeps IPOPT's tolerances meaningful).
    ipopt : dict
        IPOPT options.
    form : {"covariance", "information"}
        NLP state for the covariance: ``pack(Σ)`` or ``pack(Σ⁻¹)``.
    progress : callable, optional
        Receives one line per IPOPT iteration.
    budget : Budget, optional

    Raises
    ------
    TooLargeError
        Too large for memory (estimated, or a failed allocation while building).
    OutOfTimeError
        Not built: the budget would not allow it.
    """
    size = check_nlp(problem, mesh.size - 1, scheme.degree, budget)
    try:
        return _transcribe(problem, mesh, scheme, obj_scale, ipopt, form, progress)
    except (MemoryError, RuntimeError) as exc:
        if is_out_of_memory(exc):
            raise out_of_memory(exc, f"building the collocation NLP ({size})") from None
        raise


def _transcribe(problem, mesh, scheme, obj_scale, ipopt, form, progress) -> Transcription:
    """:func:`transcribe`'s work, once the size is known to fit."""
    n, d = problem.n, scheme.degree
    m, r = problem.m, _robots(problem)  # r = 2m entries of the positions in x
    nx = r + packed_size(n)
    N = mesh.size - 1
    h = np.diff(mesh)
    running = problem.cost == "running"
    wu = problem.control_weight
    i_tri, j_tri = triu(n)
    pairs = [(i, j) for i in range(m) for j in range(i + 1, m)]
    separated = problem.min_separation is not None and m > 1
    sited = obstacles_active(problem)
    clear: list = []

    # one interval, in SX: defects, cost, C¹ data, Bernstein coefficients
    xs = ca.SX.sym("x", nx, d + 1)
    us = ca.SX.sym("u", r, d)
    hs = ca.SX.sym("h")
    defects, cost, gaps = [], 0, []
    for jj in range(d):
        xj, uj = xs[:, jj + 1], us[:, jj]
        defects.append(xs @ ca.DM(scheme.C[:, jj]) - hs * _casadi_rhs(problem, xj, uj, form))
        if m > 1:  # Σ_j ½ w_j ‖u_j‖²
            ell = sum(
                0.5 * problem.weights[k] * ca.sumsqr(uj[2 * k : 2 * k + 2]) for k in range(m)
            )
        else:
            ell = 0.5 * wu * ca.sumsqr(uj)
        if running:
            ell = ell + _casadi_trace(problem, xj[r:], form)
        cost = cost + hs * scheme.B[jj] * ell
        # squared distance of every pair of robots at this Radau point
        gaps += [ca.sumsqr(xj[2 * a : 2 * a + 2] - xj[2 * b : 2 * b + 2]) for a, b in pairs]
        if sited:  # d(p) − d* − μ ≥ 0 to every keep-out region (methods/obstacles.py)
            clear += [e for k in range(m) for e in casadi_margins(problem, xj[2 * k : 2 * k + 2])]
    P = xs[:r, :]
    pdot0 = P @ ca.DM(scheme.dx0) / hs
    speed2 = ca.vertcat(
        *[
            ca.sumsqr(P[2 * k : 2 * k + 2, :] @ ca.DM(scheme.bern_dot[i]) / hs)
            for i in range(d)
            for k in range(m)
        ]
    )  # ‖Bernstein coefficient of ṗ_k‖², coefficient-major: (d m,)
    bern_p = P @ ca.DM(scheme.bern[1:-1].T)  # interior Bernstein points of p, (2m, d − 1)
    F = ca.Function(
        "interval",
        [xs, us, hs],
        [ca.vertcat(*defects), cost, pdot0, speed2, ca.vec(bern_p), ca.vertcat(*gaps),
         ca.vertcat(*clear)],
    )
    Fm = F.map(N, "serial")

    nw = nx * (N + 1) + nx * N * (d - 1) + r * N * d
    w = ca.MX.sym("w", nw)
    a = nx * (N + 1)
    b = a + nx * N * (d - 1)
    Xb = ca.reshape(w[:a], nx, N + 1)
    Xi = ca.reshape(w[a:b], nx, N * (d - 1))
    U = ca.reshape(w[b:], r, N * d)
    idx = np.empty((N, d + 1), dtype=int)
    idx[:, 0] = np.arange(N)
    idx[:, -1] = np.arange(1, N + 1)
    idx[:, 1:-1] = N + 1 + np.arange(N * (d - 1)).reshape(N, d - 1)
    Xs = ca.horzcat(Xb, Xi)[:, idx.ravel().tolist()]
    g_def, costs, pd0, sp2, bp, gap2, clr = Fm(Xs, U, ca.DM(h).T)

    J = ca.sum2(costs)
    if not running:
        final = ca.Function("trace", [xs], [_casadi_trace(problem, xs[r:, -1], form)])
        J = J + final(Xs[:, -d - 1 :])
    g = [ca.vec(g_def)]
    lbg = [np.zeros(nx * d * N)]
    ubg = [np.zeros(nx * d * N)]
    if N > 1:  # ṗ continuous: ṗ_{k+1}(0) = u_{k, d}
        g.append(ca.vec(pd0[:, 1:] - U[:, d - 1 :: d][:, : N - 1]))
        lbg.append(np.zeros(r * (N - 1)))
        ubg.append(np.zeros(r * (N - 1)))
    if problem.u_max is not None and m == 1:
        rows = [sp2[0, 0]] + [sp2[1:, k] for k in range(N)]  # b_0 of the first interval only
        g.append(ca.vertcat(*rows) / problem.u_max**2)
        count = 1 + (d - 1) * N
        lbg.append(np.full(count, -np.inf))
        ubg.append(np.ones(count))
    elif problem.u_max is not None:  # each robot's own limit
        rows = [sp2[:m, 0]] + [sp2[m:, k] for k in range(N)]
        limits2 = np.tile(problem.speed_limits**2, 1 + (d - 1) * N)
        g.append(ca.vertcat(*rows) / ca.DM(limits2))
        count = m * (1 + (d - 1) * N)
        lbg.append(np.full(count, -np.inf))
        ubg.append(np.ones(count))
    bounds = problem.domain.bounds
    if problem.stay_in_domain and d > 1:
        g.append(ca.vec(bp))
        lo = np.tile(bounds[:, 0], m * (d - 1) * N)
        hi = np.tile(bounds[:, 1], m * (d - 1) * N)
        lbg.append(lo)
        ubg.append(hi)
    if separated:  # ‖p_i − p_j‖ ≥ s' at every Radau point (t0: the starts meet d_min)
        g.append(ca.vec(gap2) / (SEPARATION_MARGIN * problem.min_separation) ** 2)
        lbg.append(np.ones(len(pairs) * d * N))
        ubg.append(np.full(len(pairs) * d * N, np.inf))

    if sited:  # every Radau point keeps out of the regions (the spline: check_path)
        g.append(ca.vec(clr) / length_scale(problem))
        lbg.append(np.zeros(len(clear) * N))
        ubg.append(np.full(len(clear) * N, np.inf))

    # bounds: x(t0) fixed; diag(Σ) ≥ floor; p in the domain if asked
    diag = 2 + np.flatnonzero(i_tri == j_tri)
    scale = max(
        float(np.max(np.diag(problem.Sigma0))),
        float(np.max(np.diag(problem.Q))) / max(float(np.max(np.abs(problem.A))), 1e-3),
    )
    lx = np.full((N + 1, nx), -np.inf)
    ux = np.full((N + 1, nx), np.inf)
    lxi = np.full((N, d - 1, nx), -np.inf)
    uxi = np.full((N, d - 1, nx), np.inf)
    floor = SIGMA_FLOOR * (scale if form == "covariance" else 1.0 / scale)
    lx[:, diag + r - 2] = floor
    lxi[:, :, diag + r - 2] = floor
    if problem.stay_in_domain:
        lx[:, :r] = np.tile(bounds[:, 0], m)
        ux[:, :r] = np.tile(bounds[:, 1], m)
    x0 = np.concatenate([np.ravel(problem.p0), to_state(problem.Sigma0, form)])
    lx[0], ux[0] = x0, x0
    lbx = np.concatenate([lx.ravel(), lxi.ravel(), np.full(r * N * d, -np.inf)])
    ubx = np.concatenate([ux.ravel(), uxi.ravel(), np.full(r * N * d, np.inf)])

    gg = ca.vertcat(*g)
    opts: dict[str, Any] = {
        "ipopt": ipopt,
        "print_time": False,
    }
    callback = _Iterations(nw, gg.numel(), progress)  # also enforces deadlines
    opts["iteration_callback"] = callback
    solver = ca.nlpsol("direct", "ipopt", {"x": w, "f": obj_scale * J, "g": gg}, opts)
    return Transcription(
        problem=problem,
        mesh=mesh,
        scheme=scheme,
        obj_scale=obj_scale,
        solver=solver,
        lbx=lbx,
        ubx=ubx,
        lbg=np.concatenate(lbg),
        ubg=np.concatenate(ubg),
        n_defect=nx * d * N,
        form=form,
        callback=callback,
    )


# --------------------------------------------------------------------------- progress


class _Iterations(ca.Callback):
    """IPOPT iteration callback: one line per iteration to ``progress``; stops at a deadline."""

    def __init__(self, nx: int, ng: int, progress: Progress | None):
        ca.Callback.__init__(self)
        self.nx, self.ng = nx, ng
        self.progress = progress
        self.reset("", 1.0, None, None)
        self.construct("iterations", {})

    def reset(self, label: str, obj_scale: float, lbg, ubg, deadline: float | None = None) -> None:
        """Start counting a new solve; objectives are reported unscaled.

        ``deadline`` is a ``time.perf_counter()`` value after which IPOPT is
        stopped (it returns ``User_Requested_Stop``).
        """
        self.label, self.obj_scale, self.lbg, self.ubg = label, obj_scale, lbg, ubg
        self.deadline = deadline
        self.iteration = -1

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        self.iteration += 1
        stop = self.deadline is not None and time.perf_counter() > self.deadline
        if self.progress is None:
            return [int(stop)]
        g = np.asarray(arg[2]).ravel()
        inf = 0.0
        if self.lbg is not None and g.size:
            inf = float(max(np.max(self.lbg - g), np.max(g - self.ubg), 0.0))
        self.progress(
            f"{self.label}iter {self.iteration:4d}  "
            f"objective {float(arg[1]) / self.obj_scale:.10g}  infeasibility {inf:.2e}"
        )
        return [int(stop)]


# --------------------------------------------------------------------------- one NLP solve


@dataclass(eq=False)
class NLPResult:
    """One IPOPT solve of a :class:`Transcription`.

    Attributes
    ----------
    w, lam_g, lam_x : ndarray
        Primal solution and multipliers (of the scaled NLP).
    cost : float
        The NLP's own value of J (unscaled).
    status : str
        IPOPT's return status.
    iterations : int
    time : float
        Wall-clock seconds.
    """

    w: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    cost: float
    status: str
    iterations: int
    time: float

    @property
    def converged(self) -> bool:
        return self.status in CONVERGED


@one_line_out_of_memory("IPOPT on the collocation NLP")
def solve_nlp(
    nlp: Transcription,
    w0: np.ndarray,
    *,
    label: str = "",
    deadline: float | None = None,
) -> NLPResult:
    """Solve the NLP from ``w0``; stop at ``deadline`` (a ``time.perf_counter()`` value)."""
    nlp.callback.reset(label, nlp.obj_scale, nlp.lbg, nlp.ubg, deadline)
    args: dict[str, Any] = {
        "x0": w0,
        "lbx": nlp.lbx,
        "ubx": nlp.ubx,
        "lbg": nlp.lbg,
        "ubg": nlp.ubg,
    }
    clock = Stopwatch()
    with guard():  # SIGINT/SIGTERM inside IPOPT end the solve (CasADi would swallow them)
        out = nlp.solver(**args)
    stats = nlp.solver.stats()
    return NLPResult(
        w=np.asarray(out["x"]).ravel(),
        lam_g=np.asarray(out["lam_g"]).ravel(),
        lam_x=np.asarray(out["lam_x"]).ravel(),
        cost=float(out["f"]) / nlp.obj_scale,
        status=str(stats.get("return_status", "unknown")),
        iterations=int(stats.get("iter_count", -1)),
        time=clock.elapsed,
    )


@dataclass(eq=False)
class Samples:
    """The NLP's answer at the nodes ``t0`` and every Radau point, time-first.

    Attributes
    ----------
    t : ndarray, shape (K,)
        ``K = N d + 1``.
    p, u : ndarray, shape (K, 2), a team's (K, m, 2)
        Positions and ``u = ṗ`` of the collocation polynomial.
    Sigma : ndarray, shape (K, n, n)
        The NLP's Σ (the evaluator's is in the Solution).
    lam : ndarray, shape (K, 2), a team's (K, m, 2)
    Lam : ndarray, shape (K, n, n)
        Costates from the multipliers of the collocation equations.
    """

    t: np.ndarray
    p: np.ndarray
    u: np.ndarray
    Sigma: np.ndarray
    lam: np.ndarray
    Lam: np.ndarray


def samples(nlp: Transcription, res: NLPResult) -> Samples:
    """Node values, velocities and multiplier costates of a solve."""
    sch, n, N, d, nx = nlp.scheme, nlp.problem.n, nlp.N, nlp.scheme.degree, nlp.nx
    X, _ = nlp.split(res.w)
    r = _robots(nlp.problem)  # 2, or a team's 2m
    shape = (-1, 2) if r == 2 else (-1, r // 2, 2)
    h = np.diff(nlp.mesh)
    T = nlp.node_times()
    P = X[..., :r]  # (N, d + 1, r)
    pdot = np.einsum("krc,rj->kjc", P, sch.C) / h[:, None, None]  # (N, d, r)
    pdot0 = sch.dx0 @ P[0] / h[0]
    # λ(t_kj) = −μ_kj / (B_j s); packed off-diagonal multipliers are 2 Λ_ij
    mu = res.lam_g[: nlp.n_defect].reshape(N, d, nx)
    costate = -mu / (sch.B[None, :, None] * nlp.obj_scale)
    i, j = triu(n)
    costate[..., r:] *= np.where(i == j, 1.0, 0.5)
    # at t0: the degree-(d − 1) interpolant of interval 0's Radau values
    L0 = _interpolation_weights(sch.tau[1:], 0.0)
    c0 = L0 @ costate[0]
    flat = np.concatenate([c0[None], costate.reshape(N * d, nx)])
    Sigma = from_state(np.concatenate([X[0, :1, r:], X[:, 1:, r:].reshape(N * d, -1)]), n, nlp.form)
    return Samples(
        t=np.concatenate([[T[0, 0]], T[:, 1:].ravel()]),
        p=np.concatenate([P[0, :1], P[:, 1:].reshape(N * d, r)]).reshape(shape),
        u=np.concatenate([pdot0[None], pdot.reshape(N * d, r)]).reshape(shape),
        Sigma=Sigma,
        lam=flat[:, :r].reshape(shape),
        Lam=costate_from_state(unpack(flat[:, r:], n), Sigma, nlp.form),
    )


def _interpolation_weights(nodes: np.ndarray, s: float) -> np.ndarray:
    """Weights ``ℓ_r(s)`` of the Lagrange interpolant through ``nodes``, shape (len(nodes),)."""
    w = np.ones(nodes.size)
    for r in range(nodes.size):
        for q in range(nodes.size):
            if q != r:
                w[r] *= (s - nodes[q]) / (nodes[r] - nodes[q])
    return w


# --------------------------------------------------------------------------- mesh


def stiffness_rates(problem: Problem) -> tuple[float, float]:
    """Rates (1/s) of the Riccati equation (6): at the start and near equilibrium.

    With ``‖C(p)‖² ≤ n K²`` for any p:

    - start: ``2‖A‖ + 2 λ_max(Σ0) n K² / R`` (the decay of Σ0 under the sensor);
    - equilibrium: ``√(‖A‖² + λ_max(Q) n K² / R)`` (the scalar Riccati
      equation's linearisation at its fixed point).
    """
    nK2 = problem.n * problem.basis.K**2
    # a team: m readings, each at most as noisy as R's smallest eigenvalue
    R = problem.R if problem.m == 1 else float(np.linalg.eigvalsh(problem.R_matrix)[0])
    if problem.m > 1:
        nK2 *= problem.m
    a = float(np.linalg.norm(problem.A, 2))
    start = 2 * a + 2 * float(np.linalg.eigvalsh(problem.Sigma0)[-1]) * nK2 / R
    eq = math.sqrt(a**2 + float(np.linalg.eigvalsh(problem.Q)[-1]) * nK2 / R)
    return start, eq


def default_mesh(problem: Problem, intervals: int | None = None, *, grading: float = 1.25):
    """Interval boundaries from t0 to tf, shape (N + 1,).

    Intervals of length ``h_max = min(duration / 50, 2 / rate_eq)``, graded
    geometrically (ratio ``grading``) down to ``1 / rate_start`` at t0, where
    the initial covariance decays fastest (:func:`stiffness_rates`). With
    ``intervals`` given, that many uniform intervals.
    """
    t0, tf = problem.t0, problem.tf
    if intervals is not None:
        return np.linspace(t0, tf, intervals + 1)
    r_start, r_eq = stiffness_rates(problem)
    h_max = min(problem.duration / 50, 2.0 / r_eq)
    h = min(1.0 / r_start, h_max)
    steps = []
    while h < h_max and sum(steps) < problem.duration / 4:
        steps.append(h)
        h *= grading
    rest = problem.duration - sum(steps)
    k = max(1, math.ceil(rest / h_max - 1e-9))
    graded = t0 + np.cumsum(steps)
    uniform = t0 + sum(steps) + rest * np.arange(1, k + 1) / k
    return np.concatenate([[t0], graded, uniform])


def extended_guess(nlp: Transcription, nodes: Samples, time_map) -> np.ndarray:
    """Decision vector for ``nlp`` from a solution ``nodes`` on another horizon or mesh.

    Parameters
    ----------
    nlp : Transcription
    nodes : Samples
    time_map : callable
        ``t -> (s(t), ds/dt)``: the times of ``nodes`` that stand in for the node
        times ``t`` (e.g. :meth:`fieldwatch.methods.direct.SteadyMotion.time_map`,
        or a uniform rescaling). p and Σ are interpolated at ``s(t)`` (cubic
        Hermite, cubic spline), ``u`` is ``ds/dt`` times the path's velocity there.
    """
    from scipy.interpolate import CubicHermiteSpline, CubicSpline

    T = nlp.node_times()
    r = _robots(nlp.problem)
    path = CubicHermiteSpline(nodes.t, nodes.p.reshape(-1, r), nodes.u.reshape(-1, r), axis=0)
    state = CubicSpline(nodes.t, to_state(nodes.Sigma, nlp.form), axis=0)
    s, rate = time_map(T)
    X = np.concatenate([path(s), state(s)], axis=-1)
    U = rate[:, 1:, None] * path.derivative()(s[:, 1:])
    return nlp.join(X, U)


# --------------------------------------------------------------------------- checks on the answer


def costate_figures(problem: Problem, nlp: Transcription, nodes: Samples) -> dict[str, float]:
    """How well the multiplier costates satisfy the necessary conditions (16).

    - ``costate_u_residual``: ``max ‖u + λ/w_u‖ / max ‖u‖`` (the minimiser of
      H; meaningful where no constraint is active);
    - ``costate_ode_residual_lam``, ``costate_ode_residual_Lam``: relative
      residual of ``λ̇`` and ``Λ̇`` of eq. (16), the derivative taken from the
      collocation polynomial through the costate values of each interval;
    - ``hamiltonian_drift``: ``(max H − min H) / |mean H|`` of the Hamiltonian
      (8) with the actual ``u`` (constant along an optimum: autonomous, fixed tf).
    """
    pr, sch = problem, nlp.scheme
    d, N = sch.degree, nlp.N
    nc = NecessaryConditions(pr)
    L = nc.layout
    y = L.stack(nodes.Sigma, nodes.p, nodes.Lam, nodes.lam)
    dy = nc.rhs(nodes.t, y)
    h = np.diff(nlp.mesh)
    idx = np.arange(N)[:, None] * d + np.arange(d + 1)  # samples of interval k: τ_0..τ_d
    out: dict[str, float] = {}
    for key, rows in (("lam", L.lam), ("Lam", L.Lam)):
        z = y[rows].T  # (K, ·)
        est = np.einsum("krc,rj->kjc", z[idx], sch.C) / h[:, None, None]
        ref = dy[rows].T[idx[:, 1:]]
        scale = max(float(np.max(np.abs(ref))), np.finfo(float).tiny)
        out[f"costate_ode_residual_{key}"] = float(np.max(np.abs(est - ref)) / scale)
    speed = float(np.max(np.linalg.norm(nodes.u, axis=-1)))
    w = pr.control_weight if pr.m == 1 else pr.weights[:, None]  # a team's u_j = −λ_j / w_j
    out["costate_u_residual"] = float(
        np.max(np.linalg.norm(nodes.u + nodes.lam / w, axis=-1)) / max(speed, 1e-300)
    )
    H = hamiltonian(pr, nodes)
    out["hamiltonian_drift"] = float((H.max() - H.min()) / max(abs(float(H.mean())), 1e-300))
    return out


def hamiltonian(problem: Problem, nodes: Samples) -> np.ndarray:
    """Hamiltonian (8) ``tr(Σ̇Λ) + λᵀu + ½ w_u ‖u‖² + tr(MΣ)`` at the samples, shape (K,);
    a team's ``tr(Σ̇Λ) + Σ_j (λ_jᵀu_j + ½ w_j ‖u_j‖²) + tr(MΣ)`` (docs/model.md)."""
    pr = problem
    if pr.m > 1:
        H_ = pr.H(nodes.p)  # (K, m, n)
        G = nodes.Sigma @ np.swapaxes(H_, -1, -2)
        AS = np.asarray(pr.A) @ nodes.Sigma
        dS = AS + np.swapaxes(AS, -1, -2) - G @ pr.R_inv @ np.swapaxes(G, -1, -2) + pr.Q
        H = np.einsum("kij,kji->k", dS, nodes.Lam) + np.sum(nodes.lam * nodes.u, axis=(1, 2))
        H = H + 0.5 * np.einsum("j,kja->k", pr.weights, nodes.u**2)
        if pr.cost == "running":
            H = H + np.einsum("ij,kji->k", np.asarray(pr.M), nodes.Sigma)
        return H
    dSigma = riccati_rhs(nodes.Sigma, pr.C(nodes.p), np.asarray(pr.A), np.asarray(pr.Q), pr.R)
    H = np.einsum("kij,kji->k", dSigma, nodes.Lam) + np.sum(nodes.lam * nodes.u, axis=1)
    H = H + 0.5 * pr.control_weight * np.sum(nodes.u**2, axis=1)
    if pr.cost == "running":
        H = H + np.einsum("ij,kji->k", np.asarray(pr.M), nodes.Sigma)
    return H


# --------------------------------------------------------------------------- scaling


def objective_scale(problem: Problem, mesh: np.ndarray, scheme: RadauScheme) -> float:
    """Factor on J so that the largest objective gradient at rest is 10.

    At rest (``u = 0``) the gradient of the running cost w.r.t. a node's
    packed Σ is ``h B_j w`` (``w`` the trace weights of M); for the terminal
    cost it is ``w`` at tf. The constraint Jacobian's entries are O(1)–O(10).
    An objective scaled to J ≈ 1 instead left IPOPT's inertia correction
    fighting noise on case C (tf = 20: 487 iterations and a worse local
    minimum, against 86–168 with this scale).
    """
    i, j = triu(problem.n)
    tw = float(np.max(np.abs(np.where(i == j, 1.0, 2.0) * np.asarray(problem.M)[i, j])))
    if problem.cost == "running":
        tw *= float(np.max(np.diff(mesh))) * float(np.max(scheme.B))
    return 10.0 / max(tw, 1e-300)
