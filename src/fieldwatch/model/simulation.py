"""Monte Carlo of the true field, the sensor and the filter: Theorem 1, checked.

Each run samples the weights exactly on the grid ``t_k = t0 + k h``
(``x(t + h) = e^{Ah} x(t) + w_h``, ``w_h ~ N(0, Q_h)``, Van Loan), takes one
reading per step at its midpoint ``s_k`` — the step's average of the
continuous sensor, noise variance ``R/h`` — and runs the filter of
:mod:`fieldwatch.model.kalman` on them. On the grid the filter's covariance ``P``
is the Strang splitting of the Riccati equation (6) (predict ``h/2``,
update, predict ``h/2``), so ``P(t_k) → Σ(t_k)`` at order 2 in ``h``.

A team of m robots (docs/model.md, "A team of m robots"): at ``s_k`` every
robot reads, ``y_k = H(P(s_k)) x(s_k) + v_k`` with ``v_k ~ N(0, R/h)`` (R the
m×m covariance), and the filter's update is the rank-m one of
:func:`fieldwatch.model.kalman.team_update`; its covariance is then the Strang
splitting of the team's Riccati equation, whose ``tr(MΣ)`` Theorem 1 predicts
as for one robot.

Field error. Theorem 1: ``E[∫_Q (φ̂ − φ)² dq] = tr(M Σ(t))`` with
``M = ∫_Q CᵀC dq``, which is ``problem.gram`` — the *unweighted* integral.
A run's actual error is ``eᵀ M e``, ``e = x̂ − x`` (the integral in closed
form, since ``φ̂ − φ = C(q) e``). Everything reported here (``errors``,
``predicted``) uses this M; the cost's ``tr(MΣ)`` (``problem.M``,
:attr:`fieldwatch.model.riccati.Evaluation.trace_MSigma`) is
``problem.estimation_weight`` times it (1/900 on paper-c).

Randomness. Run ``r`` draws from its own stream
``np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(r,)))``: the
runs are independent, and a run's numbers do not depend on how many runs are
simulated with it or in what batches. Runs are advanced together in batches
(vectorised over the batch), and the covariance and gains, the same for every
run, are computed once.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.special import ndtri

from ..errors import NonFiniteError, invalid
from .kalman import (
    Readings,
    covariance_pass,
    discretize,
    field_error,
    sqrt_psd,
    team_covariance_pass,
)
from .problem import Problem, as_float, as_vector
from .trajectory import Trajectory, path_from_samples

_BLOCK = 256  # time steps of noise drawn at once per run (fixed: streams must not depend on it)


# --------------------------------------------------------------------------- the simulator


def default_dt(problem: Problem) -> float:
    """A step whose discretisation bias is far below the Monte Carlo noise.

    ``min(duration / 1000, 0.25 / rate)`` with ``rate = ‖A‖ + K √(‖Q‖/R)``,
    a bound on the filter's fastest rate (the high-SNR closed-loop rate of a
    sensor of gain ``K``); for a team ``K √(m ‖Q‖ ‖R⁻¹‖)`` (m sensors). The
    bias of ``tr(MP)`` is ``O(dt²)``: ~1e-6 relative on paper-b (dt = 0.01),
    ~2e-4 on paper-c (dt = 0.011), against a Monte Carlo standard error of
    ~1e-2 for 1,000 runs.
    """
    q = float(np.linalg.norm(problem.Q, 2))
    if problem.m == 1:
        reach = q / problem.R
    else:
        reach = problem.m * q * float(np.linalg.norm(problem.R_inv, 2))
    rate = float(np.linalg.norm(problem.A, 2)) + problem.basis.K * np.sqrt(reach)
    return float(min(problem.duration / 1000.0, 0.25 / rate))


#: fraction of the machine's memory a simulation may plan to hold
MEMORY_FRACTION = 0.5


def memory_estimate(problem: Problem, steps: float, keep: int = 1) -> float:
    """Bytes :func:`simulate` holds at its peak over ``steps`` grid steps.

    ``steps × (160 + 34 n² + 8 keep (3n + 2))``: the per-step arrays (``F``,
    ``Q_h``, ``P``, ``Σ``: ``(N, n, n)`` each), the integrator's output and
    the kept runs; fitted to measured peaks (194 B/step at n = 1, 462 at n = 3).
    A team of m adds ``(m − 1)(32 n + 8 keep + 16)`` (its rows ``H`` and gains,
    readings and positions).
    """
    n, m = problem.n, problem.m
    extra = (m - 1) * (32 * n + 8 * keep + 16)
    return float(steps) * (160 + 34 * n * n + 8 * keep * (3 * n + 2) + extra)


def machine_memory() -> float:
    """Physical memory in bytes, or the cgroup's limit if that is lower."""
    import os

    total = float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    try:
        with open("/sys/fs/cgroup/memory.max", encoding="ascii") as fh:
            total = min(total, float(fh.read().strip()))
    except (OSError, ValueError):  # no cgroup v2, or "max"
        pass
    return total


