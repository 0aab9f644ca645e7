"""Navigation input: measurements -> local NED state, with measured or estimated velocity and yaw rate."""

import dataclasses
import math

import numpy as np
import pytest

from autopilot.navigation import (Measurements, NavigationEstimator, low_pass, velocity_from_fixes,
                                  velocity_from_sog_cog, yaw_rate_from_headings)
from hil.wire.errors import UserError
from hil.wire.geodesy import GeoOrigin, to_geodetic

ORIGIN = GeoOrigin(38.8, 122.0)


def meas_at(t, north, east, heading, **kw):
    lat, lon = to_geodetic(north, east, ORIGIN)
    return Measurements(t=t, lat_deg=lat, lon_deg=lon, heading_rad=heading, **kw)


def test_velocity_from_sog_cog_hand_values():
    vn, ve = velocity_from_sog_cog(10.0, math.radians(30.0))
    assert vn == pytest.approx(8.660254, abs=1e-6)
    assert ve == pytest.approx(5.0, abs=1e-9)


def test_velocity_from_fixes_and_time_order():
    assert velocity_from_fixes(0.0, 0.0, 1.0, 3.0, -4.0, 3.0) == (1.5, -2.0)
    with pytest.raises(ValueError):
        velocity_from_fixes(0, 0, 2.0, 1, 1, 2.0)


def test_yaw_rate_across_north():
    # 359 deg -> 1 deg in 2 s is +1 deg/s, not -179 deg/s
    r = yaw_rate_from_headings(math.radians(359.0), 0.0, math.radians(1.0), 2.0)
    assert math.degrees(r) == pytest.approx(1.0, abs=1e-9)


def test_low_pass_step():
    assert low_pass(None, 4.0, 0.1, 1.0) == 4.0
    assert low_pass(0.0, 1.1, 0.1, 1.0) == pytest.approx(0.1)  # dt/(tau+dt) = 1/11


def test_position_is_local_and_measured_values_pass_through():
    nav = NavigationEstimator(ORIGIN)
    s = nav.update(meas_at(0.0, 1234.5, -678.9, math.radians(370.0), yaw_rate_radps=0.01, sog_mps=7.0,
                           cog_rad=math.radians(90.0), rudder_rad=0.1, rpm=100.0))
    assert s.north_m == pytest.approx(1234.5, abs=1e-4) and s.east_m == pytest.approx(-678.9, abs=1e-4)
    assert s.heading_rad == pytest.approx(math.radians(10.0))
    assert s.yaw_rate_radps == 0.01 and s.yaw_rate_measured and s.velocity_measured
    assert s.vn_mps == pytest.approx(0.0, abs=1e-12) and s.ve_mps == pytest.approx(7.0)
    assert s.rudder_rad == 0.1 and s.rpm == 100.0
    assert math.degrees(s.cog_rad) == pytest.approx(90.0) and s.sog_mps == pytest.approx(7.0)


def test_velocity_and_rate_estimated_without_sog_cog_and_rot():
    """Straight line at (3, 4) m/s turning at 0.5 deg/s: the estimates converge to the truth."""
    nav = NavigationEstimator(ORIGIN, velocity_tau_s=1.0, yaw_rate_tau_s=1.0)
    for k in range(101):
        t = 0.1 * k
        s = nav.update(meas_at(t, 3.0 * t, 4.0 * t, math.radians(10.0 + 0.5 * t)))
    assert not s.velocity_measured and not s.yaw_rate_measured
    assert s.vn_mps == pytest.approx(3.0, abs=2e-3) and s.ve_mps == pytest.approx(4.0, abs=2e-3)
    assert math.degrees(s.yaw_rate_radps) == pytest.approx(0.5, abs=1e-3)


def test_nan_optional_values_count_as_missing():
    nav = NavigationEstimator(ORIGIN)
    s = nav.update(meas_at(0.0, 0.0, 0.0, 0.0, yaw_rate_radps=math.nan, sog_mps=math.nan, cog_rad=1.0))
    assert not s.yaw_rate_measured and not s.velocity_measured and s.yaw_rate_radps == 0.0


