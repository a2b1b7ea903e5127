"""Waypoints from a planned path: thinned to a tolerance, with a speed for each leg.

A robot's autopilot flies straight legs between waypoints. :func:`thin` picks the
waypoints among dense samples of the planned path ``p(t)`` so that the flown polyline
stays within a tolerance ``T`` of the plan, and :func:`leg_speeds` gives each leg the
speed (and, where needed, a hold) that brings the robot to each waypoint at its planned
time, within a reported error.

Both are measured on a dense resampling ``P_k = p(τ_k)`` of the plan. The test that
thins is in space and time: on the leg from waypoint ``i`` to ``j``, flown at constant
speed, the robot is at ``P_i + (τ − τ_i)/(τ_j − τ_i) (P_j − P_i)`` at time ``τ``, and
every dense sample between must be within ``T`` of where the robot is at its time
(:func:`sync_deviation`; a robot that dashes and then parks keeps a waypoint where it
stops). That bounds the distance in space too: the flown polyline's Hausdorff distance
from the planned one (:func:`piece_deviation`, reported as the deviation) is at most the
synchronous one. All functions are pure, on arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...errors import invalid


@dataclass(frozen=True, eq=False)
class Waypoints:
    """One robot's waypoints, with the leg speeds that fly them on time.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Planned time of each waypoint.
    p : ndarray, shape (K, 2)
        Waypoints (local x, y).
    speed : ndarray, shape (K - 1,)
        Speed over leg k, from waypoint k to k + 1 (m/s, a multiple of ``speed_step``
        but on the last leg).
    hold : ndarray, shape (K - 1,)
        Seconds to wait at waypoint k before leg k (a slow leg, a robot nearly parked).
    arrival : ndarray, shape (K,)
        When the robot reaches each waypoint flying ``hold`` and ``speed``.
    deviation : float
        Largest distance between the flown polyline and the planned one (the dense
        samples'), in space: their Hausdorff distance leg by leg, ``<= tolerance``.
    sync_deviation : float
        Largest distance between where the robot is, flying each leg at constant
        speed, and where the plan has it at the same time, ``<= tolerance``.
    tolerance : float
    time_error : float
        ``max |arrival - t|``: how far from its planned time a waypoint is reached.
    index : ndarray of int, shape (K,)
        Position of each waypoint among the dense samples.
    """

    t: np.ndarray
    p: np.ndarray
    speed: np.ndarray
    hold: np.ndarray
    arrival: np.ndarray
    deviation: float
    tolerance: float
    time_error: float
    index: np.ndarray
    sync_deviation: float = 0.0

    @property
    def count(self) -> int:
        return int(self.t.size)


def _segment_distances(P: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each row of ``P`` (k, 2) to the segment ``[a, b]``."""
    d = b - a
    L2 = float(d @ d)
    if L2 == 0.0:
        return np.hypot(*(P - a).T)
    s = np.clip(((P - a) @ d) / L2, 0.0, 1.0)
    return np.hypot(*(P - a - s[:, None] * d).T)


def piece_deviation(P: np.ndarray, i: int, j: int) -> float:
    """Hausdorff distance between the leg ``[P_i, P_j]`` and the polyline ``P_i … P_j``.

    It is the largest distance of the samples ``P_i … P_j`` from the segment: a
    point of the polyline is no farther from the (convex) segment than the farther
    end of its piece; and every point of the segment, at ``s`` along it, is as far
    from its line as some point of the polyline that projects to ``s`` (the polyline
    runs from one end of the segment to the other), which is within the largest of
    the samples' distances from the line.
    """
    return float(np.max(_segment_distances(P[i : j + 1], P[i], P[j])))


def sync_deviation(t: np.ndarray, P: np.ndarray, i: int, j: int) -> float:
    """Largest ``|P_k − (P_i + (t_k − t_i)/(t_j − t_i)(P_j − P_i))|`` over ``i <= k <= j``.

    The distance, at each sample's time, between the plan and a robot flying the leg
    ``[P_i, P_j]`` at constant speed. Between two samples both move linearly (the
    dense polyline, flown sample to sample), so their distance is convex in time and
    the samples' largest is the largest at any time.
    """
    s = (t[i : j + 1] - t[i]) / (t[j] - t[i])
    flown = P[i] + s[:, None] * (P[j] - P[i])
    return float(np.max(np.hypot(*(P[i : j + 1] - flown).T)))


def thin(t: np.ndarray, P: np.ndarray, tolerance: float) -> tuple[np.ndarray, float]:
    """Waypoints among dense samples so that the flown legs stay within ``T`` of the plan.

    Greedy, leg by leg: from a waypoint ``i``, the next is the farthest sample ``j``
    found whose leg's :func:`sync_deviation` is within the tolerance (``j − i``
    doubled until a leg fails, then bisected between the last leg that passed and
    the first that failed). Every leg kept has passed the test, and a leg of two
    adjacent samples passes any tolerance, so the result is always within ``T``; on
    a circle of radius r flown at constant speed it needs about
    ``π / arccos(1 − T/r)`` legs, the fewest chords of sagitta ``T``.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Times of the dense samples, strictly increasing.
    P : ndarray, shape (N, 2)
        Dense samples of the planned path (N >= 2).
    tolerance : float
        ``T > 0``.

    Returns
    -------
    index : ndarray of int, shape (K,)
        The waypoints' positions in ``P`` (first 0, last N - 1).
    deviation : float
        The largest leg's :func:`sync_deviation`, ``<= T``.
    """
    t = np.asarray(t, dtype=float)
    P = np.asarray(P, dtype=float)
    if P.ndim != 2 or P.shape[1] != 2 or P.shape[0] < 2:
        raise invalid("P", f"must have shape (N >= 2, 2); got {P.shape}")
    if t.shape != (P.shape[0],) or not np.all(np.diff(t) > 0):
        raise invalid("t", f"must be strictly increasing, shape ({P.shape[0]},); got {t.shape}")
    if not (np.isfinite(tolerance) and tolerance > 0):
        raise invalid("tolerance", f"must be a positive number (metres); got {tolerance!r}")
    last = P.shape[0] - 1
    keep, worst, i = [0], 0.0, 0
    while i < last:
        good, good_dev, step = i + 1, 0.0, 1
        bad = None
        while bad is None:  # double the leg until it fails or reaches the end
            j = min(i + 2 * step, last)
            dev = sync_deviation(t, P, i, j)
            if dev > tolerance:
                bad = j
            else:
                good, good_dev = j, dev
                if j == last:
                    break
            step *= 2
        while bad is not None and bad - good > 1:  # bisect between good and bad
            j = (good + bad) // 2
            dev = sync_deviation(t, P, i, j)
            if dev > tolerance:
                bad = j
            else:
                good, good_dev = j, dev
        keep.append(good)
        worst = max(worst, good_dev)
        i = good
    return np.array(keep), worst


def leg_speeds(
    t: np.ndarray, p: np.ndarray, speed_step: float = 0.01, max_error: float = 0.01
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speeds (multiples of ``speed_step``) and holds that reach each waypoint on time.

    Leg k needs ``v = L_k / D_k``, where ``D_k = t_{k+1} − d_k`` is the time left from
    the actual departure ``d_k`` (a rounding's delay is taken back on the next leg, so
    errors do not accumulate). It is flown at ``v`` rounded to the nearest multiple of
    ``speed_step`` if that reaches the waypoint within ``max_error`` of its time;
    otherwise (a slow leg, where a step is a large share of the speed) at ``v`` rounded
    up, after a hold of ``D_k − L_k / v`` at its start, which reaches it on time. The
    last leg's speed is exact, so that the last waypoint (a lap's end, where the next
    lap starts) is reached on time and a looped lap does not drift. So every waypoint
    is reached within ``max_error`` of its planned time.

    Parameters
    ----------
    t : ndarray, shape (K,)
        Planned times of the waypoints, increasing.
    p : ndarray, shape (K, 2)
    speed_step : float
        Resolution of the speeds written (m/s); 0 writes the exact ``L_k / D_k``.
    max_error : float
        Largest error of a waypoint's time that a rounded speed may make (s, >= 0).

    Returns
    -------
    speed, hold : ndarray, shape (K - 1,)
    arrival : ndarray, shape (K,)
        When each waypoint is reached.
    """
    t = np.asarray(t, dtype=float)
    L = np.hypot(*np.diff(np.asarray(p, dtype=float), axis=0).T)
    K = t.size
    speed, hold, arrival = np.zeros(K - 1), np.zeros(K - 1), np.empty(K)
    arrival[0] = t[0]
    for k in range(K - 1):
        D = t[k + 1] - arrival[k]  # > 0: every arrival is within max_error, far below a leg
        if L[k] == 0.0:
            hold[k], speed[k] = D, 0.0
            arrival[k + 1] = t[k + 1]
            continue
        v = L[k] / D
        if speed_step > 0 and k < K - 2:  # the last leg exact: the end (a lap's) on time
            near = round(max(round(v / speed_step), 1) * speed_step, 9)
            if abs(L[k] / near - D) <= max_error:
                v = near
            else:
                v = round(math.ceil(v / speed_step) * speed_step, 9)
                hold[k] = max(D - L[k] / v, 0.0)
        speed[k] = v
        arrival[k + 1] = arrival[k] + hold[k] + L[k] / v
    return speed, hold, arrival


def waypoints(
    t: np.ndarray,
    P: np.ndarray,
    tolerance: float,
    speed_step: float = 0.01,
    max_error: float = 0.01,
) -> Waypoints:
    """:func:`thin` the dense samples ``(t, P)``, then :func:`leg_speeds` the waypoints.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Times of the dense samples, increasing.
    P : ndarray, shape (N, 2)
        The planned path at ``t``.
    tolerance : float
        Largest distance of the flown polyline from the plan (metres, > 0).
    speed_step : float
        Resolution of the leg speeds (m/s, >= 0).
    max_error : float
        Largest error of a waypoint's time (s) that rounding a speed may make.
    """
    if not (np.isfinite(speed_step) and speed_step >= 0):
        raise invalid("speed_step", f"must be a number >= 0 (m/s); got {speed_step!r}")
    t = np.asarray(t, dtype=float)
    P = np.asarray(P, dtype=float)
    idx, sync = thin(t, P, tolerance)
    dev = max(piece_deviation(P, i, j) for i, j in zip(idx[:-1], idx[1:], strict=True))
    tw, pw = t[idx], P[idx]
    speed, hold, arrival = leg_speeds(tw, pw, speed_step, max_error)
    return Waypoints(
        t=tw,
        p=pw,
        speed=speed,
        hold=hold,
        arrival=arrival,
        deviation=dev,
        tolerance=float(tolerance),
        time_error=float(np.max(np.abs(arrival - tw))),
        index=idx,
        sync_deviation=sync,
    )
