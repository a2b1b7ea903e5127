"""The field model: C(q), its Jacobian, the closed-form M, domains and grids."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import dblquad

from fieldwatch.errors import InputError
from fieldwatch.model.field import Domain, RBFBasis, gram_quadrature, pointwise_variance

SQUARE = Domain(x=(0.0, 35.0), y=(0.0, 35.0))
WIDE = Domain(x=(10.0, 50.0), y=(0.0, 35.0))

# (basis, domain, quadrature panels): the paper's three bases, then centres
# on, near and outside the domain's edges, a narrow basis and a wide one.
GRAM_CASES = {
    "paper-a": (RBFBasis([[20.0, 25.0]], sigma=6.0, K=1.0), SQUARE, 16),
    "paper-b": (RBFBasis([[20.0, 25.0], [40.0, 25.0]], sigma=6.0), WIDE, 16),
    "paper-c": (RBFBasis([[20.0, 10.0], [40.0, 10.0], [30.0, 25.0]], sigma=6.0, K=30.0), WIDE, 16),
    "edges": (
        RBFBasis(
            [[-3.0, 10.0], [36.0, 34.0], [0.0, 0.0], [17.0, 35.5], [35.0, -8.0]],
            sigma=4.0,
            K=2.5,
        ),
        SQUARE,
        24,
    ),
    "narrow": (RBFBasis([[0.5, 17.0], [34.0, 34.9], [20.0, 20.0]], sigma=1.0, K=0.7), SQUARE, 48),
    "wide": (RBFBasis([[5.0, 5.0], [60.0, -10.0]], sigma=25.0, K=1.0), WIDE, 8),
}


def _explicit_C(basis: RBFBasis, q: np.ndarray) -> np.ndarray:
    out = np.empty(basis.n)
    for i, c in enumerate(basis.centres):
        out[i] = basis.K * np.exp(-np.sum((q - c) ** 2) / (2 * basis.sigma**2))
    return out


@pytest.mark.parametrize("case", sorted(GRAM_CASES))
def test_gram_closed_form_matches_quadrature(case):
    basis, domain, panels = GRAM_CASES[case]
    M = basis.gram(domain)
    Mq = gram_quadrature(basis.C, domain, panels=panels, order=12)
    assert M.shape == (basis.n, basis.n)
    np.testing.assert_array_equal(M, M.T)
    rel = np.max(np.abs(M - Mq)) / np.max(np.abs(Mq))
    assert rel < 1e-12, f"{case}: max relative error {rel:.3g}"
    assert np.all(np.linalg.eigvalsh(M) > 0)


def test_gram_entry_matches_scipy_dblquad():
    """One off-diagonal entry against scipy's adaptive quadrature (no fieldwatch code)."""
    basis, domain, _ = GRAM_CASES["edges"]
    M = basis.gram(domain)
    i, j = 0, 3

    (xi, yi), (xj, yj) = basis.centres[i], basis.centres[j]
    K, s2 = basis.K, 2 * basis.sigma**2

    def integrand(y, x):  # c_i(q) c_j(q)
        return (
            K * K * math.exp(-((x - xi) ** 2 + (y - yi) ** 2 + (x - xj) ** 2 + (y - yj) ** 2) / s2)
        )

    ref, err = dblquad(integrand, *domain.x, *domain.y, epsabs=0, epsrel=1e-12)
    assert abs(M[i, j] - ref) <= 1e-9 * abs(ref) + err


def test_gram_on_huge_domain_is_the_whole_plane_integral():
    """∫_{R²} c_i c_j dq = K² π σ² exp(-|q_i - q_j|² / (4σ²))."""
    basis = RBFBasis([[0.0, 0.0], [3.0, 4.0], [-7.0, 1.0]], sigma=2.5, K=1.7)
    M = basis.gram(Domain(x=(-1e3, 1e3), y=(-1e3, 1e3)))
    d2 = np.sum((basis.centres[:, None] - basis.centres[None]) ** 2, axis=-1)
    ref = basis.K**2 * np.pi * basis.sigma**2 * np.exp(-d2 / (4 * basis.sigma**2))
    np.testing.assert_allclose(M, ref, rtol=1e-14, atol=0)


def test_gram_case_a_is_the_papers_number():
    basis, domain, _ = GRAM_CASES["paper-a"]
    M = basis.gram(domain)
    assert M.shape == (1, 1)
    assert round(float(M[0, 0]), 4) == 112.0327


def test_C_values_and_shapes():
    basis = GRAM_CASES["paper-c"][0]
    rng = np.random.default_rng(1)
    q = rng.uniform(0, 50, size=(4, 5, 2))
    Cq = basis.C(q)
    assert Cq.shape == (4, 5, 3)
    assert basis.C(q[0, 0]).shape == (3,)
    assert basis.C(q[0]).shape == (5, 3)
    for a in range(4):
        for b in range(5):
            np.testing.assert_allclose(Cq[a, b], _explicit_C(basis, q[a, b]), rtol=1e-14)
    # at a centre the basis function equals K
    assert basis.C(basis.centres[2])[2] == pytest.approx(30.0, rel=1e-15)


