"""A site: geofence polygon, obstacles, clearance (model/site.py, the scenario keys)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from fieldwatch.app.cli import main
from fieldwatch.app.scenario import (
    LayoutWarning,
    load_scenario,
    parse_scenario,
    scenario_to_dict,
    scenario_to_toml,
)
from fieldwatch.errors import InputError
from fieldwatch.model.field import Domain, RBFBasis
from fieldwatch.model.judge import evaluate
from fieldwatch.model.site import KeepOut, Obstacle, SiteLayout, gram_on_region, keep_out, margins
from fieldwatch.model.trajectory import path_from_samples

SITE = """
name = "s"
[domain]
x = [0.0, 40.0]
y = [0.0, 30.0]
{polygon}
[basis]
centres = [[10.0, 10.0], [30.0, 20.0]]
sigma = 5.0
[dynamics]
A = -0.99
Q = 5.0
[sensor]
R = 10.0
[initial]
p0 = {p0}
Sigma0 = 3.0
[horizon]
tf = 5.0
[constraints]
stay_in_domain = true
clearance = {clearance}
{obstacles}
"""

BUILDING = '[[obstacles]]\npolygon = [[15.0, 5.0], [25.0, 5.0], [25.0, 15.0], [15.0, 15.0]]\n'


def site(polygon="", p0="[2.0, 2.0]", clearance=1.0, obstacles=BUILDING):
    return SITE.format(polygon=polygon, p0=p0, clearance=clearance, obstacles=obstacles)


# ------------------------------------------------------------------ rectangles unchanged


@pytest.mark.parametrize(
    "name, J",
    [("paper-a", 2999.8670798922676), ("paper-b", 5596.6093217145735)],  # measured before sites
)
def test_rectangle_scenarios_cost_as_before(name, J):
    pr = load_scenario(name).problem
    assert pr.layout is None
    np.testing.assert_array_equal(pr.gram, pr.basis.gram(pr.domain))  # the closed form itself
    t = np.linspace(pr.t0, pr.tf, 201)
    c = pr.basis.centres.mean(axis=0)
    p = pr.p0 + (c - pr.p0) * np.sin(t / pr.tf * np.pi)[:, None]
    u = (c - pr.p0) * (np.pi / pr.tf * np.cos(t / pr.tf * np.pi))[:, None]
    assert evaluate(pr, path_from_samples(t, p, u)).cost == pytest.approx(J, rel=1e-9)


# ------------------------------------------------------------------ M over a polygon


def test_gram_on_rectangle_matches_closed_form():
    basis = RBFBasis(centres=[[20.0, 25.0], [40.0, 25.0], [30.0, 10.0]], sigma=6.0, K=2.0)
    domain = Domain((10.0, 50.0), (0.0, 35.0))
    M = gram_on_region(basis.C, box(10, 0, 50, 35), max_side=6.0)
    exact = basis.gram(domain)
    assert np.max(np.abs(M - exact)) <= 1e-12 * np.max(np.abs(exact))


def test_gram_on_polygon_with_hole_matches_monte_carlo():
    """Monte Carlo (seeded, 400k points in the bounding box): every entry within 5 standard
    errors, and the error far below the hole's share of M (so the hole is really cut)."""
    basis = RBFBasis(centres=[[12.0, 12.0], [28.0, 18.0], [20.0, 26.0]], sigma=6.0)
    region = Polygon([(0, 0), (40, 0), (40, 20), (20, 32), (0, 32)],
                     holes=[[(14, 10), (26, 10), (26, 20), (14, 20)]])
    M = gram_on_region(basis.C, region, max_side=6.0)
    rng = np.random.default_rng(3)
    q = rng.uniform([0, 0], [40, 32], size=(400_000, 2))
    inside = shapely.contains_xy(region, q[:, 0], q[:, 1])
    Cq = basis.C(q) * inside[:, None]
    f = Cq[:, :, None] * Cq[:, None, :] * (40 * 32)
    mc, se = f.mean(axis=0), f.std(axis=0) / np.sqrt(len(q))
    assert np.all(np.abs(M - mc) <= 5 * se)
    hole = gram_on_region(basis.C, Polygon(region.interiors[0]), max_side=6.0)
    assert np.max(np.abs(M - mc)) < 0.05 * np.max(hole)


def test_problem_M_over_monitored_region():
    """An unmonitored building is cut out of Q; a monitored one is not."""
    cut = parse_scenario(site(obstacles=BUILDING + "monitored = false\n")).problem
    kept = parse_scenario(site()).problem
    np.testing.assert_array_equal(kept.gram, kept.basis.gram(kept.domain))
    hole = gram_on_region(cut.basis.C, box(15, 5, 25, 15), max_side=5.0)
    np.testing.assert_allclose(cut.gram, kept.gram - hole, rtol=1e-11, atol=1e-11)


# ------------------------------------------------------------------ signed distances


