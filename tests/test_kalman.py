"""The estimator: Van Loan discretisation, readings and their CSV, the discrete Kalman filter."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm, solve_continuous_lyapunov

from fieldwatch.app.cli import main
from fieldwatch.app.csv_io import read_readings_csv, write_readings_csv
from fieldwatch.errors import InputError, NonFiniteError
from fieldwatch.model.field import Domain, RBFBasis
from fieldwatch.model.kalman import (
    VAN_LOAN_REACH,
    Readings,
    _van_loan,
    covariance_pass,
    discretize,
    estimate,
    field_error,
)
from fieldwatch.model.problem import Problem


def _scalar_problem(**kw) -> Problem:
    """One basis at the origin; the robot at p0 sees it with C = K = 2."""
    args = dict(
        domain=Domain((-10, 10), (-10, 10)),
        basis=RBFBasis([[0.0, 0.0]], sigma=3.0, K=2.0),
        A=-0.5,
        Q=2.0,
        R=4.0,
        Sigma0=3.0,
        p0=[0.0, 0.0],
        tf=5.0,
    )
    args.update(kw)
    return Problem(**args)


# ------------------------------------------------------------------ discretisation


def test_discretize_scalar_closed_form():
    a, q, h = -0.99, 5.0, 0.37
    F, Qh = discretize(np.array([[a]]), np.array([[q]]), h)
    assert F[0, 0] == pytest.approx(np.exp(a * h), rel=1e-14)
    # Q_h = ∫_0^h e^{2as} q ds = q (e^{2ah} − 1) / (2a)
    assert Qh[0, 0] == pytest.approx(q * np.expm1(2 * a * h) / (2 * a), rel=1e-13)


def test_discretize_matches_quadrature_for_a_general_A():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3))  # not symmetric, not stable: catches A vs Aᵀ
    L = rng.normal(size=(3, 3))
    Q = L @ L.T + np.eye(3)
    h = 0.8
    F, Qh = discretize(A, Q, h)
    ref, _ = quad_vec(lambda s: expm(A * s) @ Q @ expm(A * s).T, 0.0, h, epsabs=1e-13)
    np.testing.assert_allclose(F, expm(A * h), rtol=1e-12)
    np.testing.assert_allclose(Qh, ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(Qh, Qh.T)


def test_discretize_zero_step_is_identity():
    F, Qh = discretize(-np.eye(2), np.eye(2), 0.0)
    np.testing.assert_array_equal(F, np.eye(2))
    np.testing.assert_array_equal(Qh, np.zeros((2, 2)))


def _stable_system(n=3, seed=4):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) - 3.0 * np.eye(n)  # eigenvalues' real parts about -2 to -4.5
    L = rng.normal(size=(n, n))
    return A, L @ L.T + np.eye(n)


def test_discretize_is_van_loan_on_short_steps():
    """Steps that need doubling agree with one Van Loan exponential where that is accurate."""
    A, Q = _stable_system()
    norm = np.max(np.sum(np.abs(A), axis=0))
    for reach in (0.1, 0.9, 1.5, 3.0, 6.0):  # in units of VAN_LOAN_REACH / ‖A‖₁
        h = reach * VAN_LOAN_REACH / norm
        F, Qh = discretize(A, Q, h)
        F0, Q0 = _van_loan(A, Q, h)
        np.testing.assert_allclose(F, F0, rtol=1e-12, atol=1e-12 * np.max(np.abs(F0)))
        np.testing.assert_allclose(Qh, Q0, rtol=1e-12, atol=1e-12 * np.max(np.abs(Q0)))


@pytest.mark.parametrize("h", [50.0, 700.0, 1e5, 1e300])
def test_discretize_long_gaps_tend_to_the_stationary_covariance(h):
    """Issue 11: a ~700 s gap overflowed Van Loan's exponential. P∞ solves A P + P Aᵀ + Q = 0."""
    A, Q = _stable_system()
    P_inf = solve_continuous_lyapunov(A, -Q)
    F, Qh = discretize(A, Q, h)
    assert np.all(np.isfinite(F)) and np.all(np.isfinite(Qh))
    np.testing.assert_allclose(Qh, P_inf, rtol=1e-12, atol=1e-12 * np.max(np.abs(P_inf)))
    assert np.max(np.abs(F)) < 1e-40
    with pytest.raises(FloatingPointError):  # what the old single exponential did at 700 s
        with np.errstate(over="raise", invalid="raise"):
            assert np.all(np.isfinite(_van_loan(A, Q, 700.0)[1]))


