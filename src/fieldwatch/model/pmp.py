"""Pontryagin's necessary conditions (16) as a two-point boundary value problem.

With weights ``w_u`` (control) and ``M`` (weighted, see :mod:`fieldwatch.model.problem`)
the Hamiltonian (8) is

.. math:: H = \\operatorname{tr}(\\dot Σ Λ) + λ^T u + \\tfrac{w_u}{2}\\|u\\|^2
              + \\operatorname{tr}(MΣ)\\ [\\text{running cost only}],

minimised by ``u = −λ / w_u``, and eq. (16) reads, with ``S = CᵀR⁻¹C`` and
``F = A − ΣS``::

    Σ̇ = AΣ + ΣAᵀ − ΣSΣ + Q                 Σ(t0) = Σ0
    ṗ = −λ / w_u                           p(t0) = p0
    Λ̇ = −FᵀΛ − ΛF − M                      Λ(tf) = 0      (running, eq. (4))
    Λ̇ = −FᵀΛ − ΛF                          Λ(tf) = M      (terminal, eq. (5))
    λ̇ = (2/R) (∂C/∂p) ΣΛΣ Cᵀ               λ(tf) = 0

The unknown ``y`` of ``scipy.integrate.solve_bvp`` stacks, per mesh column,
``[pack(Σ) (k), p (2), pack(Λ) (k), λ (2)]`` with ``k = n(n+1)/2``
(:mod:`fieldwatch.model.symmetric`). Everything here is vectorised over columns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import Problem
from .symmetric import basis_matrices, pack, packed_size, unpack


@dataclass(frozen=True)
class Layout:
    """Slices of the stacked BVP state for ``n`` basis functions."""

    n: int

    @property
    def packed(self) -> int:
        return packed_size(self.n)

    @property
    def size(self) -> int:
        return 2 * self.packed + 4

    @property
    def Sigma(self) -> slice:
        return slice(0, self.packed)

    @property
    def p(self) -> slice:
        return slice(self.packed, self.packed + 2)

    @property
    def Lam(self) -> slice:
        return slice(self.packed + 2, 2 * self.packed + 2)

    @property
    def lam(self) -> slice:
        return slice(2 * self.packed + 2, 2 * self.packed + 4)

    def split(self, y: np.ndarray):
        """``Sigma (k, n, n), p (k, 2), Lam (k, n, n), lam (k, 2)`` from ``y (size, k)``."""
        yt = np.asarray(y).T
        return (
            unpack(yt[:, self.Sigma], self.n),
            yt[:, self.p],
            unpack(yt[:, self.Lam], self.n),
            yt[:, self.lam],
        )

    def stack(self, Sigma, p, Lam, lam) -> np.ndarray:
        """Inverse of :meth:`split`: ``y`` of shape (size, k)."""
        return np.concatenate([pack(Sigma), p, pack(Lam), lam], axis=-1).T


def _sym(X: np.ndarray) -> np.ndarray:
    return X + np.swapaxes(X, -1, -2)


class NecessaryConditions:
    """Right-hand side, Jacobians and boundary conditions of eq. (16) for one problem.

    Parameters
    ----------
    problem : Problem
    """

    def __init__(self, problem: Problem):
        self.problem = problem
        self.layout = Layout(problem.n)
        self.running = problem.cost == "running"
        self._B = basis_matrices(problem.n)

    # -- pieces ---------------------------------------------------------------
    def _basis(self, p: np.ndarray):
        b = self.problem.basis
        return b.C(p), b.dC_dp(p)

    def control(self, lam: np.ndarray) -> np.ndarray:
        """``u = −λ / w_u``, the minimiser of H."""
        return -lam / self.problem.control_weight

    # -- right-hand side ------------------------------------------------------
    def rhs(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        """``dy/dt``, shape (size, k), for ``y`` of shape (size, k)."""
        pr, L = self.problem, self.layout
        Sigma, p, Lam, lam = L.split(y)
        C, dC = self._basis(p)  # (k, n), (k, 2, n)
        R = pr.R
        h = np.einsum("kij,kj->ki", Sigma, C)  # Σ Cᵀ
        AS = pr.A @ Sigma
        dSigma = AS + np.swapaxes(AS, -1, -2) - h[:, :, None] * h[:, None, :] / R + pr.Q
        F = pr.A - h[:, :, None] * C[:, None, :] / R  # A − Σ S
        FtL = np.swapaxes(F, -1, -2) @ Lam
        dLam = -(FtL + np.swapaxes(FtL, -1, -2))
        if self.running:
            dLam = dLam - pr.M
        W = Sigma @ Lam @ Sigma
        dlam = (2.0 / R) * np.einsum("kan,knm,km->ka", dC, W, C)
        return L.stack(dSigma, self.control(lam), dLam, dlam)

    def rhs_jacobian(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        """``∂(dy/dt)/∂y``, shape (size, size, k), in solve_bvp's layout."""
        pr, L = self.problem, self.layout
        R = pr.R
        B = self._B[:, None]  # (k, 1, n, n): packed basis of symmetric matrices
        Sigma, p, Lam, lam = L.split(y)
        k = Sigma.shape[0]
        C, dC = self._basis(p)
        d2C = pr.basis.d2C_dp2(p)  # (k, 2, 2, n)
        h = np.einsum("kij,kj->ki", Sigma, C)  # ΣCᵀ
        S = C[:, :, None] * C[:, None, :] / R  # CᵀR⁻¹C
        F = pr.A - Sigma @ S
        Ft = np.swapaxes(F, -1, -2)
        # dS/dp_j = (∂_jCᵀ C + Cᵀ ∂_jC) / R, shape (k, 2, n, n)
        dS = _sym(dC[:, :, :, None] * C[:, None, None, :]) / R
        g = np.einsum("kij,kaj->kai", Sigma, dC)  # Σ ∂_aCᵀ, (k, 2, n)
        W = Sigma @ Lam @ Sigma
        LS = Lam @ Sigma

        J = np.zeros((L.size, L.size, k))

        def put(rows: slice, cols: slice, block: np.ndarray) -> None:
            # block: (k, rows, cols)
            J[rows, cols, :] = np.moveaxis(block, 0, -1)

        # Σ̇: dΣ ↦ F dΣ + dΣ Fᵀ ; ∂/∂p_j = −Σ dS_j Σ = −(g_j hᵀ + h g_jᵀ)/R
        put(L.Sigma, L.Sigma, np.moveaxis(pack(F @ B + B @ Ft), 0, -1))
        dSig_dp = -_sym(g[:, :, :, None] * h[:, None, None, :]) / R  # (k, 2, n, n)
        put(L.Sigma, L.p, np.swapaxes(pack(dSig_dp), 1, 2))
        # ṗ = −λ / w_u
        J[L.p, L.lam, :] = (-np.eye(2) / pr.control_weight)[:, :, None]
        # Λ̇: dΛ ↦ −FᵀdΛ − dΛF ; dΣ ↦ S dΣ Λ + Λ dΣ S ; dp_j ↦ dS_j ΣΛ + ΛΣ dS_j
        put(L.Lam, L.Lam, np.moveaxis(pack(-(Ft @ B) - B @ F), 0, -1))
        put(L.Lam, L.Sigma, np.moveaxis(pack(_sym(S @ B @ Lam)), 0, -1))
        put(L.Lam, L.p, np.swapaxes(pack(_sym(dS @ Sigma[:, None] @ Lam[:, None])), 1, 2))
        # λ̇_a = (2/R) ∂_aC W Cᵀ with W = ΣΛΣ
        #   dΣ ↦ (2/R) [∂_aC dΣ ΛΣCᵀ + ∂_aC ΣΛ dΣ Cᵀ]
        #   dΛ ↦ (2/R) ∂_aC Σ dΛ Σ Cᵀ
        #   dp_b ↦ (2/R) [∂_b∂_aC W Cᵀ + ∂_aC W ∂_bCᵀ]
        LSC = np.einsum("kij,kj->ki", LS, C)  # ΛΣCᵀ
        dCSL = np.einsum("kai,kij->kaj", dC, np.swapaxes(LS, -1, -2))  # ∂_aC ΣΛ
        Bm = self._B  # (k, n, n)
        t1 = np.einsum("kai,lij,kj->kal", dC, Bm, LSC)
        t2 = np.einsum("kai,lij,kj->kal", dCSL, Bm, C)
        put(L.lam, L.Sigma, (2.0 / R) * (t1 + t2))
        put(L.lam, L.Lam, (2.0 / R) * np.einsum("kai,lij,kj->kal", g, Bm, h))
        WC = np.einsum("kij,kj->ki", W, C)
        dlam_dp = np.einsum("kbai,ki->kab", d2C, WC) + np.einsum("kai,kij,kbj->kab", dC, W, dC)
        put(L.lam, L.p, (2.0 / R) * dlam_dp)
        return J

    # -- boundary conditions --------------------------------------------------
    def Lam_final(self) -> np.ndarray:
        """``Λ(tf)``: 0 for the running cost (4), ``M`` for the terminal cost (5)."""
        n = self.problem.n
        return np.zeros((n, n)) if self.running else np.asarray(self.problem.M)

    def bc(self, ya: np.ndarray, yb: np.ndarray) -> np.ndarray:
        """Residuals ``[Σ(t0) − Σ0, p(t0) − p0, Λ(tf) − Λ_f, λ(tf)]``."""
        pr, L = self.problem, self.layout
        return np.concatenate(
            [
                ya[L.Sigma] - pack(pr.Sigma0),
                ya[L.p] - pr.p0,
                yb[L.Lam] - pack(self.Lam_final()),
                yb[L.lam],
            ]
        )

    def bc_jacobian(self, ya: np.ndarray, yb: np.ndarray):
        """``(∂bc/∂ya, ∂bc/∂yb)``, each shape (size, size)."""
        L = self.layout
        Ja = np.zeros((L.size, L.size))
        Jb = np.zeros((L.size, L.size))
        first = np.arange(L.packed + 2)  # Σ and p are fixed at t0
        Ja[first, first] = 1.0
        last = np.arange(L.packed + 2, L.size)  # Λ and λ are fixed at tf
        Jb[last, last] = 1.0
        return Ja, Jb

    # -- along a solution -----------------------------------------------------
    def hamiltonian(self, y: np.ndarray) -> np.ndarray:
        """Hamiltonian (8) at each column of ``y``, shape (k,), with ``u = −λ/w_u``."""
        pr, L = self.problem, self.layout
        Sigma, p, Lam, lam = L.split(y)
        dy = self.rhs(np.zeros(Sigma.shape[0]), y)
        dSigma = unpack(dy[L.Sigma].T, pr.n)
        u = self.control(lam)
        H = np.einsum("kij,kji->k", dSigma, Lam) + np.sum(lam * u, axis=1)
        H = H + 0.5 * pr.control_weight * np.sum(u**2, axis=1)
        if self.running:
            H = H + np.einsum("ij,kji->k", pr.M, Sigma)
        return H

    def running_cost(self, y: np.ndarray) -> np.ndarray:
        """Integrand ``½ w_u ‖u‖² + tr(MΣ)`` (running) or ``½ w_u ‖u‖²`` (terminal)."""
        pr, L = self.problem, self.layout
        Sigma, _, _, lam = L.split(y)
        u = self.control(lam)
        out = 0.5 * pr.control_weight * np.sum(u**2, axis=1)
        if self.running:
            out = out + np.einsum("ij,kji->k", pr.M, Sigma)
        return out
