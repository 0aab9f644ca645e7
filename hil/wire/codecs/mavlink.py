"""MAVLink 2 HIL messages through pymavlink: pure builders/parsers in SI units, no sockets.

Owns the plant <-> autopilot MAVLink traffic of the wire map (docs/protocol.md):

    plant -> autopilot  HIL_GPS (#113)              GpsFix        lat/lon 1e-7 deg, vn/ve/vd cm/s, cog cdeg
    plant -> autopilot  HIL_STATE_QUATERNION (#115) Attitude      quaternion from roll/pitch/heading, rad/s
    plant -> autopilot  RAW_RPM (#339)              ShaftSpeed    rpm (float)
    autopilot -> plant  HIL_ACTUATOR_CONTROLS (#93) ActuatorOrders controls[0] = rudder / rudder limit,
                                                    controls[2] = rpm / rpm max (both clamped to -1..1),
                                                    armed = MAV_MODE_FLAG_SAFETY_ARMED in `mode`,
                                                    lockstep = HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP in `flags`

Simulated time travels in `time_usec` (t in seconds <-> integer microseconds); RAW_RPM has no time field.
Builders return pymavlink message objects (dialect ardupilotmega, which contains common); `MavlinkCodec`
packs them to MAVLink 2 bytes and parses bytes back without any socket. Parsers take any object with
`get_type()` and return None for a different message type or a malformed field.

The sockets (`open_mavlink`, `MavlinkEndpoint`) live in `hil.wire.links`.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from dataclasses import dataclass

# MAVLink 2 framing must be chosen before pymavlink's mavutil is first imported (it picks its dialect
# module, v10 or v20, from this variable).
os.environ.setdefault("MAVLINK20", "1")
# and the dialect the bench speaks (mavutil otherwise loads the "all" dialect at import, to replace
# it with ardupilotmega at the first connection: tens of ms of start-up for nothing)
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")

import sys  # noqa: E402

# mavutil also imports the MAVLink 1 "all" dialect at import time, only so that PyInstaller bundles
# find it (its own comment; it ignores a failure): 25 ms of each program's start-up for a module the
# bench never uses. Blocked for that one import (None in sys.modules makes it fail), then unblocked.
_V10_ALL = "pymavlink.dialects.v10.all"
_blocked = _V10_ALL not in sys.modules and "pymavlink.mavutil" not in sys.modules
if _blocked:
    sys.modules[_V10_ALL] = None
try:
    from pymavlink import mavutil  # noqa: E402
finally:
    if _blocked and sys.modules.get(_V10_ALL, 0) is None:
        del sys.modules[_V10_ALL]
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from hil.wire.angles import wrap_2pi  # noqa: E402
from hil.wire.codecs import CodecError  # noqa: E402

DIALECT = "ardupilotmega"

MAV_MODE_FLAG_SAFETY_ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED  # 128
MAV_MODE_FLAG_HIL_ENABLED = mavlink2.MAV_MODE_FLAG_HIL_ENABLED  # 32
HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP = mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP  # 1

_UINT16_UNKNOWN = 65535
_INT16_MAX = 32767


# ------------------------------------------------------------------------------------------ values
@dataclass(frozen=True)
class GpsFix:
    """A GNSS fix in SI units. `cog` (rad, [0, 2 pi)) and `sog` (m/s) default from vn/ve when None;
    after parsing they are None when the message says unknown."""

    t: float  # s, simulated time
    lat_deg: float
    lon_deg: float
    vn: float  # m/s north
    ve: float  # m/s east
    cog: float | None = None  # rad
    sog: float | None = None  # m/s
    alt_m: float = 0.0
    vd: float = 0.0  # m/s down
    fix_type: int = 3  # 3D fix
    satellites: int = 12
    eph_m: float | None = None  # horizontal dilution * 1 m (HDOP-like), None = unknown
    epv_m: float | None = None


@dataclass(frozen=True)
class Attitude:
    """Attitude and rates in SI units. Position/velocity fields of HIL_STATE_QUATERNION ride along."""

    t: float  # s
    heading_rad: float  # [0, 2 pi), clockwise from north
    yaw_rate_radps: float  # > 0 = bow to starboard
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    roll_rate_radps: float = 0.0
    pitch_rate_radps: float = 0.0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    vn: float = 0.0  # m/s
    ve: float = 0.0
    vd: float = 0.0
    speed_through_water: float = 0.0  # m/s, carried in true_airspeed


@dataclass(frozen=True)
class ShaftSpeed:
    """Propeller shaft speed. RAW_RPM has no time field: pair it with the latest stamped message."""

    rpm: float
    index: int = 0


@dataclass(frozen=True)
class ActuatorOrders:
    """Autopilot orders in SI units (rpm for the shaft), as carried by HIL_ACTUATOR_CONTROLS."""

    t: float  # s, the control tick this answers (lockstep)
    rudder_order_rad: float  # > 0 = rudder to starboard
    rpm_order: float
    armed: bool = True
    lockstep: bool = False


# ------------------------------------------------------------------------------------------ helpers
def time_to_usec(t: float) -> int:
    if not math.isfinite(t) or t < 0:
        raise CodecError(f"MAVLink time {t!r} s: expected a finite time >= 0")
    return int(round(t * 1e6))


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise CodecError(f"MAVLink field {name} = {value!r}: expected a finite number")
    return value


def _int_clamped(name: str, value: float, lo: int, hi: int) -> int:
    """Nearest integer, clamped in float first (a huge finite input cannot overflow)."""
    value = float(value)
    if math.isnan(value):
        raise CodecError(f"MAVLink field {name} = nan: expected a finite number")
    return int(round(min(max(value, lo), hi)))


def _check_finite(obj) -> None:
    """Refuse NaN/inf in any float field of a value dataclass, naming the field."""
    for name, value in vars(obj).items():
        if isinstance(value, float) and not math.isfinite(value):
            raise CodecError(f"{type(obj).__name__}.{name} = {value!r}: expected a finite number")


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the ZYX (yaw-pitch-roll) rotation, NED body-to-earth as MAVLink uses."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def euler_from_quaternion(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) from (w, x, y, z); yaw in [0, 2 pi)."""
    w, x, y, z = (float(v) for v in q)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError("quaternion has zero or non-finite norm")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = wrap_2pi(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
    return roll, pitch, yaw


# ------------------------------------------------------------------------------------------ builders
def hil_gps(fix: GpsFix) -> mavlink2.MAVLink_hil_gps_message:
    """HIL_GPS from a GpsFix. vn/ve/vd are clamped to the int16 cm/s range (+-327.67 m/s)."""
    _check_finite(fix)
    vn, ve = _finite("vn", fix.vn), _finite("ve", fix.ve)
    sog = math.hypot(vn, ve) if fix.sog is None else _finite("sog", fix.sog)
    cog = wrap_2pi(math.atan2(ve, vn) if fix.cog is None else _finite("cog", fix.cog))
    cog_cdeg = int(round(math.degrees(cog) * 100)) % 36000
    return mavlink2.MAVLink_hil_gps_message(
        time_usec=time_to_usec(fix.t),
        fix_type=int(fix.fix_type),
        lat=_int_clamped("lat", _finite("lat", fix.lat_deg) * 1e7, -900000000, 900000000),
        lon=_int_clamped("lon", _finite("lon", fix.lon_deg) * 1e7, -1800000000, 1800000000),
        alt=_int_clamped("alt", fix.alt_m * 1000, -2**31, 2**31 - 1),
        eph=_UINT16_UNKNOWN if fix.eph_m is None else _int_clamped("eph", fix.eph_m * 100, 0, 65534),
        epv=_UINT16_UNKNOWN if fix.epv_m is None else _int_clamped("epv", fix.epv_m * 100, 0, 65534),
        vel=_int_clamped("sog", sog * 100, 0, 65534),
        vn=_int_clamped("vn", vn * 100, -_INT16_MAX, _INT16_MAX),
        ve=_int_clamped("ve", ve * 100, -_INT16_MAX, _INT16_MAX),
        vd=_int_clamped("vd", fix.vd * 100, -_INT16_MAX, _INT16_MAX),
        cog=cog_cdeg,
        satellites_visible=int(min(max(fix.satellites, 0), 254)),
        id=0,
        yaw=0,  # 0 = yaw not provided (a ship's GNSS here gives no heading)
    )


def hil_state_quaternion(att: Attitude) -> mavlink2.MAVLink_hil_state_quaternion_message:
    """HIL_STATE_QUATERNION from an Attitude (quaternion from roll, pitch and heading)."""
    _check_finite(att)
    q = quaternion_from_euler(_finite("roll", att.roll_rad), _finite("pitch", att.pitch_rad),
                              _finite("heading", att.heading_rad))
    return mavlink2.MAVLink_hil_state_quaternion_message(
        time_usec=time_to_usec(att.t),
        attitude_quaternion=list(q),
        rollspeed=_finite("roll_rate", att.roll_rate_radps),
        pitchspeed=_finite("pitch_rate", att.pitch_rate_radps),
        yawspeed=_finite("yaw_rate", att.yaw_rate_radps),
        lat=_int_clamped("lat", att.lat_deg * 1e7, -900000000, 900000000),
        lon=_int_clamped("lon", att.lon_deg * 1e7, -1800000000, 1800000000),
        alt=_int_clamped("alt", att.alt_m * 1000, -2**31, 2**31 - 1),
        vx=_int_clamped("vn", att.vn * 100, -_INT16_MAX, _INT16_MAX),
        vy=_int_clamped("ve", att.ve * 100, -_INT16_MAX, _INT16_MAX),
        vz=_int_clamped("vd", att.vd * 100, -_INT16_MAX, _INT16_MAX),
        ind_airspeed=_int_clamped("speed_through_water", att.speed_through_water * 100, 0, 65535),
        true_airspeed=_int_clamped("speed_through_water", att.speed_through_water * 100, 0, 65535),
        xacc=0, yacc=0, zacc=-1000,  # mG: gravity only (level, unaccelerated)
    )


def raw_rpm(shaft: ShaftSpeed) -> mavlink2.MAVLink_raw_rpm_message:
    """RAW_RPM from a ShaftSpeed (frequency in rpm, float)."""
    return mavlink2.MAVLink_raw_rpm_message(index=int(shaft.index), frequency=_finite("rpm", shaft.rpm))


def hil_actuator_controls(orders: ActuatorOrders, rudder_limit_rad: float, rpm_max: float
                          ) -> mavlink2.MAVLink_hil_actuator_controls_message:
    """HIL_ACTUATOR_CONTROLS: controls[0] = rudder / rudder_limit, controls[2] = rpm / rpm_max, each
    clamped to [-1, 1]; the other 14 controls are 0. NaN/inf raise CodecError."""
    if not (math.isfinite(rudder_limit_rad) and rudder_limit_rad > 0):
        raise CodecError(f"rudder_limit_rad {rudder_limit_rad!r}: expected > 0")
    if not (math.isfinite(rpm_max) and rpm_max > 0):
        raise CodecError(f"rpm_max {rpm_max!r}: expected > 0")
    controls = [0.0] * 16
    controls[0] = min(max(_finite("rudder_order", orders.rudder_order_rad) / rudder_limit_rad, -1.0), 1.0)
    controls[2] = min(max(_finite("rpm_order", orders.rpm_order) / rpm_max, -1.0), 1.0)
    mode = MAV_MODE_FLAG_HIL_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if orders.armed else 0)
    flags = HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if orders.lockstep else 0
    return mavlink2.MAVLink_hil_actuator_controls_message(
        time_usec=time_to_usec(orders.t), controls=controls, mode=mode, flags=flags)


