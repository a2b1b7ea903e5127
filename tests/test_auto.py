"""``--method auto``: the gradient answer, the polish, and how they share the time limit.

The real two-stage solve of paper-a is tested in ``test_cli_solve.py``; here the
stages are replaced by fakes that record what they were given, except where
the real stages are cheap.
"""

from __future__ import annotations

import dataclasses
import time

import pytest

from fieldwatch.methods import Status, gradient, indirect
from fieldwatch.methods.auto import POLICY, STAGES, solve_auto


@pytest.fixture(scope="module")
def gradient_a(paper_a):
    return gradient.solve_gradient(paper_a.problem)


@pytest.fixture(autouse=True)
def no_baselines(request, monkeypatch):
    """The fakes below stand in for the gradient stage alone: no baseline patrols first."""
    if "real_baselines" not in request.keywords:
        monkeypatch.setattr("fieldwatch.methods.auto.POLICY", _policy(baseline_starts=()))


def _policy(**changes):
    """auto's thresholds with ``changes``: a test reaches a stage by its Policy."""
    return dataclasses.replace(POLICY, **changes)


def _fake_gradient(answer, seen, seconds):
    def fake(problem, **kwargs):
        seen["gradient"] = kwargs
        time.sleep(seconds)
        return answer

    return fake


def test_the_real_stages_give_a_pmp_verified_answer(paper_a, gradient_a):
    sol = solve_auto(paper_a.problem)
    assert sol.success, sol.message
    assert sol.diagnostics["path"] == "gradient -> indirect polish"
    assert "hamiltonian_relative_drift" in sol.verification  # the polish's verification
    assert sol.cost == pytest.approx(gradient_a.cost, rel=1e-7)  # the same stationary point
    assert sol.cost <= gradient_a.cost * (1 + 1e-6)
    names = [c["start"] for c in sol.diagnostics["candidates"]]
    assert names == [c["start"] for c in gradient_a.diagnostics["candidates"]]


def test_polish_gets_the_time_that_is_left(monkeypatch, paper_a, gradient_a):
    seen = {}
    monkeypatch.setattr(gradient, "solve_gradient", _fake_gradient(gradient_a, seen, 0.2))

    def fake_polish(problem, start, **kwargs):
        seen["polish"] = kwargs
        return start  # "verified, and costs no more"

    monkeypatch.setattr(indirect, "polish", fake_polish)
    sol = solve_auto(paper_a.problem, time_limit=10.0, gradient_options={"keep": 2})
    budget = seen["gradient"]["time_limit"]  # one budget, shared by both stages
    assert budget.limit == 10.0 and seen["gradient"]["keep"] == 2
    assert seen["polish"]["time_limit"] is budget
    assert 0.0 < budget.left() <= 10.0 - 0.2  # what the polish had left
    assert sol.diagnostics["path"] == "gradient -> indirect polish"


@pytest.mark.real_baselines
def test_the_baselines_are_stopped_at_half_the_time_limit(monkeypatch, paper_a, gradient_a):
    """No baseline starts after a quarter of the limit, and a running one stops at half:
    on a stiff problem one screening takes seconds (test_budget's stiff scenario)."""
    from fieldwatch.budget import OutOfTimeError
    from fieldwatch.methods import patrols

    seen = {}
    monkeypatch.setattr(gradient, "solve_gradient", _fake_gradient(gradient_a, seen, 0.0))
    given = []

    def stopped(problem, name, **options):
        given.append((name, options["deadline"]))
        time.sleep(0.3)  # past a quarter of the 1 s limit: the next baseline does not start
        raise OutOfTimeError("the baseline's screening stopped by the time limit")

    monkeypatch.setattr(patrols, "run_baseline", stopped)
    monkeypatch.setattr(indirect, "polish", lambda problem, start, **kwargs: start)
    solve_auto(paper_a.problem, time_limit=1.0)
    budget = seen["gradient"]["time_limit"]
    assert given == [("best-spot", pytest.approx(budget.start + 0.5))]
    assert seen["gradient"]["extra_starts"] == []  # a stopped baseline is no start


