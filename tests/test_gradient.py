"""Tests for the gradient method: the discrete cost, its adjoint gradient, the descent."""

from __future__ import annotations

import numpy as np
import pytest

from fieldwatch.methods.gradient import solve_gradient
from fieldwatch.methods.gradient_cost import DiscreteCost, make_grid
from fieldwatch.model.field import Domain, RBFBasis
from fieldwatch.model.judge import evaluate
from fieldwatch.model.problem import Problem
from fieldwatch.model.trajectory import path_from_samples


def _coupled(cost: str = "running") -> Problem:
    """Three bases, a dense stable A, unequal Q: nothing diagonal to lean on."""
    rng = np.random.default_rng(3)
    n = 3
    A = -np.eye(n) + 0.2 * rng.normal(size=(n, n))
    B = rng.normal(size=(n, n))
    return Problem(
        domain=Domain((0.0, 30.0), (0.0, 20.0)),
        basis=RBFBasis(centres=[[8.0, 6.0], [20.0, 14.0], [25.0, 5.0]], sigma=5.0, K=2.0),
        A=A,
        Q=np.eye(n) + 0.3 * B @ B.T,
        R=4.0,
        Sigma0=2.0,
        p0=[15.0, 10.0],
        tf=6.0,
        cost=cost,
        control_weight=0.5,
    )


# --------------------------------------------------------------------------- the discrete cost


@pytest.mark.parametrize("cost", ["running", "terminal"])
@pytest.mark.parametrize("dense", [False, True])
def test_gradient_matches_finite_differences(paper_b, cost, dense):
    pr = _coupled(cost) if dense else paper_b.problem.replace(cost=cost)
    dc = DiscreteCost(pr, make_grid(60))
    assert dc.diagonal_A is not dense
    rng = np.random.default_rng(0)
    u = 3.0 * rng.normal(size=(dc.grid.N + 1, 2))
    _, g = dc.value_and_grad(u)
    for _ in range(3):
        d = rng.normal(size=u.shape)
        h = 1e-4
        fd = (dc.value(u + h * d) - dc.value(u - h * d)) / (2 * h)
        assert np.sum(g * d) == pytest.approx(fd, rel=1e-6)


def test_path_is_the_hermite_spline_of_the_samples(paper_b):
    """The returned samples define exactly the path the discrete cost assumed."""
    dc = DiscreteCost(paper_b.problem, make_grid(40))
    rng = np.random.default_rng(1)
    u = rng.normal(size=(dc.grid.N + 1, 2))
    p = dc.positions(u)
    path = path_from_samples(dc.t, p, u)
    fine = np.linspace(dc.t[0], dc.t[-1], 2001)
    k = np.minimum(np.searchsorted(dc.t, fine, side="right") - 1, dc.grid.N - 1)
    s = fine - dc.t[k]
    quad = p[k] + s[:, None] * u[k] + s[:, None] ** 2 / (2 * dc.dt) * (u[k + 1] - u[k])
    np.testing.assert_allclose(path.p(fine), quad, atol=1e-10)
    # control energy ∫½‖u‖² of the linear u is exact in the discrete cost
    assert path.control_energy() == pytest.approx(
        dc.value(u) - dc.value(np.zeros_like(u)) + _estimation_shift(dc, u), rel=1e-12
    )


def _estimation_shift(dc, u):
    """J_Δ(0)'s estimation part minus J_Δ(u)'s, so that J_Δ(u) − J_Δ(0) + shift = control."""
    tr_u = dc.trace(u)
    tr_0 = dc.trace(np.zeros_like(u))
    w = np.full(tr_u.size, dc.dt)
    w[[0, -1]] *= 0.5
    return float(w @ (tr_0 - tr_u))


def test_discrete_covariance_converges_at_second_order(paper_b):
    """Σ_N(tf) of the Strang-split filter against the Kalman–Bucy Σ(tf) (Radau, rtol 1e-12)."""
    pr = paper_b.problem
    a, b = np.array([1.5, -0.5]), np.array([-0.4, 0.3])  # u linear in t: the same path on any grid
    errors = []
    for N in (50, 100, 200, 400):
        dc = DiscreteCost(pr, make_grid(N))
        assert dc.grid.N == N
        u = a + (dc.t - pr.t0)[:, None] * b
        ev = evaluate(pr, dc.t, dc.positions(u), u, rtol=1e-12)
        errors.append(abs(dc.trace(u)[-1] - ev.trace_MSigma[-1]))
    slopes = np.diff(np.log(errors)) / np.log(2.0)
    assert np.all(slopes < -1.9) and np.all(slopes > -2.2), slopes


