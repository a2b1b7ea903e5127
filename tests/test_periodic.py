"""The periodic (persistent-monitoring) loop: verified on paper-c, and locally optimal."""

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from fieldwatch.app.scenario import load_scenario
from fieldwatch.errors import InputError
from fieldwatch.methods.periodic import solve_periodic
from fieldwatch.model.riccati import evaluate
from fieldwatch.model.trajectory import path_from_callables


@pytest.fixture(scope="module")
def problem():
    return load_scenario("paper-c").problem


@pytest.fixture(scope="module")
def orbit(paper_c_orbit):
    return paper_c_orbit


def test_orbit_is_verified(orbit):
    assert orbit.success, orbit.message
    v = orbit.verification
    assert v["lap_cost_relative_error"] < 1e-6  # the evaluator re-costs one lap
    assert v["periodicity_error"] < 1e-6  # Σ(T) = Σ(0) by the evaluator
    assert v["hamiltonian_relative_drift"] < 1e-4
    assert v["hamiltonian_minus_rho"] < 1e-6  # free period: H = ρ
    assert np.allclose(orbit.p[0], orbit.p[-1], atol=1e-8)
    # a small fast loop inside the triangle, never near a centre
    assert 1.2 < orbit.period < 1.8
    centres = load_scenario("paper-c").problem.basis.centres
    assert np.min(np.linalg.norm(orbit.p[:, None] - centres[None], axis=2)) > 7.0


def lap_average(problem, orbit, speed):
    """Average cost of the same closed path flown ``speed`` times faster, after Σ settles."""
    from scipy.interpolate import CubicHermiteSpline

    curve = CubicHermiteSpline(orbit.t, orbit.p, orbit.u, axis=0)
    T = orbit.period / speed

    def p(t):
        return curve((np.asarray(t) * speed) % orbit.period)

    def u(t):
        return speed * curve((np.asarray(t) * speed) % orbit.period, 1)

    costs = []
    for laps in (5, 6):
        pr = problem.replace(t0=0.0, tf=laps * T, p0=orbit.p[0], Sigma0=orbit.Sigma[0])
        path = path_from_callables(p, u, 0.0, laps * T, knots=150 * laps)
        costs.append(evaluate(pr, path, rtol=1e-9).cost)
    return (costs[1] - costs[0]) / T


def test_orbit_beats_the_same_path_flown_faster_or_slower(problem, orbit):
    rho = orbit.average_cost
    assert lap_average(problem, orbit, 1.0) == pytest.approx(rho, rel=1e-6)
    assert lap_average(problem, orbit, 1.05) > rho
    assert lap_average(problem, orbit, 0.95) > rho


def test_orbit_beats_parking_anywhere(problem, orbit):
    """Parking at p costs tr(M Σ∞(p)) per unit time, Σ∞ from SciPy's CARE."""
    grid = problem.domain.grid(21)
    best = np.inf
    for q in grid.reshape(-1, 2):
        C = problem.C(q)[None, :]
        S = solve_continuous_are(problem.A.T, C.T, problem.Q, np.array([[problem.R]]))
        best = min(best, float(np.trace(problem.M @ S)))
    assert orbit.average_cost < best
    assert best == pytest.approx(117005 / 200, rel=0.01)  # parking near (30, 25)


def test_needs_running_cost_and_two_bases():
    with pytest.raises(InputError, match="running cost"):
        solve_periodic(load_scenario("paper-c").problem.replace(cost="terminal"))
    with pytest.raises(InputError, match="two basis"):
        solve_periodic(load_scenario("paper-a").problem)