def test_no_polish_when_the_gradient_stage_used_all_the_time(monkeypatch, paper_a, gradient_a):
    monkeypatch.setattr(gradient, "solve_gradient", _fake_gradient(gradient_a, {}, 0.3))

    def no_polish(problem, start, **kwargs):
        raise AssertionError("the polish must not start after the time limit")

    monkeypatch.setattr(indirect, "polish", no_polish)
    sol = solve_auto(paper_a.problem, time_limit=0.25)
    assert sol.success  # the gradient answer, first-order verified, is still an answer
    assert sol.cost == gradient_a.cost
    assert sol.diagnostics["path"] == "gradient (time limit: no polish)"
    assert sol.diagnostics["polish"] is None
    assert "time limit of 0.25 s was used up" in sol.message


def test_a_polish_stopped_by_the_time_limit_says_so(monkeypatch, paper_a, gradient_a):
    monkeypatch.setattr(gradient, "solve_gradient", _fake_gradient(gradient_a, {}, 0.0))

    def stopped(problem, start, **kwargs):
        return dataclasses.replace(start, success=False, status=Status.TIME_LIMIT)

    monkeypatch.setattr(indirect, "polish", stopped)
    sol = solve_auto(paper_a.problem, time_limit=60.0)
    assert sol.success and sol.cost == gradient_a.cost  # the verified gradient answer
    assert sol.diagnostics["path"] == "gradient (polish rejected)"
    assert "the polish was stopped by the time limit of 60 s" in sol.message


def test_a_costlier_polish_is_not_taken(monkeypatch, paper_a, gradient_a):
    monkeypatch.setattr(gradient, "solve_gradient", _fake_gradient(gradient_a, {}, 0.0))

    def costlier(problem, start, **kwargs):
        return dataclasses.replace(start, cost=start.cost * 1.01)

    monkeypatch.setattr(indirect, "polish", costlier)
    sol = solve_auto(paper_a.problem)
    assert sol.cost == gradient_a.cost
    assert "costlier point" in sol.message


def test_large_and_constrained_problems_are_not_polished(monkeypatch, paper_a, gradient_a):
    monkeypatch.setattr(gradient, "solve_gradient", _fake_gradient(gradient_a, {}, 0.0))

    def no_polish(problem, start, **kwargs):
        raise AssertionError("no PMP polish here")

    monkeypatch.setattr(indirect, "polish", no_polish)
    sol = solve_auto(paper_a.problem.replace(u_max=100.0))
    assert sol.diagnostics["path"] == "gradient (constraints: no PMP polish)"
    assert "first-order verified" in sol.message
    sol = solve_auto(paper_a.problem, policy=_policy(baseline_starts=(), polish_max_n=0))
    assert sol.diagnostics["path"].startswith("gradient (n = 1 > 0")
    assert POLICY.polish_max_n >= 9  # the 3×3 grid is polished


@pytest.mark.real_baselines
def test_baselines_start_the_gradient_and_bound_the_answer(paper_b):
    from fieldwatch.methods.patrols import run_baseline

    sol = solve_auto(paper_b.problem)
    assert sol.success, sol.message
    names = {c["start"] for c in sol.diagnostics["candidates"]}
    assert {"baseline best-spot", "baseline greedy", "baseline random-loops"} <= names
    bounds = sol.diagnostics["baselines"]
    assert bounds["greedy"] == pytest.approx(run_baseline(paper_b.problem, "greedy").cost, rel=1e-6)
    assert sol.cost <= min(bounds.values())


@pytest.mark.real_baselines
def test_a_cheaper_baseline_is_returned_unverified(monkeypatch, paper_a, gradient_a):
    from fieldwatch.methods.patrols import run_baseline

    worse = dataclasses.replace(gradient_a, cost=gradient_a.cost * 1.05)
    monkeypatch.setattr(gradient, "solve_gradient", _fake_gradient(worse, {}, 0.0))
    sol = solve_auto(paper_a.problem, policy=_policy(baseline_starts=("best-spot",)))
    assert not sol.success and "baseline 'best-spot'" in sol.message
    assert sol.cost == pytest.approx(run_baseline(paper_a.problem, "best-spot").cost, rel=1e-6)


