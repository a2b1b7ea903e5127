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
conserved), and the phase condition removes the shift along the loop. It
follows only up to sign (H is even in λ_y once the rest is periodic), so the
seam is put where |u_y| is largest and a velocity jump at the seam fails
verification (``seam_velocity_jump``): with the seam at u_y ≈ 0, Newton can
converge to the spurious root λ_y(T) = −λ_y(0), a loop with a kink.

The loop's Σ-map (Floquet multipliers, :func:`floquet_multipliers`) and how
fast Σ settles from any Σ0 (:func:`lap_contraction`) are measured here; the
gradient method on the periodic problem (:mod:`.periodic_gradient`) finds
starts for :func:`polish_loop` from plain loops.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_bvp, solve_ivp
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from ..errors import InputError
from ..model.judge import evaluate
from ..model.pmp import Layout, NecessaryConditions
from ..model.problem import Problem
from ..model.riccati import Evaluation, riccati_jacobian, riccati_rhs
from ..model.symmetric import pack, trace_weights, unpack
from ..model.trajectory import Trajectory, path_from_callables, path_from_samples
from .contract import require_one_robot
from .paths import smootherstep
from .verify import COST_RTOL, VERIFY_RTOL, Progress, Stopwatch, no_progress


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
        ``hamiltonian_relative_drift``, ``hamiltonian_minus_rho``,
        ``seam_velocity_jump`` (‖u(T) − u(0)‖ / max ‖u‖: the loop is smooth).
    evaluation : Evaluation or None
        The evaluator's lap from Σ(0) along the loop (the judge's cost ρT and Σ).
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
    evaluation: Evaluation | None = None

    def path(self, t0: float, tf: float, start: np.ndarray | None = None) -> Trajectory:
        """The loop repeated over [t0, tf] (:func:`tiled_loop`)."""
        return tiled_loop(self.t, self.p, self.u, t0, tf, start)


def tiled_loop(
    t: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    t0: float,
    tf: float,
    start: np.ndarray | None = None,
    phase: float | None = None,
) -> Trajectory:
    """One lap (samples ``t`` from 0 to T, ``p``, ``u``) repeated over [t0, tf].

    With ``start``, the path begins there with a smooth approach (a smootherstep
    of one unit of time, or a quarter of the horizon if shorter) to the lap's
    point nearest to it (or, with ``phase``, to its point at that fraction of the
    lap): the transient leg of a turnpike start. The last leg is
    the loop's own (it does not come to rest at tf; a solver started from it
    finds the final leg).
    """
    t = np.asarray(t, dtype=float)
    curve = CubicHermiteSpline(t, p, u, axis=0)
    T = float(t[-1] - t[0])
    if phase is not None:
        phase0 = (float(phase) % 1.0) * T
    else:
        k = 0 if start is None else int(np.argmin(np.linalg.norm(p - start, axis=1)))
        phase0 = t[k] - t[0]
    lead = 0.0 if start is None else min(1.0, 0.25 * (tf - t0))
    target = curve(t[0] + phase0)

    def position(s):
        s = np.asarray(s, dtype=float)
        out = curve(t[0] + (phase0 + s - t0 - lead) % T)
        if lead > 0:
            x = np.clip((s - t0) / lead, 0.0, 1.0)[..., None]
            out = np.where(x < 1, start + (target - start) * smootherstep(x)[0], out)
        return out

    def velocity(s):
        s = np.asarray(s, dtype=float)
        out = curve(t[0] + (phase0 + s - t0 - lead) % T, 1)
        if lead > 0:
            x = np.clip((s - t0) / lead, 0.0, 1.0)[..., None]
            out = np.where(x < 1, (target - start) * smootherstep(x)[1] / lead, out)
        return out

    laps = (tf - t0) / T
    return path_from_callables(position, velocity, t0, tf, knots=int(max(200, 80 * laps)))


def _circle_guess(problem: Problem, radius: float, period: float, nodes: int):
    """Σ, Λ swept to periodicity along a circle about the centres' centroid."""
    centre = problem.basis.centres.mean(axis=0)
    w = 2 * np.pi / period

    def pos(t):
        a = w * np.asarray(t, dtype=float)
        return centre + radius * np.stack([np.cos(a), np.sin(a)], axis=-1)

    def vel(t):
        a = w * np.asarray(t, dtype=float)
        return radius * w * np.stack([-np.sin(a), np.cos(a)], axis=-1)

    t = np.linspace(0.0, period, nodes)
    return t, _loop_guess(problem, pos, vel, period, t, problem.Sigma0, laps_sigma=12, laps_lam=12)