@pytest.mark.parametrize("h", [3.0, 30.0, 700.0, 720.0, 1e4])
def test_discretize_scalar_closed_form_over_long_gaps(h):
    a, q = -0.99, 5.0
    F, Qh = discretize(np.array([[a]]), np.array([[q]]), h)
    assert F[0, 0] == pytest.approx(np.exp(a * h), rel=1e-12, abs=1e-300)
    assert Qh[0, 0] == pytest.approx(q * np.expm1(2 * a * h) / (2 * a), rel=1e-13)


def test_discretize_unstable_or_neutral_over_long_gaps():
    a, q = 0.5, 2.0
    F, Qh = discretize(np.array([[a]]), np.array([[q]]), 100.0)  # e^50: finite, exact
    assert F[0, 0] == pytest.approx(np.exp(a * 100.0), rel=1e-12)
    assert Qh[0, 0] == pytest.approx(q * np.expm1(2 * a * 100.0) / (2 * a), rel=1e-12)
    with pytest.raises(NonFiniteError, match=r"gap of 2000 s overflows.*real part .* 0\.5"):
        discretize(np.array([[a]]), np.array([[q]]), 2000.0)
    F, Qh = discretize(np.zeros((2, 2)), np.eye(2), 1e300)  # A = 0: Q_h = Q h
    np.testing.assert_allclose(F, np.eye(2), rtol=1e-14, atol=0)
    np.testing.assert_allclose(Qh, 1e300 * np.eye(2), rtol=1e-14)
    with pytest.raises(InputError, match="h must be a finite step >= 0"):
        discretize(np.eye(1), np.eye(1), np.inf)


def test_estimate_over_a_long_gap_is_finite_and_stationary(paper_b, tmp_path, capsys):
    """Issue 11: readings 700 s apart gave NaN; the prediction over the gap is P∞."""
    pr = paper_b.problem
    readings = Readings(t=[1.0, 751.0], p=[pr.p0, pr.p0], y=[0.5, 0.3])
    est = estimate(pr, readings)
    assert np.all(np.isfinite(est.P)) and np.all(np.isfinite(est.xhat))
    P_inf = solve_continuous_lyapunov(pr.A, -pr.Q)
    _, P_before = est.at([750.999])
    np.testing.assert_allclose(P_before[0], P_inf, rtol=1e-9)
    # the command writes finite numbers only
    f = tmp_path / "gap.csv"
    write_readings_csv(f, readings)
    out = tmp_path / "est"
    assert main(["estimate", "paper-b", "--readings", str(f), "--out", str(out)]) == 0
    assert "nan" not in capsys.readouterr().out.lower()
    table = np.loadtxt(out / "estimate.csv", delimiter=",", skiprows=1)
    assert np.all(np.isfinite(table))


def test_estimate_of_a_reading_at_1e300(paper_b):
    pr = paper_b.problem
    est = estimate(pr, Readings(t=[1e300], p=[pr.p0], y=[0.5]))
    assert np.all(np.isfinite(est.P)) and np.all(np.isfinite(est.xhat))
    xh, P = est.at([1e300, 2e300])
    assert np.all(np.isfinite(P)) and np.all(np.isfinite(xh))
    with pytest.raises(InputError, match="averaging interval of the last reading .* overflows"):
        estimate(pr, Readings(t=[1.7e308], p=[pr.p0], y=[0.5]))


def test_estimate_refuses_to_return_an_overflowed_estimate(paper_b):
    pr = paper_b.problem
    readings = Readings(t=[1.0, 2.0], p=[pr.p0, pr.p0], y=[1e308, -1e308])
    with pytest.raises(NonFiniteError, match="estimate x̂ overflowed"):
        estimate(pr, readings, gain_scale=1e300)


# ------------------------------------------------------------------ the filter


def test_one_reading_is_the_textbook_kalman_step():
    pr = _scalar_problem()
    t1, y1 = 0.25, 1.7
    est = estimate(pr, Readings(t=[t1], p=[[0.0, 0.0]], y=[y1]))
    # the single reading sits in the middle of [t0, 2 t1]: Δ = 2 t1, noise R/Δ
    delta = 2 * t1
    f = np.exp(-0.5 * t1)
    Pm = f * 3.0 * f + 2.0 * np.expm1(-2 * 0.5 * t1) / (-2 * 0.5)
    S = 2.0 * Pm * 2.0 + 4.0 / delta
    K = Pm * 2.0 / S
    assert est.intervals[0] == pytest.approx(delta)
    assert est.K[0, 0] == pytest.approx(K, rel=1e-13)
    assert est.xhat[0, 0] == pytest.approx(K * y1, rel=1e-13)  # prior mean 0
    assert est.P[0, 0, 0] == pytest.approx((1 - K * 2.0) * Pm, rel=1e-12)


