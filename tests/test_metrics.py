"""Track metrics on synthetic records with hand-computed answers, and the states.csv/metrics.json
round trip."""

import json
import math

import pytest

from hil.bench.metrics import CIRCLE_TOLERANCE_M, compute_metrics, count_reversals, settled_start
from hil.wire.records import STATE_COLUMNS, read_states_csv, write_metrics_json, write_states_csv

ROUTE = [(0.0, 0.0), (1000.0, 0.0), (1000.0, 1000.0)]  # north, then 90 deg to starboard (east)


def row(t, north, east, wp, rudder=0.0, r=0.0):
    base = dict.fromkeys(STATE_COLUMNS, 0.0)
    base.update(t_s=t, north_m=north, east_m=east, wp_index=wp, rudder_deg=rudder, r_degps=r)
    return base


def synthetic():
    rows = []
    for t in range(100):  # leg 1: 5 m to starboard of the northbound track, rudder dithering 0/1 deg
        rows.append(row(float(t), 10.0 * t, 5.0, 1, rudder=float(t % 2)))
    for t in range(100, 200):  # leg 2: 20 m north (port, the outside of the turn) of the eastbound track
        rows.append(row(float(t), 1020.0, 10.0 * (t - 100), 2))
    return rows


def test_count_reversals_with_hysteresis():
    assert count_reversals([0, 1, 0, 1, 0], 0.5) == 3
    assert count_reversals([0, 1, 0, 1, 0], 2.0) == 0
    assert count_reversals([0, 0.3, 0, 0.3, 0], 0.5) == 0
    assert count_reversals([0, 2, 4, 3, 1, 5], 0.5) == 2  # up, down, up
    assert count_reversals([], 0.5) == 0


def test_settled_start_needs_a_clean_window():
    t = [float(i) for i in range(200)]
    r = [1.0 if i < 50 else 0.0 for i in range(200)]
    assert settled_start(t, r, [0.0] * 200) == 50
    assert settled_start(t, [1.0] * 200, [0.0] * 200) is None
    assert settled_start(t[:50], [0.0] * 50, [0.0] * 50) is None  # shorter than the 60 s window


def test_metrics_hand_values():
    m = compute_metrics(synthetic(), ROUTE, lpp=100.0, switch_radius_m=30.0)
    assert m["max_abs_xte_m"] == pytest.approx(20.0)
    leg1, leg2 = m["legs"]
    assert leg1["steady_xte_m"] == pytest.approx(5.0)  # + = starboard
    assert leg2["steady_xte_m"] == pytest.approx(-20.0)
    assert leg2["course_change_deg"] == pytest.approx(90.0)
    assert leg2["max_turn_overshoot_m"] == pytest.approx(20.0)  # outside of a starboard turn = port
    assert m["max_turn_overshoot_m"] == pytest.approx(20.0)
    assert m["max_abs_xte_after_turn_m"] == pytest.approx(20.0)
    assert leg1["settled_from_s"] == 0.0 and leg2["settled_from_s"] == 101.0
    # RMS over the settled samples: 100 at 5 m and 99 at 20 m
    assert m["rms_xte_settled_m"] == pytest.approx(math.sqrt((100 * 25 + 99 * 400) / 199))
    # 98 reversals in leg 1's 99 settled seconds, none in leg 2's 98
    assert leg1["rudder_reversals_per_min"] == pytest.approx(98 / (99 / 60))
    assert m["rudder_reversals_per_min"] == pytest.approx(98 / (197 / 60))
    assert m["total_rudder_travel_deg"] == pytest.approx(100.0)
    assert m["closest_approach_m"][1] == pytest.approx(math.hypot(10.0, 5.0))
    assert m["closest_approach_m"][2] == pytest.approx(math.hypot(20.0, 10.0))
    assert m["reached"] and m["entered_all_circles"]
    assert m["duration_s"] == pytest.approx(198.0)  # first sample within 30 m of the last waypoint


def test_not_reached_when_the_circle_is_missed():
    m = compute_metrics(synthetic(), ROUTE, lpp=100.0, switch_radius_m=15.0)
    assert not m["reached"] and not m["entered_all_circles"]
    assert m["duration_s"] == pytest.approx(199.0)


