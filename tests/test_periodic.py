"""The periodic (persistent-monitoring) loop: verified on paper-c, and locally optimal."""

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from fieldwatch.app.scenario import load_scenario
from fieldwatch.errors import InputError
from fieldwatch.methods.periodic import solve_periodic
from fieldwatch.model.judge import evaluate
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


# --------------------------------------------------------------------------- the periodic method


@pytest.fixture(scope="module")
def periodic_scenario():
    return load_scenario("paper-c-periodic")


@pytest.fixture(scope="module")
def periodic_solution(periodic_scenario):
    """paper-c-periodic solved as `fieldwatch solve` does (auto -> periodic), about 5 s."""
    from fieldwatch.app.solve import solve_scenario

    return solve_scenario(periodic_scenario)


@pytest.fixture(scope="module")
def cost(problem):
    from fieldwatch.methods.periodic_gradient import PeriodicCost

    return PeriodicCost(problem, 64, period_bounds=(0.5, 10.0), period_ref=2.0)


def _circle_theta(cost, centre, radius, period):
    from fieldwatch.methods.periodic_gradient import _loop_theta

    a = 2 * np.pi * np.arange(cost.N) * cost.ds
    p = np.asarray(centre) + radius * np.stack([np.cos(a), 0.7 * np.sin(a)], axis=1)
    return _loop_theta(cost, p, period)


def test_periodic_gradient_matches_finite_differences(problem, cost):
    """The implicit (custom_vjp) gradient of ρ_Δ through the fixed point Σ* = Φ(Σ*)."""
    theta = _circle_theta(cost, [31.0, 16.0], 3.0, 1.7)
    rng = np.random.default_rng(3)
    theta[: 2 * cost.N] += 0.3 * rng.normal(size=2 * cost.N)  # not a circle any more
    rho, g, S, res = cost.value_and_grad(theta, problem.Sigma0)
    assert res < 1e-12 and np.isfinite(rho)
    h = 1e-5
    for d in [rng.normal(size=theta.size), np.eye(theta.size)[-1], np.eye(theta.size)[-2]]:
        fd = cost.value_and_grad(theta + h * d, S)[0] - cost.value_and_grad(theta - h * d, S)[0]
        fd /= 2 * h
        assert g @ d == pytest.approx(fd, rel=1e-6, abs=1e-8 * abs(rho))


def test_fixed_point_is_the_limit_of_laps_from_sigma0(problem, cost):
    theta = _circle_theta(cost, [30.0, 15.0], 2.5, 1.5)
    _, _, S_star, _ = cost.value_and_grad(theta, problem.Sigma0)
    S = np.asarray(problem.Sigma0)
    for _ in range(30):
        S, _ = cost.lap(theta, S)
    assert np.allclose(S, S_star, rtol=1e-11, atol=0)


def test_periodic_method_is_verified_and_cheaper_than_todays_loop(periodic_solution, orbit):
    sol = periodic_solution
    assert sol.success and sol.method == "periodic", sol.message
    per = sol.diagnostics["periodic"]
    v = sol.verification
    assert v["bvp_max_rms_residual"] < 1e-6 and v["hamiltonian_relative_drift"] < 1e-4
    assert v["lap_cost_relative_error"] < 1e-6 and v["periodicity_error"] < 1e-6
    assert v["rho_reevaluated_relative_error"] < 1e-6 and v["seam_velocity_jump"] < 1e-6
    # one lap of arrays; the cost is that lap's, ρT
    assert sol.t[0] == 0 and sol.t[-1] == pytest.approx(per["period"], rel=1e-12)
    assert np.allclose(sol.p[0], sol.p[-1], atol=1e-8)
    assert sol.cost == pytest.approx(per["average_cost"] * per["period"], rel=1e-6)
    # the shuttle along an arc: below the circle-started loop of solve_periodic
    assert per["period"] == pytest.approx(1.871419, rel=1e-5)
    assert per["average_cost"] == pytest.approx(544.19758, rel=1e-7)
    assert per["average_cost"] < orbit.average_cost - 0.5
    assert np.min(np.linalg.norm(sol.u, axis=1)) < 0.05 * np.max(np.linalg.norm(sol.u, axis=1))


