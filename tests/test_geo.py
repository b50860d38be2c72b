import pytest

from planner.mission.geo import CMAC, GeoPoint, to_geodetic, to_local


def test_local_frame_round_trip_and_scale():
    lat, lon, alt = to_geodetic(CMAC, 100.0, 200.0, 10.0)
    e, n, u = to_local(CMAC, lat, lon, alt)
    assert (float(e), float(n), float(u)) == pytest.approx((100.0, 200.0, 10.0), abs=1e-6)
    # 200 m north at -35.36 deg: one degree of latitude there is 110 950 m (WGS-84 meridian arc)
    assert float(lat) - CMAC.latitude == pytest.approx(200.0 / 110_950.0, rel=2e-3)


def test_one_degree_of_longitude_on_the_equator():
    origin = GeoPoint(0.0, 0.0, 0.0)
    e, n, _u = to_local(origin, 0.0, 0.001, 0.0)
    # the equatorial radius is 6 378 137 m: 0.001 deg is 111.3195 m
    assert float(e) == pytest.approx(111.3195, abs=1e-3)
    assert float(n) == pytest.approx(0.0, abs=1e-9)


def test_degree_lengths_at_45_degrees_match_the_published_wgs84_values():
    # WGS-84 at 45 deg latitude: one degree of latitude is 111 132 m, one of longitude 78 847 m
    # (the standard table of degree lengths, e.g. the NGA / Wikipedia "Length of a degree").
    origin = GeoPoint(45.0, 10.0, 0.0)
    e, n, _ = to_local(origin, 45.0005, 10.0005, 0.0)
    assert float(n) * 2000 == pytest.approx(111_132, abs=2)
    assert float(e) * 2000 == pytest.approx(78_847, abs=2)
