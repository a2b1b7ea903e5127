"""The exact log-likelihood of readings under ``(A, Q, R)``, in JAX, and its maximisation.

The model is the one the filter of :mod:`fieldwatch.model.kalman` assumes
(docs/model.md): ``ẋ = A x + w`` with ``w`` of intensity ``Q``,
``x(t0) ~ N(x̄0, Σ0)``, and reading ``k`` is
``y_k = C(p_k) x(t_k) + v_k``, ``v_k ~ N(0, R/Δ_k)`` (``Δ_k`` its averaging
interval, :meth:`~fieldwatch.model.kalman.Readings.intervals`). Between two
readings the weights move by the exact discretisation ``(F_h, Q_h)``
(:func:`fieldwatch.model.kalman.discretize`, Van Loan), so irregular times
and gaps are exact. The readings' joint density is, by the innovations
(prediction-error) decomposition,

.. math::
    \\log L = -\\tfrac12 \\sum_k \\left(\\log 2\\pi S_k + e_k^2 / S_k\\right),\\qquad
    e_k = y_k - c_k \\hat x_k^-,\\quad S_k = c_k P_k^- c_k^T + R/Δ_k,

with ``x̂⁻, P⁻`` the filter's prediction (Theorem 2 / Remark 1 on readings:
``P⁻ = F P Fᵀ + Q_h``, the update ``K = P⁻cᵀ/S``). A team's readings at one
time are one update of rank ``|J|`` with noise ``diag(R_J)/Δ``; with a diagonal
R that update equals the robots' scalar updates in turn (gap 0 between them,
``F = I``, ``Q_0 = 0``), which is how they are processed here.

Parameters are unconstrained reals ``θ`` (:class:`Parameterization`):

- ``A`` stable by construction: ``diag(−e^{a})`` (``"diagonal"``), ``−e^{a} I``
  (``"scalar"``), or ``−(L Lᵀ + εI) + (S − Sᵀ)`` (``"full"``; ``L`` lower
  triangular with a log diagonal, ``S`` strictly lower: every A whose symmetric
  part is negative definite);
- ``Q`` positive: ``diag(e^{q})``, ``e^{q} I``, or ``L Lᵀ`` (Cholesky, log diagonal);
- ``R`` positive, one per robot: ``e^{r}``;
- optionally the basis width ``σ_c = e^{s}`` (eq. (1)); the scale ``K`` is never
  fitted: it trades off exactly with the scale of ``Q`` and ``Σ0``.

The prediction for a diagonal A is in closed form,
``F = diag(e^{a_i h})``, ``(Q_h)_{ij} = Q_{ij} (e^{(a_i + a_j) h} − 1) / (a_i + a_j)``;
for a full A it is :func:`~fieldwatch.model.kalman.discretize_jax` (Van Loan with doubling, as
:func:`~fieldwatch.model.kalman.discretize`). Either is computed once per
distinct gap between readings (a survey at 10 Hz has one or two). The filter is
one :func:`jax.lax.scan`, checkpointed in blocks of about ``√N`` readings for
long series; its gradient is reverse-mode differentiation and the observed
information the Hessian of ``−log L`` (:func:`jax.hessian`).

:func:`fit_model` maximises ``log L`` (L-BFGS-B with the JAX gradient, then a
Newton step on the Hessian) and returns a :class:`FitResult` whose ``success``
says whether the maximum was reached: the optimiser converged, the Hessian is
positive definite there and the Newton decrement is below tolerance.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.linalg import solve_continuous_lyapunov  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from ..errors import NonFiniteError, invalid  # noqa: E402
from .field import RBFBasis  # noqa: E402
from .kalman import Readings, discretize_jax  # noqa: E402
from .problem import Problem, as_array, as_vector  # noqa: E402

#: structures of A and of Q
STRUCTURES = ("diagonal", "full", "scalar")
#: ``ε`` of the full A's ``−(L Lᵀ + εI)``: its symmetric part stays negative definite
FULL_A_EPS = 1e-9
#: a fit has converged when the Newton decrement ``½ gᵀ H⁻¹ g`` (log-likelihood units) is below
NEWTON_TOL = 1e-6
#: the most parameters whose Hessian :meth:`Likelihood.hessian` takes by differences ("auto")
DIFFERENCE_HESSIAN_MAX = 24
#: Newton steps after L-BFGS-B, at most
NEWTON_STEPS = 20
#: readings beyond this many domain diagonals outside the domain are refused
OUTSIDE = 1.0
#: XLA's CPU options for the functions compiled here: the element-wise loop emitters, as
#: :data:`fieldwatch.methods.gradient_cost.CPU_COMPILER_OPTIONS` (measured there). On a
#: 2,000-reading n = 2 likelihood they cut the gradient's compile from 5.3 s to 3.2 s and the
#: Hessian's from 17 s to 4.4 s (loaded 2-core machine), the same values to 1e-15.
CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}
#: readings per iteration of the filter's compiled loop
UNROLL = 2
#: 97.5 % quantile of the standard normal: 95 % intervals
Z95 = 1.959963984540054


# --------------------------------------------------------------------------- discretisation






def _discretize_diagonal(a, Q, h):
    """``(f, Q_h)`` for ``A = diag(a)``: ``F = diag(f)``, ``f = e^{a h}``, and
    ``(Q_h)_ij = Q_ij (e^{(a_i + a_j) h} − 1) / (a_i + a_j)`` (exact; ``a < 0``)."""
    s = a[:, None] + a[None, :]
    return jnp.exp(a * h), Q * (jnp.expm1(s * h) / s)


# --------------------------------------------------------------------------- parameters


def _jit(fun, **kwargs):
    """``jax.jit`` with :data:`CPU_COMPILER_OPTIONS` on a CPU (JAX's defaults elsewhere)."""
    if jax.default_backend() == "cpu":
        try:
            return jax.jit(fun, compiler_options=CPU_COMPILER_OPTIONS, **kwargs)
        except TypeError:  # a JAX without compiler_options
            pass
    return jax.jit(fun, **kwargs)


def _tril(n: int, strict: bool = False) -> tuple[np.ndarray, np.ndarray]:
    return np.tril_indices(n, -1 if strict else 0)


@dataclass(frozen=True)
class Parameterization:
    """The map from unconstrained ``θ`` to ``(A, Q, R, σ_c)`` (module docstring).

    Parameters
    ----------
    n : int
        Basis functions.
    m : int
        Robots (one ``R`` each).
    a, q : {"diagonal", "full", "scalar"}
        Structure of A and of Q.
    fit_sigma : bool
        Whether ``σ_c`` is a parameter.
    """

    n: int
    m: int = 1
    a: str = "diagonal"
    q: str = "diagonal"
    fit_sigma: bool = False

    def __post_init__(self) -> None:
        for name in ("a", "q"):
            value = getattr(self, name)
            if value not in STRUCTURES:
                raise invalid(name, f"must be one of {list(STRUCTURES)}; got {value!r}")

    # sizes of the blocks of θ, in order A, Q, R, σ
    def _sizes(self) -> list[int]:
        n = self.n
        size = {"diagonal": n, "scalar": 1}
        na = size.get(self.a, n * n)
        nq = size.get(self.q, n * (n + 1) // 2)
        return [na, nq, self.m, int(self.fit_sigma)]

    @property
    def size(self) -> int:
        """Length of ``θ``."""
        return sum(self._sizes())

    def split(self, theta):
        edges = np.cumsum([0, *self._sizes()])
        return [theta[edges[i] : edges[i + 1]] for i in range(4)]

    def unpack(self, theta, sigma0: float):
        """``(A, Q, R, σ_c)`` from ``θ`` (JAX arrays; ``R`` shape (m,)).

        For a diagonal or scalar A, ``A`` is returned as its diagonal, shape (n,).
        """
        n = self.n
        ta, tq, tr, ts = self.split(theta)
        if self.a == "diagonal":
            A = -jnp.exp(ta)
        elif self.a == "scalar":
            A = -jnp.exp(ta[0]) * jnp.ones(n)
        else:
            nl = n * (n + 1) // 2
            L = _lower(ta[:nl], n)
            S = jnp.zeros((n, n)).at[_tril(n, strict=True)].set(ta[nl:])
            A = -(L @ L.T + FULL_A_EPS * jnp.eye(n)) + (S - S.T)
        if self.q == "diagonal":
            Q = jnp.diag(jnp.exp(tq))
        elif self.q == "scalar":
            Q = jnp.exp(tq[0]) * jnp.eye(n)
        else:
            L = _lower(tq, n)
            Q = L @ L.T
        R = jnp.exp(tr)
        sigma = jnp.exp(ts[0]) if self.fit_sigma else sigma0
        return A, Q, R, sigma

    def pack(self, A: np.ndarray, Q: np.ndarray, R: np.ndarray, sigma: float) -> np.ndarray:
        """``θ`` of given ``(A, Q, R, σ_c)``: the start of a fit.

        ``A`` is reduced to the structure (its diagonal, or their mean); a full
        A whose symmetric part is not negative definite starts from its
        diagonal; ``Q`` likewise (a full one's Cholesky factor).

        Raises
        ------
        InputError
            A diagonal entry of ``A`` is ``>= 0``, or ``Q``, ``R``, ``σ_c`` is not positive.
        """
        n = self.n
        A = np.asarray(A, dtype=float)
        Q = np.asarray(Q, dtype=float)
        R = np.broadcast_to(np.asarray(R, dtype=float), (self.m,))
        d = np.diag(A)
        if not np.all(d < 0):
            i = int(np.flatnonzero(d >= 0)[0])
            raise invalid(
                "A",
                f"must start stable: the fit's A is stable by construction (-exp(a) on the "
                f"diagonal), so each diagonal entry of the start must be < 0; A[{i + 1},{i + 1}]"
                f" = {d[i]:g}",
            )
        if not np.all(np.diag(Q) > 0):
            raise invalid("Q", f"must start positive on the diagonal; got {np.diag(Q).tolist()}")
        if not np.all(R > 0):
            raise invalid("R", f"must start > 0 (it is fitted as log R); got {R.tolist()}")
        if not sigma > 0:
            raise invalid("basis.sigma", f"must start > 0; got {sigma!r}")
        if self.a == "diagonal":
            ta = np.log(-d)
        elif self.a == "scalar":
            ta = np.array([np.log(-np.mean(d))])
        else:
            sym = 0.5 * (A + A.T)
            skew = 0.5 * (A - A.T)
            try:
                L = np.linalg.cholesky(-sym - FULL_A_EPS * np.eye(n))
            except np.linalg.LinAlgError:  # not representable: start from the diagonal
                L = np.diag(np.sqrt(np.maximum(-d - FULL_A_EPS, 1e-12)))
                skew = np.zeros((n, n))
            ta = np.concatenate([_lower_pack(L), skew[_tril(n, strict=True)]])
        if self.q == "diagonal":
            tq = np.log(np.diag(Q))
        elif self.q == "scalar":
            tq = np.array([np.log(np.mean(np.diag(Q)))])
        else:
            try:
                L = np.linalg.cholesky(0.5 * (Q + Q.T))
            except np.linalg.LinAlgError:
                L = np.diag(np.sqrt(np.diag(Q)))
            tq = _lower_pack(L)
        ts = np.array([np.log(sigma)]) if self.fit_sigma else np.zeros(0)
        return np.concatenate([ta, tq, np.log(R), ts])

    def natural(self, theta, sigma0: float):
        """The reported parameters (the entries of ``A``, ``Q``, ``R``, ``σ_c``), a JAX vector."""
        A, Q, R, sigma = self.unpack(theta, sigma0)
        n = self.n
        if self.a == "diagonal":
            va = A
        elif self.a == "scalar":
            va = A[:1]
        else:
            va = A.reshape(-1)
        if self.q == "diagonal":
            vq = jnp.diag(Q)
        elif self.q == "scalar":
            vq = Q[:1, 0]
        else:
            vq = Q[jnp.triu_indices(n)]
        parts = [va, vq, R]
        if self.fit_sigma:
            parts.append(jnp.atleast_1d(sigma))
        return jnp.concatenate(parts)

    def names(self) -> list[str]:
        """Labels of :meth:`natural`'s entries, 1-based: ``A_11``, ``Q_11``, ``R``, ``sigma``."""
        n = self.n
        if self.a == "diagonal":
            na = [_label("A", i, i, n) for i in range(1, n + 1)]
        elif self.a == "scalar":
            na = ["A"]
        else:
            na = [_label("A", i, j, n) for i in range(1, n + 1) for j in range(1, n + 1)]
        if self.q == "diagonal":
            nq = [_label("Q", i, i, n) for i in range(1, n + 1)]
        elif self.q == "scalar":
            nq = ["Q"]
        else:
            nq = [_label("Q", i + 1, j + 1, n) for i, j in zip(*np.triu_indices(n), strict=True)]
        nr = ["R"] if self.m == 1 else [f"R_{j}" for j in range(1, self.m + 1)]
        return na + nq + nr + (["sigma"] if self.fit_sigma else [])

    def log_scaled(self) -> np.ndarray:
        """Which natural parameters are ``±exp(θ_i)`` of one ``θ_i`` (their intervals come
        from θ's, so they keep their sign), shape (size of :meth:`natural`,)."""
        n = self.n
        la = {"diagonal": [True] * n, "scalar": [True]}.get(self.a, [False] * n * n)
        lq = {"diagonal": [True] * n, "scalar": [True]}.get(self.q, [False] * (n * (n + 1) // 2))
        return np.array(la + lq + [True] * self.m + [True] * int(self.fit_sigma))


def _label(name: str, i: int, j: int, n: int) -> str:
    return f"{name}_{i}{j}" if n < 10 else f"{name}_{i},{j}"


def _lower(v, n: int):
    """Lower-triangular ``L`` from its packed entries, the diagonal as logs."""
    L = jnp.zeros((n, n)).at[_tril(n)].set(v)
    d = jnp.arange(n)
    return L.at[d, d].set(jnp.exp(L[d, d]))


def _lower_pack(L: np.ndarray) -> np.ndarray:
    n = L.shape[0]
    M = np.array(L, dtype=float)
    d = np.arange(n)
    M[d, d] = np.log(np.abs(M[d, d]))
    return M[_tril(n)]


# --------------------------------------------------------------------------- data


@dataclass(frozen=True, eq=False)
class LikelihoodData:
    """Readings laid out for the scan: per reading, the gap before it, its noise and row.

    Attributes
    ----------
    y : ndarray, shape (N,)
    gap : ndarray of int, shape (N,)
        Index into ``gaps`` of the time since the previous reading (or ``t0``).
    gaps : ndarray, shape (G,)
        The distinct gaps (equal to 12 digits of the horizon), ``gaps[0] = 0``.
    weight : ndarray, shape (N,)
        ``1/Δ_k``: reading k's noise variance is ``R_j / Δ_k``.
    robot : ndarray of int, shape (N,)
        0-based robot of each reading.
    d2 : ndarray, shape (N, n)
        ``‖p_k − q_i‖²``.
    n_readings : int
        ``N`` before padding to whole blocks (padded rows have ``mask = 0``).
    mask : ndarray, shape (N,)
    block : int
        Readings per checkpointed block.
    """

    y: np.ndarray
    gap: np.ndarray
    gaps: np.ndarray
    weight: np.ndarray
    robot: np.ndarray
    d2: np.ndarray
    mask: np.ndarray
    n_readings: int
    block: int
    t: np.ndarray


def prepare(problem: Problem, readings: Readings, *, block: int | None = None) -> LikelihoodData:
    """Check readings against a problem and lay them out for :func:`loglik`.

    Raises
    ------
    InputError
        Readings before ``t0``, from a robot the problem lacks, at positions
        farther than :data:`OUTSIDE` domain diagonals outside the domain, or a
        single reading at ``t0`` (no averaging interval).
    """
    if not isinstance(readings, Readings):
        raise invalid(
            "readings", f"must be a fieldwatch.model.kalman.Readings; got {type(readings).__name__}"
        )
    if readings.robots > problem.m:
        k = int(np.argmax(readings.robot))
        raise invalid(
            "readings",
            f"row {k + 1} comes from robot {readings.robots}, but the scenario has "
            f"{problem.m} robot{'s' if problem.m > 1 else ''}",
        )
    t = readings.t
    if t[0] < problem.t0:
        raise invalid(
            "readings", f"must start at or after t0 = {problem.t0}; row 1 is at t = {t[0]}"
        )
    far = OUTSIDE * problem.domain.size
    outside = np.flatnonzero(~problem.domain.contains(readings.p, tol=far))
    if outside.size:
        k = int(outside[0])
        raise invalid(
            "readings",
            f"row {k + 1} is at ({readings.p[k, 0]:g}, {readings.p[k, 1]:g}), more than "
            f"{OUTSIDE:g} domain diagonal ({far:.4g}) outside the domain x in "
            f"{list(problem.domain.x)}, y in {list(problem.domain.y)}",
        )
    delta = readings.intervals(problem.t0)
    if not np.all(np.isfinite(delta) & (delta > 0)):
        raise invalid(
            "readings",
            "a reading has no averaging interval (a single reading at t0, or times beyond "
            "float range); give times after t0",
        )
    N = t.size
    steps = np.diff(np.concatenate([[problem.t0], t]))
    # gaps equal to 12 digits of the horizon share one discretisation (10 Hz times differ in ulps)
    scale = max(float(t[-1] - problem.t0), 1.0) * 1e-12
    keys = np.round(steps / scale)
    keys[steps == 0] = 0.0
    uniq, first, index = np.unique(keys, return_index=True, return_inverse=True)
    gaps = steps[first]
    if uniq[0] != 0.0:  # the padding's gap, 0
        gaps = np.concatenate([[0.0], gaps])
        index = index + 1
    else:
        gaps[0] = 0.0
    block = block or max(16, int(math.ceil(math.sqrt(N))))
    total = int(math.ceil(N / block)) * block
    pad = total - N

    def padded(a, value):
        return np.concatenate([a, np.full((pad, *a.shape[1:]), value, dtype=a.dtype)])

    robot = np.zeros(N, dtype=int) if readings.robot is None else readings.robot.astype(int) - 1
    d2 = np.sum((readings.p[:, None, :] - problem.basis.centres[None, :, :]) ** 2, axis=-1)
    return LikelihoodData(
        y=padded(readings.y, 0.0),
        gap=padded(index.astype(np.int32), 0),
        gaps=gaps,
        weight=padded(1.0 / delta, 1.0),
        robot=padded(robot.astype(np.int32), 0),
        d2=padded(d2, 0.0),
        mask=padded(np.ones(N), 0.0),
        n_readings=N,
        block=block,
        t=t,
    )


# --------------------------------------------------------------------------- the filter


def _arrays(data: LikelihoodData) -> dict[str, Any]:
    return {
        k: jnp.asarray(getattr(data, k))
        for k in ("y", "gap", "gaps", "weight", "robot", "d2", "mask")
    }


def _filter(A, Q, R, sigma, arrays, prior, *, full: bool, K: float, blocks: int, keep: bool):
    """The innovations filter: ``log L`` and (``keep``) each reading's ``(e_k, S_k)``.

    ``A`` is the diagonal, shape (n,), unless ``full``; ``R`` one per robot, shape (m,);
    ``prior = (x̄0, Σ0)``. Padded readings (``mask = 0``) have ``c = 0`` and gap 0, so they
    change nothing; their terms are masked out of ``log L``.
    """
    gaps = arrays["gaps"]
    if full:
        Fs, Qs = jax.vmap(lambda h: discretize_jax(A, Q, h))(gaps)
    else:
        Fs, Qs = jax.vmap(lambda h: _discretize_diagonal(A, Q, h))(gaps)
    n = Q.shape[0]
    per = {
        "y": arrays["y"],
        "gap": arrays["gap"],
        "r": R[arrays["robot"]] * arrays["weight"],  # R_j / Δ_k
        # C(p_k), eq. (1), all at once (padding: c = 0)
        "c": arrays["mask"][:, None] * K * jnp.exp(-arrays["d2"] / (2.0 * sigma**2)),
        "mask": arrays["mask"],
    }
    per = {k: v.reshape(blocks, -1, *v.shape[1:]) for k, v in per.items()}
    log2pi = math.log(2.0 * math.pi)

    def step(carry, z):
        x, P = carry
        F, Qh = Fs[z["gap"]], Qs[z["gap"]]
        if full:
            x = F @ x  # x̂⁻ = F x̂
            P = F @ P @ F.T + Qh  # P⁻ = F P Fᵀ + Q_h
        else:
            x = F * x
            P = P * jnp.outer(F, F) + Qh  # F P Fᵀ for a diagonal F
        c = z["c"]
        Pc = P @ c
        S = c @ Pc + z["r"]  # S = c P⁻ cᵀ + R/Δ
        e = z["y"] - c @ x  # innovation
        g = Pc / S  # K = P⁻cᵀ / S
        x = x + g * e
        P = P - jnp.outer(g, Pc)  # P = P⁻ − K S Kᵀ
        P = 0.5 * (P + P.T)
        term = z["mask"] * (jnp.log(S) + e * e / S + log2pi)
        return (x, P), ((term, e, S) if keep else term)

    def run_block(carry, zb):
        return jax.lax.scan(step, carry, zb, unroll=UNROLL)

    if per["y"].size * n * n > 4_000_000:  # tapes beyond ~30 MB: recompute blocks
        run_block = jax.checkpoint(run_block)
    (x, P), out = jax.lax.scan(run_block, (prior[0], prior[1]), per)
    if keep:
        term, e, S = (o.reshape(-1) for o in out)
        return -0.5 * jnp.sum(term), e, S, x, P
    return -0.5 * jnp.sum(out)


def _theta_loglik(theta, arrays, prior, K, sigma0, *, par, blocks, keep=False):
    """:func:`_filter` at ``θ`` (:meth:`Parameterization.unpack`)."""
    A, Q, R, sigma = par.unpack(theta, sigma0)
    return _filter(
        A, Q, R, sigma, arrays, prior, full=par.a == "full", K=K, blocks=blocks, keep=keep
    )


_STATIC = ("par", "blocks")
_value = _jit(_theta_loglik, static_argnames=_STATIC)


def _theta_loglik_aux(theta, arrays, prior, K, sigma0, *, par, blocks):
    """``(log L, (e, S, x̂_N, P_N))``: the innovations ride along with the gradient's program."""
    value, e, S, x, P = _theta_loglik(
        theta, arrays, prior, K, sigma0, par=par, blocks=blocks, keep=True
    )
    return value, (e, S, x, P)


_value_and_grad = _jit(
    jax.value_and_grad(_theta_loglik_aux, has_aux=True), static_argnames=_STATIC
)
_hessian = _jit(jax.hessian(_theta_loglik), static_argnames=_STATIC)


def _natural_of(theta, sigma0, *, par):
    return par.natural(theta, sigma0)


_natural = _jit(_natural_of, static_argnames=("par",))
_natural_jacobian = _jit(jax.jacfwd(_natural_of), static_argnames=("par",))


class Likelihood:
    """``log L(θ)`` of readings under a problem, with its gradient and Hessian (jitted once).

    Parameters
    ----------
    problem : Problem
        Supplies the basis (centres, ``K``, ``σ_c``), ``t0``, ``Σ0`` (the prior at
        ``t0``) and the domain the readings are checked against.
    readings : Readings
    par : Parameterization
    x0_mean : array_like, shape (n,), optional
        Prior mean ``x̄0`` at ``t0``; default zero (as :func:`~fieldwatch.model.kalman.estimate`).
    block : int, optional
        Readings per checkpointed block (default about ``√N``).
    n_fit : int, optional
        Only the first ``n_fit`` readings count (the rest are held out: the filter only
        predicts through them). The program is the one of all the readings, so a
        held-out fit and the full likelihood share one compilation.
    """

    def __init__(
        self,
        problem: Problem,
        readings: Readings,
        par: Parameterization,
        *,
        x0_mean: Any = None,
        block: int | None = None,
        n_fit: int | None = None,
    ):
        if par.n != problem.n or par.m != problem.m:
            raise invalid(
                "par", f"is for n = {par.n}, m = {par.m}; the problem has n = {problem.n}, "
                f"m = {problem.m}"
            )
        self.problem = problem
        self.par = par
        self.data = prepare(problem, readings, block=block)
        x0 = np.zeros(problem.n) if x0_mean is None else as_vector(x0_mean, problem.n, "x0_mean")
        self.prior = (jnp.asarray(x0), jnp.asarray(problem.Sigma0))
        self._arrays = _arrays(self.data)
        self._n_fit = self.data.n_readings if n_fit is None else int(n_fit)
        if not 0 < self._n_fit <= self.data.n_readings:
            raise invalid(
                "n_fit", f"must be in 1..{self.data.n_readings}; got {n_fit!r}"
            )
        if self._n_fit < self.data.n_readings:  # held out: c = 0 and no term (as padding)
            mask = np.array(self.data.mask)
            mask[self._n_fit :] = 0.0
            self._arrays["mask"] = jnp.asarray(mask)
        # what the compiled functions take besides θ; par and blocks are static (compiled once
        # per structure and shape, shared by every Likelihood of that shape)
        self._args = (self._arrays, self.prior, float(problem.basis.K), float(problem.basis.sigma))
        self._static = {"par": par, "blocks": self.data.y.size // self.data.block}
        self._last: tuple[np.ndarray, Any] | None = None  # θ and the innovations there

    @property
    def n_readings(self) -> int:
        """Readings that count (``n_fit``)."""
        return self._n_fit

    def start(self, source: Any = None) -> np.ndarray:
        """``θ`` of a start: the problem's own ``(A, Q, R, σ_c)`` (None), another
        :class:`Problem`, a :class:`FitResult`, or a mapping with keys ``A``, ``Q``, ``R``
        (and ``sigma``) missing ones from the problem."""
        pr = self.problem
        values = {"A": pr.A, "Q": pr.Q, "R": _per_robot_R(pr), "sigma": pr.basis.sigma}
        if isinstance(source, FitResult):
            source = source.problem
        if isinstance(source, Problem):
            values.update(A=source.A, Q=source.Q, R=_per_robot_R(source), sigma=source.basis.sigma)
        elif isinstance(source, Mapping):
            unknown = set(source) - set(values)
            if unknown:
                raise invalid("start", f"has unknown keys {sorted(unknown)}; known: A, Q, R, sigma")
            for key, value in source.items():
                if key == "sigma":
                    values[key] = float(value)
                elif key == "R":
                    values[key] = as_array(value, "start.R")
                else:
                    values[key] = _square(value, pr.n, f"start.{key}")
        elif source is not None:
            raise invalid(
                "start", f"must be a Problem, a FitResult or a mapping; got {type(source).__name__}"
            )
        R = np.asarray(values["R"], dtype=float)
        if R.ndim == 2:
            R = np.diag(R)
        if not np.all(R > 0):
            raise invalid("start.R", f"must be > 0 (it is fitted as log R); got {R.tolist()}")
        return self.par.pack(values["A"], values["Q"], R, values["sigma"])

    def __call__(self, theta) -> float:
        """``log L(θ)``."""
        return float(_value(jnp.asarray(theta), *self._args, **self._static))

    def value_and_grad(self, theta) -> tuple[float, np.ndarray]:
        """``log L(θ)`` and its gradient in ``θ``."""
        (v, aux), g = _value_and_grad(jnp.asarray(theta), *self._args, **self._static)
        self._last = (np.array(theta, dtype=float), aux)
        return float(v), np.asarray(g)

    def hessian(self, theta, method: str = "auto") -> np.ndarray:
        """Hessian of ``log L`` in ``θ`` (the observed information is its negative).

        ``method="jax"``: :func:`jax.hessian` (forward over reverse mode, exact);
        ``"differences"``: central differences of the JAX gradient,
        ``(∇ log L(θ + h e_i) − ∇ log L(θ − h e_i)) / 2h`` with
        ``h = 1e-4 max(1, |θ_i|)`` (error O(h²), about 1e-8 relative, and no
        second program to compile: 2k gradients, k = len(θ)); ``"auto"``:
        differences for up to :data:`DIFFERENCE_HESSIAN_MAX` parameters, where
        compiling the exact Hessian takes longer than the 2k gradients.
        """
        theta = np.asarray(theta, dtype=float)
        if method == "auto":
            method = "differences" if theta.size <= DIFFERENCE_HESSIAN_MAX else "jax"
        if method == "jax":
            return np.asarray(_hessian(jnp.asarray(theta), *self._args, **self._static))
        if method != "differences":
            raise invalid("method", f"must be 'auto', 'jax' or 'differences'; got {method!r}")
        H = np.empty((theta.size, theta.size))
        for i in range(theta.size):
            h = 1e-4 * max(1.0, abs(theta[i]))
            up, down = theta.copy(), theta.copy()
            up[i] += h
            down[i] -= h
            H[:, i] = (self.value_and_grad(up)[1] - self.value_and_grad(down)[1]) / (2 * h)
        return 0.5 * (H + H.T)

    def innovations(self, theta) -> dict[str, np.ndarray]:
        """The filter at ``θ``: innovations ``e_k``, their variances ``S_k`` and the
        standardised ``e_k/√S_k`` (N(0, 1), independent, if the model is right), the
        last reading's ``x̂`` and ``P``."""
        theta = np.asarray(theta, dtype=float)
        if self._last is None or not np.array_equal(self._last[0], theta):
            self.value_and_grad(theta)
        e, S, x, P = self._last[1]
        N = self.n_readings
        e, S = np.asarray(e)[:N], np.asarray(S)[:N]
        return {
            "t": self.data.t[:N], "e": e, "S": S, "z": e / np.sqrt(S),
            "x": np.asarray(x), "P": np.asarray(P),
        }

    def natural(self, theta) -> np.ndarray:
        """The reported parameters at ``θ`` (:meth:`Parameterization.natural`)."""
        sigma0 = float(self.problem.basis.sigma)
        return np.asarray(_natural(jnp.asarray(theta), sigma0, par=self.par))

    def natural_jacobian(self, theta) -> np.ndarray:
        sigma0 = float(self.problem.basis.sigma)
        return np.asarray(_natural_jacobian(jnp.asarray(theta), sigma0, par=self.par))

    def problem_at(self, theta, Sigma0: Any = None) -> Problem:
        """The problem with ``(A, Q, R, σ_c)`` of ``θ`` (and ``Sigma0`` if given)."""
        A, Q, R, sigma = self.par.unpack(jnp.asarray(theta), self.problem.basis.sigma)
        A = np.asarray(A)
        if A.ndim == 1:
            A = np.diag(A)
        R = np.asarray(R)
        pr = self.problem
        changes: dict[str, Any] = {
            "A": A,
            "Q": _symmetric(np.asarray(Q)),
            "R": float(R[0]) if pr.m == 1 else R,
        }
        if self.par.fit_sigma:
            b = pr.basis
            changes["basis"] = RBFBasis(centres=b.centres, sigma=float(sigma), K=b.K)
        if Sigma0 is not None:
            changes["Sigma0"] = Sigma0
        return pr.replace(**changes)


def _per_robot_R(problem: Problem) -> np.ndarray:
    """One noise level per robot (a team's correlated R: its diagonal)."""
    R = np.asarray(problem.R, dtype=float)
    return np.atleast_1d(R) if R.ndim < 2 else np.diag(R).copy()


def _square(value: Any, n: int, param: str) -> np.ndarray:
    a = as_array(value, param)
    if a.ndim == 0:
        a = float(a) * np.eye(n)
    if a.shape != (n, n):
        raise invalid(param, f"must be a scalar or have shape ({n}, {n}); got shape {a.shape}")
    return a


def _symmetric(S: np.ndarray) -> np.ndarray:
    return 0.5 * S + 0.5 * S.T


def loglik(problem: Problem, readings: Readings, *, x0_mean: Any = None) -> float:
    """The exact log-likelihood of readings under a problem's ``(A, Q, R, Σ0)`` (module docstring).

    One evaluation (it compiles the filter); ``A`` and ``Q`` as given, of any structure.
    """
    data = prepare(problem, readings)
    x0 = np.zeros(problem.n) if x0_mean is None else as_vector(x0_mean, problem.n, "x0_mean")
    full = not np.array_equal(problem.A, np.diag(np.diag(problem.A)))
    A = jnp.asarray(problem.A if full else np.diag(problem.A))
    value = _loglik_at(
        A, jnp.asarray(problem.Q), jnp.asarray(_per_robot_R(problem)), problem.basis.sigma,
        _arrays(data), (jnp.asarray(x0), jnp.asarray(problem.Sigma0)), full=full,
        K=problem.basis.K, blocks=data.y.size // data.block, keep=False,
    )
    return float(value)


_loglik_at = _jit(_filter, static_argnames=("full", "blocks", "keep"))


# --------------------------------------------------------------------------- the fit


@dataclass(frozen=True, eq=False)
class FitResult:
    """A maximum-likelihood fit of ``(A, Q, R[, σ_c])`` (:func:`fit_model`).

    Attributes
    ----------
    problem : Problem
        The fitted problem: the input with ``A``, ``Q``, ``R`` (and ``σ_c``)
        replaced by the estimates, and ``Sigma0`` the filter's posterior at the
        last reading (``sigma0="posterior"``) or the stationary covariance
        (``A P + P Aᵀ + Q = 0``, ``sigma0="stationary"``).
    estimates, stderr : dict of str -> float
        Each reported parameter (``A_11``, …, ``Q_11``, …, ``R``, ``sigma``) and its
        standard error, from the observed information ``−∇²log L`` by the delta
        method; ``inf`` where the information is singular.
    ci95 : dict of str -> (float, float)
        95 % intervals: for a parameter that is ``±exp(θ_i)`` the image of
        ``θ_i ± 1.96 se(θ_i)`` (it keeps its sign), else the estimate ± 1.96 SE.
    loglik : float
        ``log L`` at the estimate.
    aic, bic : float
        ``2k − 2 log L`` and ``k log N − 2 log L``.
    n_readings, n_params : int
    iterations : int
        Optimiser iterations (all starts).
    success : bool
        The optimiser converged, the Hessian is negative definite there and the
        Newton decrement is below :data:`NEWTON_TOL`.
    status : str
        ``"converged"``, ``"not converged"``, ``"not a maximum"`` or ``"not identifiable"``
        (the white-noise limit: :data:`WHITE_NOISE_DECORRELATION`).
    message : str
        What happened and, on failure, what to try.
    identifiability : list of str
        Combinations of ``θ`` the data cannot tell apart (eigenvectors of a nearly
        singular information), in words.
    theta : ndarray
        The unconstrained estimate; ``cov_theta`` its covariance ``(−∇²log L)⁻¹``.
    x_last, P_last : ndarray
        The filter's estimate and covariance at the last reading, under the fit.
    innovations : dict
        ``t``, ``z`` (standardised innovations) at the estimate.
    heldout_loglik, n_heldout : float, int
        With ``holdout``: the held-out readings' predictive log-likelihood given the
        fitted ones (``nan`` and 0 without).
    """

    problem: Problem
    par: Parameterization
    estimates: dict[str, float]
    stderr: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    loglik: float
    aic: float
    bic: float
    n_readings: int
    n_params: int
    iterations: int
    success: bool
    status: str
    message: str
    identifiability: list[str]
    theta: np.ndarray
    cov_theta: np.ndarray
    x_last: np.ndarray
    P_last: np.ndarray
    innovations: dict[str, np.ndarray]
    starts: list[dict[str, Any]] = field(default_factory=list)
    seconds: float = 0.0
    timing: dict[str, float] = field(default_factory=dict)
    newton_decrement: float = math.nan
    gradient_norm: float = math.nan
    heldout_loglik: float = math.nan
    n_heldout: int = 0

    def summary(self) -> dict[str, Any]:
        """The fit as JSON-ready numbers (``fit.json``)."""
        params = [
            {
                "name": k,
                "estimate": self.estimates[k],
                "stderr": _finite_or_none(self.stderr[k]),
                "ci95": [_finite_or_none(v) for v in self.ci95[k]],
            }
            for k in self.estimates
        ]
        return {
            "status": self.status,
            "success": self.success,
            "message": self.message,
            "structure": {"A": self.par.a, "Q": self.par.q, "fit_sigma": self.par.fit_sigma},
            "parameters": params,
            "loglik": self.loglik,
            "aic": self.aic,
            "bic": self.bic,
            "n_readings": self.n_readings,
            "n_params": self.n_params,
            "iterations": self.iterations,
            "newton_decrement": _finite_or_none(self.newton_decrement),
            "gradient_norm": _finite_or_none(self.gradient_norm),
            **(
                {"n_heldout": self.n_heldout,
                 "heldout_loglik": _finite_or_none(self.heldout_loglik)}
                if self.n_heldout else {}
            ),
            "identifiability": self.identifiability,
            "starts": self.starts,
            "seconds": self.seconds,
            "timing": self.timing,
        }


def _finite_or_none(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _split(readings: Readings, holdout: float) -> int:
    """Readings fitted when the last ``holdout`` share is held out (a time's readings together)."""
    t = readings.t
    k = int(math.floor((1.0 - holdout) * t.size))
    while 0 < k < t.size and t[k] == t[k - 1]:
        k += 1
    if not 0 < k < t.size:
        raise invalid(
            "readings", f"are too few to hold out {holdout:.0%} of them: {t.size} readings"
        )
    return k


#: a fitted field whose fastest rate times the typical gap between readings exceeds this
#: forgets itself between two readings (correlation below e^-20 ≈ 2e-9): the readings then
#: fix only its variance Q/(2|A|), not A and Q apart, and the fit is not reported converged
WHITE_NOISE_DECORRELATION = 20.0


def _white_noise(fitted: Problem, readings: Readings) -> str | None:
    """Why ``fitted`` is the white-noise limit of the model (``None`` if it is not): a rate of
    ``A`` so fast that the field decorrelates between readings, where only ``Q/(2|A|)`` is
    determined (the likelihood is flat along ``log|A| + log Q``, and the optimiser runs
    along it towards ``A → −∞``)."""
    t = np.unique(np.asarray(readings.t, dtype=float))
    if t.size < 2:
        return None
    gap = float(np.median(np.diff(t)))
    rates = -np.linalg.eigvals(np.atleast_2d(np.asarray(fitted.A, dtype=float))).real
    fastest = float(np.max(rates))
    if not fastest * gap > WHITE_NOISE_DECORRELATION:
        return None
    return (
        f"the fit ran to a field that forgets itself between readings: A's fastest rate "
        f"{fastest:.3g} /s against readings {gap:.3g} s apart (correlation e^-{fastest * gap:.3g})"
        f"; there the readings fix only the field's variance Q/(2|A|), not A and Q apart. Take "
        f"more readings near the bases, a longer survey, or a simpler structure (--a scalar, "
        f"--q scalar)"
    )


def _check_count(N: int, k: int) -> None:
    if N <= k:
        raise invalid(
            "readings",
            f"are too few: {N} reading{'s' if N != 1 else ''} for {k} parameters; a fit needs "
            f"more readings than parameters",
        )


def fit_model(
    problem: Problem,
    readings: Readings,
    *,
    a: str = "diagonal",
    q: str = "diagonal",
    fit_sigma: bool = False,
    start: Any = None,
    starts: int = 1,
    seed: int = 0,
    x0_mean: Any = None,
    sigma0: str = "posterior",
    maxiter: int = 500,
    hessian: bool = True,
    holdout: float = 0.0,
) -> FitResult:
    """Maximum-likelihood ``(A, Q, R[, σ_c])`` from readings (module docstring).

    Maximises :class:`Likelihood` by L-BFGS-B on ``−log L / N`` with the JAX
    gradient from ``start`` and ``starts − 1`` more starts (``θ`` of the start
    plus N(0, 0.5²) noise, seeded), keeps the best, takes one Newton step on the
    Hessian of ``log L`` there and reports standard errors from it (the observed
    information). Everything not fitted (domain, centres, ``K``, ``p0``, the
    horizon, the cost) is the problem's.

    Parameters
    ----------
    problem : Problem
        The basis, ``t0`` and the prior ``Σ0`` at ``t0`` (with ``x0_mean``); its
        ``A, Q, R, σ_c`` are the default start.
    readings : Readings
    a, q : {"diagonal", "full", "scalar"}
        Structure of A and of Q.
    fit_sigma : bool
        Also fit the basis width ``σ_c``.
    start : Problem, FitResult or mapping, optional
        Where to start (a warm start from an earlier fit); see :meth:`Likelihood.start`.
    starts : int
        Number of starts (>= 1).
    seed : int
        Seed of the extra starts.
    x0_mean : array_like, shape (n,), optional
        Prior mean at ``t0``; default zero.
    sigma0 : {"posterior", "stationary"}
        ``Sigma0`` of the fitted problem (see :class:`FitResult`).
    maxiter : int
        L-BFGS-B iterations per start.
    hessian : bool
        Compute the Hessian (standard errors, the Newton step); without it the
        fit is reported ``"not converged"`` unless the gradient alone is small.
    holdout : float
        Share of the readings, the last ones, held out of the fit (``0 <= holdout < 1``;
        a team's readings at one time stay together). The result's ``heldout_loglik``
        is their predictive log-likelihood given the fitted ones,
        ``log L(all) − log L(fitted part)`` at the estimate (:func:`compare_structures`).

    Returns
    -------
    FitResult
        Check ``success``: an unconverged fit is returned with ``success=False``
        and a message, never as an estimate to use.

    Raises
    ------
    InputError
        Bad structures, ``starts < 1``, readings the problem cannot take (see
        :func:`prepare`), no more readings than parameters, a start with a
        non-positive ``R``, ``Q`` or ``σ_c``, or an unstable diagonal of ``A``.
    """
    t_start = time.perf_counter()
    if sigma0 not in ("posterior", "stationary"):
        raise invalid("sigma0", f"must be 'posterior' or 'stationary'; got {sigma0!r}")
    if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
        raise invalid("starts", f"must be a whole number >= 1; got {starts!r}")
    if not (isinstance(holdout, (int, float)) and 0.0 <= holdout < 1.0):
        raise invalid("holdout", f"must be a share in [0, 1); got {holdout!r}")
    par = Parameterization(problem.n, problem.m, a=a, q=q, fit_sigma=bool(fit_sigma))
    n_fit = _split(readings, holdout) if holdout > 0 else None
    lik = Likelihood(problem, readings, par, x0_mean=x0_mean, n_fit=n_fit)
    _check_count(lik.n_readings, par.size)
    N = lik.n_readings
    theta0 = lik.start(start)
    rng = np.random.default_rng(seed)
    inits = [theta0] + [theta0 + 0.5 * rng.standard_normal(theta0.size) for _ in range(starts - 1)]

    def objective(th):
        v, g = lik.value_and_grad(th)
        if not np.isfinite(v) or not np.all(np.isfinite(g)):
            return np.inf, np.zeros_like(th)
        return -v / N, -g / N

    clock = {"prepare": time.perf_counter() - t_start}
    t_phase = time.perf_counter()
    lik.value_and_grad(theta0)  # compiles
    clock["compile_gradient"] = time.perf_counter() - t_phase
    t_phase = time.perf_counter()
    runs = []
    iterations = 0

    def lbfgsb(th, strict: bool):
        # loose first (Newton finishes from near the top); strict where Newton cannot start
        tol = {"ftol": 1e-14, "gtol": 1e-9} if strict else {"ftol": 1e-12, "gtol": 1e-7}
        return minimize(
            objective, th, jac=True, method="L-BFGS-B",
            options={"maxiter": maxiter, "maxcor": 20, **tol},
        )

    for i, th in enumerate(inits):
        res = lbfgsb(th, strict=False)
        iterations += int(res.nit)
        runs.append(
            {"start": i, "loglik": float(-res.fun * N) if np.isfinite(res.fun) else None,
             "converged": bool(res.success), "iterations": int(res.nit),
             "message": str(res.message)}
        )
        if np.isfinite(res.fun):
            runs[-1]["theta"] = res.x
    finite = [r for r in runs if r["loglik"] is not None]
    if not finite:
        raise _nonfinite()
    best = max(finite, key=lambda r: r["loglik"])
    theta = best.pop("theta")
    for r in runs:
        r.pop("theta", None)
    opt_ok = best["converged"]
    clock["lbfgsb"] = time.perf_counter() - t_phase
    t_phase = time.perf_counter()
    value, grad = lik.value_and_grad(theta)
    k = par.size
    decrement = math.nan
    cov = np.full((k, k), np.inf)
    words: list[str] = []
    definite = False
    newton = 0
    if hessian:
        # Newton on the exact Hessian from where L-BFGS-B stopped: quadratic convergence, and
        # the decrement ½ gᵀ(−H)⁻¹g is the test of convergence (the log-likelihood still to gain)
        info = None
        strict = False
        while True:
            if info is None:
                info = -lik.hessian(theta)
                info = 0.5 * (info + info.T)
                w, V = np.linalg.eigh(info)
                definite = bool(np.all(np.isfinite(w)) and w[0] > 0)
                if not definite and not strict:
                    # not yet where log L is concave: L-BFGS-B again, to its tightest
                    strict = True
                    res = lbfgsb(theta, strict=True)
                    iterations += int(res.nit)
                    best["iterations"] += int(res.nit)
                    best["message"] = str(res.message)
                    opt_ok = bool(res.success)
                    if np.isfinite(res.fun) and -res.fun * N >= value:
                        theta = res.x
                        value, grad = lik.value_and_grad(theta)
                    info = None
                    continue
                if not definite:
                    break
            step = np.linalg.solve(info, grad)  # θ + (−H)⁻¹ g
            decrement = float(0.5 * grad @ step)
            if decrement < NEWTON_TOL or newton >= NEWTON_STEPS:
                break
            for _ in range(30):  # backtracking: log L must not fall
                v2, g2 = lik.value_and_grad(theta + step)
                if np.isfinite(v2) and v2 >= value:
                    break
                step = 0.5 * step
            else:
                break
            theta, value, grad = theta + step, v2, g2
            newton += 1
            # the next decrement with this Hessian (it moved O(|step|)); a new one only if
            # the decrement is not yet small
            if float(0.5 * grad @ np.linalg.solve(info, grad)) >= NEWTON_TOL:
                info = None
        if definite:
            cov = np.linalg.inv(info)
            cov = 0.5 * (cov + cov.T)
        words = _identifiability(w, V, par, problem.basis.sigma)
    iterations += newton
    clock["newton_and_hessian"] = time.perf_counter() - t_phase
    t_phase = time.perf_counter()
    gnorm = float(np.max(np.abs(grad))) if grad.size else 0.0
    if not np.isfinite(value):
        raise _nonfinite()
    if not hessian:
        success = opt_ok
        status = "converged" if success else "not converged"
        message = (
            "L-BFGS-B converged (no Hessian: no standard errors)" if success
            else f"L-BFGS-B did not converge: {best['message']}"
        )
    elif not definite:
        success, status = False, "not a maximum"
        message = (
            "the observed information is not positive definite at the optimiser's end point: "
            "no local maximum was found or the parameters are not identifiable"
            + (f" ({'; '.join(words)})" if words else "")
            + "; try another start, more readings, or a simpler structure (--a scalar, --q scalar)"
        )
    elif decrement < NEWTON_TOL:
        success, status = True, "converged"
        message = (
            f"converged: Newton decrement {decrement:.2g} < {NEWTON_TOL:g}, information "
            f"positive definite ({best['iterations']} L-BFGS-B iterations, {newton} Newton"
            f"{'' if opt_ok else '; L-BFGS-B itself stopped with: ' + best['message']})"
        )
    else:
        success, status = False, "not converged"
        message = (
            f"not converged: the Newton decrement is {decrement:.3g} (needs < {NEWTON_TOL:g}) "
            f"after {best['iterations']} L-BFGS-B iterations ({best['message']}) and {newton} "
            "Newton steps; try another start or more readings"
        )
    fitted = lik.problem_at(theta)
    white = _white_noise(fitted, readings)
    if success and white is not None:
        success, status, message = False, "not identifiable", white
    nat = lik.natural(theta)
    J = lik.natural_jacobian(theta)
    names = par.names()
    if np.all(np.isfinite(cov)):
        cov_nat = J @ cov @ J.T
        se_nat = np.sqrt(np.maximum(np.diag(cov_nat), 0.0))
        se_theta = np.sqrt(np.maximum(np.diag(cov), 0.0))
    else:
        se_nat = np.full(nat.size, np.inf)
        se_theta = np.full(k, np.inf)
    log_scaled = par.log_scaled()
    ci = {}
    for i, name in enumerate(names):
        if log_scaled[i]:
            j = int(np.argmax(np.abs(J[i])))  # its own θ_j
            with np.errstate(over="ignore"):  # a huge standard error: the interval (0, inf)
                wide = float(np.exp(min(Z95 * se_theta[j], 1e3)))
            lo, hi = sorted((nat[i] / wide, nat[i] * wide))
        else:
            lo, hi = nat[i] - Z95 * se_nat[i], nat[i] + Z95 * se_nat[i]
        ci[name] = (float(lo), float(hi))
    inn = lik.innovations(theta)
    if sigma0 == "posterior":
        Sigma_next = inn["P"]
    else:
        Sigma_next = solve_continuous_lyapunov(fitted.A, -fitted.Q)  # A P + P Aᵀ + Q = 0
    fitted = fitted.replace(Sigma0=_symmetric(Sigma_next))
    ll = float(value)
    heldout = math.nan
    if n_fit is not None:
        full = Likelihood(problem, readings, par, x0_mean=x0_mean)
        heldout = full.value_and_grad(theta)[0] - ll  # log p(held out | fitted part)
    return FitResult(
        problem=fitted,
        par=par,
        estimates={nm: float(v) for nm, v in zip(names, nat, strict=True)},
        stderr={nm: float(s) for nm, s in zip(names, se_nat, strict=True)},
        ci95=ci,
        loglik=ll,
        aic=2 * k - 2 * ll,
        bic=k * math.log(N) - 2 * ll,
        n_readings=N,
        n_params=k,
        iterations=iterations,
        success=success,
        status=status,
        message=message,
        identifiability=words,
        theta=np.asarray(theta),
        cov_theta=cov,
        x_last=inn["x"],
        P_last=inn["P"],
        innovations={"t": inn["t"], "z": inn["z"]},
        starts=runs,
        seconds=time.perf_counter() - t_start,
        timing=dict(clock, report=time.perf_counter() - t_phase),
        newton_decrement=decrement,
        gradient_norm=gnorm,
        heldout_loglik=heldout,
        n_heldout=0 if n_fit is None else len(readings) - n_fit,
    )


#: the structures :func:`compare_structures` fits by default: every (A, Q) pair
COMPARED = tuple((a, q) for a in ("scalar", "diagonal", "full") for q in ("scalar", "diagonal",
                                                                         "full"))
#: the share of the readings :func:`compare_structures` holds out, the last ones
HOLDOUT = 0.2


@dataclass(frozen=True, eq=False)
class Comparison:
    """One structure of :func:`compare_structures`: its fit to all the readings (BIC) and
    to the first ``1 − holdout`` of them (the held-out predictive log-likelihood).

    ``bic_rank`` and ``heldout_rank`` are 1 for the best (least BIC, largest held-out
    log-likelihood) among the structures whose fits both converged, ``None`` otherwise.
    """

    a: str
    q: str
    fit: FitResult
    heldout: FitResult
    bic_rank: int | None = None
    heldout_rank: int | None = None

    @property
    def success(self) -> bool:
        return self.fit.success and self.heldout.success

    def summary(self) -> dict[str, Any]:
        return {
            "A": self.a, "Q": self.q, "n_params": self.fit.n_params,
            "loglik": self.fit.loglik, "aic": self.fit.aic, "bic": self.fit.bic,
            "heldout_loglik": _finite_or_none(self.heldout.heldout_loglik),
            "n_heldout": self.heldout.n_heldout,
            "bic_rank": self.bic_rank, "heldout_rank": self.heldout_rank,
            "status": self.fit.status, "heldout_status": self.heldout.status,
            "seconds": self.fit.seconds + self.heldout.seconds,
        }


def compare_structures(
    problem: Problem,
    readings: Readings,
    structures: Any = None,
    *,
    holdout: float = HOLDOUT,
    **options: Any,
) -> list[Comparison]:
    """Fit each structure of A and Q and rank them by BIC and by held-out prediction.

    Each structure is fitted twice (:func:`fit_model`): to all the readings, whose
    BIC ``k log N − 2 log L`` ranks it, and to all but the last ``holdout`` share,
    whose estimate then predicts the held-out readings:
    ``log p(y_held out | y_fitted) = log L(all) − log L(fitted)`` at that estimate.
    Both fits share one compiled program per structure.

    Parameters
    ----------
    problem, readings
        As :func:`fit_model`.
    structures : sequence of (a, q), optional
        Default :data:`COMPARED` (all nine).
    holdout : float
        Share held out, default :data:`HOLDOUT`.
    **options
        Passed to :func:`fit_model` (``fit_sigma``, ``start``, ``starts``, ``seed``, ...).

    Returns
    -------
    list of Comparison
        In the order of BIC (converged first), then the rest as given.
    """
    chosen = list(COMPARED if structures is None else structures)
    if not chosen:
        raise invalid("structures", "must name at least one (a, q) pair")
    for pair in chosen:
        if not (isinstance(pair, (tuple, list)) and len(pair) == 2
                and all(x in STRUCTURES for x in pair)):
            raise invalid("structures", f"must be (a, q) pairs of {list(STRUCTURES)}; got {pair!r}")
    if not 0.0 < holdout < 1.0:
        raise invalid("holdout", f"must be a share in (0, 1); got {holdout!r}")
    rows = []
    for a, q in chosen:
        fit = fit_model(problem, readings, a=a, q=q, **options)
        held = fit_model(problem, readings, a=a, q=q, holdout=holdout, **options)
        rows.append(Comparison(a, q, fit, held))
    good = [r for r in rows if r.success]
    by_bic = {id(r): i + 1 for i, r in enumerate(sorted(good, key=lambda r: r.fit.bic))}
    by_pred = {
        id(r): i + 1
        for i, r in enumerate(sorted(good, key=lambda r: -r.heldout.heldout_loglik))
    }
    ranked = [
        Comparison(r.a, r.q, r.fit, r.heldout, by_bic.get(id(r)), by_pred.get(id(r)))
        for r in rows
    ]
    return sorted(ranked, key=lambda r: (r.bic_rank is None, r.bic_rank or 0))


def _nonfinite() -> NonFiniteError:
    return NonFiniteError(
        "the log-likelihood is not finite at any start: the start's A, Q or R is far from the "
        "readings' scale; give a start nearer (the scenario's [dynamics] and [sensor])"
    )


#: an eigenvalue of the information below this times the largest marks a combination the data
#: (nearly) cannot tell apart: its standard error is over 1,000 times the best-determined one's
SINGULAR = 1e-6


def _theta_names(par: Parameterization) -> list[str]:
    """Names of θ's entries, for the identifiability message."""
    n = par.n
    na = {"diagonal": [f"log(-{_label('A', i, i, n)})" for i in range(1, n + 1)],
          "scalar": ["log(-A)"]}.get(
        par.a, [f"θA_{i}" for i in range(1, n * n + 1)]
    )
    nq = {"diagonal": [f"log {_label('Q', i, i, n)}" for i in range(1, n + 1)],
          "scalar": ["log Q"]}.get(
        par.q, [f"θQ_{i}" for i in range(1, n * (n + 1) // 2 + 1)]
    )
    nr = ["log R"] if par.m == 1 else [f"log R_{j}" for j in range(1, par.m + 1)]
    return na + nq + nr + (["log sigma"] if par.fit_sigma else [])


def _plain(name: str) -> str:
    """``log(-A_11)`` -> ``A_11``, ``log Q_11`` -> ``Q_11``."""
    if name.startswith("log(-"):
        return name[5:-1]
    return name.removeprefix("log ")


def _identifiability(w: np.ndarray, V: np.ndarray, par: Parameterization, sigma0: float):
    """Combinations the data cannot tell apart, in words: the eigenvectors of the information
    ``−∇²log L`` (in ``θ``) whose eigenvalue is at most :data:`SINGULAR` times the largest."""
    names = _theta_names(par)
    top = float(np.max(np.abs(w))) if w.size else 0.0
    out = []
    for i in np.flatnonzero(w <= SINGULAR * top):
        v = V[:, i] / V[np.argmax(np.abs(V[:, i])), i]
        order = [j for j in np.argsort(-np.abs(v)) if abs(v[j]) > 0.05][:6]
        who = [_plain(names[j]) for j in order]
        if len(who) == 1:
            head = f"the data cannot determine {who[0]}"
        else:
            head = f"the data cannot tell {', '.join(who[:-1])} and {who[-1]} apart"
        combination = " ".join(f"{v[j]:+.2f} {names[j]}" for j in order)
        se = 1.0 / math.sqrt(w[i]) if w[i] > 0 else math.inf
        out.append(
            f"{head}: log L hardly changes along {combination} (information {w[i]:.3g}, the "
            f"largest {top:.3g}; standard error {se:.3g} along it)"
        )
    return out


__all__ = [
    "COMPARED",
    "HOLDOUT",
    "STRUCTURES",
    "Comparison",
    "FitResult",
    "Likelihood",
    "Parameterization",
    "compare_structures",
    "fit_model",
    "loglik",
    "prepare",
]
