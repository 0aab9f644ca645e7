"""One CAN + MAVLink node: the wire I/O both programs (`autopilot`, `plant-emulator`) do the same way,
and the bench's node identities (NMEA 2000 source addresses, MAVLink system and component ids).

A `WireNode` owns a program's CAN bus, its MAVLink endpoint and its CAN profile, and does with them:

- address claim: each NMEA 2000 / J1939 device the program plays claims its address at start-up
  (`start`; `request_claims` then asks the devices already on the bus for theirs), answers ISO requests for the claim and for its 126996 Product Information, and defends
  or moves its address in a contention (`decode` answers every network-management frame, through
  `nmea2000.AddressClaimer`); `heartbeat(t, out)` adds each device's 126993 Heartbeat when due
  (every 60 s of simulated time);
- receive: `decode(frame)` through the profile, accepting only frames from `accept_sources` (when
  given) and, of destination-specific (PDU1) frames such as J1939 TSC1, only those addressed to one
  of our devices or to all;
- the drain loop (`drain`): one wait over both sockets (`hil.wire.clock.wait_readable`), then every
  MAVLink message (BAD_DATA counted, never handed on) and every CAN frame waiting, in the order the
  program asks for (its tick source first), round after round until both sockets are empty;
- send: `encode` puts values on frames from our address, each PGN at most at its rate
  (`PgnSchedule`: the NMEA 2000 default transmission rates, `DEFAULT_PGN_RATES_HZ`, or the
  program's ``--can-rate PGN=HZ``); `burst` sends CAN frames back to back, then the MAVLink packets
  as one UDP datagram, so a sleeping peer wakes once per burst (realtime); `streaming` gives a frame
  list that sends each frame as it is encoded, so a busy-polling peer (lockstep) decodes one while
  the next is encoded;
- close (`close`): best effort, every part closed whatever the others do, and a stop request
  (`hil.wire.process.StopRequested`) that lands meanwhile raised again after, never swallowed;
- the realtime rehearsal (cache warming, docs/bench.md): `rehearsal(options)` is the guard around
  one (failures switch it off, counters stay as they were), `rehearse_receive` and `rehearse_send`
  run the receive and send paths of frames and packets with no I/O and no effect.

What each program does with the values (ticks, orders, recording) stays in the program: the node
calls its `on_can(frame)` and `on_mav(msg)` for each arrival and `after_round()` after each round.
"""

from __future__ import annotations

import contextlib
import select
import sys
import time
from collections import Counter
from dataclasses import dataclass
from typing import Callable, Iterable

import can

from hil.wire.bus import open_bus, rehearse_frame
from hil.wire.clock import wait_readable
from hil.wire.codecs import CodecError
from hil.wire.codecs import mavlink as mav
from hil.wire.codecs import nmea2000 as n2k
from hil.wire.codecs.can import CanProfile, DecodedFrame
from hil.wire.errors import UserError
from hil.wire.links import open_mavlink
from hil.wire.process import PhaseTimer, StopRequested
from hil.wire.addresses import (AUTOPILOT_ADDRESS, COMPASS_ADDRESS, ENGINE_ADDRESS,  # noqa: F401 (this
                                GNSS_ADDRESS, GYRO_ADDRESS, PLANT_ADDRESS)         # module's names too)

# ---------------------------------------------------------------------------------- identities
# The plant is the devices of a real bus, one NMEA 2000 / J1939 node each, with its own NAME, address
# and address claim (`PLANT_DEVICES`, docs/protocol.md "Device map"); they share the plant's one bus.
# The source addresses (PLANT_ADDRESS 0x10 the steering gear, GYRO_ADDRESS 0x12, COMPASS_ADDRESS 0x13,
# GNSS_ADDRESS 0x14, AUTOPILOT_ADDRESS 0x20, ENGINE_ADDRESS 0x00) are `hil.wire.addresses`', imported
# above: importable without the codecs, for `hil run` before its programs start.
MAV_SYSTEM = 1             # both programs are components of one vehicle
AUTOPILOT_COMPONENT = mav.mavlink2.MAV_COMP_ID_AUTOPILOT1
PLANT_COMPONENT = 220      # the simulator side (pymavlink names 220 MAV_COMP_ID_GPS); configurable everywhere
_NAME_UNIQUE_BASE = 0x5A17  # ISO NAME unique number of a bench device: this + its preferred address