def test_update_is_the_exact_information_flow():
    """With A = 0, Q → 0 the update over Δ adds cᵀc Δ / R to Σ⁻¹ (Riccati with C frozen)."""
    rng = np.random.default_rng(0)
    L = rng.normal(size=(3, 3))
    P0 = L @ L.T + np.eye(3)
    c = rng.normal(size=3)
    R, delta = 2.5, 0.3
    eye = np.eye(3)[None]
    K, P = covariance_pass(P0, eye, 0 * eye, c[None], np.array([R / delta]), 1.0)
    np.testing.assert_allclose(P[0], np.linalg.inv(np.linalg.inv(P0) + np.outer(c, c) * delta / R))


@pytest.mark.parametrize("scale", [0.5, 1.5])
def test_the_kalman_gain_is_optimal(scale):
    """Any other gain gives a larger error covariance (PSD order) after every reading."""
    rng = np.random.default_rng(1)
    n, N = 3, 40
    A = -np.eye(n) + 0.3 * rng.normal(size=(n, n))
    F, Qd = discretize(A, np.eye(n), 0.1)
    Fs, Qs = np.broadcast_to(F, (N, n, n)), np.broadcast_to(Qd, (N, n, n))
    c = rng.normal(size=(N, n))
    r = np.full(N, 0.5)
    _, P = covariance_pass(3 * np.eye(n), Fs, Qs, c, r, 1.0)
    Kg, Pg = covariance_pass(3 * np.eye(n), Fs, Qs, c, r, scale)
    K, _ = covariance_pass(3 * np.eye(n), Fs, Qs, c, r, 1.0)
    np.testing.assert_allclose(Kg, scale * K)
    assert all(np.linalg.eigvalsh(Pg[k] - P[k])[0] > -1e-12 for k in range(N))
    assert np.all(np.trace(Pg - P, axis1=1, axis2=2) > 0)


def test_estimate_between_readings_only_predicts():
    pr = _scalar_problem()
    est = estimate(pr, Readings(t=[0.5, 1.0, 1.5], p=[[0, 0], [1, 0], [2, 0]], y=[1.0, 0.5, 2.0]))
    x, P = est.at([0.0, 0.2, 1.0, 1.2, 4.0])
    F = lambda h: np.exp(-0.5 * h)  # noqa: E731
    assert x[0, 0] == 0.0 and P[0, 0, 0] == pytest.approx(3.0)  # the prior at t0
    assert x[1, 0] == 0.0  # before the first reading
    assert x[2, 0] == pytest.approx(est.xhat[1, 0], rel=1e-14)
    assert x[3, 0] == pytest.approx(F(0.2) * est.xhat[1, 0], rel=1e-13)
    q = 2.0 * np.expm1(-2.5) / -1.0
    assert P[4, 0, 0] == pytest.approx(F(2.5) ** 2 * est.P[2, 0, 0] + q, rel=1e-12)


def test_field_estimate_on_a_grid():
    pr = _scalar_problem(
        basis=RBFBasis([[0.0, 0.0], [4.0, 1.0]], sigma=3.0, K=2.0), A=-0.5, Q=2.0, Sigma0=3.0
    )
    readings = Readings(t=[0.5, 1.0], p=[[0, 0], [3, 1]], y=[1.0, -0.5])
    est = estimate(pr, readings, x0_mean=[0.2, -0.1])
    grid, phi, var = est.field([0.7, 1.0], nx=7, ny=5)
    x, P = est.at([0.7, 1.0])
    Cq = pr.C(grid)
    assert grid.shape == (5, 7, 2) and phi.shape == var.shape == (2, 5, 7)
    np.testing.assert_allclose(phi[1], Cq @ x[1])
    np.testing.assert_allclose(var[0], np.einsum("abi,ij,abj->ab", Cq, P[0], Cq))


def test_field_error_is_the_quadratic_form():
    M = np.array([[2.0, 0.5], [0.5, 1.0]])
    e = np.array([[1.0, -2.0], [0.0, 3.0]])
    np.testing.assert_allclose(field_error(e, M), [2.0 - 2.0 + 4.0, 9.0])


# ------------------------------------------------------------------ readings and the CSV


def test_intervals_of_midpoint_readings_are_the_step():
    h = 0.1
    t = 1.0 + h * (np.arange(20) + 0.5)
    r = Readings(t=t, p=np.zeros((20, 2)), y=np.zeros(20))
    np.testing.assert_allclose(r.intervals(1.0), h, rtol=1e-12)
    uneven = Readings(t=[1.0, 2.0, 4.0], p=np.zeros((3, 2)), y=np.zeros(3))
    np.testing.assert_allclose(uneven.intervals(0.0), [1.0, 1.5, 2.0])  # edges 0.5, 1.5, 3, 5
    # readings long after t0 do not claim the whole gap as averaging time
    late = Readings(t=[100.0, 100.2], p=np.zeros((2, 2)), y=np.zeros(2))
    np.testing.assert_allclose(late.intervals(0.0), [0.2, 0.2])
    # ...but an interval never starts before t0
    np.testing.assert_allclose(uneven.intervals(0.9), [0.6, 1.5, 2.0])


