"""``fieldwatch mission``: a simulated deployment that re-plans as it flies and learns its model.

A plan made once, on a model guessed before the mission, goes stale in flight. A mission
closes the loop, as a receding-horizon controller does:

1. the robot flies its current plan for ``replan_every`` seconds and takes a reading per
   robot per step ``h`` (a reading averaged over its step: noise ``R/h``, as
   ``fieldwatch estimate`` defines a continuous sensor's reading);
2. every ``refit_every`` seconds its model ``(A, Q, R)`` is fitted again to all readings so
   far (:func:`fieldwatch.model.likelihood.fit_model`, warm-started from the last fit). The
   fit is made on the readings before the last interval, and it replaces the model only
   where those readings reject the current one (a likelihood-ratio test at ``LR_LEVEL``)
   *and* it predicts the last interval's readings better than the current model
   (:meth:`Mission.refit`). A fit to a few readings is noisy, and on a flat likelihood
   the χ² test over-rejects; the held-out readings are the check a fit cannot fit to;
3. every ``replan_every`` seconds (from the start on) it re-plans the next ``horizon``
   seconds (or the rest) from where it is and what it knows: the problem of the window
   ``[τ, τ + H]`` with ``p0`` the robot's position and ``Σ0`` its filter's covariance at
   ``τ`` under the current model, solved by the gradient method within ``plan_seconds`` of
   compute (the robot flies on meanwhile), from the last plan shifted in time. The first
   plan it starts from is the open-loop plan, made before the mission on the prior.

:class:`Mission` is the robot's side (its model, readings, filter and plan): the piece a
robot's own loop (a ROS 2 node) calls: :meth:`Mission.add_readings`,
:meth:`Mission.refit`, :meth:`Mission.replan`. :class:`World` is the field as it really
is (the *truth*: the same basis, other A, Q, R), which the robot never sees.
:func:`run_mission` compares, on the same seeds (the same field and the same sensor noise
for every strategy):

- ``adaptive``: the loop above;
- ``open_loop``: the plan made once on the prior model, flown, filtered on the prior;
- ``oracle``: the plan made once on the true model, filtered on it (a lower bound);
- ``baseline``: the best baseline patrol on the prior model, filtered on the prior;

each by the *measured* field error ``∫∫ (φ̂ − φ)² dq dt = ∫ eᵀ M e dt`` (Theorem 1's
integrand, ``e = x̂ − x`` at every reading), its mean over seeds and standard error.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..errors import InputError, invalid
from ..methods.verify import Progress, no_progress
from ..model.kalman import Readings, discretize, estimate
from ..model.problem import Problem
from ..model.trajectory import Trajectory, path_from_samples

#: the default re-plan interval is this fraction of the horizon
DEFAULT_REPLANS = 10
#: the default planning window is this many re-plan intervals (or the rest of the horizon)
DEFAULT_WINDOW = 4
#: the default step gives at most this many readings per robot per re-plan interval (fewer
#: where the problem's fastest rate allows a longer step: simulation.default_dt)
READINGS_PER_INTERVAL = 100
#: a re-plan's compute limit, as a fraction of the interval (the fit and the filter take
#: some of the rest)
PLAN_SHARE = 0.6
#: a re-plan's gradient method stops when J moves less than this (relative) between grids
PLAN_TOL = 1e-4
#: a re-fitted model is adopted when the readings reject the current one at this level
#: (likelihood ratio against χ² with as many degrees of freedom as parameters fitted)
LR_LEVEL = 0.95
#: the mission's summary keys, one per strategy
STRATEGIES = ("adaptive", "open_loop", "oracle", "baseline")


# --------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class MissionSettings:
    """How the mission flies: every field in seconds.

    Attributes
    ----------
    replan_every : float
        ``S``: the robot re-plans every S seconds (and flies S seconds of each plan).
    horizon : float
        ``H``: each plan covers the next H seconds, or the rest of the mission.
    refit_every : float or None
        The model is fitted again every this many seconds; None: never (the robot keeps
        its prior).
    step : float
        ``h``: one reading per robot per step; divides ``S``.
    plan_seconds : float
        Compute allowed for one re-plan's solve (the robot flies on meanwhile; the fit and
        the filter must fit in the rest of ``S`` for the loop to keep up).
    """

    replan_every: float
    horizon: float
    refit_every: float | None
    step: float
    plan_seconds: float

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def mission_settings(
    problem: Problem,
    *,
    replan_every: float | None = None,
    horizon: float | None = None,
    refit_every: float | None = None,
    refit: bool = True,
    step: float | None = None,
    plan_seconds: float | None = None,
) -> MissionSettings:
    """The settings, defaults filled and checked (InputError naming the field).

    Defaults: ``replan_every`` a tenth of the horizon, ``horizon`` four intervals,
    ``refit_every`` the re-plan interval (``refit=False``: never), ``step`` the longer of
    the problem's fastest rate's (:func:`fieldwatch.model.simulation.default_dt`) and a
    ``READINGS_PER_INTERVAL``-th of the interval (divided evenly into it),
    ``plan_seconds`` ``PLAN_SHARE`` of the interval.
    """
    from ..model.simulation import default_dt

    D = problem.duration
    S = D / DEFAULT_REPLANS if replan_every is None else _seconds(replan_every, "replan_every")
    if not S <= D * (1 + 1e-12):
        raise invalid("replan_every", f"must be at most the horizon tf − t0 = {D:g} s; got {S:g}")
    H = DEFAULT_WINDOW * S if horizon is None else _seconds(horizon, "horizon")
    if H < S * (1 - 1e-12):
        raise invalid(
            "horizon",
            f"must be at least replan_every = {S:g} s (a plan must cover the flight until "
            f"the next one); got {H:g}",
        )
    if step is None:
        h0 = max(default_dt(problem), S / READINGS_PER_INTERVAL)
        step = S / math.ceil(S / h0 - 1e-9)
    else:
        step = _seconds(step, "step")
        k = S / step
        if abs(k - round(k)) > 1e-9 * k or round(k) < 1:
            raise invalid("step", f"must divide replan_every = {S:g} s; got {step:g}")
    if refit and refit_every is None:
        refit_every = S
    if refit_every is not None:
        refit_every = _seconds(refit_every, "refit_every")
    plan_seconds = (
        PLAN_SHARE * S if plan_seconds is None else _seconds(plan_seconds, "plan_seconds")
    )
    if H < 2 * step or S < step:
        raise invalid("horizon", f"{H:g} s is too short to plan on steps of {step:g} s")
    return MissionSettings(float(S), float(H), refit_every, float(step), float(plan_seconds))


def _seconds(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise invalid(name, f"must be a number of seconds > 0; got {value!r}")
    if not math.isfinite(value):
        raise invalid(name, f"must be finite; got {value!r}")
    return float(value)


def check_truth(prior: Problem, truth: Problem) -> None:
    """The truth must be the prior's field with other dynamics and noise: the same basis,
    domain, robots and horizon (InputError naming ``truth`` and what differs)."""
    b, c = prior.basis, truth.basis
    same = (
        b.n == c.n
        and np.allclose(b.centres, c.centres, rtol=0, atol=1e-12 * max(1.0, prior.domain.size))
        and b.sigma == c.sigma
        and b.K == c.K
    )
    if not same:
        raise InputError(
            f"truth: the basis must be the scenario's (the robot's model and the field share "
            f"it); the truth has n = {c.n}, sigma = {c.sigma:g}, K = {c.K:g}, the scenario "
            f"n = {b.n}, sigma = {b.sigma:g}, K = {b.K:g} (or other centres)",
            param="truth",
        )
    if truth.m != prior.m:
        raise InputError(f"truth: {truth.m} robots, the scenario {prior.m}", param="truth")
    if (truth.t0, truth.tf) != (prior.t0, prior.tf):
        raise InputError(
            f"truth: the horizon [{truth.t0:g}, {truth.tf:g}] is not the scenario's "
            f"[{prior.t0:g}, {prior.tf:g}]",
            param="truth",
        )


# --------------------------------------------------------------------------- the world


class World:
    """The field as it really is, for one seed.

    The weights ``x`` are sampled exactly under the truth's A and Q (Van Loan,
    :func:`~fieldwatch.model.kalman.discretize`) at the grid times ``t_k = t0 + k h`` and
    the midpoints ``s_k = t_k + h/2``, from ``x(t0) ~ N(0, Σ0)``; each reading's standard
    noise ``ε_{k,j}`` is drawn once. A reading at step k by robot j at ``q`` is
    ``C(q) x(s_k) + √(R_j/h) ε_{k,j}``. Every strategy therefore meets the same field and
    the same noise: their differences are paired.
    """

    def __init__(self, truth: Problem, step: float, seed: int):
        self.truth, self.h = truth, float(step)
        self.N = int(round(truth.duration / self.h))
        rng = np.random.default_rng(np.random.SeedSequence(int(seed)))
        n = truth.n
        F, Qh = discretize(np.asarray(truth.A), np.asarray(truth.Q), self.h / 2)
        Lq = np.linalg.cholesky(Qh + 1e-300 * np.eye(n))
        x = np.linalg.cholesky(np.asarray(truth.Sigma0)) @ rng.standard_normal(n)
        mids = np.empty((self.N, n))
        for k in range(self.N):  # t_k -> s_k -> t_{k+1}
            x = F @ x + Lq @ rng.standard_normal(n)
            mids[k] = x
            x = F @ x + Lq @ rng.standard_normal(n)
        self.x_mid = mids
        self.eps = rng.standard_normal((self.N, truth.m))
        self.noise_sd = np.sqrt(np.atleast_1d(np.diag(np.atleast_2d(truth.R_matrix))) / self.h)
        self.t_mid = truth.t0 + self.h * (np.arange(self.N) + 0.5)

    def readings(self, k0: int, k1: int, positions: np.ndarray) -> np.ndarray:
        """Readings of steps ``k0 … k1−1`` at ``positions`` (k1−k0, m, 2): shape (k1−k0, m)."""
        C = self.truth.basis.C(positions)  # (K, m, n)
        signal = np.einsum("kmn,kn->km", C, self.x_mid[k0:k1])
        return signal + self.noise_sd[None, :] * self.eps[k0:k1]

    def error(self, k0: int, xhat: np.ndarray) -> np.ndarray:
        """``eᵀMe`` at the midpoints from step ``k0`` on, for estimates ``xhat`` (K, n)."""
        e = xhat - self.x_mid[k0 : k0 + len(xhat)]
        return np.einsum("ki,ij,kj->k", e, self.truth.gram, e)


# --------------------------------------------------------------------------- the robot


@dataclass
class PlanRecord:
    """One re-plan: when, from where, its window's cost, its solve's seconds and the whole
    cycle's (fit, filter and solve: what must keep up with the robot)."""

    time: float
    start: list
    until: float
    cost: float
    seconds: float
    status: str
    message: str
    #: the whole cycle: the fit (when due), the filter and the solve
    cycle_seconds: float = 0.0