# Transmission rates (Hz) of the PGNs the bench sends on a schedule of their own (docs/protocol.md):
# NMEA 2000's default intervals, 100 ms for the rapid updates and 1 s for the navigation display PGNs,
# except COG & SOG, which goes with each position as a 10 Hz GNSS receiver sends it (NMEA 2000 lists
# 250 ms: ``--can-rate 129026=4``; the autopilot's navigation takes COG/SOG with each fix, and at 4 Hz
# the seed route's settled RMS XTE and rudder reversals move by 6-8 %). The orders (127245 Angle
# Order, TSC1) are not on it: they go out every control tick.
DEFAULT_PGN_RATES_HZ: dict[int, float] = {
    127245: 10.0,  # Rudder (the plant's rudder position)
    127250: 10.0,  # Vessel Heading
    127251: 10.0,  # Rate of Turn
    127488: 10.0,  # Engine Parameters, Rapid Update (where a profile maps shaft speed to it)
    61444: 10.0,   # J1939 EEC1 (J1939-71: engine-speed dependent, down to 20 ms; here at most 10 Hz)
    129025: 10.0,  # Position, Rapid Update
    129026: 10.0,  # COG & SOG, Rapid Update (NMEA 2000's default interval: 250 ms)
    129283: 1.0,   # Cross Track Error
    127237: 1.0,   # Heading/Track Control
}


class PgnSchedule:
    """Each PGN at most at its rate, in the simulated time the program passes (pure: no clock). A
    PGN is due at its first chance at or after each due instant (0, 1/rate, 2/rate, ...): values that
    come at 10 Hz go out at 4 Hz at 0, 0.3, 0.5, 0.8, 1.0 s... A PGN whose values come more slowly
    than its rate goes out with each of them; one that fell more than a period behind starts afresh."""

    def __init__(self, rates_hz: dict[int, float]):
        for pgn, hz in rates_hz.items():
            if not (hz > 0 and hz < float("inf")):
                raise ValueError(f"PGN {pgn}: rate {hz!r} Hz, expected a positive number")
        self.periods = {pgn: 1.0 / hz for pgn, hz in rates_hz.items()}
        self._next: dict[int, float] = {}

    def due(self, pgn: int, t: float, source: int | None = None) -> bool:
        """True (and the next due instant set) when `pgn` may go out at `t` (from `source`: each
        device of a program keeps its own instants, as the gyro's and the compass's 127250); True for
        a PGN not on it."""
        period = self.periods.get(pgn)
        if period is None:
            return True
        key = pgn if source is None else (pgn, source)
        at = self._next.get(key)
        if at is not None and t < at - 1e-9:
            return False
        following = (t if at is None else at) + period
        self._next[key] = following if following > t + 1e-9 else t + period  # a period behind: afresh
        return True


# the PGNs each program sends on the schedule (its ``--can-rate PGN=HZ`` may set these only)
PLANT_SCHEDULED_PGNS = (127245, 127250, 127251, 61444, 127488, 129025, 129026)
# semantic signal -> the PGNs that carry it on the default profile (NMEA 2000; the engine's J1939 EEC1
# too): a device is not asked in vain for these (no NACK; its scheduled frames answer)
SIGNAL_PGNS = {"rudder_position": (127245,), "heading": (127250,), "yaw_rate": (127251,),
               "lat": (129025,), "lon": (129025,), "cog": (129026,), "sog": (129026,), "rpm": (127488, 61444)}
