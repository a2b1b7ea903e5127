"""The Strang-split discrete filter: NumPy (batched) and JAX.

One step ``Δ`` of the Riccati equation (6) of Lan & Schwager (MODEL.md, Theorem 2
/ Remark 1),

.. math::
    \\dot Σ = A Σ + Σ A^T − Σ C(p)^T R^{-1} C(p) Σ + Q,

split symmetrically (Strang) into the exact flows of its two parts:

.. math::
    Σ ← F Σ F^T + Q_{Δ/2}\\quad (F = e^{AΔ/2}),\\qquad
    Σ ← Σ − \\frac{Σ c^T c Σ}{c Σ c^T + R/Δ}\\quad (c = C(p_{k+½})),\\qquad
    Σ ← F Σ F^T + Q_{Δ/2}.

The prediction is the exact flow of ``Σ̇ = AΣ + ΣAᵀ + Q`` over ``Δ/2``
(``(F, Q_{Δ/2})`` by Van Loan: :func:`.kalman.discretize`, or
:func:`.kalman.discretize_jax` where it is differentiated); the update is the
exact flow of ``Σ̇ = −ΣCᵀR⁻¹CΣ`` over ``Δ`` with ``C`` frozen at the step's
midpoint, the Kalman update of one reading averaged over ``Δ`` (noise
``R/Δ``). A team's ``m`` readings are the rank-m update
``Σ − ΣHᵀ(HΣHᵀ + R/Δ)⁻¹HΣ`` (H: rows ``C(p_j)``). Σ stays symmetric positive
definite and the splitting is second order in Δ (docs/model.md, "The gradient
method's discrete problem").

- :func:`predict`: ``F Σ Fᵀ + Q_h``, ``Σ ∘ f fᵀ + Q_h`` for a diagonal F (O(n²));
  NumPy or JAX, one Σ or a stack of them.
- :func:`step`: one Strang step in JAX (the rank-one or the team's rank-m update,
  symmetrised before the second half prediction), and ``tr(MΣ)`` after it: the
  recursion of the gradient method's ``J_Δ`` (:mod:`fieldwatch.methods.gradient_cost`)
  and of the periodic lap map (:mod:`fieldwatch.methods.periodic_gradient`).
- :func:`step_batched`: the same step in NumPy, over a stack of Σ
  (:func:`fieldwatch.methods.periodic.lap_contraction`).
- :class:`Stepper`: the pieces in NumPy over a stack of paths, for the baselines'
  screening and greedy rollouts (:mod:`fieldwatch.methods.baselines`).
"""

from __future__ import annotations

import numpy as np

from .kalman import discretize
from .problem import Problem


def predict(Sigma, F, Qh, diagonal: bool = False):
    """``F Σ Fᵀ + Q_h``; for a ``diagonal`` F, ``Σ ∘ f fᵀ + Q_h`` (f its diagonal).

    NumPy or JAX arrays; ``Sigma`` of shape (n, n) or a stack (B, n, n).
    """
    if diagonal:  # F Σ Fᵀ = Σ ∘ f fᵀ for a diagonal F
        f = F.diagonal()
        return Sigma * (f[:, None] * f[None, :]) + Qh
    return F @ Sigma @ F.T + Qh


def update(Sigma, c, r):
    """The reading ``c`` (n,) with noise ``r`` (JAX): ``Σ − ΣcᵀcΣ / (cΣcᵀ + r)``."""
    import jax.numpy as jnp

    v = Sigma @ c  # Σ cᵀ
    return Sigma - jnp.outer(v, v) / (c @ v + r)  # Σ − ΣcᵀcΣ / (cΣcᵀ + R/Δ)


def team_update(Sigma, H, R):
    """The readings ``H`` (m, n) with noise covariance ``R`` (m, m) at once (JAX):
    ``Σ − ΣHᵀ(HΣHᵀ + R)⁻¹HΣ``."""
    import jax.numpy as jnp

    V = Sigma @ H.T  # Σ Hᵀ, (n, m)
    S = H @ V + R  # H Σ Hᵀ + R/Δ
    return Sigma - V @ jnp.linalg.solve(S, V.T)  # Σ − ΣHᵀ (HΣHᵀ + R/Δ)⁻¹ HΣ


