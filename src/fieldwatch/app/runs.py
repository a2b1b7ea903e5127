"""The run being drawn: a solved scenario, its path and ``Σ(t)`` between samples, times to draw at.

``Σ(t)`` between the solution's samples is the cubic Hermite interpolant of
its ``Sigma`` with the slopes ``Σ̇`` of the Riccati equation (6) at the samples
(the interpolant ``solve_bvp`` itself returns, fourth order in the mesh step);
:meth:`Run.covariance` with ``exact=True`` integrates (6) instead
(:func:`fieldwatch.model.judge.evaluate`), which is much slower on long horizons
(minutes on paper-c).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path as FilePath
from typing import Any

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from ..errors import InputError, invalid
from ..methods.result import Solution, load_solution
from ..model.judge import evaluate
from ..model.problem import Problem, as_array
from ..model.riccati import riccati_rhs, riccati_rhs_team
from ..model.trajectory import Trajectory, path_from_samples
from .scenario import Scenario, load_scenario


@dataclass(frozen=True, eq=False)
class Run:
    """A solved scenario: what every picture is drawn from.

    Parameters
    ----------
    scenario : Scenario
        The scenario solved (its problem gives the field, M and the horizon).
    solution : Solution
        A solution with a trajectory (``t``, ``p``, ``u``, ``Sigma`` non-empty).
    source : str
        Where it came from (a run directory), for titles and messages.
    """

    scenario: Scenario
    solution: Solution
    source: str = ""

    def __post_init__(self) -> None:
        sol, n = self.solution, self.scenario.problem.n
        where = f"run {self.source!r}" if self.source else "run"
        if sol.t is None or sol.t.size < 2:
            raise InputError(
                f"{where} holds no trajectory to plot (solver said: {sol.message})",
                param="run_dir",
            )
        N = sol.t.size
        m = self.scenario.problem.m
        robot = (N, 2) if m == 1 else (N, m, 2)  # a team: one path per robot
        for name, shape in (("p", robot), ("u", robot), ("Sigma", (N, n, n))):
            actual = getattr(sol, name).shape
            if actual != shape:
                raise InputError(
                    f"{where}: {name} has shape {actual}; expected {shape} for the "
                    f"scenario {self.scenario.name!r} (n = {n}, {m} robot{'s' * (m > 1)})",
                    param="run_dir",
                )

    @property
    def problem(self) -> Problem:
        return self.scenario.problem

    @property
    def name(self) -> str:
        return self.scenario.name

    @property
    def t0(self) -> float:
        """Start of what can be drawn: the horizon's t0."""
        return float(self.problem.t0)

    @property
    def tf(self) -> float:
        """End of what can be drawn: the horizon's tf, or the solution's last sample where
        that is clearly earlier (one lap of a periodic loop): nothing is extrapolated."""
        pr, end = self.problem, float(self.solution.t[-1])
        return end if end < pr.tf - 1e-9 * max(pr.duration, 1.0) else float(pr.tf)

    @cached_property
    def path(self) -> Trajectory:
        """The solution's path: the cubic Hermite spline through ``(t, p, u)``."""
        sol = self.solution
        return path_from_samples(sol.t, sol.p, sol.u)

    @property
    def robots(self) -> int:
        """Number of robots (1, or a team's m)."""
        return self.problem.m

    def position(self, times: Any) -> np.ndarray:
        """Robot position at ``times``, shape (k,) -> (k, 2) (a team's: (k, m, 2))."""
        return self.path.p(np.asarray(times, dtype=float))

    @cached_property
    def _Sigma_spline(self) -> CubicHermiteSpline:
        sol, pr = self.solution, self.problem
        # slopes Σ̇ = AΣ + ΣAᵀ − ΣCᵀR⁻¹CΣ + Q at the samples, eq. (6) (a team: ΣHᵀR⁻¹HΣ)
        if pr.m > 1:
            dSigma = riccati_rhs_team(sol.Sigma, pr.H(sol.p), pr.A, pr.Q, pr.R_inv)
        else:
            dSigma = riccati_rhs(sol.Sigma, pr.C(sol.p), pr.A, pr.Q, pr.R)
        N = sol.t.size
        return CubicHermiteSpline(sol.t, sol.Sigma.reshape(N, -1), dSigma.reshape(N, -1))

    def covariance(self, times: Any, exact: bool = False) -> np.ndarray:
        """``Σ(t)`` at ``times``, shape (k,) -> (k, n, n).

        Parameters
        ----------
        times : array_like, shape (k,)
            In ``[t0, tf]``.
        exact : bool
            False: the Hermite interpolant of the solution's ``Sigma`` (exact at
            its samples). True: the Riccati equation (6) integrated along the
            path by :func:`fieldwatch.model.judge.evaluate` (``rtol = 1e-9``).
        """
        tau = np.asarray(times, dtype=float).reshape(-1)
        n = self.problem.n
        if exact:
            uniq, inverse = np.unique(tau, return_inverse=True)
            return evaluate(self.problem, self.path, t_eval=uniq, rtol=1e-9).Sigma[inverse]
        S = self._Sigma_spline(tau).reshape(-1, n, n)
        return 0.5 * (S + np.swapaxes(S, -1, -2))

    def trail(self, t: float, since: float | None = None) -> np.ndarray:
        """The trajectory up to ``t``: the solution's ``p`` at its times ``≤ t``, then ``p(t)``.

        Parameters
        ----------
        t : float
        since : float, optional
            Drop the samples before ``since`` (a trail of bounded length).

        Returns
        -------
        ndarray, shape (k, 2) (a team's: (k, m, 2))
            ``p`` at the knots in ``[since, t]``, followed by ``p(t)`` unless ``t``
            is itself a knot.
        """
        sol = self.solution
        keep = sol.t <= t
        if since is not None:
            keep &= sol.t >= since
        pts = sol.p[keep]
        if not np.any(sol.t == t):
            pts = np.concatenate([pts, self.position(t)[None]])
        return pts

    @property
    def label(self) -> str:
        sol = self.solution
        status = "verified" if sol.success else "NOT verified"
        return f"{self.name} ({sol.method}, {status}, J = {sol.cost:.6g})"


