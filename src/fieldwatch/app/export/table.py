"""The waypoints as CSV: ``t, lat, lon[, alt], speed`` (a team's with a ``robot`` column).

One row per waypoint (:mod:`fieldwatch.app.export.waypoints`): its planned time, its
WGS84 position, the flight height above the ground when ``--altitude`` was given, and
the speed of the leg that starts there (0 on the last row). A periodic run's rows are
one lap.
"""

from __future__ import annotations

import io

import numpy as np

from .plan import Plan


def csv_text(plan: Plan, with_altitude: bool) -> str:
    """The CSV file's text (full precision)."""
    team = len(plan.robots) > 1
    columns = ["t", *(["robot"] if team else []), "lat", "lon"]
    columns += ["alt"] if with_altitude else []
    columns.append("speed")
    blocks = []
    for j, w in enumerate(plan.robots):
        lat, lon = plan.to_wgs84(w.p)
        cols = [w.t]
        if team:
            cols.append(np.full(w.count, j + 1.0))
        cols += [lat, lon]
        if with_altitude:
            cols.append(np.full(w.count, plan.altitude))
        cols.append(np.append(w.speed, 0.0))
        blocks.append(np.column_stack(cols))
    data = np.vstack(blocks)
    if team:  # in time order, robot by robot within a time
        data = data[np.lexsort((data[:, 1], data[:, 0]))]
    buf = io.StringIO()
    fmt = ["%.17g"] * len(columns)
    if team:
        fmt[1] = "%d"
    np.savetxt(buf, data, delimiter=",", header=",".join(columns), comments="", fmt=fmt)
    return buf.getvalue()
