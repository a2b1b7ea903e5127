"""fieldwatch export and import-bag: thinning, each format read back by a real third-party reader.

The run directories are built here from analytic paths (a Solution saved as ``solve``
saves it), so these tests solve nothing; the end-to-end test at the bottom solves a
small scenario with a fast method. Readers: pymavlink's MAVWPLoader (wpl), a JSON
Schema written from QGroundControl's plan-file documentation (qgc), PyYAML (nav2),
rosbags' reader (rosbag), the geojson package (GeoJSON validity).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np
import pytest

from fieldwatch.app.export import FORMATS, export_run
from fieldwatch.app.export.waypoints import leg_speeds, thin, waypoints
from fieldwatch.app.geo import Site
from fieldwatch.app.scenario import load_scenario, parse_scenario, scenario_to_toml
from fieldwatch.errors import InputError
from fieldwatch.methods.contract import Status
from fieldwatch.methods.result import Solution

ORIGIN = (47.397742, 8.545594)  # PX4's default home

# --------------------------------------------------------------------------- thinning


def _lerp(tq, t, P):
    return np.column_stack([np.interp(tq, t, P[:, 0]), np.interp(tq, t, P[:, 1])])


def _point_segment(q, a, b):
    """Distances of points q (k, 2) to each segment [a_i, b_i] (s, 2): shape (k, s)."""
    d = b - a
    L2 = np.maximum(np.sum(d**2, axis=1), 1e-300)
    s = np.clip(np.einsum("ksd,sd->ks", q[:, None, :] - a[None], d) / L2, 0, 1)
    foot = a[None] + s[..., None] * d[None]
    return np.linalg.norm(q[:, None, :] - foot, axis=2)


def _brute(t, P, w, fine=8):
    """The flown legs against the dense plan, by brute force: (in time, in space)."""
    tq = np.concatenate(
        [np.linspace(t[i], t[i + 1], fine, endpoint=False) for i in range(t.size - 1)] + [t[-1:]]
    )
    sync = float(np.max(np.linalg.norm(_lerp(tq, t, P) - _lerp(tq, w.t, w.p), axis=1)))
    # Hausdorff, leg by leg: points of each leg to the dense polyline between its ends,
    # and points of that polyline to the leg
    space = 0.0
    for i, j in zip(w.index[:-1], w.index[1:], strict=True):
        piece = P[i : j + 1]
        a, b = piece[:-1], piece[1:]
        leg = np.linspace(P[i], P[j], 4 * (j - i) + 2)
        if a.shape[0]:
            space = max(space, float(np.max(np.min(_point_segment(leg, a, b), axis=1))))
        pts = np.concatenate([np.linspace(a[k], b[k], fine) for k in range(a.shape[0])] + [piece])
        space = max(space, float(np.max(_point_segment(pts, P[i : i + 1], P[j : j + 1]))))
    return sync, space


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("tol", [0.05, 0.5])
def test_thinning_within_tolerance_by_brute_force(seed, tol):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 20, 600))
    t = np.unique(np.concatenate([[0.0], t, [20.0]]))
    a, f, ph = rng.uniform(1, 6, (3, 2)), rng.uniform(0.1, 1.2, (3, 2)), rng.uniform(0, 6, (3, 2))
    P = np.stack(
        [sum(a[k, d] * np.sin(f[k, d] * t + ph[k, d]) for k in range(3)) for d in range(2)], axis=1
    )
    P[300:360] = P[300]  # parked for a while
    w = waypoints(t, P, tol)
    sync, space = _brute(t, P, w)
    assert sync <= tol + 1e-12 and space <= tol + 1e-12
    # what it reports is what brute force measures (the fine sampling includes the samples)
    assert w.sync_deviation == pytest.approx(sync, rel=1e-9, abs=1e-12)
    assert w.deviation == pytest.approx(space, rel=1e-6, abs=1e-9)
    assert w.deviation <= w.sync_deviation + 1e-12
    assert 2 < w.count < t.size / 2  # it thinned
    assert w.index[0] == 0 and w.index[-1] == t.size - 1
    np.testing.assert_array_equal(w.p, P[w.index])


def test_thinning_a_circle_needs_the_fewest_chords():
    r, tol = 10.0, 0.1
    t = np.linspace(0, 2 * np.pi, 40001)
    P = r * np.column_stack([np.cos(t), np.sin(t)])
    w = waypoints(t, P, tol)
    # chords of sagitta T: each spans 2 arccos(1 - T/r)
    fewest = math.ceil(2 * np.pi / (2 * math.acos(1 - tol / r)))
    assert fewest <= w.count - 1 <= fewest + 1
    assert w.deviation == pytest.approx(tol, rel=2e-3)


def test_thinning_lines_and_parking():
    t = np.linspace(0, 4, 401)
    line = np.column_stack([3 * t, -t])  # constant speed: two waypoints
    idx, dev = thin(t, line, 1e-6)
    assert idx.tolist() == [0, 400] and dev < 1e-12
    parked = np.tile([[2.0, 5.0]], (401, 1))
    assert thin(t, parked, 1e-3)[0].tolist() == [0, 400]
    # a dash then parked: a straight path in space, but a waypoint where it stops
    dash = np.column_stack([np.minimum(t, 1.0) * 10, 0 * t])
    idx, dev = thin(t, dash, 0.01)
    assert idx.tolist() == [0, 100, 400] and dev < 1e-12


def _fly(t, p, speed, hold):
    """Arrival times of a robot holding, then flying each leg at its speed."""
    L = np.linalg.norm(np.diff(p, axis=0), axis=1)
    arrival = [t[0]]
    for k in range(L.size):
        arrival.append(arrival[-1] + hold[k] + (L[k] / speed[k] if L[k] else 0.0))
    return np.array(arrival)


def test_leg_speeds_reach_each_waypoint_within_the_stated_error():
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.05, 3.0, 200))
    p = np.cumsum(rng.normal(0, 1, (200, 2)) * rng.uniform(0, 3, (200, 1)), axis=0)
    p[50] = p[49]  # a zero-length leg: a hold
    speed, hold, arrival = leg_speeds(t, p, speed_step=0.01, max_error=0.01)
    flown = _fly(t, p, np.where(speed > 0, speed, 1.0), hold)
    np.testing.assert_allclose(flown, arrival, rtol=0, atol=1e-9)
    assert np.max(np.abs(flown - t)) <= 0.01 + 1e-9
    assert abs(flown[-1] - t[-1]) < 1e-9  # the last leg exact: a lap ends on time
    q = speed[:-1] / 0.01
    assert np.allclose(q, np.round(q), atol=1e-6)  # multiples of the step
    assert np.all(hold >= 0) and hold[49] > 0


def test_bad_tolerance():
    t = np.linspace(0, 1, 5)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="tolerance must be a positive number"):
            thin(t, np.zeros((5, 2)), bad)


# --------------------------------------------------------------------------- run dirs


def _scenario(name, site=True, **replace):
    sc = load_scenario(name)
    if site:
        sc = dataclasses.replace(sc, site=Site(*ORIGIN, altitude=488.0))
    if replace:
        sc = dataclasses.replace(sc, **replace)
    return parse_scenario(scenario_to_toml(sc), default_name=name)


def _save(tmp_path, scenario, t, p, u, diagnostics=None, name="run"):
    n = scenario.problem.n
    N = t.size
    sol = Solution(
        scenario=scenario.name,
        method="test",
        success=False,
        status=Status.NOT_VERIFIED,
        message="an analytic path for the export tests",
        t=t,
        p=p,
        u=u,
        Sigma=np.broadcast_to(np.eye(n), (N, n, n)).copy(),
        trace_MSigma=np.zeros(N),
        cost=1.0,
        control_cost=0.5,
        estimation_cost=0.5,
        terminal_cost=0.0,
        diagnostics=diagnostics or {},
    )
    return sol.save(tmp_path / name, scenario_toml=scenario_to_toml(scenario))


def _figure_eight(t, centre, a, b, w):
    p = np.column_stack([centre[0] + a * np.sin(w * t), centre[1] + b * np.sin(2 * w * t)])
    u = np.column_stack([a * w * np.cos(w * t), 2 * b * w * np.cos(2 * w * t)])
    return p, u


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Run directories: a finite horizon (paper-b), a periodic lap (paper-c-periodic), a
    team (team-3), a scenario without a site, and the built-in site (polygon, obstacles)."""
    tmp = tmp_path_factory.mktemp("runs")
    out = {}
    t = np.linspace(0, 10, 801)
    p, u = _figure_eight(t, (30, 20), 12, 8, 0.6)
    out["finite"] = _save(tmp, _scenario("paper-b"), t, p, u, name="finite")
    T = 1.8714194757387976
    tl = np.linspace(0, T, 400)
    p, u = _figure_eight(tl, (30, 17), 9, 6, 2 * np.pi / T)
    diag = {"periodic": {"period": T, "average_cost": 544.2}, "period_bounds": [0.5, 10.0]}
    out["periodic"] = _save(tmp, _scenario("paper-c-periodic"), tl, p, u, diag, name="periodic")
    team = _scenario("team-3")
    tt = np.linspace(team.problem.t0, team.problem.tf, 301)
    ps, us = zip(
        *[_figure_eight(tt, c, 5, 3, 0.4 + 0.1 * j) for j, c in enumerate(team.problem.p0)],
        strict=True,
    )
    out["team"] = _save(tmp, team, tt, np.stack(ps, axis=1), np.stack(us, axis=1), name="team")
    p, u = _figure_eight(t, (30, 20), 12, 8, 0.6)
    out["nosite"] = _save(tmp, _scenario("paper-b", site=False), t, p, u, name="nosite")
    site = _scenario("site")
    ts = np.linspace(0, 30, 301)
    ps = np.column_stack([4 + 2 * ts, 4 + 0.5 * ts])
    us = np.tile([2.0, 0.5], (ts.size, 1))
    out["site"] = _save(tmp, site, ts, ps, us, name="site")
    return out