def step(Sigma, c, F, Qh, r, M, diagonal: bool = False):
    """One Strang step (JAX): half prediction, the reading(s) at the midpoint, half prediction.

    Parameters
    ----------
    Sigma : array, shape (n, n)
    c : array, shape (n,), or a team's H, shape (m, n)
        The row(s) ``C(p)`` at the step's midpoint.
    F, Qh : array, shape (n, n)
        ``(e^{AΔ/2}, Q_{Δ/2})``.
    r : float, or a team's array of shape (m, m)
        ``R/Δ``.
    M : array, shape (n, n)
        Symmetric.
    diagonal : bool
        F is diagonal (:func:`predict`).

    Returns
    -------
    Sigma : array, shape (n, n)
        Σ a step later.
    trace : scalar
        ``tr(MΣ)`` of it.
    """
    import jax.numpy as jnp

    Sigma = predict(Sigma, F, Qh, diagonal)
    Sigma = team_update(Sigma, c, r) if c.ndim == 2 else update(Sigma, c, r)
    Sigma = predict(0.5 * (Sigma + Sigma.T), F, Qh, diagonal)
    return Sigma, jnp.sum(M * Sigma)  # tr(MΣ) for symmetric M


def update_batched(Sigma: np.ndarray, c: np.ndarray, r) -> np.ndarray:
    """:func:`update` over a stack (NumPy): ``Sigma`` (B, n, n), ``c`` (B, n), ``r`` scalar."""
    Sc = np.einsum("bij,bj->bi", Sigma, c)  # Σ cᵀ
    s = r + np.einsum("bi,bi->b", c, Sc)  # R/h + c Σ cᵀ
    return Sigma - Sc[:, :, None] * Sc[:, None, :] / s[:, None, None]


def step_batched(Sigma: np.ndarray, c: np.ndarray, F, Qh, r, diagonal: bool = False):
    """:func:`step` over a stack (NumPy), without the trace: ``Sigma`` (B, n, n), ``c``
    (B, n)."""
    Sigma = update_batched(predict(Sigma, F, Qh, diagonal), c, r)
    return predict(0.5 * (Sigma + np.swapaxes(Sigma, 1, 2)), F, Qh, diagonal)


class Stepper:
    """Exact predictions over ``h/2`` and ``h``, and the reading update, batched over paths
    (NumPy, ``Sigma`` of shape (B, n, n)); not symmetrised between the pieces."""

    def __init__(self, problem: Problem, h: float):
        if problem.m == 1:
            self.r = problem.R / h  # variance of a reading averaged over h
        else:  # a team's readings whitened: W (R/h) Wᵀ = I
            self.W = np.linalg.inv(np.linalg.cholesky(problem.R_matrix / h))
        self.F2, self.Q2 = discretize(problem.A, problem.Q, h / 2)
        self.F1, self.Q1 = discretize(problem.A, problem.Q, h)
        # tr(M (F Σ Fᵀ + Q)) = tr(FᵀMF Σ) + tr(MQ): the trace half a step ahead without Σ
        self.MF = (self.F2.T @ problem.M @ self.F2).T.ravel()
        self.MQ = float(np.sum(problem.M * self.Q2))
        self.diagonal = np.allclose(self.F1, np.diag(np.diag(self.F1)), rtol=0, atol=0)

    def half(self, Sigma: np.ndarray) -> np.ndarray:
        return predict(Sigma, self.F2, self.Q2, self.diagonal)

    def full(self, Sigma: np.ndarray) -> np.ndarray:
        return predict(Sigma, self.F1, self.Q1, self.diagonal)

    def update(self, Sigma: np.ndarray, c: np.ndarray) -> np.ndarray:
        """The reading rows ``c`` (B, n), noise ``R/h``."""
        return update_batched(Sigma, c, self.r)

    def update_team(self, Sigma: np.ndarray, H: np.ndarray) -> np.ndarray:
        """A team's m readings at once, ``H`` of shape (B, m, n): the rank-m update
        ``Σ − ΣHᵀ(HΣHᵀ + R/h)⁻¹HΣ``, as m rank-one updates of the whitened rows ``W H``
        (whose noises are independent, of unit variance)."""
        Hw = np.einsum("ij,bjn->bin", self.W, H)
        for i in range(Hw.shape[1]):
            Sigma = update_batched(Sigma, Hw[:, i], 1.0)
        return Sigma

    def trace_after_half(self, Sigma: np.ndarray) -> np.ndarray:
        """``tr(MΣ)`` half a step ahead of ``Sigma`` (B, n, n), without predicting it."""
        return Sigma.reshape(Sigma.shape[0], -1) @ self.MF + self.MQ
