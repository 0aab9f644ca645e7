"""NMEA 2000 / SAE J1939 network layer as pure functions and small state machines (no I/O, no clock).

Owns: the 29-bit identifier (priority, data page, PDU format, PDU specific, source address), fast packet
framing and reassembly (NMEA 2000 Appendix / ISO 11783-3 style multi-frame messages up to 223 bytes),
the 64-bit ISO NAME, ISO Address Claim (PGN 60928), ISO Request (PGN 59904) and its NACK (ISO
Acknowledgement, PGN 59392), and what every NMEA 2000
device does besides its data: 126996 Product Information on request and 126993 Heartbeat every 60 s.

Identifier layout (bit 28 .. 0):  priority(3) | EDP(1)=0 | DP(1) | PF(8) | PS(8) | SA(8).
PGN = DP<<16 | PF<<8 | (PS if PF >= 240 else 0).  For PF < 240 (PDU1) PS is the destination address.

The ISO NAME, the request payload, the product information and the heartbeat are encoded by cantools
from the messages ``IsoAddressClaim``, ``IsoRequest``, ``IsoAcknowledgement``, ``ProductInformation`` and ``Heartbeat`` of
``hil/wire/dbc/nmea2000_shiphil.dbc``; the identifier helpers are shifts checked against
``cantools.j1939`` in the tests.
"""

from __future__ import annotations

import functools
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import can
import cantools

from hil.wire.codecs import CodecError

PGN_ISO_ACKNOWLEDGEMENT = 59392
PGN_ISO_REQUEST = 59904
PGN_ADDRESS_CLAIM = 60928
PGN_HEARTBEAT = 126993
PGN_PRODUCT_INFORMATION = 126996
# the network-management PGNs every device handles itself (never a profile's data)
NETWORK_PGNS = frozenset((PGN_ISO_ACKNOWLEDGEMENT, PGN_ISO_REQUEST, PGN_ADDRESS_CLAIM, PGN_HEARTBEAT,
                          PGN_PRODUCT_INFORMATION))
GLOBAL_ADDRESS = 255  # destination "all devices"
NULL_ADDRESS = 254  # source of a device that could not claim an address
MAX_UNICAST_ADDRESS = 253
PRIORITY_ADDRESS_CLAIM = 6
PRIORITY_ISO_REQUEST = 6
PRIORITY_PRODUCT_INFORMATION = 6
PRIORITY_HEARTBEAT = 7
# NMEA 2000: every device sends 126993 Heartbeat at this interval (the default; the field says it)
HEARTBEAT_INTERVAL_S = 60.0
HEARTBEAT_SEQUENCE_MODULO = 253  # the counter runs 0..252, then from 0 again
NMEA2000_VERSION = 2.100  # the database version the bench's devices say they follow (126996)
PRODUCT_TEXT_BYTES = 32   # each of 126996's four text fields, ASCII padded with 0xFF

FAST_PACKET_MAX_BYTES = 223  # 6 bytes in frame 0 + 31 * 7
FAST_PACKET_FIRST_FRAME_BYTES = 6
FAST_PACKET_NEXT_FRAME_BYTES = 7
# ISO 11783-5: a device waits 250 ms after its claim before it sends other traffic. Processes own the
# clock, so this module only publishes the figure.
ADDRESS_CLAIM_SETTLE_S = 0.25

_DBC_PATH = Path(__file__).resolve().parent.parent / "dbc" / "nmea2000_shiphil.dbc"


def load_dbc(path) -> "cantools.database.Database":
    """The cantools database of the DBC file at `path`, parsed once per process and file version (the
    profile's layouts and this module's network messages read the same file: one parse, not two, at
    each program's start). Treat it as read-only: it is shared."""
    path = Path(path).resolve()
    st = path.stat()
    return _load_dbc(str(path), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=16)
def _load_dbc(path: str, _mtime_ns: int, _size: int):
    return cantools.database.load_file(path)


