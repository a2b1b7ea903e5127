"""The scalable evaluator (DOP853 on the full Σ) against the judge (Radau on packed Σ)."""

from __future__ import annotations

import time
from pathlib import Path as FilePath

import numpy as np
import pytest

from fieldwatch.app.scenario import load_scenario
from fieldwatch.errors import InputError
from fieldwatch.model.judge import evaluate
from fieldwatch.model.riccati_scalable import DeadlineError, evaluate_scalable
from fieldwatch.model.trajectory import path_from_callables, path_from_samples

GRID_3X3 = FilePath(__file__).parents[1] / "benchmarks" / "scenarios" / "grid-3x3.toml"


def _circle(problem, centre, radius, omega, knots=201):
    """A circle about ``centre`` through p0 (the problem's p0 is moved onto it)."""
    centre = np.asarray(centre, dtype=float)
    phase = 0.0

    def p(t):
        a = phase + omega * (t - problem.t0)
        return np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], -1)

    def u(t):
        a = phase + omega * (t - problem.t0)
        return np.stack([-radius * omega * np.sin(a), radius * omega * np.cos(a)], -1)

    path = path_from_callables(p, u, problem.t0, problem.tf, knots=knots)
    return problem.replace(p0=path.p(problem.t0)), path


def _flight(problem, rng, waypoints=6):
    """A cubic-spline flight from p0 through random waypoints in the domain."""
    lo, hi = problem.domain.bounds[:, 0], problem.domain.bounds[:, 1]
    pts = np.vstack([problem.p0, lo + (hi - lo) * rng.uniform(0.1, 0.9, size=(waypoints, 2))])
    t = np.linspace(problem.t0, problem.tf, waypoints + 1)
    return path_from_samples(t, pts)


def _agree(problem, path, rel=1e-9, **kwargs):
    ref = evaluate(problem, path, rtol=1e-11, **kwargs)
    got = evaluate_scalable(problem, path, rtol=1e-11, **kwargs)
    assert got.cost == pytest.approx(ref.cost, rel=rel, abs=0)
    for part in ("control_cost", "estimation_cost", "terminal_cost"):
        assert getattr(got, part) == pytest.approx(getattr(ref, part), rel=rel, abs=1e-12)
    np.testing.assert_array_equal(got.t, ref.t)
    np.testing.assert_allclose(got.p, ref.p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.u, ref.u, rtol=0, atol=1e-12)
    scale = float(np.max(np.abs(ref.Sigma)))
    assert float(np.max(np.abs(got.Sigma - ref.Sigma))) < 1e-8 * scale
    np.testing.assert_allclose(got.trace_MSigma, ref.trace_MSigma, rtol=1e-8)
    assert got.min_eig_Sigma == pytest.approx(ref.min_eig_Sigma, rel=1e-7)
    assert got.min_eig_Sigma > 0
    assert np.array_equal(got.Sigma, np.swapaxes(got.Sigma, 1, 2))  # exactly symmetric
    return ref, got


@pytest.mark.parametrize("name", ["paper-a", "paper-b"])
def test_paper_cases_agree_with_the_judge_on_a_circle(name):
    problem = load_scenario(name).problem
    centre = [np.mean(problem.domain.x), np.mean(problem.domain.y)]
    problem, path = _circle(problem, centre, 10.0, 0.6)
    _agree(problem, path)


def test_paper_c_shortened_agrees_with_the_judge():
    """K = 30: the paper's stiffest case, over 10 s of its 200."""
    problem = load_scenario("paper-c").problem.replace(tf=10.0)
    problem, path = _circle(problem, [30.0, 18.0], 9.0, 0.5)
    _agree(problem, path)


def test_grid_3x3_agrees_with_the_judge():
    problem = load_scenario(GRID_3X3).problem
    assert problem.n == 9
    problem, path = _circle(problem, [25.0, 25.0], 15.0, 2 * np.pi / 10)
    _agree(problem, path)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_flights_agree_with_the_judge(seed):
    rng = np.random.default_rng(seed)
    name = ["paper-a", "paper-b", "paper-b"][seed - 1]
    problem = load_scenario(name).problem
    _agree(problem, _flight(problem, rng))


def test_random_circle_with_terminal_cost_and_dense_A():
    """Terminal cost (5), a dense non-symmetric stable A, random circle, own output times."""
    rng = np.random.default_rng(11)
    problem = load_scenario("paper-c").problem.replace(tf=4.0, cost="terminal")
    A = -np.eye(3) + 0.3 * rng.standard_normal((3, 3))
    assert np.max(np.linalg.eigvals(A).real) < 0
    problem = problem.replace(A=A)
    problem, path = _circle(problem, [30.0, 18.0], rng.uniform(5, 12), rng.uniform(0.3, 1.2))
    t_eval = np.sort(rng.uniform(problem.t0, problem.tf, 17))
    ref, got = _agree(problem, path, t_eval=t_eval)
    assert got.terminal_cost > 0 and got.estimation_cost == 0
    np.testing.assert_array_equal(got.t, t_eval)


