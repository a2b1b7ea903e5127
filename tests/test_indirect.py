"""The indirect solver on the paper's cases and on problems with known answers."""

import numpy as np
import pytest
from scipy.integrate import quad

from fieldwatch.app.scenario import Scenario, load_scenario
from fieldwatch.app.solve import solve_scenario as solve
from fieldwatch.errors import InputError, SolverError
from fieldwatch.methods import Status
from fieldwatch.methods.indirect import Candidate, solve_indirect, transfer_path
from fieldwatch.model.field import Domain, RBFBasis
from fieldwatch.model.judge import evaluate
from fieldwatch.model.problem import Problem


def check_verified(sol, problem=None):
    v = sol.verification
    assert sol.success and sol.status == 0
    assert v["cost_relative_error"] <= 1e-6
    assert v["hamiltonian_relative_drift"] <= 1e-4
    assert v["bvp_max_rms_residual"] <= 1e-6
    assert v["u_tf_norm"] <= 1e-9
    assert v["min_eig_Sigma"] > 0
    assert np.all(np.linalg.eigvalsh(sol.Sigma)[:, 0] > 0)
    # the reported cost is the evaluator's, re-computed here from the trajectory alone
    problem = problem or load_scenario(sol.scenario).problem
    ev = evaluate(problem, sol.t, sol.p, sol.u)
    assert sol.cost == pytest.approx(ev.cost, rel=1e-9)


@pytest.fixture(scope="module")
def paper_a():
    return solve(load_scenario("paper-a"), method="indirect")


@pytest.fixture(scope="module")
def paper_b():
    return solve(load_scenario("paper-b"), method="indirect")


def test_paper_a_verified_and_reaches_the_basis(paper_a):
    sol = paper_a
    check_verified(sol)
    assert sol.cost == pytest.approx(2791.4712, rel=1e-6)
    centre = np.array([20.0, 25.0])
    dist = np.linalg.norm(sol.p - centre, axis=1)
    arrive = sol.t[np.argmax(dist < 1.0)]
    assert 3.0 < arrive < 6.0  # about 4.5 s, slower than the paper's figure suggests
    assert np.all(dist[sol.t >= 6.0] < 1.0)  # and stays near it
    # the stationary point where the robot never moves was found and not chosen
    costs = [c["cost"] for c in sol.diagnostics["candidates"] if c["verified"]]
    assert any(c == pytest.approx(2855.9696, rel=1e-6) for c in costs)
    assert sol.cost == min(costs)


def test_paper_a_costates_satisfy_u_equals_minus_lambda(paper_a):
    np.testing.assert_allclose(paper_a.u, -paper_a.lam, atol=1e-12)
    H = paper_a.H
    assert np.ptp(H) <= 1e-4 * np.max(np.abs(H))


def test_paper_b_verified_and_parks_at_a_centre(paper_b):
    sol = paper_b
    check_verified(sol)
    assert sol.cost == pytest.approx(5394.0184, rel=1e-6)
    assert np.linalg.norm(sol.p[-1] - [20.0, 25.0]) < 0.5
    ends = {
        round(c["end_position"][0]): c["cost"]
        for c in sol.diagnostics["candidates"]
        if c["verified"]
    }
    assert ends[40] == pytest.approx(5459.3005, rel=1e-6)  # the other local minimum
    guess = [c for c in sol.diagnostics["candidates"] if c["start"].startswith("the scen")]
    assert guess and guess[0]["verified"]  # the paper's own guess also converges (to 5394.02)


def scalar_problem(p0, R=10.0, tf=10.0):
    return Problem(
        domain=Domain((0, 35), (0, 35)),
        basis=RBFBasis([[20, 25]], 6.0, 1.0),
        A=-0.99,
        Q=5.0,
        R=R,
        Sigma0=3.0,
        p0=p0,
        tf=tf,
    )