AUTOPILOT_SCHEDULED_PGNS = (129283, 127237)
HEADING_PGNS = (127250, 127251)  # the autopilot's tick is slaved to these: never slower than the control rate


def pgn_schedule(pgns: Iterable[int], overrides: dict[int, float] | None = None,
                 control_rate_hz: float | None = None) -> PgnSchedule:
    """The schedule of the PGNs a program sends on one (`pgns`): `DEFAULT_PGN_RATES_HZ` for `pgns`, the
    heading PGNs at least at `control_rate_hz` (the autopilot ticks on each heading), then
    `overrides` (``--can-rate``). An override of another PGN, or a heading slower than the control
    rate, is a UserError that says what is allowed."""
    pgns = tuple(pgns)
    rates = {pgn: DEFAULT_PGN_RATES_HZ.get(pgn, 10.0) for pgn in pgns}
    for pgn in HEADING_PGNS:
        if pgn in rates and control_rate_hz:
            rates[pgn] = max(rates[pgn], control_rate_hz)
    for pgn, hz in (overrides or {}).items():
        if pgn not in rates:
            raise UserError(f"--can-rate {pgn}: not a PGN this program sends on a schedule; "
                            f"expected one of {', '.join(map(str, pgns))}")
        if pgn in HEADING_PGNS and control_rate_hz and hz < control_rate_hz - 1e-9:
            raise UserError(f"--can-rate {pgn}={hz:g}: the autopilot's tick is slaved to the heading; "
                            f"give at least the control rate, {control_rate_hz:g} Hz")
        rates[pgn] = hz
    return PgnSchedule(rates)


def device_name(address: int, device_function: int, device_class: int = n2k.DEVICE_CLASS_STEERING) -> n2k.IsoName:
    """The ISO NAME of a bench device preferring `address`, with its NMEA 2000 function and class."""
    return n2k.IsoName(unique_number=_NAME_UNIQUE_BASE + address, device_function=device_function,
                       device_class=device_class)


@dataclass(frozen=True)
class Device:
    """One device the plant plays: its key (``--device-address KEY=ADDR``), default address, NMEA 2000
    function and class, what it is (126996's model id), and the semantic signals it sends."""

    key: str
    address: int
    function: int
    device_class: int
    model: str
    signals: tuple

    def claimer(self, address: int | None = None) -> n2k.AddressClaimer:
        """The address claimer of this device at `address` (default: its own), NAME from that address,
        with its product information (126996) and a heartbeat every 60 s."""
        address = self.address if address is None else address
        name = device_name(address, self.function, self.device_class)
        sends = frozenset(pgn for signal in self.signals for pgn in SIGNAL_PGNS.get(signal, ()))
        return n2k.AddressClaimer(name, address, product=self.product(name), sends=sends)

    def product(self, name: n2k.IsoName) -> n2k.ProductInfo:
        """126996 of this device: its model, shiphil's version, the NAME's unique number as serial."""
        from hil import __version__

        return n2k.ProductInfo(model_id=self.model, software_version=f"shiphil {__version__}",
                               model_version=self.key, serial_code=f"{name.unique_number:06X}")


