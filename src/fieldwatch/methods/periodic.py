"""Persistent monitoring as a periodic problem: the loop with the least average cost.

The paper's conclusion names infinite-horizon, periodic trajectories as the
next step. Over a long horizon the optimum of (4) spends most of its time
near such a loop (a turnpike), so the loop is also the natural start for long
horizons (paper-c: tf = 200 s, about 136 laps).

Problem: minimise the average running cost

.. math:: ρ = \\frac{1}{T}\\int_0^T (\\tfrac{w_u}{2}\\|u\\|^2 + \\operatorname{tr}(MΣ))\\,dt

over closed paths of any period T, with Σ the periodic solution of the
Riccati equation (6) along the path. Necessary conditions: eq. (16) with all
of Σ, p, Λ, λ periodic, and, T being free, ``H = ρ`` (the derivative of the
optimal cost over one lap with respect to T is H). On ``s = t/T ∈ [0, 1]``
with the unknown parameter T and the running cost ``z`` as an extra state,
``solve_bvp`` solves

    dy/ds = T f(y),  dz/ds = T L(y),  y(0) = y(1) (but λ_y),  z(0) = 0,
    p_y(0) = phase,  H(y(0)) = z(1) / T.

λ_y's periodicity is dropped because it follows from the others (H is
conserved), and the phase condition removes the shift along the loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_bvp, solve_ivp
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from ..errors import InputError
from ..model.pmp import Layout, NecessaryConditions
from ..model.problem import Problem
from ..model.riccati import evaluate, riccati_rhs
from ..model.symmetric import pack, trace_weights, unpack
from ..model.trajectory import Trajectory, path_from_callables, path_from_samples
from .verify import COST_RTOL, Progress, Stopwatch, no_progress


@dataclass(frozen=True, eq=False)
class PeriodicOrbit:
    """A closed loop and what it costs per unit time.

    Attributes
    ----------
    success : bool
        The BVP converged and the loop passed verification.
    message : str
    period : float
        T.
    average_cost : float
        ρ, the running cost per unit time (eq. (4)'s integrand averaged over a lap).
    t : ndarray, shape (N,)
        Times of one lap, 0 to T.
    p, u, lam : ndarray, shape (N, 2)
    Sigma, Lam : ndarray, shape (N, n, n)
    H : ndarray, shape (N,)
    verification : dict
        ``lap_cost_relative_error`` (evaluator's cost of one lap vs ρT),
        ``periodicity_error`` (‖Σ(T) − Σ(0)‖ / ‖Σ(0)‖ by the evaluator),
        ``hamiltonian_relative_drift``, ``hamiltonian_minus_rho``.
    """

    success: bool
    message: str
    period: float
    average_cost: float
    t: np.ndarray
    p: np.ndarray
    u: np.ndarray
    Sigma: np.ndarray
    Lam: np.ndarray
    lam: np.ndarray
    H: np.ndarray
    verification: dict = field(default_factory=dict)

    def path(self, t0: float, tf: float, start: np.ndarray | None = None) -> Trajectory:
        """The loop repeated over [t0, tf]; with ``start``, a smooth 1-unit-of-time
        approach from ``start`` to the loop point nearest to it."""
        curve = CubicHermiteSpline(self.t, self.p, self.u, axis=0)
        T = self.period
        k = 0 if start is None else int(np.argmin(np.linalg.norm(self.p - start, axis=1)))
        phase0 = self.t[k]
        lead = 0.0 if start is None else min(1.0, 0.25 * (tf - t0))
        target = self.p[k]

        def p(t):
            t = np.asarray(t, dtype=float)
            out = curve((phase0 + t - t0 - lead) % T)
            if lead > 0:
                x = np.clip((t - t0) / lead, 0.0, 1.0)[..., None]
                s = x**3 * (10 - 15 * x + 6 * x**2)
                out = np.where(x < 1, start + (target - start) * s, out)
            return out

        def u(t):
            t = np.asarray(t, dtype=float)
            out = curve((phase0 + t - t0 - lead) % T, 1)
            if lead > 0:
                x = np.clip((t - t0) / lead, 0.0, 1.0)[..., None]
                ds = 30 * x**2 * (1 - x) ** 2 / lead
                out = np.where(x < 1, (target - start) * ds, out)
            return out

        laps = (tf - t0) / T
        return path_from_callables(p, u, t0, tf, knots=int(max(200, 80 * laps)))


def _circle_guess(problem: Problem, radius: float, period: float, nodes: int):
    """Σ, Λ swept to periodicity along a circle about the centres' centroid."""
    nc = NecessaryConditions(problem)
    L = nc.layout
    centre = problem.basis.centres.mean(axis=0)
    w = 2 * np.pi / period

    def pos(t):
        a = w * np.asarray(t, dtype=float)
        return centre + radius * np.stack([np.cos(a), np.sin(a)], axis=-1)

    def vel(t):
        a = w * np.asarray(t, dtype=float)
        return radius * w * np.stack([-np.sin(a), np.cos(a)], axis=-1)

    def fwd(t, s):
        return pack(
            riccati_rhs(unpack(s, problem.n), problem.C(pos(t)), problem.A, problem.Q, problem.R)
        )

    laps = 12
    s0 = solve_ivp(
        fwd, (0, laps * period), pack(problem.Sigma0), method="Radau", rtol=1e-8, atol=1e-10
    ).y[:, -1]
    t = np.linspace(0.0, period, nodes)
    Sig = solve_ivp(fwd, (0, period), s0, method="Radau", t_eval=t, rtol=1e-8, atol=1e-10).y.T
    Sig_of_t = CubicSpline(t, np.vstack([Sig[:-1], Sig[:1]]), axis=0, bc_type="periodic")

    def back(tt, z):
        y = np.concatenate([Sig_of_t(tt % period), pos(tt), z]).reshape(-1, 1)
        return nc.rhs(None, y)[L.m + 2 :, 0]

    zs = solve_ivp(
        back,
        (laps * period, 0.0),
        np.zeros(L.m + 2),
        method="LSODA",
        rtol=1e-8,
        atol=1e-12,
        dense_output=True,
    )
    Lam = zs.sol(t)[: L.m].T
    lam = -problem.control_weight * vel(t)  # consistent with u = −λ/w_u
    return t, L.stack(unpack(Sig, problem.n), pos(t), unpack(Lam, problem.n), lam)


class _PeriodicBVP:
    """The time-scaled periodic BVP (see the module docstring)."""

    def __init__(self, problem: Problem, phase_y: float):
        self.nc = NecessaryConditions(problem)
        self.L: Layout = self.nc.layout
        self.ny = self.L.size
        self.phase_y = phase_y
        self.drop = self.L.lam.start + 1  # λ_y
        self.w_trace = trace_weights(problem.M)

    def fun(self, s, Y, P):
        T, y = P[0], Y[: self.ny]
        return np.vstack([T * self.nc.rhs(None, y), T * self.nc.running_cost(y)[None, :]])

    def jac(self, s, Y, P):
        T, y = P[0], Y[: self.ny]
        k = Y.shape[1]
        J = np.zeros((self.ny + 1, self.ny + 1, k))
        J[: self.ny, : self.ny] = T * self.nc.rhs_jacobian(None, y)
        # L = ‖λ‖² / (2 w_u) + tr(MΣ)
        J[self.ny, self.L.Sigma] = T * self.w_trace[:, None]
        J[self.ny, self.L.lam] = T * y[self.L.lam] / self.nc.problem.control_weight
        dP = np.zeros((self.ny + 1, 1, k))
        dP[: self.ny, 0] = self.nc.rhs(None, y)
        dP[self.ny, 0] = self.nc.running_cost(y)
        return J, dP

    def bc(self, Ya, Yb, P):
        T = P[0]
        periodic = np.delete(Ya[: self.ny] - Yb[: self.ny], self.drop)
        H0 = self.nc.hamiltonian(Ya[: self.ny, None])[0]
        return np.concatenate(
            [periodic, [Ya[self.ny], Ya[self.L.p.start + 1] - self.phase_y, H0 - Yb[self.ny] / T]]
        )


def _verify_orbit(problem: Problem, t, p, u, Sigma, rho):
    """Re-cost one lap with the evaluator, from Σ(0), and check Σ(T) = Σ(0)."""
    lap = problem.replace(t0=0.0, tf=float(t[-1]), p0=p[0], Sigma0=Sigma[0], name="lap")
    ev = evaluate(lap, path_from_samples(t, p, u))
    lap_rel = abs(ev.cost - rho * t[-1]) / abs(ev.cost)
    per = float(np.linalg.norm(ev.Sigma[-1] - Sigma[0]) / np.linalg.norm(Sigma[0]))
    return {
        "lap_cost_evaluator": ev.cost,
        "lap_cost_relative_error": float(lap_rel),
        "periodicity_error": per,
    }


def solve_periodic(
    problem: Problem,
    *,
    radii: tuple[float, ...] = (0.4, 0.33, 0.25),
    periods: tuple[float, ...] = (1.5,),
    nodes: int = 200,
    tol: float = 1e-6,
    max_nodes: int = 5_000,
    progress: Progress | None = None,
) -> PeriodicOrbit:
    """The periodic loop of least average cost, from circles about the centres' centroid.

    Parameters
    ----------
    problem : Problem
        Running cost (4) only; its horizon, p0 and Σ0 are not used.
    radii : tuple of float
        Starting radii, as fractions of the mean distance from the centroid to the centres.
    periods : tuple of float
        Starting periods.
    nodes, tol, max_nodes
        solve_bvp's initial mesh, tolerance and mesh cap.

    Notes
    -----
    Newton's basin is narrow: on paper-c the loop is found from r = 0.4 and
    0.33 (times 10.8) with T = 1.5, but not from 0.3 or 0.45. The defaults are
    those measured starts; a failure is reported, never a loop that did not verify.

    Returns
    -------
    PeriodicOrbit
        The lowest average cost among the starts that converged and passed
        verification (lap cost re-computed by the evaluator within 1e-6,
        Σ periodic within 1e-6, H = ρ); ``success=False`` if none did.
    """
    if problem.cost != "running":
        raise InputError(
            "a periodic loop needs the running cost (4); cost is 'terminal'", param="cost"
        )
    if problem.n < 2:
        raise InputError(
            "a periodic loop needs at least two basis functions; with one the robot parks",
            param="basis.centres",
        )
    progress = progress or no_progress
    centroid = problem.basis.centres.mean(axis=0)
    scale = float(np.mean(np.linalg.norm(problem.basis.centres - centroid, axis=1)))
    best: PeriodicOrbit | None = None
    tried = []
    for rf in radii:
        for T0 in periods:
            clock = Stopwatch()
            progress(f"periodic loop from a circle r = {rf * scale:.3g}, T = {T0:g}")
            s_t, y = _circle_guess(problem, rf * scale, T0, nodes)
            bvp = _PeriodicBVP(problem, phase_y=float(y[Layout(problem.n).p.start + 1, 0]))
            z = np.concatenate([[0.0], np.cumsum(np.diff(s_t) * bvp.nc.running_cost(y)[1:])])
            try:
                sol = solve_bvp(
                    bvp.fun,
                    bvp.bc,
                    s_t / T0,
                    np.vstack([y, z]),
                    p=[T0],
                    fun_jac=bvp.jac,
                    tol=tol,
                    max_nodes=max_nodes,
                )
            except (MemoryError, np.linalg.LinAlgError) as exc:
                tried.append(f"r={rf * scale:.3g}, T0={T0:g}: {type(exc).__name__}")
                continue
            if sol.status != 0 or not np.all(np.isfinite(sol.y)) or not sol.p[0] > 0:
                tried.append(f"r={rf * scale:.3g}, T0={T0:g}: {sol.message}")
                continue
            orbit = _orbit_from(problem, bvp, sol)
            tried.append(
                f"r={rf * scale:.3g}, T0={T0:g}: T={orbit.period:.4g}, "
                f"rho={orbit.average_cost:.6g}, "
                f"{'verified' if orbit.success else orbit.message} "
                f"({clock.elapsed:.1f} s)"
            )
            progress("  " + tried[-1])
            if orbit.success and (best is None or orbit.average_cost < best.average_cost):
                best = orbit
    if best is None:
        message = "no periodic loop converged and verified: " + "; ".join(tried)
        return PeriodicOrbit(False, message, np.nan, np.nan, *(np.empty(0),) * 7)
    return PeriodicOrbit(
        **{**best.__dict__, "message": best.message + " | tried: " + "; ".join(tried)}
    )


def _orbit_from(problem: Problem, bvp: _PeriodicBVP, sol) -> PeriodicOrbit:
    L, nc = bvp.L, bvp.nc
    T = float(sol.p[0])
    t = sol.x * T
    y = sol.y[: bvp.ny]
    Sigma, p, Lam, lam = L.split(y)
    u = nc.control(lam)
    rho = float(sol.y[bvp.ny, -1] / T)
    H = nc.hamiltonian(y)
    figures = _verify_orbit(problem, t, p, u, Sigma, rho)
    drift = float(np.ptp(H) / np.max(np.abs(H)))
    figures.update(
        hamiltonian_relative_drift=drift,
        hamiltonian_minus_rho=float(abs(H[0] - rho) / rho),
        bvp_max_rms_residual=float(np.max(sol.rms_residuals)),
        nodes=int(t.size),
    )
    failures = []
    if figures["lap_cost_relative_error"] > COST_RTOL:
        failures.append(f"lap cost differs from ρT by {figures['lap_cost_relative_error']:.2e}")
    if figures["periodicity_error"] > COST_RTOL:
        failures.append(f"Σ is not periodic ({figures['periodicity_error']:.2e})")
    if drift > 1e-4:
        failures.append(f"Hamiltonian drifts by {drift:.2e}")
    ok = not failures
    msg = (
        f"periodic loop: period {T:.6g}, average cost {rho:.8g}"
        if ok
        else "loop not verified: " + "; ".join(failures)
    )
    return PeriodicOrbit(ok, msg, T, rho, t, p, u, Sigma, Lam, lam, H, figures)