def test_floquet_multipliers_inside_the_unit_circle(periodic_solution, problem, cost):
    """Σ's lap map contracts: the continuous multipliers (Radau on Ψ̇ = FΨ) and the
    discrete lap map's Jacobian (jax.jacfwd) agree; Σ settles from six Σ0."""
    import jax
    import jax.numpy as jnp

    per = periodic_solution.diagnostics["periodic"]
    mu = np.array([complex(*z) for z in per["floquet_multipliers"]])
    assert mu.size == 6 and np.all(np.abs(mu) < 1)
    assert per["floquet_spectral_radius"] == pytest.approx(np.max(np.abs(mu)))
    assert 0 < per["contraction_per_lap"] < 0.05
    for start in per["contraction"].values():
        assert start["laps_to_1e-9"] is not None
    # the discrete lap map of the gradient method, along the same loop
    from fieldwatch.methods.periodic_gradient import PeriodicCost

    sol = periodic_solution
    T = per["period"]
    fine = PeriodicCost(problem, 256, period_bounds=(0.5, 10.0), period_ref=2.0)
    s = np.arange(fine.N) * fine.ds * T
    from scipy.interpolate import CubicHermiteSpline

    p = CubicHermiteSpline(sol.t, sol.p, sol.u, axis=0)(s)
    from fieldwatch.methods.periodic_gradient import _loop_theta

    theta = _loop_theta(fine, p, T)
    S = sol.Sigma[0]
    J = jax.jacfwd(lambda X: fine._lap(X, fine._consts(jnp.asarray(theta)))[0])(jnp.asarray(S))
    ev = np.linalg.eigvals(np.asarray(J).reshape(problem.n**2, problem.n**2))
    assert np.max(np.abs(ev)) == pytest.approx(per["floquet_spectral_radius"], rel=0.05)


def test_same_loop_as_the_newton_solver_from_its_circle(problem, orbit):
    """From solve_periodic's own start (circle r = 0.4, T0 = 1.5) alone: its T and ρ."""
    from fieldwatch.methods.periodic_gradient import solve_periodic_gradient

    centroid = problem.basis.centres.mean(axis=0)
    scale = float(np.mean(np.linalg.norm(problem.basis.centres - centroid, axis=1)))

    def start(c):
        from fieldwatch.methods.periodic_gradient import _loop_theta

        a = 2 * np.pi * np.arange(c.N) * c.ds
        p = centroid + 0.4 * scale * np.stack([np.cos(a), np.sin(a)], axis=1)
        return [("todays-circle", _loop_theta(c, p, 1.5))]

    sol = solve_periodic_gradient(problem, period_bounds=(0.5, 10.0), starts=start)
    assert sol.success, sol.message
    per = sol.diagnostics["periodic"]
    assert orbit.period == pytest.approx(1.4671, abs=5e-5)
    assert orbit.average_cost == pytest.approx(544.7569, abs=5e-5)
    assert per["period"] == pytest.approx(orbit.period, rel=1e-7)
    assert per["average_cost"] == pytest.approx(orbit.average_cost, rel=1e-9)


def test_the_shuttle_costs_rho_by_the_evaluator_and_its_period_is_optimal(
    periodic_solution, problem
):
    """Independent of the BVP's Σ: laps from the orbit's start, flown at 0.95, 1, 1.05 x speed."""
    from fieldwatch.methods.periodic import PeriodicOrbit

    sol = periodic_solution
    per = sol.diagnostics["periodic"]
    o = PeriodicOrbit(
        True,
        "",
        per["period"],
        per["average_cost"],
        sol.t,
        sol.p,
        sol.u,
        sol.Sigma,
        sol.Lam,
        sol.lam,
        sol.H,
    )
    rho = per["average_cost"]
    assert lap_average(problem, o, 1.0) == pytest.approx(rho, rel=1e-6)
    assert lap_average(problem, o, 1.05) > rho
    assert lap_average(problem, o, 0.95) > rho


def test_cli_summary_prints_the_loop(periodic_solution):
    from fieldwatch.app.cli import solve_summary

    text = "\n".join(solve_summary("paper-c-periodic", periodic_solution, "runs/x"))
    assert "PMP-verified" in text
    assert "period T = 1.8714" in text and "average cost rho = 544.19758" in text
    assert "Floquet multipliers" in text and "all inside the unit circle" in text
    assert "Sigma contracts per lap from any Sigma0" in text


