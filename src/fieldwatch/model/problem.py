"""The persistent-monitoring problem: field, dynamics, sensor, robot, horizon, cost.

A ``Problem`` is frozen and validated on construction. It holds no solver
code: solvers read it, the evaluator in :mod:`fieldwatch.model.riccati` costs any
trajectory for it.

Cost (weights ``w_u`` = ``control_weight``, ``w_M`` = ``estimation_weight``):

- ``cost="running"``, eq. (4): ``J = ∫ (w_u ½‖u‖² + tr(M Σ)) dt``
- ``cost="terminal"``, eq. (5): ``J = tr(M Σ(tf)) + ∫ w_u ½‖u‖² dt``

with ``M = w_M ∫_Q CᵀC dq`` (case C of the paper uses ``w_M = 1/900``).

A team of ``m`` robots (``docs/model.md``, "A team of m robots") is a ``p0`` of
shape ``(m, 2)``; then ``R`` may be one noise level per robot or an ``m × m``
covariance, and ``control_weight`` and ``u_max`` one value per robot. A ``p0`` of
shape ``(2,)`` is one robot (``m = 1``), exactly as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ..errors import InputError, invalid
from .field import Domain, RBFBasis
from .inputs import as_array, as_float, as_matrix, as_vector, is_number
from .site import TRIANGLE_MIN_SIDE, TRIANGLE_SIDE, SiteLayout, gram_on_region

COST_KINDS = ("running", "terminal")

#: Representable range. Every value of a problem and every scale derived from it (below)
#: lies within ``[1/LIMIT, LIMIT]``, so that the product or ratio of any two — which is what
#: the evaluator's and the solvers' intermediate terms are — stays inside float range (~1e±308).
LIMIT = 1e100
#: allowed RBF width ``σ_c``, relative to the domain's diagonal
SIGMA_RANGE = (1e-6, 1e6)
#: smallest horizon (domain width) relative to the magnitude of its times (coordinates): a
#: million steps across it stay distinct floats
RESOLUTION = 1e-9


def one_robot_only(problem: Problem, what: str, missing: str) -> None:
    """Refuse a team (``problem.m > 1``) where ``what`` handles one robot so far.

    Raises
    ------
    InputError
        Naming ``p0``, the team's size and what is ``missing``.
    """
    if problem.m > 1:
        raise InputError(
            f"{what} takes one robot; this problem has a team of {problem.m} (p0 of shape "
            f"{tuple(problem.P0.shape)}): {missing}",
            param="p0",
        )


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


#: the n × n matrices a problem holds (A, Q, Σ0, the Gram matrix M)
HELD_MATRICES = 4


def _check_size(n: int) -> None:
    """Refuse, before allocating, a basis whose n × n matrices would not fit in memory (a
    scalar A, Q or Σ0 is expanded to one; 10⁵ centres need 4 × 74.5 GiB)."""
    from ..budget import gib, memory_limit

    needed = HELD_MATRICES * 8.0 * n * n
    allowed = memory_limit()
    if needed > allowed:
        raise invalid(
            "basis.centres",
            f"are too many: n = {n:,} basis functions need {HELD_MATRICES} n x n matrices "
            f"(A, Q, Sigma0, M) of {gib(8.0 * n * n)} each, {gib(needed)} in all, more than "
            f"the {gib(allowed)} of memory allowed",
        )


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
    R : float or array_like, shape (m,) or (m, m)
        Sensor-noise intensity, ``> 0``; for a team, one per robot (a diagonal
        covariance) or an ``m × m`` SPD covariance (a scalar: the same for each).
    Sigma0 : float or array_like, shape (n, n)
        Initial covariance ``Σ(t0)``, symmetric positive definite.
    p0 : array_like, shape (2,) or (m, 2)
        Start of the robot (or of each of ``m`` robots), inside the domain.
    t0, tf : float
        Horizon, ``t0 < tf``.
    cost : {"running", "terminal"}
        Eq. (4) or eq. (5).
    control_weight, estimation_weight : float
        ``w_u > 0`` on ``½‖u‖²`` and ``w_M > 0`` on ``∫CᵀC`` (so ``M = w_M ∫CᵀC``);
        for a team ``control_weight`` may be one ``w_j`` per robot, shape (m,).
    u_max : float or array_like, shape (m,), optional
        Speed limit ``‖u‖ ≤ u_max`` (not in the paper; used by the direct solver);
        for a team one per robot may be given.
    min_separation : float, optional
        Least distance between any two robots of a team, on the whole path
        (not in the paper; the gradient method holds it). No effect for one robot.
    stay_in_domain : bool
        Keep the robot inside the domain (not in the paper).
    name : str
        Label used in reports and run directories.
    layout : SiteLayout, optional
        A site's geofence polygon, obstacles and clearance (:mod:`fieldwatch.model.site`;
        not in the paper): ``stay_in_domain`` then keeps the robots in the polygon,
        every path keeps ``clearance`` from every obstacle, and ``M`` is integrated over
        the monitored region. None: the empty rectangle, exactly as before.

    Notes
    -----
    Values the model cannot represent in float arithmetic are refused
    (:class:`~fieldwatch.errors.InputError` naming the key), with
    ``LIMIT = 1e100``:

    - every entry of ``A, Q, Σ0, p0``, the domain and the centres, and
      ``t0, tf, R, K, σ_c, w_u, w_M, u_max``, at most ``LIMIT`` in magnitude;
      ``R, K, w_u, w_M, u_max``, ``tf − t0`` and the scales ``max|Q_ij|``,
      ``max|Σ0_ij|`` at least ``1/LIMIT``;
    - ``σ_c`` within ``SIGMA_RANGE = (1e-6, 1e6)`` domain diagonals (narrower
      basis functions are not resolved by any grid on the domain, wider ones
      are constant on it);
    - ``tf − t0`` at least ``RESOLUTION = 1e-9`` times ``max(|t0|, |tf|)``,
      and each side of the domain as much relative to its coordinates;
    - the derived scales at most ``LIMIT``: the covariance scale ``S``
      (:attr:`sigma_scale`), the sensor's rate ``K² S / R`` (the measurement
      term ``ΣCᵀR⁻¹CΣ`` of eq. (6) over ``Σ``), and the cost's scale
      ``(tf − t0) · w_M · tr(∫CᵀC) · S`` (eq. (4)).

    The paper's cases are ~1e-3 to ~1e3 in all of these.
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
    min_separation: float | None = None
    layout: SiteLayout | None = None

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
        _check_size(n)
        p0 = _starts(self.p0)
        m = 1 if p0.ndim == 1 else p0.shape[0]
        fields: dict[str, Any] = {
            "A": _readonly(as_matrix(self.A, n, "A")),
            "Q": _readonly(as_matrix(self.Q, n, "Q", spd=True)),
            "R": _noise(self.R, m),
            "Sigma0": _readonly(as_matrix(self.Sigma0, n, "Sigma0", spd=True)),
            "p0": _readonly(p0),
            "t0": as_float(self.t0, "t0"),
            "tf": as_float(self.tf, "tf"),
            "control_weight": _per_robot(self.control_weight, m, "control_weight"),
            "estimation_weight": as_float(
                self.estimation_weight, "estimation_weight", positive=True
            ),
        }
        if not fields["tf"] > fields["t0"]:
            raise invalid("tf", f"must be > t0 = {fields['t0']}; got {fields['tf']}")
        for j, q in enumerate(fields["p0"].reshape(m, 2)):
            if not self.domain.contains(q):
                got = f"robot {j + 1} starts at" if m > 1 else "got"
                raise invalid(
                    "p0",
                    f"must lie inside the domain x in {list(self.domain.x)}, "
                    f"y in {list(self.domain.y)}; {got} {q.tolist()}",
                )
        if self.cost not in COST_KINDS:
            raise invalid("cost", f"must be one of {list(COST_KINDS)}; got {self.cost!r}")
        if self.u_max is not None:
            fields["u_max"] = _per_robot(self.u_max, m, "u_max")
        if self.min_separation is not None:
            fields["min_separation"] = _separation(
                self.min_separation, fields["p0"].reshape(m, 2)
            )
        if not isinstance(self.stay_in_domain, (bool, np.bool_)):
            raise invalid("stay_in_domain", f"must be true or false; got {self.stay_in_domain!r}")
        if not isinstance(self.name, str) or not self.name:
            raise invalid("name", f"must be a non-empty string; got {self.name!r}")
        if self.layout is not None:
            if not isinstance(self.layout, SiteLayout):
                raise invalid(
                    "layout", f"must be a SiteLayout; got {type(self.layout).__name__}"
                )
            self.layout.check(self.domain, fields["p0"].reshape(m, 2), bool(self.stay_in_domain))
        for key, value in fields.items():
            object.__setattr__(self, key, value)
        _check_representable(self)

    @property
    def sigma_scale(self) -> float:
        """Scale ``S`` of the covariance: ``max(‖Σ0‖, ‖Q‖ T)``, ``T = min(tf − t0, 1/γ)``.

        ``γ = −max Re λ(A)`` is the decay rate of the weights (``T = tf − t0``
        when ``A`` is not stable): without readings Σ tends to ``P∞ ≈ Q/γ`` or
        grows by ``Q`` per unit time. Norms are the largest absolute entries.
        """
        eig = np.linalg.eigvals(self.A).real
        decay = -float(np.max(eig))
        T = min(self.duration, 1.0 / decay) if decay > 0 else self.duration
        return max(float(np.max(np.abs(self.Sigma0))), float(np.max(np.abs(self.Q))) * T)

    @property
    def n(self) -> int:
        """Number of basis functions (dimension of the weights x)."""
        return self.basis.n

    @property
    def m(self) -> int:
        """Number of robots (1 for a ``p0`` of shape (2,))."""
        return 1 if self.p0.ndim == 1 else int(self.p0.shape[0])

    @property
    def P0(self) -> np.ndarray:
        """Starts of the robots, shape (m, 2) (for one robot, ``p0`` as a row)."""
        return self.p0.reshape(self.m, 2)

    @property
    def R_matrix(self) -> np.ndarray:
        """The sensors' noise covariance, shape (m, m) (``R·I`` for a scalar ``R``)."""
        R = np.asarray(self.R, dtype=float)
        return R * np.eye(self.m) if R.ndim == 0 else R

    @cached_property
    def R_inv(self) -> np.ndarray:
        """``R⁻¹``, shape (m, m): the weight of the readings in ``Σ Hᵀ R⁻¹ H Σ``."""
        return _readonly(np.linalg.inv(self.R_matrix))

    @property
    def weights(self) -> np.ndarray:
        """Control weights ``w_j`` of the robots, shape (m,)."""
        return np.broadcast_to(np.asarray(self.control_weight, dtype=float), (self.m,))

    @property
    def speed_limits(self) -> np.ndarray | None:
        """Speed limits of the robots, shape (m,), or None without a limit."""
        if self.u_max is None:
            return None
        return np.broadcast_to(np.asarray(self.u_max, dtype=float), (self.m,))

    @cached_property
    def gram(self) -> np.ndarray:
        """``∫_Q CᵀC dq`` without the estimation weight, shape (n, n): the rectangle's
        closed form, or over a site's monitored region (a geofence polygon less the
        unmonitored obstacles) by quadrature on its triangulation
        (:func:`fieldwatch.model.site.gram_on_region`)."""
        if self.layout is not None and self.layout.changes_region:
            region = self.layout.monitored_region(self.domain)
            side = max(TRIANGLE_SIDE * self.basis.sigma, TRIANGLE_MIN_SIDE * self.domain.size)
            return _readonly(gram_on_region(self.basis.C, region, side))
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
        """Whether the problem adds a speed limit, the domain constraint, a separation or
        obstacles."""
        separated = self.min_separation is not None and self.m > 1
        blocked = self.layout is not None and bool(self.layout.obstacles)
        return self.u_max is not None or bool(self.stay_in_domain) or separated or blocked

    def C(self, p: np.ndarray) -> np.ndarray:
        """Basis row at ``p``, shape (..., 2) -> (..., n)."""
        return self.basis.C(p)

    def H(self, P: np.ndarray) -> np.ndarray:
        """The team's measurement matrix: rows ``C(p_j)``, shape (..., m, 2) -> (..., m, n)."""
        return self.basis.C(P)

    def replace(self, **changes: Any) -> Problem:
        """A copy with some parameters changed (validated anew)."""
        kwargs = {name: getattr(self, name) for name in self.__dataclass_fields__}
        kwargs.update(changes)
        return Problem(**kwargs)


