"""fieldwatch import-bag: readings and poses from ROS 2 bags written here with rosbags.

Ends with the whole loop: simulate -> a bag of readings and poses -> import-bag ->
estimate, fit -> solve -> export --format rosbag -> read back.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fieldwatch.app.bag_import import import_bag, read_bag
from fieldwatch.app.csv_io import read_readings_csv
from fieldwatch.app.export.plan import sec_nanosec
from fieldwatch.app.export.rosbag import typestore
from fieldwatch.errors import InputError

TS = typestore()
T = TS.types


def _header(t, frame="map"):
    sec, nsec = sec_nanosec(t)
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame
    )


def _pose_stamped(t, x, y):
    return T["geometry_msgs/msg/PoseStamped"](
        header=_header(t),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )


def _odometry(t, x, y):
    pose = _pose_stamped(t, x, y).pose
    cov = np.zeros(36)
    twist = T["geometry_msgs/msg/Twist"](
        linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
    )
    return T["nav_msgs/msg/Odometry"](
        header=_header(t),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov),
    )


def _temperature(t, value):
    return T["sensor_msgs/msg/Temperature"](
        header=_header(t), temperature=float(value), variance=0.0
    )


def _float64(value):
    return T["std_msgs/msg/Float64"](data=float(value))


def write_bag(path, topics):
    """``topics``: name -> (msgtype, [(receive time in s, message), ...])."""
    from rosbags.rosbag2 import Writer

    with Writer(path, version=8) as writer:
        for name, (msgtype, messages) in topics.items():
            conn = writer.add_connection(name, msgtype, typestore=TS)
            for when, msg in messages:
                writer.write(conn, int(round(when * 1e9)), TS.serialize_cdr(msg, msgtype))
    return path


def _track(t):
    return np.column_stack([5 + 2 * t + np.sin(t), 3 + 0.5 * t**1.5])


def test_temperature_and_poses_interpolated_in_time(tmp_path):
    tp = np.linspace(0, 20, 201)  # poses at 10 Hz
    P = _track(tp)
    rng = np.random.default_rng(1)
    tr = np.sort(rng.uniform(-1, 21, 60))  # a few readings before and after the poses
    values = rng.normal(20, 2, tr.size)
    bag = write_bag(
        tmp_path / "bag",
        {
            "/robot/pose": (
                "geometry_msgs/msg/PoseStamped",
                [(t, _pose_stamped(t, *p)) for t, p in zip(tp, P, strict=True)],
            ),
            "/sensor/temperature": (
                "sensor_msgs/msg/Temperature",
                [(t + 0.05, _temperature(t, v)) for t, v in zip(tr, values, strict=True)],
            ),
        },
    )
    out = tmp_path / "readings.csv"
    got = import_bag(bag, ["/sensor/temperature"], ["/robot/pose"], out)
    inside = (tr >= 0) & (tr <= 20)
    assert got.counts["/sensor/temperature"] == {
        "read": tr.size,
        "kept": int(inside.sum()),
        "dropped": int((~inside).sum()),
    }
    r = read_readings_csv(out)  # what estimate reads
    assert r.robot is None
    np.testing.assert_allclose(r.t, tr[inside], rtol=0, atol=1e-9)  # header stamps, not receipt
    np.testing.assert_array_equal(r.y, values[inside])
    # linear interpolation between the two poses around each reading, by hand
    k = np.searchsorted(tp, r.t) - 1
    k = np.clip(k, 0, tp.size - 2)
    s = (r.t - tp[k]) / (tp[k + 1] - tp[k])
    expected = P[k] + s[:, None] * (P[k + 1] - P[k])
    np.testing.assert_allclose(r.p, expected, rtol=0, atol=1e-9)


def test_float64_by_receive_time_and_odometry(tmp_path):
    tp = np.linspace(0, 5, 51)
    P = _track(tp)
    tr = np.linspace(0.25, 4.75, 10)
    bag = write_bag(
        tmp_path / "bag",
        {
            "/odom": (
                "nav_msgs/msg/Odometry",
                [(t, _odometry(t, *p)) for t, p in zip(tp, P, strict=True)],
            ),
            "/value": ("std_msgs/msg/Float64", [(t, _float64(k)) for k, t in enumerate(tr)]),
        },
    )
    readings, counts = read_bag(bag, ["/value"], ["/odom"])
    np.testing.assert_allclose(readings.t, tr, atol=1e-9)
    np.testing.assert_array_equal(readings.y, np.arange(10.0))
    x = np.interp(tr, tp, P[:, 0])
    np.testing.assert_allclose(readings.p[:, 0], x, atol=1e-9)
    assert counts["/value"]["dropped"] == 0


def test_a_team_one_topic_per_robot(tmp_path):
    tp = np.linspace(0, 4, 41)
    topics = {}
    for j in (1, 2):
        P = _track(tp) + 10 * j
        topics[f"/r{j}/pose"] = (
            "geometry_msgs/msg/PoseStamped",
            [(t, _pose_stamped(t, *p)) for t, p in zip(tp, P, strict=True)],
        )
        topics[f"/r{j}/temp"] = (
            "sensor_msgs/msg/Temperature",
            [(t, _temperature(t, j)) for t in np.linspace(0.5, 3.5, 7)],
        )
    bag = write_bag(tmp_path / "bag", topics)
    out = tmp_path / "team.csv"
    import_bag(bag, ["/r1/temp", "/r2/temp"], ["/r1/pose", "/r2/pose"], out)
    r = read_readings_csv(out)
    assert r.robot is not None and np.array_equal(np.unique(r.robot), [1, 2])
    np.testing.assert_array_equal(r.y, r.robot.astype(float))
    assert out.read_text().splitlines()[0] == "t,robot,x,y,reading"


def test_bad_bags_write_nothing(tmp_path):
    tp = np.linspace(0, 2, 5)
    bag = write_bag(
        tmp_path / "bag",
        {
            "/pose": ("geometry_msgs/msg/PoseStamped", [(t, _pose_stamped(t, t, t)) for t in tp]),
            "/temp": ("sensor_msgs/msg/Temperature", [(t, _temperature(t, 1.0)) for t in tp]),
        },
    )
    out = tmp_path / "r.csv"
    cases = [
        (
            ["/humidity"],
            ["/pose"],
            r"--readings-topic '/humidity': the bag .* has no such "
            r"topic; its topics: /pose \(geometry_msgs/msg/PoseStamped\), /temp ",
        ),
        (["/temp"], ["/odom"], r"--pose-topic '/odom': .* no such topic"),
        (
            ["/pose"],
            ["/pose"],
            r"--readings-topic '/pose' carries geometry_msgs/msg/PoseStamped, "
            r"which is not a reading",
        ),
        (
            ["/temp"],
            ["/temp"],
            r"--pose-topic '/temp' carries sensor_msgs/msg/Temperature, which "
            r"is not a pose",
        ),
        (["/temp", "/temp"], ["/pose"], r"--readings-topic must be given once per --pose-topic"),
    ]
    for readings, poses, match in cases:
        with pytest.raises(InputError, match=match):
            import_bag(bag, readings, poses, out)
    (tmp_path / "notabag").mkdir()
    with pytest.raises(InputError, match="is not a readable ROS bag"):
        import_bag(tmp_path / "notabag", ["/temp"], ["/pose"], out)
    with pytest.raises(InputError, match="no such bag"):
        import_bag(tmp_path / "missing", ["/temp"], ["/pose"], out)
    late = write_bag(
        tmp_path / "late",
        {
            "/pose": ("geometry_msgs/msg/PoseStamped", [(t, _pose_stamped(t, t, t)) for t in tp]),
            "/temp": ("sensor_msgs/msg/Temperature", [(9.0, _temperature(9.0, 1.0))]),
        },
    )
    with pytest.raises(InputError, match="no reading lies within the poses' time span"):
        import_bag(late, ["/temp"], ["/pose"], out)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag", "late", "notabag"]


def test_simulate_bag_import_estimate_solve_export(tmp_path):
    """The loop of the issue: simulate -> a bag (readings and poses) -> import-bag ->
    estimate and fit -> solve -> export --format rosbag, each step reading the last one's
    files."""
    from rosbags.highlevel import AnyReader

    from fieldwatch.app.export import export_run
    from fieldwatch.app.fit import fit_scenario
    from fieldwatch.app.geo import Site
    from fieldwatch.app.scenario import load_scenario, parse_scenario, scenario_to_toml
    from fieldwatch.app.solve import solve_scenario
    from fieldwatch.methods.result import load_solution
    from fieldwatch.model.kalman import estimate
    from fieldwatch.model.simulation import simulate
    from fieldwatch.model.trajectory import path_from_samples

    sc = load_scenario("paper-b")
    sc = dataclasses.replace(sc, site=Site(47.397742, 8.545594, altitude=488.0))
    sc = parse_scenario(scenario_to_toml(sc), default_name="paper-b")
    pr = sc.problem
    # the robot's flight: a loop between the two bases, from p0 = (25, 25)
    tt = np.linspace(pr.t0, pr.tf, 401)
    w = 2 * np.pi / 5
    p = np.column_stack([30 - 5 * np.cos(w * tt), 25 + 5 * np.sin(w * tt)])  # from p0
    u = np.column_stack([5 * w * np.sin(w * tt), 5 * w * np.cos(w * tt)])
    sim = simulate(pr, path_from_samples(tt, p, u), runs=2, seed=1)
    truth = sim.sample(0)
    # the robot's bag: its sensor at the readings' times, its pose at 50 Hz and at them
    tp = np.union1d(np.linspace(pr.t0, pr.tf, 501), truth.t)
    path = path_from_samples(tt, p, u)
    P = path.p(tp)
    bag = write_bag(
        tmp_path / "flight",
        {
            "/pose": (
                "geometry_msgs/msg/PoseStamped",
                [(t, _pose_stamped(t, *q)) for t, q in zip(tp, P, strict=True)],
            ),
            "/temperature": (
                "sensor_msgs/msg/Temperature",
                [(t, _temperature(t, y)) for t, y in zip(truth.t, truth.y, strict=True)],
            ),
        },
    )
    out = tmp_path / "readings.csv"
    import_bag(bag, ["/temperature"], ["/pose"], out)
    back = read_readings_csv(out)
    np.testing.assert_allclose(back.t, truth.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.p, truth.p, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(back.y, truth.y)
    est, ref = estimate(pr, back), estimate(pr, truth)
    np.testing.assert_allclose(est.xhat, ref.xhat, rtol=1e-6, atol=1e-9)
    # learn the model from the flight (fieldwatch fit), plan the next flight on it, and
    # hand that back to the robot as a bag
    fitted, fit = fit_scenario(sc, back)
    assert fitted.site is sc.site and fitted.problem.A.shape == pr.A.shape
    assert fitted.problem.R != pr.R  # estimated, not copied
    sol = solve_scenario(fitted, method="greedy", time_limit=30)
    run = sol.save(tmp_path / "run", scenario_toml=scenario_to_toml(fitted))
    ex = export_run(run, "rosbag", tmp_path / "plan-bag")
    with AnyReader([ex.files[0]]) as reader:
        ((conn, _, raw),) = list(reader.messages())
        msg = reader.deserialize(raw, conn.msgtype)
    saved = load_solution(run)
    got = np.array([[q.pose.position.x, q.pose.position.y] for q in msg.poses])
    np.testing.assert_allclose(got, saved.p, rtol=0, atol=1e-9)
