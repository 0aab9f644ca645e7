"""The navigation Kalman filter (autopilot.navigation.NavigationFilter) on seeded noisy sensors: it
converges from a wrong start, handles latency and missing fixes, rejects a 50 m GNSS jump with the
`gnss_rejected` alert, and its [navigation] table is checked by name."""

import math

import numpy as np
import pytest

from autopilot.config import navigation_from_table
from autopilot.navigation import Measurements, NavigationConfig, NavigationFilter, make_navigation
from hil.wire.errors import ConfigError
from hil.wire.geodesy import GeoOrigin, to_geodetic

ORIGIN = GeoOrigin(38.8, 122.0)
U, CHI = 7.2, math.radians(30.0)
TYPICAL = NavigationConfig(filter="kalman", gnss_position_noise_m=1.5, gnss_sog_noise_mps=0.05, gnss_cog_noise_deg=0.5,
                           gnss_latency_s=0.2, heading_noise_deg=0.1, yaw_rate_noise_degps=0.01)


def truth(t, r=0.0):
    """A ship at U on course CHI (turning at r about the start when r != 0), no drift."""
    if r == 0.0:
        return U * t * math.cos(CHI), U * t * math.sin(CHI), CHI
    psi = CHI + r * t
    radius = U / r
    return (radius * (math.sin(psi) - math.sin(CHI)), radius * (math.cos(CHI) - math.cos(psi)), psi)


def sensors(seed, duration_s, r=0.0, latency_s=0.2, jump=None, fix_every=10, gaps=()):
    """10 Hz ticks: gyro every tick, GNSS at 1 Hz (every `fix_every` ticks) `latency_s` old, noise as
    TYPICAL; `jump`: (start_s, end_s, metres north) added to the fixes in that window."""
    rng = np.random.default_rng(seed)
    fix = None
    for k in range(int(duration_s * 10) + 1):
        t = 0.1 * k
        if k % fix_every == 0 and not any(a <= t < b for a, b in gaps):
            n, e, psi = truth(t - latency_s, r)
            n, e = n + rng.normal(0, 1.5), e + rng.normal(0, 1.5)
            if jump and jump[0] <= t < jump[1]:
                n += jump[2]
            course = psi + rng.normal(0, math.radians(0.5))
            fix = (t, *to_geodetic(n, e, ORIGIN), U + rng.normal(0, 0.05), course % (2 * math.pi))
        _, _, psi = truth(t, r)
        yield t, Measurements(t=t, lat_deg=fix[1], lon_deg=fix[2], heading_rad=(psi + rng.normal(0, math.radians(0.1))) % (2 * math.pi),
                              yaw_rate_radps=r + rng.normal(0, math.radians(0.01)), sog_mps=fix[3], cog_rad=fix[4],
                              fix_t=fix[0])


def errors(state, t, r=0.0):
    n, e, psi = truth(t, r)
    return (math.hypot(state.north_m - n, state.east_m - e), abs(math.remainder(state.heading_rad - psi, 2 * math.pi)),
            math.hypot(state.vn_mps - U * math.cos(psi), state.ve_mps - U * math.sin(psi)))


def test_converges_from_a_wrong_start():
    """Started 80 m off, 2 m/s and 10 deg wrong: within 60 s position < 3 m, heading < 0.3 deg,
    velocity < 0.15 m/s, and it stays there (the last 60 s of 180)."""
    f = NavigationFilter(ORIGIN, TYPICAL)
    f.set_state(0.0, 60.0, -50.0, U * math.cos(CHI) + 1.5, U * math.sin(CHI) - 1.3, CHI + math.radians(10.0), 0.0)
    worst = [0.0, 0.0, 0.0]
    first = None
    for t, m in sensors(1, 180.0):
        s = f.update(m)
        if t == 0.0:
            first = errors(s, t)
        if t >= 60.0:
            worst = [max(w, e) for w, e in zip(worst, errors(s, t))]
    assert first[0] > 70.0
    assert worst[0] < 3.0 and math.degrees(worst[1]) < 0.3 and worst[2] < 0.15
    assert f.stats["gnss_rejected"] == 0


