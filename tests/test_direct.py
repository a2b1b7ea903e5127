"""Tests for the direct solver (Radau collocation + IPOPT).

Fast cases only (paper-a, paper-b, short horizons); case C's 200 s run is
checked in ``test_paper_c.py`` (and timed in ``benchmarks/direct_paper_c.py``).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from fieldwatch.methods import direct as D  # noqa: N812
from fieldwatch.methods.direct import solve_direct
from fieldwatch.methods.indirect import sweep_guess
from fieldwatch.model.field import Domain, RBFBasis
from fieldwatch.model.pmp import NecessaryConditions
from fieldwatch.model.problem import Problem
from fieldwatch.model.trajectory import path_from_samples

PAPER_A_J = 2791.4712  # indirect solver: fly to (20, 25), arrive after ~4.5 s
PAPER_A_STAY_J = 2855.97  # the stationary point "robot held at p0"
PAPER_B_J = 5394.0184  # indirect solver: fly to (20, 25) and stay


@pytest.fixture(scope="module")
def sol_a(paper_a):
    return solve_direct(paper_a.problem)


# --------------------------------------------------------------------------- the scheme


@pytest.mark.parametrize("d", [2, 3, 4])
def test_radau_scheme_is_exact_on_polynomials(d):
    sch = D.radau_scheme(d)
    tau = sch.tau
    assert tau[0] == 0.0 and tau[-1] == pytest.approx(1.0)
    for k in range(d + 1):  # x = τ^k, degree ≤ d: derivatives exact at the nodes and at 0
        x = tau**k
        dx = k * tau ** max(k - 1, 0) if k else np.zeros_like(tau)
        np.testing.assert_allclose(x @ sch.C, dx[1:], atol=1e-12)
        assert x @ sch.dx0 == pytest.approx(dx[0], abs=1e-12)
    for k in range(2 * d - 1):  # Radau quadrature: exact to degree 2d − 2
        assert sch.B @ tau[1:] ** k == pytest.approx(1.0 / (k + 1), rel=1e-12)
    # Bernstein coefficients reproduce the polynomial and its derivative
    rng = np.random.default_rng(0)
    c = rng.normal(size=d + 1)
    s = np.linspace(0, 1, 7)
    poly = np.polynomial.Polynomial(c)
    b = sch.bern @ poly(tau)
    from math import comb

    basis = np.array([[comb(d, i) * x**i * (1 - x) ** (d - i) for i in range(d + 1)] for x in s])
    np.testing.assert_allclose(basis @ b, poly(s), atol=1e-10)
    bd = sch.bern_dot @ poly(tau)
    basis1 = np.array(
        [[comb(d - 1, i) * x**i * (1 - x) ** (d - 1 - i) for i in range(d)] for x in s]
    )
    np.testing.assert_allclose(basis1 @ bd, poly.deriv()(s), atol=1e-10)


# --------------------------------------------------------------------------- known optima


def test_paper_a_matches_the_indirect_optimum(sol_a):
    sol = sol_a
    assert sol.success, sol.message
    assert sol.method == "direct"
    assert sol.cost == pytest.approx(PAPER_A_J, rel=1e-4)
    assert sol.verification["cost_relative_error"] <= 1e-6
    assert sol.verification["ipopt_status"] == "Solve_Succeeded"
    # the stay-at-p0 stationary point is found too, and not returned
    costs = {c["start"]: c["cost"] for c in sol.diagnostics["candidates"]}
    assert costs["stay"] == pytest.approx(PAPER_A_STAY_J, rel=1e-5)
    assert sol.diagnostics["chosen"] != "stay"
    # it flies to the centre (20, 25): within 2.5 after 4.5 s, then creeps in
    dist = np.linalg.norm(sol.p - [20.0, 25.0], axis=1)
    assert dist[sol.t <= 3.0].min() > 5.0
    assert dist[sol.t >= 4.5].max() < 2.5
    assert dist[sol.t >= 6.0].max() < 0.5
    assert sol.verification["u_tf_norm"] < 1e-3


def test_paper_b_matches_the_indirect_optimum(paper_b):
    sol = solve_direct(paper_b.problem)
    assert sol.success, sol.message
    assert sol.cost == pytest.approx(PAPER_B_J, rel=1e-4)
    assert np.linalg.norm(sol.p[-1] - [20.0, 25.0]) < 1.0
    assert len(sol.diagnostics["candidates"]) == 4  # stay, line-0, line-1, loop
    for c in sol.diagnostics["candidates"]:
        assert c["outcome"] in ("verified", "converged", "not converged")
        assert c["extra"]["status"] and c["iterations"] > 0 and c["seconds"] > 0


def _constant_C_problem(tf: float = 4.0) -> Problem:
    """A basis so wide that C(p) ≈ K everywhere near p0: the robot cannot help."""
    return Problem(
        domain=Domain((0.0, 10.0), (0.0, 10.0)),
        basis=RBFBasis([[5.0, 5.0]], sigma=1e6, K=2.0),
        A=-0.5,
        Q=2.0,
        R=1.0,
        Sigma0=4.0,
        p0=[5.0, 5.0],
        tf=tf,
        name="constant-C",
    )


def test_constant_C_case_has_the_closed_form_cost_and_costate():
    """Scalar Riccati equation with constant coefficients: closed form for Σ, Λ by quadrature."""
    pr = _constant_C_problem()
    sol = solve_direct(pr, starts=["stay"])
    assert sol.success, sol.message
    a, q, s0, alpha = -0.5, 2.0, 4.0, 4.0  # σ̇ = 2aσ − ασ² + q with α = K²/R
    disc = np.sqrt(a**2 + alpha * q)
    sp, sm = (a + disc) / alpha, (a - disc) / alpha  # roots of −ασ² + 2aσ + q
    beta = 2 * disc

    def sigma(t):
        e = (s0 - sm) * np.exp(beta * t) - (s0 - sp)
        return sp + (sp - sm) * (s0 - sp) / e

    M = float(pr.M[0, 0])
    J = M * quad(sigma, 0.0, pr.tf, epsabs=1e-13, epsrel=1e-13)[0]
    assert sol.cost == pytest.approx(J, rel=1e-8)
    assert np.max(np.abs(sol.u)) < 1e-6
    # Λ̇ = −2(a − ασ)Λ − M, Λ(tf) = 0, integrated backward independently
    back = solve_ivp(
        lambda t, L: -2 * (a - alpha * sigma(t)) * L - M,
        (pr.tf, 0.0),
        [0.0],
        dense_output=True,
        rtol=1e-12,
        atol=1e-12,
    )
    Lam = back.sol(sol.t)[0]
    # Radau multipliers: costates to O(h³); here ≈ 1e-3 of max |Λ| on the default mesh
    np.testing.assert_allclose(sol.Lam[:, 0, 0], Lam, atol=2e-3 * np.max(np.abs(Lam)))


# --------------------------------------------------------------------------- costates


def test_multipliers_are_the_costates_of_the_necessary_conditions(sol_a, paper_a):
    pr = paper_a.problem
    sol = sol_a
    v = sol.verification
    # u = −λ / w_u, the minimiser of H
    assert v["costate_u_residual"] < 1e-3
    # the costate ODE of (16) along the solution
    assert v["costate_ode_residual_lam"] < 0.05
    assert v["costate_ode_residual_Lam"] < 0.05
    # H is constant along an optimum (autonomous, fixed tf)
    assert v["hamiltonian_drift"] < 1e-3
    # an independent costate: integrate Λ, λ of (16) backward along the direct path
    path = path_from_samples(sol.t, sol.p, sol.u)
    y = sweep_guess(pr, path, sol.t)
    _, _, Lam, lam = NecessaryConditions(pr).layout.split(y)
    scale_lam = np.max(np.abs(lam))
    np.testing.assert_allclose(sol.lam, lam, atol=2e-3 * scale_lam)
    np.testing.assert_allclose(sol.Lam, Lam, atol=2e-3 * np.max(np.abs(Lam)))
    # Λ ⪰ 0 for the running cost, symmetric
    np.testing.assert_allclose(sol.Lam, np.swapaxes(sol.Lam, 1, 2))
    assert np.min(np.linalg.eigvalsh(sol.Lam)) > -1e-6 * np.max(np.abs(sol.Lam))


def test_direct_and_indirect_agree_on_cost_path_and_costates(sol_a, paper_a):
    """The two methods, independent transcriptions of the same problem, meet at one optimum."""
    from scipy.interpolate import CubicSpline

    from fieldwatch.methods.indirect import solve_indirect

    ind = solve_indirect(paper_a.problem)
    assert ind.success, ind.message
    assert sol_a.cost == pytest.approx(ind.cost, rel=1e-8)  # measured: 5e-11

    def at(arr):  # the indirect arrays at the direct's sample times
        return CubicSpline(ind.t, arr.reshape(len(ind.t), -1), axis=0)(sol_a.t)

    assert np.max(np.abs(sol_a.p - at(ind.p))) < 1e-4  # measured: 1.8e-5
    lam, Lam = at(ind.lam), at(ind.Lam).reshape(sol_a.Lam.shape)
    assert np.max(np.abs(sol_a.lam - lam)) < 1e-3 * np.max(np.abs(lam))  # measured: 2.3e-4
    assert np.max(np.abs(sol_a.Lam - Lam)) < 3e-3 * np.max(np.abs(Lam))  # measured: 1.2e-3


def test_costate_error_falls_with_the_mesh(paper_a):
    """λ from the multipliers converges to the sweep's λ as the mesh is refined."""
    pr = paper_a.problem
    errors = []
    for N in (25, 50, 100):
        sol = solve_direct(pr, starts=["line-0"], intervals=N)
        path = path_from_samples(sol.t, sol.p, sol.u)
        _, _, _, lam = NecessaryConditions(pr).layout.split(sweep_guess(pr, path, sol.t))
        errors.append(np.max(np.abs(sol.lam - lam)))
    assert errors[2] < errors[1] < errors[0]
    order = np.polyfit(np.log([25, 50, 100]), np.log(errors), 1)[0]
    assert order < -1.5  # at least second order in h


