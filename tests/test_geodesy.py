import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.wire.geodesy import GeoOrigin, to_geodetic, to_local


@pytest.mark.parametrize("n,e", [(0.0, 0.0), (2000.0, 1000.0), (7000.0, 2500.0), (-5000.0, -8000.0)])
def test_round_trip_within_a_micrometre(n, e):
    origin = GeoOrigin(38.9, 121.6)
    lat, lon = to_geodetic(n, e, origin)
    n2, e2 = to_local(lat, lon, origin)
    assert abs(n2 - n) < 1e-6 and abs(e2 - e) < 1e-6


def test_one_minute_of_latitude_is_about_one_nautical_mile():
    origin = GeoOrigin(45.0, 10.0)
    n, e = to_local(45.0 + 1 / 60, 10.0, origin)
    assert 1850 < n < 1854 and abs(e) < 1e-6


@pytest.mark.parametrize("lat0", [0.0, 38.9, 60.0, -45.0, 80.0])
def test_round_trip_over_twenty_kilometres_at_several_latitudes(lat0):
    origin = GeoOrigin(lat0, 121.6)
    for n, e in [(20000.0, 0.0), (0.0, -20000.0), (14000.0, 14000.0)]:
        n2, e2 = to_local(*to_geodetic(n, e, origin), origin)
        assert abs(n2 - n) < 1e-6 and abs(e2 - e) < 1e-6


def test_agrees_with_pymap3d_inverse_to_the_tangent_plane_drop():
    # pymap3d's ned2geodetic of the plane point differs from the surface point only by the plane's
    # height above the ellipsoid (about d h / R horizontally: under 2 cm at 10 km).
    origin = GeoOrigin(38.9, 121.6)
    lat, lon = to_geodetic(7000.0, 7000.0, origin)
    lat_p, lon_p, _ = pymap3d.ned2geodetic(7000.0, 7000.0, 0.0, origin.lat_deg, origin.lon_deg, 0.0)
    assert abs(lat - lat_p) * 111e3 < 0.02 and abs(lon - lon_p) * 87e3 < 0.02
    assert (lat, lon) != (lat_p, lon_p)


def test_warm_start_from_the_previous_fix_gives_the_same_point():
    origin = GeoOrigin(38.9, 121.6)
    prev = to_geodetic(3000.0, 3000.0, origin)
    cold = to_geodetic(3000.7, 3001.2, origin)
    warm = to_geodetic(3000.7, 3001.2, origin, guess=prev)
    assert abs(cold[0] - warm[0]) < 1e-11 and abs(cold[1] - warm[1]) < 1e-11


@settings(max_examples=300, deadline=None)
@given(st.floats(-80.0, 80.0), st.floats(-179.0, 179.0), st.floats(-0.2, 0.2), st.floats(-0.2, 0.2))
def test_to_local_is_pymap3d_geodetic2ned_bit_for_bit(lat0, lon0, dlat, dlon):
    # to_local keeps the origin's ECEF position between calls: the result must not change by one bit
    origin = GeoOrigin(lat0, lon0)
    n, e, _d = pymap3d.geodetic2ned(lat0 + dlat, lon0 + dlon, 0.0, lat0, lon0, 0.0)
    assert to_local(lat0 + dlat, lon0 + dlon, origin) == (float(n), float(e))


def test_to_local_asked_again_answers_the_same_bits_signed_zeros_included():
    # to_local remembers its last answers: a repeated point, and a zero of the other sign (equal as
    # a key, not always as an answer), must give pymap3d's own bits every time, in any order
    def ned(lat, lon, origin):
        n, e, _d = pymap3d.geodetic2ned(lat, lon, 0.0, origin.lat_deg, origin.lon_deg, 0.0)
        return repr((float(n), float(e)))

    for origin in (GeoOrigin(0.0, 0.0), GeoOrigin(38.8, 122.0)):
        points = [(0.0, 0.0), (-0.0, 0.0), (0.0, -0.0), (-0.0, -0.0), (38.81, 122.01), (0.0, 122.0), (-0.0, 122.0)]
        for lat, lon in points + points[::-1] + points:
            assert repr(to_local(lat, lon, origin)) == ned(lat, lon, origin), (origin, lat, lon)