# The plant's devices, the plant's own (the steering gear) first. The compass is played only when the
# scenario declares one (``[sensors.compass]``).
PLANT_DEVICES: tuple[Device, ...] = (
    Device("steering", PLANT_ADDRESS, n2k.DEVICE_FUNCTION_RUDDER, n2k.DEVICE_CLASS_STEERING,
           "shiphil steering gear", ("rudder_position",)),
    Device("gyro", GYRO_ADDRESS, n2k.DEVICE_FUNCTION_ATTITUDE, n2k.DEVICE_CLASS_NAVIGATION,
           "shiphil gyro compass", ("heading", "yaw_rate")),
    Device("gnss", GNSS_ADDRESS, n2k.DEVICE_FUNCTION_GNSS, n2k.DEVICE_CLASS_NAVIGATION,
           "shiphil GNSS receiver", ("lat", "lon", "cog", "sog")),
    Device("engine", ENGINE_ADDRESS, n2k.DEVICE_FUNCTION_ENGINE, n2k.DEVICE_CLASS_PROPULSION,
           "shiphil engine controller", ("rpm",)),
    Device("compass", COMPASS_ADDRESS, n2k.DEVICE_FUNCTION_HEADING_SENSOR, n2k.DEVICE_CLASS_STEERING,
           "shiphil magnetic compass", ("heading",)),
)
PLANT_DEVICE_KEYS = tuple(d.key for d in PLANT_DEVICES)
# semantic signal -> the default address of the plant device that sends it (the compass's heading aside)
PLANT_SOURCE: dict[str, int] = {signal: d.address for d in PLANT_DEVICES if d.key != "compass" for signal in d.signals}
AUTOPILOT_DEVICE = Device("autopilot", AUTOPILOT_ADDRESS, n2k.DEVICE_FUNCTION_AUTOPILOT, n2k.DEVICE_CLASS_STEERING,
                          "shiphil track pilot", ())


def plant_device_addresses(overrides: dict | None = None) -> dict[str, int]:
    """Each plant device's address, key -> address: the defaults, then `overrides` (the plant's
    ``--address``, ``--engine-address``, ``--device-address KEY=ADDR``). Two devices on one address,
    or a key that names no device, is a UserError."""
    addresses = {d.key: d.address for d in PLANT_DEVICES}
    for key, address in (overrides or {}).items():
        if key not in addresses:
            raise UserError(f"--device-address {key}: no such device; expected one of {', '.join(PLANT_DEVICE_KEYS)}")
        addresses[key] = int(address)
    seen: dict[int, str] = {}
    for key, address in addresses.items():
        if address in seen:
            raise UserError(f"the plant's {key} and {seen[address]} both at address {address:#04x}; give one "
                            "another (--address, --engine-address, --device-address KEY=ADDR)")
        seen[address] = key
    return addresses


class StreamedFrames(list):
    """A list of CAN frames that sends each one the moment it is added (`WireNode.streaming`); the
    list keeps them, for the program's log and counters. The cost probes count the sending as
    ``send``, as `WireNode.burst` does."""

    def __init__(self, send: Callable[[can.Message], None], costs: PhaseTimer):
        super().__init__()
        self._send, self._costs = send, costs

    def extend(self, frames) -> None:
        frames = list(frames)
        if frames:
            self._costs.lap("encode")
            for frame in frames:
                self._send(frame)
            self._costs.lap("send")
            super().extend(frames)

    def append(self, frame: can.Message) -> None:
        self.extend((frame,))