def test_sigma_stays_positive_definite_under_extreme_parameters():
    pr = Problem(
        domain=Domain((0.0, 10.0), (0.0, 10.0)),
        basis=RBFBasis(centres=[[3.0, 3.0], [3.5, 3.2], [7.0, 7.0]], sigma=2.0, K=1.0),
        A=-0.5,
        Q=1.0,
        R=1e-6,
        Sigma0=1e6,
        p0=[3.2, 3.1],
        tf=2.0,
    )
    dc = DiscreteCost(pr, make_grid(100))
    u = np.zeros((dc.grid.N + 1, 2))
    _, Sigma = dc._traces(dc._basis(np.broadcast_to(pr.p0, (dc.grid.N, 2))))
    assert np.all(np.isfinite(dc.trace(u)))
    assert np.linalg.eigvalsh(np.asarray(Sigma))[0] > 0
    J, g = dc.value_and_grad(u)
    assert np.isfinite(J) and np.all(np.isfinite(g))


# --------------------------------------------------------------------------- the method


def test_solves_paper_b_to_the_indirect_optimum(paper_b):
    from fieldwatch.methods.indirect import solve_indirect

    sol = solve_gradient(paper_b.problem)
    assert sol.success, sol.message
    assert sol.verification["kind"] == "first-order"
    ref = solve_indirect(paper_b.problem, guess=paper_b.guess)
    assert ref.success
    assert sol.cost == pytest.approx(ref.cost, rel=1e-6)
    assert sol.cost <= ref.cost * (1 + 1e-6)
    # every start is recorded; the chosen one is the cheapest descended
    cands = [c for c in sol.diagnostics["candidates"] if c["outcome"] != "screened"]
    assert min(c["cost"] for c in cands) == pytest.approx(sol.verification["cost_solver"], rel=1e-3)


def test_result_is_costed_by_the_evaluator(paper_a):
    sol = solve_gradient(paper_a.problem)
    ev = evaluate(paper_a.problem, sol.t, sol.p, sol.u)
    assert sol.cost == pytest.approx(ev.cost, rel=1e-8)
    lv = sol.diagnostics["levels"]
    assert len(lv) >= 2 and lv[-1]["dt"] == pytest.approx(lv[-2]["dt"] / 2, rel=1e-2)
    # the discrete cost's error falls with Δt²
    assert abs(lv[-1]["discretisation_error"]) < 0.35 * abs(lv[-2]["discretisation_error"])


def test_descent_never_ends_above_its_start(paper_b):
    sol = solve_gradient(paper_b.problem, keep=10)
    descended = [c for c in sol.diagnostics["candidates"] if c["outcome"] != "screened"]
    assert len(descended) == 10
    for c in descended:
        assert c["cost"] <= c["start_cost"] * (1 + 1e-12)
    # the result is at or below every start of the library, descended or not
    assert sol.verification["cost_solver"] <= min(
        c["start_cost"] for c in sol.diagnostics["candidates"]
    )


def test_local_optima_are_reported(paper_b):
    sol = solve_gradient(paper_b.problem, keep=6)
    optima = sol.diagnostics["optima"]
    costs = [o["cost"] for o in optima]
    assert costs == sorted(costs) and sum(o["count"] for o in optima) >= 2
    # paper-b's two stationary points: fly to (20, 25), or park at (40, 25)
    assert optima[0]["end_position"][0] == pytest.approx(20.0, abs=0.1)


def test_speed_limit_holds_on_the_whole_path(paper_a):
    pr = paper_a.problem.replace(u_max=4.0)  # the unconstrained optimum peaks at ≈ 7.6
    sol = solve_gradient(pr)
    assert sol.success, sol.message
    fine = np.linspace(pr.t0, pr.tf, 20001)
    speed = np.linalg.norm(path_from_samples(sol.t, sol.p, sol.u).u(fine), axis=1)
    assert speed.max() <= 4.0 * (1 + 1e-12)  # rounding only
    assert speed.max() > 3.9  # the limit binds
    free = solve_gradient(paper_a.problem)
    assert sol.cost > free.cost


def test_domain_constraint_holds_on_the_whole_path(paper_a):
    """The centre (20, 25) is outside a domain cut at y = 22: free, the robot leaves it."""
    base = paper_a.problem.replace(domain=Domain((0.0, 35.0), (0.0, 22.0)), control_weight=0.1)
    pr = base.replace(stay_in_domain=True)
    sol = solve_gradient(pr)
    assert sol.success, sol.message
    fine = np.linspace(pr.t0, pr.tf, 20001)
    q = path_from_samples(sol.t, sol.p, sol.u).p(fine)
    assert np.all(pr.domain.contains(q, tol=1e-9 * pr.domain.size))
    assert q[:, 1].max() > 22.0 - 1e-2  # it goes to the wall
    free = solve_gradient(base)
    assert free.p[:, 1].max() > 24.0
    assert sol.cost > free.cost


