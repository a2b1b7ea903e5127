"""Packing of symmetric matrices: pack/unpack, duplication, selection, trace weights."""

from __future__ import annotations

import numpy as np
import pytest

from fieldwatch.model.symmetric import (
    duplication,
    pack,
    packed_size,
    selection,
    trace_weights,
    triu,
    unpack,
)

SIZES = [1, 2, 3, 5]


def _random_symmetric(rng, n, batch=()):
    X = rng.normal(size=batch + (n, n))
    return X + np.swapaxes(X, -1, -2)


def test_packed_size():
    assert [packed_size(n) for n in range(1, 6)] == [1, 3, 6, 10, 15]


@pytest.mark.parametrize("n", SIZES)
def test_pack_is_the_row_major_upper_triangle(n):
    S = np.arange(n * n, dtype=float).reshape(n, n)
    expected = [S[i, j] for i in range(n) for j in range(i, n)]
    np.testing.assert_array_equal(pack(S), expected)


@pytest.mark.parametrize("n", SIZES)
def test_unpack_inverts_pack_with_batches(n):
    rng = np.random.default_rng(n)
    S = _random_symmetric(rng, n, batch=(4, 3))
    s = pack(S)
    assert s.shape == (4, 3, packed_size(n))
    np.testing.assert_array_equal(unpack(s, n), S)
    s2 = rng.normal(size=(7, packed_size(n)))
    np.testing.assert_array_equal(pack(unpack(s2, n)), s2)
    U = unpack(s2, n)
    np.testing.assert_array_equal(U, np.swapaxes(U, -1, -2))


@pytest.mark.parametrize("n", SIZES)
def test_duplication_and_selection(n):
    rng = np.random.default_rng(10 + n)
    m = packed_size(n)
    D, E = duplication(n), selection(n)
    assert D.shape == (n * n, m) and E.shape == (m, n * n)
    for _ in range(3):
        S = _random_symmetric(rng, n)
        np.testing.assert_array_equal(D @ pack(S), S.reshape(-1))
        np.testing.assert_array_equal(E @ S.reshape(-1), pack(S))
    np.testing.assert_array_equal(E @ D, np.eye(m))
    # D E mirrors the upper triangle of any matrix: a projection
    P = D @ E
    np.testing.assert_array_equal(P @ P, P)
    assert not D.flags.writeable and not E.flags.writeable


@pytest.mark.parametrize("n", SIZES)
def test_trace_weights(n):
    rng = np.random.default_rng(20 + n)
    M = _random_symmetric(rng, n)
    w = trace_weights(M)
    assert w.shape == (packed_size(n),)
    for _ in range(3):
        S = _random_symmetric(rng, n)
        assert w @ pack(S) == pytest.approx(np.trace(M @ S), rel=1e-12, abs=1e-12)
    # batched: tr(M S_k) for a stack of S
    Ss = _random_symmetric(rng, n, batch=(5,))
    np.testing.assert_allclose(pack(Ss) @ w, np.einsum("ij,kji->k", M, Ss), rtol=1e-12)


def test_triu_is_cached_and_read_only():
    i, j = triu(4)
    assert triu(4)[0] is i
    assert not i.flags.writeable and not j.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        i[0] = 1
