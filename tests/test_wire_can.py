"""CAN profile: known byte vectors for every PGN both ways, property round trips, clamping, malformed
input, and the vendor profile (field integration without code)."""

import math

import can
import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.wire.codecs import CodecError
from hil.wire.codecs.can import DBC_DIR, SEMANTIC_SIGNALS, CanProfile
from hil.wire.codecs.nmea2000 import compose_id, parse_id
from hil.wire.errors import ConfigError


@pytest.fixture()
def profile():
    return CanProfile.load("default")


def frame(can_id: int, hexdata: str) -> can.Message:
    return can.Message(arbitration_id=can_id, is_extended_id=True, data=bytes.fromhex(hexdata))


def only(frames):
    assert len(frames) == 1
    return frames[0]


# ---------------------------------------------------------------------------------- byte vectors
# (signals, source, expected id, expected data) -- data derived by hand from the NMEA 2000 / J1939
# field lists: little-endian, not-available = all ones (0x7FFF for signed 16-bit), reserved bits = 1.
VECTORS = [
    pytest.param({"rudder_order": math.radians(10), "rudder_position": math.radians(-5)}, 0x10,
                 0x09F10D10, "00F9D10697FCFFFF", id="127245 reference vector (docs/protocol.md)"),
    pytest.param({"heading": 1.0}, 0x20, 0x09F11220, "FF1027FF7FFF7FFC", id="127250"),
    pytest.param({"yaw_rate": 0.01}, 0x20, 0x09F11320, "FF00E20400FFFFFF", id="127251"),
    pytest.param({"lat": -33.8688, "lon": 151.2093}, 0x21, 0x09F80121, "0008D0EB48B5205A", id="129025"),
    pytest.param({"cog": 1.5, "sog": 7.2}, 0x21, 0x09F80221, "FFFC983AD002FFFF", id="129026"),
    # shaft speed goes in J1939 EEC1 (PGN 61444, 0.125 rpm per bit: 100 rpm = 0x0320 in bytes 3-4)
    pytest.param({"rpm": 100.0}, 0x22, 0x0CF00422, "FFFFFF2003FFFFFF", id="EEC1 PGN 61444"),
    pytest.param({"xte": -12.3}, 0x10, 0x0DF90310, "FF3032FBFFFFFFFF", id="129283"),
    pytest.param({"rpm_order": 120.0}, 0x10, 0x0C000010, "F1C003FFFFFFFFFF", id="TSC1 PGN 0 to engine 0"),
]


@pytest.mark.parametrize("signals, source, can_id, data", VECTORS)
def test_encode_known_vector(profile, signals, source, can_id, data):
    frames = profile.encode(signals, source_address=source)
    assert all(msg.is_extended_id for msg in frames)
    assert [(msg.arbitration_id, bytes(msg.data).hex().upper()) for msg in frames] == [(can_id, data)]


@pytest.mark.parametrize("signals, source, can_id, data", VECTORS)
@pytest.mark.parametrize("priority, other_source", [(0, 0x01), (7, 0xFD), (3, 0x80)])
def test_decode_known_vector_any_priority_and_source(profile, signals, source, can_id, data, priority, other_source):
    cid = parse_id(can_id)
    moved = compose_id(cid.pgn, other_source, priority, destination=cid.destination)
    values = profile.decode(frame(moved, data))
    assert values is not None
    for name, value in signals.items():
        assert values[name] == pytest.approx(value, abs=profile.resolution(name) / 2 + 1e-12)


def test_127245_position_only_leaves_order_not_available(profile):
    msg = only(profile.encode({"rudder_position": math.radians(-5)}, source_address=0x30))
    # direction order derives from the order, which is absent -> 0b111 (not available) + reserved ones
    assert bytes(msg.data).hex().upper() == "00FFFF7F97FCFFFF"
    assert profile.decode(msg) == {"rudder_order": None, "rudder_position": pytest.approx(-0.0873)}


