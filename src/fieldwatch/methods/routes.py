"""Paths that respect a site: shortest routes round obstacles, and the site's baselines.

Not in the paper. On a site (:mod:`fieldwatch.model.site`) a straight flight or a tour
through the centres may cross a building. Here every leg is the shortest path in the
*visibility graph* of the obstacles grown by the clearance and ``ROUTE_EXTRA`` of the
domain's diagonal (shapely: a leg is an edge when the free space covers it; SciPy's
Dijkstra on the graph), inside the geofence with ``stay_in_domain``. From those:

- :class:`RoutedLoop`: a closed lap of routed legs, entered along a routed approach, with
  the interface of :class:`~fieldwatch.methods.baselines.Loop` (so the baselines' constant
  speed search :func:`~fieldwatch.methods.baselines.best_speed` and
  :func:`~fieldwatch.methods.baselines.loop_path` fly it);
- the baselines on a site (:data:`SITE_BASELINES`): ``stay``; ``best-spot`` (a routed
  flight to the best free spot, rest to rest); ``loop`` (the tour of the centres, each
  moved out of any obstacle, in the shortest order by route length); ``lawnmower`` (lanes
  clipped to the free space, joined by routes); ``random-loops`` (seeded random free points
  toured by routes). Each is checked on its whole path
  (:func:`fieldwatch.methods.obstacles.check_path`) and says so when it is not clear;
- :func:`site_starts`: the gradient method's starts on a site (these routes flown at
  several speeds, routed flights to each centre), and the plain library's starts that
  keep clear.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import LineString, Point
from shapely.ops import nearest_points

from ..model.problem import Problem, one_robot_only
from ..model.trajectory import Trajectory, path_from_samples
from .baselines import Loop, _finish, best_speed, loop_path, screen_costs, screen_steps
from .contract import Status
from .paths import smoothstep
from .result import Solution
from .tours import shortest_tour
from .verify import Stopwatch

#: routes keep this fraction of the domain's diagonal beyond the clearance
ROUTE_EXTRA = 0.01
#: a grown circle is the regular polygon of this many sides round it (circumscribed)
ROUTE_CIRCLE_SIDES = 8
#: speeds at which the routes start the gradient method, times the reference speed
START_SPEEDS = (0.5, 1.0, 2.0, 4.0)
#: seeded random loops of the site's random-loops baseline and of the starts
RANDOM_LOOPS = 24


class Roadmap:
    """The visibility graph of a site's free space, for shortest routes between points.

    Parameters
    ----------
    problem : Problem
        With a site layout.
    """

    def __init__(self, problem: Problem):
        lay = problem.layout
        dom = problem.domain
        self.problem = problem
        grow = lay.clearance + ROUTE_EXTRA * dom.size
        blocks = [_grown(ob, grow) for ob in lay.obstacles]
        region = lay.fence(dom)
        if problem.stay_in_domain:
            region = region.buffer(-ROUTE_EXTRA * dom.size, join_style="mitre")
        else:
            region = region.buffer(dom.size, join_style="mitre")
        self.free = region.difference(shapely.union_all(blocks)) if blocks else region
        self.tol = 1e-7 * dom.size
        self._cover = self.free.buffer(self.tol)
        shapely.prepare(self._cover)
        rings = []
        for g in getattr(self.free, "geoms", [self.free]):
            rings += [g.exterior, *g.interiors]
        self.nodes = np.vstack([np.asarray(r.coords)[:-1] for r in rings])
        k = len(self.nodes)
        i, j = np.triu_indices(k, 1)
        W = np.full((k, k), np.inf)
        seen = self.visible(self.nodes[i], self.nodes[j])
        W[i[seen], j[seen]] = np.linalg.norm(self.nodes[i[seen]] - self.nodes[j[seen]], axis=1)
        self.W = np.minimum(W, W.T)

    def visible(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether each straight segment from ``a`` to ``b`` (shape (k, 2) each) lies in the
        free space, shape (k,)."""
        a, b = np.atleast_2d(a), np.atleast_2d(b)
        lines = shapely.linestrings(np.stack([a, b + 1e-12 * (a == b).all(1)[:, None]], 1))
        return shapely.covers(self._cover, lines)

    def free_point(self, q: np.ndarray) -> np.ndarray:
        """``q``, or the nearest point of the free space when ``q`` is not in it."""
        q = np.asarray(q, dtype=float)
        if self._cover.covers(Point(q)):
            return q
        near = nearest_points(self.free, Point(q))[0]
        inner = self.free.buffer(-2 * self.tol)  # a hair inside, so that legs end in it
        if not inner.is_empty:
            near = nearest_points(inner, Point(near.x, near.y))[0]
        return np.array([near.x, near.y])

    def routes(self, points: np.ndarray) -> tuple[np.ndarray, list[list[list[np.ndarray]]]]:
        """Shortest routes between every two of ``points`` (k, 2): lengths (k, k) (inf where
        none) and the routes as lists of vertices (both ends included)."""
        pts = np.asarray(points, dtype=float)
        k, n = len(pts), len(self.nodes)
        W = np.full((n + k, n + k), np.inf)
        W[:n, :n] = self.W
        allp = np.vstack([self.nodes, pts])
        a_idx, j_idx = np.meshgrid(np.arange(k), np.arange(n + k), indexing="ij")
        a_idx, j_idx = a_idx.ravel(), j_idx.ravel()
        keep = j_idx != n + a_idx
        a_idx, j_idx = a_idx[keep], j_idx[keep]
        seen = self.visible(pts[a_idx], allp[j_idx])
        d = np.linalg.norm(pts[a_idx[seen]] - allp[j_idx[seen]], axis=1)
        W[n + a_idx[seen], j_idx[seen]] = d
        W[j_idx[seen], n + a_idx[seen]] = d
        W[np.isinf(W)] = 0.0  # csgraph: 0 is no edge
        dist, pred = dijkstra(W, directed=False, indices=np.arange(n, n + k),
                              return_predecessors=True)
        lengths = dist[:, n:]
        paths: list[list[list[np.ndarray]]] = [[[] for _ in range(k)] for _ in range(k)]
        for a in range(k):
            for b in range(k):
                if a == b or not np.isfinite(lengths[a, b]):
                    paths[a][b] = [pts[a], pts[b]] if a != b else [pts[a]]
                    continue
                chain, j = [], n + b
                while j != n + a and j >= 0:
                    chain.append(allp[j])
                    j = pred[a, j]
                paths[a][b] = [pts[a], *chain[::-1]]
        return lengths, paths


