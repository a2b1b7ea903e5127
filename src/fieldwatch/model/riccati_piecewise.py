"""The Riccati equation (6) knot interval by knot interval, through its linear Hamiltonian form.

:func:`fieldwatch.model.judge.evaluate` uses this on long horizons (many knots) in place
of Radau. The idea, for the cost (4)/(5) of ``docs/model.md``:

- **Never step across a knot.** A path from samples is a cubic (Hermite or spline) on each
  knot interval and only C¹ or C² at the knots, so ``Σ'''`` jumps there and an integrator
  with error control that steps across them is forced to tiny steps at every knot. Here the
  horizon is cut at the *breakpoints* (the path's knots, the output times, ``t0`` and
  ``tf``) and every breakpoint interval is cut into *panels*; inside a panel everything is
  smooth (analytic in ``t``).
- **The Riccati equation (6) is the Möbius image of a linear ODE.** With
  ``S(t) = C(p)ᵀ R⁻¹ C(p)`` (a team: ``Hᵀ R⁻¹ H``, rank m) and a scale ``s`` (below),
  ``Σ = s X Y⁻¹`` where

  .. math:: \\frac{d}{dt}\\begin{bmatrix}X\\\\Y\\end{bmatrix}
            = \\begin{bmatrix}A & Q/s\\\\ s\\,S(t) & -A^T\\end{bmatrix}
              \\begin{bmatrix}X\\\\Y\\end{bmatrix}

  (differentiate ``X Y⁻¹`` and compare with (6)). Its 2n×2n transition matrices over
  all panels are computed **at once** (vectorised), by a sixth-order Magnus method with
  three Gauss points per step (Blanes, Casas & Ros, BIT 40 (2000); also in Blanes, Casas,
  Oteo & Ros, Phys. Rep. 470 (2009)), its commutators formed blockwise (every term is a
  Hamiltonian matrix), and a Taylor exponential with scaling and squaring; every panel
  takes four Magnus steps between its five Gauss–Lobatto nodes.
- **Σ is then propagated by the cheap Möbius map** ``Σ ← (Φ11 Σ + Φ12)(Φ21 Σ + Φ22)⁻¹``,
  restarted from ``[Σ_k; I]`` on every block of a few panels (the block's transition
  matrix is kept below :data:`BLOCK_GROWTH` in norm, so ``Y`` stays well conditioned),
  and symmetrised. Σ at every node inside a panel comes from the same map with the
  partial transition matrices, all panels at once.
- **The cost integral** ``∫ tr(MΣ) dt`` is, on each panel, Hermite quadrature on the five
  Lobatto nodes with ``f = tr(MΣ)`` and ``f' = tr(MΣ')`` (``Σ'`` from (6)): exact for
  polynomials of degree 9.

**Error control.** Two estimates on every panel, each comparing two orders:

- the cost: the Hermite rule (degree 9) against the plain Lobatto rule on the same nodes
  (degree 7); ``|Δ| ≤ rtol·|∫_panel tr(MΣ)|`` is asked;
- Σ: the defect of the computed Σ in the integral form of (6),
  ``D = Σ(b) − Σ(a) − ∫_a^b Σ'`` with the Lobatto rule on the nodes; it measures the
  Magnus steps' error in Σ (and the rule's, of degree 7);
  ``‖D‖_max ≤ DEFECT_SAFETY·rtol·‖Σ(b)‖_max + 1e-3·atol`` is asked (defects add up over
  the flow's memory: :data:`DEFECT_SAFETY`).

A panel that fails either is halved (the other panels are kept) and the Σ chain redone,
up to :data:`MAX_HALVINGS` times per panel and :data:`GROWTH` times the starting panels per
chunk (the worst first), and not where both estimates are at the rounding floor
(:data:`ROUNDING` ulps): a tolerance that cannot be met shows in the error estimate instead
of exhausting memory. Both estimates are of the lower order of their pair, so the result
is typically more accurate than asked.

**The error estimate reported** (:attr:`Piecewise.error_estimate`, relative to the cost)
adds up the panels' cost estimates and the effect of their Σ defects, carried on to the
end: a change δ of Σ at a panel's start leaves it as ``Y⁻ᵀ δ Y⁻¹``, which stretches the
relative change ``‖Σ^(-1/2) δ Σ^(-1/2)‖₂`` by at most the generalised eigenvalue
``λ_max(Σ(a), Yᵀ Σ(b) Y)`` (≤ 1 when it contracts, as Riccati maps do in Thompson's
metric); a relative change ε of Σ on a panel changes ``∫ tr(MΣ)`` there by at most ε
times it. This is an upper estimate: 10–30 times the error measured against Radau at
rtol 1e-13 on paper-c's loop.

Starting panels: one per breakpoint interval, more where ``‖H‖·h`` (the Hamiltonian's
norm at the interval's ends times its length) exceeds :data:`START_THETA`.

The scale ``s``: ``min(Σ-scale, sqrt(q/‖S‖))`` (the stationary Σ under the strongest
sensing along the path), so that the two off-diagonal blocks are balanced; it changes
only rounding, the Magnus steps being similarity-invariant.

The work runs in chunks of consecutive breakpoint intervals, in time order, so memory is
bounded by the chunk (:func:`memory_estimate`) whatever the horizon, and the deadline is
checked between chunks and refinements.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..budget import OutOfTimeError, TooLargeError, check_memory, one_line_out_of_memory
from ..errors import NonFiniteError
from .problem import Problem
from .riccati import Evaluation, Setup, evaluation
from .symmetric import pack, trace_weights
from .trajectory import Trajectory

#: Gauss nodes of one Magnus step, on [0, 1]
_MAGNUS_NODES = 0.5 + np.array([-1.0, 0.0, 1.0]) * np.sqrt(15.0) / 10.0
#: Gauss–Lobatto nodes of a panel on [-1, 1], and their weights (exact to degree 7)
_LOBATTO = np.array([-1.0, -np.sqrt(3.0 / 7.0), 0.0, np.sqrt(3.0 / 7.0), 1.0])
_LOBATTO_W = np.array([1.0 / 10.0, 49.0 / 90.0, 32.0 / 45.0, 49.0 / 90.0, 1.0 / 10.0])


def _hermite_weights() -> tuple[np.ndarray, np.ndarray]:
    """Weights ``w, v`` with ``∫_{-1}^{1} q = Σ_j w_j q(x_j) + v_j q'(x_j)`` for degree ≤ 9.

    ``x_j``: the five Lobatto nodes; ten conditions (the moments of 1, x, …, x⁹).
    """
    x = _LOBATTO
    degrees = np.arange(10)
    values = x[None, :] ** degrees[:, None]
    slopes = degrees[:, None] * x[None, :] ** np.maximum(degrees - 1, 0)[:, None]
    moments = (1.0 - (-1.0) ** (degrees + 1)) / (degrees + 1)
    wv = np.linalg.solve(np.hstack([values, slopes]), moments)
    return wv[:5], wv[5:]


_HERMITE_W, _HERMITE_V = _hermite_weights()

#: starting panels: at most this ``‖H‖·h`` per panel (∞-norm of the scaled Hamiltonian)
START_THETA = 0.5
#: at most this many starting panels over the horizon (their times alone take 8 bytes each)
MAX_PANELS = 1e8
#: a block of panels restarts the Möbius map before its transition matrix grows past this
BLOCK_GROWTH = 20.0
#: the Σ defect of a panel may be this fraction of ``rtol·‖Σ‖`` (defects add up over the
#: flow's memory; measured on paper-c: 1 gives 3e-12 in J at rtol 1e-11, 0.1 gives 5e-13)
DEFECT_SAFETY = 0.1
#: at most this many halvings of one panel ...
MAX_HALVINGS = 24
#: ... and at most this many times the starting panels in a chunk (memory)
GROWTH = 8
#: a panel whose two estimates are below this many ulps of what they measure is not
#: halved (its error is rounding; a tolerance below that is not met, and reported)
ROUNDING = 64
#: at most this many starting panels per chunk ...
CHUNK = 512
#: ... and fewer where their arrays would pass this many bytes (large n)
CHUNK_BYTES = 2.0**28


@dataclass(frozen=True, eq=False)
class Piecewise:
    """What :func:`integrate` returns.

    Attributes
    ----------
    breakpoints : ndarray, shape (B,)
    Sigma : ndarray, shape (B, n, n)
        Σ at the breakpoints.
    integral : float
        ``∫ tr(MΣ) dt`` over the horizon.
    error_estimate : float
        Relative error estimate of the cost (module docstring): for the running cost (4),
        the panels' cost estimates plus their Σ defects' effect, over ``∫ tr(MΣ) dt``;
        for the terminal cost (5), the relative change of Σ(tf) the defects carried to
        ``tf`` can make.
    panels : int
    halved : int
        Panels halved by the error control.
    sensor_evals : int
        Evaluations of ``S(t)`` (the Hamiltonian), the counterpart of Radau's ``nfev``.
    """

    breakpoints: np.ndarray
    Sigma: np.ndarray
    integral: float
    error_estimate: float
    panels: int
    halved: int
    sensor_evals: int


def sensor_matrices(problem: Problem, path: Trajectory, t: np.ndarray) -> np.ndarray:
    """``S(t) = Hᵀ R⁻¹ H`` at the robot(s), shape (N,) -> (N, n, n) (``CᵀC/R`` for one)."""
    if problem.m > 1:
        H = problem.H(path.p(t))  # (N, m, n)
        return np.einsum("...ki,kl,...lj->...ij", H, problem.R_inv, H)
    c = problem.C(path.p(t))
    return c[..., :, None] * c[..., None, :] / float(problem.R)


def _sym(X: np.ndarray) -> np.ndarray:
    return X + np.swapaxes(X, -1, -2)


def hamiltonian_commutator(E1, F1, K1, E2, F2, K2):
    """``[H1, H2]`` of Hamiltonian matrices ``H = [[E, F], [K, −Eᵀ]]`` (F, K symmetric).

    The commutator is Hamiltonian again: blocks ``E = E1E2 − E2E1 + F1K2 − F2K1``,
    ``F = X + Xᵀ`` with ``X = E1F2 − E2F1``, ``K = Y + Yᵀ`` with ``Y = K1E2 − K2E1``:
    eight n×n products instead of sixteen for the 2n×2n ones.
    """
    E = E1 @ E2 - E2 @ E1 + F1 @ K2 - F2 @ K1
    return E, _sym(E1 @ F2 - E2 @ F1), _sym(K1 @ E2 - K2 @ E1)


def magnus6(A, G, S1, S2, S3, h):
    """Sixth-order Magnus exponent of ``[[A, G], [S(t), −Aᵀ]]`` over a step of length h.

    ``S1, S2, S3``: ``S`` at the step's Gauss nodes, shape (..., n, n); ``h`` shape (...).
    Blanes, Casas, Oteo & Ros (2009), eq. (253): with the Hamiltonians ``H_i`` at the
    nodes, ``α1 = h H2``, ``α2 = √15 h (H3 − H1)/3``, ``α3 = 10 h (H3 − 2 H2 + H1)/3``,
    ``C1 = [α1, α2]``, ``C2 = −[α1, 2 α3 + C1]/60``,
    ``Ω = α1 + α3/12 + [−20 α1 − α3 + C1, α2 + C2]/240``. Here ``α2`` and ``α3`` are
    nonzero only in their lower-left block (only S varies), and every term is
    Hamiltonian, so Ω is computed as its blocks ``(E, F, K)``, ``Ω = [[E, F], [K, −Eᵀ]]``.
    """
    h = h[..., None, None]
    E1, F1, K1 = h * A, h * G, h * S2  # α1
    D1 = (np.sqrt(15.0) / 3.0) * h * (S3 - S1)  # α2 = [[0, 0], [D1, 0]]
    D2 = (10.0 / 3.0) * h * (S3 - 2.0 * S2 + S1)  # α3 = [[0, 0], [D2, 0]]
    P = F1 @ D1  # C1 = [[P, 0], [Z, −Pᵀ]]
    Z = -_sym(D1 @ E1)
    W = 2.0 * D2 + Z  # 2 α3 + C1 = [[P, 0], [W, −Pᵀ]]
    c2E = (E1 @ P - P @ E1 + F1 @ W) / -60.0
    c2F = _sym(P @ F1) / 60.0
    c2K = _sym(K1 @ P - W @ E1) / -60.0
    cE, cF, cK = hamiltonian_commutator(
        -20.0 * E1 + P, -20.0 * F1, -20.0 * K1 - D2 + Z, c2E, c2F, D1 + c2K
    )
    return E1 + cE / 240.0, F1 + cF / 240.0, K1 + D2 / 12.0 + cK / 240.0


def expm_batched(W: np.ndarray) -> np.ndarray:
    """``exp`` of a stack of matrices: Taylor series, scaling and squaring to norm ≤ 1/4.

    The degree is the smallest whose remainder bound ``θ^(d+1)/(d+1)!`` is below 1e-17
    for the largest scaled ∞-norm ``θ`` of the stack.
    """
    norm = np.max(np.sum(np.abs(W), axis=-1), axis=-1)
    if not np.all(np.isfinite(norm)):
        raise NonFiniteError("Riccati integration overflowed: a transition matrix is not finite")
    squarings = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / 0.25))).astype(int)
    if squarings.any():
        W = W / np.ldexp(1.0, squarings)[..., None, None]
    theta = float(np.max(norm / np.ldexp(1.0, squarings))) if norm.size else 0.0
    degree, term = 1, theta
    while term * theta / (degree + 1) > 1e-17 and degree < 30:
        degree += 1
        term *= theta / degree
    eye = np.eye(W.shape[-1])
    E = eye + W / degree
    for k in range(degree - 1, 0, -1):  # Horner: I + W (I + W/2 (I + W/3 (…)))
        E = W @ E
        E /= k
        E += eye
    for s in range(int(squarings.max()) if squarings.size else 0):
        more = squarings > s
        E[more] = E[more] @ E[more]
    return E


def mobius(Phi: np.ndarray, S: np.ndarray) -> np.ndarray:
    """``(Φ11 S + Φ12)(Φ21 S + Φ22)⁻¹``, symmetrised; batched over leading axes."""
    n = S.shape[-1]
    X = Phi[..., :n, :n] @ S + Phi[..., :n, n:]
    Y = Phi[..., n:, :n] @ S + Phi[..., n:, n:]
    out = np.linalg.solve(np.swapaxes(Y, -1, -2), np.swapaxes(X, -1, -2))  # (X Y⁻¹)ᵀ
    return 0.5 * _sym(out)


class _System:
    """The scaled Hamiltonian system of (6) along one path: ``Σ = s X Y⁻¹``."""

    def __init__(self, problem: Problem, path: Trajectory, scale: float):
        self.problem, self.path, self.s, self.n = problem, path, scale, problem.n
        self.A = problem.A
        self.G = problem.Q / scale
        self.evals = 0

    def S(self, t: np.ndarray) -> np.ndarray:
        """``s·S(t)``, shape t.shape + (n, n)."""
        self.evals += t.size
        S = sensor_matrices(self.problem, self.path, t.reshape(-1))
        return self.s * S.reshape(t.shape + (self.n, self.n))

    def norm_bound(self, S: np.ndarray) -> np.ndarray:
        """∞-norm of the Hamiltonian ``[[A, G], [S, −Aᵀ]]`` at ``S``, up to a factor 2."""
        top = np.max(np.sum(np.abs(self.A), axis=1) + np.sum(np.abs(self.G), axis=1))
        return top + np.max(np.sum(np.abs(S), axis=-1), axis=-1)

    def transitions(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Φ from each panel's start to its Lobatto nodes 2–5, shape (P, 4, 2n, 2n)."""
        n = self.n
        nodes = a[:, None] + 0.5 * (1.0 + _LOBATTO) * (b - a)[:, None]  # (P, 5)
        lengths = np.diff(nodes, axis=1)  # (P, 4): four Magnus steps
        S = self.S(nodes[:, :-1, None] + _MAGNUS_NODES * lengths[..., None])  # (P, 4, 3, n, n)
        E, F, K = magnus6(
            self.A, self.G, S[..., 0, :, :], S[..., 1, :, :], S[..., 2, :, :], lengths
        )
        W = np.empty(lengths.shape + (2 * n, 2 * n))
        W[..., :n, :n] = E
        W[..., :n, n:] = F
        W[..., n:, :n] = K
        W[..., n:, n:] = -np.swapaxes(E, -1, -2)
        Phi = expm_batched(W)
        for j in range(1, 4):
            Phi[:, j] = Phi[:, j] @ Phi[:, j - 1]
        return Phi

    def rhs(self, Sig: np.ndarray, S: np.ndarray) -> np.ndarray:
        """The scaled (6): ``Σ̃' = AΣ̃ + Σ̃Aᵀ − Σ̃ (sS) Σ̃ + Q/s`` for ``Σ = sΣ̃``."""
        return _sym(self.A @ Sig) - Sig @ S @ Sig + self.G


