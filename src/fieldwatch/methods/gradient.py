"""``--method gradient``: reduced-space descent on the controls, exact adjoint gradient.

The unknowns are only the robot's velocities on a time grid; Σ follows from
them by the discrete Kalman filter of :mod:`.gradient_cost`, and the exact
gradient of the discretised cost comes from one forward and one reverse
(adjoint) pass in JAX. Per step that costs O(n²) (diagonal A) or O(n³) (dense
A), against the n⁴ Jacobians of the full-space methods.

1. **Starts**: the start library (:mod:`.starts`: stay, flights to each
   centre and to a grid of spots, circles, tours through the centres, seeded
   random loops), all costed on the coarsest grid (batched with ``vmap``, or one by one with
   the descent's compiled gradient where that is cheaper than compiling); the best ``keep`` are
   (whose paths differ) descended ``SCREEN_ITER`` iterations each, and the
   cheapest of them on to convergence.
2. **Descent**: L-BFGS (SciPy's ``L-BFGS-B``, whose line search only accepts
   steps that lower J), in variables scaled so that the control cost is
   ``½‖x‖²``. A speed limit is a box on the signed speed in polar
   coordinates; ``stay_in_domain`` a box on the control points of the path,
   a quadratic B-spline; both at once, the polar box with the control points
   clipped into the domain in turn. They hold on the whole path, not only at
   the nodes, and exactly (see :class:`_Objective`).
3. **Refinement**: the best answer is carried to grids with Δt halved and
   descended again, until the evaluator's J of the returned path moves less
   than ``tol`` (relative). The discretisation error ``J_Δ − J`` of the final
   grid is reported.

The answer is re-costed by the evaluator (:func:`fieldwatch.model.judge.evaluate`),
independent of the discrete filter. Its verification is *first order*: the
gradient of ``J_Δ`` (projected for the constraints) is small and the
refinement has converged; ``--method auto`` polishes it into a PMP-verified
one where the problem is small.

A team of m robots (``problem.m > 1``, ``docs/model.md``): the controls are
``(N + 1, m, 2)``, the discrete filter's update has rank m, the starts give each
robot its own part of the domain (:func:`fieldwatch.methods.starts.team_library`),
each robot has its own scale, weight and speed limit, and a minimum separation is
a penalty raised until it holds, checked on the returned path
(``verification["least_separation"]``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

from ..budget import Budget, OutOfTimeError, check_memory
from ..errors import invalid
from ..model.judge import evaluate
from ..model.problem import Problem
from ..model.team import SEPARATION_SAMPLES, pair_distances
from .contract import Status, candidate_record, passing
from .paths import team_positions
from .result import Solution
from .starts import start_library, team_library
from .verify import (
    VERIFY_RTOL,
    Progress,
    Stopwatch,
    check_speed_limit,
    check_team_limits,
    no_progress,
)

#: refinement stops when the evaluator's J moves less than this, relative
DEFAULT_TOL = 1e-5
#: the coarsest grid: this many steps per second of horizon, at least MIN_STEPS
STEPS_PER_SECOND = 10.0
MIN_STEPS = 200
#: no grid finer than this many steps
MAX_STEPS = 200_000
#: first-order optimality: ‖∇J_Δ‖ (scaled variables) relative to |J| at most this
FIRST_ORDER_RTOL = 1e-5
#: starts descended on the coarsest grid
DEFAULT_KEEP = 6
#: a screening batch holds about this many entries of Σ over its steps (time per pass)
SCREEN_WORK = 200_000_000
#: starts × steps × n² up to which the starts are screened one by one with the descent's
#: compiled value_and_grad, not a batched function compiled for it (grid-3x3: 1.4e6, 0.1 s
#: against 0.6-1 s of compiling; grid-5x5: 1.3e7, 0.3 s; grid-10x10: 2e8, 3.7 s against 1.3 s
#: batched + its compiling)
SEQUENTIAL_SCREEN_WORK = 30_000_000
#: starts descended differ by this fraction of the domain's diagonal (RMS over the path)
DIVERSITY = 0.02
#: L-BFGS iterations per start and grid
MAX_ITER = 3000
#: a descent stops once ‖projected ∇J_Δ‖ ≤ this fraction of the first-order test's bound
#: (FIRST_ORDER_RTOL · |J|): L-BFGS-B's own tests, at rounding level, ran on to MAX_ITER
STOP_FRACTION = 0.1
#: every start descended gets this many iterations first; only the cheapest then
#: goes on to convergence (successive halving: a long horizon's starts cost a minute each)
SCREEN_ITER = 150
#: a penalty's weight (or a team's separation multipliers) is raised this many times at most
PENALTY_ROUNDS = 8


@dataclass(eq=False)
class _Descent:
    """One start's descent on one grid."""

    name: str
    u: np.ndarray
    J: float
    gnorm: float
    iterations: int
    converged: bool
    message: str
    seconds: float
    hull_excess: float = 0.0


@dataclass(eq=False)
class _Level:
    """The best answer on one grid, re-costed by the evaluator."""

    N: int
    t: np.ndarray
    descent: _Descent
    evaluation: Any
    record: dict[str, Any] = field(default_factory=dict)

    @property
    def J_eval(self) -> float:
        return float(self.evaluation.cost)



def inward_wall_gradient(problem: Problem, dc, u: np.ndarray) -> np.ndarray:
    """``∂J_Δ/∂z`` pointing into the domain where a control point ``z_j`` lies on a wall.

    The path's control points are ``b_0 … b_{N−1}, p_N`` (``b_k = p_k + Δ u_k / 2``);
    with ``u_0 = 2(b_0 − p0)/Δ``, ``u_k = (b_k − b_{k−1})/Δ``, ``u_N = 2(p_N − b_{N−1})/Δ``
    the chain rule gives ``∂J_Δ/∂z`` from ``∂J_Δ/∂u``. At an optimum on a wall it points
    out of the domain; an inward component is a multiplier of the wrong sign. Zero where
    no point is on a wall. Shape of ``u`` (one robot ``(K, 2)``, a team ``(K, m, 2)``).
    """
    dt = dc.dt
    p = dc.positions(u)
    z = np.concatenate([p[:-1] + 0.5 * dt * u[:-1], p[-1:]])
    bounds = problem.domain.bounds
    band = 1e-9 * (problem.domain.size + float(np.max(np.abs(bounds))))
    up, down = z >= bounds[:, 1] - band, z <= bounds[:, 0] + band
    if not (up.any() or down.any()):
        return np.zeros_like(z)
    _, gu = dc.value_and_grad(u)
    gz = np.empty_like(z)
    gz[0] = 2.0 * gu[0] - gu[1]
    gz[1:-2] = gu[1:-2] - gu[2:-1]
    gz[-2] = gu[-2] - 2.0 * gu[-1]
    gz[-1] = 2.0 * gu[-1]
    gz /= dt
    return np.where(up, np.maximum(gz, 0.0), 0.0) + np.where(down, np.maximum(-gz, 0.0), 0.0)