# ------------------------------------------------------------------------------------------ parsers
def _is(msg, mtype: str) -> bool:
    try:
        return msg is not None and msg.get_type() == mtype
    except Exception:
        return False


def parse_hil_gps(msg) -> GpsFix | None:
    """GpsFix from HIL_GPS (cog/sog None when 65535 = unknown), or None if not a HIL_GPS."""
    if not _is(msg, "HIL_GPS"):
        return None
    try:
        return GpsFix(
            t=msg.time_usec * 1e-6, lat_deg=msg.lat * 1e-7, lon_deg=msg.lon * 1e-7,
            vn=msg.vn * 0.01, ve=msg.ve * 0.01, vd=msg.vd * 0.01,
            cog=None if msg.cog == _UINT16_UNKNOWN else wrap_2pi(math.radians(msg.cog * 0.01)),
            sog=None if msg.vel == _UINT16_UNKNOWN else msg.vel * 0.01,
            alt_m=msg.alt * 1e-3, fix_type=int(msg.fix_type), satellites=int(msg.satellites_visible),
            eph_m=None if msg.eph == _UINT16_UNKNOWN else msg.eph * 0.01,
            epv_m=None if msg.epv == _UINT16_UNKNOWN else msg.epv * 0.01)
    except Exception:
        return None