def _network_db():
    return load_dbc(_DBC_PATH)


# --------------------------------------------------------------------------------------- identifiers
def is_pdu1(pgn: int) -> bool:
    """True when the PGN's PDU format is < 240, i.e. the PS byte of the id is a destination address."""
    return ((pgn >> 8) & 0xFF) < 240


@dataclass(frozen=True)
class CanId:
    """A parsed 29-bit identifier. `destination` is 255 (global) for PDU2 PGNs."""

    priority: int
    pgn: int
    source: int
    destination: int = GLOBAL_ADDRESS


def compose_id(pgn: int, source: int, priority: int = 6, destination: int = GLOBAL_ADDRESS) -> int:
    """Build the 29-bit id. PDU1 PGNs (PF < 240) carry `destination` in PS; PDU2 ignore it.

    Raises CodecError for a priority outside 0..7, a source outside 0..254, a destination outside
    0..255, a PGN outside 0..0x1FFFF, or a PDU1 PGN whose low byte is not 0.
    """
    if not 0 <= priority <= 7:
        raise CodecError(f"CAN id: priority {priority!r} outside 0..7")
    if not 0 <= source <= NULL_ADDRESS:
        raise CodecError(f"CAN id: source address {source!r} outside 0..254")
    if not 0 <= pgn <= 0x1FFFF:
        raise CodecError(f"CAN id: PGN {pgn!r} outside 0..131071")
    pdu_format = (pgn >> 8) & 0xFF
    if pdu_format < 240:
        if pgn & 0xFF:
            raise CodecError(f"CAN id: PDU1 PGN {pgn} must have a low byte of 0 (it is the destination)")
        if not 0 <= destination <= GLOBAL_ADDRESS:
            raise CodecError(f"CAN id: destination address {destination!r} outside 0..255")
        pdu_specific = destination
    else:
        pdu_specific = pgn & 0xFF
    return priority << 26 | ((pgn >> 16) & 1) << 24 | pdu_format << 16 | pdu_specific << 8 | source


def pgn_of(can_id: int) -> int:
    """The PGN of a 29-bit id (`parse_id`'s, without building the CanId): the data page, PDU format
    and, for PDU2 (format >= 240), PDU specific bits; a PDU1 frame's PS byte is its destination."""
    can_id &= 0x1FFFFFFF
    return (can_id >> 8) & (0x3FFFF if (can_id >> 16) & 0xFF >= 240 else 0x3FF00)


def parse_id(can_id: int) -> CanId:
    """Split a 29-bit id into priority, PGN, source and destination (255 for PDU2).

    Plain shifts, because this runs for every received frame (cantools.j1939.frame_id_unpack, which
    the tests use as the reference, re-parses a bitstruct format on every call: ~100 us).
    The PGN includes the EDP bit as bit 17, as cantools.j1939.pgn_from_frame_id does."""
    can_id &= 0x1FFFFFFF
    pdu_format = (can_id >> 16) & 0xFF
    pdu_specific = (can_id >> 8) & 0xFF
    pgn = ((can_id >> 24) & 0x3) << 16 | pdu_format << 8
    if pdu_format >= 240:
        return CanId(can_id >> 26, pgn | pdu_specific, can_id & 0xFF, GLOBAL_ADDRESS)
    return CanId(can_id >> 26, pgn, can_id & 0xFF, pdu_specific)


