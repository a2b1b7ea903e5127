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

A team (:func:`team_library`, ``problem.m > 1``) gives each robot its own part of
the domain: the points that matter (the centres, or where there are fewer
centres than robots a grid of the domain, weighted by their share of the prior
uncertainty) are split into m parts, by weighted k-means and by sectors of angle
round their centroid, and the parts are assigned to the robots nearest them
(least total distance). Each robot then flies to its part, circles it, tours its
centres or stays, all robots alike or (seeded) each its own pick.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.problem import Problem
from .paths import smoothstep
from .tours import distances, nearest, shortest_tour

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
    def __init__(self, problem: Problem, t: np.ndarray, p0=None, u_max=None):
        """Starts of one robot: the problem's, or a team's robot at ``p0`` limited to ``u_max``."""
        pr = problem
        self.pr = pr
        self.t = t - pr.t0
        self.p0 = np.asarray(pr.p0 if p0 is None else p0, dtype=float)
        self.u_max = pr.u_max if p0 is None else u_max
        self.lo = pr.domain.bounds[:, 0]
        self.hi = pr.domain.bounds[:, 1]
        self.v_ref = REFERENCE_SPEED * pr.domain.size
        if self.u_max is not None:
            self.v_ref = min(self.v_ref, 0.6 * self.u_max)
        self.starts: list[tuple[str, np.ndarray]] = []

    def clip(self, q: np.ndarray) -> np.ndarray:
        return np.clip(q, self.lo, self.hi) if self.pr.stay_in_domain else q

    def add(self, name: str, u: np.ndarray) -> None:
        if self.u_max is not None:
            speed = np.linalg.norm(u, axis=1, keepdims=True)
            u = u * np.minimum(1.0, 0.95 * self.u_max / np.maximum(speed, 1e-300))
        self.starts.append((name, u))

    def flight(self, name: str, q: np.ndarray) -> None:
        """From p0 to q, then stay: rest to rest in ``1.5 d / v_ref`` (at most 40 % of the
        horizon), or straight at 95 % of ``u_max`` where that would be faster than it."""
        q = self.clip(np.asarray(q, dtype=float))
        d = float(np.linalg.norm(q - self.p0))
        if d == 0.0:
            return
        T = min(1.5 * d / self.v_ref, 0.4 * self.pr.duration)
        if self.u_max is not None and 1.5 * d / T > 0.95 * self.u_max:
            v = 0.95 * self.u_max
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
        if self.u_max is not None:
            om = min(om, 0.9 * self.u_max / r)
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
        if self.u_max is not None:
            speed = min(speed, 0.95 * self.u_max)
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
    """Indices of ``points`` in a short closed tour beginning nearest ``start``
    (:func:`~fieldwatch.methods.tours.shortest_tour`: every order up to 7 points, nearest
    neighbour improved by 2-opt up to ``TWO_OPT_MAX`` points, nearest neighbour beyond)."""
    return shortest_tour(distances(points), nearest(points, start), exhaustive_max=7,
                         two_opt_max=TWO_OPT_MAX)  # fmt: skip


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
        Seed of the random loops. Any seed other than 0 also moves every
        other start at random (the spot grid shifted by up to half its
        spacing, each circle's radius and period and each tour's speed scaled
        by 0.7–1.4), so that different seeds start a global search from
        different places; seed 0 is the library as documented above.

    Returns
    -------
    list of (name, ndarray)
    """
    b = _Builder(problem, np.asarray(t, dtype=float))
    pr = problem
    centres = np.asarray(pr.basis.centres, dtype=float)
    # seed 0: the documented library; another seed moves every start (a global search)
    jitter = np.random.default_rng([seed, 1]) if seed else None

    def scale() -> float:
        return 1.0 if jitter is None else float(jitter.uniform(0.7, 1.4))

    b.add("stay", np.zeros((t.size, 2)))
    chosen = important_centres(pr, PER_CENTRE_MAX)
    for i in chosen:
        b.flight(f"line-{i}", centres[i])
    gx = np.linspace(b.lo[0], b.hi[0], SPOT_GRID + 2)[1:-1]
    gy = np.linspace(b.lo[1], b.hi[1], SPOT_GRID + 2)[1:-1]
    spots = np.array([[x, y] for x in gx for y in gy])
    if jitter is not None:
        spacing = (b.hi - b.lo) / (SPOT_GRID + 1)
        spots = spots + jitter.uniform(-0.5, 0.5, size=2) * spacing
    for k, q in enumerate(spots):
        b.flight(f"spot-{k}", q)
    centroid = centres.mean(axis=0)
    spread = float(np.mean(np.linalg.norm(centres - centroid, axis=1))) if len(centres) > 1 else 0.0
    sigma = float(pr.basis.sigma)
    for r_name, r in (("small", 0.3 * max(spread, sigma)), ("wide", 1.0 * max(spread, sigma))):
        for period in (1.5, 5.0):
            b.circle(f"circle-{r_name}-{period:g}s", centroid, r * scale(), period * scale())
    for i in chosen:
        b.circle(f"circle-at-{i}", centres[i], 0.5 * sigma * scale(), 3.0 * scale())
    if len(centres) >= 2:
        order = shortest_order(centres, b.p0)
        for factor in (0.5, 1.0, 2.0):
            speed = factor * b.v_ref * scale()
            b.polygon(f"tour-{factor:g}v", centres[order], speed)
            b.polygon(f"tour-{factor:g}v-reversed", centres[order[::-1]], speed)
    rng = np.random.default_rng(seed)
    for k in range(RANDOM_LOOPS):
        m = int(rng.integers(3, 6))
        vertices = b.lo + rng.uniform(0.1, 0.9, size=(m, 2)) * (b.hi - b.lo)
        b.polygon(f"random-{k}", vertices, float(rng.uniform(0.3, 2.0)) * b.v_ref)
    return b.starts


# --------------------------------------------------------------------------- teams

#: grid points per axis of the domain, for parts when there are fewer centres than robots
PART_GRID = 24
#: seeded team starts in which each robot picks its own kind of start
TEAM_MIXES = 12


def _points_that_matter(problem: Problem, m: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Points to split among ``m`` robots (default the problem's), with weights: the centres
    (share ``M_ii Σ0_ii``), or, with fewer centres than robots, a grid weighted by the prior
    ``C(q) Σ0 C(q)ᵀ``."""
    pr = problem
    m = pr.m if m is None else m
    centres = np.asarray(pr.basis.centres, dtype=float)
    if len(centres) >= m:
        share = np.diag(np.asarray(pr.M)) * np.diag(np.asarray(pr.Sigma0))
        return centres, share
    grid = pr.domain.grid(PART_GRID).reshape(-1, 2)
    C = pr.basis.C(grid)
    return grid, np.einsum("ki,ij,kj->k", C, np.asarray(pr.Sigma0), C)