def _loop_guess(problem, pos, vel, period, t, Sigma_start, *, laps_sigma: int, laps_lam: int):
    """The BVP's start along a closed path: Σ swept to periodicity, Λ swept back, λ = −w_u u.

    Σ: ``laps_sigma`` laps of the Riccati equation (6) from ``Sigma_start``
    (Radau with the analytic Jacobian); the last lap is kept. Λ: the adjoint
    equation of (16) integrated backwards over ``laps_lam`` laps from 0 along
    that periodic Σ. Both converge at the rate of the lap map's Floquet
    multipliers (:func:`floquet_multipliers`). Returns ``y`` on the times ``t``
    of one lap (solve_bvp's layout).
    """
    nc = NecessaryConditions(problem)
    L = nc.layout
    n = problem.n

    def fwd(tt, s):
        C = problem.C(pos(tt % period))
        return pack(riccati_rhs(unpack(s, n), C, problem.A, problem.Q, problem.R))

    def fwd_jac(tt, s):
        return riccati_jacobian(unpack(s, n), problem.C(pos(tt % period)), problem.A, problem.R)

    opts = dict(method="Radau", jac=fwd_jac, rtol=1e-8, atol=1e-10)
    s0 = pack(np.asarray(Sigma_start, dtype=float))
    if laps_sigma > 1:
        s0 = solve_ivp(fwd, (0, (laps_sigma - 1) * period), s0, **opts).y[:, -1]
    Sig = solve_ivp(fwd, (0, period), s0, t_eval=t, **opts).y.T
    Sig_of_t = CubicSpline(t, np.vstack([Sig[:-1], Sig[:1]]), axis=0, bc_type="periodic")

    def back(tt, z):
        y = np.concatenate([Sig_of_t(tt % period), pos(tt % period), z]).reshape(-1, 1)
        return nc.rhs(None, y)[L.packed + 2 :, 0]

    zs = solve_ivp(
        back,
        (laps_lam * period, 0.0),
        np.zeros(L.packed + 2),
        method="LSODA",
        rtol=1e-8,
        atol=1e-12,
        dense_output=True,
    )
    Lam = zs.sol(t)[: L.packed].T
    lam = -problem.control_weight * vel(t)  # consistent with u = −λ/w_u
    return L.stack(unpack(Sig, n), pos(t), unpack(Lam, n), lam)


class _PolishTimeoutError(Exception):
    """The polish's deadline, met inside solve_bvp's residual."""


class _PeriodicBVP:
    """The time-scaled periodic BVP (see the module docstring).

    With ``period`` given, T is fixed there (a period at its bound): T is no
    unknown and the free-period condition ``H = ρ`` is dropped with it.
    """

    def __init__(
        self,
        problem: Problem,
        phase_y: float,
        period: float | None = None,
        deadline: float | None = None,
    ):
        self.deadline = deadline
        self.nc = NecessaryConditions(problem)
        self.L: Layout = self.nc.layout
        self.ny = self.L.size
        self.phase_y = phase_y
        self.period = None if period is None else float(period)
        self.drop = self.L.lam.start + 1  # λ_y
        self.w_trace = trace_weights(problem.M)

    def _T(self, P) -> float:
        return self.period if self.period is not None else P[0]

    def fun(self, s, Y, P=None):
        if self.deadline is not None and time.perf_counter() > self.deadline:
            raise _PolishTimeoutError
        T, y = self._T(P), Y[: self.ny]
        return np.vstack([T * self.nc.rhs(None, y), T * self.nc.running_cost(y)[None, :]])

    def jac(self, s, Y, P=None):
        T, y = self._T(P), Y[: self.ny]
        k = Y.shape[1]
        J = np.zeros((self.ny + 1, self.ny + 1, k))
        J[: self.ny, : self.ny] = T * self.nc.rhs_jacobian(None, y)
        # L = ‖λ‖² / (2 w_u) + tr(MΣ)
        J[self.ny, self.L.Sigma] = T * self.w_trace[:, None]
        J[self.ny, self.L.lam] = T * y[self.L.lam] / self.nc.problem.control_weight
        if self.period is not None:
            return J
        dP = np.zeros((self.ny + 1, 1, k))
        dP[: self.ny, 0] = self.nc.rhs(None, y)
        dP[self.ny, 0] = self.nc.running_cost(y)
        return J, dP

    def bc(self, Ya, Yb, P=None):
        periodic = np.delete(Ya[: self.ny] - Yb[: self.ny], self.drop)
        fixed = [Ya[self.ny], Ya[self.L.p.start + 1] - self.phase_y]
        if self.period is not None:
            return np.concatenate([periodic, fixed])
        T = P[0]
        H0 = self.nc.hamiltonian(Ya[: self.ny, None])[0]
        return np.concatenate([periodic, fixed, [H0 - Yb[self.ny] / T]])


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
    }, ev


