"""A bound is a bound: the periodic loop keeps T within [period_min, period_max] (issue 30).

Where the unconstrained optimum (paper-c-periodic: T = 1.8714) lies outside the
bounds, the loop at the bound is returned, T fixed there, labelled with the sign of
the bound's multiplier dρ/dT; the multiplier is checked against finite differences of
ρ over fixed-T polishes, and every answer is checked against the bounds before it is
written. Where no Newton polish converges, the best loop found (or parking) is
returned, labelled, not nothing.
"""

from dataclasses import replace

import numpy as np
import pytest

from fieldwatch.app.scenario import load_scenario, parse_scenario, scenario_to_dict
from fieldwatch.app.toml_io import dumps
from fieldwatch.methods.contract import Status


@pytest.fixture(scope="module")
def problem():
    return load_scenario("paper-c-periodic").problem


def _one_circle(c):
    """One start (a circle r = 4 about the centroid, T = 1.5): the descent is fast."""
    from fieldwatch.methods.periodic_gradient import _loop_theta

    centroid = c.problem.basis.centres.mean(axis=0)
    a = 2 * np.pi * np.arange(c.N) * c.ds
    p = centroid + 4.0 * np.stack([np.cos(a), np.sin(a)], axis=1)
    return [("circle", _loop_theta(c, p, 1.5))]


@pytest.fixture(scope="module")
def at_two(problem):
    """period_min = period_max = 2.0 (the free optimum's T = 1.87 lies below)."""
    from fieldwatch.methods.periodic_gradient import solve_periodic_gradient

    return solve_periodic_gradient(
        problem, period_bounds=(2.0, 2.0), starts=_one_circle, time_limit=120
    )


def test_equal_bounds_give_the_loop_at_its_bound(at_two):
    sol = at_two
    assert sol.success, sol.message
    per = sol.diagnostics["periodic"]
    assert per["period"] == 2.0 and sol.t[-1] - sol.t[0] == pytest.approx(2.0, rel=1e-12)
    assert per["period_at_bound"] == "period_min = period_max"
    assert "at its bound" in sol.message and "dρ/dT = +" in sol.message
    assert per["drho_dT"] > 0  # the free optimum lies at a shorter period


def test_the_bounds_multiplier_is_the_slope_of_rho(problem, at_two):
    """dρ/dT = (H − ρ)/T at T = 2 against central differences of ρ(T), each a fixed-T
    Newton on (16) from the answer's own loop."""
    from fieldwatch.methods.periodic import polish_loop

    s = at_two
    rho = {}
    for T in (1.99, 2.01):
        o, note = polish_loop(problem, s.t, s.Sigma, s.p, s.Lam, s.u, period=T)
        assert o is not None and o.success and o.period == T, note
        rho[T] = o.average_cost
    fd = (rho[2.01] - rho[1.99]) / 0.02
    assert s.diagnostics["periodic"]["drho_dT"] == pytest.approx(fd, rel=1e-3)


def test_an_answer_outside_the_bounds_is_never_verified(problem, at_two):
    """The one check before anything is written: T = 2 against [2.5, 10] and [0.5, 1.9]."""
    from fieldwatch.app.solve import bound_failures, within_bounds

    assert bound_failures(problem, at_two, (2.0, 2.0)) == []
    for bounds, word in (((2.5, 10.0), "2.5"), ((0.5, 1.9), "1.9")):
        out = within_bounds(problem, at_two, bounds)
        assert not out.success and out.status == Status.NOT_VERIFIED
        assert "outside [period_min, period_max]" in out.message and word in out.message
        assert out.verification["bound_failures"]
    fast = problem.replace(u_max=1.0)
    assert any("u_max" in f for f in bound_failures(fast, at_two, (2.0, 2.0)))


def test_a_finite_answer_must_span_its_horizon():
    from fieldwatch.app.solve import bound_failures
    from fieldwatch.methods.patrols import run_baseline

    pr = load_scenario("paper-a").problem
    sol = run_baseline(pr, "stay")
    assert bound_failures(pr, sol) == []
    short = replace(sol, t=sol.t * 0.5)
    assert "not the horizon" in bound_failures(pr, short)[0]


def test_a_polish_stops_at_its_time_cap(problem, at_two):
    from fieldwatch.methods.periodic import polish_loop

    s = at_two
    o, note = polish_loop(problem, s.t, s.Sigma, s.p, s.Lam, s.u, deadline=0.0)
    assert o is None and note == "stopped at its time cap"