def test_speed_limit_and_domain_together_hold_exactly(paper_a):
    """Both constraints at once (the clipped polar form, no penalty): the robot reaches the
    wall at y = 22 and flies at u_max, both hold on the whole path, and the answer is
    first-order verified, the walls' multipliers included."""
    base = paper_a.problem.replace(domain=Domain((0.0, 35.0), (0.0, 22.0)), control_weight=0.1)
    pr = base.replace(stay_in_domain=True, u_max=6.0)  # the domain-only optimum peaks at 10.7
    sol = solve_gradient(pr)
    assert sol.success, sol.message
    assert sol.wall_time < 30.0
    fine = np.linspace(pr.t0, pr.tf, 20001)
    path = path_from_samples(sol.t, sol.p, sol.u)
    q, speed = path.p(fine), np.linalg.norm(path.u(fine), axis=1)
    assert np.all(pr.domain.contains(q, tol=1e-9 * pr.domain.size))
    assert speed.max() <= 6.0 * (1 + 1e-12) and speed.max() > 5.9  # the limit binds
    assert q[:, 1].max() > 22.0 - 1e-6  # on the wall
    walled = solve_gradient(base.replace(stay_in_domain=True))
    assert sol.cost > walled.cost


def test_time_limit_returns_the_best_so_far_unverified(paper_b):
    sol = solve_gradient(paper_b.problem, time_limit=1e-3)
    assert not sol.success
    assert "time limit" in sol.message and "not verified" in sol.message
    assert np.isfinite(sol.cost) and sol.t.size > 2


def test_progress_has_iteration_lines(paper_a):
    lines: list[str] = []
    solve_gradient(paper_a.problem.replace(tf=3.0), progress=lines.append)
    assert any(" iter " in s and "J_Δ" in s for s in lines)
    assert any(s.startswith("gradient: ") for s in lines)


def test_a_too_coarse_grid_is_refined_until_the_answer_verifies(paper_b):
    """20 steps: J_Δ is off by far more than any cost check allows; the answer is kept and
    refined (Δt halved) until it verifies, at the optimum, not discarded."""
    from fieldwatch.methods.indirect import solve_indirect

    sol = solve_gradient(paper_b.problem, steps=20)
    assert sol.success, sol.message
    levels = sol.diagnostics["levels"]
    # 20 steps: J_Δ 4e-3 off the evaluator's J (the direct method's check asks 1e-6)
    assert levels[0]["steps"] == 20 and abs(levels[0]["discretisation_error"]) > 1e-3
    assert len(levels) >= 2 and sol.verification["steps"] > 20
    ref = solve_indirect(paper_b.problem, guess=paper_b.guess)
    assert sol.cost == pytest.approx(ref.cost, rel=1e-5)


@pytest.mark.parametrize("limits", [False, True])
def test_screening_one_by_one_equals_the_batched_screening(paper_a, limits):
    """Small work is screened with the descent's own value_and_grad (no batched function to
    compile); its values are the batched ones, and a start the descent's variables cannot
    represent exactly (over the speed limit) sends the screening back to the batch."""
    from fieldwatch.budget import Budget
    from fieldwatch.methods import gradient as grad

    pr = paper_a.problem.replace(u_max=3.0) if limits else paper_a.problem
    dc = DiscreteCost(pr, make_grid(40))
    obj = grad.objective(dc, pr)
    cands = grad._start_controls(pr, dc.t, None, 0)[:7]
    cands = [(name, np.clip(u, -1.5, 1.5)) for name, u in cands]  # speeds ≤ 1.5·√2 < 3
    assert grad._screen_one_by_one(dc, obj, cands)
    one, _ = grad._screen(dc, cands, Budget.of(None), obj)
    batched, _ = grad._screen(dc, cands, Budget.of(None))
    np.testing.assert_allclose(one, batched, rtol=1e-12)
    if limits:
        fast = cands + [("fast", np.full_like(cands[0][1], 4.0))]
        assert not grad._screen_one_by_one(dc, obj, fast)


def test_compiler_options_are_taken_and_change_no_number(paper_b):
    """The CPU compile option (fewer seconds compiling, gradient_cost.CPU_COMPILER_OPTIONS) is
    accepted by this JAX, and the cost and gradient it compiles equal XLA's defaults'."""
    import jax

    from fieldwatch.methods import gradient_cost as gc

    if jax.default_backend() != "cpu":
        pytest.skip("a CPU option")
    assert gc.compiler_options() == gc.CPU_COMPILER_OPTIONS
    dc = DiscreteCost(paper_b.problem, make_grid(40))
    u = np.random.default_rng(2).normal(size=(dc.grid.N + 1, 2))
    J, g = dc.value_and_grad(u)
    J0, g0 = jax.jit(jax.value_and_grad(dc.cost))(u)
    assert J == pytest.approx(float(J0), rel=1e-13)
    np.testing.assert_allclose(g, np.asarray(g0), rtol=1e-10, atol=1e-12 * np.abs(g0).max())