def parse_hil_state_quaternion(msg) -> Attitude | None:
    """Attitude from HIL_STATE_QUATERNION, or None if not one (or the quaternion is degenerate)."""
    if not _is(msg, "HIL_STATE_QUATERNION"):
        return None
    try:
        roll, pitch, yaw = euler_from_quaternion(msg.attitude_quaternion)
        return Attitude(
            t=msg.time_usec * 1e-6, heading_rad=yaw, yaw_rate_radps=float(msg.yawspeed),
            roll_rad=roll, pitch_rad=pitch, roll_rate_radps=float(msg.rollspeed),
            pitch_rate_radps=float(msg.pitchspeed), lat_deg=msg.lat * 1e-7, lon_deg=msg.lon * 1e-7,
            alt_m=msg.alt * 1e-3, vn=msg.vx * 0.01, ve=msg.vy * 0.01, vd=msg.vz * 0.01,
            speed_through_water=msg.true_airspeed * 0.01)
    except Exception:
        return None


def parse_raw_rpm(msg) -> ShaftSpeed | None:
    if not _is(msg, "RAW_RPM"):
        return None
    try:
        rpm = float(msg.frequency)
        return ShaftSpeed(rpm=rpm, index=int(msg.index)) if math.isfinite(rpm) else None
    except Exception:
        return None


