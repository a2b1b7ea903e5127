"""A library of starting paths for the gradient method, built from the scenario alone.

Every start is a velocity history ``u(t)`` on the method's time grid; all of
them are costed at once by the discrete filter (``vmap``) and only the
cheapest few are descended. They carry the ideas of the baseline patrols
(:mod:`fieldwatch.methods.baselines`) in a form that costs one batched pass:

- ``stay``: the robot held at p0;
- ``line-i``: a smooth flight (smoothstep, at rest at both ends) to centre i
  (straight at the speed limit where that is the faster), for the
  ``PER_CENTRE_MAX`` centres with most of ``tr(MΣ0)``;
- ``spot-k``: the same to each point of a grid over the domain (best-spot);
- ``circle-…``: circles round the centres' centroid and round each centre,
  of several radii and periods, entered smoothly from p0;
- ``tour-…``: the closed tour through the centres in shortest order, at
  several speeds, both ways (loop);
- ``random-k``: seeded random closed polygons of 3–5 vertices at random
  speeds (random-loops).

Speeds are capped to 95 % of ``u_max``; with ``stay_in_domain`` every point
aimed at is clipped into the domain.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.problem import Problem
from .paths import smoothstep

#: points per axis of the spot grid
SPOT_GRID = 6
#: seeded random closed loops
RANDOM_LOOPS = 24
#: flights and circles to at most this many centres (those with most of tr(MΣ0))
PER_CENTRE_MAX = 16
#: 2-opt improves tours of at most this many centres
TWO_OPT_MAX = 60
#: fraction of the domain's diagonal flown per second by the reference speed
REFERENCE_SPEED = 0.1


class _Builder:
    def __init__(self, problem: Problem, t: np.ndarray):
        pr = problem
        self.pr = pr
        self.t = t - pr.t0
        self.p0 = np.asarray(pr.p0, dtype=float)
        self.lo = pr.domain.bounds[:, 0]
        self.hi = pr.domain.bounds[:, 1]
        self.v_ref = REFERENCE_SPEED * pr.domain.size
        if pr.u_max is not None:
            self.v_ref = min(self.v_ref, 0.6 * pr.u_max)
        self.starts: list[tuple[str, np.ndarray]] = []

    def clip(self, q: np.ndarray) -> np.ndarray:
        return np.clip(q, self.lo, self.hi) if self.pr.stay_in_domain else q

    def add(self, name: str, u: np.ndarray) -> None:
        if self.pr.u_max is not None:
            speed = np.linalg.norm(u, axis=1, keepdims=True)
            u = u * np.minimum(1.0, 0.95 * self.pr.u_max / np.maximum(speed, 1e-300))
        self.starts.append((name, u))

    def flight(self, name: str, q: np.ndarray) -> None:
        """From p0 to q, then stay: rest to rest in ``1.5 d / v_ref`` (at most 40 % of the
        horizon), or straight at 95 % of ``u_max`` where that would be faster than it."""
        q = self.clip(np.asarray(q, dtype=float))
        d = float(np.linalg.norm(q - self.p0))
        if d == 0.0:
            return
        T = min(1.5 * d / self.v_ref, 0.4 * self.pr.duration)
        if self.pr.u_max is not None and 1.5 * d / T > 0.95 * self.pr.u_max:
            v = 0.95 * self.pr.u_max
            moving = (self.t < d / v).astype(float)
            self.add(name, (v * moving / d)[:, None] * (q - self.p0))
            return
        _, ds = smoothstep(self.t / T)
        self.add(name, (ds / T)[:, None] * (q - self.p0))

    def loop(self, name: str, position, velocity) -> None:
        """``position(t)``, ``velocity(t)`` of a periodic motion, entered from p0 within 1 s."""
        T_in = min(1.0, 0.2 * self.pr.duration)
        s, ds = smoothstep(self.t / T_in)
        q, dq = position(self.t), velocity(self.t)
        self.add(name, (ds / T_in)[:, None] * (q - self.p0) + s[:, None] * dq)

    def circle(self, name: str, c: np.ndarray, r: float, period: float) -> None:
        if self.pr.stay_in_domain:
            inner = self.hi - self.lo > 2 * r
            c = np.where(inner, np.clip(c, self.lo + r, self.hi - r), np.clip(c, self.lo, self.hi))
        om = 2 * math.pi / period
        if self.pr.u_max is not None:
            om = min(om, 0.9 * self.pr.u_max / r)
        self.loop(
            name,
            lambda t: c + r * np.stack([np.cos(om * t), np.sin(om * t)], axis=1),
            lambda t: r * om * np.stack([-np.sin(om * t), np.cos(om * t)], axis=1),
        )

    def polygon(self, name: str, vertices: np.ndarray, speed: float) -> None:
        """A closed polygon flown at constant ``speed`` (velocity piecewise constant)."""
        v = self.clip(np.asarray(vertices, dtype=float))
        edges = np.roll(v, -1, axis=0) - v
        lengths = np.linalg.norm(edges, axis=1)
        if lengths.sum() == 0.0:
            return
        if self.pr.u_max is not None:
            speed = min(speed, 0.95 * self.pr.u_max)
        ends = np.cumsum(lengths) / speed
        lap = ends[-1]
        starts = ends - lengths / speed

        def position(t):
            tt = np.mod(t, lap)
            k = np.minimum(np.searchsorted(ends, tt, side="right"), v.shape[0] - 1)
            frac = (tt - starts[k]) * speed / np.maximum(lengths[k], 1e-300)
            return v[k] + frac[:, None] * edges[k]

        def velocity(t):
            k = np.minimum(np.searchsorted(ends, np.mod(t, lap), side="right"), v.shape[0] - 1)
            return speed * edges[k] / np.maximum(lengths[k], 1e-300)[:, None]

        self.loop(name, position, velocity)


def shortest_order(points: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Indices of ``points`` in a short closed tour beginning nearest ``start``.

    Exhaustive for up to 7 points; above, nearest neighbour improved by 2-opt
    (up to ``TWO_OPT_MAX`` points, a bounded number of passes).
    """
    from itertools import permutations

    k = len(points)
    first = int(np.argmin(np.linalg.norm(points - start, axis=1)))
    rest = [i for i in range(k) if i != first]

    def length(order):
        q = points[list(order)]
        return float(np.sum(np.linalg.norm(np.roll(q, -1, axis=0) - q, axis=1)))

    if k <= 7:
        return np.array(min(((first, *perm) for perm in permutations(rest)), key=length))
    D = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    order = [first]
    left = np.ones(k, dtype=bool)
    left[first] = False
    for _ in range(k - 1):
        dist = np.where(left, D[order[-1]], np.inf)
        nxt = int(np.argmin(dist))
        order.append(nxt)
        left[nxt] = False
    if k > TWO_OPT_MAX:
        return np.array(order)
    tour = np.array(order)
    for _ in range(20):  # 2-opt passes, each O(k²) with the length change in O(1)
        improved = False
        for i in range(1, k - 1):
            a, b = tour[i - 1], tour[i]
            for j in range(i + 1, k):
                c, d = tour[j], tour[(j + 1) % k]
                if D[a, c] + D[b, d] < D[a, b] + D[c, d] - 1e-12:
                    tour[i : j + 1] = tour[i : j + 1][::-1]
                    a, b = tour[i - 1], tour[i]
                    improved = True
        if not improved:
            break
    return tour


