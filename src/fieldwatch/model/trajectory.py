"""Robot paths ``p(t)`` with their controls ``u(t) = ṗ(t)``, from samples or callables.

The evaluator (:mod:`fieldwatch.model.riccati`) and every solver hand trajectories
around as a :class:`Trajectory`, so that "the trajectory" means one well-defined
function of time, whatever produced it.

How ``u`` is obtained from samples:

- samples ``t, p`` only: ``p(t)`` is the not-a-knot cubic spline through the
  samples and ``u(t)`` its derivative (``scipy.interpolate.CubicSpline``);
- samples ``t, p, u``: ``p(t)`` is the cubic Hermite spline matching both
  (``scipy.interpolate.CubicHermiteSpline``; this is exactly the interpolant
  ``scipy.integrate.solve_bvp`` uses for ``p``), and ``u(t)`` its derivative,
  which equals the given ``u`` at the samples.

Either way ``u`` is ``ṗ`` exactly, so the control energy ``∫ ½‖u‖² dt`` is
integrated exactly (Gauss–Legendre of sufficient order on each piece).

A team of ``m`` robots (``docs/model.md``, "A team of m robots") is one
:class:`Trajectory` with ``m > 1``: samples ``p, u`` of shape ``(N, m, 2)``, and
``p(t)``, ``u(t)`` of shape ``(..., m, 2)``; each robot's path is built as above,
and :meth:`Trajectory.control_energies` gives each robot's energy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline, PPoly

from ..errors import NonFiniteError, invalid
from .problem import LIMIT, as_array


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A robot path on ``[t0, tf]``.

    Build one with :func:`path_from_samples` or :func:`path_from_callables`.

    Attributes
    ----------
    t0, tf : float
    knots : ndarray, shape (N,)
        Sample times (for paths from samples) or a fine grid (for callables);
        the evaluator reports Σ at these times by default.
    m : int
        Number of robots; for ``m > 1`` positions and controls carry a robot
        axis, shape (..., m, 2).
    """

    t0: float
    tf: float
    knots: np.ndarray
    _p: Callable[[np.ndarray], np.ndarray]
    _u: Callable[[np.ndarray], np.ndarray]
    _energy: Callable[[], float]
    m: int = 1
    _energies: Callable[[], np.ndarray] | None = None

    def p(self, t: np.ndarray | float) -> np.ndarray:
        """Position, shape (...,) -> (..., 2), or (..., m, 2) for a team."""
        return self._p(np.asarray(t, dtype=float))

    def u(self, t: np.ndarray | float) -> np.ndarray:
        """Control ``u = ṗ``, shape (...,) -> (..., 2), or (..., m, 2) for a team."""
        return self._u(np.asarray(t, dtype=float))

    def control_energies(self) -> np.ndarray:
        """Each robot's ``∫ ½‖u_j‖² dt`` (unweighted), shape (m,).

        Raises
        ------
        NonFiniteError
            An integral overflows.
        """
        if self._energies is None:
            return np.array([self.control_energy()])
        with np.errstate(over="ignore", invalid="ignore"):
            energies = np.asarray(self._energies(), dtype=float)
        if not np.all(np.isfinite(energies)):
            raise NonFiniteError(
                f"the control energies ∫ ½‖u_j‖² dt of the team overflow ({energies.tolist()}): "
                f"positions or speeds too large for float arithmetic"
            )
        return energies

    def control_energy(self) -> float:
        """``∫_{t0}^{tf} ½‖u‖² dt`` (unweighted).

        Raises
        ------
        NonFiniteError
            The integral overflows (speeds beyond float range).
        """
        with np.errstate(over="ignore", invalid="ignore"):  # reported below
            energy = self._energy()
        if not np.isfinite(energy):
            raise NonFiniteError(
                f"the control energy ∫ ½‖u‖² dt of the trajectory overflows ({energy}): its "
                f"positions or speeds are too large for float arithmetic"
            )
        return energy


def check_times(t: np.ndarray, param: str = "t") -> None:
    if t.ndim != 1 or t.size < 2:
        raise invalid(param, f"must be a 1-D array of at least 2 times; got shape {t.shape}")
    dt = np.diff(t)
    if not np.all(dt > 0):
        k = int(np.argmax(dt <= 0))
        raise invalid(
            param, f"must be strictly increasing; t[{k}] = {t[k]} is followed by {t[k + 1]}"
        )


def _ppoly_energies(pp: PPoly) -> np.ndarray:
    """Exact ``∫ ½‖ṗ_j‖² dt`` of each robot for a piecewise polynomial with values (m, 2)."""
    dp = pp.derivative()
    g = dp.c.shape[0]
    xg, wg = np.polynomial.legendre.leggauss(g)
    a, b = pp.x[:-1], pp.x[1:]
    half = 0.5 * (b - a)
    tq = (0.5 * (a + b))[:, None] + half[:, None] * xg  # (pieces, g)
    v2 = np.sum(dp(tq) ** 2, axis=-1)  # (pieces, g, m)
    return 0.5 * np.einsum("pg,pgm->m", half[:, None] * wg, v2)