def test_smooths_noise_and_follows_a_turn_with_latency():
    """Steady 0.5 deg/s turn, GNSS 1 Hz with 0.2 s latency: the estimate is far better than a fix
    (position RMS < 0.7 m against 1.5 m per axis), heading within 0.05 deg RMS, yaw rate within
    0.003 deg/s RMS, and the latency leaves no bias along the track (|mean| < 0.3 m)."""
    r = math.radians(0.5)
    f = NavigationFilter(ORIGIN, TYPICAL)
    pos, hdg, rate, along = [], [], [], []
    for t, m in sensors(2, 300.0, r=r):
        s = f.update(m)
        if t >= 60.0:
            n, e, psi = truth(t, r)
            pos.append(math.hypot(s.north_m - n, s.east_m - e))
            hdg.append(math.remainder(s.heading_rad - psi, 2 * math.pi))
            rate.append(s.yaw_rate_radps - r)
            along.append((s.north_m - n) * math.cos(psi) + (s.east_m - e) * math.sin(psi))
    rms = lambda x: float(np.sqrt(np.mean(np.square(x))))
    assert rms(pos) < 0.7
    assert math.degrees(rms(hdg)) < 0.05
    assert math.degrees(rms(rate)) < 0.003
    assert abs(np.mean(along)) < 0.3


def test_missing_fixes_are_predicted():
    """A 20 s GNSS gap on a straight run: dead reckoning on the filtered velocity keeps the position
    within 3 m, and the fixes are taken again afterwards (none rejected)."""
    f = NavigationFilter(ORIGIN, TYPICAL)
    worst = 0.0
    for t, m in sensors(3, 120.0, gaps=((60.0, 80.0),)):
        s = f.update(m)
        if 60.0 <= t < 85.0:
            worst = max(worst, errors(s, t)[0])
    assert worst < 3.0
    assert f.stats["gnss_rejected"] == 0
    assert errors(s, 120.0)[0] < 2.0


def test_rejects_a_50_m_jump_with_the_alert():
    """Fixes 50 m north from 100 s to 115 s (multipath): every one rejected, the position estimate
    stays within 3 m, one `gnss_rejected` alert after `gate_alert_s` (5 s) and its all-clear when the
    fixes agree again; no reset (shorter than `gate_reset_s`)."""
    f = NavigationFilter(ORIGIN, TYPICAL)
    events, worst = [], 0.0
    for t, m in sensors(4, 160.0, jump=(100.0, 115.0, 50.0)):
        s = f.update(m)
        events += f.take_alerts()
        if t >= 95.0:
            worst = max(worst, errors(s, t)[0])
    assert f.stats["gnss_rejected"] == 15
    assert f.stats["gnss_resets"] == 0
    assert worst < 3.0
    assert [(e.id, e.state) for e in events] == [("gnss_rejected", "active"), ("gnss_rejected", "normal")]
    assert events[0].t == pytest.approx(105.0) and events[0].severity == "warning"
    assert events[1].t == pytest.approx(115.0)
    assert len(events[0].text) <= 50


def test_a_single_jump_is_counted_without_an_alert():
    f = NavigationFilter(ORIGIN, TYPICAL)
    events = []
    for t, m in sensors(5, 80.0, jump=(50.0, 50.5, 50.0)):
        f.update(m)
        events += f.take_alerts()
    assert f.stats["gnss_rejected"] == 1 and events == []


def test_a_persistent_offset_is_taken_after_the_reset_time():
    """The receiver really moved 50 m (a datum change): after `gate_reset_s` the filter takes the
    fixes again (counted, alerted) instead of steering on its own estimate for ever."""
    f = NavigationFilter(ORIGIN, TYPICAL)
    events = []
    for t, m in sensors(6, 150.0, jump=(60.0, 1e9, 50.0)):
        s = f.update(m)
        events += f.take_alerts()
    assert f.stats["gnss_resets"] == 1
    n, e, _ = truth(150.0)
    assert math.hypot(s.north_m - (n + 50.0), s.east_m - e) < 3.0
    assert [(e.state, round(e.t)) for e in events][:1] == [("active", 65)]
    assert any(e.state == "normal" and e.t == pytest.approx(90.0) for e in events)


def test_ideal_sensors_pass_through():
    """No declared noise: the estimate is the measurement (the gains are ~1)."""
    f = NavigationFilter(ORIGIN)
    for k in range(50):
        t = 0.1 * k
        n, e, psi = truth(t, math.radians(0.3))
        lat, lon = to_geodetic(n, e, ORIGIN)
        s = f.update(Measurements(t=t, lat_deg=lat, lon_deg=lon, heading_rad=psi, yaw_rate_radps=math.radians(0.3),
                                  sog_mps=U, cog_rad=psi))
    assert errors(s, t, math.radians(0.3))[0] < 0.01
    assert s.yaw_rate_radps == pytest.approx(math.radians(0.3), rel=1e-3)
    assert s.heading_rad == pytest.approx(psi, abs=1e-6)