def test_still_robot_matches_the_scalar_closed_form():
    """One basis, robot still: Σ̇ = 2aΣ − c²Σ²/R + q has a closed form."""
    problem = load_scenario("paper-a").problem.replace(tf=5.0, p0=[18.0, 22.0])
    path = path_from_samples([0.0, 5.0], [problem.p0, problem.p0])
    a, q, R = problem.A[0, 0], problem.Q[0, 0], problem.R
    c = float(problem.C(problem.p0)[0])
    s0 = problem.Sigma0[0, 0]
    # roots of −(c²/R)s² + 2as + q = 0; Σ(t) = s₊ + (s₊ − s₋)/(k e^{βt} − 1)
    b = c * c / R
    disc = np.sqrt(a * a + b * q)
    sp, sm = q / (disc - a), -q / (disc + a)  # (a ± disc) / b without cancellation
    k = (s0 - sm) / (s0 - sp)
    t = np.linspace(0.0, 5.0, 11)
    exact = sp + (sp - sm) / (k * np.exp(2 * disc * t) - 1)
    got = evaluate_scalable(problem, path, t_eval=t)
    np.testing.assert_allclose(got.Sigma[:, 0, 0], exact, rtol=1e-10)


def test_evaluations_do_not_grow_with_n():
    """nfev depends on the path and tolerance, not on n: 3x3 grid (n = 9) vs 5x5 (n = 25)."""
    nfev = []
    for name in ("grid-3x3", "grid-5x5"):
        problem = load_scenario(GRID_3X3.with_name(f"{name}.toml")).problem
        problem, path = _circle(problem, [25.0, 25.0], 15.0, 2 * np.pi / 10)
        ev = evaluate_scalable(problem, path)
        assert ev.min_eig_Sigma > 0
        nfev.append(ev.nfev)
    assert nfev[1] < 1.3 * nfev[0]


def test_deadline_passed_raises():
    problem = load_scenario("paper-a").problem
    path = path_from_samples([0.0, problem.tf], [problem.p0, problem.p0])
    with pytest.raises(DeadlineError, match="deadline at t = 0"):
        evaluate_scalable(problem, path, deadline=time.perf_counter() - 1.0)
    assert issubclass(DeadlineError, RuntimeError)
    ok = evaluate_scalable(problem, path, deadline=time.perf_counter() + 60.0)
    assert ok.cost > 0


def test_strong_sensor_stops_at_max_steps_naming_the_stiffness():
    problem = load_scenario("paper-c").problem.replace(tf=10.0, R=1e-4)
    problem, path = _circle(problem, [30.0, 18.0], 9.0, 0.5)
    with pytest.raises(RuntimeError, match=r"max_steps = 200 .*limited by stiffness"):
        evaluate_scalable(problem, path, max_steps=200)


def test_bad_inputs_name_the_parameter():
    problem = load_scenario("paper-a").problem
    path = path_from_samples([0.0, problem.tf], [problem.p0, problem.p0])
    with pytest.raises(InputError, match="rtol must be > 0"):
        evaluate_scalable(problem, path, rtol=-1.0)
    with pytest.raises(InputError, match="t_eval must be strictly increasing"):
        evaluate_scalable(problem, path, t_eval=[1.0, 0.5])
    with pytest.raises(InputError, match="max_steps"):
        evaluate_scalable(problem, path, max_steps=0)
    with pytest.raises(InputError, match="must start at p0"):
        evaluate_scalable(problem, path_from_samples([0.0, problem.tf], [[5, 5], [5, 5]]))
    with pytest.raises(InputError, match="must span the horizon"):
        evaluate_scalable(problem, path_from_samples([0.0, 1.0], [problem.p0, problem.p0]))


def test_failed_integration_is_a_runtime_error_saying_where_and_why():
    """A strong sensor from a huge Σ0: explicit stages overshoot below zero (a known limit)."""
    problem = load_scenario("paper-c").problem.replace(tf=1.0, Sigma0=1e6, R=1e-6)
    path = path_from_samples([0.0, 1.0], [problem.p0, problem.p0])
    with pytest.raises(RuntimeError, match=r"failed at t = .*stiffness bound rho"):
        evaluate_scalable(problem, path, rtol=1e-6)