# --------------------------------------------------------------------------- qgc, wpl

# QGroundControl's plan file format, as its developer guide documents it
# (docs/en/qgc-dev-guide/file_formats/plan.md: "Plan File Format"): the top-level keys,
# the mission object's required values, SimpleItem's fields, the geoFence's polygons
# and circles, the rallyPoints object (version 2: [lat, lon, alt] points, which the
# current guide says are "still loaded").
_LAT_LON = {
    "type": "array",
    "minItems": 2,
    "maxItems": 2,
    "prefixItems": [
        {"type": "number", "minimum": -90, "maximum": 90},
        {"type": "number", "minimum": -180, "maximum": 180},
    ],
}
QGC_PLAN_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "type": "object",
    "required": ["fileType", "version", "groundStation", "mission", "geoFence", "rallyPoints"],
    "properties": {
        "fileType": {"const": "Plan"},
        "version": {"const": 1},
        "groundStation": {"type": "string"},
        "mission": {
            "type": "object",
            "required": [
                "version",
                "firmwareType",
                "globalPlanAltitudeMode",
                "vehicleType",
                "cruiseSpeed",
                "hoverSpeed",
                "items",
                "plannedHomePosition",
            ],
            "properties": {
                "version": {"const": 2},
                "firmwareType": {"type": "integer", "minimum": 0},
                "vehicleType": {"type": "integer", "minimum": 0},
                "globalPlanAltitudeMode": {"type": "integer", "minimum": 0},
                "cruiseSpeed": {"type": "number", "exclusiveMinimum": 0},
                "hoverSpeed": {"type": "number", "exclusiveMinimum": 0},
                "plannedHomePosition": {
                    "type": "array",
                    "minItems": 3,
                    "maxItems": 3,
                    "items": {"type": "number"},
                },
                "items": {"type": "array", "minItems": 1, "items": {"$ref": "#/$defs/simple"}},
            },
        },
        "geoFence": {
            "type": "object",
            "required": ["version", "circles", "polygons"],
            "properties": {
                "version": {"const": 2},
                "circles": {"type": "array", "items": {"$ref": "#/$defs/circle"}},
                "polygons": {"type": "array", "items": {"$ref": "#/$defs/polygon"}},
            },
        },
        "rallyPoints": {
            "type": "object",
            "required": ["version", "points"],
            "properties": {
                "version": {"const": 2},
                "points": {
                    "type": "array",
                    "items": {
                        "type": "array",
                        "minItems": 3,
                        "maxItems": 3,
                        "items": {"type": "number"},
                    },
                },
            },
        },
    },
    "$defs": {
        "simple": {
            "type": "object",
            "required": ["type", "autoContinue", "command", "doJumpId", "frame", "params"],
            "properties": {
                "type": {"const": "SimpleItem"},
                "autoContinue": {"type": "boolean"},
                "command": {"type": "integer", "minimum": 0},
                "doJumpId": {"type": "integer", "minimum": 1},
                "frame": {"type": "integer", "minimum": 0},
                "params": {
                    "type": "array",
                    "minItems": 7,
                    "maxItems": 7,
                    "items": {"type": ["number", "null"]},
                },
                "Altitude": {"type": "number"},
                "AltitudeMode": {"type": "integer"},
                "AMSLAltAboveTerrain": {"type": ["number", "null"]},
            },
        },
        "polygon": {
            "type": "object",
            "required": ["inclusion", "polygon", "version"],
            "properties": {
                "inclusion": {"type": "boolean"},
                "polygon": {"type": "array", "minItems": 3, "items": _LAT_LON},
                "version": {"type": "integer"},
            },
        },
        "circle": {
            "type": "object",
            "required": ["circle", "inclusion", "version"],
            "properties": {
                "circle": {
                    "type": "object",
                    "required": ["center", "radius"],
                    "properties": {
                        "center": _LAT_LON,
                        "radius": {"type": "number", "exclusiveMinimum": 0},
                    },
                },
                "inclusion": {"type": "boolean"},
                "version": {"type": "integer"},
            },
        },
    },
}


