"""Codecs compiled from the DBC against cantools (property-based, hypothesis): for every message of
every shipped DBC and profile, the compiled packer and unpacker give cantools' bytes and raw values,
and CanProfile.encode/decode/decode_fields give identical results with the compiler on and off."""

import math

import cantools
import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.wire.codecs import CodecError
from hil.wire.codecs import nmea2000 as n2k
from hil.wire.codecs.can import SEMANTIC_SIGNALS, CanProfile, compile_reason

PROFILES = ("default", "vendor_example")
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

_loaded = {(name, compiled): CanProfile.load(name, compiled=compiled) for name in PROFILES for compiled in (True, False)}


def _pair(name):
    """The compiled and the cantools profile, reset (stats, fast-packet counters and reassembler):
    loading one takes longer than an example."""
    pair = _loaded[name, True], _loaded[name, False]
    for p in pair:
        p.stats.clear()
        p.assembler = n2k.FastPacketAssembler()
        for spec in p._specs.values():
            spec.sequence = 0
    return pair


def _messages():
    """(profile, message) for each message of each shipped DBC once (profiles share the NMEA 2000 DBC)."""
    seen, out = set(), []
    for name in PROFILES:
        p = _loaded[name, True]
        for path, db in zip(p.dbc_paths, p.databases):
            for m in db.messages:
                if (path.name, m.name) not in seen:
                    seen.add((path.name, m.name))
                    out.append((name, m))
    return out


MESSAGES = _messages()
IDS = [f"{name}:{m.name}" for name, m in MESSAGES]


def test_every_shipped_message_is_compiled_big_endian_included():
    assert any(s.byte_order == "big_endian" for _, m in MESSAGES for s in m.signals)
    for name in PROFILES:
        assert all(_loaded[name, True].compiled.values()), name
        assert not any(_loaded[name, False].compiled.values()), name


def test_floats_and_multiplexed_messages_stay_on_cantools():
    db = cantools.database.load_string('''VERSION ""
BS_:
BU_:
BO_ 100 Plain: 8 Vector__XXX
 SG_ A : 0|16@1- (0.5,1) [-100|100] "" Vector__XXX
BO_ 101 Floaty: 8 Vector__XXX
 SG_ F : 0|32@1- (1,0) [0|0] "" Vector__XXX
BO_ 102 Muxed: 8 Vector__XXX
 SG_ Mux M : 0|8@1+ (1,0) [0|0] "" Vector__XXX
 SG_ X m0 : 8|8@1+ (1,0) [0|0] "" Vector__XXX
 SG_ Y m1 : 8|8@1+ (1,0) [0|0] "" Vector__XXX
SIG_VALTYPE_ 101 F : 1;
''', database_format="dbc")
    assert compile_reason(db.get_message_by_name("Plain")) is None
    assert compile_reason(db.get_message_by_name("Floaty")) == "float signal F"
    assert compile_reason(db.get_message_by_name("Muxed")) == "multiplexed"


def _raw_codes(message):
    """A strategy of one raw code per signal: anything in its bit range, its edges and all ones."""
    parts = {}
    for s in message.signals:
        lo, hi = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (0, (1 << s.length) - 1)
        parts[s.name] = st.one_of(st.integers(lo, hi), st.sampled_from(sorted({lo, hi, hi - 1, 0, -1 if s.is_signed else hi})))
    return st.fixed_dictionaries(parts)


@pytest.mark.parametrize("name,message", MESSAGES, ids=IDS)
@SETTINGS
@given(data=st.data())
def test_compiled_layout_packs_and_unpacks_as_cantools(name, message, data):
    spec = _loaded[name, True]._specs[message.name]
    layout = spec.layout
    codes = data.draw(_raw_codes(message))
    packed = layout.pack(codes)
    assert packed == message.encode(codes, scaling=False, strict=False, padding=False)
    # every code given overrides the defaults; a subset keeps the defaults of the rest, as cantools does
    subset = {k: v for k, v in codes.items() if data.draw(st.booleans())}
    reference = _loaded[name, False]._specs[message.name].layout
    assert layout.pack(subset) == reference.pack(subset)
    payload = data.draw(st.binary(min_size=message.length, max_size=message.length))
    want = {k: int(v) for k, v in message.decode(payload, decode_choices=False, scaling=False).items()}
    assert layout.unpack_all(payload) == want
    assert layout.unpack(payload) == reference.unpack(payload)
    # physical values as cantools scales them
    physical = message.decode(payload, decode_choices=False, scaling=True)
    for s in message.signals:
        assert math.isclose(want[s.name] * s.scale + s.offset, physical[s.name], rel_tol=1e-12, abs_tol=1e-12)


