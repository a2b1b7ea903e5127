"""GeoJSON (RFC 7946): the plan on any web map, in WGS84 longitude/latitude.

A ``FeatureCollection`` of

- each robot's path: a ``LineString`` through its waypoints (``[lon, lat, alt]``, the
  flight height above the ground), with ``properties.times`` (planned time of each
  vertex), ``speeds`` (of each leg), ``holds``, the ``deviation`` (in space),
  ``sync_deviation`` (in time) and ``tolerance``; a periodic run's is one lap, with
  ``period`` and ``laps``;
- the geofence: a ``Polygon`` (the domain's polygon, or its rectangle);
- each obstacle: a ``Polygon`` (a circle as a 64-gon), ``monitored`` in its properties;
- the basis centres: ``Point`` features with their index, ``sigma`` and ``K``.

Rings are closed and counter-clockwise (RFC 7946's right-hand rule); positions have
their longitude first.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from .plan import Plan

CIRCLE_VERTICES = 64


def _ring(plan: Plan, ccw: np.ndarray) -> list[list[float]]:
    lat, lon = plan.to_wgs84(ccw)
    ring = [[float(b), float(a)] for a, b in zip(lat, lon, strict=True)]
    return ring + ring[:1]


def _feature(geometry: dict[str, Any], **properties: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": properties}


def geojson_document(plan: Plan) -> dict[str, Any]:
    """The FeatureCollection (see the module's docstring)."""
    plan.need_site("geojson")
    features = []
    for j, w in enumerate(plan.robots):
        lat, lon = plan.to_wgs84(w.p)
        coords = [[float(b), float(a), plan.altitude] for a, b in zip(lat, lon, strict=True)]
        props: dict[str, Any] = {
            "kind": "path",
            "scenario": plan.name,
            "robot": j + 1,
            "times": w.t.tolist(),
            "speeds": w.speed.tolist(),
            "holds": w.hold.tolist(),
            "deviation": w.deviation,
            "sync_deviation": w.sync_deviation,
            "tolerance": plan.tolerance,
            "time_error": w.time_error,
        }
        if plan.periodic:
            props.update(period=plan.period, laps=plan.laps)
        features.append(_feature({"type": "LineString", "coordinates": coords}, **props))
    features.append(
        _feature({"type": "Polygon", "coordinates": [_ring(plan, plan.fence())]}, kind="geofence")
    )
    for k, ob in enumerate(plan.obstacles()):
        if "circle" in ob:
            x, y, r = ob["circle"]
            a = np.linspace(0, 2 * np.pi, CIRCLE_VERTICES, endpoint=False)
            v = np.column_stack([x + r * np.cos(a), y + r * np.sin(a)])
            extra = {"circle": [x, y, r]}
        else:
            v, extra = ob["polygon"], {}
        features.append(
            _feature(
                {"type": "Polygon", "coordinates": [_ring(plan, v)]},
                kind="obstacle",
                index=k,
                monitored=ob["monitored"],
                **extra,
            )
        )
    basis = plan.run.problem.basis
    lat, lon = plan.to_wgs84(basis.centres)
    for i, (a, b) in enumerate(zip(lat, lon, strict=True)):
        features.append(
            _feature(
                {"type": "Point", "coordinates": [float(b), float(a)]},
                kind="basis_centre",
                index=i,
                sigma=float(basis.sigma),
                K=float(basis.K),
            )
        )
    return {"type": "FeatureCollection", "features": features}


def geojson_text(plan: Plan) -> str:
    return json.dumps(geojson_document(plan), indent=1) + "\n"