# --------------------------------------------------------------------------- constraints


def test_binding_speed_limit_is_met_exactly_and_costs_more(paper_a, sol_a):
    pr = paper_a.problem.replace(u_max=4.0)  # the unconstrained optimum peaks at ≈ 7.6
    assert sol_a.verification["max_speed"] > 7.0
    sol = solve_direct(pr)
    assert sol.success, sol.message
    speed = np.linalg.norm(sol.u, axis=1)
    assert abs(speed.max() / 4.0 - 1.0) <= 1e-6
    # between the samples too (the Bernstein bound holds on the whole path)
    fine = np.linspace(pr.t0, pr.tf, 20001)
    path = path_from_samples(sol.t, sol.p, sol.u)
    assert np.linalg.norm(path.u(fine), axis=1).max() <= 4.0 * (1 + 1e-6)
    assert sol.cost > sol_a.cost
    assert sol.verification["speed_limit_excess"] <= 1e-6


def test_domain_constraint_holds_on_the_whole_path(paper_a):
    """The centre (20, 25) is outside a domain cut at y = 22: free, the robot leaves it."""
    base = paper_a.problem.replace(domain=Domain((0.0, 35.0), (0.0, 22.0)), control_weight=0.1)
    free = solve_direct(base, starts=["line-0"])
    assert free.success, free.message
    assert free.p[:, 1].max() > 24.0
    pr = base.replace(stay_in_domain=True)
    sol = solve_direct(pr, starts=["line-0"])
    assert sol.success, sol.message
    fine = np.linspace(pr.t0, pr.tf, 20001)
    q = path_from_samples(sol.t, sol.p, sol.u).p(fine)
    # IPOPT relaxes inequalities by 1e-8 relative; verification allows 1e-6 of the diagonal
    assert np.all(pr.domain.contains(q, tol=1e-6 * pr.domain.size))
    assert q[:, 1].max() > 22.0 - 1e-3  # it goes to the wall
    assert sol.verification["outside_domain_samples"] == 0
    assert sol.cost > free.cost