def _grown(ob, grow: float):
    """An obstacle grown by ``grow``, a superset of its ``grow``-neighbourhood: a polygon's
    mitred offset, a circle's circumscribed regular polygon."""
    if ob.circle is not None:
        n = ROUTE_CIRCLE_SIDES
        r = (ob.circle[2] + grow) / np.cos(np.pi / n)
        a = 2 * np.pi * (np.arange(n) + 0.5) / n
        return shapely.Polygon(ob.circle[:2] + r * np.column_stack([np.cos(a), np.sin(a)]))
    return ob.geometry.buffer(grow, join_style="mitre", mitre_limit=2.0)


@functools.lru_cache(maxsize=8)
def roadmap(problem: Problem) -> Roadmap:
    """The problem's :class:`Roadmap`, built once (a Problem is immutable)."""
    return Roadmap(problem)


def _tour(lengths: np.ndarray, first: int) -> list[int]:
    """A short closed tour by route lengths from ``first``
    (:func:`~fieldwatch.methods.tours.shortest_tour`: every order up to 8 points, nearest
    neighbour beyond; no route: 1e300)."""
    L = np.where(np.isfinite(lengths), lengths, 1e300)
    return [int(i) for i in shortest_tour(L, first, exhaustive_max=8)]


@dataclass(frozen=True, eq=False)
class RoutedLoop(Loop):
    """A closed lap entered along a polyline ``via`` from ``start`` (``Loop``'s interface).

    Parameters
    ----------
    start : ndarray, shape (2,)
    vertices : ndarray, shape (k, 2)
        The lap, ``vertices[0] → … → vertices[0]``.
    via : ndarray, shape (j, 2)
        Corners of the approach from ``start`` to ``vertices[0]`` (may be empty).
    """

    via: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float).reshape(-1, 2)
        via = np.asarray(self.via, dtype=float).reshape(-1, 2)
        pts = np.vstack([self.start, via, v, v[:1]])
        seg = np.diff(pts, axis=0)
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
        for name, value in (("vertices", v), ("via", via), ("_seg", seg), ("_cum", cum),
                            ("_pts", pts)):
            object.__setattr__(self, name, value)

    @property
    def approach(self) -> float:
        return float(self._cum[len(self.via) + 1])

    @property
    def perimeter(self) -> float:
        return float(self._cum[-1] - self.approach) if len(self.vertices) > 1 else 0.0

    def corners(self, s_max: float) -> np.ndarray:
        a, L = self.approach, self.perimeter
        inner = self._cum[1 : len(self.via) + 1]
        if L <= 0:
            return inner[(inner > 0) & (inner < s_max)]
        lap = self._cum[len(self.via) + 1 : -1] - a
        laps = np.arange(int(np.ceil(max(s_max - a, 0.0) / L)) + 1)
        s = np.concatenate([inner, (a + laps[:, None] * L + lap[None, :]).ravel()])
        return s[(s > 0) & (s < s_max)]


