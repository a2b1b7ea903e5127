"""The two reference set-ups fieldwatch is timed against, written as a user would write them.

Neither uses fieldwatch's solvers: they read the problem's numbers (A, Q, R,
Σ0, p0, M, the basis) and nothing else. Only their answers are checked with
fieldwatch's evaluator, the same check every fieldwatch solver passes.

(a) :func:`paper_bvp` — the paper's method by hand: the necessary conditions
    (16) with full n×n matrices flattened into the state, handed to
    ``scipy.integrate.solve_bvp`` with finite-difference Jacobians (no
    ``fun_jac``/``bc_jac``), from the paper's constant guess on the paper's
    mesh.
(b) :func:`trapezoid_nlp` — a plain direct transcription: states
    ``[p, vec Σ]`` and controls ``u`` at ``N + 1`` nodes, trapezoidal
    defects of ``ṗ = u`` and the Riccati equation (6), the trapezoidal sum of
    the running cost, CasADi ``SX`` and IPOPT with its defaults, started from
    the robot held still at ``p0`` (Σ integrated along it).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.integrate import solve_bvp, solve_ivp

from fieldwatch.methods.guess import Guess
from fieldwatch.methods.verify import verify_trajectory
from fieldwatch.model.problem import Problem

#: trapezoidal references: a cost re-computed by the evaluator within this of the NLP's own
#: counts as verified (the transcription's own error is O(h²), far above the solvers' 1e-6)
TRAPEZOID_COST_RTOL = 1e-3


def _basis(problem: Problem, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """C (n, m) and ∂C/∂p (n, 2, m) at positions p (2, m)."""
    q = problem.basis.centres
    s2 = problem.basis.sigma**2
    d = q[:, :, None] - p[None, :, :]  # q_i − p
    c = problem.basis.K * np.exp(-np.sum(d**2, axis=1) / (2 * s2))
    return c, c[:, None, :] * d / s2


def paper_bvp(
    problem: Problem,
    guess: Guess,
    *,
    nodes: int,
    tol: float = 1e-6,
    max_nodes: int = 50_000,
) -> dict[str, Any]:
    """Reference (a): eq. (16) by ``solve_bvp`` with finite-difference Jacobians.

    State per node: ``vec Σ`` (n²), ``p`` (2), ``vec Λ`` (n²), ``λ`` (2).
    The guess is the scenario's ``[guess]`` held constant (``p`` may be the
    paper's ellipse for case C), on ``nodes`` evenly spaced mesh points.
    """
    start = time.perf_counter()
    n = problem.n
    nn = n * n
    A, Q, R, M = problem.A, problem.Q, problem.R, problem.M
    wu = problem.control_weight
    running = problem.cost == "running"

    def fun(t, y):
        k = y.shape[1]
        S = y[:nn].T.reshape(k, n, n)
        p = y[nn : nn + 2]
        L = y[nn + 2 : 2 * nn + 2].T.reshape(k, n, n)
        lam = y[2 * nn + 2 :]
        c, dc = _basis(problem, p)
        Sc = np.einsum("kij,jk->ki", S, c)  # Σ Cᵀ
        dS = A @ S + S @ A.T - Sc[:, :, None] * Sc[:, None, :] / R + Q
        F = A - Sc[:, :, None] * c.T[:, None, :] / R  # A − Σ Cᵀ R⁻¹ C
        dL = -np.swapaxes(F, 1, 2) @ L - L @ F
        if running:
            dL = dL - M
        SLSc = np.einsum("kij,kjl,klm,mk->ki", S, L, S, c)  # Σ Λ Σ Cᵀ
        dlam = (2.0 / R) * np.einsum("nak,kn->ak", dc, SLSc)
        return np.vstack([dS.reshape(k, nn).T, -lam / wu, dL.reshape(k, nn).T, dlam])

    Lam_f = np.zeros((n, n)) if running else M

    def bc(ya, yb):
        return np.concatenate(
            [
                ya[:nn] - problem.Sigma0.ravel(),
                ya[nn : nn + 2] - problem.p0,
                yb[nn + 2 : 2 * nn + 2] - Lam_f.ravel(),
                yb[2 * nn + 2 :],
            ]
        )

    x = np.linspace(problem.t0, problem.tf, nodes)
    Sg = problem.Sigma0 if guess.Sigma is None else guess.Sigma
    Lg = np.zeros((n, n)) if guess.Lam is None else guess.Lam
    lg = np.zeros(2) if guess.lam is None else guess.lam
    y0 = np.vstack(
        [
            np.repeat(Sg.reshape(nn, 1), nodes, axis=1),
            guess.position(x).T,
            np.repeat(Lg.reshape(nn, 1), nodes, axis=1),
            np.repeat(lg.reshape(2, 1), nodes, axis=1),
        ]
    )
    sol = solve_bvp(fun, bc, x, y0, tol=tol, max_nodes=max_nodes)
    solve_time = time.perf_counter() - start
    out: dict[str, Any] = {
        "solver_status": int(sol.status),
        "solver_message": sol.message,
        "nodes": int(sol.x.size),
        "solve_time": solve_time,
    }
    if sol.status != 0 or not np.all(np.isfinite(sol.y)):
        out.update(outcome="not converged", message=f"solve_bvp: {sol.message}")
        return out
    # the reference's own cost: 5-point Gauss-Legendre per mesh interval along sol.sol
    xg, wg = np.polynomial.legendre.leggauss(5)
    a, b = sol.x[:-1], sol.x[1:]
    half = 0.5 * (b - a)
    tq = ((0.5 * (a + b))[:, None] + half[:, None] * xg).ravel()
    yq = sol.sol(tq)
    lamq = yq[2 * nn + 2 :]
    integrand = 0.5 * np.sum(lamq**2, axis=0) / wu
    Sq = yq[:nn].T.reshape(-1, n, n)
    if running:
        integrand = integrand + np.einsum("ij,kji->k", M, Sq)
    J = float(np.sum(half[:, None] * wg * integrand.reshape(-1, xg.size)))
    if not running:
        J += float(np.sum(M * sol.y[:nn, -1].reshape(n, n)))
    p = sol.y[nn : nn + 2].T
    u = -sol.y[2 * nn + 2 :].T / wu
    ev, figures, failures = verify_trajectory(problem, sol.x, p, u, J)
    out.update(
        outcome="verified" if not failures else "unverified",
        message="; ".join(failures) if failures else "converged and verified",
        cost=ev.cost,
        own_cost=J,
        cost_relative_error=figures["cost_relative_error"],
        end=p[-1].tolist(),
    )
    return out


def trapezoid_nlp(
    problem: Problem,
    *,
    intervals: int,
    max_wall_time: float,
    max_iter: int = 3000,
) -> dict[str, Any]:
    """Reference (b): a plain trapezoidal transcription, CasADi ``SX`` and IPOPT.

    Written as CasADi's own examples write a direct transcription: one
    ``Function`` for the dynamics and the running cost, mapped over the
    ``N + 1`` nodes, trapezoidal defects as equality constraints, IPOPT with
    its defaults (exact Hessian, MUMPS). ``intervals`` equal steps; the start
    is the robot held at ``p0`` with Σ integrated along it (``solve_ivp``).
    IPOPT stops after ``max_wall_time`` seconds (checked between iterations).
    """
    import casadi as ca

    start = time.perf_counter()
    n = problem.n
    nn = n * n
    N = intervals
    h = problem.duration / N
    A, Q, R, M = problem.A, problem.Q, problem.R, problem.M
    q = problem.basis.centres
    s2, K = problem.basis.sigma**2, problem.basis.K
    wu = problem.control_weight
    running = problem.cost == "running"

    x = ca.SX.sym("x", 2 + nn)  # [p, vec Σ]
    u = ca.SX.sym("u", 2)
    p, S = x[:2], ca.reshape(x[2:], n, n)
    c = ca.vertcat(
        *[K * ca.exp(-((p[0] - q[i, 0]) ** 2 + (p[1] - q[i, 1]) ** 2) / (2 * s2)) for i in range(n)]
    )
    Sc = S @ c
    dS = ca.DM(A) @ S + S @ ca.DM(A.T) - Sc @ Sc.T / R + ca.DM(Q)  # Riccati equation (6)
    L = 0.5 * wu * ca.sumsqr(u) + (ca.trace(ca.DM(M) @ S) if running else 0)
    f = ca.Function("f", [x, u], [ca.vertcat(u, ca.reshape(dS, nn, 1)), L])

    X = ca.SX.sym("X", 2 + nn, N + 1)
    U = ca.SX.sym("U", 2, N + 1)
    Fk, Lk = f.map(N + 1)(X, U)
    defects = X[:, 1:] - X[:, :-1] - 0.5 * h * (Fk[:, 1:] + Fk[:, :-1])
    J = ca.sum2(0.5 * h * (Lk[:, 1:] + Lk[:, :-1]))
    if not running:
        J = J + ca.trace(ca.DM(M) @ ca.reshape(X[2:, N], n, n))
    w = ca.vertcat(ca.vec(X), ca.vec(U))
    x0 = np.concatenate([problem.p0, problem.Sigma0.ravel()])
    lbw = np.full(w.shape[0], -np.inf)
    ubw = np.full(w.shape[0], np.inf)
    lbw[: 2 + nn] = ubw[: 2 + nn] = x0  # the initial state, fixed

    # start: the robot held at p0, Σ from the Riccati equation along it
    c0 = problem.C(problem.p0)

    def riccati(t, s):
        Sm = s.reshape(n, n)
        v = Sm @ c0
        return (A @ Sm + Sm @ A.T - np.outer(v, v) / R + Q).ravel()

    t = np.linspace(problem.t0, problem.tf, N + 1)
    held = solve_ivp(
        riccati,
        (problem.t0, problem.tf),
        problem.Sigma0.ravel(),
        t_eval=t,
        method="LSODA",
        rtol=1e-8,
        atol=1e-10,
    )
    X0 = np.vstack([np.repeat(problem.p0[:, None], N + 1, axis=1), held.y])
    w0 = np.concatenate([X0.ravel(order="F"), np.zeros(2 * (N + 1))])
    build_time = time.perf_counter() - start
    solver = ca.nlpsol(
        "trapezoid",
        "ipopt",
        {"x": w, "f": J, "g": ca.vec(defects)},
        {
            "print_time": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "max_iter": max_iter,
                "max_wall_time": max(float(max_wall_time) - build_time, 1.0),
            },
        },
    )
    res = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=0, ubg=0)
    stats = solver.stats()
    wv = np.asarray(res["x"]).ravel()
    Xv = wv[: (2 + nn) * (N + 1)].reshape(N + 1, 2 + nn).T
    Uv = wv[(2 + nn) * (N + 1) :].reshape(N + 1, 2).T
    Jv = float(res["f"])
    out: dict[str, Any] = {
        "solver_status": stats.get("return_status", "?"),
        "iterations": int(stats.get("iter_count", -1)),
        "build_time": build_time,
        "solve_time": time.perf_counter() - start,
        "own_cost": Jv,
    }
    if not stats.get("success", False):
        out.update(
            outcome="not converged",
            message=f"IPOPT: {out['solver_status']} after {out['iterations']} iterations "
            f"(objective {Jv:.6g})",
        )
        return out
    p, u = Xv[:2].T, Uv.T
    try:
        ev, figures, _ = verify_trajectory(problem, t, p, u, Jv)
    except RuntimeError as exc:  # e.g. the evaluator finds Σ indefinite along the path
        out.update(outcome="unverified", message=f"evaluator: {exc}")
        return out
    rel = figures["cost_relative_error"]
    out.update(cost=ev.cost, cost_relative_error=rel, end=p[-1].tolist())
    if rel <= TRAPEZOID_COST_RTOL and ev.min_eig_Sigma > 0:
        out.update(outcome="verified", message=f"IPOPT converged; evaluator within {rel:.1e}")
    else:
        out.update(
            outcome="unverified",
            message=f"IPOPT converged to J = {Jv:.6g} but the evaluator finds J = {ev.cost:.6g} "
            f"along its trajectory ({rel:.1e} relative)",
        )
    return out
