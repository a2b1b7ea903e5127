"""The direct method: Radau collocation and IPOPT (CasADi), with plain starts and continuation.

The transcription is in :mod:`fieldwatch.methods.collocation` (states p and
pack(Σ), Radau IIA, Σ ≻ 0, C¹ path, constraints on the whole path, costates
from the multipliers). This module chooses what to solve:

1. **Plain starts** (:func:`plain_starts`): the robot held at p0, a smooth
   flight to each basis centre, a small loop around the centres' centroid;
   no costate guess. Each start's Σ is integrated along its path.
2. **Continuation in tf** for long horizons (case C, 200 s): every start is
   solved on a short horizon (20 s); its steady motion (a period, or
   parking) is found (:func:`steady_motion`); the short problem is re-solved
   on a horizon that leaves room for a *whole* number of periods
   (:func:`_match_periods`), and those periods are inserted to reach tf
   (:meth:`SteadyMotion.time_map`). The best short solutions by estimated
   full cost are extended.
3. **Verification and choice**: every full-horizon answer is re-costed by
   the evaluator (:func:`~fieldwatch.methods.verify.verify_trajectory`). An
   answer that failed only the cost agreement (discretisation error) competes
   with the verified ones by its evaluator J: when it is the cheapest, the mesh
   is refined (every interval halved, ``refine`` times at most) and it is
   checked again; if it still does not verify it is returned, labelled not
   verified, rather than a costlier verified one (issue 14). Otherwise the
   lowest verified cost wins. Every candidate is in ``diagnostics["candidates"]``.

A team of ``m`` robots (``docs/model.md``, "A team of m robots") is the same
transcription with every robot's position and control in the state
(:mod:`fieldwatch.methods.collocation`), a separation held at the nodes; its starts
are :func:`plain_starts`' team starts, without continuation in tf, and its answer is checked by
:func:`~fieldwatch.methods.verify.verify_trajectory` (the separation on the
whole returned path).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..budget import Budget, OutOfTimeError, TooLargeError
from ..errors import SolverError, invalid
from ..model.judge import evaluate
from ..model.problem import Problem
from ..model.trajectory import Trajectory, path_from_callables
from .collocation import (
    CONVERGED,
    FORMS,
    NLPResult,
    Samples,
    Transcription,
    check_nlp,
    costate_figures,
    default_mesh,
    extended_guess,
    hamiltonian,
    objective_scale,
    radau_scheme,
    samples,
    solve_nlp,
    transcribe,
)
from .contract import Status, candidate_record, passing
from .result import Solution
from .starts import as_path, centroid_circle, flight_time, plain_library
from .verify import Progress, Stopwatch, no_progress, verify_trajectory

#: status codes of the returned Solution

#: loop start: radius as a fraction of the mean distance from the centroid to
#: the centres, and period in seconds
LOOP_RADIUS = 0.3
LOOP_PERIOD = 1.5

#: horizons longer than twice this (s) are solved by continuation from this one
CONTINUATION_HORIZON = 20.0

#: IPOPT iteration cap on the short-horizon solves of the continuation (on case C
#: the starts that converged took 7–91 iterations; those that did not, stay and
#: line-0, wandered for 300 iterations and 100 s without converging)
SHORT_MAX_ITER = 150

#: a verified answer is preferred to an unverified cheaper one (failed by
#: discretisation error only) unless that one is cheaper by more than this, relative
SAME_COST_RTOL = 1e-5


# --------------------------------------------------------------------------- plain starts


def plain_starts(problem: Problem) -> list[tuple[str, Trajectory]]:
    """Starting paths built from the scenario alone (no costate guess): the start library's
    plain starts (:func:`~fieldwatch.methods.starts.plain_library`) with the direct
    method's choices, as Trajectories.

    - ``stay``: the robot held at p0;
    - ``line-i``: a smooth flight (``smoothstep``, at rest at both ends) from
      p0 to centre i (projected into the domain if the robot must stay in
      it), then held there; it takes
      ``dist / v`` seconds with ``v`` a tenth of the domain's diagonal per
      second, at most 40 % of the horizon and no faster than ``u_max``; none
      to a centre at p0;
    - ``loop`` (two centres or more): a circle around the centres' centroid,
      radius ``LOOP_RADIUS`` times their mean distance to it, period
      ``LOOP_PERIOD`` (slowed to 80 % of ``u_max``), entered smoothly from p0
      within 1 s.

    A team's: ``stay`` (every robot held at its p0) and ``parts-kmeans``,
    ``parts-sectors``: every robot's smooth flight to the centroid of its own part
    of the domain (:func:`~fieldwatch.methods.starts.team_parts`; projected into
    the domain if the robots must stay in it), as long as one robot's ``line-i``
    (no faster than its ``u_max``), then held there.

    Returns
    -------
    list of (name, Trajectory)
    """
    pr = problem
    limits = pr.u_max if pr.m == 1 else pr.speed_limits

    def duration(dist):
        T = flight_time(dist, pr.domain.size / 10, pr.duration, limits, stretch=1.0)
        return T if pr.m == 1 else np.maximum(T, 1e-9 * pr.duration)

    def loop(p: Problem):
        return centroid_circle(p, LOOP_RADIUS, LOOP_PERIOD, share=0.8, per_axis=False)

    return [(s.name, as_path(pr, s.motion)) for s in plain_library(pr, duration, loop=loop)]


# --------------------------------------------------------------------------- continuation in tf


@dataclass(frozen=True, eq=False)
class SteadyMotion:
    """The steady part of a short-horizon solution, to extend it over a longer horizon.

    Attributes
    ----------
    t_cut : float
        Where the steady part ends and the end effect (``u(tf) → 0``,
        ``Λ(tf) = 0``) begins.
    t_end : float
        The short horizon's tf.
    period : float or None
        Period of the motion before ``t_cut``; None when the robot is parked.
    mismatch : float
        RMS of ``p(t + period) − p(t)`` over the window, in domain units.
    rate : float
        Mean running cost per second over the last period before ``t_cut``.
    """

    t_cut: float
    t_end: float
    period: float | None
    mismatch: float
    rate: float

    def time_map(self, t: np.ndarray, tf: float) -> tuple[np.ndarray, np.ndarray]:
        """Times ``s(t)`` of the short solution that stand in for ``t ∈ [t0, tf]``, and ``ds/dt``.

        Head ``[t0, t_cut]`` as it is; the tail ``[t_cut, t_end]`` moved to the
        end of ``[t0, tf]``; between them the last period before ``t_cut``
        played ``k`` times, stretched to fill the gap exactly (so that the
        phase at the tail matches), or the robot held at ``t_cut`` if parked.
        """
        t = np.asarray(t, dtype=float)
        tail = self.t_end - self.t_cut
        gap = max(tf - tail - self.t_cut, 0.0)
        s = t.copy()
        rate = np.ones_like(t)
        mid = (t > self.t_cut) & (t < self.t_cut + gap)
        end = t >= self.t_cut + gap
        if self.period is None:
            s[mid], rate[mid] = self.t_cut, 0.0
        elif gap > 0:
            T = self.period
            k = max(1, round(gap / T))
            stretch = gap / k
            s[mid] = self.t_cut - T + T * np.mod((t[mid] - self.t_cut) / stretch, 1.0)
            rate[mid] = T / stretch
        s[end] = t[end] - gap
        return s, rate


def steady_motion(problem: Problem, nodes: Samples) -> SteadyMotion:
    """Find the period of a short-horizon solution's motion (or that it is parked).

    The window is ``[t0 + 0.3 H, tf − 0.15 H]`` (``H`` the short horizon),
    past the start transient and before the end effect. The period is the
    smallest shift ``T`` whose mean squared mismatch ``‖p(t + T) − p(t)‖²``
    is a local minimum below 5 % of the positions' variance in the window and
    within a factor 2 of the smallest such mismatch or below 10⁻³ of the
    variance (a loop that repeats three slightly different laps is taken by
    its lap, not its triple period: the shorter period needs a smaller
    change of horizon in :func:`_match_periods`), refined on the continuous
    path.
    """
    from scipy.interpolate import CubicHermiteSpline

    t0, tf = nodes.t[0], nodes.t[-1]
    H = tf - t0
    w0, w1 = t0 + 0.3 * H, tf - 0.15 * H
    path = CubicHermiteSpline(nodes.t, nodes.p, nodes.u, axis=0)
    tw = np.linspace(w0, w1, 1201)
    pw = path(tw)
    var = float(np.mean(np.sum((pw - pw.mean(axis=0)) ** 2, axis=1)))
    ell = _running_cost(problem, nodes)

    def mean_rate(a: float, b: float) -> float:
        k = (nodes.t >= a) & (nodes.t <= b)
        return float(np.trapezoid(ell[k], nodes.t[k]) / max(nodes.t[k][-1] - nodes.t[k][0], 1e-300))

    if var <= (1e-3 * problem.domain.size) ** 2:
        return SteadyMotion(w1, tf, None, math.sqrt(var), float(np.interp(w1, nodes.t, ell)))
    dt = tw[1] - tw[0]
    shifts = np.arange(3, tw.size // 2)
    E = np.array([np.mean(np.sum((pw[s:] - pw[:-s]) ** 2, axis=1)) for s in shifts])
    minima = [
        i
        for i in range(1, E.size - 1)
        if E[i] <= E[i - 1] and E[i] <= E[i + 1] and E[i] < 0.05 * var
    ]
    if not minima:
        return SteadyMotion(w1, tf, None, math.sqrt(var), float(np.interp(w1, nodes.t, ell)))
    best = min(E[i] for i in minima)
    i = next(i for i in minima if E[i] <= max(2 * best, 1e-3 * var))

    def mismatch(T: float) -> float:  # on the continuous path, for a precise period
        ts = np.linspace(w0, w1 - T, 1201)
        return float(np.mean(np.sum((path(ts + T) - path(ts)) ** 2, axis=1)))

    from scipy.optimize import minimize_scalar

    opt = minimize_scalar(
        mismatch,
        bounds=(shifts[i - 1] * dt, shifts[i + 1] * dt),
        method="bounded",
        options={"xatol": 1e-9 * H},
    )
    T = float(opt.x)
    return SteadyMotion(w1, tf, T, math.sqrt(float(opt.fun)), mean_rate(w1 - T, w1))


def _running_cost(problem: Problem, nodes: Samples) -> np.ndarray:
    """``½ w_u ‖u‖² + tr(MΣ)`` (running cost) or ``½ w_u ‖u‖²`` at the samples."""
    ell = 0.5 * problem.control_weight * np.sum(nodes.u**2, axis=1)
    if problem.cost == "running":
        ell = ell + np.einsum("ij,kji->k", np.asarray(problem.M), nodes.Sigma)
    return ell


# --------------------------------------------------------------------------- the solver


def _ipopt_options(tol: float, max_iter: int, verbose: bool) -> dict[str, Any]:
    return {
        "tol": tol,
        "max_iter": max_iter,
        "mu_strategy": "adaptive",
        "print_level": 5 if verbose else 0,
        "sb": "yes",
    }


def _resolve_starts(problem: Problem, starts: Any) -> list[tuple[str, Trajectory]]:
    """``(name, path)`` pairs from start names and/or paths."""
    available = plain_starts(problem)
    if starts is None:
        return available
    if isinstance(starts, (str, Trajectory)):
        starts = [starts]
    names = dict(available)
    out: list[tuple[str, Trajectory]] = []
    for k, s in enumerate(starts):
        if isinstance(s, Trajectory) and problem.m > 1:  # a team's path, as it is
            out.append((f"path-{k}", s))
        elif isinstance(s, Trajectory):
            out.append((f"path-{k}", path_from_callables(s.p, s.u, problem.t0, problem.tf)))
        elif isinstance(s, str):
            if s not in names:
                raise invalid("starts", f"[{k}] must be one of {sorted(names)}; got {s!r}")
            out.append((s, names[s]))
        else:
            raise TypeError(
                f"starts[{k}] must be a start name or a fieldwatch.Trajectory; "
                f"got {type(s).__name__}"
            )
    if not out:
        raise invalid("starts", "must name at least one start")
    return out


def _record(name: str, horizon: float, nlp: Transcription, res: NLPResult) -> dict[str, Any]:
    return {
        "start": name,
        "horizon": horizon,
        "intervals": nlp.N,
        "nlp_cost": res.cost,
        "status": res.status,
        "iterations": res.iterations,
        "time": res.time,
    }


@dataclass(eq=False)
class _Final:
    """A full-horizon candidate, verified."""

    name: str
    nlp: Transcription
    res: NLPResult
    nodes: Samples
    ev: Any
    figures: dict[str, Any]
    failures: list[str]
    record: dict[str, Any]

    @property
    def ok(self) -> bool:
        return self.res.converged and not self.failures


def solve_direct(
    problem: Problem,
    *,
    starts: Sequence[str | Trajectory] | None = None,
    intervals: int | None = None,
    degree: int = 3,
    tol: float = 1e-8,
    max_iter: int = 1000,
    verbose: bool = False,
    progress: Progress | None = None,
    form: str = "covariance",
    continuation: float | None = None,
    extend: int = 1,
    refine: int = 1,
    time_limit: float | None = None,
    raise_on_failure: bool = False,
) -> Solution:
    """Solve the monitoring problem by Radau collocation and IPOPT (the direct method).

    Minimises cost (4) or (5) subject to ``ṗ = u``, the Riccati equation (6)
    and, where the problem sets them, ``‖u‖ ≤ u_max`` and ``p ∈ Q``; see the
    module docstring for the transcription. A team (``problem.m > 1``): the team's
    model, each robot's ``u_max``, the separation at the nodes; ``p``, ``u``,
    ``lam`` of shape (K, m, 2); no continuation in tf.

    Parameters
    ----------
    problem : Problem
    starts : sequence of str or Trajectory, optional
        Starting paths: names from :func:`plain_starts` (``"stay"``,
        ``"line-0"``, ..., ``"loop"``) or :class:`~fieldwatch.model.trajectory.Trajectory`
        objects. Default: every plain start. No costate guess is needed.
    intervals : int, optional
        Number of uniform mesh intervals; default :func:`default_mesh`
        (graded near t0 where Σ0 decays fast).
    degree : int
        Radau collocation degree ``d`` (the path is piecewise cubic for 3,
        which the evaluator's Hermite spline reproduces exactly).
    tol : float
        IPOPT's tolerance.
    max_iter : int
        IPOPT's iteration limit per solve.
    verbose : bool
        Print IPOPT's own log.
    progress : callable, optional
        Receives one-line messages: which start, then each IPOPT iteration
        (``iter``, objective J, constraint violation).
    form : {"covariance", "information"}
        NLP state for the covariance: ``pack(Σ)`` or ``pack(Σ⁻¹)``.
    continuation : float, optional
        Short horizon (s) for continuation in tf: each start is solved on
        ``[t0, t0 + continuation]`` (at most ``SHORT_MAX_ITER`` iterations),
        its steady motion found (a period, or parking); the best ``extend``
        of them are re-solved on a horizon that leaves room for whole
        periods, extended by them to tf and solved there. Every step is a
        candidate in the diagnostics. Default: 20 s when the horizon is
        longer than 40 s; 0 turns it off.
    extend : int
        Number of short-horizon solutions extended to the full horizon
        (lowest estimated full cost first).
    refine : int
        Mesh refinements (halving every interval) allowed when the NLP's cost
        and the evaluator's differ by more than the verification tolerance.
    time_limit : float or Budget, optional
        Seconds (or a :class:`~fieldwatch.budget.Budget` shared with other
        stages) after which running IPOPT solves are stopped and no new one
        is started; an NLP that could not be built in the time left is not
        built. Answers already found are verified within the budget's grace
        (a stopped IPOPT's last iterate too); the starts not tried are listed
        as such. The solve returns within the limit plus
        :attr:`~fieldwatch.budget.Budget.slack`, ``status`` 3 when the
        limit stopped it.
    raise_on_failure : bool
        Raise :class:`~fieldwatch.errors.SolverError` instead of returning an
        unsuccessful Solution.

    Returns
    -------
    Solution
        ``method="direct"``; ``t`` (K,) are t0 and every Radau point,
        ``p``, ``u`` (K, 2) the collocation path (``u = ṗ``), ``Sigma``
        (K, n, n) and ``trace_MSigma`` (K,) from the evaluator, ``lam``
        (K, 2) and ``Lam`` (K, n, n) the multiplier costates, ``H`` (K,) the
        Hamiltonian (8). ``success`` is True only when IPOPT converged and
        :func:`~fieldwatch.methods.verify.verify_trajectory` found no failure;
        the cost and its parts are the evaluator's. ``verification`` holds
        the evaluator's figures, IPOPT's status and iterations and
        :func:`costate_figures`; ``diagnostics["candidates"]`` every start
        tried (cost, status, iterations, time).
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a fieldwatch.Problem; got {type(problem).__name__}")
    if isinstance(degree, bool) or not isinstance(degree, int) or degree < 2:
        raise invalid("degree", f"must be an integer >= 2; got {degree!r}")
    if intervals is not None and (
        isinstance(intervals, bool) or not isinstance(intervals, int) or intervals < 1
    ):
        raise invalid("intervals", f"must be a positive integer; got {intervals!r}")
    if not (isinstance(tol, (int, float)) and 0 < tol < 1):
        raise invalid("tol", f"must be a number in (0, 1); got {tol!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        raise invalid("max_iter", f"must be a positive integer; got {max_iter!r}")
    if form not in FORMS:
        raise invalid("form", f"must be one of {list(FORMS)}; got {form!r}")
    if continuation is not None and not (
        isinstance(continuation, (int, float)) and continuation >= 0
    ):
        raise invalid("continuation", f"must be a number >= 0; got {continuation!r}")
    if not isinstance(time_limit, Budget) and (
        time_limit is not None and not (isinstance(time_limit, (int, float)) and time_limit > 0)
    ):
        raise invalid("time_limit", f"must be a number > 0; got {time_limit!r}")
    for name, value in (("extend", extend), ("refine", refine)):
        if isinstance(value, bool) or not isinstance(value, int) or value < (name == "extend"):
            raise invalid(name, f"must be an integer >= {int(name == 'extend')}; got {value!r}")
    paths = _resolve_starts(problem, starts)
    check_nlp(problem, 1, degree, None)  # too large even on one interval: before any mesh

    clock = Stopwatch()
    budget = Budget.of(time_limit)
    deadline = budget.deadline
    stops: list[str] = []  # what the time limit stopped, in order (for the message)

    def skip(name: str, horizon: float, why: str) -> None:
        records.append(
            {
                "start": name,
                "horizon": horizon,
                "status": why,
                "cost": None,
                "iterations": 0,
                "time": 0.0,
                "verified": False,
            }
        )

    def out_of_time(name: str, horizon: float) -> bool:
        if not budget.expired():
            return False
        skip(name, horizon, f"not tried: time limit of {budget.limit:g} s reached")
        stops.append(f"time limit of {budget.limit:g} s reached")
        return True

    def start_guess(nlp: Transcription, name: str, path: Trajectory, horizon: float):
        """The start's decision vector, or None (recorded) if it could not be integrated."""
        try:
            return nlp.guess(path, deadline)
        except TooLargeError:
            raise
        except RuntimeError as exc:  # the time limit, or an integrator failure: this start only
            skip(name, horizon, f"not solved: {exc}")
            if isinstance(exc, OutOfTimeError):
                stops.append(str(exc))
            return None

    say = progress or no_progress
    scheme = radau_scheme(degree)
    ipopt = _ipopt_options(tol, max_iter, verbose)
    H_short = continuation
    if H_short is None:
        H_short = CONTINUATION_HORIZON if problem.duration > 2 * CONTINUATION_HORIZON else 0.0
    # a team's steady motion is not sought (steady_motion follows one robot)
    use_continuation = 0 < H_short < problem.duration and intervals is None and problem.m == 1
    records: list[dict[str, Any]] = []
    finals: list[_Final] = []
    diag: dict[str, Any] = {"degree": degree, "form": form, "candidates": records}
    if budget.limit is not None:
        diag["time_limit"] = {"limit": budget.limit, "slack": budget.slack}

    def build(pr: Problem, mesh: np.ndarray, iterations: int = max_iter) -> Transcription:
        return transcribe(
            pr,
            mesh,
            scheme,
            obj_scale=objective_scale(pr, mesh, scheme),
            ipopt={**ipopt, "max_iter": iterations},
            form=form,
            progress=progress,
            budget=budget,
        )

    def try_build(pr: Problem, mesh: np.ndarray, iterations: int = max_iter):
        """:func:`build`, or None when the time left does not allow it (recorded)."""
        try:
            return build(pr, mesh, iterations)
        except OutOfTimeError as exc:
            stops.append(str(exc))
            say(f"direct: {exc}")
            return None

    def finish(name: str, nlp: Transcription, res: NLPResult, record: dict[str, Any]) -> _Final:
        nodes = samples(nlp, res)
        say(f"direct {name}: verifying J = {res.cost:.10g} with the evaluator")
        try:
            ev, figures, failures = verify_trajectory(
                problem, nodes.t, nodes.p, nodes.u, res.cost, deadline=budget.final
            )
        except TooLargeError:
            raise
        except RuntimeError as exc:  # stopped by the time limit, or the evaluator failed
            speed = np.linalg.norm(nodes.u, axis=-1)
            ev, failures = None, [f"not re-costed: {exc}"]
            figures = {
                "cost_solver": res.cost,
                "u_tf_norm": float(np.max(speed[-1])),
                "max_speed": float(speed.max()),
            }
            if isinstance(exc, OutOfTimeError):
                stops.append(str(exc))
        record.update(
            cost=None if ev is None else ev.cost,
            verified=res.converged and not failures,
            failures=list(failures),
        )
        return _Final(name, nlp, res, nodes, ev, figures, failures, record)

    if not use_continuation:
        nlp = try_build(problem, default_mesh(problem, intervals))
        for k, (name, path) in enumerate(paths):
            if nlp is None:
                skip(name, problem.duration, f"not tried: {stops[-1]}")
                continue
            if out_of_time(name, problem.duration):
                continue
            say(f"direct: start {name} ({k + 1}/{len(paths)}), {nlp.N} intervals")
            w0 = start_guess(nlp, name, path, problem.duration)
            if w0 is None:
                continue
            res = solve_nlp(nlp, w0, label=f"direct {name}: ", deadline=deadline)
            rec = _record(name, problem.duration, nlp, res)
            records.append(rec)
            finals.append(finish(name, nlp, res, rec))
    else:
        short = problem.replace(tf=problem.t0 + H_short)
        nlp_short = try_build(short, default_mesh(short), min(max_iter, SHORT_MAX_ITER))
        shorts = []
        for k, (name, path) in enumerate(paths):
            if nlp_short is None:
                skip(name, H_short, f"not tried: {stops[-1]}")
                continue
            if out_of_time(name, H_short):
                continue
            say(
                f"direct: start {name} ({k + 1}/{len(paths)}) on the short horizon "
                f"{H_short:g} s, {nlp_short.N} intervals"
            )
            sp = path_from_callables(path.p, path.u, short.t0, short.tf)
            w0 = start_guess(nlp_short, name, sp, H_short)
            if w0 is None:
                continue
            res = solve_nlp(nlp_short, w0, label=f"direct {name} (short): ", deadline=deadline)
            nodes = samples(nlp_short, res)
            motion = steady_motion(short, nodes)
            # the short solution's cost, plus its steady rate over the added time
            estimate = res.cost + motion.rate * (problem.tf - short.tf)
            rec = _record(name, H_short, nlp_short, res)
            rec.update(period=motion.period, rate=motion.rate, estimated_cost=estimate)
            records.append(rec)
            shorts.append((estimate, name, nodes, motion, res.converged))
        shorts.sort(key=lambda c: (not c[4], c[0]))
        nlp = None  # the full-horizon NLP, built once it is needed (not after the deadline)
        if nlp_short is not None:
            diag["continuation"] = {"short_horizon": H_short, "short_intervals": nlp_short.N}
        for estimate, name, nodes, motion, _ in shorts[:extend]:
            if out_of_time(name, problem.duration):
                continue
            if nlp is None:
                nlp = try_build(problem, default_mesh(problem))
                if nlp is None:
                    skip(name, problem.duration, f"not extended: {stops[-1]}")
                    break
            if motion.period is not None:
                nodes, motion = _match_periods(
                    problem,
                    nodes,
                    motion,
                    lambda pr, mesh: build(pr, mesh, min(max_iter, SHORT_MAX_ITER)),
                    records,
                    name,
                    say,
                    deadline,
                )
            what = "parked" if motion.period is None else f"period {motion.period:.6g} s"
            say(
                f"direct: extending {name} ({what}, estimated J = {estimate:.8g}) to "
                f"{problem.duration:g} s, {nlp.N} intervals"
            )
            w0 = extended_guess(nlp, nodes, lambda t, m=motion: m.time_map(t, problem.tf))
            res = solve_nlp(nlp, w0, label=f"direct {name}: ", deadline=deadline)
            rec = _record(name, problem.duration, nlp, res)
            rec["extended_from"] = float(nodes.t[-1] - nodes.t[0])
            records.append(rec)
            finals.append(finish(name, nlp, res, rec))

    if not finals:
        return _no_answer(problem, diag, clock.elapsed, raise_on_failure, budget, stops)
    best = _choose(finals)
    diag["refined"] = []
    for _ in range(refine):
        if not _mesh_only(best) or out_of_time(best.name, problem.duration):
            break
        old = best.nlp.mesh
        mesh = np.sort(np.concatenate([old, 0.5 * (old[1:] + old[:-1])]))
        try:
            nlp = build(problem, mesh)
        except (OutOfTimeError, TooLargeError) as exc:  # keep the answer found
            skip(best.name, problem.duration, f"not refined: {exc}")
            break
        say(f"direct {best.name}: refining the mesh to {nlp.N} intervals")
        w0 = extended_guess(nlp, best.nodes, lambda t: (t, np.ones_like(t)))
        res = solve_nlp(nlp, w0, label=f"direct {best.name} (refined): ", deadline=deadline)
        rec = _record(best.name, problem.duration, nlp, res)
        rec["refined"] = True
        records.append(rec)
        finals.append(finish(best.name, nlp, res, rec))
        diag["refined"].append(
            {"start": best.name, "intervals": nlp.N, "cost": rec["cost"],
             "verified": bool(rec["verified"]), "failures": rec["failures"]}
        )
        best = _choose(finals)

    sol = _solution(problem, best, diag, clock.elapsed, budget, finals)
    if raise_on_failure and not sol.success:
        raise SolverError(sol.message)
    return sol


def _match_periods(problem, nodes, motion, build, records, name, say, deadline):
    """Re-solve the short problem on ``tf − k T`` so that tiling it adds whole periods.

    Returns the new short solution and its steady motion, or the old ones if
    the horizon already fits, the re-solve failed or there was no time to
    build it; the attempt is recorded.

    Inserting a non-integer number of periods shifts the phase between the
    start transient and the end effect; spread over the inserted loops as a
    stretch, that left IPOPT creeping along the phase direction (a long curved
    valley) for hundreds of iterations on case C. A uniform rescaling of the
    short solution by up to ``T / 2H`` (≈ 5 %) converges in a few tens.
    """
    t0, H = problem.t0, float(nodes.t[-1] - nodes.t[0])
    k = max(1, round((problem.tf - t0 - H) / motion.period))
    H1 = problem.tf - t0 - k * motion.period
    if abs(H1 - H) <= 1e-9 * problem.duration or H1 <= 0.5 * H:
        return nodes, motion
    matched = problem.replace(tf=t0 + H1)
    try:
        nlp_matched = build(matched, default_mesh(matched))
    except OutOfTimeError as exc:
        say(f"direct {name}: not matching the short horizon to {k} periods: {exc}")
        return nodes, motion
    say(f"direct {name}: matching the short horizon to {k} periods: {H1:.6g} s")
    r = H / H1
    w0 = extended_guess(nlp_matched, nodes, lambda t: (t0 + (t - t0) * r, np.full_like(t, r)))
    res = solve_nlp(nlp_matched, w0, label=f"direct {name} (matched): ", deadline=deadline)
    rec = _record(name, H1, nlp_matched, res)
    S1 = samples(nlp_matched, res)
    m1 = steady_motion(matched, S1)
    rec.update(period=m1.period, rate=m1.rate)
    records.append(rec)
    if not res.converged or m1.period is None:
        return nodes, motion
    return S1, m1


def _no_answer(
    problem: Problem,
    diag: dict[str, Any],
    wall: float,
    raise_: bool,
    budget: Budget,
    stops: list[str],
) -> Solution:
    """No full-horizon solve was made (time limit): report the robot held at p0, unverified.

    Its cost is the evaluator's if that fits in the budget's grace, else NaN."""
    why = f" ({stops[0]})" if stops else ""
    fewer = "" if stops and "not built" in stops[0] else ", or give fewer starts"
    message = (
        f"time limit reached before any full-horizon solve{why}; raise time_limit{fewer}"
    )
    if raise_:
        raise SolverError(message)
    path = dict(plain_starts(problem))["stay"]
    t = np.linspace(problem.t0, problem.tf, 201)
    p, u = path.p(t), path.u(t)
    try:
        ev = evaluate(problem, t, p, u, deadline=budget.final)
    except (OutOfTimeError, TooLargeError):
        ev = None
    return Solution.from_evaluation(
        problem,
        "direct",
        Status.TIME_LIMIT,
        message,
        ev,
        t=t,
        p=p,
        u=u,
        kind="none",
        diagnostics=_with_candidates(diag),
        wall_time=wall,
    )


def _outcome(record: dict[str, Any]) -> str:
    """The contract's outcome of one start's record."""
    status = str(record.get("status", ""))
    if status.startswith("not tried"):
        return "not tried"
    if status.startswith("not solved"):
        return "failed"
    if record.get("verified"):
        return "verified"
    return "converged" if status in CONVERGED else "not converged"


def _with_candidates(diag: dict[str, Any]) -> dict[str, Any]:
    """The diagnostics with every start as the contract's candidate record."""
    records = [
        candidate_record(r, start_key="start", outcome=_outcome(r), seconds_key="time")
        for r in diag.get("candidates", [])
    ]
    return {**diag, "candidates": records}


def _mesh_only(f: _Final) -> bool:
    """Converged and re-costed, and failed only the cost agreement: discretisation error,
    which a finer mesh may remove."""
    return (
        f.res.converged
        and f.ev is not None
        and bool(f.failures)
        and all("evaluator cost" in x for x in f.failures)
    )


def _choose(finals: list[_Final]) -> _Final:
    """Lowest verified cost, unless an answer that failed only by discretisation error
    (:func:`_mesh_only`) is cheaper by more than ``SAME_COST_RTOL`` (it is then refined,
    or returned unverified); failing both, the lowest evaluator cost; failing that
    (nothing re-costed in time), the lowest NLP cost."""
    ok = [f for f in finals if f.ok]
    mesh = [f for f in finals if _mesh_only(f)]
    if mesh:
        cheapest = min(mesh, key=lambda f: f.ev.cost)
        if not ok or cheapest.ev.cost < min(f.ev.cost for f in ok) - SAME_COST_RTOL * abs(
            cheapest.ev.cost
        ):
            return cheapest
    if ok:
        return min(ok, key=lambda f: f.ev.cost)
    costed = [f for f in finals if f.ev is not None]
    if costed:
        return min(costed, key=lambda f: f.ev.cost)
    return min(finals, key=lambda f: f.res.cost)


def _solution(
    problem: Problem,
    best: _Final,
    diag: dict[str, Any],
    wall: float,
    budget: Budget,
    finals: Sequence[_Final] = (),
) -> Solution:
    nlp, res, nodes, ev = best.nlp, best.res, best.nodes, best.ev
    verification = dict(best.figures)
    verification.update(
        ipopt_status=res.status,
        ipopt_iterations=res.iterations,
        nlp_min_eig_Sigma=float(np.min(np.linalg.eigvalsh(nodes.Sigma)[:, 0])),
    )
    verification.update(costate_figures(problem, nlp, nodes))
    diag.update(
        chosen=best.name,
        intervals=nlp.N,
        h_min=float(np.min(np.diff(nlp.mesh))),
        h_max=float(np.max(np.diff(nlp.mesh))),
    )
    if ev is None:  # not re-costed (the time limit, or the evaluator failed): the NLP's own Σ
        recost = f"its last iterate {best.failures[0]} (the NLP's own J = {res.cost:.10g})"
    else:
        recost = f"its last iterate re-costed by the evaluator: J = {ev.cost:.10g}"
    timed_out = res.status == "User_Requested_Stop" and budget.expired()
    if best.ok:
        status, message = (
            Status.VERIFIED,
            (
                f"IPOPT converged from start {best.name!r} in {res.iterations} iterations; "
                f"J = {ev.cost:.10g} verified by the evaluator"
            ),
        )
    elif timed_out or (ev is None and "time limit" in best.failures[0]):
        status, message = (
            Status.TIME_LIMIT,
            (
                f"stopped by the time limit of {budget.limit:g} s: IPOPT "
                + ("did not converge" if not res.converged else "converged")
                + f" from {best.name!r} (status {res.status}); {recost}; raise the time "
                "limit (time_limit)"
            ),
        )
    elif not res.converged:
        status, message = (
            Status.NOT_CONVERGED,
            (
                f"IPOPT did not converge from any start (best: {best.name!r}, status "
                f"{res.status}); try more iterations (max_iter), other starts, or a finer mesh"
            ),
        )
    else:
        verified = min((f for f in finals if f.ok), key=lambda f: f.ev.cost, default=None)
        kept = (
            f"; kept before the verified answer from {verified.name!r} "
            f"(J = {verified.ev.cost:.10g}), which costs more"
            if verified is not None and _mesh_only(best)
            else ""
        )
        status, message = (
            Status.NOT_VERIFIED,
            (
                f"best found, optimality not verified: IPOPT converged from {best.name!r} "
                f"on {nlp.N} intervals but verification failed: "
                + "; ".join(best.failures)
                + kept
                + " (try more intervals, refine)"
            ),
        )
    return Solution.from_evaluation(
        problem,
        "direct",
        status,
        message,
        ev,
        t=nodes.t,
        p=nodes.p,
        u=nodes.u,
        Sigma=nodes.Sigma if ev is None else None,
        Lam=nodes.Lam,
        lam=nodes.lam,
        H=hamiltonian(problem, nodes),
        kind="ipopt",
        verification=verification,
        diagnostics=_with_candidates(diag),
        wall_time=wall,
    )


METHODS = {
    "direct": passing(
        solve_direct,
        name="direct",
        kind="solver",
        summary="Radau collocation NLP (CasADi + IPOPT) from several starts; n <= 10",
        needs=("time_limit", "verbose", "progress"),
        teams=True,
    )
}
