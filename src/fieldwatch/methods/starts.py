"""The start library: every method's starting paths, built from the scenario alone.

The shapes (:func:`held`, :func:`flight`, :func:`circle` entered from p0 by
:func:`entered`, the gradient method's polygons, the spline tour of
:func:`spline_tour`) are written here once, as positions and velocities at the
times ``tau = t − t0`` since the start. The gradient method takes its velocities
on its grid from them (:func:`start_library`, :func:`team_library`); the direct
and the indirect method take their few plain starts from :func:`plain_library`
(:func:`as_path` makes them Trajectories; the indirect method sweeps its costate
guess along them); the baselines fly :func:`flight`.

The gradient method's library:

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
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from ..model.problem import Problem
from ..model.trajectory import Trajectory, path_from_callables, path_from_samples
from .paths import smootherstep, smoothstep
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


# --------------------------------------------------------------------------- shapes

#: a start's motion: times since the start ``tau`` -> positions and velocities, each of
#: shape ``tau.shape + (2,)`` (a team's ``tau.shape + (m, 2)``)
Motion = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def held(tau: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Held at ``q`` (shape (2,), a team's (m, 2)): positions and zero velocities."""
    tau, q = np.asarray(tau), np.asarray(q)
    return np.broadcast_to(q, tau.shape + q.shape).copy(), np.zeros(tau.shape + q.shape)


def flight(tau, start, target, T, ease=smoothstep) -> tuple[np.ndarray, np.ndarray]:
    """From ``start`` to ``target`` rest to rest in ``T``, then held: ``start + s(τ/T) d``.

    ``start``, ``target`` of shape (2,), or (m, 2) for m robots (or m paths of a batch);
    ``T`` one flight time, or one for each of the m; ``ease`` :func:`~.paths.smoothstep`
    (the gradient and direct methods, the baselines) or :func:`~.paths.smootherstep`
    (the indirect method's guesses, whose ``u`` also starts and stops smoothly).
    """
    T = np.asarray(T)
    d = np.asarray(target, dtype=float) - start
    tau = np.asarray(tau)
    s, ds = ease(tau.reshape(tau.shape + (1,) * T.ndim) / T)
    rate = ds / T
    each = s.shape + (1,) * (d.ndim - T.ndim)
    return start + s.reshape(each) * d, rate.reshape(each) * d


def flight_time(distance, v_ref, horizon, u_max=None, *, stretch=1.5, share=0.4):
    """The time of a :func:`flight` of ``distance``: ``stretch · distance / v_ref`` (with
    ``stretch = 1.5`` smoothstep's peak speed is ``v_ref``), at most ``share · horizon``,
    and no less than keeps smoothstep's peak within 95 % of ``u_max``. Elementwise."""
    T = np.minimum(stretch * distance / v_ref, share * horizon)
    if u_max is not None:
        T = np.maximum(T, 1.5 * distance / (0.95 * np.asarray(u_max)))
    return T


def entry_time(horizon: float) -> float:
    """How long a loop takes to be entered from p0: 1 s, at most a fifth of the horizon."""
    return min(1.0, 0.2 * horizon)


def entered(tau, start, q, dq, T_in) -> tuple[np.ndarray, np.ndarray]:
    """A periodic motion ``q(τ)``, ``dq(τ)`` entered smoothly (smoothstep) from ``start``
    within ``T_in``."""
    s, ds = smoothstep(tau / T_in)
    return ((1 - s[..., None]) * start + s[..., None] * q,
            (ds / T_in)[..., None] * (q - start) + s[..., None] * dq)  # fmt: skip


def circle(tau, centre, r: float, om: float) -> tuple[np.ndarray, np.ndarray]:
    """Round ``centre`` at radius ``r`` and angular rate ``om``, from angle 0 at ``τ = 0``."""
    a = om * np.asarray(tau)
    return (centre + r * np.stack([np.cos(a), np.sin(a)], axis=-1),
            r * om * np.stack([-np.sin(a), np.cos(a)], axis=-1))  # fmt: skip


def circle_centre(centre, r: float, lo, hi, *, per_axis: bool = True) -> np.ndarray:
    """``centre`` moved so that a circle of radius ``r`` stays in the box ``[lo, hi]``;
    where the box is narrower than ``2r`` the centre is only clipped into it: axis by axis
    (``per_axis``, the gradient method's), or on both axes unless both are wide enough
    (the direct method's loop)."""
    inner = hi - lo > 2 * r
    if per_axis:
        return np.where(inner, np.clip(centre, lo + r, hi - r), np.clip(centre, lo, hi))
    return np.clip(centre, lo + r, hi - r) if np.all(inner) else np.clip(centre, lo, hi)


