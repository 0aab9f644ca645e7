"""NMEA 2000 network layer: 29-bit ids (PDU1/PDU2), fast packet, ISO NAME, address claim, ISO request."""

import can
import pytest
from cantools import j1939
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.wire.codecs import CodecError
from hil.wire.codecs import nmea2000 as n2k


@pytest.mark.parametrize("pgn, source, priority, destination, expected", [
    (127245, 0x10, 2, 255, 0x09F10D10),  # docs/protocol.md, 127245 example
    (127250, 0x00, 2, 255, 0x09F11200),
    (129025, 0xFD, 2, 255, 0x09F801FD),
    (129283, 0x23, 3, 255, 0x0DF90323),
    (61444, 0x00, 3, 255, 0x0CF00400),  # EEC1, PDU2
    (127237, 0x01, 7, 255, 0x1DF10501),
    (0, 0x27, 3, 0x00, 0x0C000027),  # TSC1, PDU1 to the engine at 0
    (0, 0x27, 0, 0x01, 0x00000127),
    (59904, 0x10, 6, 0xFF, 0x18EAFF10),  # ISO request, to global
    (59904, 0x10, 6, 0x23, 0x18EA2310),  # ISO request, to 0x23
    (60928, 0x42, 6, 0xFF, 0x18EEFF42),  # address claim
])
def test_id_compose_and_parse(pgn, source, priority, destination, expected):
    assert n2k.compose_id(pgn, source, priority, destination) == expected
    cid = n2k.parse_id(expected)
    assert (cid.pgn, cid.source, cid.priority, cid.destination) == (pgn, source, priority, destination)


def test_pdu2_ignores_destination():
    assert n2k.compose_id(127250, 1, 2, destination=0x05) == n2k.compose_id(127250, 1, 2)
    assert n2k.parse_id(0x09F11201).destination == 255


@pytest.mark.parametrize("kwargs", [
    dict(pgn=127250, source=1, priority=8), dict(pgn=127250, source=255), dict(pgn=0x20000, source=1),
    dict(pgn=59905, source=1), dict(pgn=0, source=1, destination=256)])
def test_bad_id_fields_refused(kwargs):
    with pytest.raises(CodecError):
        n2k.compose_id(**kwargs)


_PDU1_PGNS = st.builds(lambda dp, pf: dp << 16 | pf << 8, st.integers(0, 1), st.integers(0, 239))
_PDU2_PGNS = st.builds(lambda dp, pf, ps: dp << 16 | pf << 8 | ps, st.integers(0, 1), st.integers(240, 255),
                       st.integers(0, 255))


@settings(max_examples=200, deadline=None)
@given(pgn=st.one_of(_PDU1_PGNS, _PDU2_PGNS), source=st.integers(0, 254), priority=st.integers(0, 7),
       destination=st.integers(0, 255))
def test_id_round_trip(pgn, source, priority, destination):
    cid = n2k.parse_id(n2k.compose_id(pgn, source, priority, destination))
    assert (cid.pgn, cid.source, cid.priority) == (pgn, source, priority)
    assert cid.destination == (destination if n2k.is_pdu1(pgn) else 255)


@settings(max_examples=300, deadline=None)
@given(can_id=st.integers(0, 0x1FFFFFFF))
def test_parse_id_agrees_with_cantools_j1939(can_id):
    ref = j1939.frame_id_unpack(can_id)
    cid = n2k.parse_id(can_id)
    assert cid.pgn == j1939.pgn_from_frame_id(can_id) == n2k.pgn_of(can_id)
    assert (cid.priority, cid.source) == (ref.priority, ref.source_address)
    assert cid.destination == (ref.pdu_specific if ref.pdu_format < 240 else 255)
    if not ref.reserved and cid.source != 255:  # 255 is never a valid source address
        assert n2k.compose_id(cid.pgn, cid.source, cid.priority, cid.destination) == can_id


# ------------------------------------------------------------------------------------ fast packet
def test_fast_packet_frames_layout():
    frames = n2k.fast_packet_frames(bytes(range(21)), sequence=3)
    assert [f.hex() for f in frames] == ["6015000102030405", "61060708090a0b0c", "620d0e0f10111213",
                                         "6314ffffffffffff"]


def test_fast_packet_sequence_wraps_mod_8():
    assert n2k.fast_packet_frames(b"\x01" * 9, sequence=9)[0][0] == 1 << 5


def test_fast_packet_too_long_or_empty_refused():
    with pytest.raises(CodecError):
        n2k.fast_packet_frames(bytes(224), 0)
    with pytest.raises(CodecError):
        n2k.fast_packet_frames(b"", 0)


