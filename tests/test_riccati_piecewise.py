"""The piecewise evaluator (model.riccati_piecewise) against Radau, closed forms and itself.

The judge's two integrators must agree: ``evaluate(..., integrator="piecewise")`` with
``integrator="radau"`` at a tight tolerance, to 1e-10 relative in J, on the paper cases'
answers, a paper-c-like loop, a team, kinked and stiff paths; Σ stays symmetric positive
definite. The building blocks (Magnus step, exponential, Hermite rule) are checked
against their definitions.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm, solve_continuous_are

import fieldwatch
from fieldwatch.app.scenario import load_scenario
from fieldwatch.budget import OutOfTimeError
from fieldwatch.errors import InputError
from fieldwatch.model import riccati_piecewise as rp
from fieldwatch.model.field import RBFBasis
from fieldwatch.model.judge import choose_integrator, evaluate
from fieldwatch.model.trajectory import path_from_callables, path_from_samples

AGREE = 1e-10  # the brief: agree with Radau to 1e-10 relative in J


def _both(problem, path, **kwargs):
    """The piecewise evaluation (default rtol) and Radau's at rtol 1e-12."""
    pw = evaluate(problem, path, integrator="piecewise", **kwargs)
    ref = evaluate(problem, path, integrator="radau", rtol=1e-12, **kwargs)
    return pw, ref


def _rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


def _check_spd(ev):
    assert ev.min_eig_Sigma > 0
    assert np.array_equal(ev.Sigma, np.swapaxes(ev.Sigma, -1, -2))
    assert np.all(np.linalg.eigvalsh(ev.Sigma)[:, 0] > 0)


def _loop(problem, tf, dt=0.01, period=1.5, radius=9.0):
    """A loop through the sensors like paper-c's answer, sampled every dt with exact u."""
    t = np.arange(0.0, tf + dt / 2, dt)
    centre = problem.p0 + np.array([0.0, radius])
    w = 2 * np.pi / period
    p = centre + radius * np.stack([np.sin(w * t), -np.cos(w * t)], axis=-1)
    u = radius * w * np.stack([np.cos(w * t), np.sin(w * t)], axis=-1)
    return path_from_samples(t, p, u)


# ------------------------------------------------------------------ the paper cases' answers


@pytest.fixture(scope="module", params=["paper-a", "paper-b"])
def answer(request):
    """The default solve's answer of a paper case (about 6 s each)."""
    sol = fieldwatch.solve(request.param)
    problem = load_scenario(request.param).problem
    return problem, path_from_samples(sol.t, sol.p, sol.u)


def test_the_paper_answers_agree_with_radau(answer):
    problem, path = answer
    pw, ref = _both(problem, path)
    assert pw.integrator == "piecewise" and ref.integrator == "radau"
    assert abs(pw.cost - ref.cost) <= AGREE * ref.cost
    assert _rel(pw.Sigma, ref.Sigma) < 1e-9
    assert pw.estimation_cost == pytest.approx(ref.estimation_cost, rel=AGREE)
    assert pw.control_cost == ref.control_cost
    assert 0 <= pw.error_estimate < 1e-10
    _check_spd(pw)
    # what evaluate picks by itself for a solver's answer (hundreds of knots, n <= 3)
    assert evaluate(problem, path).integrator == "piecewise"


def test_a_paper_c_like_loop_agrees_with_radau(paper_c):
    """Paper-c's sensors (K = 30: stiff), a loop sampled every 0.01 s, over 2 s."""
    problem = paper_c.problem.replace(tf=2.0)
    path = _loop(problem, 2.0)
    pw, ref = _both(problem, path)
    assert abs(pw.cost - ref.cost) <= AGREE * ref.cost
    assert _rel(pw.Sigma, ref.Sigma) < 1e-9
    assert abs(pw.cost - ref.cost) / ref.cost <= pw.error_estimate < 1e-10
    _check_spd(pw)