def _walk(items):
    """Fly a mission: (command, params, x, y) items from index 1 (a WPL's home is 0) with
    DO_JUMP's repeat counts as ArduPilot and PX4 run them. Returns the waypoints visited
    and the speed set when each was reached."""
    visits, speeds, speed = [], [], None
    left = {}
    k = 0
    while k < len(items):
        cmd, params, x, y = items[k]
        if cmd == 16:
            visits.append((x, y))
            speeds.append(speed)
        elif cmd == 178:
            speed = params[1]
        elif cmd == 177:
            left.setdefault(k, int(params[1]))
            if left[k] > 0:
                left[k] -= 1
                k = int(params[0]) - 1  # to the item numbered params[0] (from 1)
                continue
        k += 1
    return np.array(visits), speeds


def _expected_visits(plan, robot=0):
    w = plan.robots[robot]
    lat, lon = plan.to_wgs84(w.p)
    ll = np.column_stack([lat, lon])
    laps = plan.laps if plan.periodic else 1
    return np.vstack([ll[:1]] + [ll[1:]] * laps), w


def _check_walk(items, plan, robot=0):
    visits, speeds = _walk(items)
    expected, w = _expected_visits(plan, robot)
    assert visits.shape == expected.shape
    np.testing.assert_allclose(visits, expected, rtol=0, atol=1e-12)
    laps = plan.laps if plan.periodic else 1
    np.testing.assert_allclose(speeds[1:], np.tile(w.speed, laps), rtol=0, atol=1e-12)