def test_the_circle_tests_allow_the_positions_wire_resolution_and_no_more():
    """The autopilot decides arrival on the position as 129025 carries it (1e-7 deg, about 1 cm): a
    ship it saw inside the circle may truly be millimetres outside, and that still counts (campaign
    run 0 of seed_current_mc ended 3 mm outside the 1 Lpp circle). A decimetre outside does not."""
    closest = compute_metrics(synthetic(), ROUTE, lpp=100.0, switch_radius_m=100.0)["closest_approach_m"][-1]
    just_outside = compute_metrics(synthetic(), ROUTE, lpp=100.0, switch_radius_m=closest - 0.003)
    assert just_outside["reached"] and just_outside["entered_all_circles"]
    outside = compute_metrics(synthetic(), ROUTE, lpp=100.0, switch_radius_m=closest - CIRCLE_TOLERANCE_M - 0.05)
    assert not outside["reached"]


def test_a_turn_that_closes_the_track_without_crossing_its_course_is_complete_within_a_degree():
    """After the starboard turn the ship is 300 m inside the corner (south of the eastbound leg) and
    closes the track as a current setting it onto the track makes it: XTE 300 exp(-t/100) m at 10 m/s
    east, so its COG stays left of the track course for ever. The turn is complete when the COG is
    within 1 deg of the course (t = 284 s, XTE 17.5 m), not never (which reported the 300 m offset
    at the switch as the error after the turn)."""
    rows = [row(float(t), 7.0 * t, 0.0, 1) for t in range(100)]  # the switch 300 m before the corner
    for t in range(100, 700):
        rows.append(row(float(t), 1000.0 - 300.0 * math.exp(-(t - 100) / 100.0), 10.0 * (t - 100), 2))
    m = compute_metrics(rows, ROUTE, lpp=100.0)
    assert m["max_turn_overshoot_m"] == 0.0
    assert m["max_abs_xte_after_turn_m"] == pytest.approx(300.0 * math.exp(-2.84), rel=0.03)  # ~17.5 m
    assert m["legs"][1]["max_abs_xte_m"] == pytest.approx(300.0, rel=1e-6)


def test_states_csv_round_trip_and_strict_metrics_json(tmp_path):
    rows = synthetic()[:3]
    rows[0]["lat_deg"] = 38.123456789
    write_states_csv(tmp_path / "states.csv", rows)
    header = (tmp_path / "states.csv").read_text().splitlines()[0]
    assert header == ",".join(STATE_COLUMNS)
    back = read_states_csv(tmp_path / "states.csv")
    assert len(back) == 3 and back[0]["lat_deg"] == pytest.approx(38.123456789, abs=1e-9)
    assert back[2]["north_m"] == pytest.approx(20.0) and isinstance(back[0]["wp_index"], int)
    write_metrics_json(tmp_path / "metrics.json", {"a": math.nan, "b": [1.0, math.inf]})
    assert json.loads((tmp_path / "metrics.json").read_text()) == {"a": None, "b": [1.0, None]}


def test_settling_waits_for_the_xte_transient_and_speed_error_is_measured_on_settled_samples():
    """One northbound leg at 8 m/s; XTE 10 m closing at 0.125 m/s until t = 80 s (COG within
    1 deg, r = 0: the motion conditions hold from t = 0). The 3 m XTE band over 60 s first holds
    from t = 56 s (XTE 3.0 m, reaching 0 at 80 s), so the settled part starts there."""
    route = [(0.0, 0.0), (2000.0, 0.0)]
    rows = [row(float(t), 8.0 * t, max(0.0, 10.0 - 0.125 * t), 1) for t in range(200)]
    t = [r["t_s"] for r in rows]
    xte = [r["east_m"] for r in rows]
    assert settled_start(t, [0.0] * 200, [0.5] * 200) == 0  # motion only
    assert settled_start(t, [0.0] * 200, [0.5] * 200, xte_m=xte) == 56
    assert settled_start(t, [0.0] * 200, [0.5] * 200, xte_m=xte, xte_spread_m=1.0) == 72
    m = compute_metrics(rows, route, lpp=100.0, switch_radius_m=30.0, speed_setpoint_mps=8.1)
    leg = m["legs"][0]
    assert leg["settled_from_s"] == 56.0
    assert leg["max_abs_xte_settled_m"] == pytest.approx(3.0)
    assert leg["mean_xte_settled_m"] == pytest.approx(sum(xte[56:]) / 144)
    # SOG is 8 m/s (8.001 while closing): the largest settled error is 0.1 m/s
    assert m["max_abs_speed_error_settled_mps"] == pytest.approx(0.1, abs=1e-9)
    assert m["speed_setpoint_mps"] == 8.1
    assert math.isnan(compute_metrics(rows, route, lpp=100.0)["max_abs_speed_error_settled_mps"])