def routed_loop(problem: Problem, roadmap: Roadmap, points: np.ndarray,
                start: np.ndarray | None = None) -> RoutedLoop | None:
    """The closed tour of ``points`` (moved into the free space) by routes, in the shortest
    order from the one nearest ``start`` (default ``p0``) by route, entered along the route
    from it; None where a point cannot be reached."""
    start = problem.p0 if start is None else np.asarray(start, dtype=float)
    pts = np.array([roadmap.free_point(q) for q in points])
    allp = np.vstack([start, pts])
    lengths, paths = roadmap.routes(allp)
    if not np.all(np.isfinite(lengths)):
        return None
    k = len(pts)
    first = 1 + int(np.argmin(lengths[0, 1:]))
    order = _tour(lengths[1:, 1:], first - 1) if k > 1 else [0]
    lap: list[np.ndarray] = []
    for a, b in zip(order, order[1:] + order[:1], strict=True):
        lap.extend(paths[1 + a][1 + b][:-1])
    if k == 1:
        lap = [pts[0]]
    via = paths[0][first][1:-1]
    return RoutedLoop(start, _dedupe(np.array(lap)), via=np.array(via).reshape(-1, 2))


def _dedupe(v: np.ndarray) -> np.ndarray:
    keep = np.ones(len(v), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(v, axis=0), axis=1) > 1e-12
    return v[keep]


def reversed_loop(loop: RoutedLoop) -> RoutedLoop:
    """The same lap the other way round (same entry point and approach)."""
    v = loop.vertices
    return RoutedLoop(loop.start, np.vstack([v[:1], v[:0:-1]]), via=loop.via)


