"""Case C (tf = 200 s, K = 30) solved over the whole horizon by the direct method.

The heaviest test of the suite (about two minutes: the 20 s continuation
solve, the 200 s NLP, and the evaluator's re-costing of the answer). The
polish by the indirect method (another two minutes, and 113k BVP nodes) is
measured in ``benchmarks/``; here the direct answer is checked against
independent truth: the evaluator, the costs of simpler paths, and the
periodic loop that :mod:`fieldwatch.methods.periodic` finds on its own.
"""

from __future__ import annotations

import numpy as np
import pytest

from fieldwatch.methods.baselines import BASELINES
from fieldwatch.methods.direct import solve_direct
from fieldwatch.methods.patrols import run_baseline
from fieldwatch.model.judge import evaluate
from fieldwatch.model.trajectory import path_from_callables

pytestmark = pytest.mark.slow  # minutes: the 200 s solve and its baselines


@pytest.fixture(scope="module")
def sol_c(paper_c):
    return solve_direct(paper_c.problem, starts=["loop"])


def _mean_running_cost(problem, sol, a, b):
    ell = 0.5 * problem.control_weight * np.sum(sol.u**2, axis=1) + sol.trace_MSigma
    k = (sol.t >= a) & (sol.t <= b)
    return np.trapezoid(ell[k], sol.t[k]) / (sol.t[k][-1] - sol.t[k][0])


def test_paper_c_is_solved_and_verified(sol_c):
    sol = sol_c
    assert sol.success, sol.message
    v = sol.verification
    assert v["ipopt_status"] == "Solve_Succeeded"
    assert v["cost_relative_error"] <= 5e-7  # success needs 1e-6; measured: 1.7e-7
    assert v["min_eig_Sigma"] > 0
    assert v["u_tf_norm"] < 0.05 * v["max_speed"]  # measured 0.003 against 17.6
    assert v["hamiltonian_drift"] < 1e-2  # from the multipliers; measured 3e-4
    assert sol.t[0] == 0.0 and sol.t[-1] == 200.0


def test_paper_c_beats_staying_and_the_papers_loop(sol_c, paper_c):
    """Both re-costed here by the evaluator, like the answer."""
    pr = paper_c.problem
    t = np.linspace(pr.t0, pr.tf, 201)
    stay = evaluate(pr, t, np.tile(pr.p0, (t.size, 1)), rtol=1e-9).cost
    guess = paper_c.guess.p  # the paper's loop (30 + 10 cos t, 18 + 8 sin t), from p0
    loop = evaluate(
        pr, path_from_callables(guess, guess.velocity, pr.t0, pr.tf, knots=8001), rtol=1e-9
    ).cost
    assert sol_c.cost < 0.95 * loop  # measured: 109,076 against 121,474
    assert sol_c.cost < 0.95 * stay


def test_paper_c_flies_the_periodic_loop_of_least_average_cost(sol_c, paper_c, paper_c_orbit):
    """Mid-horizon the 200 s answer is the loop solve_periodic finds independently."""
    pr, sol, orbit = paper_c.problem, sol_c, paper_c_orbit
    assert orbit.success, orbit.message
    mid = (sol.t >= 50.0) & (sol.t <= 150.0)
    # a small fast loop inside the triangle of centres, never near one
    centres = pr.basis.centres
    dist = np.linalg.norm(sol.p[mid][:, None] - centres[None], axis=2)
    assert dist.min() > 7.0  # measured: 8.07
    assert np.max(np.linalg.norm(sol.p[mid] - centres.mean(axis=0), axis=1)) < 4.0
    # its period, from the upward crossings of x through its mean
    x = sol.p[mid, 0] - sol.p[mid, 0].mean()
    tm = sol.t[mid]
    up = tm[:-1][(x[:-1] < 0) & (x[1:] >= 0)]
    period = float(np.mean(np.diff(up)))
    assert period == pytest.approx(orbit.period, rel=0.05)  # measured 1.420 against 1.467
    # and its average cost per second is the loop's ρ
    rate = _mean_running_cost(pr, sol, 50.0, 150.0)
    assert rate == pytest.approx(orbit.average_cost, rel=1e-4)  # measured: 1e-6
    # the whole horizon costs ρ·200 plus what the start and the end add
    assert sol.cost == pytest.approx(200.0 * orbit.average_cost, rel=5e-3)


#: the baselines compared here: all but ``random-loops``, whose re-costing of the winning
#: fast loop by the evaluator alone takes over a minute on case C (its J, 114,257, is in
#: benchmarks/RESULTS.md, beside this answer's)
CHEAP_BASELINES = ("stay", "best-spot", "loop", "lawnmower", "greedy")


def test_paper_c_is_at_or_below_the_baselines(sol_c, paper_c):
    assert set(CHEAP_BASELINES) | {"random-loops"} == set(BASELINES)
    costs = {name: run_baseline(paper_c.problem, name).cost for name in CHEAP_BASELINES}
    assert sol_c.success, sol_c.message
    gaps = {name: cost - sol_c.cost for name, cost in costs.items()}
    assert all(gap > 0 for gap in gaps.values()), gaps
    # measured: best-spot comes closest, 116,945 against 109,076
    assert min(costs.values()) < 1.1 * sol_c.cost


def test_paper_c_is_below_the_random_loop_search(sol_c, paper_c):
    """The last baseline, apart: its search re-costs its winner over 200 s (at the
    benchmark's evaluator tolerance, 1e-9: about 40 s)."""
    search = run_baseline(paper_c.problem, "random-loops", rtol=1e-9)
    assert search.success, search.message
    # measured: 114,256.8, the best baseline on paper-c, 4.7 % above 109,075.8
    assert sol_c.cost < search.cost