def test_qgc_plan_validates_and_flies_the_waypoints(runs, tmp_path):
    import jsonschema

    out = tmp_path / "finite.plan"
    ex = export_run(runs["finite"], "qgc", out)
    doc = json.loads(out.read_text())
    jsonschema.validate(doc, QGC_PLAN_SCHEMA)
    items = doc["mission"]["items"]
    assert [it["doJumpId"] for it in items] == list(range(1, len(items) + 1))
    assert {it["command"] for it in items} == {16, 178}
    _check_walk([(it["command"], it["params"], *it["params"][4:6]) for it in items], ex.plan)
    for it in items:
        if it["command"] == 16:
            assert it["frame"] == 3 and it["params"][6] == 10.0 and it["Altitude"] == 10.0
    # the geofence: paper-b's rectangle, clockwise, its corners back in the local frame
    (fence,) = doc["geoFence"]["polygons"]
    assert fence["inclusion"] is True
    ll = np.array(fence["polygon"])
    xy = Site(*ORIGIN, altitude=488.0).to_local(ll[:, 0], ll[:, 1])
    corners = {(10.0, 0.0), (50.0, 0.0), (50.0, 35.0), (10.0, 35.0)}
    assert {tuple(np.round(c, 6)) for c in xy} == corners
    area = 0.5 * np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])
    assert area < 0  # clockwise, as the guide asks
    assert doc["mission"]["plannedHomePosition"][2] == 488.0
    assert len(doc["rallyPoints"]["points"]) == 1
    # the schema is not vacuous
    broken = dict(doc)
    del broken["geoFence"]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(broken, QGC_PLAN_SCHEMA)


def test_qgc_geofence_is_the_domain_polygon_with_obstacles(runs, tmp_path):
    import jsonschema

    out = tmp_path / "site.plan"
    export_run(runs["site"], "qgc", out, origin=ORIGIN)
    doc = json.loads(out.read_text())
    jsonschema.validate(doc, QGC_PLAN_SCHEMA)
    fence = doc["geoFence"]
    inclusion = [p for p in fence["polygons"] if p["inclusion"]]
    assert len(inclusion) == 1 and len(inclusion[0]["polygon"]) == 5  # the pentagon
    ll = np.array(inclusion[0]["polygon"])
    xy = Site(*ORIGIN, altitude=488.0).to_local(ll[:, 0], ll[:, 1])
    pentagon = {(0.0, 0.0), (80.0, 0.0), (80.0, 35.0), (45.0, 60.0), (0.0, 60.0)}
    assert {tuple(np.round(c, 6) + 0.0) for c in xy} == pentagon
    layout = load_scenario("site").problem.layout
    polygons = sum(ob.circle is None for ob in layout.obstacles)
    circles = sum(ob.circle is not None for ob in layout.obstacles)
    assert len(fence["polygons"]) == 1 + polygons and len(fence["circles"]) == circles
    assert all(not c["inclusion"] for c in fence["circles"])