class Mission:
    """The robot's side of a mission: its model, its readings, its filter, its plan.

    Parameters
    ----------
    problem : Problem
        The scenario: its basis, domain, robots, horizon and cost, and its A, Q, R and
        Σ0 as the prior model.
    settings : MissionSettings
    initial_plan : Trajectory, optional
        A plan made before the mission (on the prior, with no time limit: fieldwatch's
        default solve of the whole horizon); the first re-plan starts from it.
    progress : callable, optional

    Examples
    --------
    ::

        mission = Mission(problem, mission_settings(problem, replan_every=5.0))
        plan = mission.replan(problem.t0, problem.p0)
        # ... fly, then for each reading:
        mission.add_readings(t, p, y)
        mission.refit(now)
        plan = mission.replan(now, position)
    """

    def __init__(self, problem: Problem, settings: MissionSettings, *,
                 initial_plan: Trajectory | None = None,
                 progress: Progress = no_progress):  # fmt: skip
        self.prior = problem
        self.model = problem
        self.settings = settings
        self.progress = progress
        self._t: list[np.ndarray] = []
        self._p: list[np.ndarray] = []
        self._y: list[np.ndarray] = []
        self._robot: list[np.ndarray] = []
        self.plan: Trajectory | None = initial_plan
        self.plans: list[PlanRecord] = []
        self.fits: list[dict[str, Any]] = []
        self._last_fit = None
        self._last_refit = problem.t0

    # ---------------------------------------------------------------- readings

    def add_readings(self, t: Any, p: Any, y: Any, robot: Any = None) -> None:
        """Readings ``(t, p, y)`` (and a team's ``robot``, 1 … m), in time order, after
        those already given."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        self._t.append(t)
        self._p.append(np.asarray(p, dtype=float).reshape(t.size, 2))
        self._y.append(np.atleast_1d(np.asarray(y, dtype=float)))
        self._robot.append(np.ones(t.size, int) if robot is None else np.asarray(robot, int))

    @property
    def readings(self) -> Readings | None:
        """Every reading so far (None before the first)."""
        if not self._t:
            return None
        robot = np.concatenate(self._robot) if self.prior.m > 1 else None
        return Readings(np.concatenate(self._t), np.concatenate(self._p),
                        np.concatenate(self._y), robot)  # fmt: skip

    def filter_model(self) -> Problem:
        """The current model as the filter runs it: from the prior's ``t0`` and ``Σ0``."""
        return dataclasses.replace(self.model, Sigma0=self.prior.Sigma0, t0=self.prior.t0,
                                   tf=self.prior.tf)  # fmt: skip

    def estimate(self):
        """The filter under the current model over every reading
        (:func:`fieldwatch.model.kalman.estimate`); None before the first reading. Kept
        until a reading or the model changes (a cycle reads it twice: the error after the
        flight, the covariance at the re-plan)."""
        count = sum(t.size for t in self._t)
        cached = getattr(self, "_estimate", None)  # (count, model, estimate)
        if cached is None or cached[0] != count or cached[1] is not self.model:
            readings = self.readings
            est = None if readings is None else estimate(self.filter_model(), readings)
            self._estimate = cached = (count, self.model, est)
        return cached[2]

    def covariance_at(self, now: float) -> np.ndarray:
        """The filter's covariance at ``now`` under the current model (predicted from the
        last reading)."""
        est = self.estimate()
        model = self.filter_model()
        if est is None:
            t_last, P = model.t0, np.asarray(model.Sigma0)
        else:
            t_last, P = float(est.t[-1]), est.P[-1]
        if now > t_last:
            F, Qd = discretize(np.asarray(model.A), np.asarray(model.Q), now - t_last)
            P = F @ P @ F.T + Qd
        return 0.5 * (P + P.T)

    # ---------------------------------------------------------------- the model

    def refit(self, now: float, *, force: bool = False) -> bool:
        """Fit the model again (due every ``refit_every`` seconds, or ``force``); True when
        the model changed.

        The fit is made on the readings before the last interval and tested on that
        interval's: it is adopted where (1) the readings it was fitted on reject the
        current model (a likelihood-ratio test at ``LR_LEVEL``) and (2) it predicts the
        held-out readings better than the current model does (their log-likelihood given
        the earlier ones). A fit to a few readings is noisy, and on a flat likelihood the
        χ² test over-rejects; the held-out readings are the check it cannot fit to. An
        unconverged fit, or too few readings before the last interval, keeps the model.
        """
        from scipy.stats import chi2

        from ..model.likelihood import fit_model, loglik

        every = self.settings.refit_every
        if every is None and not force:
            return False
        if not force and now - self._last_refit < every * (1 - 1e-9):
            return False
        readings = self.readings
        n_params = 2 * self.prior.n + self.prior.m
        if readings is None:
            return False
        recent = int(np.sum(readings.t > now - self.settings.replan_every))
        if len(readings) - recent <= 3 * n_params or recent < 1:
            return False
        self._last_refit = now
        start = self._last_fit if self._last_fit is not None else self.model
        clock = time.perf_counter()
        try:
            fit = fit_model(self.prior, readings, start=start, holdout=recent / len(readings))
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            self.fits.append({"time": now, "status": "failed", "message": str(exc)})
            return False
        record = {"time": now, "status": fit.status, "seconds": time.perf_counter() - clock,
                  "n_readings": fit.n_readings, "n_heldout": fit.n_heldout,
                  "estimates": dict(fit.estimates), "stderr": dict(fit.stderr)}  # fmt: skip
        self.fits.append(record)
        if not fit.success:
            self.progress(f"mission: t = {now:g} s: the fit is {fit.status}; model kept")
            return False
        model = self.filter_model()
        fitted_part = _first(readings, fit.n_readings)
        current_fitted = loglik(model, fitted_part)
        current_heldout = loglik(model, readings) - current_fitted
        statistic = 2.0 * (fit.loglik - current_fitted)
        threshold = float(chi2.ppf(LR_LEVEL, fit.n_params))
        record.update(lr_statistic=statistic, lr_threshold=threshold,
                      heldout_loglik=fit.heldout_loglik,
                      heldout_loglik_current=current_heldout)  # fmt: skip
        self._last_fit = fit
        adopt = statistic > threshold and fit.heldout_loglik > current_heldout
        record["adopted"] = bool(adopt)
        if not adopt:
            return False
        self.model = dataclasses.replace(fit.problem, Sigma0=self.prior.Sigma0,
                                         t0=self.prior.t0, tf=self.prior.tf)  # fmt: skip
        return True

    # ---------------------------------------------------------------- the plan

    def window(self, now: float, position: Any) -> Problem:
        """The problem of the next window: ``[now, min(now + H, tf)]`` from ``position``
        with the filter's covariance at ``now``, under the current model."""
        tf = min(now + self.settings.horizon, self.prior.tf)
        return dataclasses.replace(
            self.model, t0=float(now), tf=float(tf), p0=np.asarray(position, dtype=float),
            Sigma0=self.covariance_at(now),
        )  # fmt: skip

    def replan(self, now: float, position: Any) -> Trajectory:
        """Plan the next window (:meth:`window`) by the gradient method within
        ``plan_seconds``, from the current plan shifted in time (the first plan, without
        one, from the start library); where it returns no trajectory the current plan is
        flown on (held at its end)."""
        from ..methods.gradient import solve_gradient

        window = self.window(now, position)
        # the previous plan shifted is the one start (a receding horizon's warm start: the
        # whole compute goes to descending it); the first plan searches the start library
        starts = None if self.plan is None else [("previous plan", self._shifted(window))]
        clock = time.perf_counter()
        sol = solve_gradient(window, tol=PLAN_TOL, time_limit=self.settings.plan_seconds,
                             starts=starts, keep=1 if starts else 3)  # fmt: skip
        seconds = time.perf_counter() - clock
        usable = np.all(np.isfinite(sol.u)) and np.asarray(sol.t).size >= 2
        if usable:
            self.plan = path_from_samples(sol.t, sol.p, sol.u)
        else:
            self.plan = self._shifted(window)
        self.plans.append(PlanRecord(
            time=float(now), start=np.asarray(position, float).tolist(), until=window.tf,
            cost=float(sol.cost), seconds=seconds, status=sol.status.name,
            message=sol.message if usable else f"no trajectory ({sol.message}): flying on",
        ))  # fmt: skip
        return self.plan

    def _shifted(self, window: Problem) -> Trajectory:
        """The current plan over ``window``'s times, held at its end past it."""
        t = np.linspace(window.t0, window.tf, 201)
        if self.plan is None:
            p = np.broadcast_to(window.p0, (t.size, *np.shape(window.p0))).copy()
            return path_from_samples(t, p, np.zeros_like(p))
        end = float(self.plan.tf)
        inside = np.minimum(t, end)
        p = np.asarray(self.plan.p(inside))
        u = np.where((t <= end).reshape(-1, *([1] * (p.ndim - 1))), self.plan.u(inside), 0.0)
        return path_from_samples(t, p, u)