# --------------------------------------------------------------------------- starts, progress


def test_converges_from_each_plain_start_alone(paper_a):
    stay = solve_direct(paper_a.problem, starts=["stay"])
    line = solve_direct(paper_a.problem, starts=["line-0"])
    assert stay.success and line.success
    assert stay.cost == pytest.approx(PAPER_A_STAY_J, rel=1e-5)  # a stationary point
    assert line.cost == pytest.approx(PAPER_A_J, rel=1e-4)


def test_progress_gets_ipopt_iterations_and_ipopt_stays_quiet(paper_a, capfd):
    lines = []
    solve_direct(paper_a.problem.replace(tf=3.0), starts=["line-0"], progress=lines.append)
    its = [s for s in lines if " iter " in s]
    assert its and all("objective" in s and "infeasibility" in s for s in its)
    assert any(s.startswith("direct: start line-0") for s in lines)
    assert all("\n" not in s for s in lines)
    out = capfd.readouterr()
    assert "Ipopt" not in out.out and "EXIT" not in out.out


def test_information_form_gives_the_same_answer(paper_a, sol_a):
    sol = solve_direct(paper_a.problem, starts=["line-0"], form="information")
    assert sol.success, sol.message
    assert sol.cost == pytest.approx(sol_a.cost, rel=1e-7)
    np.testing.assert_allclose(sol.lam, sol_a.lam, atol=1e-4 * np.max(np.abs(sol_a.lam)))


