"""The safety fall-backs in the pure core (autopilot.alarms, through Autopilot.step): heading lost ->
rudder midships, RPM held, one alert, standby (no order) until engaged again when it is back; position lost -> dead reckoning
and one alert, another when a fix is back. Unit tests of the supervisor, then the autopilot closed
around the plant model with a heading gap and a GNSS gap, as the in-process loop runs it."""

import dataclasses
import math

import pytest

from autopilot.alarms import ACTIVE_UNACKNOWLEDGED as ACTIVE, ALARM, RECTIFIED_UNACKNOWLEDGED as NORMAL, WARNING, Supervisor
from autopilot.config import autopilot_config_to_toml, load_autopilot_config
from autopilot.core import Autopilot, AutopilotConfig
from autopilot.navigation import Measurements, NavigationEstimator
from autopilot.speed import SpeedOrder
from hil.wire.errors import ConfigError, UserError
from hil.wire.geodesy import GeoOrigin, to_geodetic

ORIGIN = GeoOrigin(38.8, 122.0)


# ---------------------------------------------------------------- the supervisor alone

def test_heading_lost_exactly_at_the_timeout_not_before_once_and_back():
    sup = Supervisor(heading_timeout_s=2.0, position_timeout_s=None)
    assert sup.update(10.0) == sup.update(10.0, heading_t=10.0)          # None means measured at t
    before = sup.update(11.9, heading_t=10.0)
    assert not before.heading_lost and before.events == ()
    lost = sup.update(12.0, heading_t=10.0)                               # exactly 2.0 s old: lost
    assert lost.heading_lost
    [event] = lost.events
    assert (event.t, event.id, event.severity, event.state) == (12.0, "heading_lost", ALARM, ACTIVE)
    assert event.text == "Heading lost: rudder midships" and event.active
    assert event.detail == "no heading for 2.0 s: rudder midships, rpm held, standby"
    still = sup.update(15.0, heading_t=10.0)                              # no repeat while it lasts
    assert still.heading_lost and still.events == ()
    back = sup.update(15.1, heading_t=15.1)
    assert not back.heading_lost
    [event] = back.events
    assert (event.id, event.state, event.text, event.active) == ("heading_lost", NORMAL, "Heading back: engage to steer", False)
    assert event.detail == "heading back: in standby until engaged again"
    assert sup.update(15.2).events == ()


def test_position_lost_at_the_timeout_in_floats_and_back():
    sup = Supervisor(heading_timeout_s=None, position_timeout_s=5.0)
    assert sup.update(14.8, fix_t=9.9).events == ()
    lost = sup.update(14.9, fix_t=9.9)           # 14.9 - 9.9 < 5.0 in floats: still counts as 5.0 s
    assert lost.position_lost and not lost.heading_lost
    [event] = lost.events
    assert (event.id, event.severity, event.state, event.text) == ("position_lost", WARNING, ACTIVE,
                                                                   "Position lost: dead reckoning")
    assert event.detail.startswith("no position fix for 5.0 s: dead reckoning")
    assert sup.update(17.0, fix_t=9.9).events == ()
    [back] = sup.update(17.1, fix_t=17.1).events
    assert (back.id, back.state, back.text) == ("position_lost", NORMAL, "Position back")


def test_both_lost_in_one_tick_and_no_timeout_means_never():
    sup = Supervisor(2.0, 5.0)
    both = sup.update(100.0, heading_t=90.0, fix_t=90.0)
    assert [e.id for e in both.events] == ["heading_lost", "position_lost"]
    never = Supervisor(None, None).update(1e6, heading_t=0.0, fix_t=0.0)
    assert not never.heading_lost and not never.position_lost and never.events == ()


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, "2", True])
def test_a_timeout_is_none_or_positive(bad):
    with pytest.raises(ValueError, match="heading_timeout_s"):
        Supervisor(heading_timeout_s=bad)
    with pytest.raises(ValueError, match="position_timeout_s"):
        config(position_timeout_s=bad)


# ---------------------------------------------------------------- Autopilot.step

def config(**kw):
    base = dict(waypoints_ne_m=((0.0, 0.0), (3000.0, 0.0)), origin=ORIGIN, lpp_m=100.0,
                rudder_limit_rad=math.radians(35.0), rpm_max=180.0, speed=SpeedOrder(mode="rpm", rpm=100.0))
    base.update(kw)
    return AutopilotConfig(**base)


def meas(t, north, east, heading_deg, **kw):
    lat, lon = to_geodetic(north, east, ORIGIN)
    return Measurements(t=t, lat_deg=lat, lon_deg=lon, heading_rad=math.radians(heading_deg), sog_mps=7.0,
                        cog_rad=math.radians(heading_deg), **kw)


