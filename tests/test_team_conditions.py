"""A team's necessary conditions (docs/model.md, "A team of m robots"): model.pmp for m robots.

Jacobians against finite differences, the Hamiltonian constant along the flow, the written-for-
any-m code against the one-robot code of (16), and (below) the indirect method for a team.
"""

import numpy as np
import pytest

from fieldwatch.app.scenario import load_scenario
from fieldwatch.model.pmp import Layout, NecessaryConditions
from fieldwatch.model.symmetric import basis_matrices, unpack

FULL_R = {
    2: [[10.0, 3.0], [3.0, 6.0]],
    3: [[10.0, 2.0, 1.0], [2.0, 8.0, 0.5], [1.0, 0.5, 12.0]],
}
STARTS = {2: [[22.0, 24.0], [38.0, 24.0]], 3: [[22.0, 24.0], [38.0, 24.0], [30.0, 10.0]]}
WEIGHTS = {2: [1.0, 2.5], 3: [1.0, 2.5, 0.7]}


def team_problem(m, full_R, kind="running"):
    """paper-b with m robots, per-robot weights and noise (diagonal or a full covariance)."""
    R = FULL_R[m] if full_R else list(np.linspace(8.0, 14.0, m))
    return load_scenario("paper-b").problem.replace(
        p0=STARTS[m], R=R, control_weight=WEIGHTS[m], cost=kind
    )


def random_state(problem, k, seed):
    rng = np.random.default_rng(seed)
    n, m = problem.n, problem.m
    S = rng.normal(size=(k, n, n))
    Sigma = S @ np.swapaxes(S, 1, 2) + np.eye(n)
    L = rng.normal(size=(k, n, n))
    Lam = L + np.swapaxes(L, 1, 2)
    P = problem.basis.centres.mean(axis=0) + 6 * rng.normal(size=(k, m, 2))
    lam = rng.normal(size=(k, m, 2))
    return Layout(n, m).stack(Sigma, P, Lam, lam)


CASES = [(m, full, kind) for m in (2, 3) for full in (False, True) for kind in ("running",
                                                                                "terminal")]


def test_team_layout():
    L = Layout(2, 3)
    assert (L.packed, L.size) == (3, 2 * 3 + 4 * 3)
    y = np.arange(L.size * 2, dtype=float).reshape(L.size, 2)
    Sigma, P, Lam, lam = L.split(y)
    assert P.shape == (2, 3, 2) and lam.shape == (2, 3, 2)
    np.testing.assert_array_equal(L.stack(Sigma, P, Lam, lam), y)
    assert Layout(2) == Layout(2, 1) and Layout(2).size == 10  # one robot: as (16)


@pytest.mark.parametrize("m,full_R,kind", CASES)
def test_team_rhs_jacobian_matches_finite_differences(m, full_R, kind):
    problem = team_problem(m, full_R, kind)
    nc = NecessaryConditions(problem)
    y = random_state(problem, 4, seed=m + 10 * full_R)
    J = nc.rhs_jacobian(None, y)
    eps = 1e-6
    J_fd = np.zeros_like(J)
    for i in range(nc.layout.size):
        e = np.zeros((nc.layout.size, 1))
        e[i] = eps
        J_fd[:, i, :] = (nc.rhs(None, y + e) - nc.rhs(None, y - e)) / (2 * eps)
    assert np.max(np.abs(J - J_fd)) <= 1e-7 * np.max(np.abs(J_fd))
    # every block is exercised: the positions' columns are not zero
    assert np.max(np.abs(J[:, nc.layout.p])) > 1e-3 * np.max(np.abs(J_fd))


@pytest.mark.parametrize("m,full_R", [(2, False), (3, True)])
def test_team_bc_jacobian_matches_finite_differences(m, full_R):
    problem = team_problem(m, full_R, "terminal")
    nc = NecessaryConditions(problem)
    ya, yb = random_state(problem, 2, seed=5).T
    Ja, Jb = nc.bc_jacobian(ya, yb)
    eps = 1e-7
    for i in range(nc.layout.size):
        e = np.zeros(nc.layout.size)
        e[i] = eps
        np.testing.assert_allclose(
            (nc.bc(ya + e, yb) - nc.bc(ya - e, yb)) / (2 * eps), Ja[:, i], atol=1e-6
        )
        np.testing.assert_allclose(
            (nc.bc(ya, yb + e) - nc.bc(ya, yb - e)) / (2 * eps), Jb[:, i], atol=1e-6
        )