# --------------------------------------------------------------------------------------- fast packet
def fast_packet_frames(payload: bytes, sequence: int) -> list[bytes]:
    """Split `payload` into fast-packet frame data (8 bytes each).

    Frame 0: byte 0 = sequence<<5 | 0, byte 1 = total length, then 6 payload bytes; frame i: byte 0 =
    sequence<<5 | i, then 7 payload bytes. The last frame is padded with 0xFF. `sequence` is the 3-bit
    counter the sender increments per message of a PGN (taken modulo 8).
    """
    payload = bytes(payload)
    if not payload:
        raise CodecError("fast packet: empty payload")
    if len(payload) > FAST_PACKET_MAX_BYTES:
        raise CodecError(f"fast packet: payload of {len(payload)} bytes exceeds {FAST_PACKET_MAX_BYTES}")
    seq = (sequence & 0x7) << 5
    frames = [bytes([seq, len(payload)]) + payload[:FAST_PACKET_FIRST_FRAME_BYTES]]
    rest = payload[FAST_PACKET_FIRST_FRAME_BYTES:]
    index = 1
    while rest:
        frames.append(bytes([seq | index]) + rest[:FAST_PACKET_NEXT_FRAME_BYTES])
        rest = rest[FAST_PACKET_NEXT_FRAME_BYTES:]
        index += 1
    frames[-1] = frames[-1].ljust(8, b"\xff")
    return frames


@dataclass
class _Partial:
    sequence: int
    length: int
    next_index: int
    data: bytearray
    started_at: float | None


class FastPacketAssembler:
    """Reassembles fast-packet messages, one stream per (source address, PGN), so interleaved senders
    and interleaved PGNs do not mix.

    `feed(source, pgn, data, now=None)` returns the complete payload (exactly `length` bytes) when the
    last frame arrives, else None. It never raises: a frame out of order, a new sequence before the old
    one finished, a missing first frame, a bad length byte, or a short frame drops the stream and is
    counted in `stats` (a Counter). With `timeout_s` and `now` given, a stream older than the timeout
    is dropped as stale (NMEA 2000 expects the frames of one message within 750 ms).
    """

    def __init__(self, timeout_s: float | None = 0.75):
        self.timeout_s = timeout_s
        self.stats: Counter = Counter()
        self._streams: dict[tuple[int, int], _Partial] = {}

    def feed(self, source: int, pgn: int, data: bytes, now: float | None = None) -> bytes | None:
        try:
            return self._feed(source, pgn, bytes(data), now)
        except Exception:  # the receive path never raises
            self.stats["fast_packet_error"] += 1
            return None

    def _feed(self, source: int, pgn: int, data: bytes, now: float | None) -> bytes | None:
        key = (source, pgn)
        if len(data) < 2:
            self.stats["fast_packet_short_frame"] += 1
            self._streams.pop(key, None)
            return None
        sequence, index = data[0] >> 5, data[0] & 0x1F
        partial = self._streams.get(key)
        if (partial is not None and self.timeout_s is not None and now is not None
                and partial.started_at is not None and now - partial.started_at > self.timeout_s):
            self.stats["fast_packet_stale"] += 1
            del self._streams[key]
            partial = None
        if index == 0:
            if partial is not None:
                self.stats["fast_packet_incomplete"] += 1  # a new message began before the old finished
            length = data[1]
            if length == 0 or length > FAST_PACKET_MAX_BYTES:
                self.stats["fast_packet_bad_length"] += 1
                self._streams.pop(key, None)
                return None
            chunk = data[2:2 + min(length, FAST_PACKET_FIRST_FRAME_BYTES)]
            partial = _Partial(sequence, length, 1, bytearray(chunk), now)
            self._streams[key] = partial
            self.stats["fast_packet_started"] += 1
        else:
            if partial is None:
                self.stats["fast_packet_orphan_frame"] += 1
                return None
            if sequence != partial.sequence or index != partial.next_index:
                self.stats["fast_packet_out_of_order"] += 1
                del self._streams[key]
                return None
            need = partial.length - len(partial.data)
            chunk = data[1:1 + min(need, FAST_PACKET_NEXT_FRAME_BYTES)]
            if len(chunk) < min(need, FAST_PACKET_NEXT_FRAME_BYTES):
                self.stats["fast_packet_short_frame"] += 1
                del self._streams[key]
                return None
            partial.data += chunk
            partial.next_index += 1
        if len(partial.data) >= partial.length:
            del self._streams[key]
            self.stats["fast_packet_completed"] += 1
            return bytes(partial.data[: partial.length])
        return None

    @property
    def pending(self) -> int:
        """Number of messages begun but not complete."""
        return len(self._streams)


