"""MAVLink endpoints: the thin shell over pymavlink's `mavutil` UDP connections that both programs,
the bench and tests open (`open_mavlink(url, system, component)`), with MAVLink 2 framing and optional
signing. The codecs (`hil.wire.codecs.mavlink`) stay socket-free; this module owns the sockets.

Signing (docs/protocol.md): both programs' ``--signing-key FILE`` (`read_signing_key`: a passphrase,
the key its SHA-256), pymavlink's own signing set up on the endpoint with what a peer may still send
unsigned (`UNSIGNED_ALLOWED`), its timestamp never behind the wall clock, and every refusal
classified and counted (`MavlinkEndpoint.refused`)."""

from __future__ import annotations

import os
import stat
import sys
from collections import Counter
from typing import Iterable

from hil.wire.codecs.mavlink import (DIALECT, _check_signing_key, mavlink2, mavutil, passphrase_key,
                                     signing_refusal, signing_timestamp_now)
from hil.wire.errors import UserError, WireSetupError

# What any peer may send unsigned to a signing endpoint: its HEARTBEAT (who is there; acting on it
# changes nothing) and a telemetry radio's link reports (RADIO_STATUS, RADIO), which a radio adds to
# the stream without the key (ArduPilot and MAVProxy accept these two unsigned too).
UNSIGNED_ALLOWED = frozenset((mavlink2.MAVLINK_MSG_ID_HEARTBEAT, mavlink2.MAVLINK_MSG_ID_RADIO_STATUS,
                              mavlink2.MAVLINK_MSG_ID_RADIO))


def read_signing_key(path, program: str = "") -> bytes:
    """The 32-byte MAVLink 2 signing key of ``--signing-key FILE``: the file holds a passphrase (its
    first line, surrounding blanks stripped) and the key is the passphrase's SHA-256, as MAVProxy's
    ``signing key PASSPHRASE`` and ArduPilot's ground stations derive it. A missing, unreadable or
    empty file is a UserError naming it; a file that others than its owner may read is used, with a
    warning on stderr (the key is the link's only protection)."""
    where = f"signing key file {path}"
    try:
        with open(path, "rb") as f:
            mode = os.fstat(f.fileno()).st_mode
            if stat.S_ISDIR(mode):
                raise UserError(f"{where}: a directory, expected a file holding a passphrase")
            data = f.read(4097)
    except FileNotFoundError:
        raise UserError(f"{where}: not found") from None
    except IsADirectoryError:
        raise UserError(f"{where}: a directory, expected a file holding a passphrase") from None
    except OSError as exc:
        raise UserError(f"{where}: cannot be read ({exc.strerror or exc})") from None
    if len(data) > 4096:
        raise UserError(f"{where}: more than 4096 bytes; expected one line holding a passphrase")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise UserError(f"{where}: not UTF-8 text; expected one line holding a passphrase") from None
    lines = text.splitlines()
    passphrase = lines[0].strip() if lines else ""
    if not passphrase:
        raise UserError(f"{where}: empty; expected a passphrase on its first line")
    if any(line.strip() for line in lines[1:]):
        raise UserError(f"{where}: more than one line; expected one line holding a passphrase")
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        print(f"{program + ': ' if program else ''}warning: {where} is accessible by others than its owner (mode {stat.S_IMODE(mode):04o}); "
              f"chmod 600 {path}", file=sys.stderr)
    return passphrase_key(passphrase)


class WallClockSigning(mavlink2.MAVLinkSigning):
    """pymavlink's signing state, with the timestamp never behind the wall clock. pymavlink starts it
    at the wall clock and adds one (10 us) per message signed, so a link sending 50 messages a second
    falls a second behind every second: after a minute of running a ground station that connects
    afresh would refuse the stream as replayed (MAVLink accepts a new stream at most a minute old).
    MAVProxy brings its own forward every 10 s; ArduPilot sets it from GNSS time. Nothing a run
    computes reads it: lockstep results do not depend on it."""

    @property
    def timestamp(self) -> int:
        return max(self._timestamp, signing_timestamp_now())

    @timestamp.setter
    def timestamp(self, value: int) -> None:
        self._timestamp = int(value)


def _guard_stream_timestamps(link) -> None:
    """pymavlink's `check_signature` records a stream's timestamp before it compares the signature, so
    one forged message (any key) with a timestamp far ahead would make every genuine message of that
    stream after it look replayed: a denial of service for one datagram. The stream's timestamp is
    put back when the signature fails; a message that passes still moves it on, as MAVLink says."""
    check = link.check_signature

    def guarded(msgbuf, src_system, src_component):
        streams = link.signing.stream_timestamps
        key = (msgbuf[-13], src_system, src_component)
        before = streams.get(key)
        ok = check(msgbuf, src_system, src_component)
        if not ok:
            if before is None:
                streams.pop(key, None)
            else:
                streams[key] = before
        return ok

    link.check_signature = guarded


def _unsigned_policy(always: frozenset, until_signed: frozenset):
    """pymavlink's allow_unsigned_callback: `always` pass unsigned; `until_signed` pass unsigned until
    the link has accepted a correctly signed message (a peer that signs is then held to it)."""

    def allow(link, msg_id: int) -> bool:
        return msg_id in always or (msg_id in until_signed and link.signing.goodsig_count == 0)

    return allow

