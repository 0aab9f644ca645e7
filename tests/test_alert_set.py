"""The alert set of a track control system (autopilot.alarms): every id raised at its time, in the
IEC 62923 states, acknowledged and rectified; the repeats and the back-up navigator alarm; the
steering fall-back; driven by synthetic timestamps (pure, no plant)."""

import math

import pytest

from autopilot.alarms import (ACTIVE_ACKNOWLEDGED, ACTIVE_UNACKNOWLEDGED, ALERTS, NORMAL, RECTIFIED_UNACKNOWLEDGED,
                              AlertLimits, Supervisor, TrackFacts, alert_records)

DEG = math.radians(1.0)


def facts(t, **kw):
    base = dict(t=t, mode="track", orders=True, heading_rad=0.0, heading_order_rad=0.0, xte_m=0.0,
                track_course_rad=0.0, sog_mps=7.0, rudder_order_rad=0.0, rudder_rad=0.0, rpm_order=100.0, rpm=100.0)
    base.update(kw)
    return TrackFacts(**base)


def run(sup, until, make, dt=0.1, start=0.0):
    """Monitor from `start` to `until` with `make(t) -> TrackFacts`: the events, in order."""
    events = []
    for k in range(int(round((until - start) / dt))):
        t = round(start + k * dt, 6)
        events += sup.monitor(make(t))
    return events


def changes(events, alert_id):
    return [(round(e.t, 1), e.state) for e in events if e.id == alert_id and not e.repeat]


# ------------------------------------------------------------------ the states

def test_states_acknowledged_while_active_then_normal_when_rectified():
    sup = Supervisor(limits=AlertLimits(off_track_m=50.0, alarm_repeat_s=None, backup_navigator_s=None))
    ev = run(sup, 10.0, lambda t: facts(t, xte_m=60.0 if 2.0 <= t < 6.0 else 0.0))
    assert changes(ev, "off_track") == [(2.0, ACTIVE_UNACKNOWLEDGED), (6.0, RECTIFIED_UNACKNOWLEDGED)]
    assert sup.state_of("off_track") == RECTIFIED_UNACKNOWLEDGED
    [ack] = sup.acknowledge(10.0, "off_track")
    assert (ack.state, sup.state_of("off_track")) == (NORMAL, NORMAL)
    assert sup.acknowledge(10.1, "off_track") == ()                      # nothing waits: nothing happens
    assert sup.take_events() == (ack,)                                   # what the next tick reports
    ev = run(sup, 12.0, lambda t: facts(t, xte_m=60.0), start=11.0)
    [ack] = sup.acknowledge(12.0)                                         # all: the active one
    assert ack.id == "off_track" and ack.state == ACTIVE_ACKNOWLEDGED
    ev += run(sup, 20.0, lambda t: facts(t, xte_m=60.0 if t < 15.0 else 0.0), start=12.0)
    assert changes(ev, "off_track") == [(11.0, ACTIVE_UNACKNOWLEDGED), (12.0, ACTIVE_ACKNOWLEDGED),
                                        (15.0, NORMAL)]  # acknowledged: straight to normal


def test_an_acknowledgement_between_ticks_reaches_the_next_tick_and_the_records_skip_repeats():
    sup = Supervisor(limits=AlertLimits(off_track_m=50.0, alarm_repeat_s=2.0, backup_navigator_s=None))
    ev = run(sup, 5.0, lambda t: facts(t, xte_m=60.0))
    repeats = [round(e.t, 1) for e in ev if e.repeat]
    assert repeats == [2.0, 4.0] and all(e.state == ACTIVE_UNACKNOWLEDGED for e in ev if e.repeat)
    sup.acknowledge(5.05, "off_track")
    [ack, *_] = sup.monitor(facts(5.1, xte_m=60.0))
    assert (ack.t, ack.state) == (5.05, ACTIVE_ACKNOWLEDGED)
    assert not any(e.repeat for e in run(sup, 12.0, lambda t: facts(t, xte_m=60.0), start=5.2))  # acknowledged: quiet
    assert [r["state"] for r in alert_records(ev + [ack])] == [ACTIVE_UNACKNOWLEDGED, ACTIVE_ACKNOWLEDGED]
    assert set(alert_records([ack])[0]) == {"t_s", "id", "severity", "state", "text"}