def test_solution_saves_and_reloads(sol_a, tmp_path):
    from fieldwatch.methods.result import load_solution

    back = load_solution(sol_a.save(tmp_path / "run"))
    assert back.cost == sol_a.cost and back.method == "direct"
    np.testing.assert_array_equal(back.Lam, sol_a.Lam)


# --------------------------------------------------------------------------- continuation pieces


def test_steady_motion_finds_the_period_and_maps_time():
    pr = _constant_C_problem(tf=20.0)
    t = np.linspace(0.0, 20.0, 4001)
    T = 1.7
    p = 5.0 + np.stack([np.cos(2 * np.pi * t / T), np.sin(2 * np.pi * t / T)], axis=1)
    u = (2 * np.pi / T) * np.stack([-np.sin(2 * np.pi * t / T), np.cos(2 * np.pi * t / T)], 1)
    S = D.Samples(t, p, u, np.ones((t.size, 1, 1)), np.zeros((t.size, 2)), np.zeros((t.size, 1, 1)))
    m = D.steady_motion(pr, S)
    assert m.period == pytest.approx(T, rel=1e-6)
    s, rate = m.time_map(np.linspace(0.0, 20.0 + 5 * T, 999), 20.0 + 5 * T)
    assert s.min() >= 0.0 and s.max() <= 20.0
    np.testing.assert_allclose(rate, 1.0)  # five whole periods inserted: no stretch
    parked = D.Samples(t, np.full_like(p, 5.0), np.zeros_like(u), S.Sigma, S.lam, S.Lam)
    assert D.steady_motion(pr, parked).period is None


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"degree": 1}, ValueError, "degree"),
        ({"intervals": 0}, ValueError, "intervals"),
        ({"tol": 0.0}, ValueError, "tol"),
        ({"max_iter": 0}, ValueError, "max_iter"),
        ({"form": "cholesky"}, ValueError, "form"),
        ({"starts": ["nowhere"]}, ValueError, "starts"),
        ({"starts": [3]}, TypeError, "starts"),
        ({"continuation": -1.0}, ValueError, "continuation"),
        ({"time_limit": 0}, ValueError, "time_limit"),
    ],
)
def test_bad_options_are_refused(paper_a, kwargs, error, match):
    with pytest.raises(error, match=match):
        solve_direct(paper_a.problem, **kwargs)