def time_grid(problem: Problem, dt: float | None, *, keep: int = 1) -> np.ndarray:
    """Uniform grid ``t0, t0 + h, …, tf`` with ``h <= dt`` the largest that divides the horizon.

    Raises
    ------
    InputError
        ``dt`` is not a number in ``(0, tf − t0]``, or the grid is so fine that
        :func:`memory_estimate` exceeds ``MEMORY_FRACTION`` of :func:`machine_memory`
        (checked before anything is allocated).
    """
    dt = default_dt(problem) if dt is None else as_float(dt, "dt", positive=True)
    if dt > problem.duration:
        raise invalid("dt", f"must be <= the horizon tf - t0 = {problem.duration}; got {dt}")
    with np.errstate(over="ignore"):
        ratio = problem.duration / dt  # inf for a subnormal dt
    need = memory_estimate(problem, ratio, keep)
    limit = MEMORY_FRACTION * machine_memory()
    if not need <= limit:
        raise invalid(
            "dt",
            f"= {dt:g} makes {ratio:.3g} steps over the horizon, needing about "
            f"{need / 2**30:.3g} GiB (the limit is {limit / 2**30:.3g} GiB, "
            f"{MEMORY_FRACTION:g} of this machine's memory); use dt >= "
            f"{problem.duration * memory_estimate(problem, 1, keep) / limit:.2g}",
        )
    steps = int(np.ceil(ratio - 1e-9))
    return problem.t0 + problem.duration * np.arange(steps + 1) / steps