def _kmeans(points: np.ndarray, weights: np.ndarray, k: int, iterations: int = 60) -> np.ndarray:
    """Labels of a weighted k-means of ``points`` (deterministic: farthest-point seeding
    from the heaviest point, then Lloyd's iterations)."""
    w = np.maximum(weights, 1e-300)
    seeds = [int(np.argmax(w))]
    for _ in range(1, k):
        d = np.min(np.linalg.norm(points[:, None] - points[seeds][None], axis=-1), axis=1)
        seeds.append(int(np.argmax(d * np.sqrt(w))))
    centroids = points[seeds].copy()
    labels = np.zeros(len(points), dtype=int)
    for _ in range(iterations):
        labels = np.argmin(np.linalg.norm(points[:, None] - centroids[None], axis=-1), axis=1)
        new = centroids.copy()
        for j in range(k):
            mine = labels == j
            if mine.any():
                new[j] = np.average(points[mine], axis=0, weights=w[mine])
        if np.allclose(new, centroids):
            break
        centroids = new
    return labels


def _sectors(points: np.ndarray, weights: np.ndarray, k: int) -> np.ndarray:
    """Labels of ``k`` sectors of angle round the weighted centroid, of about equal weight."""
    w = np.maximum(weights, 1e-300)
    c = np.average(points, axis=0, weights=w)
    angle = np.arctan2(points[:, 1] - c[1], points[:, 0] - c[0])
    order = np.argsort(angle, kind="stable")
    cum = np.cumsum(w[order]) / np.sum(w)
    labels = np.empty(len(points), dtype=int)
    labels[order] = np.minimum((cum * k - 1e-12).astype(int), k - 1)
    if len(np.unique(labels)) < k:  # too few points for equal weights: equal counts
        labels[order] = np.arange(len(points)) * k // len(points)
    return labels


