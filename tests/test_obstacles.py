"""Obstacles in the solvers (methods/obstacles.py, routes.py) and the whole-path check."""

from __future__ import annotations

import numpy as np
import pytest

from fieldwatch.app.scenario import parse_scenario
from fieldwatch.methods.obstacles import check_path, regions
from fieldwatch.model.site import margins
from fieldwatch.model.trajectory import path_from_samples

SMALL = """
name = "small-site"
[domain]
x = [0.0, 30.0]
y = [0.0, 20.0]
[basis]
centres = [[25.0, 10.0]]
sigma = 4.0
K = 3.0
[dynamics]
A = -0.5
Q = 1.0
[sensor]
R = 1.0
[initial]
p0 = {p0}
Sigma0 = 3.0
[horizon]
tf = 4.0
[constraints]
clearance = 1.0
{constraints}
[[obstacles]]
polygon = [[12.0, 6.0], [16.0, 6.0], [16.0, 14.0], [12.0, 14.0]]
[[obstacles]]
circle = [22.0, 3.0, 1.5]
"""


def small(p0="[3.0, 10.5]", constraints=""):
    return parse_scenario(SMALL.format(p0=p0, constraints=constraints)).problem


def least_distance_1ms(problem, sol) -> float:
    """The independent check: the spline resampled every 1 ms, shapely's distances."""
    path = path_from_samples(sol.t, sol.p, sol.u)
    t = np.arange(problem.t0, problem.tf + 5e-4, 1e-3)
    q = path.p(t).reshape(-1, 2)
    return min(float(np.min(ob.distance(q))) for ob in problem.layout.obstacles)


def test_jax_margins_and_gradient_match_numpy():
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    ko = regions(small())
    q = np.random.default_rng(1).uniform([0, 0], [30, 20], size=(64, 2))
    np.testing.assert_allclose(np.asarray(margins(ko, jnp.asarray(q), xp=jnp)), margins(ko, q),
                               atol=1e-12)
    f = jax.jit(jax.grad(lambda x: jnp.sum(margins(ko, x, xp=jnp, eps=1e-18))))
    g = np.asarray(f(jnp.asarray(q)))
    h = 1e-6
    for axis in (0, 1):
        e = np.zeros(2)
        e[axis] = h
        fd = (margins(ko, q + e).sum(axis=1) - margins(ko, q - e).sum(axis=1)) / (2 * h)
        np.testing.assert_allclose(g[:, axis], fd, atol=1e-6)


def test_check_path_sees_between_the_nodes():
    """Two nodes either side of the building, 0.4 s apart: each node keeps the clearance,
    the segment between goes through; the hull check and the 1 ms resampling both fail it.
    A path round the building passes."""
    pr = small()
    t = np.array([0.0, 2.0, 2.4, 4.0])
    p = np.array([[3.0, 10.5], [10.5, 10.0], [17.5, 10.0], [24.0, 10.0]])
    u = np.array([[0.0, 0.0], [17.5, 0.0], [17.5, 0.0], [0.0, 0.0]])
    assert np.all(margins(regions(pr), p) >= 0)  # the nodes are clear
    figures, failures = {}, []
    check_path(pr, t, p, u, figures, failures)
    assert figures["hull_clearance_excess"] == -1.0  # the hull meets the building
    assert figures["least_clearance"] < -1.0  # 2 m inside it, on the resampling
    assert figures["clearance_resolution"] <= 1e-3
    assert len(failures) == 1 and "nearer than the clearance 1" in failures[0]
    round_p = np.array([[3.0, 10.5], [10.0, 16.0], [18.0, 16.0], [24.0, 10.0]])
    vel = np.gradient(round_p, t, axis=0)
    vel[[0, -1]] = 0.0
    figures, failures = {}, []
    check_path(pr, t, round_p, vel, figures, failures)
    assert failures == [] and figures["hull_clearance_excess"] >= 0