def test_an_unacknowledged_alarm_calls_the_backup_navigator_and_an_acknowledgement_ends_it():
    sup = Supervisor(limits=AlertLimits(off_track_m=50.0, alarm_repeat_s=None, backup_navigator_s=30.0))
    ev = run(sup, 31.0, lambda t: facts(t, xte_m=60.0))
    assert changes(ev, "backup_navigator") == [(30.0, ACTIVE_UNACKNOWLEDGED)]
    assert ALERTS["backup_navigator"].severity == "alarm"
    events = sup.acknowledge(31.0, "off_track")
    assert [(e.id, e.state) for e in events] == [("off_track", ACTIVE_ACKNOWLEDGED),
                                                 ("backup_navigator", RECTIFIED_UNACKNOWLEDGED)]
    sup.acknowledge(31.1, "backup_navigator")
    assert sup.state_of("backup_navigator") == NORMAL


def test_warnings_neither_repeat_nor_escalate():
    sup = Supervisor(limits=AlertLimits(low_speed_mps=2.0, low_speed_delay_s=0.0, alarm_repeat_s=1.0,
                                        backup_navigator_s=1.0))
    ev = run(sup, 10.0, lambda t: facts(t, sog_mps=1.0))
    assert [(e.id, e.state, e.repeat) for e in ev] == [("low_speed", ACTIVE_UNACKNOWLEDGED, False)]


# ------------------------------------------------------------------ each id

QUIET = dict(alarm_repeat_s=None, backup_navigator_s=None)


@pytest.mark.parametrize("alert_id, limits, bad, raised_at", [
    ("off_track", dict(off_track_m=50.0), dict(xte_m=-55.0), 5.0),
    ("off_heading", dict(off_heading_deg=20.0, off_heading_delay_s=30.0), dict(heading_rad=25 * DEG), 35.0),
    ("course_difference", dict(course_difference_deg=45.0, course_difference_delay_s=60.0),
     dict(heading_rad=50 * DEG, heading_order_rad=50 * DEG), 65.0),
    ("propulsion_failure", dict(propulsion_limit_rpm=10.0, propulsion_delay_s=30.0), dict(rpm=0.0), 35.0),
    ("low_speed", dict(low_speed_mps=1.0, low_speed_delay_s=10.0), dict(sog_mps=0.5), 15.0),
    ("wheel_over", {}, dict(wheel_over=True), 5.0),
    ("end_of_track", {}, dict(end_of_track=True), 5.0),
    ("plant_link_lost", dict(plant_link_timeout_s=3.0), None, 8.0),
])
def test_each_alert_raised_at_its_time_acknowledged_and_cleared(alert_id, limits, bad, raised_at):
    """The condition from t = 5 s to 100 s: raised at its time (the limit, then the delay), in
    active-unacknowledged; acknowledged at 101 s, active-acknowledged; gone at 110 s: normal."""
    sup = Supervisor(limits=AlertLimits(**limits, **QUIET))

    def make(t):
        if 5.0 <= t < 110.0:
            if bad is None:  # plant link: nothing since 5 s
                return facts(t, last_input_t=5.0, rudder_t=5.0)
            return facts(t, **bad)
        return facts(t)

    ev = run(sup, 101.0, make)
    first = [e for e in ev if e.id == alert_id][0]
    assert (first.t, first.state) == (pytest.approx(raised_at), ACTIVE_UNACKNOWLEDGED)
    assert first.severity == ALERTS[alert_id].severity and len(first.text) <= 50
    [ack] = sup.acknowledge(101.0, alert_id)
    assert ack.state == ACTIVE_ACKNOWLEDGED
    ev = run(sup, 120.0, make, start=101.0)
    assert changes(ev, alert_id) == [(101.0, ACTIVE_ACKNOWLEDGED), (110.0, NORMAL)]  # the ack at the next tick
    assert [e.id for e in ev if e.id != alert_id and e.id != "steering_failure"] == []


def test_off_track_is_not_watched_through_a_turn_until_the_ship_joins_the_new_leg():
    sup = Supervisor(limits=AlertLimits(off_track_m=50.0, **QUIET))
    ev = list(sup.monitor(facts(0.0, xte_m=120.0, leg_switched=True)))       # at the wheel-over point
    ev += run(sup, 60.0, lambda t: facts(t, xte_m=120.0 - 2.0 * t), start=0.1)   # joining
    ev += run(sup, 70.0, lambda t: facts(t, xte_m=60.0), start=60.0)   # off the new leg later: alarm
    assert changes(ev, "off_track") == [(60.0, ACTIVE_UNACKNOWLEDGED)]