def lawnmower_route(problem: Problem, roadmap: Roadmap) -> RoutedLoop | None:
    """Lanes along x every ``2σ_c`` across the free space, clipped to it (each piece a
    lane segment), in boustrophedon order, joined by routes, and back by route."""
    (x0, x1), (y0, y1) = problem.domain.bounds
    spacing = 2 * problem.basis.sigma
    lanes = max(1, int(round((y1 - y0) / spacing)))
    dy = (y1 - y0) / lanes
    pts = []
    for k, y in enumerate(y0 + dy * (np.arange(lanes) + 0.5)):
        cut = roadmap.free.intersection(LineString([(x0 - 1, y), (x1 + 1, y)]))
        segs = [np.asarray(g.coords) for g in getattr(cut, "geoms", [cut])
                if g.geom_type == "LineString" and g.length > 0]
        segs.sort(key=lambda c: c[:, 0].min())
        row = [q for c in segs for q in sorted(c[[0, -1]].tolist())]
        pts.extend(row if k % 2 == 0 else row[::-1])
    if len(pts) < 2:
        return None
    pts = np.array(pts)
    lap: list[np.ndarray] = []
    allp = np.vstack([problem.p0, pts])
    lengths, paths = roadmap.routes(allp)
    if not np.all(np.isfinite(lengths)):
        return None
    k = len(pts)
    for a in range(k):
        lap.extend(paths[1 + a][1 + (a + 1) % k][:-1])
    return RoutedLoop(problem.p0, _dedupe(np.array(lap)), via=np.array(paths[0][1][1:-1]))


def random_routes(problem: Problem, roadmap: Roadmap, count: int, seed: int) -> list:
    """``count`` seeded loops through 3–5 random free points, toured by routes."""
    rng = np.random.default_rng([seed, 25])
    b = problem.domain.bounds
    out = []
    for _ in range(count):
        m = int(rng.integers(3, 6))
        q = b[:, 0] + rng.uniform(0.05, 0.95, size=(m, 2)) * (b[:, 1] - b[:, 0])
        loop = routed_loop(problem, roadmap, q)
        if loop is not None:
            out.append(loop)
    return out


def centre_points(problem: Problem) -> np.ndarray:
    """The centres, or a ring of radius ``σ_c`` round a single one (as the plain loop)."""
    c = problem.basis.centres
    if len(c) == 1:
        a = 2 * np.pi * np.arange(12) / 12
        return c[0] + problem.basis.sigma * np.column_stack([np.cos(a), np.sin(a)])
    return c


# --------------------------------------------------------------------------- flights


def flight_knots(problem: Problem, route: RoutedLoop, T: float) -> np.ndarray:
    """Sample times of a routed rest-to-rest flight: a regular grid and knots either side of
    every corner."""
    from .baselines import _samples

    t = _samples(problem)
    L = route.approach
    if L <= 0:
        return t
    x = np.linspace(0.0, 1.0, 20001)
    s_of = L * smoothstep(x)[0]
    corners = route._cum[1 : len(route.via) + 1]
    tc = problem.t0 + T * np.interp(corners, s_of, x)
    eps = 0.1 * (t[1] - t[0])
    extra = np.concatenate([tc - eps, tc + eps, [problem.t0 + T]])
    return np.union1d(t, extra[(extra > problem.t0) & (extra < problem.tf)])


def flight_route_path(problem: Problem, route: RoutedLoop, T: float) -> Trajectory:
    """Fly ``route``'s approach rest to rest in ``T`` (arc length ``L·smoothstep``), then stay."""
    t = flight_knots(problem, route, T)
    s, ds = smoothstep((t - problem.t0) / T)
    L = route.approach
    p, unit = route.at(L * s)
    return path_from_samples(t, p, (L * ds / T)[:, None] * unit)


# --------------------------------------------------------------------------- baselines


def _until(deadline: float | None) -> dict:
    """``deadline`` as the baselines' keyword, where one is given."""
    return {} if deadline is None else {"deadline": deadline}


def _finish_site(problem, name, path, clock, msg, diag, rtol, deadline=None) -> Solution:
    """:func:`~fieldwatch.methods.baselines._finish`, then the whole path checked against
    the site; a path that is not clear is NOT_VERIFIED, saying why."""
    import dataclasses

    from .obstacles import check_path

    sol = _finish(problem, name, path, clock, msg, diag, rtol, **_until(deadline))
    figures, failures = dict(sol.verification), []
    check_path(problem, sol.t, sol.p, sol.u, figures, failures)
    if problem.u_max is not None and figures["max_speed"] > problem.u_max * (1 + 1e-6):
        failures.append(f"speed {figures['max_speed']:.6g} exceeds u_max = {problem.u_max:g}")
    if failures:
        return dataclasses.replace(sol, status=Status.NOT_VERIFIED, success=False,
                                   message=f"{sol.message}; " + "; ".join(failures),
                                   verification=figures)
    return dataclasses.replace(sol, verification=figures)