def test_gradient_keeps_the_clearance_where_the_free_optimum_crosses():
    """The free optimum flies through the building; with it, the answer goes round, keeps
    the clearance on a 1 ms resampling, is first-order verified and costs more."""
    from fieldwatch.methods.gradient import solve_gradient

    pr = small()
    free = solve_gradient(pr.replace(layout=None), keep=1, tol=1e-3)
    assert least_distance_1ms(pr, free) < 0  # inside the building
    sol = solve_gradient(pr, keep=1, tol=1e-3)
    assert sol.success, sol.message
    v = sol.verification
    assert v["hull_clearance_excess"] >= 0
    d = least_distance_1ms(pr, sol)
    assert 1.0 <= d < 1.1  # the constraint is active, and held
    assert sol.cost > free.cost


def test_geofence_polygon_is_held_with_stay_in_domain():
    """A notch cut out of the rectangle between p0 and the centre: the path stays in the
    polygon (hull check) and the dense resampling keeps a margin inside it."""
    from fieldwatch.methods.gradient import solve_gradient

    text = SMALL.format(p0="[3.0, 3.0]", constraints="stay_in_domain = true").replace(
        '[domain]\nx = [0.0, 30.0]\ny = [0.0, 20.0]',
        '[domain]\nx = [0.0, 30.0]\ny = [0.0, 20.0]\n'
        'polygon = [[0, 0], [30, 0], [30, 20], [0, 20], [0, 12], [9, 12], [9, 8], [0, 8]]',
    )
    pr = parse_scenario(text).problem
    sol = solve_gradient(pr, keep=1, tol=1e-3)
    v = sol.verification
    assert sol.success, sol.message
    assert v["hulls_outside_fence"] == 0 and v["least_fence_margin"] >= 0


@pytest.mark.slow
def test_site_solves_by_default_clear_and_below_every_baseline():
    """`fieldwatch solve site` (auto): verified, the least clearance on a 1 ms resampling
    at least the clearance, and J below every site baseline's."""
    from fieldwatch.app.scenario import load_scenario
    from fieldwatch.methods.auto import solve_auto
    from fieldwatch.methods.patrols import run_baseline

    pr = load_scenario("site").problem
    sol = solve_auto(pr)
    assert sol.success, sol.message
    assert "not polished" in sol.message
    assert least_distance_1ms(pr, sol) >= pr.layout.clearance
    for name in ("stay", "best-spot", "loop", "lawnmower", "random-loops"):
        b = run_baseline(pr, name)
        assert b.success, b.message  # the site's baselines are clear
        assert sol.cost < b.cost, name


@pytest.mark.slow
def test_a_team_of_three_on_site_keeps_the_obstacles_and_its_separation():
    """Three robots on `site` (from three corners, at least 2 apart): the default solve's
    answer keeps every robot's 1 ms resampled path the clearance from every obstacle, and
    the robots the separation (model.team.least_separation on the spline)."""
    from fieldwatch.app.scenario import load_scenario
    from fieldwatch.methods.auto import solve_auto
    from fieldwatch.model.team import least_separation

    site = load_scenario("site").problem
    pr = site.replace(p0=[[4.0, 4.0], [76.0, 4.0], [4.0, 56.0]], min_separation=2.0)
    sol = solve_auto(pr, time_limit=240)
    assert sol.success, sol.message
    path = path_from_samples(sol.t, sol.p, sol.u)
    q = path.p(np.arange(pr.t0, pr.tf + 5e-4, 1e-3))  # (K, 3, 2)
    for j in range(pr.m):
        clear = min(float(np.min(ob.distance(q[:, j]))) for ob in pr.layout.obstacles)
        assert clear >= pr.layout.clearance, (j, clear)
    assert least_separation(pr, sol.t, sol.p, sol.u) >= 2.0


def _site_gids(ax) -> dict[str, int]:
    gids = [a.get_gid() for a in ax.get_children()]
    return {g: gids.count(g) for g in ("obstacle", "clearance", "geofence", "outside-fence")}