@dataclass(frozen=True, eq=False)
class Simulation:
    """Result of :func:`simulate`. Errors are ``∫_Q (φ̂ − φ)² dq`` with ``M = ∫CᵀC``.

    Attributes
    ----------
    t : ndarray, shape (N + 1,)
        Grid ``t0 … tf``, step ``dt``.
    p : ndarray, shape (N + 1, 2), or a team's (N + 1, m, 2)
        Robot on the grid.
    readings_t : ndarray, shape (N,)
        Reading times, the midpoints of the grid steps.
    readings_p : ndarray, shape (N, 2), or a team's (N, m, 2)
    P : ndarray, shape (N + 1, n, n)
        Filter covariance on the grid (same for every run).
    Sigma : ndarray, shape (N + 1, n, n) or None
        Riccati solution (6) on the grid, from :func:`fieldwatch.model.judge.evaluate`.
    filter_error : ndarray, shape (N + 1,)
        ``tr(M P)``: the expected error of the discrete filter.
    predicted : ndarray, shape (N + 1,) or None
        ``tr(M Σ)``: Theorem 1's prediction.
    mean_error, std_error : ndarray, shape (N + 1,)
        Mean and sample standard deviation of the actual error over the runs.
    integrated_error : ndarray, shape (runs,)
        ``∫ eᵀMe dt`` of each run (trapezoid on the grid).
    x, xhat : ndarray, shape (N + 1, keep, n)
        Weights and estimates of the first ``keep`` runs.
    y : ndarray, shape (N, keep), or a team's (N, keep, m)
        Their readings (a team's: every robot's at each step).
    errors : ndarray, shape (N + 1, keep)
        Their actual errors.
    """

    t: np.ndarray
    p: np.ndarray
    readings_t: np.ndarray
    readings_p: np.ndarray
    dt: float
    runs: int
    seed: int
    first_run: int
    gain_scale: float
    estimation_weight: float
    P: np.ndarray
    Sigma: np.ndarray | None
    filter_error: np.ndarray
    predicted: np.ndarray | None
    mean_error: np.ndarray
    std_error: np.ndarray
    integrated_error: np.ndarray
    x: np.ndarray
    xhat: np.ndarray
    y: np.ndarray
    errors: np.ndarray
    wall_time: float

    @property
    def standard_error(self) -> np.ndarray:
        """Monte Carlo standard error of ``mean_error``, shape (N + 1,)."""
        return self.std_error / np.sqrt(self.runs)

    def band(self, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """Pointwise confidence band of the mean error (normal approximation)."""
        z = float(ndtri(0.5 + level / 2))
        half = z * self.standard_error
        return self.mean_error - half, self.mean_error + half

    def integrated(self, level: float = 0.95) -> dict[str, float]:
        """Time-integrated error: measured mean with its band, and the predictions.

        ``predicted`` is ``∫ tr(MΣ) dt`` and ``filter`` ``∫ tr(MP) dt``, both by
        the trapezoid rule on the grid, like each run's integral.
        """
        z = float(ndtri(0.5 + level / 2))
        runs = self.integrated_error
        se = float(np.std(runs, ddof=1) / np.sqrt(runs.size)) if runs.size > 1 else float("nan")
        out = {
            "measured": float(np.mean(runs)),
            "half_width": z * se,
            "standard_error": se,
            "filter": float(_trapezoid(self.filter_error, self.dt)),
        }
        if self.predicted is not None:
            out["predicted"] = float(_trapezoid(self.predicted, self.dt))
        return out

    def sample(self, run: int = 0) -> Readings:
        """The readings of kept run ``run``, as :func:`.kalman.estimate` takes them.

        A team's are m rows per time, robots 1 … m in turn.
        """
        if self.y.ndim == 2:
            return Readings(t=self.readings_t, p=self.readings_p, y=self.y[:, run])
        N, m = self.readings_p.shape[:2]
        return Readings(
            t=np.repeat(self.readings_t, m),
            p=self.readings_p.reshape(N * m, 2),
            y=self.y[:, run].reshape(N * m),
            robot=np.tile(np.arange(1, m + 1), N),
        )

    def index(self, times: Any) -> np.ndarray:
        """Indices of the grid times nearest to ``times``."""
        tau = np.atleast_1d(np.asarray(times, dtype=float))
        return np.clip(np.rint((tau - self.t[0]) / self.dt).astype(int), 0, self.t.size - 1)


def _trapezoid(f: np.ndarray, h: float) -> np.ndarray:
    return h * (np.sum(f, axis=0) - 0.5 * (f[0] + f[-1]))


def filter_covariance(
    problem: Problem,
    path: Trajectory | None = None,
    dt: float | None = None,
    *,
    gain_scale: float = 1.0,
    keep: int = 0,
):
    """The filter's gains and covariance on the grid (deterministic part of :func:`simulate`).

    Parameters
    ----------
    problem : Problem
    path : Trajectory, optional
        Default the robot held at ``p0``.
    dt : float, optional
        Largest step; default :func:`default_dt`.
    gain_scale : float
        Multiplies the Kalman gain.
    keep : int
        Runs kept in full by the caller (for :func:`time_grid`'s memory check).

    Returns
    -------
    t : ndarray, shape (N + 1,)
    P : ndarray, shape (N + 1, n, n)
        ``P(t_k)``; converges to the Riccati ``Σ(t_k)`` of eq. (6) at order 2 in ``dt``.
    K : ndarray, shape (N, n), or a team's (N, n, m)
        Gains of the readings at the midpoints ``s_k``.
    """
    path = _held_path(problem) if path is None else path
    _check_path(problem, path)
    t = time_grid(problem, dt, keep=keep)
    h = float(t[1] - t[0])
    s = 0.5 * (t[1:] + t[:-1])
    N, n = s.size, problem.n
    Fh, Qh = discretize(problem.A, problem.Q, h / 2)
    F1 = np.broadcast_to(Fh, (N, n, n)).copy()
    Q1 = np.broadcast_to(Qh, (N, n, n)).copy()
    # t0 to s_0 is h/2; between readings h: F_h = F_{h/2}², Q_h = F_{h/2} Q_{h/2} F_{h/2}ᵀ + Q_{h/2}
    F1[1:] = Fh @ Fh
    Q1[1:] = Fh @ Qh @ Fh.T + Qh
    if problem.m == 1:
        c = problem.C(path.p(s))
        K, Pplus = covariance_pass(problem.Sigma0, F1, Q1, c, np.full(N, problem.R / h), gain_scale)
    else:
        H = problem.H(path.p(s))  # (N, m, n)
        Rh = problem.R_matrix / h
        Rs = np.broadcast_to(Rh, (N, *Rh.shape))
        K, Pplus = team_covariance_pass(problem.Sigma0, F1, Q1, H, Rs, gain_scale)
    P = np.empty((N + 1, n, n))
    P[0] = problem.Sigma0
    P[1:] = Fh @ Pplus @ Fh.T + Qh  # predict the remaining half step to t_{k+1}
    return t, P, K


def _held_path(problem: Problem) -> Trajectory:
    """The robot (every robot of a team) held at its start for the whole horizon."""
    reps = (2, 1) if problem.m == 1 else (2, 1, 1)
    return path_from_samples([problem.t0, problem.tf], np.tile(problem.p0, reps))


def _check_path(problem: Problem, path: Trajectory) -> None:
    if not isinstance(path, Trajectory):
        raise invalid("path", f"must be a fieldwatch.Trajectory or None; got {type(path).__name__}")
    if path.m != problem.m:
        raise invalid(
            "path",
            f"must carry the problem's {problem.m} robot{'s' if problem.m > 1 else ''}; "
            f"it carries {path.m}",
        )
    tol = 1e-6 * max(problem.duration, 1.0)
    if path.t0 > problem.t0 + tol or path.tf < problem.tf - tol:
        raise invalid(
            "path",
            f"must span the horizon [t0, tf] = [{problem.t0}, {problem.tf}]; "
            f"it spans [{path.t0}, {path.tf}]",
        )


def simulate(
    problem: Problem,
    path: Trajectory | None = None,
    *,
    runs: int = 100,
    seed: int = 0,
    dt: float | None = None,
    keep: int = 1,
    first_run: int = 0,
    x0_mean: Any = None,
    gain_scale: float = 1.0,
    predict: bool = True,
    batch: int = 2048,
    progress: bool = False,
) -> Simulation:
    """Monte Carlo of weights, readings and filter along a path; the data for Theorem 1.

    On the grid ``t_k = t0 + k h`` each run samples, exactly,

    .. math::
        x(s_k) = F_{h/2} x(t_k) + w,\\quad y_k = C(p(s_k)) x(s_k) + v_k,\\quad
        x(t_{k+1}) = F_{h/2} x(s_k) + w'

    with ``w, w' ~ N(0, Q_{h/2})``, ``v_k ~ N(0, R/h)`` and ``s_k`` the step's
    midpoint, runs the filter of :func:`fieldwatch.model.kalman.estimate` on the readings, and
    records ``eᵀMe`` with ``e = x̂ − x`` at every grid time (Theorem 1).

    Parameters
    ----------
    problem : Problem
    path : Trajectory, optional
        Robot path spanning ``[t0, tf]``; default the robot held at ``p0``.
    runs : int
        Number of independent runs.
    seed : int
        Run ``r`` uses ``default_rng(SeedSequence(seed, spawn_key=(r,)))``.
    dt : float, optional
        Largest step; default :func:`default_dt`.
    keep : int
        Number of runs (the first ones) whose weights, estimates and readings
        are returned in full.
    first_run : int
        Index of the first run (``simulate(runs=1, first_run=r)`` repeats run
        ``r`` of a larger simulation exactly).
    x0_mean : array_like, shape (n,), optional
        Mean ``x̄0`` of ``x(t0)``; default zero. The filter starts from it.
    gain_scale : float
        Multiplies the filter's gain (1: the Kalman filter).
    predict : bool
        Also compute ``Σ(t)`` and ``tr(MΣ(t))`` with :func:`fieldwatch.model.judge.evaluate`
        (at ``rtol = 1e-9``). The path must then start at ``p0``.
    batch : int
        Runs advanced together (memory ``~ batch × 256 × (2n + 1)`` floats).
    progress : bool
        Show an updating progress line on stderr when the simulation takes
        more than a second.

    Returns
    -------
    Simulation
    """
    path = _held_path(problem) if path is None else path
    runs = _count(runs, "runs", 1)
    keep = min(_count(keep, "keep", 0), runs)
    first_run = _count(first_run, "first_run", 0)
    batch = _count(batch, "batch", 1)
    seed = _count(seed, "seed", 0)
    gain_scale = as_float(gain_scale, "gain_scale", positive=True)
    n = problem.n
    mean = np.zeros(n) if x0_mean is None else as_vector(x0_mean, n, "x0_mean")
    start = time.perf_counter()

    t, P, K = filter_covariance(problem, path, dt, gain_scale=gain_scale, keep=keep)
    N = t.size - 1
    h = float(t[1] - t[0])
    s = 0.5 * (t[1:] + t[:-1])
    ps = path.p(s)
    c = problem.C(ps)  # (N, n), or a team's H: (N, m, n)
    team = problem.m > 1
    m = problem.m
    M = problem.gram
    filter_error = np.einsum("ij,kji->k", M, P)

    Sigma = predicted = None
    if predict:
        from .judge import evaluate

        # rtol 1e-9: far below both the MC noise and the O(dt²) bias of P
        Sigma = evaluate(problem, path, t_eval=t, rtol=1e-9).Sigma
        predicted = np.einsum("ij,kji->k", M, Sigma)

    Fh, Qh = discretize(problem.A, problem.Q, h / 2)
    FhT, LhT = Fh.T, sqrt_psd(Qh).T
    L0T = sqrt_psd(problem.Sigma0).T
    sR = None if team else np.sqrt(problem.R / h)
    LvT = sqrt_psd(problem.R_matrix / h).T if team else None  # v_k ~ N(0, R/h)
    cT = np.swapaxes(c, 1, 2) if team else None
    KT = np.swapaxes(K, 1, 2) if team else None

    # sums of (error − tr(MP)) and its square over runs: shifted for accuracy
    s1 = np.zeros(N + 1)
    s2 = np.zeros(N + 1)
    integrated = np.empty(runs)
    xk = np.empty((N + 1, keep, n))
    xhk = np.empty((N + 1, keep, n))
    yk = np.empty((N, keep, m) if team else (N, keep))
    ek = np.empty((N + 1, keep))
    meter = _Progress(runs * N, enabled=progress)

    for b0 in range(0, runs, batch):
        gens = [
            np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(first_run + r,)))
            for r in range(b0, min(b0 + batch, runs))
        ]
        B = len(gens)
        kb = max(0, min(keep - b0, B))  # kept runs in this batch
        x = np.stack([g.standard_normal(n) for g in gens]) @ L0T + mean  # x(t0) ~ N(x̄0, Σ0)
        xh = np.broadcast_to(mean, (B, n)).copy()
        err = field_error(xh - x, M)  # eᵀ M e
        acc = 0.5 * err
        d = err - filter_error[0]
        s1[0] += d.sum()
        s2[0] += d @ d
        sl = slice(b0, b0 + kb)
        xk[0, sl], xhk[0, sl], ek[0, sl] = x[:kb], xh[:kb], err[:kb]
        noise = np.empty((B, _BLOCK, 2 * n + m))
        for j0 in range(0, N, _BLOCK):
            jl = min(_BLOCK, N - j0)
            for i, g in enumerate(gens):
                g.standard_normal(out=noise[i, :jl])
            for j in range(jl):
                k = j0 + j
                W = noise[:, j]
                x = x @ FhT + W[:, :n] @ LhT  # x(s_k) = F x(t_k) + w
                xh = xh @ FhT  # predict to s_k
                if team:  # y_k = H(P(s_k)) x(s_k) + v_k, the rank-m update
                    y = x @ cT[k] + W[:, 2 * n :] @ LvT
                    xh += (y - xh @ cT[k]) @ KT[k]
                else:
                    y = x @ c[k] + sR * W[:, 2 * n]  # y_k = C(p(s_k)) x(s_k) + v_k
                    xh += (y - xh @ c[k])[:, None] * K[k]  # update with the reading
                x = x @ FhT + W[:, n : 2 * n] @ LhT  # x(t_{k+1})
                xh = xh @ FhT  # predict to t_{k+1}
                e = xh - x
                err = np.sum((e @ M) * e, axis=1)  # eᵀ M e, as field_error()
                acc += err
                d = err - filter_error[k + 1]
                s1[k + 1] += d.sum()
                s2[k + 1] += d @ d
                if kb:
                    xk[k + 1, sl], xhk[k + 1, sl], ek[k + 1, sl] = x[:kb], xh[:kb], err[:kb]
                    yk[k, sl] = y[:kb]
            meter.update(b0 * N + (j0 + jl) * B)
        integrated[b0 : b0 + B] = h * (acc - 0.5 * err)
    meter.close()

    mean_error = filter_error + s1 / runs
    var = (s2 - s1**2 / runs) / (runs - 1) if runs > 1 else np.full(N + 1, np.nan)
    return Simulation(
        t=t,
        p=path.p(t),
        readings_t=s,
        readings_p=ps,
        dt=h,
        runs=runs,
        seed=seed,
        first_run=first_run,
        gain_scale=gain_scale,
        estimation_weight=problem.estimation_weight,
        P=P,
        Sigma=Sigma,
        filter_error=filter_error,
        predicted=predicted,
        mean_error=mean_error,
        std_error=np.sqrt(np.clip(var, 0.0, None)),
        integrated_error=integrated,
        x=xk,
        xhat=xhk,
        y=yk,
        errors=ek,
        wall_time=time.perf_counter() - start,
    )


