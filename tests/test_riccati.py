"""The Riccati evaluator against closed forms, the CARE, and an independent integrator."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm, solve_continuous_are, solve_continuous_lyapunov

from fieldwatch.errors import InputError, NonFiniteError
from fieldwatch.model.field import Domain, RBFBasis
from fieldwatch.model.judge import evaluate
from fieldwatch.model.problem import Problem
from fieldwatch.model.riccati import riccati_jacobian, riccati_rhs
from fieldwatch.model.symmetric import pack, packed_size, unpack
from fieldwatch.model.trajectory import path_from_callables, path_from_samples


def _still(problem, p=None):
    """The robot held at p (default p0) for the whole horizon."""
    p = problem.p0 if p is None else np.asarray(p, dtype=float)
    return path_from_samples([problem.t0, problem.tf], [p, p])


def _line(problem, p1):
    """Straight line from p0 to p1 at constant velocity over the horizon."""
    return path_from_samples([problem.t0, problem.tf], [problem.p0, p1])


def _rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


# ------------------------------------------------------------------ right-hand side, Jacobian


def test_riccati_rhs_matches_explicit_formula():
    rng = np.random.default_rng(7)
    n = 3
    A = rng.normal(size=(n, n))  # not symmetric: catches A vs Aᵀ
    L = rng.normal(size=(4, n, n))
    Sigma = L @ np.swapaxes(L, -1, -2)
    C = rng.normal(size=(4, n))
    Q = np.eye(n) * 2.0
    R = 0.7
    out = riccati_rhs(Sigma, C, A, Q, R)
    assert out.shape == (4, n, n)
    for k in range(4):
        S, c = Sigma[k], C[k][None, :]
        ref = A @ S + S @ A.T - S @ c.T @ c @ S / R + Q
        np.testing.assert_allclose(out[k], ref, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_riccati_jacobian_matches_central_differences(n):
    rng = np.random.default_rng(8 + n)
    A = rng.normal(size=(n, n))
    L = rng.normal(size=(n, n))
    Sigma = L @ L.T + np.eye(n)
    C = rng.normal(size=n)
    Q, R = np.eye(n), 2.0
    m = packed_size(n)
    J = riccati_jacobian(Sigma, C, A, R)
    assert J.shape == (m, m)
    s0 = pack(Sigma)
    h = 1e-6
    fd = np.empty((m, m))
    for k in range(m):
        e = np.zeros(m)
        e[k] = h
        fp = pack(riccati_rhs(unpack(s0 + e, n), C, A, Q, R))
        fm = pack(riccati_rhs(unpack(s0 - e, n), C, A, Q, R))
        fd[:, k] = (fp - fm) / (2 * h)
    assert _rel(J, fd) < 1e-8


# ------------------------------------------------------------------ robot held still, n = 1


def _scalar_closed_form(a, q, beta, S0, t):
    """Σ(t) and ∫_0^t Σ for Σ̇ = 2aΣ − βΣ² + q, Σ(0) = S0, via the two roots.

    Σ̇ = −β (Σ − r1)(Σ − r2) with r1 > 0 > r2 the roots of −βΣ² + 2aΣ + q, so
    (Σ − r1)/(Σ − r2) = k e^{−λt}, k = (S0 − r1)/(S0 − r2), λ = β (r1 − r2) = 2s,
    s = √(a² + βq). Written without cancellation for tiny β.
    """
    s = np.sqrt(a * a + beta * q)
    r1 = -q / (a - s)  # = (a + s)/β without cancelling
    lam = 2 * s
    k_over_beta = (S0 - r1) / (beta * S0 - a + s)  # k / β
    k = beta * k_over_beta
    z = k * np.exp(-lam * t)
    Sigma = r1 + 2 * s * k_over_beta * np.exp(-lam * t) / (1 - z)
    # ∫_0^t Σ = r1 t + (1/β) ln((1 − k e^{−λt}) / (1 − k))
    integral = r1 * t + np.log1p(k * (1 - np.exp(-lam * t)) / (1 - k)) / beta
    return Sigma, integral


@pytest.mark.parametrize(
    ("p", "Sigma0", "K", "t0"),
    [
        ((20.0, 24.0), 3.0, 1.0, 0.0),  # near the centre
        ((20.0, 24.0), 50.0, 4.0, 0.0),  # Σ0 above the stationary value, strong sensor
        ((0.0, 0.0), 3.0, 1.0, 0.0),  # the paper's p0: almost no information
        ((12.0, 30.0), 0.2, 2.0, 2.5),  # Σ0 below the stationary value, shifted horizon
    ],
)
def test_still_robot_scalar_closed_form(paper_a, p, Sigma0, K, t0):
    pr = paper_a.problem
    pr = pr.replace(
        basis=RBFBasis(pr.basis.centres, sigma=pr.basis.sigma, K=K),
        p0=p,
        Sigma0=Sigma0,
        t0=t0,
        tf=t0 + 10.0,
    )
    t_eval = np.linspace(pr.t0, pr.tf, 41)
    ev = evaluate(pr, _still(pr), t_eval=t_eval)
    a, q = float(pr.A[0, 0]), float(pr.Q[0, 0])
    c = float(pr.C(pr.p0)[0])
    beta = c * c / pr.R
    Sigma, integral = _scalar_closed_form(a, q, beta, Sigma0, t_eval - t0)
    assert ev.Sigma.shape == (41, 1, 1)
    err = np.max(np.abs(ev.Sigma[:, 0, 0] / Sigma - 1))
    assert err <= 1e-8, f"max relative error of Σ(t): {err:.3g}"
    M = float(pr.M[0, 0])
    assert ev.estimation_cost == pytest.approx(M * integral[-1], rel=1e-8)
    assert ev.control_cost == 0.0 and ev.terminal_cost == 0.0
    assert ev.cost == ev.estimation_cost
    np.testing.assert_allclose(ev.trace_MSigma, M * ev.Sigma[:, 0, 0], rtol=1e-14)


# ------------------------------------------------------------------ robot held still: the CARE


def _care(problem, p):
    """Stationary Σ: AΣ + ΣAᵀ − ΣCᵀR⁻¹CΣ + Q = 0, i.e. scipy's CARE with a = Aᵀ, b = Cᵀ."""
    C = problem.C(p)[None, :]
    return solve_continuous_are(problem.A.T, C.T, problem.Q, np.array([[problem.R]]))