def check_periodic(problem: Problem) -> None:
    """Refuse what has no periodic optimum to find: a terminal cost, a single basis.

    Raises
    ------
    InputError
    """
    require_one_robot(problem, "periodic")
    if problem.cost != "running":
        raise InputError(
            "a periodic loop needs the running cost (4); cost is 'terminal'", param="cost"
        )
    if problem.n < 2:
        raise InputError(
            "a periodic loop needs at least two basis functions; with one the robot parks",
            param="basis.centres",
        )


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
    check_periodic(problem)
    progress = progress or no_progress
    centroid = problem.basis.centres.mean(axis=0)
    scale = float(np.mean(np.linalg.norm(problem.basis.centres - centroid, axis=1)))
    best: PeriodicOrbit | None = None
    tried = []
    for rf in radii:
        for T0 in periods:
            clock = Stopwatch()
            what = f"r={rf * scale:.3g}, T0={T0:g}"
            progress(f"periodic loop from a circle r = {rf * scale:.3g}, T = {T0:g}")
            s_t, y = _circle_guess(problem, rf * scale, T0, nodes)
            orbit, note = _newton(problem, s_t, y, T0, tol=tol, max_nodes=max_nodes)
            tried.append(f"{what}: {note} ({clock.elapsed:.1f} s)")
            progress("  " + tried[-1])
            if orbit is not None and orbit.success:
                if best is None or orbit.average_cost < best.average_cost:
                    best = orbit
    if best is None:
        message = "no periodic loop converged and verified: " + "; ".join(tried)
        return PeriodicOrbit(False, message, np.nan, np.nan, *(np.empty(0),) * 7)
    return PeriodicOrbit(
        **{**best.__dict__, "message": best.message + " | tried: " + "; ".join(tried)}
    )


def polish_loop(
    problem: Problem,
    t: np.ndarray,
    Sigma: np.ndarray,
    p: np.ndarray,
    Lam: np.ndarray,
    u: np.ndarray,
    *,
    tol: float = 1e-6,
    max_nodes: int = 5_000,
    period: float | None = None,
    deadline: float | None = None,
) -> tuple[PeriodicOrbit | None, str]:
    """Newton on the periodic necessary conditions (16) from a loop (the module docstring's BVP).

    Parameters
    ----------
    problem : Problem
    t : ndarray, shape (N,)
        Times of one lap, 0 to T (T = ``t[-1]``), the BVP's first mesh.
    Sigma, Lam : ndarray, shape (N, n, n)
        Periodic Σ and its costate Λ along the loop (a start: e.g. the
        discrete ones of :func:`fieldwatch.methods.periodic_gradient.discrete_lap`).
    p, u : ndarray, shape (N, 2)
        The loop and its velocity (λ starts at ``−w_u u``).
    tol, max_nodes
        solve_bvp's tolerance and mesh cap.
    period : float, optional
        T fixed there (a period bound): the loop is stretched to it, T is no
        unknown, and ``H = ρ`` is not imposed; the orbit's ``drho_dT``
        (:func:`_orbit_from`) is then the bound's multiplier.
    deadline : float, optional
        ``time.perf_counter()`` past which solve_bvp is stopped (no orbit).

    Returns
    -------
    orbit : PeriodicOrbit or None
        None when solve_bvp did not converge; else the orbit, ``success``
        when it passed verification.
    note : str
        One line on the outcome.
    """
    t = np.asarray(t, dtype=float)
    T = float(t[-1] - t[0])
    if period is not None:  # the same path flown in the time ``period``: t·(period/T), u·(T/period)
        t, u, T = t[0] + (t - t[0]) * (period / T), np.asarray(u) * (T / period), float(period)
    # the seam where |u_y| is largest: the dropped λ_y(T) = λ_y(0) then follows from H's
    # conservation (which leaves λ_y(T) = ±λ_y(0)); at a seam with u_y ≈ 0 both signs are
    # near and Newton can settle on the spurious one, a loop with a kink in its velocity
    k = int(np.argmax(np.abs(np.asarray(u)[:-1, 1])))
    order = np.r_[k : t.size - 1, 0 : k + 1]
    t = np.r_[t[k:-1], t[: k + 1] + T] - t[k]
    Sigma, p, Lam, u = (np.asarray(a)[order] for a in (Sigma, p, Lam, u))
    L = Layout(problem.n)
    y = L.stack(Sigma, p, Lam, -problem.control_weight * u)
    return _newton(
        problem, t, y, T, tol=tol, max_nodes=max_nodes, fixed=period is not None, deadline=deadline
    )


