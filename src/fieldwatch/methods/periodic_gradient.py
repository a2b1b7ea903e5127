"""The periodic problem by gradient descent: the loop, its period and its average cost (JAX).

Unknowns: the robot's velocities over one lap and the period ``T`` within
bounds. On the normalised time ``s = t/T ∈ [0, 1)`` with ``N`` equal steps
``Δs = 1/N`` the velocities are ``w_k = dp/ds`` at the nodes (``u = w/T``),
linear between nodes and periodic (``w_N = w_0``), as in the gradient
method's discrete problem (:mod:`.gradient_cost`, docs/model.md). The loop
closes when ``Σ_k w_k = 0``, imposed by removing the mean of the free
variables; the loop's centroid ``c`` is a free variable too:

.. math::
    p_{k+1} = p_k + Δs\\,(w_k + w_{k+1})/2,\\qquad
    \\frac{1}{N}\\sum_k p_k = c.

Σ follows the Strang-split discrete Kalman filter of :mod:`fieldwatch.model.discrete`
with the step ``Δ = T/N`` (half-step predictions ``F = e^{AΔ/2}``,
``Q_{Δ/2}`` by Van Loan, differentiable in T; the reading at the step's
midpoint with noise ``R/Δ``). One lap of it is the map ``Σ ↦ Φ(Σ)``; the
loop's covariance is its fixed point ``Σ* = Φ(Σ*)``, the stabilising periodic
solution of the Riccati equation (6) along the loop (Φ contracts: see the
Floquet multipliers in :mod:`.periodic`). The cost is the average running cost
(4) over the periodic lap,

.. math::
    ρ = \\frac{w_u}{T^2}\\sum_k \\frac{Δs}{6}(\\|w_k\\|^2 + w_k·w_{k+1} + \\|w_{k+1}\\|^2)
        + \\frac{1}{N}\\sum_k \\operatorname{tr}(MΣ_k),

``Σ_0 = Σ*`` (the trapezoidal rule of a periodic integrand is the plain sum).

The gradient (the choice documented here): the fixed point is found by
iterating Φ (``lax.while_loop``) from a warm start until it moves less than
``FIXED_POINT_RTOL``; it is differentiated *implicitly* (``jax.custom_vjp``):
with ``Σ* = Φ(Σ*, θ)``, ``∂ρ/∂θ = ∂g/∂θ + Φ_θᵀ μ`` where the adjoint ``μ``
solves ``μ = ∂g/∂Σ* + Φ_Σᵀ μ``, again by iteration (the same contraction), one
lap's vector–Jacobian product per iteration. This is exact at the fixed point
(no truncation to a number of laps) and costs as many reverse laps as the
forward pass took laps; unrolling laps from Σ0 would give the same limit with
the memory of every lap. Each lap is a ``lax.scan`` checkpointed in blocks of
about √N steps (:func:`.gradient_cost.make_grid`), so memory is ``n² √N``.
``tests/test_periodic.py`` checks the gradient against finite differences.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

from ..budget import Budget
from ..errors import InputError
from ..model import discrete
from ..model.judge import evaluate
from ..model.kalman import discretize_jax
from ..model.problem import Problem
from ..model.trajectory import path_from_samples
from .contract import CandidateRecord, Status, passing
from .gradient_cost import make_grid  # its import sets x64 and XLA's disk cache
from .periodic import (
    check_periodic,
    closed_loop_rate,
    floquet_multipliers,
    lap_contraction,
    polish_loop,
)
from .result import Solution
from .verify import COST_RTOL, VERIFY_RTOL, Progress, Stopwatch, no_progress

#: the fixed point of the lap map (and its adjoint) is iterated until it moves less than this
FIXED_POINT_RTOL = 1e-13
#: at most this many laps per fixed point (a weakly contracting lap map takes many)
MAX_LAPS = 2000
#: steps per lap
DEFAULT_STEPS = 128
#: seeded random loops in the start library
RANDOM_LOOPS = 12
#: starts descended (the cheapest of each family, then the cheapest); the best is polished
DEFAULT_KEEP = 8
#: L-BFGS-B: iterations, and its tolerances on ρ's relative decrease and the projected gradient
MAX_ITER = 2000
FTOL = 1e-11
GTOL = 1e-8
#: a loop is k loops flown once each when p(s + 1/k) = p(s) to this fraction of its size
WINDING_TOL = 1e-3
#: a Newton polish of (16) stops after this many seconds, and all of them after the total
POLISH_SECONDS = 30.0
POLISH_TOTAL_SECONDS = 90.0
#: a loop whose extent is below this fraction of σ_c has shrunk onto a point (parking)
COLLAPSED = 1e-3
#: a period within this fraction of a bound is at it
BOUND_RTOL = 1e-9
#: default period bounds when the problem says none: this fraction of the horizon, and the horizon
DEFAULT_PERIOD_MIN_FRACTION = 1e-3


def _max_rel(new, old):
    return jnp.max(jnp.abs(new - old)) / jnp.maximum(jnp.max(jnp.abs(new)), 1e-300)


@dataclass(frozen=True, eq=False)
class LoopVariables:
    """The optimiser's variables, unpacked: node velocities ``w`` (dp/ds), centroid, period."""

    w: np.ndarray
    centre: np.ndarray
    period: float


