"""The necessary conditions (16): Jacobians vs finite differences, Hamiltonian derivatives."""

import numpy as np
import pytest

from fieldwatch.app.scenario import load_scenario
from fieldwatch.model.pmp import Layout, NecessaryConditions
from fieldwatch.model.symmetric import basis_matrices, pack, unpack


def random_state(problem, k, seed):
    rng = np.random.default_rng(seed)
    n = problem.n
    S = rng.normal(size=(k, n, n))
    Sigma = S @ np.swapaxes(S, 1, 2) + np.eye(n)
    L = rng.normal(size=(k, n, n))
    Lam = L + np.swapaxes(L, 1, 2)
    p = problem.basis.centres.mean(axis=0) + 4 * rng.normal(size=(k, 2))
    lam = rng.normal(size=(k, 2))
    return Layout(n).stack(Sigma, p, Lam, lam)


CASES = [
    (name, kind, w)
    for name in ("paper-a", "paper-b", "paper-c")
    for kind in ("running", "terminal")
    for w in (1.0, 2.5)
]


@pytest.mark.parametrize("name,kind,w", CASES)
def test_rhs_jacobian_matches_finite_differences(name, kind, w):
    problem = load_scenario(name).problem.replace(cost=kind, control_weight=w)
    nc = NecessaryConditions(problem)
    y = random_state(problem, 5, seed=1)
    J = nc.rhs_jacobian(None, y)
    eps = 1e-6
    J_fd = np.zeros_like(J)
    for i in range(nc.layout.size):
        e = np.zeros((nc.layout.size, 1))
        e[i] = eps
        J_fd[:, i, :] = (nc.rhs(None, y + e) - nc.rhs(None, y - e)) / (2 * eps)
    assert np.max(np.abs(J - J_fd)) <= 1e-7 * np.max(np.abs(J_fd))


@pytest.mark.parametrize("name", ["paper-a", "paper-c"])
def test_bc_jacobian_matches_finite_differences(name):
    problem = load_scenario(name).problem.replace(cost="terminal")
    nc = NecessaryConditions(problem)
    ya, yb = random_state(problem, 2, seed=2).T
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


def _hamiltonian_general(problem, Sigma, p, Lam, lam, u):
    """H of eq. (8) for any u, written out independently of pmp.py."""
    C = problem.basis.C(p)
    dSigma = (
        problem.A @ Sigma
        + Sigma @ problem.A.T
        - np.outer(Sigma @ C, C @ Sigma) / problem.R
        + problem.Q
    )
    H = np.trace(dSigma @ Lam) + lam @ u + 0.5 * problem.control_weight * u @ u
    if problem.cost == "running":
        H += np.trace(problem.M @ Sigma)
    return H


@pytest.mark.parametrize("kind", ["running", "terminal"])
def test_costate_equations_are_minus_dH(kind):
    """Λ̇ = −∂H/∂Σ, λ̇ = −∂H/∂p, Σ̇ = ∂H/∂Λ and ∂H/∂u = 0 at u = −λ/w_u."""
    problem = load_scenario("paper-b").problem.replace(cost=kind, control_weight=1.7)
    nc = NecessaryConditions(problem)
    L = nc.layout
    y = random_state(problem, 1, seed=3)
    Sigma, p, Lam, lam = (a[0] for a in L.split(y))
    u = nc.control(lam)
    dy = nc.rhs(None, y)[:, 0]
    eps = 1e-6

    def H(S=Sigma, q=p, La=Lam, uu=u):
        return _hamiltonian_general(problem, S, q, La, lam, uu)

    B = basis_matrices(problem.n)
    # gradient w.r.t. symmetric Σ in packed coordinates: dH/ds_l = tr(∂H/∂Σ · B_l)
    dH_dSigma = np.array([(H(S=Sigma + eps * b) - H(S=Sigma - eps * b)) / (2 * eps) for b in B])
    expected = np.array([np.sum(unpack(dy[L.Lam], problem.n) * b) for b in B])
    np.testing.assert_allclose(-dH_dSigma, expected, rtol=1e-6, atol=1e-6)
    dH_dp = np.array([(H(q=p + eps * e) - H(q=p - eps * e)) / (2 * eps) for e in np.eye(2)])
    np.testing.assert_allclose(-dH_dp, dy[L.lam], rtol=1e-6, atol=1e-8)
    dH_dLam = np.array([(H(La=Lam + eps * b) - H(La=Lam - eps * b)) / (2 * eps) for b in B])
    np.testing.assert_allclose(
        dH_dLam, [np.sum(unpack(dy[L.Sigma], problem.n) * b) for b in B], rtol=1e-6, atol=1e-6
    )
    dH_du = np.array([(H(uu=u + eps * e) - H(uu=u - eps * e)) / (2 * eps) for e in np.eye(2)])
    np.testing.assert_allclose(dH_du, 0.0, atol=1e-6)
    # and the vectorised Hamiltonian agrees with the written-out one
    assert nc.hamiltonian(y)[0] == pytest.approx(H(), rel=1e-12)


def test_boundary_conditions_running_and_terminal():
    for kind, Lf in (("running", 0.0), ("terminal", None)):
        problem = load_scenario("paper-b").problem.replace(cost=kind)
        nc = NecessaryConditions(problem)
        L = nc.layout
        ya = L.stack(problem.Sigma0[None], problem.p0[None], np.zeros((1, 2, 2)), np.ones((1, 2)))[
            :, 0
        ]
        Lam_f = np.zeros((2, 2)) if Lf is not None else problem.M
        yb = L.stack(5 * np.eye(2)[None], np.ones((1, 2)), Lam_f[None], np.zeros((1, 2)))[:, 0]
        np.testing.assert_allclose(nc.bc(ya, yb), 0.0, atol=1e-12)
        assert pack(nc.Lam_final()).shape == (3,)
