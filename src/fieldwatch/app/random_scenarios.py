"""Random scenarios, seeded: problems nobody tuned a solver for (issue 14).

``random_problem(seed)`` draws every ingredient from ``np.random.default_rng(seed)``;
the same seed gives the same problem on every machine with the same NumPy. Values
are rounded to 4 significant digits (domain and ``tf`` to 0.1) so that the
scenario files read well; every check below is made on the rounded values.

Distributions (``U`` uniform, ``logU`` log-uniform, ``L`` the domain's smaller
side, ``n`` the number of bases):

- domain: lower corner ``U(-30, 30)`` on each axis, sides ``U(20, 60)``;
- ``n``: integer ``U{2, …, 8}``; centres uniform in the domain, redrawn while two
  lie closer than ``σ_c / 2``;
- ``σ_c ~ U(0.1, 0.3) · L``; ``K ~ logU(0.5, 30)``;
- ``A = −diag(r) + E``, rates ``r_i ~ U(0.1, 1.5)``, coupling ``E_ij ~ N(0, s²)``
  off the diagonal with ``s ~ U(0, 0.15) · min r``; halved until every eigenvalue
  of ``A`` has real part below ``−0.05`` (weights decay, eq. (2));
- ``Q = D^½ P D^½``, ``D_ii ~ logU(0.5, 10)``, ``P = (1 − ρ) I + ρ P_G`` with
  ``P_G`` the correlation matrix of ``G Gᵀ``, ``G`` an ``n × n`` standard normal,
  and ``ρ ~ U(0, 0.5)`` (SPD, unequal diagonal); ``Σ0`` the same way with
  ``D_ii ~ logU(0.5, 20)``;
- ``R ~ logU(0.1, 100)``;
- ``p0`` uniform in the domain; ``t0 = 0``, ``tf ~ U(5, 60)``;
- cost: ``"terminal"`` (eq. (5)) with probability 1/4, else ``"running"`` (eq. (4));
  ``control_weight ~ logU(0.5, 2)``;
- ``estimation_weight = J₀ / j``, where ``j`` is the estimation cost with unit
  weight and no readings (``Σ`` of ``Σ̇ = AΣ + ΣAᵀ + Q`` from ``Σ0``: ``∫ tr(∫CᵀC Σ)``
  for the running cost, ``tr(∫CᵀC Σ(tf))`` for the terminal one) and
  ``J₀ ~ logU(300, 30000)``: the never-measured cost, so J is of order 1e2–1e4
  (paper-c's ``1/900`` on ``K = 30`` plays the same role);
- ``u_max`` with probability 1/3: ``U(0.02, 0.08) · L`` per unit time (the smaller
  side crossed in 12 to 50 time units), meant to bind: it is below the peak speed of
  the unconstrained ``best-spot`` flight on all 10 such seeds of 0–39 (by 3 % and 13 %
  on the two where moving is worth least, by 2–28× on the others);
- ``stay_in_domain = true`` with probability 1/4 (independent of the rest).

The scenario is named ``f"random-{seed}"``.
"""

from __future__ import annotations

import numpy as np

from ..errors import invalid
from ..model.field import Domain, RBFBasis
from ..model.kalman import discretize
from ..model.problem import Problem
from .scenario import Scenario

#: eigenvalues of A must have real part below this
MAX_REAL_EIG = -0.05


def _round(x, digits: int = 4):
    """``x`` (scalar or array) to ``digits`` significant digits."""
    a = np.asarray(x, dtype=float)
    out = np.vectorize(lambda v: float(f"{v:.{digits}g}"))(a) if a.size else a
    return float(out) if np.ndim(x) == 0 else np.asarray(out, dtype=float)


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _spd(rng: np.random.Generator, n: int, lo: float, hi: float) -> np.ndarray:
    """``D^½ P D^½``: diagonal ``logU(lo, hi)``, correlation ``(1 − ρ) I + ρ P_G``."""
    d = np.exp(rng.uniform(np.log(lo), np.log(hi), n))
    G = rng.standard_normal((n, n))
    B = G @ G.T
    s = np.sqrt(np.diag(B))
    rho = rng.uniform(0.0, 0.5)
    P = (1.0 - rho) * np.eye(n) + rho * B / np.outer(s, s)
    S = _round(np.sqrt(np.outer(d, d)) * P)
    return 0.5 * (S + S.T)