def parse_hil_actuator_controls(msg, rudder_limit_rad: float, rpm_max: float) -> ActuatorOrders | None:
    """ActuatorOrders from HIL_ACTUATOR_CONTROLS (controls outside [-1, 1] are clamped, NaN -> None)."""
    if not _is(msg, "HIL_ACTUATOR_CONTROLS"):
        return None
    try:
        c0, c2 = float(msg.controls[0]), float(msg.controls[2])
        if not (math.isfinite(c0) and math.isfinite(c2)):
            return None
        c0, c2 = min(max(c0, -1.0), 1.0), min(max(c2, -1.0), 1.0)
        return ActuatorOrders(
            t=msg.time_usec * 1e-6, rudder_order_rad=c0 * rudder_limit_rad, rpm_order=c2 * rpm_max,
            armed=bool(msg.mode & MAV_MODE_FLAG_SAFETY_ARMED),
            lockstep=bool(msg.flags & HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP))
    except Exception:
        return None


def parse_plant_message(msg) -> GpsFix | Attitude | ShaftSpeed | None:
    """The autopilot's one-call receive helper: GpsFix, Attitude or ShaftSpeed for HIL_GPS,
    HIL_STATE_QUATERNION or RAW_RPM, None for anything else (HEARTBEAT, malformed, None)."""
    return parse_hil_gps(msg) or parse_hil_state_quaternion(msg) or parse_raw_rpm(msg)