def test_team_boundary_conditions_fix_every_robot():
    problem = team_problem(3, True)
    nc = NecessaryConditions(problem)
    L = nc.layout
    n = problem.n
    ya = L.stack(problem.Sigma0[None], problem.P0[None], np.zeros((1, n, n)),
                 np.ones((1, 3, 2)))[:, 0]
    yb = L.stack(5 * np.eye(n)[None], np.ones((1, 3, 2)), np.zeros((1, n, n)),
                 np.zeros((1, 3, 2)))[:, 0]
    np.testing.assert_allclose(nc.bc(ya, yb), 0.0, atol=1e-12)
    ya[L.p.start + 3] += 1.0  # robot 2's y at t0
    assert np.flatnonzero(nc.bc(ya, yb)).tolist() == [L.p.start + 3]


@pytest.mark.parametrize("m,full_R,kind", [(2, False, "running"), (3, True, "terminal")])
def test_team_hamiltonian_is_constant_along_the_flow(m, full_R, kind):
    """d𝓗/dt = ∇𝓗 · ẏ = 0 at any state: the conditions are Hamilton's equations of 𝓗."""
    problem = team_problem(m, full_R, kind)
    nc = NecessaryConditions(problem)
    y = random_state(problem, 3, seed=7)
    f = nc.rhs(None, y)
    eps = 1e-6
    along = (nc.hamiltonian(y + eps * f) - nc.hamiltonian(y - eps * f)) / (2 * eps)
    # against a direction that is not the flow, the same difference is far from zero
    g = np.roll(f, 1, axis=0)
    across = (nc.hamiltonian(y + eps * g) - nc.hamiltonian(y - eps * g)) / (2 * eps)
    scale = np.max(np.abs(across))
    assert scale > 1.0
    assert np.max(np.abs(along)) < 1e-6 * scale


def _hamiltonian_general(problem, Sigma, P, Lam, U):
    """𝓗 of docs/model.md for any controls U (m, 2), written out independently of pmp.py;
    the λ_jᵀu_j terms are left out (they are linear in the costate)."""
    H = problem.H(P)
    dSigma = (problem.A @ Sigma + Sigma @ problem.A.T
              - Sigma @ H.T @ problem.R_inv @ H @ Sigma + problem.Q)
    out = np.trace(dSigma @ Lam) + 0.5 * np.sum(problem.weights * np.sum(U**2, axis=1))
    if problem.cost == "running":
        out += np.trace(problem.M @ Sigma)
    return out


def test_team_costate_equations_are_minus_dH():
    """Λ̇ = −∂𝓗/∂Σ, λ̇_j = −∂𝓗/∂p_j, Σ̇ = ∂𝓗/∂Λ and ∂𝓗/∂u_j = 0 at u_j = −λ_j/w_j."""
    problem = team_problem(3, True)
    nc = NecessaryConditions(problem)
    L = nc.layout
    y = random_state(problem, 1, seed=3)
    Sigma, P, Lam, lam = (a[0] for a in L.split(y))
    U = nc.control(lam)
    dy = nc.rhs(None, y)[:, 0]
    eps = 1e-6

    def H(S=Sigma, Q=P, La=Lam, uu=U):
        return _hamiltonian_general(problem, S, Q, La, uu) + np.sum(lam * uu)

    B = basis_matrices(problem.n)
    dH_dSigma = np.array([(H(S=Sigma + eps * b) - H(S=Sigma - eps * b)) / (2 * eps) for b in B])
    expected = np.array([np.sum(unpack(dy[L.Lam], problem.n) * b) for b in B])
    np.testing.assert_allclose(-dH_dSigma, expected, rtol=1e-6, atol=1e-6)
    E = np.eye(6).reshape(6, 3, 2)
    dH_dp = np.array([(H(Q=P + eps * e) - H(Q=P - eps * e)) / (2 * eps) for e in E])
    # rounding: 𝓗 ~ 1e3 differenced over 2e-6 leaves ~1e-7
    np.testing.assert_allclose(-dH_dp, dy[L.lam], rtol=1e-6, atol=1e-6)
    dH_du = np.array([(H(uu=U + eps * e) - H(uu=U - eps * e)) / (2 * eps) for e in E])
    np.testing.assert_allclose(dH_du, 0.0, atol=1e-6)
    np.testing.assert_allclose(dy[L.p], -lam.ravel() / np.repeat(problem.weights, 2))
    assert nc.hamiltonian(y)[0] == pytest.approx(H(), rel=1e-12)


def test_team_code_on_one_robot_is_the_code_of_16():
    """The team's equations, written for any m, give (16)'s numbers at m = 1."""
    problem = load_scenario("paper-c").problem.replace(control_weight=1.7)
    nc = NecessaryConditions(problem)
    y = Layout(problem.n).stack(*_one_robot_state(problem))
    a, b = nc.rhs(None, y), nc.rhs_team(y)
    assert np.max(np.abs(a - b)) <= 1e-13 * np.max(np.abs(a))
    a, b = nc.rhs_jacobian(None, y), nc.rhs_jacobian_team(y)
    assert np.max(np.abs(a - b)) <= 1e-13 * np.max(np.abs(a))