@settings(max_examples=100, deadline=None)
@given(payload=st.binary(min_size=1, max_size=223), sequence=st.integers(0, 7))
def test_fast_packet_round_trip(payload, sequence):
    asm = n2k.FastPacketAssembler()
    out = [asm.feed(0x10, 127237, f) for f in n2k.fast_packet_frames(payload, sequence)]
    assert out[-1] == payload
    assert all(o is None for o in out[:-1])
    assert asm.pending == 0


def test_fast_packet_interleaved_senders_and_pgns():
    a = n2k.fast_packet_frames(b"A" * 21, 1)
    b = n2k.fast_packet_frames(b"B" * 30, 2)
    c = n2k.fast_packet_frames(b"C" * 15, 1)
    asm = n2k.FastPacketAssembler()
    done = []
    for fa, fb, fc in zip(a, b, c + [None] * 5):
        for src, pgn, f in ((0x10, 127237, fa), (0x11, 127237, fb), (0x10, 126996, fc)):
            if f is not None:
                r = asm.feed(src, pgn, f)
                if r is not None:
                    done.append((src, pgn, r))
    for f in b[len(a):]:
        r = asm.feed(0x11, 127237, f)
        if r is not None:
            done.append((0x11, 127237, r))
    assert sorted(done) == sorted([(0x10, 127237, b"A" * 21), (0x11, 127237, b"B" * 30), (0x10, 126996, b"C" * 15)])


def test_fast_packet_missing_frame_dropped_and_counted():
    frames = n2k.fast_packet_frames(bytes(21), 0)
    asm = n2k.FastPacketAssembler()
    assert [asm.feed(1, 127237, f) for f in (frames[0], frames[2], frames[3])] == [None, None, None]
    assert asm.stats["fast_packet_out_of_order"] == 1
    assert asm.stats["fast_packet_orphan_frame"] == 1
    assert asm.pending == 0


def test_fast_packet_wrong_sequence_and_bad_length():
    asm = n2k.FastPacketAssembler()
    f0 = n2k.fast_packet_frames(bytes(21), 0)
    f1 = n2k.fast_packet_frames(bytes(21), 1)
    assert asm.feed(1, 127237, f0[0]) is None
    assert asm.feed(1, 127237, f1[1]) is None  # sequence 1 frame into a sequence 0 message
    assert asm.stats["fast_packet_out_of_order"] == 1
    assert asm.feed(1, 127237, bytes([0, 0, 1, 2, 3, 4, 5, 6])) is None  # length byte 0
    assert asm.feed(1, 127237, bytes([0, 250]) + bytes(6)) is None  # longer than 223
    assert asm.stats["fast_packet_bad_length"] == 2
    assert asm.feed(1, 127237, b"\x00") is None
    assert asm.stats["fast_packet_short_frame"] == 1


def test_fast_packet_stale_stream_dropped():
    asm = n2k.FastPacketAssembler(timeout_s=0.75)
    f = n2k.fast_packet_frames(bytes(21), 0)
    asm.feed(1, 127237, f[0], now=10.0)
    assert asm.feed(1, 127237, f[1], now=11.0) is None
    assert asm.stats["fast_packet_stale"] == 1


# ------------------------------------------------------------------------------------ NAME / claim
def test_iso_name_vector():
    name = n2k.IsoName(unique_number=12345, manufacturer_code=2046, device_function=150, device_class=40,
                       industry_group=4, arbitrary_address_capable=True)
    # unique 0x3039 | mfr 2046 << 21, then instance 0, function 150 (0x96), class 40 << 1, group 4 << 4 | AAC
    assert name.to_bytes().hex().upper() == "3930C0FF009650C0"
    assert n2k.IsoName.from_bytes(bytes.fromhex("3930C0FF009650C0")) == name
    assert n2k.IsoName.from_int(name.to_int()) == name


def test_iso_name_field_too_wide_refused():
    with pytest.raises(CodecError):
        n2k.IsoName(unique_number=1 << 21).to_bytes()


def test_address_claim_and_request_frames():
    name = n2k.IsoName(unique_number=7)
    claim = n2k.address_claim_frame(name, 0x10)
    assert claim.arbitration_id == 0x18EEFF10 and claim.is_extended_id
    assert n2k.parse_address_claim(claim) == (0x10, name)
    req = n2k.iso_request_frame(60928, source=0x20)
    assert req.arbitration_id == 0x18EAFF20
    assert bytes(req.data).hex().upper() == "00EE00"
    assert n2k.parse_iso_request(req) == 60928
    assert n2k.parse_iso_request(claim) is None
    assert n2k.parse_iso_request(can.Message(arbitration_id=0x18EAFF20, is_extended_id=True, data=b"\x00")) is None


