"""A scenario's place on Earth: the ``[site]`` table and WGS84 <-> local coordinates.

The problem's coordinates ``(x, y)`` (metres; the domain, the centres, the path) are
placed on Earth by a :class:`Site`:

- by default, ``x`` east and ``y`` north in the plane tangent to the WGS84 ellipsoid
  at the site's origin: ``(x, y)`` is the point at the site's altitude whose
  east-north-up coordinates at the origin are ``(x, y, U)`` for some ``U`` (the plane
  is tangent, the ground curves away below it: about 7.8 m at 10 km);
- with ``crs`` (a projected CRS in metres, "EPSG:32633"), ``x, y`` are that CRS's
  easting and northing less the origin's.

pyproj does every conversion (the geocentric ``cart`` and ``topocentric`` steps of
PROJ for the tangent plane). pyproj is imported when a conversion is first needed,
so a scenario without a ``[site]`` never loads it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ..errors import invalid

#: keys of the ``[site]`` table: required, optional
SITE_KEYS = ({"origin"}, {"altitude", "crs"})

#: Newton steps of the tangent plane's inverse (each gains a factor ~ distance / R_earth)
_PLANE_STEPS = 6


@dataclass(frozen=True, eq=False)
class Site:
    """Where the problem's plane lies on Earth.

    Parameters
    ----------
    lat, lon : float
        The origin (WGS84 degrees): the point ``(x, y) = (0, 0)``.
    altitude : float
        Height of the ground above the WGS84 ellipsoid at the origin (metres); the
        plane's points are at this height.
    crs : str, optional
        A projected CRS in metres (anything ``pyproj.CRS`` reads); None for the
        local tangent plane.
    """

    lat: float
    lon: float
    altitude: float = 0.0
    crs: str | None = None

    def __post_init__(self) -> None:
        for name, lo, hi in (("lat", -90.0, 90.0), ("lon", -180.0, 180.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
                raise invalid(
                    f"site.origin {name}", f"must be a number in [{lo:g}, {hi:g}]; got {v!r}"
                )
            object.__setattr__(self, name, float(v))
        if abs(self.lat) == 90.0:
            raise invalid(
                "site.origin lat",
                f"must not be a pole (east and north are undefined there); got {self.lat!r}",
            )
        a = self.altitude
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not math.isfinite(a):
            raise invalid("site.altitude", f"must be a finite number (metres); got {a!r}")
        if not -1e4 <= a <= 1e5:
            raise invalid("site.altitude", f"must lie in [-10000, 100000] metres; got {a!r}")
        object.__setattr__(self, "altitude", float(a))
        if self.crs is not None:
            if not isinstance(self.crs, str) or not self.crs.strip():
                raise invalid("site.crs", f"must be a non-empty string; got {self.crs!r}")
            _projected_crs(self.crs)

    @property
    def origin(self) -> tuple[float, float]:
        """``(lat, lon)`` of the origin."""
        return (self.lat, self.lon)

    @cached_property
    def _transformers(self) -> tuple[Any, Any]:
        """(forward, ...) pyproj transformers: WGS84 -> the local frame's CRS."""
        from pyproj import Transformer

        if self.crs is None:
            pipeline = (
                "+proj=pipeline +step +proj=cart +ellps=WGS84 "
                f"+step +proj=topocentric +ellps=WGS84 +lat_0={self.lat!r} +lon_0={self.lon!r} "
                f"+h_0={self.altitude!r}"
            )
            return Transformer.from_pipeline(pipeline), None
        tr = Transformer.from_crs("EPSG:4326", _projected_crs(self.crs), always_xy=True)
        e0, n0 = tr.transform(self.lon, self.lat)
        return tr, (float(e0), float(n0))

    def to_local(self, lat: Any, lon: Any) -> np.ndarray:
        """Local ``(x, y)`` of WGS84 points at the site's altitude.

        Parameters
        ----------
        lat, lon : array_like, shape (k,)
            Degrees.

        Returns
        -------
        ndarray, shape (k, 2)
            Metres east and north of the origin (in the tangent plane, or the CRS's).
        """
        lat = np.asarray(lat, dtype=float)
        lon = np.asarray(lon, dtype=float)
        tr, offset = self._transformers
        if offset is None:
            h = np.full(lat.shape, self.altitude)
            x, y, _ = tr.transform(lon, lat, h)
            return np.stack([np.asarray(x), np.asarray(y)], axis=-1)
        e, n = tr.transform(lon, lat)
        return np.stack([np.asarray(e) - offset[0], np.asarray(n) - offset[1]], axis=-1)

    def to_wgs84(self, xy: Any) -> tuple[np.ndarray, np.ndarray]:
        """WGS84 ``(lat, lon)`` of local points, the inverse of :meth:`to_local`.

        In the tangent plane, the point at the site's altitude whose east and north
        are ``(x, y)``: its up coordinate ``U`` is found by Newton's method on
        ``h(x, y, U) = altitude`` (``∂h/∂U ≈ 1``; each step gains a factor of about
        the distance over the Earth's radius), so the round trip is exact to
        floating point.

        Parameters
        ----------
        xy : array_like, shape (k, 2)

        Returns
        -------
        lat, lon : ndarray, shape (k,)
        """
        xy = np.asarray(xy, dtype=float)
        x, y = xy[..., 0], xy[..., 1]
        tr, offset = self._transformers
        if offset is not None:
            lon, lat = tr.transform(x + offset[0], y + offset[1], direction="INVERSE")
            return np.asarray(lat), np.asarray(lon)
        from pyproj.enums import TransformDirection

        U = np.zeros(x.shape)
        for _ in range(_PLANE_STEPS):
            lon, lat, h = tr.transform(x, y, U, direction=TransformDirection.INVERSE)
            U = U - (np.asarray(h) - self.altitude)
        return np.asarray(lat), np.asarray(lon)

    def to_dict(self) -> dict[str, Any]:
        """The ``[site]`` table a scenario file holds."""
        out: dict[str, Any] = {"origin": [self.lat, self.lon]}
        if self.altitude != 0.0:
            out["altitude"] = self.altitude
        if self.crs is not None:
            out["crs"] = self.crs
        return out

    def with_origin(self, lat: float, lon: float) -> Site:
        """The same site (altitude, CRS) at another origin."""
        return Site(lat=lat, lon=lon, altitude=self.altitude, crs=self.crs)


