"""The alerts over the wire, two real processes (through `hil.testing`): a GNSS outage makes the
autopilot raise `position_lost`, which goes out on the bus as 126983 Alert and 126985 Alert Text
(from the autopilot's address, its NAME in the alert); a 126984 Alert Response sent on the bus
acknowledges it, the next 126983 says so, and the autopilot's stats (metrics.json's `alerts`) hold
every state change: raised, acknowledged, normal when the fixes are back."""

import json

from hil.testing import BusProbe, Plant, private_bus_spec
from hil.wire.codecs import n2k_alerts as na
from hil.wire.codecs import nmea2000 as n2k

from autopilot.alarms import alert_number

AUTOPILOT, PANEL = 0x20, 0x31


def alerts_on(probe, pgn):
    """The reassembled payloads of `pgn` the autopilot sent, in order."""
    asm, out = n2k.FastPacketAssembler(), []
    for seen in probe.frames(pgn=pgn, source=AUTOPILOT):
        payload = asm.feed(seen.source, seen.pgn, bytes(seen.frame.data))
        if payload is not None:
            out.append(payload)
    return out


def test_position_lost_goes_out_on_nmea2000_and_a_126984_acknowledges_it(tmp_path):
    spec = private_bus_spec()
    number = alert_number("position_lost")
    with BusProbe(spec) as probe:
        plant = Plant("seed_route.toml", bus=spec, mode="accelerated", speed=4.0, autopilot="shiphil",
                      out_dir=tmp_path, duration_s=35,
                      faults=[{"kind": "sensor_outage", "sensor": "gnss", "start_s": 10.0, "end_s": 30.0}]).start()
        try:
            probe.wait_for(126985, source=AUTOPILOT, timeout_s=60)
            probe.collect(None, 0.3)  # the rest of its fast packet
            [alert] = [a for a in map(na.parse_alert, alerts_on(probe, 126983)) if a.alert_id == number]
            assert (alert.alert_type, alert.alert_state, alert.acknowledged) == (na.TYPE_WARNING, na.STATE_ACTIVE, False)
            texts = [na.parse_alert_text(p) for p in alerts_on(probe, 126985)]
            assert (number, alert.occurrence, "Position lost: dead reckoning") in texts
            response = na.N2kAlertResponse(alert.alert_type, alert.alert_category, alert.alert_system,
                                           alert.alert_sub_system, number, alert.source_name, alert.occurrence,
                                           acknowledge_source_name=0x1234)
            for frame in na.alert_response_frames(response, PANEL):
                probe.send_frame(frame)
            probe.wait_for(126983, source=AUTOPILOT, timeout_s=30)
            probe.collect(None, 0.3)
            plant.run_until(t_s=35)
        finally:
            plant.stop()
    states = [(a.alert_state, a.acknowledged) for a in map(na.parse_alert, alerts_on(probe, 126983))
              if a.alert_id == number]
    assert states[:2] == [(na.STATE_ACTIVE, False), (na.STATE_ACKNOWLEDGED, True)]
    assert states[-1] == (na.STATE_NORMAL, True)
    stats = json.loads((tmp_path / "autopilot_stats.json").read_text())
    assert stats["n2k_alert_acknowledgements"] == 1 and stats.get("n2k_alert_responses_ignored", 0) == 0
    mine = [(a["state"], a["severity"]) for a in stats["alerts"] if a["id"] == "position_lost"]
    assert mine == [("active_unacknowledged", "warning"), ("active_acknowledged", "warning"), ("normal", "warning")]
    raised = next(a["t_s"] for a in stats["alerts"] if a["id"] == "position_lost")
    assert 15.0 - 0.5 <= raised <= 15.0 + 1.0          # the outage from 10 s, the 5 s timeout
