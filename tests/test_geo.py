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