def test_still_robot_long_horizon_reaches_the_care_paper_c(paper_c):
    pr = paper_c.problem.replace(p0=(30.0, 18.0), tf=30.0)
    ev = evaluate(pr, _still(pr), t_eval=[0.0, 15.0, 30.0])
    ref = _care(pr, pr.p0)
    err = np.linalg.norm(ev.Sigma[-1] - ref) / np.linalg.norm(ref)
    assert err <= 1e-8, f"relative error of Σ(tf) vs CARE: {err:.3g}"
    assert ev.min_eig_Sigma > 0


def test_still_robot_reaches_the_care_with_a_nonsymmetric_A():
    """A non-symmetric A tells AΣ + ΣAᵀ from AᵀΣ + ΣA."""
    A = np.array([[-1.0, 0.8, 0.0], [-0.3, -0.5, 0.2], [0.1, 0.0, -0.7]])
    assert np.all(np.linalg.eigvals(A).real < 0)
    pr = Problem(
        domain=Domain(x=(0, 30), y=(0, 30)),
        basis=RBFBasis([[10.0, 10.0], [20.0, 12.0], [15.0, 20.0]], sigma=5.0, K=2.0),
        A=A,
        Q=[[2.0, 0.3, 0.0], [0.3, 1.0, 0.1], [0.0, 0.1, 1.5]],
        R=0.5,
        Sigma0=1.0,
        p0=(14.0, 13.0),
        tf=40.0,
    )
    ev = evaluate(pr, _still(pr), t_eval=[0.0, 40.0])
    ref = _care(pr, pr.p0)
    wrong = solve_continuous_are(pr.A, pr.C(pr.p0)[:, None], pr.Q, np.array([[pr.R]]))
    assert np.linalg.norm(ref - wrong) > 1e-2 * np.linalg.norm(ref)  # the test can tell
    err = np.linalg.norm(ev.Sigma[-1] - ref) / np.linalg.norm(ref)
    assert err <= 1e-8, f"relative error of Σ(tf) vs CARE: {err:.3g}"


