"""The steering monitor and a slow (degraded) gear (autopilot.alarms, "The steering monitor"): a gear
that answers at half its rated rate gives one steering_failure and a lasting steering_degraded, and
is then watched at the rate it has; a jam after that is still raised; a gear back at its rated rate
is rated again. Synthetic gears (ideal and noisy feedback) and the seed route in process."""

import math

import numpy as np
import pytest

from autopilot.alarms import (ACTIVE_UNACKNOWLEDGED, GEAR_MARGIN, GEAR_RATE_FLOOR, GEAR_RESTORE_S,
                              RECTIFIED_UNACKNOWLEDGED, RUDDER_RESOLUTION_RAD,
                              AlertLimits, Supervisor, TrackFacts, slew_rate)
from plant_emulator.sensors import PRESETS

DEG = math.radians(1.0)
RATED = 2.32            # deg/s, the gear's rated rate
LIMIT, DELAY, DT = 5.0, 5.0, 0.1
QUIET = dict(off_track_m=None, off_heading_deg=None, course_difference_deg=None, propulsion_limit_rpm=None,
             low_speed_mps=None, alarm_repeat_s=None, backup_navigator_s=None)
TYPICAL_NOISE_DEG = PRESETS["typical"]["rudder"]["rudder_noise_deg"]
POOR_NOISE_DEG = PRESETS["poor"]["rudder"]["rudder_noise_deg"]


def facts(t, order, rudder):
    return TrackFacts(t=t, mode="track", orders=True, heading_rad=0.0, heading_order_rad=0.0, xte_m=0.0,
                      track_course_rad=0.0, sog_mps=7.0, rudder_order_rad=order, rudder_rad=rudder,
                      rpm_order=100.0, rpm=100.0)