def _projected_crs(text: str) -> Any:
    """``pyproj.CRS(text)``, refused unless projected with metre axes."""
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        crs = CRS.from_user_input(text)
    except CRSError as exc:
        raise invalid("site.crs", f"is not a CRS pyproj knows: {text!r} ({exc})") from None
    units = {a.unit_name for a in crs.axis_info}
    if not crs.is_projected or units - {"metre"}:
        raise invalid(
            "site.crs",
            f"must be a projected CRS in metres (easting, northing); got {text!r} "
            f"({crs.name}, units {sorted(units)})",
        )
    return crs


def parse_site(table: Any) -> Site:
    """A :class:`Site` from a scenario's ``[site]`` table.

    Raises
    ------
    InputError
        Not a table, an unknown or missing key, a bad origin, altitude or CRS; the
        message names the key (``site.origin``) and the value.
    """
    if not isinstance(table, Mapping):
        raise invalid("site", f"must be a table [site]; got {table!r}")
    required, optional = SITE_KEYS
    for key in table:
        if key not in required | optional:
            known = ", ".join(sorted(required | optional))
            raise invalid(f"site.{key}", f"is not a known key of [site] ({known})")
    if "origin" not in table:
        raise invalid("site.origin", "is missing: [site] needs origin = [lat, lon]")
    origin = table["origin"]
    if (
        not isinstance(origin, (list, tuple))
        or len(origin) != 2
        or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in origin)
    ):
        raise invalid("site.origin", f"must be [lat, lon] in degrees; got {origin!r}")
    return Site(
        lat=origin[0], lon=origin[1], altitude=table.get("altitude", 0.0), crs=table.get("crs")
    )


def parse_origin(text: str, param: str = "--origin") -> tuple[float, float]:
    """``"LAT,LON"`` as two floats (the command line's ``--origin``)."""
    parts = str(text).split(",")
    try:
        lat, lon = (float(p) for p in parts)
    except ValueError:
        raise invalid(
            param, f"must be LAT,LON in degrees (e.g. 47.397,8.545); got {text!r}"
        ) from None
    for name, v, lim in (("latitude", lat, 90.0), ("longitude", lon, 180.0)):
        if not (math.isfinite(v) and -lim <= v <= lim):
            raise invalid(param, f"{name} must lie in [-{lim:g}, {lim:g}]; got {text!r}")
    return lat, lon