def _newton(
    problem: Problem,
    t,
    y,
    T0: float,
    *,
    tol: float,
    max_nodes: int,
    fixed: bool = False,
    deadline: float | None = None,
):
    """solve_bvp on the periodic BVP from ``y`` on the times ``t`` of one lap of period T0.

    ``fixed``: T stays T0 (the BVP without the free-period condition).
    Returns ``(orbit, note)``: the orbit (verified or not) when solve_bvp
    converged, else None, and a one-line note of the outcome.
    """
    bvp = _PeriodicBVP(
        problem,
        phase_y=float(y[Layout(problem.n).p.start + 1, 0]),
        period=T0 if fixed else None,
        deadline=deadline,
    )
    z = np.concatenate([[0.0], np.cumsum(np.diff(t) * bvp.nc.running_cost(y)[1:])])
    try:
        sol = solve_bvp(
            bvp.fun,
            bvp.bc,
            t / T0,
            np.vstack([y, z]),
            p=None if fixed else [T0],
            fun_jac=bvp.jac,
            tol=tol,
            max_nodes=max_nodes,
        )
    except (MemoryError, np.linalg.LinAlgError) as exc:
        return None, type(exc).__name__
    except _PolishTimeoutError:
        return None, "stopped at its time cap"
    if sol.status != 0 or not np.all(np.isfinite(sol.y)) or not (fixed or sol.p[0] > 0):
        return None, sol.message
    orbit = _orbit_from(problem, bvp, sol)
    note = (
        f"T={orbit.period:.4g}, rho={orbit.average_cost:.6g}, "
        f"{'verified' if orbit.success else orbit.message}"
    )
    return orbit, note


