"""The shortest closed tour through a few points: the one implementation every method uses.

The loops of the starts (:mod:`.starts`), of the baselines (:mod:`.baselines`), of the
indirect method's candidates (:mod:`.indirect`), of the periodic method's starts and the
routed loops round a site's obstacles (:mod:`.routes`) all visit points (basis centres,
a part's centres, random points) in the order of a short closed tour. Which tour is
found depends on three choices, which each caller states:

- ``exhaustive_max``: up to this many points every order is tried (the shortest wins;
  of orders within ``tie`` of each other, the first in ``itertools.permutations``' order);
- above it, nearest neighbour from the first point (ties to the lowest index), improved
  by 2-opt when there are at most ``two_opt_max`` points (a bounded number of passes);
- ``tie``: how much shorter (absolute) a later order must be to replace an earlier one.

The callers keep the choices they had, so that every method's starts, and so its answers,
stay as they were: the start library and the periodic starts try every order up to 7
points and use 2-opt up to :data:`~fieldwatch.methods.starts.TWO_OPT_MAX`; the
baselines, the indirect method and the routes every order up to 8, nearest neighbour
beyond.
"""

from __future__ import annotations

import itertools

import numpy as np

#: 2-opt passes at most (each O(k²), the length change of a move in O(1))
TWO_OPT_PASSES = 20


def distances(points: np.ndarray) -> np.ndarray:
    """The Euclidean distance matrix of ``points`` (shape (k, 2) -> (k, k))."""
    points = np.asarray(points, dtype=float)
    return np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)


def nearest(points: np.ndarray, start: np.ndarray) -> int:
    """Index of the point nearest ``start`` (the lowest on a tie)."""
    return int(np.argmin(np.linalg.norm(np.asarray(points) - np.asarray(start), axis=1)))


def shortest_tour(
    lengths: np.ndarray,
    first: int,
    *,
    exhaustive_max: int = 8,
    two_opt_max: int | None = None,
    tie: float = 0.0,
) -> np.ndarray:
    """Order of the ``k`` points of a closed tour that begins at ``first``.

    Parameters
    ----------
    lengths : ndarray, shape (k, k)
        ``lengths[a, b]``: the length of the leg from point ``a`` to point ``b``
        (Euclidean: :func:`distances`; round obstacles: route lengths, ``inf`` where none).
    first : int
        The tour's first point.
    exhaustive_max : int
        Every order is tried for up to this many points.
    two_opt_max : int, optional
        Above ``exhaustive_max``, nearest neighbour is improved by 2-opt for up to this many
        points (None: never).
    tie : float
        A later order replaces the best so far only when shorter by more than this.

    Returns
    -------
    ndarray of int, shape (k,)
        A permutation of ``range(k)`` beginning with ``first``.
    """
    L = np.asarray(lengths, dtype=float)
    k = L.shape[0]
    rest = [i for i in range(k) if i != first]
    if k <= exhaustive_max:
        best, best_length = (first, *rest), np.inf
        for perm in itertools.permutations(rest):
            order = (first, *perm)
            length = float(np.sum(L[list(order), list(perm) + [first]]))
            if length < best_length - tie:
                best, best_length = order, length
        return np.array(best, dtype=int)
    order = [first]
    left = np.ones(k, dtype=bool)
    left[first] = False
    for _ in range(k - 1):
        nxt = int(np.argmin(np.where(left, L[order[-1]], np.inf)))
        order.append(nxt)
        left[nxt] = False
    tour = np.array(order, dtype=int)
    if two_opt_max is None or k > two_opt_max:
        return tour
    for _ in range(TWO_OPT_PASSES):  # reverse tour[i..j] where it shortens the tour
        improved = False
        for i in range(1, k - 1):
            a, b = tour[i - 1], tour[i]
            for j in range(i + 1, k):
                c, d = tour[j], tour[(j + 1) % k]
                if L[a, c] + L[b, d] < L[a, b] + L[c, d] - 1e-12:
                    tour[i : j + 1] = tour[i : j + 1][::-1]
                    a, b = tour[i - 1], tour[i]
                    improved = True
        if not improved:
            break
    return tour
