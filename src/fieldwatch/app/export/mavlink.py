"""MAVLink missions: QGroundControl's ``.plan`` (JSON) and the plain-text ``QGC WPL 110``.

One robot's mission, in order (each item one MAVLink ``MISSION_ITEM``):

- ``MAV_CMD_NAV_WAYPOINT`` (16) at the first waypoint, its hold time in param1;
- for each leg: ``MAV_CMD_DO_CHANGE_SPEED`` (178, ground speed, param2 in m/s) where the
  leg's speed differs from the one before, then the waypoint it flies to (16, with its
  hold, and the tolerance as its acceptance radius);
- a periodic run's lap is written once, followed by ``MAV_CMD_DO_JUMP`` (177) back to
  the lap's first leg with a repeat count of ``laps − 1`` (the lap ends where it
  started, so the jump flies the next lap; the autopilot flies the lap ``laps`` times).

Waypoints are in ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (3): latitude, longitude and the flight
height above home; the other commands in ``MAV_FRAME_MISSION`` (2). The ``.plan``
follows QGroundControl's documented plan file format (fileType, version, mission with
SimpleItems, geoFence, rallyPoints); its geofence is the domain's polygon (or
rectangle) as an inclusion fence and each obstacle as an exclusion polygon or circle.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .plan import Plan
from .waypoints import Waypoints

NAV_WAYPOINT = 16
DO_JUMP = 177
DO_CHANGE_SPEED = 178
FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
#: speed type of DO_CHANGE_SPEED: ground speed
GROUND_SPEED = 1
#: MAV_TYPE of the .plan (quadrotor) and MAV_AUTOPILOT (generic)
VEHICLE_TYPE = 2
FIRMWARE_TYPE = 0


@dataclass(frozen=True)
class Item:
    """One mission item: command, frame, the seven params, and which waypoint (or -1)."""

    command: int
    frame: int
    params: tuple[float, ...]
    waypoint: int = -1


def mission_items(plan: Plan, robot: int = 0) -> list[Item]:
    """The mission of one robot (see the module's docstring); coordinates in WGS84."""
    w: Waypoints = plan.robots[robot]
    lat, lon = plan.to_wgs84(w.p)
    alt = plan.altitude
    hold = np.append(w.hold, 0.0)
    accept = plan.tolerance

    def waypoint(k: int) -> Item:
        return Item(
            NAV_WAYPOINT,
            FRAME_GLOBAL_RELATIVE_ALT,
            (float(hold[k]), accept, 0.0, math.nan, float(lat[k]), float(lon[k]), alt),
            waypoint=k,
        )

    items = [waypoint(0)]
    last_speed = None  # the lap's first moving leg always sets its speed (a loop's too)
    for k in range(w.count - 1):
        v = float(w.speed[k])
        if v > 0 and v != last_speed:
            items.append(
                Item(DO_CHANGE_SPEED, FRAME_MISSION, (GROUND_SPEED, v, -1.0, 0.0, 0.0, 0.0, 0.0))
            )
            last_speed = v
        items.append(waypoint(k + 1))
    if plan.periodic and plan.laps > 1 and len(items) > 1:
        # back to the item after the first waypoint (the lap's first leg); items are
        # numbered from 1 (doJumpId; a WPL file's sequence, home being 0), so that is 2
        items.append(Item(DO_JUMP, FRAME_MISSION, (2, plan.laps - 1, 0.0, 0.0, 0.0, 0.0, 0.0)))
    return items


def _home(plan: Plan, robot: int) -> tuple[float, float, float]:
    """Planned home: the robot's first waypoint, at the site's ground altitude."""
    lat, lon = plan.to_wgs84(plan.robots[robot].p[:1])
    return float(lat[0]), float(lon[0]), float(plan.site.altitude)


def _json_number(v: float) -> float | None:
    return None if isinstance(v, float) and math.isnan(v) else v


def qgc_plan(plan: Plan, robot: int = 0) -> dict[str, Any]:
    """QGroundControl's ``.plan`` document for one robot."""
    plan.need_site("qgc")
    items = []
    for jid, it in enumerate(mission_items(plan, robot), start=1):
        d: dict[str, Any] = {
            "autoContinue": True,
            "command": it.command,
            "doJumpId": jid,
            "frame": it.frame,
            "params": [_json_number(float(p)) for p in it.params],
            "type": "SimpleItem",
        }
        if it.command == DO_JUMP:
            d["params"][0] = int(it.params[0])
            d["params"][1] = int(it.params[1])
        if it.frame == FRAME_GLOBAL_RELATIVE_ALT:
            d.update({"AMSLAltAboveTerrain": None, "Altitude": plan.altitude, "AltitudeMode": 1})
        items.append(d)
    w = plan.robots[robot]
    speeds = w.speed[w.speed > 0]
    mean = float(np.mean(speeds)) if speeds.size else 1.0
    fence = plan.fence()
    polygons = [{"inclusion": True, "polygon": _clockwise_latlon(plan, fence), "version": 1}]
    circles = []
    for ob in plan.obstacles():
        if "circle" in ob:
            x, y, r = ob["circle"]
            lat, lon = plan.to_wgs84([[x, y]])
            circles.append(
                {
                    "circle": {"center": [float(lat[0]), float(lon[0])], "radius": r},
                    "inclusion": False,
                    "version": 1,
                }
            )
        else:
            polygons.append(
                {
                    "inclusion": False,
                    "polygon": _clockwise_latlon(plan, ob["polygon"]),
                    "version": 1,
                }
            )
    home = _home(plan, robot)
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "fieldwatch",
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE_TYPE,
            "vehicleType": VEHICLE_TYPE,
            "globalPlanAltitudeMode": 1,
            "cruiseSpeed": mean,
            "hoverSpeed": mean,
            "plannedHomePosition": list(home),
            "items": items,
        },
        "geoFence": {"version": 2, "polygons": polygons, "circles": circles},
        "rallyPoints": {"version": 2, "points": [[home[0], home[1], plan.altitude]]},
    }


def _clockwise_latlon(plan: Plan, ccw: np.ndarray) -> list[list[float]]:
    """A counter-clockwise local polygon as QGroundControl's clockwise ``[lat, lon]`` list."""
    lat, lon = plan.to_wgs84(np.asarray(ccw)[::-1])
    return [[float(a), float(b)] for a, b in zip(lat, lon, strict=True)]


def qgc_text(plan: Plan, robot: int = 0) -> str:
    return json.dumps(qgc_plan(plan, robot), indent=2) + "\n"


def wpl_text(plan: Plan, robot: int = 0) -> str:
    """The ``QGC WPL 110`` file: home as item 0, then the mission (tab-separated)."""
    plan.need_site("wpl")
    lat, lon, alt = _home(plan, robot)
    rows = [(0, 1, FRAME_GLOBAL, NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0, lat, lon, alt))]
    for seq, it in enumerate(mission_items(plan, robot), start=1):
        params = tuple(0.0 if isinstance(p, float) and math.isnan(p) else p for p in it.params)
        rows.append((seq, 0, it.frame, it.command, params))
    lines = ["QGC WPL 110"]
    for seq, current, frame, cmd, params in rows:
        cells = [str(seq), str(current), str(frame), str(cmd)]
        cells += [_num(p) for p in params]
        cells.append("1")
        lines.append("\t".join(cells))
    return "\n".join(lines) + "\n"


def _num(v: float) -> str:
    v = float(v)
    return str(int(v)) if v.is_integer() and abs(v) < 1e15 else repr(v)
