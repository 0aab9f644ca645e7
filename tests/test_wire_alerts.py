"""NMEA 2000 alerts on the wire (hil.wire.codecs.n2k_alerts): 126983 Alert, 126985 Alert Text and
126984 Alert Response through the DBC and fast packets, round trip, malformed payloads refused,
and CANboat's analyzer (canboatjs `analyzerjs`, when installed) decoding the same fields; the
ground station's acknowledgement command (autopilot.vehicle)."""

import json
import shutil
import subprocess

import pytest

from autopilot.alarms import ACTIVE_ACKNOWLEDGED, ALERTS, alert_number, alert_of_number
from hil.wire.codecs import n2k_alerts as na
from hil.wire.codecs import nmea2000 as n2k

NAME = 0xA00096001234ABCD
ALERT = na.N2kAlert(na.TYPE_ALARM, na.CATEGORY_TECHNICAL, 1, 0, alert_number("steering_failure"), NAME, 3,
                    alert_state=na.STATE_ACKNOWLEDGED, acknowledged=True, threshold_status=4, priority=0,
                    text="Steering failure: rudder not following")
RESPONSE = na.N2kAlertResponse(na.TYPE_ALARM, na.CATEGORY_TECHNICAL, 1, 0, alert_number("steering_failure"), NAME,
                               3, acknowledge_source_name=0x1111)


def reassemble(frames):
    asm, out = n2k.FastPacketAssembler(), []
    for m in frames:
        cid = n2k.parse_id(m.arbitration_id)
        payload = asm.feed(cid.source, cid.pgn, bytes(m.data))
        if payload is not None:
            out.append((cid.pgn, cid.priority, cid.source, payload))
    return out


def test_alert_text_and_response_round_trip_through_the_dbc_and_fast_packets():
    frames = na.alert_frames(ALERT, source=0x20, sequence=5) + na.alert_response_frames(RESPONSE, 0x30, 2)
    assert len(frames) == 5 + 11 + 4 and all(len(m.data) == 8 for m in frames)
    (p1, pr1, s1, alert), (p2, _, _, text), (p3, _, s3, response) = reassemble(frames)
    assert (p1, pr1, s1, p2, p3, s3) == (126983, 2, 0x20, 126985, 126984, 0x30)
    assert (len(alert), len(text), len(response)) == (28, 71, 25)
    assert na.parse_alert(alert) == ALERT.__class__(**{**ALERT.__dict__, "text": ""})
    assert na.parse_alert_text(text) == (ALERT.alert_id, 3, ALERT.text)
    assert na.parse_alert_response(response) == RESPONSE


def test_malformed_alert_payloads_are_refused_not_raised():
    good = na.alert_text_payload(ALERT)
    for bad in (b"", good[:-1], good + b"\x00", bytes(71)):
        assert na.parse_alert_text(bad) is None
    assert na.parse_alert(b"\x00" * 27) is None and na.parse_alert_response(b"\xff" * 24) is None
    with pytest.raises(ValueError, match="126983"):
        na.alert_payload(ALERT.__class__(**{**ALERT.__dict__, "alert_id": 70000}))


def test_every_alert_has_its_own_wire_number():
    numbers = {alert_number(a) for a in ALERTS}
    assert len(numbers) == len(ALERTS) and all(0 < n <= 0xFFFF for n in numbers)
    assert all(alert_of_number(alert_number(a)) == a for a in ALERTS) and alert_of_number(0) is None


@pytest.mark.skipif(shutil.which("analyzerjs") is None, reason="canboatjs analyzerjs not installed")
def test_canboat_decodes_the_alerts_as_the_dbc_does():
    frames = na.alert_frames(ALERT, source=0x20) + na.alert_response_frames(RESPONSE, 0x30)
    log = "".join(f"({1.0 + k * 0.001:.6f}) can0 {m.arbitration_id:08X}#{bytes(m.data).hex().upper()}\n"
                  for k, m in enumerate(frames))
    out = subprocess.run(["analyzerjs"], input=log, capture_output=True, text=True, timeout=60).stdout
    decoded = {d["pgn"]: d["fields"] for d in map(json.loads, out.splitlines()) if d.get("pgn")}
    alert, text, response = decoded[126983], decoded[126985], decoded[126984]
    assert (alert["Alert Type"], alert["Alert Category"], alert["Alert ID"], alert["Alert Occurrence Number"],
            alert["Acknowledge Status"], alert["Threshold Status"], alert["Alert State"]) == (
        "Alarm", "Technical", ALERT.alert_id, 3, "Yes", "Acknowledged", "Acknowledged")
    assert text["Alert Text Description"] == ALERT.text and text["Language ID"] == "English (US)"
    assert (response["Alert ID"], response["Response Command"]) == (ALERT.alert_id, "Acknowledge")


def test_a_ground_station_acknowledges_with_mav_cmd_user_1():
    from pymavlink.dialects.v20 import common as mavlink2

    import math

    from autopilot.alarms import OFF_TRACK
    from autopilot.core import Autopilot, AutopilotConfig
    from autopilot.speed import SpeedOrder
    from autopilot.vehicle import ACCEPTED, DENIED, handle_command
    from hil.wire.geodesy import GeoOrigin

    ap = Autopilot(AutopilotConfig(waypoints_ne_m=((0.0, 0.0), (3000.0, 0.0)), origin=GeoOrigin(38.8, 122.0),
                                   lpp_m=100.0, rudder_limit_rad=math.radians(35.0), rpm_max=180.0,
                                   speed=SpeedOrder(mode="rpm", rpm=100.0)))
    ap.supervisor.condition(1.0, OFF_TRACK, True, "test")

    def command(number):
        return mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_USER_1, 0, number, 0, 0, 0, 0, 0, 0)

    assert handle_command(ap, command(alert_number("heading_lost")), 2.0).result == DENIED   # nothing waits
    assert handle_command(ap, command(12345.5), 2.0).result == DENIED
    assert handle_command(ap, command(alert_number("off_track")), 2.0).result == ACCEPTED
    assert ap.supervisor.state_of("off_track") == ACTIVE_ACKNOWLEDGED
    assert handle_command(ap, command(0), 2.0).result == DENIED                              # all: none left
