"""The estimator: the discrete Kalman filter that the Kalman–Bucy filter becomes on readings.

The weights follow ``ẋ = A x + w`` (intensity ``Q``); the sensor reads
``y = C(p) x + v`` with ``v`` white of intensity ``R`` (docs/model.md). A
continuous sensor cannot be sampled pointwise (white noise has infinite
variance); what can be sampled is its average over an interval of length
``Δ``, whose noise has variance ``R/Δ``. So reading ``k`` is
``y_k = C(p_k) x(t_k) + v_k``, ``v_k ~ N(0, R/Δ_k)``, taken in the middle of
its averaging interval; the intervals are bounded by the midpoints between
readings (:meth:`Readings.intervals`).

The filter (Theorem 2, Remark 1, on these readings):

- predict over a gap ``h`` with the exact discretisation ``(e^{Ah}, Q_h)``,
  ``Q_h = ∫_0^h e^{As} Q e^{Aᵀs} ds`` (:func:`discretize`, Van Loan with
  doubling: exact for gaps of any length);
- update with ``K = P⁻cᵀ/(c P⁻ cᵀ + R/Δ)``, ``c = C(p_k)``.

The prediction is the exact flow of ``Σ̇ = AΣ + ΣAᵀ + Q``; the update is the
exact flow of ``Σ̇ = −ΣCᵀR⁻¹CΣ`` over ``Δ`` with ``C`` frozen (the
information ``Σ⁻¹`` grows by ``cᵀc Δ/R``). Readings in the middle of
equal steps therefore make the covariance a Strang splitting of the Riccati
equation (6): second order in the step (:mod:`fieldwatch.model.simulation`).

Readings CSV (:func:`fieldwatch.app.csv_io.read_readings_csv`): header
``t,x,y,reading`` — time, robot position, sensor value; one row per reading,
times strictly increasing and ``>= t0``. A team's file adds a ``robot`` column
(1 … m): rows in time order, at most one per robot at a time.

A team (docs/model.md, "A team of m robots"). The readings taken at one time
are one reading ``y = H x + v`` of the robots present (rows ``C(p_j)`` of
``H``), whose noise covariance is ``R_JJ / Δ`` (the block of R for those
robots ``J``; each robot's ``Δ_j`` from its own reading times, which for a
diagonal R may differ between robots). The update is the rank-``|J|``
Kalman update ``K = P⁻Hᵀ(HP⁻Hᵀ + R_JJ/Δ)⁻¹`` (:func:`team_update`), the exact
flow of ``Σ̇ = −ΣHᵀR⁻¹HΣ`` over ``Δ`` in the information form. A correlated
(non-diagonal) R needs every robot to read at every reading time (else the
averaged noises of readings at different times would be correlated, which no
Kalman filter on these readings accounts for).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import expm

from ..errors import NonFiniteError, invalid
from .problem import Problem, as_array, as_float, as_vector

# --------------------------------------------------------------------------- discretisation


#: Van Loan's exponential is taken over steps with ``‖A‖₁ h`` at most this; longer ones are doubled
VAN_LOAN_REACH = 1.0


def discretize(A: np.ndarray, Q: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of ``ẋ = A x + w`` over a step ``h`` (Van Loan, 1978), any ``h``.

    .. math::
        F = e^{Ah},\\qquad Q_h = \\int_0^h e^{As} Q e^{A^T s}\\,ds,

    from one matrix exponential over ``h₀ = h / 2^k`` (``k >= 0`` the least
    with ``‖A‖₁ h₀ <= VAN_LOAN_REACH``): with
    ``E = exp([[−A, Q], [0, Aᵀ]] h₀)``, ``F = E₂₂ᵀ`` and ``Q_h = F E₁₂``;
    then ``k`` doublings

    .. math::
        F_{2h} = F_h^2,\\qquad Q_{2h} = F_h Q_h F_h^T + Q_h,

    exact identities of the flow, whose sum of positive semidefinite terms
    loses no accuracy. Van Loan's block ``e^{−Ah}`` alone overflows for a
    stable ``A`` over long steps (``h ≈ 700`` at ``A = −0.99``); the doubling
    instead tends to the stationary covariance ``P∞`` (``A P∞ + P∞ Aᵀ + Q = 0``)
    while ``F → 0``. Short steps (``k = 0``) are the plain Van Loan formula.

    Parameters
    ----------
    A, Q : ndarray, shape (n, n)
    h : float
        Step, finite and ``>= 0``.

    Returns
    -------
    F : ndarray, shape (n, n)
    Qh : ndarray, shape (n, n)
        Symmetric positive semidefinite (definite for ``h > 0`` and SPD ``Q``).

    Raises
    ------
    InputError
        ``h`` is negative or not finite.
    NonFiniteError
        ``e^{Ah}`` or ``Q_h`` is beyond float range (``A`` unstable over a long step).
    """
    A = np.asarray(A, dtype=float)
    Q = np.asarray(Q, dtype=float)
    h = float(h)
    if not (np.isfinite(h) and h >= 0):
        raise invalid("h", f"must be a finite step >= 0; got {h!r}")
    norm = float(np.max(np.sum(np.abs(A), axis=0))) if A.size else 0.0
    k = 0
    if norm > 0 and h > 0:
        # log form: ‖A‖ h itself may overflow
        k = max(0, math.ceil(math.log2(norm) + math.log2(h) - math.log2(VAN_LOAN_REACH)))
    F, Qh = _van_loan(A, Q, math.ldexp(h, -k))  # h / 2^k, exactly
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported below
        for _ in range(k):
            Qh = F @ Qh @ F.T + Qh  # Q_2h = F_h Q_h F_hᵀ + Q_h
            F = F @ F  # F_2h = F_h²
            Qh = 0.5 * Qh + 0.5 * Qh.T
            if not (np.all(np.isfinite(F)) and np.all(np.isfinite(Qh))):
                break
    if not (np.all(np.isfinite(F)) and np.all(np.isfinite(Qh))):
        growth = float(np.max(np.linalg.eigvals(A).real)) if A.size else 0.0
        raise NonFiniteError(
            f"the prediction over a gap of {h:.6g} s overflows: e^(A h) and the noise it "
            f"accumulates exceed float range (the largest real part of A's eigenvalues is "
            f"{growth:.6g}); shorten the gap between readings or the horizon"
        )
    return F, Qh


