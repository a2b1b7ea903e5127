"""``--method auto``: how the direct answer and the polish share the time limit and options.

The real two-stage solve of paper-a is tested in ``test_cli_solve.py``; here the
stages are replaced by fakes that record what they were given.
"""

from __future__ import annotations

import time

import pytest

from fieldwatch.solvers import direct, indirect
from fieldwatch.solvers.auto import solve_auto


@pytest.fixture(scope="module")
def direct_a(paper_a):
    return direct.solve_direct(paper_a.problem, starts=["line-0"])


def _fake_direct(answer, seen, seconds):
    def fake(problem, **kwargs):
        seen["direct"] = kwargs
        time.sleep(seconds)
        return answer

    return fake


def test_polish_gets_the_time_that_is_left(monkeypatch, paper_a, direct_a):
    seen = {}
    monkeypatch.setattr(direct, "solve_direct", _fake_direct(direct_a, seen, 0.2))

    def fake_polish(problem, start, **kwargs):
        seen["polish"] = kwargs
        return start  # "verified, and costs no more"

    monkeypatch.setattr(indirect, "polish", fake_polish)
    sol = solve_auto(paper_a.problem, time_limit=10.0, direct_options={"verbose": True})
    budget = seen["direct"]["time_limit"]  # one budget, shared by both stages
    assert budget.limit == 10.0 and seen["direct"]["verbose"] is True
    assert seen["polish"]["time_limit"] is budget
    assert 9.0 < budget.left() <= 10.0 - 0.2  # what the polish had left
    assert sol.diagnostics["path"] == "direct -> indirect polish"


def test_no_polish_when_the_direct_stage_used_all_the_time(monkeypatch, paper_a, direct_a):
    seen = {}
    monkeypatch.setattr(direct, "solve_direct", _fake_direct(direct_a, seen, 0.3))

    def no_polish(problem, start, **kwargs):
        raise AssertionError("the polish must not start after the time limit")

    monkeypatch.setattr(indirect, "polish", no_polish)
    sol = solve_auto(paper_a.problem, time_limit=0.25)
    assert sol.success  # the direct answer, verified, is still an answer
    assert sol.cost == direct_a.cost
    assert sol.diagnostics["path"] == "direct (time limit: no polish)"
    assert sol.diagnostics["polish"] is None
    assert "time limit of 0.25 s was used up" in sol.message


def test_a_polish_stopped_by_the_time_limit_says_so(monkeypatch, paper_a, direct_a):
    import dataclasses

    from fieldwatch.solvers.common import STATUS_TIME_LIMIT

    monkeypatch.setattr(direct, "solve_direct", _fake_direct(direct_a, {}, 0.0))

    def stopped(problem, start, **kwargs):
        return dataclasses.replace(start, success=False, status=STATUS_TIME_LIMIT)

    monkeypatch.setattr(indirect, "polish", stopped)
    sol = solve_auto(paper_a.problem, time_limit=60.0)
    assert sol.success and sol.cost == direct_a.cost  # the verified direct answer
    assert sol.diagnostics["path"] == "direct (polish rejected)"
    assert "the polish was stopped by the time limit of 60 s" in sol.message