def _starts(value: Any) -> np.ndarray:
    """``p0``: shape (2,) for one robot, (m, 2) with m >= 2 for a team."""
    a = as_array(value, "p0")
    if a.ndim <= 1:
        return as_vector(a, 2, "p0")
    if a.shape == (1, 2):
        raise invalid(
            "p0", f"must have shape (2,); got shape (1, 2): one robot's p0 is [x, y], "
            f"not {a.tolist()} (a team of m robots has m >= 2 rows)"
        )
    if a.ndim == 2 and a.shape[1] == 2:
        return a
    raise invalid(
        "p0", f"must have shape (2,) or (m, 2) (one [x, y] per robot); got shape {a.shape}"
    )


def _per_robot(value: Any, m: int, param: str) -> Any:
    """A positive number, or (a team) one per robot: a float or a read-only array (m,)."""
    if is_number(value) or m == 1:
        return as_float(value, param, positive=True)
    a = as_array(value, param)
    if a.shape != (m,):
        raise invalid(
            param, f"must be a number or one per robot, shape ({m},); got shape {a.shape}"
        )
    if not np.all(a > 0):
        raise invalid(param, f"must be > 0 for every robot; got {a.tolist()}")
    return _readonly(a)


def _noise(value: Any, m: int) -> Any:
    """``R``: a float, or (a team) one level per robot (a diagonal) or an SPD (m, m) matrix."""
    if is_number(value) or m == 1:
        return _per_robot(value, m, "R")
    a = as_array(value, "R")
    if a.shape == (m,):
        return _readonly(np.diag(_per_robot(a, m, "R")))
    if a.shape == (m, m):
        return _readonly(as_matrix(a, m, "R", spd=True))
    raise invalid(
        "R", f"must be a number, one per robot (shape ({m},)) or an ({m}, {m}) covariance; "
        f"got shape {a.shape}"
    )


