"""The Solution object: summary, save/load round trip, atomic run directories."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fieldwatch.app.csv_io import read_trajectory_csv
from fieldwatch.app.scenario import parse_scenario, scenario_to_dict, scenario_to_toml
from fieldwatch.errors import InputError
from fieldwatch.methods import Status
from fieldwatch.methods.result import ARRAY_NAMES, COST_KEYS, Solution, load_solution
from fieldwatch.model.judge import evaluate
from fieldwatch.model.trajectory import path_from_samples


def _solution(problem, *, costates=True, tag=0.0):
    t = np.linspace(problem.t0, problem.tf, 11)
    p = problem.p0 + np.outer(t - problem.t0, [1.0, 0.5 + tag])
    ev = evaluate(problem, path_from_samples(t, p))
    N, n = t.size, problem.n
    rng = np.random.default_rng(11)
    extra = {}
    if costates:
        L = rng.normal(size=(N, n, n))
        extra = dict(Lam=L + np.swapaxes(L, 1, 2), lam=rng.normal(size=(N, 2)), H=np.full(N, 1.25))
    return Solution.from_evaluation(
        problem,
        "test",
        Status.VERIFIED,
        "made by hand",
        ev,
        kind="pmp",
        verification={"u_tf": np.float64(0.5), "ok": np.bool_(True), "v": np.arange(3)},
        diagnostics={"tries": [{"nodes": np.int64(10)}], "drift": np.inf},
        wall_time=1.5,
        **extra,
    )


@pytest.fixture(scope="module")
def problem(paper_b):
    return paper_b.problem.replace(tf=1.0)


def test_summary_is_plain_json(problem):
    sol = _solution(problem)
    s = sol.summary()
    assert json.loads(json.dumps(s)) == s
    assert s["verification"] == {"u_tf": 0.5, "ok": True, "v": [0, 1, 2], "kind": "pmp"}
    assert s["diagnostics"] == {"tries": [{"nodes": 10}], "drift": "inf"}
    assert set(COST_KEYS) <= set(s)
    assert sol.parts()["cost"] == pytest.approx(
        sol.control_cost + sol.estimation_cost + sol.terminal_cost, rel=1e-15
    )


@pytest.mark.parametrize("costates", [True, False])
def test_save_load_round_trip(problem, paper_b, tmp_path, costates):
    sol = _solution(problem, costates=costates)
    toml = scenario_to_toml(paper_b)
    run = sol.save(tmp_path / "runs" / "b", scenario_toml=toml)
    assert run == (tmp_path / "runs" / "b").resolve()
    assert sorted(f.name for f in run.iterdir()) == [
        ".fieldwatch-run",
        "scenario.toml",
        "solution.json",
        "solution.npz",
        "trajectory.csv",
    ]
    back = load_solution(run)
    assert back.summary() == json.loads(json.dumps(sol.summary()))
    for name in ARRAY_NAMES:
        a, b = getattr(sol, name), getattr(back, name)
        if a is None:
            assert b is None, name
        else:
            np.testing.assert_array_equal(b, a, err_msg=name)
    t, p, u = read_trajectory_csv(run / "trajectory.csv")
    np.testing.assert_array_equal(t, sol.t)
    np.testing.assert_array_equal(p, sol.p)
    np.testing.assert_array_equal(u, sol.u)
    csv_trace = np.loadtxt(run / "trajectory.csv", delimiter=",", skiprows=1)[:, 5]
    np.testing.assert_array_equal(csv_trace, sol.trace_MSigma)
    saved = parse_scenario((run / "scenario.toml").read_text(encoding="utf-8"))
    assert scenario_to_dict(saved) == scenario_to_dict(paper_b)


def test_save_without_scenario_and_to_a_relative_path(problem, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run = _solution(problem).save("run1")
    assert run == tmp_path / "run1"
    assert not (run / "scenario.toml").exists()
    assert load_solution("run1").scenario == problem.name


def _leftovers(parent, keep=()):
    return sorted(f.name for f in parent.iterdir() if f.name not in keep)


@pytest.mark.parametrize("error", [KeyboardInterrupt, OSError("disk full")])
def test_interrupted_save_leaves_nothing_behind(problem, tmp_path, monkeypatch, error):
    def boom(*args, **kwargs):
        raise error

    monkeypatch.setattr(np, "savez_compressed", boom)
    parent = tmp_path / "runs"
    with pytest.raises(type(error) if isinstance(error, Exception) else error):
        _solution(problem).save(parent / "b", scenario_toml="name = 'x'\n")
    assert _leftovers(parent) == []


def test_interrupted_save_over_an_existing_run_keeps_the_old_one(problem, tmp_path, monkeypatch):
    parent = tmp_path / "runs"
    old = _solution(problem)
    old.save(parent / "b")

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(KeyboardInterrupt):
        _solution(problem, tag=1.0).save(parent / "b")
    assert _leftovers(parent) == ["b"]
    assert load_solution(parent / "b").cost == old.cost


def test_saving_over_an_existing_run_replaces_it(problem, tmp_path):
    parent = tmp_path / "runs"
    first = _solution(problem)
    run = first.save(parent / "b", scenario_toml="name = 'x'\n")
    (run / "stale.txt").write_text("from the first run", encoding="utf-8")
    second = _solution(problem, costates=False, tag=1.0)
    assert second.cost != first.cost
    second.save(parent / "b")
    assert _leftovers(parent) == ["b"]
    assert sorted(f.name for f in run.iterdir()) == [
        ".fieldwatch-run",
        "solution.json",
        "solution.npz",
        "trajectory.csv",
    ]
    back = load_solution(run)
    assert back.cost == second.cost and back.Lam is None
    np.testing.assert_array_equal(back.p, second.p)


def test_load_errors(problem, tmp_path):
    with pytest.raises(InputError, match=r"^run directory '.*nowhere': missing solution\.json"):
        load_solution(tmp_path / "nowhere")
    run = _solution(problem).save(tmp_path / "r")
    (run / "solution.npz").unlink()
    with pytest.raises(InputError, match=r"^run directory '.*r': missing solution\.npz"):
        load_solution(run)
    run = _solution(problem).save(tmp_path / "r")
    (run / "solution.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(InputError, match=r"^run directory '.*r': solution\.json is unreadable: "):
        load_solution(run)
    run = _solution(problem).save(tmp_path / "r")
    summary = json.loads((run / "solution.json").read_text(encoding="utf-8"))
    del summary["cost"]
    (run / "solution.json").write_text(json.dumps(summary), encoding="utf-8")
    with pytest.raises(InputError, match=r"^run directory '.*r': solution\.json lacks 'cost'"):
        load_solution(run)
    (run / "solution.npz").write_bytes(b"not a zip file")
    with pytest.raises(InputError, match=r"^run directory '.*r': solution\.npz is unreadable"):
        load_solution(run)
