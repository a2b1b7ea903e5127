"""Multiple shooting of the necessary conditions (16): a PMP polish linear in the horizon.

solve_bvp's collocation mesh on a long horizon grows to 100k nodes and gigabytes
(paper-c, 200 s). Here the horizon is cut at *nodes* ``τ_0 = t0 < … < τ_S = tf``;
the unknowns are ``y_i = y(τ_i)`` (``y = [pack(Σ), p, pack(Λ), λ]``, the layout of
:class:`~fieldwatch.model.pmp.Layout`), and the equations are

- the boundary conditions of (16): ``Σ(t0) = Σ0``, ``p(t0) = p0``, ``Λ(tf) = Λ_f``,
  ``λ(tf) = 0`` (:meth:`~fieldwatch.model.pmp.NecessaryConditions.bc`);
- continuity: ``φ_i(y_i) − y_{i+1} = 0``, ``φ_i`` the flow of (16) over segment i.

**The flow.** Every segment takes the same number of steps (``STEPS``) of the
eighth-order explicit Runge–Kutta method of Dormand & Prince (DOP853's tableau,
``scipy.integrate._ivp.dop853_coefficients``), all segments at once (vectorised);
the segments are placed so that each step's ``h·ρ(J)`` (``ρ`` the spectral
radius of the Jacobian of (16)) is at most ``THETA`` (:func:`place_nodes`). The
equations are not stiff at that resolution (``ρ`` is tens per second where Σ is
large, a few per second on a loop), so an explicit method of high order is the
cheap choice; its error is measured, not assumed (below).

**The Newton step.** The flow's derivative ``Φ_i = ∂φ_i/∂y_i`` is the *same* Runge–Kutta
method applied to the variational equation ``Φ' = J(y) Φ`` (the exact derivative of
the discrete flow, with the analytic Jacobian
:meth:`~fieldwatch.model.pmp.NecessaryConditions.rhs_jacobian`), so Newton converges
quadratically on the discrete equations. The Jacobian is block-bidiagonal plus the
boundary rows: a sparse LU (``scipy.sparse.linalg.spsolve``) solves it, in memory
linear in the number of segments. Segments are at most ``MAX_SEGMENT`` long so that
``Φ_i`` (which stretches Λ forward as fast as it shrinks Σ) stays well conditioned.
Steps are damped by backtracking on the largest scaled residual.

**Verification** (:func:`verify_shooting`): the continuity defects and boundary
residuals; the integration error, estimated by integrating every segment again
with twice the steps (a difference of two solutions of orders 8); the Hamiltonian
(8) along the whole path (constant on an optimum of the autonomous problem);
``u(tf) = 0``; and the cost re-evaluated by the evaluator from the path alone.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.integrate._ivp import dop853_coefficients as _dop853
from scipy.interpolate import CubicHermiteSpline

from ..budget import OutOfTimeError
from ..model.pmp import NecessaryConditions
from ..model.problem import Problem
from ..model.symmetric import pack

#: Runge–Kutta steps per segment
STEPS = 8
#: the largest h·ρ(J) of a step (DOP853 is accurate to ~1e-10 per step there)
THETA = 0.35
#: the longest segment (s): keeps the transition matrices well conditioned
MAX_SEGMENT = 0.2
#: Newton stops when the largest scaled residual is below this
NEWTON_TOL = 1e-10
#: the integration error (scaled, by step doubling) a verified answer may have
INTEGRATION_TOL = 1e-7

_NS = _dop853.N_STAGES
_A = _dop853.A[:_NS, :_NS]
_B = _dop853.B


def rk_flow(
    nc: NecessaryConditions,
    y0: np.ndarray,
    h: np.ndarray,
    steps: int,
    *,
    variational: bool = False,
    cost: bool = False,
    record: bool = False,
):
    """``steps`` DOP853 steps of (16) from every row of ``y0``, each row with its own ``h``.

    Parameters
    ----------
    nc : NecessaryConditions
    y0 : ndarray, shape (N, d)
    h : ndarray, shape (N,)
    steps : int
    variational : bool
        Also the flow's derivative ``Φ`` (N, d, d), by the same method.
    cost : bool
        Also each row's running cost ``∫ ½ w_u‖u‖² + tr(MΣ)`` by the method's own
        quadrature.
    record : bool
        Also the states after every step, shape (N, steps + 1, d).

    Returns
    -------
    y1 : ndarray (N, d); Phi : ndarray (N, d, d) or None; J : ndarray (N,) or None;
    trail : ndarray (N, steps + 1, d) or None
    """
    N, d = y0.shape
    y = np.array(y0, dtype=float)
    hc = np.asarray(h, dtype=float)[:, None]
    Phi = np.broadcast_to(np.eye(d), (N, d, d)).copy() if variational else None
    J = np.zeros(N) if cost else None
    trail = [y.copy()] if record else None
    K = np.empty((_NS, N, d))
    KP = np.empty((_NS, N, d, d)) if variational else None
    L = np.empty((_NS, N)) if cost else None
    for _ in range(steps):
        for s in range(_NS):
            ys = y + hc * np.tensordot(_A[s, :s], K[:s], axes=(0, 0)) if s else y
            K[s] = nc.rhs(None, ys.T).T
            if cost:
                L[s] = nc.running_cost(ys.T)
            if variational:
                Ps = (
                    Phi + hc[..., None] * np.tensordot(_A[s, :s], KP[:s], axes=(0, 0)) if s else Phi
                )
                KP[s] = np.moveaxis(nc.rhs_jacobian(None, ys.T), -1, 0) @ Ps
        y = y + hc * np.tensordot(_B, K, axes=(0, 0))
        if variational:
            Phi = Phi + hc[..., None] * np.tensordot(_B, KP, axes=(0, 0))
        if cost:
            J += hc[:, 0] * (_B @ L)
        if record:
            trail.append(y.copy())
    return y, Phi, J, (np.stack(trail, axis=1) if record else None)


def spectral_radius(nc: NecessaryConditions, y: np.ndarray) -> np.ndarray:
    """``ρ(J(y))`` of (16)'s Jacobian at every row of ``y`` (N, d)."""
    J = np.moveaxis(nc.rhs_jacobian(None, y.T), -1, 0)
    return np.abs(np.linalg.eigvals(J)).max(axis=1)


