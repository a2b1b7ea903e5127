"""Obstacles and a polygon geofence in the solvers, and the check of a whole path.

Not in the paper. A site (:mod:`fieldwatch.model.site`) asks every robot's path to keep
``clearance`` from every obstacle and, with ``stay_in_domain``, to stay inside the geofence
polygon. The rectangle around the fence is held exactly as before (the gradient method's
B-spline box, the direct method's bounds); what the fence cuts off it and the obstacles are
*keep-out regions* with a least distance (:func:`fieldwatch.model.site.keep_out`), held by:

- the gradient method: an augmented Lagrangian (PHR), as the team's separation, on

  .. math:: c = (d^* + μ − d(q)) / ℓ \\le 0

  at the nodes and three points inside each step, ``d`` the signed distance to a region,
  ``d^*`` its least distance, ``μ = MARGIN`` times the domain's diagonal beyond it (so that
  the path's spline, between the samples and in its control points' hull, keeps ``d^*``),
  ``ℓ`` a length scale (:class:`SitePenalty`); the rounds go on until every sample keeps
  ``d^* + μ/2``;
- the direct method: ``d(q) ≥ d^* + μ'`` as CasADi constraints at every collocation point
  (:func:`casadi_margins`), with the wider ``μ' = DIRECT_MARGIN`` times the diagonal for the
  spline between them.

The check of a returned path (:func:`check_path`) is independent of both: on each step the
cubic Hermite spline through ``(t_k, p_k, u_k)`` is the Bézier curve of
``p_k, p_k + h u_k/3, p_{k+1} − h u_{k+1}/3, p_{k+1}``, which lies in the convex hull of
those four points, so a hull at distance ``≥ d^*`` from every region (shapely's exact
polygon distances; a circle's as the distance to its centre less the radius) proves the
whole step clear. The least clearance on a dense resampling (``CHECK_RESOLUTION``) is
reported beside it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

from ..model.problem import Problem
from ..model.site import KeepOut, keep_out, margins
from .paths import team_positions

#: the solvers aim this fraction of the domain's diagonal beyond each least distance
MARGIN = 1e-3
#: the direct method aims this fraction of the diagonal beyond (it holds the regions at the
#: collocation points only; between them the returned spline may come nearer, by about
#: h² |p''| / 8: 0.14 m on a 36 m test site with 54 intervals, where 1e-3 left it 0.106 short)
DIRECT_MARGIN = 1e-2
#: points per step (nodes included) at which the gradient method's penalty is applied
PENALTY_SAMPLES = 4
#: points per step at which the penalty rounds check the path
CHECK_SAMPLES = 16
#: the dense resampling of :func:`check_path` (seconds), at most CHECK_MAX_SAMPLES points
CHECK_RESOLUTION = 1e-3
CHECK_MAX_SAMPLES = 400_000
#: a hull's distance may fall short of the least distance by this fraction of the diagonal
CHECK_TOL = 1e-9


def active(problem: Problem) -> bool:
    """Whether the problem has keep-out regions (obstacles, or a fence with stay_in_domain)."""
    lay = problem.layout
    if lay is None:
        return False
    return bool(lay.obstacles) or (lay.polygon is not None and bool(problem.stay_in_domain))


def regions(problem: Problem, extra: float = 0.0) -> KeepOut:
    """The keep-out regions with their least distances, each raised by ``extra``."""
    ko = keep_out(problem.layout, problem.domain, bool(problem.stay_in_domain))
    return KeepOut(a=ko.a, b=ko.b, target=ko.target + extra, circles=ko.circles,
                   circle_target=ko.circle_target + extra)


def length_scale(problem: Problem) -> float:
    """``ℓ``: the clearance, at least 1 % of the domain's diagonal."""
    return max(problem.layout.clearance, 0.01 * problem.domain.size)


def step_points(p, u, dt: float, samples: int, xp=np):
    """Each robot's piecewise-quadratic path at ``samples`` points per step (nodes included):
    ``p, u`` of shape (N + 1, 2) or (N + 1, m, 2) -> (N·samples + 1, m, 2)."""
    if p.ndim == 2:
        p, u = p[:, None], u[:, None]
    return team_positions(p, u, dt, samples, xp=xp)


