"""A team's geometry: the distances between its robots along a path.

A team of m robots (``docs/model.md``, "A team of m robots") flies ``p`` of shape
``(N, m, 2)``; a minimum separation ``d`` asks ``‖p_i(t) − p_j(t)‖ ≥ d`` for every pair
at every time, not only at the samples.
"""

from __future__ import annotations

import numpy as np

from .problem import Problem
from .trajectory import path_from_samples

#: points per step at which a returned path's separation is checked (each robot's
#: path is a cubic on a step, so their distance is smooth there)
SEPARATION_SAMPLES = 16


def pair_distances(q: np.ndarray, xp=np) -> np.ndarray:
    """Distances between every two robots, shape (..., m, 2) -> (..., m (m − 1) / 2).

    ``xp`` is the array module (NumPy, or ``jax.numpy`` inside a traced cost).
    """
    m = q.shape[-2]
    i, j = np.triu_indices(m, 1)
    return xp.sqrt(xp.sum((q[..., i, :] - q[..., j, :]) ** 2, axis=-1))


def least_separation(problem: Problem, t: np.ndarray, p: np.ndarray, u: np.ndarray) -> float:
    """The least distance between two robots on the path through the samples.

    The path is the cubic Hermite spline through ``t, p, u`` (shapes (N,), (N, m, 2),
    (N, m, 2)), sampled at :data:`SEPARATION_SAMPLES` points per step and at ``t[-1]``.
    """
    path = path_from_samples(t, p, u)
    k = np.arange(t.size - 1)[:, None] + np.arange(SEPARATION_SAMPLES)[None] / SEPARATION_SAMPLES
    tt = np.interp(np.append(k.ravel(), t.size - 1), np.arange(t.size), t)
    return float(np.min(pair_distances(path.p(tt))))