# --- rudder wear -------------------------------------------------------------------------------

def _wear(t, rudder, order, settled=None, rate=None):
    from hil.bench.metrics import rudder_wear

    settled = [True] * len(t) if settled is None else settled
    return rudder_wear(t, rudder, order, settled, rate)


def test_rudder_travel_per_hour_of_a_triangle_wave():
    import numpy as np

    t = np.arange(0.0, 1800.0, 0.1)            # half an hour
    rudder = 2.0 * np.abs(((t / 10.0) % 2.0) - 1.0)   # 0..2 deg and back every 20 s: 4 deg per 20 s
    m = _wear(t, rudder, rudder)
    assert m["rudder_travel_per_hour_deg"] == pytest.approx(4.0 * 3600 / 20.0, rel=0.01)


def test_share_of_time_at_the_rate_limit():
    import numpy as np

    t = np.arange(0.0, 100.0, 0.1)
    rate = 2.32
    # 30 s slewing at the gear's rate (hard over and back), then 70 s still
    rudder = np.where(t < 15.0, rate * t, np.where(t < 30.0, rate * (30.0 - t), 0.0))
    m = _wear(t, rudder, rudder, rate=rate)
    assert m["rudder_rate_limited_share"] == pytest.approx(0.30, abs=0.01)
    slow = _wear(t, 0.5 * rudder, 0.5 * rudder, rate=rate)   # half the rate: never at the limit
    assert slow["rudder_rate_limited_share"] == 0.0
    assert math.isnan(_wear(t, rudder, rudder)["rudder_rate_limited_share"])   # no rate given


def test_high_frequency_part_of_the_order_keeps_the_waves_and_drops_the_steering():
    import numpy as np

    t = np.arange(0.0, 3000.0, 0.1)
    slow = 5.0 * np.sin(2 * np.pi * t / 300.0)          # track keeping: a 300 s period
    fast = 1.0 * np.sin(2 * np.pi * t / 8.0)            # rudder answering 8 s waves
    m_slow = _wear(t, slow, slow)
    m_both = _wear(t, slow + fast, slow + fast)
    assert m_slow["rudder_order_hf_rms_deg"] < 0.02              # 0.0033 Hz: 1e-4 of it passes
    x = (1 / 8.0) / 0.05
    gain = x * x / math.sqrt(1.0 + x ** 4)                   # 2nd-order Butterworth at 2.5 corners ...
    assert m_both["rudder_order_hf_rms_deg"] == pytest.approx(gain ** 2 / math.sqrt(2.0), rel=0.01)  # ... twice
    # only the settled samples count
    settled = t > 1500.0
    fast_late = np.where(settled, fast, 3.0 * fast)
    assert _wear(t, slow, slow + fast_late, settled)["rudder_order_hf_rms_deg"] == pytest.approx(
        gain ** 2 / math.sqrt(2.0), rel=0.02)
    assert math.isnan(_wear(t, slow, slow, [False] * len(t))["rudder_order_hf_rms_deg"])


def test_compute_metrics_carries_the_wear_keys():
    m = compute_metrics(synthetic(), ROUTE, lpp=100.0, switch_radius_m=30.0, rudder_rate_degps=2.32)
    for key in ("rudder_travel_per_hour_deg", "rudder_rate_limited_share", "rudder_order_hf_rms_deg"):
        assert key in m
    assert m["rudder_travel_per_hour_deg"] == pytest.approx(m["total_rudder_travel_deg"] / (199.0 / 3600.0))