class SitePenalty:
    """The gradient method's augmented Lagrangian (PHR) on the keep-out regions.

    ``value(u, p, weight, shift)`` is ``weight Δ/4 Σ (max(c + shift, 0)² − shift²)`` over
    the constraints ``c`` at ``PENALTY_SAMPLES`` points per step (the separation's form,
    :class:`~fieldwatch.methods.gradient._TeamObjective`); :meth:`update` moves the
    shifts after a round (``shift ← max(c + shift, 0)``).
    """

    def __init__(self, problem: Problem, dt: float):
        self.problem = problem
        self.dt = dt
        mu = MARGIN * problem.domain.size
        self.aim = regions(problem, mu)  # d* + μ
        self.keep = regions(problem, 0.5 * mu)  # what the rounds ask of every sample
        self.ell = length_scale(problem)

    def constraints(self, p, u, xp=np):
        """``c = (d* + μ − d(q)) / ℓ``, flattened (samples × robots × regions)."""
        q = step_points(p, u, self.dt, PENALTY_SAMPLES, xp=xp)
        eps = (1e-9 * self.problem.domain.size) ** 2
        return (-margins(self.aim, q, xp=xp, eps=eps) / self.ell).reshape(-1)

    def size(self, N: int) -> int:
        return (PENALTY_SAMPLES * N + 1) * self.problem.m * self.aim.count

    def value(self, p, u, weight, shift, xp):
        c = self.constraints(p, u, xp)
        return weight * self.dt / 4.0 * xp.sum(xp.maximum(c + shift, 0.0) ** 2 - shift**2)

    def update(self, p, u, shift: np.ndarray) -> np.ndarray:
        return np.maximum(self.constraints(p, u) + shift, 0.0)

    def breach(self, p, u) -> float:
        """How far a sample (``CHECK_SAMPLES`` per step) comes inside ``d* + μ/2``, in ``ℓ``."""
        q = step_points(p, u, self.dt, CHECK_SAMPLES)
        return max(0.0, -float(np.min(margins(self.keep, q))) / self.ell)


def order_starts(problem: Problem, positions: list[np.ndarray], costs: np.ndarray) -> np.ndarray:
    """Indices of starts by cost, those whose nodes keep out of every region first."""
    ko = regions(problem)
    clear = np.array([float(np.min(margins(ko, p), initial=np.inf)) >= 0 for p in positions])
    key = np.where(np.isfinite(costs), costs, np.inf)
    order = np.lexsort((key, ~clear))
    return order[~np.isnan(costs[order])]


# --------------------------------------------------------------------------- direct


def casadi_margins(problem: Problem, q) -> list:
    """CasADi expressions ``d(q) − d* − μ`` (≥ 0 where allowed) for a point ``q`` (2×1)
    and every keep-out region: the polygons' signed distances by their edges, the sign
    by the crossing count (:func:`fieldwatch.model.site.margins` in CasADi)."""
    import casadi as ca

    ko = regions(problem, DIRECT_MARGIN * problem.domain.size)
    out = []
    for k in range(ko.target.size):
        d2, crossings = [], 0
        for a, b in zip(ko.a[k], ko.b[k], strict=True):
            ab = b - a
            L2 = float(ab @ ab)
            if L2 == 0:
                continue
            s = ca.fmin(ca.fmax(((q[0] - a[0]) * ab[0] + (q[1] - a[1]) * ab[1]) / L2, 0), 1)
            d2.append((q[0] - a[0] - s * ab[0]) ** 2 + (q[1] - a[1] - s * ab[1]) ** 2)
            if a[1] != b[1]:
                x_cross = a[0] + (q[1] - a[1]) * ab[0] / ab[1]
                straddle = (a[1] > q[1]) != (b[1] > q[1])  # one end above, one not
                crossings = crossings + ca.if_else(ca.logic_and(straddle, q[0] < x_cross), 1, 0)
        d = ca.sqrt(ca.mmin(ca.vertcat(*d2)) + 1e-18)
        inside = ca.fmod(crossings, 2) == 1
        out.append(ca.if_else(inside, -d, d) - ko.target[k])
    for c, target in zip(ko.circles, ko.circle_target, strict=True):
        out.append(ca.sqrt((q[0] - c[0]) ** 2 + (q[1] - c[1]) ** 2 + 1e-18) - c[2] - target)
    return out


# --------------------------------------------------------------------------- the check


