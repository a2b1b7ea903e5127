"""A ROS 2 bag of the plan: ``nav_msgs/msg/Path`` on ``/fieldwatch/plan``, by rosbags.

rosbags is pure Python: no ROS installation is needed to write or read the bag. The
bag (rosbag2 format version 8, SQLite storage, readable by ``ros2 bag`` from Iron on)
holds one ``nav_msgs/msg/Path`` message per robot, recorded at the scenario's t0: a
pose for every sample of the solved trajectory (not thinned), in the local frame (x
east, y north, metres; ``frame_id`` "map"), heading along the velocity, each stamped
with its time from t0. A team has one topic per robot, ``/fieldwatch/plan/robot1`` …;
a periodic run holds one lap. The bag's custom metadata names the scenario, the site's
origin (when placed), the period and the number of laps.
"""

from __future__ import annotations

import math
from pathlib import Path as FilePath

import numpy as np

from .plan import Plan, sec_nanosec

TOPIC = "/fieldwatch/plan"
FRAME_ID = "map"
PATH_TYPE = "nav_msgs/msg/Path"


def typestore():
    """The message definitions (ROS 2 Humble's; the messages used are the same since)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def topics(robots: int) -> list[str]:
    """``/fieldwatch/plan`` for one robot; ``/fieldwatch/plan/robotJ`` for a team's."""
    return [TOPIC] if robots == 1 else [f"{TOPIC}/robot{j}" for j in range(1, robots + 1)]


def stamp(ts, t: float):
    """``builtin_interfaces/msg/Time`` of ``t`` seconds."""
    sec, nanosec = sec_nanosec(t)
    return ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def path_message(ts, t: np.ndarray, p: np.ndarray, u: np.ndarray, t0: float):
    """``nav_msgs/msg/Path`` of samples ``t`` (N,), ``p`` (N, 2), ``u`` (N, 2)."""
    T = ts.types
    Header, PoseStamped, Pose = (
        T["std_msgs/msg/Header"],
        T["geometry_msgs/msg/PoseStamped"],
        T["geometry_msgs/msg/Pose"],
    )
    Point, Quaternion = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    speed = np.hypot(u[:, 0], u[:, 1])
    yaw = np.arctan2(u[:, 1], u[:, 0])
    for k in range(1, yaw.size):  # at rest, keep the last heading
        if speed[k] == 0:
            yaw[k] = yaw[k - 1]
    poses = [
        PoseStamped(
            header=Header(stamp=stamp(ts, float(t[k])), frame_id=FRAME_ID),
            pose=Pose(
                position=Point(x=float(p[k, 0]), y=float(p[k, 1]), z=0.0),
                orientation=Quaternion(
                    x=0.0, y=0.0, z=math.sin(yaw[k] / 2), w=math.cos(yaw[k] / 2)
                ),
            ),
        )
        for k in range(t.size)
    ]
    return T[PATH_TYPE](header=Header(stamp=stamp(ts, t0), frame_id=FRAME_ID), poses=poses)


def write_bag(plan: Plan, path: FilePath) -> None:
    """Write the bag directory ``path`` (which must not exist: the caller renames it into
    place)."""
    from rosbags.rosbag2 import Writer, WriterError

    try:
        _write(plan, path, Writer)
    except WriterError as exc:  # the disk, or the storage plugin: a failure, not bad input
        raise OSError(f"cannot write the bag {str(path)!r}: {exc}") from None


def _write(plan: Plan, path: FilePath, Writer) -> None:
    ts = typestore()
    sol = plan.run.solution
    m = plan.run.robots
    N = sol.t.size
    p = np.asarray(sol.p, dtype=float).reshape(N, m, 2)
    u = np.asarray(sol.u, dtype=float).reshape(N, m, 2)
    t0 = plan.t0
    when = max(0, int(round(t0 * 1e9)))  # bag time: nanoseconds since the epoch, >= 0
    with Writer(path, version=8) as writer:
        writer.set_custom_data("fieldwatch.scenario", plan.name)
        writer.set_custom_data("fieldwatch.frame", "x east, y north, metres")
        if plan.site is not None:
            writer.set_custom_data("fieldwatch.origin", f"{plan.site.lat!r},{plan.site.lon!r}")
            if plan.site.crs is not None:
                writer.set_custom_data("fieldwatch.crs", plan.site.crs)
        if plan.periodic:
            writer.set_custom_data("fieldwatch.period", repr(plan.period))
            writer.set_custom_data("fieldwatch.laps", str(plan.laps))
        for j, topic in enumerate(topics(m)):
            conn = writer.add_connection(topic, PATH_TYPE, typestore=ts)
            msg = path_message(ts, sol.t, p[:, j], u[:, j], t0)
            writer.write(conn, when, ts.serialize_cdr(msg, PATH_TYPE))