def important_centres(problem: Problem, count: int) -> np.ndarray:
    """Indices of the ``count`` centres with the largest share of ``tr(MΣ0)`` (``M_ii Σ0_ii``)."""
    share = np.diag(np.asarray(problem.M)) * np.diag(np.asarray(problem.Sigma0))
    return np.sort(np.argsort(-share, kind="stable")[:count])


def start_library(problem: Problem, t: np.ndarray, seed: int = 0) -> list[tuple[str, np.ndarray]]:
    """Starting velocities ``u`` on the grid ``t``, shape (N + 1, 2) each; see the module doc.

    Parameters
    ----------
    problem : Problem
    t : ndarray, shape (N + 1,)
    seed : int
        Seed of the random loops.

    Returns
    -------
    list of (name, ndarray)
    """
    b = _Builder(problem, np.asarray(t, dtype=float))
    pr = problem
    centres = np.asarray(pr.basis.centres, dtype=float)
    b.add("stay", np.zeros((t.size, 2)))
    chosen = important_centres(pr, PER_CENTRE_MAX)
    for i in chosen:
        b.flight(f"line-{i}", centres[i])
    gx = np.linspace(b.lo[0], b.hi[0], SPOT_GRID + 2)[1:-1]
    gy = np.linspace(b.lo[1], b.hi[1], SPOT_GRID + 2)[1:-1]
    for k, q in enumerate(np.array([[x, y] for x in gx for y in gy])):
        b.flight(f"spot-{k}", q)
    centroid = centres.mean(axis=0)
    spread = float(np.mean(np.linalg.norm(centres - centroid, axis=1))) if len(centres) > 1 else 0.0
    sigma = float(pr.basis.sigma)
    for r_name, r in (("small", 0.3 * max(spread, sigma)), ("wide", 1.0 * max(spread, sigma))):
        for period in (1.5, 5.0):
            b.circle(f"circle-{r_name}-{period:g}s", centroid, r, period)
    for i in chosen:
        b.circle(f"circle-at-{i}", centres[i], 0.5 * sigma, 3.0)
    if len(centres) >= 2:
        order = shortest_order(centres, b.p0)
        for factor in (0.5, 1.0, 2.0):
            speed = factor * b.v_ref
            b.polygon(f"tour-{factor:g}v", centres[order], speed)
            b.polygon(f"tour-{factor:g}v-reversed", centres[order[::-1]], speed)
    rng = np.random.default_rng(seed)
    for k in range(RANDOM_LOOPS):
        m = int(rng.integers(3, 6))
        vertices = b.lo + rng.uniform(0.1, 0.9, size=(m, 2)) * (b.hi - b.lo)
        b.polygon(f"random-{k}", vertices, float(rng.uniform(0.3, 2.0)) * b.v_ref)
    return b.starts