def test_when_every_polish_fails_the_best_loop_is_returned(problem):
    """max_nodes = 10: every Newton stops with "maximum number of mesh nodes"; the descent's
    loop comes back, labelled best found, costed by the evaluator (against its own laps
    flown from Σ0, :func:`closed_loop_rate`)."""
    from fieldwatch.methods.periodic import closed_loop_rate
    from fieldwatch.methods.periodic_gradient import solve_periodic_gradient
    from fieldwatch.model.trajectory import path_from_samples

    sol = solve_periodic_gradient(
        problem, period_bounds=(0.5, 10.0), starts=_one_circle, max_nodes=10, time_limit=120
    )
    assert sol.status == Status.NOT_VERIFIED and sol.t.size > 10
    assert "best found" in sol.message and "mesh nodes" in sol.message
    per = sol.diagnostics["periodic"]
    assert per["best_found"] and not per["parked"]
    rate = closed_loop_rate(problem, path_from_samples(sol.t, sol.p, sol.u))
    assert rate["converged"] and per["average_cost"] == pytest.approx(rate["average_cost"], 1e-6)
    # the discrete problem's ρ_Δ is within its O(Δ²) of the evaluator's
    assert sol.verification["rho_discrete"] == pytest.approx(per["average_cost"], rel=1e-3)


def test_a_loop_that_shrinks_onto_a_point_is_parking(problem):
    """A control weight of 1e4: the descent's loop shrinks onto a point (random periodic
    scenarios do this too); parking at the best spot is returned, first-order verified,
    its ρ against SciPy's algebraic Riccati solver (an independent implementation)."""
    from scipy.linalg import solve_continuous_are

    from fieldwatch.methods.periodic_gradient import solve_periodic_gradient

    pr = problem.replace(control_weight=1e4)
    sol = solve_periodic_gradient(pr, period_bounds=(0.5, 10.0), starts=_one_circle, time_limit=120)
    per = sol.diagnostics["periodic"]
    assert sol.success and per["parked"] and "shrank onto a point" in sol.message, sol.message
    assert np.ptp(sol.p, axis=0).max() == 0.0 and np.all(sol.u == 0)
    C = pr.C(sol.p[0])[None, :]
    # Σ∞: A Σ + Σ Aᵀ − Σ Cᵀ R⁻¹ C Σ + Q = 0, the filter's ARE (the dual of the regulator's)
    S = solve_continuous_are(np.asarray(pr.A).T, C.T, np.asarray(pr.Q), np.array([[pr.R]]))
    assert per["average_cost"] == pytest.approx(float(np.trace(pr.M @ S)), rel=1e-8)
    assert sol.verification["parking_gradient_relative"] < 1e-4


def test_parking_is_the_best_found_where_it_beats_every_loop(problem):
    """best_found with the one descent's loop made dearer than parking: parking is returned,
    labelled best found (no Newton converged), not verified."""
    from dataclasses import replace as copy

    from fieldwatch.budget import Budget
    from fieldwatch.methods.periodic_gradient import (
        PeriodicCost,
        best_found,
        descend,
        parking_rate,
    )
    from fieldwatch.methods.verify import Stopwatch

    cost = PeriodicCost(problem, period_bounds=(0.5, 10.0), period_ref=2.0)
    name, theta = _one_circle(cost)[0]
    d = descend(cost, name, theta)
    dear = copy(d, rho=1e9)
    sol = best_found(problem, cost, [dear], ["circle: mesh nodes exceeded"], budget=Budget.of(60),
                     diagnostics={}, clock=Stopwatch())  # fmt: skip
    per = sol.diagnostics["periodic"]
    assert sol.status == Status.NOT_VERIFIED and per["parked"] and per["best_found"]
    assert "best found" in sol.message and "parking at" in sol.message
    assert np.ptp(sol.p, axis=0).max() == 0.0 and np.all(sol.u == 0)
    assert per["average_cost"] == pytest.approx(parking_rate(problem, sol.p[0]), rel=1e-6)


def _with_bounds(lo: float, hi: float):
    doc = scenario_to_dict(load_scenario("paper-c-periodic"))
    doc["horizon"] = {"kind": "periodic", "period_min": lo, "period_max": hi}
    return parse_scenario(dumps(doc))


@pytest.mark.slow
def test_period_min_three_through_the_scenario():
    """The issue's case: period_min = 3.0 gave T = 2.851, PMP-verified. Now T = 3 at its
    bound (no loop with T >= 3 below it was found), through solve_scenario (what
    `fieldwatch solve` runs)."""
    from fieldwatch.app.solve import solve_scenario

    sol = solve_scenario(_with_bounds(3.0, 10.0), time_limit=300)
    per = sol.diagnostics["periodic"]
    assert sol.success, sol.message
    assert per["period"] == 3.0 and per["period_at_bound"] == "period_min"
    assert per["drho_dT"] > 0 and "at its bound" in sol.message


def test_a_periodic_team_is_refused_once_with_the_reason():
    """periodic refused teams, gradient refused periodic scenarios, auto picked periodic:
    now every method gets one refusal naming p0 and what to give instead."""
    from fieldwatch.app.solve import solve_scenario
    from fieldwatch.errors import InputError

    doc = scenario_to_dict(load_scenario("team-3"))
    doc["horizon"] = {"kind": "periodic", "period_min": 0.5, "period_max": 10.0}
    doc.pop("plot", None)
    sc = parse_scenario(dumps(doc))
    for method in ("auto", "periodic", "gradient"):
        with pytest.raises(InputError, match="one robot's loop; p0 holds 3 robots") as info:
            solve_scenario(sc, method=method)
        assert info.value.param == "p0"