def _one_robot_state(problem, k=3):
    rng = np.random.default_rng(9)
    n = problem.n
    S = rng.normal(size=(k, n, n))
    L = rng.normal(size=(k, n, n))
    p = problem.basis.centres.mean(axis=0) + 4 * rng.normal(size=(k, 2))
    return S @ np.swapaxes(S, 1, 2) + np.eye(n), p, L + np.swapaxes(L, 1, 2), rng.normal(
        size=(k, 2))


def test_two_robots_in_one_place_are_one_robot_with_the_noise_halved():
    """Information adds: robots j = 1, 2 at one spot with R_j = 2R read as one with R."""
    one = load_scenario("paper-b").problem
    two = one.replace(p0=[one.p0, one.p0], R=[2 * one.R, 2 * one.R])
    y1 = Layout(one.n).stack(*_one_robot_state(one))
    Sigma, p, Lam, lam = Layout(one.n).split(y1)
    y2 = Layout(one.n, 2).stack(Sigma, np.stack([p, p], 1), Lam, np.stack([lam, lam], 1) / 2)
    d1, d2 = NecessaryConditions(one).rhs(None, y1), NecessaryConditions(two).rhs(None, y2)
    L1, L2 = Layout(one.n), Layout(one.n, 2)
    np.testing.assert_allclose(d2[L2.Sigma], d1[L1.Sigma], rtol=1e-12)
    np.testing.assert_allclose(d2[L2.Lam], d1[L1.Lam], rtol=1e-12)
    # each robot's costate is driven by half of the one robot's (half the information each)
    np.testing.assert_allclose(d2[L2.lam].reshape(2, 2, -1), [d1[L1.lam] / 2] * 2, rtol=1e-12)


# --------------------------------------------------------------------------- the indirect method


@pytest.fixture(scope="module")
def paper_b_two():
    """paper-b with two robots, one started near each centre."""
    return load_scenario("paper-b").problem.replace(p0=[[22.0, 24.0], [38.0, 24.0]])


def _pmp_verified(sol, problem):
    v = sol.verification
    assert sol.success, sol.message
    assert v["hamiltonian_relative_drift"] <= 1e-4 and v["bvp_max_rms_residual"] <= 1e-6
    assert v["cost_relative_error"] <= 1e-6 and v["robots"] == problem.m
    assert max(v["u_tf_norm_per_robot"]) <= 1e-6 * max(v["max_speed"], 1.0)
    assert sol.p.shape == (sol.t.size, problem.m, 2) and sol.lam.shape == sol.p.shape
    # u_j = −λ_j / w_j at every sample
    np.testing.assert_allclose(sol.u, -sol.lam / problem.weights[:, None], rtol=0, atol=1e-12)


def test_auto_polishes_two_robots_on_paper_b(paper_b_two):
    from fieldwatch.methods.auto import solve_auto

    sol = solve_auto(paper_b_two)
    _pmp_verified(sol, paper_b_two)
    assert sol.method == "auto" and sol.diagnostics["path"].startswith("gradient -> indirect")
    J_gradient = sol.diagnostics["gradient"]["cost"]
    assert sol.cost <= J_gradient * (1 + 1e-6)  # measured: 5103.676848 -> 5103.676843
    assert sol.cost == pytest.approx(5103.676843, rel=1e-8)
    np.testing.assert_allclose(sol.p[-1], [[20, 25], [40, 25]], atol=0.02)  # measured 0.005


def test_mirror_symmetric_robots_give_a_mirror_symmetric_polished_solution():
    """paper-b is symmetric about x = 30: robots at (25, 25) and (35, 25) mirror each other,
    and so does the polished solution (to solve_bvp's tolerance; the gradient answer is
    symmetric to 1.8e-4 only, its descent's)."""
    import fieldwatch as fw

    pr = load_scenario("paper-b").problem.replace(tf=4.0, p0=[[25.0, 25.0], [35.0, 25.0]])
    sol = fw.methods.solve(pr, "auto")
    _pmp_verified(sol, pr)
    assert sol.diagnostics["path"].startswith("gradient -> indirect")
    mirror = sol.p[:, ::-1].copy()
    mirror[..., 0] = 60.0 - mirror[..., 0]
    assert np.max(np.abs(sol.p - mirror)) < 1e-7 * pr.domain.size  # measured 6.6e-10
    assert np.max(np.abs(sol.p[:, 0, 0] - 25.0)) > 4.0  # they do move (towards the centres)