def test_wpl_loads_in_pymavlink_with_the_same_count_and_coordinates(runs, tmp_path):
    from pymavlink import mavwp

    out = tmp_path / "finite.waypoints"
    ex = export_run(runs["finite"], "wpl", out)
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(out))
    lines = out.read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    assert n == loader.count() == len(lines) - 1
    items = [loader.wp(k) for k in range(loader.count())]
    assert [it.seq for it in items] == list(range(n))
    nav = [it for it in items[1:] if it.command == 16]
    w = ex.plan.robots[0]
    assert len(nav) == w.count
    lat, lon = ex.plan.to_wgs84(w.p)
    np.testing.assert_allclose([it.x for it in nav], lat, rtol=0, atol=1e-13)
    np.testing.assert_allclose([it.y for it in nav], lon, rtol=0, atol=1e-13)
    back = Site(*ORIGIN, altitude=488.0).to_local([it.x for it in nav], [it.y for it in nav])
    np.testing.assert_allclose(back, w.p, rtol=0, atol=1e-6)  # metres
    assert items[0].frame == 0 and items[0].z == 488.0  # home, above sea level
    walk = [(it.command, [it.param1, it.param2], it.x, it.y) for it in items[1:]]
    _check_walk(walk, ex.plan)


def test_periodic_is_one_lap_and_a_repeat_count(runs, tmp_path):
    """paper-c-periodic's lap: written once, DO_JUMP (qgc, wpl), number_of_loops (nav2)."""
    import jsonschema
    import yaml
    from pymavlink import mavwp

    T = 1.8714194757387976
    laps = math.ceil(10.0 / T)  # the scenario's horizon, tf = period_max = 10
    ex = export_run(runs["periodic"], "qgc", tmp_path / "p.plan", origin=ORIGIN)
    plan = ex.plan
    assert plan.period == T and plan.laps == laps == 6
    doc = json.loads((tmp_path / "p.plan").read_text())
    jsonschema.validate(doc, QGC_PLAN_SCHEMA)
    items = doc["mission"]["items"]
    jumps = [it for it in items if it["command"] == 177]
    assert len(jumps) == 1 and jumps[0] is items[-1]
    assert jumps[0]["params"][:2] == [2, laps - 1]
    w = plan.robots[0]
    assert sum(it["command"] == 16 for it in items) == w.count  # one lap
    np.testing.assert_allclose(w.p[-1], w.p[0], atol=1e-9)  # the lap closes
    _check_walk([(it["command"], it["params"], *it["params"][4:6]) for it in items], plan)

    export_run(runs["periodic"], "wpl", tmp_path / "p.waypoints", origin=ORIGIN)
    loader = mavwp.MAVWPLoader()
    loader.load(str(tmp_path / "p.waypoints"))
    last = loader.wp(loader.count() - 1)
    assert (last.command, last.param1, last.param2) == (177, 2, laps - 1)
    walk = [
        (it.command, [it.param1, it.param2], it.x, it.y)
        for it in (loader.wp(k) for k in range(1, loader.count()))
    ]
    _check_walk(walk, plan)

    export_run(runs["periodic"], "nav2", tmp_path / "p.yaml")
    goal = yaml.safe_load((tmp_path / "p.yaml").read_text())
    assert goal["number_of_loops"] == laps - 1 and goal["goal_index"] == 0
    xy = np.array([[q["pose"]["position"]["x"], q["pose"]["position"]["y"]] for q in goal["poses"]])
    np.testing.assert_allclose(xy, w.p[1:], rtol=0, atol=1e-12)  # the lap after its start
    # the flown lap's waypoint times, over every lap, stay within the stated error
    assert w.time_error <= 0.01 and abs(w.arrival[-1] - T) < 1e-9


# --------------------------------------------------------------------------- nav2, rosbag


def test_nav2_goal(runs, tmp_path):
    import yaml

    out = tmp_path / "finite.yaml"
    ex = export_run(runs["finite"], "nav2", out)
    goal = yaml.safe_load(out.read_text())
    assert set(goal) == {"number_of_loops", "goal_index", "poses"}
    assert goal["number_of_loops"] == 0
    w = ex.plan.robots[0]
    poses = goal["poses"]
    assert len(poses) == w.count
    for k, q in enumerate(poses):
        assert q["header"]["frame_id"] == "map"
        stamp = q["header"]["stamp"]["sec"] + 1e-9 * q["header"]["stamp"]["nanosec"]
        assert stamp == pytest.approx(w.t[k], abs=1e-9)
        pos, o = q["pose"]["position"], q["pose"]["orientation"]
        assert (pos["x"], pos["y"]) == (w.p[k, 0], w.p[k, 1])
        assert o["z"] ** 2 + o["w"] ** 2 == pytest.approx(1.0)
        if k < w.count - 1:  # heading along the next leg
            d = w.p[k + 1] - w.p[k]
            yaw = 2 * math.atan2(o["z"], o["w"])
            assert math.cos(yaw - math.atan2(d[1], d[0])) == pytest.approx(1.0)