@pytest.mark.parametrize("case", ["paper-a", "paper-c", "edges"])
def test_dC_dp_matches_central_differences(case):
    basis = GRAM_CASES[case][0]
    rng = np.random.default_rng(2)
    p = rng.uniform(-5, 40, size=(6, 2))
    J = basis.dC_dp(p)
    assert J.shape == (6, 2, basis.n)
    h = 1e-5
    worst = 0.0
    for d in range(2):
        e = np.zeros(2)
        e[d] = h
        fd = (basis.C(p + e) - basis.C(p - e)) / (2 * h)  # (6, n)
        scale = np.max(np.abs(J), axis=(1, 2))[:, None] + 1e-300
        worst = max(worst, float(np.max(np.abs(J[:, d, :] - fd) / scale)))
    assert worst < 1e-8, f"max relative error {worst:.3g}"


def test_dC_dp_batched_equals_pointwise():
    basis = GRAM_CASES["edges"][0]
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 35, size=(3, 4, 2))
    J = basis.dC_dp(p)
    assert J.shape == (3, 4, 2, basis.n)
    for a in range(3):
        for b in range(4):
            np.testing.assert_allclose(J[a, b], basis.dC_dp(p[a, b]), rtol=1e-15)
    # column i is c_i(p) (q_i - p) / σ²
    q0 = p[1, 2]
    c = _explicit_C(basis, q0)
    ref = (c[None, :] * (basis.centres - q0).T) / basis.sigma**2
    np.testing.assert_allclose(J[1, 2], ref, rtol=1e-13)


def test_single_centre_given_as_a_pair():
    basis = RBFBasis([20.0, 25.0], sigma=6.0)
    assert basis.centres.shape == (1, 2)
    assert not basis.centres.flags.writeable


def test_pointwise_variance_matches_explicit_form():
    basis = GRAM_CASES["paper-c"][0]
    rng = np.random.default_rng(4)
    L = rng.normal(size=(3, 3))
    Sigma = L @ L.T + np.eye(3)
    g = WIDE.grid(7, 5)
    v = pointwise_variance(basis.C(g), Sigma)
    assert v.shape == (5, 7)
    c = basis.C(g[3, 4])
    assert v[3, 4] == pytest.approx(c @ Sigma @ c, rel=1e-14)


def test_domain_grid_contains_and_size():
    d = Domain(x=(10, 50), y=(0, 35))
    g = d.grid(5, 3)
    assert g.shape == (3, 5, 2)
    np.testing.assert_allclose(g[0, :, 0], np.linspace(10, 50, 5))
    np.testing.assert_allclose(g[:, 0, 1], np.linspace(0, 35, 3))
    assert np.all(d.contains(g))
    assert d.grid(4).shape == (4, 4, 2)
    np.testing.assert_array_equal(
        d.contains([[10, 0], [50, 35], [9.9, 1], [20, 35.1]]), [True, True, False, False]
    )
    assert d.contains([9.9, 1.0], tol=0.2)
    assert d.size == pytest.approx(np.hypot(40, 35))
    np.testing.assert_array_equal(d.bounds, [[10, 50], [0, 35]])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"x": (1.0, 0.0), "y": (0, 1)},
            r"domain\.x must be finite with lower < upper; got \[1\.0, 0\.0\]",
        ),
        ({"x": (0, 1), "y": (2.0, 2.0)}, r"domain\.y .*got \[2\.0, 2\.0\]"),
        ({"x": (0, np.inf), "y": (0, 1)}, r"domain\.x .*inf"),
        ({"x": (0, 1, 2), "y": (0, 1)}, r"domain\.x must be two numbers .*\(0, 1, 2\)"),
        ({"x": "ab", "y": (0, 1)}, r"domain\.x must be two numbers .*'ab'"),
        ({"x": 3, "y": (0, 1)}, r"domain\.x must be two numbers .*got 3"),
    ],
)
def test_domain_rejects_bad_extents(kwargs, match):
    with pytest.raises(InputError, match=match):
        Domain(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"centres": [[1, 2, 3]]}, r"basis\.centres must have shape \(n, 2\).*\(1, 3\)"),
        ({"centres": np.zeros((0, 2))}, r"basis\.centres must have shape \(n, 2\).*\(0, 2\)"),
        ({"centres": [[1, 2], [3]]}, r"basis\.centres must be an \(n, 2\) array"),
        ({"centres": [[1, np.nan]]}, r"basis\.centres must be finite; got \[\[1\.0, nan\]\]"),
        (
            {"centres": [[1, 2], [3, 4], [1, 2]]},
            r"basis\.centres must be distinct; centres 0 and 2 are both \[1\.0, 2\.0\]",
        ),
        ({"sigma": 0.0}, r"basis\.sigma must be finite and > 0; got 0\.0"),
        ({"sigma": -6.0}, r"basis\.sigma must be finite and > 0; got -6\.0"),
        ({"sigma": np.inf}, r"basis\.sigma must be finite and > 0; got inf"),
        ({"sigma": True}, r"basis\.sigma must be a number; got True"),
        ({"sigma": "6"}, r"basis\.sigma must be a number; got '6'"),
        ({"K": -1}, r"basis\.K must be finite and > 0; got -1"),
        ({"K": 10**400}, r"basis\.K must be finite and > 0"),
    ],
)
def test_basis_rejects_bad_input(kwargs, match):
    args = {"centres": [[20.0, 25.0]], "sigma": 6.0, "K": 1.0}
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        RBFBasis(**args)
