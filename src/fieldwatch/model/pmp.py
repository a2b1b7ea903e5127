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

A team of ``m`` robots (``docs/model.md``, "A team of m robots", "Necessary
conditions") has ``H(P)`` of rows ``C(p_j)``, an ``m × m`` covariance ``R`` and a
weight ``w_j`` per robot; with ``S = HᵀR⁻¹H`` and ``F = A − ΣS`` the equations
above become::

    Σ̇ = AΣ + ΣAᵀ − ΣSΣ + Q                 Σ(t0) = Σ0
    ṗ_j = −λ_j / w_j                       p_j(t0) = p0_j
    Λ̇ = −FᵀΛ − ΛF (− M)                    Λ(tf) = 0 (or M)
    λ̇_j = 2 (∂C/∂p)(p_j) ΣΛΣ Hᵀ R⁻¹ e_j     λ_j(tf) = 0

and ``y`` stacks ``[pack(Σ) (k), p_1 … p_m (2m), pack(Λ) (k), λ_1 … λ_m (2m)]``.
With ``m = 1`` both the layout and the code are those of (16) above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import Problem
from .symmetric import basis_matrices, pack, packed_size, unpack


@dataclass(frozen=True)
class Layout:
    """Slices of the stacked BVP state for ``n`` basis functions and ``m`` robots."""

    n: int
    m: int = 1

    @property
    def packed(self) -> int:
        return packed_size(self.n)

    @property
    def robots(self) -> int:
        """Entries of all robots' positions (or costates): ``2m``."""
        return 2 * self.m

    @property
    def size(self) -> int:
        return 2 * self.packed + 2 * self.robots

    @property
    def Sigma(self) -> slice:
        return slice(0, self.packed)

    @property
    def p(self) -> slice:
        return slice(self.packed, self.packed + self.robots)

    @property
    def Lam(self) -> slice:
        return slice(self.packed + self.robots, 2 * self.packed + self.robots)

    @property
    def lam(self) -> slice:
        return slice(2 * self.packed + self.robots, self.size)

    def split(self, y: np.ndarray):
        """``Sigma (k, n, n), p, Lam (k, n, n), lam`` from ``y (size, k)``.

        ``p`` and ``lam`` have shape (k, 2) for one robot, (k, m, 2) for a team.
        """
        Sigma, p, Lam, lam = self.split_robots(y)
        if self.m == 1:
            return Sigma, p[:, 0], Lam, lam[:, 0]
        return Sigma, p, Lam, lam

    def split_robots(self, y: np.ndarray):
        """As :meth:`split`, with ``p`` and ``lam`` of shape (k, m, 2) also for ``m = 1``."""
        yt = np.asarray(y).T
        return (
            unpack(yt[:, self.Sigma], self.n),
            yt[:, self.p].reshape(-1, self.m, 2),
            unpack(yt[:, self.Lam], self.n),
            yt[:, self.lam].reshape(-1, self.m, 2),
        )

    def stack(self, Sigma, p, Lam, lam) -> np.ndarray:
        """Inverse of :meth:`split`: ``y`` of shape (size, k); ``p`` and ``lam`` may be
        (k, 2m) or (k, m, 2)."""
        p, lam = (np.asarray(a) for a in (p, lam))
        if p.ndim == 3:
            p = p.reshape(p.shape[0], -1)
        if lam.ndim == 3:
            lam = lam.reshape(lam.shape[0], -1)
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
        self.layout = Layout(problem.n, problem.m)
        self.running = problem.cost == "running"
        self.team = problem.m > 1
        self._B = basis_matrices(problem.n)

    # -- pieces ---------------------------------------------------------------
    def _basis(self, p: np.ndarray):
        b = self.problem.basis
        return b.C(p), b.dC_dp(p)

    def control(self, lam: np.ndarray) -> np.ndarray:
        """``u = −λ / w_u``, the minimiser of H; a team's ``u_j = −λ_j / w_j`` for ``lam``
        of shape (..., m, 2)."""
        if self.team:
            return -lam / self.problem.weights[:, None]
        return -lam / self.problem.control_weight

    # -- right-hand side ------------------------------------------------------
    def rhs(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        """``dy/dt``, shape (size, k), for ``y`` of shape (size, k)."""
        if self.team:
            return self.rhs_team(y)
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
        if self.team:
            return self.rhs_jacobian_team(y)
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

    # -- a team of m robots (docs/model.md, "Necessary conditions") ---------------
    def _team_pieces(self, y: np.ndarray):
        pr = self.problem
        Sigma, P, Lam, lam = self.layout.split_robots(y)  # P, lam: (k, m, 2)
        H = pr.H(P)  # (k, m, n): rows C(p_j)
        Ht = np.swapaxes(H, -1, -2)
        q = Sigma @ Ht @ pr.R_inv  # (k, n, m): column j is q_j = Σ Hᵀ R⁻¹ e_j
        F = pr.A - q @ H  # A − Σ Hᵀ R⁻¹ H
        return Sigma, P, Lam, lam, H, Ht, q, F

    def _u_team(self, lam: np.ndarray) -> np.ndarray:
        """``u_j = −λ_j / w_j`` for ``lam`` of shape (k, m, 2) (also ``m = 1``)."""
        return -lam / self.problem.weights[:, None]

    def rhs_team(self, y: np.ndarray) -> np.ndarray:
        """:meth:`rhs` for ``m`` robots (written for any ``m``, also 1)."""
        pr, L = self.problem, self.layout
        Sigma, P, Lam, lam, H, Ht, q, F = self._team_pieces(y)
        dC = pr.basis.dC_dp(P)  # (k, m, 2, n)
        AS = pr.A @ Sigma
        dSigma = AS + np.swapaxes(AS, -1, -2) - q @ H @ Sigma + pr.Q
        FtL = np.swapaxes(F, -1, -2) @ Lam
        dLam = -(FtL + np.swapaxes(FtL, -1, -2))
        if self.running:
            dLam = dLam - pr.M
        V = Sigma @ Lam @ q  # (k, n, m): ΣΛΣ Hᵀ R⁻¹ e_j in column j
        dlam = 2.0 * np.einsum("kjan,knj->kja", dC, V)
        return L.stack(dSigma, self._u_team(lam), dLam, dlam)

    def rhs_jacobian_team(self, y: np.ndarray) -> np.ndarray:
        """:meth:`rhs_jacobian` for ``m`` robots (written for any ``m``, also 1).

        With ``r_j = R⁻¹ H`` row j (so ``Hᵀ R⁻¹ e_j = r_jᵀ``), ``q_j = Σ r_jᵀ``,
        ``g_ja = Σ ∂_aC(p_j)ᵀ``, ``W = ΣΛΣ`` and ``dS_ja = ∂_aC_jᵀ r_j + r_jᵀ ∂_aC_j``
        (the derivative of ``S = HᵀR⁻¹H`` in ``p_ja``, which moves row j of H only)::

            ∂Σ̇/∂p_ja = −(g_ja q_jᵀ + q_j g_jaᵀ)
            ∂Λ̇/∂p_ja = dS_ja ΣΛ + ΛΣ dS_ja
            ∂λ̇_ja/∂p_ib = 2 δ_ij ∂_a∂_bC_j W r_jᵀ + 2 R⁻¹_ji ∂_aC_j W ∂_bC_iᵀ
        """
        pr, L = self.problem, self.layout
        m, n = pr.m, pr.n
        B = self._B[:, None]  # (l, 1, n, n): packed basis of symmetric matrices
        Bm = self._B
        Sigma, P, Lam, lam, H, Ht, q, F = self._team_pieces(y)
        k = Sigma.shape[0]
        dC = pr.basis.dC_dp(P)  # (k, m, 2, n)
        d2C = pr.basis.d2C_dp2(P)  # (k, m, 2, 2, n)
        Ri = pr.R_inv
        r = np.einsum("ji,kin->kjn", Ri, H)  # (k, m, n): rows of R⁻¹ H
        S = Ht @ Ri @ H
        Ft = np.swapaxes(F, -1, -2)
        g = np.einsum("kil,kjal->kjai", Sigma, dC)  # Σ ∂_aC_jᵀ, (k, m, 2, n)
        W = Sigma @ Lam @ Sigma
        LS = Lam @ Sigma
        qt = np.swapaxes(q, -1, -2)  # (k, m, n): q_j as rows

        J = np.zeros((L.size, L.size, k))

        def put(rows: slice, cols: slice, block: np.ndarray) -> None:
            J[rows, cols, :] = np.moveaxis(block, 0, -1)

        def per_robot(block: np.ndarray) -> np.ndarray:
            # (k, m, 2, n, n) -> packed (k, packed, 2m)
            return np.swapaxes(pack(block.reshape(k, 2 * m, n, n)), 1, 2)

        # Σ̇
        put(L.Sigma, L.Sigma, np.moveaxis(pack(F @ B + B @ Ft), 0, -1))
        dSig_dp = -_sym(g[..., :, None] * qt[:, :, None, None, :])
        put(L.Sigma, L.p, per_robot(dSig_dp))
        # ṗ_j = −λ_j / w_j
        J[L.p, L.lam, :] = np.kron(np.diag(-1.0 / pr.weights), np.eye(2))[:, :, None]
        # Λ̇
        put(L.Lam, L.Lam, np.moveaxis(pack(-(Ft @ B) - B @ F), 0, -1))
        put(L.Lam, L.Sigma, np.moveaxis(pack(_sym(S @ B @ Lam)), 0, -1))
        dS = _sym(dC[..., :, None] * r[:, :, None, None, :])  # (k, m, 2, n, n)
        put(L.Lam, L.p, per_robot(_sym(dS @ (Sigma @ Lam)[:, None, None])))
        # λ̇_ja = 2 ∂_aC_j W r_jᵀ
        #   dΣ ↦ 2 [∂_aC_j dΣ ΛΣ r_jᵀ + ∂_aC_j ΣΛ dΣ r_jᵀ];  dΛ ↦ 2 g_jaᵀ dΛ q_j
        LSr = np.einsum("kil,kjl->kji", LS, r)  # ΛΣ r_jᵀ, (k, m, n)
        dCSL = np.einsum("kjai,kli->kjal", dC, LS)  # ∂_aC_j ΣΛ, (k, m, 2, n)
        t1 = np.einsum("kjai,lip,kjp->kjal", dC, Bm, LSr)
        t2 = np.einsum("kjai,lip,kjp->kjal", dCSL, Bm, r)
        put(L.lam, L.Sigma, 2.0 * (t1 + t2).reshape(k, 2 * m, -1))
        t3 = np.einsum("kjai,lip,kjp->kjal", g, Bm, qt)
        put(L.lam, L.Lam, 2.0 * t3.reshape(k, 2 * m, -1))
        Wr = np.einsum("kil,kjl->kji", W, r)  # W r_jᵀ, (k, m, n)
        own = np.einsum("kjabi,kji->kjab", d2C, Wr)  # (k, m, 2, 2)
        cross = np.einsum("kjan,knl,kibl->kjaib", dC, W, dC) * Ri[None, :, None, :, None]
        cross[:, np.arange(m), :, np.arange(m), :] += np.moveaxis(own, 1, 0)
        put(L.lam, L.p, 2.0 * cross.reshape(k, 2 * m, 2 * m))
        return J

    # -- boundary conditions --------------------------------------------------
    def Lam_final(self) -> np.ndarray:
        """``Λ(tf)``: 0 for the running cost (4), ``M`` for the terminal cost (5)."""
        n = self.problem.n
        return np.zeros((n, n)) if self.running else np.asarray(self.problem.M)

    def bc(self, ya: np.ndarray, yb: np.ndarray) -> np.ndarray:
        """Residuals ``[Σ(t0) − Σ0, p(t0) − p0, Λ(tf) − Λ_f, λ(tf)]`` (a team: every
        robot's ``p_j(t0) − p0_j`` and ``λ_j(tf)``)."""
        pr, L = self.problem, self.layout
        return np.concatenate(
            [
                ya[L.Sigma] - pack(pr.Sigma0),
                ya[L.p] - pr.p0.ravel(),
                yb[L.Lam] - pack(self.Lam_final()),
                yb[L.lam],
            ]
        )

    def bc_jacobian(self, ya: np.ndarray, yb: np.ndarray):
        """``(∂bc/∂ya, ∂bc/∂yb)``, each shape (size, size)."""
        L = self.layout
        Ja = np.zeros((L.size, L.size))
        Jb = np.zeros((L.size, L.size))
        first = np.arange(L.packed + L.robots)  # Σ and p are fixed at t0
        Ja[first, first] = 1.0
        last = np.arange(L.packed + L.robots, L.size)  # Λ and λ are fixed at tf
        Jb[last, last] = 1.0
        return Ja, Jb

    # -- along a solution -----------------------------------------------------
    def hamiltonian(self, y: np.ndarray) -> np.ndarray:
        """Hamiltonian (8) at each column of ``y``, shape (k,), with ``u = −λ/w_u`` (a team's:
        ``tr(Σ̇Λ) + Σ_j (λ_jᵀu_j + ½ w_j ‖u_j‖²) (+ tr(MΣ))``, ``u_j = −λ_j/w_j``)."""
        pr, L = self.problem, self.layout
        Sigma, p, Lam, lam = L.split(y)
        dy = self.rhs(np.zeros(Sigma.shape[0]), y)
        dSigma = unpack(dy[L.Sigma].T, pr.n)
        u = self.control(lam)
        if self.team:  # Σ_j (λ_jᵀu_j + ½ w_j ‖u_j‖²)
            H = np.einsum("kij,kji->k", dSigma, Lam) + np.sum(lam * u, axis=(1, 2))
            H = H + 0.5 * np.einsum("j,kja->k", pr.weights, u**2)
        else:
            H = np.einsum("kij,kji->k", dSigma, Lam) + np.sum(lam * u, axis=1)
            H = H + 0.5 * pr.control_weight * np.sum(u**2, axis=1)
        if self.running:
            H = H + np.einsum("ij,kji->k", pr.M, Sigma)
        return H

    def running_cost(self, y: np.ndarray) -> np.ndarray:
        """Integrand ``½ w_u ‖u‖² + tr(MΣ)`` (running) or ``½ w_u ‖u‖²`` (terminal); a
        team's control part is ``Σ_j ½ w_j ‖u_j‖²``."""
        pr, L = self.problem, self.layout
        Sigma, _, _, lam = L.split(y)
        u = self.control(lam)
        if self.team:
            out = 0.5 * np.einsum("j,kja->k", pr.weights, u**2)
        else:
            out = 0.5 * pr.control_weight * np.sum(u**2, axis=1)
        if self.running:
            out = out + np.einsum("ij,kji->k", pr.M, Sigma)
        return out