def _ppoly_energy(pp: PPoly) -> float:
    """Exact ``∫ ½‖ṗ‖² dt`` for a piecewise polynomial ``p`` with values in R²."""
    dp = pp.derivative()
    degree = dp.c.shape[0] - 1
    g = degree + 1  # Gauss-Legendre with g nodes is exact up to degree 2g - 1
    xg, wg = np.polynomial.legendre.leggauss(g)
    a, b = pp.x[:-1], pp.x[1:]
    half = 0.5 * (b - a)
    tq = (0.5 * (a + b))[:, None] + half[:, None] * xg  # (pieces, g)
    v = dp(tq)  # (pieces, g, 2)
    return float(0.5 * np.sum(half[:, None] * wg * np.sum(v**2, axis=-1)))


def path_from_samples(t, p, u=None) -> Trajectory:
    """A path through samples.

    Parameters
    ----------
    t : array_like, shape (N,)
        Strictly increasing times; the path lives on ``[t[0], t[-1]]``.
    p : array_like, shape (N, 2) or (N, m, 2)
        Positions (of ``m`` robots: a team's trajectory, ``m > 1``).
    u : array_like, shape (N, 2) or (N, m, 2), optional
        Velocities at the samples. Without them ``u`` is the derivative of the
        not-a-knot cubic spline through ``p`` (see the module docstring).
    """
    t = as_array(t, "t")
    check_times(t)
    p = as_array(p, "p")
    team = p.ndim == 3 and p.shape[0] == t.size and p.shape[1] > 1 and p.shape[2] == 2
    shape = p.shape[1:] if team else (2,)
    if not team and p.shape != (t.size, 2):
        raise invalid("p", f"must have shape ({t.size}, 2) to match t; got shape {p.shape}")
    if u is not None:
        u = as_array(u, "u")
        if u.shape != (t.size, *shape):
            want = ", ".join(str(k) for k in (t.size, *shape))
            raise invalid("u", f"must have shape ({want}) to match t; got shape {u.shape}")
    for name, a in (("t", t), ("p", p), ("u", u)):  # the model's range (Problem's LIMIT)
        if a is not None and float(np.max(np.abs(a))) > LIMIT:
            raise invalid(
                name,
                f"is too large: entries up to {LIMIT:g} in magnitude; got {np.max(np.abs(a)):.3g}",
            )
    try:
        with np.errstate(over="ignore", invalid="ignore"):  # checked below
            if u is None:
                spline: PPoly = CubicSpline(t, p, axis=0) if t.size > 2 else _linear(t, p)
            else:
                spline = CubicHermiteSpline(t, p, u, axis=0)
    except ValueError:  # SciPy: "`dydx` must contain only finite values"
        spline = None
    if spline is None or not np.all(np.isfinite(spline.c)):
        raise invalid(
            "p",
            "makes a spline beyond float range: samples too far apart in space for their "
            "spacing in time",
        )
    velocity = spline.derivative()
    knots = t.copy()
    knots.setflags(write=False)
    if team:
        extra = {
            "_energy": lambda: float(np.sum(_ppoly_energies(spline))),
            "m": int(p.shape[1]),
            "_energies": lambda: _ppoly_energies(spline),
        }
    else:
        extra = {"_energy": lambda: _ppoly_energy(spline)}
    return Trajectory(t0=float(t[0]), tf=float(t[-1]), knots=knots, _p=spline, _u=velocity, **extra)


def _linear(t: np.ndarray, p: np.ndarray) -> PPoly:
    """Straight segment through two samples, as a PPoly."""
    slope = (p[1] - p[0]) / (t[1] - t[0])
    return PPoly(np.stack([slope, p[0]])[:, None, ...], t)


def path_from_callables(
    p: Callable[[np.ndarray], np.ndarray],
    u: Callable[[np.ndarray], np.ndarray],
    t0: float,
    tf: float,
    *,
    knots: int = 2001,
) -> Trajectory:
    """A path given as functions of time.

    Parameters
    ----------
    p, u : callable
        ``p(t)`` and its derivative ``u(t) = ṗ(t)``, each mapping times of
        shape (N,) to shape (N, 2). ``u`` is trusted to be ``ṗ``.
    t0, tf : float
    knots : int
        Number of evenly spaced times used for output and for the control
        energy (composite 8-point Gauss–Legendre between them).
    """
    grid = np.linspace(t0, tf, knots)
    xg, wg = np.polynomial.legendre.leggauss(8)

    def energy() -> float:
        a, b = grid[:-1], grid[1:]
        half = 0.5 * (b - a)
        tq = ((0.5 * (a + b))[:, None] + half[:, None] * xg).ravel()
        v = np.asarray(u(tq), dtype=float).reshape(-1, len(xg), 2)
        return float(0.5 * np.sum(half[:, None] * wg * np.sum(v**2, axis=-1)))

    def vec(f):
        def g(tt: np.ndarray) -> np.ndarray:
            scalar = tt.ndim == 0
            out = np.asarray(f(np.atleast_1d(tt)), dtype=float).reshape(-1, 2)
            return out[0] if scalar else out.reshape(tt.shape + (2,))

        return g

    grid.setflags(write=False)
    return Trajectory(t0=float(t0), tf=float(tf), knots=grid, _p=vec(p), _u=vec(u), _energy=energy)