def _count(value: Any, param: str, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise invalid(param, f"must be a whole number; got {value!r}")
    if value < minimum:
        raise invalid(param, f"must be >= {minimum}; got {value!r}")
    return int(value)


class _Progress:
    """One updating line on stderr, shown only once a second has passed."""

    def __init__(self, total: int, enabled: bool):
        self.total = max(total, 1)
        self.enabled = enabled
        self.start = time.perf_counter()
        self.last = 0.0
        self.shown = False

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        now = time.perf_counter() - self.start
        if now < 1.0 or now - self.last < 0.2:
            return
        self.last = now
        self.shown = True
        frac = done / self.total
        eta = now * (1 - frac) / max(frac, 1e-9)
        sys.stderr.write(
            f"\rsimulate: {100 * frac:5.1f}%  {now:6.1f} s elapsed, ~{eta:.0f} s left "
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.shown:
            sys.stderr.write(
                f"\rsimulate: 100.0%  {time.perf_counter() - self.start:6.1f} s" + " " * 20 + "\n"
            )
            sys.stderr.flush()


# --------------------------------------------------------------------------- reports


def summary(sim: Simulation, level: float = 0.95) -> dict[str, Any]:
    """Predicted vs measured mean error, as plain numbers (what ``fieldwatch simulate`` prints).

    ``z`` values are (measured − predicted) / standard error; ``coverage`` is
    the fraction of grid times whose ``level`` band holds the prediction.

    Raises
    ------
    InputError
        Fewer than 2 runs (no standard error).
    NonFiniteError
        A number of the summary is not finite.
    """
    if sim.runs < 2:
        raise invalid(
            "runs",
            f"must be >= 2 for a summary (its band needs a standard deviation); got {sim.runs}",
        )
    out: dict[str, Any] = {
        "runs": sim.runs,
        "seed": sim.seed,
        "dt": sim.dt,
        "steps": sim.t.size - 1,
        "gain_scale": sim.gain_scale,
        "level": level,
        "estimation_weight": sim.estimation_weight,
        "wall_time": sim.wall_time,
    }
    integ = sim.integrated(level)
    out["integrated"] = integ
    half = float(ndtri(0.5 + level / 2)) * sim.standard_error[-1]
    out["final"] = {
        "t": float(sim.t[-1]),
        "measured": float(sim.mean_error[-1]),
        "half_width": float(half),
        "filter": float(sim.filter_error[-1]),
    }
    if sim.predicted is not None:
        pred = sim.predicted
        out["final"]["predicted"] = float(pred[-1])
        se_int = integ["standard_error"]
        out["integrated"]["z"] = (integ["measured"] - integ["predicted"]) / se_int
        out["final"]["z"] = float((sim.mean_error[-1] - pred[-1]) / sim.standard_error[-1])
        lo, hi = sim.band(level)
        inside = (pred >= lo) & (pred <= hi)
        out["coverage"] = float(np.mean(inside[1:]))  # t0: no noise in the mean of a known prior
        out["discretisation_bias"] = float(np.max(np.abs(sim.filter_error - pred) / pred))
    with np.errstate(all="ignore"):
        bad = [k for k, v in flatten_numbers(out) if not np.isfinite(v)]
    if bad:  # before anything is printed or written
        raise NonFiniteError(f"the simulation's summary is not finite: {', '.join(bad)}")
    return out


def format_summary(s: dict[str, Any], label: str) -> list[str]:
    """Lines of text for :func:`summary`'s result."""
    pct = f"{100 * s['level']:.0f}%"
    lines = [
        f"{label}",
        f"  {s['runs']} runs (seed {s['seed']}), dt = {s['dt']:.6g} ({s['steps']} steps), "
        f"{s['wall_time']:.2f} s",
        "  field error ∫_Q (φ̂ − φ)² dq; Theorem 1: its mean is tr(MΣ(t)) with M = ∫CᵀC",
        f"  {'':18s}{'predicted':>14s}   measured mean ± {pct} band",
    ]
    for key, name in (("integrated", "∫ over [t0, tf]"), ("final", f"at t = {s['final']['t']:g}")):
        r = s[key]
        pred = f"{r['predicted']:14.6g}" if "predicted" in r else f"{'-':>14s}"
        z = f"   (z = {r['z']:+.2f})" if "z" in r else ""
        lines.append(f"  {name:18s}{pred}   {r['measured']:.6g} ± {r['half_width']:.3g}{z}")
    if "coverage" in s:
        lines.append(
            f"  the {pct} band holds the prediction at {100 * s['coverage']:.1f}% of the grid times"
        )
        lines.append(
            f"  discretisation: |tr(MP) − tr(MΣ)| / tr(MΣ) <= {s['discretisation_bias']:.2g}"
        )
    if s["gain_scale"] != 1.0:
        lines.append(f"  filter gain scaled by {s['gain_scale']:g} (not the Kalman filter)")
    if s["estimation_weight"] != 1.0:
        lines.append(
            f"  (the cost's tr(MΣ) is estimation_weight = {s['estimation_weight']:.6g} times these)"
        )
    return lines


def flatten_numbers(doc: dict, prefix: str = ""):
    """``(dotted key, value)`` of the numbers in a nested dict."""
    for k, v in doc.items():
        if isinstance(v, dict):
            yield from flatten_numbers(v, f"{prefix}{k}.")
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            yield f"{prefix}{k}", float(v)