# ------------------------------------------------------------------ moving robot, no information


def _blind_problem(**changes):
    """A tiny K: the sensor sees (almost) nothing, Σ follows the Lyapunov equation."""
    kw = dict(
        domain=Domain(x=(10.0, 50.0), y=(0.0, 35.0)),
        basis=RBFBasis([[20.0, 25.0], [40.0, 25.0]], sigma=6.0, K=1e-6),
        A=[[-1.0, 0.8], [-0.3, -0.5]],
        Q=[[5.0, 1.0], [1.0, 2.0]],
        R=10.0,
        Sigma0=[[3.0, -0.5], [-0.5, 1.0]],
        p0=(12.0, 3.0),
        tf=3.0,
    )
    kw.update(changes)
    return Problem(**kw)


def _lyapunov_closed_form(pr, T):
    """Σ(T) and ∫_0^T Σ for Σ̇ = AΣ + ΣAᵀ + Q.

    Σ(t) = Σ∞ + e^{At} D e^{Aᵀt}, D = Σ0 − Σ∞, AΣ∞ + Σ∞Aᵀ = −Q; and
    Y = ∫_0^T e^{At} D e^{Aᵀt} dt solves AY + YAᵀ = e^{AT} D e^{AᵀT} − D.
    """
    A = pr.A
    S_inf = solve_continuous_lyapunov(A, -pr.Q)
    D = pr.Sigma0 - S_inf
    E = expm(A * T)
    Y = solve_continuous_lyapunov(A, E @ D @ E.T - D)
    return S_inf + E @ D @ E.T, S_inf * T + Y


def test_straight_line_cost_is_hand_computable():
    pr = _blind_problem()
    p1 = np.array([45.0, 30.0])
    ev = evaluate(pr, _line(pr, p1))
    T = pr.duration
    v = (p1 - pr.p0) / T
    assert ev.control_cost == pytest.approx(0.5 * (v @ v) * T, rel=1e-14)
    S_T, S_int = _lyapunov_closed_form(pr, T)
    est = float(np.trace(pr.M @ S_int))
    assert ev.estimation_cost == pytest.approx(est, rel=1e-8)
    assert ev.cost == pytest.approx(0.5 * (v @ v) * T + est, rel=1e-8)
    assert _rel(ev.Sigma[-1], S_T) < 1e-8
    np.testing.assert_allclose(ev.u, np.broadcast_to(v, ev.u.shape), rtol=1e-13)


def test_terminal_cost_and_weights():
    p1 = np.array([45.0, 30.0])
    base = _blind_problem()
    T = base.duration
    v = (p1 - base.p0) / T
    S_T, S_int = _lyapunov_closed_form(base, T)
    trMS_T = float(np.trace(base.gram @ S_T))

    pr = base.replace(cost="terminal")
    ev = evaluate(pr, _line(pr, p1))
    assert ev.estimation_cost == 0.0
    assert ev.terminal_cost == pytest.approx(trMS_T, rel=1e-8)
    assert ev.cost == ev.control_cost + ev.terminal_cost
    assert ev.trace_MSigma[-1] == pytest.approx(ev.terminal_cost, rel=1e-13)

    pr = base.replace(cost="terminal", control_weight=2.5, estimation_weight=1 / 900)
    ev = evaluate(pr, _line(pr, p1))
    assert ev.control_cost == pytest.approx(2.5 * 0.5 * (v @ v) * T, rel=1e-14)
    assert ev.terminal_cost == pytest.approx(trMS_T / 900, rel=1e-8)

    pr = base.replace(control_weight=0.1, estimation_weight=3.0)
    ev = evaluate(pr, _line(pr, p1))
    assert ev.control_cost == pytest.approx(0.1 * 0.5 * (v @ v) * T, rel=1e-14)
    assert ev.estimation_cost == pytest.approx(3.0 * np.trace(base.gram @ S_int), rel=1e-8)
    assert ev.terminal_cost == 0.0
    assert set(ev.parts()) == {"cost", "control_cost", "estimation_cost", "terminal_cost"}


# ------------------------------------------------------------------ moving robot, second method


