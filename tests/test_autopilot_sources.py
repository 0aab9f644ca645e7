"""The autopilot believes only the configured sources (autopilot.sources) and watches two headings
against each other (the heading monitor in autopilot.alarms): pure unit tests."""

import math

import pytest

from autopilot.alarms import Supervisor
from autopilot.sources import SourcePolicy, SourceSpec, source_policy_from_table, source_policy_to_toml
from hil.wire.errors import ConfigError

GYRO, GNSS, OTHER = 0x10, 0x11, 0x42
NAME = 0x8012_3456_789A_BCDE


def test_unconfigured_policy_takes_everything():
    out = SourcePolicy().screen(OTHER, {"heading": 1.0, "lat": 10.0})
    assert out.values == {"heading": 1.0, "lat": 10.0} and out.refused == ()


def test_frames_from_other_sources_are_refused_by_quantity():
    policy = source_policy_from_table({"heading": GYRO, "position": GNSS})
    assert policy.sources["rate"] == SourceSpec(address=GYRO)  # a gyro sends both
    out = policy.screen(OTHER, {"lat": 1.0, "lon": 2.0})
    assert out.values == {} and out.refused == (("position", "source"), ("position", "source"))
    assert policy.screen(GNSS, {"lat": 1.0, "lon": 2.0}).values == {"lat": 1.0, "lon": 2.0}
    assert policy.screen(GNSS, {"heading": 1.0}).refused == (("heading", "source"),)
    # a quantity left out (rudder) is taken from anyone; an 11-bit frame (no address) is taken
    assert policy.screen(OTHER, {"rudder_position": 0.1}).values == {"rudder_position": 0.1}
    assert policy.screen(None, {"heading": 1.0}).values == {"heading": 1.0}


def test_a_source_named_by_its_iso_name_follows_its_address():
    policy = source_policy_from_table({"heading": f"name:{NAME:#x}"})
    assert policy.uses_names
    assert policy.screen(0x33, {"heading": 1.0}, names={0x33: NAME}).values == {"heading": 1.0}
    assert policy.screen(0x33, {"heading": 1.0}, names={0x34: NAME}).refused == (("heading", "source"),)


def test_magnetic_heading_and_course_are_refused():
    policy = source_policy_from_table({"heading": GYRO})
    assert policy.screen(GYRO, {"heading": 1.0}, {"Reference": 1}).refused == (("heading", "reference"),)
    assert policy.screen(GYRO, {"heading": 1.0}, {"Reference": 0}).values == {"heading": 1.0}
    assert SourcePolicy().screen(GNSS, {"cog": 1.0, "sog": 3.0}, {"CogReference": 1}).values == {"sog": 3.0}


def test_second_heading_source_goes_to_the_monitor_only():
    policy = source_policy_from_table({"heading": GYRO, "heading_secondary": 0x12})
    out = policy.screen(0x12, {"heading": 2.0})
    assert out.values == {} and out.heading_secondary == 2.0
    assert policy.screen(GYRO, {"heading": 1.0}).heading_secondary is None


@pytest.mark.parametrize("table, field", [({"heading": 300}, "sources.heading"), ({"gyro": 1}, "sources.gyro"),
                                          ({"heading": "name:zz"}, "sources.heading"),
                                          ({"heading": True}, "sources.heading"),
                                          ({"heading": 1, "heading_secondary": 1}, "sources.heading_secondary")])
def test_bad_sources_tables_are_refused_by_name(table, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        source_policy_from_table(table, "ap.toml")


def test_sources_table_round_trips_through_toml():
    import tomllib

    policy = source_policy_from_table({"heading": GYRO, "position": f"name:{NAME:#x}"})
    again = source_policy_from_table(tomllib.loads(source_policy_to_toml(policy))["sources"])
    assert again == policy


def test_heading_monitor_raises_after_the_delay_and_clears():
    sup = Supervisor(heading_monitor_deg=5.0, heading_monitor_delay_s=5.0)
    events = []
    for k in range(200):
        t = 0.1 * k
        second = math.radians(8.0) if 2.0 <= t < 12.0 else math.radians(3.0)  # 8 deg apart for 10 s, then 3
        events += sup.update(t, heading=0.0, heading_secondary=second, heading_secondary_t=t).events
    assert [(round(e.t, 1), e.id, e.state) for e in events] == [(7.0, "heading_monitor", "active_unacknowledged"),
                                                               (12.0, "heading_monitor", "rectified_unacknowledged")]
    assert events[0].severity == "warning" and "8.0 deg apart" in events[0].detail


def test_heading_monitor_ignores_a_stale_second_source_and_short_disagreements():
    sup = Supervisor(heading_monitor_deg=5.0, heading_monitor_delay_s=5.0)
    events = []
    for k in range(200):
        t = 0.1 * k
        short = 3.0 <= t < 6.0  # 3 s apart: under the delay
        events += sup.update(t, heading=0.0, heading_secondary=math.radians(20.0 if short else 0.0),
                             heading_secondary_t=t).events
    for k in range(200, 400):  # the second source falls silent on a 20 deg reading
        t = 0.1 * k
        events += sup.update(t, heading=0.0, heading_secondary=math.radians(20.0), heading_secondary_t=20.0).events
    # neither the 3 s disagreement nor the silent source's last word (fresh for the 2 s heading timeout
    # only, under the 5 s delay) raises the monitor
    assert events == []