def test_margins_match_shapely_distances():
    layout = SiteLayout(
        polygon=[[0, 0], [40, 0], [40, 20], [20, 30], [0, 30]],
        obstacles=(Obstacle(vertices=[[10, 5], [20, 5], [20, 8], [13, 8], [13, 15], [10, 15]]),
                   Obstacle(circle=[30, 10, 3.0])),
        clearance=0.5,
    )
    domain = Domain((0, 40), (0, 30))
    ko = keep_out(layout, domain, stay_in_domain=True)
    assert isinstance(ko, KeepOut) and ko.count == 3  # L, the outside corner, the circle
    q = np.random.default_rng(0).uniform([-2, -2], [42, 32], size=(2000, 2))
    got = margins(ko, q)
    polys = [g for g, _ in layout.keep_out(domain, True)]
    for k, g in enumerate(polys):
        d = shapely.distance(g.exterior, shapely.points(q))
        signed = np.where(shapely.contains_xy(g, q[:, 0], q[:, 1]), -d, d)
        np.testing.assert_allclose(got[:, k], signed - ko.target[k], atol=1e-10)
    circle = np.linalg.norm(q - [30, 10], axis=1) - 3.0 - 0.5
    np.testing.assert_allclose(got[:, 2], circle, atol=1e-12)


# ------------------------------------------------------------------ scenario keys


def test_site_scenario_round_trips():
    sc = load_scenario("site")
    pr = sc.problem
    assert pr.layout.polygon.shape == (5, 2) and len(pr.layout.obstacles) == 3
    assert pr.layout.clearance == 1.0 and pr.has_constraints
    text = scenario_to_toml(sc)
    assert "[[obstacles]]" in text and "polygon = [[0.0, 0.0]" in text and "clearance" in text
    back = parse_scenario(text)
    assert scenario_to_dict(back) == scenario_to_dict(sc)
    np.testing.assert_array_equal(back.problem.M, pr.M)


@pytest.mark.parametrize(
    "text, match",
    [
        (site(polygon="polygon = [[0, 0], [40, 30], [40, 0], [0, 30]]"),
         "domain.polygon is not a simple polygon: Self-intersection"),
        (site(polygon="polygon = [[0, 0], [45, 0], [40, 30]]"),
         "domain.polygon must lie inside the rectangle"),
        (site(polygon="polygon = [[0, 0], [40, 0]]"),
         "domain.polygon must be a list of at least 3"),
        (site(p0="[38.0, 28.0]", polygon="polygon = [[0, 0], [40, 0], [0, 30]]"),
         "initial.p0 must lie inside the geofence"),
        (site(p0="[20.0, 10.0]"), "initial.p0 must not lie inside an obstacle"),
        (site(p0="[14.5, 10.0]"), "closer than the clearance 1"),
        (site(clearance=-1.0), "constraints.clearance must be >= 0"),
        (site(obstacles="[[obstacles]]\ncircle = [80.0, 80.0, 2.0]\n"),
         "obstacles[1] lies outside the domain"),
        (site(obstacles="[[obstacles]]\ncircle = [20.0, 20.0, 0.0]\n"),
         "obstacles[1].circle radius must be > 0"),
        (site(obstacles="[[obstacles]]\ncircle = [20.0, 20.0]\n"),
         "obstacles[1].circle must be [x, y, radius]"),
        (site(obstacles="[[obstacles]]\nmonitored = false\n"), "obstacles[1] needs exactly one"),
        (site(obstacles=BUILDING + "height = 3.0\n"), "obstacles[1].height is not a known key"),
        (site(obstacles=BUILDING + "monitored = 1\n"), "obstacles[1].monitored must be true"),
        (site(obstacles=BUILDING + "[[obstacles]]\npolygon = [[1, 1], [2, 2], [1, 2], [2, 1]]\n"),
         "obstacles[2].polygon is not a simple polygon"),
    ],
)
def test_bad_site_is_refused_naming_the_key(text, match):
    with pytest.raises(InputError, match=match.replace("[", r"\[").replace("]", r"\]")):
        parse_scenario(text)


def test_centre_inside_an_obstacle_is_allowed_with_a_warning():
    text = site(obstacles="[[obstacles]]\ncircle = [10.0, 10.0, 2.0]\n")
    with pytest.warns(LayoutWarning, match=r"basis centre 0 \[10.0, 10.0\] lies inside obstacles"):
        parse_scenario(text)


def test_cli_refuses_a_bad_site_with_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(site(p0="[20.0, 10.0]"))
    code = main(["show", str(bad)])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert len(err.splitlines()) == 1 and "initial.p0 must not lie inside an obstacle" in err


WALL = ('[[obstacles]]\npolygon = [[18.0, 0.0], [22.0, 0.0], [22.0, 13.0], [18.0, 13.0]]\n'
        '[[obstacles]]\npolygon = [[18.0, 17.0], [22.0, 17.0], [22.0, 30.0], [18.0, 30.0]]\n')


def test_a_clearance_wider_than_a_passage_warns_when_it_cuts_a_centre_off(tmp_path, capsys):
    """A wall with a 4 m gap between the start's side and centre 1: clearance 1 leaves a
    2 m passage (no warning); 2.5 closes it, which is allowed but said, in one line on the
    command line (exit 0)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", LayoutWarning)
        parse_scenario(site(obstacles=WALL, clearance=1.0))
    text = site(obstacles=WALL, clearance=2.5)
    with pytest.warns(LayoutWarning, match=r"constraints.clearance = 2.5 disconnects the start "
                      r"\[2.0, 2.0\] from basis centres \[1\]"):
        parse_scenario(text)
    path = tmp_path / "wall.toml"
    path.write_text(text)
    code = main(["show", str(path)])
    out, err = capsys.readouterr()
    assert code == 0 and "[[obstacles]]" in out
    assert err.splitlines() == [
        "fieldwatch: warning: constraints.clearance = 2.5 disconnects the start [2.0, 2.0] "
        "from basis centres [1]"
    ]
