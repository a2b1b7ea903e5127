"""Second-order conditions: is an answer a minimum, a saddle or flat?

The first-order checks every answer passes (Pontryagin's necessary conditions (16), or a
vanishing projected gradient of ``J_Δ``) hold at any stationary point of the cost (4)/(5):
a minimum, a saddle, or a plateau. The paper names sufficient conditions as its future
work. This module computes them for the trajectory that is returned, whichever method
produced it, through the gradient method's discretised cost ``J_Δ(u)``
(:class:`~fieldwatch.methods.gradient_cost.DiscreteCost`: the Strang-split filter of (6)
on ``N`` equal steps, the controls at the nodes as unknowns):

- **Hessian-vector products** ``∇²J_Δ(u) v`` by JAX, forward over reverse (one costs
  about three gradients);
- **the metric of the control cost**: the eigenvalues are those of
  ``M_c^{-1/2} ∇²J_Δ M_c^{-1/2}``, where ``M_c`` is the Hessian of the control term
  ``w_u ∫ ½‖u‖² dt`` (exact for the piecewise-linear controls: a tridiagonal mass
  matrix). The control term alone then has every eigenvalue 1, and the estimation term
  ``∫ tr(MΣ) dt`` moves a few of them; the figures converge as ``Δt → 0`` to the second
  variation's, instead of scaling with ``Δt``;
- **Lanczos** (SciPy's ``eigsh`` on a ``LinearOperator``) for the smallest and largest
  eigenvalue;
- **constraints**: the Hessian of the Lagrangian restricted to the tangent space of the
  active ones. An active speed limit ``‖u_k‖ = u_max`` removes the radial direction of
  ``u_k`` and adds its multiplier's curvature ``μ_k = −∂J_Δ/∂u_k · u_k / ‖u_k‖²``; an
  active wall of ``stay_in_domain`` (a control point of the path's B-spline on the box)
  removes that linear direction. Removed directions are given the eigenvalue 1 (the
  control term's) so that they are neither the smallest nor the largest. A site's
  keep-out regions and a team's separation are penalties inside the gradient method: an
  answer on one of them is *not classified*; off them they are inactive.

A **periodic loop** (the periodic method's answer) is classified the same way on ρ as a
function of the loop (:class:`~fieldwatch.methods.periodic_gradient.PeriodicCost`: one
lap's velocities, its centroid and ``log T``). Its phase is a flat direction by
construction (the loop started at another point is the same loop), as are the two
constant shifts of the velocities that the variables remove: all three are projected
out, and the classification says so. A parked robot's period is flat as well.

**Classification** (:data:`CLASSIFICATIONS`), with ``tol = SECOND_ORDER_RTOL``:

- *strict local minimum*: ``λ_min > tol · λ_max``;
- *degenerate*: ``|λ_min| ≤ tol · λ_max`` (flat directions; the eigenvector's motion is
  named: a speed-up or slow-down along the path, a shift sideways, a change of period);
- *saddle*: ``λ_min < −tol · λ_max``.

**Discretisation.** ``λ_min`` is computed on two grids, ``N`` and ``N/2``; their
difference bounds the discretisation error of ``λ_min`` (the Strang filter is second
order, so the error on ``N`` is about a third of it). The conclusion is *firm* when
``|λ_min|`` stands farther than that from the degenerate band; otherwise the figures
are reported and ``firm`` is False.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .. import interrupts
from ..budget import Budget, OutOfTimeError
from ..model.problem import Problem
from ..model.trajectory import path_from_samples
from .verify import Progress, no_progress

#: λ_min within this fraction of λ_max (either sign) is a flat direction: degenerate
SECOND_ORDER_RTOL = 1e-4
#: Lanczos stops when both extreme Ritz pairs' residuals are at most this fraction of λ_max
#: (an eigenvalue lies within the residual of each), well inside the classification's band
LANCZOS_RTOL = 1e-6
#: ... or after this many steps (Hessian-vector products) on one grid
LANCZOS_MAX_STEPS = 400
#: the finer of the two grids has this many steps per second of horizon (at least MIN_STEPS)
STEPS_PER_SECOND = 10.0
MIN_STEPS = 200
#: the loop of a periodic answer is classified on this many steps per lap (and half of it)
LOOP_STEPS = 400
#: under a time limit the check starts only with this many seconds left
MIN_SECONDS_LEFT = 3.0
#: a speed limit counts as active where ‖u_k‖ ≥ u_max (1 − this)
ACTIVE_RTOL = 1e-6

CLASSIFICATIONS = ("strict local minimum", "degenerate", "saddle")


@dataclass
class SecondOrder:
    """The second-order check of one answer.

    Attributes
    ----------
    classification : str or None
        One of :data:`CLASSIFICATIONS`; None where the answer was not classified
        (``reason`` says why).
    lambda_min, lambda_max : float
        The extreme eigenvalues of the (projected) Hessian in the control cost's
        metric, on the finer grid (``steps``).
    lambda_min_coarse, lambda_max_coarse, classification_coarse
        The same on half the steps.
    discretisation : float
        ``|λ_min − λ_min_coarse|``: a bound on ``λ_min``'s discretisation error.
    firm : bool
        The classification holds through the discretisation error.
    hessian_vector_products : int
        Hessian-vector products used on both grids (each about three gradients).
    steps : int
        Steps of the finer grid (per lap for a loop).
    active_constraints : int
        Directions removed by active constraints.
    flat_directions : list of str
        Directions removed because they are flat by construction (a loop's phase).
    flat_motion : str
        What the eigenvector of ``λ_min`` moves (degenerate or saddle).
    phase_curvature : float or None
        A loop's: the Rayleigh quotient of the Hessian along its phase direction, relative
        to ``λ_max`` (about 0: the phase is flat, as it must be).
    reason : str
        One line: the figures, or why there are none.
    seconds : float
    """

    classification: str | None
    lambda_min: float = math.nan
    lambda_max: float = math.nan
    lambda_min_coarse: float = math.nan
    lambda_max_coarse: float = math.nan
    classification_coarse: str | None = None
    discretisation: float = math.nan
    firm: bool = False
    hessian_vector_products: int = 0
    steps: int = 0
    active_constraints: int = 0
    flat_directions: list[str] = field(default_factory=list)
    flat_motion: str = ""
    phase_curvature: float | None = None
    reason: str = ""
    seconds: float = 0.0
    #: the eigenvector of λ_min as controls at the finer grid's nodes (not saved)
    direction: np.ndarray | None = field(default=None, repr=False)
    #: the finer grid's cost and the answer's controls on it (the escape's start; not saved)
    cost: Any = field(default=None, repr=False)
    u: np.ndarray | None = field(default=None, repr=False)

    def as_dict(self) -> dict[str, Any]:
        """The saved form (``verification["second_order"]`` in ``solution.json``)."""
        d = asdict(self)
        for key in ("direction", "cost", "u"):
            d.pop(key)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SecondOrder:
        """The check as :meth:`as_dict` saved it (unknown keys ignored)."""
        from dataclasses import fields

        known = {f.name for f in fields(cls)} - {"direction", "cost", "u"}
        return cls(**{k: v for k, v in d.items() if k in known})

    @property
    def ratio(self) -> float:
        return self.lambda_min / self.lambda_max if self.lambda_max else math.nan

    def line(self) -> str:
        """One line for the terminal."""
        if self.classification is None:
            return f"not classified: {self.reason}"
        firm = "" if self.firm else " (within the discretisation error: not firm)"
        flat = f"; projected out: {', '.join(self.flat_directions)}" if self.flat_directions else ""
        active = (
            f"; {self.active_constraints} active constraints" if self.active_constraints else ""
        )
        motion = f"; its direction moves {self.flat_motion}" if self.flat_motion else ""
        if self.phase_curvature is not None:
            flat += f" (the curvature along the phase: {self.phase_curvature:.1e} of λ_max)"
        return (
            f"{self.classification}{firm}: λ_min/λ_max = {self.ratio:.3g} "
            f"(λ_min = {self.lambda_min:.4g} ± {self.discretisation:.1g}, "
            f"λ_max = {self.lambda_max:.4g}; {self.hessian_vector_products} Hessian-vector "
            f"products on {self.steps} and {self.steps // 2} steps){active}{flat}{motion}"
        )


def classify(lambda_min: float, lambda_max: float, tol: float = SECOND_ORDER_RTOL) -> str:
    """The classification of the extreme eigenvalues (see the module docstring)."""
    band = tol * abs(lambda_max)
    if lambda_min > band:
        return "strict local minimum"
    if lambda_min < -band:
        return "saddle"
    return "degenerate"


def check_second_order(
    problem: Problem,
    solution,
    *,
    period: float | None = None,
    period_bounds: tuple[float, float] | None = None,
    parked: bool = False,
    budget: Budget | None = None,
    progress: Progress = no_progress,
    tol: float = SECOND_ORDER_RTOL,
) -> SecondOrder:
    """The second-order check of ``solution`` (a :class:`~.result.Solution`).

    ``period``: the loop's period for a periodic answer (one lap in ``solution``;
    ``period_bounds`` the scenario's, ``parked`` whether the robot is parked); None for a
    finite horizon. Never raises for a problem it cannot classify: the result says why
    (``classification=None``).
    """
    clock = time.perf_counter()
    reason = _not_classifiable(problem, solution)
    if reason is None and budget is not None and budget.limit is not None:
        if budget.left() < MIN_SECONDS_LEFT:
            reason = f"the time limit left less than {MIN_SECONDS_LEFT:g} s for it"
    deadline = None if budget is None else budget.deadline
    if reason is not None:
        return SecondOrder(None, reason=reason)
    progress("second order: the Hessian's extreme eigenvalues (Lanczos, JAX products)")
    try:
        with interrupts.deferred():  # building and compiling: a signal waits for its end
            if period is None:
                out = _finite_horizon(problem, solution, tol, deadline)
            else:
                out = _loop(problem, solution, float(period), period_bounds, parked, tol,
                            deadline)  # fmt: skip
    except OutOfTimeError:
        return SecondOrder(None, reason="stopped by the time limit")
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        return SecondOrder(None, reason=f"the eigenvalue iteration failed ({exc})")
    out.seconds = time.perf_counter() - clock
    return out


def _not_classifiable(problem: Problem, solution) -> str | None:
    v = solution.verification or {}
    if not np.all(np.isfinite(solution.u)) or np.asarray(solution.t).size < 2:
        return "no trajectory"
    if not problem.control_weight > 0:
        return "the control weight is 0: the control cost gives no metric"
    clearance = v.get("least_clearance")
    if clearance is not None and clearance <= v.get("clearance", 0.0) + 1e-6 * problem.domain.size:
        return (
            "the path touches a keep-out region's clearance: that constraint is a penalty "
            "whose curvature is not modelled here"
        )
    sep = v.get("least_separation")
    if sep is not None and problem.min_separation is not None:
        if sep <= problem.min_separation * (1 + 1e-3):
            return (
                "two robots are at min_separation: that constraint is a penalty whose "
                "curvature is not modelled here"
            )
    return None


# --------------------------------------------------------------------------- finite horizon


def finite_horizon_steps(problem: Problem) -> int:
    """Steps of the finer grid: ``STEPS_PER_SECOND`` per second, at least ``MIN_STEPS``, even."""
    N = max(MIN_STEPS, math.ceil(STEPS_PER_SECOND * problem.duration))
    return N + N % 2


def _finite_horizon(problem: Problem, solution, tol: float, deadline=None) -> SecondOrder:
    path = path_from_samples(solution.t, solution.p, solution.u)
    N = finite_horizon_steps(problem)
    fine = _Hessian.finite(problem, path, N)
    lo, hi, v = fine.extremes(deadline)
    coarse = _Hessian.finite(problem, path, N // 2)
    lo_c, hi_c, _ = coarse.extremes(deadline)
    out = _result(lo, hi, lo_c, hi_c, tol, fine.count + coarse.count, N, fine.active, [])
    out.direction, out.cost, out.u = fine.to_u(v), fine.dc, fine.u0
    if out.classification != "strict local minimum":
        out.flat_motion = _motion(out.direction, out.u)
    return out


def _loop(problem: Problem, solution, T: float, bounds, parked: bool, tol: float,
          deadline=None) -> SecondOrder:  # fmt: skip
    path = path_from_samples(solution.t, solution.p, solution.u)
    t0 = float(solution.t[0])
    fine = _loop_hessian(_Hessian, problem, path, t0, T, LOOP_STEPS, bounds, parked)
    lo, hi, v = fine.extremes(deadline)
    coarse = _loop_hessian(_Hessian, problem, path, t0, T, LOOP_STEPS // 2, bounds, parked)
    lo_c, hi_c, _ = coarse.extremes(deadline)
    out = _result(lo, hi, lo_c, hi_c, tol, fine.count + coarse.count, LOOP_STEPS, fine.active,
                  fine.flat)  # fmt: skip
    if fine.phase is not None:  # flat by construction: measured, not assumed
        y = fine.phase
        Hy = fine.whiten(fine.hvp(fine.unwhiten(y)))
        out.phase_curvature = float(y @ Hy / (y @ y)) / hi
        out.hessian_vector_products += 1
    if out.classification != "strict local minimum":
        d = fine.to_theta(v)
        share = float(d[-1] ** 2 / max(d @ d, 1e-300))
        out.flat_motion = (
            f"mostly the period ({share:.0%})"
            if share > 0.5
            else f"mostly the loop's shape ({1 - share:.0%})"
        )
    return out


def _result(lo, hi, lo_c, hi_c, tol, count, N, active, flat) -> SecondOrder:
    cls = classify(lo, hi, tol)
    err = abs(lo - lo_c)
    firm = abs(lo) - tol * abs(hi) > err if cls != "degenerate" else tol * abs(hi) - abs(lo) > err
    return SecondOrder(
        cls, lambda_min=lo, lambda_max=hi, lambda_min_coarse=lo_c, lambda_max_coarse=hi_c,
        classification_coarse=classify(lo_c, hi_c, tol), discretisation=err,
        firm=bool(firm), hessian_vector_products=count, steps=N, active_constraints=active,
        flat_directions=flat,
    )  # fmt: skip


def _motion(direction: np.ndarray, u: np.ndarray) -> str:
    """What the direction ``δu`` does to the path ``u``: along it (speeding up, slowing
    down) or across it, and whether it is smooth or a fast wiggle."""
    d = np.asarray(direction).reshape(len(direction), -1, 2)
    w = np.asarray(u).reshape(len(u), -1, 2)
    speed = np.linalg.norm(w, axis=2, keepdims=True)
    moving = speed > 1e-9 * max(float(speed.max()), 1e-300)
    along = np.where(moving, np.sum(d * w, axis=2, keepdims=True) / np.maximum(speed, 1e-300), 0)
    tangential = float(np.sum(along**2) / max(np.sum(d**2), 1e-300))
    if not moving.any():
        what = "a move away from where the robot stays"
    elif tangential > 0.5:
        what = f"mostly along the path ({tangential:.0%}: a speed-up or slow-down)"
    else:
        what = f"mostly across the path ({1 - tangential:.0%}: a shift sideways)"
    return what


class _Hessian:
    """The Hessian of ``J_Δ`` (or ρ) at one point as a symmetric operator in the metric's
    whitened coordinates, with the removed directions; counts its Hessian-vector products."""

    def __init__(self, hvp, whiten, unwhiten, dim, removed):
        self.hvp, self.whiten, self.unwhiten, self.dim = hvp, whiten, unwhiten, dim
        # removed directions, whitened and orthonormal (dim, k)
        self.Q = np.linalg.qr(removed)[0] if removed.shape[1] else removed
        self.active = 0
        self.count = 0

    def _project(self, y):
        return y - self.Q @ (self.Q.T @ y) if self.Q.shape[1] else y

    def matvec(self, y):
        y = np.asarray(y, dtype=float).ravel()
        free = self._project(y)
        self.count += 1
        Hy = self._project(self.whiten(self.hvp(self.unwhiten(free))))
        return Hy + (y - free)  # removed directions: eigenvalue 1

    def extremes(self, deadline: float | None = None) -> tuple[float, float, np.ndarray]:
        """``λ_min``, ``λ_max`` and the eigenvector of ``λ_min`` (whitened): :func:`lanczos`
        from a fixed start vector in the free directions (the same figures each run)."""
        v0 = self._project(np.random.default_rng(0).standard_normal(self.dim))
        lo, hi, vec, self.residual = lanczos(self.matvec, v0, deadline=deadline)
        return lo, hi, vec

    # ---------------------------------------------------------------- constructors

    @classmethod
    def finite(cls, problem: Problem, path, N: int) -> _Hessian:
        """At ``path`` on ``N`` steps, in the control cost's metric (see the module docstring)."""
        import jax

        from .gradient_cost import DiscreteCost, Grid, jit

        dc = DiscreteCost(problem, Grid(N=N, block=_block(N)))
        u0 = np.asarray(path.u(dc.t), dtype=float)
        shape = u0.shape
        grad = jax.grad(dc.cost)
        hvp_jit = jit(lambda u, v: jax.jvp(grad, (u,), (v,))[1])
        g0 = np.asarray(jax.jit(grad)(u0))
        weights = np.asarray(problem.weights if problem.m > 1 else [problem.control_weight])
        chol = _mass_cholesky(N, dc.dt)
        cols = u0.reshape(N + 1, -1)  # one column per robot and component
        w_cols = np.repeat(weights, 2)
        mu, normals = _active(problem, dc, u0, g0)

        def unwhiten(y):  # u = L⁻ᵀ y / √w
            return _solve_lt(chol, y.reshape(cols.shape)) / np.sqrt(w_cols)

        def whiten(Hu):  # L⁻¹ Hu / √w
            return (_solve_l(chol, Hu) / np.sqrt(w_cols)).ravel()

        def hvp(u):
            Hu = np.asarray(hvp_jit(u0, u.reshape(shape))).reshape(cols.shape)
            return Hu + (mu[:, :, None] * u.reshape(N + 1, -1, 2)).reshape(cols.shape)

        removed = np.stack([whiten(a.reshape(cols.shape)) for a in normals], axis=1) if normals \
            else np.zeros((cols.size, 0))  # fmt: skip
        # a constraint a·δu = 0 is (L⁻¹a/√w)·δy = 0 in the whitened y = √w Lᵀu: whiten(a)
        H = cls(hvp, whiten, unwhiten, cols.size, removed)
        H.active = len(normals)
        H.dc, H.u0 = dc, u0
        H.to_u = lambda y: unwhiten(np.asarray(y)).reshape(shape)
        return H


def _circulant_roots(N: int) -> np.ndarray:
    """``√λ_j`` of the circulant mass matrix of one lap's control cost
    ``(1/6) Σ (x_k² + x_k x_{k+1} + x_{k+1}²)`` (``circ(4, 1, …, 1)/6``), j = 0 … N−1."""
    return np.sqrt((4.0 + 2.0 * np.cos(2.0 * np.pi * np.arange(N) / N)) / 6.0)


def _circulant_apply(roots: np.ndarray, x: np.ndarray, power: float) -> np.ndarray:
    """``C^power x`` for the circulant whose eigenvalues' roots are ``roots`` (x: (N, 2))."""
    return np.real(np.fft.ifft(np.fft.fft(x, axis=0) * (roots ** (2 * power))[:, None], axis=0))


def lanczos(
    matvec,
    v0: np.ndarray,
    *,
    rtol: float = LANCZOS_RTOL,
    max_steps: int = LANCZOS_MAX_STEPS,
    deadline: float | None = None,
) -> tuple[float, float, np.ndarray, float]:
    """The extreme eigenvalues of a symmetric operator by Lanczos with full
    reorthogonalisation, from ``v0``: ``(θ_min, θ_max, y_min, r)``.

    Stops once the residuals ``‖A y − θ y‖`` of both extreme Ritz pairs are at most
    ``rtol · |θ_max|`` (so an eigenvalue lies within ``r`` of each), when the Krylov space
    is invariant, or after ``max_steps``; ``r`` is the larger residual. Raises
    :class:`~fieldwatch.budget.OutOfTimeError` past ``deadline`` (``time.perf_counter()``).
    The Krylov space stays in the span of ``v0``'s directions under a projected operator. (ARPACK's
    criterion is relative to each Ritz value: a Hessian whose smallest eigenvalues cluster
    near the control cost's 1 took it hundreds of products to meet; this one needs only
    the accuracy the classification uses.)
    """
    from scipy.linalg import eigh_tridiagonal

    q = v0 / np.linalg.norm(v0)
    V, alpha, beta = [q], [], []
    for step in range(1, max_steps + 1):
        if deadline is not None and time.perf_counter() > deadline:
            raise OutOfTimeError("the second-order check stopped by the time limit")
        interrupts.check()
        with interrupts.deferred():  # not inside XLA's callbacks: a signal waits for the product
            w = np.asarray(matvec(q), dtype=float)
        a = float(q @ w)
        alpha.append(a)
        Vm = np.array(V)
        for _ in range(2):  # full reorthogonalisation, twice
            w = w - Vm.T @ (Vm @ w)
        b = float(np.linalg.norm(w))
        theta, S = eigh_tridiagonal(np.array(alpha), np.array(beta)) if step > 1 else (
            np.array([a]), np.ones((1, 1)))  # fmt: skip
        res = b * np.abs(S[-1, [0, -1]])
        scale = max(abs(theta[-1]), abs(theta[0]), 1e-300)
        if (step >= 3 and res.max() <= rtol * scale) or b <= 1e-14 * scale:
            break
        beta.append(b)
        q = w / b
        V.append(q)
    y = np.array(V[: len(alpha)]).T @ S[:, 0]
    return float(theta[0]), float(theta[-1]), y, float(res.max())


def _loop_hessian(
    cls, problem: Problem, path, t0: float, T: float, N: int, bounds, parked: bool
) -> _Hessian:
    """The Hessian of ρ at the loop ``path`` (one lap from ``t0``, period ``T``) on ``N``
    steps per lap, in :class:`~.periodic_gradient.PeriodicCost`'s variables ``θ = [x, c,
    log T]`` scaled at ``T`` (so that the lap's control cost is ``½ xᵀCx``, C circulant):
    the metric is C on x and the diagonal curvature ``|∂²ρ|`` on the centroid and ``log T``
    (the control cost gives them none; the sign of an eigenvalue does not depend on the
    metric, only the ratio λ_min/λ_max does); the phase and the two
    constant shifts of x are removed (flat by construction), and ``log T`` where T is at
    a bound or the robot is parked."""
    import jax
    import jax.numpy as jnp

    from .periodic_gradient import PeriodicCost

    lo_T, hi_T = bounds if bounds is not None else (T / 2, 2 * T)
    cost = PeriodicCost(problem, N, period_bounds=(min(lo_T, T), max(hi_T, T)), period_ref=T)
    N = cost.N
    tk = t0 + T * np.arange(N) / N
    theta = cost.pack(T * np.asarray(path.u(tk)), np.asarray(path.p(tk)).mean(axis=0), T)
    _, _, S_star, _ = cost.value_and_grad(theta, problem.Sigma0)
    S_star = jnp.asarray(S_star)
    grad = jax.grad(lambda th: cost._objective(th, S_star)[0])
    hvp_jit = jax.jit(lambda th, v: jax.jvp(grad, (th,), (v,))[1])
    theta_j = jnp.asarray(theta)
    roots = _circulant_roots(N)

    def hvp(d):
        return np.asarray(hvp_jit(theta_j, jnp.asarray(d)))

    # the centroid's and log T's own curvatures |∂²ρ| as their metric: no units chosen
    scale = np.ones(3)
    for i in range(3):
        e = np.zeros(theta.size)
        e[2 * N + i] = 1.0
        h = abs(float(hvp(e)[2 * N + i]))
        scale[i] = h if h > 0 and math.isfinite(h) else 1.0

    def metric(d, power):  # M^power d for θ-shaped d: C^power on x, |∂²ρ| on c and log T
        out = np.array(d, dtype=float)
        out[: 2 * N] = _circulant_apply(roots, out[: 2 * N].reshape(N, 2), power).ravel()
        out[2 * N :] *= scale**power
        return out

    removed, flat = [], []
    for j in range(2):  # the constant shifts of x (the variables take x − mean(x))
        d = np.zeros(theta.size)
        d[j : 2 * N : 2] = 1.0
        removed.append(metric(d, 0.5))
    flat.append("constant shifts of the lap's velocities (removed by the variables)")
    w = cost.unpack(theta).w
    phase = (np.roll(w, -1, axis=0) - np.roll(w, 1, axis=0)) / (2.0 * cost.ds)
    phase_y = None
    if not parked and np.linalg.norm(phase) > 0:
        d = np.zeros(theta.size)
        d[: 2 * N] = (phase * cost.x_scale).ravel()
        phase_y = metric(d, 0.5)
        removed.append(phase_y)
        flat.append("the loop's phase (where the lap starts: the same loop)")
    active = 0
    at_bound = bounds is not None and (T <= lo_T * (1 + 1e-6) or T >= hi_T * (1 - 1e-6))
    if parked or at_bound:
        d = np.zeros(theta.size)
        d[-1] = 1.0
        removed.append(metric(d, 0.5))
        if parked:
            flat.append("the period (a parked robot's ρ does not depend on T)")
        else:
            active = 1
    H = cls(hvp, lambda g: metric(g, -0.5), lambda y: metric(y, -0.5), theta.size,
            np.stack(removed, axis=1))  # fmt: skip
    H.active, H.flat, H.phase = active, flat, phase_y
    H.to_theta = lambda y: metric(np.asarray(y), -0.5)
    return H


def _block(N: int) -> int:
    """A checkpoint block for ``N`` steps: the divisor of N nearest √N."""
    root = math.sqrt(N)
    return min((b for b in range(1, N + 1) if N % b == 0), key=lambda b: abs(b - root))


def _mass_cholesky(N: int, dt: float) -> np.ndarray:
    """The lower banded Cholesky factor of the mass matrix of ``∫ ½‖u‖² dt`` for controls
    linear between ``N + 1`` nodes (``Δt/6 · tridiag(1, 4, 1)``, ends ``2``)."""
    from scipy.linalg import cholesky_banded

    diag = np.full(N + 1, 4.0 * dt / 6.0)
    diag[[0, -1]] = 2.0 * dt / 6.0
    ab = np.vstack([diag, np.append(np.full(N, dt / 6.0), 0.0)])
    return cholesky_banded(ab, lower=True)


def _solve_l(chol: np.ndarray, b: np.ndarray) -> np.ndarray:
    from scipy.linalg import solve_banded

    return solve_banded((1, 0), chol, b)


def _solve_lt(chol: np.ndarray, b: np.ndarray) -> np.ndarray:
    from scipy.linalg import solve_banded

    upper = np.vstack([np.concatenate([[0.0], chol[1, :-1]]), chol[0]])
    return solve_banded((0, 1), upper, b)


def _active(problem: Problem, dc, u0: np.ndarray, g0: np.ndarray):
    """Active constraints at ``u0``: each node's speed-limit multiplier ``μ_k`` (0 where
    inactive; shape (N + 1, m)) and the normals (in u, flattened per column) of the
    directions they remove: the radial direction of ``u_k`` at an active speed limit, the
    linear functional of a control point on a wall."""
    K = u0.shape[0]
    u = u0.reshape(K, -1, 2)
    g = g0.reshape(K, -1, 2)
    m = u.shape[1]
    mu = np.zeros((K, m))
    normals: list[np.ndarray] = []
    limits = problem.speed_limits
    if limits is not None:
        speed = np.linalg.norm(u, axis=2)
        for k, j in zip(*np.nonzero(speed >= np.asarray(limits)[None, :] * (1 - ACTIVE_RTOL)),
                        strict=True):  # fmt: skip
            a = np.zeros_like(u)
            a[k, j] = u[k, j] / speed[k, j]
            normals.append(a.reshape(K, -1))
            mu[k, j] = max(0.0, -float(g[k, j] @ u[k, j]) / speed[k, j] ** 2)
    if problem.stay_in_domain:
        dt = dc.dt
        p = np.asarray(dc.positions(u0)).reshape(K, m, 2)
        z = np.concatenate([p[:-1] + 0.5 * dt * u[:-1], p[-1:]])  # the B-spline's points
        bounds = problem.domain.bounds
        band = 1e-9 * (problem.domain.size + float(np.max(np.abs(bounds))))
        on = (z >= bounds[:, 1] - band) | (z <= bounds[:, 0] + band)
        for i, j, c in zip(*np.nonzero(on), strict=True):
            # z_i = p0 + Δ/2 u_0 + Δ (u_1 + … + u_i) (i < N; z_N = p_N: Δ/2 on u_N)
            a = np.zeros_like(u)
            if i == 0:
                a[0, j, c] = 0.5 * dt
            else:
                a[0, j, c] = 0.5 * dt
                a[1 : i + 1, j, c] = dt
                if i == K - 1:
                    a[i, j, c] = 0.5 * dt
            normals.append(a.reshape(K, -1))
    return mu, normals


# --------------------------------------------------------------------------- every answer

#: saddles escaped at most this many times in a row
MAX_ESCAPES = 2
#: the escape's first trial step, as a fraction of the answer's controls' norm (metric)
ESCAPE_STEP = 0.02


def with_second_order(
    problem: Problem,
    solution,
    *,
    kind: str,
    escape: bool = True,
    period_bounds: tuple[float, float] | None = None,
    budget: Budget | None = None,
    progress: Progress = no_progress,
):
    """``solution`` with its second-order check in ``verification["second_order"]``.

    ``kind`` is the method's (``"solver"``, ``"periodic"``, ``"baseline"``). A patrol
    (a baseline) and an answer not verified to first order are not classified: neither
    is a stationary point. At a saddle of a finite horizon that is firm (it stands beyond
    the discretisation error), with ``escape``, the answer is escaped
    (:func:`escape_saddle`): the lower answer is returned, with the saddle listed among
    the optima met, labelled; without it (a method asked for by name, whose answer is its
    own), the message says that it is a saddle. A saddle that is not firm is reported,
    not escaped.
    """
    import dataclasses

    for _ in range(MAX_ESCAPES + 1):
        if kind == "baseline":
            so = SecondOrder(None, reason="a patrol, costed: not a stationary point to classify")
        elif not solution.success:
            so = SecondOrder(None, reason="not verified to first order: no stationary point")
        else:
            per = (solution.diagnostics or {}).get("periodic") or {}
            so = check_second_order(
                problem, solution, period=per.get("period") if kind == "periodic" else None,
                period_bounds=period_bounds, parked=bool(per.get("parked")), budget=budget,
                progress=progress,
            )  # fmt: skip
        verification = {**(solution.verification or {}), "second_order": so.as_dict()}
        solution = dataclasses.replace(
            solution, verification=verification, wall_time=solution.wall_time + so.seconds
        )
        if so.classification != "saddle" or kind != "solver" or so.direction is None:
            return solution
        if not so.firm:  # within the discretisation error: the grid's, not the problem's
            return dataclasses.replace(
                solution,
                message=f"{solution.message}; a saddle of J_Δ within its discretisation error "
                f"(λ_min = {so.lambda_min:.3g} ± {so.discretisation:.2g}): not escaped",
            )
        if not escape:
            return dataclasses.replace(
                solution,
                message=f"{solution.message}; a saddle of J, not a minimum (λ_min/λ_max = "
                f"{so.ratio:.3g}): method='auto' escapes it",
            )
        if budget is not None and budget.expired():
            return solution
        escaped = escape_saddle(problem, solution, so, budget=budget, progress=progress)
        if escaped is None:
            return solution
        solution = escaped
    return solution


def escape_saddle(problem: Problem, solution, so: SecondOrder, *, budget=None,
                  progress: Progress = no_progress):  # fmt: skip
    """From a saddle, a step along the negative-curvature direction (both signs) and a
    descent again (the gradient method from the two steps; the PMP polish where the saddle
    was PMP-verified and the problem is small). The lower answer, if it is lower than the
    saddle (by ``COST_RTOL``), with the saddle listed in ``diagnostics["optima"]``
    labelled; else None."""
    import dataclasses

    from .auto import polishable
    from .gradient import solve_gradient
    from .verify import COST_RTOL

    dc, u0, d = so.cost, so.u, so.direction
    J0 = dc.value(u0)
    size = float(np.sqrt(np.sum(u0**2) * dc.dt)) or problem.domain.size / problem.duration
    d = d / float(np.sqrt(np.sum(d**2) * dc.dt))  # unit ∫‖δu‖² dt
    starts = []
    for sign in (1.0, -1.0):
        best_J, best_u = J0, None
        for k in range(12):  # steps doubling from ESCAPE_STEP of the controls' size
            u = u0 + sign * ESCAPE_STEP * size * 2.0**k * d
            J = dc.value(u)
            if not J < best_J:
                break
            best_J, best_u = J, u
        if best_u is not None:
            name = f"escape {'+' if sign > 0 else '-'} (J_Δ {best_J:.8g} from {J0:.8g})"
            starts.append((name, path_from_samples(dc.t, dc.positions(best_u), best_u)))
    progress(f"second order: a saddle (λ_min/λ_max = {so.ratio:.3g}); descending from "
             f"{len(starts)} steps along its negative curvature")  # fmt: skip
    if not starts:
        return None
    new = solve_gradient(problem, starts=starts, keep=len(starts), time_limit=budget,
                         progress=progress)  # fmt: skip
    if (solution.verification or {}).get("kind") == "pmp" and polishable(problem) and new.success:
        from .indirect import polish

        polished = polish(problem, new, time_limit=budget, progress=progress)
        if polished.success and polished.cost <= new.cost * (1 + COST_RTOL):
            new = polished
    if not (new.success and new.cost < solution.cost * (1 - COST_RTOL)):
        progress(f"second order: the escape found no lower verified answer ({new.message})")
        return None
    saddle = {"cost": float(solution.cost), "count": 1, "starts": ["(the answer before)"],
              "end_position": np.asarray(solution.p[-1]).tolist(),
              "label": "saddle (second order)", "measure": "J"}  # fmt: skip
    diagnostics = dict(solution.diagnostics or {})
    diagnostics["optima"] = sorted(
        [*(o for o in diagnostics.get("optima", []) if isinstance(o, dict)), saddle,
         {"cost": float(new.cost), "count": 1, "starts": [s for s, _ in starts],
          "end_position": np.asarray(new.p[-1]).tolist(), "measure": "J"}],
        key=lambda o: o["cost"],
    )  # fmt: skip
    diagnostics["escape"] = {"saddle_cost": float(solution.cost), "cost": float(new.cost),
                             "lambda_ratio": so.ratio, "method": new.method}  # fmt: skip
    return dataclasses.replace(
        new,
        method=solution.method,
        message=f"{new.message}; escaped a saddle at J = {solution.cost:.10g} along its "
        f"negative curvature (λ_min/λ_max = {so.ratio:.3g})",
        diagnostics=diagnostics,
    )