_URL_FORMS = ("udpin:", "udpout:", "udp:")


class MavlinkEndpoint:
    """One pymavlink UDP connection. `send(msg)` stamps our system/component ids; `recv(timeout)`
    returns the next message (BAD_DATA dropped and counted) or None. `conn` is the mavutil object for
    anything else (e.g. `conn.mav.heartbeat_send(...)`)."""

    def __init__(self, url: str, conn, signing_key: bytes | None = None):
        self.url = url
        self.conn = conn
        self.signing_key = signing_key
        self.stats: Counter = Counter()

    def refused(self, msg, stats: Counter) -> bool:
        """True when `msg` is a message our signing refused (a BAD_DATA "Invalid signature"), counted in
        `stats` as ``signing_refused`` and ``signing_refused_<unsigned|wrong_key|replayed>``."""
        reason = signing_refusal(msg, self.signing_key)
        if reason is None:
            return False
        stats["signing_refused"] += 1
        stats[f"signing_refused_{reason}"] += 1
        return True

    @property
    def mav(self):
        return self.conn.mav

    def send(self, msg) -> None:
        self.conn.mav.send(msg)
        self.stats["sent"] += 1

    def pack(self, msg) -> bytes:
        """The bytes `send(msg)` would write (pymavlink's pack with our ids, signing if set up, and the
        next sequence number), so a burst can be encoded first and written back to back."""
        link = self.conn.mav
        buf = msg.pack(link)
        link.seq = (link.seq + 1) % 256
        return bytes(buf)

    def send_packed(self, packets: list[bytes]) -> None:
        """Write packets from `pack` as one UDP datagram (MAVLink over UDP allows several messages in
        a datagram; pymavlink and MAVProxy parse them in order): the peer wakes once, not per message."""
        if packets:
            self.conn.write(b"".join(packets))
            self.stats["sent"] += len(packets)

    def recv(self, timeout: float = 0.0, types: str | list[str] | None = None):
        """Next message (of `types` if given) within `timeout` s (0 = do not block), else None."""
        deadline_blocking = timeout > 0
        while True:
            try:
                msg = self.conn.recv_match(type=types, blocking=deadline_blocking,
                                           timeout=timeout if deadline_blocking else None)
            except (OSError, ConnectionError):
                self.stats["socket_error"] += 1
                return None
            if msg is None:
                return None
            if msg.get_type() == "BAD_DATA":
                if not self.refused(msg, self.stats):
                    self.stats["bad_data"] += 1
                continue
            self.stats["received"] += 1
            return msg

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception:
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_mavlink(url: str, source_system: int, source_component: int, dialect: str = DIALECT,
                 signing_key: bytes | None = None, link_id: int = 0, allow_unsigned: Iterable[int] = (),
                 allow_unsigned_until_signed: Iterable[int] = ()) -> MavlinkEndpoint:
    """Open a MAVLink 2 UDP endpoint: ``udpin:127.0.0.1:14550`` (listen; replies go to the last
    sender), ``udpout:127.0.0.1:14550`` (send to that address; replies come back to our port),
    ``udp:`` = ``udpin:``. With `signing_key` (32 bytes) every message sent is signed (its timestamp
    never behind the wall clock, `WallClockSigning`), and a message received that is unsigned,
    signed with another key or replayed (a timestamp not newer than its stream's last) is dropped,
    except the message ids in `allow_unsigned`, and those in `allow_unsigned_until_signed` until a
    correctly signed message has come (MAVLink 2 signing, pymavlink's). Raises
    hil.wire.errors.WireSetupError for a bad URL, a bad key or a port in use."""
    if signing_key is not None:
        _check_signing_key(signing_key, WireSetupError)
    if not isinstance(url, str) or not url.startswith(_URL_FORMS):
        raise WireSetupError(f"MAVLink URL {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT or udp:HOST:PORT")
    host, _, port = url.split(":", 1)[1].rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise WireSetupError(f"MAVLink URL {url!r}: expected HOST:PORT after the scheme, port 1..65535")
    if not 1 <= source_system <= 255 or not 0 <= source_component <= 255:
        raise WireSetupError(f"MAVLink ids {source_system}/{source_component}: expected system 1..255, "
                             "component 0..255")
    try:
        conn = mavutil.mavlink_connection(url, source_system=source_system,
                                          source_component=source_component, dialect=dialect)
    except OSError as exc:
        raise WireSetupError(f"MAVLink {url}: cannot open the UDP socket ({exc}); is the port in use?") from exc
    if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # pymavlink was imported before us without MAVLINK20
        conn.close()
        raise WireSetupError("MAVLink: pymavlink is set to MAVLink 1; set MAVLINK20=1 in the environment "
                             "or import hil.wire.codecs.mavlink before pymavlink.mavutil")
    if signing_key is not None:
        conn.mav.signing = WallClockSigning()
        _guard_stream_timestamps(conn.mav)
        conn.setup_signing(bytes(signing_key), sign_outgoing=True, link_id=link_id,
                           allow_unsigned_callback=_unsigned_policy(frozenset(allow_unsigned),
                                                                    frozenset(allow_unsigned_until_signed)))
    return MavlinkEndpoint(url, conn, None if signing_key is None else bytes(signing_key))
