"""CAN profile: the bench's semantic signals <-> CAN frames, with every layout taken from a DBC file.

A *profile* (TOML, shipped ones in ``hil/wire/profiles/``) names one or more DBC files (read by cantools) and
maps each semantic signal to a DBC message and signal, with sign, unit and scale conversion. Field
integration is a different DBC plus a different profile file; no code changes. Format and wire map:
docs/protocol.md.

Semantic signals and their units (SI inside, rpm and lat/lon degrees as the contract says):

    rudder_order, rudder_position, rudder_limit   rad   (> 0 = rudder to starboard)
    heading, cog, heading_to_steer, track_course  rad   [0, 2 pi), clockwise from north
    yaw_rate                                      rad/s (> 0 = bow to starboard)
    rpm_order, rpm                                rpm
    lat, lon                                      deg
    sog                                           m/s
    xte                                           m     (> 0 = ship to starboard of the track)
    nav_origin_wp, nav_destination_wp             -     a chart plotter's leg (129284): waypoint numbers
    nav_destination_lat, nav_destination_lon      deg   ... and the destination's position
    nav_bearing_origin_to_destination             rad   [0, 2 pi)
    route_wp0_id, route_wp0_lat, route_wp0_lon    -, deg, deg   a plotter's route list (129285): origin
    route_wp1_id, route_wp1_lat, route_wp1_lon    -, deg, deg   ... and destination

Matching: 29-bit frames are matched by PGN (priority, source and, for PDU1, destination are free);
11-bit frames by their exact id. "Not available" codes decode to None and None encodes to them. Values
outside a field's valid range are clamped to it (counted in `stats["clamped"]`), never wrapped; angle
signals marked ``wrap = "2pi"`` are first brought into [0, 2 pi). NaN or inf given to `encode` raises
`hil.wire.codecs.CodecError`. `decode` never raises: it returns None and counts the reason in `stats`.

Per frame, no cantools code runs: when a profile loads, each DBC message's layout as cantools reads it
is compiled (`_CompiledLayout`) into integer shifts and masks on ``int.from_bytes(data, "little")``
(Intel signals) and ``int.from_bytes(data, "big")`` (Motorola signals, as in the vendor DBC), with
sign extension and a base payload holding the not-available codes and the profile's constants.
cantools stays the reference and the fall-back (`_CantoolsLayout`) for what the compiler does not
take: multiplexed messages and float signals (`compile_reason` says which; every shipped message
compiles). ``CanProfile.load(name, compiled=False)`` sends every frame through cantools; the bytes
and values are the same either way.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, NamedTuple

import can
import cantools

from hil.wire.codecs import CodecError
from hil.wire.codecs import nmea2000 as n2k
from hil.wire.angles import wrap_2pi, wrap_pi
from hil.wire.errors import ConfigError
from hil.wire.schema import Table, read_toml

PROFILE_DIR = Path(__file__).resolve().parent.parent / "profiles"
DBC_DIR = Path(__file__).resolve().parent.parent / "dbc"


# semantic signal -> (unit, dimension); the unit is what encode() takes and decode() returns.
SEMANTIC_SIGNALS: dict[str, str] = {
    "rudder_order": "rad",
    "rudder_position": "rad",
    "rudder_limit": "rad",
    "rpm_order": "rpm",
    "rpm": "rpm",
    "heading": "rad",
    "yaw_rate": "rad/s",
    "lat": "deg",
    "lon": "deg",
    "cog": "rad",
    "sog": "m/s",
    "xte": "m",
    "heading_to_steer": "rad",
    "track_course": "rad",
    # a chart plotter's leg (autopilot.plotter): 129284 Navigation Data, 129285 Route/WP Information
    "nav_origin_wp": "",
    "nav_destination_wp": "",
    "nav_destination_lat": "deg",
    "nav_destination_lon": "deg",
    "nav_bearing_origin_to_destination": "rad",
    "route_wp0_id": "",
    "route_wp0_lat": "deg",
    "route_wp0_lon": "deg",
    "route_wp1_id": "",
    "route_wp1_lat": "deg",
    "route_wp1_lon": "deg",
}

# unit -> (dimension, factor to the dimension's base unit)
_UNITS: dict[str, tuple[str, float]] = {
    "": ("number", 1.0),  # a count or an identifier (a waypoint number)
    "rad": ("angle", 1.0),
    "deg": ("angle", math.pi / 180.0),
    "0.01deg": ("angle", math.pi / 18000.0),
    "rad/s": ("angular_rate", 1.0),
    "deg/s": ("angular_rate", math.pi / 180.0),
    "deg/min": ("angular_rate", math.pi / 10800.0),
    "rpm": ("rotation", 1.0),
    "rps": ("rotation", 60.0),
    "m/s": ("speed", 1.0),
    "kn": ("speed", 1852.0 / 3600.0),
    "km/h": ("speed", 1.0 / 3.6),
    "m": ("length", 1.0),
    "cm": ("length", 0.01),
    "km": ("length", 1000.0),
    "NM": ("length", 1852.0),
}


def unit_factor(from_unit: str, to_unit: str) -> float | None:
    """Multiplier taking a value in `from_unit` to `to_unit`, or None if they are not comparable."""
    a, b = _UNITS.get(from_unit), _UNITS.get(to_unit)
    if a is None or b is None or a[0] != b[0]:
        return None
    return a[1] / b[1]


@dataclass(frozen=True)
class SignalMap:
    """One semantic signal carried by one DBC signal: dbc_physical = gain * si + offset."""

    semantic: str
    message: str
    signal: str
    gain: float
    offset: float = 0.0
    wrap: str | None = None  # "2pi" or "pi": angle brought into range before encoding and after decoding


@dataclass(frozen=True)
class _Field:
    """Raw-level facts of one DBC signal: valid raw range and its not-available code."""

    name: str
    raw_min: int
    raw_max: int
    not_available: int
    scale: float
    offset: float


@dataclass
class _MessageSpec:
    dbc_message: Any  # cantools Message
    pgn: int | None  # None for an 11-bit frame
    priority: int
    destination: int
    fast_packet: bool
    fields: dict[str, _Field]
    maps: list[SignalMap] = field(default_factory=list)
    constants: dict[str, float] = field(default_factory=dict)
    derived: dict[str, dict] = field(default_factory=dict)
    sequence: int = 0  # fast-packet sequence counter, per message
    layout: Any = None  # _CompiledLayout or _CantoolsLayout, built when the profile is constructed
    constant_clamps: int = 0  # constants outside their field's range: counted `clamped` per frame, as sent
    map_fields: tuple = ()  # ((SignalMap, its _Field), ...) in `maps` order, for encode
    # decode: ((index into the unpacked codes, SignalMap, its _Field), ...), the maps a frame gives
    # values for: all of `maps`, or (`read_first_only`) those whose semantic this message is first for
    read_fields: tuple = ()


class DecodedFrame(NamedTuple):
    """A decoded frame: its DBC message name, id fields, and the semantic values it carried (a named
    tuple: built for every frame received, at a third of a frozen dataclass's cost)."""

    message: str
    pgn: int | None
    source: int | None
    destination: int | None
    priority: int | None
    values: dict[str, float | None]
    # every DBC field as `CanProfile.decode_fields` gives it, for the messages named by
    # `CanProfile.keep_fields` (a receiver that checks reference fields), else None
    fields: dict[str, float | None] | None = None


def _field_facts(sig) -> _Field:
    n = sig.length
    if sig.is_signed:
        lo_bits, hi_bits = -(1 << (n - 1)), (1 << (n - 1)) - 1
        not_available = hi_bits
    else:
        lo_bits, hi_bits = 0, (1 << n) - 1
        not_available = hi_bits
    scale = float(sig.conversion.scale)
    offset = float(sig.conversion.offset)
    # the DBC's [min|max] is the valid range (shipped DBCs exclude the reserved top codes of numeric
    # fields and include them for lookups); without one, only the not-available code is excluded
    raw_min, raw_max = lo_bits, hi_bits
    if sig.minimum is None and sig.maximum is None:
        raw_max = hi_bits - 1
    if sig.minimum is not None:
        raw_min = max(raw_min, math.ceil((float(sig.minimum) - offset) / scale - 1e-6))
    if sig.maximum is not None:
        raw_max = min(raw_max, math.floor((float(sig.maximum) - offset) / scale + 1e-6))
    return _Field(sig.name, int(raw_min), int(raw_max), int(not_available), scale, offset)


def _wrap(value: float, how: str | None) -> float:
    """A signal map's ``wrap``: "2pi" to [0, 2 pi), "pi" to [-pi, pi), None as it is."""
    if how == "2pi":
        return wrap_2pi(value)
    if how == "pi":
        return wrap_pi(value)
    return value


def _round_half_away(x: float) -> int:
    return int(math.floor(x + 0.5)) if x >= 0 else -int(math.floor(-x + 0.5))


_NO_LIMITS: Mapping[str, float] = {}
_NO_FIELDS: Mapping[str, float] = {}
_RX_IDS_KEPT = 1024  # decode's cache of parsed 29-bit ids (a bus has a few dozen)


# ----------------------------------------------------------------------------------------- layouts
def compile_reason(message) -> str | None:
    """Why the compiler does not take cantools message `message` (None when it does): multiplexed
    messages and float signals stay on cantools."""
    if message.is_multiplexed():
        return "multiplexed"
    for sig in message.signals:
        if sig.is_float:
            return f"float signal {sig.name}"
        if sig.byte_order not in ("little_endian", "big_endian"):
            return f"byte order {sig.byte_order!r} of {sig.name}"
    return None


class _CantoolsLayout:
    """Reference packer/unpacker: every frame goes through cantools (raw codes, no scaling)."""

    compiled = False

    def __init__(self, message, base: dict[str, int], names: list[str]):
        self.message, self.base, self.names = message, base, names

    def pack(self, codes: Mapping[str, int]) -> bytes:
        raw = dict(self.base)
        raw.update(codes)
        return self.message.encode(raw, scaling=False, strict=False, padding=False)

    def unpack(self, data: bytes) -> list[int]:
        raw = self.message.decode(data, decode_choices=False, scaling=False)
        return [int(raw[n]) for n in self.names]

    def unpack_all(self, data: bytes) -> dict[str, int]:
        raw = self.message.decode(data, decode_choices=False, scaling=False)
        return {n: int(v) for n, v in raw.items()}


class _CompiledLayout:
    """One message's layout as integer shifts and masks, precomputed from cantools' reading of the DBC.

    The payload is one integer: little-endian (Intel) signals sit at `start` of
    ``int.from_bytes(data, "little")``; big-endian (Motorola) signals, whose DBC start bit is their
    most significant bit in cantools' sawtooth numbering, sit at ``(length-1 - start//8)*8 + start%8 -
    bits + 1`` of ``int.from_bytes(data, "big")``. A message with both keeps two integers.
    `base` is the payload with every signal at its default code (not available or the profile's
    constant); unused bits are zero, as cantools writes them with ``padding=False``.
    """

    compiled = True

    def __init__(self, message, base: dict[str, int], names: list[str]):
        self.length = message.length
        self.slots: dict[str, tuple[bool, int, int, int]] = {}  # name -> (big, shift, mask, sign bit or 0)
        for sig in message.signals:
            if sig.byte_order == "little_endian":
                big, shift = False, sig.start
            else:
                big, shift = True, (self.length - 1 - sig.start // 8) * 8 + sig.start % 8 - sig.length + 1
            self.slots[sig.name] = (big, shift, (1 << sig.length) - 1,
                                    (1 << (sig.length - 1)) if sig.is_signed else 0)
        self.has_big = any(s[0] for s in self.slots.values())
        self.has_little = any(not s[0] for s in self.slots.values())
        # per signal (big, shift, mask, bits cleared) for pack; base payload with the defaults
        self._put = {n: (b, s, m, ~(m << s)) for n, (b, s, m, _) in self.slots.items()}
        self.base_little, self.base_big = 0, 0
        for name, code in base.items():
            self.base_little, self.base_big = self._set(self.base_little, self.base_big, name, code)
        self._get = [self.slots[n] for n in names]
        self._get_all = list(self.slots.items())

    def _set(self, little: int, big: int, name: str, code: int) -> tuple[int, int]:
        b, shift, mask, clear = self._put[name]
        if b:
            return little, (big & clear) | ((code & mask) << shift)
        return (little & clear) | ((code & mask) << shift), big

    def pack(self, codes: Mapping[str, int]) -> bytes:
        n = self.length
        if not self.has_big:
            v = self.base_little
            put = self._put
            for name, code in codes.items():
                _, shift, mask, clear = put[name]
                v = (v & clear) | ((code & mask) << shift)
            return v.to_bytes(n, "little")
        little, big = self.base_little, self.base_big
        for name, code in codes.items():
            little, big = self._set(little, big, name, code)
        if not self.has_little:
            return big.to_bytes(n, "big")
        return (little | int.from_bytes(big.to_bytes(n, "big"), "little")).to_bytes(n, "little")

    def _ints(self, data: bytes) -> tuple[int, int]:
        return (int.from_bytes(data, "little") if self.has_little else 0,
                int.from_bytes(data, "big") if self.has_big else 0)

    @staticmethod
    def _field(little: int, big: int, slot) -> int:
        b, shift, mask, sign = slot
        r = ((big if b else little) >> shift) & mask
        return r - (sign << 1) if sign and r & sign else r

    def unpack(self, data: bytes) -> list[int]:
        if not self.has_big:
            v = int.from_bytes(data, "little")
            out = []
            for _, shift, mask, sign in self._get:
                r = (v >> shift) & mask
                out.append(r - (sign << 1) if sign and r & sign else r)
            return out
        little, big = self._ints(data)
        return [self._field(little, big, s) for s in self._get]

    def unpack_all(self, data: bytes) -> dict[str, int]:
        little, big = self._ints(data)
        return {n: self._field(little, big, s) for n, s in self._get_all}


class CanProfile:
    """Semantic signals <-> `can.Message` through DBC layouts. Build with `CanProfile.load(name_or_path)`.

    `stats` (a Counter) records everything the receive path drops (unknown_id, wrong_dlc,
    unexpected_source, fast_packet_*, decode_error, error_frame) and what the send path adjusted
    (clamped, refused_nonfinite, unmapped). The only state is that Counter, the fast-packet sequence
    counters and the reassembler: one profile object per process (or per bus) is the intended use.
    """

    def __init__(self, source: str, name: str, dbc_paths: list[Path], databases: list,
                 specs: dict[str, _MessageSpec], signal_maps: dict[str, list[SignalMap]],
                 compiled: bool = True):
        self.source = source
        self.name = name
        self.dbc_paths = dbc_paths
        self.databases = databases
        self._specs = specs
        self.signal_maps = signal_maps
        self._by_pgn: dict[int, _MessageSpec] = {}
        self._by_std_id: dict[int, _MessageSpec] = {}
        for spec in specs.values():
            if spec.pgn is None:
                self._by_std_id[spec.dbc_message.frame_id] = spec
            else:
                self._by_pgn[spec.pgn] = spec
        self.stats: Counter = Counter()
        for spec in specs.values():
            # every frame starts from these codes: not available, or the profile's constant
            base = {name: f.not_available for name, f in spec.fields.items()}
            for sname, phys in spec.constants.items():
                base[sname] = self._to_raw(spec.fields[sname], phys)
            spec.constant_clamps = self.stats.pop("clamped", 0)
            m = spec.dbc_message
            layout = _CompiledLayout if compiled and compile_reason(m) is None else _CantoolsLayout
            spec.layout = layout(m, base, [smap.signal for smap in spec.maps])
            spec.map_fields = tuple((smap, spec.fields[smap.signal]) for smap in spec.maps)
            spec.read_fields = tuple((i, smap, f) for i, (smap, f) in enumerate(spec.map_fields))
        self.compiled = {name: spec.layout.compiled for name, spec in specs.items()}
        self.assembler = n2k.FastPacketAssembler()
        self._received: dict[str, tuple] = {}  # as_received: semantic -> (its first map, that field)
        # encode: per tuple of semantic names, what each name is (mapped or not) and the messages they
        # fill; per (PGN, source, priority, destination) the 29-bit id. Built on first use, so the
        # per-frame path does no look-ups by name.
        self._plans: dict[tuple, tuple] = {}
        self._ids: dict[tuple, int] = {}
        self._rx_ids: dict[int, tuple] = {}  # decode: 29-bit id of a known PGN -> (its spec, its CanId)
        self._full_fields: frozenset = frozenset()  # keep_fields: messages decoded with all their fields

    # ------------------------------------------------------------------------------------- loading
    @classmethod
    def load(cls, name_or_path: str | Path = "default", compiled: bool = True) -> "CanProfile":
        """Load a shipped profile by name (``default``, ``vendor_example``) or a TOML file by path.

        `compiled` (default) packs and unpacks frames with layouts compiled from the DBC; False sends
        every frame through cantools, the reference (same bytes, same values, slower).

        Raises ConfigError naming the file and the field for anything wrong (missing DBC, unknown
        message or signal, unknown semantic signal, incompatible units).
        """
        text = str(name_or_path)
        path = Path(text)
        if not (text.endswith(".toml") or path.exists()):
            path = PROFILE_DIR / f"{text}.toml"
            if not path.exists():
                shipped = sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))
                raise ConfigError(text, None, f"no such CAN profile; shipped profiles: {', '.join(shipped)}, "
                                              "or give a path to a .toml file")
        if not path.exists():
            raise ConfigError(path, None, "CAN profile file not found")
        return cls.from_dict(read_toml(path), source=str(path), base_dir=path.parent, compiled=compiled)

    @classmethod
    def from_dict(cls, data: Mapping, source: str = "<dict>", base_dir: Path | None = None,
                  compiled: bool = True) -> "CanProfile":
        """Build a profile from an already parsed TOML table (see docs/protocol.md for the keys)."""
        root = Table(source, "", dict(data))
        name = root.string("name", Path(source).stem)
        root.raw("description", "")
        dbc_entry = root.raw("dbc", None)
        if isinstance(dbc_entry, str):
            dbc_entry = [dbc_entry]
        if not dbc_entry or not all(isinstance(d, str) for d in dbc_entry):
            raise ConfigError(source, "dbc", "a DBC file name or a list of them")
        dbc_paths, databases = [], []
        for i, entry in enumerate(dbc_entry):
            candidates = [Path(entry)] if Path(entry).is_absolute() else (
                ([base_dir / entry] if base_dir else []) + [DBC_DIR / entry])
            found = next((p for p in candidates if p.exists()), None)
            if found is None:
                raise ConfigError(source, f"dbc[{i}]", f"DBC file {entry!r} not found (looked in "
                                                       f"{', '.join(str(c.parent) for c in candidates)})")
            try:
                databases.append(n2k.load_dbc(found))
            except Exception as exc:
                raise ConfigError(found, None, f"not a valid DBC file ({exc})") from exc
            dbc_paths.append(found)

        specs: dict[str, _MessageSpec] = {}
        pgn_owner: dict[int, str] = {}
        for db, path in zip(databases, dbc_paths):
            for m in db.messages:
                if m.name in specs:
                    raise ConfigError(path, m.name, "message name defined twice across the profile's DBCs")
                if m.is_extended_frame:
                    cid = n2k.parse_id(m.frame_id)
                    pgn, priority, destination = cid.pgn, cid.priority, cid.destination
                    if pgn in pgn_owner:
                        raise ConfigError(path, m.name, f"PGN {pgn} already defined by {pgn_owner[pgn]}")
                    pgn_owner[pgn] = m.name
                else:
                    pgn, priority, destination = None, 0, n2k.GLOBAL_ADDRESS
                if m.length > 8 and not m.is_extended_frame:
                    raise ConfigError(path, m.name, "an 11-bit frame longer than 8 bytes")
                if m.length > n2k.FAST_PACKET_MAX_BYTES:
                    raise ConfigError(path, m.name, f"longer than a fast packet ({n2k.FAST_PACKET_MAX_BYTES} bytes)")
                specs[m.name] = _MessageSpec(
                    dbc_message=m, pgn=pgn, priority=priority, destination=destination,
                    fast_packet=m.length > 8, fields={s.name: _field_facts(s) for s in m.signals})

        signal_maps: dict[str, list[SignalMap]] = {}
        signals = root.table("signals", {})
        for semantic, entry in signals.items():
            key = signals.key(semantic)
            if semantic not in SEMANTIC_SIGNALS:
                raise ConfigError(source, key, f"unknown semantic signal; expected one of {sorted(SEMANTIC_SIGNALS)}")
            entries = entry if isinstance(entry, list) else [entry]
            for j, one in enumerate(entries):
                k = key if len(entries) == 1 else f"{key}[{j}]"
                smap = cls._signal_map(semantic, Table(source, k, one), specs)
                specs[smap.message].maps.append(smap)
                signal_maps.setdefault(semantic, []).append(smap)

        messages = root.table("messages", {})
        for mname, _ in messages.items():
            key = messages.key(mname)
            if mname not in specs:
                raise ConfigError(source, key, f"no such message in the DBC files; have {sorted(specs)}")
            spec = specs[mname]
            opts = messages.table(mname)
            spec.priority = opts.integer("priority", spec.priority, min_value=0, max_value=7, expected="an integer 0..7")
            spec.destination = opts.integer("destination", spec.destination, min_value=0, max_value=255,
                                            expected="an integer 0..255")
            constants = opts.table("constants", {})
            for sname, _ in constants.items():
                if sname not in spec.fields:
                    raise constants.error(sname, f"no such signal in {mname}")
                spec.constants[sname] = constants.number(sname)
            derive = opts.table("derive", {})
            for sname, _ in derive.items():
                if sname not in spec.fields:
                    raise derive.error(sname, f"no such signal in {mname}")
                rule = derive.table(sname)
                rule.string("sign_of", choices=sorted(SEMANTIC_SIGNALS))
                for case in ("positive", "negative", "zero"):
                    rule.number(case, None)
                rule.finish(what="key")
                spec.derived[sname] = dict(rule.data)
            opts.finish(what="key")
        root.finish(what="key")
        return cls(source, name, dbc_paths, databases, specs, signal_maps, compiled=compiled)

    @staticmethod
    def _signal_map(semantic, one: Table, specs) -> SignalMap:
        """One semantic signal's map: `one` is its table (message, signal, sign, scale, offset, wrap)."""
        mname = one.string("message", choices=sorted(specs))
        sname = one.raw("signal")
        dbc_sig = next((s for s in specs[mname].dbc_message.signals if s.name == sname), None)
        if dbc_sig is None:
            names = [s.name for s in specs[mname].dbc_message.signals]
            raise one.error("signal", f"a signal of {mname}, one of {names}")
        sign = one.raw("sign", 1)
        if sign not in (1, -1) or isinstance(sign, bool):
            raise one.error("sign", "1 or -1")
        scale = one.number("scale", None)
        if scale == 0:
            raise one.error("scale", "a finite non-zero number")
        if scale is None:
            scale = unit_factor(SEMANTIC_SIGNALS[semantic], dbc_sig.unit or "")
            if scale is None:
                raise ConfigError(one.source, one.prefix,
                                  f"the DBC unit {dbc_sig.unit!r} of {mname}.{sname} does not convert "
                                  f"from {SEMANTIC_SIGNALS[semantic]!r}; give scale = <dbc value per "
                                  f"{SEMANTIC_SIGNALS[semantic]}>")
        offset = one.number("offset", 0.0)
        wrap = one.string("wrap", None, choices=("2pi", "pi"))
        one.finish(what="key")
        return SignalMap(semantic, mname, sname, float(sign) * float(scale), float(offset), wrap)

    # ------------------------------------------------------------------------------------- facts
    @property
    def semantic_signals(self) -> list[str]:
        """The semantic signals this profile maps."""
        return sorted(self.signal_maps)

    def keep_fields(self, semantics: Iterable[str]) -> None:
        """From now on, frames of the messages carrying `semantics` decode with all their DBC fields
        (`DecodedFrame.fields`, as `decode_fields` gives them) from the same unpacking: a receiver
        that checks a heading's or a course's reference field needs no second decode."""
        self._full_fields = frozenset(m for semantic in semantics for m in self.messages_for(semantic))

    def read_first_only(self) -> None:
        """From now on a frame gives a value for a semantic signal only if its message is the first
        the profile maps that signal to (``rpm = [EEC1, EngineRapid]``: shaft speed from EEC1 alone).
        A receiver that takes each quantity from one source (the autopilot) ignores the copies a
        profile sends for other devices, such as an engine gateway's 127488 for a chart plotter, and
        reads what `as_received` gives the in-process loop: the first mapping's resolution."""
        for spec in self._specs.values():
            spec.read_fields = tuple((i, smap, f) for i, (smap, f) in enumerate(spec.map_fields)
                                     if self.signal_maps[smap.semantic][0] is smap)

    def messages_for(self, semantic: str) -> list[str]:
        """DBC message names that carry `semantic` in this profile."""
        return [m.message for m in self.signal_maps.get(semantic, [])]

    def message_info(self, name: str) -> dict:
        """pgn, priority, destination, length, fast_packet of a DBC message (for docs and tests)."""
        spec = self._specs[name]
        return {"pgn": spec.pgn, "priority": spec.priority, "destination": spec.destination,
                "length": spec.dbc_message.length, "fast_packet": spec.fast_packet,
                "frame_id": spec.dbc_message.frame_id}

    def resolution(self, semantic: str) -> float:
        """The wire resolution of `semantic` in its unit (the smallest step of its first DBC field)."""
        smap = self.signal_maps[semantic][0]
        f = self._specs[smap.message].fields[smap.signal]
        return abs(f.scale / smap.gain)

    def valid_range(self, semantic: str) -> tuple[float, float]:
        """(min, max) of `semantic` in its unit that the first DBC field carries without clamping."""
        smap = self.signal_maps[semantic][0]
        f = self._specs[smap.message].fields[smap.signal]
        a = ((f.raw_min * f.scale + f.offset) - smap.offset) / smap.gain
        b = ((f.raw_max * f.scale + f.offset) - smap.offset) / smap.gain
        return (min(a, b), max(a, b))

    def as_received(self, semantic: str, value: float, limit: float | None = None) -> float:
        """`value` as a receiver of this profile's frames decodes it: through the first DBC field of
        `semantic` (rounded to its resolution, clamped to its valid range, angles wrapped), without
        building a frame; `limit` as `encode`'s `limits` for that name (the code toward zero where the
        nearest would decode beyond it). The in-process loop gives the autopilot and the plant what the
        wire would."""
        found = self._received.get(semantic)
        if found is None:
            smap = self.signal_maps[semantic][0]
            found = self._received[semantic] = (smap, self._specs[smap.message].fields[smap.signal])
        smap, f = found
        return self._from_raw(f, smap, self._code_of(smap, f, float(value), limit)[0])

    def _code_of(self, smap: SignalMap, f: _Field, value: float, limit: float | None) -> tuple[int, float]:
        """The raw code `value` (in `smap`'s unit) is sent as, and the value a receiver decodes from
        it: wrapped, clamped to +-`limit` (None: none), rounded to the nearest code, and where that
        code would decode beyond the limit the code next to it toward zero (see `encode`)."""
        wrap = smap.wrap
        if wrap is not None:
            value = _wrap(value, wrap)
        if limit is not None:
            value = min(max(value, -abs(limit)), abs(limit))
        gain, offset = smap.gain, smap.offset
        code = self._to_raw(f, gain * value + offset, wrap=wrap)
        decoded = ((code * f.scale + f.offset) - offset) / gain
        if limit is not None and abs(decoded) > abs(limit):
            # one code toward zero: the nearest was at most half a step beyond the limit
            code -= 1 if (decoded > 0) == (f.scale / gain > 0) else -1
            decoded = ((code * f.scale + f.offset) - offset) / gain
        return code, decoded

    # ------------------------------------------------------------------------------------- encode
    def encode(self, signal_values: Mapping[str, float | None], source_address: int,
               priority: int | None = None, destination: int | None = None,
               limits: Mapping[str, float] | None = None,
               fields: Mapping[str, float] | None = None) -> list[can.Message]:
        """Frames carrying `signal_values` (semantic name -> value in its unit, None = not available).

        Signals sharing a DBC message go in one frame; DBC signals not given get the profile's
        constants or derived values or else their not-available code (reserved bits all ones). Known
        semantic signals this profile does not map are skipped (counted `unmapped`); unknown names and
        NaN/inf raise CodecError. Messages longer than 8 bytes come out as fast-packet frames.
        `priority` and `destination` (PDU1 only) override the profile's defaults for every frame.

        `limits` (semantic name -> magnitude in its unit) bound what the receiver decodes: the value
        is clamped to +-limit and, where the nearest code would decode beyond the limit (35 deg is
        0.610865 rad, whose nearest 1e-4 rad code is 0.6109 rad = 35.002 deg), the code next to it
        toward zero is sent instead. A derived field (``sign_of``) follows the value as encoded, so a
        value that encodes as zero carries the field's ``zero`` choice.

        `fields` (DBC field name -> physical value) set unmapped fields of the messages sent over the
        profile's constants, for this call: a magnetic compass sends 127250 with ``Reference`` 1 and
        its ``Deviation`` and ``Variation``. A name no message sent has raises CodecError.
        """
        keys = tuple(signal_values)
        plan = self._plans.get(keys)
        if plan is None:
            plan = self._plan(keys)
        names, specs = plan
        values: dict[str, float | None] = {}
        stats = self.stats
        for semantic, mapped in names:
            if not mapped:
                stats["unmapped"] += 1
                continue
            value = signal_values[semantic]
            if value is not None:
                try:
                    value = float(value)
                except (TypeError, ValueError) as exc:
                    raise CodecError(f"encode: {semantic} = {value!r} is not a number") from exc
                if not math.isfinite(value):
                    stats["refused_nonfinite"] += 1
                    raise CodecError(f"encode: {semantic} = {value!r} is not finite; send None for "
                                     "'not available'")
            values[semantic] = value
        if fields:
            unknown = set(fields) - {f for spec in specs for f in spec.fields}
            if unknown:
                raise CodecError(f"encode: no field {sorted(unknown)[0]!r} in {[spec.dbc_message.name for spec in specs]}")
        frames: list[can.Message] = []
        for spec in specs:
            frames.extend(self._encode_message(spec, values, signal_values, source_address,
                                               priority, destination, limits or _NO_LIMITS, fields or _NO_FIELDS))
        return frames

    def _plan(self, keys: tuple) -> tuple:
        """`encode`'s plan for these semantic names, in their order: ((name, mapped?), ...) and the
        specs of the messages they fill, in the order of first use. Unknown names raise CodecError
        (never cached)."""
        names, specs = [], {}
        for semantic in keys:
            if semantic not in SEMANTIC_SIGNALS:
                raise CodecError(f"encode: unknown semantic signal {semantic!r}; expected one of "
                                 f"{sorted(SEMANTIC_SIGNALS)}")
            maps = self.signal_maps.get(semantic)
            names.append((semantic, bool(maps)))
            for smap in maps or ():
                specs.setdefault(smap.message, self._specs[smap.message])
        plan = self._plans[keys] = (tuple(names), tuple(specs.values()))
        return plan

    def _encode_message(self, spec: _MessageSpec, values: dict, all_values: Mapping, source_address,
                        priority, destination, limits: Mapping[str, float], fields: Mapping[str, float] = _NO_FIELDS):
        if spec.constant_clamps:
            self.stats["clamped"] += spec.constant_clamps
        codes: dict[str, int] = {}  # derived and mapped codes over the layout's defaults
        sent: dict[str, float] = {}  # semantic -> the value as the receiver will decode it
        to_raw, code_of = self._to_raw, self._code_of
        for smap, f in spec.map_fields:
            value = values.get(smap.semantic)
            if value is None:
                continue  # not given, or not available: stays not available
            code, decoded = code_of(smap, f, value, limits.get(smap.semantic) if limits else None)
            codes[smap.signal] = code
            sent.setdefault(smap.semantic, decoded)
        if spec.derived or fields:
            derived: dict[str, int] = {}
            for sname, rule in spec.derived.items():
                v = sent.get(rule["sign_of"], all_values.get(rule["sign_of"]))
                if v is None or not math.isfinite(v):
                    continue
                choice = rule.get("positive") if v > 0 else rule.get("negative") if v < 0 else rule.get("zero")
                if choice is not None:
                    derived[sname] = to_raw(spec.fields[sname], float(choice))
            for sname, value in fields.items():  # this call's DBC fields over the constants
                if sname in spec.fields:
                    derived[sname] = to_raw(spec.fields[sname], float(value))
            derived.update(codes)  # a mapped signal wins over a derived one
            codes = derived
        data = spec.layout.pack(codes)
        if spec.pgn is None:
            return [can.Message(arbitration_id=spec.dbc_message.frame_id, is_extended_id=False, data=data)]
        key = (spec.pgn, source_address, priority, destination)
        can_id = self._ids.get(key)
        if can_id is None:
            can_id = n2k.compose_id(
                spec.pgn, source_address, spec.priority if priority is None else priority,
                spec.destination if destination is None else destination)
            self._ids[key] = can_id
        if not spec.fast_packet:
            return [can.Message(arbitration_id=can_id, is_extended_id=True, data=data)]
        chunks = n2k.fast_packet_frames(data, spec.sequence)
        spec.sequence = (spec.sequence + 1) % 8
        return [can.Message(arbitration_id=can_id, is_extended_id=True, data=c) for c in chunks]

    def _to_raw(self, f: _Field, physical: float, wrap: str | None = None) -> int:
        """Nearest raw code, clamped to the valid range (counted), compared in float first so that
        a huge value cannot overflow the rounding."""
        x = (physical - f.offset) / f.scale
        if x >= f.raw_max + 0.5:
            if wrap == "2pi" and x < f.raw_max + 2.5:
                return max(f.raw_min, 0)  # just under 2 pi rounds up past the top code: that is 0 rad
            self.stats["clamped"] += 1
            return f.raw_max
        if x < f.raw_min - 0.5:
            self.stats["clamped"] += 1
            return f.raw_min
        return min(max(_round_half_away(x), f.raw_min), f.raw_max)

    @staticmethod
    def _from_raw(f: _Field, smap: SignalMap, raw: int) -> float:
        """The semantic value of a valid raw code of field `f` mapped by `smap`."""
        return _wrap(((raw * f.scale + f.offset) - smap.offset) / smap.gain, smap.wrap)

    # ------------------------------------------------------------------------------------- decode
    def decode(self, msg: can.Message, sources: Iterable[int] | None = None) -> dict[str, float | None] | None:
        """Semantic values of `msg` (None for each not-available field), or None when the frame is
        not for this profile, malformed, from a source not in `sources`, or a fast-packet frame that
        does not complete a message. Never raises; the reason is counted in `stats`."""
        frame = self.decode_frame(msg, sources)
        return None if frame is None else frame.values

    def decode_frame(self, msg: can.Message, sources: Iterable[int] | None = None) -> DecodedFrame | None:
        """Like `decode` but also returns the message name, PGN, source, destination and priority."""
        try:
            return self._decode_frame(msg, sources)
        except Exception:  # the receive path never raises
            self.stats["decode_error"] += 1
            return None

    def _decode_frame(self, msg: can.Message, sources) -> DecodedFrame | None:
        if msg.is_error_frame or msg.is_remote_frame:
            self.stats["error_frame"] += 1
            return None
        cid = None
        if msg.is_extended_id:
            known = self._rx_ids.get(msg.arbitration_id)
            if known is None:
                cid = n2k.parse_id(msg.arbitration_id)
                spec = self._by_pgn.get(cid.pgn)
                if spec is not None:
                    if len(self._rx_ids) >= _RX_IDS_KEPT:  # a flood of ids of known PGNs: start again
                        self._rx_ids.clear()
                    self._rx_ids[msg.arbitration_id] = (spec, cid)
            else:
                spec, cid = known
        else:
            spec = self._by_std_id.get(msg.arbitration_id)
        if spec is None:
            self.stats["unknown_id"] += 1
            return None
        if sources is not None and cid is not None and cid.source not in sources:
            self.stats["unexpected_source"] += 1
            return None
        data = bytes(msg.data)
        length = spec.dbc_message.length
        whole = not spec.fast_packet and len(data) == length and spec.dbc_message.name in self._full_fields
        if spec.fast_packet:
            payload = self.assembler.feed(cid.source, cid.pgn, data, now=msg.timestamp or None)
            if payload is None:
                return None
            if len(payload) != length:
                self.stats["wrong_length"] += 1
                return None
            data = payload
        elif len(data) != length:
            if len(data) > length or not self._fits(spec, len(data)):
                self.stats["wrong_dlc"] += 1
                return None
            # NMEA 2000 senders may drop trailing reserved bytes (a 5-byte 127251 is common)
            self.stats["short_frame_padded"] += 1
            data = data.ljust(length, b"\xff")
        values: dict[str, float | None] = {}
        fields = None
        if whole:  # all fields from one unpacking: `decode_fields`' values, and the mapped ones
            raw = spec.layout.unpack_all(data)
            fields = self._physical_fields(spec, raw)
            codes = [raw[smap.signal] for smap, _f in spec.map_fields]
        else:
            codes = spec.layout.unpack(data)
        for i, smap, f in spec.read_fields:
            r = codes[i]
            if r < f.raw_min or r > f.raw_max:
                values[smap.semantic] = None
                continue
            value = ((r * f.scale + f.offset) - smap.offset) / smap.gain  # = _from_raw
            values[smap.semantic] = value if smap.wrap is None else _wrap(value, smap.wrap)
        if cid is None:
            return DecodedFrame(spec.dbc_message.name, None, None, None, None, values, fields)
        return DecodedFrame(spec.dbc_message.name, cid.pgn, cid.source, cid.destination, cid.priority, values, fields)

    @staticmethod
    def _physical_fields(spec: _MessageSpec, raw: Mapping[str, int]) -> dict[str, float | None]:
        """Each DBC field of `spec` as a physical value from its raw code (not available or out of
        its valid range: None)."""
        out = {}
        for name, f in spec.fields.items():
            r = raw[name]
            out[name] = None if r < f.raw_min or r > f.raw_max else r * f.scale + f.offset
        return out

    @staticmethod
    def _fits(spec: _MessageSpec, nbytes: int) -> bool:
        """True when every mapped signal lies inside the first `nbytes` bytes."""
        for smap in spec.maps:
            sig = spec.dbc_message.get_signal_by_name(smap.signal)
            if sig.byte_order == "little_endian":
                last_byte = (sig.start + sig.length - 1) // 8
            else:  # big-endian: from bit start%8 of the start byte down, then into the following bytes
                rest = max(0, sig.length - (sig.start % 8 + 1))
                last_byte = sig.start // 8 + (rest + 7) // 8
            if last_byte >= nbytes:
                return False
        return bool(spec.maps)

    def decode_fields(self, msg: can.Message) -> dict[str, float | None] | None:
        """All DBC signals of a single-frame message as physical values (not-available -> None), for
        logs and tools; None if unknown or malformed. Does not touch the fast-packet reassembler."""
        try:
            if msg.is_extended_id:
                known = self._rx_ids.get(msg.arbitration_id)
                spec = known[0] if known is not None else self._by_pgn.get(n2k.pgn_of(msg.arbitration_id))
            else:
                spec = self._by_std_id.get(msg.arbitration_id)
            if spec is None or spec.fast_packet or len(msg.data) != spec.dbc_message.length:
                return None
            return self._physical_fields(spec, spec.layout.unpack_all(bytes(msg.data)))
        except Exception:
            return None