def test_indirect_solves_a_team_of_three_from_its_own_candidates():
    """Three robots, a full R and a weight each: every candidate of the team verifies."""
    import fieldwatch as fw

    pr = load_scenario("paper-b").problem.replace(
        tf=5.0, p0=STARTS[3], R=FULL_R[3], control_weight=WEIGHTS[3]
    )
    sol = fw.methods.solve(pr, "indirect")
    _pmp_verified(sol, pr)
    records = sol.diagnostics["candidates"]
    assert records[0]["start"] == "every robot stays at its p0" and len(records) >= 2
    # the re-costed J of each verified candidate is at least the chosen one's
    costs = [r["cost"] for r in records if r["outcome"] == "verified"]
    assert min(costs) == pytest.approx(sol.cost, rel=1e-12)


def test_polish_of_a_team_keeps_the_costates_when_given(paper_b_two):
    """A solution with its costates polishes from them (the first candidate) at once."""
    from fieldwatch.methods.indirect import polish

    first = polish(paper_b_two.replace(tf=3.0), _gradient(paper_b_two.replace(tf=3.0)))
    again = polish(paper_b_two.replace(tf=3.0), first)
    assert again.success and again.diagnostics["chosen"] == "its states and costates"
    assert again.cost == pytest.approx(first.cost, rel=1e-9)


def _gradient(problem):
    from fieldwatch.methods.gradient import solve_gradient

    return solve_gradient(problem)


@pytest.mark.parametrize(
    "changes", [{"min_separation": 2.0}, {"u_max": [3.0, 4.0]}, {"stay_in_domain": True}]
)
def test_indirect_refuses_a_constrained_team(paper_b_two, changes):
    from fieldwatch.errors import InputError
    from fieldwatch.methods.indirect import solve_indirect

    with pytest.raises(InputError, match="separation is a state constraint") as info:
        solve_indirect(paper_b_two.replace(**changes))
    assert info.value.param == "method"


def test_methods_that_take_teams_list_the_indirect_and_direct(paper_b_two):
    import fieldwatch as fw
    from fieldwatch.errors import InputError

    with pytest.raises(InputError, match="take it: auto, gradient, direct, indirect") as info:
        fw.methods.solve(paper_b_two, "periodic")
    assert info.value.param == "p0"


# --------------------------------------------------------------------------- the direct method


@pytest.fixture(scope="module")
def paper_a_two():
    """paper-a (one basis) with two robots that both want it."""
    return load_scenario("paper-a").problem.replace(tf=4.0, p0=[[14.0, 20.0], [26.0, 20.0]])


def test_direct_team_agrees_with_the_indirect(paper_a_two):
    """The same model transcribed: the collocation NLP's answer is the BVP's to 1e-9."""
    from fieldwatch.methods.direct import solve_direct
    from fieldwatch.methods.indirect import solve_indirect

    direct = solve_direct(paper_a_two, starts=["stay"])
    assert direct.success, direct.message
    assert direct.p.shape == (direct.t.size, 2, 2) and direct.lam.shape == direct.p.shape
    indirect = solve_indirect(paper_a_two)
    assert indirect.success, indirect.message
    assert direct.cost == pytest.approx(indirect.cost, rel=1e-9)  # measured 1.3e-12
    # the multipliers are the team's costates: u_j = −λ_j / w_j, 𝓗 constant
    assert direct.verification["costate_u_residual"] < 1e-4  # measured 9e-6
    assert direct.verification["hamiltonian_drift"] < 1e-4  # measured 8e-6
    np.testing.assert_allclose(direct.p[-1], indirect.p[-1], atol=1e-4)


def test_direct_team_holds_the_separation_on_the_path(paper_a_two):
    """Both robots want the one basis; held 6 apart at the nodes with the margin 1.001,
    they keep 6 between the nodes too (checked at 16 points per step)."""
    import fieldwatch as fw

    free = fw.methods.solve(paper_a_two, "direct")
    held = fw.methods.solve(paper_a_two.replace(min_separation=6.0), "direct")
    assert free.success and held.success, (free.message, held.message)
    assert held.verification["least_separation"] >= 6.0  # measured 6.0059
    assert held.cost > free.cost  # measured 1043.50997 against 1030.05808


def test_direct_team_per_robot_speed_limits_and_full_noise():
    from fieldwatch.methods.direct import solve_direct

    pr = load_scenario("paper-b").problem.replace(
        tf=3.0, p0=STARTS[2], u_max=[1.0, 2.0], R=FULL_R[2], control_weight=[1.0, 2.0]
    )
    sol = solve_direct(pr)
    assert sol.success, sol.message
    top = np.linalg.norm(sol.u, axis=-1).max(axis=0)
    assert top[0] <= 1.0 * (1 + 1e-6) and top[1] <= 2.0 * (1 + 1e-6) and top[1] > 1.5
    # measured 1527.376743; the gradient method (first-order verified): 1527.376969
    assert sol.cost == pytest.approx(1527.37674, rel=1e-6)
