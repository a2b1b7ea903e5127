"""Baseline patrols and `fieldwatch compare`.

Each baseline's trajectory must start at p0, span [t0, tf] and re-cost to the
reported J from its samples alone; the speed searches must really minimise;
and on the paper's cases A and B the indirect and direct solvers must do at least as well
as every baseline.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fieldwatch.app.cli import main
from fieldwatch.app.solve import solve_scenario as solve
from fieldwatch.errors import InputError
from fieldwatch.methods import Solution, Status
from fieldwatch.methods import baselines as bl
from fieldwatch.methods.patrols import run_baseline
from fieldwatch.model.judge import evaluate
from fieldwatch.model.trajectory import path_from_samples

#: tolerance of the re-costs in these tests (the baselines report the default, 1e-11)
CHECK_RTOL = 1e-9


@pytest.fixture(scope="module")
def runs(paper_a, paper_b):
    """Every baseline on paper-a and paper-b, run once."""
    return {
        sc.name: {name: run_baseline(sc.problem, name) for name in bl.BASELINES}
        for sc in (paper_a, paper_b)
    }


@pytest.fixture(scope="module")
def indirect(paper_a, paper_b):
    return {sc.name: solve(sc, method="indirect") for sc in (paper_a, paper_b)}


@pytest.fixture
def scenarios(paper_a, paper_b):
    return {sc.name: sc for sc in (paper_a, paper_b)}


CASES = [(case, name) for case in ("paper-a", "paper-b") for name in bl.BASELINES]


@pytest.mark.parametrize(("case", "name"), CASES)
def test_baseline_spans_the_horizon_from_p0(runs, scenarios, case, name):
    sol = runs[case][name]
    pr = scenarios[case].problem
    assert isinstance(sol, Solution)
    assert sol.method == name and sol.scenario == pr.name
    assert sol.success and sol.status == 0
    assert sol.Lam is None and sol.lam is None
    assert sol.t[0] == pr.t0 and sol.t[-1] == pr.tf
    assert np.all(np.diff(sol.t) > 0)
    np.testing.assert_allclose(sol.p[0], pr.p0, atol=1e-12)
    assert sol.p.shape == sol.u.shape == (sol.t.size, 2)
    assert sol.Sigma.shape == (sol.t.size, pr.n, pr.n)
    parts = sol.control_cost + sol.estimation_cost + sol.terminal_cost
    assert sol.cost == pytest.approx(parts, rel=1e-14)


@pytest.mark.parametrize(("case", "name"), CASES)
def test_evaluator_reproduces_the_cost_from_the_samples(runs, scenarios, case, name):
    sol = runs[case][name]
    ev = evaluate(scenarios[case].problem, path_from_samples(sol.t, sol.p, sol.u), rtol=CHECK_RTOL)
    assert ev.cost == pytest.approx(sol.cost, rel=1e-8)
    assert ev.control_cost == pytest.approx(sol.control_cost, rel=1e-8, abs=1e-9)


@pytest.mark.parametrize("case", ["paper-a", "paper-b"])
def test_indirect_solver_is_at_or_below_every_baseline(runs, indirect, case):
    sol = indirect[case]
    assert sol.success, sol.message
    worst_gap = {name: b.cost - sol.cost for name, b in runs[case].items()}
    assert all(gap >= -1e-9 * sol.cost for gap in worst_gap.values()), worst_gap
    # and the best baseline is not far off: the comparison is not vacuous
    assert min(worst_gap.values()) < 0.01 * sol.cost


@pytest.mark.parametrize("case", ["paper-a", "paper-b"])
def test_direct_solver_is_at_or_below_every_baseline(runs, scenarios, case):
    sol = solve(scenarios[case], method="direct")
    assert sol.success, sol.message
    gaps = {name: b.cost - sol.cost for name, b in runs[case].items()}
    assert all(gap >= -1e-9 * sol.cost for gap in gaps.values()), gaps


def _speed_cost(problem, loop, v):
    return evaluate(problem, bl.loop_path(problem, loop, v), rtol=CHECK_RTOL).cost


@pytest.mark.parametrize("name", ["loop", "lawnmower"])
def test_speed_search_minimises_over_neighbouring_speeds(runs, scenarios, name):
    pr = scenarios["paper-b"].problem
    sol = runs["paper-b"][name]
    v = sol.diagnostics["speed"]
    assert v > 0
    loop = bl.Loop(pr.p0, np.array(sol.diagnostics["vertices"]))
    here = _speed_cost(pr, loop, v)
    assert here == pytest.approx(sol.cost, rel=1e-8)
    for factor in (0.98, 1.02):
        assert here <= _speed_cost(pr, loop, factor * v)


def test_speed_zero_when_no_loop_beats_staying(runs, scenarios):
    # case A starts 32 units from the basis: at any constant speed a loop costs more
    pr = scenarios["paper-a"].problem
    sol = runs["paper-a"]["loop"]
    assert sol.diagnostics["speed"] == 0.0
    assert sol.cost == pytest.approx(runs["paper-a"]["stay"].cost, rel=1e-12)
    loop = bl.Loop(pr.p0, np.array(sol.diagnostics["vertices"]))
    assert sol.cost <= _speed_cost(pr, loop, 0.05)


def test_screening_filter_agrees_with_the_evaluator(paper_b):
    pr = paper_b.problem
    loop = bl.centre_loops(pr)[0]
    speeds = np.array([0.5, 3.0])
    N = bl.screen_steps(pr, 3.0 * pr.duration)
    screened = bl.screen_costs(pr, loop.positions(pr, speeds), 0.5 * speeds**2 * pr.duration, N)
    exact = [_speed_cost(pr, loop, v) for v in speeds]
    np.testing.assert_allclose(screened, exact, rtol=2e-5)


def test_screening_is_second_order(paper_a):
    pr = paper_a.problem
    pos = bl.flight_positions(pr, np.array([[20.0, 25.0]]), np.array([4.0]))
    energy = bl.flight_energy(np.hypot(20, 25), 4.0)
    exact = evaluate(pr, bl.flight_path(pr, [20.0, 25.0], 4.0), rtol=CHECK_RTOL).cost
    errors = [abs(bl.screen_costs(pr, pos, energy, N)[0] - exact) for N in (100, 200, 400)]
    slopes = np.diff(np.log(errors)) / np.log(2)
    assert np.all(slopes < -1.8), errors


def test_greedy_rule_is_the_priced_steepest_descent_of_the_rate(paper_b):
    pr = paper_b.problem
    tau = 0.7
    p, _ = bl.greedy_rollout(pr, np.array([tau]), 1000)
    h = pr.duration / 1000
    u0 = (p[0, 1] - p[0, 0]) / h

    def rate(q):  # tr(M Σ̇) at Σ0 with the robot at q
        C = pr.C(q)
        S = pr.Sigma0
        Sdot = pr.A @ S + S @ pr.A.T - np.outer(S @ C, S @ C) / pr.R + pr.Q
        return float(np.sum(pr.M * Sdot))

    e = 1e-5
    grad = np.array([(rate(pr.p0 + d) - rate(pr.p0 - d)) / (2 * e) for d in np.eye(2) * e])
    np.testing.assert_allclose(u0, -tau / pr.control_weight * grad, rtol=1e-6)
    assert rate(pr.p0 + 1e-3 * u0) < rate(pr.p0)


def test_random_loops_is_seeded(paper_a):
    pr = paper_a.problem
    kw = {"samples": 4, "rounds": 2, "rtol": 1e-6}
    a, b = bl.random_loops(pr, seed=3, **kw), bl.random_loops(pr, seed=3, **kw)
    c = bl.random_loops(pr, seed=4, **kw)
    assert a.diagnostics["vertices"] == b.diagnostics["vertices"] and a.cost == b.cost
    assert a.diagnostics["vertices"] != c.diagnostics["vertices"]
    assert a.diagnostics["loops_screened"] == 2 * 4 * 2


def test_shortest_tour_and_loop_geometry():
    square = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    order = bl.centre_tour(square, np.array([-1.0, -1.0]))
    assert order[0] == 0
    pts = square[list(order) + [order[0]]]
    assert np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)) == pytest.approx(4.0)
    loop = bl.Loop(np.array([-1.0, 0.0]), square[order])
    assert loop.approach == pytest.approx(1.0) and loop.perimeter == pytest.approx(4.0)
    p, unit = loop.at(np.array([0.5, 1.0 + 4.0 + 0.5]))
    np.testing.assert_allclose(p[0], [-0.5, 0.0])
    np.testing.assert_allclose(p[1], loop.at(np.array([1.5]))[0][0])
    np.testing.assert_allclose(np.linalg.norm(unit, axis=1), 1.0)
    np.testing.assert_allclose(loop.corners(6.0), [1.0, 2.0, 3.0, 4.0, 5.0])


def test_lawnmower_covers_the_domain_from_the_nearest_corner(paper_b):
    pr = paper_b.problem
    loop = bl.lawnmower_loop(pr)
    v = loop.vertices
    assert np.all(pr.domain.contains(v))
    ys = np.unique(v[:, 1])
    assert len(ys) == 3  # 35 high, lanes 2 sigma = 12 apart
    corners = v[[0, 1]]
    assert np.linalg.norm(v[0] - pr.p0) <= np.min(np.linalg.norm(corners - pr.p0, axis=1))
    with pytest.raises(InputError, match="spacing must be > 0"):
        bl.lawnmower_loop(pr, spacing=0.0)


def test_unknown_baseline_is_refused(paper_a):
    with pytest.raises(InputError, match="baseline must be one of"):
        run_baseline(paper_a.problem, "teleport")


# --------------------------------------------------------------------------- fieldwatch compare


def test_compare_json_has_a_row_per_method(capsys):
    code = main(["compare", "paper-a", "--methods", "stay", "best-spot", "--json", "--quiet"])
    out, err = capsys.readouterr()
    assert code == 0 and err == ""
    doc = json.loads(out)
    assert doc["scenario"] == "paper-a" and doc["best"] == "best-spot"
    rows = {r["method"]: r for r in doc["rows"]}
    assert list(rows) == ["stay", "best-spot"]
    for r in rows.values():
        assert r["kind"] == "baseline" and r["success"] is True
        parts = r["control_cost"] + r["estimation_cost"] + r["terminal_cost"]
        assert r["cost"] == pytest.approx(parts) and r["wall_time"] > 0
    assert rows["best-spot"]["relative"] == 1.0
    ratio = rows["stay"]["cost"] / rows["best-spot"]["cost"]
    assert rows["stay"]["relative"] == pytest.approx(ratio)


def test_compare_table_and_plot(capsys, tmp_path):
    png = tmp_path / "compare.png"
    code = main(["compare", "paper-a", "--methods", "stay", "--plot", str(png)])
    out, err = capsys.readouterr()
    assert code == 0
    assert "stay" in out and "best" in out and "2855.9696" in out
    assert "stay: J = 2855.9696" in err  # progress on stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_compare_records_failing_solvers_as_rows(monkeypatch, capsys):
    import fieldwatch.app.compare as compare_module
    import fieldwatch.app.solve as solving

    def fake_solve(scenario, *, method, **kw):
        if method == "raises":
            raise RuntimeError("integrator blew up")
        sol = bl.stay(scenario.problem, rtol=1e-6)
        return Solution(
            **{
                **sol.__dict__,
                "method": method,
                "success": False,
                "status": Status.NOT_VERIFIED,
                "message": "nope",
            }
        )

    monkeypatch.setattr(compare_module, "solver_methods", lambda: ("raises", "unverified"))
    monkeypatch.setattr(solving, "solve_scenario", fake_solve)
    code = main(["compare", "paper-a", "--methods", "stay", "raises", "unverified", "--json"])
    out, err = capsys.readouterr()
    assert code == 0
    rows = {r["method"]: r for r in json.loads(out)["rows"]}
    assert rows["stay"]["success"] and rows["stay"]["relative"] == 1.0
    assert rows["raises"] == {**rows["raises"], "kind": "solver", "success": False, "cost": None}
    assert "RuntimeError: integrator blew up" in rows["raises"]["message"]
    assert rows["unverified"]["success"] is False and rows["unverified"]["message"] == "nope"
    assert rows["unverified"]["relative"] is None
    assert "raises: failed: RuntimeError" in err


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["compare", "paper-a", "--methods", "teleport"], "unknown method 'teleport'"),
        (["compare", "paper-a", "--methods", "stay", "stay"], "stay named more than once"),
        (["compare", "no-such-scenario"], "no built-in scenario or file"),
        (["compare", "paper-a", "--methods", "stay", "--plot", "/no/such/dir/x.png"], "--plot"),
        # issue 30: Matplotlib's refusal of .txt had come after the work, as a traceback
        (["compare", "paper-a", "--methods", "stay", "--plot", "c.txt"],
         "--plot 'c.txt': the picture's name must end in one of"),
    ],
)
def test_compare_bad_input_exits_2(capsys, argv, match):
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert len(err.splitlines()) == 1 and match in err and "Traceback" not in err


def test_compare_usage_error_exits_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["compare", "paper-a", "--methods"])
    assert info.value.code == 2


def test_compare_passes_its_time_limit_to_every_solver_method(monkeypatch, capsys):
    import fieldwatch.app.compare as compare_module
    import fieldwatch.app.solve as solving

    seen = {}

    def fake_solve(scenario, *, method, time_limit=None, **kw):
        seen[method] = time_limit
        return bl.stay(scenario.problem, rtol=1e-6)

    monkeypatch.setattr(compare_module, "solver_methods", lambda: ("first", "second"))
    monkeypatch.setattr(solving, "solve_scenario", fake_solve)
    argv = ["compare", "paper-a", "--methods", "stay", "first", "second", "--json", "--quiet"]
    assert main([*argv, "--time-limit", "7.5"]) == 0
    assert seen == {"first": 7.5, "second": 7.5}
    assert main(argv) == 0
    assert seen == {"first": 900.0, "second": 900.0}  # the default, as for fieldwatch solve
    capsys.readouterr()


def test_compare_time_limit_stops_a_real_solver(capsys):
    # far too short for any IPOPT solve: the direct method reports that, as a failed row
    code = main(
        ["compare", "paper-a", "--methods", "stay", "direct", "--time-limit", "0.001", "--json"]
    )
    out, err = capsys.readouterr()
    assert code == 0
    rows = {r["method"]: r for r in json.loads(out)["rows"]}
    assert rows["stay"]["success"] is True
    assert rows["direct"]["success"] is False and rows["direct"]["cost"] is None
    assert "time limit reached before any full-horizon solve" in rows["direct"]["message"]
    assert rows["direct"]["wall_time"] < 30


@pytest.mark.parametrize("limit", ["0", "-1", "nan"])
def test_compare_refuses_a_time_limit_not_above_zero(capsys, limit):
    code = main(["compare", "paper-a", "--methods", "stay", "--time-limit", limit])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert "--time-limit must be a number > 0" in err and "Traceback" not in err
