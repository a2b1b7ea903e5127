"""The persistent-monitoring problem: field, dynamics, sensor, robot, horizon, cost.

A ``Problem`` is frozen and validated on construction. It holds no solver
code: solvers read it, the evaluator in :mod:`fieldwatch.riccati` costs any
trajectory for it.

Cost (weights ``w_u`` = ``control_weight``, ``w_M`` = ``estimation_weight``):

- ``cost="running"``, eq. (4): ``J = ∫ (w_u ½‖u‖² + tr(M Σ)) dt``
- ``cost="terminal"``, eq. (5): ``J = tr(M Σ(tf)) + ∫ w_u ½‖u‖² dt``

with ``M = w_M ∫_Q CᵀC dq`` (case C of the paper uses ``w_M = 1/900``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from numbers import Real
from typing import Any

import numpy as np

from .errors import invalid
from .field import Domain, RBFBasis

COST_KINDS = ("running", "terminal")


def _is_number(v: Any) -> bool:
    return isinstance(v, (Real, np.number)) and not isinstance(v, (bool, np.bool_))


def as_float(value: Any, param: str, *, positive: bool = False, nonneg: bool = False) -> float:
    """A finite real number (not a bool or a string), optionally > 0 or >= 0."""
    if not _is_number(value):
        raise invalid(param, f"must be a number; got {value!r}")
    try:
        v = float(value)
    except OverflowError:  # an int beyond float range
        v = np.inf
    if not np.isfinite(v):
        raise invalid(param, f"must be finite; got {value!r}")
    if positive and not v > 0:
        raise invalid(param, f"must be > 0; got {value!r}")
    if nonneg and not v >= 0:
        raise invalid(param, f"must be >= 0; got {value!r}")
    return v


def as_array(value: Any, param: str) -> np.ndarray:
    """A finite float array from nested lists or an ndarray of numbers."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            raise invalid(param, f"must hold numbers; got an array of dtype {value.dtype}")
        a = value.astype(float)
    else:
        _check_nested_numbers(value, param)
        try:
            a = np.array(value, dtype=float)
        except OverflowError:  # an int beyond float range
            raise invalid(param, f"must be finite; got {value!r}") from None
        except (TypeError, ValueError):
            raise invalid(param, f"must be a rectangular array of numbers; got {value!r}") from None
    if not np.all(np.isfinite(a)):
        raise invalid(param, f"must be finite; got {a.tolist()}")
    return a


def _check_nested_numbers(value: Any, param: str) -> None:
    if isinstance(value, (list, tuple)):
        for v in value:
            _check_nested_numbers(v, param)
    elif isinstance(value, np.ndarray):  # e.g. a list of position arrays
        if value.dtype.kind not in "iuf":
            raise invalid(param, f"must hold only numbers; got {value!r}")
    elif not _is_number(value):
        raise invalid(param, f"must hold only numbers; got {value!r}")


def as_vector(value: Any, size: int, param: str) -> np.ndarray:
    """A finite vector of the given size."""
    a = as_array(value, param)
    if a.shape != (size,):
        raise invalid(param, f"must have shape ({size},); got shape {a.shape} ({a.tolist()})")
    return a


