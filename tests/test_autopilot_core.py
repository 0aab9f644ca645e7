"""Autopilot.step end to end on hand-made measurements, and the autopilot's own config file."""

import dataclasses
import math

import pytest

from autopilot.config import autopilot_config_to_toml, load_autopilot_config
from autopilot.core import Autopilot, AutopilotConfig
from autopilot.navigation import Measurements, NavigationConfig
from autopilot.smc import SmcGains
from autopilot.speed import SpeedOrder
from hil.wire.errors import ConfigError
from hil.wire.geodesy import GeoOrigin, to_geodetic

ORIGIN = GeoOrigin(38.8, 122.0)
ROUTE = ((0.0, 0.0), (1000.0, 0.0), (1000.0, 1000.0))


def config(**kw):
    base = dict(waypoints_ne_m=ROUTE, origin=ORIGIN, lpp_m=100.0, rudder_limit_rad=math.radians(35.0), rpm_max=180.0,
                speed=SpeedOrder(mode="rpm", rpm=100.0))
    base.update(kw)
    return AutopilotConfig(**base)


def meas(t, north, east, heading_deg, r=0.0, sog=7.0, cog_deg=None):
    lat, lon = to_geodetic(north, east, ORIGIN)
    return Measurements(t=t, lat_deg=lat, lon_deg=lon, heading_rad=math.radians(heading_deg), yaw_rate_radps=r,
                        sog_mps=sog, cog_rad=math.radians(heading_deg if cog_deg is None else cog_deg))


@pytest.mark.parametrize("kind", ["smc", "pid", "ilos"])
def test_each_controller_steers_back_to_the_track(kind):
    ap = Autopilot(config(controller=kind))
    sp = ap.step(meas(0.0, 100.0, 50.0, 0.0))  # 50 m to starboard of the northbound first leg
    for k in range(1, 30):
        sp = ap.step(meas(0.1 * k, 100.0 + 0.7 * k, 50.0, 0.0))
    assert sp.wp_index == 1 and not sp.reached
    assert sp.xte_m == pytest.approx(50.0, abs=1e-3)
    assert sp.rudder_order_rad < 0  # to port, towards the track
    assert sp.rpm_order == 100.0
    assert sp.track_course_rad == pytest.approx(0.0)
    assert math.degrees(sp.psi_d_rad) > 270.0  # a heading order to port of north


def test_switching_and_reached_through_step():
    # the ship jumps 950 m in a tick: the low-pass fall-back takes each fix as it is (the Kalman filter
    # would blend the jump with its prediction), with the plausibility check's speed limit opened
    # (at its default the jump is refused: test_a_corrupted_fix_is_refused_and_counted)
    ap = Autopilot(config(switch_radius_lpp=1.0, navigation=NavigationConfig(filter="lowpass", max_speed_mps=1e5)))
    assert ap.step(meas(0.0, 950.0, 0.0, 0.0)).wp_index == 2  # inside 1 Lpp of WP1
    sp = ap.step(meas(0.1, 1000.0, 950.0, 90.0))
    assert sp.reached and sp.wp_index == 2


def test_config_validation():
    with pytest.raises(ValueError, match="controller"):
        config(controller="lqr")
    with pytest.raises(ValueError, match="lpp_m"):
        config(lpp_m=-1.0)
    with pytest.raises(ValueError, match="coincide"):
        config(waypoints_ne_m=((0, 0), (0, 0)))


AP_TOML = """
[vessel]
lpp_m = 172.0
rudder_limit_deg = 35.0
rpm_max = 180.0

[origin]
lat_deg = 38.8
lon_deg = 122.0

[route]
waypoints_ne_m = [[0.0, 0.0], [2000.0, 1000.0], [3000.0, 3000.0]]
los_radius_lpp = 3.0
wheel_over = true
turn_radius_m = 430.0

[controller]
kind = "smc"

[controller.smc]
p = 99.0

[controller.ilos.pid]
kp = 3.0

[speed]
mode = "speed"
setpoint_mps = 7.2
feedforward_rpm = 106.3

[wire]
anything = "left to the process engineer"
"""