def test_alerts_outside_their_modes_stay_quiet():
    sup = Supervisor(limits=AlertLimits(off_track_m=50.0, low_speed_mps=1.0, low_speed_delay_s=0.0, **QUIET))
    ev = run(sup, 10.0, lambda t: facts(t, mode="heading", xte_m=500.0, sog_mps=0.1))
    ev += run(sup, 20.0, lambda t: facts(t, mode="standby", orders=False, heading_rad=1.0, rudder_rad=0.3), start=10.0)
    assert ev == []


# ------------------------------------------------------------------ steering

def gear(jam_at=None, rate_degps=2.32, order_rate_degps=1.0, until=60.0, free_at=None):
    """The order ramps from 0 at `order_rate_degps` to 20 deg; the rudder follows at the gear rate,
    jammed from `jam_at`: the (t, events) and the monitor's limited order each tick."""
    sup = Supervisor(limits=AlertLimits(steering_limit_deg=5.0, steering_delay_s=5.0, **QUIET),
                     rudder_rate_radps=rate_degps * DEG)
    rudder, out, orders = 0.0, [], []
    for k in range(int(until / 0.1)):
        t = round(0.1 * k, 6)
        order = sup.limit_rudder(min(20.0, order_rate_degps * t) * DEG)
        orders.append(order)
        out += sup.monitor(facts(t, rudder_order_rad=order, rudder_rad=rudder))
        if jam_at is None or t < jam_at or (free_at is not None and t >= free_at):
            rudder += max(-rate_degps * DEG * 0.1, min(rate_degps * DEG * 0.1, order - rudder))
    return out, orders


def test_a_gear_slewing_at_its_rate_is_no_failure_even_far_from_a_large_order():
    ev, _ = gear(order_rate_degps=100.0)     # a 20 deg step: 8.6 s of slewing at 2.32 deg/s
    assert changes(ev, "steering_failure") == []


def test_a_jammed_rudder_raises_steering_failure_within_30_s_and_the_order_is_held():
    ev, orders = gear(jam_at=3.0)            # jammed at 3 deg; the order passes 8 deg (5 apart) at 8 s
    [(t, state)] = changes(ev, "steering_failure")
    assert state == ACTIVE_UNACKNOWLEDGED and 8.0 < t <= 8.0 + 30.0
    assert t == pytest.approx(8.0 + 5.0, abs=2.5)   # apart from the model too after ~2 s, then the 5 s delay
    held = [o for k, o in enumerate(orders) if k * 0.1 > t + 0.05]
    assert max(abs(o) for o in held) == pytest.approx(8.0 * DEG, abs=0.2 * DEG)  # the jam (~3 deg) + the 5 deg limit
    assert min(orders[:int(t / 0.1)]) < 8 * DEG < 20 * DEG               # not driven on to the full order


def test_a_runaway_gear_raises_steering_failure_once_and_the_healthy_gear_after_it_raises_none():
    """The gear drives to hard-over (35 deg) from 5 s to 20 s against an order of -10 deg: one alarm,
    not rectified while the rudder runs away from where it stood (19 deg at the alarm), rectified once
    the healthy gear has slewed back 2.5 deg past that (about 28 s), and no new alarm as it slews on
    (the rated gear is modelled afresh from where the rudder stood when it answered)."""
    sup = Supervisor(limits=AlertLimits(steering_limit_deg=5.0, steering_delay_s=5.0, **QUIET),
                     rudder_rate_radps=2.32 * DEG)
    rudder, ev = 0.0, []
    for k in range(600):
        t = round(0.1 * k, 6)
        order = sup.limit_rudder(-10.0 * DEG)
        ev += sup.monitor(facts(t, rudder_order_rad=order, rudder_rad=rudder))
        target = 35.0 * DEG if 5.0 <= t < 20.0 else order
        rudder += max(-2.32 * DEG * 0.1, min(2.32 * DEG * 0.1, target - rudder))
    states = changes(ev, "steering_failure")
    assert [s for _t, s in states] == [ACTIVE_UNACKNOWLEDGED, RECTIFIED_UNACKNOWLEDGED], states
    assert states[0][0] < 20.0 and 27.0 < states[1][0] < 29.0


def test_a_halved_gear_rate_on_a_large_order_is_a_failure_and_lost_feedback_too():
    sup = Supervisor(limits=AlertLimits(steering_limit_deg=5.0, steering_delay_s=5.0, **QUIET),
                     rudder_rate_radps=2.32 * DEG)
    rudder, ev = 0.0, []
    for k in range(300):
        t = round(0.1 * k, 6)
        ev += sup.monitor(facts(t, rudder_order_rad=35 * DEG, rudder_rad=rudder))
        rudder = min(35 * DEG, rudder + 1.16 * DEG * 0.1)
    assert changes(ev, "steering_failure")[:1] and changes(ev, "steering_failure")[0][1] == ACTIVE_UNACKNOWLEDGED
    sup = Supervisor(limits=AlertLimits(rudder_feedback_timeout_s=2.0, **QUIET))
    ev = run(sup, 10.0, lambda t: facts(t, rudder_t=min(t, 4.0)))
    assert changes(ev, "steering_failure") == [(6.0, ACTIVE_UNACKNOWLEDGED)]


