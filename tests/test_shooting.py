"""Multiple shooting of (16) and the turnpike polish (fieldwatch.methods.shooting, .turnpike)."""

import numpy as np
import pytest

from fieldwatch.budget import Budget
from fieldwatch.methods import shooting
from fieldwatch.methods.indirect import solve_indirect, sweep_guess
from fieldwatch.methods.shooting import Shooting, place_nodes, rk_flow, swept_states
from fieldwatch.methods.turnpike import verify_shot
from fieldwatch.methods.verify import Stopwatch
from fieldwatch.model.pmp import NecessaryConditions
from fieldwatch.model.trajectory import path_from_samples


@pytest.fixture(scope="module")
def indirect_b(paper_b):
    """paper-b's PMP optimum by solve_bvp (the independent reference)."""
    sol = solve_indirect(paper_b.problem, guess=paper_b.guess)
    assert sol.success, sol.message
    return sol


def _states(problem, sol):
    return NecessaryConditions(problem).layout.stack(sol.Sigma, sol.p, sol.Lam, sol.lam).T


def test_the_flow_derivative_is_the_discrete_flows(paper_b, indirect_b):
    """Φ from the variational Runge–Kutta steps against central differences of the flow."""
    nc = NecessaryConditions(paper_b.problem)
    y0 = _states(paper_b.problem, indirect_b)[[0, 40, 120]]
    h = np.array([0.02, 0.01, 0.025])
    _, Phi, _, _ = rk_flow(nc, y0, h, 6, variational=True)
    fd = np.zeros_like(Phi)
    for j in range(y0.shape[1]):
        e = np.zeros(y0.shape[1])
        e[j] = 1e-6 * max(1.0, np.abs(y0[:, j]).max())
        plus, _, _, _ = rk_flow(nc, y0 + e, h, 6)
        minus, _, _, _ = rk_flow(nc, y0 - e, h, 6)
        fd[:, :, j] = (plus - minus) / (2 * e[j])
    assert np.abs(Phi - fd).max() <= 1e-7 * np.abs(Phi).max()


def test_shooting_lands_on_the_indirect_optimum(paper_b, indirect_b):
    """From solve_bvp's answer (tol 1e-6) on nodes placed by the Jacobian's spectral radius,
    Newton converges in a few iterations to a solution whose J agrees with solve_bvp's to
    its tolerance, and the answer verifies as a PMP one (H constant, u(tf) = 0, the
    evaluator's J, the integration error by step doubling)."""
    pr = paper_b.problem
    nc = NecessaryConditions(pr)
    y = _states(pr, indirect_b)
    tau = place_nodes(indirect_b.t, shooting.spectral_radius(nc, y))
    assert np.all(np.diff(tau) <= shooting.MAX_SEGMENT * (1 + 1e-12))
    from scipy.interpolate import CubicSpline

    Y = CubicSpline(indirect_b.t, y, axis=0)(tau)
    sh = Shooting(pr, tau, shooting.state_scale(y))
    shot = sh.newton(Y)
    assert shot.converged and shot.iterations <= 4, shot.history
    sol = verify_shot(pr, sh, shot.Y, budget=Budget.of(None), record={}, clock=Stopwatch())
    assert sol.success, sol.message
    assert sol.verification["cost_relative_error"] < 1e-9  # the method's J and the evaluator's
    assert sol.verification["hamiltonian_relative_drift"] < 1e-7
    assert sol.cost == pytest.approx(indirect_b.cost, rel=1e-6)  # solve_bvp's tolerance


def test_the_free_horizon_newton_lands_on_a_solution_of_its_horizon(paper_b, indirect_b):
    """With the horizon free, Newton from a perturbed start ends on the curve of solutions:
    at the horizon it reports, the fixed-horizon equations hold (no iteration needed) and
    the answer verifies as a PMP one of that problem; the horizon moved little."""
    from scipy.interpolate import CubicSpline

    pr = paper_b.problem
    nc = NecessaryConditions(pr)
    y = _states(pr, indirect_b)
    tau = place_nodes(indirect_b.t, shooting.spectral_radius(nc, y))
    Y = CubicSpline(indirect_b.t, y, axis=0)(tau)
    Y[:, nc.layout.lam] *= 1.05  # costates 5 % off
    sh = Shooting(pr, tau, shooting.state_scale(y))
    shot, moved = sh.newton_free_horizon(Y)
    assert shot.converged, shot.history
    assert moved.problem.duration == pytest.approx(pr.duration, rel=0.05)
    again = moved.newton(shot.Y)
    assert again.converged and again.iterations == 0
    budget = Budget.of(None)
    sol = verify_shot(moved.problem, moved, shot.Y, budget=budget, record={}, clock=Stopwatch())
    assert sol.success, sol.message


