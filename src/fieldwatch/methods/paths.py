"""The easing curves every method's plain starts are built from, each written once.

A flight "rest to rest" from ``a`` to ``b`` over ``[t0, t0 + T]`` is
``a + s(x) (b − a)`` with ``x = (t − t0) / T``: its velocity vanishes at both
ends, so it joins a stay or a loop without a jump in ``u``.

Between the nodes of the gradient method's grid a path is piecewise quadratic
(:func:`team_positions`): the gradient method's separation and the site penalty
(:mod:`fieldwatch.methods.obstacles`) sample it there.
"""

from __future__ import annotations

import numpy as np


def smoothstep(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic ``s = 3x² − 2x³`` on ``x`` clipped to [0, 1], and ``ds/dx``.

    The rest-to-rest curve of least ``∫ s''²``, i.e. least control effort for
    a double integrator; its peak slope is 1.5 (at ``x = 1/2``).
    """
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    return x * x * (3 - 2 * x), 6 * x * (1 - x)


def smootherstep(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quintic ``s = 10x³ − 15x⁴ + 6x⁵`` on ``x`` clipped to [0, 1], and ``ds/dx``.

    Zero slope *and* curvature at both ends (a ``u`` that starts and stops
    smoothly, for the indirect method's BVP guesses); peak slope 1.875.
    """
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    return x**3 * (10 - 15 * x + 6 * x**2), 30 * x**2 * (1 - x) ** 2


def team_positions(p: np.ndarray, u: np.ndarray, dt: float, samples: int, xp=np):
    """A team's piecewise-quadratic paths at ``samples`` points per step (nodes included).

    ``p, u`` of shape (N + 1, m, 2) at the nodes; returns shape (N·samples + 1, m, 2).
    """
    tau = xp.arange(samples) / samples * dt  # offsets within a step
    a = (u[1:] - u[:-1]) / (2.0 * dt)  # p(t_k + τ) = p_k + τ u_k + τ² a_k
    q = (p[:-1, None] + tau[None, :, None, None] * u[:-1, None]
         + (tau**2)[None, :, None, None] * a[:, None])
    return xp.concatenate([q.reshape(-1, *p.shape[1:]), p[-1:]], axis=0)
