"""The Problem: construction, broadcasting, M, and every bad-input path."""

from __future__ import annotations

import numpy as np
import pytest

from fieldwatch.errors import InputError
from fieldwatch.model.field import Domain, RBFBasis
from fieldwatch.model.problem import Problem, as_array, as_float, as_matrix, as_vector


def _kwargs(**changes):
    kw = dict(
        domain=Domain(x=(10.0, 50.0), y=(0.0, 35.0)),
        basis=RBFBasis([[20.0, 25.0], [40.0, 25.0]], sigma=6.0),
        A=-0.99,
        Q=5.0,
        R=10.0,
        Sigma0=3.0,
        p0=(25.0, 25.0),
        tf=10.0,
    )
    kw.update(changes)
    return kw


def test_scalars_broadcast_and_defaults():
    pr = Problem(**_kwargs())
    np.testing.assert_array_equal(pr.A, -0.99 * np.eye(2))
    np.testing.assert_array_equal(pr.Q, 5.0 * np.eye(2))
    np.testing.assert_array_equal(pr.Sigma0, 3.0 * np.eye(2))
    np.testing.assert_array_equal(pr.p0, [25.0, 25.0])
    assert (pr.t0, pr.tf, pr.duration, pr.R) == (0.0, 10.0, 10.0, 10.0)
    assert pr.cost == "running" and pr.name == "unnamed"
    assert pr.control_weight == 1.0 and pr.estimation_weight == 1.0
    assert pr.n == 2 and not pr.has_constraints
    for a in (pr.A, pr.Q, pr.Sigma0, pr.p0, pr.M, pr.gram):
        assert not a.flags.writeable
    assert isinstance(pr.R, float) and isinstance(pr.tf, float)


def test_M_is_the_weighted_gram():
    pr = Problem(**_kwargs(estimation_weight=1 / 900))
    np.testing.assert_array_equal(pr.gram, pr.basis.gram(pr.domain))
    np.testing.assert_allclose(pr.M, pr.gram / 900, rtol=1e-15)
    np.testing.assert_array_equal(pr.C([20.0, 25.0]), pr.basis.C([20.0, 25.0]))


def test_matrices_given_in_full_and_near_symmetric_input_is_symmetrised():
    Q = np.array([[5.0, 1.0], [1.0 + 1e-13, 4.0]])
    A = np.array([[-1.0, 0.3], [0.0, -2.0]])  # A need not be symmetric
    pr = Problem(**_kwargs(Q=Q, A=A, Sigma0=[[3.0, 0.5], [0.5, 2.0]]))
    np.testing.assert_array_equal(pr.Q, pr.Q.T)
    np.testing.assert_allclose(pr.Q, Q, rtol=1e-12)
    np.testing.assert_array_equal(pr.A, A)


def test_constraints_and_terminal_cost():
    pr = Problem(**_kwargs(u_max=2, stay_in_domain=True, cost="terminal", name="b"))
    assert pr.u_max == 2.0 and pr.stay_in_domain and pr.has_constraints
    assert pr.cost == "terminal" and pr.name == "b"
    assert Problem(**_kwargs(u_max=1.0)).has_constraints


def test_replace_validates_anew():
    pr = Problem(**_kwargs())
    short = pr.replace(tf=2.0, p0=[30.0, 20.0])
    assert short.tf == 2.0 and short.p0.tolist() == [30.0, 20.0]
    assert pr.tf == 10.0
    np.testing.assert_array_equal(short.Q, pr.Q)
    with pytest.raises(InputError, match=r"tf must be > t0 = 0\.0; got -1\.0"):
        pr.replace(tf=-1.0)
    with pytest.raises(TypeError):
        pr.replace(nonsense=1)


def test_p0_on_the_boundary_is_inside():
    assert Problem(**_kwargs(p0=(10.0, 0.0))).p0.tolist() == [10.0, 0.0]


