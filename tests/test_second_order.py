"""Second-order conditions (methods/second_order): the Hessian against finite differences,
Lanczos against a dense eigensolver, the metric against its closed form, a constructed
saddle escaped, the classification of the paper's answers on two grids."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fieldwatch.app.scenario import load_scenario
from fieldwatch.methods.contract import Status
from fieldwatch.methods.result import Solution
from fieldwatch.methods.second_order import (
    SecondOrder,
    _Hessian,
    check_second_order,
    classify,
    lanczos,
    with_second_order,
)
from fieldwatch.model.field import Domain, RBFBasis
from fieldwatch.model.judge import evaluate
from fieldwatch.model.problem import Problem
from fieldwatch.model.trajectory import path_from_samples


def _small(n: int, **kw) -> Problem:
    centres = [[4.0, 5.0], [7.0, 4.0]][:n]
    return Problem(
        domain=Domain((0.0, 10.0), (0.0, 10.0)),
        basis=RBFBasis(centres=centres, sigma=2.0, K=1.0),
        A=-0.2 * np.eye(n),
        Q=np.eye(n),
        R=0.5,
        Sigma0=3.0,
        p0=[5.0, 5.0],
        tf=2.0,
        control_weight=0.7,
        **kw,
    )


def _path(pr: Problem, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A smooth, non-stationary path from p0 (a curve, so both components move)."""
    u = np.stack([1.5 * np.cos(1.3 * t), 0.8 + np.sin(2.1 * t)], axis=1)
    p = pr.p0 + np.stack([1.5 / 1.3 * np.sin(1.3 * t), 0.8 * t + (1 - np.cos(2.1 * t)) / 2.1], 1)
    return p, u


def _answer(pr: Problem, p=None, u=None, t=None) -> Solution:
    """A trajectory as a verified answer (the check reads only the path and the status)."""
    if t is None:
        t = np.linspace(pr.t0, pr.tf, 201)
        p, u = np.tile(pr.p0, (t.size, 1)), np.zeros((t.size, 2))
    ev = evaluate(pr, t, p, u)
    return Solution.from_evaluation(
        pr, "test", Status.VERIFIED, "given", ev, t=t, p=p, u=u, kind="first-order"
    )


def _dense(H: _Hessian) -> np.ndarray:
    eye = np.eye(H.dim)
    return np.stack([H.matvec(eye[:, i]) for i in range(H.dim)], axis=1)


@pytest.mark.parametrize("n", [1, 2])
def test_hessian_vector_products_match_finite_differences_of_the_gradient(n):
    pr = _small(n)
    t = np.linspace(pr.t0, pr.tf, 101)
    H = _Hessian.finite(pr, path_from_samples(t, *_path(pr, t)), 20)
    dense = _dense(H)
    np.testing.assert_allclose(dense, dense.T, atol=1e-9 * np.abs(dense).max())
    # the same operator from central differences of the reverse-mode gradient
    dc, u0, h = H.dc, H.u0, 1e-5
    fd = np.empty_like(dense)
    for i in range(H.dim):
        e = np.zeros(H.dim)
        e[i] = 1.0
        du = H.unwhiten(e).reshape(u0.shape)
        gp = dc.value_and_grad(u0 + h * du)[1]
        gm = dc.value_and_grad(u0 - h * du)[1]
        fd[:, i] = H.whiten(((gp - gm) / (2 * h)).reshape(u0.shape[0], -1))
    np.testing.assert_allclose(dense, fd, atol=1e-6 * np.abs(dense).max())


def test_lanczos_finds_the_extreme_eigenvalues_of_a_dense_solve():
    pr = _small(2)
    t = np.linspace(pr.t0, pr.tf, 101)
    H = _Hessian.finite(pr, path_from_samples(t, *_path(pr, t)), 20)
    exact = np.linalg.eigvalsh(_dense(H))
    lo, hi, y, res = lanczos(H.matvec, np.random.default_rng(1).standard_normal(H.dim))
    assert res <= 1e-6 * abs(hi)
    assert lo == pytest.approx(exact[0], abs=2e-6 * abs(hi))
    assert hi == pytest.approx(exact[-1], rel=1e-6)
    assert np.linalg.norm(H.matvec(y) - lo * y) <= 1e-5 * abs(hi)


def test_the_control_cost_alone_has_every_eigenvalue_one():
    # paper-a's robot held at p0: the basis 32 units away is out of reach (σ = 6), so the
    # estimation adds no curvature, and the metric (the control cost's) makes it exactly 1
    pr = load_scenario("paper-a").problem
    so = check_second_order(pr, _answer(pr))
    assert so.classification == "strict local minimum"
    assert so.lambda_min == pytest.approx(1.0, abs=1e-6)
    assert so.lambda_max == pytest.approx(1.0, abs=1e-6)
    assert so.hessian_vector_products < 20