def test_radau_stays_reachable_and_auto_picks_by_size(paper_b):
    problem = paper_b.problem.replace(tf=2.0)
    path = _loop(problem, 2.0, dt=0.02)
    radau = evaluate(problem, path, integrator="radau", rtol=1e-9)
    assert radau.integrator == "radau" and np.isnan(radau.error_estimate)
    assert evaluate(problem, path).integrator == "piecewise"
    few = path_from_samples([problem.t0, problem.tf], [problem.p0, problem.p0 + 5.0])
    assert evaluate(problem, few).integrator == "piecewise"  # one knot interval
    g = (np.arange(6) + 0.5) * 50 / 6
    big = problem.replace(  # n = 36
        basis=RBFBasis(centres=[(x, y) for y in g for x in g], sigma=8.0, K=1.0),
        A=-np.eye(36),
        Q=5.0,
        Sigma0=3.0,
    )
    assert choose_integrator(big) == "scalable" and choose_integrator(problem) == "piecewise"


def test_a_bad_integrator_is_an_input_error(paper_a):
    path = _loop(paper_a.problem, paper_a.problem.tf, dt=0.1)
    with pytest.raises(InputError, match="integrator") as info:
        evaluate(paper_a.problem, path, integrator="rk4")
    assert info.value.param == "integrator"


# ------------------------------------------------------------------ teams, kinks, stiffness


def test_a_team_agrees_with_radau(paper_b):
    """Two robots, a full R: the rank-2 term Σ Hᵀ R⁻¹ H Σ."""
    problem = paper_b.problem.replace(
        p0=[[25, 25], [35, 20]], R=[[10, 2], [2, 20]], control_weight=[1, 2]
    )
    t = np.linspace(problem.t0, problem.tf, 201)
    w = 2 * np.pi / 4
    p = np.stack(
        [
            problem.P0[0] + 6 * np.stack([np.sin(w * t), 1 - np.cos(w * t)], axis=-1),
            problem.P0[1] + np.stack([3 * np.sin(0.5 * w * t), 8 * np.sin(w * t) ** 2], axis=-1),
        ],
        axis=1,
    )
    path = path_from_samples(t, p)
    pw, ref = _both(problem, path)
    assert pw.integrator == "piecewise"
    assert abs(pw.cost - ref.cost) <= AGREE * ref.cost
    assert _rel(pw.Sigma, ref.Sigma) < 1e-9
    _check_spd(pw)


def test_kinks_between_knots_are_found_by_the_error_control(paper_b):
    """A zigzag given as callables: its corners fall between the output knots."""
    problem = paper_b.problem
    corners = np.array([0.0, 1.37, 2.9, 4.41, 6.03, 7.7, 10.0])
    points = problem.p0 + np.array([[0, 0], [8, 3], [2, 9], [-6, 4], [3, -5], [-4, -6], [1, 1.0]])

    def p(t):
        return np.stack([np.interp(t, corners, points[:, k]) for k in range(2)], axis=-1)

    def u(t):
        k = np.clip(np.searchsorted(corners, t, side="right") - 1, 0, corners.size - 2)
        return (points[k + 1] - points[k]) / (corners[k + 1] - corners[k])[:, None]

    path = path_from_callables(p, u, problem.t0, problem.tf, knots=101)
    pw, ref = _both(problem, path)
    assert abs(pw.cost - ref.cost) <= AGREE * ref.cost
    assert _rel(pw.Sigma, ref.Sigma) < 1e-9
    _check_spd(pw)
    out = rp.integrate(problem, path, path.knots, rtol=1e-11, atol=1e-11)
    assert out.halved >= 5 * (corners.size - 2)  # the panels with a corner, again and again
    assert abs(out.integral - ref.estimation_cost) <= AGREE * ref.estimation_cost


def test_sharp_turns_of_a_spline_through_random_samples(paper_c):
    """Random samples 0.05 s apart: a not-a-knot spline with large p'' jumps at every knot."""
    problem = paper_c.problem.replace(tf=1.0)
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 1.0, 21)
    p = problem.p0 + np.cumsum(rng.normal(scale=1.2, size=(21, 2)), axis=0)
    p[0] = problem.p0
    pw, ref = _both(problem, path_from_samples(t, p))
    assert abs(pw.cost - ref.cost) <= AGREE * ref.cost
    _check_spd(pw)