def test_moving_robot_matches_an_independent_integrator(paper_b):
    """Full-matrix Riccati with DOP853 and the path written by hand, no fieldwatch code."""
    pr = paper_b.problem.replace(tf=4.0)
    p1 = np.array([42.0, 20.0])
    T = pr.duration
    v = (p1 - pr.p0) / T
    centres, s, K = pr.basis.centres, pr.basis.sigma, pr.basis.K
    A, Q, R, M = (np.asarray(x) for x in (pr.A, pr.Q, pr.R, pr.M))
    n = pr.n

    def rhs(t, y):
        S = y[:-1].reshape(n, n)
        p = pr.p0 + v * t
        c = K * np.exp(-np.sum((p - centres) ** 2, axis=1) / (2 * s * s))
        Sc = S @ c
        dS = A @ S + S @ A.T - np.outer(Sc, Sc) / R + Q
        return np.append(dS.reshape(-1), np.trace(M @ S))

    y0 = np.append(pr.Sigma0.reshape(-1), 0.0)
    t_eval = np.linspace(0, T, 9)
    ref = solve_ivp(rhs, (0, T), y0, method="DOP853", rtol=1e-13, atol=1e-13, t_eval=t_eval)
    ev = evaluate(pr, _line(pr, p1), t_eval=t_eval)
    assert _rel(ev.Sigma, ref.y[:-1].T.reshape(-1, n, n)) < 1e-9
    assert ev.estimation_cost == pytest.approx(ref.y[-1, -1], rel=1e-9)
    assert ev.control_cost == pytest.approx(0.5 * (v @ v) * T, rel=1e-14)


def test_default_and_tight_tolerances_agree_on_a_curved_path(paper_c):
    """The paper's ellipse guess on case C, horizon shortened to stay fast."""
    pr = paper_c.problem.replace(tf=1.0)
    ellipse = paper_c.guess.p
    path = path_from_callables(ellipse, ellipse.velocity, pr.t0, pr.tf, knots=101)
    ev = evaluate(pr, path)
    tight = evaluate(pr, path, rtol=1e-13)
    for key, value in ev.parts().items():
        ref = tight.parts()[key]
        assert value == pytest.approx(ref, rel=1e-8, abs=1e-12), key
    assert _rel(ev.Sigma, tight.Sigma) < 1e-8
    assert ev.control_cost > 0 and ev.estimation_cost > 0


# ------------------------------------------------------------------ outputs and bad input


def test_outputs(paper_b):
    pr = paper_b.problem.replace(tf=2.0)
    t = np.linspace(0, 2.0, 7)
    p = pr.p0 + np.outer(t, [3.0, -1.0])
    ev = evaluate(pr, t, p)  # samples instead of a Trajectory
    ev2 = evaluate(pr, path_from_samples(t, p))
    assert ev.cost == ev2.cost
    np.testing.assert_array_equal(ev.t, t)
    assert ev.p.shape == (7, 2) and ev.u.shape == (7, 2) and ev.Sigma.shape == (7, 2, 2)
    np.testing.assert_allclose(ev.p, p, atol=1e-12)
    np.testing.assert_array_equal(ev.Sigma, np.swapaxes(ev.Sigma, 1, 2))
    np.testing.assert_allclose(ev.Sigma[0], pr.Sigma0, rtol=1e-15)
    np.testing.assert_allclose(ev.trace_MSigma, np.einsum("ij,kji->k", pr.M, ev.Sigma), rtol=1e-12)
    assert ev.min_eig_Sigma == pytest.approx(np.min(np.linalg.eigvalsh(ev.Sigma)), rel=0.5)
    assert ev.nfev > 0
    # output times that stop short of tf: the cost still covers the whole horizon
    short = evaluate(pr, t, p, t_eval=[0.0, 0.5, 1.0])
    np.testing.assert_array_equal(short.t, [0.0, 0.5, 1.0])
    assert short.cost == pytest.approx(ev.cost, rel=1e-10)


