"""The direct method: Radau collocation of the Riccati dynamics, solved by IPOPT via CasADi.

The optimal control problem (cost (4) or (5), dynamics ``ṗ = u`` and the
Riccati equation (6)) is transcribed into a nonlinear program:

- **States** ``x = [p (2), pack(Σ) (m)]`` (upper triangle of Σ,
  :mod:`fieldwatch.symmetric`), **control** ``u``, on a mesh of intervals;
  in each interval ``x`` is the degree-``d`` polynomial through its values at
  ``τ = 0`` and the ``d`` Radau IIA points (``τ_d = 1``), and the dynamics
  hold at the Radau points. Radau IIA is L-stable and stiffly accurate, which
  the Riccati equation needs when the sensor is strong (case C, K = 30):
  the trapezoidal rule is not, and its step equation has only negative roots
  once ``h Σ CᵀR⁻¹C Σ`` dominates.
- **Σ stays positive definite**: the diagonal of Σ is bounded below by a
  small positive number at every node. The implicit Radau stage equations for
  the quadratic Riccati right-hand side have, besides the physical root, a
  spurious one with negative variances (the trapezoidal transcription's
  negative cost came from such a root); the bounds exclude that branch while
  staying inactive at the physical solution. Positive definiteness of the
  answer is then checked twice: on the NLP's nodes (smallest eigenvalue) and
  by the evaluator, which integrates eq. (6) anew along the returned path. A
  Cholesky parametrisation would guarantee it by construction but turns the
  Riccati right-hand side into one that needs ``L⁻¹``; it was not needed.
- **The path is C¹**: ``ṗ`` is continuous across interval boundaries (one
  extra equality per boundary). The returned samples (the nodes, with ``u = ṗ``
  of the collocation polynomial) then define, through the cubic Hermite
  spline the evaluator builds, *exactly* the NLP's piecewise-cubic path (for
  ``d = 3``), and the Radau quadrature integrates ``½‖u‖²`` and ``tr(MΣ)``
  exactly on it: the only difference between the NLP's cost and the
  evaluator's is the collocation error of Σ, which the mesh controls.
- **Constraints** hold on the whole path, not only at the nodes: the speed
  limit ``‖u‖ ≤ u_max`` is imposed on the Bernstein coefficients of ``ṗ`` in
  each interval and the domain on the Bernstein coefficients of ``p`` (a
  polynomial lies in the convex hull of its Bernstein coefficients).
- **Costates** come from IPOPT's multipliers of the collocation equations:
  with the defect written as ``g_j = Σ_r C_rj x_r − h f(x_j, u_j)`` the NLP
  Lagrangian term ``μ_jᵀ g_j`` is the quadrature ``h B_j λ_jᵀ (f_j − ẋ_j)``
  of ``∫ λᵀ(f − ẋ) dt``, so ``λ(t_j) = −μ_j / (B_j s)`` with ``s`` the
  objective's scale factor; for Σ the packed multiplier of an off-diagonal
  entry is ``2 Λ_ij`` (``tr(Σ̇Λ)`` counts it twice).

Globalisation: several plain starts (robot held at p0, a smooth flight to
each basis centre, a small loop around the centres' centroid), each
re-costed by the evaluator; for long horizons each start is first solved on
a short horizon and its steady motion tiled over the full one (continuation
in tf). The lowest verified cost wins; every candidate is in the diagnostics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..errors import SolverError, invalid
from ..pmp import NecessaryConditions
from ..problem import Problem
from ..riccati import evaluate, riccati_rhs
from ..solution import Solution
from ..symmetric import pack, packed_size, triu, unpack
from ..trajectory import Path, path_from_callables
from .common import Progress, Stopwatch, no_progress, verify_trajectory

#: IPOPT return statuses counted as converged
CONVERGED = ("Solve_Succeeded",)

#: status codes of the returned Solution
STATUS_OK, STATUS_NOT_CONVERGED, STATUS_NOT_VERIFIED = 0, 1, 2

#: lower bound on the diagonal of Σ, relative to the largest of Σ0 and Q/|A|
SIGMA_FLOOR = 1e-8
SAFETY_BOX = None

#: NLP state for the covariance: Σ itself, or the information matrix P = Σ⁻¹
FORMS = ("covariance", "information")

#: loop start: radius as a fraction of the mean distance from the centroid to
#: the centres, and period in seconds
LOOP_RADIUS = 0.3
LOOP_PERIOD = 1.5

#: horizons longer than this (s) are solved by continuation: a short horizon first
CONTINUATION_HORIZON = 20.0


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
        for r, tr in enumerate(self.tau):
            for q, tq in enumerate(self.tau):
                if q != r:
                    L[:, r] *= (s[:, 0] - tq) / (tr - tq)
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


def _casadi_trace(problem: Problem, s: ca.SX, form: str) -> ca.SX:
    """``tr(MΣ)`` from the packed state: Σ itself, or ``P = Σ⁻¹``."""
    M = np.asarray(problem.M)
    if form == "covariance":
        i, j = triu(problem.n)
        return ca.dot(ca.DM(np.where(i == j, 1.0, 2.0) * M[i, j]), s)
    return ca.trace(ca.solve(_sym_unpack(s, problem.n), ca.DM(M)))


def to_state(Sigma: np.ndarray, form: str) -> np.ndarray:
    """Packed NLP state from Σ: shape (..., n, n) -> (..., m)."""
    return pack(Sigma if form == "covariance" else np.linalg.inv(Sigma))


def from_state(s: np.ndarray, n: int, form: str) -> np.ndarray:
    """Σ from the packed NLP state: shape (..., m) -> (..., n, n)."""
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
        return 2 + packed_size(self.problem.n)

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
        U = w[b:].reshape(N, d, 2)
        X = np.concatenate([Xb[:-1, None], Xi, Xb[1:, None]], axis=1)
        return X, U

    def join(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`split`."""
        Xb = np.concatenate([X[:, 0], X[-1:, -1]], axis=0)
        return np.concatenate([Xb.ravel(), X[:, 1:-1].ravel(), U.ravel()])

    def guess(self, path: Path) -> np.ndarray:
        """Decision vector along ``path``, with Σ integrated along it (eq. (6))."""
        T = self.node_times()
        d = self.scheme.degree
        flat = np.concatenate([T[:, :-1].ravel(), [T[-1, -1]]])
        ev = evaluate(self.problem, path, t_eval=flat, rtol=1e-8)
        Sig = to_state(ev.Sigma, self.form)
        S_nodes = np.concatenate([Sig[:-1].reshape(self.N, d, -1), Sig[(d)::d][:, None]], axis=1)
        X = np.concatenate([path.p(T.ravel()).reshape(T.shape + (2,)), S_nodes], axis=-1)
        U = path.u(T[:, 1:].ravel()).reshape(self.N, d, 2)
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
) -> Transcription:
    """Build the collocation NLP and its IPOPT solver.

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
    """
    n, d = problem.n, scheme.degree
    m = packed_size(n)
    nx = 2 + m
    N = mesh.size - 1
    h = np.diff(mesh)
    running = problem.cost == "running"
    wu = problem.control_weight
    i_tri, j_tri = triu(n)

    # one interval, in SX: defects, cost, C¹ data, Bernstein coefficients
    xs = ca.SX.sym("x", nx, d + 1)
    us = ca.SX.sym("u", 2, d)
    hs = ca.SX.sym("h")
    defects, cost = [], 0
    for jj in range(d):
        xj, uj = xs[:, jj + 1], us[:, jj]
        defects.append(xs @ ca.DM(scheme.C[:, jj]) - hs * _casadi_rhs(problem, xj, uj, form))
        ell = 0.5 * wu * ca.sumsqr(uj)
        if running:
            ell = ell + _casadi_trace(problem, xj[2:], form)
        cost = cost + hs * scheme.B[jj] * ell
    P = xs[:2, :]
    pdot0 = P @ ca.DM(scheme.dx0) / hs
    speed2 = ca.vertcat(
        *[ca.sumsqr(P @ ca.DM(scheme.bern_dot[i]) / hs) for i in range(d)]
    )  # ‖Bernstein coefficient of ṗ‖²
    bern_p = P @ ca.DM(scheme.bern[1:-1].T)  # interior Bernstein points of p, (2, d − 1)
    F = ca.Function(
        "interval",
        [xs, us, hs],
        [ca.vertcat(*defects), cost, pdot0, speed2, ca.vec(bern_p)],
    )
    Fm = F.map(N, "serial")

    nw = nx * (N + 1) + nx * N * (d - 1) + 2 * N * d
    w = ca.MX.sym("w", nw)
    a = nx * (N + 1)
    b = a + nx * N * (d - 1)
    Xb = ca.reshape(w[:a], nx, N + 1)
    Xi = ca.reshape(w[a:b], nx, N * (d - 1))
    U = ca.reshape(w[b:], 2, N * d)
    idx = np.empty((N, d + 1), dtype=int)
    idx[:, 0] = np.arange(N)
    idx[:, -1] = np.arange(1, N + 1)
    idx[:, 1:-1] = N + 1 + np.arange(N * (d - 1)).reshape(N, d - 1)
    Xs = ca.horzcat(Xb, Xi)[:, idx.ravel().tolist()]
    g_def, costs, pd0, sp2, bp = Fm(Xs, U, ca.DM(h).T)

    J = ca.sum2(costs)
    if not running:
        final = ca.Function("trace", [xs], [_casadi_trace(problem, xs[2:, -1], form)])
        J = J + final(Xs[:, -d - 1 :])
    g = [ca.vec(g_def)]
    lbg = [np.zeros(nx * d * N)]
    ubg = [np.zeros(nx * d * N)]
    if N > 1:  # ṗ continuous: ṗ_{k+1}(0) = u_{k, d}
        g.append(ca.vec(pd0[:, 1:] - U[:, d - 1 :: d][:, : N - 1]))
        lbg.append(np.zeros(2 * (N - 1)))
        ubg.append(np.zeros(2 * (N - 1)))
    if problem.u_max is not None:
        rows = [sp2[0, 0]] + [sp2[1:, k] for k in range(N)]  # b_0 of the first interval only
        g.append(ca.vertcat(*rows) / problem.u_max**2)
        count = 1 + (d - 1) * N
        lbg.append(np.full(count, -np.inf))
        ubg.append(np.ones(count))
    bounds = problem.domain.bounds
    if problem.stay_in_domain and d > 1:
        g.append(ca.vec(bp))
        lo = np.tile(bounds[:, 0], (d - 1) * N)
        hi = np.tile(bounds[:, 1], (d - 1) * N)
        lbg.append(lo)
        ubg.append(hi)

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
    lx[:, diag] = floor
    lxi[:, :, diag] = floor
    if problem.stay_in_domain:
        lx[:, :2] = bounds[:, 0]
        ux[:, :2] = bounds[:, 1]
    elif SAFETY_BOX is not None:
        margin = SAFETY_BOX * problem.basis.sigma
        lx[:, :2] = bounds[:, 0] - margin
        ux[:, :2] = bounds[:, 1] + margin
        lxi[:, :, :2] = bounds[:, 0] - margin
        uxi[:, :, :2] = bounds[:, 1] + margin
    x0 = np.concatenate([problem.p0, to_state(problem.Sigma0, form)])
    lx[0], ux[0] = x0, x0
    lbx = np.concatenate([lx.ravel(), lxi.ravel(), np.full(2 * N * d, -np.inf)])
    ubx = np.concatenate([ux.ravel(), uxi.ravel(), np.full(2 * N * d, np.inf)])

    gg = ca.vertcat(*g)
    opts: dict[str, Any] = {"ipopt": ipopt, "print_time": False, }
    callback = None
    if progress is not None:
        callback = _Iterations(nw, gg.numel(), progress)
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
    """IPOPT iteration callback: one line per iteration to ``progress``."""

    def __init__(self, nx: int, ng: int, progress: Progress):
        ca.Callback.__init__(self)
        self.nx, self.ng = nx, ng
        self.progress = progress
        self.reset("", 1.0, None, None)
        self.construct("iterations", {})

    def reset(self, label: str, obj_scale: float, lbg, ubg) -> None:
        """Start counting a new solve; objectives are reported unscaled."""
        self.label, self.obj_scale, self.lbg, self.ubg = label, obj_scale, lbg, ubg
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
        g = np.asarray(arg[2]).ravel()
        inf = 0.0
        if self.lbg is not None and g.size:
            inf = float(max(np.max(self.lbg - g), np.max(g - self.ubg), 0.0))
        self.progress(
            f"{self.label}iter {self.iteration:4d}  "
            f"objective {float(arg[1]) / self.obj_scale:.10g}  infeasibility {inf:.2e}"
        )
        return [0]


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


