"""What every export format writes: a run's waypoints, its loop, its fence, on the map.

:func:`build_plan` reads a solved run (:func:`fieldwatch.app.runs.load_run`), resamples
each robot's planned path densely, thins it to waypoints
(:func:`~fieldwatch.app.export.waypoints.waypoints`) and gathers what the formats share:
the site (origin, CRS), the flight altitude, the geofence and obstacles, and for a
periodic run (``[horizon] kind = "periodic"``: the run holds one lap) the period and
the number of laps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...errors import InputError, invalid
from ..geo import Site
from ..runs import Run
from .waypoints import Waypoints, waypoints

#: default largest distance of the flown polyline from the plan (metres)
DEFAULT_TOLERANCE = 0.1
#: default flight height above the site's ground (metres; missions' relative altitude)
DEFAULT_ALTITUDE = 10.0
#: dense samples are at most this fraction of the tolerance apart along the path
DENSE_STEP = 0.25
#: a dense resampling holds at most this many samples per robot
DENSE_MAX = 2_000_000


@dataclass(frozen=True, eq=False)
class Plan:
    """A run ready to be written in any format.

    Attributes
    ----------
    run : Run
    robots : list of Waypoints
        One per robot (a team's in robot order).
    site : Site or None
        Where the plane lies on Earth; None if neither the scenario nor ``--origin``
        placed it (formats in the local frame only).
    altitude : float
        Flight height above the site's ground (metres).
    tolerance : float
    period : float or None
        A periodic run's lap period (its waypoints are one lap); None otherwise.
    laps : int
        Laps to fly (1 for a finite horizon).
    dense : list of ndarray
        Each robot's dense samples ``(t, x, y)``, shape (N, 3), for checks.
    """

    run: Run
    robots: list[Waypoints]
    site: Site | None
    altitude: float
    tolerance: float
    period: float | None = None
    laps: int = 1
    dense: list[np.ndarray] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.run.name

    @property
    def t0(self) -> float:
        return float(self.run.problem.t0)

    @property
    def periodic(self) -> bool:
        return self.period is not None

    @property
    def deviation(self) -> float:
        """Largest distance of any robot's flown polyline from its plan."""
        return max(w.deviation for w in self.robots)

    @property
    def sync_deviation(self) -> float:
        """Largest distance, at any time, between a robot flying its legs and the plan."""
        return max(w.sync_deviation for w in self.robots)

    @property
    def time_error(self) -> float:
        """Largest error of any waypoint's time over the flown laps."""
        return max(w.time_error for w in self.robots)

    def need_site(self, fmt: str) -> Site:
        """The site, or the one-line error of a format that needs an origin."""
        if self.site is None:
            raise invalid(
                "--origin",
                f"is needed: format {fmt!r} writes latitudes and longitudes and the run's "
                f"scenario {self.name!r} has no [site] origin; give --origin LAT,LON",
            )
        return self.site

    def to_wgs84(self, xy: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(lat, lon)`` of local points (:meth:`Site.to_wgs84`)."""
        return self.need_site("this").to_wgs84(np.asarray(xy, dtype=float).reshape(-1, 2))

    def fence(self) -> np.ndarray:
        """The geofence's vertices (local), counter-clockwise, not closed: the scenario's
        ``[domain] polygon`` if it has one, else the domain rectangle."""
        pr = self.run.problem
        layout = getattr(pr, "layout", None)
        poly = getattr(layout, "polygon", None)
        if poly is not None:
            v = np.asarray(poly, dtype=float)
        else:
            (x0, x1), (y0, y1) = pr.domain.x, pr.domain.y
            v = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)
        return v if _signed_area(v) > 0 else v[::-1]

    def obstacles(self) -> list[dict[str, Any]]:
        """The scenario's obstacles: ``{"polygon": (k, 2)}`` or ``{"circle": (x, y, r)}``,
        each with ``monitored``; empty without ``[[obstacles]]``."""
        layout = getattr(self.run.problem, "layout", None)
        out = []
        for ob in getattr(layout, "obstacles", ()) or ():
            item: dict[str, Any] = {"monitored": bool(getattr(ob, "monitored", True))}
            if getattr(ob, "circle", None) is not None:
                item["circle"] = tuple(float(c) for c in ob.circle)
            else:
                v = np.asarray(ob.vertices, dtype=float)
                item["polygon"] = v if _signed_area(v) > 0 else v[::-1]
            out.append(item)
        return out


def _signed_area(v: np.ndarray) -> float:
    """Shoelace area: > 0 for a counter-clockwise polygon."""
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def dense_times(t: np.ndarray, p: np.ndarray, u: np.ndarray, step: float) -> np.ndarray:
    """The samples' times with each interval cut so that the path moves at most ``step``.

    The path's length over ``[t_i, t_{i+1}]`` is estimated as 1.5 times the larger of
    ``Δt · max(|u_i|, |u_{i+1}|)`` and the chord ``|Δp|`` (the margin covers a cubic
    Hermite piece's speed between its ends), and the interval is cut into pieces of
    at most ``step`` of that length: the dense polyline then stays within about
    ``step / 2`` of the spline, and the deviation measured on it is the deviation
    from the plan to that accuracy.

    Parameters
    ----------
    t : ndarray, shape (N,)
    p, u : ndarray, shape (N, 2) (a team's: (N, m, 2), the fastest robot counts)
    step : float
    """
    dt = np.diff(t)
    speed = np.linalg.norm(u, axis=-1)
    if speed.ndim > 1:
        speed = speed.max(axis=1)
    chord = np.linalg.norm(np.diff(p, axis=0), axis=-1)
    if chord.ndim > 1:
        chord = chord.max(axis=1)
    length = 1.5 * np.maximum(np.maximum(speed[:-1], speed[1:]) * dt, chord)
    cuts = np.maximum(1, np.ceil(length / step)).astype(int)
    total = int(cuts.sum()) + 1
    if total > DENSE_MAX:
        raise invalid(
            "--tolerance",
            f"is too fine for this run: {total} dense samples would be needed (at most "
            f"{DENSE_MAX}); give a larger tolerance",
        )
    piece = np.repeat(np.arange(dt.size), cuts)  # the interval of each dense sample
    first = np.repeat(np.cumsum(cuts) - cuts, cuts)
    frac = (np.arange(piece.size) - first) / np.repeat(cuts, cuts)  # k / cuts, k < cuts
    return np.concatenate([t[piece] + frac * dt[piece], t[-1:]])


def run_period(run: Run) -> float | None:
    """A periodic run's lap period (``diagnostics["periodic"]["period"]``), else None."""
    if run.scenario.periodic is None:
        return None
    info = run.solution.diagnostics.get("periodic") or {}
    period = info.get("period") if isinstance(info, dict) else None
    t = run.solution.t
    if period is None:
        period = float(t[-1] - t[0])
    return float(period)


def build_plan(
    run: Run,
    *,
    site: Site | None = None,
    tolerance: float | None = None,
    altitude: float | None = None,
    laps: int | None = None,
    speed_step: float = 0.01,
) -> Plan:
    """Waypoints, loop, fence and site of a solved run.

    Parameters
    ----------
    run : Run
    site : Site, optional
        Overrides the scenario's ``[site]`` (``--origin``).
    tolerance : float, optional
        Largest distance of the flown polyline from the plan, metres (default
        ``DEFAULT_TOLERANCE``).
    altitude : float, optional
        Flight height above the ground, metres (default ``DEFAULT_ALTITUDE``).
    laps : int, optional
        A periodic run's laps to fly; default: enough to cover the scenario's horizon,
        ``ceil((tf − t0) / T)``. Refused for a finite horizon other than 1.
    speed_step : float
        Resolution of the leg speeds (m/s).

    Raises
    ------
    InputError
        A tolerance ``<= 0``, a bad altitude or lap count, a periodic run whose lap
        does not close within the tolerance.
    """
    tol = DEFAULT_TOLERANCE if tolerance is None else tolerance
    if (
        isinstance(tol, bool)
        or not isinstance(tol, (int, float))
        or not (math.isfinite(tol) and tol > 0)
    ):
        raise invalid("--tolerance", f"must be a positive number of metres; got {tol!r}")
    alt = DEFAULT_ALTITUDE if altitude is None else altitude
    if isinstance(alt, bool) or not isinstance(alt, (int, float)) or not math.isfinite(alt):
        raise invalid("--altitude", f"must be a finite number of metres; got {alt!r}")
    period = run_period(run)
    if period is None:
        if laps not in (None, 1):
            raise invalid("--laps", f"applies only to a periodic run; got {laps!r}")
        n_laps = 1
    else:
        if laps is None:
            pr = run.problem
            n_laps = max(1, math.ceil((pr.tf - pr.t0) / period - 1e-9))
        elif isinstance(laps, bool) or not isinstance(laps, int) or laps < 1:
            raise invalid("--laps", f"must be a whole number >= 1; got {laps!r}")
        else:
            n_laps = laps
    sol = run.solution
    if site is None:
        site = run.scenario.site
    tau = dense_times(sol.t, sol.p, sol.u, DENSE_STEP * tol)
    P = np.asarray(run.position(tau))
    P = P.reshape(tau.size, -1, 2)
    # the samples themselves, not the spline's rounding of them
    at = np.searchsorted(tau, sol.t)
    P[at] = np.asarray(sol.p).reshape(sol.t.size, -1, 2)
    robots, dense = [], []
    for j in range(P.shape[1]):
        Pj = P[:, j, :]
        if period is not None:
            gap = float(np.hypot(*(Pj[-1] - Pj[0])))
            if gap > tol:
                raise InputError(
                    f"run {run.source!r}: its periodic lap does not close ({gap:.3g} m between "
                    f"its ends, more than the tolerance {tol:g} m); it cannot be looped",
                    param="run_dir",
                )
        robots.append(waypoints(tau, Pj, tol, speed_step))
        dense.append(np.column_stack([tau, Pj]))
    return Plan(
        run=run,
        robots=robots,
        site=site,
        altitude=float(alt),
        tolerance=float(tol),
        period=period,
        laps=n_laps,
        dense=dense,
    )


def yaw(w: Waypoints) -> np.ndarray:
    """Heading of each waypoint (radians from east, counter-clockwise): toward the next
    waypoint, the last one keeping the last leg's."""
    d = np.diff(w.p, axis=0)
    if d.shape[0] == 0:
        return np.zeros(w.count)
    ang = np.arctan2(d[:, 1], d[:, 0])
    return np.concatenate([ang, ang[-1:]])


def sec_nanosec(t: float) -> tuple[int, int]:
    """``t`` seconds as ROS's ``(sec, nanosec)``, ``0 <= nanosec < 1e9``."""
    sec = math.floor(t)
    nsec = int(round((t - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return int(sec), nsec