def test_a_strong_sensor_and_a_large_sigma0_stay_positive_definite(paper_b):
    """R = 1e-4 and Σ0 = 1e3: Σ falls by five orders within milliseconds (stiff)."""
    problem = paper_b.problem.replace(R=1e-4, Sigma0=1e3, tf=3.0)
    path = _loop(problem, 3.0, dt=0.02, radius=6.0)
    pw, ref = _both(problem, path)
    assert abs(pw.cost - ref.cost) <= AGREE * ref.cost
    assert _rel(pw.Sigma[-1], ref.Sigma[-1]) < 1e-9
    _check_spd(pw)
    assert pw.min_eig_Sigma < 0.1  # Σ did fall far
    assert abs(pw.cost - ref.cost) / ref.cost <= pw.error_estimate < 1e-8  # an upper estimate


def test_the_terminal_cost_and_output_times(paper_b):
    problem = paper_b.problem.replace(cost="terminal", tf=4.0)
    path = _loop(problem, 4.0, dt=0.05)
    t_eval = np.linspace(0.0, 4.0, 37)  # mostly between knots
    pw, ref = _both(problem, path, t_eval=t_eval)
    assert np.array_equal(pw.t, t_eval)
    assert abs(pw.cost - ref.cost) <= AGREE * ref.cost
    assert pw.terminal_cost > 0 and pw.estimation_cost == 0
    assert _rel(pw.Sigma, ref.Sigma) < 1e-9
    assert _rel(pw.trace_MSigma, ref.trace_MSigma) < 1e-9
    assert np.allclose(pw.p, path.p(t_eval)) and np.allclose(pw.u, path.u(t_eval))


def test_a_still_robot_over_200_s_reaches_the_care(paper_c):
    """One knot interval of 200 s, cut into panels by ‖H‖·h; Σ(tf) is the CARE's solution."""
    pr = paper_c.problem
    path = path_from_samples([pr.t0, pr.tf], [pr.p0, pr.p0])
    ev = evaluate(pr, path, integrator="piecewise")
    c = pr.C(pr.p0)
    care = solve_continuous_are(pr.A.T, c[:, None], pr.Q, np.array([[pr.R]]))
    assert _rel(ev.Sigma[-1], care) < 1e-12
    ref = evaluate(pr, path, integrator="radau", rtol=1e-12)
    assert abs(ev.cost - ref.cost) <= AGREE * ref.cost


def test_the_deadline_stops_it(paper_c):
    pr = paper_c.problem.replace(tf=20.0)
    path = _loop(pr, 20.0)
    with pytest.raises(OutOfTimeError, match="time limit at t = 0 of"):
        evaluate(pr, path, integrator="piecewise", deadline=time.perf_counter() - 1.0)


# ------------------------------------------------------------------ the building blocks


def _hamiltonian(A, G, S):
    n = A.shape[0]
    H = np.zeros(S.shape[:-2] + (2 * n, 2 * n))
    H[..., :n, :n] = A
    H[..., :n, n:] = G
    H[..., n:, :n] = S
    H[..., n:, n:] = -A.T
    return H


def test_the_hamiltonian_commutator_is_the_dense_one():
    rng = np.random.default_rng(1)
    n = 4
    blocks = []
    for _ in range(2):
        E = rng.normal(size=(n, n))
        F, K = (X + X.T for X in rng.normal(size=(2, n, n)))
        blocks.append((E, F, K))
    H1, H2 = (_hamiltonian(E, F, K) for E, F, K in blocks)
    E, F, K = rp.hamiltonian_commutator(*blocks[0], *blocks[1])
    dense = H1 @ H2 - H2 @ H1
    assert np.allclose(_hamiltonian(E, F, K), dense, atol=1e-12)


def test_the_magnus_step_is_of_order_six():
    """Φ' = H(t) Φ with S(t) smooth: one step's error falls like h⁷."""
    rng = np.random.default_rng(2)
    n = 2
    A = rng.normal(size=(n, n))
    G = np.eye(n)
    S0, S1 = (X @ X.T for X in rng.normal(size=(2, n, n)))

    def S(t):
        return S0 + np.sin(3 * t)[..., None, None] * S1

    def exact(h):
        def f(t, y):
            return (_hamiltonian(A, G, S(np.array(t))) @ y.reshape(2 * n, 2 * n)).ravel()

        sol = solve_ivp(f, (0, h), np.eye(2 * n).ravel(), rtol=1e-13, atol=1e-15, method="DOP853")
        return sol.y[:, -1].reshape(2 * n, 2 * n)

    errors = []
    for h in (0.4, 0.2):
        nodes = h * rp._MAGNUS_NODES
        E, F, K = rp.magnus6(A, G, S(nodes[0]), S(nodes[1]), S(nodes[2]), np.array(h))
        errors.append(np.max(np.abs(expm(_block(E, F, K)) - exact(h))))
    assert errors[0] / errors[1] > 2**6.5


