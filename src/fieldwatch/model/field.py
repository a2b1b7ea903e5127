"""The field model: rectangular domain and Gaussian radial basis functions.

The field is ``φ(q, t) = C(q) x(t)`` (eq. (1)) with the row of Gaussian RBFs

.. math:: c_i(q) = K \\exp(-\\|q - q_i\\|^2 / (2 σ_c^2)),

and estimation quality is measured through ``M = ∫_Q C(q)ᵀ C(q) dq``
(Theorem 1), which has a closed form for Gaussians on a rectangle.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.special import erf

from ..errors import invalid


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Domain:
    """Axis-aligned rectangle ``[x0, x1] × [y0, y1]``.

    Parameters
    ----------
    x, y : (float, float)
        Extents along each axis, lower bound first.
    """

    x: tuple[float, float]
    y: tuple[float, float]

    def __post_init__(self) -> None:
        for name in ("x", "y"):
            value = getattr(self, name)
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise invalid(
                    f"domain.{name}", f"must be two numbers [lower, upper]; got {value!r}"
                ) from None
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise invalid(
                    f"domain.{name}", f"must be finite with lower < upper; got [{lo}, {hi}]"
                )
            object.__setattr__(self, name, (lo, hi))

    @property
    def bounds(self) -> np.ndarray:
        """Array ``[[x0, x1], [y0, y1]]``, shape (2, 2)."""
        return np.array([self.x, self.y])

    @property
    def size(self) -> float:
        """Length of the diagonal; the domain's length scale."""
        return float(np.hypot(self.x[1] - self.x[0], self.y[1] - self.y[0]))

    def contains(self, q: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Whether points ``q``, shape (..., 2), lie in the (closed) rectangle."""
        q = np.asarray(q, dtype=float)
        b = self.bounds
        return np.all((q >= b[:, 0] - tol) & (q <= b[:, 1] + tol), axis=-1)

    def grid(self, nx: int = 50, ny: int | None = None) -> np.ndarray:
        """Points of a regular grid over the domain, shape (ny, nx, 2).

        Row ``k`` has ``y = y_k``; the layout matches ``matplotlib``'s
        ``pcolormesh``/``contourf`` with ``X = g[..., 0]``, ``Y = g[..., 1]``.
        """
        ny = nx if ny is None else ny
        X, Y = np.meshgrid(np.linspace(*self.x, nx), np.linspace(*self.y, ny))
        return np.stack([X, Y], axis=-1)


@dataclass(frozen=True, eq=False)
class RBFBasis:
    """Gaussian radial basis functions ``c_i(q) = K exp(-‖q − q_i‖² / (2σ_c²))``.

    Parameters
    ----------
    centres : array_like, shape (n, 2)
        Centres ``q_i``, distinct.
    sigma : float
        Width ``σ_c > 0``.
    K : float
        Scale ``K > 0`` (the sensor's gain on the field).
    """

    centres: np.ndarray
    sigma: float
    K: float = 1.0

    def __post_init__(self) -> None:
        try:
            centres = np.array(self.centres, dtype=float)
        except (TypeError, ValueError):
            raise invalid(
                "basis.centres", f"must be an (n, 2) array of numbers; got {self.centres!r}"
            ) from None
        if centres.ndim == 1 and centres.shape == (2,):
            centres = centres[None, :]
        if centres.ndim != 2 or centres.shape[1] != 2 or centres.shape[0] < 1:
            raise invalid(
                "basis.centres", f"must have shape (n, 2) with n >= 1; got shape {centres.shape}"
            )
        if not np.all(np.isfinite(centres)):
            raise invalid("basis.centres", f"must be finite; got {centres.tolist()}")
        dup = _first_duplicate(centres)
        if dup is not None:
            i, j = dup
            raise invalid(
                "basis.centres",
                f"must be distinct; centres {i} and {j} are both {centres[i].tolist()}",
            )
        for name in ("sigma", "K"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise invalid(f"basis.{name}", f"must be a number; got {value!r}")
            try:
                v = float(value)
            except OverflowError:  # an int beyond float range
                v = np.inf
            if not (np.isfinite(v) and v > 0):
                raise invalid(f"basis.{name}", f"must be finite and > 0; got {value!r}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "centres", _readonly(centres))

    @property
    def n(self) -> int:
        """Number of basis functions."""
        return self.centres.shape[0]

    def C(self, q: np.ndarray) -> np.ndarray:
        """Basis row ``C(q)``: shape (..., 2) -> (..., n)."""
        q = np.asarray(q, dtype=float)
        with np.errstate(over="ignore"):  # a point ~1e154 away: d² = inf, c = 0 exactly
            d2 = np.sum((q[..., None, :] - self.centres) ** 2, axis=-1)
        return self.K * np.exp(-d2 / (2.0 * self.sigma**2))

    def dC_dp(self, p: np.ndarray) -> np.ndarray:
        """Jacobian ``∂C/∂p``: shape (..., 2) -> (..., 2, n).

        Column ``i`` is ``c_i(p) (q_i − p) / σ_c²``.
        """
        p = np.asarray(p, dtype=float)
        c = self.C(p)
        diff = self.centres - p[..., None, :]  # (..., n, 2): q_i - p
        return np.swapaxes(c[..., :, None] * diff, -1, -2) / self.sigma**2

    def d2C_dp2(self, p: np.ndarray) -> np.ndarray:
        """Second derivatives ``∂²C/∂p_j∂p_k``: shape (..., 2) -> (..., 2, 2, n).

        ``∂²c_i/∂p_j∂p_k = c_i(p) [(q_i − p)_j (q_i − p)_k / σ_c⁴ − δ_jk / σ_c²]``.
        """
        p = np.asarray(p, dtype=float)
        c = self.C(p)
        d = np.swapaxes(self.centres - p[..., None, :], -1, -2)  # (..., 2, n)
        s2 = self.sigma**2
        with np.errstate(over="ignore", invalid="ignore"):
            outer = d[..., :, None, :] * d[..., None, :, :] / s2**2  # (..., 2, 2, n)
            out = c[..., None, None, :] * (outer - np.eye(2)[:, :, None] / s2)
        # far from a centre c_i = 0 while the bracket may overflow: the product is 0
        return np.where(c[..., None, None, :] == 0.0, 0.0, out)

    def gram(self, domain: Domain) -> np.ndarray:
        """Closed form of ``M = ∫_Q C(q)ᵀ C(q) dq`` over the rectangle, shape (n, n).

        With ``m = (q_i + q_j) / 2``,

        .. math::
            M_{ij} = K^2 e^{-\\|q_i - q_j\\|^2 / (4σ_c^2)} \\prod_{d}
                \\frac{σ_c \\sqrt{π}}{2}
                [\\operatorname{erf}((b_d - m_d)/σ_c) - \\operatorname{erf}((a_d - m_d)/σ_c)]

        (the product of two Gaussians is a Gaussian of width ``σ_c/√2`` at ``m``).
        """
        q = self.centres
        s = self.sigma
        m = 0.5 * (q[:, None, :] + q[None, :, :])  # (n, n, 2)
        d2 = np.sum((q[:, None, :] - q[None, :, :]) ** 2, axis=-1)
        b = domain.bounds
        factors = (s * np.sqrt(np.pi) / 2.0) * (erf((b[:, 1] - m) / s) - erf((b[:, 0] - m) / s))
        M = self.K**2 * np.exp(-d2 / (4.0 * s**2)) * np.prod(factors, axis=-1)
        return 0.5 * (M + M.T)


def _first_duplicate(points: np.ndarray) -> tuple[int, int] | None:
    """Indices of the first pair of equal rows, or None."""
    seen: dict[tuple[float, ...], int] = {}
    for k, row in enumerate(points):
        key = tuple(row.tolist())
        if key in seen:
            return seen[key], k
        seen[key] = k
    return None


def gram_quadrature(
    C: Callable[[np.ndarray], np.ndarray],
    domain: Domain,
    *,
    panels: int = 16,
    order: int = 12,
) -> np.ndarray:
    """``M = ∫_Q C(q)ᵀ C(q) dq`` by composite Gauss–Legendre quadrature.

    For checking the closed form and for bases that have none.

    Parameters
    ----------
    C : callable
        Basis row, shape (..., 2) -> (..., n).
    domain : Domain
    panels, order : int
        Panels per axis and Gauss points per panel (``panels * order`` nodes
        per axis).
    """
    xg, wg = np.polynomial.legendre.leggauss(order)

    def nodes(lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
        edges = np.linspace(lo, hi, panels + 1)
        half = 0.5 * np.diff(edges)
        mid = 0.5 * (edges[1:] + edges[:-1])
        pts = (mid[:, None] + half[:, None] * xg).ravel()
        wts = (half[:, None] * wg).ravel()
        return pts, wts

    x, wx = nodes(*domain.x)
    y, wy = nodes(*domain.y)
    X, Y = np.meshgrid(x, y)
    W = np.outer(wy, wx)
    Cq = C(np.stack([X, Y], axis=-1))  # (ny, nx, n)
    return np.einsum("ab,abi,abj->ij", W, Cq, Cq)


def pointwise_variance(C_q: np.ndarray, Sigma: np.ndarray) -> np.ndarray:
    """Pointwise uncertainty ``C(q) Σ C(q)ᵀ`` (what the paper's figures colour).

    Parameters
    ----------
    C_q : ndarray, shape (..., n)
        Basis rows at the points, e.g. ``basis.C(domain.grid())``.
    Sigma : ndarray, shape (n, n)

    Returns
    -------
    ndarray, shape (...)
    """
    return np.einsum("...i,ij,...j->...", C_q, Sigma, C_q)