@pytest.mark.parametrize("kind", ["smc", "pid", "ilos"])
def test_step_orders_midships_with_the_rpm_held_while_the_heading_is_stale(kind):
    speed = SpeedOrder(mode="speed", setpoint_mps=7.2, feedforward_rpm=90.0)
    ap = Autopilot(config(controller=kind, speed=speed))
    for k in range(20):                                  # 40 m to starboard: steering to port
        sp = ap.step(meas(0.1 * k, 0.7 * k, 40.0, 0.0))
    assert sp.rudder_order_rad < 0 and not sp.heading_lost and sp.alerts == ()
    held_rpm = sp.rpm_order
    t_heading = 0.1 * 19
    stale = [ap.step(meas(t_heading + 0.1 * k, 0.7 * (19 + k), 40.0, 0.0, heading_t=t_heading))
             for k in range(1, 31)]
    steering = [sp for sp in stale if not sp.heading_lost]
    midships = [sp for sp in stale if sp.heading_lost]
    assert len(steering) == 19 and all(sp.rudder_order_rad < 0 for sp in steering)   # stale, not yet lost
    assert midships[0].t == pytest.approx(t_heading + 2.0)
    assert all(sp.rudder_order_rad == 0.0 and sp.rpm_order == steering[-1].rpm_order for sp in midships)
    assert [len(sp.alerts) for sp in stale].count(1) == 1 and midships[0].alerts[0].id == "heading_lost"
    assert held_rpm != 0.0
    assert midships[0].orders and not any(sp.orders for sp in midships[1:])   # midships once, then the helm
    assert all(sp.mode == "standby" for sp in midships)
    assert [(e.cause, e.previous, e.mode) for e in midships[0].mode_events] == [("heading_lost", "track", "standby")]
    back = ap.step(meas(t_heading + 3.1, 0.7 * 50, 40.0, 0.0))
    assert not back.heading_lost and not back.orders and back.mode == "standby"   # no silent return
    assert [(e.id, e.state) for e in back.alerts] == [("heading_lost", NORMAL)]
    assert ap.set_mode("track").accepted
    again = ap.step(meas(t_heading + 3.2, 0.7 * 51, 40.0, 0.0))
    assert again.orders and again.mode == "track" and again.rudder_order_rad < 0


def test_a_stale_heading_adds_nothing_to_the_yaw_rate_estimate():
    nav = NavigationEstimator(ORIGIN, yaw_rate_tau_s=0.0)
    nav.update(meas(0.0, 0.0, 0.0, 10.0))
    turning = nav.update(meas(1.0, 7.0, 0.0, 12.0))
    assert turning.yaw_rate_radps == pytest.approx(math.radians(2.0))
    stale = nav.update(meas(2.0, 14.0, 0.0, 12.0, heading_t=1.0))     # the same reading again
    assert stale.yaw_rate_radps == pytest.approx(math.radians(2.0))
    with pytest.raises(UserError, match="heading_t"):
        nav.update(meas(3.0, 21.0, 0.0, 12.0, heading_t=math.nan))


def test_timeouts_in_the_config_file_round_trip_and_zero_means_never(tmp_path):
    for heading, position in ((3.5, 12.0), (None, None)):
        cfg = config(heading_timeout_s=heading, position_timeout_s=position)
        path = tmp_path / "ap.toml"
        path.write_text(autopilot_config_to_toml(cfg))
        assert load_autopilot_config(path) == cfg
    text = autopilot_config_to_toml(config())
    path.write_text(text.replace("heading_timeout_s = 2.0", "heading_timeout_s = -1.0"))
    with pytest.raises(ConfigError, match="alarms.heading_timeout_s"):
        load_autopilot_config(path)


# ---------------------------------------------------------------- closed around the plant model