class _Objective:
    """``J_Δ`` in the optimiser's variables ``x``, with the constraints as exact bounds.

    - Free robot: ``x = s u`` with ``s = √(Δ w_u)``, so that the control cost
      is about ``½‖x‖²``.
    - Speed limit: polar coordinates with a signed speed,
      ``u_k = σ_k (cos θ_k, sin θ_k)``, ``x = (s σ, θ)``; the limit is the box
      ``|σ_k| ≤ u_max``. As u is linear between nodes,
      ``‖u(t)‖ ≤ max(‖u_k‖, ‖u_{k+1}‖) ≤ u_max`` on the whole path.
    - ``stay_in_domain``: the path is a uniform quadratic B-spline (C¹, knots
      at the nodes) whose control points are ``b_k = p_k + Δ u_k / 2``
      (``p_{k+1} = (b_k + b_{k+1})/2``); ``x = (b_0 … b_{N−1}, p_N)`` boxed in
      the domain. Each piece lies in the convex hull of ``p_k, b_k, p_{k+1}``,
      so the whole path provably stays inside.
    - Both (``"polar-hull"``): the polar coordinates, boxed by ``u_max`` as
      above, give the steps ``v_k``; the control points follow them clipped
      into the domain's box in turn, ``b_0 = clip(p0 + Δ v_0 / 2)``,
      ``b_k = clip(b_{k−1} + Δ v_k)``, ``p_N = clip(b_{N−1} + Δ v_N / 2)``, and
      ``u`` is read from them as for ``stay_in_domain``. Clipping onto a convex
      box never lengthens a step, so ``‖u_k‖ ≤ ‖v_k‖ ≤ u_max`` and the hull
      stays inside: both hold exactly for every ``x`` (a step into a wall
      slides along it), with no penalty. Away from the walls it is the polar
      form. (A speed penalty on the B-spline's points, raised until it held,
      made the descent stiff: 13 000 iterations for 13 s of horizon.) A step
      pushing past a wall is flat in that direction, which would hide whether
      leaving the wall pays: the first-order test adds :meth:`wall_excess`,
      the sign of each wall's multiplier.
    """

    def __init__(self, dc, problem: Problem):
        import jax
        import jax.numpy as jnp

        from .gradient_cost import jit

        self.dc = dc
        self.problem = problem
        self.N = dc.grid.N
        self.scale = math.sqrt(dc.dt * problem.control_weight)
        self.weight = 0.0  # a penalty's weight (a team's; one robot's constraints are exact)
        self.seconds = 0.0  # the slowest evaluation so far (see _Guarded)
        s, dt, K = self.scale, dc.dt, dc.grid.N + 1
        u_max = problem.u_max
        if problem.stay_in_domain:
            self.mode = "hull" if u_max is None else "polar-hull"
        else:
            self.mode = "polar" if u_max is not None else "free"
        lo, hi = problem.domain.bounds[:, 0], problem.domain.bounds[:, 1]
        if self.mode == "hull":
            self.bounds = [(lo[j], hi[j]) for _ in range(K) for j in range(2)]
        elif self.mode in ("polar", "polar-hull"):
            self.bounds = [(-u_max * s, u_max * s)] * K + [(None, None)] * K
        else:
            self.bounds = None

        def clip(y):
            return jnp.clip(y, lo, hi)

        def clipped(v):
            """The control points ``b_0 … b_{N−1}, p_N`` of the steps ``v``, clipped in turn."""

            def step(b, vk):
                b = clip(b + dt * vk)
                return b, b

            b0 = clip(jnp.asarray(problem.p0) + 0.5 * dt * v[0])
            _, inner = jax.lax.scan(step, b0, v[1:-1])
            b = jnp.concatenate([b0[None], inner])
            return jnp.concatenate([b, clip(b[-1] + 0.5 * dt * v[-1])[None]])

        def to_u(x, xp=jnp):
            if self.mode == "free":
                return x.reshape(-1, 2) / s
            if self.mode in ("polar", "polar-hull"):
                speed, angle = x[:K] / s, x[K:]
                v = speed[:, None] * xp.stack([xp.cos(angle), xp.sin(angle)], axis=1)
                if self.mode == "polar":
                    return v
                z, xp = clipped(jnp.asarray(v)), jnp
            else:
                z = x.reshape(-1, 2)
            b, pN = z[:-1], z[-1]
            first = 2.0 * (b[0] - xp.asarray(problem.p0)) / dt
            inner = (b[1:] - b[:-1]) / dt
            last = 2.0 * (pN - b[-1]) / dt
            return xp.concatenate([first[None], inner, last[None]])

        self.site, self.site_shift = site_penalty(dc, problem)

        def fun(x, weight, site_shift):
            u = to_u(x)
            J = dc.cost(u)
            if self.site is not None:  # obstacles, a geofence polygon: PHR (methods/obstacles)
                J = J + self.site.value(dc.positions_fn(u)[0], u, weight, site_shift, jnp)
            return J

        self._to_u = to_u
        self._vg = jit(jax.value_and_grad(fun))
        if self.mode == "polar-hull":  # the clipping is a scan: compiled once, also outside
            self._to_u_jit = jit(to_u)

    def to_u(self, x: np.ndarray) -> np.ndarray:
        if self.mode == "polar-hull":
            return np.asarray(self._to_u_jit(np.asarray(x, dtype=float)))
        return self._to_u(np.asarray(x, dtype=float), xp=np)

    def from_u(self, u: np.ndarray) -> np.ndarray:
        """Variables for the controls ``u`` (clipped to the constraints where they break them)."""
        u = np.asarray(u, dtype=float)
        pr = self.problem
        if self.mode == "free":
            return (u * self.scale).reshape(-1)
        if self.mode in ("polar", "polar-hull"):
            speed = np.minimum(np.linalg.norm(u, axis=1), pr.u_max)
            angle = np.arctan2(u[:, 1], u[:, 0])
            return np.concatenate([speed * self.scale, angle])
        p = self.dc.positions(u)
        z = np.concatenate([p[:-1] + 0.5 * self.dc.dt * u[:-1], p[-1:]])
        lo, hi = pr.domain.bounds[:, 0], pr.domain.bounds[:, 1]
        return np.clip(z, lo, hi).reshape(-1)

    def projected_gradient(self, x: np.ndarray, g: np.ndarray) -> np.ndarray:
        """The gradient without the components that push through an active bound."""
        if self.bounds is None:
            return g
        if getattr(self, "_box", None) is None:  # the bounds as arrays, once
            lo = np.array([-np.inf if b[0] is None else b[0] for b in self.bounds])
            hi = np.array([np.inf if b[1] is None else b[1] for b in self.bounds])
            self._box = lo, hi, np.where(np.isfinite(hi - lo), hi - lo, 1.0)
        lo, hi, span = self._box
        g = g.copy()
        g[(x <= lo + 1e-12 * span) & (g > 0)] = 0.0
        g[(x >= hi - 1e-12 * span) & (g < 0)] = 0.0
        return g

    def first_order(self, x: np.ndarray, g: np.ndarray) -> float:
        """‖projected ∇J_Δ‖ in units of the free variables ``s u`` (B-spline: ``× Δ/s``)."""
        norm = float(np.linalg.norm(self.projected_gradient(x, g)))
        return norm * self.dc.dt / self.scale if self.mode == "hull" else norm

    def wall_excess(self, x: np.ndarray) -> float:
        """``"polar-hull"``: how far leaving a wall would pay, in the units of
        :meth:`first_order` (0 if no point is on a wall, or none would).

        Where the path's control points ``z_j`` (``b_0 … b_{N−1}, p_N``) lie on a wall,
        ``∂J_Δ/∂z_j`` (the chain rule through ``u`` of them) must point out of the
        domain: a component inwards is a wall's multiplier of the wrong sign, a descent
        direction the clipped steps cannot see. Its norm, ``× Δ/s`` as for the B-spline.
        """
        if self.mode != "polar-hull":
            return 0.0
        inward = inward_wall_gradient(self.problem, self.dc, self.to_u(x))
        return float(np.linalg.norm(inward)) * self.dc.dt / self.scale

    def value_and_grad(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        J, g = self._vg(x, self.weight, 0.0 if self.site is None else self.site_shift)
        return float(J), np.asarray(g)

    def raise_penalty(self, x: np.ndarray) -> None:
        """After a round that left a penalised constraint broken: the weight × 100 (a site's
        keep-out regions: :func:`raise_site_penalty`)."""
        if self.site is not None:
            raise_site_penalty(self, self.to_u(x))
            return
        self.weight *= 100.0

    def feasible(self, x: np.ndarray) -> np.ndarray:
        """``x`` with any speed excess left by a penalty removed exactly, by shrinking the
        path towards ``p0``: ``u → λu`` maps each control point to ``p0 + λ(b − p0)``,
        inside the (convex) domain."""
        excess = self.speed_excess(x)
        if excess > 0:
            x = self.from_u(self.to_u(x) / ((1.0 + excess) * (1.0 + 1e-12)))
        return x

    def speed_excess(self, x: np.ndarray) -> float:
        """How far the fastest node exceeds ``u_max``, relative (0 within it or unlimited)."""
        if self.problem.u_max is None:
            return 0.0
        u = self.to_u(x)
        return max(0.0, float(np.linalg.norm(u, axis=1).max() / self.problem.u_max - 1.0))

    @property
    def penalised(self) -> bool:
        """Whether a constraint is a penalty (for one robot only a site's keep-out regions:
        the others are exact)."""
        return self.site is not None

    def initial_weight(self, J0: float) -> float:
        """The penalty's first weight, from the start's ``J_Δ``."""
        return 10.0 * max(abs(J0), 1.0) / self.problem.duration

    def penalty_excess(self, x: np.ndarray) -> float:
        """How far the penalised constraints are broken, relative (0: they hold)."""
        return self.speed_excess(x) + site_breach(self, x)


#: the separation penalty aims this fraction beyond ``min_separation``, so that the
#: penalised optimum (which breaks its target by O(1/weight)) holds the real one
SEPARATION_MARGIN = 1e-3


class _TeamObjective(_Objective):
    """:class:`_Objective` for a team of m robots: ``u`` of shape (N + 1, m, 2).

    The same four forms, robot by robot, each robot scaled by ``s_j = √(Δ w_j)``:
    free velocities; polar coordinates boxed by each robot's ``u_max``; the
    B-spline control points boxed in the domain; both, the polar steps clipped
    into the domain in turn (``"polar-hull"``, exact for every ``x``, as one
    robot's). A minimum separation is an augmented Lagrangian (PHR) in every form
    on ``c = (s'² − d²_ij) / s'² ≤ 0`` at the nodes and three points inside each
    step, ``s' = (1 + SEPARATION_MARGIN) s``: its multipliers are updated and its
    weight raised (:meth:`raise_penalty`) until the separation holds at
    ``SEPARATION_SAMPLES`` points per step (a plain penalty raised until then made
    the descent stiff: L-BFGS stopped with the gradient at 1e-2 of J).
    """

    def __init__(self, dc, problem: Problem):  # noqa: C901 (one closure per form)
        import jax
        import jax.numpy as jnp

        from .gradient_cost import jit

        self.dc = dc
        self.problem = problem
        self.N = dc.grid.N
        m, K, dt = problem.m, dc.grid.N + 1, dc.dt
        self.m = m
        s = np.sqrt(dt * np.asarray(problem.weights))  # (m,)
        self.scale = float(np.sqrt(dt * np.mean(problem.weights)))
        self.scales = s
        self.weight = 0.0
        self.seconds = 0.0
        limits = problem.speed_limits
        self.limits = limits
        sep = problem.min_separation
        self.separation = sep
        if problem.stay_in_domain:
            self.mode = "hull" if limits is None else "polar-hull"
        else:
            self.mode = "polar" if limits is not None else "free"
        lo, hi = problem.domain.bounds[:, 0], problem.domain.bounds[:, 1]
        if self.mode == "hull":
            self.bounds = [(lo[c], hi[c]) for _ in range(K) for _ in range(m) for c in range(2)]
        elif self.mode in ("polar", "polar-hull"):
            top = np.tile(limits * s, K)
            self.bounds = [(-b, b) for b in top] + [(None, None)] * (K * m)
        else:
            self.bounds = None
        s_j = jnp.asarray(s)
        P0 = jnp.asarray(problem.P0)

        def clipped(v):
            """Each robot's control points of the steps ``v`` (K, m, 2), clipped in turn."""

            def step(b, vk):
                b = jnp.clip(b + dt * vk, lo, hi)
                return b, b

            b0 = jnp.clip(P0 + 0.5 * dt * v[0], lo, hi)
            _, inner = jax.lax.scan(step, b0, v[1:-1])
            b = jnp.concatenate([b0[None], inner])
            return jnp.concatenate([b, jnp.clip(b[-1] + 0.5 * dt * v[-1], lo, hi)[None]])

        def to_u(x, xp=jnp):
            sj = s_j if xp is jnp else s
            if self.mode == "free":
                return x.reshape(K, m, 2) / sj[None, :, None]
            if self.mode in ("polar", "polar-hull"):
                speed = x[: K * m].reshape(K, m) / sj[None, :]
                angle = x[K * m:].reshape(K, m)
                v = speed[..., None] * xp.stack([xp.cos(angle), xp.sin(angle)], axis=-1)
                if self.mode == "polar":
                    return v
                z, xp = clipped(jnp.asarray(v)), jnp
            else:
                z = x.reshape(K, m, 2)
            b, pN = z[:-1], z[-1]
            first = 2.0 * (b[0] - (P0 if xp is jnp else np.asarray(problem.P0))) / dt
            inner = (b[1:] - b[:-1]) / dt
            last = 2.0 * (pN - b[-1]) / dt
            return xp.concatenate([first[None], inner, last[None]])

        self._pairs = np.triu_indices(m, 1)
        # the separation's augmented Lagrangian: one shift per pair and sample point
        self.sep_shift = (
            np.zeros((4 * self.N + 1) * len(self._pairs[0])) if sep is not None else None
        )

        self.site, self.site_shift = site_penalty(dc, problem)

        def fun(x, weight, sep_shift, site_shift):
            u = to_u(x)
            J = dc.cost(u)
            if self.site is not None:
                J = J + self.site.value(dc.positions_fn(u)[0], u, weight, site_shift, jnp)
            if sep is not None:  # PHR: ρ/2 Σ (max(c + shift, 0)² − shift²), ρ/2 = weight Δ / 4
                c = self.separation_constraints(u, jnp)
                J = J + weight * dt / 4.0 * jnp.sum(
                    jnp.maximum(c + sep_shift, 0.0) ** 2 - sep_shift**2
                )
            return J

        self._to_u = to_u
        self._vg = jit(jax.value_and_grad(fun))
        if self.mode == "polar-hull":
            self._to_u_jit = jit(to_u)

    def separation_constraints(self, u, xp=np):
        """``c = (s'² − d²_ij) / s'² ≤ 0`` for every pair at the nodes and three points inside
        each step (``s' = (1 + SEPARATION_MARGIN) min_separation``)."""
        p, _ = self.dc.positions_fn(u, xp=xp)
        q = team_positions(p, u, self.dc.dt, 4, xp=xp)
        i, j = self._pairs
        s2 = (self.separation * (1.0 + SEPARATION_MARGIN)) ** 2
        return ((s2 - xp.sum((q[:, i] - q[:, j]) ** 2, axis=-1)) / s2).reshape(-1)

    def value_and_grad(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        shift = 0.0 if self.sep_shift is None else self.sep_shift
        site_shift = 0.0 if self.site is None else self.site_shift
        J, g = self._vg(x, self.weight, shift, site_shift)
        return float(J), np.asarray(g)

    def raise_penalty(self, x: np.ndarray) -> None:
        """After a round that left a constraint broken: the separation's multipliers are
        updated (``shift ← max(c + shift, 0)``) and the weight × 10 when the breach has not
        fallen to a quarter of the last round's (a speed penalty alone: weight × 100)."""
        if self.site is not None and self.sep_shift is None:
            raise_site_penalty(self, self.to_u(x))
            return
        if self.sep_shift is None:
            self.weight *= 100.0
            return
        if self.site is not None:  # the regions' multipliers too, at the same weight
            u = self.to_u(x)
            self.site_shift = self.site.update(self.dc.positions(u), u, self.site_shift)
        c = self.separation_constraints(self.to_u(x))
        breach = float(np.max(c, initial=0.0))
        if breach > 0.25 * getattr(self, "_breach", np.inf):
            self.weight *= 10.0
            self.sep_shift = self.sep_shift / 10.0  # the same multipliers ρ · shift
        self._breach = breach
        self.sep_shift = np.maximum(c + self.sep_shift, 0.0)

    def from_u(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        pr = self.problem
        s = self.scales
        if self.mode == "free":
            return (u * s[None, :, None]).reshape(-1)
        if self.mode in ("polar", "polar-hull"):
            speed = np.minimum(np.linalg.norm(u, axis=-1), self.limits[None, :])
            angle = np.arctan2(u[..., 1], u[..., 0])
            return np.concatenate([(speed * s[None, :]).reshape(-1), angle.reshape(-1)])
        p = self.dc.positions(u)
        z = np.concatenate([p[:-1] + 0.5 * self.dc.dt * u[:-1], p[-1:]])
        lo, hi = pr.domain.bounds[:, 0], pr.domain.bounds[:, 1]
        return np.clip(z, lo, hi).reshape(-1)

    def first_order(self, x: np.ndarray, g: np.ndarray) -> float:
        """‖projected ∇J_Δ‖ in units of the free variables ``s_j u_j``."""
        pg = self.projected_gradient(x, g)
        if self.mode == "hull":
            K = self.N + 1
            per = np.broadcast_to((self.dc.dt / self.scales)[None, :, None], (K, self.m, 2))
            return float(np.linalg.norm(pg * per.reshape(-1)))
        return float(np.linalg.norm(pg))

    def wall_excess(self, x: np.ndarray) -> float:
        """:meth:`_Objective.wall_excess` for every robot (its own scale ``s_j``)."""
        if self.mode != "polar-hull":
            return 0.0
        inward = inward_wall_gradient(self.problem, self.dc, self.to_u(x))  # (K, m, 2)
        return float(np.linalg.norm(inward * (self.dc.dt / self.scales)[None, :, None]))

    @property
    def penalised(self) -> bool:
        return self.separation is not None or self.site is not None

    def initial_weight(self, J0: float) -> float:
        return 10.0 * max(abs(J0), 1.0) / self.problem.duration

    def speed_excess(self, x: np.ndarray) -> float:
        """How far the fastest robot's fastest node exceeds its limit, relative."""
        if self.limits is None:
            return 0.0
        speed = np.linalg.norm(self.to_u(x), axis=-1)  # (K, m)
        return max(0.0, float(np.max(speed / self.limits[None, :])) - 1.0)

    def separation_excess(self, x: np.ndarray) -> float:
        """How far the robots come closer than ``min_separation``, relative (0: never)."""
        if self.separation is None:
            return 0.0
        u = self.to_u(x)
        q = team_positions(self.dc.positions(u), u, self.dc.dt, SEPARATION_SAMPLES)
        return max(0.0, 1.0 - float(np.min(pair_distances(q))) / self.separation)

    def penalty_excess(self, x: np.ndarray) -> float:
        return self.separation_excess(x) + site_breach(self, x)


def site_penalty(dc, problem: Problem):
    """A site's keep-out penalty (:class:`~fieldwatch.methods.obstacles.SitePenalty`) and its
    zero shifts, or ``(None, None)`` without obstacles or a fenced ``stay_in_domain``."""
    from . import obstacles

    if not obstacles.active(problem):
        return None, None
    site = obstacles.SitePenalty(problem, dc.dt)
    return site, np.zeros(site.size(dc.grid.N))


def raise_site_penalty(obj: _Objective, u: np.ndarray) -> None:
    """After a round that left a region breached: the shifts moved (``shift ← max(c +
    shift, 0)``), and the weight × 10 where the breach has not fallen to a quarter of the
    last round's (the separation's rule)."""
    p = obj.dc.positions(u)
    breach = obj.site.breach(p, u)
    if breach > 0.25 * getattr(obj, "_site_breach", np.inf):
        obj.weight *= 10.0
        obj.site_shift = obj.site_shift / 10.0  # the same multipliers ρ · shift
    obj._site_breach = breach
    obj.site_shift = obj.site.update(p, u, obj.site_shift)


def site_breach(obj: _Objective, x: np.ndarray) -> float:
    """How far a sample of the path comes inside a region's least distance (in ``ℓ``)."""
    if obj.site is None:
        return 0.0
    u = obj.to_u(x)
    return obj.site.breach(obj.dc.positions(u), u)


def objective(dc, problem: Problem) -> _Objective:
    """The optimiser's objective: one robot's, or a team's."""
    return _TeamObjective(dc, problem) if problem.m > 1 else _Objective(dc, problem)


class _DeadlineError(Exception):
    """The next evaluation would end past the deadline."""


class _Guarded:
    """``obj.value_and_grad`` that refuses to start an evaluation it cannot finish in time.

    It keeps the cheapest point evaluated (L-BFGS-B's line search only accepts
    decrease, so that is also its current iterate). The estimate of the next
    evaluation is the slowest one so far on this grid (``obj.seconds``, kept
    across descents), at least ``estimate``.
    """

    def __init__(self, obj: _Objective, deadline: float | None, estimate: float):
        self.obj, self.deadline = obj, deadline
        obj.seconds = max(obj.seconds, estimate)
        self.best: tuple[float, np.ndarray, np.ndarray] | None = None

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        start = time.perf_counter()
        if self.deadline is not None and start + self.obj.seconds > self.deadline:
            raise _DeadlineError
        J, g = self.obj.value_and_grad(x)
        self.obj.seconds = max(self.obj.seconds, time.perf_counter() - start)
        if self.best is None or J < self.best[0]:
            self.best = (J, np.array(x), g)
        return J, g


def _descend(
    obj: _Objective,
    name: str,
    u0: np.ndarray,
    *,
    deadline,
    say,
    label,
    max_iter=MAX_ITER,
    J_start: float = math.nan,
    estimate: float = 0.0,
) -> _Descent:
    """L-BFGS-B from ``u0``; with the speed penalty raised until the limit holds.

    Stops before an evaluation that would end past ``deadline`` (``estimate``:
    seconds of the first), keeping the cheapest point met; from ``J_start``
    (the start's screened ``J_Δ``) when there was no time for any.
    """
    clock = Stopwatch()
    pr = obj.problem
    x = obj.from_u(u0)
    fun = _Guarded(obj, deadline, estimate)
    penalised = obj.penalised
    state = {"k": 0, "last": 0.0}
    message = "stopped by the time limit before its first evaluation"

    def callback(intermediate_result):
        state["k"] += 1
        now = time.perf_counter()
        if deadline is not None and now > deadline:
            raise StopIteration
        if fun.best is not None:
            J, xb, g = fun.best
            if obj.first_order(xb, g) <= STOP_FRACTION * FIRST_ORDER_RTOL * max(abs(J), 1.0):
                raise StopIteration
        if now - state["last"] > 0.2:
            state["last"] = now
            say(f"{label}iter {state['k']:5d}  J_Δ = {intermediate_result.fun:.10g}")

    try:
        with threadpool_limits(1):  # L-BFGS-B's small BLAS calls: threads only contend
            if penalised:
                J0, _ = fun(x)
                obj.weight = obj.initial_weight(J0)
                fun.best = None  # J0 was costed without the penalty: not comparable
            rounds = PENALTY_ROUNDS if penalised else 1
            for r in range(rounds):
                result = minimize(
                    fun,
                    x,
                    jac=True,
                    method="L-BFGS-B",
                    bounds=obj.bounds,
                    callback=callback,
                    options={"maxiter": max_iter, "maxcor": 20, "ftol": 1e-15, "gtol": 1e-12},
                )
                x, message = result.x, str(result.message)
                if deadline is not None and time.perf_counter() > deadline:
                    break
                if obj.penalty_excess(x) <= 1e-10 or r == rounds - 1:
                    break  # (after the last round, its best point stands)
                obj.raise_penalty(x)
                fun.best = None  # a new penalty: earlier values are not comparable
    except _DeadlineError:
        message = "stopped by the time limit (the next evaluation would not end in time)"
    if fun.best is None:  # no evaluation at all: the start as it was screened
        u = obj.to_u(x)
        return _Descent(name, u, J_start, math.inf, state["k"], False, message, clock.elapsed,
                        _hull_excess(pr, obj.dc, u))
    J, x, g = fun.best
    if penalised:
        x = obj.feasible(x)  # any breach left removed exactly
        weight, obj.weight = obj.weight, 0.0
        J, _ = obj.value_and_grad(x)  # J_Δ itself, without the penalty
        obj.weight = weight
    gnorm = math.hypot(obj.first_order(x, g), obj.wall_excess(x))
    converged = gnorm <= FIRST_ORDER_RTOL * max(abs(J), 1.0)
    u = obj.to_u(x)
    return _Descent(
        name=name,
        u=u,
        J=J,
        gnorm=gnorm,
        iterations=state["k"],
        converged=bool(converged),
        message=message,
        seconds=clock.elapsed,
        hull_excess=_hull_excess(pr, obj.dc, u),
    )


def _hull_excess(problem: Problem, dc, u: np.ndarray) -> float:
    """How far the path's B-spline control points lie outside the domain (0 inside)."""
    p = dc.positions(u)
    q = np.concatenate([p, p[:-1] + 0.5 * dc.dt * u[:-1]])
    lo, hi = problem.domain.bounds[:, 0], problem.domain.bounds[:, 1]
    return float(np.max(np.maximum(lo - q, 0.0) + np.maximum(q - hi, 0.0)))


def _start_controls(
    problem: Problem, t: np.ndarray, starts, seed: int
) -> list[tuple[str, np.ndarray]]:
    """The starts' velocities at the grid's nodes: the given paths, or the start library."""
    if starts is None:
        if problem.m > 1 and problem.layout is not None and problem.layout.obstacles:
            from .routes import site_team_starts  # each robot routed round the obstacles

            return site_team_starts(problem, t, seed=seed)
        if problem.m > 1:
            return team_library(problem, t, seed=seed)
        if problem.layout is not None and problem.layout.obstacles:
            from .routes import site_starts  # routed round the obstacles

            return site_starts(problem, t, seed=seed)
        return start_library(problem, t, seed=seed)
    return [(name, np.asarray(path.u(t), dtype=float)) for name, path in starts]


def _diverse(order: np.ndarray, paths: np.ndarray, keep: int, distance: float) -> list[int]:
    """The first ``keep`` of ``order`` whose paths differ (RMS distance > ``distance``)."""
    chosen: list[int] = []
    paths = paths.reshape(paths.shape[0], paths.shape[1], -1)  # a team's robots side by side
    for i in order:
        if all(np.sqrt(np.mean(np.sum((paths[i] - paths[j]) ** 2, axis=1))) > distance
               for j in chosen):
            chosen.append(int(i))
        if len(chosen) == keep:
            break
    return chosen


def local_optima(
    records: list[dict[str, Any]], steps: int, rtol: float = 1e-5
) -> list[dict[str, Any]]:
    """The distinct local optima among converged descents: ``J_Δ``, how many starts, which.

    Two descents reached the same optimum when their ``J_Δ`` (on the coarsest
    grid, ``steps`` steps) agree to ``rtol``.
    """
    done = sorted(
        (r for r in records if r.get("descended") and r.get("converged")), key=lambda r: r["cost"]
    )
    optima: list[dict[str, Any]] = []
    for r in done:
        for o in optima:
            if abs(r["cost"] - o["cost"]) <= rtol * abs(o["cost"]):
                o["count"] += 1
                o["starts"].append(r["candidate"])
                break
        else:
            optima.append(
                {"cost": r["cost"], "count": 1, "starts": [r["candidate"]],
                 "end_position": r.get("end_position"), "measure": f"J_Δ on {steps} steps"}
            )
    return optima


def _screen_chunk(n: int, N: int) -> int:
    """Starts costed per batched pass: about ``SCREEN_WORK`` step-entries of Σ per pass."""
    return int(np.clip(SCREEN_WORK // max(N * n * n, 1), 1, 64))


def _screen(
    dc, cands: list[tuple[str, np.ndarray]], budget: Budget, obj: _Objective | None = None
) -> tuple[np.ndarray, float]:
    """``J_Δ`` of every start; NaN where not costed.

    Small work (:func:`_screen_one_by_one`): one start after another with the descent's own
    compiled ``value_and_grad`` (``obj``), which saves compiling a second, batched function
    (0.6–1 s, more than costing the starts takes there). Otherwise in batches (``vmap``) of one
    compiled size. Screening stops once it has used a quarter of the time that was left when
    it began (the first batch or start always runs; the time auto's earlier stages took is
    not counted against it), so that descents keep most of it. Also returns the seconds one
    start's forward pass took (the slowest batch's, per start).
    """
    if obj is not None and _screen_one_by_one(dc, obj, cands):
        return _screen_sequential(obj, cands, budget)
    over = _screening_over(budget)
    n, N = dc.problem.n, dc.grid.N
    chunk = min(_screen_chunk(n, N), len(cands))
    U = np.stack([u for _, u in cands])
    out = np.full(len(cands), np.nan)
    per_start = 0.0
    for a in range(0, len(cands), chunk):
        if a and over():
            break
        part = U[a : a + chunk]
        if part.shape[0] < chunk:  # pad to the compiled batch size
            part = np.concatenate([part, np.repeat(part[-1:], chunk - part.shape[0], axis=0)])
        start = time.perf_counter()
        out[a : a + chunk] = dc.batch_value(part)[: min(chunk, len(cands) - a)]
        per_start = max(per_start, (time.perf_counter() - start) / chunk)
    return out, per_start


def _screening_over(budget: Budget):
    """A test that screening has used a quarter of the time left when it began (never true
    without a time limit)."""
    if budget.limit is None:
        return lambda: False
    stop = time.perf_counter() + 0.25 * budget.left()
    return lambda: time.perf_counter() > stop


def _screen_one_by_one(dc, obj: _Objective, cands: list[tuple[str, np.ndarray]]) -> bool:
    """Whether to screen with the descent's ``value_and_grad``, start by start: the work
    (starts × steps × n²) is at most ``SEQUENTIAL_SCREEN_WORK`` and every start is exactly
    representable in the descent's variables (``to_u(from_u(u)) = u``: within the speed
    limits, its B-spline inside the domain), so that the value is the batched one's."""
    pr = dc.problem
    if len(cands) * dc.grid.N * pr.n**2 > SEQUENTIAL_SCREEN_WORK:
        return False
    U = np.stack([u for _, u in cands])  # (S, K, 2) or a team's (S, K, m, 2)
    speed = np.linalg.norm(U, axis=-1)
    limits = pr.speed_limits if pr.m > 1 else pr.u_max
    if limits is not None and not np.all(speed <= np.asarray(limits)):
        return False
    if pr.stay_in_domain and any(_hull_excess(pr, dc, u) > 0.0 for u in U):
        return False
    return True


def _screen_sequential(
    obj: _Objective, cands: list[tuple[str, np.ndarray]], budget: Budget
) -> tuple[np.ndarray, float]:
    """:func:`_screen` start by start with ``obj.value_and_grad`` (its penalty weight 0)."""
    out = np.full(len(cands), np.nan)
    over = _screening_over(budget)
    weight, obj.weight = obj.weight, 0.0
    seconds = []
    try:
        for a, (_, u) in enumerate(cands):
            if a and over():
                break
            start = time.perf_counter()
            out[a] = obj.value_and_grad(obj.from_u(u))[0]
            seconds.append(time.perf_counter() - start)
    finally:
        obj.weight = weight
    # a value_and_grad is about three forward passes; the first call paid for compiling
    per_start = max(seconds[1:] or seconds) / 3.0
    return out, per_start


def _check_memory(problem: Problem, grid) -> None:
    """Refuse, before allocating, a grid whose reverse pass would not fit in memory."""
    n, N = problem.n, grid.N
    sigma = 8.0 * n * n
    # checkpoints (one Σ per block) and one block's residuals, a few copies each, a
    # screening batch of Σs, and the answer's Σ at every node (the evaluator's states,
    # their symmetrised copy, the Solution's)
    needed = (
        6 * sigma * (grid.blocks + grid.block)
        + 4 * sigma * _screen_chunk(n, N)
        + 3 * sigma * (N + 1)
        + 64e6
    )
    check_memory(
        needed,
        f"the gradient method's reverse pass (n = {n}, {N} steps)",
        "fewer bases or a shorter horizon",
    )


def _resample(u: np.ndarray, t_old: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    """Piecewise-linear ``u`` on a finer grid (the same path, up to the new nodes' freedom)."""
    if u.ndim == 3:  # a team: each robot's
        flat = u.reshape(u.shape[0], -1)
        cols = [np.interp(t_new, t_old, flat[:, j]) for j in range(flat.shape[1])]
        return np.column_stack(cols).reshape(t_new.size, *u.shape[1:])
    return np.column_stack([np.interp(t_new, t_old, u[:, j]) for j in range(2)])


def initial_steps(problem: Problem) -> int:
    """Steps of the coarsest grid: ``STEPS_PER_SECOND`` per second, at least ``MIN_STEPS``."""
    return int(min(MAX_STEPS, max(MIN_STEPS, math.ceil(STEPS_PER_SECOND * problem.duration))))


def solve_gradient(
    problem: Problem,
    *,
    tol: float = DEFAULT_TOL,
    time_limit: float | None = None,
    progress: Progress | None = None,
    starts: list | None = None,
    extra_starts: list | None = None,
    keep: int = DEFAULT_KEEP,
    seed: int = 0,
    steps: int | None = None,
    max_levels: int = 6,
) -> Solution:
    """Reduced-space descent on the controls with the exact adjoint gradient.

    Parameters
    ----------
    problem : Problem
    tol : float
        Refinement stops when the evaluator's J moves less than ``tol``
        (relative) between two grids.
    time_limit : float, optional
        Seconds for the whole solve, evaluator included; the best answer so
        far is returned (not verified) when they are up.
    progress : callable, optional
        Receives one line per stage and updating iteration lines.
    starts : list of (name, Trajectory), optional
        Starting paths; default the start library
        (:func:`fieldwatch.methods.starts.start_library`).
    extra_starts : list of (name, Trajectory), optional
        Paths added to those (e.g. the baseline patrols'), screened with them.
    keep : int
        Starts descended on the coarsest grid: the cheapest by ``J_Δ`` whose
        paths differ.
    seed : int
        Seed of the library's random loops.
    steps : int, optional
        Steps of the coarsest grid; default :func:`initial_steps`.
    max_levels : int
        Grids at most (each halving Δt).

    Returns
    -------
    Solution
        ``method="gradient"``; ``verification`` holds the evaluator's cost,
        ``J_Δ``, the discretisation error, the gradient norm, the refinement
        history; ``diagnostics["candidates"]`` every start descended.
    """
    from .gradient_cost import DiscreteCost, make_grid

    checks = [("tol", tol), ("keep", keep), ("max_levels", max_levels)]
    if not isinstance(time_limit, Budget):
        checks.append(("time_limit", time_limit))
    for key, value in checks:
        if value is not None and not value > 0:
            raise invalid(key, f"must be > 0; got {value!r}")
    say = progress or no_progress
    clock = Stopwatch()
    budget = Budget.of(time_limit)
    deadline = budget.deadline
    N = int(steps) if steps is not None else initial_steps(problem)
    grid = make_grid(N)
    dc = DiscreteCost(problem, grid)
    obj = objective(dc, problem)
    _check_memory(problem, grid)
    cands = _start_controls(problem, dc.t, starts, seed)
    cands += [(name, np.asarray(path.u(dc.t), dtype=float)) for name, path in extra_starts or []]
    say(f"gradient: {len(cands)} starts to cost on {grid.N} steps (Δt = {dc.dt:.3g} s)")
    screened, per_start = _screen(dc, cands, budget, obj)
    if np.isnan(screened).any():
        say(f"gradient: {int(np.sum(~np.isnan(screened)))} of {len(cands)} starts costed "
            "(screening stopped at a quarter of the time limit)")
    order = np.argsort(np.where(np.isfinite(screened), screened, np.inf))
    order = order[~np.isnan(screened[order])]
    paths = np.stack([dc.positions(u) for _, u in cands])
    if obj.site is not None:  # starts clear of the keep-out regions first
        from .obstacles import order_starts

        order = order_starts(problem, list(paths), screened)
    picked = _diverse(order, paths, max(1, keep), DIVERSITY * problem.domain.size)
    records: list[dict[str, Any]] = [
        {"candidate": name, "start_cost": float(J0), "descended": False}
        for (name, _), J0 in zip(cands, screened, strict=True)
    ]
    descents: list[tuple[int, _Descent]] = []
    for i in picked:
        name, u0 = cands[i]
        if deadline is not None and time.perf_counter() > deadline and descents:
            break
        say(f"gradient: start {name!r} (J_Δ = {screened[i]:.8g})")
        d = _descend(
            obj, name, u0, deadline=deadline, say=say, label=f"{name}: ", max_iter=SCREEN_ITER,
            J_start=float(screened[i]), estimate=3.0 * per_start,
        )
        descents.append((int(i), d))
        _record_descent(records[i], d, dc)
    cut = len(picked) - len(descents)  # starts the time limit left undescended
    i, best = min(descents, key=lambda item: item[1].J)
    if not best.converged and not (deadline is not None and time.perf_counter() > deadline):
        say(f"gradient: start {best.name!r} on to convergence (J_Δ = {best.J:.10g})")
        more = _descend(
            obj, best.name, best.u, deadline=deadline, say=say, label=f"{best.name}: ",
            J_start=best.J,
        )
        more.iterations += best.iterations
        more.seconds += best.seconds
        best = more
        _record_descent(records[i], best, dc)
    levels: list[_Level] = []
    try:
        level = _level(problem, dc, best, budget)
    except OutOfTimeError as exc:
        return _unrecosted(problem, dc, best, records, str(exc), clock)
    levels.append(level)
    say(f"gradient: {grid.N} steps: J_Δ = {best.J:.10g}, evaluator J = {level.J_eval:.10g}")
    refined = False
    for _ in range(max_levels - 1):
        if deadline is not None and time.perf_counter() > deadline:
            break
        if 2 * grid.N > MAX_STEPS:
            break
        t_old = dc.t
        grid = make_grid(2 * grid.N)
        dc = DiscreteCost(problem, grid)
        obj = objective(dc, problem)
        u0 = _resample(levels[-1].descent.u, t_old, dc.t)
        d = _descend(
            obj, best.name, u0, deadline=deadline, say=say, label=f"{grid.N} steps: "
        )
        try:
            level = _level(problem, dc, d, budget)
        except OutOfTimeError:
            break  # the previous grid's answer stands, re-costed
        levels.append(level)
        change = abs(level.J_eval - levels[-2].J_eval) / max(abs(level.J_eval), 1e-300)
        say(
            f"gradient: {grid.N} steps: J_Δ = {d.J:.10g}, evaluator J = {level.J_eval:.10g} "
            f"(moved {change:.1e})"
        )
        if change <= tol:
            refined = True
            break
    return _solution(
        problem, levels, records, best.name, refined, tol, clock, deadline,
        search=(len(picked) - cut, len(picked), int(np.sum(~np.isnan(screened))), len(cands)),
    )  # fmt: skip


def _record_descent(record: dict[str, Any], d: _Descent, dc) -> None:
    record.update(
        descended=True,
        cost=d.J,
        converged=d.converged,
        verified=False,
        gradient_norm=d.gnorm,
        iterations=d.iterations,
        seconds=d.seconds,
        end_position=dc.positions(d.u)[-1].tolist(),
    )


def _candidates(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The starts as the contract's candidate records (screened, or descended)."""

    def outcome(r: dict[str, Any]) -> str:
        if not r.get("descended"):
            return "screened"
        if r.get("verified"):
            return "verified"
        return "converged" if r.get("converged") else "not converged"

    return [candidate_record(r, start_key="candidate", outcome=outcome(r)) for r in records]


def _level(problem: Problem, dc, d: _Descent, budget: Budget) -> _Level:
    p = dc.positions(d.u)
    ev = evaluate(problem, dc.t, p, d.u, rtol=VERIFY_RTOL, deadline=budget.final)
    rel = (d.J - ev.cost) / max(abs(ev.cost), 1e-300)
    record = {
        "steps": dc.grid.N,
        "dt": dc.dt,
        "cost_discrete": d.J,
        "cost_evaluator": ev.cost,
        "discretisation_error": float(rel),
        "gradient_norm": d.gnorm,
        "iterations": d.iterations,
        "seconds": d.seconds,
    }
    return _Level(N=dc.grid.N, t=dc.t, descent=d, evaluation=ev, record=record)


def _unrecosted(problem: Problem, dc, d: _Descent, records, why: str, clock) -> Solution:
    """The descent's answer when the time limit stopped its re-costing: costs NaN, J_Δ kept."""
    return Solution.from_evaluation(
        problem,
        "gradient",
        Status.TIME_LIMIT,
        f"{why}; best found (J_Δ = {d.J:.10g} on {dc.grid.N} steps), not re-costed "
        "by the evaluator, optimality not verified",
        None,
        t=dc.t,
        p=dc.positions(d.u),
        u=d.u,
        kind="none",
        verification={"cost_solver": d.J, "gradient_norm": d.gnorm},
        diagnostics={"candidates": _candidates(records), "chosen": d.name, "levels": []},
        wall_time=clock.elapsed,
    )


def _solution(
    problem, levels, records, chosen, refined, tol, clock, deadline, search=None
) -> Solution:
    last = levels[-1]
    d = last.descent
    ev = last.evaluation
    speed = np.linalg.norm(d.u, axis=-1)  # (K,), a team's (K, m)
    change = (
        abs(last.J_eval - levels[-2].J_eval) / max(abs(last.J_eval), 1e-300)
        if len(levels) > 1
        else math.inf
    )
    verification: dict[str, Any] = {
        "kind": "first-order",
        "cost_solver": d.J,
        "cost_evaluator": ev.cost,
        "cost_relative_error": abs(last.record["discretisation_error"]),
        "discretisation_error": last.record["discretisation_error"],
        "refinement_change": change,
        "gradient_norm": d.gnorm,
        "gradient_relative": d.gnorm / max(abs(d.J), 1.0),
        "u_tf_norm": float(np.max(speed[-1])),
        "max_speed": float(speed.max()),
        "min_eig_Sigma": ev.min_eig_Sigma,
        "steps": last.N,
    }
    if problem.m > 1:
        verification["robots"] = problem.m
        verification["max_speed_per_robot"] = speed.max(axis=0).tolist()
    failures = []
    if not d.converged:
        failures.append(
            f"the gradient did not vanish (‖∇J_Δ‖ = {d.gnorm:.2e}, "
            f"{verification['gradient_relative']:.1e} of |J|; L-BFGS: {d.message})"
        )
    if not refined and len(levels) == 1:
        failures.append(f"Δt not refined (one grid only, {last.N} steps)")
    elif not refined:
        failures.append(
            f"refinement did not settle (J moved {change:.1e} relative on the last halving "
            f"of Δt, > tol = {tol:g})"
        )
    if not ev.min_eig_Sigma > 0:
        failures.append("Sigma is not positive definite")
    if problem.m > 1:
        check_team_limits(
            problem, last.t, last.evaluation.p, last.descent.u, speed, verification, failures,
            rtol=1e-9,
        )
    else:
        check_speed_limit(problem, speed, verification, failures, rtol=1e-9)
    if problem.layout is not None:  # obstacles, the fence: the whole path (methods/obstacles)
        from .obstacles import check_path

        check_path(problem, last.t, last.evaluation.p, last.descent.u, verification, failures)
    if problem.stay_in_domain:
        verification["hull_outside_domain"] = d.hull_excess
        if d.hull_excess > 1e-9 * problem.domain.size:
            failures.append(
                f"the path's control points lie up to {d.hull_excess:.3g} outside the domain"
            )
    cut = False  # the time limit cut the search over starts
    if search is not None:
        descended, picked, costed, total = search
        verification.update(starts=total, starts_costed=costed, starts_descended=descended)
        cut = descended < picked or costed < total
    out_of_time = deadline is not None and time.perf_counter() > deadline
    if not failures:
        status = Status.VERIFIED
        message = (
            f"first-order verified: ‖∇J_Δ‖ = {verification['gradient_relative']:.1e} of |J| "
            f"on {last.N} steps; J moved {change:.1e} on the last halving of Δt"
        )
        if cut:
            message += (
                f"; the time limit cut the search over starts: {costed} of {total} costed, "
                f"{descended} descended (another start may lead lower)"
            )
    else:
        status = Status.TIME_LIMIT if out_of_time else Status.NOT_VERIFIED
        lead = "stopped by the time limit; " if out_of_time else ""
        message = f"{lead}best found, optimality not verified: " + "; ".join(failures)
    for rec in records:
        rec["verified"] = rec["candidate"] == chosen and not failures
    return Solution.from_evaluation(
        problem,
        "gradient",
        status,
        message,
        ev,
        kind="first-order",
        verification=verification,
        diagnostics={
            "candidates": _candidates(records),
            "chosen": chosen,
            "optima": local_optima(records, levels[0].N),
            "levels": [lvl.record for lvl in levels],
        },
        wall_time=clock.elapsed,
    )


METHODS = {
    "gradient": passing(
        solve_gradient,
        name="gradient",
        kind="solver",
        summary="L-BFGS on the controls with the exact adjoint gradient (JAX); any n",
        needs=("tol", "time_limit", "progress", "seed"),
        defaults={"tol": DEFAULT_TOL, "seed": 0},
        teams=True,
    )
}