def circle_rate(r: float, period: float, u_max=None, share: float = 0.9) -> float:
    """Angular rate of a circle of ``period``, slowed to ``share · u_max`` of speed (the
    gradient method's circles 0.9, the direct method's loop 0.8)."""
    om = 2 * math.pi / period
    return om if u_max is None else min(om, share * u_max / r)


def centroid_circle(problem: Problem, radius: float, period: float, *, share: float,
                    per_axis: bool) -> Motion:  # fmt: skip
    """A circle round the centres' centroid, of ``radius`` times their mean distance to it
    and ``period`` (:func:`circle_rate` with ``share``; kept in the domain if the robot
    must stay in it, :func:`circle_centre` with ``per_axis``), entered from p0."""
    pr = problem
    c = pr.basis.centres.mean(axis=0)
    r = radius * float(np.mean(np.linalg.norm(pr.basis.centres - c, axis=1)))
    if pr.stay_in_domain:
        c = circle_centre(c, r, pr.domain.bounds[:, 0], pr.domain.bounds[:, 1],
                          per_axis=per_axis)  # fmt: skip
    om = circle_rate(r, period, pr.u_max, share)
    T_in = entry_time(pr.duration)
    p0 = np.asarray(pr.p0)
    return lambda tau: entered(tau, p0, *circle(tau, c, r, om), T_in)