def order_at(t):
    """Hard over to hard over every 40 s: 60 deg slews, each over a minute at half rate."""
    return (30.0 if int(t // 40.0) % 2 == 0 else -30.0) * DEG


def drive(rate_degps, until, *, sup=None, noise_deg=0.0, seed=0, jam_at=None, rudder=0.0, start=0.0):
    """The gear at `rate_degps` (from `jam_at` not at all) after `order_at`, the order through the
    supervisor's fall-back; the feedback with Gaussian noise of `noise_deg`. Returns (sup, events,
    orders given, the rudder's true angle at the end)."""
    sup = sup or Supervisor(limits=AlertLimits(steering_limit_deg=LIMIT, steering_delay_s=DELAY, **QUIET),
                            rudder_rate_radps=RATED * DEG)
    rng = np.random.default_rng(seed)
    events, orders = [], []
    for k in range(int(round((until - start) / DT))):
        t = round(start + k * DT, 6)
        order = sup.limit_rudder(order_at(t))
        orders.append((t, order))
        events += sup.monitor(facts(t, order, rudder + noise_deg * DEG * rng.standard_normal()))
        if jam_at is None or t < jam_at:
            step = rate_degps * DEG * DT
            rudder += max(-step, min(step, order - rudder))
    return sup, events, orders, rudder


def changes(events, alert_id):
    return [(round(e.t, 1), e.state) for e in events if e.id == alert_id and not e.repeat]


def raised(events, alert_id="steering_failure"):
    return [t for t, state in changes(events, alert_id) if state == ACTIVE_UNACKNOWLEDGED]


@pytest.mark.parametrize("noise_deg,seed", [(0.0, 0), (TYPICAL_NOISE_DEG, 1), (TYPICAL_NOISE_DEG, 2),
                                            (POOR_NOISE_DEG, 3)])
def test_a_half_rate_gear_raises_once_is_learned_then_a_jam_is_raised_again(noise_deg, seed):
    """Five hard-over slews at half rate: one steering_failure (the rated model gave one per slew),
    the rate learned near 1.16 deg/s and steering_degraded raised; then the gear jams mid-slew and is
    raised again once the learned model has left it by the limit, within the delay and a tick."""
    sup, ev, orders, rudder = drive(RATED / 2, 200.0, noise_deg=noise_deg, seed=seed)
    first, = raised(ev)
    assert 40.0 > first > DELAY                                   # the first slew, after the delay
    assert [s for _t, s in changes(ev, "steering_failure")] == [ACTIVE_UNACKNOWLEDGED, RECTIFIED_UNACKNOWLEDGED]
    rectified = changes(ev, "steering_failure")[1][0]
    assert changes(ev, "steering_degraded") == [(rectified, ACTIVE_UNACKNOWLEDGED)]
    assert sup.gear_rate_radps == pytest.approx(RATED / 2 * DEG, rel=0.12)
    assert sup.model_rate_radps == pytest.approx((1 - GEAR_MARGIN) * sup.gear_rate_radps)
    detail = next(e.detail for e in ev if e.id == "steering_failure" and e.state == RECTIFIED_UNACKNOWLEDGED)
    assert f"of {RATED:.1f} rated" in detail and ("gear slow: 1.1 deg/s" in detail or "gear slow: 1.2 deg/s" in detail)
    # the order is free after the rectify: hard over reached on every later slew
    assert max(abs(o) for t, o in orders if t > rectified + 1.0) == pytest.approx(30.0 * DEG)
    # a jam 5 s into the next slew (t = 205 s: the rudder on its way from -30 towards +30 deg)
    sup, ev, _orders, _ = drive(RATED / 2, 240.0, sup=sup, noise_deg=noise_deg, seed=seed + 100, jam_at=205.0,
                                rudder=rudder, start=200.0)
    again, = raised(ev)
    apart = LIMIT * DEG / sup.model_rate_radps                    # the learned model 5 deg past the jam
    assert 205.0 + apart < again <= 205.0 + apart + DELAY + 2 * DT + (0.6 if noise_deg else 0.0)
    assert changes(ev, "steering_degraded") == []                 # still slow: the warning stays


@pytest.mark.parametrize("noise_deg,seed", [(0.0, 0), (TYPICAL_NOISE_DEG, 4), (POOR_NOISE_DEG, 5)])
def test_a_gear_back_at_its_rated_rate_drops_the_learned_rate(noise_deg, seed):
    """Learned at half rate on the first slew, the pump is back at 60 s in the middle of the second
    slew: the gear moves at 2.32 deg/s, and within GEAR_RESTORE_S (2 s) of it steering_degraded is
    rectified and the model is rated again; no steering_failure meanwhile."""
    sup, ev, _orders, rudder = drive(RATED / 2, 60.0, noise_deg=noise_deg, seed=seed)
    assert sup.gear_rate_radps is not None and len(raised(ev)) == 1
    sup, ev, _orders, _ = drive(RATED, 100.0, sup=sup, noise_deg=noise_deg, seed=seed + 100, rudder=rudder,
                                start=60.0)
    [(t, state)] = changes(ev, "steering_degraded")
    assert state == RECTIFIED_UNACKNOWLEDGED and 60.0 < t <= 60.0 + GEAR_RESTORE_S + 0.5
    assert sup.gear_rate_radps is None and sup.model_rate_radps == pytest.approx(RATED * DEG)
    assert raised(ev) == []


def test_noise_alone_neither_restores_a_learned_gear_nor_is_learned_at_rated():
    """A learned gear standing still with the poor preset's noise (0.3 deg) for a minute stays
    learned; a healthy gear freed after a jam (its answer at the rated rate) is not learned slow."""
    sup, _ev, _o, rudder = drive(RATED / 2, 60.0)
    learned = sup.gear_rate_radps
    rng = np.random.default_rng(7)
    for k in range(600):     # the order 10 deg off, the rudder held (a lagging gear) and noisy
        t = 60.0 + k * DT
        sup.monitor(facts(t, rudder + 4.0 * DEG, rudder + POOR_NOISE_DEG * DEG * rng.standard_normal()))
    assert sup.gear_rate_radps == learned
    sup, ev, _o, _ = drive(RATED, 38.0, jam_at=3.0)
    sup, ev2, _o, _ = drive(RATED, 60.0, sup=sup, start=38.0, rudder=3.0 * RATED * DEG)  # free again
    assert len(raised(ev)) == 1 and changes(ev2, "steering_failure")[0][1] == RECTIFIED_UNACKNOWLEDGED
    assert sup.gear_rate_radps is None and changes(ev + ev2, "steering_degraded") == []


def test_the_slope_of_noisy_feedback_and_its_error_never_under_the_resolution():
    t = np.arange(20) * DT
    slope, se = slew_rate(list(zip(t, 1.16 * DEG * t)))
    resolution_se = RUDDER_RESOLUTION_RAD / math.sqrt(12.0) / math.sqrt(np.sum((t - t.mean()) ** 2))
    assert slope == pytest.approx(1.16 * DEG) and se == pytest.approx(resolution_se)  # exact line: the resolution
    rng = np.random.default_rng(0)
    slopes = [slew_rate(list(zip(t, 1.16 * DEG * t + 0.3 * DEG * rng.standard_normal(20))))
              for _ in range(200)]
    s, e = np.array(slopes).T
    assert abs(np.mean(s) - 1.16 * DEG) < 0.05 * DEG and np.std(s) == pytest.approx(np.mean(e), rel=0.25)
    assert GEAR_RATE_FLOOR * RATED > 0.5      # the floor: a learned gear still closes 5 deg in 10 s


def test_in_process_steering_pump_lost_raises_one_steering_failure_and_frees_the_order(tmp_path):
    """The seed route with the gear at half rate from 300 s to 600 s: exactly one steering_failure
    raise in 300-600 s (the rated model gave one every 11.6 s), steering_degraded from its rectify,
    and the order not held after it (hard over ordered again)."""
    import pathlib

    from hil.bench.closed_loop import run_in_process
    from hil.wire.scenario import load_scenario

    text = (pathlib.Path(__file__).resolve().parents[1] / "scenarios" / "seed_route.toml").read_text()
    path = tmp_path / "pump.toml"
    path.write_text(text.replace("duration_s = 1800.0", "duration_s = 600.0")
                    + '\n[[faults]]\nkind = "steering_pump_lost"\nstart_s = 300.0\nend_s = 600.0\n')
    result = run_in_process(load_scenario(path))
    alerts = result.metrics["alerts"]
    steering = [(a["t_s"], a["state"]) for a in alerts if a["id"] == "steering_failure" and 300 <= a["t_s"] <= 600]
    assert [s for _t, s in steering] == [ACTIVE_UNACKNOWLEDGED, RECTIFIED_UNACKNOWLEDGED], steering
    rectified = steering[1][0]
    degraded = [(a["t_s"], a["state"]) for a in alerts if a["id"] == "steering_degraded"]
    assert degraded == [(rectified, ACTIVE_UNACKNOWLEDGED)]
    later = [abs(r["rudder_order_deg"]) for r in result.rows if r["t_s"] > rectified + 1.0]
    assert later and max(later) > 34.9          # hard over ordered again: nothing holds the order