def test_lost_shaft_feedback_is_a_propulsion_failure_at_its_timeout_and_rectified_when_back():
    """The last shaft reading repeated would hide a stopped engine for the whole propulsion delay."""
    sup = Supervisor(limits=AlertLimits(shaft_feedback_timeout_s=2.0, **QUIET))
    ev = run(sup, 12.0, lambda t: facts(t, rpm_t=t if (t < 4.0 or t >= 9.0) else 3.9))
    assert changes(ev, "propulsion_failure") == [(5.9, ACTIVE_UNACKNOWLEDGED), (9.0, RECTIFIED_UNACKNOWLEDGED)]
    sup = Supervisor(limits=AlertLimits(shaft_feedback_timeout_s=0.0, **QUIET))   # 0: never
    assert changes(run(sup, 12.0, lambda t: facts(t, rpm_t=min(t, 3.9))), "propulsion_failure") == []


def test_limits_of_zero_mean_never_and_bad_limits_are_refused():
    assert AlertLimits(off_track_m=0.0).off_track_m is None
    for bad in (-1.0, math.nan, "5", True):
        with pytest.raises(ValueError, match="off_track_m"):
            AlertLimits(off_track_m=bad)


def test_a_rudder_freed_again_rectifies_steering_failure_and_frees_the_order():
    ev, orders = gear(jam_at=3.0, free_at=30.0)
    [(raised, _), (rectified, state)] = changes(ev, "steering_failure")
    assert state == RECTIFIED_UNACKNOWLEDGED and 30.0 < rectified < 32.0   # the gear moved 2.5 deg: answers
    assert max(orders[int(rectified / 0.1) + 5:]) == pytest.approx(20.0 * DEG)


# ------------------------------------------------------------------ in process, with a plant fault

def test_in_process_a_jammed_rudder_raises_steering_failure_within_30_s_and_metrics_list_it(tmp_path):
    """The seed route with the rudder stuck from 250 s (before the first turn) to 330 s: the alarm
    within 30 s of the order first differing from the rudder by more than 5 deg, the order held
    within 5 deg of the jam meanwhile, rectified when the rudder is free; metrics.json's alerts."""
    import json
    import pathlib

    from hil.bench.closed_loop import run_in_process_to_dir
    from hil.wire.scenario import load_scenario

    text = (pathlib.Path(__file__).resolve().parents[1] / "scenarios" / "seed_route.toml").read_text()
    path = tmp_path / "stuck.toml"
    path.write_text(text.replace("duration_s = 1800.0", "duration_s = 340.0")
                    + '\n[[faults]]\nkind = "rudder_stuck"\nstart_s = 250.0\nend_s = 330.0\n')
    run_in_process_to_dir(load_scenario(path), tmp_path / "run")
    alerts = json.loads((tmp_path / "run" / "metrics.json").read_text())["alerts"]
    steering = [(a["t_s"], a["state"]) for a in alerts if a["id"] == "steering_failure"]
    assert [s for _t, s in steering] == [ACTIVE_UNACKNOWLEDGED, RECTIFIED_UNACKNOWLEDGED]
    import csv

    rows = list(csv.DictReader((tmp_path / "run" / "states.csv").open()))
    apart = next(float(r["t_s"]) for r in rows
                 if float(r["t_s"]) >= 250.0 and abs(float(r["rudder_order_deg"]) - float(r["rudder_deg"])) > 5.0)
    raised, rectified = steering[0][0], steering[1][0]
    assert 0.0 < raised - apart <= 30.0
    assert 330.0 < rectified < 335.0
    held = [abs(float(r["rudder_order_deg"])) for r in rows if raised + 0.15 <= float(r["t_s"]) < rectified]
    jam = abs(float(next(r["rudder_deg"] for r in rows if float(r["t_s"]) >= 250.0)))
    assert held and max(held) <= jam + 5.0 + 0.01                          # not fought into hard over
    assert {a["id"] for a in alerts} >= {"wheel_over", "steering_failure", "backup_navigator"}
    assert all(set(a) == {"t_s", "id", "severity", "state", "text"} for a in alerts)