def test_127245_direction_order_follows_sign_of_order(profile):
    port = only(profile.encode({"rudder_order": -0.1}, source_address=1))
    assert bytes(port.data)[1] == 0xFA  # direction 2 "move to port" + 5 reserved ones
    zero = only(profile.encode({"rudder_order": 0.0}, source_address=1))
    assert bytes(zero.data)[1] == 0xF8


def test_none_encodes_to_not_available_and_back(profile):
    msg = only(profile.encode({"heading": None}, source_address=1))
    assert bytes(msg.data)[1:3] == b"\xff\xff"
    assert profile.decode(msg) == {"heading": None}
    msg = only(profile.encode({"lat": None, "lon": 10.0}, source_address=1))
    assert bytes(msg.data)[0:4] == b"\xff\xff\xff\x7f"
    assert profile.decode(msg)["lat"] is None


def test_127237_fast_packet_vector(profile):
    frames = profile.encode({"heading_to_steer": 0.5, "track_course": 0.4, "rudder_limit": 0.61}, source_address=0x10)
    assert [f.arbitration_id for f in frames] == [0x09F10510] * 4
    payload_hex = [bytes(f.data).hex().upper() for f in frames]
    # 21 bytes: flags 00, steering mode 5 (track control), dir n/a + reserved FF, commanded angle n/a 7FFF,
    # heading-to-steer 5000, track 4000, rudder limit 6100, off-heading n/a, radius/rot/off-track n/a,
    # vessel heading n/a; frame 0 carries sequence|index and the length byte 0x15
    assert payload_hex == ["0015" + "0005FFFF7F88", "01" + "13A00FD417FFFF", "02" + "FF7FFF7FFF7FFF",
                           "03" + "FFFFFFFFFFFFFF"]
    decoded = [profile.decode(f) for f in frames]
    assert decoded[:3] == [None, None, None]
    assert decoded[3] == pytest.approx({"heading_to_steer": 0.5, "track_course": 0.4, "rudder_limit": 0.61})
    # the next message of this PGN uses the next sequence number
    again = profile.encode({"heading_to_steer": 0.5}, source_address=0x10)
    assert bytes(again[0].data)[0] >> 5 == 1


def test_127237_decodes_payload_built_by_hand(profile):
    payload = bytes.fromhex("00055F0CFE8813A00FD417FFFFFF7FFF7FFF7FFFFF")
    frames = [payload[:6], payload[6:13], payload[13:20], payload[20:]]
    seq = 5 << 5
    data = [bytes([seq, 21]) + frames[0]] + [bytes([seq | i]) + c for i, c in enumerate(frames[1:], 1)]
    data[-1] = data[-1].ljust(8, b"\xff")
    out = [profile.decode(frame(compose_id(127237, 0x44, 6), d.hex())) for d in data]
    assert out[-1] == pytest.approx({"heading_to_steer": 0.5, "track_course": 0.4, "rudder_limit": 0.61})


def test_eec1_vector_via_vendor_profile():
    vendor = CanProfile.load("vendor_example")
    msg = only(vendor.encode({"rpm": 100.0}, source_address=0x00))
    assert msg.arbitration_id == 0x0CF00400
    assert bytes(msg.data).hex().upper() == "F0FFFF2003FFFFFF"
    assert vendor.decode(frame(0x18F00417, "F0FFFF2003FFFFFF")) == {"rpm": 100.0}


def test_pdu1_destination_and_priority_override(profile):
    msg = only(profile.encode({"rpm_order": 120.0}, source_address=0x10, priority=6, destination=0x05))
    assert msg.arbitration_id == 0x18000510
    frame_info = profile.decode_frame(msg)
    assert (frame_info.pgn, frame_info.source, frame_info.destination, frame_info.priority) == (0, 0x10, 5, 6)
    # PDU2: destination is ignored, the PS byte is the PGN's low byte
    msg = only(profile.encode({"heading": 0.0}, source_address=0x10, destination=0x05))
    assert msg.arbitration_id == 0x09F11210


def test_grouping_signals_into_frames(profile):
    frames = profile.encode({"lat": 1.0, "lon": 2.0, "cog": 0.1, "sog": 1.0, "heading": 0.2}, source_address=3)
    pgns = sorted(parse_id(f.arbitration_id).pgn for f in frames)
    assert pgns == [127250, 129025, 129026]