BAD = [
    ({"A": [[1, 2, 3]]}, r"^A must be a scalar or have shape \(2, 2\); got shape \(1, 3\)"),
    ({"A": "fast"}, r"^A must hold only numbers; got 'fast'"),
    ({"A": [[1, 2], [3, "x"]]}, r"^A must hold only numbers; got 'x'"),
    ({"A": [[1, 2], [3]]}, r"^A must be a rectangular array of numbers"),
    ({"A": np.array([[1, 2], [3, 4]], dtype=object)}, r"^A must hold numbers; .*dtype object"),
    ({"A": [[np.nan, 0], [0, 1]]}, r"^A must be finite; got \[\[nan, 0\.0\], \[0\.0, 1\.0\]\]"),
    (
        {"Q": [[5.0, 1.0], [0.0, 5.0]]},
        r"^Q must be symmetric positive definite; it is not symmetric "
        r"\(max \|Q - Qᵀ\| = 1\): \[\[5\.0, 1\.0\], \[0\.0, 5\.0\]\]",
    ),
    (
        {"Q": [[1.0, 2.0], [2.0, 1.0]]},
        r"^Q must be symmetric positive definite; its smallest eigenvalue is -1: "
        r"\[\[1\.0, 2\.0\], \[2\.0, 1\.0\]\]",
    ),
    ({"Q": 0.0}, r"^Q must be symmetric positive definite; its smallest eigenvalue is 0"),
    ({"Q": -5.0}, r"^Q .*smallest eigenvalue is -5: \[\[-5\.0, -0\.0\], \[-0\.0, -5\.0\]\]"),
    ({"Sigma0": [[3.0, 0.0], [1.0, 3.0]]}, r"^Sigma0 must be symmetric .*not symmetric"),
    ({"Sigma0": -3.0}, r"^Sigma0 must be symmetric positive definite; .*eigenvalue is -3"),
    ({"Sigma0": [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]}, r"^Sigma0 must be .* got shape \(3, 2\)"),
    ({"R": 0.0}, r"^R must be > 0; got 0\.0"),
    ({"R": -10}, r"^R must be > 0; got -10"),
    ({"R": [10.0]}, r"^R must be a number; got \[10\.0\]"),
    ({"R": True}, r"^R must be a number; got True"),
    ({"R": "10"}, r"^R must be a number; got '10'"),
    ({"R": float("inf")}, r"^R must be finite; got inf"),
    ({"R": 10**400}, r"^R must be finite; got 1000"),
    ({"tf": 0.0}, r"^tf must be > t0 = 0\.0; got 0\.0"),
    ({"tf": 5.0, "t0": 6.0}, r"^tf must be > t0 = 6\.0; got 5\.0"),
    ({"t0": "now"}, r"^t0 must be a number; got 'now'"),
    ({"tf": np.nan}, r"^tf must be finite; got nan"),
    (
        {"p0": (0.0, 0.0)},
        r"^p0 must lie inside the domain x in \[10\.0, 50\.0\], .*got \[0\.0, 0\.0\]",
    ),
    ({"p0": (25.0, 35.5)}, r"^p0 must lie inside the domain .*got \[25\.0, 35\.5\]"),
    (
        {"p0": (1.0, 2.0, 3.0)},
        r"^p0 must have shape \(2,\); got shape \(3,\) \(\[1\.0, 2\.0, 3\.0\]\)",
    ),
    ({"p0": [[25.0, 25.0]]}, r"^p0 must have shape \(2,\); got shape \(1, 2\)"),
    ({"cost": "final"}, r"^cost must be one of \['running', 'terminal'\]; got 'final'"),
    ({"control_weight": 0.0}, r"^control_weight must be > 0; got 0\.0"),
    ({"estimation_weight": -1.0}, r"^estimation_weight must be > 0; got -1\.0"),
    ({"u_max": 0.0}, r"^u_max must be > 0; got 0\.0"),
    ({"u_max": "fast"}, r"^u_max must be a number; got 'fast'"),
    ({"stay_in_domain": "yes"}, r"^stay_in_domain must be true or false; got 'yes'"),
    ({"stay_in_domain": 1}, r"^stay_in_domain must be true or false; got 1"),
    ({"name": ""}, r"^name must be a non-empty string; got ''"),
    ({"name": 7}, r"^name must be a non-empty string; got 7"),
    ({"domain": (0, 1)}, r"^domain must be a fieldwatch\.Domain; got tuple"),
    ({"basis": None}, r"^basis must be a fieldwatch\.RBFBasis; got NoneType"),
    # issue 11: finite values the model cannot represent
    ({"R": 1e-300}, r"^R is too small: 1e-300 is below 1e-100"),
    ({"Q": 1e200}, r"^Q is too large: \|Q\| = 1e\+200 exceeds 1e\+100"),
    ({"Q": 1e-120}, r"^Q is too small"),
    ({"A": [[-1.0, 1e101], [0.0, -1.0]]}, r"^A is too large: \|A\| = 1e\+101"),
    ({"tf": 1e300}, r"^tf is too large: \|tf\| = 1e\+300 exceeds 1e\+100"),
    ({"t0": -1e100, "tf": 1e100}, r"^tf is too far from t0: the horizon 2e\+100 exceeds"),
    ({"t0": 1e9, "tf": 1e9 + 0.5}, r"^tf is too close to t0 = 1000000000\.0 for float times"),
    ({"Sigma0": 1.7e308}, r"^Sigma0 is too large: \|Sigma0\| = 1\.7e\+308"),
    ({"Sigma0": 1e99}, r"^Sigma0 makes the cost's scale .* = 2\.\d+e\+102 exceed 1e\+100"),
    ({"Q": 1e99, "A": 0.0, "tf": 100.0}, r"^Q makes the covariance scale .* = 1e\+101 exceed"),
    ({"R": 1e-100}, r"^R makes the sensor's rate K\^2 S / R = 5\.05e\+100 exceed"),
    ({"estimation_weight": 1e99}, r"^estimation_weight makes the cost's scale"),
    ({"u_max": 1e-200}, r"^u_max is too small"),
    (
        {"basis": RBFBasis([[20.0, 25.0]], sigma=6.0, K=1e100)},
        r"^basis\.K makes the sensor's rate K\^2 S / R = 5\.05e\+199 exceed 1e\+100 \(K = 1e\+100",
    ),
    (
        {"basis": RBFBasis([[20.0, 25.0]], sigma=1e-300)},
        r"^basis\.sigma = 1e-300 is 1\.88e-302 times the domain's diagonal 53\.1507; "
        r"it must be 1e-06 to 1e\+06 times it",
    ),
    ({"basis": RBFBasis([[20.0, 25.0]], sigma=1e8)}, r"^basis\.sigma = 1e\+08 is 1\.88e\+06 times"),
    ({"basis": RBFBasis([[1e101, 25.0]], sigma=6.0)}, r"^basis\.centres is too large"),
]


