"""The random scenario generator (issue 14): deterministic, valid, varied, saved as TOML."""

from __future__ import annotations

import numpy as np
import pytest

from fieldwatch.app.random_scenarios import random_problem, random_scenario
from fieldwatch.app.scenario import parse_scenario, scenario_to_toml
from fieldwatch.errors import InputError
from fieldwatch.model.problem import Problem

SEEDS = range(100)
ARRAYS = ("A", "Q", "R", "Sigma0", "p0", "t0", "tf", "control_weight", "estimation_weight")


@pytest.fixture(scope="module")
def problems() -> list[Problem]:
    return [random_problem(s) for s in SEEDS]


def _same(a: Problem, b: Problem) -> bool:
    same = all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ARRAYS)
    same &= np.array_equal(a.basis.centres, b.basis.centres)
    same &= (a.basis.sigma, a.basis.K) == (b.basis.sigma, b.basis.K)
    same &= (a.domain.x, a.domain.y) == (b.domain.x, b.domain.y)
    flags = ("cost", "u_max", "stay_in_domain", "name")
    same &= all(getattr(a, k) == getattr(b, k) for k in flags)
    return bool(same)


def test_deterministic_per_seed(problems):
    for s in (0, 7, 42):
        assert _same(random_problem(s), problems[s])
    assert not _same(problems[0], problems[1])
    assert problems[3].name == "random-3"


def test_every_seed_builds_a_valid_problem(problems):
    for pr in problems:
        assert isinstance(pr, Problem)
        lo, hi = pr.domain.bounds[:, 0], pr.domain.bounds[:, 1]
        sides = hi - lo
        assert np.all((sides >= 20) & (sides <= 60))
        assert 2 <= pr.n <= 8
        assert np.all(pr.domain.contains(pr.basis.centres))
        assert 0.1 * sides.min() * 0.999 <= pr.basis.sigma <= 0.3 * sides.min() * 1.001
        assert 0.5 * 0.999 <= pr.basis.K <= 30 * 1.001
        assert 0.1 * 0.999 <= pr.R <= 100 * 1.001
        assert 5 <= pr.tf <= 60 and pr.t0 == 0
        for S in (pr.Q, pr.Sigma0):
            assert np.array_equal(S, S.T) and np.linalg.eigvalsh(S)[0] > 0
        assert np.ptp(np.diag(pr.Q)) > 0  # unequal diagonal


def test_A_stable_and_coupled(problems):
    for pr in problems:
        assert np.max(np.linalg.eigvals(pr.A).real) < -0.05
        rates = -np.diag(pr.A)
        assert np.all((rates >= 0.1 * 0.999) & (rates <= 1.5 * 1.001))
    coupled = [pr for pr in problems if np.any(pr.A - np.diag(np.diag(pr.A)))]
    assert len(coupled) >= 90


def test_mix_of_features(problems):
    terminal = sum(pr.cost == "terminal" for pr in problems)
    limited = sum(pr.u_max is not None for pr in problems)
    kept_in = sum(bool(pr.stay_in_domain) for pr in problems)
    assert 10 <= terminal <= 40
    assert 15 <= limited <= 50
    assert 5 <= kept_in <= 40
    assert len({pr.n for pr in problems}) == 7  # every size 2..8


def test_costs_of_order_1e2_to_1e4(problems):
    """The estimation weight makes the never-measured cost J0 ~ logU(300, 30000); staying
    at p0 (readings lower Σ) costs less."""
    from fieldwatch.methods.baselines import screen_costs

    far = 1e6  # no basis function reaches here: C = 0, no readings
    for pr in problems:
        J0, J_stay = (
            screen_costs(pr, lambda t, q=q: np.broadcast_to(q, (1, t.size, 2)), [0.0], 400)[0]
            for q in (np.array([far, far]), pr.p0)
        )
        assert 300 * 0.99 < J0 < 30000 * 1.01
        assert J_stay <= J0 * (1 + 1e-9)


def test_toml_round_trip(problems):
    for s in SEEDS:
        sc = random_scenario(s)
        back = parse_scenario(scenario_to_toml(sc), default_name="x")
        assert _same(back.problem, problems[s])
        assert back.description == sc.description


def test_bad_seed_refused():
    for seed in (-1, 1.5, True, "3"):
        with pytest.raises(InputError, match="seed"):
            random_problem(seed)


@pytest.mark.slow
def test_a_time_limit_that_cuts_the_default_solve_writes_a_trajectory_at_the_baselines(tmp_path):
    """A real cut, no fakes: random-10 (seven bases, a robot reaching 98 units/s) takes the
    default method about 60 s to its first-order answer on two cores (15 s now ends at
    another, costlier, first-order stationary point); 9 s stops it. The trajectory
    is still written, with the evaluator's J, at or below the J of every baseline patrol
    auto had time for (none starts after a quarter of the limit and a running one stops at
    half, so which ran depends on the machine's speed: the ones that ran are in the
    diagnostics, each re-costed here), and the status says it is not verified."""
    import json

    from fieldwatch.app.cli import main
    from fieldwatch.app.scenario import load_scenario
    from fieldwatch.methods.patrols import run_baseline
    from fieldwatch.methods.result import load_solution
    from fieldwatch.methods.verify import VERIFY_RTOL
    from fieldwatch.model.judge import evaluate

    scen = tmp_path / "random-10.toml"
    scen.write_text(scenario_to_toml(random_scenario(10)))
    out = tmp_path / "run"
    assert main(["solve", str(scen), "--time-limit", "9", "--quiet", "--out", str(out)]) == 1
    summary = json.loads((out / "solution.json").read_text())
    assert summary["success"] is False and summary["method"] == "auto"
    assert "not verified" in summary["message"]
    assert summary["status"] in (2, 3)  # not verified / stopped by the time limit
    assert (out / "trajectory.csv").is_file()
    problem = load_scenario(str(out / "scenario.toml")).problem
    sol = load_solution(out)
    J = evaluate(problem, sol.t, sol.p, sol.u, rtol=VERIFY_RTOL).cost
    assert J == pytest.approx(summary["cost"], rel=1e-7)
    ran = summary["diagnostics"]["baselines"]  # {name: J} of the patrols auto ran
    for name, cost in ran.items():
        assert J <= cost * (1 + 1e-9), (name, cost, J)
        assert run_baseline(problem, name, rtol=VERIFY_RTOL).cost == pytest.approx(cost, rel=1e-6)