def test_wave_filter_removes_the_wave_frequency_heading():
    """Heading oscillating 0.5 deg at a 12 s encounter period on a straight run: with the wave state
    the low-frequency heading keeps < 0.1 deg of it, and the period tracker finds 12 s within 15 %."""
    cfg = NavigationConfig(filter="kalman", heading_noise_deg=0.1, yaw_rate_noise_degps=0.01, wave_filter=True, wave_period_s=9.0,
                           wave_heading_sigma_deg=0.4)
    f = NavigationFilter(ORIGIN, cfg)
    w = 2 * math.pi / 12.0
    rng = np.random.default_rng(7)
    lf = []
    for k in range(6001):
        t = 0.1 * k
        n, e, psi = truth(t)
        lat, lon = to_geodetic(n, e, ORIGIN)
        wave = math.radians(0.5) * math.sin(w * t)
        s = f.update(Measurements(t=t, lat_deg=lat, lon_deg=lon, heading_rad=psi + wave + rng.normal(0, math.radians(0.1)),
                                  yaw_rate_radps=math.radians(0.5) * w * math.cos(w * t) + rng.normal(0, math.radians(0.01)),
                                  sog_mps=U, cog_rad=psi))
        if t > 300.0:
            lf.append(math.remainder(s.heading_rad - psi, 2 * math.pi))
    assert math.degrees(float(np.std(lf))) < 0.1
    assert f.sea_state()["wave_period_s"] == pytest.approx(12.0, rel=0.15)


def test_lowpass_fallback_and_kinds():
    from autopilot.navigation import NavigationEstimator

    assert isinstance(make_navigation(ORIGIN, NavigationConfig(filter="kalman")), NavigationFilter)
    assert isinstance(make_navigation(ORIGIN), NavigationEstimator)  # the default until the filter is tuned
    with pytest.raises(ValueError, match="filter"):
        NavigationConfig(filter="ekf")


@pytest.mark.parametrize("table, field", [({"filter": "ekf"}, "navigation.filter"),
                                          ({"gnss_position_noise_m": -1.0}, "navigation.gnss_position_noise_m"),
                                          ({"heading_noise": 0.1}, "navigation.heading_noise"),
                                          ({"wave_filter": 1}, "navigation.wave_filter"),
                                          ({"gate_probability": 1.5}, "navigation.gate_probability")])
def test_navigation_table_errors_name_the_field(table, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        navigation_from_table(table, "autopilot.toml")


def hard_over_errors(yaw_model_uncertainty, seed=3):
    """The wave filter with the rudder model through a hard-over turn (35 deg for 60 s, -35 deg for
    40 s, then midships) of a ship that turns at 60 % of what the linear model says (as the plant's
    hull does at 35 deg), calm water, typical sensors: the largest wave-state heading and the largest
    low-frequency heading error (deg) after the first 5 s."""
    import dataclasses

    k_model, t_model = 0.09, 110.0
    cfg = dataclasses.replace(TYPICAL, wave_filter=True, nomoto_k_per_s=k_model, nomoto_t_s=t_model,
                              yaw_model_uncertainty=yaw_model_uncertainty)
    f = NavigationFilter(ORIGIN, cfg)
    rng = np.random.default_rng(seed)
    n = e = 0.0
    psi, r = CHI, 0.0
    worst_wave = worst_psi = 0.0
    fix = None
    for k in range(2001):
        t = 0.1 * k
        delta = math.radians(35.0) if t < 60 else (math.radians(-35.0) if t < 100 else 0.0)
        if k % 10 == 0:
            fix = (t, *to_geodetic(n + rng.normal(0, 1.5), e + rng.normal(0, 1.5), ORIGIN))
        s = f.update(Measurements(t=t, lat_deg=fix[1], lon_deg=fix[2],
                                  heading_rad=(psi + rng.normal(0, math.radians(0.1))) % (2 * math.pi),
                                  yaw_rate_radps=r + rng.normal(0, math.radians(0.01)), rudder_rad=delta, fix_t=fix[0]))
        if t > 5:
            worst_wave = max(worst_wave, abs(s.heading_wave_rad))
            worst_psi = max(worst_psi, abs(math.remainder(s.heading_rad - psi, 2 * math.pi)))
        r += 0.1 * (0.6 * k_model * delta - r) / t_model
        psi += 0.1 * r
        n, e = n + 0.1 * U * math.cos(psi), e + 0.1 * U * math.sin(psi)
    return math.degrees(worst_wave), math.degrees(worst_psi)


def test_a_hard_over_turn_is_not_taken_for_waves_with_the_model_uncertainty():
    # without it the model's over-predicted turn goes to the wave states (the seaway row's weaving)
    wave, psi = hard_over_errors(0.0)
    assert wave > 1.5 and psi > 1.5
    # with the yaw acceleration uncertain by 3x the model's own, it goes to the yaw rate
    wave, psi = hard_over_errors(3.0)
    assert wave < 0.3 and psi < 0.3