class WireNode:
    """A program's bus, MAVLink endpoint and CAN profile, and the I/O it does with them (module doc).

    `devices` are the address claimers of the NMEA 2000 devices the program plays; the first is the
    program's own, whose address `address` is. `stats` and `costs` are the program's own counters and phase timer (the node adds
    ``mav_bad_data``, ``signing_refused*``, ``encode_refused``, ``no_address``). `on_sent(frame)` sees every frame the node
    sends on its own (claims and their answers), for a program that logs what it sends."""

    def __init__(self, program: str, profile: CanProfile, bus: can.BusABC, link, devices: list,
                 component: int, *, stats: Counter | None = None, costs: PhaseTimer | None = None,
                 accept_sources: Iterable[int] | None = None, can_first: bool = False, spin_polls: int = 0,
                 stamp_rx: bool = False, schedule: PgnSchedule | None = None):
        self.program = program
        self.profile = profile
        self.bus = bus
        self.link = link
        self.devices: list[n2k.AddressClaimer] = list(devices)
        self.stats: Counter = Counter() if stats is None else stats
        self.costs = costs or PhaseTimer(False)
        self.accept_sources = None if accept_sources is None else tuple(accept_sources)
        self.can_first = can_first
        self.spin_polls = spin_polls
        self.stamp_rx = stamp_rx
        self.schedule = schedule
        self._pgns: dict[tuple, tuple] = {}  # the PGNs a set of semantic signals goes out on (encode)
        self.rx_wall = 0.0                  # stamp_rx: when the last wait or poll that found data returned
        self.mav_buffer_was_empty = False   # no MAVLink bytes were pending before the last message read
        self.fds = [link.conn.port.fileno(), bus.fileno()]
        self.on_can: Callable[[can.Message], None] = lambda frame: None
        self.on_mav: Callable[[object], None] = lambda msg: None
        self.after_round: Callable[[], None] | None = None
        self.on_sent: Callable[[can.Message], None] | None = None
        self._codec = mav.MavlinkCodec(MAV_SYSTEM, component)  # socket-free: the rehearsal packs and parses with it

    @classmethod
    def open(cls, program: str, *, bus: "str | can.BusABC", mavlink_url: str, component: int, can_profile: str,
             devices: list, signing: dict | None = None, **kwargs) -> "WireNode":
        """Load the profile, open the bus (a spec for `hil.wire.bus.open_bus`, or a bus the program
        opened already) and the MAVLink endpoint (`hil.wire.links.open_mavlink`, with the keyword
        arguments `signing` for a signed link: its ``signing_key`` and what may come unsigned).
        Raises the UserError of whichever fails, with nothing left open."""
        profile = CanProfile.load(can_profile)
        the_bus = open_bus(bus) if isinstance(bus, str) else bus
        try:
            link = open_mavlink(mavlink_url, MAV_SYSTEM, component, **(signing or {}))
        except BaseException:
            the_bus.shutdown()
            raise
        return cls(program, profile, the_bus, link, devices, component, **kwargs)

    # ------------------------------------------------------------------ address claim
    @property
    def address(self) -> int:
        """Our NMEA 2000 source address (254, the null address, after a lost contention without an
        address to move to)."""
        return self.devices[0].address

    @property
    def peers(self) -> dict:
        """The other devices on the bus, address -> ISO NAME, as our own device's claims saw them."""
        return self.devices[0].peers

    def _ours(self, destination: int) -> bool:
        return destination == n2k.GLOBAL_ADDRESS or any(d.address == destination for d in self.devices)

    def start(self) -> None:
        """Every device's address claim, at power-up."""
        for device in self.devices:
            for frame in device.start():
                self._send_own(frame)

    def request_claims(self) -> None:
        """One ISO Request for the address claim (60928) to all, from our own device: the devices
        already on the bus answer with their claims, so a program that joins a running bus knows who
        is there (`peers`, the NAMEs a ``[sources]`` table may name) and logs their claims, whichever
        program started first."""
        if self.devices[0].claimed:
            self._send_own(n2k.iso_request_frame(n2k.PGN_ADDRESS_CLAIM, self.address))

    def heartbeat(self, t: float, out: list) -> None:
        """Append to `out` the 126993 Heartbeat of every device due at simulated time `t` (each
        device's first at the first call, then every 60 s): a comparison per device per call."""
        for device in self.devices:
            out.extend(device.heartbeat(t))

    def _send_own(self, frame: can.Message) -> None:
        self.bus.send(frame)
        if self.on_sent is not None:
            self.on_sent(frame)

    # ------------------------------------------------------------------ receive
    def decode(self, frame: can.Message) -> DecodedFrame | None:
        """A received frame's values through the profile, or None: network management (address
        claims and ISO requests, counted ``claims_and_requests_received`` and answered here for every
        device; other devices' heartbeats and product information frames, counted
        ``heartbeats_received`` and ``product_information_frames_received``),
        a frame from a source we do not accept, a destination-specific frame to another device
        (counted ``not_for_us``: a TSC1 for another engine), or anything the profile drops (counted in
        its stats). Never raises."""
        if frame.is_extended_id:
            pgn = n2k.pgn_of(frame.arbitration_id)
            if pgn in n2k.NETWORK_PGNS:
                if pgn == n2k.PGN_HEARTBEAT:
                    self.stats["heartbeats_received"] += 1
                elif pgn == n2k.PGN_PRODUCT_INFORMATION:
                    self.stats["product_information_frames_received"] += 1
                else:
                    self.stats["claims_and_requests_received"] += 1
                    for device in self.devices:
                        for reply in device.handle(frame):
                            self._send_own(reply)
                return None
        decoded = self.profile.decode_frame(frame, sources=self.accept_sources)
        if decoded is not None and decoded.destination is not None and not self._ours(decoded.destination):
            self.stats["not_for_us"] += 1
            return None
        return decoded

    def drain(self, timeout: float | None) -> bool:
        """Handle everything waiting: select up to `timeout` s for the first arrival (busy-polling
        `spin_polls` times first when there is a timeout), then round after round until both sockets
        are empty. True if anything came (maybe only a frame the bus then dropped as our own echo)."""
        costs = self.costs
        costs.lap("other")
        ready = wait_readable(self.fds, timeout, self.spin_polls if timeout else 0)
        if ready and self.stamp_rx:
            self.rx_wall = time.perf_counter()
        costs.lap("receive")
        got = bool(ready)
        mav_fd, can_fd = self.fds
        while ready:
            if self.can_first and can_fd in ready:
                self._read_can()
            if mav_fd in ready:
                self._read_mav()
            if not self.can_first and can_fd in ready:
                self._read_can()
            costs.lap("decode")
            if self.after_round is not None:
                self.after_round()
            ready, _, _ = select.select(self.fds, [], [], 0.0)
            if ready and self.stamp_rx:
                self.rx_wall = time.perf_counter()
        return got

    def _read_can(self) -> None:
        recv, on_can = self.bus.recv, self.on_can
        while True:
            frame = recv(timeout=0.0)
            if frame is None:
                return
            on_can(frame)

    def _read_mav(self) -> None:
        conn, on_mav = self.link.conn, self.on_mav
        parser = conn.mav
        while True:
            # the kernel's receive stamp belongs to a message only if it starts the datagram read last
            empty = self.mav_buffer_was_empty = parser.buf_len() == 0
            msg = None
            if not empty:
                # the next message of the datagram read last, parsed from pymavlink's buffer without
                # another read of the socket (mavutil's recv_msg would try one per message, and a
                # failed non-blocking read costs a system call and an exception each time)
                msg = parser.parse_char(b"")
                if msg is not None:
                    conn.post_message(msg)
            if msg is None:
                msg = conn.recv_msg()
                if msg is None:
                    return
            if msg.get_type() == "BAD_DATA":
                if not self.link.refused(msg, self.stats):  # signing's refusals counted apart
                    self.stats["mav_bad_data"] += 1
                continue
            on_mav(msg)

    # ------------------------------------------------------------------ send
    def encode(self, values: dict, out: list, destination: int | None = None, t: float | None = None,
               limits: dict | None = None, device: n2k.AddressClaimer | None = None,
               fields: dict | None = None) -> None:
        """Append the frames carrying `values` from the address of `device` (one of ours; default the
        program's own, the first) to `out` (`destination` for a PDU1 message, `limits` as
        `CanProfile.encode` takes them, and `fields`, DBC fields over the profile's constants); with
        `t` (simulated s), nothing when their PGN is not due on the schedule (each device's own).
        A value the profile refuses (NaN, inf) is not sent, said on stderr and counted
        ``encode_refused``. A device that holds no address (it lost a contention and cannot move)
        must stay silent: nothing, counted ``no_address``."""
        device = self.devices[0] if device is None else device
        if not device.claimed:
            self.stats["no_address"] += 1
            return
        source = None if device is self.devices[0] else device.address
        if t is not None and self.schedule is not None and not all(self.schedule.due(pgn, t, source)
                                                                   for pgn in self._pgns_of(values)):
            return
        try:
            out.extend(self.profile.encode(values, device.address, destination=destination, limits=limits,
                                           fields=fields))
        except CodecError as exc:
            self.stats["encode_refused"] += 1
            print(f"{self.program}: not sent ({exc})", file=sys.stderr)

    def _pgns_of(self, values: dict) -> tuple:
        key = tuple(values)
        pgns = self._pgns.get(key)
        if pgns is None:
            pgns = tuple(sorted({self.profile.message_info(m)["pgn"] for semantic in values
                                 for m in self.profile.messages_for(semantic)} - {None}))
            self._pgns[key] = pgns
        return pgns

    def pack(self, msg) -> bytes:
        """`msg` packed by our MAVLink endpoint (ids, sequence, signing), for `burst`."""
        return self.link.pack(msg)

    def streaming(self) -> "StreamedFrames":
        """A frame list for `encode` and `heartbeat` whose frames go on the bus as they are appended
        (lockstep: the peer, busy-polling, decodes one frame while the next is encoded, instead of
        waiting for the whole tick to be encoded first)."""
        return StreamedFrames(self.bus.send, self.costs)

    def burst(self, frames: list, packets: list[bytes]) -> None:
        """Send encoded CAN frames back to back, then the MAVLink packets as one UDP datagram: the
        receiver wakes once per burst instead of once per message (each wake-up of a sleeping peer
        costs the sender dearly on a virtual machine)."""
        self.costs.lap("encode")
        send = self.bus.send
        for frame in frames:
            send(frame)
        self.link.send_packed(packets)
        self.costs.lap("send")

    # ------------------------------------------------------------------ close
    def close(self, *first: Callable[[], None]) -> None:
        """Close the callables in `first` (the program's logs), then the bus and the MAVLink endpoint,
        each whatever the others do: a failure is ignored (the run is over), a stop request that
        lands meanwhile is raised again once everything is closed."""
        stop = None
        for closer in first + (self.bus.shutdown, self.link.close):
            try:
                closer()
            except StopRequested as exc:
                stop = stop or exc
            except Exception:
                pass
        if stop is not None:
            raise stop

    # ------------------------------------------------------------------ rehearsal (realtime)
    @contextlib.contextmanager
    def rehearsal(self, options):
        """The guard around one realtime rehearsal: the profile's statistics are put back as they
        were, ``stats["rehearsals"]`` counts the rehearsals that ran through, and a failure inside
        switches the rehearsal off (``options.rehearse_s = None``) with one line on stderr instead of
        stopping the program: an optimisation must not take it down. A stop request is no failure
        and goes through."""
        saved = self.profile.stats.copy()
        try:
            yield
            self.stats["rehearsals"] += 1
        except Exception as exc:
            options.rehearse_s = None
            print(f"{self.program}: rehearsal switched off ({type(exc).__name__}: {exc})", file=sys.stderr)
        finally:
            self.profile.stats.clear()
            self.profile.stats.update(saved)

    def rehearse_receive(self, frames: Iterable[can.Message], packet: bytes | None = None,
                         parse: Callable[[object], object] | None = None) -> None:
        """The receive path of `frames` (the bus's unpacking, the profile's decoding) and of `packet`
        (MAVLink parsing by a socket-free codec, then `parse` on each message), with no effect."""
        for frame in frames:
            rehearse_frame(self.bus, frame)
            self.profile.decode_frame(frame, sources=self.accept_sources)
        if packet is not None:
            for msg in self._codec.parse(packet):
                if parse is not None:
                    parse(msg)

    def rehearse_send(self, frames: Iterable[can.Message] = (), messages: Iterable = ()) -> None:
        """The send path of `frames` (the bus's packing) and of `messages` (packed by the socket-free
        codec), with nothing sent."""
        for frame in frames:
            rehearse_frame(self.bus, frame)
        for msg in messages:
            self._codec.pack(msg)