def test_every_map_and_animation_draws_the_geofence_and_the_obstacles(tmp_path, monkeypatch):
    """Maps, field panels, the diagnostics' path, the simulation and estimate pictures and
    every frame of an animation carry the two obstacles, their clearance, the fence and
    what it cuts off; a rectangle scenario's maps carry none of them."""
    from matplotlib import animation

    from fieldwatch.app.plot import (
        Run,
        animate,
        plot_diagnostics,
        plot_estimate,
        plot_field,
        plot_fields,
        plot_uncertainty_panels,
    )
    from fieldwatch.methods.patrols import run_baseline
    from fieldwatch.model.kalman import estimate
    from fieldwatch.model.simulation import simulate

    text = SMALL.format(p0="[3.0, 3.0]", constraints="stay_in_domain = true").replace(
        "y = [0.0, 20.0]\n", "y = [0.0, 20.0]\npolygon = [[0, 0], [30, 0], [30, 20], [8, 20]]\n"
    )
    sc = parse_scenario(text)
    pr = sc.problem
    run = Run(sc, run_baseline(pr, "stay"))
    want = {"obstacle": 2, "clearance": 2, "geofence": 1, "outside-fence": 1}
    sim = simulate(pr, run.path, runs=2, keep=1, seed=3, dt=0.05)
    figures = [
        plot_uncertainty_panels(run, [1.0, 4.0], nx=12),
        plot_field(run, [1.0, 4.0], nx=12),
        plot_fields(pr, sim, [1.0, 4.0], nx=12),
        plot_estimate(pr, estimate(pr, sim.sample(0)), [1.0, 4.0], nx=12),
    ]
    maps = [ax for fig in figures for ax in fig.axes
            if any(a.get_gid() == "centres" for a in ax.get_children())]
    assert len(maps) == 2 + 2 + 4 + 4
    for ax in maps:
        assert _site_gids(ax) == want
    diag = plot_diagnostics(run, detail=None)
    paths = [ax for ax in diag.axes if any(a.get_gid() == "path" for a in ax.get_children())]
    assert len(paths) == 1 and _site_gids(paths[0]) == want

    seen = []
    grab = animation.PillowWriter.grab_frame

    def spy(self, **kw):
        seen.append(_site_gids(self.fig.axes[0]))
        return grab(self, **kw)

    monkeypatch.setattr(animation.PillowWriter, "grab_frame", spy)
    animate(run, tmp_path / "site.gif", frames=3, nx=8, width=3.0, dpi=30)
    assert seen == [want] * 3

    from fieldwatch.app.scenario import load_scenario

    rect = load_scenario("paper-a")
    fig = plot_uncertainty_panels(Run(rect, run_baseline(rect.problem, "stay")), [1.0], nx=8)
    assert _site_gids(fig.axes[0]) == dict.fromkeys(want, 0)


def test_direct_method_keeps_the_clearance_along_the_spline():
    """IPOPT with d(p) ≥ clearance + margin at the Radau points: the returned spline's hulls
    keep the clearance, and so does a 1 ms resampling; the constraint is active (the free
    optimum flies through the building, test above)."""
    from fieldwatch.methods.direct import solve_direct

    pr = small()
    sol = solve_direct(pr)
    assert sol.success, sol.message
    assert sol.verification["hull_clearance_excess"] >= 0
    assert 1.0 <= least_distance_1ms(pr, sol) < 1.5


def test_solve_summary_names_the_least_clearance_and_the_fence_margin():
    from fieldwatch.app.cli.report import site_lines

    pr = small(p0="[3.0, 3.0]", constraints="stay_in_domain = true")
    t = np.array([0.0, 4.0])
    p = np.array([[3.0, 3.0], [3.0, 17.0]])
    u = np.array([[0.0, 0.0], [0.0, 0.0]])
    figures, failures = {}, []
    check_path(pr, t, p, u, figures, failures)
    assert failures == []
    lines = site_lines(figures)
    assert lines[0] == ("  nearest obstacle 9 away on a 0.001 s resampling (clearance 1; its "
                        "spline's hulls 9)")
    assert len(lines) == 1  # no geofence polygon: no fence line
    assert site_lines({}) == []