def site_stay(problem: Problem, *, rtol=None, deadline=None, **_: Any) -> Solution:
    """Never move (clear: ``p0`` keeps the clearance)."""
    from .baselines import _stay_path

    return _finish_site(problem, "stay", _stay_path(problem), Stopwatch(), "held at p0", {},
                        rtol, deadline)


def site_best_spot(problem: Problem, *, grid: int = 7, durations: int = 4, rtol=None,
                   deadline=None, **_: Any) -> Solution:
    """A routed flight (rest to rest, :func:`flight_route_path`) to the best free spot of a
    ``grid × grid`` lattice and the centres, ``durations`` flight times each, screened."""
    clock = Stopwatch()
    rm = roadmap(problem)
    b = problem.domain.bounds
    X, Y = np.meshgrid(np.linspace(*b[0], grid), np.linspace(*b[1], grid))
    spots = np.vstack([np.column_stack([X.ravel(), Y.ravel()]), problem.basis.centres])
    spots = np.array([rm.free_point(q) for q in spots])
    lengths, paths = rm.routes(np.vstack([problem.p0, spots]))
    routes = [RoutedLoop(problem.p0, spots[j][None], via=np.array(paths[0][j + 1][1:-1]))
              for j in range(len(spots)) if np.isfinite(lengths[0, j + 1])]
    Ts = np.geomspace(problem.duration / 100, problem.duration / 2, durations)
    slowest = 0.0 if problem.u_max is None else 1.5 / problem.u_max  # smoothstep's peak
    cands = [(r, max(T, slowest * r.approach)) for r in routes for T in Ts]

    def positions(t):
        out = []
        for r, T in cands:
            s, _ = smoothstep((t - problem.t0) / T)
            out.append(r.at(r.approach * s)[0])
        return np.stack(out)

    energy = np.array([0.6 * r.approach**2 / T for r, T in cands])
    c = screen_costs(problem, positions, energy, screen_steps(problem, fine=False),
                     **_until(deadline))
    r, T = cands[int(np.argmin(c))]
    q = r.vertices[0]
    msg = f"flies round the obstacles to ({q[0]:.4g}, {q[1]:.4g}) in {T:.4g} and stays"
    diag = {"spot": q.tolist(), "flight_time": float(T), "route_length": r.approach,
            "screened_candidates": len(cands)}
    return _finish_site(problem, "best-spot", flight_route_path(problem, r, float(T)), clock,
                        msg, diag, rtol, deadline)


def _speed_site(problem, name, loops, what, rtol, deadline, speeds=16, rounds=4) -> Solution:
    clock = Stopwatch()
    loops = [lp for lp in loops if lp is not None]
    if not loops:
        return site_stay(problem, rtol=rtol, deadline=deadline)
    found = best_speed(problem, loops, speeds=speeds, rounds=rounds, **_until(deadline))
    lp = found.loop
    laps = (max(found.speed * problem.duration - lp.approach, 0.0) / lp.perimeter
            if lp.perimeter else 0.0)
    diag = {"speed": found.speed, "laps": laps, "vertices": lp.vertices.tolist(),
            "approach": lp.via.tolist(), "perimeter": lp.perimeter,
            "screened_cost": found.screened_cost}
    msg = f"{what} at constant speed {found.speed:.4g} ({laps:.3g} laps)"
    return _finish_site(problem, name, loop_path(problem, lp, found.speed), clock, msg, diag,
                        rtol, deadline)


def site_loop(problem: Problem, *, rtol=None, deadline=None, **_: Any) -> Solution:
    """The tour of the centres by routes round the obstacles (both ways), best speed."""
    rm = roadmap(problem)
    loop = routed_loop(problem, rm, centre_points(problem))
    loops = [] if loop is None else [loop, reversed_loop(loop)]
    return _speed_site(problem, "loop", loops, "routed loop through the centres", rtol,
                       deadline)