# --------------------------------------------------------------------------------------- ISO NAME
# NMEA 2000 device classes / functions used by the bench (NMEA 2000 Appendix B.6 lists, as canboat's
# DEVICE_CLASS and DEVICE_FUNCTION lookups name them). A function code means something only within
# its class: 140 is "Engine" in class 50 and "Ownship Attitude" in class 60.
DEVICE_CLASS_STEERING = 40  # "Steering and Control surfaces"
DEVICE_CLASS_PROPULSION = 50
DEVICE_CLASS_NAVIGATION = 60
DEVICE_FUNCTION_AUTOPILOT = 150  # class 40 "Autopilot"
DEVICE_FUNCTION_RUDDER = 155  # class 40 "Rudder"
DEVICE_FUNCTION_HEADING_SENSOR = 160  # class 40 "Heading Sensors" (the magnetic compass of a pilot)
DEVICE_FUNCTION_ENGINE = 140  # class 50 "Engine"
DEVICE_FUNCTION_ATTITUDE = 140  # class 60 "Ownship Attitude": heading, rate of turn (the gyro)
DEVICE_FUNCTION_GNSS = 145  # class 60 "Ownship Position (GNSS)"
INDUSTRY_GROUP_MARINE = 4
# 2046 is not a registered NMEA manufacturer: the bench's devices announce themselves as experimental.
MANUFACTURER_CODE_SHIPHIL = 2046


@dataclass(frozen=True)
class IsoName:
    """The 64-bit ISO 11783-5 NAME. The lower `to_int()` wins an address contention."""

    unique_number: int
    manufacturer_code: int = MANUFACTURER_CODE_SHIPHIL
    device_instance_lower: int = 0
    device_instance_upper: int = 0
    device_function: int = DEVICE_FUNCTION_AUTOPILOT
    device_class: int = DEVICE_CLASS_STEERING
    system_instance: int = 0
    industry_group: int = INDUSTRY_GROUP_MARINE
    arbitrary_address_capable: bool = True

    _FIELDS = (
        ("UniqueNumber", "unique_number"), ("ManufacturerCode", "manufacturer_code"),
        ("DeviceInstanceLower", "device_instance_lower"), ("DeviceInstanceUpper", "device_instance_upper"),
        ("DeviceFunction", "device_function"), ("DeviceClass", "device_class"),
        ("SystemInstance", "system_instance"), ("IndustryGroup", "industry_group"),
        ("ArbitraryAddressCapable", "arbitrary_address_capable"),
    )

    def to_bytes(self) -> bytes:
        """The 8 data bytes of an address claim (little-endian NAME), encoded by cantools."""
        message = _network_db().get_message_by_name("IsoAddressClaim")
        values = {dbc: int(getattr(self, attr)) for dbc, attr in self._FIELDS}
        values["Spare"] = 0
        try:
            return message.encode(values, scaling=False, strict=True)
        except Exception as exc:
            raise CodecError(f"ISO NAME {self}: a field is outside its bit width ({exc})") from exc

    def to_int(self) -> int:
        return int.from_bytes(self.to_bytes(), "little")

    @classmethod
    def from_bytes(cls, data: bytes) -> "IsoName":
        message = _network_db().get_message_by_name("IsoAddressClaim")
        raw = message.decode(bytes(data), decode_choices=False, scaling=False)
        kwargs = {attr: int(raw[dbc]) for dbc, attr in cls._FIELDS}
        kwargs["arbitrary_address_capable"] = bool(kwargs["arbitrary_address_capable"])
        return cls(**kwargs)

    @classmethod
    def from_int(cls, value: int) -> "IsoName":
        return cls.from_bytes(int(value).to_bytes(8, "little"))


