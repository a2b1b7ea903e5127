"""Packing of symmetric matrices as their upper triangles.

Σ and Λ are symmetric (n, n) matrices; the ODEs carry only their
``k = n (n + 1) / 2`` upper-triangle entries, row by row
(``numpy.triu_indices`` order). All functions accept a leading batch shape.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


def packed_size(n: int) -> int:
    """Number of upper-triangle entries of an (n, n) matrix."""
    return n * (n + 1) // 2


@lru_cache(maxsize=64)
def triu(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of the upper triangle (read-only arrays)."""
    i, j = np.triu_indices(n)
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


def pack(S: np.ndarray) -> np.ndarray:
    """Upper triangle of ``S``: shape (..., n, n) -> (..., k)."""
    S = np.asarray(S)
    i, j = triu(S.shape[-1])
    return S[..., i, j]


def unpack(s: np.ndarray, n: int) -> np.ndarray:
    """Symmetric matrix from its upper triangle: shape (..., k) -> (..., n, n)."""
    s = np.asarray(s)
    i, j = triu(n)
    S = np.empty(s.shape[:-1] + (n, n), dtype=s.dtype)
    S[..., i, j] = s
    S[..., j, i] = s
    return S


@lru_cache(maxsize=64)
def duplication(n: int) -> np.ndarray:
    """Matrix D, shape (n*n, k), with ``vec(S) = D @ pack(S)`` for symmetric S.

    ``vec`` is row-major (``S.reshape(-1)``).
    """
    i, j = triu(n)
    D = np.zeros((n * n, packed_size(n)))
    k = np.arange(packed_size(n))
    D[i * n + j, k] = 1.0
    D[j * n + i, k] = 1.0
    D.setflags(write=False)
    return D


@lru_cache(maxsize=64)
def selection(n: int) -> np.ndarray:
    """Matrix E, shape (k, n*n), with ``pack(S) = E @ vec(S)``."""
    i, j = triu(n)
    E = np.zeros((packed_size(n), n * n))
    E[np.arange(packed_size(n)), i * n + j] = 1.0
    E.setflags(write=False)
    return E


def trace_weights(M: np.ndarray) -> np.ndarray:
    """Vector w, shape (k,), with ``tr(M S) = w @ pack(S)`` for symmetric M and S.

    Diagonal entries carry ``M_ii``, off-diagonal ones ``2 M_ij``.
    """
    M = np.asarray(M, dtype=float)
    n = M.shape[0]
    i, j = triu(n)
    return np.where(i == j, 1.0, 2.0) * M[i, j]


@lru_cache(maxsize=64)
def basis_matrices(n: int) -> np.ndarray:
    """Symmetric matrices ``B_l`` with ``S = Σ_l pack(S)_l B_l``, shape (k, n, n).

    The Jacobian of a linear map ``L`` of symmetric matrices in packed
    coordinates has columns ``pack(L(B_l))``.
    """
    B = unpack(np.eye(packed_size(n)), n)
    B.setflags(write=False)
    return B
