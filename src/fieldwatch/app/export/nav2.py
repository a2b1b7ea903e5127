"""Nav2's waypoint follower: a ``nav2_msgs/action/FollowWaypoints`` goal as YAML.

The file is the goal itself, so that it can be sent as it is::

    ros2 action send_goal /follow_waypoints nav2_msgs/action/FollowWaypoints "$(cat plan.yaml)"

It holds ``poses`` (``geometry_msgs/PoseStamped``: the waypoints in the local frame,
``frame_id`` "map" by default, heading along the next leg, stamped with their planned
times from the scenario's t0) and, since Nav2 Iron, ``number_of_loops`` and
``goal_index``. The follower flies the poses ``number_of_loops + 1`` times, each loop from
``goal_index`` 0. A periodic run's lap is written once: its poses are the lap's waypoints
after the first (the last is the lap's start, where the robot begins), with
``number_of_loops = laps − 1``. Planned times, leg speeds and holds, which the follower
has no field for, are in the comments beside each pose.
"""

from __future__ import annotations

import math

from .plan import Plan, sec_nanosec, yaw

FRAME_ID = "map"


def nav2_text(plan: Plan, robot: int = 0, frame_id: str = FRAME_ID) -> str:
    """The FollowWaypoints goal of one robot (see the module's docstring)."""
    w = plan.robots[robot]
    heading = yaw(w)
    first = 1 if plan.periodic else 0
    loops = plan.laps - 1 if plan.periodic else 0
    x0, y0 = (float(c) for c in w.p[0])
    lines = [
        f"# fieldwatch: {plan.name}, robot {robot + 1}: {w.count - first} waypoints in the "
        f"local frame {frame_id!r} (x east, y north, metres)",
        f"# the legs flown within {w.sync_deviation:.4g} m of the plan at every time and "
        f"{w.deviation:.4g} m of its path (tolerance {plan.tolerance:g} m); waypoint times "
        f"within {w.time_error:.3g} s at the leg speeds",
    ]
    if plan.periodic:
        lines.append(
            f"# periodic: one lap of {plan.period:.6g} s from ({x0!r}, {y0!r}), flown "
            f"{plan.laps} times (number_of_loops = {loops}); start the robot there"
        )
    else:
        lines.append(f"# start: ({x0!r}, {y0!r}) at t = {w.t[0]!r} s")
    lines += [f"number_of_loops: {loops}", "goal_index: 0", "poses:"]
    for k in range(first, w.count):
        sec, nsec = sec_nanosec(float(w.t[k]))
        qz, qw = math.sin(heading[k] / 2), math.cos(heading[k] / 2)
        leg = (
            f"; the leg to the next at {float(w.speed[k])!r} m/s after a hold of "
            f"{float(w.hold[k]):.6g} s"
            if k < w.count - 1
            else ""
        )
        lines += [
            f"  # waypoint {k}: t = {float(w.t[k])!r} s{leg}",
            "  - header:",
            f"      frame_id: {frame_id}",
            f"      stamp: {{sec: {sec}, nanosec: {nsec}}}",
            "    pose:",
            f"      position: {{x: {float(w.p[k, 0])!r}, y: {float(w.p[k, 1])!r}, z: 0.0}}",
            f"      orientation: {{x: 0.0, y: 0.0, z: {qz!r}, w: {qw!r}}}",
        ]
    return "\n".join(lines) + "\n"
