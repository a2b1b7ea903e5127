"""A long horizon solved through its turnpike: a short problem, laps inserted, one shooting Newton.

Over a long horizon the optimum of (16) is a transient into a periodic loop, the loop
repeated, and a final leg (a *turnpike*): deviations from the loop decay by its Floquet
multipliers per lap away from both ends (paper-c: 3e-3). So the long problem's optimum,
with k laps cut out of its middle, is — to that decay, compounded — the optimum of the
same problem on a horizon k laps shorter; and conversely. :func:`solve_turnpike` uses
that in four steps:

1. **The short problem**: the horizon ``tf_s = tf − k·T`` (``T`` the period of the
   periodic loop of least average cost, :mod:`~fieldwatch.methods.periodic_gradient`;
   ``SHORT_LAPS`` laps or so are left), solved by the gradient method from the loop
   flown from p0 (the loop's basin), then by multiple shooting of (16)
   (:mod:`~fieldwatch.methods.shooting`) from that answer with costates swept.
2. **The fit**: the short optimum's middle follows a periodic orbit of (16) whose
   period ``T_s`` depends on ``tf_s`` (its energy H adjusts to fit the legs' phases);
   the long problem needs ``tf_s + k·T_s = tf``. That scalar equation is solved by the
   secant method in ``tf_s``, each step a shooting Newton from the previous solution
   stretched (steps capped at ``FIT_STEP`` of the horizon, halved when Newton fails).
3. **The insertion**: the short solution up to a node ``t_c`` mid-horizon, k copies of
   its own lap from ``t_c`` (its return to ``y(t_c)`` is measured), and the rest of
   it shifted by ``k·T_s``: a start for the long horizon whose defects are the short
   solution's distance from its own periodic orbit.
4. **The long problem**: one shooting Newton on the whole horizon (it converges in
   one or two iterations from that start), verified as every PMP answer
   (:func:`verify_shot`).

Where any step fails, :func:`solve_turnpike` says which and why (a Solution that is not
successful); ``auto`` then falls back on the gradient method over the whole horizon.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize_scalar

from ..budget import Budget, OutOfTimeError, TooLargeError, check_memory
from ..model.pmp import NecessaryConditions
from ..model.problem import Problem
from ..model.trajectory import path_from_samples
from .contract import Status
from .periodic import tiled_loop
from .result import Solution
from .shooting import (
    INTEGRATION_TOL,
    NEWTON_TOL,
    Shooting,
    place_nodes,
    spectral_radius,
    state_scale,
    swept_states,
)
from .verify import Progress, Stopwatch, no_progress, verify_pmp

#: laps left in the short problem (its horizon is ``tf − k·T`` with this many laps or more)
SHORT_LAPS = 9
#: what half the short problem's laps must shrink a deviation from the loop to
LAP_DECAY = 1e-8
#: the fit's largest step in the short horizon, as a fraction of it
FIT_STEP = 0.006
#: the fit stops when ``|tf_s + k·T_s − tf|`` is below this fraction of T
FIT_TOL = 1e-7
#: the short optimum's own lap must return this close to its start (largest scaled
#: component): the laps inserted are that lap, so this is their defect
LAP_RETURN_TOL = 1e-4
#: a fit step whose |g| grows by more than this (fraction of T) past 1.5 times the last
#: jumped to another branch and is refused; a fit stalled within it is close enough
FIT_JUMP = 1e-4
#: secant steps at most
FIT_ITERATIONS = 25
#: the short problem's gradient solve ends on one grid of this step (s), descended to its
#: own stopping rule (from the answer on a grid 8 times coarser): the cost is flat along
#: the loop's phase, so a refinement that stops when J settles leaves the path off along
#: it, where Newton crawls; on paper-c Newton converges in 5 iterations from Δt = 0.005
#: and did not from the refined answer (J within 1e-9) in 30
SHORT_DT = 0.005
#: a seed's join phase on the loop: seed · GOLDEN mod 1
GOLDEN = 0.6180339887498949
#: where Newton does not converge from the gradient answer on Δt = SHORT_DT, the gradient
#: method goes on from it on a grid this many times finer (paper-c, seed 1's join phase:
#: Newton crawls at 3.5e-3 from 5 ms and converges in 15 iterations from 2.5 ms; a grid
#: 4 times finer helped in none of the cases tried, at 10 s more)
SHORT_REFINEMENTS = (1, 2)
#: the short problem's costate sweep: samples per second
SWEEP_RATE = 200


class TurnpikeError(RuntimeError):
    """A step of the turnpike construction failed (its message says which)."""


def solve_turnpike(
    problem: Problem,
    loop: Solution,
    *,
    budget: Budget | None = None,
    progress: Progress | None = None,
    seed: int = 0,
) -> Solution:
    """The long horizon's optimum through its turnpike (module docstring), PMP-verified.

    Parameters
    ----------
    problem : Problem
        One robot, running cost, no constraints (eq. (16) as it stands).
    loop : Solution
        A verified periodic loop, ``t`` from 0 to T, ``p``, ``u``
        (:func:`~fieldwatch.methods.periodic_gradient.solve_periodic_gradient`).
    budget : Budget, optional
    progress : callable, optional
    seed : int
        Where the short problem's start joins the loop: 0, at the loop's point nearest
        p0; any other seed, at the fraction ``seed·φ mod 1`` of the lap (φ the golden
        ratio's fractional part: seeds spread over the lap). Different joins can lead
        to different transients, i.e. different local optima (a global search's starts).

    Returns
    -------
    Solution
        ``method="turnpike"``; VERIFIED with the long horizon's PMP answer, or
        unsuccessful with the step that failed in its message.
        ``diagnostics["turnpike"]`` records every step (horizons, periods, Newton
        iterations, seconds).
    """
    say = progress or no_progress
    budget = budget or Budget.of(None)
    clock = Stopwatch()
    record: dict[str, Any] = {}
    try:
        shot, sh = _solve(problem, loop, budget, say, record, seed)
    except (TurnpikeError, OutOfTimeError, TooLargeError, ValueError, np.linalg.LinAlgError) as exc:
        timed_out = isinstance(exc, OutOfTimeError)
        status = Status.TIME_LIMIT if timed_out else Status.NOT_CONVERGED
        return Solution.nothing(
            problem, "turnpike", status, f"turnpike: {exc}",
            diagnostics={"turnpike": record}, wall_time=clock.elapsed,
        )  # fmt: skip
    return verify_shot(problem, sh, shot.Y, budget=budget, record=record, clock=clock)


def _solve(problem: Problem, loop: Solution, budget: Budget, say: Progress, record: dict, seed=0):
    T = float(loop.t[-1] - loop.t[0])
    laps = short_laps((loop.diagnostics.get("periodic") or {}).get("floquet_spectral_radius"))
    k = int(np.floor((problem.duration - laps * T) / T))
    if k < 1:
        raise TurnpikeError(f"the horizon holds fewer than {laps + 1} laps of T = {T:.4g} s")
    tf_s = problem.tf - k * T
    record.update(period=T, laps_inserted=k, short_horizon_start=tf_s - problem.t0)
    # 1. the short problem: the gradient method from the loop, then shooting
    short = problem.replace(tf=tf_s)
    say(f"turnpike: the short problem ({tf_s - problem.t0:.4g} s: {k} laps of the loop cut out)")
    clock = Stopwatch()
    from .gradient import solve_gradient

    phase = None if not seed else (seed * GOLDEN) % 1.0
    record.update(seed=seed, join_phase=phase)
    start = tiled_loop(loop.t, loop.p, loop.u, short.t0, short.tf, start=short.p0, phase=phase)
    steps = int(np.ceil(short.duration / SHORT_DT))  # one fine grid: see SHORT_DT
    coarse = solve_gradient(
        short, starts=[("turnpike", start)], steps=max(steps // 8, 50), max_levels=1,
        time_limit=budget,
    )  # fmt: skip
    if not coarse.cost == coarse.cost:
        raise TurnpikeError(f"the short problem's gradient solve gave no answer ({coarse.message})")
    budget.check("the turnpike's short problem")
    g = coarse
    tries = []
    for factor in SHORT_REFINEMENTS:  # Newton from finer and finer gradient answers
        budget.check("the turnpike's short problem")
        g = solve_gradient(
            short, starts=[("the coarser grid's answer", path_from_samples(g.t, g.p, g.u))],
            steps=steps * factor, max_levels=1, time_limit=budget,
        )  # fmt: skip
        if not g.cost == g.cost:
            raise TurnpikeError(f"the short problem's gradient solve gave no answer ({g.message})")
        budget.check("the turnpike's short problem")
        shot, sh = _shoot_from_path(short, path_from_samples(g.t, g.p, g.u), budget, say)
        tries.append(
            {"steps": steps * factor, "gradient_cost": g.cost, "newton_iterations": shot.iterations,
             "residual": shot.residual, "converged": shot.converged}
        )  # fmt: skip
        if shot.converged:
            break
        say(
            f"turnpike: shooting did not converge from the gradient answer on {steps * factor} "
            f"steps (residual {shot.residual:.1e}); refining"
        )
    record.update(short_tries=tries, short_gradient_cost=g.cost, short_seconds=clock.elapsed)
    if not shot.converged:
        raise TurnpikeError(
            "shooting did not converge on the short problem from the gradient answers on "
            + ", ".join(f"{t['steps']}" for t in tries)
            + f" steps (last residual {shot.residual:.2e})"
        )
    # 2. the fit tf_s + k·T_s = tf
    clock = Stopwatch()
    shot, sh, Ts, ic, dense = _fit(problem, shot, sh, k, T, budget, say, record)
    record.update(short_horizon=sh.problem.duration, short_period=Ts, fit_seconds=clock.elapsed)
    # 3. the insertion, 4. the long Newton
    clock = Stopwatch()
    tau, Y = _insert(problem, sh, shot.Y, ic, Ts, k, dense)
    scale = np.maximum(sh.scale, state_scale(Y))
    d = scale.size
    check_memory(  # the stages' derivatives dominate: (12 + 4)·S·d² doubles
        16.0 * (tau.size - 1) * d * d * 8.0,
        f"multiple shooting on {tau.size - 1:,} segments of {d} unknowns",
        "use a shorter horizon",
    )
    long = Shooting(problem, tau, scale)
    say(
        f"turnpike: {k} laps of T_s = {Ts:.6g} s inserted; shooting on the whole horizon "
        f"({tau.size - 1} segments)"
    )
    shot = long.newton(Y, deadline=budget.deadline, progress=say)
    record.update(
        long_newton_iterations=shot.iterations,
        long_residuals=shot.history,
        long_seconds=clock.elapsed,
        segments=tau.size - 1,
    )
    if not shot.converged:
        raise TurnpikeError(
            f"shooting on the whole horizon did not converge from the inserted laps "
            f"(residual {shot.residual:.2e} after {shot.iterations} iterations)"
        )
    return shot, long


def short_laps(floquet_radius: float | None) -> int:
    """Laps the short problem keeps: ``SHORT_LAPS``, or more where the loop contracts slowly,
    so that half of them shrink a deviation by ``LAP_DECAY`` (Floquet radius μ:
    ``μ^(laps/2) ≤ LAP_DECAY``; paper-c's μ = 3.1e-3 needs 7, paper-c with R = 1,
    μ = 4.7e-2, needs 13, where 9 left its mid-horizon lap 1.2e-4 from closing)."""
    if floquet_radius is None or not 0.0 < floquet_radius < 1.0:
        return SHORT_LAPS
    need = int(np.ceil(2.0 * np.log(LAP_DECAY) / np.log(floquet_radius)))
    return max(SHORT_LAPS, need)


def _shoot_from_path(problem: Problem, path, budget: Budget, say: Progress):
    """Shooting Newton from a path: Σ swept forward, Λ and λ backward
    (:func:`~fieldwatch.methods.shooting.swept_states`), on a fine grid."""
    nc = NecessaryConditions(problem)
    fine = np.linspace(problem.t0, problem.tf, int(np.ceil(problem.duration * SWEEP_RATE)) + 1)
    y = swept_states(problem, path, fine, deadline=budget.deadline)
    tau = place_nodes(fine, spectral_radius(nc, y))
    Y = CubicSpline(fine, y, axis=0)(tau)
    sh = Shooting(problem, tau, state_scale(y))
    shot = sh.newton(Y, max_iterations=12, deadline=budget.deadline)
    if not shot.converged:  # a crawl along the loop's phase: let the horizon slide
        say(
            f"turnpike: shooting on the short problem stalls at {shot.residual:.1e}; "
            "again with its horizon free"
        )
        shot, sh = sh.newton_free_horizon(Y, deadline=budget.deadline)
    return shot, sh


def _period(sh: Shooting, Y: np.ndarray, T: float):
    """The short solution's own lap: the time ``T_s`` after which it returns closest to
    ``y(t_c)`` (scaled), that distance, the index of the node ``t_c`` mid-horizon, and the
    solution's dense interpolant (:meth:`~fieldwatch.methods.shooting.Shooting.dense`)."""
    dense = sh.dense(Y)
    tau = sh.tau
    mid = tau[0] + 0.5 * (tau[-1] - tau[0] - T)
    ic = int(np.argmin(np.abs(tau - mid)))
    tc = tau[ic]
    y0 = Y[ic]

    def dist(t):
        return float(np.max(np.abs((dense(t) - y0) / sh.scale)))

    res = minimize_scalar(
        dist, bounds=(tc + 0.8 * T, tc + 1.2 * T), method="bounded", options={"xatol": 1e-12}
    )
    return float(res.x - tc), float(res.fun), ic, dense


def _fit(problem, shot, sh, k, T, budget, say, record):
    """Step 2: the secant method on ``g(tf_s) = tf_s + k·T_s(tf_s) − tf``."""
    t0 = problem.t0
    Ts, gap, ic, dense = _period(sh, shot.Y, T)
    if not gap <= LAP_RETURN_TOL:
        raise TurnpikeError(
            f"the short problem's optimum does not settle on a loop: a lap after mid-horizon "
            f"it comes back no closer than {gap:.1e} (scaled) to where it was"
        )
    h = sh.problem.tf
    hist = [(h, h + k * Ts - problem.tf)]
    slope = 1.0 + k * T / (h - t0)  # T_s grows by about 1/(laps of the short horizon)
    for _ in range(FIT_ITERATIONS):
        x1, g1 = hist[-1]
        if abs(g1) <= FIT_TOL * T:
            break
        if len(hist) > 1 and hist[-1][0] != hist[-2][0]:
            slope = (g1 - hist[-2][1]) / (x1 - hist[-2][0])
        cap = FIT_STEP * (x1 - t0)
        dx = float(np.clip(-g1 / slope, -cap, cap))
        accepted = False
        while True:
            budget.check("the turnpike's fit")
            x = x1 + dx
            trial = sh.stretched(x - t0)  # stretched nodes, the same node values
            new = trial.newton(shot.Y, max_iterations=8, deadline=budget.deadline)
            if new.converged:
                Ts_new, gap_new, ic_new, dense_new = _period(trial, new.Y, T)
                g_new = x + k * Ts_new - problem.tf
                # a step that jumped to another branch (its own lap another) is refused
                if gap_new <= LAP_RETURN_TOL and abs(g_new) <= 1.5 * abs(g1) + FIT_JUMP * T:
                    accepted = True
                    break
            dx /= 2
            if abs(dx) < 1e-6 * T and abs(g1) <= FIT_JUMP * T:  # close enough: the long
                break  # Newton takes up the rest (a stretch of FIT_JUMP·T over k laps)
            if abs(dx) < 1e-6 * T:
                raise TurnpikeError(
                    f"the fit of the short horizon stalled at {x1 - t0:.6g} s "
                    f"(|tf_s + k·T_s − tf| = {abs(g1):.2e} s)"
                )
        if not accepted:  # stalled close to the root: keep the last accepted solution
            break
        shot, sh = new, trial
        Ts, gap, ic, dense = Ts_new, gap_new, ic_new, dense_new
        hist.append((x, g_new))
    else:
        record.update(fit_history=hist)
        raise TurnpikeError(
            f"the fit did not converge in {FIT_ITERATIONS} steps (short horizon "
            f"{hist[-1][0] - t0:.6g} s, |tf_s + k·T_s − tf| = {abs(hist[-1][1]):.2e} s)"
        )
    record.update(
        fit_steps=len(hist) - 1, fit_residual=abs(hist[-1][1]), lap_return_gap=gap, fit_history=hist
    )
    say(
        f"turnpike: short horizon fitted to {sh.problem.duration:.8g} s "
        f"(T_s = {Ts:.8g} s, {len(hist) - 1} steps)"
    )
    return shot, sh, Ts, ic, dense


def _insert(problem, sh, Y, ic, Ts, k, dense):
    """Step 3: nodes and node values over the whole horizon (k laps inserted at the node
    ``t_c = sh.tau[ic]``, their values from the short solution's ``dense`` interpolant)."""
    tau_s = sh.tau
    tc = tau_s[ic]
    lap = tau_s[(tau_s >= tc) & (tau_s < tc + Ts - 1e-9)] - tc  # one lap's node offsets
    mid = (tc + (np.arange(k)[:, None] * Ts + lap[None, :])).ravel()
    tau = np.concatenate([tau_s[:ic], mid, tau_s[ic:] + k * Ts])
    tau[-1] = problem.tf
    Yl = dense(tc + lap)
    Yn = np.concatenate([Y[:ic], np.tile(Yl, (k, 1)), Y[ic:]])
    if not np.all(np.diff(tau) > 0):
        raise TurnpikeError("the inserted laps' nodes are not increasing")
    return tau, Yn


def verify_shot(
    problem: Problem,
    sh: Shooting,
    Y: np.ndarray,
    *,
    budget: Budget,
    record: dict,
    clock: Stopwatch,
    method: str = "turnpike",
) -> Solution:
    """A converged shooting solution as a Solution, with the checks of a PMP answer.

    Figures: ``shooting_residual`` (largest scaled defect and boundary residual),
    ``shooting_integration_error`` (step doubling, scaled), ``shooting_segments``,
    ``hamiltonian_relative_drift`` (over every step), ``u_tf_norm``, and the
    evaluator's and the PMP checks (:func:`~fieldwatch.methods.verify.verify_pmp`).
    """
    nc = sh.nc
    L = nc.layout
    t, y, Jseg = sh.samples(Y)
    Sigma, p, Lam, lam = L.split(y.T)
    u = nc.control(lam)
    cost = float(np.sum(Jseg))
    if not nc.running:  # eq. (5): the terminal term
        cost += float(np.einsum("ij,ji->", np.asarray(problem.M), Sigma[-1]))
    ev, figures, failures, H = verify_pmp(problem, nc, t, y.T, cost, deadline=budget.final)
    drift = figures["hamiltonian_relative_drift"]
    r, _ = sh.residual(Y, jacobian=False)
    residual = float(np.max(np.abs(r)))
    err = sh.integration_error(Y)
    figures.update(
        shooting_residual=residual,
        shooting_integration_error=err,
        shooting_segments=int(sh.tau.size - 1),
    )
    if not residual <= 10 * NEWTON_TOL:
        failures.append(f"shooting residual {residual:.2e} (> {10 * NEWTON_TOL:g})")
    if not err <= INTEGRATION_TOL:
        failures.append(f"integration error {err:.2e} by step doubling (> {INTEGRATION_TOL:g})")
    ok = not failures
    status = Status.VERIFIED if ok else Status.NOT_VERIFIED
    message = (
        f"PMP-verified by multiple shooting of (16) ({sh.tau.size - 1} segments; defects "
        f"{residual:.1e}, integration error {err:.1e}, H drift {drift:.1e})"
        if ok
        else "multiple shooting converged, not verified: " + "; ".join(failures)
    )
    return Solution.from_evaluation(
        problem, method, status, message, ev,
        t=t, p=p, u=u, Sigma=Sigma, Lam=Lam, lam=lam, H=H, kind="pmp",
        verification=figures, diagnostics={"turnpike": record},
        wall_time=clock.elapsed,
    )  # fmt: skip
