"""``fieldwatch import-bag``: the readings CSV of ``estimate`` (and ``fit``) from a ROS 2 bag.

A bag recorded on the robot holds its sensor's readings on one topic and its pose on
another. rosbags (pure Python, no ROS installation) reads them:

- readings: ``std_msgs/msg/Float64`` or ``Float32`` (``data``; timed by the bag's
  receive time, as they have no header) or a ``sensor_msgs`` message with a header and
  one value field (``Temperature.temperature``, ``RelativeHumidity.relative_humidity``,
  ``FluidPressure.fluid_pressure``, ``Illuminance.illuminance``, ``Range.range``; timed
  by ``header.stamp``);
- poses: ``geometry_msgs/msg/PoseStamped``, ``PoseWithCovarianceStamped`` or
  ``nav_msgs/msg/Odometry``, timed by ``header.stamp``, in the site's local frame
  (x east, y north, metres: the frame of the plans ``export`` writes).

Each reading's position is the pose interpolated linearly in time at the reading's
time; readings outside the poses' time span are dropped (and counted). A team has one
pose topic and one readings topic per robot, paired in the order given. The CSV is
``t,x,y,reading`` (a team's ``t,robot,x,y,reading``: :mod:`fieldwatch.app.csv_io`),
written whole beside its target and renamed into place.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..errors import InputError, invalid
from ..model.kalman import Readings
from .csv_io import write_readings_csv
from .export import shown, write_atomically

#: readings message types and the field holding the value
VALUE_FIELDS = {
    "std_msgs/msg/Float64": "data",
    "std_msgs/msg/Float32": "data",
    "sensor_msgs/msg/Temperature": "temperature",
    "sensor_msgs/msg/RelativeHumidity": "relative_humidity",
    "sensor_msgs/msg/FluidPressure": "fluid_pressure",
    "sensor_msgs/msg/Illuminance": "illuminance",
    "sensor_msgs/msg/Range": "range",
}
#: pose message types
POSE_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
)


@dataclass(frozen=True, eq=False)
class Imported:
    """What :func:`import_bag` read and wrote.

    Attributes
    ----------
    readings : Readings
    out : Path or None
        The CSV written.
    counts : dict
        Per readings topic: ``read``, ``kept``, ``dropped`` (outside the poses' time span).
    notes : list of str
    """

    readings: Readings
    out: FilePath | None
    counts: dict[str, dict[str, int]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def summary(self) -> list[str]:
        r = self.readings
        lines = [f"wrote {shown(self.out)}"] if self.out is not None else []
        span = f"t in [{r.t[0]:g}, {r.t[-1]:g}]"
        lines.append(f"  {r.t.size} readings, {span}")
        for topic, c in self.counts.items():
            lines.append(
                f"  {topic}: {c['read']} read, {c['kept']} kept, {c['dropped']} outside the "
                "poses' time span dropped"
            )
        return lines + [f"  {n}" for n in self.notes]


def _stamp(header: Any) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def _position(msgtype: str, msg: Any) -> tuple[float, float]:
    if msgtype == "geometry_msgs/msg/PoseStamped":
        pos = msg.pose.position
    else:  # PoseWithCovarianceStamped, Odometry: pose.pose
        pos = msg.pose.pose.position
    return float(pos.x), float(pos.y)


def _topics_line(types: dict[str, str]) -> str:
    return ", ".join(f"{t} ({m})" for t, m in sorted(types.items())) or "none"


def read_bag(
    bag: str | os.PathLike, readings_topics: list[str], pose_topics: list[str]
) -> tuple[Readings, dict[str, dict[str, int]]]:
    """Readings with their interpolated positions, from a bag (see the module's docstring).

    Parameters
    ----------
    bag : path
        A rosbag2 directory (or a ROS 1 ``.bag`` file; rosbags reads both).
    readings_topics : list of str
        One topic, or one per robot of a team (paired with ``pose_topics`` in order).
    pose_topics : list of str
        One per robot.

    Raises
    ------
    InputError
        Not a bag; a topic missing (the message lists the bag's topics); a message type
        that cannot be read; no poses, or no reading within the poses' time span.
    """
    from rosbags.highlevel import AnyReader, AnyReaderError

    from .export.rosbag import typestore

    path = FilePath(bag)
    if not readings_topics or not pose_topics:
        raise invalid("--readings-topic", "and --pose-topic are both required")
    m = len(pose_topics)
    if len(readings_topics) not in (1, m) or (m > 1 and len(readings_topics) != m):
        raise invalid(
            "--readings-topic",
            f"must be given once per --pose-topic (a team's robot by robot); got "
            f"{len(readings_topics)} readings topics for {m} pose topics",
        )
    if not os.path.exists(path):
        raise invalid("bag", f"{str(path)!r}: no such bag")
    try:
        reader = AnyReader([path], default_typestore=typestore())
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        raise invalid("bag", f"{str(path)!r} is not a readable ROS bag: {exc}") from None
    try:
        types = {c.topic: c.msgtype for c in reader.connections}
        for opt, topic in [("--readings-topic", t) for t in readings_topics] + [
            ("--pose-topic", t) for t in pose_topics
        ]:
            if topic not in types:
                raise invalid(
                    opt,
                    f"{topic!r}: the bag {str(path)!r} has no such topic; its topics: "
                    f"{_topics_line(types)}",
                )
        for opt, topic, known, what in [
            ("--readings-topic", t, tuple(VALUE_FIELDS), "a reading") for t in readings_topics
        ] + [("--pose-topic", t, POSE_TYPES, "a pose") for t in pose_topics]:
            if types[topic] not in known:
                raise invalid(
                    opt,
                    f"{topic!r} carries {types[topic]}, which is not {what}: expected one of "
                    f"{', '.join(known)}",
                )
        series: dict[str, list[tuple[float, ...]]] = {t: [] for t in types}
        wanted = set(readings_topics) | set(pose_topics)
        conns = [c for c in reader.connections if c.topic in wanted]
        for conn, when, raw in reader.messages(connections=conns):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # a malformed message: rosbags raises its own kinds
                raise invalid(
                    "bag",
                    f"{str(path)!r}: a {conn.msgtype} message on {conn.topic!r} "
                    f"cannot be read: {exc}",
                ) from None
            if conn.topic in pose_topics:
                series[conn.topic].append((_stamp(msg.header), *_position(conn.msgtype, msg)))
            if conn.topic in readings_topics:
                value = float(getattr(msg, VALUE_FIELDS[conn.msgtype]))
                t = _stamp(msg.header) if hasattr(msg, "header") else 1e-9 * when
                series[conn.topic].append((t, value))
    finally:
        reader.close()
    return _match(path, readings_topics, pose_topics, series)


def _match(path, readings_topics, pose_topics, series):
    rows = []  # (t, robot, x, y, value)
    counts: dict[str, dict[str, int]] = {}
    pairs = (
        list(zip(readings_topics, pose_topics, strict=True))
        if len(readings_topics) == len(pose_topics)
        else [(readings_topics[0], pose_topics[0])]
    )
    for j, (rt, pt) in enumerate(pairs, start=1):
        poses = np.array(series[pt], dtype=float).reshape(-1, 3)
        if poses.shape[0] == 0:
            raise invalid("--pose-topic", f"{pt!r} has no messages in {str(path)!r}")
        poses = poses[np.argsort(poses[:, 0], kind="stable")]
        keep = np.concatenate([[True], np.diff(poses[:, 0]) > 0])  # one pose per stamp
        poses = poses[keep]
        vals = np.array(series[rt], dtype=float).reshape(-1, 2)
        inside = (vals[:, 0] >= poses[0, 0]) & (vals[:, 0] <= poses[-1, 0])
        counts[rt] = {
            "read": int(vals.shape[0]),
            "kept": int(inside.sum()),
            "dropped": int((~inside).sum()),
        }
        vals = vals[inside]
        x = np.interp(vals[:, 0], poses[:, 0], poses[:, 1])
        y = np.interp(vals[:, 0], poses[:, 0], poses[:, 2])
        rows.append(np.column_stack([vals[:, 0], np.full(vals.shape[0], j), x, y, vals[:, 1]]))
    data = np.vstack(rows)
    if data.shape[0] == 0:
        raise InputError(
            f"bag {str(path)!r}: no reading lies within the poses' time span "
            f"({', '.join(f'{t}: {c}' for t, c in counts.items())})",
            param="bag",
        )
    data = data[np.lexsort((data[:, 1], data[:, 0]))]
    # one reading per robot and time: the filter takes one update per robot at a time
    dup = np.concatenate([[False], (np.diff(data[:, 0]) == 0) & (np.diff(data[:, 1]) == 0)])
    if dup.any():
        data = data[~dup]
        for c in counts.values():
            c["duplicates"] = int(dup.sum())
    team = len(pose_topics) > 1
    readings = Readings(
        t=data[:, 0], p=data[:, 2:4], y=data[:, 4], robot=data[:, 1].astype(int) if team else None
    )
    return readings, counts


def import_bag(
    bag: str | os.PathLike,
    readings_topics: list[str],
    pose_topics: list[str],
    out: str | os.PathLike = "readings.csv",
) -> Imported:
    """Read the bag (:func:`read_bag`) and write the readings CSV ``out`` atomically.

    Raises
    ------
    InputError
        As :func:`read_bag`; ``out`` a directory or in a directory that does not exist.
        Nothing is written then.
    """
    target = FilePath(out).resolve()
    if target.is_dir():
        raise invalid("--out", f"{str(out)!r} is a directory; give a file name")
    if not target.parent.is_dir():
        raise invalid("--out", f"{str(out)!r}: the directory {str(target.parent)!r} does not exist")
    readings, counts = read_bag(bag, list(readings_topics), list(pose_topics))
    write_atomically(target, lambda tmp: write_readings_csv(tmp, readings))
    notes = []
    if any("duplicates" in c for c in counts.values()):
        notes.append("readings at a time a robot already had one were dropped (one per time)")
    return Imported(readings=readings, out=target, counts=counts, notes=notes)