def test_time_limit_lists_the_starts_not_tried(paper_b):
    sol = solve_direct(paper_b.problem, time_limit=1e-3)  # over before the first solve
    assert not sol.success and "time limit" in sol.message
    statuses = [c["extra"]["status"] for c in sol.diagnostics["candidates"]]
    assert len(statuses) == 4 and all(s.startswith("not tried") for s in statuses)
    assert all(c["outcome"] == "not tried" for c in sol.diagnostics["candidates"])
    assert np.all(sol.p == paper_b.problem.p0) and np.all(sol.u == 0)  # held at p0, unverified


def test_deadline_stops_ipopt(paper_a):
    import time

    from fieldwatch.methods import collocation as Co  # noqa: N812

    pr = paper_a.problem
    sch = Co.radau_scheme(3)
    mesh = Co.default_mesh(pr)
    tr = Co.transcribe(pr, mesh, sch, obj_scale=1.0, ipopt={"print_level": 0, "sb": "yes"})
    w0 = tr.guess(dict(D.plain_starts(pr))["line-0"])
    res = Co.solve_nlp(tr, w0, deadline=time.perf_counter())
    assert res.status == "User_Requested_Stop" and not res.converged
    assert Co.solve_nlp(tr, w0).converged  # the same solver, no deadline


def test_raise_on_failure(paper_a):
    from fieldwatch.errors import SolverError

    with pytest.raises(SolverError, match="IPOPT"):
        solve_direct(paper_a.problem, starts=["line-0"], max_iter=1, raise_on_failure=True)


# --------------------------------------------------------------------------- refine, not discard


def test_an_answer_failing_only_by_discretisation_error_is_refined_and_verified(paper_b):
    """6 intervals: every start converges, and every answer fails only the cost agreement
    (J_NLP vs the evaluator's, 2.7e-6 to 3.8e-6 > 1e-6). The cheapest, the flight to
    (20, 25), is refined (12 intervals) and verified there, not discarded."""
    coarse = solve_direct(paper_b.problem, intervals=6, refine=0)
    assert not coarse.success and coarse.status.name == "NOT_VERIFIED"
    assert "differ by" in coarse.message and "not verified" in coarse.message
    assert coarse.cost == pytest.approx(PAPER_B_J, rel=1e-5)  # the cheapest, not the stay point
    sol = solve_direct(paper_b.problem, intervals=6)  # refine=1, the default
    assert sol.success, sol.message
    assert sol.cost == pytest.approx(PAPER_B_J, rel=1e-6)
    assert sol.diagnostics["intervals"] == 12
    assert sol.verification["cost_relative_error"] <= 1e-6
    (refined,) = sol.diagnostics["refined"]
    assert refined["verified"] and refined["intervals"] == 12
    assert refined["start"] == sol.diagnostics["chosen"]
    first = [c for c in sol.diagnostics["candidates"] if c["start"] == refined["start"]][0]
    assert first["outcome"] == "converged" and first["cost"] > sol.cost  # 6 intervals: unverified


def _final(name: str, cost: float, failures: list[str]):
    """A stand-in for a full-horizon candidate: converged, re-costed at ``cost``."""
    from types import SimpleNamespace

    res = SimpleNamespace(converged=True, cost=cost)
    return D._Final(name, None, res, None, SimpleNamespace(cost=cost), {}, failures, {})


def test_a_cheaper_answer_failing_only_the_cost_check_beats_a_costlier_verified_one():
    mesh = ["solver cost 6815.31 and evaluator cost 6815.30 differ by 5.4e-06 relative (> 1e-06)"]
    verified = _final("stay", 49965.0, [])
    cheaper = _final("line-1", 6815.3, mesh)
    assert D._choose([verified, cheaper]) is cheaper  # refined next, or returned unverified
    # one that failed anything else does not
    assert D._choose([verified, _final("line-0", 6815.3, mesh + ["Sigma is not pd"])]) is verified
    # within SAME_COST_RTOL, the verified one stays
    close = _final("loop", 49965.0 * (1 - 0.1 * D.SAME_COST_RTOL), mesh)
    assert D._choose([verified, close]) is verified