def test_classify_by_the_ratio():
    assert classify(0.5, 10.0) == "strict local minimum"
    assert classify(-0.5, 10.0) == "saddle"
    assert classify(1e-6, 10.0) == "degenerate"
    assert classify(-1e-6, 10.0) == "degenerate"


def _symmetric_pair(d: float = 3.0) -> Problem:
    """Two equal bases at ±d from p0: holding still at p0 is stationary by symmetry."""
    return Problem(
        domain=Domain((0.0, 20.0), (0.0, 20.0)),
        basis=RBFBasis(centres=[[10.0 - d, 10.0], [10.0 + d, 10.0]], sigma=2.0, K=1.0),
        A=-0.1 * np.eye(2),
        Q=np.eye(2),
        R=1.0,
        Sigma0=5.0,
        p0=[10.0, 10.0],
        tf=10.0,
        control_weight=1.0,
    )


def test_a_constructed_saddle_is_classified_and_escaped_to_a_lower_J():
    pr = _symmetric_pair()
    held = _answer(pr)
    so = check_second_order(pr, held)
    assert so.classification == "saddle" and so.firm
    assert so.lambda_min < 0 < so.lambda_max
    # the negative-curvature direction moves the robot along the line of the bases
    p = np.cumsum(so.direction, axis=0)
    assert np.abs(p[:, 0]).max() > 10 * np.abs(p[:, 1]).max()
    out = with_second_order(pr, held, kind="solver")
    assert out.success
    assert out.cost < held.cost * 0.9
    assert out.verification["second_order"]["classification"] != "saddle"
    labels = [o.get("label") for o in out.diagnostics["optima"]]
    assert "saddle (second order)" in labels
    saddle = next(o for o in out.diagnostics["optima"] if o.get("label"))
    assert saddle["cost"] == pytest.approx(held.cost)
    assert "escaped a saddle" in out.message
    # the lower answer is re-costed by the evaluator, independent of the discrete filter
    assert evaluate(pr, out.t, out.p, out.u).cost == pytest.approx(out.cost, rel=1e-6)


def test_a_patrol_and_an_unverified_answer_are_not_classified():
    pr = _symmetric_pair()
    held = _answer(pr)
    assert (
        with_second_order(pr, held, kind="baseline").verification["second_order"]["classification"]
        is None
    )
    unverified = Solution.from_evaluation(
        pr, "test", Status.NOT_VERIFIED, "cut", evaluate(pr, held.t, held.p, held.u),
        t=held.t, p=held.p, u=held.u, kind="first-order",
    )  # fmt: skip
    so = with_second_order(pr, unverified, kind="solver").verification["second_order"]
    assert so["classification"] is None and "first order" in so["reason"]


def test_an_active_speed_limit_is_projected_out():
    pr = _small(1, u_max=1.0)
    t = np.linspace(pr.t0, pr.tf, 101)
    u = np.tile([1.0, 0.0], (t.size, 1))  # at the limit everywhere: every node active
    p = pr.p0 + t[:, None] * u
    H = _Hessian.finite(pr, path_from_samples(t, p, u), 20)
    assert H.active == 21
    radial = np.zeros((21, 2))
    radial[:, 0] = 1.0  # the direction the limit forbids: it must not be moved
    y = H.Q.T @ np.linalg.qr(np.stack([H.whiten(radial)], axis=1))[0]
    assert np.linalg.norm(y) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("name", ["paper-a", "paper-b"])
def test_the_papers_answers_are_strict_minima_on_both_grids(name):
    import fieldwatch as fw

    sol = fw.solve(name)
    assert sol.success
    so = SecondOrder.from_dict(sol.verification["second_order"])
    assert so.classification == "strict local minimum"
    assert so.classification_coarse == so.classification  # Δt halved: the same
    assert so.firm and so.discretisation < 0.01 * so.lambda_min
    assert 0 < so.hessian_vector_products < 400


def test_the_cli_reports_the_classification(tmp_path, capsys):
    from fieldwatch.app.cli import main

    assert main(["solve", "paper-a", "--out", str(tmp_path / "run"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "second order: strict local minimum: λ_min/λ_max = " in out
    saved = json.loads((tmp_path / "run" / "solution.json").read_text())["verification"]
    so = saved["second_order"]
    assert so["classification"] == "strict local minimum"
    assert so["lambda_min"] > 0 and so["lambda_max"] >= so["lambda_min"]
    assert so["hessian_vector_products"] > 0