def team_parts(problem: Problem, how: str = "kmeans") -> list[tuple[np.ndarray, np.ndarray]]:
    """Each robot's part of the domain: (points, weights), robot by robot.

    ``how`` is ``"kmeans"`` or ``"sectors"``; the parts go to the robots by least
    total distance from their starts to the parts' centroids.
    """
    from scipy.optimize import linear_sum_assignment

    m = problem.m
    points, weights = _points_that_matter(problem)
    labels = _kmeans(points, weights, m) if how == "kmeans" else _sectors(points, weights, m)
    parts = []
    for j in range(m):
        mine = labels == j
        if not mine.any():  # an empty cluster: the point farthest from the others' parts
            mine = np.zeros(len(points), dtype=bool)
            mine[j % len(points)] = True
        parts.append((points[mine], weights[mine]))
    centroids = np.array([np.average(q, axis=0, weights=np.maximum(w, 1e-300)) for q, w in parts])
    P0 = np.asarray(problem.P0)
    cost = np.linalg.norm(P0[:, None] - centroids[None], axis=-1)
    robots, which = linear_sum_assignment(cost)
    return [parts[k] for _, k in sorted(zip(robots, which, strict=True))]


def _own_starts(b: _Builder, points: np.ndarray, weights: np.ndarray) -> dict[str, np.ndarray]:
    """One robot's starts on its part: stay, flights, a circle, a tour."""
    pr = b.pr
    w = np.maximum(weights, 1e-300)
    centroid = np.average(points, axis=0, weights=w)
    top = points[int(np.argmax(w))]
    spread = float(np.sqrt(np.average(np.sum((points - centroid) ** 2, axis=1), weights=w)))
    sigma = float(pr.basis.sigma)
    zero = np.zeros((b.t.size, 2))
    kinds: dict[str, np.ndarray] = {"stay": zero}
    for name, build in (
        ("flight", lambda: b.flight("flight", centroid)),
        ("flight-top", lambda: b.flight("flight-top", top)),
        ("circle", lambda: b.circle("circle", centroid, max(spread, 0.5 * sigma), 3.0)),
        ("circle-wide", lambda: b.circle("circle-wide", centroid, max(spread, sigma), 6.0)),
    ):
        b.starts = []
        build()
        kinds[name] = b.starts[0][1] if b.starts else zero
    if len(points) >= 2 and len(points) <= TWO_OPT_MAX:
        b.starts = []
        b.polygon("tour", points[shortest_order(points, b.p0)], b.v_ref)
        if b.starts:
            kinds["tour"] = b.starts[0][1]
    return kinds


def team_library(problem: Problem, t: np.ndarray, seed: int = 0) -> list[tuple[str, np.ndarray]]:
    """Starting velocities of a team on the grid ``t``, shape (N + 1, m, 2) each.

    Every robot is given its own part (:func:`team_parts`, by k-means and by
    sectors); ``team-<how>-<kind>`` has every robot do ``kind`` on its part,
    ``team-<how>-mix-k`` (seeded) each robot a kind of its own.
    """
    t = np.asarray(t, dtype=float)
    pr = problem
    limits = pr.speed_limits
    P0 = np.asarray(pr.P0)
    rng = np.random.default_rng(seed)
    out: list[tuple[str, np.ndarray]] = [("team-stay", np.zeros((t.size, pr.m, 2)))]
    for how in ("kmeans", "sectors"):
        own = []
        for j, (points, weights) in enumerate(team_parts(pr, how)):
            b = _Builder(pr, t, p0=P0[j], u_max=None if limits is None else float(limits[j]))
            own.append(_own_starts(b, points, weights))
        common = [k for k in own[0] if k != "stay" and all(k in o for o in own)]
        for kind in common:
            out.append((f"team-{how}-{kind}", np.stack([o[kind] for o in own], axis=1)))
        for k in range(TEAM_MIXES // 2):
            picks = [list(o)[int(rng.integers(len(o)))] for o in own]
            u = np.stack([o[c] for o, c in zip(own, picks, strict=True)], axis=1)
            out.append((f"team-{how}-mix-{k}", u))
    return out


def spread_points(problem: Problem, m: int) -> np.ndarray:
    """``m`` spread-out points for ``m`` robots to start from, shape (m, 2): the weighted
    centroids of the ``m`` parts of a k-means of the points that matter (:func:`team_parts`)."""
    points, weights = _points_that_matter(problem, m)
    w = np.maximum(weights, 1e-300)
    labels = _kmeans(points, weights, m)
    out = []
    for j in range(m):
        mine = labels == j
        out.append(np.average(points[mine], axis=0, weights=w[mine]) if mine.any() else points[j])
    return np.array(out)