def _chain(ends: np.ndarray, S0: np.ndarray) -> np.ndarray:
    """Σ̃ at the panel ends, shape (P, n, n), from Σ̃0 and the panels' Φ, shape (P, 2n, 2n).

    Panels are grouped into blocks of L whose product of norms stays below
    :data:`BLOCK_GROWTH`; the products within the blocks are formed for all blocks at
    once, the Möbius map runs block by block, and Σ̃ inside the blocks comes from the
    block starts, again for all at once.
    """
    P = ends.shape[0]
    growth = float(np.max(np.sum(np.abs(ends), axis=-1)))
    L = int(np.clip(np.log(BLOCK_GROWTH) / np.log(max(growth, 1.0 + 1e-12)), 1, 64))
    blocks = -(-P // L)
    cum = np.empty((blocks * L,) + ends.shape[1:])
    cum[:P] = ends
    cum[P:] = np.eye(ends.shape[-1])
    cum = cum.reshape(blocks, L, *ends.shape[1:])
    for j in range(1, L):
        cum[:, j] = cum[:, j] @ cum[:, j - 1]
    starts = np.empty((blocks,) + S0.shape)
    S = S0
    for i in range(blocks):
        starts[i] = S
        S = mobius(cum[i, L - 1], S)
    return mobius(cum, starts[:, None]).reshape(blocks * L, *S0.shape)[:P]


@dataclass
class _Panels:
    """The panels of one chunk, in time order, and what was computed on them."""

    a: np.ndarray
    b: np.ndarray
    owner: np.ndarray  # the breakpoint interval of each panel
    depth: np.ndarray  # halvings so far
    Phi: np.ndarray  # (P, 4, 2n, 2n)

    def halve(self, system: _System, bad: np.ndarray) -> _Panels:
        mid = 0.5 * (self.a[bad] + self.b[bad])
        a = np.concatenate([self.a[~bad], self.a[bad], mid])
        b = np.concatenate([self.b[~bad], mid, self.b[bad]])
        Phi = np.concatenate(
            [self.Phi[~bad], system.transitions(a[-2 * mid.size :], b[-2 * mid.size :])]
        )
        owner = np.concatenate([self.owner[~bad], self.owner[bad], self.owner[bad]])
        depth = np.concatenate([self.depth[~bad], self.depth[bad] + 1, self.depth[bad] + 1])
        order = np.argsort(a, kind="stable")
        return _Panels(a[order], b[order], owner[order], depth[order], Phi[order])


@dataclass
class _Assessed:
    """Σ̃ at the nodes of a chunk's panels, the cost on them and the error estimates."""

    Sigma: np.ndarray  # (P, 5, n, n) at the Lobatto nodes
    S: np.ndarray  # (P, 5, n, n): s·S there
    cost: np.ndarray  # (P,): ∫ tr(MΣ̃) by the Hermite rule
    cost_error: np.ndarray  # (P,): |Hermite − Lobatto|
    defect: np.ndarray  # (P, n, n): Σ̃(b) − Σ̃(a) − Lobatto(Σ̃')
    ratio: np.ndarray  # (P,): the larger estimate over its tolerance
    bad: np.ndarray  # (P,) bool: failed an estimate, and halving it may help


def _assess(
    system: _System, panels: _Panels, S0: np.ndarray, M: np.ndarray, rtol: float, atol: float
) -> _Assessed:
    ends = _chain(panels.Phi[:, 3], S0)
    starts = np.concatenate([S0[None], ends[:-1]])
    inner = mobius(panels.Phi[:, :3], starts[:, None])
    Sig = np.concatenate([starts[:, None], inner, ends[:, None]], axis=1)  # (P, 5, n, n)
    if not np.all(np.isfinite(Sig)):
        raise NonFiniteError("Riccati integration overflowed: Sigma is not finite")
    a, b = panels.a, panels.b
    S = system.S(a[:, None] + 0.5 * (1.0 + _LOBATTO) * (b - a)[:, None])
    dSig = system.rhs(Sig, S)
    f = np.einsum("ij,pkji->pk", M, Sig)  # tr(MΣ̃) at the nodes
    df = np.einsum("ij,pkji->pk", M, dSig)
    half = 0.5 * (b - a)
    hermite = half * (f @ _HERMITE_W + half * (df @ _HERMITE_V))
    cost_error = np.abs(hermite - half * (f @ _LOBATTO_W))
    defect = (
        Sig[:, 4] - Sig[:, 0] - half[:, None, None] * np.einsum("k,pkij->pij", _LOBATTO_W, dSig)
    )
    size = np.max(np.abs(Sig[:, 4]), axis=(-1, -2))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.maximum(
            cost_error / (rtol * np.abs(hermite)),
            np.max(np.abs(defect), axis=(-1, -2)) / (DEFECT_SAFETY * rtol * size + 1e-3 * atol),
        )
    ratio = np.nan_to_num(ratio, nan=np.inf)
    # halving helps unless both estimates are at the rounding floor
    floor = ROUNDING * np.finfo(float).eps
    rounding = (cost_error <= floor * np.abs(hermite)) & (
        np.max(np.abs(defect), axis=(-1, -2)) <= floor * size
    )
    helps = (panels.depth < MAX_HALVINGS) & ~rounding
    return _Assessed(
        Sigma=Sig,
        S=S,
        cost=hermite,
        cost_error=cost_error,
        defect=defect,
        ratio=ratio,
        bad=(ratio > 1.0) & helps,
    )


def _carried(Phi: np.ndarray, Sigma: np.ndarray, defect: np.ndarray):
    """Per panel: how much the Möbius map can stretch a relative change of Σ, and the
    panel's defect as a relative change.

    Changes are measured relative to Σ, ``‖Σ^(-1/2) δ Σ^(-1/2)‖₂`` (the Finsler norm of
    Thompson's metric, in which Riccati maps do not expand). Over a panel the map's
    derivative is ``δ ↦ Y⁻ᵀ δ Y⁻¹`` (``Y = Φ21Σ(a) + Φ22``; ``Φ11 − Σ(b)Φ21 = Y⁻ᵀ`` for a
    symplectic Φ), which stretches relative changes by at most
    ``λ_max(Σ(a), YᵀΣ(b)Y)`` (the generalised eigenvalue; ``YᵀΣ(b)Y = YᵀX``).

    Returns
    -------
    stretch, relative_defect : ndarray, shape (P,)
    """
    n = Sigma.shape[-1]
    start, end = Sigma[:, 0], Sigma[:, 4]
    X = Phi[:, :n, :n] @ start + Phi[:, :n, n:]
    Y = Phi[:, n:, :n] @ start + Phi[:, n:, n:]
    Z = np.swapaxes(Y, -1, -2) @ X
    C = np.linalg.cholesky(0.5 * _sym(Z))
    W = np.linalg.solve(C, start)  # C⁻¹ Σ(a)
    W = np.linalg.solve(C, np.swapaxes(W, -1, -2))  # C⁻¹ Σ(a) C⁻ᵀ
    stretch = np.linalg.eigvalsh(0.5 * _sym(W))[:, -1]
    Ce = np.linalg.cholesky(end)
    V = np.linalg.solve(Ce, defect)
    V = np.linalg.solve(Ce, np.swapaxes(V, -1, -2))
    return stretch, np.sqrt(np.sum(V**2, axis=(-1, -2)))


def _singular_is_failure(fun, t: float, *args):
    """``fun(*args)``, a singular matrix in it a RuntimeError saying where (as Radau's)."""
    try:
        return fun(*args)
    except np.linalg.LinAlgError:
        raise RuntimeError(
            f"Riccati integration failed after t = {t:.6g}: a singular matrix in the Möbius "
            f"map (Sigma beyond what double precision resolves: an unstable A?)"
        ) from None


def _check_positive(Sigma: np.ndarray, panels: _Panels, scale: float) -> None:
    """Σ̃ at every node of every panel must be positive definite (a Cholesky factor each)."""
    try:
        np.linalg.cholesky(Sigma)
        return
    except np.linalg.LinAlgError:
        pass
    eig = np.linalg.eigvalsh(Sigma)[..., 0]
    i, j = np.unravel_index(int(np.argmin(eig)), eig.shape)
    t = panels.a[i] + 0.5 * (1.0 + _LOBATTO[j]) * (panels.b[i] - panels.a[i])
    raise RuntimeError(
        f"Riccati integration lost positive definiteness of Sigma at t = {t:.6g} "
        f"(smallest eigenvalue {eig[i, j] * scale:.3g}); tighten rtol"
    )


def _panel_bytes(n: int) -> float:
    """Bytes of one starting panel's arrays and temporaries (≈ 75 (2n)² doubles), the
    halvings included (:data:`GROWTH` panels)."""
    return GROWTH * 8.0 * 75 * (2 * n) ** 2


def chunk_panels(n: int) -> int:
    """Starting panels per chunk: :data:`CHUNK`, fewer for large n (:data:`CHUNK_BYTES`)."""
    return int(np.clip(CHUNK_BYTES // _panel_bytes(n), 1, CHUNK))


def memory_estimate(n: int, breakpoints: int) -> float:
    """Bytes :func:`integrate` needs: a chunk's panels and Σ at every breakpoint."""
    return chunk_panels(n) * _panel_bytes(n) + 8.0 * 2 * breakpoints * n * n


def _split_long(bp: np.ndarray, counts: np.ndarray, most: int):
    """Breakpoint intervals of more than ``most`` panels cut evenly into pieces of at most
    ``most``, so that no chunk outgrows its memory.

    Returns
    -------
    breakpoints, counts, given : ndarray
        The new breakpoints, panels per new interval, and where the given ones are.
    """
    pieces = -(-counts // most)
    first = np.cumsum(pieces) - pieces
    if np.all(pieces == 1):
        return bp, counts, np.arange(bp.size)
    owner = np.repeat(np.arange(counts.size), pieces)
    j = np.arange(owner.size) - first[owner]
    starts = bp[owner] + j * (np.diff(bp) / pieces)[owner]
    starts[first] = bp[:-1]  # the given ones exactly
    new_counts = -(-counts // pieces)
    return np.append(starts, bp[-1]), new_counts[owner], np.append(first, owner.size)


def _scale(problem: Problem, S_max: float) -> float:
    """``min(Σ-scale, sqrt(q/‖S‖))``: balances the Hamiltonian's off-diagonal blocks."""
    q = float(np.max(np.abs(problem.Q)))
    A_max = max(float(np.max(np.abs(problem.A))), 1e-3)
    sigma_scale = max(float(np.max(np.abs(problem.Sigma0))), q / A_max)
    if S_max > 0 and q > 0:
        return float(min(sigma_scale, np.sqrt(q / S_max)))
    return sigma_scale


def integrate(
    problem: Problem,
    path: Trajectory,
    breakpoints: np.ndarray,
    *,
    rtol: float,
    atol: float,
    deadline: float | None = None,
) -> Piecewise:
    """Σ at the breakpoints and ``∫ tr(MΣ) dt`` by the method of the module docstring.

    Parameters
    ----------
    breakpoints : ndarray, shape (B,)
        Strictly increasing, from ``t0`` to ``tf``: the path's knots (where it is not
        smooth) and the output times. No panel crosses one.
    rtol, atol : float
        Tolerances of the error estimates (``atol`` in units of Σ).
    deadline : float, optional
        A ``time.perf_counter()`` value checked between chunks and halvings.

    Raises
    ------
    RuntimeError
        Σ lost positive definiteness.
    NonFiniteError
        The transition matrices or Σ overflowed.
    OutOfTimeError
        ``deadline`` passed.
    """
    n = problem.n
    bp = np.asarray(breakpoints, dtype=float)
    S_bp = sensor_matrices(problem, path, bp)
    scale = _scale(problem, float(np.max(np.abs(S_bp))))
    system = _System(problem, path, scale)
    system.evals += bp.size
    rate = system.norm_bound(scale * S_bp)
    counts = np.ceil(np.diff(bp) * np.maximum(rate[:-1], rate[1:]) / START_THETA)
    needed = float(np.sum(counts))
    if not needed <= MAX_PANELS:  # before allocating: the panels' times alone would not fit
        raise TooLargeError(
            f"the Riccati equation (6) is too stiff for the piecewise integrator: the "
            f"sensor's C(p)ᵀ R⁻¹ C(p) (K = {problem.basis.K:.6g}, R = "
            f"{float(np.min(np.diag(np.atleast_2d(problem.R_matrix)))):.6g}) makes it need "
            f"{needed:.3g} panels over the horizon, more than {MAX_PANELS:.0e}; is K or R "
            f"in the units intended?",
            needed=8.0 * needed,
            allowed=8.0 * MAX_PANELS,
        )
    counts = np.maximum(1, counts).astype(int)
    per_chunk = chunk_panels(n)
    bp_given, bp, counts, given = bp, *_split_long(bp, counts, per_chunk)
    atol_s = atol / scale
    M = problem.M

    def check_time(t: float) -> None:
        if deadline is not None and time.perf_counter() > deadline:
            raise OutOfTimeError(
                f"the evaluator's Riccati integration stopped by the time limit at "
                f"t = {t:.6g} of [{problem.t0:g}, {problem.tf:g}]"
            )

    Sigma_bp = np.empty((bp.size, n, n))
    S0 = problem.Sigma0 / scale
    Sigma_bp[0] = S0
    integral, cost_errors, spread, carried = 0.0, 0.0, 0.0, 0.0
    panels_total, halved = 0, 0
    c1 = 0
    ends = np.cumsum(counts)  # starting panels up to the end of each breakpoint interval
    while c1 < bp.size - 1:
        c0 = c1
        check_time(bp[c0])
        done = ends[c0 - 1] if c0 else 0
        c1 = max(c0 + 1, int(np.searchsorted(ends, done + per_chunk, side="right")))
        owner = np.repeat(np.arange(c0, c1), counts[c0:c1])
        k = np.arange(owner.size) - np.repeat(
            np.cumsum(counts[c0:c1]) - counts[c0:c1], counts[c0:c1]
        )
        width = (bp[owner + 1] - bp[owner]) / counts[owner]
        a = bp[owner] + k * width
        b = np.where(k == counts[owner] - 1, bp[owner + 1], a + width)
        zero = np.zeros(a.size, dtype=int)
        panels = _Panels(a, b, owner, zero, system.transitions(a, b))
        most = GROWTH * a.size
        while True:
            got = _singular_is_failure(_assess, bp[c0], system, panels, S0, M, rtol, atol_s)
            bad = got.bad
            if not bad.any():
                break
            room = most - panels.a.size  # memory: halve the worst first
            if room <= 0:
                break
            if np.count_nonzero(bad) > room:
                bad = bad & (got.ratio >= np.sort(got.ratio[bad])[-room])
            check_time(bp[c0])
            halved += int(np.count_nonzero(bad))
            panels = panels.halve(system, bad)
        _check_positive(got.Sigma, panels, scale)
        integral += float(np.sum(got.cost)) * scale
        cost_errors += float(np.sum(got.cost_error)) * scale
        # the defects carried on, relative to Σ, and their effect on the cost
        stretch, local = _singular_is_failure(
            _carried, bp[c0], panels.Phi[:, 3], got.Sigma, got.defect
        )
        for rho, d, cost in zip(stretch.tolist(), local.tolist(), got.cost.tolist(), strict=True):
            before = carried
            carried = rho * carried + d
            spread += 0.5 * cost * (before + carried)
        panels_total += panels.a.size
        last = np.flatnonzero(np.diff(np.append(panels.owner, -1)) != 0)
        Sigma_bp[panels.owner[last] + 1] = got.Sigma[last, 4]
        S0 = got.Sigma[-1, 4]
    if problem.cost == "running":
        total = cost_errors + spread * scale
        estimate = total / abs(integral) if integral else 0.0
    else:
        estimate = carried
    return Piecewise(
        breakpoints=bp_given,
        Sigma=Sigma_bp[given] * scale,
        integral=integral,
        error_estimate=float(estimate),
        panels=panels_total,
        halved=halved,
        sensor_evals=system.evals,
    )


@one_line_out_of_memory("the evaluator's piecewise Riccati integration")
def piecewise_evaluation(problem: Problem, run: Setup, deadline: float | None = None) -> Evaluation:
    """Cost (4) or (5) of a trajectory by :func:`integrate`, knot interval by knot interval,
    on the arguments :func:`~fieldwatch.model.riccati.prepare` checked.

    Call :func:`fieldwatch.model.judge.evaluate` (``integrator="piecewise"``), whose
    parameters and errors these are; ``deadline`` is checked between chunks of
    :data:`CHUNK` knot intervals.
    """
    path = run.path
    inside = path.knots[(path.knots > problem.t0) & (path.knots < problem.tf)]
    breakpoints = np.unique(np.concatenate([[problem.t0, problem.tf], inside, run.t_int]))
    n = problem.n
    check_memory(
        memory_estimate(n, breakpoints.size),
        f"the evaluator's piecewise Riccati integration (n = {n}: {breakpoints.size:,} "
        f"breakpoints)",
        "the evaluator integrates the full covariance; use fewer basis functions",
    )
    out = integrate(
        problem, path, breakpoints, rtol=run.rtol, atol=run.atol, deadline=deadline
    )
    w = trace_weights(problem.M)
    at = np.searchsorted(breakpoints, run.t_int)
    Sigma_int = out.Sigma[at]
    if not np.all(np.isfinite(Sigma_int)) or not np.isfinite(out.integral):
        raise NonFiniteError(
            "Riccati integration overflowed: Sigma or ∫ tr(M Sigma) dt is not finite"
        )
    packed_int = pack(Sigma_int)
    k = run.t_out.size
    return evaluation(
        problem,
        path,
        run.t_int[:k],
        Sigma_int,
        packed_int[:k] @ w,
        out.integral,
        float(w @ packed_int[-1]),
        nfev=out.sensor_evals,
        integrator="piecewise",
        error_estimate=out.error_estimate,
    )
