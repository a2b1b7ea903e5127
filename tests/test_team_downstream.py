"""A team downstream of the solvers: the simulator, the estimator, readings files, baselines.

The model is docs/model.md, "A team of m robots": every robot reads, ``y = H(P) x + v``
with ``v ~ N(0, R)`` (R m×m), and the Kalman–Bucy filter's update has rank m. Theorem 1
is unchanged: the mean field error is ``tr(MΣ(t))`` with the team's Σ.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ndtri

from fieldwatch.app.cli import main
from fieldwatch.app.csv_io import read_readings_csv, write_readings_csv
from fieldwatch.errors import InputError
from fieldwatch.model.judge import evaluate
from fieldwatch.model.kalman import Readings, estimate, team_update
from fieldwatch.model.simulation import simulate, summary
from fieldwatch.model.trajectory import path_from_samples


def _z_family(n_times: int, alpha: float = 0.01) -> float:
    """Two-sided Bonferroni threshold: all n_times |z| below it with probability >= 1 − alpha
    (as tests/test_simulate.py's one-robot Theorem 1 test)."""
    return float(ndtri(1 - alpha / (2 * n_times)))


def _pair(paper_b, R=None):
    """paper-b with two robots, one near each centre; R correlated unless given."""
    pr = paper_b.problem
    R = [[pr.R, 0.7 * pr.R], [0.7 * pr.R, 2.0 * pr.R]] if R is None else R
    return pr.replace(p0=[[25.0, 25.0], [35.0, 25.0]], R=R)


def _patrols(problem, knots: int = 201):
    """Robot 1 shuttles along y = 25 round x = 22.5, robot 2 up and down x = 35."""
    t = np.linspace(problem.t0, problem.tf, knots)
    one = np.column_stack([22.5 + 2.5 * np.cos(t), np.full_like(t, 25.0)])
    two = np.column_stack([np.full_like(t, 35.0), 25.0 + 8.0 * np.sin(t)])
    return path_from_samples(t, np.stack([one, two], axis=1))


@pytest.fixture(scope="module")
def pair(paper_b):
    return _pair(paper_b)


@pytest.fixture(scope="module")
def patrols(pair):
    return _patrols(pair)


@pytest.fixture(scope="module")
def theorem1_pair(pair, patrols):
    """4000 seeded runs of two robots on paper-b (correlated noise), dt = 0.01 (about 2 s)."""
    return simulate(pair, patrols, runs=4000, seed=20140604, dt=0.01)


# --------------------------------------------------------------------------- Theorem 1, m = 2


def test_theorem1_with_two_robots(theorem1_pair, pair, patrols):
    sim = theorem1_pair
    assert sim.p.shape == (sim.t.size, 2, 2) and sim.y.shape == (sim.t.size - 1, 1, 2)
    z = (sim.mean_error - sim.predicted) / sim.standard_error
    assert np.max(np.abs(z)) < _z_family(z.size)
    integ = sim.integrated()
    assert abs(integ["measured"] - integ["predicted"]) < 3 * integ["standard_error"]
    assert summary(sim)["coverage"] > 0.6
    # the discrete filter's own tr(MP) is the team's Riccati solution to far below the noise
    assert np.max(np.abs(sim.filter_error - sim.predicted)) < 0.01 * np.min(sim.standard_error)
    # what is checked is the rank-2 term with its correlated noise: the same 3-standard-error
    # test rejects the predictions of robot 1 alone (5.8 SE off with this seed) and of the two
    # robots with independent noise (4.0 SE off)
    alone = pair.replace(p0=pair.P0[0], R=float(pair.R_matrix[0, 0]))
    path1 = path_from_samples(patrols.knots, patrols.p(patrols.knots)[:, 0])
    independent = pair.replace(R=np.diag(np.diag(pair.R_matrix)))
    for other, path in ((alone, path1), (independent, patrols)):
        ev = evaluate(other, path, t_eval=sim.t)
        pred = np.einsum("ij,kji->k", other.gram, ev.Sigma)
        wrong = sim.dt * (pred.sum() - 0.5 * (pred[0] + pred[-1]))
        assert abs(integ["measured"] - wrong) > 3 * integ["standard_error"]


def test_theorem1_check_fails_for_a_perturbed_team_gain(pair, patrols, theorem1_pair):
    """Same seed, the gain ×3: the measured error leaves the band (as for one robot)."""
    sim = simulate(pair, patrols, runs=4000, seed=20140604, dt=0.01, gain_scale=3.0)
    integ = sim.integrated()
    assert (integ["measured"] - integ["predicted"]) / integ["standard_error"] > 8
    zf = (sim.mean_error - sim.filter_error) / sim.standard_error  # its own P predicts it
    assert np.max(np.abs(zf)) < _z_family(zf.size)


def test_team_held_at_its_starts_on_team_3(team3):
    """team-3 (25 bases, 3 robots) held at p0, 300 runs at the default step (about 1 s)."""
    sim = simulate(team3, runs=300, seed=7)
    z = (sim.mean_error - sim.predicted) / sim.standard_error
    assert np.max(np.abs(z)) < _z_family(z.size)
    assert summary(sim)["discretisation_bias"] < 1e-4


@pytest.fixture(scope="module")
def team3():
    from fieldwatch.app.scenario import load_scenario

    return load_scenario("team-3").problem


# --------------------------------------------------------------------------- the rank-m update


def test_team_update_is_the_information_form_and_sequential_for_independent_noise():
    rng = np.random.default_rng(1)
    n, k = 4, 3
    A = rng.normal(size=(n, n))
    P = A @ A.T + np.eye(n)
    H = rng.normal(size=(k, n))
    B = rng.normal(size=(k, k))
    Rk = B @ B.T + 0.5 * np.eye(k)
    K, Pn = team_update(P, H, Rk)
    # information adds: P⁺⁻¹ = P⁻⁻¹ + Hᵀ R⁻¹ H
    info = np.linalg.inv(P) + H.T @ np.linalg.solve(Rk, H)
    np.testing.assert_allclose(Pn, np.linalg.inv(info), rtol=1e-10)
    np.testing.assert_allclose(K, Pn @ H.T @ np.linalg.inv(Rk), rtol=1e-9)
    # with a diagonal R: one reading after another gives the same
    D = np.diag(np.diag(Rk))
    _, Pj = team_update(P, H, D)
    Ps = P
    for i in range(k):
        _, Ps = team_update(Ps, H[i : i + 1], D[i : i + 1, i : i + 1])
    np.testing.assert_allclose(Pj, Ps, rtol=1e-10)


# --------------------------------------------------------------------------- the estimator


def test_estimator_on_a_csv_of_a_teams_simulated_readings(tmp_path, pair, patrols):
    sim = simulate(pair, patrols, runs=1, seed=3, dt=0.01, predict=False)
    f = tmp_path / "readings.csv"
    write_readings_csv(f, sim.sample(0))
    assert f.read_text().splitlines()[0] == "t,robot,x,y,reading"
    readings = read_readings_csv(f)
    assert readings.robots == 2 and len(readings) == 2 * (sim.t.size - 1)
    est = estimate(pair, readings)
    # the estimator is the simulator's filter: identical estimates on the grid
    xh, P = est.at(sim.t)
    np.testing.assert_allclose(xh, sim.xhat[:, 0], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(P, sim.P, rtol=1e-9)
    assert est.p.shape == (sim.t.size - 1, 2, 2) and est.K.shape == (sim.t.size - 1, 2, 2)
    np.testing.assert_allclose(est.p, sim.readings_p)


def test_a_file_without_a_robot_column_is_robot_1(tmp_path, paper_b):
    """On a team (independent noise): robot 1's readings alone are robot 1 as one robot."""
    team = _pair(paper_b, R=[10.0, 20.0])
    one = team.replace(p0=team.P0[0], R=10.0)
    sim = simulate(one, runs=1, seed=4, dt=0.05, predict=False)
    f = tmp_path / "readings.csv"
    write_readings_csv(f, sim.sample(0))
    assert f.read_text().splitlines()[0] == "t,x,y,reading"
    readings = read_readings_csv(f)
    assert readings.robot is None and readings.robots == 1
    a, b = estimate(team, readings), estimate(one, readings)
    np.testing.assert_allclose(a.xhat, b.xhat, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-12)
    assert np.all(np.isnan(a.p[:, 1])) and np.allclose(a.p[:, 0], readings.p)


def test_robots_reading_at_their_own_times(paper_b):
    """Independent noise: robot 2 reads half as often as robot 1; each averages over its own
    interval. Its readings update the estimate where it reads, and only there."""
    team = _pair(paper_b, R=[10.0, 20.0])
    t1 = 0.05 * (np.arange(200) + 0.5)
    t2 = t1[1::2]
    t = np.concatenate([t1, t2])
    robot = np.concatenate([np.ones(t1.size, int), np.full(t2.size, 2)])
    order = np.lexsort((robot, t))
    rng = np.random.default_rng(0)
    p = np.where((robot == 1)[:, None], [25.0, 25.0], [35.0, 25.0])
    readings = Readings(t=t[order], p=p[order], y=rng.normal(size=t.size), robot=robot[order])
    delta = readings.intervals(team.t0)
    np.testing.assert_allclose(delta[readings.robot == 1], 0.05)
    np.testing.assert_allclose(delta[readings.robot == 2], 0.1)
    est = estimate(team, readings)
    assert est.t.size == t1.size
    both = np.isin(est.t, t2)
    assert np.all(np.isfinite(est.intervals[both, 1])) and np.all(np.isnan(est.intervals[~both, 1]))
    assert np.all(est.K[~both][:, :, 1] == 0) and np.all(np.abs(est.K[both][:, :, 1]).max(1) > 0)
    # a correlated R needs every robot at every time
    with pytest.raises(InputError, match="every robot must read at every reading time") as info:
        estimate(_pair(paper_b), readings)
    assert info.value.param == "readings"


@pytest.mark.parametrize(
    ("rows", "match"),
    [
        ("0.1,1,25,25,1\n0.1,1,35,25,2\n", r"robot 1 has two readings at t = 0.1 \(lines 2, 3\)"),
        ("0.1,1,25,25,1\n0.1,0,35,25,2\n", "robot numbers 1, 2, ...; line 3 has 0"),
        ("0.1,1.5,25,25,1\n", "robot numbers 1, 2, ...; line 2 has 1.5"),
        ("0.2,1,25,25,1\n0.1,2,35,25,2\n", "times must be in time order; line 3 has t = 0.1"),
    ],
)
def test_bad_team_readings_files(tmp_path, rows, match):
    f = tmp_path / "r.csv"
    f.write_text("t,robot,x,y,reading\n" + rows)
    with pytest.raises(InputError, match=match) as info:
        read_readings_csv(f)
    assert info.value.param == "readings"


def test_readings_of_more_robots_than_the_scenario_has(paper_b, pair):
    r = Readings(t=[0.1, 0.1], p=[[25, 25], [35, 25]], y=[1.0, 2.0], robot=[1, 3])
    with pytest.raises(InputError, match="robot 3, but the scenario has 2 robots"):
        estimate(pair, r)
    with pytest.raises(InputError, match="robot 3, but the scenario has 1 robot$"):
        estimate(paper_b.problem, r)
    with pytest.raises(InputError, match="robot 2 has two readings") as info:
        Readings(t=[0.1, 0.1], p=[[25, 25], [35, 25]], y=[1.0, 2.0], robot=[2, 2])
    assert info.value.param == "readings.robot"


# --------------------------------------------------------------------------- the commands


def test_cli_simulate_and_estimate_a_team(tmp_path, capsys, team3):
    out = tmp_path / "sim"
    assert main(["simulate", "team-3", "--runs", "20", "--dt", "0.1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "team-3: 3 robots held at p0 = [[17.0, 2.0]" in text
    readings = read_readings_csv(out / "readings.csv")
    assert readings.robots == 3 and len(readings) == 3 * 200
    est_out = tmp_path / "est"
    argv = ["estimate", "team-3", "--readings", str(out / "readings.csv"), "--out", str(est_out)]
    assert main(argv) == 0
    assert "600 readings" in capsys.readouterr().out
    header = (est_out / "estimate.csv").read_text().splitlines()[0].split(",")
    assert header[:7] == ["t", "x1", "y1", "x2", "y2", "x3", "y3"]
    table = np.loadtxt(est_out / "estimate.csv", delimiter=",", skiprows=1)
    est = estimate(team3, readings)
    np.testing.assert_allclose(table[:, 7:-1], est.xhat, rtol=1e-12)
    assert (est_out / "field.png").stat().st_size > 0 and (out / "field.png").stat().st_size > 0


def test_simulate_refuses_a_path_of_another_team_size(pair, paper_b):
    one = path_from_samples([0.0, 10.0], [[25.0, 25.0], [25.0, 25.0]])
    with pytest.raises(InputError, match="must carry the problem's 2 robots; it carries 1"):
        simulate(pair, one, runs=2)
    with pytest.raises(InputError, match="must carry the problem's 1 robot; it carries 2"):
        simulate(paper_b.problem, _patrols(pair), runs=2)


# --------------------------------------------------------------------------- baselines


@pytest.fixture(scope="module")
def team_baselines(paper_b):
    """Every team baseline on paper-b with two robots, one near each centre (about 4 s)."""
    from fieldwatch.methods.baselines import TEAM_BASELINES
    from fieldwatch.methods.patrols import run_baseline

    pr = _pair(paper_b, R=10.0)
    return pr, {name: run_baseline(pr, name) for name in TEAM_BASELINES}


def test_team_baselines_patrol_each_robot_its_own_part(team_baselines):
    pr, sols = team_baselines
    assert set(sols) == {"stay", "best-spot", "loop", "lawnmower", "greedy"}
    for name, sol in sols.items():
        assert sol.success, (name, sol.message)
        assert sol.p.shape[1:] == (2, 2) and np.allclose(sol.p[0], pr.P0), name
        # the cost is the evaluator's, of the trajectory the samples define
        again = evaluate(pr, path_from_samples(sol.t, sol.p, sol.u))
        assert again.cost == pytest.approx(sol.cost, rel=1e-6), name
    stay = sols["stay"].cost
    for name in ("best-spot", "greedy"):
        assert sols[name].cost < stay - 100, name
    # robot 1 (nearer the centre at x = 20) keeps to it, robot 2 to the one at x = 40
    for name in ("best-spot", "greedy"):
        end = sols[name].p[-1]
        assert abs(end[0, 0] - 20) < 1 and abs(end[1, 0] - 40) < 1, (name, end)
    # each robot sweeps its own strip of the domain: y above and below 17.5
    lanes = [np.array(r["vertices"])[:, 1] for r in sols["lawnmower"].diagnostics["robots_loops"]]
    assert sorted((lane.min() >= 17.5, lane.max() <= 17.5) for lane in lanes) == [
        (False, True), (True, False)]  # fmt: skip


def test_team_greedy_rule_is_the_priced_steepest_descent_of_the_teams_rate(paper_b):
    from fieldwatch.methods.baselines import team_greedy_rollout

    pr = _pair(paper_b).replace(control_weight=[1.0, 3.0])
    tau = 0.7
    p, _ = team_greedy_rollout(pr, np.array([tau]), 1000)
    u0 = (p[0, 1] - p[0, 0]) / (pr.duration / 1000)

    def rate(P):  # tr(M Σ̇) at Σ0 with the robots at P (docs/model.md's team Riccati term)
        H, S = pr.H(P), pr.Sigma0
        Sdot = pr.A @ S + S @ pr.A.T - S @ H.T @ pr.R_inv @ H @ S + pr.Q
        return float(np.sum(pr.M * Sdot))

    e = 1e-5
    for j in range(2):
        grad = []
        for d in np.eye(2) * e:
            hi, lo = pr.P0.copy(), pr.P0.copy()
            hi[j] += d
            lo[j] -= d
            grad.append((rate(hi) - rate(lo)) / (2 * e))
        np.testing.assert_allclose(u0[j], -tau / pr.weights[j] * np.array(grad), rtol=1e-6)


def test_a_baseline_that_breaks_the_separation_says_so(team3):
    """team-3's robots start 3 apart at a depot and must keep 2 apart; the loops through
    their parts' centres bring two of them within 1.59 of each other near the depot: the
    baseline is costed, but it is not a success, and it says why (about 4 s)."""
    from fieldwatch.methods import Status
    from fieldwatch.methods.patrols import run_baseline
    from fieldwatch.model.team import pair_distances

    sol = run_baseline(team3, "loop")
    least = sol.verification["least_separation"]
    assert least < 2.0 and sol.status == Status.NOT_VERIFIED and not sol.success
    assert f"its robots come within {least:.4g} of each other" in sol.message
    assert "min_separation = 2" in sol.message
    assert np.min(pair_distances(sol.p)) >= least - 1e-9
    ok = run_baseline(team3, "stay")
    assert ok.success and ok.verification["least_separation"] == pytest.approx(3.0)


def test_random_loops_refuses_a_team(pair):
    from fieldwatch.methods.baselines import random_loops
    from fieldwatch.methods.patrols import run_baseline

    for call in (lambda: run_baseline(pair, "random-loops"), lambda: random_loops(pair)):
        with pytest.raises(InputError, match="'random-loops' plans for one robot only") as e:
            call()
        assert e.value.param == "p0"


def test_compare_lists_a_teams_baselines_against_its_optimum(paper_b):
    """paper-b's two robots over tf = 4 (about 8 s): the team baselines are rows, the
    gradient method's team optimum is the best, random-loops is a row with its refusal."""
    import dataclasses

    from fieldwatch.app.compare import compare, format_table

    scenario = dataclasses.replace(
        paper_b, problem=_pair(paper_b, R=10.0).replace(tf=4.0), guess=None, plot_times=()
    )
    rows = {r.method: r for r in compare(scenario, ["stay", "greedy", "random-loops", "gradient"])}
    assert rows["stay"].success and rows["greedy"].success and rows["gradient"].success
    assert rows["gradient"].relative == 1.0
    assert rows["greedy"].cost < rows["stay"].cost
    assert not rows["random-loops"].success
    assert "plans for one robot only" in rows["random-loops"].message
    assert "greedy" in format_table("paper-b", list(rows.values()))