def test_the_top_level_solve_takes_a_problem_a_scenario_or_a_name(paper_a, monkeypatch):
    import fieldwatch as fw
    from fieldwatch.errors import InputError

    seen = []

    def fake(scenario, **kwargs):
        seen.append((scenario.problem.name, kwargs["method"], kwargs.get("time_limit")))
        return "result"

    monkeypatch.setattr("fieldwatch.app.solve.solve_scenario", fake)
    assert fw.solve(paper_a.problem, time_limit=5) == "result"
    assert fw.solve(paper_a, method="gradient") == "result"
    assert fw.solve("paper-b") == "result"
    assert seen == [
        ("paper-a", "auto", 5),
        ("paper-a", "gradient", None),
        ("paper-b", "auto", None),
    ]
    monkeypatch.undo()
    with pytest.raises(InputError, match="method"):
        fw.solve(paper_a.problem, method="newton")


def test_a_long_horizon_gets_a_turnpike_start_and_no_polish(monkeypatch, paper_b, gradient_a):
    """Over 60 s on paper-b: the periodic stage runs (real, about 10 s); its answer is
    parking (docs/guide/periodic.md: parking near (40, 25) is paper-b's cheapest steady
    behaviour), and a parked robot is no turnpike start. With the polish limited to 50 s,
    solve_bvp's mesh is not asked to span the horizon."""
    policy = _policy(baseline_starts=(), polish_max_duration=50.0)
    seen = {}
    monkeypatch.setattr(gradient, "solve_gradient", _fake_gradient(gradient_a, seen, 0.0))

    def no_polish(problem, start, **kwargs):
        raise AssertionError("no PMP polish on a long horizon")

    monkeypatch.setattr(indirect, "polish", no_polish)
    pr = paper_b.problem.replace(tf=60.0)
    sol = solve_auto(pr, policy=policy)
    record = sol.diagnostics["turnpike"]
    assert record["success"], record["message"]
    assert record["parked"] and "parking" in record["message"], record
    assert not [s for s in seen["gradient"]["extra_starts"] if s[0].startswith("turnpike")]
    assert sol.diagnostics["path"].startswith("gradient (horizon 60 s > 50 s")
    assert "not polished" in sol.message
    ran = {s["stage"]: s for s in sol.diagnostics["stages"]}
    assert ran["periodic loop"]["ran"] and not ran["turnpike"]["ran"]
    assert ran["turnpike"]["why"] == "no verified loop"


def test_the_stages_say_which_ran_and_why_the_others_did_not(monkeypatch, paper_a, gradient_a):
    monkeypatch.setattr(gradient, "solve_gradient", _fake_gradient(gradient_a, {}, 0.0))
    monkeypatch.setattr(indirect, "polish", lambda problem, start, **kwargs: start)
    sol = solve_auto(paper_a.problem)  # no baselines (the fixture), a short horizon
    stages = sol.diagnostics["stages"]
    assert [s["stage"] for s in stages] == [s.name for s in STAGES]
    ran = {s["stage"]: s for s in stages}
    assert ran["baselines"]["ran"]  # it applies; the fixture's policy lists no patrol
    assert not ran["periodic loop"]["ran"] and "horizon under 60 s" in ran["periodic loop"]["why"]
    assert not ran["baseline bound"]["ran"] and ran["baseline bound"]["why"] == "no baseline ran"
    assert ran["gradient"]["ran"] and ran["polish"]["ran"]
    team = paper_a.problem.replace(p0=[[0.0, 0.0], [5.0, 5.0]])
    monkeypatch.setattr(gradient, "solve_gradient", _fake_gradient(gradient_a, {}, 0.0))
    sol = solve_auto(team)
    ran = {s["stage"]: s for s in sol.diagnostics["stages"]}
    assert "a team of 2 robots: it plans for one robot" == ran["baselines"]["why"]