def _block(E, F, K):
    n = E.shape[-1]
    W = np.zeros((2 * n, 2 * n))
    W[:n, :n], W[:n, n:], W[n:, :n], W[n:, n:] = E, F, K, -E.T
    return W


def test_a_constant_hamiltonian_gives_its_exponential():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3))
    G, S = (X @ X.T for X in rng.normal(size=(2, 3, 3)))
    E, F, K = rp.magnus6(A, G, S, S, S, np.array(0.3))
    assert np.allclose(_block(E, F, K), 0.3 * _hamiltonian(A, G, S), atol=1e-15)


@pytest.mark.parametrize("size", [1e-3, 0.2, 3.0, 40.0])
def test_the_batched_exponential_is_scipys(size):
    rng = np.random.default_rng(4)
    W = size * rng.normal(size=(5, 6, 6)) / 6
    ours = rp.expm_batched(W)
    for k in range(5):
        assert _rel(ours[k], expm(W[k])) < 1e-13 * max(1.0, size)


def test_the_hermite_rule_is_exact_to_degree_nine():
    x = rp._LOBATTO
    for d in range(10):
        q = x**d
        dq = d * x ** max(d - 1, 0)
        exact = (1 - (-1) ** (d + 1)) / (d + 1)
        assert q @ rp._HERMITE_W + dq @ rp._HERMITE_V == pytest.approx(exact, abs=1e-14)
        assert d > 7 or x**d @ rp._LOBATTO_W == pytest.approx(exact, abs=1e-14)


def test_a_tolerance_below_rounding_stops_halving_instead_of_exploding(paper_c):
    """rtol 1e-15: halves whose error no longer falls are kept; the panels stay bounded."""
    pr = paper_c.problem.replace(tf=2.0)
    path = _loop(pr, 2.0)
    start = time.perf_counter()
    out = rp.integrate(pr, path, path.knots, rtol=1e-15, atol=1e-15)
    assert time.perf_counter() - start < 20
    assert out.panels <= rp.GROWTH * 200
    ref = evaluate(pr, path, integrator="radau", rtol=1e-12)
    assert abs(out.integral - ref.estimation_cost) <= AGREE * ref.estimation_cost


def test_an_unstable_field_is_a_runtime_error_not_a_crash(paper_b):
    """A = +20 over 10 s: Σ grows like e^400; Radau fails too (step size underflow)."""
    pr = paper_b.problem.replace(A=20.0, R=1.0)
    path = path_from_samples([pr.t0, pr.tf], [pr.p0, pr.p0])
    with pytest.raises(RuntimeError, match="Riccati integration"):
        evaluate(pr, path, integrator="piecewise")


def test_a_sensor_too_strong_for_any_panel_count_is_named_not_called_too_large():
    """Issue 30: K = 1e20 ended 'ran out of memory ...; try a smaller problem' on a problem
    of one basis; the panels are counted before allocating, and the message names K and R."""
    from fieldwatch.app.scenario import load_scenario
    from fieldwatch.budget import TooLargeError
    from fieldwatch.model.field import RBFBasis
    from fieldwatch.model.judge import evaluate

    pr = load_scenario("paper-a").problem
    b = pr.basis
    strong = pr.replace(basis=RBFBasis(b.centres, sigma=b.sigma, K=1e20))
    t = np.linspace(pr.t0, pr.tf, 11)
    p = np.tile(pr.p0, (t.size, 1))
    with pytest.raises(TooLargeError, match=r"too stiff for the piecewise integrator: the "
                       r"sensor's C\(p\)ᵀ R⁻¹ C\(p\) \(K = 1e\+20, R = 10\)") as info:
        evaluate(pr.replace(basis=strong.basis), t, p, integrator="piecewise")
    assert "smaller problem" not in str(info.value)
    assert evaluate(pr, t, p, integrator="piecewise").cost > 0  # K = 1 as before