# ------------------------------------------------------------------------------------------ bytes
class MavlinkCodec:
    """MAVLink 2 bytes <-> message objects for one (system, component), with no socket.

    `pack(msg)` stamps our ids and the running sequence number; `parse(data)` accepts any chunk of a
    byte stream and returns the complete messages in it (bad bytes are skipped and counted in
    `stats["bad_data"]`, never raised)."""

    def __init__(self, source_system: int, source_component: int, signing_key: bytes | None = None,
                 signing_timestamp: int = 0, link_id: int = 0):
        if not 1 <= source_system <= 255 or not 0 <= source_component <= 255:
            raise CodecError(f"MAVLink ids {source_system}/{source_component}: expected system 1..255, "
                             "component 0..255")
        self.mav = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.stats: Counter = Counter()
        if signing_key is not None:
            _check_signing_key(signing_key, CodecError)
            # pymavlink's signing state: sign what we pack, accept only correctly signed messages
            self.mav.signing.secret_key = bytes(signing_key)
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = int(link_id)
            self.mav.signing.timestamp = int(signing_timestamp)

    def pack(self, msg) -> bytes:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(data)

    def parse(self, data: bytes) -> list:
        out = []
        try:
            msgs = self.mav.parse_buffer(bytes(data)) or []
        except Exception:
            self.stats["bad_data"] += 1
            return out
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.stats["bad_data"] += 1
            else:
                out.append(m)
        return out


def _check_signing_key(key, error):
    if not isinstance(key, (bytes, bytearray)) or len(key) != 32:
        raise error("MAVLink signing key: expected 32 bytes (MAVLink 2 signing uses a 32-byte secret)")


def signing_timestamp_now() -> int:
    """MAVLink 2 signing timestamp for 'now': 10 us units since 2015-01-01 (what pymavlink uses)."""
    import time

    return int(max(time.time() - 1420070400, 0) * 100_000)


def passphrase_key(passphrase: str) -> bytes:
    """The 32-byte signing key of a passphrase: its SHA-256, as MAVProxy's ``signing setup`` / ``signing
    key`` and ArduPilot's ground stations derive it (UTF-8, which is ASCII for MAVProxy's passphrases)."""
    import hashlib

    return hashlib.sha256(passphrase.encode("utf-8")).digest()


# why a signing endpoint refused a message (`signing_refusal`)
UNSIGNED, WRONG_KEY, REPLAYED = "unsigned", "wrong_key", "replayed"


def signing_refusal(msg, signing_key: bytes | None) -> str | None:
    """Why pymavlink's signing refused `msg` (a BAD_DATA whose reason is "Invalid signature"):
    ``unsigned`` (no signature, or MAVLink 1), ``replayed`` (signed with our key but its timestamp is
    not newer than the last one of its stream, or more than a minute older than ours), ``wrong_key``;
    None for anything else (other bad data, a message, no key). The key is checked by pymavlink's own
    `check_signature` on a fresh signing state, so only the timestamp test is left out."""
    if signing_key is None or not _is(msg, "BAD_DATA") or getattr(msg, "reason", "") != "Invalid signature":
        return None
    buf = bytearray(msg.data)
    if len(buf) < 10 + 2 + mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN or buf[0] != mavlink2.PROTOCOL_MARKER_V2 \
            or not buf[2] & mavlink2.MAVLINK_IFLAG_SIGNED:
        return UNSIGNED
    probe = mavlink2.MAVLink(None)
    probe.signing.secret_key = bytes(signing_key)
    return REPLAYED if probe.check_signature(buf, buf[5], buf[6]) else WRONG_KEY