def address_claim_frame(name: IsoName, source: int) -> can.Message:
    """The ISO Address Claim (PGN 60928, to global, priority 6) for `name` from `source`
    (254 = "cannot claim")."""
    return can.Message(
        arbitration_id=compose_id(PGN_ADDRESS_CLAIM, source, PRIORITY_ADDRESS_CLAIM, GLOBAL_ADDRESS),
        is_extended_id=True, data=name.to_bytes())


def iso_request_frame(requested_pgn: int, source: int, destination: int = GLOBAL_ADDRESS) -> can.Message:
    """An ISO Request (PGN 59904) for `requested_pgn`, 3 data bytes (PGN little-endian)."""
    message = _network_db().get_message_by_name("IsoRequest")
    data = message.encode({"RequestedPgn": requested_pgn}, scaling=False, strict=True)
    return can.Message(
        arbitration_id=compose_id(PGN_ISO_REQUEST, source, PRIORITY_ISO_REQUEST, destination),
        is_extended_id=True, data=data)


ISO_NACK = 1  # 59392's Control: 0 ACK, 1 NACK, 2 access denied, 3 cannot respond (address busy)
GROUP_FUNCTION_NONE = 0xFF  # 59392's group function value when the request was not a group function's


def iso_acknowledgement_frame(pgn: int, source: int, control: int = ISO_NACK) -> can.Message:
    """An ISO Acknowledgement (PGN 59392, ISO 11783-3) of `pgn` from `source`, to the global address:
    by default the NACK a device sends for a PGN it was asked for and does not support."""
    message = _network_db().get_message_by_name("IsoAcknowledgement")
    data = message.encode({"Control": control, "GroupFunction": GROUP_FUNCTION_NONE, "Reserved": 0xFFFFFF,
                           "AcknowledgedPgn": pgn}, scaling=False, strict=True)
    return can.Message(
        arbitration_id=compose_id(PGN_ISO_ACKNOWLEDGEMENT, source, PRIORITY_ISO_REQUEST, GLOBAL_ADDRESS),
        is_extended_id=True, data=data)


def parse_iso_acknowledgement(msg: can.Message) -> dict | None:
    """59392's fields (Control, GroupFunction, AcknowledgedPgn) and its source, or None if `msg` is
    not one (or malformed)."""
    try:
        if not msg.is_extended_id or parse_id(msg.arbitration_id).pgn != PGN_ISO_ACKNOWLEDGEMENT or len(msg.data) != 8:
            return None
        message = _network_db().get_message_by_name("IsoAcknowledgement")
        fields = message.decode(bytes(msg.data), decode_choices=False, scaling=False)
        return {"control": int(fields["Control"]), "group_function": int(fields["GroupFunction"]),
                "pgn": int(fields["AcknowledgedPgn"]), "source": parse_id(msg.arbitration_id).source}
    except Exception:
        return None


def parse_iso_request(msg: can.Message) -> int | None:
    """The requested PGN of an ISO Request frame, or None if `msg` is not one (or malformed)."""
    try:
        if not msg.is_extended_id or parse_id(msg.arbitration_id).pgn != PGN_ISO_REQUEST:
            return None
        if len(msg.data) < 3:
            return None
        message = _network_db().get_message_by_name("IsoRequest")
        return int(message.decode(bytes(msg.data[:3]), decode_choices=False, scaling=False)["RequestedPgn"])
    except Exception:
        return None


def parse_address_claim(msg: can.Message) -> tuple[int, IsoName] | None:
    """(source address, NAME) of an Address Claim frame, or None if `msg` is not one (or malformed)."""
    try:
        if not msg.is_extended_id or parse_id(msg.arbitration_id).pgn != PGN_ADDRESS_CLAIM:
            return None
        if len(msg.data) != 8:
            return None
        return parse_id(msg.arbitration_id).source, IsoName.from_bytes(bytes(msg.data))
    except Exception:
        return None


