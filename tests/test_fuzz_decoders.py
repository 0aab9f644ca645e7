"""Decoders that survive anything (property-based, hypothesis): random and mutated CAN frames through
the profile, fast packets truncated and interleaved, MAVLink bytes with bad CRCs, truncations and
NaN/Inf floats, a chart plotter's NMEA 0183 sentences (autopilot.plotter). The result asked of every
decoder: it never raises, every frame it drops is counted, and no value it hands on is outside the
field's valid range or not finite (so no order is ever built from a bad value). About 1.2e4 examples
in all here; `python -m benchmarks fuzz` runs 1e5 per decoder."""

import math
import struct

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.wire.codecs import mavlink as mv
from hil.wire.codecs import nmea2000 as n2k
from hil.wire.codecs.can import CanProfile

PROFILES = {name: CanProfile.load(name) for name in ("default", "vendor_example")}
PROFILE_PGNS = sorted({spec.pgn for p in PROFILES.values() for spec in p._specs.values() if spec.pgn is not None})
FAST_PACKET_PGNS = {spec.pgn for p in PROFILES.values() for spec in p._specs.values() if spec.fast_packet}
FUZZ = settings(max_examples=2500, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def check_values(profile: CanProfile, values) -> None:
    for semantic, value in values.items():
        if value is None:
            continue
        assert math.isfinite(value), (semantic, value)
        lo, hi = profile.valid_range(semantic)
        assert lo - 1e-9 <= value <= hi + 1e-9, (semantic, value, lo, hi)


frame_ids = st.one_of(
    st.integers(0, (1 << 29) - 1),  # anything 29-bit
    st.builds(lambda pgn, src, prio: n2k.compose_id(pgn, src, prio), st.sampled_from(PROFILE_PGNS),
              st.integers(0, 254), st.integers(0, 7)))  # the profile's PGNs from any source
payloads = st.one_of(st.binary(min_size=0, max_size=8),
                     st.integers(0, 8).map(lambda n: b"\xff" * n),  # all not-available
                     st.integers(0, 8).map(lambda n: b"\x7f\xff" * (n // 2)),  # int16 top codes
                     st.integers(0, 8).map(lambda n: b"\x00\x80" * (n // 2)))  # int16 minimum


@FUZZ
@given(frame_ids, payloads, st.booleans(), st.sampled_from(sorted(PROFILES)))
def test_random_can_frames_never_break_the_decoder(can_id, data, extended, profile_name):
    profile = PROFILES[profile_name]
    counted = lambda: sum(profile.stats.values()) + sum(profile.assembler.stats.values())  # noqa: E731
    before = counted()
    msg = can.Message(arbitration_id=can_id if extended else can_id & 0x7FF, is_extended_id=extended, data=data)
    decoded = profile.decode_frame(msg)
    if decoded is not None:
        check_values(profile, decoded.values)
    elif not (extended and n2k.parse_id(can_id).pgn in FAST_PACKET_PGNS):  # a fast packet's first frames wait
        assert counted() > before, msg  # every frame dropped is counted, with its reason


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 7), st.integers(0, 31), st.binary(min_size=0, max_size=8),
                          st.sampled_from([0x10, 0x20])), min_size=1, max_size=12))
def test_truncated_and_interleaved_fast_packets(frames):
    """127237 Heading/Track Control (21 bytes, 4 frames) from two senders, frame counters and
    sequence ids at random: only whole messages come out, each with valid values."""
    profile = PROFILES["default"]
    for seq, index, body, source in frames:
        data = bytes([(seq << 5) | index]) + body[:7]
        msg = can.Message(arbitration_id=n2k.compose_id(127237, source, 2), is_extended_id=True, data=data)
        decoded = profile.decode_frame(msg)
        if decoded is not None:
            check_values(profile, decoded.values)


def _valid_packets():
    codec = mv.MavlinkCodec(1, 220)
    msgs = [mv.hil_gps(mv.GpsFix(1.0, 38.8, 122.0, 3.0, -1.0, cog=0.5, sog=3.2)),
            mv.hil_state_quaternion(mv.Attitude(1.0, 0.4, 0.01, lat_deg=38.8, lon_deg=122.0, vn=3.0, ve=1.0)),
            mv.raw_rpm(mv.ShaftSpeed(90.0)),
            mv.hil_actuator_controls(mv.ActuatorOrders(1.0, 0.2, 90.0, armed=True, lockstep=True), 0.61, 180.0)]
    return [codec.pack(m) for m in msgs]


PACKETS = _valid_packets()


def _check_parsed(msg) -> None:
    value = mv.parse_plant_message(msg)
    if value is not None:
        for name, v in vars(value).items():
            if isinstance(v, float):
                assert math.isfinite(v), (msg.get_type(), name, v)
    orders = mv.parse_hil_actuator_controls(msg, 0.61, 180.0)
    if orders is not None:
        assert math.isfinite(orders.rudder_order_rad) and abs(orders.rudder_order_rad) <= 0.61 + 1e-12
        assert math.isfinite(orders.rpm_order) and abs(orders.rpm_order) <= 180.0 + 1e-9


@FUZZ
@given(st.sampled_from(range(len(PACKETS))), st.lists(st.tuples(st.integers(0, 200), st.integers(0, 7)), max_size=6),
       st.integers(0, 60), st.binary(max_size=20))
def test_mutated_mavlink_never_breaks_the_parser(which, flips, cut, junk):
    """Bit flips (bad CRC, or a good CRC over changed fields when they hit the checksum's blind spot:
    never trusted for more than range), truncation, junk before and after."""
    packet = bytearray(PACKETS[which])
    for pos, bit in flips:
        if pos < len(packet):
            packet[pos] ^= 1 << bit
    data = junk + bytes(packet[:max(0, len(packet) - cut)]) + junk
    codec = mv.MavlinkCodec(1, 1)
    for msg in codec.parse(data):
        _check_parsed(msg)


@FUZZ
@given(st.sampled_from([math.nan, math.inf, -math.inf, 3.4e38, -3.4e38]), st.integers(0, 3), st.sampled_from([1, 3]))
def test_nan_and_inf_floats_on_the_wire_are_refused(bad, slot, which):
    """A HIL_STATE_QUATERNION or HIL_ACTUATOR_CONTROLS whose floats are NaN/Inf (packed by hand: our
    own builders refuse them) decodes to nothing the pilot or the plant would use."""
    link = mv.mavlink2.MAVLink(None, srcSystem=1, srcComponent=220)
    if which == 1:
        q = [1.0, 0.0, 0.0, 0.0]
        q[slot] = bad
        msg = link.hil_state_quaternion_encode(1000, q, 0.0, 0.0, bad if slot == 3 else 0.01, 0, 0, 0, 0, 0, 0,
                                               0, 0, 0, 0, 0)
    else:
        controls = [0.1] * 16
        controls[0 if slot < 2 else 2] = bad
        msg = link.hil_actuator_controls_encode(1000, controls, 128, 0)
    packet = msg.pack(link)
    for parsed in mv.MavlinkCodec(1, 1).parse(packet):
        _check_parsed(parsed)


@given(st.sampled_from(["RMB", "APB", "XTE", "RMC"]), st.lists(st.text(alphabet="0123456789.,-NSEWLRAVK*$ ", max_size=12),
                                                          max_size=16), st.booleans())
@settings(max_examples=200, deadline=None)
def test_a_chart_plotters_sentences_never_raise_and_every_one_is_accounted_for(kind, fields, good_checksum):
    """autopilot.plotter: whatever a plotter sends (checksummed or not), feed_line answers a leg or
    None and counts the line as used, bad, invalid or ignored; it never raises."""
    import pynmea2

    from autopilot.plotter import PlotterInput

    body = "EC" + kind + "," + ",".join(fields)
    checksum = pynmea2.NMEASentence.checksum(body) if good_checksum else 0
    p = PlotterInput()
    p.feed_line(f"${body}*{checksum:02X}", 1.0, (38.8, 122.0))
    assert sum(p.stats[k] for k in ("nmea0183_RMB", "nmea0183_APB", "nmea0183_XTE", "nmea0183_RMC",
                                    "nmea0183_bad_checksum", "nmea0183_bad_sentence", "nmea0183_invalid",
                                    "nmea0183_ignored")) >= 1
