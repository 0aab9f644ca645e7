"""Wire codecs shared by the autopilot and the plant emulator (pure: no sockets, no clocks, no globals).

- `hil.wire.codecs.mavlink`  -- HIL_GPS, HIL_STATE_QUATERNION, RAW_RPM, HIL_ACTUATOR_CONTROLS built and parsed
  with pymavlink (MAVLink 2); the UDP sockets are `hil.wire.links`.
- `hil.wire.codecs.can`      -- `CanProfile`: semantic signals <-> CAN frames through a DBC file read by cantools
  (a whole device on a bus, address claim and I/O, is `hil.wire.node.WireNode`).
- `hil.wire.codecs.nmea2000` -- 29-bit NMEA 2000 / J1939 identifiers, fast packet, ISO NAME, address claim and
  ISO request handling.
- `hil.wire.codecs.n2k_alerts` -- NMEA 2000 alerts (126983, 126985, 126984) through the DBC, as fast packets.

The wire map is in docs/protocol.md.
"""


class CodecError(ValueError):
    """A value cannot be put on the wire (NaN/inf, an unknown signal name, a payload too long).

    Raised only on the *sending* side, where it is a programming or data error of the caller; the
    receive paths never raise but return None and count the reason.
    """