def place_nodes(
    t: np.ndarray,
    rho: np.ndarray,
    *,
    steps: int = STEPS,
    theta: float = THETA,
    max_segment: float = MAX_SEGMENT,
) -> np.ndarray:
    """Nodes from ``t[0]`` to ``t[-1]`` with ``∫ρ dt ≤ steps·θ`` and length ≤ ``max_segment``
    on every segment (``ρ`` sampled at ``t``, integrated by the trapezoidal rule)."""
    t = np.asarray(t, dtype=float)
    # the work ∫ max(ρ/(steps·θ), 1/max_segment) dt: one unit per segment
    w = np.maximum(np.asarray(rho, dtype=float) / (steps * theta), 1.0 / max_segment)
    W = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])
    S = max(1, int(np.ceil(W[-1] * 1.05)))
    nodes = np.interp(np.linspace(0.0, W[-1], S + 1), W, t)
    nodes[0], nodes[-1] = t[0], t[-1]
    return nodes


@dataclass
class Shot:
    """A multiple-shooting solution: nodes, node values and how Newton ended."""

    tau: np.ndarray  # (S + 1,)
    Y: np.ndarray  # (S + 1, d)
    converged: bool
    iterations: int
    residual: float  # largest scaled residual
    history: list


class Shooting:
    """The multiple-shooting equations of (16) on nodes ``tau``, with boundary values.

    Parameters
    ----------
    problem : Problem
    tau : ndarray, shape (S + 1,)
        Nodes from ``problem.t0`` to ``problem.tf``.
    scale : ndarray, shape (d,), optional
        Each component's scale for the residuals (default 1).
    """

    def __init__(self, problem: Problem, tau: np.ndarray, scale: np.ndarray | None = None):
        self.problem = problem
        self.nc = NecessaryConditions(problem)
        self.layout = L = self.nc.layout
        self.tau = np.asarray(tau, dtype=float)
        self.h = np.diff(self.tau) / STEPS
        self.d = L.size
        self.scale = np.ones(self.d) if scale is None else np.maximum(scale, 1.0)
        self._first = np.arange(L.packed + L.robots)  # Σ and p: fixed at t0
        self._last = np.arange(L.packed + L.robots, L.size)  # Λ and λ: fixed at tf

    def residual(self, Y: np.ndarray, *, jacobian: bool = True):
        """Scaled residuals (and their sparse Jacobian) at node values ``Y`` (S + 1, d)."""
        S, d = self.tau.size - 1, self.d
        y1, Phi, _, _ = rk_flow(self.nc, Y[:-1], self.h, STEPS, variational=jacobian)
        bc = self.nc.bc(Y[0], Y[-1])
        sc = self.scale
        r = np.concatenate([bc / sc, ((y1 - Y[1:]) / sc).ravel()])
        if not jacobian:
            return r, None
        na = self._first.size
        rows = [np.arange(na), np.arange(na, d)]
        cols = [self._first, S * d + self._last]
        vals = [1.0 / sc[self._first], 1.0 / sc[self._last]]
        i = np.arange(S)[:, None, None]
        a = np.arange(d)[None, :, None]
        b = np.arange(d)[None, None, :]
        rows.append(np.broadcast_to(d + i * d + a, (S, d, d)).ravel())
        cols.append(np.broadcast_to(i * d + b, (S, d, d)).ravel())
        vals.append((Phi / sc[None, :, None]).ravel())
        rows.append(d + np.arange(S * d))
        cols.append(d + np.arange(S * d))
        vals.append(-np.tile(1.0 / sc, S))
        Jm = sp.csc_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=((S + 1) * d, (S + 1) * d),
        )
        return r, Jm

    def newton(
        self,
        Y: np.ndarray,
        *,
        max_iterations: int = 12,
        tol: float = NEWTON_TOL,
        deadline: float | None = None,
        progress=None,
    ) -> Shot:
        """Damped Newton from node values ``Y``; stops at ``tol`` (largest scaled residual)."""
        Y = np.array(Y, dtype=float)
        history = []
        for it in range(max_iterations + 1):
            with np.errstate(all="ignore"):
                r, Jm = self.residual(Y, jacobian=it < max_iterations)
            norm = _largest(r)
            history.append(norm)
            if norm <= tol or it == max_iterations or not np.isfinite(norm):
                return Shot(self.tau, Y, norm <= tol, it, norm, history)
            if deadline is not None and time.perf_counter() > deadline:
                raise OutOfTimeError("multiple shooting stopped by the time limit")
            try:
                dY = spla.spsolve(Jm, -r).reshape(Y.shape)
            except RuntimeError:  # a singular Jacobian: no step
                return Shot(self.tau, Y, False, it, norm, history)
            if not np.all(np.isfinite(dY)):
                return Shot(self.tau, Y, False, it, norm, history)
            step, new = _backtrack(
                lambda a, Y=Y, dY=dY: self.residual(Y + a * dY, jacobian=False)[0], norm
            )  # fmt: skip
            if step is None:
                return Shot(self.tau, Y, False, it, norm, history)
            if progress is not None:
                progress(f"    shooting: residual {norm:.2e} -> {new:.2e} (step {step:g})")
            Y = Y + step * dY
        raise AssertionError("unreachable")

    def stretched(self, duration: float) -> Shooting:
        """The same equations on the horizon ``[t0, t0 + duration]``, nodes stretched in
        proportion (node values keep their meaning as states at the stretched times)."""
        t0 = self.problem.t0
        tau = t0 + (self.tau - t0) * duration / (self.tau[-1] - t0)
        return Shooting(self.problem.replace(tf=t0 + duration), tau, self.scale)

    def newton_free_horizon(
        self,
        Y: np.ndarray,
        *,
        max_iterations: int = 25,
        tol: float = NEWTON_TOL,
        deadline: float | None = None,
        progress=None,
    ) -> tuple[Shot, Shooting]:
        """Newton with the horizon as one more unknown: the step of least (scaled) norm.

        With the horizon free the equations have a curve of solutions (one per horizon),
        and each step goes to the nearest point of the linearised curve (the Moore–Penrose
        step of ``[J, ∂r/∂H]``: two solves with one LU, ``∂r/∂H`` by a difference). Where the
        fixed-horizon Jacobian is nearly singular along a long curved valley — a turnpike's
        loop phase: the cost is flat along it, and so nearly are the equations — the
        fixed-horizon Newton crawls; this one slides to the curve (paper-c over 100 s:
        residual 4e-3 → 1e-12 in 12 iterations where the fixed one stayed at 4e-3 for 20).
        Returns the last iterate and the equations at its horizon.
        """
        Y = np.array(Y, dtype=float)
        t0 = self.problem.t0
        H = float(self.tau[-1] - t0)
        sh = self
        history = []
        weight = np.tile(1.0 / self.scale, Y.shape[0])  # the metric: scaled states, H in s
        for it in range(max_iterations + 1):
            with np.errstate(all="ignore"):
                r, Jm = sh.residual(Y, jacobian=it < max_iterations)
            norm = _largest(r)
            history.append(norm)
            if norm <= tol or it == max_iterations or not np.isfinite(norm):
                return Shot(sh.tau, Y, norm <= tol, it, norm, history), sh
            if deadline is not None and time.perf_counter() > deadline:
                raise OutOfTimeError("multiple shooting stopped by the time limit")
            eps = 1e-6 * H
            with np.errstate(all="ignore"):
                r_eps, _ = sh.stretched(H + eps).residual(Y, jacobian=False)
            try:
                lu = spla.splu(Jm.tocsc())
            except RuntimeError:  # singular: no step
                return Shot(sh.tau, Y, False, it, norm, history), sh
            fixed = -lu.solve(r)  # the step with H held
            per_H = -lu.solve((r_eps - r) / eps)  # dY per unit of dH on the linearised curve
            a, b = weight * per_H, weight * fixed
            dH = -float(a @ b) / (float(a @ a) + 1.0)
            dY = (fixed + per_H * dH).reshape(Y.shape)
            if not (np.all(np.isfinite(dY)) and np.isfinite(dH)):
                return Shot(sh.tau, Y, False, it, norm, history), sh
            step, new = _backtrack(
                lambda a, sh=sh, H=H, dH=dH, Y=Y, dY=dY: sh.stretched(H + a * dH).residual(
                    Y + a * dY, jacobian=False
                )[0],
                norm,
            )
            if step is None:
                return Shot(sh.tau, Y, False, it, norm, history), sh
            trial = sh.stretched(H + step * dH)
            if progress is not None:
                progress(
                    f"    shooting (horizon free): residual {norm:.2e} -> {new:.2e} "
                    f"(step {step:g}, horizon {H + step * dH:.6g} s)"
                )
            Y, H, sh = Y + step * dY, H + step * dH, trial
        raise AssertionError("unreachable")

    def samples(self, Y: np.ndarray, *, steps: int = STEPS):
        """Every step's state along the converged path: ``t`` (M,), ``y`` (M, d), and each
        segment's running cost (S,)."""
        _, _, J, trail = rk_flow(
            self.nc, Y[:-1], np.diff(self.tau) / steps, steps, cost=True, record=True
        )
        S = self.tau.size - 1
        frac = np.arange(steps)[None, :] / steps
        t = (self.tau[:-1, None] + frac * np.diff(self.tau)[:, None]).ravel()
        y = trail[:, :-1].reshape(S * steps, -1)
        return np.concatenate([t, self.tau[-1:]]), np.concatenate([y, trail[-1:, -1]]), J

    def dense(self, Y: np.ndarray):
        """A cubic Hermite interpolant of ``y(t)`` through every step of the path."""
        t, y, _ = self.samples(Y)
        return CubicHermiteSpline(t, y, self.nc.rhs(None, y.T).T, axis=0)

    def integration_error(self, Y: np.ndarray) -> float:
        """Largest scaled difference at the segments' ends between ``STEPS`` and
        ``2·STEPS`` steps: an estimate of the flow's error (the finer one's is ~2⁸
        times smaller)."""
        y1, _, _, _ = rk_flow(self.nc, Y[:-1], self.h, STEPS)
        y2, _, _, _ = rk_flow(self.nc, Y[:-1], self.h / 2, 2 * STEPS)
        return float(np.max(np.abs((y1 - y2) / self.scale)))


