"""Geodetic <-> local tangent plane (north, east) conversions through pymap3d (WGS84), the one place
the bench converts positions. The local frame is NED with its origin at the scenario's geodetic
origin; the down component is dropped (everything sails at height 0)."""

import functools
import math
from dataclasses import dataclass

import pymap3d
import pymap3d.ecef as _ecef

_WGS84 = pymap3d.Ellipsoid.from_name("wgs84")  # pymap3d's default, built once instead of per call


@dataclass(frozen=True)
class GeoOrigin:
    lat_deg: float
    lon_deg: float
    h_m: float = 0.0


class _Plane:
    """What `to_local` keeps of one origin from call to call: the origin's ECEF position and the sines
    and cosines of its latitude and longitude, each computed once by pymap3d's own functions
    (`geodetic2ecef`; the `radians`, `sin`, `cos` its `uvw2enu` calls), and the last answers by the
    point converted (`memo`: the autopilot converts the same fix in its plausibility check and its
    estimator, and again every tick until the next fix; the Newton solve of `to_geodetic` starts
    from the point it ended on)."""

    __slots__ = ("x0", "y0", "z0", "slat", "clat", "slon", "clon", "memo")

    def __init__(self, origin: GeoOrigin):
        x0, y0, z0 = pymap3d.geodetic2ecef(origin.lat_deg, origin.lon_deg, origin.h_m, _WGS84)
        self.x0, self.y0, self.z0 = float(x0), float(y0), float(z0)
        lat0, lon0 = _ecef.radians(origin.lat_deg), _ecef.radians(origin.lon_deg)
        self.slat, self.clat = float(_ecef.sin(lat0)), float(_ecef.cos(lat0))
        self.slon, self.clon = float(_ecef.sin(lon0)), float(_ecef.cos(lon0))
        self.memo: dict = {}

    def to_local(self, lat_deg, lon_deg) -> tuple[float, float]:
        # a zero could be either sign (which the conversion keeps, and a dict key does not tell
        # apart): only non-zero inputs are remembered
        key = (lat_deg, lon_deg)
        memo = self.memo
        found = memo.get(key)
        if found is not None:
            return found
        x, y, z = pymap3d.geodetic2ecef(lat_deg, lon_deg, 0.0, _WGS84)
        u, v, w = float(x) - self.x0, float(y) - self.y0, float(z) - self.z0
        # pymap3d's uvw2enu on the kept trig: the same products and sums in the same order
        clon, slon = self.clon, self.slon
        t = clon * u + slon * v
        east = -slon * u + clon * v
        north = -self.slat * t + self.clat * w
        out = (north, east)
        if lat_deg and lon_deg:
            if len(memo) >= _MEMO_KEPT:
                memo.clear()
            memo[key] = out
        return out


_MEMO_KEPT = 64  # answers a plane remembers (a run asks again for the last few only)


@functools.lru_cache(maxsize=64)
def _plane_of(origin: GeoOrigin) -> _Plane:
    return _Plane(origin)


_last: tuple = (None, None)  # the origin asked last and its plane (a run converts about one origin)


def _plane(origin: GeoOrigin) -> _Plane:
    global _last
    last = _last  # one tuple, replaced whole: a thread never sees one origin with another's plane
    if origin is last[0]:
        return last[1]
    plane = _plane_of(origin)
    _last = (origin, plane)
    return plane


def to_local(lat_deg: float, lon_deg: float, origin: GeoOrigin) -> tuple[float, float]:
    """Geodetic position (height 0) -> (north_m, east_m) in the origin's tangent plane.

    pymap3d's `geodetic2ned` step by step (geodetic2ecef of the point, minus the origin's, rotated as
    uvw2enu rotates), the same operations in the same order, so bit for bit its result
    (tests/test_geodesy.py); what depends on the origin only (its ECEF position, the sines and
    cosines of its latitude and longitude) is kept from call to call, and so are the last answers
    (`_Plane`): the closed loop converts positions every control tick."""
    return _plane(origin).to_local(lat_deg, lon_deg)


def _metres_per_degree(lat_deg: float) -> tuple[float, float]:
    """WGS84 metres per degree of latitude and of longitude at `lat_deg` (series to 1e-5 relative).
    Only the step size of the Newton iteration in `to_geodetic`: the answer is fixed by pymap3d."""
    c2 = math.cos(math.radians(2.0 * lat_deg))
    per_lat = 111_132.954 - 559.822 * c2 + 1.175 * math.cos(math.radians(4.0 * lat_deg))
    per_lon = max(1.0, 111_412.84 * math.cos(math.radians(lat_deg)) - 93.5 * math.cos(math.radians(3.0 * lat_deg)))
    return per_lat, per_lon


def to_geodetic(north_m: float, east_m: float, origin: GeoOrigin,
                guess: tuple[float, float] | None = None, tol_m: float = 1e-7) -> tuple[float, float]:
    """(north_m, east_m) in the origin's tangent plane -> (lat_deg, lon_deg) of the surface point
    (height 0) whose `to_local` is (north_m, east_m).

    Solved by Newton steps on pymap3d's forward `to_local` (about 5 us a call; pymap3d's inverse
    ecef2geodetic costs twenty times that, and the closed loop converts every control tick), with the
    local metres per degree as the step: from `guess` (a moving ship's previous fix) or from the
    origin, the residual falls by about 1e-3 per step, so two to five steps reach `tol_m`. Should the
    iteration not converge (near a pole), pymap3d's inverse with one fixed-point correction answers.
    """
    local = _plane(origin).to_local
    lat, lon = guess if guess is not None else (origin.lat_deg, origin.lon_deg)
    n_got, e_got = local(lat, lon) if guess is not None else (0.0, 0.0)
    for _ in range(12):
        dn, de = north_m - n_got, east_m - e_got
        if abs(dn) < tol_m and abs(de) < tol_m:
            return lat, lon
        per_lat, per_lon = _metres_per_degree(lat)
        lat += dn / per_lat
        lon += de / per_lon
        n_got, e_got = local(lat, lon)
    # Fallback: the tangent-plane point is off the surface by about d^2 / 2R, its lat/lon by about
    # d h / R; one fixed-point correction makes that second order.
    lat, lon, _h = pymap3d.ned2geodetic(north_m, east_m, 0.0, origin.lat_deg, origin.lon_deg, origin.h_m)
    n_got, e_got = to_local(float(lat), float(lon), origin)
    lat, lon, _h = pymap3d.ned2geodetic(2.0 * north_m - n_got, 2.0 * east_m - e_got, 0.0,
                                        origin.lat_deg, origin.lon_deg, origin.h_m)
    return float(lat), float(lon)