def solve_nlp(
    tr: Transcription,
    w0: np.ndarray,
    *,
    label: str = "",
    lam_g0: np.ndarray | None = None,
    lam_x0: np.ndarray | None = None,
) -> NLPResult:
    """Solve the NLP from ``w0`` (and multipliers, for a warm start)."""
    if tr.callback is not None:
        tr.callback.reset(label, tr.obj_scale, tr.lbg, tr.ubg)
    args: dict[str, Any] = {"x0": w0, "lbx": tr.lbx, "ubx": tr.ubx, "lbg": tr.lbg, "ubg": tr.ubg}
    if lam_g0 is not None:
        args["lam_g0"] = lam_g0
    if lam_x0 is not None:
        args["lam_x0"] = lam_x0
    clock = Stopwatch()
    out = tr.solver(**args)
    stats = tr.solver.stats()
    return NLPResult(
        w=np.asarray(out["x"]).ravel(),
        lam_g=np.asarray(out["lam_g"]).ravel(),
        lam_x=np.asarray(out["lam_x"]).ravel(),
        cost=float(out["f"]) / tr.obj_scale,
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
    p, u : ndarray, shape (K, 2)
        Positions and ``u = ṗ`` of the collocation polynomial.
    Sigma : ndarray, shape (K, n, n)
        The NLP's Σ (the evaluator's is in the Solution).
    lam : ndarray, shape (K, 2)
    Lam : ndarray, shape (K, n, n)
        Costates from the multipliers of the collocation equations.
    """

    t: np.ndarray
    p: np.ndarray
    u: np.ndarray
    Sigma: np.ndarray
    lam: np.ndarray
    Lam: np.ndarray


def samples(tr: Transcription, res: NLPResult) -> Samples:
    """Node values, velocities and multiplier costates of a solve."""
    sch, n, N, d, nx = tr.scheme, tr.problem.n, tr.N, tr.scheme.degree, tr.nx
    X, _ = tr.split(res.w)
    h = np.diff(tr.mesh)
    T = tr.node_times()
    P = X[..., :2]  # (N, d + 1, 2)
    pdot = np.einsum("krc,rj->kjc", P, sch.C) / h[:, None, None]  # (N, d, 2)
    pdot0 = sch.dx0 @ P[0] / h[0]
    # λ(t_kj) = −μ_kj / (B_j s); packed off-diagonal multipliers are 2 Λ_ij
    mu = res.lam_g[: tr.n_defect].reshape(N, d, nx)
    costate = -mu / (sch.B[None, :, None] * tr.obj_scale)
    i, j = triu(n)
    costate[..., 2:] *= np.where(i == j, 1.0, 0.5)
    # at t0: the degree-(d − 1) interpolant of interval 0's Radau values
    L0 = _interpolation_weights(sch.tau[1:], 0.0)
    c0 = L0 @ costate[0]
    flat = np.concatenate([c0[None], costate.reshape(N * d, nx)])
    Sigma = from_state(np.concatenate([X[0, :1, 2:], X[:, 1:, 2:].reshape(N * d, -1)]), n, tr.form)
    return Samples(
        t=np.concatenate([[T[0, 0]], T[:, 1:].ravel()]),
        p=np.concatenate([P[0, :1], P[:, 1:].reshape(N * d, 2)]),
        u=np.concatenate([pdot0[None], pdot.reshape(N * d, 2)]),
        Sigma=Sigma,
        lam=flat[:, :2],
        Lam=costate_from_state(unpack(flat[:, 2:], n), Sigma, tr.form),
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
    a = float(np.linalg.norm(problem.A, 2))
    start = 2 * a + 2 * float(np.linalg.eigvalsh(problem.Sigma0)[-1]) * nK2 / problem.R
    eq = math.sqrt(a**2 + float(np.linalg.eigvalsh(problem.Q)[-1]) * nK2 / problem.R)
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


# --------------------------------------------------------------------------- plain starts


def _smoothstep(t: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """``s = 3x² − 2x³`` with ``x = clip(t / T, 0, 1)``, and ``ds/dt``."""
    x = np.clip(np.asarray(t, dtype=float) / T, 0.0, 1.0)
    return 3 * x**2 - 2 * x**3, (6 * x - 6 * x**2) / T


def plain_starts(problem: Problem) -> list[tuple[str, Path]]:
    """Starting paths built from the scenario alone (no costate guess).

    - ``stay``: the robot held at p0;
    - ``line-i``: a smooth flight (``smoothstep``, at rest at both ends) from
      p0 to centre i (projected into the domain if the robot must stay in
      it), then held there; it takes
      ``dist / v`` seconds with ``v`` a tenth of the domain's diagonal per
      second, at most 40 % of the horizon and no faster than ``u_max``;
    - ``loop`` (two centres or more): a circle around the centres' centroid,
      radius ``LOOP_RADIUS`` times their mean distance to it, period
      ``LOOP_PERIOD`` (slowed to respect ``u_max``), entered smoothly from p0
      within 1 s.

    Returns
    -------
    list of (name, Path)
    """
    pr = problem
    t0, tf = pr.t0, pr.tf
    lo, hi = pr.domain.bounds[:, 0], pr.domain.bounds[:, 1]
    starts: list[tuple[str, Path]] = []
    p0 = np.asarray(pr.p0)

    def stay_p(t):
        return np.broadcast_to(p0, np.shape(t) + (2,)).copy()

    def stay_u(t):
        return np.zeros(np.shape(t) + (2,))

    starts.append(("stay", path_from_callables(stay_p, stay_u, t0, tf)))
    v_ref = pr.domain.size / 10
    for i, q in enumerate(pr.basis.centres):
        if pr.stay_in_domain:
            q = np.clip(q, lo, hi)
        dist = float(np.linalg.norm(q - p0))
        if dist == 0:
            continue
        T = min(dist / v_ref, 0.4 * pr.duration)
        if pr.u_max is not None:
            T = max(T, 1.5 * dist / (0.95 * pr.u_max))  # smoothstep peaks at 1.5 dist / T

        def line_p(t, q=q, T=T):
            s, _ = _smoothstep(np.asarray(t) - t0, T)
            return p0 + s[..., None] * (q - p0)

        def line_u(t, q=q, T=T):
            _, ds = _smoothstep(np.asarray(t) - t0, T)
            return ds[..., None] * (q - p0)

        starts.append((f"line-{i}", path_from_callables(line_p, line_u, t0, tf)))
    if pr.n >= 2:
        c = pr.basis.centres.mean(axis=0)
        r = LOOP_RADIUS * float(np.mean(np.linalg.norm(pr.basis.centres - c, axis=1)))
        if pr.stay_in_domain:
            c = np.clip(c, lo + r, hi - r) if np.all(hi - lo > 2 * r) else np.clip(c, lo, hi)
        om = 2 * np.pi / LOOP_PERIOD
        if pr.u_max is not None:
            om = min(om, 0.8 * pr.u_max / r)
        T_in = min(1.0, 0.2 * pr.duration)

        def circle(t):
            a = om * (np.asarray(t) - t0)
            return c + r * np.stack([np.cos(a), np.sin(a)], axis=-1), r * om * np.stack(
                [-np.sin(a), np.cos(a)], axis=-1
            )

        def loop_p(t):
            s, _ = _smoothstep(np.asarray(t) - t0, T_in)
            q, _ = circle(t)
            return (1 - s[..., None]) * p0 + s[..., None] * q

        def loop_u(t):
            s, ds = _smoothstep(np.asarray(t) - t0, T_in)
            q, dq = circle(t)
            return ds[..., None] * (q - p0) + s[..., None] * dq

        starts.append(("loop", path_from_callables(loop_p, loop_u, t0, tf)))
    return starts


# --------------------------------------------------------------------------- continuation in tf


@dataclass(frozen=True, eq=False)
class SteadyMotion:
    """The steady part of a short-horizon solution, to extend it over a longer horizon.

    Attributes
    ----------
    t_cut : float
        Where the steady part ends and the end effect (``u(tf) → 0``,
        ``Λ(tf) = 0``) begins.
    t_end : float
        The short horizon's tf.
    period : float or None
        Period of the motion before ``t_cut``; None when the robot is parked.
    mismatch : float
        RMS of ``p(t + period) − p(t)`` over the window, in domain units.
    rate : float
        Mean running cost per second over the last period before ``t_cut``.
    """

    t_cut: float
    t_end: float
    period: float | None
    mismatch: float
    rate: float

    def time_map(self, t: np.ndarray, tf: float) -> tuple[np.ndarray, np.ndarray]:
        """Times ``s(t)`` of the short solution that stand in for ``t ∈ [t0, tf]``, and ``ds/dt``.

        Head ``[t0, t_cut]`` as it is; the tail ``[t_cut, t_end]`` moved to the
        end of ``[t0, tf]``; between them the last period before ``t_cut``
        played ``k`` times, stretched to fill the gap exactly (so that the
        phase at the tail matches), or the robot held at ``t_cut`` if parked.
        """
        t = np.asarray(t, dtype=float)
        tail = self.t_end - self.t_cut
        gap = max(tf - tail - self.t_cut, 0.0)
        s = t.copy()
        rate = np.ones_like(t)
        mid = (t > self.t_cut) & (t < self.t_cut + gap)
        end = t >= self.t_cut + gap
        if self.period is None:
            s[mid], rate[mid] = self.t_cut, 0.0
        elif gap > 0:
            T = self.period
            k = max(1, round(gap / T))
            stretch = gap / k
            s[mid] = self.t_cut - T + T * np.mod((t[mid] - self.t_cut) / stretch, 1.0)
            rate[mid] = T / stretch
        s[end] = t[end] - gap
        return s, rate


def steady_motion(problem: Problem, S: Samples) -> SteadyMotion:
    """Find the period of a short-horizon solution's motion (or that it is parked).

    The window is ``[t0 + 0.3 H, tf − 0.15 H]`` (``H`` the short horizon),
    past the start transient and before the end effect. The period is the
    smallest shift ``T`` whose mean squared mismatch ``‖p(t + T) − p(t)‖²``
    is a local minimum below 5 % of the positions' variance in the window and
    within a factor 2 of the smallest such mismatch or below 10⁻³ of the
    variance (a loop that repeats three slightly different laps is taken by
    its lap, not its triple period: the shorter period needs a smaller
    change of horizon in :func:`_match_periods`), refined on the continuous
    path.
    """
    from scipy.interpolate import CubicHermiteSpline

    t0, tf = S.t[0], S.t[-1]
    H = tf - t0
    w0, w1 = t0 + 0.3 * H, tf - 0.15 * H
    path = CubicHermiteSpline(S.t, S.p, S.u, axis=0)
    tw = np.linspace(w0, w1, 1201)
    pw = path(tw)
    var = float(np.mean(np.sum((pw - pw.mean(axis=0)) ** 2, axis=1)))
    ell = _running_cost(problem, S)

    def mean_rate(a: float, b: float) -> float:
        k = (S.t >= a) & (S.t <= b)
        return float(np.trapezoid(ell[k], S.t[k]) / max(S.t[k][-1] - S.t[k][0], 1e-300))

    if var <= (1e-3 * problem.domain.size) ** 2:
        return SteadyMotion(w1, tf, None, math.sqrt(var), float(np.interp(w1, S.t, ell)))
    dt = tw[1] - tw[0]
    shifts = np.arange(3, tw.size // 2)
    E = np.array([np.mean(np.sum((pw[s:] - pw[:-s]) ** 2, axis=1)) for s in shifts])
    minima = [
        i
        for i in range(1, E.size - 1)
        if E[i] <= E[i - 1] and E[i] <= E[i + 1] and E[i] < 0.05 * var
    ]
    if not minima:
        return SteadyMotion(w1, tf, None, math.sqrt(var), float(np.interp(w1, S.t, ell)))
    best = min(E[i] for i in minima)
    i = next(i for i in minima if E[i] <= max(2 * best, 1e-3 * var))

    def mismatch(T: float) -> float:  # on the continuous path, for a precise period
        ts = np.linspace(w0, w1 - T, 1201)
        return float(np.mean(np.sum((path(ts + T) - path(ts)) ** 2, axis=1)))

    from scipy.optimize import minimize_scalar

    opt = minimize_scalar(
        mismatch,
        bounds=(shifts[i - 1] * dt, shifts[i + 1] * dt),
        method="bounded",
        options={"xatol": 1e-9 * H},
    )
    T = float(opt.x)
    return SteadyMotion(w1, tf, T, math.sqrt(float(opt.fun)), mean_rate(w1 - T, w1))


def _running_cost(problem: Problem, S: Samples) -> np.ndarray:
    """``½ w_u ‖u‖² + tr(MΣ)`` (running cost) or ``½ w_u ‖u‖²`` at the samples."""
    ell = 0.5 * problem.control_weight * np.sum(S.u**2, axis=1)
    if problem.cost == "running":
        ell = ell + np.einsum("ij,kji->k", np.asarray(problem.M), S.Sigma)
    return ell


def extended_guess(tr: Transcription, S: Samples, time_map) -> tuple[np.ndarray, np.ndarray]:
    """Primal and multiplier start for ``tr`` from another solution ``S``.

    Parameters
    ----------
    tr : Transcription
    S : Samples
        A solution on another horizon or mesh.
    time_map : callable
        ``t -> (s(t), ds/dt)``: the times of ``S`` that stand in for ``t``
        (e.g. :meth:`SteadyMotion.time_map`, or a uniform scaling).

    Returns
    -------
    w0 : ndarray
        States and controls at the node times mapped by ``time_map``.
    lam_g0 : ndarray
        Multipliers of the collocation equations from the costates the same
        way (the inverse of the scaling in :func:`samples`); zero for the
        other constraints.
    """
    from scipy.interpolate import CubicHermiteSpline, CubicSpline

    T = tr.node_times()
    path = CubicHermiteSpline(S.t, S.p, S.u, axis=0)
    sig = CubicSpline(S.t, to_state(S.Sigma, tr.form), axis=0)
    ft, rate = time_map(T)
    X = np.concatenate([path(ft), sig(ft)], axis=-1)
    U = rate[:, 1:, None] * path.derivative()(ft[:, 1:])
    n = tr.problem.n
    i, j = triu(n)
    Pi = pack(costate_to_state(S.Lam, S.Sigma, tr.form))
    costate = CubicSpline(S.t, np.concatenate([S.lam, Pi], axis=1), axis=0)(ft[:, 1:])
    costate[..., 2:] *= np.where(i == j, 1.0, 2.0)
    mu = -costate * tr.scheme.B[None, :, None] * tr.obj_scale
    lam_g0 = np.zeros(tr.lbg.size)
    lam_g0[: tr.n_defect] = mu.ravel()
    return tr.join(X, U), lam_g0


# --------------------------------------------------------------------------- checks on the answer


def costate_figures(problem: Problem, tr: Transcription, S: Samples) -> dict[str, float]:
    """How well the multiplier costates satisfy the necessary conditions (16).

    - ``costate_u_residual``: ``max ‖u + λ/w_u‖ / max ‖u‖`` (the minimiser of
      H; meaningful where no constraint is active);
    - ``costate_ode_residual_lam``, ``costate_ode_residual_Lam``: relative
      residual of ``λ̇`` and ``Λ̇`` of eq. (16), the derivative taken from the
      collocation polynomial through the costate values of each interval;
    - ``hamiltonian_drift``: ``(max H − min H) / |mean H|`` of the Hamiltonian
      (8) with the actual ``u`` (constant along an optimum: autonomous, fixed tf).
    """
    pr, sch = problem, tr.scheme
    d, N = sch.degree, tr.N
    nc = NecessaryConditions(pr)
    L = nc.layout
    y = L.stack(S.Sigma, S.p, S.Lam, S.lam)
    dy = nc.rhs(S.t, y)
    h = np.diff(tr.mesh)
    idx = np.arange(N)[:, None] * d + np.arange(d + 1)  # samples of interval k: τ_0..τ_d
    out: dict[str, float] = {}
    for key, rows in (("lam", L.lam), ("Lam", L.Lam)):
        z = y[rows].T  # (K, ·)
        est = np.einsum("krc,rj->kjc", z[idx], sch.C) / h[:, None, None]
        ref = dy[rows].T[idx[:, 1:]]
        scale = max(float(np.max(np.abs(ref))), np.finfo(float).tiny)
        out[f"costate_ode_residual_{key}"] = float(np.max(np.abs(est - ref)) / scale)
    speed = float(np.max(np.linalg.norm(S.u, axis=1)))
    out["costate_u_residual"] = float(
        np.max(np.linalg.norm(S.u + S.lam / pr.control_weight, axis=1)) / max(speed, 1e-300)
    )
    H = hamiltonian(pr, S)
    out["hamiltonian_drift"] = float((H.max() - H.min()) / max(abs(float(H.mean())), 1e-300))
    return out


def hamiltonian(problem: Problem, S: Samples) -> np.ndarray:
    """Hamiltonian (8) ``tr(Σ̇Λ) + λᵀu + ½ w_u ‖u‖² + tr(MΣ)`` at the samples, shape (K,)."""
    pr = problem
    dSigma = riccati_rhs(S.Sigma, pr.C(S.p), np.asarray(pr.A), np.asarray(pr.Q), pr.R)
    H = np.einsum("kij,kji->k", dSigma, S.Lam) + np.sum(S.lam * S.u, axis=1)
    H = H + 0.5 * pr.control_weight * np.sum(S.u**2, axis=1)
    if pr.cost == "running":
        H = H + np.einsum("ij,kji->k", np.asarray(pr.M), S.Sigma)
    return H


# --------------------------------------------------------------------------- the solver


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


def _ipopt_options(tol: float, max_iter: int, verbose: bool) -> dict[str, Any]:
    return {
        "tol": tol,
        "max_iter": max_iter,
        "mu_strategy": "adaptive",
        "print_level": 5 if verbose else 0,
        "sb": "yes",
    }


def _resolve_starts(problem: Problem, starts: Any) -> list[tuple[str, Path]]:
    """``(name, path)`` pairs from start names and/or paths."""
    available = plain_starts(problem)
    if starts is None:
        return available
    if isinstance(starts, (str, Path)):
        starts = [starts]
    names = dict(available)
    out: list[tuple[str, Path]] = []
    for k, s in enumerate(starts):
        if isinstance(s, Path):
            out.append((f"path-{k}", path_from_callables(s.p, s.u, problem.t0, problem.tf)))
        elif isinstance(s, str):
            if s not in names:
                raise invalid("starts", f"[{k}] must be one of {sorted(names)}; got {s!r}")
            out.append((s, names[s]))
        else:
            raise TypeError(
                f"starts[{k}] must be a start name or a fieldwatch.Path; got {type(s).__name__}"
            )
    if not out:
        raise invalid("starts", "must name at least one start")
    return out


def _record(name: str, horizon: float, tr: Transcription, res: NLPResult) -> dict[str, Any]:
    return {
        "start": name,
        "horizon": horizon,
        "intervals": tr.N,
        "nlp_cost": res.cost,
        "status": res.status,
        "iterations": res.iterations,
        "time": res.time,
    }


@dataclass(eq=False)
class _Final:
    """A full-horizon candidate, verified."""

    name: str
    tr: Transcription
    res: NLPResult
    S: Samples
    ev: Any
    figures: dict[str, Any]
    failures: list[str]
    record: dict[str, Any]

    @property
    def ok(self) -> bool:
        return self.res.converged and not self.failures


def solve_direct(
    problem: Problem,
    *,
    starts: Sequence[str | Path] | None = None,
    intervals: int | None = None,
    degree: int = 3,
    tol: float = 1e-8,
    max_iter: int = 3000,
    verbose: bool = False,
    progress: Progress | None = None,
    form: str = "covariance",
    continuation: float | None = None,
    extend: int = 1,
    refine: int = 1,
    raise_on_failure: bool = False,
) -> Solution:
    """Solve the monitoring problem by Radau collocation and IPOPT (the direct method).

    Minimises cost (4) or (5) subject to ``ṗ = u``, the Riccati equation (6)
    and, where the problem sets them, ``‖u‖ ≤ u_max`` and ``p ∈ Q``; see the
    module docstring for the transcription.

    Parameters
    ----------
    problem : Problem
    starts : sequence of str or Path, optional
        Starting paths: names from :func:`plain_starts` (``"stay"``,
        ``"line-0"``, ..., ``"loop"``) or :class:`~fieldwatch.trajectory.Path`
        objects. Default: every plain start. No costate guess is needed.
    intervals : int, optional
        Number of uniform mesh intervals; default :func:`default_mesh`
        (graded near t0 where Σ0 decays fast).
    degree : int
        Radau collocation degree ``d`` (the path is piecewise cubic for 3,
        which the evaluator's Hermite spline reproduces exactly).
    tol : float
        IPOPT's tolerance.
    max_iter : int
        IPOPT's iteration limit per solve.
    verbose : bool
        Print IPOPT's own log.
    progress : callable, optional
        Receives one-line messages: which start, then each IPOPT iteration
        (``iter``, objective J, constraint violation).
    form : {"covariance", "information"}
        NLP state for the covariance: ``pack(Σ)`` or ``pack(Σ⁻¹)``.
    continuation : float, optional
        Short horizon (s) for continuation in tf: each start is solved on
        ``[t0, t0 + continuation]``, its steady motion (a period, or parking)
        is tiled over the full horizon and the best ``extend`` of them are
        solved on it. Default: 20 s when the horizon is longer than 40 s; 0
        turns it off.
    extend : int
        Number of short-horizon solutions extended to the full horizon
        (lowest estimated full cost first).
    refine : int
        Mesh refinements (halving every interval) allowed when the NLP's cost
        and the evaluator's differ by more than the verification tolerance.
    raise_on_failure : bool
        Raise :class:`~fieldwatch.errors.SolverError` instead of returning an
        unsuccessful Solution.

    Returns
    -------
    Solution
        ``method="direct"``; ``t`` (K,) are t0 and every Radau point,
        ``p``, ``u`` (K, 2) the collocation path (``u = ṗ``), ``Sigma``
        (K, n, n) and ``trace_MSigma`` (K,) from the evaluator, ``lam``
        (K, 2) and ``Lam`` (K, n, n) the multiplier costates, ``H`` (K,) the
        Hamiltonian (8). ``success`` is True only when IPOPT converged and
        :func:`~fieldwatch.solvers.common.verify_trajectory` found no failure;
        the cost and its parts are the evaluator's. ``verification`` holds
        the evaluator's figures, IPOPT's status and iterations and
        :func:`costate_figures`; ``diagnostics["candidates"]`` every start
        tried (cost, status, iterations, time).
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a fieldwatch.Problem; got {type(problem).__name__}")
    if isinstance(degree, bool) or not isinstance(degree, int) or degree < 2:
        raise invalid("degree", f"must be an integer >= 2; got {degree!r}")
    if intervals is not None and (
        isinstance(intervals, bool) or not isinstance(intervals, int) or intervals < 1
    ):
        raise invalid("intervals", f"must be a positive integer; got {intervals!r}")
    if not (isinstance(tol, (int, float)) and 0 < tol < 1):
        raise invalid("tol", f"must be a number in (0, 1); got {tol!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        raise invalid("max_iter", f"must be a positive integer; got {max_iter!r}")
    if form not in FORMS:
        raise invalid("form", f"must be one of {list(FORMS)}; got {form!r}")
    if continuation is not None and not (
        isinstance(continuation, (int, float)) and continuation >= 0
    ):
        raise invalid("continuation", f"must be a number >= 0; got {continuation!r}")
    for name, value in (("extend", extend), ("refine", refine)):
        if isinstance(value, bool) or not isinstance(value, int) or value < (name == "extend"):
            raise invalid(name, f"must be an integer >= {int(name == 'extend')}; got {value!r}")
    paths = _resolve_starts(problem, starts)

    clock = Stopwatch()
    say = progress or no_progress
    scheme = radau_scheme(degree)
    ipopt = _ipopt_options(tol, max_iter, verbose)
    H_short = continuation
    if H_short is None:
        H_short = CONTINUATION_HORIZON if problem.duration > 2 * CONTINUATION_HORIZON else 0.0
    use_continuation = 0 < H_short < problem.duration and intervals is None
    records: list[dict[str, Any]] = []
    finals: list[_Final] = []
    diag: dict[str, Any] = {"degree": degree, "form": form, "candidates": records}

    def build(pr: Problem, mesh: np.ndarray) -> Transcription:
        return transcribe(
            pr,
            mesh,
            scheme,
            obj_scale=objective_scale(pr, mesh, scheme),
            ipopt=ipopt,
            form=form,
            progress=progress,
        )

    def finish(name: str, tr: Transcription, res: NLPResult, record: dict[str, Any]) -> _Final:
        S = samples(tr, res)
        say(f"direct {name}: verifying J = {res.cost:.10g} with the evaluator")
        ev, figures, failures = verify_trajectory(problem, S.t, S.p, S.u, res.cost)
        record.update(
            cost=ev.cost, verified=res.converged and not failures, failures=list(failures)
        )
        return _Final(name, tr, res, S, ev, figures, failures, record)

    if not use_continuation:
        tr = build(problem, default_mesh(problem, intervals))
        for k, (name, path) in enumerate(paths):
            say(f"direct: start {name} ({k + 1}/{len(paths)}), {tr.N} intervals")
            res = solve_nlp(tr, tr.guess(path), label=f"direct {name}: ")
            rec = _record(name, problem.duration, tr, res)
            records.append(rec)
            finals.append(finish(name, tr, res, rec))
    else:
        short = problem.replace(tf=problem.t0 + H_short)
        tr_s = build(short, default_mesh(short))
        shorts = []
        for k, (name, path) in enumerate(paths):
            say(
                f"direct: start {name} ({k + 1}/{len(paths)}) on the short horizon "
                f"{H_short:g} s, {tr_s.N} intervals"
            )
            sp = path_from_callables(path.p, path.u, short.t0, short.tf)
            res = solve_nlp(tr_s, tr_s.guess(sp), label=f"direct {name} (short): ")
            S = samples(tr_s, res)
            motion = steady_motion(short, S)
            # the short solution's cost, plus its steady rate over the added time
            estimate = res.cost + motion.rate * (problem.tf - short.tf)
            rec = _record(name, H_short, tr_s, res)
            rec.update(period=motion.period, rate=motion.rate, estimated_cost=estimate)
            records.append(rec)
            shorts.append((estimate, name, S, motion, res.converged))
        shorts.sort(key=lambda c: (not c[4], c[0]))
        tr = build(problem, default_mesh(problem))
        diag["continuation"] = {"short_horizon": H_short, "short_intervals": tr_s.N}
        for estimate, name, S, motion, _ in shorts[:extend]:
            if motion.period is not None:
                S, motion = _match_periods(problem, S, motion, build, records, name, say)
            what = "parked" if motion.period is None else f"period {motion.period:.6g} s"
            say(
                f"direct: extending {name} ({what}, estimated J = {estimate:.8g}) to "
                f"{problem.duration:g} s, {tr.N} intervals"
            )
            w0, _ = extended_guess(tr, S, lambda t, m=motion: m.time_map(t, problem.tf))
            res = solve_nlp(tr, w0, label=f"direct {name}: ")
            rec = _record(name, problem.duration, tr, res)
            rec["extended_from"] = float(S.t[-1] - S.t[0])
            records.append(rec)
            finals.append(finish(name, tr, res, rec))

    best = _choose(finals)
    for _ in range(refine):
        only_mesh = best.res.converged and best.failures and all(
            "evaluator cost" in f for f in best.failures
        )
        if not only_mesh:
            break
        mesh = np.sort(np.concatenate([best.tr.mesh, 0.5 * (best.tr.mesh[1:] + best.tr.mesh[:-1])]))
        tr = build(problem, mesh)
        say(f"direct {best.name}: refining the mesh to {tr.N} intervals")
        w0, _ = extended_guess(tr, best.S, lambda t: (t, np.ones_like(t)))
        res = solve_nlp(tr, w0, label=f"direct {best.name} (refined): ")
        rec = _record(best.name, problem.duration, tr, res)
        rec["refined"] = True
        records.append(rec)
        finals.append(finish(best.name, tr, res, rec))
        best = _choose(finals)

    sol = _solution(problem, best, diag, clock.elapsed)
    if raise_on_failure and not sol.success:
        raise SolverError(sol.message)
    return sol


def _match_periods(problem, S, motion, build, records, name, say):
    """Re-solve the short problem on ``tf − k T`` so that tiling it adds whole periods.

    Inserting a non-integer number of periods shifts the phase between the
    start transient and the end effect; spread over the inserted loops as a
    stretch, that left IPOPT creeping along the phase direction (a long curved
    valley) for hundreds of iterations on case C. A uniform rescaling of the
    short solution by up to ``T / 2H`` (≈ 5 %) converges in a few tens.
    """
    t0, H = problem.t0, float(S.t[-1] - S.t[0])
    k = max(1, round((problem.tf - t0 - H) / motion.period))
    H1 = problem.tf - t0 - k * motion.period
    if abs(H1 - H) <= 1e-9 * problem.duration or H1 <= 0.5 * H:
        return S, motion
    matched = problem.replace(tf=t0 + H1)
    tr_m = build(matched, default_mesh(matched))
    say(f"direct {name}: matching the short horizon to {k} periods: {H1:.6g} s")
    r = H / H1
    w0, _ = extended_guess(tr_m, S, lambda t: (t0 + (t - t0) * r, np.full_like(t, r)))
    res = solve_nlp(tr_m, w0, label=f"direct {name} (matched): ")
    rec = _record(name, H1, tr_m, res)
    S1 = samples(tr_m, res)
    m1 = steady_motion(matched, S1)
    rec.update(period=m1.period, rate=m1.rate)
    records.append(rec)
    if not res.converged or m1.period is None:
        return S, motion
    return S1, m1


def _choose(finals: list[_Final]) -> _Final:
    """Lowest verified cost; failing that, the lowest evaluator cost."""
    ok = [f for f in finals if f.ok]
    return min(ok or finals, key=lambda f: f.ev.cost)


def _solution(problem: Problem, best: _Final, diag: dict[str, Any], wall: float) -> Solution:
    tr, res, S, ev = best.tr, best.res, best.S, best.ev
    verification = dict(best.figures)
    verification.update(
        ipopt_status=res.status,
        ipopt_iterations=res.iterations,
        nlp_min_eig_Sigma=float(np.min(np.linalg.eigvalsh(S.Sigma)[:, 0])),
    )
    verification.update(costate_figures(problem, tr, S))
    diag.update(
        chosen=best.name,
        intervals=tr.N,
        h_min=float(np.min(np.diff(tr.mesh))),
        h_max=float(np.max(np.diff(tr.mesh))),
    )
    if best.ok:
        status, message = STATUS_OK, (
            f"IPOPT converged from start {best.name!r} in {res.iterations} iterations; "
            f"J = {ev.cost:.10g} verified by the evaluator"
        )
    elif not res.converged:
        status, message = STATUS_NOT_CONVERGED, (
            f"IPOPT did not converge from any start (best: {best.name!r}, status "
            f"{res.status}); try more iterations (max_iter), other starts, or a finer mesh"
        )
    else:
        status, message = STATUS_NOT_VERIFIED, (
            f"IPOPT converged from {best.name!r} but verification failed: "
            + "; ".join(best.failures)
            + " (try more intervals)"
        )
    return Solution(
        scenario=problem.name,
        method="direct",
        success=best.ok,
        status=status,
        message=message,
        t=S.t,
        p=S.p,
        u=S.u,
        Sigma=ev.Sigma,
        trace_MSigma=ev.trace_MSigma,
        cost=ev.cost,
        control_cost=ev.control_cost,
        estimation_cost=ev.estimation_cost,
        terminal_cost=ev.terminal_cost,
        Lam=S.Lam,
        lam=S.lam,
        H=hamiltonian(problem, S),
        verification=verification,
        diagnostics=diag,
        wall_time=wall,
    )