def _first(readings: Readings, count: int) -> Readings:
    """The first ``count`` readings."""
    robot = None if readings.robot is None else readings.robot[:count]
    return Readings(readings.t[:count], readings.p[:count], readings.y[:count], robot)


# --------------------------------------------------------------------------- flights


@dataclass
class Flight:
    """One strategy flown through one world: the measured error at every reading."""

    strategy: str
    t: np.ndarray
    p: np.ndarray
    error: np.ndarray
    total: float
    replan_seconds: list[float] = field(default_factory=list)
    #: each plan flown, sampled over its window: {"time", "p"} (the adaptive mission's)
    plan_paths: list[dict[str, Any]] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        return {"strategy": self.strategy, "error": self.total,
                "replan_seconds_max": max(self.replan_seconds, default=0.0)}  # fmt: skip


def _positions(path: Trajectory, t: np.ndarray, m: int) -> np.ndarray:
    return np.asarray(path.p(t), dtype=float).reshape(t.size, m, 2)


def _readings(world: World, k0: int, k1: int, q: np.ndarray) -> tuple:
    """Readings of steps k0…k1−1 at positions q (K, m, 2) as flat arrays (t, p, y, robot)."""
    m = q.shape[1]
    y = world.readings(k0, k1, q)
    t = np.repeat(world.t_mid[k0:k1], m)
    robot = np.tile(np.arange(1, m + 1), k1 - k0)
    return t, q.reshape(-1, 2), y.reshape(-1), robot


