"""The scenario's site: WGS84 <-> local coordinates (app/geo.py) and the [site] table."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fieldwatch.app.geo import Site, parse_origin
from fieldwatch.app.scenario import parse_scenario, scenario_to_toml
from fieldwatch.errors import InputError, ScenarioError

# WGS84
_A = 6378137.0
_F = 1 / 298.257223563
_E2 = _F * (2 - _F)


def _ecef(lat, lon, h):
    """Geodetic -> Earth-centred Cartesian, the textbook closed form (not pyproj)."""
    phi, lam = np.radians(lat), np.radians(lon)
    N = _A / np.sqrt(1 - _E2 * np.sin(phi) ** 2)
    return np.stack(
        [
            (N + h) * np.cos(phi) * np.cos(lam),
            (N + h) * np.cos(phi) * np.sin(lam),
            (N * (1 - _E2) + h) * np.sin(phi),
        ],
        axis=-1,
    )


def _enu(lat, lon, h, lat0, lon0, h0):
    """East-north-up at (lat0, lon0, h0) by the rotation of the ECEF difference."""
    d = _ecef(lat, lon, h) - _ecef(lat0, lon0, h0)
    phi, lam = np.radians(lat0), np.radians(lon0)
    R = np.array(
        [
            [-np.sin(lam), np.cos(lam), 0.0],
            [-np.sin(phi) * np.cos(lam), -np.sin(phi) * np.sin(lam), np.cos(phi)],
            [np.cos(phi) * np.cos(lam), np.cos(phi) * np.sin(lam), np.sin(phi)],
        ]
    )
    return d @ R.T


SITES = [
    Site(47.397742, 8.545594, altitude=488.0),  # PX4's default home (Zurich)
    Site(-33.9, 151.2),
    Site(69.6, 18.9, altitude=20.0),
    Site(47.397742, 8.545594, altitude=488.0, crs="EPSG:32632"),  # UTM 32N
]


@pytest.mark.parametrize("site", SITES, ids=lambda s: f"{s.lat:g},{s.lon:g},{s.crs}")
def test_round_trip_within_a_millimetre_over_10_km(site):
    rng = np.random.default_rng(3)
    xy = np.vstack([rng.uniform(-5000, 5000, (2000, 2)), [[0, 0], [5000, 5000], [-5000, 5000]]])
    lat, lon = site.to_wgs84(xy)
    back = site.to_local(lat, lon)
    assert np.max(np.hypot(*(back - xy).T)) <= 1e-3
    # and the other way round, from WGS84
    lat2, lon2 = site.to_wgs84(site.to_local(lat, lon))
    assert np.max(np.abs(lat2 - lat)) < 1e-10 and np.max(np.abs(lon2 - lon)) < 1e-10


@pytest.mark.parametrize("site", SITES[:3], ids=lambda s: f"{s.lat:g},{s.lon:g}")
def test_tangent_plane_matches_a_closed_form_enu(site):
    """x, y are the east and north of the point at the site's altitude (an independent ENU)."""
    rng = np.random.default_rng(4)
    xy = rng.uniform(-5000, 5000, (200, 2))
    lat, lon = site.to_wgs84(xy)
    enu = _enu(lat, lon, site.altitude, site.lat, site.lon, site.altitude)
    np.testing.assert_allclose(enu[:, :2], xy, rtol=0, atol=1e-6)
    # the plane is tangent: the ground falls away below it by about d^2 / (2 R)
    d2 = np.sum(xy**2, axis=1)
    np.testing.assert_allclose(enu[:, 2], -d2 / (2 * 6.37e6), rtol=0.01)
    # the origin is the origin
    lat0, lon0 = site.to_wgs84([[0.0, 0.0]])
    assert abs(lat0[0] - site.lat) < 1e-12 and abs(lon0[0] - site.lon) < 1e-12


def test_crs_frame_is_the_crs_offset_by_the_origin():
    from pyproj import Transformer

    site = SITES[3]
    tr = Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    e0, n0 = tr.transform(site.lon, site.lat)
    e, n = tr.transform(8.6, 47.45)
    np.testing.assert_allclose(site.to_local([47.45], [8.6])[0], [e - e0, n - n0], atol=1e-9)


def _with_site(paper_a, table: str):
    text = scenario_to_toml(paper_a)
    return parse_scenario(text + "\n[site]\n" + table)


def test_site_table_reads_and_writes_back(paper_a):
    sc = _with_site(paper_a, 'origin = [47.5, 8.25]\naltitude = 400\ncrs = "EPSG:32632"\n')
    assert (sc.site.lat, sc.site.lon, sc.site.altitude, sc.site.crs) == (
        47.5,
        8.25,
        400.0,
        "EPSG:32632",
    )
    again = parse_scenario(scenario_to_toml(sc))
    assert again.site.to_dict() == sc.site.to_dict()
    assert parse_scenario(scenario_to_toml(paper_a)).site is None
    plain = dataclasses.replace(paper_a, site=Site(1.0, 2.0))
    assert "altitude" not in scenario_to_toml(plain)


@pytest.mark.parametrize(
    "table, match",
    [
        ("origin = [91, 0]\n", r"site\.origin lat must be a number in \[-90, 90\]; got 91"),
        ("origin = [0, 200]\n", r"site\.origin lon .*got 200"),
        ("origin = [90, 0]\n", r"site\.origin lat must not be a pole"),
        ("origin = [1]\n", r"site\.origin must be \[lat, lon\].*got \[1\]"),
        ('origin = ["a", 2]\n', r"site\.origin must be \[lat, lon\]"),
        ("altitude = 3\n", r"site\.origin is missing"),
        ("origin = [1, 2]\nheight = 3\n", r"site\.height is not a known key of \[site\]"),
        ("origin = [1, 2]\naltitude = nan\n", r"site\.altitude must be a finite number"),
        ("origin = [1, 2]\naltitude = 1e9\n", r"site\.altitude must lie in"),
        ('origin = [1, 2]\ncrs = "EPSG:4326"\n', r"site\.crs must be a projected CRS in metres"),
        ('origin = [1, 2]\ncrs = "no such crs"\n', r"site\.crs is not a CRS pyproj knows"),
        ("origin = [1, 2]\ncrs = 5\n", r"site\.crs must be a non-empty string"),
    ],
)
def test_bad_site_names_the_key(paper_a, table, match):
    with pytest.raises(ScenarioError, match=match):
        _with_site(paper_a, table)


def test_parse_origin():
    assert parse_origin("47.4, 8.5") == (47.4, 8.5)
    for bad in ("47.4", "a,b", "1,2,3", "95,0", "0,181", "nan,0"):
        with pytest.raises(InputError, match="--origin"):
            parse_origin(bad)