def site_lawnmower(problem: Problem, *, rtol=None, deadline=None, **_: Any) -> Solution:
    """Lanes clipped to the free space, joined by routes (:func:`lawnmower_route`)."""
    rm = roadmap(problem)
    loop = lawnmower_route(problem, rm)
    loops = [] if loop is None else [loop, reversed_loop(loop)]
    return _speed_site(problem, "lawnmower", loops, "lawnmower clipped to the free space",
                       rtol, deadline)


def site_random_loops(problem: Problem, *, seed: int = 0, rtol=None, deadline=None,
                      **_: Any) -> Solution:
    """``RANDOM_LOOPS`` seeded random loops by routes, the best with its best speed."""
    rm = roadmap(problem)
    loops = random_routes(problem, rm, RANDOM_LOOPS, seed)
    loops += [reversed_loop(lp) for lp in loops]
    return _speed_site(problem, "random-loops", loops, "routed random loop", rtol, deadline,
                       speeds=8, rounds=3)


def site_greedy(problem: Problem, **options: Any) -> Solution:
    """The plain greedy feedback (it does not see obstacles), checked against the site."""
    import dataclasses

    from .baselines import greedy
    from .obstacles import check_path

    sol = greedy(problem, **{k: v for k, v in options.items() if k in ("taus", "rtol",
                                                                          "deadline")})
    figures, failures = dict(sol.verification), []
    check_path(problem, sol.t, sol.p, sol.u, figures, failures)
    if failures:
        return dataclasses.replace(
            sol, status=Status.NOT_VERIFIED, success=False, verification=figures,
            message=f"{sol.message}; it does not see the obstacles: " + "; ".join(failures))
    return dataclasses.replace(sol, verification=figures)


#: the baselines on a site, by the plain baselines' names
SITE_BASELINES = {
    "stay": site_stay,
    "best-spot": site_best_spot,
    "loop": site_loop,
    "lawnmower": site_lawnmower,
    "random-loops": site_random_loops,
    "greedy": site_greedy,
}


def run_site_baseline(problem: Problem, name: str, **options: Any) -> Solution:
    """A baseline on a site (one robot): :data:`SITE_BASELINES` by name."""
    one_robot_only(problem, f"the {name} baseline on a site", "plan each robot's routes")
    return SITE_BASELINES[name](problem, **options)


# --------------------------------------------------------------------------- starts


def _flight_controls(problem, t, r: RoutedLoop, v_ref: float, u_max) -> np.ndarray:
    """Velocities on ``t`` of flying ``r``'s approach rest to rest (arc length
    ``L·smoothstep``) in ``min(1.5 L / v_ref, 0.4 (tf − t0))``, slower where ``u_max`` asks,
    then staying."""
    from .starts import flight_time

    T = flight_time(r.approach, v_ref, problem.duration, u_max)
    s, ds = smoothstep((t - problem.t0) / T)
    _, unit = r.at(r.approach * s)
    return (r.approach * ds / T)[:, None] * unit


def _route_controls(problem, t, loop: RoutedLoop, speed: float, p0) -> np.ndarray:
    """Velocities on ``t`` of flying ``loop`` at ``speed`` from ``t0`` (entered from ``p0``)."""
    _, unit = loop.at(speed * (t - problem.t0))
    return speed * unit


