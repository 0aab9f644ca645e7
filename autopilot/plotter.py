"""A chart plotter's leg, pure: `PlotterInput` reads what a plotter (OpenCPN, a multifunction display)
sends while it navigates a route, NMEA 0183 sentences (RMB, APB, RMC, XTE, parsed with pynmea2) or
NMEA 2000 values (PGN 129284 Navigation Data, 129285 Route/WP Information, 129283 XTE, decoded by
the CAN profile), and says which leg to steer: origin waypoint -> destination waypoint, geodetic.
`reply_sentences` builds what goes back so the plotter shows the ship (HDT, ROT, RSA, with
pynmea2). No sockets and no clock: time and the ship's position come in every call; the autopilot
process owns the socket (`autopilot.plotter_link`) and hands the leg to `Autopilot.set_leg`.

The leg:

- the destination is RMB's destination waypoint (id, latitude, longitude) or 129284's (destination
  waypoint number, latitude, longitude);
- the origin is the position of RMB's origin waypoint id (129284's origin waypoint number) when it is
  known: a destination seen before (the previous leg's destination, as the plotter advances along its
  route) or a waypoint of a 129285 route list; otherwise the ship's position when that leg first came
  (a plotter's "go to" and the first leg of an activated route start at the ship). An unknown origin
  id on a leg whose destination is unchanged keeps the origin the leg has.
- a leg message whose destination is the leg's (same id, position within 1 m) refreshes the leg;
  APB (which has no destination position) refreshes it when its destination id is the leg's.

Freshness: `leg_t` is the time of the last message that set or refreshed the leg (RMB or APB with
status A, or 129284). The core's supervisor watches its age (`autopilot.alarms`, alert
``plotter_lost``; NAV falls back to HEADING, `autopilot.modes`). RMC and XTE do not carry the leg:
they are read, checked and counted, and the plotter's cross-track error (RMB, APB, XTE, 129283;
metres, > 0 = ship to starboard of the track, shiphil's sign) is kept in `xte_m` for comparison;
the pilot steers on its own position and the leg geometry.

Bad input is counted in `stats`, never raised: ``nmea0183_bad_checksum`` (a checksum that does not
match, or none: a steering input without one is not trusted), ``nmea0183_bad_sentence`` (pynmea2
cannot parse it, or a field is malformed), ``nmea0183_ignored`` (a sentence the pilot does not use),
``nmea0183_invalid`` (status V: the plotter says its data are not valid), ``plotter_no_origin`` (a
new leg with an unknown origin and no ship position yet); ``nmea0183_<TYPE>`` counts each sentence
used, ``n2k_plotter_<PGN>`` each NMEA 2000 message.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import pynmea2
from pynmea2.nmea_utils import dm_to_sd

PLOTTER_PORT = 10110  # the IANA-registered NMEA 0183 port (OpenCPN's default network port)
NM_M = 1852.0
KM_M = 1000.0
SAME_POSITION_M = 1.0  # a destination moved by less than this is the same destination
LEG_SENTENCES = ("RMB", "APB")
USED_SENTENCES = ("RMB", "APB", "RMC", "XTE")
MAX_LINE = 200  # NMEA 0183 allows 82 characters; anything much longer is not a sentence


@dataclass(frozen=True)
class PlotterUrl:
    """Where the plotter is: ``udpin`` (listen for its UDP output) or ``tcp`` (connect to its server)."""

    kind: str
    host: str
    port: int


def parse_plotter_url(url: str) -> PlotterUrl:
    """``udpin:HOST[:PORT]`` or ``tcp:HOST[:PORT]`` (PORT default 10110); ValueError says what is wrong."""
    kind, _, rest = str(url).partition(":")
    if kind not in ("udpin", "tcp") or not rest:
        raise ValueError(f"expected udpin:HOST:PORT (listen for a plotter's UDP output) or tcp:HOST:PORT "
                         f"(connect to its TCP server), got {url!r}")
    host, sep, port = rest.rpartition(":")
    if not sep:
        host, port = rest, str(PLOTTER_PORT)
    host = host.strip("[]")
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not host or not 0 < number < 65536:
        raise ValueError(f"expected {kind}:HOST:PORT with a port 1..65535, got {url!r}")
    return PlotterUrl(kind, host, number)


@dataclass(frozen=True)
class Leg:
    """The plotter's leg: waypoint ids and positions (degrees), and where the origin came from
    (``waypoint``: a known waypoint's position; ``ship``: the ship's position when the leg came)."""

    origin_id: str
    destination_id: str
    origin: tuple
    destination: tuple
    origin_from: str


def _distance_m(a, b) -> float:
    """Small distances between two (lat, lon) in metres (equirectangular: enough to tell 1 m)."""
    dn = math.radians(b[0] - a[0]) * 6371000.0
    de = math.radians(b[1] - a[1]) * 6371000.0 * math.cos(math.radians(0.5 * (a[0] + b[0])))
    return math.hypot(dn, de)


def _signed_xte_m(magnitude, steer: str, unit: str = "N") -> float | None:
    """A plotter's cross-track error as shiphil's signed metres: 'steer L' means the ship is to starboard
    of the track (+), 'steer R' to port (-). None when it says no direction or unit (some plotters leave
    the direction empty at 0): the XTE is only kept for comparison, the sentence still counts."""
    scale = {"N": NM_M, "K": KM_M}.get(unit or "N")
    if magnitude in (None, "") or scale is None or steer not in ("L", "R"):
        return None
    value = float(magnitude) * scale
    if not math.isfinite(value):
        raise ValueError(f"cross-track error {magnitude!r}")
    return value if steer == "L" else -value


def _latlon(lat: str, lat_dir: str, lon: str, lon_dir: str) -> tuple:
    if lat_dir not in ("N", "S") or lon_dir not in ("E", "W"):
        raise ValueError(f"hemisphere {lat_dir!r} {lon_dir!r}")
    la, lo = dm_to_sd(lat), dm_to_sd(lon)
    la, lo = (-la if lat_dir == "S" else la), (-lo if lon_dir == "W" else lo)
    if not (math.isfinite(la) and math.isfinite(lo) and -90 <= la <= 90 and -180 <= lo <= 180):
        raise ValueError(f"position {lat} {lat_dir} {lon} {lon_dir}")
    return (la, lo)


class PlotterInput:
    """The plotter's leg (module doc): `leg`, `leg_t` (last set or refresh), `xte_m`, `stats`."""

    def __init__(self, stats: Counter | None = None):
        self.stats: Counter = stats if stats is not None else Counter()
        self.leg: Leg | None = None
        self.leg_t: float | None = None
        self.xte_m: float | None = None
        self.waypoints: dict[str, tuple] = {}  # id -> (lat, lon): destinations seen, 129285's list

    # ------------------------------------------------------------------ the leg
    def _destination(self, t: float, origin_id: str, destination_id: str, destination: tuple,
                     ship) -> Leg | None:
        """A leg message: the leg in force after it (None when none can be formed)."""
        leg = self.leg
        if (leg is not None and leg.destination_id == destination_id and leg.origin_id == origin_id
                and _distance_m(leg.destination, destination) < SAME_POSITION_M):
            self.leg_t = t
            return leg
        known = self.waypoints.get(origin_id) if origin_id else None
        if known is not None and origin_id != destination_id:
            origin, came = known, "waypoint"
        elif leg is not None and leg.origin_id == origin_id and leg.destination_id == destination_id:
            origin, came = leg.origin, leg.origin_from  # the destination moved: the origin stays
        elif ship is not None and None not in ship:
            origin, came = (float(ship[0]), float(ship[1])), "ship"
        else:
            self.stats["plotter_no_origin"] += 1
            return None
        if _distance_m(origin, destination) < SAME_POSITION_M:
            self.stats["plotter_no_origin"] += 1  # at the destination already: no leg to steer
            return None
        self.leg = Leg(origin_id, destination_id, origin, destination, came)
        self.leg_t = t
        self.waypoints[destination_id] = destination
        self.stats["plotter_legs"] += 1
        return self.leg

    # ------------------------------------------------------------------ NMEA 0183
    def feed_line(self, line: str | bytes, t: float, ship=None) -> Leg | None:
        """One received line at time `t`, the ship at `ship` (lat, lon) or None. Returns the leg in
        force when the line set or refreshed it, else None. Never raises."""
        if isinstance(line, bytes):
            line = line.decode("ascii", "replace")
        line = line.strip()
        if not line:
            return None
        if len(line) > MAX_LINE or line[0] not in "$!":
            self.stats["nmea0183_bad_sentence"] += 1
            return None
        try:
            msg = pynmea2.parse(line, check=True)
        except pynmea2.ChecksumError:
            self.stats["nmea0183_bad_checksum"] += 1
            return None
        except (pynmea2.ParseError, ValueError, TypeError, AttributeError):
            self.stats["nmea0183_bad_sentence"] += 1
            return None
        kind = getattr(msg, "sentence_type", "")
        if kind not in USED_SENTENCES:
            self.stats["nmea0183_ignored"] += 1
            return None
        try:
            return self._sentence(kind, msg, t, ship)
        except (ValueError, TypeError, AttributeError, IndexError):
            self.stats["nmea0183_bad_sentence"] += 1
            return None

    def _sentence(self, kind: str, msg, t: float, ship) -> Leg | None:
        if kind == "RMB":
            if msg.status != "A":
                self.stats["nmea0183_invalid"] += 1
                return None
            destination = _latlon(msg.dest_lat, msg.dest_lat_dir, msg.dest_lon, msg.dest_lon_dir)
            destination_id = (msg.dest_waypoint_id or "").strip()
            if not destination_id:
                raise ValueError("no destination waypoint id")
            xte = _signed_xte_m(msg.cross_track_error, msg.cte_correction_dir)
            self.stats["nmea0183_RMB"] += 1
            self.xte_m = xte if xte is not None else self.xte_m
            return self._destination(t, (msg.origin_waypoint_id or "").strip(), destination_id, destination, ship)
        if kind == "APB":
            if msg.status_gen != "A" or msg.status_cycle_lock != "A":
                self.stats["nmea0183_invalid"] += 1
                return None
            xte = _signed_xte_m(msg.cross_track_err_mag, msg.dir_steer, msg.cross_track_unit)
            self.stats["nmea0183_APB"] += 1
            self.xte_m = xte if xte is not None else self.xte_m
            if self.leg is not None and (msg.dest_waypoint_id or "").strip() == self.leg.destination_id:
                self.leg_t = t
                return self.leg
            return None
        if kind == "XTE":
            if msg.warning_flag != "A" or msg.lock_flag != "A":
                self.stats["nmea0183_invalid"] += 1
                return None
            self.xte_m = _signed_xte_m(msg.cross_track_err_dist, msg.correction_dir, msg.dist_units)
            self.stats["nmea0183_XTE"] += 1
            return None
        # RMC: the plotter's own fix (OpenCPN sends it with the route sentences); checked, not steered on
        if msg.status == "A":
            _latlon(msg.lat, msg.lat_dir, msg.lon, msg.lon_dir)
        self.stats["nmea0183_RMC"] += 1
        return None

    # ------------------------------------------------------------------ NMEA 2000
    def feed_n2k(self, message: str, values: dict, t: float, ship=None) -> Leg | None:
        """One decoded plotter message (the CAN profile's semantic values of NavigationData,
        RouteWpInformation or CrossTrackError). Returns the leg in force when it set or refreshed it."""
        if message == "NavigationData":
            self.stats["n2k_plotter_129284"] += 1
            lat, lon = values.get("nav_destination_lat"), values.get("nav_destination_lon")
            dest, origin = values.get("nav_destination_wp"), values.get("nav_origin_wp")
            if lat is None or lon is None or dest is None:
                self.stats["plotter_no_destination"] += 1
                return None
            origin_id = "" if origin is None else str(int(origin))
            return self._destination(t, origin_id, str(int(dest)), (float(lat), float(lon)), ship)
        if message == "RouteWpInformation":
            self.stats["n2k_plotter_129285"] += 1
            for i in (0, 1):
                wp, lat, lon = (values.get(f"route_wp{i}_{k}") for k in ("id", "lat", "lon"))
                if wp is not None and lat is not None and lon is not None:
                    self.waypoints[str(int(wp))] = (float(lat), float(lon))
            return None
        if message == "CrossTrackError":
            self.stats["n2k_plotter_129283"] += 1
            if values.get("xte") is not None:
                self.xte_m = float(values["xte"])
        return None


def reply_sentences(heading_rad: float | None, yaw_rate_radps: float | None, rudder_rad: float | None,
                    talker: str = "AP") -> list[str]:
    """What goes back to the plotter, each a full sentence with its checksum and CR LF: HDT (true
    heading, degrees), ROT (rate of turn, degrees per minute, - = bow to port), RSA (rudder angle,
    degrees, - = to port). A quantity not known is left out."""
    out = []
    if heading_rad is not None and math.isfinite(heading_rad):
        out.append(pynmea2.HDT(talker, "HDT", (f"{math.degrees(heading_rad) % 360.0:.1f}", "T")))
    if yaw_rate_radps is not None and math.isfinite(yaw_rate_radps):
        out.append(pynmea2.ROT(talker, "ROT", (f"{math.degrees(yaw_rate_radps) * 60.0:.1f}", "A")))
    if rudder_rad is not None and math.isfinite(rudder_rad):
        out.append(pynmea2.RSA(talker, "RSA", (f"{math.degrees(rudder_rad):.1f}", "A", "", "V")))
    return [str(m) + "\r\n" for m in out]