def test_readings_csv_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    r = Readings(
        t=np.cumsum(rng.uniform(0.1, 1, 6)), p=rng.normal(size=(6, 2)), y=rng.normal(size=6)
    )
    f = tmp_path / "r.csv"
    write_readings_csv(f, r)
    assert f.read_text().splitlines()[0] == "t,x,y,reading"
    back = read_readings_csv(f)
    for name in ("t", "p", "y"):
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))


def test_readings_csv_ignores_extra_columns_and_order(tmp_path):
    f = tmp_path / "r.csv"
    f.write_text("reading,note,t,y,x\n1.5,7,0.1,2,3\n-1,8,0.2,4,5\n")
    r = read_readings_csv(f)
    np.testing.assert_array_equal(r.t, [0.1, 0.2])
    np.testing.assert_array_equal(r.p, [[3, 2], [5, 4]])
    np.testing.assert_array_equal(r.y, [1.5, -1])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "is empty"),
        ("t,x,y\n0.1,0,0\n", "missing reading"),
        ("t,x,y,reading\n", "no readings"),
        ("t,x,y,reading\n0.1,0,0,abc\n", "line 2, column reading: 'abc' is not a number"),
        ("t,x,y,reading\n0.1,0,0\n", "line 2 has 3 values"),
        ("t,x,y,reading\n0.1,0,0,1\n0.2,0,inf,1\n", "line 3, column y: 'inf' is not finite"),
        ("t,x,y,reading\n0.1,0,0,1\n0.1,0,0,1\n", "strictly increasing; line 3 has t = 0.1"),
    ],
)
def test_bad_readings_csv(tmp_path, text, match):
    f = tmp_path / "r.csv"
    f.write_text(text)
    with pytest.raises(InputError, match=match):
        read_readings_csv(f)


def test_missing_readings_file(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_readings_csv(tmp_path / "nope.csv")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            dict(t=[0.2, 0.1], p=[[0, 0], [0, 0]], y=[0, 0]),
            r"readings.t must be strictly increasing",
        ),
        (dict(t=[0.1, 0.2], p=[[0, 0]], y=[0, 0]), r"readings.p must have shape \(2, 2\)"),
        (dict(t=[0.1, 0.2], p=[[0, 0], [0, 0]], y=[0]), r"readings.y must have shape \(2,\)"),
        (dict(t=[0.1], p=[[0, np.nan]], y=[0]), r"readings.p must be finite"),
    ],
)
def test_bad_readings(kwargs, match):
    with pytest.raises(InputError, match=match):
        Readings(**kwargs)


def test_bad_estimate_input():
    pr = _scalar_problem(t0=1.0, tf=5.0)
    ok = Readings(t=[1.5], p=[[0, 0]], y=[0.0])
    with pytest.raises(
        InputError, match=r"must start at or after t0 = 1.0; the first is at t = 0.5"
    ):
        estimate(pr, Readings(t=[0.5], p=[[0, 0]], y=[0.0]))
    with pytest.raises(InputError, match="a single reading at t0 has no averaging interval"):
        estimate(pr, Readings(t=[1.0], p=[[0, 0]], y=[0.0]))
    with pytest.raises(InputError, match="gain_scale must be > 0"):
        estimate(pr, ok, gain_scale=0.0)
    with pytest.raises(InputError, match=r"x0_mean must have shape \(1,\)"):
        estimate(pr, ok, x0_mean=[0.0, 1.0])
    with pytest.raises(InputError, match="readings must be a fieldwatch.model.kalman.Readings"):
        estimate(pr, {"t": [1.5]})
    with pytest.raises(InputError, match="times must be >= t0 = 1.0"):
        estimate(pr, ok).at([0.0])


def test_readings_csv_with_a_byte_order_mark_or_a_duplicate_column(tmp_path):
    f = tmp_path / "r.csv"
    f.write_text("t,x,y,reading\n0.1,0,0,1.5\n", encoding="utf-8-sig")
    np.testing.assert_array_equal(read_readings_csv(f).y, [1.5])
    f.write_text("t,x,y,reading,y\n0.1,0,0,1.5,0\n", encoding="utf-8")
    with pytest.raises(InputError, match="column 'y' appears twice"):
        read_readings_csv(f)