def _team_index(est, count: int) -> np.ndarray:
    """The filter's estimates at the last ``count`` reading times."""
    return est.xhat[-count:]


def fly_fixed(name: str, path: Trajectory, model: Problem, world: World) -> Flight:
    """A path flown whole, its readings filtered on ``model`` (open loop, oracle, baseline)."""
    m = model.m
    q = _positions(path, world.t_mid, m)
    t, p, y, robot = _readings(world, 0, world.N, q)
    est = estimate(model, Readings(t, p, y, robot if m > 1 else None))
    err = world.error(0, _team_index(est, world.N))
    return Flight(name, world.t_mid, q, err, float(world.h * err.sum()))


def fly_adaptive(mission: Mission, world: World, *, progress: Progress = no_progress,
                 resume: list | None = None, checkpoint=None) -> Flight:  # fmt: skip
    """The mission's loop through ``world`` (module docstring); ``resume`` replays the
    segments already flown (their plans), ``checkpoint(segments)`` is called after each."""
    pr, st = mission.prior, mission.settings
    m, h = pr.m, world.h
    per = int(round(st.replan_every / h))
    position = np.asarray(pr.p0, dtype=float)
    errors, qs, seconds = [], [], []
    segments: list[dict] = list(resume or [])
    done = len(segments)
    k0 = 0
    j = 0
    while k0 < world.N:
        now = pr.t0 + k0 * h
        k1 = min(k0 + per, world.N)
        if j < done:  # replay: the plan and model as they were
            seg = segments[j]
            mission.model = _model_from(mission.prior, seg["model"])
            mission.plan = path_from_samples(np.asarray(seg["plan_t"]), np.asarray(seg["plan_p"]),
                                             np.asarray(seg["plan_u"]))  # fmt: skip
            mission.plans.append(PlanRecord(**seg["record"]))
            mission.fits.extend(seg.get("fits", []))
            mission._last_refit = seg.get("last_refit", mission._last_refit)
        else:
            before = len(mission.fits)
            clock = time.perf_counter()
            changed = mission.refit(now)
            plan = mission.replan(now, position)
            rec = mission.plans[-1]
            rec.cycle_seconds = time.perf_counter() - clock
            progress(f"mission: t = {now:.4g} s: re-planned to {rec.until:.4g} s in "
                     f"{rec.seconds:.2f} s (J = {rec.cost:.6g})"
                     + ("; model re-fitted" if changed else ""))  # fmt: skip
            samples = np.linspace(now, rec.until, 401)
            segments.append({
                "model": _model_doc(mission.model), "record": dataclasses.asdict(rec),
                "plan_t": samples.tolist(), "plan_p": np.asarray(plan.p(samples)).tolist(),
                "plan_u": np.asarray(plan.u(samples)).tolist(),
                "fits": mission.fits[before:],
                "last_refit": mission._last_refit,
            })  # fmt: skip
        seconds.append(mission.plans[-1].cycle_seconds)
        q = _positions(mission.plan, world.t_mid[k0:k1], m)
        t, p, y, robot = _readings(world, k0, k1, q)
        mission.add_readings(t, p, y, robot if m > 1 else None)
        est = mission.estimate()
        errors.append(world.error(k0, _team_index(est, k1 - k0)))
        qs.append(q)
        k0 = k1
        position = np.asarray(mission.plan.p(pr.t0 + k0 * h), dtype=float).reshape(np.shape(pr.p0))
        if j >= done and checkpoint is not None:
            checkpoint(segments)
        j += 1
    err = np.concatenate(errors)
    paths = [{"time": seg["record"]["time"], "p": seg["plan_p"][::10]} for seg in segments]
    return Flight("adaptive", world.t_mid, np.concatenate(qs), err, float(h * err.sum()),
                  seconds, paths)  # fmt: skip