def test_swept_states_are_the_indirect_sweep(paper_b, indirect_b):
    """The vectorised affine sweep (exponentials per step) against LSODA's sweep along the
    same path: the same Σ, p, Λ, λ to the sweep's second order on a 5 ms grid."""
    pr = paper_b.problem
    path = path_from_samples(indirect_b.t, indirect_b.p, indirect_b.u)
    t = np.linspace(pr.t0, pr.tf, 2001)
    mine = swept_states(pr, path, t)
    ref = sweep_guess(pr, path, t).T
    scale = np.abs(ref).max(axis=0) + 1e-12
    assert np.abs((mine - ref) / scale).max() < 1e-4


def test_a_start_far_off_is_not_converged_and_says_so(paper_b, indirect_b):
    """Never garbage: from a start nowhere near a solution Newton stops unconverged with its
    residual (no exception, no answer dressed up as one)."""
    pr = paper_b.problem
    tau = np.linspace(pr.t0, pr.tf, 51)
    Y = np.zeros((tau.size, NecessaryConditions(pr).layout.size))
    Y[:, 3:5] = [[5.0, 30.0]]  # p far off, Σ = 0, costates 0
    shot = Shooting(pr, tau).newton(Y, max_iterations=3)
    assert not shot.converged and shot.residual > 1e-6


@pytest.mark.slow
def test_a_long_horizon_through_its_turnpike(paper_c):
    """paper-c over 60 s by default: the loop, the short problem, the laps inserted and one
    shooting Newton (about 15 s). The answer is PMP-verified, repeats its own lap in the
    middle, and the evaluator alone (no method's numbers) sees a minimum: along a smooth
    bump added to the path J rises on both sides, its slope (J(ε) − J(−ε)) a small
    fraction of its curvature (J(ε) + J(−ε) − 2J), the cubic term's."""
    from fieldwatch.methods.auto import solve_auto
    from fieldwatch.model.judge import evaluate

    pr = paper_c.problem.replace(tf=60.0)
    sol = solve_auto(pr)
    assert sol.success, sol.message
    assert sol.diagnostics["path"] == "periodic loop -> turnpike -> multiple shooting"
    rec = sol.diagnostics["turnpike"]["shooting"]
    assert rec["long_newton_iterations"] <= 3
    assert sol.verification["hamiltonian_relative_drift"] < 1e-6
    assert sol.verification["shooting_integration_error"] < shooting.INTEGRATION_TOL
    Ts = rec["short_period"]
    mid = np.linspace(25.0, 30.0, 11)
    path = path_from_samples(sol.t, sol.p, sol.u)
    assert np.abs(path.p(mid + Ts) - path.p(mid)).max() < 1e-5
    # the evaluator's J along p + ε·bump(t) (bump: zero at both ends, two directions)
    t = sol.t
    bump = np.sin(np.pi * (t - pr.t0) / pr.duration) ** 2
    dbump = np.pi / pr.duration * np.sin(2 * np.pi * (t - pr.t0) / pr.duration)

    def J(eps, direction):
        d = eps * np.asarray(direction)
        moved = path_from_samples(t, sol.p + bump[:, None] * d, sol.u + dbump[:, None] * d)
        return evaluate(pr, moved).cost

    for direction in ([1.0, 0.0], [0.0, 1.0]):
        eps = 0.01
        up, down = J(eps, direction), J(-eps, direction)
        curvature = up + down - 2 * sol.cost
        assert curvature > 0
        assert abs(up - down) < 1e-2 * curvature  # measured: 4e-4 (the cubic term)


def test_the_short_problem_keeps_laps_for_the_loops_contraction():
    """Half the short problem's laps must shrink a deviation to LAP_DECAY: more laps for a
    loop that contracts slowly, never fewer than SHORT_LAPS."""
    from fieldwatch.methods.turnpike import LAP_DECAY, SHORT_LAPS, short_laps

    assert short_laps(3.1e-3) == SHORT_LAPS  # paper-c's loop
    assert short_laps(None) == SHORT_LAPS
    laps = short_laps(4.7e-2)  # paper-c with R = 1
    assert laps > SHORT_LAPS and 4.7e-2 ** (laps / 2) <= LAP_DECAY < 4.7e-2 ** ((laps - 1) / 2)


def test_a_turnpike_that_cannot_be_built_says_why(paper_c):
    """A horizon too short for the laps the short problem keeps: an unsuccessful Solution
    naming the reason, no trajectory, no exception (auto then takes its fallback)."""
    from types import SimpleNamespace

    from fieldwatch.methods.contract import Status
    from fieldwatch.methods.turnpike import solve_turnpike

    T = 1.87
    t = np.linspace(0.0, T, 65)
    p = np.column_stack([30 + 3 * np.cos(2 * np.pi * t / T), 15 + np.sin(2 * np.pi * t / T)])
    loop = SimpleNamespace(t=t, p=p, u=np.gradient(p, t, axis=0), diagnostics={})
    sol = solve_turnpike(paper_c.problem.replace(tf=15.0), loop)
    assert not sol.success and sol.status is Status.NOT_CONVERGED
    assert "fewer than 10 laps" in sol.message and sol.t.size == 0
