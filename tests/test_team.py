"""Teams of robots sharing one estimate (issue 16): model, evaluator, gradient method, files.

The model is ``docs/model.md``, "A team of m robots": ``H`` stacks the rows
``C(p_j)``, the Riccati term is ``Σ Hᵀ R⁻¹ H Σ`` (rank m), the control cost sums
each robot's with its weight.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import fieldwatch as fw
from fieldwatch.app.cli import main
from fieldwatch.app.csv_io import read_trajectory_csv
from fieldwatch.app.scenario import load_scenario, parse_scenario, scenario_to_toml
from fieldwatch.errors import InputError, ScenarioError
from fieldwatch.methods.gradient import _TeamObjective, solve_gradient
from fieldwatch.methods.gradient_cost import DiscreteCost, make_grid
from fieldwatch.methods.result import load_solution
from fieldwatch.methods.starts import team_library, team_parts
from fieldwatch.model.judge import evaluate
from fieldwatch.model.riccati_scalable import evaluate_scalable
from fieldwatch.model.team import least_separation
from fieldwatch.model.trajectory import path_from_samples

# --------------------------------------------------------------------------- one robot: unchanged

#: measured with the code before teams (commit b69d7aa) on the same inputs (tests below)
BEFORE = {
    "eval": (5617.958637593791, 82.62692488769146, 5535.331712706099, -0.01249698012007068),
    "scalable": 5617.9586375031695,
    "discrete": (5518.004101335317, 3.213041312923534, 0.013416587499248806),
    # the descent from one given start; its iterations stop at the first-order test's
    # bound, so other changes to the descent move J within that (measured: 4e-11)
    "gradient": (1670.383322761599, 1670.3854990068924, 20.493743602270317),
}


def _wavy(t):
    return np.c_[25 + 10 * np.sin(0.5 * t), 25 + 3 * np.sin(t)]


def test_one_robot_evaluators_give_the_numbers_of_before(paper_b):
    pr = paper_b.problem
    assert pr.m == 1 and pr.p0.shape == (2,)
    t = np.linspace(0, 10, 101)
    ev = evaluate(pr, t, _wavy(t), integrator="radau")  # the integrator of before
    got = (ev.cost, ev.control_cost, ev.estimation_cost, float(ev.Sigma[50, 0, 1]))
    np.testing.assert_allclose(got, BEFORE["eval"], rtol=1e-12, atol=0)
    # the default (the piecewise integrator since, for many knots): within its own accuracy
    ev = evaluate(pr, t, _wavy(t))
    got = (ev.cost, ev.control_cost, ev.estimation_cost, float(ev.Sigma[50, 0, 1]))
    np.testing.assert_allclose(got, BEFORE["eval"], rtol=1e-10, atol=0)
    assert evaluate_scalable(pr, t, _wavy(t)).cost == pytest.approx(BEFORE["scalable"], rel=1e-12)
    dc = DiscreteCost(pr, make_grid(100))
    J, g = dc.value_and_grad(np.c_[np.cos(dc.t), np.sin(2 * dc.t)])
    np.testing.assert_allclose((J, g[10, 0], g[57, 1]), BEFORE["discrete"], rtol=1e-12, atol=0)


def test_one_robot_gradient_method_gives_the_numbers_of_before(paper_b):
    """Bitwise equal at the teams' first commit (8398871); to the descent's tolerance since."""
    t = np.linspace(0, 3, 31)
    start = path_from_samples(t, np.c_[25 - 5 * np.sin(np.pi * t / 6), 25 + 0 * t])
    sol = solve_gradient(paper_b.problem.replace(tf=3.0), starts=[("given", start)])
    assert sol.success and sol.p.shape == (401, 2) and sol.u.shape == (401, 2)
    J, J_discrete, x_end = BEFORE["gradient"]
    assert sol.cost == pytest.approx(J, rel=1e-9)
    assert sol.verification["cost_solver"] == pytest.approx(J_discrete, rel=1e-9)
    assert float(sol.p[-1, 0]) == pytest.approx(x_end, abs=1e-3)


# --------------------------------------------------------------------------- the problem


def test_a_team_problem_and_its_per_robot_settings(paper_b):
    pr = paper_b.problem.replace(
        p0=[[25, 25], [35, 20]], R=[10, 20], control_weight=[1, 2], u_max=[3, 4],
        min_separation=2.0,
    )
    assert pr.m == 2 and pr.P0.shape == (2, 2)
    np.testing.assert_array_equal(pr.R_matrix, np.diag([10.0, 20.0]))
    np.testing.assert_array_equal(pr.weights, [1.0, 2.0])
    np.testing.assert_array_equal(pr.speed_limits, [3.0, 4.0])
    assert pr.H(pr.P0).shape == (2, pr.n) and pr.has_constraints
    full = paper_b.problem.replace(p0=[[25, 25], [35, 20]], R=[[10, 2], [2, 20]])
    np.testing.assert_allclose(full.R_inv @ full.R_matrix, np.eye(2), atol=1e-15)


@pytest.mark.parametrize(
    ("changes", "param", "match"),
    [
        ({"R": [1.0, 2.0, 3.0]}, "R", r"one per robot \(shape \(2,\)\)"),
        ({"R": [[1.0, 2.0], [2.0, 1.0]]}, "R", "positive definite"),
        ({"control_weight": [1.0, -1.0]}, "control_weight", "> 0 for every robot"),
        ({"u_max": [1.0]}, "u_max", r"one per robot, shape \(2,\)"),
        ({"min_separation": 20.0}, "min_separation", "robots 1 and 2 start 10 apart"),
        ({"p0": [[25, 25], [300, 25]]}, "p0", r"robot 2 starts at \[300\.0, 25\.0\]"),
        ({"p0": [[25, 25, 1], [30, 25, 1]]}, "p0", r"shape \(2,\) or \(m, 2\)"),
    ],
)
def test_bad_team_settings_name_the_key(paper_b, changes, param, match):
    base = {"p0": [[25, 25], [35, 25]]}
    with pytest.raises(InputError, match=match) as info:
        paper_b.problem.replace(**{**base, **changes})
    assert info.value.param == param


# --------------------------------------------------------------------------- the evaluator


def _team_path(t):
    return np.stack(
        [np.c_[25 + 5 * np.sin(t), 25 + 0 * t], np.c_[35 + 0 * t, 20 + 3 * np.sin(t)]], axis=1
    )


def test_rank_m_riccati_term_against_an_independent_integration(paper_b):
    """Both evaluators against DOP853 on the full matrix equation Σ̇ = AΣ + ΣAᵀ − ΣHᵀR⁻¹HΣ + Q."""
    t = np.linspace(0, 10, 201)
    P = _team_path(t)
    pr = paper_b.problem.replace(p0=P[0], R=[[10, 1], [1, 5]], control_weight=[1, 2])
    path = path_from_samples(t, P)
    R_inv = np.linalg.inv(pr.R_matrix)

    def rhs(tt, y):
        S = y[:4].reshape(2, 2)
        H = pr.basis.C(path.p(tt))
        dS = pr.A @ S + S @ pr.A.T - S @ H.T @ R_inv @ H @ S + pr.Q
        return np.r_[dS.ravel(), np.trace(pr.M @ S)]

    ref = solve_ivp(rhs, (0, 10), np.r_[pr.Sigma0.ravel(), 0], rtol=1e-12, atol=1e-12,
                    method="DOP853", max_step=0.05)
    ev = evaluate(pr, path)
    assert ev.estimation_cost == pytest.approx(ref.y[-1, -1], rel=1e-9)
    assert evaluate_scalable(pr, path).estimation_cost == pytest.approx(ref.y[-1, -1], rel=1e-9)
    energies = path.control_energies()
    assert ev.control_cost == pytest.approx(1 * energies[0] + 2 * energies[1], rel=1e-14)
    assert ev.p.shape == (201, 2, 2) and ev.u.shape == (201, 2, 2)


def test_two_robots_together_are_one_robot_with_half_the_noise(paper_b):
    """Readings add as information: two sensors of noise 2R at one point are one of noise R."""
    t = np.linspace(0, 10, 101)
    p = _wavy(t)
    one = evaluate(paper_b.problem.replace(R=5.0), t, p)
    pr2 = paper_b.problem.replace(p0=[p[0], p[0]], R=10.0)
    two = evaluate(pr2, t, np.stack([p, p], axis=1))
    assert two.estimation_cost == pytest.approx(one.estimation_cost, rel=1e-9)
    assert two.control_cost == pytest.approx(2 * one.control_cost, rel=1e-13)


def test_the_evaluator_refuses_a_path_with_the_wrong_number_of_robots(paper_b):
    pr = paper_b.problem.replace(p0=[[25, 25], [35, 25]])
    t = np.linspace(0, 10, 11)
    with pytest.raises(InputError, match="one path per robot") as info:
        evaluate(pr, t, np.tile(pr.P0[0], (11, 1)))
    assert info.value.param == "trajectory"


def test_team_costate_equation_of_docs_by_finite_differences():
    """docs/model.md: λ̇_j = −∂𝓗/∂p_j = 2 (∂C/∂p)(p_j) Σ Λ Σ Hᵀ R⁻¹ e_j, for a full R."""
    pr = load_scenario("team-3").problem.replace(R=[[10, 2, 1], [2, 8, 0.5], [1, 0.5, 12]])
    rng = np.random.default_rng(4)
    B, L = rng.normal(size=(2, pr.n, pr.n))
    Sigma, Lam = B @ B.T + np.eye(pr.n), L @ L.T
    P = pr.P0 + rng.uniform(0, 20, size=(3, 2))

    def hamiltonian(P):  # the part of 𝓗 = tr(Σ̇ Λ) + … that depends on the positions
        H = pr.H(P)
        return -np.trace(Sigma @ H.T @ pr.R_inv @ H @ Sigma @ Lam)

    H = pr.H(P)
    for j in range(3):
        lam_dot = 2 * pr.basis.dC_dp(P[j]) @ Sigma @ Lam @ Sigma @ H.T @ pr.R_inv[:, j]
        for c in range(2):
            e = np.zeros((3, 2))
            e[j, c] = 1e-6
            fd = (hamiltonian(P + e) - hamiltonian(P - e)) / 2e-6
            assert lam_dot[c] == pytest.approx(-fd, rel=1e-6)


# --------------------------------------------------------------------------- the discrete cost


def _fd_check(fun, x, rng, h=1e-6, directions=3):
    J, g = fun(x)
    for _ in range(directions):
        d = rng.normal(size=x.shape)
        fd = (fun(x + h * d)[0] - fun(x - h * d)[0]) / (2 * h)
        assert np.sum(g * d) == pytest.approx(fd, rel=2e-6, abs=1e-7 * abs(J))


def test_team_discrete_cost_gradient_by_finite_differences(paper_b):
    pr = paper_b.problem.replace(p0=[[25, 25], [35, 20]], R=[[10, 1], [1, 5]],
                                 control_weight=[1, 2])
    dc = DiscreteCost(pr, make_grid(60))
    t = dc.t
    u = np.stack([np.c_[5 * np.cos(t), 0 * t], np.c_[0 * t, 3 * np.cos(t)]], axis=1)
    _fd_check(dc.value_and_grad, u, np.random.default_rng(1))


def test_team_discrete_cost_converges_to_the_evaluator_at_second_order(paper_b):
    pr = paper_b.problem.replace(p0=[[25, 25], [35, 20]], R=[10, 5])
    errors = []
    for N in (100, 200, 400):
        dc = DiscreteCost(pr, make_grid(N))
        u = np.stack([np.c_[5 * np.cos(dc.t), 0 * dc.t], np.c_[0 * dc.t, 3 * np.cos(dc.t)]], 1)
        errors.append(abs(dc.value(u) - evaluate(pr, dc.t, dc.positions(u), u).cost))
    slopes = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(slopes > 1.8), slopes


def test_separation_penalty_gradient_by_finite_differences(paper_b):
    pr = paper_b.problem.replace(p0=[[25, 25], [28, 25]], min_separation=2.5)
    dc = DiscreteCost(pr, make_grid(40))
    obj = _TeamObjective(dc, pr)
    obj.weight = 1e3
    t = dc.t
    u = np.stack([np.c_[0 * t + 0.2, 0 * t], np.c_[-0.2 + 0 * t, 0 * t]], axis=1)  # they meet
    x = obj.from_u(u)
    assert obj.separation_excess(x) > 0.1
    _fd_check(obj.value_and_grad, x, np.random.default_rng(2))


# --------------------------------------------------------------------------- the gradient method


def test_team_starts_give_each_robot_its_own_part(paper_b):
    pr = paper_b.problem.replace(p0=[[12, 25], [48, 25]])
    for how in ("kmeans", "sectors"):
        parts = team_parts(pr, how)
        assert [q.tolist() for q, _ in parts] == [[[20.0, 25.0]], [[40.0, 25.0]]]
    dc = DiscreteCost(pr, make_grid(50))
    starts = team_library(pr, dc.t)
    assert all(u.shape == (51, 2, 2) for _, u in starts)
    flight = dict(starts)["team-kmeans-flight"]
    end = dc.positions(flight)[-1]
    np.testing.assert_allclose(end, [[20, 25], [40, 25]], atol=0.05)  # trapezoidal nodes


def test_mirror_symmetric_robots_give_a_mirror_symmetric_solution(paper_b):
    """paper-b is symmetric about x = 30; robots at (25, 25) and (35, 25) mirror each other."""
    pr = paper_b.problem.replace(tf=4.0, p0=[[25.0, 25.0], [35.0, 25.0]])
    sol = solve_gradient(pr)
    assert sol.success, sol.message
    mirror = sol.p[:, ::-1].copy()
    mirror[..., 0] = 60.0 - mirror[..., 0]
    # to the descent's tolerance (first order: ‖∇J_Δ‖ ≤ 1e-5 |J|); measured 1.8e-4
    assert np.max(np.abs(sol.p - mirror)) < 1e-4 * pr.domain.size
    assert np.max(np.abs(sol.p[:, 0, 0] - 25.0)) > 4.0  # they do move (towards the centres)
    assert sol.cost == pytest.approx(solve_gradient(pr, starts=[("mirror", _mirrored(sol))]).cost,
                                     rel=1e-8)


def _mirrored(sol):
    """The solution with the robots swapped and mirrored: the same cost on a symmetric field."""
    p, u = sol.p[:, ::-1].copy(), sol.u[:, ::-1].copy()
    p[..., 0], u[..., 0] = 60.0 - p[..., 0], -u[..., 0]
    return path_from_samples(sol.t, p, u)


def test_two_robots_on_paper_b_cost_less_than_one(paper_b):
    one = solve_gradient(paper_b.problem)
    two = solve_gradient(paper_b.problem.replace(p0=[[22.0, 24.0], [38.0, 24.0]]))
    assert one.success and two.success, (one.message, two.message)
    assert two.p.shape == (one.t.size, 2, 2)
    benefit = one.cost - two.cost
    assert benefit > 0.03 * one.cost  # measured: 5394.02 -> 5103.68 (5.4 %)
    # each robot settles near its own centre
    np.testing.assert_allclose(two.p[-1], [[20, 25], [40, 25]], atol=0.5)


def test_separation_holds_on_the_returned_path(paper_a):
    """Both robots want the one basis; 6 apart they cannot both sit on it."""
    pr = paper_a.problem.replace(tf=4.0, p0=[[14.0, 20.0], [26.0, 20.0]])
    free = solve_gradient(pr)
    assert least_separation(pr, free.t, free.p, free.u) < 4.0  # they come close without it
    held = solve_gradient(pr.replace(min_separation=6.0))
    assert held.success, held.message
    dmin = least_separation(pr, held.t, held.p, held.u)
    assert dmin >= 6.0 and held.verification["least_separation"] == pytest.approx(dmin)
    assert held.cost > free.cost


def test_per_robot_speed_limits_hold(paper_b):
    pr = paper_b.problem.replace(tf=3.0, p0=[[22.0, 24.0], [38.0, 24.0]], u_max=[1.0, 2.0])
    sol = solve_gradient(pr)
    assert sol.success, sol.message
    top = np.linalg.norm(sol.u, axis=-1).max(axis=0)
    assert top[0] <= 1.0 + 1e-9 and top[1] <= 2.0 + 1e-9
    assert top[1] > 1.0  # robot 2 uses more than robot 1's limit


def test_team_speed_limits_and_domain_together_are_exact(paper_b):
    """Robots near the walls, each with its own speed limit: polar steps clipped into the box."""
    pr = paper_b.problem.replace(tf=3.0, p0=[[12.0, 33.0], [48.0, 33.0]], stay_in_domain=True,
                                 u_max=[4.0, 6.0], min_separation=3.0)
    sol = solve_gradient(pr)
    assert sol.success, sol.message  # measured: 6.5 s, 5.7e-07 (was 60 s, not verified)
    top = np.linalg.norm(sol.u, axis=-1).max(axis=0)
    assert top[0] <= 4.0 * (1 + 1e-12) and top[1] <= 6.0 * (1 + 1e-12) and top[1] > 5.9
    assert sol.verification["hull_outside_domain"] == 0.0
    assert np.all(pr.domain.contains(sol.p.reshape(-1, 2)))


@pytest.mark.parametrize("method", ["periodic", "random-loops"])
def test_one_robot_methods_refuse_a_team(paper_b, method):
    pr = paper_b.problem.replace(p0=[[22.0, 24.0], [38.0, 24.0]])
    with pytest.raises(
        InputError, match="plans for one robot only. Methods that take it: auto, gradient, "
        "direct, indirect, stay, best-spot, loop, lawnmower, greedy$"
    ) as info:
        fw.methods.solve(pr, method)
    assert info.value.param == "p0"


# --------------------------------------------------------------------------- files

TEAM_TOML = """
[domain]
x = [0.0, 30.0]
y = [0.0, 20.0]
[basis]
centres = [[8.0, 10.0], [22.0, 10.0]]
sigma = 5.0
[dynamics]
A = -1.0
Q = 5.0
[sensor]
R = [10.0, 20.0]
[initial]
p0 = [[10.0, 5.0], [20.0, 5.0]]
Sigma0 = 3.0
[horizon]
tf = 2.0
[cost]
control_weight = [1.0, 2.0]
[constraints]
u_max = [5.0, 6.0]
min_separation = 1.5
"""


def test_scenario_with_a_team_reads_and_writes_back():
    sc = parse_scenario(TEAM_TOML)
    pr = sc.problem
    assert pr.m == 2 and pr.min_separation == 1.5
    np.testing.assert_array_equal(pr.speed_limits, [5.0, 6.0])
    again = parse_scenario(scenario_to_toml(sc)).problem
    for key in ("p0", "R", "control_weight", "u_max", "min_separation"):
        np.testing.assert_array_equal(getattr(again, key), getattr(pr, key))


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("R = [10.0, 20.0]", "R = [10.0, 20.0, 30.0]", "sensor.R"),
        ("control_weight = [1.0, 2.0]", "control_weight = [1.0, 0.0]", "cost.control_weight"),
        ("u_max = [5.0, 6.0]", "u_max = [5.0]", "constraints.u_max"),
        ("min_separation = 1.5", "min_separation = 15.0", "constraints.min_separation"),
        ("p0 = [[10.0, 5.0], [20.0, 5.0]]", "p0 = [[10.0, 5.0], [40.0, 5.0]]", "initial.p0"),
    ],
)
def test_bad_team_scenarios_name_the_key(old, new, key):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(TEAM_TOML.replace(old, new))
    assert info.value.param == key and str(info.value).startswith(f"<scenario>: {key} ")


def test_team_run_files_read_back(tmp_path):
    sc = parse_scenario(TEAM_TOML)
    sol = solve_gradient(sc.problem)
    run = sol.save(tmp_path / "run", scenario_to_toml(sc))
    header = (run / "trajectory.csv").read_text().splitlines()[0]
    assert header == "t,x1,y1,x2,y2,ux1,uy1,ux2,uy2,trace_MSigma"
    t, p, u = read_trajectory_csv(run / "trajectory.csv")
    np.testing.assert_array_equal(p, sol.p)
    np.testing.assert_array_equal(u, sol.u)
    assert load_solution(run).p.shape == sol.p.shape
    # the evaluator costs the CSV as solved
    assert evaluate(sc.problem, t, p, u).cost == pytest.approx(sol.cost, rel=1e-8)


def test_team_pictures_draw_one_colour_per_robot(tmp_path):
    from fieldwatch.app.plot import Run, animate
    from fieldwatch.app.plot.drawing import TEAM_COLOURS
    from fieldwatch.app.plot.maps import plot_uncertainty_panels

    sc = parse_scenario(TEAM_TOML)
    run = Run(sc, solve_gradient(sc.problem))
    times = [0.5, 2.0]
    fig = plot_uncertainty_panels(run, times)
    for ax, t in zip(fig.axes[:2], times, strict=True):
        robots = [ln for ln in ax.get_lines() if ln.get_gid() == "robot"]
        paths = [ln for ln in ax.get_lines() if ln.get_gid() == "trajectory"]
        assert [ln.get_markerfacecolor() for ln in robots] == list(TEAM_COLOURS[:2])
        assert [ln.get_color() for ln in paths] == list(TEAM_COLOURS[:2])
        np.testing.assert_allclose(
            [ln.get_xydata()[-1] for ln in robots], run.position(t)
        )
    gif = animate(run, tmp_path / "team.gif", frames=4)
    assert gif.stat().st_size > 10_000


def test_fieldwatch_solve_team_3_and_plot(tmp_path, capsys):
    """The built-in team-3 end to end (about 12 s; its timing is benchmarks/team.py's)."""
    pr = load_scenario("team-3").problem
    assert pr.m == 3 and pr.n == 25 and pr.tf == 20.0
    out = tmp_path / "team-3"
    code = main(["solve", "team-3", "--out", str(out), "--quiet", "--plot"])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "3 robots end at" in text and "first-order" in text
    sol = load_solution(out)
    assert sol.p.shape[1:] == (3, 2) and sol.success
    assert sol.verification["least_separation"] >= pr.min_separation
    for name in ("maps.png", "field.png", "diagnostics.png"):
        assert (out / name).stat().st_size > 10_000


# --------------------------------------------------------------------------- team-size


def test_fieldwatch_team_size(tmp_path, capsys, paper_b):
    from fieldwatch.app.scenario import Scenario

    f = tmp_path / "short-b.toml"
    f.write_text(scenario_to_toml(Scenario(problem=paper_b.problem.replace(tf=2.0))))
    out = tmp_path / "sizes"
    code = main(["team-size", str(f), "--max-robots", "3", "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert code == 0, text
    rows = list(csv_rows(out / "team_size.csv"))
    assert [int(r["robots"]) for r in rows] == [1, 2, 3]
    J = [float(r["cost"]) for r in rows]
    assert J[0] > J[1] > J[2]  # each robot added lowers J here
    for r in rows:
        parts = float(r["estimation_cost"]) + float(r["control_cost"]) + float(r["terminal_cost"])
        assert float(r["cost"]) == pytest.approx(parts, rel=1e-12)
    assert float(rows[2]["marginal_benefit"]) == pytest.approx(J[1] - J[2], rel=1e-12)
    assert "benefit of the last" in text and (out / "team_size.png").stat().st_size > 10_000


def csv_rows(path):
    import csv

    with open(path, newline="") as fh:
        yield from csv.DictReader(fh)


def test_team_size_refuses_what_it_cannot_vary(paper_b):
    from fieldwatch.app.scenario import Scenario
    from fieldwatch.app.team_size import team_size

    listed = Scenario(problem=paper_b.problem.replace(p0=[[22, 24], [38, 24]], R=[10, 20]))
    with pytest.raises(InputError, match="given per robot") as info:
        team_size(listed, 3)
    assert info.value.param == "R"
    with pytest.raises(InputError) as info:
        team_size(paper_b, 0)
    assert info.value.param == "max_robots"
    with pytest.raises(InputError, match="must be a solver; 'stay' is a baseline") as info:
        team_size(paper_b, 2, method="stay")  # every solver takes a team; a patrol is no solver
    assert info.value.param == "method"


def test_team_size_depot_starts_are_abreast_and_separated(paper_b):
    from fieldwatch.app.team_size import team_problem

    pr = team_problem(paper_b.problem.replace(p0=[49.0, 1.0]), 4, "depot")
    assert pr.m == 4 and np.all(pr.P0[:, 1] == 1.0) and pr.P0[:, 0].max() <= 50.0
    assert np.min(np.diff(pr.P0[:, 0])) == pytest.approx(0.01 * pr.domain.size)


def test_the_simulator_takes_a_team(tmp_path, capsys):
    """It used to refuse one; now it runs m robots (tests/test_team_downstream.py checks it)."""
    from fieldwatch.app.cli import main

    code = main(["simulate", "team-3", "--runs", "10", "--dt", "0.5", "--out", str(tmp_path)])
    assert code == 0 and "3 robots held at p0" in capsys.readouterr().out


def test_one_robot_methods_refuse_a_team_when_called_directly():
    """Outside the registry too: the periodic and baseline functions (the indirect and
    direct methods take teams)."""
    from fieldwatch.app.scenario import load_scenario
    from fieldwatch.errors import InputError
    from fieldwatch.methods.patrols import run_baseline
    from fieldwatch.methods.periodic import solve_periodic

    team = load_scenario("team-3").problem
    calls = (solve_periodic, lambda p: run_baseline(p, "random-loops"))  # the others take teams
    for call in calls:
        with pytest.raises(InputError, match="plans for one robot only") as info:
            call(team)
        assert info.value.param == "p0"