def as_matrix(value: Any, n: int, param: str, *, spd: bool = False) -> np.ndarray:
    """An (n, n) matrix; a scalar ``s`` broadcasts to ``s·I``.

    With ``spd=True`` the matrix must be symmetric (to 1e-10 relative) and
    positive definite; it is then returned exactly symmetric.
    """
    a = as_array(value, param)
    if a.ndim == 0:
        a = float(a) * np.eye(n)
    if a.shape != (n, n):
        raise invalid(param, f"must be a scalar or have shape ({n}, {n}); got shape {a.shape}")
    if spd:
        scale = max(float(np.max(np.abs(a))), np.finfo(float).tiny)
        asym = float(np.max(np.abs(a - a.T)))
        if asym > 1e-10 * scale:
            raise invalid(
                param,
                f"must be symmetric positive definite; it is not symmetric "
                f"(max |{param} - {param}ᵀ| = {asym:.3g}): {a.tolist()}",
            )
        a = 0.5 * a + 0.5 * a.T  # not 0.5 (a + aᵀ), which overflows near the float limit
        eigmin = float(np.linalg.eigvalsh(a)[0])
        if not eigmin > 0:
            raise invalid(
                param,
                f"must be symmetric positive definite; its smallest eigenvalue is "
                f"{eigmin:.6g}: {a.tolist()}",
            )
    return a


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False, kw_only=True)
class Problem:
    """A persistent-monitoring problem (Section II of the paper).

    Parameters
    ----------
    domain : Domain
        The rectangle ``Q`` the field lives on.
    basis : RBFBasis
        The basis row ``C(q)`` (eq. (1)).
    A : float or array_like, shape (n, n)
        Weight dynamics ``ẋ = A x + w``; a scalar means ``A·I``.
    Q : float or array_like, shape (n, n)
        Process-noise intensity, symmetric positive definite.
    R : float
        Sensor-noise intensity, ``> 0``.
    Sigma0 : float or array_like, shape (n, n)
        Initial covariance ``Σ(t0)``, symmetric positive definite.
    p0 : array_like, shape (2,)
        Start of the robot, inside the domain.
    t0, tf : float
        Horizon, ``t0 < tf``.
    cost : {"running", "terminal"}
        Eq. (4) or eq. (5).
    control_weight, estimation_weight : float
        ``w_u > 0`` on ``½‖u‖²`` and ``w_M > 0`` on ``∫CᵀC`` (so ``M = w_M ∫CᵀC``).
    u_max : float, optional
        Speed limit ``‖u‖ ≤ u_max`` (not in the paper; used by the direct solver).
    stay_in_domain : bool
        Keep the robot inside the domain (not in the paper).
    name : str
        Label used in reports and run directories.
    """

    domain: Domain
    basis: RBFBasis
    A: Any
    Q: Any
    R: float
    Sigma0: Any
    p0: Any
    t0: float = 0.0
    tf: float
    cost: str = "running"
    control_weight: float = 1.0
    estimation_weight: float = 1.0
    u_max: float | None = None
    stay_in_domain: bool = False
    name: str = "unnamed"

    def __post_init__(self) -> None:
        if not isinstance(self.domain, Domain):
            raise invalid(
                "domain", f"must be a fieldwatch.Domain; got {type(self.domain).__name__}"
            )
        if not isinstance(self.basis, RBFBasis):
            raise invalid(
                "basis", f"must be a fieldwatch.RBFBasis; got {type(self.basis).__name__}"
            )
        n = self.basis.n
        fields: dict[str, Any] = {
            "A": _readonly(as_matrix(self.A, n, "A")),
            "Q": _readonly(as_matrix(self.Q, n, "Q", spd=True)),
            "R": as_float(self.R, "R", positive=True),
            "Sigma0": _readonly(as_matrix(self.Sigma0, n, "Sigma0", spd=True)),
            "p0": _readonly(as_vector(self.p0, 2, "p0")),
            "t0": as_float(self.t0, "t0"),
            "tf": as_float(self.tf, "tf"),
            "control_weight": as_float(self.control_weight, "control_weight", positive=True),
            "estimation_weight": as_float(
                self.estimation_weight, "estimation_weight", positive=True
            ),
        }
        if not fields["tf"] > fields["t0"]:
            raise invalid("tf", f"must be > t0 = {fields['t0']}; got {fields['tf']}")
        if not self.domain.contains(fields["p0"]):
            raise invalid(
                "p0",
                f"must lie inside the domain x in {list(self.domain.x)}, "
                f"y in {list(self.domain.y)}; got {fields['p0'].tolist()}",
            )
        if self.cost not in COST_KINDS:
            raise invalid("cost", f"must be one of {list(COST_KINDS)}; got {self.cost!r}")
        if self.u_max is not None:
            fields["u_max"] = as_float(self.u_max, "u_max", positive=True)
        if not isinstance(self.stay_in_domain, (bool, np.bool_)):
            raise invalid("stay_in_domain", f"must be true or false; got {self.stay_in_domain!r}")
        if not isinstance(self.name, str) or not self.name:
            raise invalid("name", f"must be a non-empty string; got {self.name!r}")
        for key, value in fields.items():
            object.__setattr__(self, key, value)

    @property
    def n(self) -> int:
        """Number of basis functions (dimension of the weights x)."""
        return self.basis.n

    @cached_property
    def gram(self) -> np.ndarray:
        """``∫_Q CᵀC dq`` (closed form), without the estimation weight, shape (n, n)."""
        return _readonly(self.basis.gram(self.domain))

    @cached_property
    def M(self) -> np.ndarray:
        """Weighted ``M = w_M ∫_Q CᵀC dq``, the matrix in ``tr(MΣ)``, shape (n, n)."""
        return _readonly(self.estimation_weight * self.gram)

    @property
    def duration(self) -> float:
        """``tf − t0``."""
        return self.tf - self.t0

    @property
    def has_constraints(self) -> bool:
        """Whether the problem adds a speed limit or the domain constraint."""
        return self.u_max is not None or bool(self.stay_in_domain)

    def C(self, p: np.ndarray) -> np.ndarray:
        """Basis row at ``p``, shape (..., 2) -> (..., n)."""
        return self.basis.C(p)

    def replace(self, **changes: Any) -> Problem:
        """A copy with some parameters changed (validated anew)."""
        kwargs = {name: getattr(self, name) for name in self.__dataclass_fields__}
        kwargs.update(changes)
        return Problem(**kwargs)