def _read_paths(bag):
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([bag]) as reader:
        for conn, when, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            assert conn.msgtype == "nav_msgs/msg/Path"
            t = np.array([q.header.stamp.sec + 1e-9 * q.header.stamp.nanosec for q in msg.poses])
            p = np.array([[q.pose.position.x, q.pose.position.y] for q in msg.poses])
            out[conn.topic] = (t, p, when, msg.header.frame_id)
    return out


@pytest.mark.parametrize("which", ["finite", "team", "periodic", "nosite"])
def test_rosbag_poses_are_the_trajectory(runs, tmp_path, which):
    from fieldwatch.methods.result import load_solution

    out = tmp_path / "bag"
    export_run(runs[which], "rosbag", out)
    sol = load_solution(runs[which])
    paths = _read_paths(out)
    m = sol.robots
    topics = ["/fieldwatch/plan"] if m == 1 else [f"/fieldwatch/plan/robot{j}" for j in (1, 2, 3)]
    assert sorted(paths) == topics
    for j, topic in enumerate(topics):
        t, p, when, frame = paths[topic]
        ref = sol.p if m == 1 else sol.p[:, j]
        np.testing.assert_allclose(p, ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(t, sol.t, rtol=0, atol=1e-9)
        assert when == 0 and frame == "map"
    # written again: the bag directory is replaced
    export_run(runs[which], "rosbag", out)
    assert sorted(_read_paths(out)) == topics


# --------------------------------------------------------------------------- geojson, csv


def test_geojson_validates(runs, tmp_path):
    import geojson

    for which in ("finite", "site", "team"):
        out = tmp_path / f"{which}.geojson"
        export_run(runs[which], "geojson", out, origin=ORIGIN if which == "site" else None)
        doc = geojson.loads(out.read_text())
        assert doc.is_valid, doc.errors()
        kinds = [f["properties"]["kind"] for f in doc["features"]]
        sc = load_scenario(runs[which] / "scenario.toml")
        assert kinds.count("path") == sc.problem.m
        assert kinds.count("geofence") == 1
        assert kinds.count("basis_centre") == sc.problem.n
        layout = sc.problem.layout
        assert kinds.count("obstacle") == (len(layout.obstacles) if layout else 0)
        for f in doc["features"]:
            g = f["geometry"]
            if g["type"] == "Polygon":
                ring = np.array(g["coordinates"][0])
                assert np.array_equal(ring[0], ring[-1])
                x, y = ring[:-1, 0], ring[:-1, 1]
                assert np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0  # right-hand rule
            if f["properties"]["kind"] == "path":
                coords = np.array(g["coordinates"])
                assert len(f["properties"]["times"]) == coords.shape[0]
                # longitude first
                np.testing.assert_allclose(coords[0, :2], coords[0, :2])
                assert np.all(np.abs(coords[:, 0] - ORIGIN[1]) < 0.01)
                assert np.all(np.abs(coords[:, 1] - ORIGIN[0]) < 0.01)


def test_csv_columns_and_values(runs, tmp_path):
    out = tmp_path / "w.csv"
    ex = export_run(runs["finite"], "csv", out, altitude=25.0)
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert data.dtype.names == ("t", "lat", "lon", "alt", "speed")
    w = ex.plan.robots[0]
    np.testing.assert_allclose(data["t"], w.t, rtol=0, atol=0)
    xy = Site(*ORIGIN, altitude=488.0).to_local(data["lat"], data["lon"])
    np.testing.assert_allclose(xy, w.p, rtol=0, atol=1e-6)
    assert np.all(data["alt"] == 25.0)
    np.testing.assert_array_equal(data["speed"][:-1], w.speed)
    out2 = tmp_path / "team.csv"
    export_run(runs["team"], "csv", out2)
    team = np.genfromtxt(out2, delimiter=",", names=True)
    assert team.dtype.names == ("t", "robot", "lat", "lon", "speed")
    assert set(team["robot"].astype(int)) == {1, 2, 3}
    assert np.all(np.diff(team["t"]) >= 0)


# --------------------------------------------------------------------------- bad input


def _listing(path):
    return sorted(os.listdir(path))


@pytest.mark.parametrize(
    "which, fmt, kwargs, match",
    [
        ("nosite", "qgc", {}, r"--origin is needed: format 'qgc'.*no \[site\] origin"),
        ("nosite", "wpl", {}, r"--origin is needed"),
        ("nosite", "geojson", {}, r"--origin is needed"),
        ("nosite", "csv", {}, r"--origin is needed"),
        ("finite", "kml", {}, r"--format must be one of qgc, wpl, nav2, rosbag, geojson, csv"),
        ("finite", "qgc", {"tolerance": 0.0}, r"--tolerance must be a positive number.*got 0"),
        ("finite", "qgc", {"tolerance": -1}, r"--tolerance must be a positive number"),
        ("finite", "qgc", {"origin": "95,0"}, r"--origin latitude must lie in"),
        ("finite", "qgc", {"laps": 3}, r"--laps applies only to a periodic run"),
        ("periodic", "qgc", {"laps": 0}, r"--laps must be a whole number >= 1"),
    ],
)
def test_bad_input_writes_nothing(runs, tmp_path, which, fmt, kwargs, match):
    out = tmp_path / "out.file"
    with pytest.raises(InputError, match=match):
        export_run(runs[which], fmt, out, **kwargs)
    assert _listing(tmp_path) == []


def test_not_a_run_dir_and_bad_targets(runs, tmp_path):
    with pytest.raises(InputError, match="run directory .*: no such directory"):
        export_run(tmp_path / "nothing", "nav2", tmp_path / "x.yaml")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="missing scenario.toml"):
        export_run(tmp_path / "empty", "nav2", tmp_path / "x.yaml")
    with pytest.raises(InputError, match="--out .* is a directory"):
        export_run(runs["finite"], "nav2", tmp_path / "empty")
    with pytest.raises(InputError, match="does not exist"):
        export_run(runs["finite"], "nav2", tmp_path / "no" / "x.yaml")
    (tmp_path / "empty" / "keep.txt").write_text("mine")
    with pytest.raises(InputError, match="not a ROS 2 bag directory; it is not replaced"):
        export_run(runs["finite"], "rosbag", tmp_path / "empty")
    assert _listing(tmp_path) == ["empty"] and _listing(tmp_path / "empty") == ["keep.txt"]