# --------------------------------------------------------------------------------- product, heartbeat
_PRODUCT_TEXT = (("ModelId", "model_id"), ("SoftwareVersionCode", "software_version"),
                 ("ModelVersion", "model_version"), ("ModelSerialCode", "serial_code"))


@dataclass(frozen=True)
class ProductInfo:
    """What a device says it is in 126996 Product Information (134 bytes, a fast packet). The text
    fields are ASCII, at most 32 bytes each."""

    model_id: str
    software_version: str
    model_version: str = ""
    serial_code: str = ""
    product_code: int = 0
    nmea2000_version: float = NMEA2000_VERSION
    certification_level: int = 0
    load_equivalency: int = 1  # x 50 mA

    def to_bytes(self) -> bytes:
        """The 134 data bytes, encoded by cantools (each text field in four 64-bit pieces)."""
        message = _network_db().get_message_by_name("ProductInformation")
        values = {"Nmea2000Version": int(round(self.nmea2000_version * 1000)), "ProductCode": self.product_code,
                  "CertificationLevel": self.certification_level, "LoadEquivalency": self.load_equivalency}
        for dbc, attr in _PRODUCT_TEXT:
            text = getattr(self, attr)
            try:
                raw = text.encode("ascii")
            except UnicodeEncodeError:
                raise CodecError(f"product information: {attr} {text!r} is not ASCII") from None
            if len(raw) > PRODUCT_TEXT_BYTES:
                raise CodecError(f"product information: {attr} {text!r} is longer than {PRODUCT_TEXT_BYTES} bytes")
            raw = raw.ljust(PRODUCT_TEXT_BYTES, b"\xff")
            for i in range(4):
                values[f"{dbc}{i}"] = int.from_bytes(raw[8 * i:8 * i + 8], "little")
        try:
            return message.encode(values, scaling=False, strict=True)
        except Exception as exc:
            raise CodecError(f"product information {self}: a field is outside its range ({exc})") from exc

    @classmethod
    def from_bytes(cls, data: bytes) -> "ProductInfo":
        """The product information in a reassembled 126996 payload; CodecError if it is not one. Text
        fields lose their padding (0xFF, NUL, spaces and '@', as canboat strips them)."""
        message = _network_db().get_message_by_name("ProductInformation")
        if len(data) != message.length:
            raise CodecError(f"product information: {len(data)} bytes, expected {message.length}")
        raw = message.decode(bytes(data), decode_choices=False, scaling=False)
        texts = {}
        for dbc, attr in _PRODUCT_TEXT:
            field = b"".join(int(raw[f"{dbc}{i}"]).to_bytes(8, "little") for i in range(4))
            texts[attr] = field.rstrip(b"\xff\x00 @").decode("ascii", errors="replace")
        return cls(product_code=int(raw["ProductCode"]), nmea2000_version=int(raw["Nmea2000Version"]) / 1000.0,
                   certification_level=int(raw["CertificationLevel"]), load_equivalency=int(raw["LoadEquivalency"]),
                   **texts)


def product_information_frames(info: ProductInfo, source: int, sequence: int) -> list[can.Message]:
    """126996 Product Information from `source` (to all), as the fast-packet frames of `sequence`."""
    can_id = compose_id(PGN_PRODUCT_INFORMATION, source, PRIORITY_PRODUCT_INFORMATION)
    return [can.Message(arbitration_id=can_id, is_extended_id=True, data=chunk)
            for chunk in fast_packet_frames(info.to_bytes(), sequence)]