def _orbit_from(problem: Problem, bvp: _PeriodicBVP, sol) -> PeriodicOrbit:
    L, nc = bvp.L, bvp.nc
    T = bvp.period if bvp.period is not None else float(sol.p[0])
    t = sol.x * T
    y = sol.y[: bvp.ny]
    Sigma, p, Lam, lam = L.split(y)
    u = nc.control(lam)
    rho = float(sol.y[bvp.ny, -1] / T)
    H = nc.hamiltonian(y)
    figures, ev = _verify_orbit(problem, t, p, u, Sigma, rho)
    drift = float(np.ptp(H) / np.max(np.abs(H)))
    jump = float(np.max(np.abs(u[-1] - u[0])) / max(float(np.max(np.abs(u))), 1e-300))
    figures.update(
        seam_velocity_jump=jump,
        hamiltonian_relative_drift=drift,
        hamiltonian_minus_rho=float(abs(H[0] - rho) / rho),
        # dJ/dT = H for the lap's cost J = ρT (the module docstring), so dρ/dT = (H − ρ)/T:
        # 0 at a free period, the multiplier of the bound where T is fixed there
        drho_dT=float((np.mean(H) - rho) / T),
        period_fixed=bvp.period is not None,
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
    if jump > COST_RTOL:  # λ_y(T) = −λ_y(0): the spurious root of the dropped condition
        failures.append(f"the velocity jumps at the seam by {jump:.2e} (relative)")
    ok = not failures
    msg = (
        f"periodic loop: period {T:.6g}, average cost {rho:.8g}"
        if ok
        else "loop not verified: " + "; ".join(failures)
    )
    return PeriodicOrbit(ok, msg, T, rho, t, p, u, Sigma, Lam, lam, H, figures, ev)


# --------------------------------------------------------------------------- the loop's Σ-map


def floquet_multipliers(problem: Problem, orbit: PeriodicOrbit, *, rtol: float = 1e-10):
    """The Floquet multipliers of the periodic Riccati solution: the lap map's linearisation.

    Along the loop, a perturbation of Σ follows the linearised Riccati
    equation (6), ``δΣ̇ = F δΣ + δΣ Fᵀ`` with ``F = A − Σ Cᵀ R⁻¹ C``, so over one
    lap ``δΣ(T) = Ψ δΣ(0) Ψᵀ`` where ``Ψ̇ = F Ψ``, ``Ψ(0) = I``. The
    multipliers of that map on symmetric matrices are the products
    ``μ_i μ_j`` (i ≤ j) of Ψ's eigenvalues ``μ_i``; all inside the unit
    circle means the loop's Σ is the stabilising periodic solution (and the
    lap map contracts near it at the rate of the largest modulus).

    Σ and Ψ are integrated together (Radau) from the orbit's Σ(0) along its path.

    Returns
    -------
    multipliers : ndarray, shape (n(n+1)/2,), complex
        By decreasing modulus.
    Psi : ndarray, shape (n, n)
    """
    n = problem.n
    m = n * (n + 1) // 2
    T = orbit.period
    curve = CubicHermiteSpline(orbit.t, orbit.p, orbit.u, axis=0)
    A, Q, R = problem.A, problem.Q, problem.R

    def rhs(t, y):
        Sigma = unpack(y[:m], n)
        Psi = y[m:].reshape(n, n)
        C = problem.C(curve(t))
        F = A - np.outer(Sigma @ C, C) / R
        return np.concatenate([pack(riccati_rhs(Sigma, C, A, Q, R)), (F @ Psi).ravel()])

    y0 = np.concatenate([pack(orbit.Sigma[0]), np.eye(n).ravel()])
    scale = max(float(np.max(np.abs(orbit.Sigma[0]))), 1.0)
    atol = np.concatenate([np.full(m, rtol * scale), np.full(n * n, rtol)])
    sol = solve_ivp(rhs, (0.0, T), y0, method="Radau", rtol=rtol, atol=atol, max_step=T / 50)
    if sol.status != 0:
        raise RuntimeError(f"the Floquet integration failed: {sol.message}")
    Psi = sol.y[m:, -1].reshape(n, n)
    mu = np.linalg.eigvals(Psi)
    i, j = np.triu_indices(n)
    products = mu[i] * mu[j]
    return products[np.argsort(-np.abs(products), kind="stable")], Psi


def lap_contraction(
    problem: Problem,
    orbit: PeriodicOrbit,
    starts: dict[str, np.ndarray],
    *,
    max_laps: int = 200,
    steps_per_lap: int = 2048,
):
    """How fast Σ settles onto the loop's periodic Σ from any Σ0, lap by lap.

    Σ is integrated over laps of the loop from each start at once, until every
    start's Σ moves less than 1e-13 (relative) over a lap (at most ``max_laps``),
    by the exact-flow (Strang) splitting of the Riccati equation (6) on
    ``steps_per_lap`` steps (half-step predictions ``e^{AΔ/2}``,
    ``Q_{Δ/2}``, and the exact flow of ``Σ̇ = −ΣCᵀR⁻¹CΣ`` with C frozen at
    the step's midpoint, which is the rank-one update with noise ``R/Δ``):
    second order in Δ and independent of the BVP. The contraction of lap k is
    ``‖Σ_k − Σ*‖ / ‖Σ_{k−1} − Σ*‖`` (Frobenius), Σ* the splitting's own periodic
    Σ (where every start ends), counted while the distance is above round-off;
    ``‖Σ* − Σ_orbit(0)‖`` is the splitting's error (``splitting_error``).

    Parameters
    ----------
    starts : dict of name -> ndarray, shape (n, n)
        Symmetric positive definite Σ0.

    Returns
    -------
    dict
        ``per_start``: {name: {"distances" (relative, at lap ends), "ratios",
        "laps_to_1e-9"}}, ``worst`` (the largest ratio met, any start, any
        lap), ``splitting_error``, ``spread`` (how far apart the starts end),
        ``laps`` (integrated),
        and ``last``: {name: Σ after the last lap}.
    """
    from ..model.discrete import step_batched
    from ..model.kalman import discretize

    T = orbit.period
    N = int(steps_per_lap)
    dt = T / N
    curve = CubicHermiteSpline(orbit.t, orbit.p, orbit.u, axis=0)
    C = problem.C(curve((np.arange(N) + 0.5) * dt))  # (N, n) at the steps' midpoints
    F, Qh = discretize(np.asarray(problem.A), np.asarray(problem.Q), dt / 2)
    r = problem.R / dt
    names = list(starts)
    S = np.array([np.asarray(starts[k], dtype=float) for k in names])  # (k, n, n)
    history = [S.copy()]
    for _ in range(max_laps):
        for k in range(N):
            S = step_batched(S, np.broadcast_to(C[k], S.shape[:2]), F, Qh, r)
        history.append(S.copy())
        step = np.abs(history[-1] - history[-2]).reshape(len(names), -1).max(axis=1)
        if np.all(step <= 1e-13 * np.abs(S).reshape(len(names), -1).max(axis=1)):
            break
    H = np.array(history)  # (laps + 1, k, n, n)
    laps = H.shape[0] - 1
    ref = H[-1, 0]
    scale = float(np.linalg.norm(ref))
    D = np.linalg.norm((H - ref).reshape(laps + 1, len(names), -1), axis=2) / scale
    out: dict = {
        "per_start": {},
        "last": dict(zip(names, S, strict=True)),
        "splitting_error": float(np.linalg.norm(ref - orbit.Sigma[0]) / scale),
        "spread": float(np.max(D[-1])),
        "laps": laps,
    }
    worst = 0.0
    for j, name in enumerate(names):
        d = D[:, j]
        ratios = [float(d[k] / d[k - 1]) for k in range(1, laps + 1) if d[k] > 1e-12]
        settled = np.nonzero(d < 1e-9)[0]
        out["per_start"][name] = {
            "distances": d.tolist(),
            "ratios": ratios,
            "laps_to_1e-9": int(settled[0]) if settled.size else None,
        }
        worst = max([worst, *ratios])
    out["worst"] = worst
    return out


def closed_loop_rate(
    problem: Problem,
    lap: Trajectory,
    *,
    max_laps: int = 400,
    tol: float = 1e-11,
    Sigma0: np.ndarray | None = None,
    deadline: float | None = None,
) -> dict:
    """Average cost per unit time of one closed lap flown forever, by the evaluator.

    The lap (a Trajectory from 0 to T that ends where it starts) is flown again and
    again from the problem's Σ0 (or ``Sigma0``); each lap's Σ(T) starts the next (eq. (6) by
    :func:`~fieldwatch.model.judge.evaluate`), until Σ at the lap's end moves
    less than ``tol`` relative. The last lap's cost over T is the rate ρ of (4)'s
    integrand in the steady patrol, the quantity the periodic method minimises;
    a baseline's loop is compared with its loop by this rate.

    Returns
    -------
    dict
        ``average_cost`` ρ, ``control_rate`` and ``estimation_rate`` (its parts),
        ``period`` T, ``laps`` flown, ``converged`` (Σ settled within ``max_laps``),
        ``evaluation``: the evaluator's last lap.
    """
    T = float(lap.tf - lap.t0)
    Sigma = np.asarray(problem.Sigma0 if Sigma0 is None else Sigma0, dtype=float)
    laps, moved = 0, np.inf
    while laps < max_laps and not moved <= tol:
        one = problem.replace(t0=lap.t0, tf=lap.tf, p0=lap.p(lap.t0), Sigma0=Sigma, name="lap")
        ev = evaluate(one, lap, rtol=VERIFY_RTOL, deadline=deadline)
        moved = float(np.linalg.norm(ev.Sigma[-1] - Sigma) / np.linalg.norm(ev.Sigma[-1]))
        Sigma = 0.5 * (ev.Sigma[-1] + ev.Sigma[-1].T)
        laps += 1
    return {
        "average_cost": ev.cost / T,
        "control_rate": ev.control_cost / T,
        "estimation_rate": ev.estimation_cost / T,
        "period": T,
        "laps": laps,
        "converged": moved <= tol,
        "evaluation": ev,
    }