def _model_doc(model: Problem) -> dict[str, Any]:
    return {"A": np.asarray(model.A).tolist(), "Q": np.asarray(model.Q).tolist(),
            "R": np.asarray(model.R).tolist()}  # fmt: skip


def _model_from(prior: Problem, doc: dict[str, Any]) -> Problem:
    return dataclasses.replace(
        prior,
        A=np.asarray(doc["A"]),
        Q=np.asarray(doc["Q"]),
        R=np.asarray(doc["R"]) if np.ndim(doc["R"]) else doc["R"],
    )


# --------------------------------------------------------------------------- the comparison


def plan_once(problem: Problem, *, time_limit: float | None = None,
              progress: Progress = no_progress) -> Trajectory:  # fmt: skip
    """The open-loop plan over the whole horizon (fieldwatch's default solve); raises
    RuntimeError when it returns no trajectory."""
    from .scenario import Scenario
    from .solve import solve_scenario

    sol = solve_scenario(Scenario(problem=problem), time_limit=time_limit, progress=progress)
    if not (np.all(np.isfinite(sol.u)) and np.asarray(sol.t).size >= 2):
        raise RuntimeError(f"the open-loop plan on {problem.name!r} failed: {sol.message}")
    return path_from_samples(sol.t, sol.p, sol.u)