def heartbeat_frame(source: int, sequence: int, interval_s: float = HEARTBEAT_INTERVAL_S,
                    equipment_status: int = 0) -> can.Message:
    """126993 Heartbeat from `source`: the interval, the sequence counter (modulo 253), controller 1
    error active (a device that sends is on the bus), controller 2 not available (it has one),
    equipment `equipment_status` (0 operational, 1 fault)."""
    message = _network_db().get_message_by_name("Heartbeat")
    data = message.encode({"DataTransmitOffset": interval_s, "SequenceCounter": sequence % HEARTBEAT_SEQUENCE_MODULO,
                           "Controller1State": 0, "Controller2State": 3, "EquipmentStatus": equipment_status,
                           "Reserved1": (1 << 34) - 1}, strict=True)
    return can.Message(arbitration_id=compose_id(PGN_HEARTBEAT, source, PRIORITY_HEARTBEAT), is_extended_id=True,
                       data=data)


def parse_heartbeat(msg: can.Message) -> dict | None:
    """The fields of a 126993 Heartbeat frame (interval_s, sequence, controller1, controller2,
    equipment), or None if `msg` is not one (or malformed)."""
    try:
        if not msg.is_extended_id or parse_id(msg.arbitration_id).pgn != PGN_HEARTBEAT or len(msg.data) != 8:
            return None
        raw = _network_db().get_message_by_name("Heartbeat").decode(bytes(msg.data), decode_choices=False)
        return {"interval_s": float(raw["DataTransmitOffset"]), "sequence": int(raw["SequenceCounter"]),
                "controller1": int(raw["Controller1State"]), "controller2": int(raw["Controller2State"]),
                "equipment": int(raw["EquipmentStatus"])}
    except Exception:
        return None