def _semantic_values(profile):
    """Random physical values of every semantic signal the profile maps: inside and beyond the valid
    range, its edges, zero, and None (not available)."""
    parts = {}
    for sem in profile.semantic_signals:
        lo, hi = profile.valid_range(sem)
        span = max(hi - lo, 1.0)
        parts[sem] = st.one_of(
            st.floats(lo - 0.1 * span, hi + 0.1 * span, allow_nan=False),
            st.sampled_from([lo, hi, 0.0, None, lo - profile.resolution(sem), hi + profile.resolution(sem)]))
    return st.fixed_dictionaries({}, optional=parts)


def _limits(profile):
    return st.fixed_dictionaries({}, optional={
        sem: st.floats(0.0, 2.0 * max(abs(x) for x in profile.valid_range(sem)), allow_nan=False)
        for sem in profile.semantic_signals})


@pytest.mark.parametrize("name", PROFILES)
@SETTINGS
@given(data=st.data())
def test_profile_encode_decode_identical_with_compiler_on_and_off(name, data):
    on, off = _pair(name)
    values = data.draw(_semantic_values(on))
    limits = data.draw(_limits(on))
    source = data.draw(st.integers(0, 252))
    a = on.encode(values, source_address=source, limits=limits)
    b = off.encode(values, source_address=source, limits=limits)
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in a] == \
           [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in b]
    for m in a:
        assert on.decode_frame(m) == off.decode_frame(m)
        assert on.decode_fields(m) == off.decode_fields(m)
    assert on.stats == off.stats


def _any_frame(profile, spec, data, any_source: bool) -> can.Message:
    """A frame with the id of message `spec` (from any source, or the DBC's) and random payload
    bytes, up to three short of the message's length (a single frame's at most)."""
    info = profile.message_info(spec)
    length = min(info["length"], 8)
    payload = data.draw(st.binary(min_size=max(0, length - 3), max_size=length))
    if info["pgn"] is None:
        return can.Message(arbitration_id=info["frame_id"], is_extended_id=False, data=payload)
    frame_id = (info["frame_id"] & ~0xFF) | data.draw(st.integers(0, 255)) if any_source else info["frame_id"]
    return can.Message(arbitration_id=frame_id, is_extended_id=True, data=payload)


@pytest.mark.parametrize("name", PROFILES)
@SETTINGS
@given(data=st.data())
def test_profile_decodes_any_frame_identically_with_compiler_on_and_off(name, data):
    on, off = _pair(name)
    spec = data.draw(st.sampled_from(sorted(on._specs)))
    msg = _any_frame(on, spec, data, any_source=True)
    assert on.decode_frame(msg) == off.decode_frame(msg)
    assert on.decode_fields(msg) == off.decode_fields(msg)
    assert on.stats == off.stats


def test_nonfinite_still_refused_when_compiled():
    on = CanProfile.load("default")
    with pytest.raises(CodecError):
        on.encode({"heading": float("nan")}, source_address=1)
    assert set(on.semantic_signals) <= set(SEMANTIC_SIGNALS)


_KEEPING = {name: CanProfile.load(name) for name in PROFILES}
for _p in _KEEPING.values():
    _p.keep_fields(_p.semantic_signals)  # every message that carries a signal decodes with its fields


@pytest.mark.parametrize("name", PROFILES)
@SETTINGS
@given(data=st.data())
def test_fields_decoded_with_the_frame_are_decode_fields(name, data):
    """`keep_fields`: the fields a frame brings along are `decode_fields`' (None where it gives None:
    a short or fast-packet frame), and the values are those of a profile that does not keep them."""
    keeping, plain = _KEEPING[name], _pair(name)[0]
    spec = data.draw(st.sampled_from(sorted(keeping._specs)))
    info = keeping.message_info(spec)
    msg = _any_frame(keeping, spec, data, any_source=False)
    payload = bytes(msg.data)
    keeping.assembler = n2k.FastPacketAssembler()
    got, want = keeping.decode_frame(msg), plain.decode_frame(msg)
    assert (got is None) == (want is None)
    if got is not None:
        assert got.values == want.values and want.fields is None
        kept = any(spec in keeping.messages_for(s) for s in keeping.semantic_signals)
        if info["fast_packet"] or len(payload) != info["length"] or not kept:
            assert got.fields is None
        else:
            assert got.fields == keeping.decode_fields(msg) and got.fields is not None