def run_with_gaps(heading_gap=None, fix_gap=None, duration=80.0, engage_at=None):
    """The autopilot on container ship A, 30 m to starboard of a northbound leg, as the in-process
    loop runs it, with the heading and/or the GNSS fix frozen (stale, with their measurement time)
    over [start, end) s: [(t, setpoints, plant state)]."""
    from plant_emulator.model import PlantState
    from plant_emulator.simulator import Simulator
    from plant_emulator.ships import load_ship

    ship = load_ship("container_a")
    cfg = config(lpp_m=ship.Lpp, rudder_limit_rad=ship.rudder_limit, rpm_max=ship.n_max * 60.0,
                 speed=SpeedOrder(mode="rpm", rpm=ship.n_max * 60.0 * 0.6), los_radius_lpp=3.0)
    sim = Simulator(ship, dt=0.1, state=PlantState(t=0.0, north=0.0, east=30.0, psi=0.0, u=7.2, v=0.0, r=0.0,
                                                   delta=0.0, n=ship.n_max * 0.6))
    ap = Autopilot(cfg)
    frozen_heading = frozen_fix = None
    out = []
    while sim.state.t < duration - 1e-9:
        s = sim.state
        t = round(s.t, 6)
        lat, lon = to_geodetic(s.north, s.east, ORIGIN)
        kw = dict(t=t, lat_deg=lat, lon_deg=lon, heading_rad=s.psi % (2 * math.pi), yaw_rate_radps=s.r,
                  sog_mps=s.sog, cog_rad=s.cog, rudder_rad=s.delta, rpm=s.n * 60.0)
        if heading_gap and heading_gap[0] <= t < heading_gap[1]:
            frozen_heading = frozen_heading or (t, kw["heading_rad"], kw["yaw_rate_radps"])
            kw.update(heading_t=frozen_heading[0], heading_rad=frozen_heading[1], yaw_rate_radps=frozen_heading[2])
        if fix_gap and fix_gap[0] <= t < fix_gap[1]:
            frozen_fix = frozen_fix or (t, lat, lon, s.sog, s.cog)
            kw.update(fix_t=frozen_fix[0], lat_deg=frozen_fix[1], lon_deg=frozen_fix[2], sog_mps=frozen_fix[3],
                      cog_rad=frozen_fix[4])
        if engage_at is not None and abs(t - engage_at) < 1e-6:
            assert ap.set_mode("track", t).accepted
        sp = ap.step(Measurements(**kw))
        out.append((t, sp, s))
        if sp.orders:  # else the helm holds midships, the engine as it was
            rudder, rpm = sp.rudder_order_rad, sp.rpm_order
        sim.step(rudder if sp.orders else 0.0, rpm / 60.0)
    return out


def test_in_process_a_heading_gap_sends_the_gear_midships_and_steering_resumes_when_engaged():
    run = run_with_gaps(heading_gap=(20.0, 30.0), engage_at=35.0)
    alerts = [(e.t, e.id, e.state) for _t, sp, _s in run for e in sp.alerts]
    assert alerts == [(pytest.approx(22.0), "heading_lost", ACTIVE), (pytest.approx(30.0), "heading_lost", NORMAL)]
    before = [sp for t, sp, _s in run if 20.0 <= t < 22.0 - 1e-6]
    during = [(sp, s) for t, sp, s in run if 22.0 - 1e-6 <= t < 30.0 - 1e-6]
    assert before and abs(before[-1].rudder_order_rad) > math.radians(0.5)   # steering up to the timeout
    assert len(during) == 80
    assert all(sp.rudder_order_rad == 0.0 and sp.rpm_order == before[-1].rpm_order for sp, _s in during)
    # the gear heads for midships at its rate limit (2.32 deg/s for this ship) from the first order on
    assert abs(during[0][1].delta) - abs(during[-1][1].delta) == pytest.approx(math.radians(2.32) * 7.9, rel=0.05)
    assert all(sp.mode == "standby" for sp, _s in during)
    waiting = [sp for t, sp, _s in run if 30.0 - 1e-6 <= t < 35.0 - 1e-6]   # heading back: still standby
    assert waiting and all(sp.mode == "standby" and not sp.orders for sp in waiting)
    after = [(t, sp) for t, sp, _s in run if t >= 35.0 - 1e-6]
    assert after[0][1].mode == "track" and all(sp.orders for _t, sp in after)
    assert any(abs(sp.rudder_order_rad) > math.radians(0.5) for _t, sp in after[:50])
    assert abs(after[-1][1].xte_m) < abs(run[0][1].xte_m)                  # and it still converges


def test_in_process_a_gnss_gap_is_dead_reckoned_through_with_an_alert_each_way():
    run = run_with_gaps(fix_gap=(20.0, 32.0))
    alerts = [(e.t, e.id, e.state) for _t, sp, _s in run for e in sp.alerts]
    assert alerts == [(pytest.approx(25.0), "position_lost", ACTIVE), (pytest.approx(32.0), "position_lost", NORMAL)]
    flagged = [t for t, sp, _s in run if sp.position_lost]
    assert flagged[0] == pytest.approx(25.0) and flagged[-1] == pytest.approx(31.9)
    # dead reckoning on the last velocity: the estimated XTE stays within a few metres of the truth,
    # and the orders go on (no midships for a lost position)
    errors = [abs(sp.xte_m - s.east) for t, sp, s in run if 20.0 <= t < 32.0]
    assert max(errors) < 5.0
    assert any(abs(sp.rudder_order_rad) > math.radians(0.5) for t, sp, _s in run if 25.0 <= t < 32.0)