def spline_tour(problem: Problem, laps: float, *, lead: float = 0.15,
                exhaustive_max: int = 8) -> Motion:  # fmt: skip
    """Fly to the centre nearest p0 (smootherstep, in ``lead`` of the horizon), then loop
    through all centres ``laps`` times at constant pace on a smooth closed curve (a periodic
    cubic spline through them in :func:`shortest_order`, every order up to
    ``exhaustive_max`` centres and nearest neighbour beyond), then stop (the indirect
    method's loop)."""
    from scipy.interpolate import CubicSpline

    pr = problem
    c = pr.basis.centres
    c = c[shortest_order(c, pr.p0, exhaustive_max=exhaustive_max, two_opt_max=None)]
    closed = np.vstack([c, c[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    curve = CubicSpline(s / s[-1], closed, bc_type="periodic", axis=0)
    lead = lead * pr.duration  # time to reach the loop
    period = (pr.duration - lead) / laps
    p0 = pr.p0

    def motion(tau):
        tau = np.asarray(tau, dtype=float)
        phase = np.clip((tau - lead) / period, 0.0, laps)
        approaching = (tau < lead)[..., None]
        inside = ((tau >= lead) & (phase < laps))[..., None]
        ap, au = flight(tau, p0, c[0], lead, smootherstep)
        v = curve(phase % 1.0, 1) / period
        return (np.where(approaching, ap, curve(phase % 1.0)),
                np.where(approaching, au, np.where(inside, v, 0.0)))  # fmt: skip

    return motion


def as_path(problem: Problem, motion: Motion, knots: int = 2001) -> Trajectory:
    """A start's motion as a Trajectory: one robot's from its functions of time
    (``knots`` for its output and energy), a team's from 401 samples."""
    t0 = problem.t0
    if problem.m > 1:
        t = np.linspace(t0, problem.tf, 401)
        return path_from_samples(t, *motion(t - t0))
    return path_from_callables(lambda t: motion(np.asarray(t) - t0)[0],
                               lambda t: motion(np.asarray(t) - t0)[1], t0, problem.tf,
                               knots=knots)  # fmt: skip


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
        T = flight_time(d, self.v_ref, self.pr.duration)
        if self.u_max is not None and 1.5 * d / T > 0.95 * self.u_max:
            v = 0.95 * self.u_max
            moving = (self.t < d / v).astype(float)
            self.add(name, (v * moving / d)[:, None] * (q - self.p0))
            return
        self.add(name, flight(self.t, self.p0, q, T)[1])

    def loop(self, name: str, position, velocity) -> None:
        """``position(t)``, ``velocity(t)`` of a periodic motion, entered from p0 within 1 s."""
        q, dq = position(self.t), velocity(self.t)
        self.add(name, entered(self.t, self.p0, q, dq, entry_time(self.pr.duration))[1])

    def circle(self, name: str, c: np.ndarray, r: float, period: float) -> None:
        if self.pr.stay_in_domain:
            c = circle_centre(c, r, self.lo, self.hi)
        om = circle_rate(r, period, self.u_max)
        self.loop(name, lambda t: circle(t, c, r, om)[0], lambda t: circle(t, c, r, om)[1])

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


def shortest_order(points: np.ndarray, start: np.ndarray, *, exhaustive_max: int = 7,
                   two_opt_max: int | None = TWO_OPT_MAX) -> np.ndarray:  # fmt: skip
    """Indices of ``points`` in a short closed tour beginning nearest ``start``
    (:func:`~fieldwatch.methods.tours.shortest_tour`: every order up to ``exhaustive_max``
    points, nearest neighbour improved by 2-opt up to ``two_opt_max`` points, nearest
    neighbour beyond). The gradient method's tours take the defaults, the indirect
    method's spline tour every order up to 8 and no 2-opt."""
    return shortest_tour(distances(points), nearest(points, start),
                         exhaustive_max=exhaustive_max, two_opt_max=two_opt_max)  # fmt: skip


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


# --------------------------------------------------------------------------- plain starts


def part_centroids(problem: Problem, how: str = "kmeans") -> np.ndarray:
    """The weighted centroid of every robot's part (:func:`team_parts`), shape (m, 2)."""
    return np.array([np.average(q, axis=0, weights=np.maximum(w, 1e-300))
                     for q, w in team_parts(problem, how)])  # fmt: skip


@dataclass(frozen=True, eq=False)
class PlainStart:
    """One start of :func:`plain_library`: its name, its :data:`Motion`, and where its
    flight goes (None for the stay and the loop; a team's: one point per robot)."""

    name: str
    motion: Motion
    target: np.ndarray | None = None


def plain_library(
    problem: Problem,
    flight_time: Callable[[np.ndarray], np.ndarray],
    *,
    ease=smoothstep,
    clip: bool = True,
    empty: bool = False,
    loop: Callable[[Problem], Motion] | None = None,
) -> list[PlainStart]:
    """The few starts of the direct and the indirect method (each one a whole solve).

    One robot: ``stay`` (held at p0); ``line-i``, a :func:`flight` (``ease``) to centre
    i in ``flight_time(distance)``, projected into the domain where ``clip`` and the
    robot must stay in it; with two centres or more, ``loop``: ``loop(problem)``. A team:
    ``stay`` (every robot held at its p0) and ``parts-kmeans``, ``parts-sectors``: every
    robot's flight to the weighted centroid of its own part (:func:`part_centroids`,
    projected likewise; ``flight_time`` of the robots' distances), a set of targets that
    repeats an earlier one left out.

    The two methods differ on purpose, and the parameters keep it:

    - direct (:func:`~fieldwatch.methods.direct.plain_starts`): smoothstep in
      ``distance / v`` (``v`` a tenth of the domain's diagonal per second; at most 40 % of
      the horizon, no faster than ``u_max``), ``clip``, no flight of length zero (``empty``
      False), the loop a circle round the centroid (:func:`centroid_circle`);
    - indirect (:func:`~fieldwatch.methods.indirect.plain_candidates`): smootherstep in a
      third of the horizon, unclipped (it refuses the domain constraint), every centre's
      flight even of length zero (``empty``), the loop a spline tour (:func:`spline_tour`).
    """
    pr = problem
    lo, hi = pr.domain.bounds[:, 0], pr.domain.bounds[:, 1]
    clip = clip and pr.stay_in_domain
    if pr.m > 1:
        P0 = pr.P0
        out = [PlainStart("stay", partial(held, q=P0))]
        seen: list[np.ndarray] = []
        for how in ("kmeans", "sectors"):
            Q = part_centroids(pr, how)
            if clip:
                Q = np.clip(Q, lo, hi)
            if any(np.allclose(Q, other) for other in seen):
                continue
            seen.append(Q)
            T = flight_time(np.linalg.norm(Q - P0, axis=1))
            out.append(PlainStart(f"parts-{how}", partial(flight, start=P0, target=Q, T=T,
                                                          ease=ease), Q))  # fmt: skip
        return out
    p0 = np.asarray(pr.p0)
    out = [PlainStart("stay", partial(held, q=p0))]
    for i, q in enumerate(pr.basis.centres):
        if clip:
            q = np.clip(q, lo, hi)
        d = float(np.linalg.norm(q - p0))
        if d == 0 and not empty:
            continue
        out.append(PlainStart(f"line-{i}", partial(flight, start=p0, target=q,
                                                   T=flight_time(d), ease=ease), q))  # fmt: skip
    if pr.n >= 2 and loop is not None:
        out.append(PlainStart("loop", loop(pr)))
    return out