def test_claimer_answers_requests_global_and_direct():
    claimer = n2k.AddressClaimer(n2k.IsoName(unique_number=1), preferred_address=0x10)
    assert [m.arbitration_id for m in claimer.start()] == [0x18EEFF10]
    assert [m.arbitration_id for m in claimer.handle(n2k.iso_request_frame(60928, 0x20))] == [0x18EEFF10]
    assert [m.arbitration_id for m in claimer.handle(n2k.iso_request_frame(60928, 0x20, destination=0x10))] == [0x18EEFF10]
    assert claimer.handle(n2k.iso_request_frame(60928, 0x20, destination=0x11)) == []
    assert claimer.handle(n2k.iso_request_frame(126996, 0x20)) == []  # other PGNs: not ours to answer
    assert claimer.stats["requests_answered"] == 2


def test_a_request_to_a_device_for_a_pgn_it_does_not_support_is_nacked():
    """ISO 11783-3: a request addressed to the device for a PGN it does not support gets 59392 ISO
    Acknowledgement, control 1 (NACK), group function 0xFF, the PGN requested, to global; a global
    request for it gets nothing; the PGNs it supports get their answers."""
    claimer = n2k.AddressClaimer(n2k.IsoName(unique_number=1), preferred_address=0x10)
    claimer.start()
    [nack] = claimer.handle(n2k.iso_request_frame(127250, 0x20, destination=0x10))
    assert nack.arbitration_id == 0x18E8FF10 and len(nack.data) == 8
    assert bytes(nack.data).hex().upper() == "01FFFFFFFF12F101"
    assert n2k.parse_iso_acknowledgement(nack) == {"control": 1, "group_function": 0xFF, "pgn": 127250, "source": 0x10}
    assert claimer.handle(n2k.iso_request_frame(127250, 0x20)) == []                    # global: no answer
    assert claimer.handle(n2k.iso_request_frame(127250, 0x20, destination=0x11)) == []  # not ours
    assert [m.arbitration_id for m in claimer.handle(n2k.iso_request_frame(60928, 0x20, destination=0x10))] == [0x18EEFF10]
    assert claimer.stats["requests_nacked"] == 1 and n2k.PGN_ISO_ACKNOWLEDGEMENT in n2k.NETWORK_PGNS
    assert n2k.parse_iso_acknowledgement(n2k.iso_request_frame(127250, 0x20)) is None


def test_claim_contention_lower_name_wins():
    strong = n2k.AddressClaimer(n2k.IsoName(unique_number=1), preferred_address=0x10)
    weak = n2k.AddressClaimer(n2k.IsoName(unique_number=2), preferred_address=0x10)
    claim_strong, claim_weak = strong.start()[0], weak.start()[0]
    # the strong one sees the weak claim on its address and defends it
    assert [m.arbitration_id for m in strong.handle(claim_weak)] == [0x18EEFF10]
    # the weak one sees the strong claim and moves to the next free address
    answer = weak.handle(claim_strong)
    assert weak.address == 0x11 and [m.arbitration_id for m in answer] == [0x18EEFF11]
    assert weak.peers[0x10] == strong.name
    assert strong.handle(answer[0]) == [] and strong.peers[0x11] == weak.name


def test_claim_contention_not_arbitrary_capable_cannot_claim():
    # the arbitrary-address-capable bit is the NAME's top bit: a fixed-address device outranks a
    # self-configurable one, so the winner here is fixed-address too, with the lower unique number
    strong = n2k.AddressClaimer(n2k.IsoName(unique_number=1, arbitrary_address_capable=False), 0x10)
    fixed = n2k.AddressClaimer(n2k.IsoName(unique_number=2, arbitrary_address_capable=False), 0x10)
    answer = fixed.handle(strong.start()[0])
    assert fixed.address == n2k.NULL_ADDRESS and not fixed.claimed
    assert [m.arbitration_id for m in answer] == [0x18EEFFFE]
    assert fixed.stats["cannot_claim"] == 1


def test_claimer_ignores_own_echo_and_garbage():
    claimer = n2k.AddressClaimer(n2k.IsoName(unique_number=1), preferred_address=0x10)
    assert claimer.handle(claimer.start()[0]) == []
    assert claimer.handle(can.Message(arbitration_id=0x18EEFF20, is_extended_id=True, data=b"\x01")) == []
    assert claimer.stats["malformed_claim"] == 1
    assert claimer.handle(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"")) == []