def best_baseline(problem: Problem, progress: Progress = no_progress) -> tuple[str, Trajectory]:
    """The cheapest baseline patrol on ``problem`` (its J by the evaluator)."""
    from ..methods.baselines import BASELINES
    from ..methods.patrols import METHODS

    best = None
    for name in BASELINES:
        if METHODS[name].accepts(problem) is not None:
            continue
        try:
            sol = METHODS[name].solve(problem)
        except (RuntimeError, ValueError) as exc:
            progress(f"mission: baseline {name} failed ({exc})")
            continue
        if best is None or sol.cost < best[1].cost:
            best = (name, sol)
    if best is None:
        raise RuntimeError("no baseline patrol took the scenario")
    name, sol = best
    return name, path_from_samples(sol.t, sol.p, sol.u)


def _mean_se(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    se = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan
    return {"error_mean": float(v.mean()), "error_se": se}


def summarise(per_seed: list[dict[str, Any]], settings: MissionSettings) -> dict[str, Any]:
    """``summary.json``: each strategy's measured error (mean, standard error over seeds),
    the paired difference adaptive − open loop, the slowest re-plan and whether it kept up."""
    out: dict[str, Any] = {s: _mean_se([r[s] for r in per_seed]) for s in STRATEGIES}
    diff = [r["adaptive"] - r["open_loop"] for r in per_seed]
    d = _mean_se(diff)
    out["adaptive_minus_open_loop"] = {"mean": d["error_mean"], "se": d["error_se"]}
    gap = [r["adaptive"] - r["oracle"] for r in per_seed]
    g = _mean_se(gap)
    out["adaptive_minus_oracle"] = {"mean": g["error_mean"], "se": g["error_se"]}
    worst = max(r["replan_seconds_max"] for r in per_seed)
    out["replan_seconds_max"] = worst
    out["keeps_up"] = bool(worst <= settings.replan_every)
    out["seeds"] = [r["seed"] for r in per_seed]
    out["baseline_name"] = per_seed[0].get("baseline_name")
    out["settings"] = settings.as_dict()
    return out


def _key(prior: Problem, truth: Problem, settings: MissionSettings, seeds: list[int]) -> str:
    """What a checkpoint belongs to: the models, the settings and the seeds."""
    doc = {
        "prior": _model_doc(prior),
        "truth": _model_doc(truth),
        "p0": np.asarray(prior.p0).tolist(),
        "Sigma0": np.asarray(prior.Sigma0).tolist(),
        "settings": settings.as_dict(),
        "seeds": seeds,
        "horizon": [prior.t0, prior.tf],
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def run_mission(
    prior: Problem,
    truth: Problem,
    settings: MissionSettings,
    *,
    seeds: list[int],
    checkpoint: str | FilePath | None = None,
    progress: Progress = no_progress,
    plan_time_limit: float | None = None,
) -> dict[str, Any]:
    """Fly the four strategies (module docstring) on each seed; returns the document of the
    run (``summary``, ``per_seed``, the adaptive flights' plans and fits).

    ``checkpoint``: a file where each flown segment and each finished seed is kept (written
    whole, atomically): a run interrupted and started again with the same arguments
    resumes from it, repeating nothing flown.
    """
    from ..rundir import replace_file

    check_truth(prior, truth)
    key = _key(prior, truth, settings, seeds)
    state: dict[str, Any] = {"key": key, "seeds": {}, "partial": None}
    if checkpoint is not None and FilePath(checkpoint).is_file():
        try:
            saved = json.loads(FilePath(checkpoint).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            saved = None
        if isinstance(saved, dict) and saved.get("key") == key:
            state = saved
            done = len(state["seeds"])
            part = state.get("partial")
            progress(
                f"mission: resuming: {done} seeds done"
                + (f", seed {part['seed']} after {len(part['segments'])} segments" if part else "")
            )

    def save() -> None:
        if checkpoint is not None:
            text = json.dumps(state)
            replace_file(checkpoint, lambda tmp: tmp.write_text(text, encoding="utf-8"))

    progress("mission: the open-loop plan on the prior model")
    open_path = plan_once(prior, time_limit=plan_time_limit, progress=progress)
    progress("mission: the oracle's plan on the true model")
    oracle_path = plan_once(truth, time_limit=plan_time_limit, progress=progress)
    base_name, base_path = best_baseline(prior, progress)
    filter_prior = prior
    flights: dict[int, Flight] = {}
    for seed in seeds:
        if str(seed) in state["seeds"]:
            continue
        world = World(truth, settings.step, seed)
        part = state.get("partial")
        resume = part["segments"] if part and part["seed"] == seed else None
        mission = Mission(prior, settings, initial_plan=open_path, progress=progress)

        def keep(segments, seed=seed):
            state["partial"] = {"seed": seed, "segments": segments}
            save()

        progress(f"mission: seed {seed}: the adaptive mission")
        adaptive = fly_adaptive(mission, world, progress=progress, resume=resume, checkpoint=keep)
        row = {
            "seed": seed,
            "adaptive": adaptive.total,
            "open_loop": fly_fixed("open_loop", open_path, filter_prior, world).total,
            "oracle": fly_fixed("oracle", oracle_path, truth, world).total,
            "baseline": fly_fixed("baseline", base_path, filter_prior, world).total,
            "baseline_name": base_name,
            "replan_seconds_max": max(adaptive.replan_seconds, default=0.0),
            "plans": [dataclasses.asdict(r) for r in mission.plans],
            "plan_paths": adaptive.plan_paths,
            "fits": mission.fits,
            "flown_t": adaptive.t.tolist(),
            "flown_p": adaptive.p.reshape(adaptive.t.size, -1).tolist(),
            "error_t": adaptive.t.tolist(),
            "error_adaptive": adaptive.error.tolist(),
        }
        for name, path, model in (("open_loop", open_path, filter_prior),
                                  ("oracle", oracle_path, truth),
                                  ("baseline", base_path, filter_prior)):  # fmt: skip
            row[f"error_{name}"] = fly_fixed(name, path, model, world).error.tolist()
        progress(
            f"mission: seed {seed}: measured error adaptive {row['adaptive']:.6g}, open loop "
            f"{row['open_loop']:.6g}, oracle {row['oracle']:.6g}, baseline {row['baseline']:.6g}"
        )
        state["seeds"][str(seed)] = row
        state["partial"] = None
        save()
        flights[seed] = adaptive
    per_seed = [state["seeds"][str(s)] for s in seeds]
    summary = summarise(per_seed, settings)
    return {"summary": summary, "per_seed": per_seed,
            "paths": {"open_loop": _samples(open_path), "oracle": _samples(oracle_path),
                      "baseline": _samples(base_path)}}  # fmt: skip


def _samples(path: Trajectory, count: int = 801) -> dict[str, list]:
    t = np.linspace(path.t0, path.tf, count)
    return {"t": t.tolist(), "p": np.asarray(path.p(t)).reshape(count, -1).tolist()}


# --------------------------------------------------------------------------- the run directory


def plot_errors(doc: dict[str, Any], step: float):
    """The measured field error over time, the mean over seeds of each strategy with a band
    of ± 2 standard errors (a Figure)."""
    import matplotlib

    matplotlib.use(matplotlib.get_backend())
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4.2))
    ax = fig.add_subplot()
    per_seed = doc["per_seed"]
    t = np.asarray(per_seed[0]["error_t"])
    labels = {
        "adaptive": "adaptive (re-plans, re-fits)",
        "open_loop": "open loop, prior model",
        "oracle": "oracle: open loop, true model",
        "baseline": "best baseline patrol",
    }
    for name in STRATEGIES:
        E = np.array([r[f"error_{name}"] for r in per_seed])
        mean = E.mean(axis=0)
        ax.plot(t, mean, label=f"{labels[name]}: ∫ = {doc['summary'][name]['error_mean']:.4g}")
        if len(E) > 1:
            se = E.std(axis=0, ddof=1) / math.sqrt(len(E))
            ax.fill_between(t, mean - 2 * se, mean + 2 * se, alpha=0.2)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("measured ∫ (φ̂ − φ)² dq")
    ax.set_title(f"field error over {len(per_seed)} seeds (band ± 2 SE)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def animate_mission(prior: Problem, row: dict[str, Any], path: FilePath, frames: int = 60) -> None:
    """A GIF of one seed's adaptive mission: the flown path, the robot, and its current plan
    drawn ahead of it."""
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.figure import Figure

    t = np.asarray(row["flown_t"])
    p = np.asarray(row["flown_p"]).reshape(t.size, -1, 2)
    plans = row.get("plan_paths", [])
    fig = Figure(figsize=(5, 5))
    ax = fig.add_subplot()
    (x0, x1), (y0, y1) = prior.domain.bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    c = np.asarray(prior.basis.centres)
    ax.plot(c[:, 0], c[:, 1], "k+", ms=10)
    flown = [ax.plot([], [], "b-", lw=1)[0] for _ in range(p.shape[1])]
    robot = ax.plot([], [], "bo")[0]
    ahead = ax.plot([], [], "r--", lw=1)[0]
    title = ax.set_title("")
    times = np.linspace(t[0], t[-1], frames)

    def draw(i):
        k = int(np.searchsorted(t, times[i]))
        for j, line in enumerate(flown):
            line.set_data(p[: k + 1, j, 0], p[: k + 1, j, 1])
        robot.set_data(p[k, :, 0], p[k, :, 1])
        plan = next((q for q in reversed(plans) if q["time"] <= times[i] + 1e-9), None)
        if plan is not None:
            ahead.set_data(*np.asarray(plan["p"]).reshape(-1, 2).T)
        title.set_text(f"t = {times[i]:.1f} s")
        return [*flown, robot, ahead, title]

    FuncAnimation(fig, draw, frames=frames, blit=False).save(
        path, writer=PillowWriter(fps=max(1, frames // 10))
    )


def mission_command(
    scenario_ref: str,
    *,
    truth_ref: str | None = None,
    replan_every: float | None = None,
    horizon: float | None = None,
    refit_every: float | None = None,
    refit: bool = True,
    seeds: int = 5,
    out: str | None = None,
    progress: Progress = no_progress,
) -> int:
    """``fieldwatch mission``: returns the exit status (0 written).

    Bad input (a truth with another basis, S ≤ 0 or past the horizon, a horizon too short
    to plan) raises :class:`~fieldwatch.errors.InputError` before any work, nothing
    written. The run is kept in a checkpoint beside the output (``.NAME.mission.json``)
    as it flies; started again after an interruption with the same arguments, it resumes.
    """
    import os

    from ..rundir import check_output, default_out, write_run_dir
    from .scenario import builtin_names, load_scenario, scenario_to_toml

    scenario = load_scenario(scenario_ref)
    truth = scenario if truth_ref is None else load_scenario(truth_ref)
    check_truth(scenario.problem, truth.problem)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise invalid("seeds", f"must be a whole number >= 1; got {seeds!r}")
    if scenario.periodic is not None:
        raise InputError(
            "a mission flies a finite horizon; a periodic scenario's loop is not re-planned "
            "yet: give the scenario a tf",
            param="horizon",
        )
    settings = mission_settings(scenario.problem, replan_every=replan_every, horizon=horizon,
                                refit_every=refit_every, refit=refit)  # fmt: skip
    target_name = out if out is not None else os.path.join("runs", f"{scenario.name}-mission")
    protect = [r for r in (scenario_ref, truth_ref) if r and r not in builtin_names()]
    with default_out(out is None, "runs/<name>-mission"):
        target = check_output(target_name, protect=protect)
    checkpoint = target.parent / f".{target.name}.mission.json"
    target.parent.mkdir(parents=True, exist_ok=True)
    doc = run_mission(scenario.problem, truth.problem, settings, seeds=list(range(seeds)),
                      checkpoint=checkpoint, progress=progress)  # fmt: skip
    summary = doc["summary"]
    fig = plot_errors(doc, settings.step)
    texts = {
        "summary.json": json.dumps(summary, indent=2),
        "plans.json": json.dumps({str(r["seed"]): r["plans"] for r in doc["per_seed"]}, indent=1),
        "models.json": json.dumps({str(r["seed"]): r["fits"] for r in doc["per_seed"]}, indent=1),
        "scenario.toml": scenario_to_toml(scenario),
        "truth.toml": scenario_to_toml(truth),
        "flown.csv": _flown_csv(doc["per_seed"], scenario.problem.m),
    }

    def fill(tmp: FilePath) -> None:
        for name, text in texts.items():
            (tmp / name).write_text(text, encoding="utf-8")
        fig.savefig(tmp / "error.png", dpi=110)
        animate_mission(scenario.problem, doc["per_seed"][0], tmp / "mission.gif")

    run_dir = write_run_dir(target, fill)
    checkpoint.unlink(missing_ok=True)
    print("\n".join(mission_lines(scenario.name, summary)))
    print(f"  wrote {run_dir}: {', '.join([*texts, 'error.png', 'mission.gif'])}")
    return 0


def _flown_csv(per_seed: list[dict[str, Any]], m: int) -> str:
    cols = ["seed", "t"] + (["x", "y"] if m == 1 else
                            [f"{c}{j}" for j in range(1, m + 1) for c in ("x", "y")])  # fmt: skip
    lines = [",".join(cols)]
    for r in per_seed:
        for t, p in zip(r["flown_t"], r["flown_p"], strict=True):
            lines.append(",".join([str(r["seed"]), repr(float(t)), *(repr(float(v)) for v in p)]))
    return "\n".join(lines) + "\n"


def mission_lines(name: str, summary: dict[str, Any]) -> list[str]:
    """The terminal's summary of a mission."""
    st = summary["settings"]
    refit = "" if st["refit_every"] is None else f", re-fitting every {st['refit_every']:g} s"
    lines = [f"{name}: a mission over {len(summary['seeds'])} seeds, re-planning every "
             f"{st['replan_every']:g} s over {st['horizon']:g} s{refit}"]  # fmt: skip
    lines.append("  measured field error ∫∫ (φ̂ − φ)² dq dt, mean ± SE over seeds:")
    for s in STRATEGIES:
        e = summary[s]
        extra = f" ({summary['baseline_name']})" if s == "baseline" else ""
        lines.append(f"    {s:10s} {e['error_mean']:.6g} ± {e['error_se']:.2g}{extra}")
    d = summary["adaptive_minus_open_loop"]
    lines.append(f"  adaptive − open loop: {d['mean']:.6g} ± {d['se']:.2g} (paired by seed)")
    g = summary["adaptive_minus_oracle"]
    lines.append(f"  adaptive − oracle:    {g['mean']:.6g} ± {g['se']:.2g}")
    keeps = "keeps up" if summary["keeps_up"] else "does NOT keep up"
    lines.append(f"  slowest re-plan cycle {summary['replan_seconds_max']:.2f} s: the loop "
                 f"{keeps} with the robot (interval {st['replan_every']:g} s)")  # fmt: skip
    return lines