def riccati_scalar_closed_form(t, a, c2R, q, s0):
    """Σ(t) of Σ̇ = 2aΣ − (c²/R)Σ² + q, Σ(0) = s0."""
    r1 = (a + np.sqrt(a * a + c2R * q)) / c2R  # positive root
    r2 = (a - np.sqrt(a * a + c2R * q)) / c2R
    k = (s0 - r1) / (s0 - r2)
    e = k * np.exp(-c2R * (r1 - r2) * t)
    return (r1 - r2 * e) / (1 - e)


def test_robot_starting_on_the_centre_stays_and_cost_is_closed_form():
    """At the centre ∂C/∂p = 0, so u ≡ 0 is stationary; J = M ∫Σ dt with Σ in closed form."""
    problem = scalar_problem([20.0, 25.0])
    stay = Candidate("stay", transfer_path(problem, problem.p0, 1.0))
    sol = solve_indirect(problem, candidates=[stay])
    check_verified(sol, problem)
    assert np.max(np.abs(sol.u)) < 1e-8
    M = problem.M[0, 0]
    integral, _ = quad(
        riccati_scalar_closed_form,
        0,
        10,
        args=(-0.99, 1.0 / 10.0, 5.0, 3.0),
        epsabs=1e-12,
        epsrel=1e-12,
    )
    assert sol.cost == pytest.approx(M * integral, rel=1e-8)


def test_useless_sensor_gives_open_loop_lyapunov_cost():
    """With R huge the sensor is worthless: the optimum barely moves and J → M ∫Σ_open dt,
    Σ_open(t) = q/(2|a|) + (s0 − q/(2|a|)) e^{2at}."""
    problem = scalar_problem([5.0, 5.0], R=1e12)
    sol = solve(Scenario(problem=problem), method="indirect")
    check_verified(sol, problem)
    a, q, s0 = -0.99, 5.0, 3.0
    s_inf = q / (2 * abs(a))
    integral = s_inf * 10 + (s0 - s_inf) * (np.exp(2 * a * 10) - 1) / (2 * a)
    assert sol.cost == pytest.approx(problem.M[0, 0] * integral, rel=1e-9)
    assert sol.control_cost < 1e-9


def test_mesh_limit_too_small_fails_with_a_message():
    problem = load_scenario("paper-b").problem.replace(tf=400.0)
    sol = solve_indirect(
        problem,
        max_nodes=60,
        candidates=[Candidate("stay", transfer_path(problem, problem.p0, 1.0))],
    )
    assert not sol.success and sol.status == 1
    assert "max_nodes" in sol.message and "stay" in sol.message
    assert np.isnan(sol.cost)
    with pytest.raises(SolverError, match="no candidate converged"):
        solve_indirect(
            problem,
            max_nodes=60,
            raise_on_failure=True,
            candidates=[Candidate("stay", transfer_path(problem, problem.p0, 1.0))],
        )


def test_constrained_problem_is_refused():
    problem = load_scenario("paper-a").problem.replace(u_max=1.0)
    with pytest.raises(InputError, match="constraints"):
        solve_indirect(problem)


def test_time_limit_stops_starting_new_attempts():
    problem = load_scenario("paper-b").problem
    sol = solve_indirect(problem, time_limit=1e-9)
    assert not sol.success
    assert "time limit" in sol.message
    assert all(c["outcome"] == "not tried" for c in sol.diagnostics["candidates"])
    assert all(c["notes"][0].startswith("not tried") for c in sol.diagnostics["candidates"])


def test_time_limit_stops_a_running_solve_bvp():
    """From paper-c's stay start solve_bvp does not converge (it grows its mesh for more
    than 30 s); a limit of 1 s stops it inside solve_bvp. The start's costate sweep is
    done before the clock starts (it takes 0.3-2 s), so that the limit falls in solve_bvp
    however fast the machine is."""
    from fieldwatch.methods.indirect import plain_candidates, sweep_guess

    problem = load_scenario("paper-c").problem
    stay, *others = plain_candidates(problem)
    mesh = np.linspace(problem.t0, problem.tf, 200)
    ready = Candidate(stay.label, mesh=mesh, y=sweep_guess(problem, stay.path, mesh))
    sol = solve_indirect(problem, candidates=[ready, *others], time_limit=1.0)
    assert not sol.success
    attempts = sol.diagnostics["attempts"]
    assert attempts and attempts[0]["stage"] == "polish"  # solve_bvp from the ready start
    assert attempts[0]["message"] == "stopped by the time limit"
    assert attempts[0]["seconds"] < 1.0 + 10.0  # within one Newton step of the limit
    assert "1 of " in sol.message  # one candidate tried, the rest listed as not tried


