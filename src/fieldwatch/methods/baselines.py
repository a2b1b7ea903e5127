"""Baseline patrols: simple trajectories for any scenario, costed by the same evaluator.

Each baseline builds one trajectory for a problem and returns it as a
:class:`~fieldwatch.methods.result.Solution` whose cost is the evaluator's
(:func:`fieldwatch.model.judge.evaluate`, at its default accuracy):

========================  ==================================================================
``stay``                  the robot never moves from ``p0``
``best-spot``             fly straight to one spot (rest to rest) and stay; spot and flight
                          duration searched
``loop``                  a closed loop through the basis centres (shortest order) at the
                          constant speed that minimises J
``lawnmower``             a boustrophedon sweep of the domain at the best constant speed
``greedy``                feedback that lowers the rate of ``tr(MΣ)`` fastest, priced by the
                          control effort (:func:`greedy`)
``random-loops``          random search over closed loops (seeded), in the spirit of Lan &
                          Schwager's sampling-based periodic planners
========================  ==================================================================

How the searches stay cheap. The evaluator integrates eq. (6) adaptively to
``rtol = 1e-11``, which costs 0.5–2 s per path on cases A and B and up to
minutes on case C (tf = 200, K = 30); a search of hundreds of candidates
cannot afford it. Candidates are instead **screened** in batches by
:func:`screen_costs`: the discrete Kalman covariance of readings averaged
over equal steps, a Strang splitting of the Riccati equation (6) that is
second order in the step and positive definite for any step (the prediction
is the exact flow of ``Σ̇ = AΣ + ΣAᵀ + Q``, the update the exact flow of
``Σ̇ = −ΣCᵀR⁻¹CΣ`` with ``C`` frozen; :class:`fieldwatch.model.discrete.Stepper`). A
first ranking of many candidates uses a coarse grid, the local refinement a fine
one (:func:`screen_steps`; about 1e-5 relative on cases A and B, 1e-4–1e-3 on
case C), and only the winner is **re-costed** by the evaluator: that is the reported cost. Every
search screens a fixed number of candidates on a grid of bounded size, so
each baseline's run time is bounded.

Paths the robot flies are C¹ cubic Hermite splines through samples
``(t_k, p_k, u_k)`` (:func:`fieldwatch.model.trajectory.path_from_samples`), so the
returned samples define the evaluated trajectory exactly. Polygons are
sampled on a regular grid plus a pair of knots either side of each corner,
a tenth of the grid spacing away, where the path turns on a short cubic.
Speed limits (``u_max``) cap every speed searched; ``stay_in_domain`` clips
loop vertices into the domain. The problems' own costs are used unchanged.
Every baseline takes ``rtol``, the evaluator's tolerance for the reported
cost (default: the evaluator's own default), and ``deadline``, a
``time.perf_counter()`` value past which its screening and its re-costing
stop (:class:`~fieldwatch.budget.OutOfTimeError`): the steps of the screening
grid grow with the filter's rate (up to 20,000 for a stiff problem), so its
run time is bounded but not small.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..budget import OutOfTimeError
from ..errors import InputError
from ..model.discrete import Stepper
from ..model.judge import evaluate
from ..model.problem import Problem
from ..model.riccati import Evaluation
from ..model.team import least_separation
from ..model.trajectory import Trajectory, path_from_samples
from .contract import Status, require_one_robot
from .result import Solution
from .starts import flight
from .tours import distances, nearest, shortest_tour
from .verify import Stopwatch

# --------------------------------------------------------------------------- screening


def screen_steps(problem: Problem, distance: float = 0.0, *, fine: bool = True) -> int:
    """Steps of the screening grid (between 2000 and 20000).

    Enough that ``h · ρ <= 1/4`` (``fine``) or ``<= 1`` (coarse, for a first
    ranking of many candidates) for the filter's fastest rate
    ``ρ = ‖A‖ + K·sqrt(‖Q‖/R)`` (the closed-loop rate of a scalar filter
    reading one basis function at its centre; case C has ``ρ ≈ 22``; a team's
    ``K·sqrt(m ‖Q‖ ‖R⁻¹‖)``), and
    that a robot travelling ``distance`` in all moves at most ``σ_c / 4`` per
    step.
    """
    if problem.m == 1:
        reach = np.linalg.norm(problem.Q, 2) / problem.R
    else:  # m sensors: ‖Hᵀ R⁻¹ H‖ <= m K² ‖R⁻¹‖
        reach = problem.m * np.linalg.norm(problem.Q, 2) * np.linalg.norm(problem.R_inv, 2)
    rate = np.linalg.norm(problem.A, 2) + problem.basis.K * np.sqrt(reach)
    n = max(
        2000,
        int(np.ceil((4 if fine else 1) * rate * problem.duration)),
        int(np.ceil(4 * distance / problem.basis.sigma)),
    )
    return min(n, 20_000)


Positions = Callable[[np.ndarray], np.ndarray]


def screen_costs(
    problem: Problem,
    positions: Positions,
    energy: np.ndarray,
    N: int,
    chunk: int = 512,
    deadline: float | None = None,
) -> np.ndarray:
    """Approximate costs of a batch of paths on a uniform grid (discrete Kalman filter).

    With ``N`` equal steps ``h = (tf − t0)/N``, each step is a half prediction,
    the update by one reading averaged over the step at its midpoint, and a
    half prediction (Strang splitting of eq. (6), second order in ``h``)::

        Σ ← F Σ Fᵀ + Q_{h/2}                 F = e^{A h/2}   (exact, Van Loan)
        Σ ← Σ − Σcᵀ c Σ / (R/h + c Σ cᵀ)      c = C(p(t_k + h/2))
        Σ ← F Σ Fᵀ + Q_{h/2}

    ``∫ tr(MΣ) dt`` is the trapezoidal sum over the step ends.

    Parameters
    ----------
    problem : Problem
    positions : callable
        Times ``t`` of shape (K,) -> positions of the ``B`` paths, shape
        (B, K, 2) (a team's (B, K, m, 2)); called with the step midpoints
        ``t0 + (k + ½) h``, a chunk of steps at a time.
    energy : ndarray, shape (B,) (a team's (B, m))
        ``∫ ½‖u‖² dt`` of each path (of each robot; unweighted).
    N : int
        Steps (:func:`screen_steps`).
    chunk : int
        Steps whose positions are computed at once.
    deadline : float, optional
        ``time.perf_counter()`` value checked before each chunk.

    Returns
    -------
    ndarray, shape (B,)
        Approximate J (cost (4) or (5)); about ``1e-5`` relative on the paper's
        cases with the steps of :func:`screen_steps`, ``1e-4`` on case C.

    Raises
    ------
    OutOfTimeError
        ``deadline`` passed.
    """
    team = problem.m > 1
    energy = np.asarray(energy, dtype=float)
    energy = energy.reshape(-1, problem.m) if team else np.atleast_1d(energy)
    B, n, h = energy.shape[0], problem.n, problem.duration / N
    step = Stepper(problem, h)
    tm = _midpoints(problem, N)
    Sigma = np.broadcast_to(problem.Sigma0, (B, n, n)).copy()
    traces = np.empty((B, N + 1))
    traces[:, 0] = np.einsum("ij,bji->b", problem.M, Sigma)
    Sigma = step.half(Sigma)
    for start in range(0, N, chunk):
        _check(deadline, "screening")
        C = problem.C(positions(tm[start : start + chunk]))  # (B, K, n), a team's (B, K, m, n)
        for j in range(C.shape[1]):
            k = start + j
            Sigma = step.update_team(Sigma, C[:, j]) if team else step.update(Sigma, C[:, j])
            traces[:, k + 1] = step.trace_after_half(Sigma)
            if k < N - 1:
                Sigma = step.full(Sigma)
    return _total(problem, traces, h, energy)


#: the greedy rollouts check their deadline every this many steps
CHECK_EVERY = 256


def _check(deadline: float | None, what: str) -> None:
    """Raise :class:`OutOfTimeError` if ``deadline`` (``time.perf_counter()``) has passed."""
    if deadline is not None and time.perf_counter() > deadline:
        raise OutOfTimeError(f"the baseline's {what} stopped by the time limit")


def _total(problem: Problem, traces: np.ndarray, h: float, energy: np.ndarray) -> np.ndarray:
    """``w_u · energy`` (a team's ``Σ_j w_j energy_j``) plus ``∫ tr(MΣ)`` (trapezoid) or
    ``tr(MΣ(tf))``."""
    if problem.cost == "running":
        est = h * (traces.sum(axis=1) - 0.5 * (traces[:, 0] + traces[:, -1]))
    else:
        est = traces[:, -1]
    if problem.m > 1:
        return np.asarray(energy, dtype=float).reshape(-1, problem.m) @ problem.weights + est
    return problem.control_weight * np.asarray(energy, dtype=float) + est


def _midpoints(problem: Problem, N: int) -> np.ndarray:
    """Step midpoints of the uniform screening grid, shape (N,)."""
    h = problem.duration / N
    return problem.t0 + h * (np.arange(N) + 0.5)


# --------------------------------------------------------------------------- paths


def _samples(problem: Problem, distance: float = 0.0) -> np.ndarray:
    """Sample times of a baseline path: spacing at most ``duration/1000`` and ``σ_c/4`` of
    travel (at most 20001 samples), shape (K,)."""
    k = max(1001, int(np.ceil(4 * distance / problem.basis.sigma)) + 1)
    return np.linspace(problem.t0, problem.tf, min(k, 20001))


def flight_energy(distance: np.ndarray, duration: np.ndarray) -> np.ndarray:
    """``∫ ½‖u‖² dt`` of the cubic rest-to-rest flight: ``0.6 d² / T`` (1.2 × constant speed)."""
    return 0.6 * np.asarray(distance) ** 2 / np.asarray(duration)


def flight_positions(problem: Problem, q: np.ndarray, T: np.ndarray) -> Positions:
    """Screening positions of cubic flights to spots ``q`` (B, 2) in times ``T`` (B,)."""
    return _flights(problem, problem.p0, q, T)


def _flights(problem: Problem, start: np.ndarray, q: np.ndarray, T: np.ndarray) -> Positions:
    """:func:`flight_positions` from ``start`` (a team's robot's)."""
    q, T = np.atleast_2d(q), np.atleast_1d(T)

    def at(t: np.ndarray) -> np.ndarray:
        return flight(t - problem.t0, start, q, T)[0].swapaxes(0, 1)

    return at


def flight_path(problem: Problem, target: np.ndarray, duration: float) -> Trajectory:
    """Fly straight from ``p0`` to ``target`` in ``duration`` (cubic rest to rest), then stay.

    The flight's end is a knot, so the Hermite spline is the cubic exactly.

    Parameters
    ----------
    problem : Problem
    target : array_like, shape (2,)
    duration : float
        Flight time, ``> 0``; beyond ``tf − t0`` the robot is still flying at ``tf``.
    """
    t = _samples(problem)
    if duration < problem.duration:
        t = np.union1d(t, [problem.t0 + duration])
    return path_from_samples(t, *flight(t - problem.t0, problem.p0, target, duration))


@dataclass(frozen=True, eq=False)
class Loop:
    """A closed polygon entered straight from ``start``, as a function of arc length.

    Parameters
    ----------
    start : ndarray, shape (2,)
        Where the robot starts (``p0``).
    vertices : ndarray, shape (k, 2)
        The polygon, traversed ``vertices[0] → vertices[1] → … → vertices[0] → …``.
    """

    start: np.ndarray
    vertices: np.ndarray
    _seg: np.ndarray = field(init=False, repr=False)
    _cum: np.ndarray = field(init=False, repr=False)
    #: the corners, start first: ``_seg[i]`` runs from ``_pts[i]``
    _pts: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float).reshape(-1, 2)
        pts = np.vstack([self.start, v, v[:1]])  # the approach segment, then one lap
        seg = np.diff(pts, axis=0)
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "_seg", seg)
        object.__setattr__(self, "_cum", cum)
        object.__setattr__(self, "_pts", pts)

    @property
    def approach(self) -> float:
        """Length of the approach from ``start`` to ``vertices[0]``."""
        return float(self._cum[1])

    @property
    def perimeter(self) -> float:
        """Length of one lap."""
        return float(self._cum[-1] - self._cum[1])

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Point and unit tangent at arc lengths ``s >= 0``: shape (...) -> (..., 2), (..., 2)."""
        s = np.asarray(s, dtype=float)
        a, L = self.approach, self.perimeter
        s = np.where(s < a, s, a + np.mod(s - a, L)) if L > 0 else np.minimum(s, a)
        i = np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._seg) - 1)
        length = np.diff(self._cum)[i]
        safe = np.where(length > 0, length, 1.0)
        pos = self._pts[i] + ((s - self._cum[i]) / safe)[..., None] * self._seg[i]
        return pos, self._seg[i] / safe[..., None]

    def corners(self, s_max: float) -> np.ndarray:
        """Arc lengths in ``(0, s_max)`` at which the direction changes, shape (k,)."""
        a, L = self.approach, self.perimeter
        if L <= 0:
            return np.empty(0)
        lap = self._cum[1:-1] - a  # vertices within one lap, from vertices[0]
        laps = np.arange(int(np.ceil(max(s_max - a, 0.0) / L)) + 1)
        s = (a + laps[:, None] * L + lap[None, :]).ravel()
        if a == 0:
            s = s[s > 0]
        return s[(s > 0) & (s < s_max)]

    def positions(self, problem: Problem, speeds: np.ndarray) -> Positions:
        """Screening positions at constant ``speeds`` (B,): ``t`` (K,) -> (B, K, 2)."""
        speeds = np.atleast_1d(speeds)
        return lambda t: self.at(np.multiply.outer(speeds, t - problem.t0))[0]


def loop_path(problem: Problem, loop: Loop, speed: float) -> Trajectory:
    """The robot flies ``loop`` at constant ``speed`` from ``t0`` to ``tf``.

    The samples are a regular grid (:func:`_samples`) plus a pair of knots
    ``ε`` either side of every corner (``ε`` a tenth of the grid spacing), so
    that the Hermite spline is the polygon exactly except within ``ε`` of a
    corner, where it turns on a short cubic.
    """
    v = float(speed)
    grid = loop_knots(problem, loop, v)
    p, unit = loop.at(v * (grid - problem.t0))
    return path_from_samples(grid, p, v * unit)


def loop_knots(problem: Problem, loop: Loop, speed: float) -> np.ndarray:
    """Sample times of :func:`loop_path`: the regular grid and the knots round the corners."""
    v = float(speed)
    grid = _samples(problem, v * problem.duration)
    if v == 0:
        return grid
    tc = problem.t0 + loop.corners(v * problem.duration) / v
    eps = 0.1 * (grid[1] - grid[0])
    if tc.size > 1:
        eps = min(eps, 0.25 * float(np.min(np.diff(tc))))
    if tc.size:
        near = np.min(np.abs(grid[:, None] - tc[None, :]), axis=1) < 2 * eps
        near[[0, -1]] = False
        extra = np.concatenate([tc - eps, tc + eps])
        grid = np.union1d(grid[~near], extra[(extra > problem.t0) & (extra < problem.tf)])
    return grid


def centre_tour(points: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Order of ``points`` (shape (k, 2)) for the shortest closed tour, beginning at the point
    nearest ``start`` (:func:`~fieldwatch.methods.tours.shortest_tour`: every order for
    ``k <= 8``, nearest neighbour beyond). Shape (k,)."""
    return shortest_tour(distances(points), nearest(points, start), exhaustive_max=8, tie=1e-12)


def _both_ways(start: np.ndarray, vertices: np.ndarray) -> list[Loop]:
    """The loop through ``vertices`` in its order and reversed, both from ``vertices[0]``."""
    loops = [Loop(start, vertices)]
    if len(vertices) > 2:
        loops.append(Loop(start, np.vstack([vertices[:1], vertices[:0:-1]])))
    return loops


def centre_loops(problem: Problem) -> list[Loop]:
    """Loops through the basis centres in shortest order, both directions, from the centre
    nearest ``p0``.

    With one basis function the loop is a circle of radius ``σ_c`` around
    its centre (a 24-gon), so that a constant speed still has a meaning.
    """
    c = problem.basis.centres
    if len(c) == 1:
        a = 2 * np.pi * np.arange(24) / 24
        ring = c[0] + problem.basis.sigma * np.column_stack([np.cos(a), np.sin(a)])
        first = int(np.argmin(np.linalg.norm(ring - problem.p0, axis=1)))
        vertices = np.roll(ring, -first, axis=0)
    else:
        vertices = c[centre_tour(c, problem.p0)]
    return _both_ways(problem.p0, _clip(problem, vertices))


def lawnmower_loop(
    problem: Problem,
    spacing: float | None = None,
    *,
    box: np.ndarray | None = None,
    start: np.ndarray | None = None,
) -> Loop:
    """A boustrophedon over the domain and back along it, from the corner nearest ``p0``.

    Lanes run along x, about ``spacing`` apart (default ``2σ_c``, the width of
    one basis function's footprint), inset from the boundary by half the lane
    spacing. ``box`` (``[[x0, x1], [y0, y1]]``, default the domain) and
    ``start`` (default ``p0``) sweep a part of the domain from a team's robot.
    """
    (x0, x1), (y0, y1) = problem.domain.bounds if box is None else box
    start = problem.p0 if start is None else np.asarray(start, dtype=float)
    spacing = 2 * problem.basis.sigma if spacing is None else float(spacing)
    if not spacing > 0:
        raise InputError(f"spacing must be > 0; got {spacing!r}", param="spacing")
    lanes = max(1, int(round((y1 - y0) / spacing)))
    dy = (y1 - y0) / lanes
    inset = min(0.5 * dy, 0.25 * (x1 - x0))
    xa, xb = x0 + inset, x1 - inset
    pts = []
    for k, y in enumerate(y0 + dy * (np.arange(lanes) + 0.5)):
        row = [(xa, y), (xb, y)]
        pts.extend(row if k % 2 == 0 else row[::-1])
    pts = np.array(pts)
    mirrored = pts * [-1, 1] + [xa + xb, 0]
    pts = min(
        (pts, pts[::-1], mirrored, mirrored[::-1]),
        key=lambda q: float(np.linalg.norm(q[0] - start)),
    )
    return Loop(start, np.vstack([pts, pts[-2:0:-1]]))


def _clip(problem: Problem, vertices: np.ndarray) -> np.ndarray:
    if not problem.stay_in_domain:
        return vertices
    b = problem.domain.bounds
    return np.clip(vertices, b[:, 0], b[:, 1])


# --------------------------------------------------------------------------- searches


def speed_ceiling(problem: Problem, stay_cost: float) -> float:
    """Fastest constant speed worth trying: at ``v² = 2 J_stay / (w_u (tf − t0))`` the control
    energy alone costs as much as never moving; capped by ``u_max``."""
    return _ceiling(problem, stay_cost, problem.control_weight, problem.u_max)


def _ceiling(problem: Problem, stay_cost: float, weight: float, limit: float | None) -> float:
    """:func:`speed_ceiling` for a robot of control weight ``weight`` and speed limit ``limit``."""
    v = float(np.sqrt(2 * stay_cost / (weight * problem.duration)))
    return v if limit is None else min(v, float(limit))


def _stay_cost(problem: Problem, deadline: float | None = None) -> float:
    """Screened J of never moving (a team: every robot held at its start)."""
    team = problem.m > 1
    held = np.asarray(problem.P0) if team else problem.p0
    return float(screen_costs(
        problem, lambda t: np.broadcast_to(held, (1, t.size, *held.shape)),
        np.zeros((1, problem.m)) if team else [0.0], screen_steps(problem), deadline=deadline,
    )[0])  # fmt: skip


def _stack(positions: list[Positions]) -> Positions:
    return lambda t: np.concatenate([f(t) for f in positions], axis=0)


def _at_speeds(problem: Problem, loops: list[Loop], speeds: np.ndarray):
    """Screening positions and energies of every loop at every one of ``speeds`` (B,), loop by
    loop: ``t`` (K,) -> (len(loops) B, K, 2), and shape (len(loops) B,)."""
    energy = np.tile(0.5 * speeds**2 * problem.duration, len(loops))
    return _stack([lp.positions(problem, speeds) for lp in loops]), energy


#: ``screen(positions, energy, N)``: screened J of a batch of paths (:func:`screen_costs`, or
#: a team's with one robot's leg replaced)
Screen = Callable[[Positions, np.ndarray, int], np.ndarray]


@dataclass
class SpeedSearch:
    """Outcome of :func:`best_speed`.

    Attributes
    ----------
    loop : Loop
    speed : float
    screened_cost : float
        The screened J at ``speed``.
    grid : list of float
        The first, log-spaced speed grid.
    screened : list of list of float
        Its screened costs, one row per loop.
    """

    loop: Loop
    speed: float
    screened_cost: float
    grid: list[float]
    screened: list[list[float]]


def best_speed(
    problem: Problem,
    loops: list[Loop],
    *,
    speeds: int = 16,
    rounds: int = 4,
    stay_cost: float | None = None,
    deadline: float | None = None,
) -> SpeedSearch:
    """The constant speed (and loop, of several) that minimises J: a 1-D search.

    Speed 0 (never moving) and ``speeds − 1`` log-spaced speeds from
    ``v_max/300`` to ``v_max`` (:func:`speed_ceiling`) are screened for every
    loop (:func:`screen_costs`); then ``rounds`` times, 9 speeds spanning the
    best speed's two neighbours (log-spaced, or evenly from 0) are screened
    and the best kept. Each round narrows the bracket about fourfold: to
    0.2 % after four rounds of a 16-point grid.
    """
    if stay_cost is None:
        stay_cost = _stay_cost(problem, deadline)

    def screen(positions: Positions, energy: np.ndarray, N: int) -> np.ndarray:
        return screen_costs(problem, positions, energy, N, deadline=deadline)

    return _speed_search(problem, loops, speed_ceiling(problem, stay_cost), screen, speeds, rounds)


def _speed_search(
    problem: Problem, loops: list[Loop], vmax: float, screen: Screen, speeds: int, rounds: int
) -> SpeedSearch:
    """:func:`best_speed`'s search up to ``vmax``, its candidates costed by ``screen``."""
    grid = np.concatenate([[0.0], np.geomspace(vmax / 300, vmax, speeds - 1)])
    distance = vmax * problem.duration
    positions, energy = _at_speeds(problem, loops, grid)
    coarse = screen_steps(problem, distance, fine=False)
    screened = screen(positions, energy, coarse).reshape(len(loops), speeds)
    i, j = np.unravel_index(int(np.argmin(screened)), screened.shape)
    loop, v, best = loops[i], float(grid[j]), np.inf
    lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, speeds - 1)]
    N = screen_steps(problem, distance)
    for _ in range(rounds):
        trial = np.linspace(lo, hi, 9) if lo == 0 else np.geomspace(lo, hi, 9)
        c = screen(loop.positions(problem, trial), 0.5 * trial**2 * problem.duration, N)
        k = int(np.argmin(c))
        if c[k] < best:
            v, best = float(trial[k]), float(c[k])
        lo, hi = trial[max(k - 1, 0)], trial[min(k + 1, 8)]
    return SpeedSearch(loop, v, best, grid.tolist(), screened.tolist())


# --------------------------------------------------------------------------- baselines


def _stay_path(problem: Problem) -> Trajectory:
    t = _samples(problem)
    return path_from_samples(t, np.tile(problem.p0, (t.size, 1)), np.zeros((t.size, 2)))


def _finish(
    problem: Problem,
    name: str,
    path: Trajectory,
    clock: Stopwatch,
    message: str,
    diag: dict,
    rtol: float | None,
    deadline: float | None = None,
) -> Solution:
    """Cost the chosen path with the evaluator (at its default accuracy unless ``rtol``),
    stopped at ``deadline``."""
    accuracy = {} if rtol is None else {"rtol": rtol}
    ev: Evaluation = evaluate(problem, path, deadline=deadline, **accuracy)
    if rtol is not None:
        diag = {**diag, "evaluator_rtol": rtol}
    speed = np.linalg.norm(ev.u, axis=-1)  # (N,), a team's (N, m)
    verification = {
        "cost_evaluator": ev.cost,
        "min_eig_Sigma": ev.min_eig_Sigma,
        "max_speed": float(speed.max()),
        "u_tf_norm": float(np.max(speed[-1])),
    }
    status = Status.VERIFIED
    if problem.m > 1:

        least = least_separation(problem, ev.t, ev.p, ev.u)
        verification["least_separation"] = least
        sep = problem.min_separation
        if sep is not None and least < sep * (1 - 1e-9):
            status = Status.NOT_VERIFIED
            message += (
                f"; its robots come within {least:.4g} of each other, closer than "
                f"min_separation = {sep:g} (a baseline does not keep them apart)"
            )
    return Solution.from_evaluation(
        problem,
        name,
        status,
        message,
        ev,
        kind="evaluated",
        verification=verification,
        diagnostics=diag,
        wall_time=clock.elapsed,
    )


def stay(
    problem: Problem, *, rtol: float | None = None, deadline: float | None = None
) -> Solution:
    """The robot never moves: ``p(t) = p0``, ``u = 0`` (a team: no robot moves)."""
    clock = Stopwatch()
    path = _stay_path(problem) if problem.m == 1 else _team_path(problem, _stay_legs(problem))
    return _finish(problem, "stay", path, clock, "held at p0", {}, rtol, deadline)


def best_spot(
    problem: Problem,
    *,
    grid: int = 11,
    durations: int = 6,
    rounds: int = 3,
    rtol: float | None = None,
    deadline: float | None = None,
) -> Solution:
    """Fly straight to the best single spot, rest to rest, and stay there.

    The flight is the cubic ``p0 + (3x² − 2x³)(q − p0)``, ``x = (t − t0)/T``
    (:func:`flight_path`; ``0.6 d²/T`` of control energy). The spot ``q`` and
    the flight time ``T`` are searched: a ``grid × grid`` lattice of the
    domain plus the basis centres, each with ``durations`` log-spaced flight
    times from ``(tf − t0)/100`` to ``(tf − t0)/2`` (none faster than
    ``u_max`` allows), all screened coarsely (:func:`screen_costs`); then ``rounds``
    rounds of a local pattern search around the best (a 5 × 5 lattice of
    spots, a lattice spacing wide, times 3 flight times a grid ratio apart,
    both shrinking threefold each round).

    Parameters
    ----------
    problem : Problem
    grid, durations : int
        Lattice points per axis and flight times per spot.
    rounds : int
        Rounds of the local search.
    """
    if problem.m > 1:
        return _team_best_spot(problem, rtol, deadline)
    clock = Stopwatch()
    b = problem.domain.bounds
    X, Y = np.meshgrid(np.linspace(*b[0], grid), np.linspace(*b[1], grid))
    spots = np.vstack([np.column_stack([X.ravel(), Y.ravel()]), problem.basis.centres])
    Ts = np.geomspace(problem.duration / 100, problem.duration / 2, durations)

    def screen(q: np.ndarray, T: np.ndarray, N: int):
        q, T, positions, energy = _flights_to(problem, problem.p0, q, T, problem.u_max)
        return q, T, screen_costs(problem, positions, energy, N, deadline=deadline)

    coarse, N = screen_steps(problem, fine=False), screen_steps(problem)
    step = (b[:, 1] - b[:, 0]) / (grid - 1)
    best_q, best_T, best, screened = _spot_search(screen, spots, Ts, coarse, N, step, 5, rounds)
    diag = {
        "spot": best_q.tolist(),
        "flight_time": float(best_T),
        "screened_cost": float(best),
        "screened_candidates": screened,
        "screen_steps": N,
    }
    msg = f"flies to ({best_q[0]:.4g}, {best_q[1]:.4g}) in {best_T:.4g} and stays"
    path = flight_path(problem, best_q, float(best_T))
    return _finish(problem, "best-spot", path, clock, msg, diag, rtol, deadline)


def _flights_to(
    problem: Problem, start: np.ndarray, q: np.ndarray, T: np.ndarray, limit: float | None
) -> tuple[np.ndarray, np.ndarray, Positions, np.ndarray]:
    """Flights from ``start`` to spots ``q`` (B, 2) in times ``T`` (B,), for screening: the
    spots kept in the domain (``stay_in_domain``), the times slowed to ``limit`` (the cubic's
    peak speed is 1.5 d / T), the flights' positions and their energies."""
    if problem.stay_in_domain:
        b = problem.domain.bounds
        q = np.clip(q, b[:, 0], b[:, 1])
    dist = np.linalg.norm(q - start, axis=1)
    if limit is not None:
        T = np.maximum(T, 1.5 * dist / limit)
    return q, T, _flights(problem, start, q, T), flight_energy(dist, T)


def _spot_search(
    screen: Callable[[np.ndarray, np.ndarray, int], tuple[np.ndarray, np.ndarray, np.ndarray]],
    spots: np.ndarray,
    Ts: np.ndarray,
    coarse: int,
    N: int,
    step: np.ndarray,
    width: int,
    rounds: int,
) -> tuple[np.ndarray, float, float, int]:
    """The spot and flight time of least screened J, and how many candidates were screened.

    Every spot with every flight time of ``Ts``, on ``coarse`` steps; then ``rounds`` rounds
    (at least one) round the best, on ``N`` steps: a ``width × width`` lattice of spots
    ``step`` apart, times 3 flight times a grid ratio of ``Ts`` apart (2 for one time),
    both shrinking threefold each round. ``screen(q, T, N)`` gives the spots and times as
    flown (:func:`_flights_to`) and their screened J.
    """
    q, T, c = screen(np.repeat(spots, len(Ts), axis=0), np.tile(Ts, len(spots)), coarse)
    screened = len(c)
    k = int(np.argmin(c))
    best_q, best_T, best = q[k], T[k], np.inf
    ratio = float(Ts[1] / Ts[0]) if len(Ts) > 1 else 2.0
    offsets = np.linspace(-1, 1, width)
    dq0 = np.stack(np.meshgrid(offsets, offsets), axis=-1).reshape(-1, 2)
    for _ in range(max(rounds, 1)):
        fT = ratio ** np.linspace(-1, 1, 3)
        q, T, c = screen(np.repeat(best_q + dq0 * step, 3, axis=0),
                         np.tile(best_T * fT, len(dq0)), N)  # fmt: skip
        screened += len(c)
        k = int(np.argmin(c))
        if c[k] < best:
            best_q, best_T, best = q[k], T[k], c[k]
        step, ratio = step / 3, ratio ** (1 / 3)
    return best_q, float(best_T), float(best), screened


def _speed_baseline(
    problem: Problem,
    name: str,
    loops: list[Loop],
    what: str,
    rtol: float | None,
    deadline: float | None = None,
    **options: Any,
) -> Solution:
    clock = Stopwatch()
    found = best_speed(problem, loops, deadline=deadline, **options)
    lp = found.loop
    laps = (
        max(found.speed * problem.duration - lp.approach, 0.0) / lp.perimeter
        if lp.perimeter
        else 0.0
    )
    diag = {
        "speed": found.speed,
        "laps": laps,
        "vertices": lp.vertices.tolist(),
        "perimeter": lp.perimeter,
        "screened_cost": found.screened_cost,
        "speed_grid": found.grid,
        "screened_costs": found.screened,
    }
    msg = f"{what} at constant speed {found.speed:.4g} ({laps:.3g} laps)"
    if found.speed == 0:
        msg = f"{what}: no constant speed beats never moving (speed 0)"
    path = loop_path(problem, lp, found.speed)
    return _finish(problem, name, path, clock, msg, diag, rtol, deadline)


def centre_loop(
    problem: Problem,
    *,
    speeds: int = 16,
    rounds: int = 4,
    rtol: float | None = None,
    deadline: float | None = None,
) -> Solution:
    """A closed loop through the basis centres (shortest order) at the best constant speed.

    The robot flies straight from ``p0`` to the nearest centre and round the
    loop (the better direction) at one constant speed until ``tf``; the speed
    is found by :func:`best_speed`. With one basis function the loop is a
    circle of radius ``σ_c`` around it (:func:`centre_loops`).

    A team: each robot loops through the centres of its own part (:func:`_team_centre_loops`)
    at its own constant speed (:func:`_team_speeds`).
    """
    if problem.m > 1:
        return _team_speeds(problem, "loop", _team_centre_loops(problem),
                            "each robot loops through its part's centres", rtol,
                            deadline)  # fmt: skip
    return _speed_baseline(
        problem,
        "loop",
        centre_loops(problem),
        "loop through the centres",
        rtol,
        deadline,
        speeds=speeds,
        rounds=rounds,
    )


def lawnmower(
    problem: Problem,
    *,
    spacing: float | None = None,
    speeds: int = 16,
    rounds: int = 4,
    rtol: float | None = None,
    deadline: float | None = None,
) -> Solution:
    """A lawnmower sweep of the domain (:func:`lawnmower_loop`) at the best constant speed
    (:func:`best_speed`), entered straight from ``p0``. A team: each robot sweeps its own
    strip (:func:`_team_lawnmower_loops`) at its own speed (:func:`_team_speeds`)."""
    if problem.m > 1:
        return _team_speeds(problem, "lawnmower", _team_lawnmower_loops(problem, spacing),
                            "each robot sweeps its own strip", rtol, deadline)  # fmt: skip
    return _speed_baseline(
        problem,
        "lawnmower",
        [lawnmower_loop(problem, spacing)],
        "lawnmower sweep",
        rtol,
        deadline,
        speeds=speeds,
        rounds=rounds,
    )


def greedy_rollout(
    problem: Problem, tau: np.ndarray, N: int, deadline: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Positions and screened costs of the greedy controller for each look-ahead ``τ``.

    Parameters
    ----------
    problem : Problem
    tau : ndarray, shape (B,)
    N : int
        Steps of length ``h = (tf − t0)/N``.
    deadline : float, optional
        ``time.perf_counter()`` value checked every ``CHECK_EVERY`` steps.

    Returns
    -------
    p : ndarray, shape (B, N + 1, 2)
        Positions at the step ends.
    cost : ndarray, shape (B,)
        The controller's own estimate of J (its filter is that of :func:`screen_costs`).
    """
    tau = np.atleast_1d(np.asarray(tau, dtype=float))
    B, n, h = tau.size, problem.n, problem.duration / N
    step = Stepper(problem, h)
    M, R, wu = problem.M, problem.R, problem.control_weight
    Sigma = np.broadcast_to(problem.Sigma0, (B, n, n)).copy()
    p = np.empty((B, N + 1, 2))
    p[:, 0] = problem.p0
    traces = np.empty((B, N + 1))
    traces[:, 0] = np.einsum("ij,bji->b", M, Sigma)
    energy = np.zeros(B)
    for k in range(N):
        if k % CHECK_EVERY == 0:
            _check(deadline, "greedy rollout")
        pk = p[:, k]
        C, dC = problem.basis.C(pk), problem.basis.dC_dp(pk)  # (B, n), (B, 2, n)
        SMSC = np.einsum("bij,jk,bkl,bl->bi", Sigma, M, Sigma, C)  # Σ M Σ Cᵀ
        u = (2.0 / R) * (tau / wu)[:, None] * np.einsum("ban,bn->ba", dC, SMSC)
        if problem.u_max is not None:
            speed = np.linalg.norm(u, axis=1, keepdims=True)
            u = u * np.minimum(1.0, problem.u_max / np.maximum(speed, 1e-300))
        energy += 0.5 * h * np.sum(u**2, axis=1)
        Sigma = step.half(Sigma)
        Sigma = step.update(Sigma, problem.C(pk + 0.5 * h * u))
        traces[:, k + 1] = step.trace_after_half(Sigma)
        Sigma = step.half(Sigma)
        p[:, k + 1] = pk + h * u
    return p, _total(problem, traces, h, energy)


def greedy(
    problem: Problem, *, taus: int = 8, rtol: float | None = None, deadline: float | None = None
) -> Solution:
    """Greedy feedback: at each step move so as to lower the rate of ``tr(MΣ)`` fastest,
    priced by the control effort.

    Rule. With the instantaneous rate ``r(p, Σ) = tr(M Σ̇)`` (eq. (6)), whose
    gradient in the robot's position is
    ``∇_p r = −(2/R) (∂C/∂p) Σ M Σ Cᵀ``, the controller at each step of length
    ``h`` flies

    .. math:: u_k = \\arg\\min_u\\ \\tfrac{w_u}{2}\\|u\\|^2 + τ\\,∇_p r(p_k, Σ_k)\\cdot u
                  = (2τ / (R w_u))\\,(∂C/∂p)\\,Σ_k M Σ_k C(p_k)^T :

    the velocity that lowers the rate fastest, at the price the cost (4) puts
    on control, a lower rate being counted for a look-ahead time ``τ``. (It is
    eq. (16)'s ``u = −λ`` with ``λ`` frozen at one step of ``λ̇`` and ``Λ``
    replaced by ``τM``.) The robot moves ``p_{k+1} = p_k + h u_k`` while its
    own filter propagates Σ (the filter of :func:`screen_costs`); it flies the
    cubic spline through the ``p_k`` (at most 4001 of them), which is what the
    evaluator costs. ``u`` is capped at ``u_max`` if the problem sets one.
    A robot that starts where no basis function reaches barely moves.

    ``τ`` is the best by the controller's own cost estimate of ``taus``
    log-spaced values from ``(tf − t0)/1000`` to ``tf − t0``. A team: every robot by the
    same rule on the team's rate (:func:`team_greedy_rollout`).
    """
    clock = Stopwatch()
    team = problem.m > 1
    tau = problem.duration * np.geomspace(1e-3, 1.0, taus)
    N = screen_steps(problem)
    p, screened = (team_greedy_rollout if team else greedy_rollout)(problem, tau, N, deadline)
    k = int(np.argmin(screened))
    stride = int(np.ceil(N / 4000))
    t = problem.t0 + (problem.duration / N) * np.arange(N + 1)
    keep = np.unique(np.append(np.arange(0, N + 1, stride), N))
    path = path_from_samples(t[keep], p[k, keep])
    diag = {
        "tau": float(tau[k]),
        "tau_grid": tau.tolist(),
        "screened_costs": screened.tolist(),
        "steps": N,
    }
    if team:
        ends = ", ".join(f"({q[0]:.4g}, {q[1]:.4g})" for q in p[k, -1])
        msg = (
            f"greedy feedback of every robot, look-ahead tau = {tau[k]:.4g}; "
            f"the robots end at {ends}"
        )
    else:
        end = p[k, -1]
        msg = (
            f"greedy feedback, look-ahead tau = {tau[k]:.4g}; "
            f"ends at ({end[0]:.4g}, {end[1]:.4g})"
        )
    return _finish(problem, "greedy", path, clock, msg, diag, rtol, deadline)


def random_loops(
    problem: Problem,
    *,
    samples: int = 48,
    rounds: int = 2,
    speeds: int = 8,
    seed: int = 0,
    rtol: float | None = None,
    deadline: float | None = None,
) -> Solution:
    """Random search over closed loops (seeded).

    In the spirit of Lan & Schwager's sampling-based planners of periodic
    monitoring trajectories: draw closed loops at random, cost them, keep the
    best. Round 1 draws ``samples`` loops of 3–6 vertices, uniform in a
    square of random size (log-uniform from ``σ_c`` to the domain's
    diagonal) at a random place in the domain, each toured in shortest order;
    each later round draws ``samples`` perturbations of the best four loops so
    far (every vertex moved by a normal step of a quarter of the loop's size,
    halved each round). Vertices are kept in the domain. Every loop, both
    directions, is screened coarsely at ``speeds`` log-spaced constant speeds
    (:func:`screen_costs`); the winner's speed is then found by
    :func:`best_speed`. One robot only (a team is refused: InputError naming ``p0``).
    """
    require_one_robot(problem, "random-loops")
    clock = Stopwatch()
    rng = np.random.default_rng(seed)
    b = problem.domain.bounds
    lo, hi = b[:, 0], b[:, 1]
    stay_cost = _stay_cost(problem, deadline)
    vmax = speed_ceiling(problem, stay_cost)
    grid = np.geomspace(vmax / 100, vmax, speeds)
    N = screen_steps(problem, vmax * problem.duration, fine=False)
    pool: list[tuple[float, np.ndarray]] = []  # (screened cost, vertices)
    for r in range(rounds):
        if r == 0:
            draws = []
            for _ in range(samples):
                size = np.exp(rng.uniform(np.log(problem.basis.sigma), np.log(problem.domain.size)))
                centre = rng.uniform(lo, hi)
                pts = centre + size * rng.uniform(-0.5, 0.5, (rng.integers(3, 7), 2))
                draws.append(np.clip(pts, lo, hi))
        else:
            best4 = [v for _, v in sorted(pool, key=lambda e: e[0])[:4]]
            draws = []
            for i in range(samples):
                v = best4[i % len(best4)]
                size = max(float(np.max(np.ptp(v, axis=0))), 1e-3 * problem.domain.size)
                step = 0.25 * size / 2 ** (r - 1)
                draws.append(np.clip(v + rng.normal(0.0, step, v.shape), lo, hi))
        loops = [
            lp
            for pts in draws
            for lp in _both_ways(problem.p0, pts[centre_tour(pts, problem.p0)])
        ]
        positions, energy = _at_speeds(problem, loops, grid)
        costs = screen_costs(problem, positions, energy, N, deadline=deadline)
        costs = costs.reshape(len(loops), speeds)
        pool.extend((float(c), lp.vertices) for c, lp in zip(costs.min(axis=1), loops, strict=True))
    best_vertices = min(pool, key=lambda e: e[0])[1]
    loop = Loop(problem.p0, best_vertices)
    found = best_speed(problem, [loop], stay_cost=stay_cost, deadline=deadline)
    diag = {
        "seed": seed,
        "loops_screened": len(pool),
        "speed": found.speed,
        "vertices": found.loop.vertices.tolist(),
        "perimeter": found.loop.perimeter,
        "screened_cost": found.screened_cost,
    }
    msg = (
        f"best of {len(pool)} random loops ({len(best_vertices)} vertices, perimeter "
        f"{found.loop.perimeter:.4g}) at constant speed {found.speed:.4g}"
    )
    path = loop_path(problem, found.loop, found.speed)
    return _finish(problem, "random-loops", path, clock, msg, diag, rtol, deadline)


# --------------------------------------------------------------------------- teams
#
# A team (docs/model.md, "A team of m robots"; problem.m > 1): each robot patrols its own
# part of the domain, the parts of :func:`fieldwatch.methods.starts.team_parts` (a weighted
# k-means of the centres, assigned to the robots nearest them). A robot's choice (its spot,
# its loop's direction, its speed) is searched with the others' held (one pass over the
# robots, robot 1 first, each starting from rest at p0), every candidate screened with the
# whole team's readings (:meth:`fieldwatch.model.discrete.Stepper.update_team`); the team's
# path is re-costed by the evaluator as one robot's is. A baseline does not keep robots
# apart: where a team's ``min_separation`` is broken it says so (status NOT_VERIFIED).


@dataclass(frozen=True, eq=False)
class _Leg:
    """One robot's part of a team baseline.

    Attributes
    ----------
    at : callable
        Times (K,) -> positions (K, 2) and velocities (K, 2), exact.
    knots : ndarray
        Sample times its path needs (the Hermite spline through them is the leg).
    energy : float
        ``∫ ½‖u‖² dt``, unweighted.
    what : str
        For the message.
    """

    at: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    knots: np.ndarray
    energy: float
    what: str


def _stay_legs(problem: Problem) -> list[_Leg]:
    t = _samples(problem)

    def held(q: np.ndarray) -> _Leg:
        return _Leg(lambda s: (np.tile(q, (np.size(s), 1)), np.zeros((np.size(s), 2))), t, 0.0,
                    "stays")  # fmt: skip

    return [held(q) for q in problem.P0]


def _flight_leg(problem: Problem, start: np.ndarray, q: np.ndarray, T: float) -> _Leg:
    """From ``start`` to ``q`` in ``T`` (the cubic rest to rest of :func:`flight_path`)."""
    d = np.asarray(q, dtype=float) - start
    t = _samples(problem)
    if T < problem.duration:
        t = np.union1d(t, [problem.t0 + T])

    def at(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return flight(np.asarray(s) - problem.t0, start, q, T)

    energy = float(flight_energy(np.linalg.norm(d), T))
    return _Leg(at, t, energy, f"flies to ({q[0]:.4g}, {q[1]:.4g}) in {T:.4g}")


def _loop_leg(problem: Problem, loop: Loop, v: float) -> _Leg:
    """Round ``loop`` at constant speed ``v`` (:func:`loop_path`)."""

    def at(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p, unit = loop.at(v * (np.asarray(s) - problem.t0))
        return p, v * unit

    laps = max(v * problem.duration - loop.approach, 0.0) / loop.perimeter if loop.perimeter else 0
    what = f"{len(loop.vertices)} vertices at speed {v:.4g} ({laps:.3g} laps)"
    if v == 0:
        what = "stays (no constant speed round its loop beats never moving)"
    return _Leg(at, loop_knots(problem, loop, v), 0.5 * v**2 * problem.duration, what)


def _team_path(problem: Problem, legs: list[_Leg]) -> Trajectory:
    """The team flying its legs: one path through the union of the legs' knots."""
    t = legs[0].knots
    for leg in legs[1:]:
        t = np.union1d(t, leg.knots)
    pu = [leg.at(t) for leg in legs]
    return path_from_samples(t, np.stack([a for a, _ in pu], 1), np.stack([b for _, b in pu], 1))


def _screen_robot(
    problem: Problem,
    legs: list[_Leg],
    j: int,
    positions: Positions,
    energy: np.ndarray,
    N: int,
    deadline: float | None = None,
) -> np.ndarray:
    """Screened J of the team with robot ``j``'s leg replaced by each of ``B`` candidates
    (``positions``: t (K,) -> (B, K, 2), ``energy`` (B,))."""
    energy = np.atleast_1d(np.asarray(energy, dtype=float))
    energies = np.tile([leg.energy for leg in legs], (energy.size, 1))
    energies[:, j] = energy

    def team(t: np.ndarray) -> np.ndarray:
        mine = positions(t)
        held = np.stack([leg.at(t)[0] for leg in legs], axis=1)  # (K, m, 2)
        out = np.broadcast_to(held, (mine.shape[0], *held.shape)).copy()
        out[:, :, j] = mine
        return out

    return screen_costs(problem, team, energies, N, deadline=deadline)


def _team_finish(
    problem: Problem, name: str, legs: list[_Leg], clock: Stopwatch, what: str, diag: dict,
    rtol: float | None, deadline: float | None = None,
) -> Solution:  # fmt: skip
    parts = "; ".join(f"robot {j + 1} {leg.what}" for j, leg in enumerate(legs))
    diag = {**diag, "robots": [leg.what for leg in legs]}
    return _finish(problem, name, _team_path(problem, legs), clock, f"{what}: {parts}", diag,
                   rtol, deadline)  # fmt: skip


def _team_best_spot(problem: Problem, rtol: float | None, deadline: float | None = None,
                    durations: int = 3, rounds: int = 2) -> Solution:  # fmt: skip
    """best-spot for a team: each robot flies to one spot of its part and stays.

    Robot j's spots are its part's points and their weighted centroid, each with
    ``durations`` flight times from ``(tf − t0)/100`` to ``(tf − t0)/2`` (none faster
    than its ``u_max``), screened coarsely; then ``rounds`` rounds of a 3 × 3 pattern
    search round the best (``σ_c/2`` apart, shrinking threefold), with the flight time
    and its two neighbours a grid ratio apart.
    """
    from .starts import team_parts

    clock = Stopwatch()
    P0, limits = np.asarray(problem.P0), problem.speed_limits
    legs = _stay_legs(problem)
    Ts = np.geomspace(problem.duration / 100, problem.duration / 2, durations)
    coarse, N = screen_steps(problem, fine=False), screen_steps(problem)
    screened = 0
    for j, (points, weights) in enumerate(team_parts(problem)):

        def screen(q: np.ndarray, T: np.ndarray, steps: int, j: int = j):
            limit = None if limits is None else limits[j]
            q, T, positions, energy = _flights_to(problem, P0[j], q, T, limit)
            return q, T, _screen_robot(problem, legs, j, positions, energy, steps, deadline)

        centroid = np.average(points, axis=0, weights=np.maximum(weights, 1e-300))
        best_q, best_T, best, count = _spot_search(
            screen, np.vstack([points, centroid]), Ts, coarse, N,
            np.full(2, 0.5 * problem.basis.sigma), 3, rounds,
        )  # fmt: skip
        screened += count
        legs[j] = _flight_leg(problem, P0[j], best_q, best_T)
    diag = {"screened_cost": best, "screened_candidates": screened, "screen_steps": N,
            "spots": [leg.what for leg in legs]}  # fmt: skip
    return _team_finish(problem, "best-spot", legs, clock, "each robot to a spot of its part",
                        diag, rtol, deadline)  # fmt: skip


def _team_speeds(problem: Problem, name: str, loops: list[list[Loop]], what: str,
                 rtol: float | None, deadline: float | None = None, speeds: int = 12,
                 rounds: int = 2) -> Solution:  # fmt: skip
    """Robot j flies one of ``loops[j]`` at a constant speed: for each robot in turn (the
    others held), speed 0 and ``speeds − 1`` log-spaced speeds up to its
    :func:`speed_ceiling` on every loop of its own, screened coarsely, then ``rounds`` rounds
    of 9 speeds spanning the best one's neighbours (as :func:`best_speed`)."""
    clock = Stopwatch()
    legs = _stay_legs(problem)
    stay_cost = _stay_cost(problem, deadline)
    limits, weights = problem.speed_limits, problem.weights
    found = []
    for j, own in enumerate(loops):

        def screen(positions: Positions, energy: np.ndarray, N: int, j: int = j) -> np.ndarray:
            return _screen_robot(problem, legs, j, positions, energy, N, deadline)

        limit = None if limits is None else limits[j]
        got = _speed_search(problem, own, _ceiling(problem, stay_cost, weights[j], limit),
                            screen, speeds, rounds)  # fmt: skip
        loop, v = got.loop, got.speed
        legs[j] = _loop_leg(problem, loop, v)
        found.append({"speed": v, "vertices": loop.vertices.tolist(), "perimeter": loop.perimeter})
    diag = {"screened_cost": got.screened_cost, "robots_loops": found}
    return _team_finish(problem, name, legs, clock, what, diag, rtol, deadline)


def _team_centre_loops(problem: Problem) -> list[list[Loop]]:
    """Each robot's loops: through its part's points in shortest order, both ways (one
    point: a circle of radius σ_c round it, a 24-gon)."""
    from .starts import team_parts

    out = []
    for start, (points, _) in zip(problem.P0, team_parts(problem), strict=True):
        if len(points) == 1:
            a = 2 * np.pi * np.arange(24) / 24
            ring = points[0] + problem.basis.sigma * np.column_stack([np.cos(a), np.sin(a)])
            first = int(np.argmin(np.linalg.norm(ring - start, axis=1)))
            vertices = np.roll(ring, -first, axis=0)
        else:
            vertices = points[centre_tour(points, start)]
        out.append(_both_ways(start, _clip(problem, vertices)))
    return out


def _team_lawnmower_loops(problem: Problem, spacing: float | None) -> list[list[Loop]]:
    """Each robot sweeps its own strip: the domain cut across y into m strips of equal
    height, given to the robots by least total distance from their starts."""
    from scipy.optimize import linear_sum_assignment

    (x0, x1), (y0, y1) = problem.domain.bounds
    m = problem.m
    edges = np.linspace(y0, y1, m + 1)
    mids = np.column_stack([np.full(m, 0.5 * (x0 + x1)), 0.5 * (edges[1:] + edges[:-1])])
    P0 = np.asarray(problem.P0)
    _, strip = linear_sum_assignment(np.linalg.norm(P0[:, None] - mids[None], axis=-1))
    return [
        [lawnmower_loop(problem, spacing, box=np.array([[x0, x1], edges[k : k + 2]]),
                        start=P0[j])]  # fmt: skip
        for j, k in enumerate(strip)
    ]


def team_greedy_rollout(
    problem: Problem, tau: np.ndarray, N: int, deadline: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`greedy_rollout` for a team: every robot's velocity from the team's rate.

    The rate's gradient in robot j's position (docs/model.md's team sensor term) is
    ``−2 (∂C/∂p)(p_j) Σ M Σ Hᵀ R⁻¹ e_j``, so robot j flies
    ``u_j = (2τ / w_j) (∂C/∂p)(p_j) Σ M Σ Hᵀ R⁻¹ e_j`` (capped at its ``u_max``).

    Returns
    -------
    p : ndarray, shape (B, N + 1, m, 2)
    cost : ndarray, shape (B,)
    """
    tau = np.atleast_1d(np.asarray(tau, dtype=float))
    B, n, m, h = tau.size, problem.n, problem.m, problem.duration / N
    step = Stepper(problem, h)
    M, Rinv, w = problem.M, problem.R_inv, problem.weights
    limits = problem.speed_limits
    Sigma = np.broadcast_to(problem.Sigma0, (B, n, n)).copy()
    p = np.empty((B, N + 1, m, 2))
    p[:, 0] = problem.P0
    traces = np.empty((B, N + 1))
    traces[:, 0] = np.einsum("ij,bji->b", M, Sigma)
    energy = np.zeros((B, m))
    for k in range(N):
        if k % CHECK_EVERY == 0:
            _check(deadline, "greedy rollout")
        pk = p[:, k]
        H, dC = problem.H(pk), problem.basis.dC_dp(pk)  # (B, m, n), (B, m, 2, n)
        V = Sigma @ M @ Sigma @ np.swapaxes(H, 1, 2) @ Rinv  # Σ M Σ Hᵀ R⁻¹, (B, n, m)
        u = 2.0 * (tau[:, None, None] / w[None, :, None]) * np.einsum("bjan,bnj->bja", dC, V)
        if limits is not None:
            speed = np.linalg.norm(u, axis=-1, keepdims=True)
            u = u * np.minimum(1.0, limits[None, :, None] / np.maximum(speed, 1e-300))
        energy += 0.5 * h * np.sum(u**2, axis=-1)
        Sigma = step.half(Sigma)
        Sigma = step.update_team(Sigma, problem.H(pk + 0.5 * h * u))
        traces[:, k + 1] = step.trace_after_half(Sigma)
        Sigma = step.half(Sigma)
        p[:, k + 1] = pk + h * u
    return p, _total(problem, traces, h, energy)


#: the baselines that plan for a team (each robot its own part of the domain)
TEAM_BASELINES = ("stay", "best-spot", "loop", "lawnmower", "greedy")

#: the baselines by name, in the order reports list them
BASELINES: dict[str, Callable[..., Solution]] = {
    "stay": stay,
    "best-spot": best_spot,
    "loop": centre_loop,
    "lawnmower": lawnmower,
    "greedy": greedy,
    "random-loops": random_loops,
}
