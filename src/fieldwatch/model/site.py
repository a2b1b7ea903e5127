"""A real site: a geofence polygon, obstacles (buildings, masts) and a clearance.

Not in the paper. The paper's domain ``Q`` is a rectangle; a site narrows it:

- the **geofence** ``F`` (``[domain] polygon``), a simple polygon inside the rectangle
  ``[x0, x1] × [y0, y1]`` (default: the rectangle itself). ``stay_in_domain`` keeps the
  robots inside it;
- **obstacles** (``[[obstacles]]``), polygons or circles the robots always keep out of,
  at least ``clearance`` away;
- the **monitored region**, the ``Q`` of Theorem 1 and of ``M = ∫_Q CᵀC dq``: the geofence,
  less the obstacles marked ``monitored = false``.

Geometry is shapely's (GEOS): validity, unions, distances and the constrained Delaunay
triangulation on which ``M`` is integrated (:func:`gram_on_region`). The solvers'
smooth distances (:func:`margins`) are written once, for NumPy and for JAX (``xp``), on
the polygons' edges and the circles' centres: the distance to an edge is exact and a
crossing count gives its sign.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Point, Polygon, box
from shapely.validation import explain_validity

from ..errors import invalid
from .inputs import as_array, as_float

#: vertices of the polygon that stands for a circle where shapely needs one (plots,
#: triangulation, routing); distances to a circle use its exact formula
CIRCLE_SEGMENTS = 64
#: Gauss points per direction of the collapsed (Duffy) rule on each triangle
TRIANGLE_ORDER = 8
#: triangles are split until no side is longer than this many σ_c (the rectangle's closed
#: form reproduced to 1e-14 relative with TRIANGLE_ORDER = 8; 4e-11 with 6)
TRIANGLE_SIDE = 1.0
#: ... nor than this fraction of the domain's diagonal (bounds the work for a tiny σ_c)
TRIANGLE_MIN_SIDE = 1.0 / 300


def _points(value: Any, param: str) -> np.ndarray:
    a = as_array(value, param)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 3:
        raise invalid(
            param, f"must be a list of at least 3 [x, y] vertices; got shape {a.shape}"
        )
    return a


def _polygon(vertices: np.ndarray, param: str) -> Polygon:
    """A valid simple polygon (shapely's validity: no self-intersection, non-zero area)."""
    poly = Polygon(vertices)
    if not poly.is_valid:
        raise invalid(param, f"is not a simple polygon: {explain_validity(poly)}")
    if not poly.area > 0:
        raise invalid(param, "has zero area")
    return shapely.normalize(poly)


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A region the robots keep out of: a polygon (``vertices``) or a circle.

    Parameters
    ----------
    vertices : array_like, shape (k, 2), optional
        A simple polygon (a building), ``k ≥ 3``.
    circle : array_like, shape (3,), optional
        ``[x, y, r]``: centre and radius ``r > 0`` (a mast, a tree).
    monitored : bool
        Whether the field over it is part of the monitored region ``Q`` (default
        true); ``false`` cuts it out of ``Q``.
    param : str
        How errors name it (``obstacles[k]``).
    """

    vertices: Any = None
    circle: Any = None
    monitored: bool = True
    param: str = "obstacle"
    geometry: Polygon = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if (self.vertices is None) == (self.circle is None):
            raise invalid(self.param, "needs exactly one of polygon or circle")
        if not isinstance(self.monitored, (bool, np.bool_)):
            raise invalid(f"{self.param}.monitored", f"must be true or false; got "
                          f"{self.monitored!r}")
        if self.vertices is not None:
            v = _points(self.vertices, f"{self.param}.polygon")
            object.__setattr__(self, "vertices", v)
            geom = _polygon(v, f"{self.param}.polygon")
        else:
            c = as_array(self.circle, f"{self.param}.circle")
            if c.shape != (3,):
                raise invalid(f"{self.param}.circle", f"must be [x, y, radius]; got {c.tolist()}")
            if not c[2] > 0:
                raise invalid(f"{self.param}.circle", f"radius must be > 0; got {c[2]!r}")
            object.__setattr__(self, "circle", c)
            geom = Point(c[:2]).buffer(c[2], quad_segs=CIRCLE_SEGMENTS // 4)
        object.__setattr__(self, "geometry", geom)

    @property
    def kind(self) -> str:
        return "polygon" if self.vertices is not None else "circle"

    def distance(self, q: np.ndarray) -> np.ndarray:
        """Signed distance of points ``q`` (..., 2) to it: < 0 inside (exact for circles)."""
        q = np.asarray(q, dtype=float)
        if self.circle is not None:
            return np.linalg.norm(q - self.circle[:2], axis=-1) - self.circle[2]
        flat = q.reshape(-1, 2)
        pts = shapely.points(flat)
        d = shapely.distance(self.geometry.exterior, pts)
        inside = shapely.contains_xy(self.geometry, flat[:, 0], flat[:, 1])
        return np.where(inside, -d, d).reshape(q.shape[:-1])


@dataclass(frozen=True, eq=False)
class SiteLayout:
    """A site's layout: geofence, obstacles and clearance of a problem (see the module's docstring).

    Parameters
    ----------
    polygon : array_like, shape (k, 2), optional
        The geofence's vertices; None: the rectangle.
    obstacles : sequence of Obstacle
    clearance : float
        Least distance ``≥ 0`` between a robot's path and every obstacle.
    """

    polygon: Any = None
    obstacles: tuple[Obstacle, ...] = ()
    clearance: float = 0.0

    def __post_init__(self) -> None:
        if self.polygon is not None:
            v = _points(self.polygon, "domain.polygon")
            _polygon(v, "domain.polygon")
            object.__setattr__(self, "polygon", v)
        obstacles = tuple(self.obstacles)
        for k, ob in enumerate(obstacles):
            if not isinstance(ob, Obstacle):
                raise invalid(f"obstacles[{k}]", f"must be an Obstacle; got {ob!r}")
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "clearance", as_float(self.clearance, "clearance",
                                                       nonneg=True))

    # ------------------------------------------------------------------ regions

    def fence(self, domain) -> Polygon:
        """The geofence as a shapely polygon (the rectangle without a polygon)."""
        if self.polygon is None:
            return box(domain.x[0], domain.y[0], domain.x[1], domain.y[1])
        return shapely.normalize(Polygon(self.polygon))

    def monitored_region(self, domain):
        """``Q``: the geofence less the obstacles with ``monitored = false``."""
        region = self.fence(domain)
        cut = [ob.geometry for ob in self.obstacles if not ob.monitored]
        return region.difference(shapely.union_all(cut)) if cut else region

    @property
    def changes_region(self) -> bool:
        """Whether ``Q`` differs from the rectangle (a polygon or an unmonitored obstacle)."""
        return self.polygon is not None or any(not ob.monitored for ob in self.obstacles)

    def keep_out(self, domain, stay_in_domain: bool) -> list[tuple[Polygon, float]]:
        """The polygons a path keeps out of, with their least distance: each polygon
        obstacle (``clearance``) and, with ``stay_in_domain`` and a geofence, the pieces of
        the rectangle outside it (0: the box itself is held by the solvers)."""
        out = [(ob.geometry, self.clearance) for ob in self.obstacles if ob.circle is None]
        out += [(g, 0.0) for g in self.outside_pieces(domain, stay_in_domain)]
        return out

    def outside_pieces(self, domain, stay_in_domain: bool) -> list[Polygon]:
        """The rectangle less the geofence, as polygons (empty without a polygon or
        without ``stay_in_domain``)."""
        if self.polygon is None or not stay_in_domain:
            return []
        rest = box(domain.x[0], domain.y[0], domain.x[1], domain.y[1]).difference(
            self.fence(domain)
        )
        return [g for g in getattr(rest, "geoms", [rest]) if g.area > 0]

    def circles(self) -> np.ndarray:
        """Circle obstacles, rows ``[x, y, r]``, shape (c, 3)."""
        rows = [ob.circle for ob in self.obstacles if ob.circle is not None]
        return np.array(rows, dtype=float).reshape(-1, 3)

    def free_space(self, domain, stay_in_domain: bool, margin: float = 0.0):
        """Where a robot may be: the geofence (with ``stay_in_domain``; else the plane's
        rectangle grown by its size) less every obstacle grown by ``clearance + margin``."""
        region = self.fence(domain)
        if not stay_in_domain:
            region = region.buffer(domain.size)
        grown = [ob.geometry.buffer(self.clearance + margin, quad_segs=16)
                 for ob in self.obstacles]
        free = region.difference(shapely.union_all(grown)) if grown else region
        return free.buffer(-margin) if stay_in_domain and margin > 0 else free

    # ------------------------------------------------------------------ validation

    def check(self, domain, P0: np.ndarray, stay_in_domain: bool) -> list[str]:
        """Raise for a site that cannot be (naming the key); return warnings.

        Errors: a geofence outside the rectangle, an obstacle that does not meet the
        geofence, a start outside the geofence, inside an obstacle or nearer to one than
        ``clearance``. Warnings: a basis centre inside an obstacle is for the caller.
        """
        rect = box(domain.x[0], domain.y[0], domain.x[1], domain.y[1])
        fence = self.fence(domain)
        tol = 1e-9 * domain.size
        if self.polygon is not None and not rect.buffer(tol).covers(fence):
            raise invalid(
                "domain.polygon",
                f"must lie inside the rectangle x in {list(domain.x)}, y in {list(domain.y)}; "
                f"its bounds are {[round(b, 6) for b in fence.bounds]}",
            )
        for ob in self.obstacles:
            if not ob.geometry.intersects(fence):
                raise invalid(ob.param, f"lies outside the domain ({ob.kind} with bounds "
                              f"{[round(b, 6) for b in ob.geometry.bounds]})")
        for j, q in enumerate(np.asarray(P0, dtype=float).reshape(-1, 2)):
            who = f"robot {j + 1} starts at" if len(P0) > 1 else "starts at"
            if self.polygon is not None and not fence.buffer(tol).covers(Point(q)):
                raise invalid("p0", f"must lie inside the geofence domain.polygon; {who} "
                              f"{q.tolist()}")
            for ob in self.obstacles:
                d = float(ob.distance(q))
                if d < 0:
                    raise invalid("p0", f"must not lie inside an obstacle; {who} {q.tolist()}, "
                                  f"inside {ob.param} ({ob.kind})")
                if d < self.clearance:
                    raise invalid("p0", f"{who} {q.tolist()}, {d:.6g} from {ob.param}: closer "
                                  f"than the clearance {self.clearance:g}")
        return []

    def warnings(self, domain, P0: np.ndarray, centres: np.ndarray,
                 stay_in_domain: bool) -> list[str]:
        """What is allowed but worth saying: basis centres inside obstacles (a robot cannot
        fly over them), centres a start cannot reach through the free space."""
        out = []
        for i, c in enumerate(np.asarray(centres, dtype=float)):
            for ob in self.obstacles:
                if float(ob.distance(c)) < 0:
                    out.append(f"basis centre {i} {c.tolist()} lies inside {ob.param} "
                               f"({ob.kind}): it is watched from outside")
                    break
        free = self.free_space(domain, stay_in_domain)
        parts = list(getattr(free, "geoms", [free]))
        if len(parts) > 1:
            for q in np.asarray(P0, dtype=float).reshape(-1, 2):
                home = [g for g in parts if g.buffer(1e-9 * domain.size).covers(Point(q))]
                if not home:
                    continue
                cut = [i for i, c in enumerate(centres)
                       if not home[0].buffer(self.clearance + 1e-9).covers(Point(c))
                       and free.distance(Point(c)) <= self.clearance + 1e-9]
                if cut:
                    out.append(f"constraints.clearance = {self.clearance:g} disconnects the "
                               f"start {q.tolist()} from basis centres {cut}")
        return out


# --------------------------------------------------------------------------- distances


@dataclass(frozen=True, eq=False)
class KeepOut:
    """The keep-out regions as arrays, for :func:`margins` (NumPy or JAX).

    Attributes
    ----------
    a, b : ndarray, shape (P, E, 2)
        Each polygon's edges (all rings), padded with zero-length edges at a vertex.
    target : ndarray, shape (P,)
        Least distance to each polygon.
    circles : ndarray, shape (C, 3)
        ``[x, y, r]`` of the circles.
    circle_target : ndarray, shape (C,)
    """

    a: np.ndarray
    b: np.ndarray
    target: np.ndarray
    circles: np.ndarray
    circle_target: np.ndarray

    @property
    def count(self) -> int:
        return self.target.size + self.circle_target.size


def keep_out(site: SiteLayout, domain, stay_in_domain: bool) -> KeepOut:
    """:class:`KeepOut` of a site: its polygons (obstacles, the outside of the geofence)
    and circles."""
    polys = site.keep_out(domain, stay_in_domain)
    edges = []
    for g, _ in polys:
        rings = [g.exterior, *g.interiors]
        segs = [np.column_stack([np.asarray(r.coords)[:-1], np.asarray(r.coords)[1:]])
                for r in rings]
        edges.append(np.vstack(segs).reshape(-1, 2, 2))
    E = max((e.shape[0] for e in edges), default=1)
    a = np.zeros((len(polys), E, 2))
    b = np.zeros((len(polys), E, 2))
    for k, e in enumerate(edges):
        pad = np.repeat(e[-1:, 1], E - e.shape[0], axis=0)  # zero-length edges at a vertex
        a[k] = np.vstack([e[:, 0], pad])
        b[k] = np.vstack([e[:, 1], pad])
    circles = site.circles()
    return KeepOut(
        a=a, b=b, target=np.array([t for _, t in polys], dtype=float).reshape(-1),
        circles=circles, circle_target=np.full(circles.shape[0], site.clearance),
    )


def margins(ko: KeepOut, q, xp=np, eps: float = 0.0):
    """Signed distance less the target to every keep-out region, ``≥ 0`` where allowed.

    ``q`` of shape (..., 2) gives shape (..., P + C): the polygons' first. The distance
    to a polygon is the least over its edges of the distance to the segment
    ``|q − a − clip(((q − a)·(b − a)) / |b − a|², 0, 1) (b − a)|``, negative inside (an odd
    number of edges crossed by the ray towards +x); a circle's is ``|q − c| − r``.
    ``eps`` (a length²) keeps the square roots differentiable where a distance is 0.
    """
    out = []
    if ko.target.size:
        a, b = xp.asarray(ko.a), xp.asarray(ko.b)
        qq = q[..., None, None, :]  # (..., 1, 1, 2) against (P, E, 2)
        ab = b - a
        L2 = xp.sum(ab**2, axis=-1)
        s = xp.clip(xp.sum((qq - a) * ab, axis=-1) / xp.where(L2 > 0, L2, 1.0), 0.0, 1.0)
        d2 = xp.sum((qq - a - s[..., None] * ab) ** 2, axis=-1)
        d = xp.sqrt(xp.min(d2, axis=-1) + eps)
        y, x = qq[..., 1], qq[..., 0]
        ay, by = a[..., 1], b[..., 1]
        straddle = (ay > y) != (by > y)
        dy = xp.where(by != ay, by - ay, 1.0)
        x_cross = a[..., 0] + (y - ay) * (b[..., 0] - a[..., 0]) / dy
        crossings = xp.sum(xp.where(straddle & (x < x_cross), 1, 0), axis=-1)
        inside = (crossings % 2) == 1
        out.append(xp.where(inside, -d, d) - xp.asarray(ko.target))
    if ko.circle_target.size:
        c = xp.asarray(ko.circles)
        d = xp.sqrt(xp.sum((q[..., None, :] - c[:, :2]) ** 2, axis=-1) + eps) - c[:, 2]
        out.append(d - xp.asarray(ko.circle_target))
    if not out:
        return xp.zeros(q.shape[:-1] + (0,))
    return xp.concatenate(out, axis=-1)


# --------------------------------------------------------------------------- quadrature


def _duffy_rule(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Points (barycentric ``(λ1, λ2)``) and weights of the collapsed Gauss rule on the
    reference triangle (area ½): ``(ξ, η) = (s, (1 − s) r)``, Jacobian ``1 − s``. Exact for
    polynomials of degree ``2·order − 2``."""
    x, w = np.polynomial.legendre.leggauss(order)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    S, Rr = np.meshgrid(x, x, indexing="ij")
    W = np.outer(w, w) * (1.0 - S)
    return np.column_stack([S.ravel(), ((1.0 - S) * Rr).ravel()]), W.ravel()