@pytest.mark.parametrize(("changes", "match"), BAD, ids=[str(sorted(c)) for c, _ in BAD])
def test_bad_input_names_the_parameter_and_value(changes, match):
    with pytest.raises(InputError, match=match) as info:
        Problem(**_kwargs(**changes))
    assert isinstance(info.value, ValueError)
    assert info.value.param == match.lstrip("^").split(" ")[0].replace("\\", "")
    assert "\n" not in str(info.value)


def test_huge_matrices_do_not_overflow_into_acceptance():
    """Entries near the float limit must not be symmetrised into inf and accepted."""
    with pytest.raises(InputError, match=r"^Sigma0 must be symmetric positive definite"):
        Problem(**_kwargs(Sigma0=[[1e308, 1.5e308], [1.5e308, 1e308]]))


def test_limits_are_what_the_docstring_says_and_the_edges_are_accepted():
    """Values just inside the limits load; the paper's scales are far inside."""
    from fieldwatch.model.problem import LIMIT, RESOLUTION, SIGMA_RANGE

    assert (LIMIT, SIGMA_RANGE, RESOLUTION) == (1e100, (1e-6, 1e6), 1e-9)
    doc = Problem.__doc__
    assert "``LIMIT = 1e100``" in doc and "(1e-6, 1e6)" in doc and "1e-9" in doc
    diag = Domain(x=(10.0, 50.0), y=(0.0, 35.0)).size
    for changes in (
        {"R": 1e-98},  # K² S / R = 5.05e98
        {"Q": 1e-100},
        {"estimation_weight": 1e-100, "control_weight": 1e100},
        {"basis": RBFBasis([[20.0, 25.0]], sigma=1.01e-6 * diag)},
        {"basis": RBFBasis([[20.0, 25.0]], sigma=0.99e6 * diag)},
        {"t0": 1e9, "tf": 1e9 + 2.0},
        {"A": 0.0, "Q": 1.0, "tf": 1e40},  # S = Q (tf - t0) = 1e40, cost scale 2e82
    ):
        Problem(**_kwargs(**changes))
    pr = Problem(**_kwargs(A=[[-0.5, 0.0], [0.0, 2.0]]))  # not stable: S = |Q| (tf - t0)
    assert pr.sigma_scale == 50.0
    assert Problem(**_kwargs()).sigma_scale == pytest.approx(5.0 / 0.99)  # |Q| / decay rate