def _van_loan(A: np.ndarray, Q: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Van Loan's ``(e^{Ah}, Q_h)`` from ``exp([[−A, Q], [0, Aᵀ]] h)``; for ``‖A‖ h`` of order 1."""
    n = A.shape[0]
    H = np.zeros((2 * n, 2 * n))
    H[:n, :n] = -A
    H[:n, n:] = Q
    H[n:, n:] = A.T
    E = expm(H * h)
    F = E[n:, n:].T
    Qh = F @ E[:n, n:]
    return F, 0.5 * (Qh + Qh.T)


#: the most doublings :func:`discretize_jax` takes (``‖A‖ h`` up to ``2^MAX_DOUBLINGS``)
MAX_DOUBLINGS = 60
#: degree of the Taylor polynomial of Van Loan's exponential in :func:`discretize_jax`
#: (the block's ``A`` part has norm <= VAN_LOAN_REACH = 1 there: remainder <= e/19! ≈ 2e-17)
TAYLOR_DEGREE = 18


def discretize_jax(A, Q, h):
    """Exact discretisation ``(e^{Ah}, Q_h)`` in JAX, differentiable in ``A``, ``Q`` and ``h``.

    The JAX twin of :func:`discretize` (the NumPy
    reference it is tested against), with the same step rule: Van Loan's
    exponential ``E = exp([[−A, Q], [0, Aᵀ]] h₀)`` over ``h₀ = h / 2^k``, ``k``
    the least with ``‖A‖₁ h₀ <= VAN_LOAN_REACH``, ``F = E₂₂ᵀ``, ``Q_h = F E₁₂``,
    then ``k`` doublings ``F_{2h} = F_h²``, ``Q_{2h} = F_h Q_h F_hᵀ + Q_h``.
    The exponential is its Taylor polynomial of degree :data:`TAYLOR_DEGREE`
    (Horner's rule; the block is upper triangular, so ``Q`` enters each term
    once and only ``‖A‖ h₀ <= 1`` governs the remainder). ``k`` depends on the
    values, so all :data:`MAX_DOUBLINGS` doublings are traced and those past
    ``k`` leave the pair as it is (``jnp.where``: differentiable, and a small
    program to compile, unlike ``jax.scipy.linalg.expm``'s).

    Parameters
    ----------
    A, Q : array, shape (n, n)
    h : float, ``>= 0``

    Returns
    -------
    F, Qh : array, shape (n, n)
    """
    import jax
    import jax.numpy as jnp

    n = A.shape[0]
    norm = jnp.max(jnp.sum(jnp.abs(A), axis=0))
    scaled = jax.lax.stop_gradient(jnp.maximum(norm * h / VAN_LOAN_REACH, 1.0))
    k = jnp.clip(jnp.ceil(jnp.log2(scaled)), 0, MAX_DOUBLINGS)
    h0 = h / 2.0**k
    H = jnp.block([[-A, Q], [jnp.zeros((n, n)), A.T]]) * h0
    eye = jnp.eye(2 * n)

    def horner(j, E):  # E ← I + H E / (d − j)
        return eye + (H @ E) / (TAYLOR_DEGREE - j)

    E = jax.lax.fori_loop(0, TAYLOR_DEGREE, horner, eye)
    F = E[n:, n:].T
    Qh = F @ E[:n, n:]
    Qh = 0.5 * (Qh + Qh.T)

    def double(i, FQ):
        F, Qh = FQ
        Q2 = F @ Qh @ F.T + Qh  # Q_2h = F_h Q_h F_hᵀ + Q_h
        F2 = F @ F  # F_2h = F_h²
        on = i < k
        return jnp.where(on, F2, F), jnp.where(on, 0.5 * (Q2 + Q2.T), Qh)

    return jax.lax.fori_loop(0, MAX_DOUBLINGS, double, (F, Qh))


def sqrt_psd(S: np.ndarray) -> np.ndarray:
    """``L`` with ``L Lᵀ = S`` (Cholesky; eigen-decomposition if S is singular)."""
    try:
        return np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(S)
        return V * np.sqrt(np.clip(w, 0.0, None))


def covariance_pass(
    Sigma0: np.ndarray,
    F: np.ndarray,
    Qd: np.ndarray,
    c: np.ndarray,
    r: np.ndarray,
    gain_scale: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Gains and updated covariances of the discrete Kalman filter.

    Parameters
    ----------
    Sigma0 : ndarray, shape (n, n)
    F, Qd : ndarray, shape (N, n, n)
        Transition and noise covariance from the previous reading (or t0) to reading k.
    c : ndarray, shape (N, n)
        ``C(p)`` at each reading.
    r : ndarray, shape (N,)
        Variance of each reading's noise, ``R/Δ_k``.
    gain_scale : float
        The gain used is ``gain_scale`` times the Kalman gain.

    Returns
    -------
    K : ndarray, shape (N, n)
        Gains used.
    P : ndarray, shape (N, n, n)
        Error covariance after each update of the filter actually run: for
        ``gain_scale != 1`` the Kalman recursion gives the gains and a second
        recursion (Joseph form) the covariance that results from using them.
    """
    N, n = c.shape
    K = np.empty((N, n))
    Pout = np.empty((N, n, n))
    eye = np.eye(n)
    P = Sigma0  # Kalman filter's covariance
    Pg = Sigma0  # covariance of the filter run with the scaled gain
    for k in range(N):
        P = F[k] @ P @ F[k].T + Qd[k]  # P⁻ = F P Fᵀ + Q_Δ
        Pc = P @ c[k]
        g = Pc / (c[k] @ Pc + r[k])  # K = P⁻cᵀ / (c P⁻ cᵀ + R/Δ)
        # Joseph form (I − Kc) P⁻ (I − Kc)ᵀ + K (R/Δ) Kᵀ: exact for any gain
        # and symmetric positive definite in floating point.
        IKC = eye - np.outer(g, c[k])
        P = IKC @ P @ IKC.T + r[k] * np.outer(g, g)
        P = 0.5 * (P + P.T)
        if gain_scale != 1.0:
            g = gain_scale * g
            IKC = eye - np.outer(g, c[k])
            Pg = F[k] @ Pg @ F[k].T + Qd[k]
            Pg = IKC @ Pg @ IKC.T + r[k] * np.outer(g, g)
            Pg = 0.5 * (Pg + Pg.T)
        else:
            Pg = P
        K[k] = g
        Pout[k] = Pg
    return K, Pout


def team_update(
    P: np.ndarray, H: np.ndarray, Rk: np.ndarray, gain: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A team's reading: the rank-k Kalman update of a predicted covariance ``P⁻``.

    .. math::
        K = P^- H^T (H P^- H^T + R_k)^{-1},\\qquad
        P = (I − K H) P^- (I − K H)^T + K R_k K^T

    (Joseph form: exact for any gain, symmetric positive definite in floating
    point; with ``k = 1`` it is :func:`covariance_pass`'s step).

    Parameters
    ----------
    P : ndarray, shape (n, n)
        ``P⁻``.
    H : ndarray, shape (k, n)
        Rows ``C(p_j)`` of the robots reading.
    Rk : ndarray, shape (k, k)
        Covariance of their readings' noise (``R_JJ / Δ``).
    gain : ndarray, shape (n, k), optional
        Use this gain instead of the Kalman gain (the covariance is then that
        of the filter run with it).

    Returns
    -------
    K : ndarray, shape (n, k)
        The Kalman gain (not ``gain``).
    P : ndarray, shape (n, n)
        The covariance after the update with ``gain`` (default ``K``).
    """
    PH = P @ H.T
    S = H @ PH + Rk
    K = np.linalg.solve(S, PH.T).T  # P⁻Hᵀ S⁻¹ (S symmetric)
    G = K if gain is None else gain
    IKH = np.eye(P.shape[0]) - G @ H
    Pn = IKH @ P @ IKH.T + G @ Rk @ G.T
    return K, 0.5 * (Pn + Pn.T)


def team_covariance_pass(
    Sigma0: np.ndarray,
    F: np.ndarray,
    Qd: np.ndarray,
    H: Any,
    Rk: Any,
    gain_scale: float,
) -> tuple[list[np.ndarray], np.ndarray]:
    """Gains and updated covariances of the discrete Kalman filter on a team's readings.

    As :func:`covariance_pass`, with reading ``k`` the rows ``H[k]`` (shape
    ``(k_g, n)``, the robots reading then) and noise covariance ``Rk[k]``
    (``(k_g, k_g)``); updates by :func:`team_update`.

    Returns
    -------
    K : list of ndarray, shape (n, k_g) each, or ndarray (N, n, k)
        Gains used (``gain_scale`` times the Kalman gain); one array when ``H``
        is one array (every reading of the same k robots, as the simulator's).
    P : ndarray, shape (N, n, n)
        Error covariance after each update of the filter actually run.
    """
    N = len(F)
    n = Sigma0.shape[0]
    K: Any = np.empty((N, n, H.shape[1])) if isinstance(H, np.ndarray) else [None] * N
    Pout = np.empty((N, n, n))
    P = Pg = Sigma0
    for k in range(N):
        P = F[k] @ P @ F[k].T + Qd[k]
        g, P = team_update(P, H[k], Rk[k])
        if gain_scale != 1.0:
            g = gain_scale * g
            Pg = F[k] @ Pg @ F[k].T + Qd[k]
            _, Pg = team_update(Pg, H[k], Rk[k], gain=g)
        else:
            Pg = P
        K[k] = g
        Pout[k] = Pg
    return K, Pout


def field_error(e: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Actual field error ``∫_Q (φ̂ − φ)² dq = eᵀ M e`` (Theorem 1's integrand).

    Parameters
    ----------
    e : ndarray, shape (..., n)
        Estimation error of the weights, ``x̂ − x``.
    M : ndarray, shape (n, n)
        ``∫_Q CᵀC dq`` (``problem.gram``).

    Returns
    -------
    ndarray, shape (...)
    """
    return np.einsum("...i,ij,...j->...", e, M, e)


# --------------------------------------------------------------------------- readings


@dataclass(frozen=True, eq=False)
class Readings:
    """Sensor readings ``(t_k, p_k, y_k)``, of one robot or (with ``robot``) of a team.

    Parameters
    ----------
    t : array_like, shape (N,)
        Times: strictly increasing for one robot; for a team non-decreasing,
        the readings of one time by different robots.
    p : array_like, shape (N, 2)
        Robot positions.
    y : array_like, shape (N,)
        Sensor values.
    robot : array_like of int, shape (N,), optional
        The robot (1 … m) that took each reading; None: robot 1 took them all
        (one robot's readings, as before teams).
    """

    t: np.ndarray
    p: np.ndarray
    y: np.ndarray
    robot: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = as_array(self.t, "readings.t")
        if t.ndim != 1 or t.size < 1:
            raise invalid("readings.t", f"must be a 1-D array of times; got shape {t.shape}")
        robot = None if self.robot is None else _robot_numbers(self.robot, t)
        if robot is None:
            bad = np.flatnonzero(np.diff(t) <= 0)
            if bad.size:
                k = int(bad[0])
                raise invalid(
                    "readings.t",
                    f"must be strictly increasing; t[{k}] = {t[k]} is followed by {t[k + 1]}",
                )
        p = as_array(self.p, "readings.p")
        if p.shape != (t.size, 2):
            raise invalid("readings.p", f"must have shape ({t.size}, 2); got shape {p.shape}")
        y = as_array(self.y, "readings.y")
        if y.shape != (t.size,):
            raise invalid("readings.y", f"must have shape ({t.size},); got shape {y.shape}")
        for name, a in (("t", t), ("p", p), ("y", y), ("robot", robot)):
            if a is not None:
                a.setflags(write=False)
            object.__setattr__(self, name, a)

    def __len__(self) -> int:
        return self.t.size

    @property
    def robots(self) -> int:
        """The largest robot number in the readings (1 without a robot column)."""
        return 1 if self.robot is None else int(self.robot.max())

    def intervals(self, t0: float) -> np.ndarray:
        """Lengths ``Δ_k`` of the averaging intervals, shape (N,).

        Interior edges are the midpoints between consecutive readings; the
        first and last readings sit in the middle of their intervals, except
        that no interval starts before ``t0`` (a single reading's interval is
        ``[t0, 2 t_0 − t0]``). Readings ``t0 + (k + ½)h`` get ``Δ = h``. A
        team's robots each average over their own readings' intervals.
        """
        if self.robot is None:
            return _intervals(self.t, t0)
        out = np.empty(self.t.size)
        for j in np.unique(self.robot):
            mine = self.robot == j
            out[mine] = _intervals(self.t[mine], t0)
        return out


#: the largest robot number a readings file may name
MAX_ROBOT = 1e6


def _robot_numbers(value: Any, t: np.ndarray) -> np.ndarray:
    """``readings.robot``: whole numbers >= 1, one per reading, no robot twice at one time."""
    a = as_array(value, "readings.robot")
    if a.shape != t.shape:
        raise invalid("readings.robot", f"must have shape {t.shape}; got shape {a.shape}")
    ok = (a == np.round(a)) & (a >= 1) & (a <= MAX_ROBOT)  # 1e20 would wrap as an int
    if not np.all(ok):
        k = int(np.flatnonzero(~ok)[0])
        raise invalid(
            "readings.robot",
            f"must be robot numbers 1, 2, ... (at most {MAX_ROBOT:g}); row {k} has {a[k]:g}",
        )
    bad = np.flatnonzero(np.diff(t) < 0)
    if bad.size:
        k = int(bad[0])
        raise invalid(
            "readings.t",
            f"must be in time order (non-decreasing for a team); t[{k}] = {t[k]} is followed "
            f"by {t[k + 1]}",
        )
    r = a.astype(int)
    order = np.lexsort((r, t))
    twice = np.flatnonzero((np.diff(t[order]) == 0) & (np.diff(r[order]) == 0))
    if twice.size:
        k = int(order[twice[0]])
        raise invalid(
            "readings.robot",
            f"robot {r[k]} has two readings at t = {t[k]}: one reading per robot at a time",
        )
    return r


def _intervals(t: np.ndarray, t0: float) -> np.ndarray:
    """Averaging intervals of strictly increasing reading times (:meth:`Readings.intervals`)."""
    edges = np.empty(t.size + 1)
    edges[0] = t0 if t.size == 1 else max(t0, 1.5 * t[0] - 0.5 * t[1])
    edges[1:-1] = 0.5 * (t[1:] + t[:-1])
    with np.errstate(over="ignore", invalid="ignore"):  # t near float's limit: inf
        edges[-1] = 2.0 * t[-1] - edges[-2]
        return np.diff(edges)


def _require_finite(**where: tuple[np.ndarray, np.ndarray]) -> None:
    """Raise NonFiniteError unless the estimates and covariances are finite."""
    for what, (xhat, P) in where.items():
        for name, a in (("estimate x̂", xhat), ("covariance P", P)):
            if not np.all(np.isfinite(a)):
                k = int(np.argmin(np.all(np.isfinite(a.reshape(a.shape[0], -1)), axis=1)))
                raise NonFiniteError(
                    f"the filter's {name} overflowed at the {what} (entry {k}): the readings "
                    f"or the times are too large for float arithmetic"
                )


# --------------------------------------------------------------------------- the estimator


@dataclass(frozen=True, eq=False)
class Estimate:
    """The filter's estimate after each reading.

    For a team (``problem.m > 1``) the entries are per reading *time*: all
    robots reading at one time are one update.

    Attributes
    ----------
    problem : Problem
    t : ndarray, shape (N,)
        Reading times (a team's distinct reading times).
    p : ndarray, shape (N, 2), or a team's (N, m, 2)
        Robot positions at the readings; for a team each robot's position at
        its latest reading up to ``t_k`` (NaN before its first).
    xhat : ndarray, shape (N, n)
        ``x̂`` just after each reading.
    P : ndarray, shape (N, n, n)
        Error covariance just after each reading.
    K : ndarray, shape (N, n), or a team's (N, n, m)
        Gains used (a team's: column j robot j's, zero where it did not read).
    intervals : ndarray, shape (N,), or a team's (N, m)
        Averaging interval ``Δ_k`` of each reading (its noise variance is
        ``R/Δ_k``); a team's NaN where a robot did not read.
    x0_mean : ndarray, shape (n,)
        Prior mean ``x̄0`` the filter started from at ``t0``.
    """

    problem: Problem
    t: np.ndarray
    p: np.ndarray
    xhat: np.ndarray
    P: np.ndarray
    K: np.ndarray
    intervals: np.ndarray
    x0_mean: np.ndarray

    def at(self, times: Any) -> tuple[np.ndarray, np.ndarray]:
        """Estimate and covariance at any times ``>= t0``, predicted from the last reading.

        Between readings the filter only predicts:
        ``x̂(τ) = e^{A(τ − t_k)} x̂_k`` and ``P(τ) = F P_k Fᵀ + Q_{τ − t_k}``.

        Parameters
        ----------
        times : array_like, shape (T,)

        Returns
        -------
        xhat : ndarray, shape (T, n)
        P : ndarray, shape (T, n, n)
        """
        pr = self.problem
        tau = as_array(times, "times").reshape(-1)
        if tau.size and tau.min() < pr.t0:
            raise invalid("times", f"must be >= t0 = {pr.t0}; got {tau.min()}")
        k = np.searchsorted(self.t, tau, side="right") - 1
        base_t = np.where(k >= 0, self.t[np.maximum(k, 0)], pr.t0)
        x_base = np.where((k >= 0)[:, None], self.xhat[np.maximum(k, 0)], self.x0_mean)
        P_base = np.where((k >= 0)[:, None, None], self.P[np.maximum(k, 0)], pr.Sigma0)
        h = tau - base_t
        # gaps equal to 12 digits share one discretisation (float keys: h may be ~1e300)
        with np.errstate(over="ignore"):
            keys = np.round(h / (max(pr.duration, 1.0) * 1e-12))
        keys = np.where(np.isfinite(keys), keys, h)
        cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        xo = np.empty((tau.size, pr.n))
        Po = np.empty((tau.size, pr.n, pr.n))
        for i, key in enumerate(keys):
            if key not in cache:
                cache[key] = discretize(pr.A, pr.Q, float(h[i]))
            F, Qh = cache[key]
            with np.errstate(over="ignore", invalid="ignore"):  # reported below
                xo[i] = F @ x_base[i]
                Po[i] = F @ P_base[i] @ F.T + Qh
        _require_finite(times=(xo, Po))
        return xo, Po

    def field(self, times: Any, nx: int = 50, ny: int | None = None):
        """The field estimate ``φ̂(q, τ) = C(q) x̂(τ)`` and its variance on a grid.

        Returns
        -------
        grid : ndarray, shape (ny, nx, 2)
            Points of :meth:`fieldwatch.model.field.Domain.grid`.
        phi : ndarray, shape (T, ny, nx)
            ``C(q) x̂(τ)``.
        variance : ndarray, shape (T, ny, nx)
            Pointwise variance ``C(q) P(τ) C(q)ᵀ``.
        """
        grid = self.problem.domain.grid(nx, ny)
        Cq = self.problem.C(grid)
        xh, P = self.at(times)
        phi = np.einsum("abi,ti->tab", Cq, xh)
        var = np.einsum("abi,tij,abj->tab", Cq, P, Cq)
        return grid, phi, var


def estimate(
    problem: Problem, readings: Readings, *, x0_mean: Any = None, gain_scale: float = 1.0
) -> Estimate:
    """Run the filter on sensor readings (the discrete form of Theorem 2's Kalman–Bucy filter).

    Starting from ``x̂(t0) = x̄0``, ``P(t0) = Σ0``, for each reading ``k``:

    .. math::
        P^- = F P F^T + Q_Δ,\\quad K = P^- c^T / (c P^- c^T + R/Δ_k),\\quad
        \\hat x \\leftarrow F \\hat x + K (y_k − c F \\hat x)

    with ``c = C(p_k)``, ``(F, Q_Δ)`` from :func:`discretize` over the time
    since the previous reading, and ``Δ_k`` from :meth:`Readings.intervals`.
    For a team (``problem.m > 1``) the readings of one time are one update of
    rank k by :func:`team_update` (``H`` of their rows ``C(p_j)``, noise
    ``R_JJ/Δ``; module docstring); the robots' numbers must not exceed m.

    Parameters
    ----------
    problem : Problem
        Supplies ``A, Q, R, Σ0, t0`` and the basis.
    readings : Readings
        Times ``>= t0``; see :func:`read_readings_csv` for the CSV form.
    x0_mean : array_like, shape (n,), optional
        Prior mean ``x̄0``; default zero.
    gain_scale : float
        Multiplies the Kalman gain (1 for the Kalman filter; other values make
        a deliberately suboptimal filter, for tests and sensitivity studies;
        ``P`` is then that filter's actual error covariance).

    Returns
    -------
    Estimate
    """
    if not isinstance(readings, Readings):
        raise invalid(
            "readings", f"must be a fieldwatch.model.kalman.Readings; got {type(readings).__name__}"
        )
    if readings.robots > problem.m:
        raise invalid(
            "readings",
            f"come from robot {readings.robots}, but the scenario has "
            f"{problem.m} robot{'s' if problem.m > 1 else ''}",
        )
    n = problem.n
    mean = np.zeros(n) if x0_mean is None else as_vector(x0_mean, n, "x0_mean")
    gain_scale = as_float(gain_scale, "gain_scale", positive=True)
    t = readings.t
    if t[0] < problem.t0:
        raise invalid(
            "readings", f"must start at or after t0 = {problem.t0}; the first is at t = {t[0]}"
        )
    delta = readings.intervals(problem.t0)
    if not np.all(np.isfinite(delta)):
        raise invalid(
            "readings",
            f"times must stay well inside float range: the averaging interval of the last "
            f"reading (t = {t[-1]:.6g}) overflows",
        )
    if not np.all(delta > 0):
        raise invalid(
            "readings",
            "a single reading at t0 has no averaging interval; give it a time after t0",
        )
    if problem.m > 1:
        return _estimate_team(problem, readings, delta, mean, gain_scale)
    F, Qd = _predictions(problem, t)
    c = problem.C(readings.p)
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported below
        K, P = covariance_pass(problem.Sigma0, F, Qd, c, problem.R / delta, gain_scale)
        xhat = np.empty((t.size, n))
        xh = mean
        for k in range(t.size):
            xh = F[k] @ xh
            xh = xh + K[k] * (readings.y[k] - c[k] @ xh)
            xhat[k] = xh
    _require_finite(readings=(xhat, P))
    return Estimate(
        problem=problem, t=t, p=readings.p, xhat=xhat, P=P, K=K, intervals=delta, x0_mean=mean
    )


def _predictions(problem: Problem, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(F, Q_Δ)`` from t0 to ``t[0]`` and between consecutive times, shape (N, n, n) each."""
    n = problem.n
    steps = np.diff(np.concatenate([[problem.t0], t]))
    F = np.empty((t.size, n, n))
    Qd = np.empty((t.size, n, n))
    cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    for k, h in enumerate(steps):
        if h not in cache:
            cache[h] = discretize(problem.A, problem.Q, float(h))
        F[k], Qd[k] = cache[h]
    return F, Qd


def _estimate_team(
    problem: Problem, readings: Readings, delta: np.ndarray, mean: np.ndarray, gain_scale: float
) -> Estimate:
    """:func:`estimate` for a team: one rank-k update per reading time (module docstring)."""
    m, n = problem.m, problem.n
    robot = np.ones(len(readings), dtype=int) if readings.robot is None else readings.robot
    times, first = np.unique(readings.t, return_index=True)
    bounds = np.append(first, len(readings))
    R = problem.R_matrix
    correlated = bool(np.any(R != np.diag(np.diag(R))))
    H, Rk, who = [], [], []
    for g in range(times.size):
        rows = np.arange(bounds[g], bounds[g + 1])
        J = robot[rows] - 1
        if correlated and J.size != m:
            raise invalid(
                "readings",
                f"with correlated sensor noise (R not diagonal) every robot must read at every "
                f"reading time; at t = {times[g]:.10g} robot(s) {sorted((J + 1).tolist())} of "
                f"{m} read",
            )
        H.append(problem.C(readings.p[rows]))
        d = delta[rows]
        Rk.append(R[np.ix_(J, J)] / d[0] if correlated else np.diag(np.diag(R)[J] / d))
        who.append((rows, J))
    F, Qd = _predictions(problem, times)
    y = readings.y
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported below
        gains, P = team_covariance_pass(problem.Sigma0, F, Qd, H, Rk, gain_scale)
        xhat = np.empty((times.size, n))
        xh = mean
        for g, (rows, _) in enumerate(who):
            xh = F[g] @ xh
            xh = xh + gains[g] @ (y[rows] - H[g] @ xh)
            xhat[g] = xh
    _require_finite(readings=(xhat, P))
    K = np.zeros((times.size, n, m))
    p = np.full((times.size, m, 2), np.nan)
    intervals = np.full((times.size, m), np.nan)
    for g, (rows, J) in enumerate(who):
        K[g][:, J] = gains[g]
        if g:
            p[g] = p[g - 1]
        p[g, J] = readings.p[rows]
        intervals[g, J] = delta[rows]
    return Estimate(
        problem=problem, t=times, p=p, xhat=xhat, P=P, K=K, intervals=intervals, x0_mean=mean
    )