def triangles(region, max_side: float) -> np.ndarray:
    """A constrained Delaunay triangulation of ``region`` (holes kept out), each triangle
    split into four until no side exceeds ``max_side``: shape (T, 3, 2)."""
    tri = shapely.constrained_delaunay_triangles(region)
    T = np.array([np.asarray(g.exterior.coords)[:3] for g in tri.geoms])
    while True:
        side = np.max(np.linalg.norm(T - np.roll(T, 1, axis=1), axis=-1), axis=1)
        big = side > max_side
        if not big.any():
            return T
        t = T[big]
        m01, m12, m20 = 0.5 * (t[:, 0] + t[:, 1]), 0.5 * (t[:, 1] + t[:, 2]), 0.5 * (t[:, 2]
                                                                                   + t[:, 0])
        split = np.concatenate([
            np.stack([t[:, 0], m01, m20], 1), np.stack([m01, t[:, 1], m12], 1),
            np.stack([m20, m12, t[:, 2]], 1), np.stack([m01, m12, m20], 1),
        ])
        T = np.concatenate([T[~big], split])


def gram_on_region(
    C: Callable[[np.ndarray], np.ndarray],
    region,
    max_side: float,
    order: int = TRIANGLE_ORDER,
) -> np.ndarray:
    """``M = ∫_Q C(q)ᵀ C(q) dq`` (Theorem 1) over a polygon with holes, shape (n, n).

    Quadrature on a triangulation of ``Q`` (:func:`triangles`, sides ≤ ``max_side``): on
    each triangle ``(v0, v1, v2)`` the collapsed Gauss rule of :func:`_duffy_rule`,
    ``q = v0 + λ1 (v1 − v0) + λ2 (v2 − v0)``, weights times twice its area.
    """
    T = triangles(region, max_side)
    lam, w = _duffy_rule(order)
    e1, e2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    area2 = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])  # twice the area
    q = T[:, None, 0] + lam[None, :, :1] * e1[:, None] + lam[None, :, 1:] * e2[:, None]
    W = area2[:, None] * w[None, :]
    M = np.zeros((C(q[:1, :1]).shape[-1],) * 2)
    for k in range(0, T.shape[0], 2048):  # C at (chunk, points, n), not all at once
        Cq = C(q[k : k + 2048])
        M += np.einsum("tp,tpi,tpj->ij", W[k : k + 2048], Cq, Cq)
    return 0.5 * (M + M.T)