def _stable_A(rng: np.random.Generator, n: int) -> np.ndarray:
    """``−diag(r) + E`` with every eigenvalue's real part below ``MAX_REAL_EIG``."""
    rates = rng.uniform(0.1, 1.5, n)
    E = rng.standard_normal((n, n)) * rng.uniform(0.0, 0.15) * rates.min()
    np.fill_diagonal(E, 0.0)
    while True:
        A = _round(-np.diag(rates) + E)
        if np.max(np.linalg.eigvals(A).real) < MAX_REAL_EIG:
            return A
        E = 0.5 * E


def _centres(rng: np.random.Generator, n: int, bounds: np.ndarray, sigma: float) -> np.ndarray:
    """``n`` centres uniform in the domain, no two closer than ``σ_c / 2``."""
    for _ in range(1000):
        c = _round(rng.uniform(bounds[:, 0], bounds[:, 1], (n, 2)))
        d = np.linalg.norm(c[:, None] - c[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        if d.min() >= 0.5 * sigma:
            return c
    raise RuntimeError("no well-separated centres drawn in 1000 tries")  # pragma: no cover


def _open_loop_cost(
    A: np.ndarray, Q: np.ndarray, Sigma0: np.ndarray, gram: np.ndarray, tf: float, cost: str
) -> float:
    """Estimation cost with unit weight and no readings: ``Σ̇ = AΣ + ΣAᵀ + Q`` from ``Σ0``."""
    steps = 400
    h = tf / steps
    F, Qh = discretize(A, Q, h)  # Σ ← F Σ Fᵀ + Q_h, exact
    Sigma = Sigma0.copy()
    traces = [float(np.sum(gram * Sigma))]
    for _ in range(steps):
        Sigma = F @ Sigma @ F.T + Qh
        traces.append(float(np.sum(gram * Sigma)))
    if cost == "terminal":
        return traces[-1]
    return h * (sum(traces) - 0.5 * (traces[0] + traces[-1]))


def random_problem(seed: int) -> Problem:
    """The random problem of ``seed`` (distributions in the module's docstring).

    Parameters
    ----------
    seed : int
        ``>= 0``; seeds ``np.random.default_rng``.

    Returns
    -------
    Problem
        Named ``f"random-{seed}"``.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise invalid("seed", f"must be a whole number >= 0; got {seed!r}")
    rng = np.random.default_rng(int(seed))
    lower = np.round(rng.uniform(-30.0, 30.0, 2), 1)
    sides = np.round(rng.uniform(20.0, 60.0, 2), 1)
    bounds = np.column_stack([lower, lower + sides])
    domain = Domain(x=tuple(bounds[0]), y=tuple(bounds[1]))
    L = float(sides.min())
    n = int(rng.integers(2, 9))
    sigma = _round(rng.uniform(0.1, 0.3) * L)
    K = _round(_log_uniform(rng, 0.5, 30.0))
    basis = RBFBasis(centres=_centres(rng, n, bounds, sigma), sigma=sigma, K=K)
    A = _stable_A(rng, n)
    Q = _spd(rng, n, 0.5, 10.0)
    Sigma0 = _spd(rng, n, 0.5, 20.0)
    R = _round(_log_uniform(rng, 0.1, 100.0))
    p0 = _round(rng.uniform(bounds[:, 0], bounds[:, 1]))
    tf = round(float(rng.uniform(5.0, 60.0)), 1)
    cost = "terminal" if rng.random() < 0.25 else "running"
    control_weight = _round(_log_uniform(rng, 0.5, 2.0))
    J0 = _log_uniform(rng, 300.0, 30000.0)
    gram = basis.gram(domain)
    estimation_weight = _round(J0 / _open_loop_cost(A, Q, Sigma0, gram, tf, cost))
    u_max = _round(rng.uniform(0.02, 0.08) * L) if rng.random() < 1 / 3 else None
    stay_in_domain = bool(rng.random() < 0.25)
    return Problem(
        domain=domain,
        basis=basis,
        A=A,
        Q=Q,
        R=R,
        Sigma0=Sigma0,
        p0=p0,
        t0=0.0,
        tf=tf,
        cost=cost,
        control_weight=control_weight,
        estimation_weight=estimation_weight,
        u_max=u_max,
        stay_in_domain=stay_in_domain,
        name=f"random-{seed}",
    )


def random_scenario(seed: int) -> Scenario:
    """:func:`random_problem` as a :class:`~fieldwatch.app.scenario.Scenario` (no guess)."""
    pr = random_problem(seed)
    extras = [f"u_max = {pr.u_max:g}"] if pr.u_max is not None else []
    if pr.stay_in_domain:
        extras.append("stay in domain")
    description = (
        f"random scenario, seed {seed}: {pr.n} bases, {pr.cost} cost, tf = {pr.tf:g}"
        + "".join(f", {e}" for e in extras)
    )
    return Scenario(problem=pr, description=description)