def site_starts(problem: Problem, t: np.ndarray, seed: int = 0) -> list[tuple[str, np.ndarray]]:
    """The gradient method's starts on a site (one robot): the routed centre tour (both
    ways), the lawnmower and the random routes at ``START_SPEEDS`` times the reference speed,
    routed flights to each centre (rest to rest), and the plain library
    (:func:`~fieldwatch.methods.starts.start_library`) besides (ordered after the clear
    ones by :func:`~fieldwatch.methods.obstacles.order_starts`)."""
    from .starts import REFERENCE_SPEED, start_library

    t = np.asarray(t, dtype=float)
    rm = roadmap(problem)
    v_ref = REFERENCE_SPEED * problem.domain.size
    out: list[tuple[str, np.ndarray]] = [("stay", np.zeros((t.size, 2)))]
    centres = centre_points(problem)
    lengths, paths = rm.routes(np.vstack([problem.p0, [rm.free_point(q) for q in centres]]))
    for i in range(len(centres)):
        if not np.isfinite(lengths[0, i + 1]) or lengths[0, i + 1] == 0:
            continue
        r = RoutedLoop(problem.p0, np.asarray(paths[0][i + 1][-1:]),
                       via=np.array(paths[0][i + 1][1:-1]))
        out.append((f"route-line-{i}", _flight_controls(problem, t, r, v_ref, problem.u_max)))
    named = []
    tour = routed_loop(problem, rm, centres)
    if tour is not None:
        named += [("route-tour", tour), ("route-tour-reversed", reversed_loop(tour))]
    mower = lawnmower_route(problem, rm)
    if mower is not None:
        named.append(("route-lawnmower", mower))
    named += [(f"route-random-{k}", lp) for k, lp in
              enumerate(random_routes(problem, rm, RANDOM_LOOPS // 2, seed))]
    for name, lp in named:
        for f in START_SPEEDS:
            v = f * v_ref
            if problem.u_max is not None:
                v = min(v, 0.95 * problem.u_max)
            out.append((f"{name}-{f:g}v", _route_controls(problem, t, lp, v, problem.p0)))
    return out + start_library(problem, t, seed=seed)


def site_team_starts(problem: Problem, t: np.ndarray, seed: int = 0) -> list:
    """A team's starts on a site: every robot tours its own part's points
    (:func:`~fieldwatch.methods.starts.team_parts`, by k-means and by sectors) by routes
    from its own start, all at ``START_SPEEDS`` times the reference speed (capped by each
    robot's ``u_max``); every robot flies by route, rest to rest, to its part's weighted
    centroid (``flight``) and to its heaviest point (``flight-top``), as the plain library's
    flights; and the plain team library besides; shape (N + 1, m, 2) each."""
    from .starts import REFERENCE_SPEED, team_library, team_parts

    t = np.asarray(t, dtype=float)
    rm = roadmap(problem)
    v_ref = REFERENCE_SPEED * problem.domain.size
    limits = problem.speed_limits
    out = []
    for how in ("kmeans", "sectors"):
        parts = team_parts(problem, how)
        for kind in ("flight", "flight-top"):
            u = []
            for j, ((pts, w), q) in enumerate(zip(parts, problem.P0, strict=True)):
                w = np.maximum(w, 1e-300)
                goal = np.average(pts, axis=0, weights=w) if kind == "flight" else \
                    pts[int(np.argmax(w))]
                goal = rm.free_point(goal)
                lengths, paths = rm.routes(np.vstack([q, goal]))
                if not np.isfinite(lengths[0, 1]) or lengths[0, 1] == 0:
                    u.append(np.zeros((t.size, 2)))
                    continue
                r = RoutedLoop(q, goal[None], via=np.array(paths[0][1][1:-1]).reshape(-1, 2))
                cap = None if limits is None else float(limits[j])
                u.append(_flight_controls(problem, t, r, v_ref, cap))
            out.append((f"team-route-{how}-{kind}", np.stack(u, axis=1)))
        loops = [routed_loop(problem, rm, pts, start=q)
                 for (pts, _), q in zip(parts, problem.P0, strict=True)]
        if any(lp is None for lp in loops):
            continue
        for f in START_SPEEDS:
            u = []
            for j, lp in enumerate(loops):
                v = f * v_ref if limits is None else min(f * v_ref, 0.95 * float(limits[j]))
                u.append(_route_controls(problem, t, lp, v, problem.P0[j]))
            out.append((f"team-route-{how}-{f:g}v", np.stack(u, axis=1)))
    return out + team_library(problem, t, seed=seed)