def test_periodic_scenario_reads_back(periodic_scenario):
    from fieldwatch.app.scenario import parse_scenario, scenario_to_dict, scenario_to_toml

    sc = periodic_scenario
    assert sc.period_bounds == (0.5, 10.0) and sc.problem.tf == 10.0
    assert (
        sc.problem.basis.centres.tolist() == load_scenario("paper-c").problem.basis.centres.tolist()
    )
    back = parse_scenario(scenario_to_toml(sc))
    assert back.period_bounds == sc.period_bounds
    assert scenario_to_dict(back) == scenario_to_dict(sc)


def _periodic_text(**horizon):
    from fieldwatch.app import toml_io
    from fieldwatch.app.scenario import scenario_to_dict

    doc = scenario_to_dict(load_scenario("paper-c-periodic"))
    doc["horizon"] = {"kind": "periodic", "period_min": 0.5, "period_max": 10.0}
    doc["horizon"].update(horizon)
    doc["horizon"] = {k: v for k, v in doc["horizon"].items() if v is not None}
    return toml_io.dumps(doc)


@pytest.mark.parametrize(
    "horizon, param, match",
    [
        (
            {"kind": "loop"},
            "horizon.kind",
            r"horizon\.kind must be one of \['finite', 'periodic'\]",
        ),
        ({"kind": 3}, "horizon.kind", r"horizon\.kind must be a string"),
        ({"period_min": None}, "horizon.period_min", r"period_min is missing"),
        ({"period_max": None}, "horizon.period_max", r"period_max is missing"),
        ({"period_min": -1.0}, "horizon.period_min", r"period_min must be > 0"),
        ({"period_max": "ten"}, "horizon.period_max", r"period_max must be a number"),
        ({"period_min": 5.0, "period_max": 2.0}, "horizon.period_max", r"must be >= period_min"),
        ({"kind": None, "tf": 10.0}, "horizon.period_min", r'applies only to kind = "periodic"'),
        ({"kind": "finite"}, "horizon.period_min", r'applies only to kind = "periodic"'),
    ],
)
def test_periodic_horizon_validation(horizon, param, match):
    from fieldwatch.app.scenario import parse_scenario
    from fieldwatch.errors import ScenarioError

    with pytest.raises(ScenarioError, match=match) as info:
        parse_scenario(_periodic_text(**horizon))
    assert info.value.param == param


def test_periodic_horizon_needs_the_running_cost():
    from fieldwatch.app import toml_io
    from fieldwatch.app.scenario import parse_scenario, scenario_to_dict
    from fieldwatch.errors import ScenarioError

    doc = scenario_to_dict(load_scenario("paper-c-periodic"))
    doc["cost"]["kind"] = "terminal"
    with pytest.raises(ScenarioError, match=r'cost\.kind must be "running"') as info:
        parse_scenario(toml_io.dumps(doc))
    assert info.value.param == "cost.kind"


def test_method_and_options_refuse_what_a_loop_cannot_take(periodic_scenario, problem):
    from fieldwatch.app.solve import solve_scenario
    from fieldwatch.methods import Options, solve

    with pytest.raises(InputError, match=r"solved by method 'periodic'") as info:
        solve_scenario(periodic_scenario, method="gradient")
    assert info.value.param == "method"
    with pytest.raises(InputError) as info:
        Options(period_bounds=(2.0, 1.0))
    assert info.value.param == "period_bounds"
    with pytest.raises(InputError) as info:
        solve(problem.replace(u_max=3.0), "periodic")
    assert info.value.param == "u_max"
    with pytest.raises(InputError, match="running cost"):
        solve(problem.replace(cost="terminal"), "periodic")