def test_a_failing_candidate_is_recorded_and_the_search_goes_on(monkeypatch):
    """Issue 11: candidate 1's verified answer was thrown away when candidate 2 raised."""
    from fieldwatch.methods import indirect
    from fieldwatch.methods.indirect import plain_candidates

    problem = load_scenario("paper-a").problem
    straight, stay = plain_candidates(problem)[1], plain_candidates(problem)[0]
    real = indirect._solve_candidate

    def flaky(pr, cand, *args, **kwargs):
        if cand.label == stay.label:
            raise RuntimeError("Riccati integration failed: step size too small\nsecond line")
        return real(pr, cand, *args, **kwargs)

    monkeypatch.setattr(indirect, "_solve_candidate", flaky)
    third = Candidate("straight again", path=straight.path)
    sol = solve_indirect(problem, candidates=[straight, stay, third])
    assert sol.success and sol.diagnostics["chosen"] == straight.label
    records = {r["start"]: r for r in sol.diagnostics["candidates"]}
    reason = "RuntimeError: Riccati integration failed: step size too small"
    assert records[stay.label]["notes"] == [reason]  # its name and reason, one line
    assert records[stay.label]["outcome"] == "failed"
    assert records["straight again"]["verified"]  # the search went on after it
    attempts = [a for a in sol.diagnostics["attempts"] if a["candidate"] == stay.label]
    assert attempts and attempts[0]["message"] == reason and not attempts[0]["converged"]
    assert f"1 failed (first: '{stay.label}': {reason})" in sol.message


def test_every_candidate_failing_names_each_one(monkeypatch):
    from fieldwatch.methods import indirect

    def boom(pr, cand, *args, **kwargs):
        raise np.linalg.LinAlgError(f"singular at {cand.label}")

    monkeypatch.setattr(indirect, "_solve_candidate", boom)
    sol = solve_indirect(load_scenario("paper-a").problem)
    assert not sol.success and sol.status == 1
    for r in sol.diagnostics["candidates"]:
        assert r["notes"] == [f"LinAlgError: singular at {r['start']}"]
        assert f"{r['start']}: LinAlgError" in sol.message


def test_a_candidate_whose_verification_runs_out_of_time_is_recorded(monkeypatch):
    from fieldwatch.budget import OutOfTimeError
    from fieldwatch.methods import indirect

    def late(*args, **kwargs):
        raise OutOfTimeError("the evaluator's Riccati integration stopped by the time limit")

    monkeypatch.setattr(indirect, "_verify", late)
    sol = solve_indirect(load_scenario("paper-a").problem, time_limit=60)
    assert not sol.success and sol.status is Status.TIME_LIMIT
    assert sol.message.startswith("stopped by the time limit of 60 s")
    failures = [r["notes"][0] for r in sol.diagnostics["candidates"] if r["outcome"] == "converged"]
    assert failures
    assert all(f.startswith("converged, but not verified: the evaluator") for f in failures)


def test_max_nodes_is_capped_to_what_fits_in_memory(monkeypatch):
    from fieldwatch.methods import indirect

    problem = load_scenario("paper-a").problem  # 6 unknowns per node
    monkeypatch.setattr(indirect, "memory_limit", lambda: 150.0 * 36 * 1000)  # 1000 nodes fit
    sol = solve_indirect(problem, max_nodes=50_000, initial_nodes=100)
    assert sol.diagnostics["max_nodes"] == 1000