class AddressClaimer:
    """ISO 11783-5 address claim for one device, as a pure state machine, and the rest of the
    device's network management: 126996 Product Information on request, 126993 Heartbeat.

    `start()` returns the claim frame to send at power-up. Feed every received frame to `handle(msg)`;
    it returns the frames to send in answer (possibly none):

    - an ISO Request for PGN 60928 to us or to global -> our claim (or "cannot claim" from 254);
    - an ISO Request for PGN 126996 to us or to global -> our `product` information (a fast packet),
      when we have an address and a `product`;
    - an ISO Request to us (not to global) for a PGN we do not support (neither of those nor one of
      `sends`, the data PGNs the device sends on its schedule, which its next frame answers) -> an
      ISO Acknowledgement 59392 NACK (ISO 11783-3: control 1, group function 0xFF, the PGN
      requested), counted ``requests_nacked``;
    - a claim for our address by another NAME: if our NAME is lower (higher priority) we re-claim; if
      not, we move to the next free address (when arbitrary-address capable) and claim it, else we
      send "cannot claim" and `address` becomes 254.

    `peers` maps the other devices' addresses to their NAMEs (a network map). `handle` never raises.
    `heartbeat(t)` gives the 126993 frame when one is due at simulated time `t` (the first at the
    first call, then every `heartbeat_interval_s`; None: never); the caller owns the clock.
    """

    def __init__(self, name: IsoName, preferred_address: int, product: ProductInfo | None = None,
                 heartbeat_interval_s: float | None = HEARTBEAT_INTERVAL_S, sends: frozenset = frozenset()):
        if not 0 <= preferred_address <= MAX_UNICAST_ADDRESS:
            raise CodecError(f"address claim: preferred address {preferred_address} outside 0..253")
        self.name = name
        self.preferred_address = preferred_address
        self.address = preferred_address
        self.product = product
        self.sends = frozenset(sends)  # the data PGNs the device sends on its schedule: requests for them not NACKed
        self.heartbeat_interval_s = heartbeat_interval_s
        self.peers: dict[int, IsoName] = {}
        self.stats: Counter = Counter()
        self._next_heartbeat_t: float | None = None
        self._heartbeats = 0
        self._product_sequence = 0

    @property
    def claimed(self) -> bool:
        return self.address != NULL_ADDRESS

    def claim_frame(self) -> can.Message:
        return address_claim_frame(self.name, self.address)

    def start(self) -> list[can.Message]:
        self.stats["claims_sent"] += 1
        return [self.claim_frame()]

    def heartbeat(self, t: float) -> list[can.Message]:
        """The 126993 Heartbeat due at `t` (simulated s), or none: not yet due, no interval, or no
        address (a device that could not claim one sends nothing but its claims)."""
        due = self._next_heartbeat_t
        if self.heartbeat_interval_s is None or (due is not None and t < due - 1e-9) or not self.claimed:
            return []
        self._next_heartbeat_t = (t if due is None else due) + self.heartbeat_interval_s
        if self._next_heartbeat_t <= t:  # a long gap: afresh, not a burst of the missed ones
            self._next_heartbeat_t = t + self.heartbeat_interval_s
        frame = heartbeat_frame(self.address, self._heartbeats, self.heartbeat_interval_s)
        self._heartbeats += 1
        self.stats["heartbeats_sent"] += 1
        return [frame]

    def handle(self, msg: can.Message) -> list[can.Message]:
        try:
            return self._handle(msg)
        except Exception:
            self.stats["error"] += 1
            return []

    def _handle(self, msg: can.Message) -> list[can.Message]:
        if not msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            return []
        cid = parse_id(msg.arbitration_id)
        if cid.pgn == PGN_ISO_REQUEST:
            requested = parse_iso_request(msg)
            if requested == PGN_ADDRESS_CLAIM and cid.destination in (GLOBAL_ADDRESS, self.address):
                self.stats["requests_answered"] += 1
                self.stats["claims_sent"] += 1
                return [self.claim_frame()]
            if (requested == PGN_PRODUCT_INFORMATION and self.product is not None and self.claimed
                    and cid.destination in (GLOBAL_ADDRESS, self.address)):
                self.stats["requests_answered"] += 1
                self.stats["product_information_sent"] += 1
                frames = product_information_frames(self.product, self.address, self._product_sequence)
                self._product_sequence = (self._product_sequence + 1) % 8
                return frames
            if (requested is not None and cid.destination == self.address and self.claimed
                    and requested not in (PGN_ADDRESS_CLAIM, PGN_PRODUCT_INFORMATION) and requested not in self.sends):
                # ISO 11783-3: a request addressed to this device for a PGN it does not support gets a
                # NACK; a global one gets nothing
                self.stats["requests_nacked"] += 1
                return [iso_acknowledgement_frame(requested, self.address)]
            return []
        if cid.pgn != PGN_ADDRESS_CLAIM:
            return []
        parsed = parse_address_claim(msg)
        if parsed is None:
            self.stats["malformed_claim"] += 1
            return []
        source, other = parsed
        if other == self.name:
            return []  # our own claim echoed back
        for address, peer in list(self.peers.items()):
            if peer == other and address != source:
                del self.peers[address]
        if source == NULL_ADDRESS:
            return []
        self.peers[source] = other
        if source != self.address:
            return []
        self.stats["contentions"] += 1
        if self.name.to_int() < other.to_int():
            self.stats["claims_sent"] += 1
            return [self.claim_frame()]  # we win: defend the address
        del self.peers[source]  # keep the winner listed under its address below
        self.peers[source] = other
        if self.name.arbitrary_address_capable:
            new_address = self._next_free_address()
            if new_address is not None:
                self.address = new_address
                self.stats["claims_sent"] += 1
                return [self.claim_frame()]
        self.address = NULL_ADDRESS
        self.stats["cannot_claim"] += 1
        return [address_claim_frame(self.name, NULL_ADDRESS)]

    def _next_free_address(self) -> int | None:
        # NMEA 2000 self-configurable devices search upward from their preferred address and wrap.
        for step in range(1, MAX_UNICAST_ADDRESS + 1):
            candidate = (self.address + step) % (MAX_UNICAST_ADDRESS + 1)
            if candidate not in self.peers:
                return candidate
        return None