class PeriodicCost:
    """ρ of a loop on ``N`` steps per lap, with its exact gradient; compiled once per N.

    Parameters
    ----------
    problem : Problem
        Running cost (4); its horizon, p0 and Σ0 are not used (Σ0 only as
        the first warm start of the fixed point).
    N : int
        Steps per lap (rounded up to a multiple of the checkpoint block).
    period_bounds : (float, float)
        ``T_min <= T <= T_max``.
    period_ref : float
        The period the variables are scaled at (``x = w √(w_u Δs) / T_ref``, so
        that the control cost is about ``½‖x‖²`` there).

    Notes
    -----
    The variables are one flat vector ``θ = [x (N×2), c (2), log T]``;
    :meth:`value_and_grad` returns ρ, ``∂ρ/∂θ`` and the fixed point Σ* (the
    next call's warm start) with its lap residual ``‖Φ(Σ*) − Σ*‖/‖Σ*‖``.
    """

    def __init__(
        self,
        problem: Problem,
        N: int = DEFAULT_STEPS,
        *,
        period_bounds: tuple[float, float],
        period_ref: float,
    ):
        self.problem = pr = problem
        self.grid = make_grid(N)
        self.N = self.grid.N
        self.ds = 1.0 / self.N
        self.period_bounds = (float(period_bounds[0]), float(period_bounds[1]))
        self.x_scale = math.sqrt(pr.control_weight * self.ds) / float(period_ref)
        A = np.asarray(pr.A)
        self.diagonal_A = bool(np.all(A == np.diag(np.diag(A))))
        self._data = {
            "A": jnp.asarray(A),
            "Q": jnp.asarray(pr.Q),
            "M": jnp.asarray(pr.M),
            "centres": jnp.asarray(pr.basis.centres),
        }
        self.size = 2 * self.N + 3
        self._vg = jax.jit(jax.value_and_grad(self._objective, has_aux=True))
        self._lap_map = jax.jit(self._lap_packed)

    # ------------------------------------------------------------------ variables

    def pack(self, w: np.ndarray, centre: np.ndarray, period: float) -> np.ndarray:
        """θ from node velocities ``w`` (N, 2) in dp/ds, the centroid and the period."""
        w = np.asarray(w, dtype=float)
        w = w - w.mean(axis=0)
        return np.concatenate(
            [(w * self.x_scale).ravel(), np.asarray(centre, float), [math.log(period)]]
        )

    def unpack(self, theta: np.ndarray) -> LoopVariables:
        theta = np.asarray(theta, dtype=float)
        x = theta[: 2 * self.N].reshape(self.N, 2)
        return LoopVariables(
            w=(x - x.mean(axis=0)) / self.x_scale,
            centre=theta[2 * self.N : 2 * self.N + 2].copy(),
            period=float(math.exp(theta[-1])),
        )

    def bounds(self) -> list[tuple[float | None, float | None]]:
        """L-BFGS-B's bounds on θ: only log T is bounded."""
        lo, hi = self.period_bounds
        return [(None, None)] * (2 * self.N + 2) + [(math.log(lo), math.log(hi))]

    def positions_fn(self, theta, xp=jnp):
        """Nodes ``p_k`` (N, 2), midpoints ``p_{k+½}`` (N, 2) and ``w`` (N, 2) of θ."""
        N, ds = self.N, self.ds
        x = theta[: 2 * N].reshape(N, 2)
        w = (x - xp.mean(x, axis=0)) / self.x_scale
        w_next = xp.roll(w, -1, axis=0)
        steps = 0.5 * ds * (w + w_next)
        P = xp.concatenate([xp.zeros((1, 2)), xp.cumsum(steps[:-1], axis=0)])
        p = theta[2 * N : 2 * N + 2] + P - xp.mean(P, axis=0)
        mid = p + ds * (3.0 * w + w_next) / 8.0
        return p, mid, w

    def positions(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nodes ``p_k`` (N, 2) and velocities ``u_k = w_k / T`` (N, 2), NumPy."""
        p, _, w = self.positions_fn(np.asarray(theta, dtype=float), xp=np)
        return p, w / math.exp(float(theta[-1]))

    # ------------------------------------------------------------------ the lap map

    def _basis(self, q):
        b = self.problem.basis
        d2 = jnp.sum((q[..., None, :] - self._data["centres"]) ** 2, axis=-1)
        return b.K * jnp.exp(-d2 / (2.0 * b.sigma**2))

    def _consts(self, theta):
        """What one lap depends on: readings' rows ``c_k``, F, ``Q_{Δ/2}``, ``R/Δ``."""
        T = jnp.exp(theta[-1])
        dt = T / self.N
        _, mid, _ = self.positions_fn(theta)
        F, Qh = discretize_jax(self._data["A"], self._data["Q"], 0.5 * dt)
        return {"c": self._basis(mid), "F": F, "Qh": Qh, "r": self.problem.R / dt}

    def _lap(self, Sigma, k):
        """One lap of the Strang-split filter from Σ; Σ at the nodes' ``tr(MΣ)`` and Σ_N."""
        g = self.grid
        n = self.problem.n

        def step(S, c):
            return discrete.step(S, c, k["F"], k["Qh"], k["r"], self._data["M"], self.diagonal_A)

        @jax.checkpoint
        def block(S, cb):
            return jax.lax.scan(step, S, cb)

        S, tr = jax.lax.scan(block, Sigma, k["c"].reshape(g.blocks, g.block, n))
        return S, tr.reshape(-1)

    def _fixed_point(self, k, S0):
        lap = self._lap

        @jax.custom_vjp
        def fp(k, S0):
            return forward(k, S0)

        def forward(k, S0):
            def cond(state):
                _, err, i = state
                return (err > FIXED_POINT_RTOL) & (i < MAX_LAPS)

            def body(state):
                S, _, i = state
                S1 = lap(S, k)[0]
                return S1, _max_rel(S1, S), i + 1

            S, _, _ = jax.lax.while_loop(cond, body, (S0, jnp.inf, 0))
            return S

        def fwd(k, S0):
            S = forward(k, S0)
            return S, (k, S)

        def bwd(res, S_bar):
            k, S = res
            _, vjp = jax.vjp(lambda S_, k_: lap(S_, k_)[0], S, k)

            def cond(state):
                _, err, i = state
                return (err > FIXED_POINT_RTOL) & (i < MAX_LAPS)

            def body(state):
                mu, _, i = state
                mu1 = S_bar + vjp(mu)[0]  # μ = Σ̄ + Φ_Σᵀ μ
                return mu1, _max_rel(mu1, mu), i + 1

            mu, _, _ = jax.lax.while_loop(cond, body, (S_bar, jnp.inf, 0))
            return vjp(mu)[1], jnp.zeros_like(S)

        fp.defvjp(fwd, bwd)
        return fp(k, S0)

    def _objective(self, theta, S0):
        k = self._consts(theta)
        S_star = self._fixed_point(k, S0)
        S_end, tr = self._lap(S_star, k)
        tr0 = jnp.sum(self._data["M"] * S_star)
        estimation = (0.5 * tr0 + jnp.sum(tr[:-1]) + 0.5 * tr[-1]) / self.N
        _, _, w = self.positions_fn(theta)
        w_next = jnp.roll(w, -1, axis=0)
        energy = (self.ds / 6.0) * jnp.sum(w**2 + w * w_next + w_next**2)  # ∫ ½‖dp/ds‖² ds
        T = jnp.exp(theta[-1])
        rho = self.problem.control_weight * energy / T**2 + estimation
        residual = _max_rel(S_end, S_star)
        return rho, (jax.lax.stop_gradient(S_star), jax.lax.stop_gradient(residual))

    def _lap_packed(self, theta, S):
        return self._lap(S, self._consts(theta))

    # ------------------------------------------------------------------ public

    def value_and_grad(
        self, theta: np.ndarray, Sigma_start: np.ndarray
    ) -> tuple[float, np.ndarray, np.ndarray, float]:
        """ρ, ``∂ρ/∂θ``, the fixed point Σ* and its lap residual; Σ* found from ``Sigma_start``."""
        (rho, (S, res)), g = self._vg(jnp.asarray(theta), jnp.asarray(Sigma_start))
        return float(rho), np.asarray(g), np.asarray(S), float(res)

    def lap(self, theta: np.ndarray, Sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One lap of the discrete filter from Σ: Σ_N and ``tr(MΣ_k)``, k = 1 … N."""
        S, tr = self._lap_map(jnp.asarray(theta), jnp.asarray(Sigma))
        return np.asarray(S), np.asarray(tr)


# --------------------------------------------------------------------------- the BVP's start


def discrete_lap(cost: PeriodicCost, theta: np.ndarray, Sigma_star: np.ndarray, laps: int = 40):
    """Σ and the costate Λ at the nodes of the periodic discrete lap (NumPy), for Newton's start.

    Σ_k: one lap of the filter from the fixed point Σ*. Λ_k: the discrete
    adjoint of that recursion, the sensitivity of the future cost to Σ_k,

    .. math::
        Λ_k = G_k^T Λ_{k+1} G_k + Δ M,\\qquad G_k = F (I − K_k c_k) F,

    (``K_k = P cᵀ/(cPcᵀ + R/Δ)``: each step's linearisation is
    ``δΣ ↦ G δΣ Gᵀ``), swept back over laps from 0 until periodic; it
    approximates the costate Λ(t_k) of (16) to second order in Δ.

    Returns
    -------
    t : ndarray, shape (N + 1,)
        Times of one lap, 0 to T.
    Sigma, Lam : ndarray, shape (N + 1, n, n)
        Periodic (the last equals the first).
    """
    pr = cost.problem
    N, n = cost.N, pr.n
    T = math.exp(float(theta[-1]))
    dt = T / N
    _, mid, _ = cost.positions_fn(np.asarray(theta, dtype=float), xp=np)
    from ..model.kalman import discretize

    F, Qh = discretize(np.asarray(pr.A), np.asarray(pr.Q), dt / 2)
    C = pr.C(mid)
    r = pr.R / dt
    S = np.asarray(Sigma_star, dtype=float)
    Sig = np.empty((N + 1, n, n))
    G = np.empty((N, n, n))
    Sig[0] = S
    eye = np.eye(n)
    for k in range(N):
        P = F @ S @ F.T + Qh
        v = P @ C[k]
        K = v / (C[k] @ v + r)
        U = P - np.outer(v, K)
        S = F @ (0.5 * (U + U.T)) @ F.T + Qh
        Sig[k + 1] = S
        G[k] = F @ (eye - np.outer(K, C[k])) @ F
    Lam = np.zeros((N + 1, n, n))
    M = np.asarray(pr.M)
    L_end = np.zeros((n, n))
    for _ in range(laps):
        Lk = L_end
        Lam[N] = Lk
        for k in range(N - 1, -1, -1):
            Lk = G[k].T @ Lk @ G[k] + dt * M
            Lam[k] = Lk
        change = np.max(np.abs(Lk - L_end)) / max(np.max(np.abs(Lk)), 1e-300)
        L_end = Lk
        if change < 1e-12:
            break
    Lam[N] = Lam[0]
    Sig[N] = Sig[0]
    return np.linspace(0.0, T, N + 1), Sig, 0.5 * (Lam + np.swapaxes(Lam, 1, 2))


# --------------------------------------------------------------------------- starts


def _loop_theta(cost: PeriodicCost, p: np.ndarray, period: float) -> np.ndarray:
    """θ of a closed path given at the nodes (N, 2): w by periodic central differences."""
    w = (np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)) / (2.0 * cost.ds)
    lo, hi = cost.period_bounds
    return cost.pack(w, p.mean(axis=0), float(np.clip(period, lo, hi)))


def _polygon(vertices: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc-length fractions ``s`` along the closed polygon through ``vertices``."""
    v = np.asarray(vertices, dtype=float)
    edges = np.roll(v, -1, axis=0) - v
    lengths = np.linalg.norm(edges, axis=1)
    ends = np.concatenate([[0.0], np.cumsum(lengths)]) / max(lengths.sum(), 1e-300)
    k = np.clip(np.searchsorted(ends, s, side="right") - 1, 0, len(v) - 1)
    frac = (s - ends[k]) / np.maximum(ends[k + 1] - ends[k], 1e-300)
    return v[k] + frac[:, None] * edges[k]


def random_loop(cost: PeriodicCost, rng: np.random.Generator) -> np.ndarray:
    """A plain random start: a closed polygon of 3–5 vertices anywhere in the domain
    (10–90 % of each side, as the start library's ``random-k``), its period log-uniform
    within the bounds."""
    pr = cost.problem
    lo, hi = pr.domain.bounds[:, 0], pr.domain.bounds[:, 1]
    m = int(rng.integers(3, 6))
    vertices = lo + rng.uniform(0.1, 0.9, size=(m, 2)) * (hi - lo)
    T = math.exp(rng.uniform(*np.log(cost.period_bounds)))
    s = np.arange(cost.N) * cost.ds
    return _loop_theta(cost, _polygon(vertices, s), T)


def loop_starts(cost: PeriodicCost, seed: int = 0, randoms: int = RANDOM_LOOPS):
    """Closed starting loops from the scenario alone, as ``[(name, θ)]``.

    - ``circle-r…-v…``: circles about the centres' centroid, radii 0.1–1 times
      the mean centroid–centre distance (at least σ_c), both ways, flown at
      ``v_ref`` and ``2 v_ref`` (``v_ref`` a tenth of the domain's diagonal per second);
    - ``shuttle-…``: back and forth along a segment through the centroid
      (four directions, two lengths), sinusoidal in time;
    - ``circle-at-i``: circles of radius σ_c/2 about the centres with most of ``tr(MΣ0)``;
    - ``tour-…``: the closed tour through the centres in shortest order, both ways;
    - ``random-k``: seeded random polygons (:func:`random_loop`).

    Periods are clipped into the bounds.
    """
    from .starts import PER_CENTRE_MAX, REFERENCE_SPEED, important_centres, shortest_order

    pr = cost.problem
    s = np.arange(cost.N) * cost.ds
    a = 2 * np.pi * s
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)
    centres = np.asarray(pr.basis.centres, dtype=float)
    centroid = centres.mean(axis=0)
    sigma = float(pr.basis.sigma)
    spread = max(float(np.mean(np.linalg.norm(centres - centroid, axis=1))), sigma)
    v_ref = REFERENCE_SPEED * pr.domain.size
    out = []
    for rf in (0.1, 0.2, 0.35, 0.6, 1.0):
        r = rf * spread
        for speed in (1, 2):
            T = 2 * np.pi * r / (speed * v_ref)
            for way, sign in (("", 1.0), ("-reversed", -1.0)):
                p = centroid + r * ring * np.array([1.0, sign])
                out.append((f"circle-r{rf:g}-v{speed}{way}", _loop_theta(cost, p, T)))
    for angle in (0, 45, 90, 135):
        d = np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
        for hf in (0.2, 0.5):
            half = hf * spread
            p = centroid + half * np.sin(a)[:, None] * d
            T = 2 * np.pi * half / v_ref
            out.append((f"shuttle-{angle}deg-{hf:g}", _loop_theta(cost, p, T)))
    for i in important_centres(pr, PER_CENTRE_MAX):
        r = 0.5 * sigma
        p = centres[i] + r * ring
        out.append((f"circle-at-{i}", _loop_theta(cost, p, 2 * np.pi * r / v_ref)))
    if len(centres) >= 3:
        order = shortest_order(centres, centroid)
        tour = centres[order]
        length = float(np.sum(np.linalg.norm(np.roll(tour, -1, axis=0) - tour, axis=1)))
        for way, vertices in (("", tour), ("-reversed", tour[::-1])):
            for speed in (1, 2):
                p = _polygon(vertices, s)
                out.append((f"tour-v{speed}{way}", _loop_theta(cost, p, length / (speed * v_ref))))
    rng = np.random.default_rng(seed)
    for k in range(randoms):
        out.append((f"random-{k}", random_loop(cost, rng)))
    return out


# --------------------------------------------------------------------------- descent


@dataclass(eq=False)
class Descent:
    """One start's descent: where it ended, ρ_Δ there, and how it went."""

    name: str
    theta: np.ndarray
    rho: float
    start_rho: float
    Sigma: np.ndarray
    gnorm: float
    iterations: int
    converged: bool
    message: str
    seconds: float
    windings: int = 1
    notes: list = field(default_factory=list)


class _StopError(Exception):
    """The time limit, met inside the optimiser's callback."""


def descend(
    cost: PeriodicCost,
    name: str,
    theta: np.ndarray,
    *,
    Sigma_start: np.ndarray | None = None,
    max_iter: int = MAX_ITER,
    deadline: float | None = None,
) -> Descent:
    """L-BFGS-B on ρ_Δ(θ) (log T bounded), Σ* warm-started from the previous evaluation."""
    clock = time.perf_counter()
    state = {"S": np.asarray(cost.problem.Sigma0 if Sigma_start is None else Sigma_start)}
    best = {"rho": math.inf, "theta": np.asarray(theta, dtype=float), "g": None}

    def fun(x):
        if deadline is not None and time.perf_counter() > deadline:
            raise _StopError
        rho, g, S, res = cost.value_and_grad(x, state["S"])
        if not (math.isfinite(rho) and res < 1e-8):  # no fixed point: a wall for the line search
            return math.inf, np.zeros_like(x)
        state["S"] = S
        if rho < best["rho"]:
            best.update(rho=rho, theta=np.array(x), g=g, S=S)
        return rho, g

    start_rho = fun(np.asarray(theta, dtype=float))[0]
    message, iterations, converged = "", 0, False
    try:
        with threadpool_limits(1):  # L-BFGS-B's small BLAS calls: threads only contend
            r = minimize(
                fun,
                best["theta"],
                jac=True,
                method="L-BFGS-B",
                bounds=cost.bounds(),
                options={"maxiter": max_iter, "ftol": FTOL, "gtol": GTOL, "maxcor": 20},
            )
        message, iterations = str(r.message), int(r.nit)
        converged = bool(r.success) or "ABNORMAL" in message  # a line search at round-off
    except _StopError:
        message = "stopped by the time limit"
    g = best["g"] if best["g"] is not None else np.zeros(cost.size)
    gp = _projected(cost, best["theta"], g)
    return Descent(
        name=name,
        theta=best["theta"],
        rho=float(best["rho"]),
        start_rho=float(start_rho),
        Sigma=np.asarray(best.get("S", state["S"])),
        gnorm=float(np.linalg.norm(gp)),
        iterations=iterations,
        converged=converged,
        message=message,
        seconds=time.perf_counter() - clock,
    )


def _projected(cost: PeriodicCost, theta: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The gradient with log T's component dropped where it points out of its bounds."""
    gp = np.array(g)
    lo, hi = (math.log(b) for b in cost.period_bounds)
    if (theta[-1] <= lo + 1e-12 and gp[-1] > 0) or (theta[-1] >= hi - 1e-12 and gp[-1] < 0):
        gp[-1] = 0.0
    return gp


def windings(cost: PeriodicCost, theta: np.ndarray, max_windings: int = 4) -> int:
    """k when the loop is one loop flown k times (``p(s + 1/k) = p(s)``), else 1."""
    p, _ = cost.positions(theta)
    size = max(float(np.ptp(p, axis=0).max()), 1e-12)
    P = np.fft.fft(p, axis=0)
    f = np.fft.fftfreq(cost.N, d=1.0 / cost.N)
    for k in range(max_windings, 1, -1):
        shifted = np.fft.ifft(P * np.exp(2j * np.pi * f / k)[:, None], axis=0).real
        if np.max(np.abs(shifted - p)) < WINDING_TOL * size:
            return k
    return 1


def unwind(cost: PeriodicCost, theta: np.ndarray, k: int) -> np.ndarray:
    """The loop flown once: ``p₁(s) = p(s/k)``, ``T₁ = T/k`` (Fourier interpolation)."""
    p, _ = cost.positions(theta)
    N = cost.N
    P = np.fft.fft(p, axis=0) / N
    f = np.fft.fftfreq(N, d=1.0 / N)
    s = np.arange(N) / N / k
    E = np.exp(2j * np.pi * np.outer(s, f))
    p1 = (E @ P).real
    T1 = math.exp(float(theta[-1])) / k
    return _loop_theta(cost, p1, T1)


# --------------------------------------------------------------------------- the method


def steady_covariance(A: np.ndarray, Q: np.ndarray, S: np.ndarray) -> np.ndarray:
    """The stabilising solution of ``AΣ + ΣAᵀ − ΣSΣ + Q = 0`` (eq. (6) at rest, S = CᵀR⁻¹C).

    From the stable invariant subspace ``[U1; U2]`` of the Hamiltonian matrix
    ``[[Aᵀ, −S], [−Q, −A]]``: ``Σ = U2 U1⁻¹`` (symmetrised), a 2n×2n eigenproblem
    (scipy's ``solve_continuous_are`` does the same by a QZ, 100× slower here).
    """
    n = A.shape[0]
    w, V = np.linalg.eig(np.block([[A.T, -S], [-Q, -A]]))
    U = V[:, np.argsort(w.real)[:n]]
    Sigma = np.real(np.linalg.solve(U[:n].T, U[n:].T).T)
    return 0.5 * (Sigma + Sigma.T)


def parking_rate(problem: Problem, p: np.ndarray) -> float:
    """``tr(M Σ∞(p))``: the cost per unit time of a robot held at ``p`` forever
    (:func:`steady_covariance` with ``S = C(p)ᵀR⁻¹C(p)``; no control cost)."""
    C = problem.C(np.asarray(p, dtype=float))
    A, Q, M = (np.asarray(x, dtype=float) for x in (problem.A, problem.Q, problem.M))
    return float(np.trace(M @ steady_covariance(A, Q, np.outer(C, C) / problem.R)))


def parked_average_cost(problem: Problem) -> tuple[float, np.ndarray]:
    """The least average cost of parking, and where: ``min_p tr(M Σ∞(p))``.

    A robot held at p forever has ``u = 0`` and, with ``C(p)`` constant, Σ settles
    on the stabilising solution of the algebraic Riccati equation (6) with
    ``Σ̇ = 0`` (:func:`steady_covariance`). A loop is only worth flying if its ρ
    is below this; a parked robot is a degenerate loop the periodic search does
    not start from. Nelder–Mead from the best of the centres, their centroid and
    a grid over the domain.
    """
    from scipy.optimize import minimize

    lo, hi = problem.domain.bounds[:, 0], problem.domain.bounds[:, 1]

    def rate(p):
        return parking_rate(problem, np.clip(p, lo, hi))

    # screen the centres, their centroid and a 6 x 6 grid; refine the best
    centres = problem.basis.centres
    gx, gy = (np.linspace(a, b, 6) for a, b in zip(lo, hi, strict=True))
    screen = [*centres, centres.mean(axis=0), *np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)]
    start = min(screen, key=rate)
    res = minimize(
        rate, start, method="Nelder-Mead", options={"xatol": 1e-5, "fatol": 1e-9, "maxfev": 400}
    )
    best = (float(res.fun), np.clip(res.x, lo, hi))
    return best


def default_period_bounds(problem: Problem) -> tuple[float, float]:
    """Without bounds from a scenario: from a thousandth of the horizon to the horizon."""
    return (DEFAULT_PERIOD_MIN_FRACTION * problem.duration, problem.duration)


def check_periodic_problem(problem: Problem) -> None:
    """What a periodic loop needs: the running cost (4), two bases or more, no constraints.

    Raises
    ------
    InputError
    """
    check_periodic(problem)
    if problem.u_max is not None:
        raise InputError(
            "the periodic method takes no speed limit (Newton on (16) has none); remove u_max",
            param="u_max",
        )
    if problem.stay_in_domain:
        raise InputError(
            "the periodic method does not keep the loop in the domain; set stay_in_domain false",
            param="stay_in_domain",
        )


def solve_periodic_gradient(
    problem: Problem,
    *,
    period_bounds: tuple[float, float] | None = None,
    steps: int = DEFAULT_STEPS,
    keep: int = DEFAULT_KEEP,
    seed: int = 0,
    starts=None,
    tol: float = 1e-6,
    max_nodes: int = 5_000,
    time_limit: float | Budget | None = None,
    progress: Progress | None = None,
) -> Solution:
    """The loop of least average cost: gradient descent on the periodic problem, then Newton.

    1. **Starts** (:func:`loop_starts`: circles, shuttles, tours, seeded random
       loops) costed by ρ_Δ; the ``keep`` cheapest are descended (L-BFGS-B on
       θ = velocities, centroid, log T, with the exact implicit gradient).
    2. A loop flown k times over (``p(s + 1/k) = p(s)``) is unwound to one
       lap of period T/k (when within the bounds) and descended again.
    3. **Polish**: the cheapest descent's discrete Σ, Λ (:func:`discrete_lap`)
       start Newton on (16) with periodic boundary conditions
       (:func:`fieldwatch.methods.periodic.polish_loop`); the next cheapest is
       tried if that fails.
    4. **Verification** (:func:`periodic_solution`): the orbit's own checks (BVP
       residual, lap cost by the evaluator, Σ periodic, H = ρ), ρ re-evaluated
       from the problem's Σ0 over laps, the Floquet multipliers inside the unit
       circle, and the contraction per lap from several Σ0.

    Parameters
    ----------
    problem : Problem
        Running cost (4), n >= 2, no constraints; its horizon, p0 and Σ0
        serve only for the default bounds, the warm start and the re-evaluation.
    period_bounds : (float, float), optional
        ``T_min <= T <= T_max``; default :func:`default_period_bounds`.
    steps : int
        Steps per lap of the discrete problem.
    keep : int
        Starts descended.
    seed : int
        Seed of the random loops.
    starts : callable, optional
        ``starts(cost) -> [(name, θ)]`` in place of the library (e.g. one
        plain start: ``lambda c: [("random", random_loop(c, rng))]``).
    tol, max_nodes
        solve_bvp's tolerance and mesh cap in the polish.
    time_limit : float or Budget, optional
    progress : callable, optional

    Returns
    -------
    Solution
        One lap (t from 0 to T), cost = the evaluator's cost of that lap from
        the periodic Σ (= ρT); ``diagnostics["periodic"]`` holds T, ρ, the
        Floquet multipliers and the contraction.
    """
    check_periodic_problem(problem)
    bounds = default_period_bounds(problem) if period_bounds is None else period_bounds
    lo, hi = (float(b) for b in bounds)
    if not (0 < lo <= hi < math.inf):
        raise InputError(
            f"period_bounds must satisfy 0 < T_min <= T_max < inf; got {bounds!r}",
            param="period_bounds",
        )
    keep = int(keep)
    if keep < 1:
        raise InputError(f"keep must be >= 1; got {keep}", param="keep")
    budget = Budget.of(time_limit)
    progress = progress or no_progress
    clock = Stopwatch()
    cost = PeriodicCost(problem, steps, period_bounds=(lo, hi), period_ref=math.sqrt(lo * hi))
    library = starts(cost) if starts is not None else loop_starts(cost, seed)
    Sigma0 = np.asarray(problem.Sigma0)
    screened = []
    for name, theta in library:
        rho, _, S, res = cost.value_and_grad(theta, Sigma0)
        screened.append((rho if math.isfinite(rho) and res < 1e-8 else math.inf, name, theta))
    screened.sort(key=lambda x: x[0])
    chosen_starts = _diverse(screened, keep)
    finite = [x for x in screened if math.isfinite(x[0])]
    progress(
        f"periodic: {len(library)} starts costed on {cost.N} steps per lap, T in [{lo:g}, {hi:g}]"
        + (f" (ρ_Δ {finite[0][0]:.6g} to {finite[-1][0]:.6g})" if finite else "")
    )
    records: list[dict[str, Any]] = [
        CandidateRecord(name, "not tried", start_cost=rho).as_dict() for rho, name, _ in screened
    ]
    by_name = {r["start"]: r for r in records}
    descents: list[Descent] = []
    for _, name, theta in chosen_starts:
        if budget.expired():
            break
        d = descend(cost, name, theta, deadline=budget.deadline)
        k = windings(cost, d.theta)
        if k > 1 and math.exp(float(d.theta[-1])) / k >= lo:
            d2 = descend(cost, name, unwind(cost, d.theta, k), deadline=budget.deadline)
            d2.notes.append(f"flown {k} times over: unwound to one lap (ρ_Δ {d.rho:.8g})")
            d2.windings, d2.seconds, d2.start_rho = k, d.seconds + d2.seconds, d.start_rho
            d = d2
        descents.append(d)
        progress(
            f"  {name}: ρ_Δ {d.start_rho:.6g} -> {d.rho:.8g}, T = {math.exp(d.theta[-1]):.5g} "
            f"({d.iterations} iterations, {d.seconds:.1f} s)"
            + (f"; {d.notes[-1]}" if d.notes else "")
        )
        rec = by_name[name]
        rec.update(
            outcome="converged" if d.converged else "not converged",
            cost=d.rho,
            seconds=d.seconds,
            iterations=d.iterations,
            notes=list(d.notes) + ([] if d.converged else [d.message]),
            extra={"period": math.exp(float(d.theta[-1])), "gradient_norm": d.gnorm},
        )
    descents.sort(key=lambda d: d.rho)
    live = [d for d in descents if math.isfinite(d.rho)]
    if live and collapsed(problem, cost, live[0]):
        progress("  the cheapest loop shrank onto a point: parking at the best spot")
        return parking_answer(
            problem,
            live,
            budget=budget,
            diagnostics={"candidates": records, "optima": _optima(descents),
                         "steps_per_lap": cost.N, "period_bounds": [lo, hi]},  # fmt: skip
            clock=clock,
        )
    orbit, chosen, tried = None, None, []
    polish_end = time.perf_counter() + POLISH_TOTAL_SECONDS
    for d in descents:
        if budget.expired():
            tried.append(budget.stopped("the polish"))
            break
        if time.perf_counter() > polish_end:
            tried.append(f"the polish stopped at its cap of {POLISH_TOTAL_SECONDS:g} s")
            break
        o, note = _polish(problem, cost, d, (lo, hi), tol, max_nodes, budget, polish_end)
        tried.append(f"{d.name}: {note}")
        progress(f"  Newton on (16) from {tried[-1]}")
        by_name[d.name].setdefault("extra", {})["newton"] = note
        if o is not None and (orbit is None or (o.success and not orbit.success)):
            orbit, chosen = o, d
        if orbit is not None and orbit.success:
            break
    if orbit is None:
        return best_found(
            problem,
            cost,
            descents,
            tried,
            budget=budget,
            diagnostics={
                "candidates": records,
                "optima": _optima(descents),
                "newton": tried,
                "steps_per_lap": cost.N,
                "period_bounds": [lo, hi],
            },
            clock=clock,
        )
    return periodic_solution(
        problem,
        orbit,
        method="periodic",
        budget=budget,
        diagnostics={
            "candidates": records,
            "chosen": chosen.name,
            "optima": _optima(descents),
            "newton": tried,
            "steps_per_lap": cost.N,
            "windings_unwound": chosen.windings,
            "period_bounds": [lo, hi],
        },
        clock=clock,
        progress=progress,
        verified_records=[by_name[chosen.name]],
        period_bounds=(lo, hi),
    )


def period_bound(T: float, bounds: tuple[float, float], rtol: float = BOUND_RTOL) -> str | None:
    """Which bound T is at (``"period_min"``, ``"period_max"``), or None inside them."""
    lo, hi = bounds
    if T <= lo * (1 + rtol):
        return "period_min"
    if T >= hi * (1 - rtol):
        return "period_max"
    return None


def _polish(problem, cost, d, bounds, tol, max_nodes, budget, polish_end):
    """Newton on (16) from one descent, its period kept within ``bounds``.

    A descent that ended at a period bound is polished with T fixed there; a free
    Newton that leaves the bounds is polished again with T fixed at the bound it
    crossed (from the same loop, stretched to it). Each polish stops at
    ``POLISH_SECONDS`` (or the budget's deadline, or ``polish_end``).
    Returns ``(orbit or None, note)``.
    """
    lo, hi = bounds
    t, Sig, Lam = discrete_lap(cost, d.theta, d.Sigma)
    p, u = cost.positions(d.theta)
    p, u = np.vstack([p, p[:1]]), np.vstack([u, u[:1]])
    T = math.exp(float(d.theta[-1]))

    def newton(period):
        clock = Stopwatch()
        ends = [time.perf_counter() + POLISH_SECONDS, polish_end]
        if budget.deadline is not None:
            ends.append(budget.deadline)
        try:
            o, note = polish_loop(
                problem, t, Sig, p, Lam, u, tol=tol, max_nodes=max_nodes, period=period,
                deadline=min(ends),
            )  # fmt: skip
        except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:
            o, note = None, f"{type(exc).__name__}: {exc}"
        side = None if period is None else period_bound(period, bounds)
        fixed = "" if period is None else f"T fixed at {side} = {period:g}: "
        return o, f"{fixed}{note} ({clock.elapsed:.1f} s)"

    side = period_bound(T, bounds)
    if side is not None:
        return newton(lo if side == "period_min" else hi)
    o, note = newton(None)
    if o is not None and not lo * (1 - BOUND_RTOL) <= o.period <= hi * (1 + BOUND_RTOL):
        edge = lo if o.period < lo else hi
        o2, note2 = newton(edge)
        return o2, f"{note}, outside [{lo:g}, {hi:g}]; {note2}"
    return o, note


def period_failures(T: float, bounds: tuple[float, float], rtol: float = BOUND_RTOL) -> list[str]:
    """A failure naming the bound when the period T lies outside ``bounds`` (else none)."""
    lo, hi = bounds
    if not T >= lo * (1 - rtol):
        return [f"period {T:.6g} is below period_min = {lo:g}"]
    if not T <= hi * (1 + rtol):
        return [f"period {T:.6g} is above period_max = {hi:g}"]
    return []


def _at_bound(
    T: float, slope: float, bounds: tuple[float, float], tiny: float = 0.0
) -> tuple[str, str]:
    """The bound a fixed T is at, and why it is no constrained optimum there ("" if it is).

    KKT for ``min ρ(T)`` on ``[T_min, T_max]``: at ``T_min``, ``dρ/dT ≥ 0``; at
    ``T_max``, ``dρ/dT ≤ 0``; at ``T_min = T_max`` any sign. ``|dρ/dT| <= tiny`` is 0.
    """
    lo, hi = bounds
    if lo == hi:
        return "period_min = period_max", ""
    side = period_bound(T, bounds) or "neither bound"
    inward = (side == "period_min" and slope < -tiny) or (side == "period_max" and slope > tiny)
    if side == "neither bound" or inward:
        return side, (
            f"T fixed at {T:g} is no constrained optimum: dρ/dT = {slope:+.4g} points into "
            f"[{lo:g}, {hi:g}]"
        )
    return side, ""


def best_found(
    problem: Problem,
    cost: PeriodicCost,
    descents: list[Descent],
    tried: list[str],
    *,
    budget: Budget,
    diagnostics: dict[str, Any],
    clock: Stopwatch,
) -> Solution:
    """Where no Newton polish converged: the cheapest descent's loop, or parking if cheaper.

    The loop is the discrete problem's (:class:`PeriodicCost`, first-order: its
    projected gradient is recorded), re-costed over one lap by the evaluator from its
    periodic Σ; parking (:func:`parked_average_cost`, exact: the algebraic Riccati
    equation) is the degenerate loop ``p = p*``, ``u = 0``, costed the same way.
    Either is labelled *best found* (``NOT_VERIFIED``, or ``TIME_LIMIT``), never
    PMP-verified; with no descent at all there is nothing to return.
    """
    stopped = Status.TIME_LIMIT if budget.expired() else Status.NOT_VERIFIED
    why = "; ".join(tried) if tried else "no start descended"
    live = [d for d in descents if math.isfinite(d.rho)]
    if not live:
        return Solution.nothing(
            problem, "periodic", stopped if tried else Status.NOT_CONVERGED,
            f"no periodic loop converged: {why}", diagnostics=diagnostics,
            wall_time=clock.elapsed,
        )  # fmt: skip
    d = live[0]
    T = math.exp(float(d.theta[-1]))
    t, Sig, _ = discrete_lap(cost, d.theta, d.Sigma)
    p, u = cost.positions(d.theta)
    p, u = np.vstack([p, p[:1]]), np.vstack([u, u[:1]])
    rho_park, p_park = parked_average_cost(problem)
    figures: dict[str, Any] = {
        "rho_discrete": d.rho,
        "gradient_norm": d.gnorm,
        "steps_per_lap": cost.N,
    }
    parked = rho_park < d.rho
    if parked:
        ev, rho, more = _parked_lap(problem, T, budget)
        figures.update(more)
    else:
        # the lap flown from its discrete Σ* until the evaluator's Σ settles: its periodic Σ
        rate = closed_loop_rate(
            problem, path_from_samples(t, p, u), Sigma0=Sig[0], max_laps=100,
            deadline=budget.final,
        )  # fmt: skip
        ev, rho = rate["evaluation"], rate["average_cost"]
        figures.update(average_cost=rho, period=T, laps_to_settle=rate["laps"],
                       settled=rate["converged"], parked_average_cost=rho_park,
                       parked_at=[float(x) for x in p_park])  # fmt: skip
    lead = "stopped by the time limit; " if budget.expired() else ""
    if parked:
        what = (
            f"parking at ({p_park[0]:.6g}, {p_park[1]:.6g}), average cost {rho:.10g} (the "
            f"algebraic Riccati equation), below every loop descended (ρ_Δ {d.rho:.10g})"
        )
    else:
        what = (
            f"the loop of the discrete problem from {d.name!r} (first-order: projected "
            f"‖∇ρ_Δ‖ = {d.gnorm:.1e}, {cost.N} steps per lap), period {T:.6g}, average cost "
            f"{rho:.10g} by the evaluator (parking: {rho_park:.10g})"
        )
    diagnostics = dict(diagnostics)
    diagnostics["chosen"] = "parking" if parked else d.name
    diagnostics["periodic"] = {"period": T, "average_cost": rho, "best_found": True,
                               "parked": parked}  # fmt: skip
    return Solution.from_evaluation(
        problem,
        "periodic",
        stopped,
        f"{lead}best found, not PMP-verified (no Newton polish of (16) converged: {why}): {what}",
        ev,
        kind="first-order",
        verification=figures,
        diagnostics=diagnostics,
        wall_time=clock.elapsed,
    )


def _parked_lap(problem: Problem, T: float, budget: Budget):
    """Parking at the best spot as a lap of period T, costed by the evaluator, and checked.

    Returns the evaluation of one lap from the steady Σ∞ (:func:`steady_covariance`),
    ρ (its cost over T), and figures: ``parked_average_cost`` (the algebraic Riccati
    equation's), ``parked_at``, ``average_cost``, and ``parking_gradient_relative``: the
    gradient of ``tr(M Σ∞(p))`` at the spot by central differences (step σ_c·1e-4), times
    σ_c / ρ. With ``u = λ = 0`` and Σ, Λ constant, the periodic conditions (16) reduce to
    ``λ̇ = (2/R)(∂C/∂p) Σ Λ Σ Cᵀ = 0``, which is that gradient (up to its sign and the
    factor): parking there is a stationary point of (16) when it is ~0.
    """
    rho_park, p_park = parked_average_cost(problem)
    C = problem.C(p_park)
    S = steady_covariance(
        np.asarray(problem.A, float), np.asarray(problem.Q, float), np.outer(C, C) / problem.R
    )
    t = np.linspace(0.0, T, 65)
    p, u = np.tile(p_park, (t.size, 1)), np.zeros((t.size, 2))
    rate = closed_loop_rate(
        problem, path_from_samples(t, p, u), Sigma0=S, max_laps=20, deadline=budget.final
    )
    h = 1e-4 * problem.basis.sigma
    grad = [
        (parking_rate(problem, p_park + h * e) - parking_rate(problem, p_park - h * e)) / (2 * h)
        for e in np.eye(2)
    ]
    rho = rate["average_cost"]
    return rate["evaluation"], rho, {
        "parked_average_cost": rho_park,
        "parked_at": [float(x) for x in p_park],
        "average_cost": rho,
        "period": T,
        "parking_gradient_relative": float(np.linalg.norm(grad) * problem.basis.sigma / rho),
        "rho_relative_error": abs(rho - rho_park) / rho_park,
    }


def collapsed(problem: Problem, cost: PeriodicCost, d: Descent) -> bool:
    """Whether a descent's loop has shrunk to a point (its extent below ``COLLAPSED`` σ_c)."""
    p, _ = cost.positions(d.theta)
    return bool(np.ptp(p, axis=0).max() <= COLLAPSED * problem.basis.sigma)


def parking_answer(
    problem: Problem,
    descents: list[Descent],
    *,
    budget: Budget,
    diagnostics: dict[str, Any],
    clock: Stopwatch,
) -> Solution:
    """The cheapest loop descended shrank to a point: parking at the best spot is the answer.

    Verified (first-order) when parking there is a stationary point of (16)
    (:func:`_parked_lap`: the gradient of the parking rate below ``1e-4`` relative)
    and the evaluator's lap agrees with the algebraic Riccati equation's ρ.
    """
    d = descents[0]
    T = math.exp(float(d.theta[-1]))
    ev, rho, figures = _parked_lap(problem, T, budget)
    failures = []
    if not figures["parking_gradient_relative"] <= 1e-4:
        failures.append(
            f"the parking rate's gradient at the spot is {figures['parking_gradient_relative']:.1e}"
            " (relative): not a stationary point"
        )
    if not figures["rho_relative_error"] <= COST_RTOL:
        failures.append(f"the evaluator's ρ differs by {figures['rho_relative_error']:.1e}")
    p = figures["parked_at"]
    g = figures["parking_gradient_relative"]
    what = (
        f"parking at ({p[0]:.6g}, {p[1]:.6g}), average cost {rho:.10g}: the cheapest of "
        f"{len(descents)} loops descended shrank onto a point (ρ_Δ {d.rho:.10g}); parking "
        f"there is a stationary point of (16) (u = λ = 0; the parking rate's gradient {g:.1e}"
        " relative)"
    )
    diagnostics = dict(diagnostics)
    diagnostics["chosen"] = "parking"
    diagnostics["periodic"] = {"period": T, "average_cost": rho, "parked": True}
    if failures:
        status = Status.TIME_LIMIT if budget.expired() else Status.NOT_VERIFIED
        message = "parking, not verified: " + "; ".join(failures)
    else:
        status, message = Status.VERIFIED, f"first-order verified: {what}"
    return Solution.from_evaluation(
        problem, "periodic", status, message, ev, kind="first-order", verification=figures,
        diagnostics=diagnostics, wall_time=clock.elapsed,
    )  # fmt: skip


def _family(name: str) -> str:
    return name.split("-")[0]


def _diverse(screened: list, keep: int) -> list:
    """The cheapest start of each family (circle, shuttle, tour, random…), then the next
    cheapest, up to ``keep``; a start costing the same as one taken (a mirror image) is skipped."""
    finite = [x for x in screened if math.isfinite(x[0])]
    taken: list = []

    def fresh(x):
        return all(abs(x[0] - y[0]) > 1e-9 * abs(y[0]) for y in taken)

    for fam in dict.fromkeys(_family(x[1]) for x in finite):
        best = next(x for x in finite if _family(x[1]) == fam)
        if len(taken) < keep and fresh(best):
            taken.append(best)
    for x in finite:
        if len(taken) >= keep:
            break
        if fresh(x):
            taken.append(x)
    return sorted(taken, key=lambda x: x[0])


def _optima(descents: list[Descent]) -> list[dict[str, Any]]:
    """The distinct local optima of ρ_Δ met (within 1e-7 relative), cheapest first."""
    out: list[dict[str, Any]] = []
    for d in sorted(descents, key=lambda d: d.rho):
        if not math.isfinite(d.rho):
            continue
        for o in out:
            if abs(o["cost"] - d.rho) <= 1e-7 * abs(d.rho):
                o["count"] += 1
                o["starts"].append(d.name)
                break
        else:
            out.append(
                {
                    "cost": d.rho,
                    "count": 1,
                    "starts": [d.name],
                    "period": math.exp(float(d.theta[-1])),
                    "measure": "ρ_Δ, the discrete average cost",
                }
            )
    return out


def contraction_starts(problem: Problem, Sigma_ref: np.ndarray, seed: int = 0):
    """Σ0 from everywhere: the problem's, near 0, 100 times the loop's, three seeded random SPD."""
    n = problem.n
    scale = float(np.max(np.abs(Sigma_ref)))
    rng = np.random.default_rng(seed)
    out = {
        "problem Sigma0": np.asarray(problem.Sigma0, dtype=float),
        "near zero": 1e-9 * scale * np.eye(n),
        "100x": 100.0 * scale * np.eye(n),
    }
    for k in range(3):
        W = rng.normal(size=(n, n))
        eig = scale * 10.0 ** rng.uniform(-3, 2, size=n)
        Qm, _ = np.linalg.qr(W)
        out[f"random-{k}"] = (Qm * eig) @ Qm.T
    return out


def periodic_solution(
    problem: Problem,
    orbit,
    *,
    method: str,
    budget: Budget,
    diagnostics: dict[str, Any],
    clock: Stopwatch,
    progress: Progress = no_progress,
    verified_records: list[dict[str, Any]] = (),
    period_bounds: tuple[float, float] | None = None,
) -> Solution:
    """A :class:`Solution` of one lap of ``orbit`` (a :class:`~.periodic.PeriodicOrbit`), verified.

    On top of the orbit's checks (BVP residual, lap cost ρT by the evaluator
    from Σ(0), Σ periodic, H constant and = ρ):

    - **ρ re-evaluated**: Σ carried from the problem's Σ0 over laps (until it settles) by an
      independent integration of (6) (:func:`~.periodic.lap_contraction`),
      then one lap costed by the evaluator from there; it must agree with ρ
      within ``COST_RTOL``;
    - **Floquet multipliers** (:func:`~.periodic.floquet_multipliers`): all
      inside the unit circle (Σ is the stabilising periodic solution);
    - **contraction per lap** from several Σ0 (:func:`contraction_starts`):
      the largest ratio of distances to the periodic Σ met, < 1;
    - **the period bounds** (``period_bounds``, :func:`period_failures`): T within
      them. A loop whose T was fixed at a bound is a constrained optimum when the
      bound's multiplier ``dρ/dT = (H − ρ)/T`` points out of the interval (≥ 0 at
      ``period_min``, ≤ 0 at ``period_max``, either sign when they are equal):
      labelled as at its bound, the multiplier's sign stated.
    """
    progress("  verifying: Floquet multipliers, contraction from six Σ0, ρ re-evaluated")
    T, rho = orbit.period, orbit.average_cost
    figures: dict[str, Any] = dict(orbit.verification)
    failures: list[str] = [] if orbit.success else [orbit.message]
    mu, _ = floquet_multipliers(problem, orbit)
    radius = float(np.max(np.abs(mu)))
    contraction = lap_contraction(problem, orbit, contraction_starts(problem, orbit.Sigma[0]))
    lap = problem.replace(
        t0=0.0, tf=T, p0=orbit.p[0], Sigma0=contraction["last"]["problem Sigma0"], name="lap"
    )
    ev_re = evaluate(
        lap, path_from_samples(orbit.t, orbit.p, orbit.u), rtol=VERIFY_RTOL, deadline=budget.final
    )
    rho_re = ev_re.cost / T
    rho_rel = abs(rho_re - rho) / abs(rho)
    ev = orbit.evaluation
    figures.update(
        cost_solver=rho * T,
        cost_evaluator=ev.cost,
        cost_relative_error=figures["lap_cost_relative_error"],
        rho_reevaluated=rho_re,
        rho_reevaluated_relative_error=rho_rel,
        floquet_spectral_radius=radius,
        contraction_per_lap=contraction["worst"],
        min_eig_Sigma=ev.min_eig_Sigma,
        max_speed=float(np.max(np.linalg.norm(orbit.u, axis=1))),
    )
    if not rho_rel <= COST_RTOL:
        failures.append(f"ρ re-evaluated from Σ0 over laps ({rho_re:.10g}) is {rho_rel:.1e} off")
    if not radius < 1:
        failures.append(f"a Floquet multiplier is on or outside the unit circle (|μ| {radius:.4g})")
    if not contraction["worst"] < 1 or contraction["spread"] > 1e-9:
        failures.append(
            f"Σ does not settle onto one periodic Σ from every Σ0 (contraction "
            f"{contraction['worst']:.3g}, spread {contraction['spread']:.1e})"
        )
    if not ev.min_eig_Sigma > 0:
        failures.append("Sigma is not positive definite")
    side = None
    if period_bounds is not None:
        failures += period_failures(T, period_bounds)
        if figures.get("period_fixed"):
            side, why = _at_bound(T, figures["drho_dT"], period_bounds, COST_RTOL * rho / T)
            figures["period_at_bound"] = side
            if why:
                failures.append(why)
    per_start = {
        k: {"ratios": v["ratios"], "laps_to_1e-9": v["laps_to_1e-9"]}
        for k, v in contraction["per_start"].items()
    }
    diagnostics = dict(diagnostics)
    diagnostics["periodic"] = {
        "period": T,
        "average_cost": rho,
        "floquet_multipliers": [[float(z.real), float(z.imag)] for z in mu],
        "floquet_spectral_radius": radius,
        "contraction_per_lap": contraction["worst"],
        "contraction": per_start,
        "contraction_splitting_error": contraction["splitting_error"],
        "contraction_laps": contraction["laps"],
        "rho_reevaluated": rho_re,
        "period_at_bound": side,
        "drho_dT": figures.get("drho_dT"),
    }
    rho_park, p_park = parked_average_cost(problem)
    figures.update(parked_average_cost=rho_park, parked_at=[float(x) for x in p_park])
    ok = not failures
    for rec in verified_records:
        rec["verified"] = ok
        rec["outcome"] = "verified" if ok else "converged"
    if ok:
        status = Status.VERIFIED
        where = ""
        if side is not None:
            slope = figures["drho_dT"]
            where = (
                f" at its bound (T fixed at {side} = {T:g}; dρ/dT = {slope:+.4g} "
                f"{'> 0' if slope > 0 else '< 0' if slope < 0 else '= 0'}: a constrained optimum)"
            )
        message = (
            f"PMP-verified periodic loop{where}: period {T:.6g}, average cost {rho:.10g} "
            f"(Floquet |μ| <= {radius:.2e}, Σ contracts {contraction['worst']:.2e} per lap)"
        )
        if rho_park < rho * (1 - COST_RTOL):
            message += (
                f"; but parking at ({p_park[0]:.6g}, {p_park[1]:.6g}) costs less, "
                f"{rho_park:.10g} per unit time: this loop is the cheapest loop found, "
                "not the cheapest way to monitor"
            )
    else:
        status = Status.TIME_LIMIT if budget.expired() else Status.NOT_VERIFIED
        message = "periodic loop found, not verified: " + "; ".join(failures)
    return Solution.from_evaluation(
        problem,
        method,
        status,
        message,
        ev,
        Lam=orbit.Lam,
        lam=orbit.lam,
        H=orbit.H,
        kind="pmp",
        verification=figures,
        diagnostics=diagnostics,
        wall_time=clock.elapsed,
    )


METHODS = {
    "periodic": passing(
        solve_periodic_gradient,
        name="periodic",
        kind="periodic",
        summary="the loop of least average cost: gradient on the periodic problem, Newton on (16)",
        needs=("tol", "max_nodes", "time_limit", "progress", "seed", "period_bounds"),
        defaults={"seed": 0, "tol": 1e-6, "max_nodes": 5_000},
    )
}