def test_autopilot_config_file_and_round_trip(tmp_path):
    p = tmp_path / "ap.toml"
    p.write_text(AP_TOML)
    cfg = load_autopilot_config(p)
    assert cfg.lpp_m == 172.0 and cfg.rudder_limit_rad == pytest.approx(math.radians(35.0))
    assert cfg.smc == dataclasses.replace(SmcGains(), p=99.0) and cfg.ilos.pid.kp == 3.0
    assert cfg.wheel_over and cfg.turn_radius_m == 430.0 and cfg.speed.feedforward_rpm == 106.3
    q = tmp_path / "back.toml"
    q.write_text(autopilot_config_to_toml(cfg))
    assert load_autopilot_config(q) == cfg


def test_a_scenario_given_as_autopilot_config_says_how_to_make_one():
    with pytest.raises(ConfigError) as err:
        load_autopilot_config("scenarios/seed_route.toml")
    assert err.value.key == "vessel" and "this is a scenario file" in str(err.value)
    assert "hil autopilot-config scenarios/seed_route.toml -o out/autopilot.toml" in str(err.value)


@pytest.mark.parametrize("old,new,field", [
    ("lpp_m = 172.0\n", "", "vessel.lpp_m"),
    ("p = 99.0", "p = 99.0\nk9 = 1.0", "controller.smc.k9"),
    ("p = 99.0", 'p = "big"', "controller.smc.p"),
    ("kp = 3.0", "kp = -3.0", "controller.ilos.pid.kp"),
    ("feedforward_rpm = 106.3", "feedforward_rpm = 500.0", "speed.feedforward_rpm"),
    ("turn_radius_m = 430.0\n", "", "route.turn_radius_m"),
])
def test_autopilot_config_errors_name_the_field(tmp_path, old, new, field):
    p = tmp_path / "ap.toml"
    p.write_text(AP_TOML.replace(old, new))
    with pytest.raises(ConfigError) as err:
        load_autopilot_config(p)
    assert err.value.key == field and "ap.toml" in str(err.value)


def test_a_corrupted_fix_is_refused_and_counted():
    """A fix no ship can reach (a bit flip in 129025 that decoded into a valid-looking position 900 m
    off) never reaches the guidance: the last accepted fix is handed on and ages, the waypoint stays."""
    ap = Autopilot(config(switch_radius_lpp=1.0, navigation=NavigationConfig(filter="lowpass")))
    fixes = [(0.1 * k, 100.0 + 0.7 * k) for k in range(40)]
    for t, north in fixes[:20]:
        sp = ap.step(dataclasses.replace(meas(t, north, 0.0, 0.0), fix_t=t))
    jumped = dataclasses.replace(meas(2.0, 950.0, 0.0, 0.0), fix_t=2.0)  # inside WP1's switching circle
    sp = ap.step(jumped)
    assert sp.wp_index == 1 and ap.nav.north_m == pytest.approx(fixes[19][1] + 0.7, abs=0.05)
    assert ap.plausibility.stats["implausible_position"] == 1
    for t, north in fixes[21:]:  # good fixes again: accepted, no re-anchoring
        sp = ap.step(dataclasses.replace(meas(t, north, 0.0, 0.0), fix_t=t))
    assert sp.wp_index == 1 and ap.nav.north_m == pytest.approx(fixes[-1][1], abs=1e-6)
    assert ap.plausibility.stats == {"implausible_position": 1, "implausible_velocity": 0,
                                     "implausible_yaw_rate": 0, "position_reanchored": 0, "frozen_position": 0}
    # a SOG no ship makes, a COG across the heading, a rate of turn of 90 deg/s: refused, counted
    t = fixes[-1][0] + 0.1
    ap.step(dataclasses.replace(meas(t, fixes[-1][1] + 0.7, 0.0, 0.0, sog=300.0), fix_t=t))
    ap.step(dataclasses.replace(meas(t + 0.1, fixes[-1][1] + 1.4, 0.0, 0.0, cog_deg=170.0), fix_t=t + 0.1))
    sp = ap.step(meas(t + 0.2, fixes[-1][1] + 2.1, 0.0, 0.0, r=math.radians(90.0)))
    stats = ap.plausibility.stats
    assert stats["implausible_velocity"] == 2 and stats["implausible_yaw_rate"] == 1
    assert abs(ap.nav.yaw_rate_radps) < math.radians(1.0) and ap.nav.sog_mps < 10.0