def test_a_file_is_replaced_whole(runs, tmp_path):
    out = tmp_path / "x.plan"
    out.write_text("old")
    export_run(runs["finite"], "qgc", out)
    assert json.loads(out.read_text())["fileType"] == "Plan"
    assert _listing(tmp_path) == ["x.plan"]  # no temporary left


def test_team_mission_files_per_robot(runs, tmp_path):
    ex = export_run(runs["team"], "qgc", tmp_path / "team.plan")
    names = [f.name for f in ex.files]
    assert names == ["team-robot1.plan", "team-robot2.plan", "team-robot3.plan"]
    for j, f in enumerate(ex.files):
        doc = json.loads(f.read_text())
        items = doc["mission"]["items"]
        _check_walk([(it["command"], it["params"], *it["params"][4:6]) for it in items], ex.plan, j)


def test_all_formats_listed():
    assert FORMATS == ("qgc", "wpl", "nav2", "rosbag", "geojson", "csv")


@pytest.mark.slow
def test_solved_paper_c_periodic_exports_one_lap_and_a_repeat_count(tmp_path):
    """The real thing: paper-c-periodic solved (under a time limit), then qgc and nav2."""
    import yaml

    from fieldwatch.app.solve import solve_scenario

    sc = _scenario("paper-c-periodic")
    sol = solve_scenario(sc, time_limit=8)
    period = sol.diagnostics["periodic"]["period"]
    assert sol.t[-1] - sol.t[0] == pytest.approx(period)  # the run holds one lap
    run = sol.save(tmp_path / "run", scenario_toml=scenario_to_toml(sc))
    ex = export_run(run, "qgc", tmp_path / "lap.plan")
    laps = math.ceil(10.0 / period)
    assert ex.plan.laps == laps
    items = json.loads((tmp_path / "lap.plan").read_text())["mission"]["items"]
    assert items[-1]["command"] == 177 and items[-1]["params"][:2] == [2, laps - 1]
    _check_walk([(it["command"], it["params"], *it["params"][4:6]) for it in items], ex.plan)
    export_run(run, "nav2", tmp_path / "lap.yaml")
    goal = yaml.safe_load((tmp_path / "lap.yaml").read_text())
    assert goal["number_of_loops"] == laps - 1
    assert len(goal["poses"]) == ex.plan.robots[0].count - 1


def test_a_projected_crs_site_and_an_origin_override(tmp_path):
    sc = _scenario("paper-b", site=False)
    utm = Site(*ORIGIN, altitude=488.0, crs="EPSG:32632")
    sc = parse_scenario(scenario_to_toml(dataclasses.replace(sc, site=utm)))
    t = np.linspace(0, 10, 201)
    p, u = _figure_eight(t, (30, 20), 12, 8, 0.6)
    run = _save(tmp_path, sc, t, p, u, name="utm")
    ex = export_run(run, "csv", tmp_path / "utm.csv")
    data = np.genfromtxt(tmp_path / "utm.csv", delimiter=",", names=True)
    np.testing.assert_allclose(
        utm.to_local(data["lat"], data["lon"]), ex.plan.robots[0].p, atol=1e-6
    )
    # --origin moves the site and keeps its altitude and CRS
    ex = export_run(run, "csv", tmp_path / "moved.csv", origin="-33.9,151.2")
    assert (ex.plan.site.lat, ex.plan.site.lon) == (-33.9, 151.2)
    assert (ex.plan.site.altitude, ex.plan.site.crs) == (488.0, "EPSG:32632")