def test_a_domain_too_narrow_for_its_coordinates():
    narrow = Domain(x=(1e10, 1e10 + 5.0), y=(0.0, 35.0))
    with pytest.raises(InputError, match=r"^domain\.x is too narrow for its coordinates"):
        Problem(**_kwargs(domain=narrow, p0=(1e10 + 1.0, 20.0)))


def test_converters():
    assert as_float(np.float32(2.5), "x") == 2.5
    assert as_float(3, "x", nonneg=True) == 3.0
    with pytest.raises(InputError, match=r"^x must be >= 0; got -1"):
        as_float(-1, "x", nonneg=True)
    np.testing.assert_array_equal(as_array(np.arange(3), "a"), [0.0, 1.0, 2.0])
    assert as_array(np.arange(3), "a").dtype == float
    with pytest.raises(InputError, match=r"^a must be finite"):
        as_array([1, 10**400], "a")
    with pytest.raises(InputError, match=r"^a must hold only numbers; got \{'b': 1\}"):
        as_array([{"b": 1}], "a")
    # a list of arrays (positions built from p0) is an array of numbers
    p0 = np.array([1.0, 2.0])
    np.testing.assert_array_equal(as_array([p0, p0 + 1], "p"), [[1.0, 2.0], [2.0, 3.0]])
    with pytest.raises(InputError, match=r"^p must hold only numbers; got array\(\['a'"):
        as_array([p0, np.array(["a", "b"])], "p")
    with pytest.raises(InputError, match=r"^p must hold only numbers; got array\(\[ True"):
        as_array([np.array([True, False])], "p")
    np.testing.assert_array_equal(as_vector((1, 2), 2, "v"), [1.0, 2.0])
    np.testing.assert_array_equal(as_matrix(2, 3, "S"), 2 * np.eye(3))


def test_a_basis_too_large_to_hold_is_refused_before_allocating(monkeypatch):
    """Issue 30: 10⁵ centres in `fieldwatch show` had been a 74.5 GiB np.eye and a traceback.
    The n x n matrices are counted against the memory allowed first (here made small)."""
    monkeypatch.setattr("fieldwatch.budget.memory_limit", lambda: 4 * 8.0 * 50 * 50 - 1)
    xs = np.linspace(1.0, 9.0, 50)
    with pytest.raises(InputError, match=r"basis.centres are too many: n = 50 basis functions "
                       r"need 4 n x n matrices") as info:
        Problem(**_kwargs(basis=RBFBasis(centres=np.column_stack([xs, xs]), sigma=1.0)))
    assert info.value.param == "basis.centres"
    monkeypatch.setattr("fieldwatch.budget.memory_limit", lambda: 4 * 8.0 * 50 * 50)
    assert Problem(**_kwargs(basis=RBFBasis(centres=np.column_stack([xs, xs]), sigma=1.0))).n == 50


def test_a_long_array_in_a_message_is_shown_short():
    """Issue 30: a 2,001-sample path with a NaN was printed whole (tens of kilobytes on one
    progress line); the message names the first bad entry and shows the array's ends."""
    p = np.zeros((2001, 2))
    p[1500, 0] = np.nan
    with pytest.raises(InputError, match=r"^p must be finite; entry \[1500, 0\] is nan "
                       r"\(an array of shape \(2001, 2\): \[\[0., 0.\], .*\.\.\.") as info:
        as_array(p, "p")
    assert len(str(info.value)) < 200
    with pytest.raises(InputError, match=r"got \[\[1.0, 2.0\], \[3.0, inf\]\]"):
        as_array([[1, 2], [3, float("inf")]], "p")  # a small one in full, as before
