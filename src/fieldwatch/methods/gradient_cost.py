"""The discretised cost ``J_Δ(u)`` of the gradient method, and its exact gradient (JAX).

Unknowns are the robot's velocities ``u_k`` at the nodes ``t_k = t0 + kΔ``,
``k = 0 … N``; between nodes ``u`` is linear, so the path is piecewise
quadratic and exactly the cubic Hermite spline through ``(t_k, p_k, u_k)``
that :mod:`fieldwatch.model.trajectory` builds from the samples:

.. math::
    p_{k+1} = p_k + Δ (u_k + u_{k+1})/2,\\qquad
    \\int_{t_k}^{t_{k+1}} ½\\|u\\|^2 dt = \\frac{Δ}{6}
    (\\|u_k\\|^2 + u_k·u_{k+1} + \\|u_{k+1}\\|^2).

The covariance follows the discrete Kalman filter that the Kalman–Bucy filter
(Theorem 2, Remark 1) becomes with one reading per step, taken at the step's
midpoint ``p_{k+½} = p(t_k + Δ/2)`` with noise ``R/Δ``, split symmetrically
(Strang) between two exact half-step predictions:

.. math::
    Σ ← F Σ F^T + Q_{Δ/2}\\quad (F = e^{AΔ/2}, \\text{Van Loan}),\\qquad
    Σ ← Σ − \\frac{Σ c^T c Σ}{c Σ c^T + R/Δ}\\quad (c = C(p_{k+½})),

then the half prediction again (:func:`fieldwatch.model.discrete.step`). Each piece
is the exact flow of part of the Riccati equation (6) (the update is the exact flow
of ``Σ̇ = −ΣCᵀR⁻¹CΣ`` over Δ with C frozen), so Σ is symmetric positive definite by
construction and second-order accurate in Δ. ``tr(MΣ)`` is integrated by the trapezoidal rule
(cost (4)), or taken at tf (cost (5)).

A team of m robots (``docs/model.md``, "A team of m robots"): ``u`` has shape
``(N + 1, m, 2)``, each robot's path as above, and the reading is the team's
``m`` readings at once, the exact rank-m flow of ``Σ̇ = −ΣHᵀR⁻¹HΣ``:

.. math::
    Σ ← Σ − Σ H^T (H Σ H^T + R/Δ)^{-1} H Σ \\quad (H: \\text{rows } C(p_{j,k+½})),

an m×m solve per step (the Woodbury form of ``(Σ⁻¹ + Δ HᵀR⁻¹H)⁻¹``). The control
cost is ``Σ_j w_j`` times each robot's; a minimum separation is a penalty added
by the gradient method (:mod:`.gradient`), not part of ``J_Δ``.

Cost per step: the rank-one update is O(n²); the prediction is O(n²) for a
diagonal A (``Σ ∘ f fᵀ``) and O(n³) for a dense one (two n×n products).

The gradient is reverse-mode automatic differentiation of this recursion
(:func:`jax.lax.scan`), checkpointed in blocks of about √N steps so that
memory grows like ``n² √N``, not ``n² N`` (the recursive checkpointing of
diffrax's ``RecursiveCheckpointAdjoint``, one level deep).
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)


def _compilation_cache() -> None:
    """XLA's compiled programs kept on disk between runs (``FIELDWATCH_JAX_CACHE=off`` disables).

    A grid's cost and gradient take about a second to compile; a second solve
    of the same size (the same scenario, a sweep) loads them instead.
    """
    where = os.environ.get("FIELDWATCH_JAX_CACHE")
    if where is not None and where.strip().lower() in ("", "0", "off", "no", "false"):
        return
    if where is None:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache")
        where = os.path.join(base, "fieldwatch", "jax")
    try:
        jax.config.update("jax_compilation_cache_dir", where)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    except Exception:  # a cache is an optimisation, never a failure
        pass


_compilation_cache()

import jax.numpy as jnp  # noqa: E402

from ..model import discrete  # noqa: E402
from ..model.kalman import discretize  # noqa: E402
from ..model.problem import Problem  # noqa: E402

#: steps of the inner scan unrolled (fewer loop iterations for XLA on small n)
UNROLL = 1

#: XLA's options for every function compiled here, on a CPU: the element-wise loop emitters
#: instead of the newer "fusion emitters" (MLIR). Measured on grid-3x3 (200 steps) with JAX
#: 0.10.2, CPU seconds to compile the descent's value_and_grad 0.66-0.87 against 1.04-1.46,
#: one evaluation as fast (0.8 ms); grid-10x10 0.64-0.76 s against 1.12-1.26 s to compile
#: and 18.5 ms against 30-50 ms per evaluation; the same J and gradient to 15 digits.
CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


@functools.cache
def compiler_options() -> dict | None:
    """:data:`CPU_COMPILER_OPTIONS` where this JAX and backend take them, else ``None``."""
    try:
        if jax.default_backend() != "cpu":
            return None
        jax.jit(lambda x: x + 1.0, compiler_options=CPU_COMPILER_OPTIONS)(np.zeros(1))
        return dict(CPU_COMPILER_OPTIONS)
    except Exception:  # an older JAX or XLA without the option: its defaults
        return None


def jit(fun, **kwargs):
    """``jax.jit`` with :func:`compiler_options`."""
    options = compiler_options()
    if options:
        kwargs["compiler_options"] = options
    return jax.jit(fun, **kwargs)


@dataclass(frozen=True, eq=False)
class Grid:
    """``N`` equal steps over the horizon, in ``blocks`` checkpointed blocks of ``block`` steps."""

    N: int
    block: int

    @property
    def blocks(self) -> int:
        return self.N // self.block


def make_grid(N: int) -> Grid:
    """A grid of ``N`` steps in blocks of about √N (N rounded up when no divisor is near √N)."""
    N = max(int(N), 2)
    root = math.sqrt(N)
    divisors = [b for b in range(max(1, math.ceil(root / 2)), int(2 * root) + 1) if N % b == 0]
    if divisors:
        return Grid(N=N, block=min(divisors, key=lambda b: abs(b - root)))
    block = max(1, math.isqrt(N))
    return Grid(N=-(-N // block) * block, block=block)


class DiscreteCost:
    """``J_Δ`` of a problem on a grid, with its gradient; jit-compiled once per grid.

    Parameters
    ----------
    problem : Problem
    grid : Grid

    Notes
    -----
    :meth:`value_and_grad` takes the controls at the nodes, ``u`` of shape
    ``(N + 1, 2)`` (a team's: ``(N + 1, m, 2)``); :meth:`batch_value` takes a stack
    of them, ``(S, N + 1, 2)`` (``(S, N + 1, m, 2)``), and costs all at once (``vmap``).
    """

    def __init__(self, problem: Problem, grid: Grid):
        self.problem = problem
        self.grid = grid
        pr = problem
        self.m = pr.m
        self.team = pr.m > 1
        self.dt = pr.duration / grid.N
        self.t = pr.t0 + self.dt * np.arange(grid.N + 1)
        self.t[-1] = pr.tf
        F, Qh = discretize(np.asarray(pr.A), np.asarray(pr.Q), self.dt / 2)
        A = np.asarray(pr.A)
        self.diagonal_A = bool(np.all(A == np.diag(np.diag(A))))
        self._data = {
            "F": jnp.asarray(F),
            "Qh": jnp.asarray(Qh),
            "M": jnp.asarray(pr.M),
            "Sigma0": jnp.asarray(pr.Sigma0),
            "p0": jnp.asarray(pr.p0),
            "centres": jnp.asarray(pr.basis.centres),
        }
        if self.team:
            self._data["r"] = jnp.asarray(pr.R_matrix / self.dt)  # R/Δ, shape (m, m)
            self._data["w"] = jnp.asarray(pr.weights)
        self._fun = jit(self.cost)
        self._value_and_grad = jit(jax.value_and_grad(self.cost))
        self._batch = jit(jax.vmap(self.cost))
        self._trace = jit(self._trace_path)

    # ------------------------------------------------------------------ the recursion

    def positions_fn(self, u, xp=jnp):
        """Nodes ``p_k`` and step midpoints ``p_{k+½}`` of the piecewise-quadratic path.

        ``xp`` is the array module: ``jax.numpy`` inside the cost, NumPy outside
        (no compilation for a cumulative sum).
        """
        dt = self.dt
        steps = 0.5 * dt * (u[:-1] + u[1:])
        if self.team:  # u: (N + 1, m, 2)
            p = xp.asarray(self.problem.p0) + xp.concatenate(
                [xp.zeros((1, self.m, 2)), xp.cumsum(steps, axis=0)]
            )
            return p, p[:-1] + dt * (3.0 * u[:-1] + u[1:]) / 8.0
        p = xp.asarray(self.problem.p0) + xp.concatenate(
            [xp.zeros((1, 2)), xp.cumsum(steps, axis=0)]
        )
        mid = p[:-1] + dt * (3.0 * u[:-1] + u[1:]) / 8.0
        return p, mid

    def _basis(self, q):
        """``C(q)``, shape (..., 2) -> (..., n)."""
        b = self.problem.basis
        d2 = jnp.sum((q[..., None, :] - self._data["centres"]) ** 2, axis=-1)
        return b.K * jnp.exp(-d2 / (2.0 * b.sigma**2))

    def _step(self, Sigma, c):
        """One Strang step (:func:`fieldwatch.model.discrete.step`): half prediction, the
        reading at the midpoint (a team's m readings at once, H: (m, n)), half prediction."""
        d = self._data
        r = d["r"] if self.team else self.problem.R / self.dt  # R/Δ
        return discrete.step(Sigma, c, d["F"], d["Qh"], r, d["M"], self.diagonal_A)

    def _traces(self, c):
        """``tr(MΣ_k)`` at the nodes ``k = 1 … N`` and ``Σ_N``, checkpointed by blocks."""
        g = self.grid
        n = self.problem.n

        @jax.checkpoint
        def block(Sigma, cb):
            return jax.lax.scan(self._step, Sigma, cb, unroll=min(UNROLL, g.block))

        shape = (g.blocks, g.block, self.m, n) if self.team else (g.blocks, g.block, n)
        Sigma, tr = jax.lax.scan(block, self._data["Sigma0"], c.reshape(shape))
        return tr.reshape(-1), Sigma

    def cost(self, u):
        """``J_Δ(u)`` as a pure JAX function of ``u``, shape (N + 1, 2) (a team's
        (N + 1, m, 2)), to compose."""
        pr = self.problem
        dt = self.dt
        _, mid = self.positions_fn(u)
        tr, _ = self._traces(self._basis(mid))
        if self.team:  # Σ_j w_j ∫ ½‖u_j‖² dt, each robot's exact for linear u
            per_robot = (dt / 6.0) * jnp.sum(
                jnp.sum(u[:-1] ** 2, axis=-1) + jnp.sum(u[:-1] * u[1:], axis=-1)
                + jnp.sum(u[1:] ** 2, axis=-1),
                axis=0,
            )
            control = jnp.sum(self._data["w"] * per_robot)
        else:
            control = (dt / 6.0) * jnp.sum(
                jnp.sum(u[:-1] ** 2, axis=1) + jnp.sum(u[:-1] * u[1:], axis=1)
                + jnp.sum(u[1:] ** 2, axis=1)
            )
            control = pr.control_weight * control
        if pr.cost == "running":
            tr0 = jnp.sum(self._data["M"] * self._data["Sigma0"])
            return control + dt * (0.5 * tr0 + jnp.sum(tr[:-1]) + 0.5 * tr[-1])
        return control + tr[-1]

    def _trace_path(self, u):
        p, mid = self.positions_fn(u)
        tr, _ = self._traces(self._basis(mid))
        return p, tr

    # ------------------------------------------------------------------ public

    def value(self, u: np.ndarray) -> float:
        """``J_Δ(u)``; ``u`` of shape (N + 1, 2) or, a team's, (N + 1, m, 2)."""
        return float(self._fun(jnp.asarray(u)))

    def value_and_grad(self, u: np.ndarray) -> tuple[float, np.ndarray]:
        """``J_Δ(u)`` and ``∂J_Δ/∂u``, shape (N + 1, 2) (a team's (N + 1, m, 2))."""
        J, g = self._value_and_grad(jnp.asarray(u))
        return float(J), np.asarray(g)

    def batch_value(self, U: np.ndarray) -> np.ndarray:
        """``J_Δ`` of a stack of controls, shape (S, N + 1, 2) -> (S,)."""
        return np.asarray(self._batch(jnp.asarray(U)))

    def positions(self, u: np.ndarray) -> np.ndarray:
        """The nodes ``p_k``, shape (N + 1, 2) (a team's (N + 1, m, 2))."""
        return self.positions_fn(np.asarray(u, dtype=float), xp=np)[0]

    def trace(self, u: np.ndarray) -> np.ndarray:
        """``tr(MΣ_k)`` at the nodes ``k = 0 … N``, shape (N + 1,)."""
        _, tr = self._trace(jnp.asarray(u))
        tr0 = float(np.sum(np.asarray(self.problem.M) * np.asarray(self.problem.Sigma0)))
        return np.concatenate([[tr0], np.asarray(tr)])

