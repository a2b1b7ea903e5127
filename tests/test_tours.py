"""methods/tours.py: the one shortest-tour solver, against brute force and its own rules."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from fieldwatch.methods.tours import distances, nearest, shortest_tour


def _length(D: np.ndarray, order) -> float:
    order = list(order)
    return float(sum(D[a, b] for a, b in zip(order, order[1:] + order[:1], strict=True)))


@pytest.mark.parametrize("k", [1, 2, 3, 5, 7])
def test_every_order_tried_gives_the_brute_force_length(k):
    rng = np.random.default_rng(k)
    for _ in range(10):
        D = distances(rng.uniform(0, 10, (k, 2)))
        order = shortest_tour(D, 0, exhaustive_max=k)
        assert order[0] == 0 and sorted(order) == list(range(k))
        best = min(_length(D, (0, *p)) for p in itertools.permutations(range(1, k)))
        assert _length(D, order) == pytest.approx(best, rel=1e-14)


def test_two_opt_never_lengthens_nearest_neighbour_and_untangles_a_crossing():
    rng = np.random.default_rng(3)
    for _ in range(20):
        D = distances(rng.uniform(0, 10, (12, 2)))
        plain = shortest_tour(D, 0, exhaustive_max=0)
        improved = shortest_tour(D, 0, exhaustive_max=0, two_opt_max=12)
        assert _length(D, improved) <= _length(D, plain) + 1e-12
    # a square's nearest-neighbour tour from a corner is the square itself; 2-opt keeps it
    square = distances(np.array([[0.0, 0.0], [1, 0], [1, 1], [0, 1]]))
    assert _length(square, shortest_tour(square, 0, exhaustive_max=0, two_opt_max=4)) == 4.0


def test_ties_keep_the_first_order_and_tie_widens_them():
    # a square from corner 0: 0-1-2-3 and 0-3-2-1 have the same length; the first is kept
    D = distances(np.array([[0.0, 0.0], [1, 0], [1, 1], [0, 1]]))
    assert list(shortest_tour(D, 0)) == [0, 1, 2, 3]
    L = np.array([[0, 1, 5, 1.0], [1, 0, 1, 5], [5, 1, 0, 1], [1, 5, 1, 0]])
    L2 = L.copy()
    L2[0, 3] = 1.0 - 1e-13  # the leg 0 -> 3 only: 0-1-2-3 is 4, 0-3-2-1 is 4 - 1e-13
    assert list(shortest_tour(L2, 0)) == [0, 3, 2, 1]
    assert list(shortest_tour(L2, 0, tie=1e-12)) == [0, 1, 2, 3]


def test_nearest_takes_the_lowest_index_on_a_tie():
    points = np.array([[1.0, 0.0], [0.0, 1.0], [5.0, 5.0]])
    assert nearest(points, np.zeros(2)) == 0
