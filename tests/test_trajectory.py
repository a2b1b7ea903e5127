"""Robot paths from samples and from callables; reading trajectory CSV files."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from fieldwatch.app.csv_io import read_trajectory_csv
from fieldwatch.errors import InputError
from fieldwatch.model.trajectory import path_from_callables, path_from_samples

# a cubic path p(t) = (X(t), Y(t)): cubic splines reproduce it exactly
X = Polynomial([1.0, 2.0, -0.5, 0.1])
Y = Polynomial([-3.0, 0.0, 0.75, -0.05])


def _cubic(t):
    return np.stack([X(t), Y(t)], axis=-1)


def _cubic_velocity(t):
    return np.stack([X.deriv()(t), Y.deriv()(t)], axis=-1)


def _cubic_energy(t0, tf):
    """½ ∫ |ṗ|² dt, integrated as a polynomial."""
    sq = (X.deriv() ** 2 + Y.deriv() ** 2).integ()
    return 0.5 * (sq(tf) - sq(t0))


def test_samples_without_u_reproduce_a_cubic():
    t = np.array([0.0, 0.7, 1.1, 2.5, 3.0, 4.2])
    path = path_from_samples(t, _cubic(t))
    tt = np.linspace(0, 4.2, 57)
    np.testing.assert_allclose(path.p(tt), _cubic(tt), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(path.u(tt), _cubic_velocity(tt), rtol=1e-11, atol=1e-12)
    assert path.control_energy() == pytest.approx(_cubic_energy(0.0, 4.2), rel=1e-13)
    assert (path.t0, path.tf) == (0.0, 4.2)
    np.testing.assert_array_equal(path.knots, t)
    assert not path.knots.flags.writeable


def test_samples_with_u_reproduce_a_cubic_and_match_u_at_samples():
    t = np.linspace(0.0, 4.2, 4)
    path = path_from_samples(t, _cubic(t), _cubic_velocity(t))
    tt = np.linspace(0, 4.2, 57)
    np.testing.assert_allclose(path.p(tt), _cubic(tt), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(path.u(tt), _cubic_velocity(tt), rtol=1e-12, atol=1e-12)
    assert path.control_energy() == pytest.approx(_cubic_energy(0.0, 4.2), rel=1e-13)
    # with non-polynomial data the Hermite spline still honours p and u at the samples
    t = np.linspace(0.0, 6.0, 13)
    p = np.stack([np.cos(t), np.sin(2 * t)], axis=-1)
    u = np.stack([-np.sin(t), 2 * np.cos(2 * t)], axis=-1)
    path = path_from_samples(t, p, u)
    np.testing.assert_allclose(path.p(t), p, atol=1e-14)
    np.testing.assert_allclose(path.u(t), u, atol=1e-14)


def test_energy_of_a_piecewise_cubic_is_exact():
    """Exact energy, checked against a fine independent quadrature of the spline."""
    rng = np.random.default_rng(5)
    t = np.sort(rng.uniform(0, 10, 9))
    p = rng.normal(size=(9, 2))
    path = path_from_samples(t, p)
    x, w = np.polynomial.legendre.leggauss(50)
    # the spline is smooth only piecewise: integrate each piece separately
    ref = 0.0
    for a, b in zip(t[:-1], t[1:], strict=True):
        tt = 0.5 * (b - a) * (x + 1) + a
        ref += 0.5 * 0.5 * (b - a) * np.sum(w * np.sum(path.u(tt) ** 2, axis=-1))
    assert path.control_energy() == pytest.approx(ref, rel=1e-13)


def test_two_samples_make_a_straight_segment():
    path = path_from_samples([1.0, 3.0], [[0.0, 0.0], [4.0, -2.0]])
    np.testing.assert_allclose(path.p(2.0), [2.0, -1.0])
    np.testing.assert_allclose(path.u([1.0, 2.5]), [[2.0, -1.0], [2.0, -1.0]])
    # ½ |v|² T = ½ · 5 · 2
    assert path.control_energy() == pytest.approx(5.0, rel=1e-15)


def test_three_samples_make_a_parabola():
    t = np.array([0.0, 1.0, 3.0])
    p = np.stack([t**2, 1 - t], axis=-1)
    path = path_from_samples(t, p)
    np.testing.assert_allclose(path.p(2.0), [4.0, -1.0], atol=1e-13)
    np.testing.assert_allclose(path.u(2.0), [4.0, -1.0], atol=1e-13)


def test_output_shapes():
    path = path_from_samples([0.0, 1.0, 2.0, 3.0], np.zeros((4, 2)))
    assert path.p(0.5).shape == (2,)
    assert path.p([0.5, 1.5]).shape == (2, 2)
    assert path.u(np.zeros((3, 4))).shape == (3, 4, 2)


def test_callables_ellipse():
    rx, ry, om = 10.0, 8.0, 1.3

    def p(t):
        return np.stack([30 + rx * np.cos(om * t), 18 + ry * np.sin(om * t)], axis=-1)

    def u(t):
        return np.stack([-om * rx * np.sin(om * t), om * ry * np.cos(om * t)], axis=-1)

    T = 7.0
    path = path_from_callables(p, u, 0.0, T, knots=301)
    assert path.knots.shape == (301,) and path.knots[-1] == T
    assert path.p(0.0).shape == (2,)
    np.testing.assert_allclose(path.p(0.0), [40.0, 18.0])
    tt = np.linspace(0, T, 11)
    np.testing.assert_array_equal(path.u(tt), u(tt))
    assert path.u(np.zeros((2, 3))).shape == (2, 3, 2)
    s = np.sin(2 * om * T) / (4 * om)
    exact = 0.5 * om**2 * (rx**2 * (T / 2 - s) + ry**2 * (T / 2 + s))
    assert path.control_energy() == pytest.approx(exact, rel=1e-13)


@pytest.mark.parametrize(
    ("t", "p", "u", "match"),
    [
        (
            [[0.0, 1.0]],
            np.zeros((2, 2)),
            None,
            r"^t must be a 1-D array of at least 2 times; .*\(1, 2\)",
        ),
        ([0.0], np.zeros((1, 2)), None, r"^t must be a 1-D array of at least 2 times; .*\(1,\)"),
        (
            [0.0, 1.0, 1.0, 2.0],
            np.zeros((4, 2)),
            None,
            r"^t must be strictly increasing; t\[1\] = 1\.0 is followed by 1\.0",
        ),
        ([0.0, np.nan], np.zeros((2, 2)), None, r"^t must be finite; got \[0\.0, nan\]"),
        (
            [0.0, 1.0, 2.0],
            np.zeros((2, 2)),
            None,
            r"^p must have shape \(3, 2\) to match t; .*\(2, 2\)",
        ),
        ([0.0, 1.0], [[0, 0], [0, "a"]], None, r"^p must hold only numbers; got 'a'"),
        ([0.0, 1.0], np.zeros((2, 2)), np.zeros((2, 3)), r"^u must have shape \(2, 2\) .*\(2, 3\)"),
        ([0.0, 1.0], np.zeros((2, 2)), [[0, 0], [np.inf, 0]], r"^u must be finite"),
    ],
)
def test_path_from_samples_rejects_bad_input(t, p, u, match):
    with pytest.raises(InputError, match=match):
        path_from_samples(t, p, u)


def _write(tmp_path, text, name="traj.csv"):
    f = tmp_path / name
    f.write_text(text, encoding="utf-8")
    return f


def test_read_csv_without_u(tmp_path):
    f = _write(tmp_path, "t,x,y\n0,1,2\n0.5, 1.5 ,2.5\n\n1,2,3\n")
    t, p, u = read_trajectory_csv(f)
    np.testing.assert_array_equal(t, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(p, [[1, 2], [1.5, 2.5], [2, 3]])
    assert u is None


def test_read_csv_with_u_and_extra_columns_in_any_order(tmp_path):
    f = _write(tmp_path, " uy, trace_MSigma,t,x,y,ux\n4,9,0,1,2,3\n8,9,1,5,6,7\n")
    t, p, u = read_trajectory_csv(str(f))
    np.testing.assert_array_equal(t, [0.0, 1.0])
    np.testing.assert_array_equal(p, [[1, 2], [5, 6]])
    np.testing.assert_array_equal(u, [[3, 4], [7, 8]])
    # only one of ux, uy is refused, not silently ignored (issue 11)
    f = _write(tmp_path, "t,x,y,ux\n0,1,2,3\n1,5,6,7\n")
    with pytest.raises(InputError, match="columns ux,uy go together; the header has ux without uy"):
        read_trajectory_csv(f)


def test_read_csv_round_trips_what_savetxt_writes(tmp_path):
    rng = np.random.default_rng(6)
    data = np.column_stack([np.cumsum(rng.uniform(0.1, 1, 20)), rng.normal(size=(20, 5))])
    f = tmp_path / "t.csv"
    np.savetxt(f, data, delimiter=",", header="t,x,y,ux,uy,trace_MSigma", comments="", fmt="%.17g")
    t, p, u = read_trajectory_csv(f)
    np.testing.assert_array_equal(t, data[:, 0])
    np.testing.assert_array_equal(p, data[:, 1:3])
    np.testing.assert_array_equal(u, data[:, 3:5])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", r"^trajectory '.*bad\.csv' is empty; expected a header t,x,y"),
        ("\n \n", r"^trajectory '.*bad\.csv' is empty"),
        (
            "t,x\n0,1\n1,2\n",
            r"^trajectory '.*bad\.csv' must have columns t,x,y; missing y in header",
        ),
        (
            "time,x,z\n0,1,2\n",
            r"must have columns t,x,y; missing t,y in header \['time', 'x', 'z'\]",
        ),
        ("t,x,y\n0,1,2\n1,2\n", r"^trajectory '.*bad\.csv' line 3 has 2 values; the header has 3"),
        (
            "t,x,y\n0,1,2\n1,2,abc\n",
            r"^trajectory '.*bad\.csv' line 3, column y: 'abc' is not a number",
        ),
        (
            "t,x,y\n0,1,2\n1,nan,3\n",
            r"^trajectory '.*bad\.csv' line 3, column x: 'nan' is not finite",
        ),
        ("t,x,y\n0,1,2\n", r"^trajectory '.*bad\.csv' needs at least 2 rows; it has 1"),
        ("t,x,y\n", r"needs at least 2 rows; it has 0"),
        (
            "t,x,y\n0,1,2\n2,1,2\n1,1,2\n",
            r"^trajectory '.*bad\.csv': column t must be strictly increasing; "
            r"t\[1\] = 2\.0 is followed by 1\.0",
        ),
    ],
)
def test_read_csv_rejects_bad_files(tmp_path, text, match):
    f = _write(tmp_path, text, "bad.csv")
    with pytest.raises(InputError, match=match) as info:
        read_trajectory_csv(f)
    assert info.value.param == "trajectory"
    assert "\n" not in str(info.value)


def test_read_csv_missing_or_unreadable(tmp_path):
    with pytest.raises(
        InputError, match=r"^trajectory cannot read '.*nowhere\.csv': .*No such file"
    ):
        read_trajectory_csv(tmp_path / "nowhere.csv")
    with pytest.raises(InputError, match=r"^trajectory cannot read '.*'"):
        read_trajectory_csv(tmp_path)  # a directory
    f = tmp_path / "latin1.csv"
    f.write_bytes(b"t,x,y\n0,1,\xe9\n")
    with pytest.raises(InputError, match=r"^trajectory cannot read '.*latin1\.csv': .*utf-8"):
        read_trajectory_csv(f)


# ------------------------------------------------------------------ issue 11: odd CSV files


def test_read_csv_accepts_a_byte_order_mark(tmp_path):
    f = tmp_path / "bom.csv"
    f.write_text("t,x,y\n0,1,2\n1,2,3\n", encoding="utf-8-sig")
    assert f.read_bytes().startswith(b"\xef\xbb\xbf")
    t, p, u = read_trajectory_csv(f)
    np.testing.assert_array_equal(t, [0.0, 1.0])
    np.testing.assert_array_equal(p, [[1, 2], [2, 3]])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("t,x,y,t\n0,1,2,0\n1,2,3,1\n", r"column 't' appears twice in the header"),
        ("t,x,y,note,note\n0,1,2,a,b\n1,2,3,c,d\n", r"column 'note' appears twice"),
        ("t,x,y,uy\n0,1,2,3\n1,2,3,4\n", r"columns ux,uy go together; the header has uy without"),
        ("t,x,y\n0,1," + "1" * 140_000 + "\n", r"line 2: not CSV: field larger than field limit"),
        ("t,x,y\n0,1,\x002\n1,2,3\n", r"line 2, column y: '\\x002' is not a number"),
        ("t,x,y\n0,1,2\n1,2," + "9" * 400 + "\n", r"line 3, column y: '9{40}'\.\.\. \(400 ch"),
    ],
)
def test_read_csv_refuses_duplicate_or_partial_columns_and_huge_fields(tmp_path, text, match):
    f = _write(tmp_path, text, "odd.csv")
    with pytest.raises(InputError, match=match) as info:
        read_trajectory_csv(f)
    assert "\n" not in str(info.value) and len(str(info.value)) < 400