def swept_states(problem: Problem, path, t: np.ndarray, *, deadline: float | None = None):
    """Node values for a shooting start from a path: ``y`` (len(t), d) on a fine grid ``t``.

    Σ comes forward from the evaluator along ``path`` (eq. (6)), ``p`` from the path, and
    the costates backward from ``Λ(tf)``, ``λ(tf) = 0`` as in the indirect method's
    :func:`~fieldwatch.methods.indirect.sweep_guess`, but vectorised: given Σ and p,
    ``z = (pack(Λ), λ)`` obeys an *affine* ODE ``z' = G z + c`` (G and c from (16)'s
    right-hand side and Jacobian at each step's midpoint, with z = 0), so each step's
    backward map is one exponential of the augmented matrix ``[[G, c], [0, 0]]``, all
    steps at once; only the chain of matrix-vector products runs in order. Second order
    in the step (a start, not an answer: Newton corrects it); on paper-c's short problem
    0.1 s instead of 5.7 s for LSODA's sweep.
    """
    from scipy.linalg import expm

    from ..model.judge import evaluate

    nc = NecessaryConditions(problem)
    L = nc.layout
    t = np.asarray(t, dtype=float)
    ev = evaluate(problem, path, t_eval=t, rtol=1e-8, deadline=deadline)
    Sig = pack(ev.Sigma)
    p = np.asarray(path.p(t)).reshape(t.size, -1)
    z_cols = np.arange(L.packed + L.robots, L.size)
    # midpoints, with the costates zero: c = rhs_z, G = ∂rhs_z/∂z (affine in z)
    ym = np.zeros((t.size - 1, L.size))
    ym[:, L.Sigma] = 0.5 * (Sig[1:] + Sig[:-1])
    ym[:, L.p] = 0.5 * (p[1:] + p[:-1])
    c = nc.rhs(None, ym.T).T[:, z_cols]
    G = np.moveaxis(nc.rhs_jacobian(None, ym.T), -1, 0)[:, z_cols][:, :, z_cols]
    nz = z_cols.size
    aug = np.zeros((t.size - 1, nz + 1, nz + 1))
    aug[:, :nz, :nz] = G
    aug[:, :nz, nz] = c
    back = expm(-aug * np.diff(t)[:, None, None])  # z(t_j) from z(t_{j+1})
    z = np.empty((t.size, nz + 1))
    z[-1] = np.concatenate([pack(nc.Lam_final()), np.zeros(L.robots), [1.0]])
    for j in range(t.size - 2, -1, -1):
        z[j] = back[j] @ z[j + 1]
    y = np.zeros((t.size, L.size))
    y[:, L.Sigma], y[:, L.p], y[:, z_cols] = Sig, p, z[:, :nz]
    return y


def _largest(r: np.ndarray) -> float:
    """The largest scaled residual, inf where any is not finite."""
    return float(np.max(np.abs(r))) if np.all(np.isfinite(r)) else np.inf


def _backtrack(residual_at, norm: float):
    """Steps 1, 1/2, … down to 1e-4 along a Newton direction (``residual_at(step)`` the
    residuals there): the first whose largest scaled residual is below ``(1 − 0.1·step)``
    times ``norm``, with that residual; ``(None, inf)`` when none is."""
    step = 1.0
    while step >= 1e-4:
        with np.errstate(all="ignore"):
            new = _largest(residual_at(step))
        if new < (1.0 - 0.1 * step) * norm:
            return step, new
        step /= 2
    return None, np.inf


def state_scale(y: np.ndarray) -> np.ndarray:
    """Each component's scale ``max(1, max |y_c|)`` over samples ``y`` (M, d)."""
    return np.maximum(np.max(np.abs(y), axis=0), 1.0)