# ---------------------------------------------------------------------------------- properties
ROUND_TRIP_SIGNALS = ["rudder_order", "rudder_position", "heading", "yaw_rate", "lat", "lon", "cog", "sog",
                      "rpm", "rpm_order", "xte", "heading_to_steer", "track_course", "rudder_limit"]
ANGLES_0_2PI = {"heading", "cog", "heading_to_steer", "track_course"}
_PROFILE = CanProfile.load("default")


def _circular_diff(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


@pytest.mark.parametrize("name", ROUND_TRIP_SIGNALS)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_round_trip_within_half_a_step(name, data):
    lo, hi = _PROFILE.valid_range(name)
    if name in ANGLES_0_2PI:
        lo, hi = 0.0, math.nextafter(2 * math.pi, 0)
    value = data.draw(st.floats(min_value=lo, max_value=hi, allow_nan=False))
    frames = _PROFILE.encode({name: value}, source_address=0x42)
    decoded = None
    for f in frames:  # a fast packet (127237) decodes on its last frame
        decoded = _PROFILE.decode(f)
        if decoded is not None:
            break
    half = _PROFILE.resolution(name) / 2
    got = decoded[name]
    if name in ANGLES_0_2PI:
        assert _circular_diff(got, value) <= half * (1 + 1e-9) + 1e-12
    else:
        assert abs(got - value) <= half * (1 + 1e-9) + abs(value) * 1e-12


@pytest.mark.parametrize("name", ["rudder_order", "yaw_rate", "lat", "lon", "sog", "rpm", "rpm_order", "xte"])
@settings(max_examples=30, deadline=None)
@given(excess=st.floats(min_value=1e-3, max_value=1e12, allow_nan=False), below=st.booleans())
def test_out_of_range_is_clamped_never_wrapped(name, excess, below):
    prof = CanProfile.load("default")
    lo, hi = prof.valid_range(name)
    step = prof.resolution(name)  # anything within half a step of the range rounds into it, not a clamp
    value = lo - step - excess * max(1.0, abs(lo)) if below else hi + step + excess * max(1.0, abs(hi))
    frames = prof.encode({name: value}, source_address=1)
    values = prof.decode(only(frames))
    expected = lo if below else hi
    assert values[name] == pytest.approx(expected, abs=prof.resolution(name))
    assert prof.stats["clamped"] == 1


def test_negative_rpm_order_clamps_to_zero_for_unsigned_tsc1(profile):
    assert profile.decode(only(profile.encode({"rpm_order": -50.0}, source_address=1)))["rpm_order"] == 0.0
    assert profile.stats["clamped"] == 1


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_refused_with_clear_error(profile, bad):
    with pytest.raises(CodecError, match="heading"):
        profile.encode({"heading": bad}, source_address=1)
    assert profile.stats["refused_nonfinite"] == 1


def test_unknown_semantic_name_refused(profile):
    with pytest.raises(CodecError, match="headng"):
        profile.encode({"headng": 1.0}, source_address=1)


def test_bad_source_address_refused(profile):
    with pytest.raises(CodecError, match="source"):
        profile.encode({"heading": 1.0}, source_address=300)


# ---------------------------------------------------------------------------------- malformed input
def test_wrong_dlc_is_none_and_counted(profile):
    assert profile.decode(frame(0x09F10D10, "00F9D1")) is None  # angle order cut in half
    assert profile.decode(frame(0x09F10D10, "00F9D10697FCFFFFFF")) is None  # 9 bytes
    assert profile.stats["wrong_dlc"] == 2


def test_short_frame_with_all_mapped_fields_is_accepted(profile):
    # a 5-byte 127251 (SID + rate, no trailing reserved bytes) is what some gyros send
    assert profile.decode(frame(0x09F11301, "FF00E20400")) == pytest.approx({"yaw_rate": 0.01})


def test_unknown_id_is_none_and_counted(profile):
    assert profile.decode(frame(0x09F11401, "0000000000000000")) is None  # PGN 127252 heave
    assert profile.decode(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01")) is None
    assert profile.stats["unknown_id"] == 2


def test_unexpected_source_is_none_and_counted(profile):
    msg = frame(0x09F11220, "FF1027FF7FFF7FFC")
    assert profile.decode(msg, sources={0x21}) is None
    assert profile.stats["unexpected_source"] == 1
    assert profile.decode(msg, sources={0x20, 0x21}) == pytest.approx({"heading": 1.0})


def test_error_and_remote_frames_are_none(profile):
    assert profile.decode(can.Message(is_error_frame=True)) is None
    assert profile.decode(can.Message(arbitration_id=0x09F11220, is_remote_frame=True)) is None
    assert profile.stats["error_frame"] == 2


def test_truncated_fast_packet_never_completes(profile):
    frames = profile.encode({"heading_to_steer": 0.5}, source_address=0x10)
    assert all(profile.decode(f) is None for f in frames[:2])
    # the rest never arrives; a new message begins: the old one is dropped and counted
    assert all(profile.decode(f) is None for f in profile.encode({"track_course": 0.1}, source_address=0x10)[:1])
    assert profile.stats["decode_error"] == 0
    assert profile.assembler.stats["fast_packet_incomplete"] == 1


def test_garbage_never_raises(profile):
    junk = [can.Message(arbitration_id=i * 7919 & 0x1FFFFFFF, is_extended_id=True, data=bytes([i % 256] * (i % 9)))
            for i in range(2000)]
    for msg in junk:
        profile.decode(msg)  # must not raise
    assert sum(profile.stats.values()) > 0


# ---------------------------------------------------------------------------------- vendor profile
def test_vendor_profile_drives_the_vendor_gear():
    vendor = CanProfile.load("vendor_example")
    order = math.radians(12.3)  # starboard
    frames = vendor.encode({"rudder_order": order, "heading": 1.0}, source_address=0x10)
    by_pgn = {parse_id(f.arbitration_id).pgn: f for f in frames}
    assert set(by_pgn) == {0xFF40, 127250}  # no NMEA 127245 on this ship
    cmd = by_pgn[0xFF40]
    assert cmd.arbitration_id == 0x0CFF4010
    # the gear's own DBC, read the way the gear's firmware would: big-endian 0.1 deg, port positive
    gear_db = cantools.database.load_file(str(DBC_DIR / "vendor_example.dbc"))
    seen = gear_db.get_message_by_name("AcmeRudderCommand").decode(bytes(cmd.data))
    assert seen["RudderAngleCmd"] == pytest.approx(-12.3)
    assert seen["DriveEnable"] == 1
    assert bytes(cmd.data)[:2] == (-123).to_bytes(2, "big", signed=True)
    # and the gear's answer comes back as a starboard-positive rudder position
    status = gear_db.get_message_by_name("AcmeRudderStatus").encode(
        {"RudderAngle": -8.0, "FollowUpActive": 1, "PumpRunning": 1, "Reserved1": 0, "MotorCurrent": 4.0,
         "Reserved2": 0})
    values = vendor.decode(frame(0x0CFF4155, status.hex()))
    assert values == {"rudder_position": pytest.approx(math.radians(8.0), abs=math.radians(0.05))}


def test_vendor_profile_ignores_standard_rudder_frame():
    vendor = CanProfile.load("vendor_example")
    # 127245 is in the vendor profile's DBC list but carries no mapped signal there
    assert vendor.decode(frame(0x09F10D10, "00F9D10697FCFFFF")) == {}


def test_vendor_rudder_clamps_at_gear_limit():
    vendor = CanProfile.load("vendor_example")
    values = vendor.decode(only(vendor.encode({"rudder_order": math.radians(60)}, source_address=1)))
    assert values["rudder_order"] == pytest.approx(math.radians(45))
    assert vendor.stats["clamped"] == 1


# ---------------------------------------------------------------------------------- profile errors
def test_every_semantic_signal_is_mapped_by_default(profile):
    must = {"rudder_order", "rudder_position", "rpm_order", "rpm", "heading", "yaw_rate", "lat", "lon",
            "cog", "sog", "xte"}
    assert must <= set(profile.semantic_signals) <= set(SEMANTIC_SIGNALS)


def test_unknown_profile_name(tmp_path):
    with pytest.raises(ConfigError, match="shipped profiles"):
        CanProfile.load("nope")


def test_profile_errors_name_file_and_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('dbc = "nmea2000_shiphil.dbc"\n[signals]\nheading = { message = "VesselHeading", signal = "Hdg" }\n')
    with pytest.raises(ConfigError) as err:
        CanProfile.load(bad)
    assert "bad.toml" in str(err.value) and "signals.heading.signal" in str(err.value)
    bad.write_text('dbc = "nmea2000_shiphil.dbc"\n[signals]\nspeed = { message = "CogSogRapid", signal = "Sog" }\n')
    with pytest.raises(ConfigError, match="signals.speed"):
        CanProfile.load(bad)
    bad.write_text('dbc = "missing.dbc"\n')
    with pytest.raises(ConfigError, match="missing.dbc"):
        CanProfile.load(bad)
    bad.write_text('dbc = "nmea2000_shiphil.dbc"\n[signals]\nsog = { message = "EngineRapid", signal = "Speed" }\n')
    with pytest.raises(ConfigError, match="does not convert"):
        CanProfile.load(bad)


def test_profile_unit_conversion_from_dbc_units(tmp_path):
    dbc = tmp_path / "knots.dbc"
    dbc.write_text('VERSION ""\n\nNS_ :\n\nBS_:\n\nBU_:\n\n'
                   'BO_ 2566848512 Speedo: 8 Vector__XXX\n'
                   ' SG_ SpeedKn : 0|16@1+ (0.01,0) [0|600] "kn" Vector__XXX\n'
                   ' SG_ Pad : 16|48@1+ (1,0) [0|281474976710655] "" Vector__XXX\n')
    prof = tmp_path / "knots.toml"
    prof.write_text('dbc = "knots.dbc"\n[signals]\nsog = { message = "Speedo", signal = "SpeedKn" }\n')
    p = CanProfile.load(prof)
    msg = only(p.encode({"sog": 1852.0 / 3600.0 * 10.0}, source_address=1))  # 10 kn
    assert bytes(msg.data)[:2] == (1000).to_bytes(2, "little")
    assert p.decode(msg)["sog"] == pytest.approx(1852.0 / 3600.0 * 10.0)


def _engine_gateway_profile(tmp_path):
    """Shaft speed in EEC1 and, for a chart plotter, in NMEA 2000 127488 after it."""
    prof = tmp_path / "both.toml"
    prof.write_text('dbc = "nmea2000_shiphil.dbc"\n[signals]\n'
                    'rpm = [ { message = "EEC1", signal = "EngineSpeed" },\n'
                    '        { message = "EngineRapid", signal = "Speed" } ]\n'
                    '[messages.EngineRapid]\nconstants = { Instance = 0 }\n')
    return CanProfile.load(prof)


def test_one_signal_to_two_frames(tmp_path):
    p = _engine_gateway_profile(tmp_path)
    frames = p.encode({"rpm": 100.0}, source_address=0x22)
    # 127488 by hand from its field list: Instance 0, Speed 0.25 rpm per bit (100 rpm = 0x0190), the rest n/a
    assert [(f.arbitration_id, bytes(f.data).hex().upper()) for f in frames] == [
        (0x0CF00422, "FFFFFF2003FFFFFF"), (0x09F20022, "009001FFFF7FFFFF")]
    assert [p.decode(f) for f in frames] == [{"rpm": 100.0}, {"rpm": 100.0}]
    assert p.messages_for("rpm") == ["EEC1", "EngineRapid"]


def test_a_receiver_of_the_first_mapping_only_ignores_the_copies(tmp_path):
    p = _engine_gateway_profile(tmp_path)
    eec1, rapid = p.encode({"rpm": 100.1}, source_address=0x22)
    p.read_first_only()
    assert p.decode(eec1) == {"rpm": 100.125}  # 0.125 rpm per bit
    assert p.decode(rapid) == {}  # 127488 (0.25 rpm per bit) is for the plotter: no value for the autopilot
    assert p.as_received("rpm", 100.1) == 100.125  # what the in-process loop gives the autopilot
    assert p.decode_fields(rapid)["Speed"] == 100.0  # the frame itself still decodes, for logs and tools


def test_unspecified_dbc_range_uses_all_codes_but_not_available(tmp_path):
    dbc = tmp_path / "open.dbc"
    dbc.write_text('VERSION ""\n\nNS_ :\n\nBS_:\n\nBU_:\n\n'
                   'BO_ 2566848512 Speedo: 2 Vector__XXX\n'
                   ' SG_ Speed : 0|16@1+ (0.01,0) [0|0] "m/s" Vector__XXX\n')
    prof = tmp_path / "open.toml"
    prof.write_text('dbc = "open.dbc"\n[signals]\nsog = { message = "Speedo", signal = "Speed" }\n')
    p = CanProfile.load(prof)
    assert p.valid_range("sog") == pytest.approx((0.0, 655.34))
    assert p.decode(frame(0x18FF0001, "FFFF")) == {"sog": None}
    assert p.decode(frame(0x18FF0001, "FEFF")) == pytest.approx({"sog": 655.34})


def test_decode_frame_reports_id_fields(profile):
    info = profile.decode_frame(frame(0x0DF90355, "FF3032FBFFFFFFFF"))
    assert (info.message, info.pgn, info.source, info.destination, info.priority) == \
           ("CrossTrackError", 129283, 0x55, 255, 3)
    assert info.values == pytest.approx({"xte": -12.3})


@pytest.mark.parametrize("body, key", [
    ('[messages.Rudder]\nconstants = { Nope = 1 }\n', "messages.Rudder.constants.Nope"),
    ('[messages.Rudder]\npriority = 9\n', "messages.Rudder.priority"),
    ('[messages.Nope]\n', "messages.Nope"),
    ('[messages.Rudder]\nderive.DirectionOrder = { sign_of = "speed" }\n', "messages.Rudder.derive.DirectionOrder.sign_of"),
    ('[signals]\nheading = { message = "VesselHeading", signal = "Heading", sign = 2 }\n', "signals.heading.sign"),
    ('colour = "red"\n', "colour"),
])
def test_profile_message_option_errors(tmp_path, body, key):
    bad = tmp_path / "bad.toml"
    bad.write_text('dbc = "nmea2000_shiphil.dbc"\n' + body)
    with pytest.raises(ConfigError) as err:
        CanProfile.load(bad)
    assert key in str(err.value) and "bad.toml" in str(err.value)


def test_heading_outside_0_2pi_is_an_angle_not_a_clamp(profile):
    values = profile.decode(only(profile.encode({"heading": -0.1}, source_address=1)))
    assert values["heading"] == pytest.approx(2 * math.pi - 0.1, abs=0.5e-4)
    values = profile.decode(only(profile.encode({"heading": 2 * math.pi + 0.2}, source_address=1)))
    assert values["heading"] == pytest.approx(0.2, abs=0.5e-4)
    assert profile.stats["clamped"] == 0


def test_11_bit_frames_match_by_exact_id(tmp_path):
    dbc = tmp_path / "std.dbc"
    dbc.write_text('VERSION ""\n\nNS_ :\n\nBS_:\n\nBU_:\n\n'
                   'BO_ 1280 GearCmd: 4 Vector__XXX\n'
                   ' SG_ Angle : 0|16@1- (0.01,0) [-40|40] "deg" Vector__XXX\n'
                   ' SG_ Enable : 16|8@1+ (1,0) [0|1] "" Vector__XXX\n'
                   ' SG_ Spare : 24|8@1+ (1,0) [0|255] "" Vector__XXX\n')
    prof = tmp_path / "std.toml"
    prof.write_text('dbc = "std.dbc"\n[signals]\nrudder_order = { message = "GearCmd", signal = "Angle" }\n'
                    '[messages.GearCmd]\nconstants = { Enable = 1 }\n')
    p = CanProfile.load(prof)
    msg = only(p.encode({"rudder_order": math.radians(-10)}, source_address=0x10))
    assert (msg.arbitration_id, msg.is_extended_id) == (0x500, False)
    assert bytes(msg.data).hex().upper() == "18FC01FF"  # -1000 = 0xFC18, enable 1, spare n/a
    assert p.decode(msg) == pytest.approx({"rudder_order": math.radians(-10)})
    assert p.decode(can.Message(arbitration_id=0x501, is_extended_id=False, data=bytes(4))) is None


def test_short_big_endian_vendor_frame():
    vendor = CanProfile.load("vendor_example")
    # the angle (bytes 0-1, big-endian) is all the profile maps from AcmeRudderStatus: 2 bytes suffice
    assert vendor.decode(frame(0x0CFF4101, "FFB0")) == pytest.approx({"rudder_position": math.radians(8.0)})
    assert vendor.decode(frame(0x0CFF4101, "FF")) is None
    assert vendor.stats["wrong_dlc"] == 1


@pytest.mark.parametrize("value", [1e308, -1e308, 1e30])
def test_huge_finite_values_clamp_without_overflow(profile, value):
    values = profile.decode(only(profile.encode({"yaw_rate": value}, source_address=1)))
    assert values["yaw_rate"] == pytest.approx(67.1 if value > 0 else -67.1, abs=1e-6)
    assert profile.stats["clamped"] == 1


def test_a_saturated_rudder_order_never_decodes_beyond_the_limit(profile):
    # 35 deg is 0.610865 rad; the nearest 1e-4 rad code, 0.6109 rad, decodes as 35.0020 deg
    limit = math.radians(35.0)
    [nearest] = profile.encode({"rudder_order": limit}, 0x20)
    assert math.degrees(profile.decode(nearest)["rudder_order"]) == pytest.approx(35.0020, abs=1e-4)
    for order in (limit, -limit, 1.2 * limit, -7.0):
        [f] = profile.encode({"rudder_order": order}, 0x20, limits={"rudder_order": limit})
        decoded = profile.decode(f)["rudder_order"]
        assert abs(decoded) <= limit and abs(decoded) == pytest.approx(0.6108, abs=1e-9)
        assert math.copysign(1.0, decoded) == math.copysign(1.0, order)
    [below] = profile.encode({"rudder_order": 0.3}, 0x20, limits={"rudder_order": limit})
    assert profile.decode(below)["rudder_order"] == pytest.approx(0.3, abs=1e-9)  # nearest, off the limit


def test_as_received_with_a_limit_is_what_the_limited_frame_decodes_to(profile):
    # the in-process loop's view of an order (hil.bench.closed_loop.WireResolution) must be the wire's,
    # hard-over included: the code one step inside the limit, not the nearest one beyond it
    limit = math.radians(35.0)
    assert profile.as_received("rudder_order", limit) == pytest.approx(0.6109, abs=1e-12)  # no limit: nearest
    for order in (limit, -limit, 1.2 * limit, -7.0, 0.3, -0.61085, 1e-6, 0.0):
        [f] = profile.encode({"rudder_order": order}, 0x20, limits={"rudder_order": limit})
        assert profile.as_received("rudder_order", order, limit) == profile.decode(f)["rudder_order"]


@pytest.mark.parametrize("order,direction", [(0.0, 0), (1e-6, 0), (-4.9e-5, 0), (1e-4, 1), (-1e-4, 2), (0.3, 1)])
def test_direction_order_follows_the_angle_order_as_encoded(profile, order, direction):
    # an order that encodes as Angle Order 0 says "no direction order", never "move to port/starboard"
    [f] = profile.encode({"rudder_order": order}, 0x20)
    fields = profile.decode_fields(f)
    assert fields["DirectionOrder"] == direction
    assert (fields["AngleOrder"] == 0) == (direction == 0)