def _separation(value: Any, P0: np.ndarray) -> float:
    """``min_separation`` > 0, met by the starts."""
    s = as_float(value, "min_separation", positive=True)
    m = P0.shape[0]
    for i in range(m):
        for j in range(i + 1, m):
            d = float(np.linalg.norm(P0[i] - P0[j]))
            if d < s:
                raise invalid(
                    "min_separation",
                    f"= {s:g} is not met at the start: robots {i + 1} and {j + 1} start "
                    f"{d:.6g} apart ({P0[i].tolist()}, {P0[j].tolist()})",
                )
    return s


def _log10(x: float) -> float:
    return math.log10(x) if x > 0 else -math.inf


def _pow10(x: float) -> str:
    """``10**x`` for a message, also beyond float range."""
    return f"{10.0**x:.3g}" if x < 300 else f"1e{x:.0f}"


def _check_representable(pr: Problem) -> None:
    """Refuse values outside what the model represents (see the class's Notes)."""
    big = [
        ("A", pr.A),
        ("Q", pr.Q),
        ("Sigma0", pr.Sigma0),
        ("p0", pr.p0),
        ("t0", pr.t0),
        ("tf", pr.tf),
        ("R", pr.R),
        ("control_weight", pr.control_weight),
        ("estimation_weight", pr.estimation_weight),
        ("u_max", pr.u_max),
        ("min_separation", pr.min_separation),
        ("domain.x", pr.domain.x),
        ("domain.y", pr.domain.y),
        ("basis.centres", pr.basis.centres),
        ("basis.K", pr.basis.K),
        ("basis.sigma", pr.basis.sigma),
    ]
    for param, value in big:
        if value is not None:
            top = float(np.max(np.abs(value)))
            if top > LIMIT:
                raise invalid(param, f"is too large: |{param}| = {top:.3g} exceeds {LIMIT:g}")
    small = [
        ("R", _smallest(pr.R)),
        ("basis.K", pr.basis.K),
        ("control_weight", _smallest(pr.control_weight)),
        ("estimation_weight", pr.estimation_weight),
        ("u_max", None if pr.u_max is None else _smallest(pr.u_max)),
        ("min_separation", pr.min_separation),
        ("Q", float(np.max(np.abs(pr.Q)))),
        ("Sigma0", float(np.max(np.abs(pr.Sigma0)))),
    ]
    for param, value in small:
        if value is not None and value < 1.0 / LIMIT:
            raise invalid(param, f"is too small: {value:.3g} is below {1.0 / LIMIT:g}")
    for param, (lo, hi) in (("domain.x", pr.domain.x), ("domain.y", pr.domain.y)):
        if hi - lo < max(RESOLUTION * max(abs(lo), abs(hi)), 1.0 / LIMIT):
            raise invalid(
                param, f"is too narrow for its coordinates: [{lo}, {hi}] (width {hi - lo:.3g})"
            )
    if pr.duration < max(RESOLUTION * max(abs(pr.t0), abs(pr.tf)), 1.0 / LIMIT):
        raise invalid(
            "tf",
            f"is too close to t0 = {pr.t0} for float times: the horizon "
            f"{pr.duration:.3g} must be at least {RESOLUTION:g} times |tf| and {1 / LIMIT:g}",
        )
    if pr.duration > LIMIT:
        raise invalid("tf", f"is too far from t0: the horizon {pr.duration:.3g} exceeds {LIMIT:g}")
    ratio = pr.basis.sigma / pr.domain.size
    if not SIGMA_RANGE[0] <= ratio <= SIGMA_RANGE[1]:
        raise invalid(
            "basis.sigma",
            f"= {pr.basis.sigma:.6g} is {ratio:.3g} times the domain's diagonal "
            f"{pr.domain.size:.6g}; it must be {SIGMA_RANGE[0]:g} to {SIGMA_RANGE[1]:g} times it",
        )
    # derived scales, in log10 so that the check itself cannot overflow
    S = pr.sigma_scale
    if S > LIMIT:
        param = "Sigma0" if float(np.max(np.abs(pr.Sigma0))) >= S else "Q"
        raise invalid(
            param,
            f"makes the covariance scale max(|Sigma0|, |Q| T) = {S:.3g} exceed {LIMIT:g} "
            f"(T = min(tf - t0, 1/decay rate of A))",
        )
    R_low = pr.R if pr.m == 1 else float(np.linalg.eigvalsh(pr.R_matrix)[0])
    logs = {"basis.K": 2 * _log10(pr.basis.K), "R": -_log10(R_low), "Sigma0|Q": _log10(S)}
    if sum(logs.values()) > math.log10(LIMIT):
        raise invalid(
            _largest(logs, pr),
            f"makes the sensor's rate K^2 S / R = {_pow10(sum(logs.values()))} exceed {LIMIT:g} "
            f"(K = {pr.basis.K:.3g}, R = {R_low:.3g}, covariance scale S = {S:.3g})",
        )
    trace_gram = float(np.trace(pr.basis.gram(pr.domain)))
    logs = {
        "tf": _log10(pr.duration),
        "estimation_weight": _log10(pr.estimation_weight),
        "basis.K": _log10(trace_gram),
        "Sigma0|Q": _log10(S),
    }
    if sum(logs.values()) > math.log10(LIMIT):
        raise invalid(
            _largest(logs, pr),
            f"makes the cost's scale (tf - t0) w_M tr(int C^T C) S = {_pow10(sum(logs.values()))} "
            f"exceed {LIMIT:g}",
        )


def _smallest(value: Any) -> float:
    """A number, or the smallest entry of an array (the diagonal of a matrix)."""
    a = np.asarray(value, dtype=float)
    return float(np.min(np.diag(a))) if a.ndim == 2 else float(np.min(a))


def _largest(logs: dict[str, float], pr: Problem) -> str:
    """The parameter contributing most to a product of scales (its log10 farthest above 0)."""
    key = max(logs, key=lambda k: logs[k])
    if key == "Sigma0|Q":
        return "Sigma0" if float(np.max(np.abs(pr.Sigma0))) >= pr.sigma_scale else "Q"
    return key