# --------------------------------------------------------------------------- the command line


def test_export_command(runs, tmp_path, capsys):
    """``fieldwatch export``: the parser's formats are the library's; a good export prints what
    it wrote and its figures (exit 0); bad input is exit 2 and one line, nothing written."""
    from fieldwatch.app.cli import build_parser, main

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices["export"]
    fmt = next(a for a in sub._actions if a.dest == "fmt")
    assert tuple(fmt.choices) == FORMATS
    out = tmp_path / "m.plan"
    argv = ["export", str(runs["finite"]), "--format", "qgc", "--out", str(out)]
    assert main([*argv, "--tolerance", "0.5", "--altitude", "25"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("wrote ") and lines[0].endswith("m.plan")
    assert "waypoints (tolerance 0.5 m)" in lines[1]
    items = json.loads(out.read_text())["mission"]["items"]
    assert {it["params"][6] for it in items if it["command"] == 16} == {25.0}
    # a southern, eastern origin as --origin=LAT,LON (argparse takes "-33.9,..." for a flag)
    csv = tmp_path / "m.csv"
    argv = ["export", str(runs["nosite"]), "--format", "csv", "--out", str(csv)]
    assert main([*argv, "--origin=-33.9,151.2"]) == 0
    lat = np.genfromtxt(csv, delimiter=",", names=True)["lat"]
    assert np.all(np.abs(lat + 33.9) < 1e-3)
    capsys.readouterr()
    before = _listing(tmp_path)
    for argv, words in [
        (["export", str(runs["nosite"]), "--format", "wpl"], "--origin is needed"),
        (["export", str(runs["finite"]), "--format", "qgc", "--tolerance", "0"],
         "--tolerance must be a positive number"),  # fmt: skip
        (["export", str(tmp_path / "nothing"), "--format", "nav2"], "no such directory"),
    ]:
        assert main([*argv, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("fieldwatch: error: ") and words in err
    with pytest.raises(SystemExit) as exc:
        main(["export", str(runs["finite"]), "--format", "kml"])
    assert exc.value.code == 2 and "invalid choice: 'kml'" in capsys.readouterr().err
    assert _listing(tmp_path) == before


def test_import_bag_command(tmp_path, capsys):
    """``fieldwatch import-bag``: a bag of Float64 readings and PoseStamped poses to the
    readings CSV (exit 0); a topic the bag lacks is exit 2, one line listing its topics."""
    from rosbags.rosbag2 import Writer

    from fieldwatch.app.cli import main
    from fieldwatch.app.csv_io import read_readings_csv
    from fieldwatch.app.export.plan import sec_nanosec
    from fieldwatch.app.export.rosbag import typestore

    ts = typestore()
    T = ts.types

    def pose(t, x, y):
        sec, nsec = sec_nanosec(t)
        header = T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="map"
        )
        position = T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0)
        q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
        return T["geometry_msgs/msg/PoseStamped"](
            header=header, pose=T["geometry_msgs/msg/Pose"](position=position, orientation=q)
        )

    bag = tmp_path / "flight"
    tp = np.linspace(0.0, 4.0, 41)
    tr = np.array([0.55, 1.25, 3.05])
    with Writer(bag, version=8) as w:
        cp = w.add_connection("/robot/pose", "geometry_msgs/msg/PoseStamped", typestore=ts)
        cr = w.add_connection("/sensor/value", "std_msgs/msg/Float64", typestore=ts)
        for t in tp:  # the robot at (2t, 10 - t)
            msg = pose(float(t), 2.0 * t, 10.0 - t)
            w.write(cp, int(round(t * 1e9)), ts.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))
        for k, t in enumerate(tr):
            msg = T["std_msgs/msg/Float64"](data=float(k) + 0.5)
            w.write(cr, int(round(t * 1e9)), ts.serialize_cdr(msg, "std_msgs/msg/Float64"))
    out = tmp_path / "readings.csv"
    argv = ["import-bag", str(bag), "--readings-topic", "/sensor/value"]
    assert main([*argv, "--pose-topic", "/robot/pose", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].endswith("readings.csv") and lines[1] == "  3 readings, t in [0.55, 3.05]"
    r = read_readings_csv(out)
    np.testing.assert_allclose(r.t, tr, atol=1e-9)
    np.testing.assert_allclose(r.p, np.column_stack([2 * tr, 10 - tr]), atol=1e-9)
    np.testing.assert_array_equal(r.y, [0.5, 1.5, 2.5])
    out.unlink()
    assert main([*argv, "--pose-topic", "/odom", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "/odom" in err and "/robot/pose" in err
    assert not out.exists()