def test_a_frozen_receiver_is_refused_and_the_position_lost_from_its_last_real_fix():
    """A receiver repeating its last fix (position, SOG, COG) while the SOG says 7 m/s: the repeats
    are refused and counted, the last real fix ages from its own time (position_lost at its timeout,
    dead reckoning meanwhile), and the first fix that moves again is taken; a ship at rest may repeat
    its position."""
    ap = Autopilot(config(navigation=NavigationConfig(filter="lowpass")))
    lost = []
    for k in range(200):
        t = k / 10
        fix_t = float(k // 10)
        north = 100.0 + 7.0 * (4.0 if 4.0 <= fix_t < 12.0 else fix_t)  # frozen at the 4 s fix over 5-11 s
        sp = ap.step(dataclasses.replace(meas(t, north, 0.0, 0.0), fix_t=fix_t))
        lost += [(round(e.t, 1), e.state) for e in sp.alerts if e.id == "position_lost"]
        if t == 11.0:
            assert ap.nav.north_m == pytest.approx(100.0 + 7.0 * 11.0, abs=0.5)   # dead reckoning
    assert lost == [(4.0 + ap.config.position_timeout_s, "active_unacknowledged"), (12.0, "rectified_unacknowledged")]
    assert ap.plausibility.stats["frozen_position"] == 6 and ap.plausibility.stats["position_reanchored"] == 0
    assert ap.nav.north_m == pytest.approx(100.0 + 7.0 * 19.9, abs=0.5)
    ap = Autopilot(config(navigation=NavigationConfig(filter="lowpass")))
    for k in range(100):  # at rest: the same position at every fix, SOG 0
        ap.step(dataclasses.replace(meas(k / 10, 100.0, 0.0, 0.0, sog=0.0), fix_t=float(k // 10)))
    assert ap.plausibility.stats["frozen_position"] == 0


def test_a_jump_that_stays_is_accepted_after_the_reanchor_time():
    """A receiver really elsewhere (an offset that persists): refused, the fix ages (position lost
    after its timeout), and after position_reanchor_s the new position is taken."""
    nav = NavigationConfig(filter="lowpass", position_reanchor_s=10.0)
    ap = Autopilot(config(navigation=nav))
    lost = []
    for k in range(300):
        t = k / 10
        fix_t = float(k // 10)  # 1 Hz fixes, 2 km further north from 5 s on
        north = 100.0 + 7.0 * fix_t + (2000.0 if fix_t >= 5.0 else 0.0)
        sp = ap.step(dataclasses.replace(meas(t, north, 0.0, 0.0), fix_t=fix_t))
        lost += [(e.t, e.state) for e in sp.alerts if e.id == "position_lost"]
    assert ap.plausibility.stats["position_reanchored"] == 1
    assert ap.plausibility.stats["implausible_position"] == 11  # the fixes at 5..15 s, the last taken
    assert [s for _t, s in lost] == ["active_unacknowledged", "rectified_unacknowledged"]
    assert lost[0][0] == pytest.approx(4.0 + ap.config.position_timeout_s, abs=0.15)
    assert lost[1][0] == pytest.approx(15.0, abs=0.15)
    assert ap.nav.north_m == pytest.approx(100.0 + 7.0 * 29.9 + 2000.0, abs=1.0)


def test_the_tick_records_are_the_dataclasses_their_init_would_build():
    # Autopilot.step writes its records' fields at once (alarms.frozen_record): every field
    # set on the instance, equal to (and hashing as) what the dataclass's own __init__ builds
    from autopilot.alarms import TrackFacts
    from autopilot.core import Setpoints
    from autopilot.guidance import GuidanceOutput
    from autopilot.navigation import NavState

    seen = []
    for nav_config in (NavigationConfig(), NavigationConfig(filter="kalman", gnss_position_noise_m=1.5, wave_filter=True)):
        ap = Autopilot(config(navigation=nav_config))  # the low-pass estimator's NavState, the Kalman filter's
        monitor = ap.supervisor.monitor
        ap.supervisor.monitor = lambda facts, monitor=monitor: (seen.append(facts), monitor(facts))[1]
        for k in range(3):
            sp = ap.step(meas(float(k), 10.0 * k, 0.0, 26.0))
            check_records(((sp, Setpoints), (seen[-1], TrackFacts), (ap.nav, NavState),
                           (ap.guidance_output, GuidanceOutput)))


def check_records(pairs):
    for record, cls in pairs:
        names = {f.name for f in dataclasses.fields(cls)}
        assert set(vars(record)) == names
        rebuilt = cls(**{n: getattr(record, n) for n in names})
        assert rebuilt == record and hash(rebuilt) == hash(record) and type(record) is cls