def test_fix_carried_forward_between_gnss_fixes():
    """GNSS at 5 Hz, ticks at 10 Hz: on the tick between fixes the last fix is dead-reckoned."""
    nav = NavigationEstimator(ORIGIN)
    nav.update(meas_at(0.0, 0.0, 0.0, 0.0, sog_mps=5.0, cog_rad=0.0, fix_t=0.0))
    s = nav.update(meas_at(0.1, 0.0, 0.0, 0.0, sog_mps=5.0, cog_rad=0.0, fix_t=0.0))
    assert s.north_m == pytest.approx(0.5, abs=1e-6)


@pytest.mark.parametrize("field", ["lat_deg", "heading_rad", "t"])
def test_non_finite_core_fields_are_rejected_by_name(field):
    kw = dict(t=0.0, lat_deg=38.8, lon_deg=122.0, heading_rad=0.0)
    kw[field] = math.nan
    with pytest.raises(UserError, match=field):
        NavigationEstimator(ORIGIN).update(Measurements(**kw))


def test_dead_reckoning_through_a_turn_while_the_fixes_are_missing():
    """The receiver silent for 20 s while the ship turns at 1 deg/s on a 7 m/s ground speed: the
    position is carried round the turn on the heading (not straight on along the last course over
    ground), within a metre of the arc; the fix interval's carry is the straight one as before."""
    est = NavigationEstimator(ORIGIN)
    v, rate = 7.0, math.radians(1.0)

    def truth(t):  # a circle from north-bound at the origin, turning to starboard from 10 s
        if t <= 10.0:
            return v * t, 0.0, 0.0
        radius, a = v / rate, rate * (t - 10.0)
        return v * 10.0 + radius * math.sin(a), radius * (1.0 - math.cos(a)), a

    state = None
    for k in range(301):
        t = round(0.1 * k, 6)
        fix_t = float(min(k // 10, 10))  # 1 Hz fixes, the last at 10 s
        n, e, psi_fix = truth(fix_t)
        psi = truth(t)[2]
        state = est.update(meas_at(t, n, e, psi, fix_t=fix_t, sog_mps=v, cog_rad=psi_fix, yaw_rate_radps=rate))
        if t == 10.9:  # within the fix interval: the straight carry
            assert (state.north_m, state.east_m) == pytest.approx((n + v * 0.9, e), abs=1e-6)
    n, e, _ = truth(30.0)
    assert math.hypot(state.north_m - n, state.east_m - e) < 1.0
    assert math.hypot(n - (70.0 + v * 20.0), e) > 20.0  # straight on would be this far off


@pytest.mark.parametrize("field,value", [("t", math.nan), ("lat_deg", math.inf), ("lon_deg", -math.inf),
                                         ("heading_rad", math.nan), ("fix_t", math.nan), ("heading_t", math.inf),
                                         ("lat_deg", 90.5), ("lat_deg", "x"), ("heading_rad", None)])
def test_validate_measurements_refuses_each_bad_field_by_name(field, value):
    # the plain-float fast path must refuse what the field-by-field check refuses, naming the field
    from autopilot.navigation import validate_measurements

    good = Measurements(t=1.0, lat_deg=38.8, lon_deg=122.0, heading_rad=0.5, fix_t=0.9, heading_t=1.0)
    validate_measurements(good)
    validate_measurements(dataclasses.replace(good, t=1, lat_deg=np.float64(38.8), fix_t=None))  # ints, numpy: fine
    bad = dataclasses.replace(good, **{field: value})
    if value == "x":  # not a number at all: float() says so
        with pytest.raises(ValueError):
            validate_measurements(bad)
    else:
        with pytest.raises(UserError, match=f"Measurements.{field}"):
            validate_measurements(bad)