def test_bad_trajectories(paper_a):
    pr = paper_a.problem
    with pytest.raises(
        InputError,
        match=r"^trajectory must span the horizon \[t0, tf\] = \[0\.0, 10\.0\]; "
        r"it spans \[0\.0, 5\.0\]",
    ):
        evaluate(pr, path_from_samples([0.0, 5.0], [[0.0, 0.0], [1.0, 1.0]]))
    with pytest.raises(InputError, match=r"it spans \[1\.0, 10\.0\]"):
        evaluate(pr, path_from_samples([1.0, 10.0], [[0.0, 0.0], [1.0, 1.0]]))
    with pytest.raises(
        InputError,
        match=r"^trajectory must start at p0 = \[0\.0, 0\.0\]; it starts at \[1\.0, 2\.0\]",
    ):
        evaluate(pr, path_from_samples([0.0, 10.0], [[1.0, 2.0], [1.0, 1.0]]))
    with pytest.raises(TypeError, match="not both"):
        evaluate(pr, _still(pr), p=[[0, 0], [0, 0]])
    # within start_tol of p0 is accepted
    evaluate(pr, path_from_samples([0.0, 10.0], [[1e-6, 0.0], [1.0, 1.0]]), t_eval=[0.0])


# ------------------------------------------------------------------ issue 11: bad options, overflow


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(rtol=float("nan")), r"^rtol must be finite; got nan"),
        (dict(rtol=0.0), r"^rtol must be > 0"),
        (dict(rtol="1e-6"), r"^rtol must be a number"),
        (dict(atol=-1.0), r"^atol must be > 0"),
        (dict(start_tol=float("inf")), r"^start_tol must be finite"),
        (dict(t_eval=[0.0, 2.0, 1.0]), r"^t_eval must be strictly increasing; t_eval\[1\] = 2\.0"),
        (dict(t_eval=[0.0, 1.0, 1.0]), r"^t_eval must be strictly increasing"),
        (dict(t_eval=[[0.0, 1.0]]), None),  # any shape flattens
        (dict(t_eval=[0.0, 11.0]), r"^t_eval must lie in the horizon \[t0, tf\] = \[0\.0, 10\.0\]"),
        (dict(t_eval=[0.0, float("nan")]), r"^t_eval must be finite"),
    ],
)
def test_bad_options_are_input_errors_naming_the_parameter(paper_a, kwargs, match):
    """Issue 11: NaN rtol and an unsorted t_eval gave raw SciPy errors."""
    pr = paper_a.problem
    if match is None:
        assert evaluate(pr, _still(pr), **kwargs).t.tolist() == [0.0, 1.0]
        return
    with pytest.raises(InputError, match=match):
        evaluate(pr, _still(pr), **kwargs)


def test_knots_just_outside_the_horizon_are_clipped_and_merged(paper_b):
    """Issue 11: two knots within 1e-6 outside [t0, tf] clipped to duplicates, then SciPy failed."""
    pr = paper_b.problem
    inner = np.linspace(0.1, pr.tf - 0.1, 19)
    t = np.concatenate([[-2e-6, -1e-6], inner, [pr.tf + 1e-6, pr.tf + 2e-6]])
    ev = evaluate(pr, t, np.tile(pr.p0, (t.size, 1)))
    ref = evaluate(pr, _still(pr), t_eval=np.concatenate([[0.0], inner, [pr.tf]]))
    np.testing.assert_array_equal(ev.t, ref.t)
    assert ev.cost == pytest.approx(ref.cost, rel=1e-9)


def test_an_overflowing_cost_is_a_non_finite_error(paper_b):
    """Issue 11: a trajectory reaching x = 1e200 gave J = inf."""
    pr = paper_b.problem
    t = np.linspace(pr.t0, pr.tf, 21)
    p = np.tile(pr.p0, (21, 1))
    p[10, 0] = 1e200  # beyond the model's range: refused
    with pytest.raises(InputError, match=r"^p is too large: entries up to 1e\+100"):
        evaluate(pr, t, p)
    p[10, 0] = 1e99  # J ~ 1e199: large but a correct, finite answer
    assert 1e195 < evaluate(pr, t, p).cost < 1e203
    fast = path_from_callables(
        lambda s: np.tile(pr.p0, (len(s), 1)), lambda s: np.full((len(s), 2), 1e200), pr.t0, pr.tf
    )  # a Trajectory whose u is not its ṗ: ∫ ½‖u‖² overflows
    with pytest.raises(NonFiniteError, match="control energy .* overflows"):
        evaluate(pr, fast)
    assert issubclass(NonFiniteError, RuntimeError)  # the CLI's exit 1