def load_run(run_dir: str | os.PathLike) -> Run:
    """The run in a directory written by ``fieldwatch solve`` (:meth:`Solution.save`).

    Raises
    ------
    InputError
        Not a directory, ``scenario.toml`` or a solution file missing or
        malformed, or no trajectory in it.
    """
    d = FilePath(run_dir)
    if not d.is_dir():
        raise InputError(f"run directory {str(d)!r}: no such directory", param="run_dir")
    if not (d / "scenario.toml").is_file():
        raise InputError(f"run directory {str(d)!r}: missing scenario.toml", param="run_dir")
    return Run(load_scenario(d / "scenario.toml"), load_solution(d), source=str(d))


def check_times(run: Run, times: Any = None, default: str = "plot") -> np.ndarray:
    """Times to draw at: ``times`` if given, else a default; all in ``[t0, tf]``.

    Parameters
    ----------
    run : Run
    times : array_like, optional
    default : {"plot", "field"}
        ``"plot"``: the scenario's ``plot_times`` (the paper's, for the built-ins),
        else six evenly spaced times. ``"field"``: :func:`field_times`.

    Raises
    ------
    InputError
        Empty, not 1-D, or outside the horizon.
    """
    pr, t0, tf = run.problem, run.t0, run.tf
    if times is None:
        if default == "field":
            return field_times(pr, end=tf)
        own = [t for t in run.scenario.plot_times if t0 <= t <= tf]
        return np.array(own) if own else np.linspace(t0, tf, 6)
    tau = as_array(times, "times").reshape(-1)
    slack = 1e-9 * max(pr.duration, 1.0)
    bad = tau[(tau < t0 - slack) | (tau > tf + slack)]
    if tau.size == 0 or bad.size:
        raise invalid(
            "times",
            f"must be one or more times in [t0, tf] = [{t0:g}, {tf:g}]; got {tau.tolist()}",
        )
    return np.clip(tau, t0, tf)


def field_times(problem: Problem, count: int = 4, end: float | None = None) -> np.ndarray:
    """Default times of :func:`plot_field`: ``count`` times over three correlation times.

    The weights decorrelate at the slowest rate of ``A`` (``1/0.99`` s on the
    paper's cases), so panels that far apart show the field evolving rather
    than unrelated snapshots. The span is capped by the horizon (or by ``end``).
    """
    rate = float(np.min(np.abs(np.linalg.eigvals(problem.A).real)))
    horizon = problem.duration if end is None else min(problem.duration, end - problem.t0)
    span = horizon if rate == 0 else min(horizon, 3.0 / rate)
    return problem.t0 + np.linspace(0.0, span, count)