def test_parked_average_cost_is_the_least_parking_rate(problem):
    """The search beats every point of a 21 x 21 grid (SciPy's CARE there), and its
    eigenvector solution of the algebraic Riccati equation agrees with SciPy's."""
    from fieldwatch.methods.periodic_gradient import parked_average_cost, steady_covariance

    rho, where = parked_average_cost(problem)
    grid = []
    for q in problem.domain.grid(21).reshape(-1, 2):
        C = problem.C(q)[None, :]
        S = solve_continuous_are(problem.A.T, C.T, problem.Q, np.array([[problem.R]]))
        grid.append(float(np.trace(problem.M @ S)))
    assert rho <= min(grid) * (1 + 1e-12)
    assert rho >= min(grid) * (1 - 0.01)  # a grid point is near the best spot
    C = problem.C(where)
    S = solve_continuous_are(problem.A.T, C[:, None], problem.Q, np.array([[problem.R]]))
    mine = steady_covariance(problem.A, problem.Q, np.outer(C, C) / problem.R)
    assert np.allclose(mine, S, rtol=1e-12, atol=1e-12 * np.abs(S).max())


@pytest.mark.slow
def test_a_long_horizon_settles_on_the_cheapest_steady_behaviour(paper_b):
    """The held-out-style check: the finite-horizon optimum's average cost over its middle
    third is the infinite-horizon rate. On paper-b over 60 s that rate is parking's
    (531.92 per unit time, below the best loop's 556.14): auto's turnpike stage answers
    parking, at the rate the algebraic Riccati equation gives; the PMP-verified answer parks
    (about 25 s)."""
    from scipy.integrate import trapezoid

    from fieldwatch.methods.auto import solve_auto
    from fieldwatch.methods.periodic_gradient import parked_average_cost

    pr = paper_b.problem.replace(tf=60.0)
    sol = solve_auto(pr)
    assert sol.success, sol.message
    loop = sol.diagnostics["turnpike"]
    assert loop["success"] and "parking at" in loop["message"]
    rho_park, _ = parked_average_cost(pr)
    assert loop["parked"] and loop["average_cost"] == pytest.approx(rho_park, rel=1e-9)
    t = sol.t
    rate = 0.5 * pr.control_weight * np.sum(sol.u**2, axis=1) + sol.trace_MSigma
    mid = (t >= 20.0) & (t <= 40.0)
    average = trapezoid(rate[mid], t[mid]) / (t[mid][-1] - t[mid][0])
    assert average == pytest.approx(rho_park, rel=1e-4)  # measured: 1e-12


def test_compare_on_a_periodic_scenario_ranks_patrols_by_their_rate(periodic_scenario):
    """`fieldwatch compare paper-c-periodic`: rates per unit time. The loop baseline's
    polygon flown forever from its steady Σ, stay parked at p0 (the algebraic Riccati
    equation), greedy refused (no closed loop), the periodic method's loop the best
    (measured: 544.1976 against the loop's 588.29 and staying's 604.09; about 10 s)."""
    from fieldwatch.app.compare import compare, format_table
    from fieldwatch.methods.periodic_gradient import steady_covariance

    rows = {
        r.method: r
        for r in compare(periodic_scenario, ["stay", "loop", "greedy", "periodic"])
    }
    assert rows["periodic"].success and rows["periodic"].relative == 1.0
    assert rows["periodic"].cost == pytest.approx(544.1975803, rel=1e-8)
    assert rows["loop"].success and rows["loop"].cost > rows["periodic"].cost
    assert rows["loop"].control_cost > 0 and "flown forever" in rows["loop"].message
    pr = periodic_scenario.problem
    C = pr.C(pr.p0)
    parked = np.trace(pr.M @ steady_covariance(pr.A, pr.Q, np.outer(C, C) / pr.R))
    assert rows["stay"].cost == pytest.approx(parked, rel=1e-12)
    assert not rows["greedy"].success and "not a closed loop" in rows["greedy"].message
    assert "ρ (per s)" in format_table("paper-c-periodic", list(rows.values()), "ρ (per s)")


def test_closed_loop_rate_of_the_orbit_is_its_rho(periodic_scenario, periodic_solution):
    """The periodic method's own lap, flown forever from Σ0 by the evaluator: ρ again."""
    from fieldwatch.methods.periodic import closed_loop_rate
    from fieldwatch.model.trajectory import path_from_samples

    sol = periodic_solution
    lap = path_from_samples(sol.t, sol.p, sol.u)
    rate = closed_loop_rate(periodic_scenario.problem, lap)
    assert rate["converged"] and rate["laps"] < 50
    rho = sol.diagnostics["periodic"]["average_cost"]
    assert rate["average_cost"] == pytest.approx(rho, rel=1e-7)