def least_clearance(problem: Problem, path) -> dict[str, Any]:
    """The least distance of a path's dense resampling to each kind of region.

    ``path`` a :class:`~fieldwatch.model.trajectory.Trajectory`; resampled every
    ``CHECK_RESOLUTION`` s (at most ``CHECK_MAX_SAMPLES`` points). Returns
    ``least_clearance`` (to the obstacles, signed: < 0 inside one), ``least_fence_margin``
    (inside the geofence, with ``stay_in_domain``) and the ``resolution``.
    """
    lay = problem.layout
    K = int(min(CHECK_MAX_SAMPLES, np.ceil(problem.duration / CHECK_RESOLUTION) + 1))
    t = np.linspace(problem.t0, problem.tf, K)
    q = np.asarray(path.p(t)).reshape(K, -1, 2).reshape(-1, 2)
    out: dict[str, Any] = {"resolution": problem.duration / (K - 1)}
    if lay.obstacles:
        out["least_clearance"] = float(min(np.min(ob.distance(q)) for ob in lay.obstacles))
    if lay.polygon is not None and problem.stay_in_domain:
        fence = lay.fence(problem.domain)
        d = shapely.distance(fence.exterior, shapely.points(q))
        inside = shapely.contains_xy(fence, q[:, 0], q[:, 1])
        out["least_fence_margin"] = float(np.min(np.where(inside, d, -d)))
    return out


def hull_clearance(problem: Problem, t: np.ndarray, p: np.ndarray, u: np.ndarray) -> dict:
    """The least distance of each step's Bézier hull to the obstacles (less ``clearance``)
    and to the outside of the geofence: ``≥ 0`` proves the whole path clear.

    ``t`` (N,), ``p, u`` (N, 2) or (N, m, 2): the samples of the cubic Hermite spline.
    """
    lay = problem.layout
    h = np.diff(t)
    P = np.asarray(p, dtype=float).reshape(len(t), -1, 2)
    U = np.asarray(u, dtype=float).reshape(len(t), -1, 2)
    b1 = P[:-1] + (h[:, None, None] / 3.0) * U[:-1]
    b2 = P[1:] - (h[:, None, None] / 3.0) * U[1:]
    pts = np.stack([P[:-1], b1, b2, P[1:]], axis=2).reshape(-1, 4, 2)  # (steps·m, 4, 2)
    hulls = shapely.convex_hull(shapely.multipoints(pts))
    out: dict[str, float] = {}
    if lay.obstacles:
        worst = np.inf
        for ob in lay.obstacles:
            if ob.circle is not None:
                d = shapely.distance(hulls, shapely.points(ob.circle[:2])) - ob.circle[2]
            else:
                d = shapely.distance(hulls, ob.geometry)
            worst = min(worst, float(np.min(d)))
        out["hull_clearance_excess"] = worst - lay.clearance
    pieces = lay.outside_pieces(problem.domain, bool(problem.stay_in_domain))
    if pieces:
        out["hull_fence_margin"] = float(min(np.min(shapely.distance(hulls, g)) for g in pieces))
        fence = lay.fence(problem.domain).buffer(CHECK_TOL * problem.domain.size)
        out["hulls_outside_fence"] = int(np.sum(~shapely.covers(fence, hulls)))
    return out


def check_path(
    problem: Problem, t: np.ndarray, p: np.ndarray, u: np.ndarray, figures: dict,
    failures: list,
) -> None:
    """Record the site's figures of a returned path and a failure where it is not clear.

    ``figures`` gets ``clearance``, ``hull_clearance_excess`` and ``hull_fence_margin``
    (:func:`hull_clearance`: the proof), ``least_clearance``, ``least_fence_margin`` and
    ``clearance_resolution`` (:func:`least_clearance`); a failure when a hull comes nearer
    an obstacle than ``clearance`` or out of the fence (by more than ``CHECK_TOL`` of the
    diagonal).
    """
    from ..model.trajectory import path_from_samples

    if not active(problem):
        return
    lay = problem.layout
    tol = CHECK_TOL * problem.domain.size
    hull = hull_clearance(problem, t, p, u)
    dense = least_clearance(problem, path_from_samples(t, p, u))
    figures["clearance"] = lay.clearance
    figures.update(hull)
    figures["clearance_resolution"] = dense.pop("resolution")
    figures.update(dense)
    if hull.get("hull_clearance_excess", 0.0) < -tol:
        failures.append(
            f"the path comes within {lay.clearance + hull['hull_clearance_excess']:.6g} of an "
            f"obstacle (its spline's hull), nearer than the clearance {lay.clearance:g} "
            f"(least on a {figures['clearance_resolution']:.3g} s resampling: "
            f"{dense.get('least_clearance', np.nan):.6g})"
        )
    if hull.get("hulls_outside_fence", 0):
        failures.append(
            f"the path leaves the geofence on {hull['hulls_outside_fence']} steps (their "
            f"spline's hull; least margin inside on the resampling "
            f"{dense.get('least_fence_margin', np.nan):.6g})"
        )
