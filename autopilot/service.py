"""The autopilot process: sensors in from the wire, `autopilot.core.Autopilot` at the control rate,
every setpoint out both as HIL_ACTUATOR_CONTROLS and as CAN frames. It knows nothing of the plant:
pointed at a real bus and real sensors (docs/field.md) it runs unchanged.

Inputs (``--source``): position and heading from NMEA 2000 on CAN (129025 position, 129026 COG/SOG,
127250 heading, 127251 rate of turn; default) or from MAVLink (HIL_GPS, HIL_STATE_QUATERNION). Rudder
angle (127245 position) and shaft speed (the CAN profile's first message for it, J1939 EEC1 on the
default profile, or RAW_RPM) are taken from whichever carries them.

Control tick: slaved to the heading sensor (gyro-synchronous control), one tick per heading reading
at the control rate. Per tick, out go CAN 127245 rudder angle order, 129283 XTE, J1939 TSC1 RPM
order; MAVLink NAV_CONTROLLER_OUTPUT (xtrack_error) and HIL_ACTUATOR_CONTROLS stamped with the tick
time, and MISSION_CURRENT (active waypoint, mission_state COMPLETE when the last waypoint is reached)
when it changes and once per simulated second;
every 60 s of simulated time NMEA 2000 126993 Heartbeat (the autopilot is an NMEA 2000 device: it
claims its address and answers ISO Requests for 60928 and 126996 Product Information, docs/protocol.md);
once per simulated second also HEARTBEAT (MAV_TYPE_SURFACE_BOAT), 127237 Heading/Track Control (fast
packet) and, to a ground station (``--gcs``), HEARTBEAT, GLOBAL_POSITION_INT, NAV_CONTROLLER_OUTPUT,
ATTITUDE, VFR_HUD and MISSION_CURRENT. In lockstep the extras go first and HIL_ACTUATOR_CONTROLS last,
after TSC1 (the plant's completion markers); in realtime the orders go first and telemetry after
(see `send_setpoints`). MAVLink messages sent together share one UDP datagram.

Time: in lockstep the tick time is the simulated time carried by the plant's HIL_STATE_QUATERNION
(the tick marker, which the plant sends after its CAN frames); the n-th tick is computed once the
n-th marker and the n-th CAN heading frame are both in, so CAN and MAVLink cannot race, and the wall
clock is never read. In realtime/accelerated the tick time is the MAVLink stamp (``--source mavlink``)
or this process's own paced clock (``--source nmea2000``).

Realtime rehearsal (cache warming): on a virtual machine an idle process loses its code and data
from the CPU caches within milliseconds, and the first run of a tick after 50 ms of idling is several
times slower than the same tick run hot. So, shortly before the next heading is due (``--rehearse-ms``
before it, default 2 ms), the service runs the tick's code once on the last tick's data with no
effect: the heading frames decoded again, the control step on a copy of the autopilot (made in the
idle time after the answer), the orders encoded and packed (`rehearse`). Nothing is sent, no counter
or state of the real autopilot changes. ``--no-rehearse`` turns it off (the benchmark compares).
The next heading is due a control period after the last one's arrival on the sensor's grid: the
kernel's receive stamp of the frame (or MAVLink datagram), through `hil.wire.realtime.next_reading_due`,
not the moment this process got to it, which on a virtual machine can be milliseconds later.
The sleep before it ends earlier by how late the last wake-ups came (`next_wake_margin`: on a busy
host a virtual CPU's timer can fire milliseconds late for seconds at a time), and the rest is polled.
``rehearsals`` in the stats counts the rehearsals run, ``rehearsals_missed`` the ticks whose reading
came before the rehearsal's moment (a busy or slow machine).

Fixed output instant (realtime): each tick's orders leave ``--output-phase-ms`` (default 0.8 ms, at
most a quarter of the wall control period) after the heading that started the tick came in, not as
soon as they are computed, so the control period the steering gear sees does not move with what the
tick cost (a PLC's or EtherCAT's synchronous output, here phase-locked to the heading). Orders ready
later leave at once and are counted (``orders_after_output_instant``); the wait polls the clock,
never sleeps. ``--output-phase-ms 0`` sends as soon as ready. Lockstep never holds.

Fall-backs: decided by the core (`autopilot.alarms`, through `Autopilot.step`), reported here.
Heading lost (realtime/accelerated): the tick is slaved to the heading, so when none comes for the
heading timeout (``--heading-timeout-ms``, default 2000 ms of simulated time, into
`AutopilotConfig.heading_timeout_s`) the service steps the core at that instant with the last
measurements (`supervise`), and every second of silence after; the core orders midships with the
RPM held, which goes out once, with an alert; steering resumes with the next heading. Lockstep never
times out: there the plant sets the pace. Position lost (every mode, simulated time): the core
alerts when the last new fix is older than ``--position-timeout-ms`` (default 5000 ms) and
dead-reckons meanwhile.

Alerts (`autopilot.alarms`, docs/faults.md): each state change of the core's alert set is a line on
stderr (what happened, then the id, its number and the IEC 62923 state), a STATUSTEXT (severity CRITICAL for
an alarm, WARNING for a warning, NOTICE for a caution or when rectified) on the MAVLink link and to
the ground station, and NMEA 2000 126983 Alert + 126985 Alert Text on the bus
(`hil.wire.codecs.n2k_alerts`); an unacknowledged alarm's repeats go out the same way. Every state
change is kept for the stats file (``alerts``: metrics.json's). Acknowledgements: a 126984 Alert
Response naming one of our alerts and our NAME, or MAV_CMD_USER_1 from a ground station
(`autopilot.vehicle`); the new state goes out at the next tick.

Start-up: the address claim, then an ISO Request for the claims of the devices already on the bus;
until the first heading comes in, a HEARTBEAT every 0.25 s of wall time (then once per simulated
second, as above), and one at once whenever a new device claims its address on the bus (a plant
starting), so a plant-emulator or ground station started after the autopilot finds it at once: the
programs may be started in either order (`hil run` starts the autopilot as soon as the plant has
opened its bus, so the two start-ups overlap).

Chart plotter (``--nmea0183 URL``, and NMEA 2000 on the bus): the plotter's leg (`autopilot.plotter`)
is read at the start of every tick, NMEA 0183 lines from the socket (`autopilot.plotter_link`) and
the 129284/129285/129283 values that came on the bus since the last tick (from the ``[sources]
plotter`` address only, when one is configured), and handed to the core (`Autopilot.set_leg`,
stamped with the tick's time), which NAV mode steers. Once per simulated second HDT, ROT and RSA go
back to an NMEA 0183 plotter. The counters (bad checksums among them) are in the stats JSON.

Signing (``--signing-key FILE``, docs/protocol.md): MAVLink 2 signing, pymavlink's, on the HIL link
and the ground station's. Everything sent is signed; of what comes in, only HEARTBEAT, RADIO_STATUS
and RADIO may come unsigned (`hil.wire.links.UNSIGNED_ALLOWED`), and on the HIL link the plant's
sensor messages until the plant has sent one signed (`PLANT_UNSIGNED_UNTIL_SIGNED`). Any other
message unsigned, signed with another key or replayed never reaches the pilot: counted in the stats
(``signing_refused`` and by reason), said on stderr and by STATUSTEXT at most every 10 s.

SIGINT/SIGTERM: a final order (rudder midships, RPM held at the last order) on CAN and MAVLink, logs
flushed, exit 0. Stdout: ``READY`` once the bus and link are open.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import json
import math
import pathlib
import sys
import time
from collections import Counter, deque
from dataclasses import dataclass, field

from hil.wire.angles import wrap_2pi, wrap_pi
from hil.wire.clock import make_clock
from hil.wire.realtime import (IdleCollector, kernel_receive_wall, next_reading_due, next_wake_margin,
                                realtime_to_wall)
from hil.wire.codecs import mavlink as mav
from hil.wire.codecs import n2k_alerts as na
from hil.wire.codecs import nmea2000 as n2k
from hil.wire.errors import UserError
from hil.wire.geodesy import to_geodetic, to_local
from hil.wire.links import UNSIGNED_ALLOWED, open_mavlink
from hil.wire.node import (AUTOPILOT_ADDRESS, AUTOPILOT_COMPONENT, AUTOPILOT_DEVICE, AUTOPILOT_SCHEDULED_PGNS,
                           ENGINE_ADDRESS, MAV_SYSTEM, WireNode, pgn_schedule)
from hil.wire.process import PhaseTimer, StopRequested, spin_polls_for

from autopilot.alarms import (ACTIVE, ACTIVE_ACKNOWLEDGED, ACTIVE_UNACKNOWLEDGED, ALARM, BACKUP_NAVIGATOR, CAUTION,
                              NORMAL, RECTIFIED_UNACKNOWLEDGED, SEVERITIES, WARNING, alert_number, alert_of_number)
from autopilot.core import Autopilot, AutopilotConfig, Setpoints
from autopilot.modes import HEADING_LOST_CAUSE, PLOTTER_LOST_CAUSE, POSITION_LOST_CAUSE
from autopilot.plotter import PlotterInput, reply_sentences
from autopilot.mission import NAV_WAYPOINT, MissionItem, MissionServer, item_seq_of, speed_before, waypoints_of
from autopilot.vehicle import Streams, custom_mode_of, handle_command, set_mode_from
from autopilot.navigation import Measurements

_ANNOUNCE_S = 0.25  # HEARTBEAT period (wall seconds) until the first heading comes in
SUPERVISE_EVERY_S = 1.0  # realtime: the core stepped this often (simulated s) while no heading comes
# STATUSTEXT severity of an alert raised (by its IEC 62923 priority) and of one cleared
MAV_SEVERITY_OF = {ALARM: mav.mavlink2.MAV_SEVERITY_CRITICAL, WARNING: mav.mavlink2.MAV_SEVERITY_WARNING,
                   CAUTION: mav.mavlink2.MAV_SEVERITY_NOTICE}
MAV_SEVERITY_CLEARED = mav.mavlink2.MAV_SEVERITY_NOTICE
# NMEA 2000 126983: the alert type of a severity, the (alert state, threshold status) of an IEC 62923
# state, the alert system number, and the alerts of the gear and sensors (category technical)
N2K_TYPE_OF = {ALARM: na.TYPE_ALARM, WARNING: na.TYPE_WARNING, CAUTION: na.TYPE_CAUTION}
N2K_STATE_OF = {ACTIVE_UNACKNOWLEDGED: (na.STATE_ACTIVE, 1), ACTIVE_ACKNOWLEDGED: (na.STATE_ACKNOWLEDGED, 4),
                RECTIFIED_UNACKNOWLEDGED: (na.STATE_AWAITING_ACK, 5), NORMAL: (na.STATE_NORMAL, 0),
                ACTIVE: (na.STATE_ACTIVE, 1)}
N2K_ALERT_SYSTEM = 1  # the track control system
TECHNICAL_ALERTS = frozenset(("heading_lost", "position_lost", "heading_monitor", "steering_failure",
                              "steering_degraded", "propulsion_failure", "plant_link_lost", "gnss_rejected"))


@dataclass
class ServiceOptions:
    mode: str = "realtime"
    speed: float = 1.0
    mavlink_url: str = "udpout:127.0.0.1:14560"
    bus: str = "udp_multicast"
    can_profile: str = "default"
    source: str = "nmea2000"
    address: int = AUTOPILOT_ADDRESS
    engine_address: int = ENGINE_ADDRESS  # where the TSC1 speed orders go: the engine controller's address
    can_rates: dict = field(default_factory=dict)  # PGN -> Hz over the defaults (--can-rate)
    gcs_url: str | None = None
    log_path: str | None = None
    stats_path: str | None = None
    profile_costs: bool = False
    fault_crash_at_s: float | None = None
    spin_polls: int | None = None  # lockstep busy polls before blocking; None = auto (hil.wire.process.spin_polls_for)
    rt_spin_s: float = 0.002      # realtime: poll without sleeping this long either side of the next heading
    rehearse_s: float | None = 0.002  # realtime: rehearse the tick this long before the next heading; None = never
    output_phase_s: float | None = 0.0008  # realtime: orders leave this long after the heading came in; None = when ready
    nmea0183_url: str | None = None  # --nmea0183 URL: a chart plotter's NMEA 0183 (autopilot.plotter_link)
    nmea0183_reply: tuple | None = None  # --nmea0183-reply HOST:PORT: where HDT/ROT/RSA go (udpin)
    params_path: str | None = None  # --params FILE: parameters loaded at start, saved on every accepted set
    tick_time: str = "wall"       # realtime, nmea2000: "wall" (own clock) or "heading-count" (n-th heading at n periods)
    bench_run: bool = False  # started by `hil run`: a SIGTERM is the bench ending a finished run
    signing_key: bytes | None = None  # --signing-key FILE: MAVLink 2 signing on both links (module doc)


# a chart plotter's NMEA 2000 messages (the default profile's DBC names) and the values that make one
PLOTTER_MESSAGES = {"NavigationData": ("nav_destination_lat", "nav_destination_lon", "nav_destination_wp"),
                    "RouteWpInformation": ("route_wp0_id", "route_wp1_id"), "CrossTrackError": ("xte",)}
# what a ground station sends that the autopilot answers (commands, modes, the mission protocol)
GROUND_MESSAGES = frozenset(("COMMAND_LONG", "COMMAND_INT", "SET_MODE", "MISSION_COUNT", "MISSION_ITEM_INT",
                             "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST",
                             "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "MISSION_ACK", "PARAM_REQUEST_LIST",
                             "PARAM_REQUEST_READ", "PARAM_SET"))


# what the plant may send unsigned to a signing autopilot: its sensor messages, until it has sent one
# signed (a plant-emulator with --signing-key is then held to signing; one without still drives the run)
PLANT_UNSIGNED_UNTIL_SIGNED = frozenset((mav.mavlink2.MAVLINK_MSG_ID_HIL_GPS,
                                         mav.mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                                         mav.mavlink2.MAVLINK_MSG_ID_RAW_RPM))
SIGNING_ALERT_EVERY_S = 10.0  # wall seconds between two STATUSTEXTs saying messages were refused


class Stop(StopRequested):
    """Raised by the signal handler to leave the loop (never swallowed by an ``except Exception``)."""


class AutopilotService:
    def __init__(self, config: AutopilotConfig, options: ServiceOptions):
        self.config = config
        self.opt = options
        self.autopilot = Autopilot(config)
        self.clock = make_clock(options.mode, options.speed if options.mode == "accelerated" else None)
        self.spin_polls = spin_polls_for(options.spin_polls, self.clock.lockstep)
        self.period = config.control_period_s
        # an order, and the limit 127237 reports, never decode beyond the limit (quantised toward zero)
        self._rudder_limit = {"rudder_order": config.rudder_limit_rad, "rudder_limit": config.rudder_limit_rad}
        self.schedule = pgn_schedule(AUTOPILOT_SCHEDULED_PGNS, options.can_rates)
        # fixed output instant (module doc): at most a quarter of the wall control period after the heading
        phase = options.output_phase_s if not self.clock.lockstep else None
        self.output_phase_s = min(phase, 0.25 * self.period / self.clock.speed) if phase else None
        # latest sensor values
        self.lat = self.lon = None
        self.fix_t = None
        self._new_fix = False
        self.heading = self.yaw_rate = self.sog = self.cog = self.rudder = self.rpm = None
        self.heading2 = self.heading2_t = None  # the second heading source (the heading monitor's)
        self._new_heading2 = False
        self.rudder_t = self.rpm_t = None  # when the rudder angle and the shaft speed last came in (tick time)
        self._new_rudder = self._new_rpm = False
        self.can_rpm_seen = False
        # lockstep bookkeeping
        self.markers: deque = deque()       # time_usec of received tick markers not yet processed
        self.headings_seen = 0              # CAN heading frames received
        self.ticks = 0
        self.last_tick_t = None
        self.last_setpoints: Setpoints | None = None
        self.next_heartbeat_t = 0.0
        self._mission_sent: tuple | None = None  # MISSION_CURRENT's (seq, total, state) last sent on the HIL link
        self.stats = Counter()
        self.tick_s: list[float] = []   # realtime: control step + sending, wall seconds per tick
        self.ready_s: list[float] = []  # realtime: heading in -> orders ready to leave, wall seconds per tick
        self._last_tick_wall: float | None = None
        self._next_due: float | None = None  # realtime: when the next heading is due (`next_reading_due`)
        self._wake_margin = 0.0  # realtime: how much earlier a sleep before the next heading ends
        self._supervised_after: float | None = None  # realtime: the tick (wall start) a heading gap was stepped after
        self._supervise_at_s = 0.0  # realtime: the silence (simulated s) the core is stepped at next
        self._output_at: float | None = None  # realtime: the wall instant this tick's orders leave
        self.costs = PhaseTimer(options.profile_costs)
        self.gc = IdleCollector()  # realtime only: garbage collected after the answer, not during a tick
        self._log_file = self._log = None
        self.gcs = None
        # realtime rehearsal (module doc): the frames that started the last tick, its measurements,
        # and a copy of the autopilot to step
        self._tick_frames: dict = {}
        self._tick_packet: bytes | None = None
        self._last_meas: Measurements | None = None
        self._shadow: Autopilot | None = None
        # the MAVLink vehicle (autopilot.vehicle, autopilot.mission): the TOML route is the start mission
        self.mission = MissionServer([MissionItem(NAV_WAYPOINT, *to_geodetic(n, e, config.origin))
                                      for n, e in config.waypoints_ne_m], accept=self._route_refusal)
        self.streams = Streams()
        self.params_set: dict = {}  # parameters set (file and PARAM_SET): what --params FILE keeps
        # a chart plotter's leg (autopilot.plotter): NMEA 0183 on `plotter_link`, NMEA 2000 on the bus
        self.plotter = PlotterInput(self.stats)
        self.plotter_link = None
        self._plotter_leg = None  # a leg from the bus, handed to the core at the next tick
        self._plotter_reply_t = 0.0
        self.alert_log: list = []  # every alert state change, for autopilot_stats.json ("alerts")
        self.mode_log: list = []  # every mode change, for autopilot_stats.json ("modes")
        self._signing_said = 0            # signing refusals already said by STATUSTEXT
        self._signing_alert_at = 0.0      # monotonic time before which no further one is said
        self._alert_sequence = 0  # the fast-packet sequence of 126983/126985
        self._occurrence: dict = {}  # alert id -> its NMEA 2000 occurrence number (one more per raise)
        self._responses = n2k.FastPacketAssembler()  # 126984 Alert Response, reassembled here

    # ------------------------------------------------------------------ setup
    def load_params(self) -> None:
        """--params FILE: each parameter in it set before the first tick (a bad file is a ConfigError)."""
        from autopilot.params import read_params_file

        if self.opt.params_path is None:
            return
        for name, value in read_params_file(self.opt.params_path).items():
            event = self.autopilot.set_parameter(name, value, 0.0)
            if not event.accepted:
                from hil.wire.errors import ConfigError

                raise ConfigError(self.opt.params_path, name, event.detail)
            self.params_set[name] = value
        self.autopilot.modes.take_events()

    def open(self) -> None:
        # an NMEA 2000 device: address claim, answers to ISO Requests (60928, 126996), 126993 Heartbeat
        claimer = AUTOPILOT_DEVICE.claimer(self.opt.address)
        self.name = claimer.name  # the NAME our alerts carry (126983) and acknowledgements name (126984)
        # the heading's socket is read first (--source)
        key = self.opt.signing_key
        signing = None if key is None else {"signing_key": key, "allow_unsigned": UNSIGNED_ALLOWED,
                                            "allow_unsigned_until_signed": PLANT_UNSIGNED_UNTIL_SIGNED}
        node = WireNode.open("autopilot", bus=self.opt.bus, mavlink_url=self.opt.mavlink_url, signing=signing,
                             component=AUTOPILOT_COMPONENT, can_profile=self.opt.can_profile, devices=[claimer],
                             stats=self.stats, costs=self.costs, can_first=self.opt.source == "nmea2000",
                             spin_polls=self.spin_polls, stamp_rx=not self.clock.lockstep, schedule=self.schedule)
        node.on_can, node.on_mav = self._handle_can, self._handle_mav
        if self.clock.lockstep:
            node.after_round = self.lockstep_ticks
        self.node, self.profile, self.bus, self.mav = node, node.profile, node.bus, node.link
        self.profile.keep_fields(("heading", "cog"))  # `_screen` checks their reference fields
        self.profile.read_first_only()  # one source per quantity: a profile's first message for it
        if self.opt.gcs_url:
            self.gcs = open_mavlink(self.opt.gcs_url, MAV_SYSTEM, AUTOPILOT_COMPONENT, signing_key=key,
                                    allow_unsigned=UNSIGNED_ALLOWED, link_id=1)
        if self.opt.nmea0183_url:
            from autopilot.plotter_link import PlotterLink

            self.plotter_link = PlotterLink(self.opt.nmea0183_url, self.opt.nmea0183_reply, stats=self.stats)
        if self.opt.log_path:
            path = pathlib.Path(self.opt.log_path)
            path.parent.mkdir(parents=True, exist_ok=True)
            self._log_file = path.open("w", newline="")
            self._log = csv.writer(self._log_file)
            self._log.writerow(["t_s", "rudder_order_deg", "rpm_order", "xte_m", "wp_index", "psi_d_deg", "reached"])
        node.start()
        node.request_claims()  # the plant's devices, if they came first (a [sources] NAME needs their claims)
        if not self.config.sources.configured:
            print("autopilot: no [sources] in the configuration: heading, position, rudder and engine are taken "
                  "from any address on the bus (name the devices for a ship: docs/field.md)", file=sys.stderr)
        self.send_heartbeat()

    def close(self) -> None:
        self.node.close(*((self._log_file.close,) if self._log_file is not None else ()),
                        *((self.gcs.close,) if self.gcs is not None else ()),
                        *((self.plotter_link.close,) if self.plotter_link is not None else ()))

    # ------------------------------------------------------------------ out
    def send_heartbeat(self, links=None) -> None:
        """HEARTBEAT: a surface boat, the mode as the custom mode a ground station names
        (`autopilot.vehicle`), armed = engaged."""
        mode = self.autopilot.mode
        engaged = mode != "standby"
        base = (mav.MAV_MODE_FLAG_HIL_ENABLED | mav.mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | (mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.mavlink2.MAV_MODE_FLAG_AUTO_ENABLED if engaged else 0))
        state = mav.mavlink2.MAV_STATE_ACTIVE if engaged else mav.mavlink2.MAV_STATE_STANDBY
        for link in (self.mav, self.gcs) if links is None else links:
            if link is not None:
                link.mav.heartbeat_send(mav.mavlink2.MAV_TYPE_SURFACE_BOAT, mav.mavlink2.MAV_AUTOPILOT_GENERIC,
                                        base, custom_mode_of(mode), state)

    def _actuator_controls(self, t: float, rudder_rad: float, rpm: float, *, armed: bool, lockstep: bool):
        """The HIL_ACTUATOR_CONTROLS carrying these orders (fractions of the configured limits)."""
        return mav.hil_actuator_controls(mav.ActuatorOrders(t=t, rudder_order_rad=rudder_rad, rpm_order=rpm,
                                                            armed=armed, lockstep=lockstep),
                                         self.config.rudder_limit_rad, self.config.rpm_max)

    def _encode_orders(self, rudder_rad: float, rpm: float, rudder: list, rpm_frames: list) -> None:
        """127245 with the rudder order (never decoding beyond the rudder limit) and TSC1 with the rpm
        order, to the engine controller at ``engine_address``."""
        self.node.encode({"rudder_order": rudder_rad}, rudder, limits=self._rudder_limit)
        self.node.encode({"rpm_order": rpm}, rpm_frames, destination=self.opt.engine_address)

    def _hold_orders(self) -> None:
        """Realtime: wait (polling the clock, never sleeping) for this tick's output instant, the
        heading's arrival + ``output_phase_s``. Orders ready after it leave at once and are counted."""
        self.costs.lap("encode")
        now = time.perf_counter()
        self.ready_s.append(now - self.node.rx_wall)
        at = self._output_at
        if at is not None:
            if now >= at:
                self.stats["orders_after_output_instant"] += 1
            else:
                while time.perf_counter() < at:
                    pass
        self.costs.lap("hold")

    def send_setpoints(self, sp: Setpoints, t_usec: int) -> None:
        """Lockstep: extras, 127245, 129283, TSC1, NAV_CONTROLLER_OUTPUT, MISSION_CURRENT (on a change
        and once a second) and HIL_ACTUATOR_CONTROLS last (the answer marker), each CAN frame sent as
        soon as it is encoded (the plant, busy-polling, decodes one while the next is encoded).
        Realtime: the orders first (127245, TSC1, HIL_ACTUATOR_CONTROLS: latency counts there),
        telemetry and the once-a-second extras after."""
        self.costs.lap("other")
        t = t_usec * 1e-6
        lockstep = self.clock.lockstep
        beat = t >= self.next_heartbeat_t
        if beat:
            self.next_heartbeat_t = t + 1.0
        # no order (standby): HIL_ACTUATOR_CONTROLS disarmed, the CAN orders "not available" (the
        # answer still goes out, so lockstep stays in step)
        rudder_order = sp.rudder_order_rad if sp.orders else None
        rpm_order = sp.rpm_order if sp.orders else None
        if lockstep:
            track = self._track_frames(sp, t)
            if beat or track:
                self.send_extras(sp, t, beat, track)
            orders = self.node.streaming()
            self.node.encode({"rudder_order": rudder_order}, orders, limits=self._rudder_limit)
            self._xte_frames(sp, t, orders)
            self.node.encode({"rpm_order": rpm_order}, orders, destination=self.opt.engine_address)
            hac = self._actuator_controls(t, sp.rudder_order_rad, sp.rpm_order, armed=sp.orders, lockstep=True)
            self.node.burst([], [self.mav.pack(m) for m in self._telemetry(sp, beat)] + [self.mav.pack(hac)])
        else:  # realtime: the orders leave before any telemetry is encoded
            hac = self._actuator_controls(t, sp.rudder_order_rad, sp.rpm_order, armed=sp.orders, lockstep=False)
            rudder: list = []
            rpm: list = []
            self._encode_orders(rudder_order, rpm_order, rudder, rpm)
            packed = [self.mav.pack(hac)]
            self._hold_orders()
            self.node.burst(rudder + rpm, packed)
            telemetry = self._telemetry(sp, beat)
            self.costs.lap("encode")
            xte: list = []
            self._xte_frames(sp, t, xte)
            track = self._track_frames(sp, t)
            self.node.burst(xte, [self.mav.pack(m) for m in telemetry])
            if beat or track:
                self.send_extras(sp, t, beat, track)
        if self._log is not None:
            self._log.writerow([f"{t:.3f}", f"{math.degrees(sp.rudder_order_rad):.6g}", f"{sp.rpm_order:.6g}",
                                f"{sp.xte_m:.6g}", sp.wp_index, f"{math.degrees(sp.psi_d_rad):.6g}", int(sp.reached)])
            self.costs.lap("log")

    def _telemetry(self, sp: Setpoints, beat: bool) -> list:
        """NAV_CONTROLLER_OUTPUT every tick: the plant records its XTE (float32, unrounded) in
        states.csv; MISSION_CURRENT when it changes (a waypoint reached, the mission complete), else
        once a second with the HEARTBEAT (`beat`): the plant keeps the last one, a ground station
        needs no more."""
        m = self.mav.mav
        telemetry = [
            m.nav_controller_output_encode(0.0, 0.0, int(round(math.degrees(sp.psi_d_rad))) % 360,
                                           int(round(math.degrees(sp.track_course_rad))) % 360,
                                           int(min(max(sp.distance_to_wp_m, 0), 65535)), 0.0, 0.0, float(sp.xte_m))]
        mission = (self._mission_seq(sp), max(len(self.mission.items) - 1, 0),
                   mav.mavlink2.MISSION_STATE_COMPLETE if sp.reached else mav.mavlink2.MISSION_STATE_ACTIVE)
        if beat or mission != self._mission_sent:
            telemetry.append(m.mission_current_encode(*mission, 0))
            self._mission_sent = mission
        return telemetry

    def _xte_frames(self, sp: Setpoints, t: float, out: list) -> None:
        """126993 every 60 s (before TSC1, the last CAN frame of an answer), then 129283 at its rate
        (``--can-rate``), appended to `out`."""
        self.node.heartbeat(t, out)
        self.node.encode({"xte": sp.xte_m}, out, t=t)

    def _track_frames(self, sp: Setpoints, t: float) -> list:
        """127237 Heading/Track Control when due (1 Hz by default)."""
        track: list = []
        self.node.encode({"heading_to_steer": wrap_2pi(sp.psi_d_rad), "track_course": wrap_2pi(sp.track_course_rad),
                          "rudder_limit": self.config.rudder_limit_rad}, track, t=t, limits=self._rudder_limit)
        return track

    def _mission_seq(self, sp: Setpoints) -> int:
        """MISSION_CURRENT's seq: the mission item of the waypoint steered to (= the waypoint index for
        a mission of waypoints only, as the TOML route is)."""
        return item_seq_of(self.mission.items, sp.wp_index) if self.mission.items else 0

    def send_extras(self, sp: Setpoints, t: float, beat: bool, track: list) -> None:
        """With `beat` (once per simulated second): HEARTBEAT on the plant link (the ground station's
        streams go by `send_ground`); the 127237 Heading/Track Control frames `track` when due."""
        if beat:
            self.send_heartbeat((self.mav,))
        self.node.burst(track, [])
        self.costs.lap("send")

    def send_ground(self, sp: Setpoints, t: float) -> None:
        """The ground station's telemetry streams due at `t` (`autopilot.vehicle.Streams`)."""
        if self.gcs is None:
            return
        due = self.streams.due(t)
        if due:
            self.send_telemetry(self.gcs, due, sp, t)

    def send_telemetry(self, link, ids, sp: Setpoints | None, t: float) -> None:
        """The telemetry messages `ids` (MAVLink message ids) on `link`; best effort."""
        cfg = self.config
        nav = self.autopilot.nav
        g = link.mav
        ids_ = mav.mavlink2
        try:
            for msg_id in ids:
                if msg_id == ids_.MAVLINK_MSG_ID_HEARTBEAT:
                    self.send_heartbeat((link,))
                elif msg_id == ids_.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                    g.autopilot_version_send(ids_.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                                             | ids_.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                                             | ids_.MAV_PROTOCOL_CAPABILITY_COMMAND_INT, 0, 0, 0, 0,
                                             [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)
                elif sp is None or nav is None:
                    continue
                elif msg_id == ids_.MAVLINK_MSG_ID_SYS_STATUS:
                    # GNSS and heading (compass bit) present and enabled; healthy while not lost
                    gps, heading = ids_.MAV_SYS_STATUS_SENSOR_GPS, ids_.MAV_SYS_STATUS_SENSOR_3D_MAG
                    gyro = ids_.MAV_SYS_STATUS_SENSOR_3D_GYRO
                    present = gps | heading | gyro
                    health = ((0 if sp.position_lost else gps) | (0 if sp.heading_lost else heading | gyro))
                    g.sys_status_send(present, present, health, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0)
                elif msg_id == ids_.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
                    lat, lon = to_geodetic(nav.north_m, nav.east_m, cfg.origin)
                    g.global_position_int_send(int(t * 1000) & 0xFFFFFFFF, int(lat * 1e7), int(lon * 1e7), 0, 0,
                                               int(nav.vn_mps * 100), int(nav.ve_mps * 100), 0,
                                               int(round(math.degrees(nav.heading_rad) * 100)) % 36000)
                elif msg_id == ids_.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT:
                    g.nav_controller_output_send(0.0, 0.0, int(round(math.degrees(sp.psi_d_rad))) % 360,
                                                 int(round(math.degrees(sp.track_course_rad))) % 360,
                                                 int(min(max(sp.distance_to_wp_m, 0), 65535)), 0.0, 0.0,
                                                 float(sp.xte_m))
                elif msg_id == ids_.MAVLINK_MSG_ID_ATTITUDE:
                    heading = nav.heading_rad
                    g.attitude_send(int(t * 1000) & 0xFFFFFFFF, 0.0, 0.0,
                                    wrap_pi(heading), 0.0, 0.0, float(nav.yaw_rate_radps))
                elif msg_id == ids_.MAVLINK_MSG_ID_VFR_HUD:
                    g.vfr_hud_send(0.0, float(nav.sog_mps), int(round(math.degrees(nav.heading_rad))) % 360,
                                   int(round(100 * sp.rpm_order / cfg.rpm_max)), 0.0, 0.0)
                elif msg_id == ids_.MAVLINK_MSG_ID_MISSION_CURRENT:
                    g.mission_current_send(self._mission_seq(sp), max(len(self.mission.items) - 1, 0),
                                           ids_.MISSION_STATE_COMPLETE if sp.reached else ids_.MISSION_STATE_ACTIVE, 0)
                elif msg_id == ids_.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
                    # servo 1 rudder (1500 +- 500 us over the rudder limit), 3 the shaft (1000..2000 us
                    # over 0..rpm_max); 0 = no output (standby)
                    rudder = int(round(1500 + 500 * max(-1.0, min(1.0, sp.rudder_order_rad / cfg.rudder_limit_rad))))
                    shaft = int(round(1000 + 1000 * max(0.0, min(1.0, sp.rpm_order / cfg.rpm_max))))
                    g.servo_output_raw_send(int(t * 1e6) & 0xFFFFFFFF, 0, rudder if sp.orders else 0, 0,
                                            shaft if sp.orders else 0, 0, 0, 0, 0, 0)
        except Exception as exc:  # telemetry must never stop the steering
            self.stats["telemetry_not_sent"] += 1
            print(f"autopilot: telemetry not sent on {link.url} ({exc})", file=sys.stderr)
        self.costs.lap("send")

    # ------------------------------------------------------------------ the ground station
    def _route_refusal(self, items) -> str | None:
        """Why an uploaded mission cannot be the route (None: it can)."""
        from autopilot.guidance import validate_route

        points = [to_local(lat, lon, self.config.origin) for lat, lon in waypoints_of(items)]
        try:
            validate_route(points)
        except ValueError as exc:
            return str(exc)[:40]
        return None

    def _activate_mission(self, items, current_seq: int | None = None) -> None:
        """An accepted mission as the active route, from the item flagged current (else waypoint 1),
        with the speed of the last DO_CHANGE_SPEED before it."""
        points = [to_local(lat, lon, self.config.origin) for lat, lon in waypoints_of(items)]
        if current_seq is None:
            current_seq = next((n for n, item in enumerate(items) if item.current), 0)
        from autopilot.mission import waypoint_index_of

        wp = max(waypoint_index_of(items, current_seq) or 1, 1)
        t = self.last_tick_t
        self.autopilot.activate_route(points, wp, t)
        speed = speed_before(items, item_seq_of(items, wp))
        if speed is not None:
            self.autopilot.set_speed(speed, t)

    def send_param(self, link, name: str) -> None:
        from autopilot import params

        link.mav.param_value_send(name.encode("ascii"), params.value_of(self.autopilot, name),
                                  mav.mavlink2.MAV_PARAM_TYPE_REAL32, len(params.NAMES), params.NAMES.index(name))

    def handle_params(self, msg, link) -> None:
        """PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET, each answered with PARAM_VALUE (a refused
        set: the value in force, and a STATUSTEXT)."""
        from autopilot import params

        mtype = msg.get_type()
        if getattr(msg, "target_system", MAV_SYSTEM) not in (0, MAV_SYSTEM):
            return
        if mtype == "PARAM_REQUEST_LIST":
            for name in params.NAMES:
                self.send_param(link, name)
            return
        name = msg.param_id.decode("ascii", "replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
        name = name.rstrip("\x00")
        if mtype == "PARAM_REQUEST_READ":
            index = int(msg.param_index)
            if 0 <= index < len(params.NAMES):
                name = params.NAMES[index]
            if name in params.PARAMS:
                self.send_param(link, name)
            else:
                self.stats["params_refused"] += 1
            return
        event = self.autopilot.set_parameter(name, float(msg.param_value), self.last_tick_t)
        if event.accepted:
            self.params_set[name] = float(msg.param_value)
            if self.opt.params_path:
                from autopilot.params import params_file_text

                pathlib.Path(self.opt.params_path).write_text(params_file_text(self.params_set))
        else:
            self.stats["params_refused"] += 1
        if name in params.PARAMS:
            self.send_param(link, name)
        self.report_modes(self.autopilot.modes.take_events())

    def handle_ground(self, msg, link) -> None:
        """One message from a ground station (on the plant link or ``--gcs``): commands, SET_MODE and
        the mission protocol; the answers go back on `link`. Bad input is counted, never raised."""
        mtype = msg.get_type()
        try:
            if mtype.startswith("PARAM_"):
                self.handle_params(msg, link)
                return
            if mtype in ("COMMAND_LONG", "COMMAND_INT", "SET_MODE"):
                if getattr(msg, "target_system", MAV_SYSTEM) not in (0, MAV_SYSTEM):
                    return
                if mtype != "SET_MODE" and getattr(msg, "target_component", 0) not in (0, AUTOPILOT_COMPONENT):
                    return
                self.stats["commands"] += 1
                t = self.last_tick_t or 0.0
                if mtype == "SET_MODE":
                    outcome, command = set_mode_from(self.autopilot, msg.base_mode, msg.custom_mode, t), \
                        mav.mavlink2.MAV_CMD_DO_SET_MODE
                else:
                    outcome, command = handle_command(self.autopilot, msg, t), int(msg.command)
                link.mav.command_ack_send(command, outcome.result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
                if outcome.result != mav.mavlink2.MAV_RESULT_ACCEPTED:
                    self.stats["commands_refused"] += 1
                if outcome.text:
                    self.alert(f"command {command} refused: {outcome.text}", outcome.text,
                               mav.mavlink2.MAV_SEVERITY_WARNING)
                if outcome.interval is not None:
                    self.streams.set(*outcome.interval)
                if outcome.request_message is not None:
                    self.send_telemetry(link, [outcome.request_message], self.last_setpoints, t)
                if self.autopilot.modes.events:
                    self.report_modes(self.autopilot.modes.take_events())
                    self.send_heartbeat()
                return
            out = self.mission.handle(msg, time.monotonic())
            self._mission_outcome(out, link)
        except Exception as exc:  # a hostile or broken ground station never stops the pilot
            self.stats["ground_bad_messages"] += 1
            print(f"autopilot: {mtype} from the ground station refused ({type(exc).__name__}: {exc})", file=sys.stderr)

    def _mission_outcome(self, out, link) -> None:
        for m in out.messages:
            link.send(m)
        for severity, text in out.statustexts:
            self.alert(f"mission: {text}", text, severity)
        if out.cleared:
            self.autopilot.clear_route(self.last_tick_t)
        if out.route is not None:
            self._activate_mission(out.route)
        if out.current is not None:
            self._activate_mission(self.mission.items, out.current)
        if self.autopilot.modes.events:
            self.report_modes(self.autopilot.modes.take_events())

    def poll_plotter(self, t: float) -> None:
        """The plotter's leg at the start of the tick at `t`: the NMEA 0183 lines received since the
        last tick (`autopilot.plotter`) and a leg that came on the bus, to the core, stamped `t`."""
        leg, self._plotter_leg = self._plotter_leg, None
        if self.plotter_link is not None:
            ship = (self.lat, self.lon)
            for line in self.plotter_link.read():
                leg = self.plotter.feed_line(line, t, ship) or leg
        if leg is not None:
            origin = self.config.origin
            self.autopilot.set_leg(to_local(*leg.origin, origin), to_local(*leg.destination, origin), t)

    def reply_plotter(self, t: float) -> None:
        """Once per simulated second, HDT, ROT and RSA to an NMEA 0183 plotter (it shows the ship)."""
        if self.plotter_link is None or t < self._plotter_reply_t:
            return
        self._plotter_reply_t = t + 1.0
        nav = self.autopilot.nav
        self.plotter_link.send(reply_sentences(nav.heading_rad if nav else self.heading,
                                               nav.yaw_rate_radps if nav else self.yaw_rate, self.rudder))

    def poll_ground(self) -> None:
        """What the ground station sent since the last look, and the mission protocol's time-outs."""
        self._mission_outcome(self.mission.poll(time.monotonic()), self.gcs or self.mav)
        for _ in range(100 if self.gcs is not None else 0):  # bounded: a flood waits for the next tick
            msg = self.gcs.conn.recv_msg()
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                if not self.gcs.refused(msg, self.stats):
                    self.stats["gcs_bad_data"] += 1
                continue
            self.handle_ground(msg, self.gcs)
        self.report_signing()

    def report_signing(self) -> None:
        """Messages refused by signing since the last look (on either link), said on stderr and by
        STATUSTEXT at most every `SIGNING_ALERT_EVERY_S`; the counts are in the stats
        (``signing_refused_unsigned``, ``_wrong_key``, ``_replayed``)."""
        refused = self.stats["signing_refused"]
        if refused <= self._signing_said or time.monotonic() < self._signing_alert_at:
            return
        self._signing_said, self._signing_alert_at = refused, time.monotonic() + SIGNING_ALERT_EVERY_S
        how = ", ".join(f"{self.stats[f'signing_refused_{why}']} {why.replace('_', ' ')}"
                        for why in (mav.UNSIGNED, mav.WRONG_KEY, mav.REPLAYED) if self.stats[f"signing_refused_{why}"])
        self.alert(f"signing: {refused} MAVLink messages refused so far ({how})",
                   f"Signing: {refused} msgs refused", mav.mavlink2.MAV_SEVERITY_WARNING)

    def supervise(self, silent_s: float) -> None:
        """Realtime: no heading for ``silent_s`` of simulated time, at least the heading timeout (the
        gyro, its bus or the plant is gone), so no tick either: step the core at this instant with the
        last measurements (the heading stamped when it came in) and send what it decided, midships with
        the RPM held, once; then every `SUPERVISE_EVERY_S` of silence again, so the alerts go on
        (plant_link_lost, the repeats, the back-up navigator alarm). The ticks, and the steering,
        resume with the next heading."""
        t = self.last_tick_t + silent_s
        sp = self.autopilot.step(self._measurements(t, heading_t=self.last_tick_t))
        self.report_alerts(sp.alerts)
        self.report_modes(sp.mode_events)
        if sp.heading_lost and sp.orders:
            self.send_final_order(sp.rudder_order_rad, sp.rpm_order, t)
            self.last_setpoints = sp

    def report_alerts(self, events) -> None:
        """The core's alert events (`autopilot.alarms.AlertEvent`), raised or cleared, to the operator;
        the raised ones counted by id in the stats, every state change kept for the stats file's
        ``alerts`` (metrics.json's, `autopilot.alarms.AlertEvent.as_record`)."""
        for event in events:
            if event.state in (ACTIVE_UNACKNOWLEDGED, ACTIVE) and not event.repeat:
                self.stats[event.id] += 1
            # the autopilot's own record (autopilot_stats.json), on its own clock: what it raised while
            # nobody heard its STATUSTEXT (the plant gone) is kept too; repeats are no state change
            if not event.repeat:
                self.alert_log.append(event.as_record())
            word = "again: " if event.repeat else ""
            self.alert(f"{word}{event.detail} [{event.id} #{alert_number(event.id)} {event.state}]", event.text,
                       MAV_SEVERITY_OF[event.severity] if event.active else MAV_SEVERITY_CLEARED)
            self.send_n2k_alert(event)

    def _n2k_alert(self, event) -> "na.N2kAlert":
        """126983/126985's view of an alert event (docs/faults.md, "On NMEA 2000")."""
        if event.state == ACTIVE_UNACKNOWLEDGED and not event.repeat:
            self._occurrence[event.id] = (self._occurrence.get(event.id, 0) + 1) % 256
        state, threshold = N2K_STATE_OF[event.state]
        return na.N2kAlert(N2K_TYPE_OF[event.severity],
                           na.CATEGORY_TECHNICAL if event.id in TECHNICAL_ALERTS else na.CATEGORY_NAVIGATIONAL,
                           N2K_ALERT_SYSTEM, 0, alert_number(event.id), self.name.to_int(),
                           self._occurrence.get(event.id, 0), alert_state=state,
                           acknowledged=event.state in (ACTIVE_ACKNOWLEDGED, NORMAL),
                           escalated=event.id == BACKUP_NAVIGATOR.id, threshold_status=threshold,
                           priority=SEVERITIES.index(event.severity), text=event.text)

    def send_n2k_alert(self, event) -> None:
        """126983 Alert and 126985 Alert Text for one event, on the bus; best effort (an alert must
        not stop the steering)."""
        try:
            frames = na.alert_frames(self._n2k_alert(event), self.node.address, self._alert_sequence)
            self._alert_sequence = (self._alert_sequence + 1) % 8
            self.node.burst(frames, [])
            self.stats["n2k_alerts_sent"] += 1
        except Exception as exc:
            self.stats["n2k_alerts_not_sent"] += 1
            print(f"autopilot: alert {event.id} not sent on NMEA 2000 ({exc})", file=sys.stderr)

    def handle_alert_response(self, frame) -> None:
        """126984 Alert Response: an acknowledgement of one of our alerts (our NAME, an alert id of
        ours) acknowledges it in the core; anything else is counted and ignored."""
        cid = n2k.parse_id(frame.arbitration_id)
        payload = self._responses.feed(cid.source, cid.pgn, bytes(frame.data), now=frame.timestamp or None)
        if payload is None:
            return
        response = na.parse_alert_response(payload)
        alert_id = None if response is None else alert_of_number(response.alert_id)
        if (response is None or alert_id is None or response.source_name != self.name.to_int()
                or response.command != na.RESPONSE_ACKNOWLEDGE):
            self.stats["n2k_alert_responses_ignored"] += 1
            return
        self.stats["n2k_alert_acknowledgements"] += 1
        self.autopilot.acknowledge(alert_id, self.last_tick_t)

    def report_modes(self, events) -> None:
        """The mode machine's events (`autopilot.modes.ModeEvent`): every transition and refusal on
        stderr and as STATUSTEXT (CRITICAL for the heading fall-back, WARNING for the position
        fall-back and for a refusal, INFO for the operator's changes); counted in the stats."""
        for event in events:
            if event.changed:
                self.mode_log.append({"t_s": event.t, "mode": event.mode, "previous": event.previous,
                                      "text": event.text})
            if not event.accepted:
                self.stats["mode_refusals"] += 1
                severity = mav.mavlink2.MAV_SEVERITY_WARNING
            elif event.cause == HEADING_LOST_CAUSE:
                severity = mav.mavlink2.MAV_SEVERITY_CRITICAL
            elif event.cause in (POSITION_LOST_CAUSE, PLOTTER_LOST_CAUSE):
                severity = mav.mavlink2.MAV_SEVERITY_WARNING
            else:
                severity = mav.mavlink2.MAV_SEVERITY_INFO
            if event.changed:
                self.stats["mode_changes"] += 1
            self.alert(f"mode: {event.detail}", event.text, severity)

    def alert(self, line: str, statustext: str, severity: int) -> None:
        """An operator alert: `line` on stderr, and `statustext` (at most 50 characters, MAVLink's
        limit) as STATUSTEXT on the MAVLink link and to the ground station, where MAVProxy or
        QGroundControl show it (and the plant's tlog records it). Sending is best effort: an alert
        must not stop the steering."""
        print(f"autopilot: {line}", file=sys.stderr)
        text = statustext[:50].encode("ascii", "replace")
        for link in (self.mav, self.gcs):
            if link is not None:
                try:
                    link.mav.statustext_send(severity, text)
                except Exception as exc:
                    print(f"autopilot: alert not sent on {link.url} ({exc})", file=sys.stderr)

    def send_no_orders(self, t_usec: int) -> None:
        """The answer to a tick without a position or heading yet (the first fixes lost): the CAN
        orders "not available" and HIL_ACTUATOR_CONTROLS disarmed, as in standby. Nobody steers, the
        gear keeps its last order, and the plant, which in lockstep waits for every tick's answer,
        stays in step instead of waiting out its time-out."""
        rudder: list = []
        rpm: list = []
        self._encode_orders(None, None, rudder, rpm)
        hac = self._actuator_controls(t_usec * 1e-6, 0.0, 0.0, armed=False, lockstep=self.clock.lockstep)
        self.node.burst(rudder + rpm, [self.mav.pack(hac)])

    def send_final_order(self, rudder: float = 0.0, rpm: float | None = None, t: float | None = None) -> None:
        """Midships, RPM held: what a field autopilot leaves the gear with when it is stopped (or the
        core orders when the heading is lost), on CAN and MAVLink (disarmed: nobody steers)."""
        if rpm is None:
            rpm = self.last_setpoints.rpm_order if self.last_setpoints is not None else 0.0
        t = (self.last_tick_t or 0.0) if t is None else t
        try:
            rudder_frames: list = []
            rpm_frames: list = []
            self._encode_orders(rudder, rpm, rudder_frames, rpm_frames)
            self.node.burst(rudder_frames + rpm_frames, [])
            self.mav.send(self._actuator_controls(max(t, 0.0), rudder, rpm, armed=False, lockstep=False))
        except Exception as exc:  # the bus may be gone already: say so, do not hide the exit
            print(f"autopilot: final order not sent ({exc})", file=sys.stderr)

    # ------------------------------------------------------------------ in
    def _handle_can(self, frame) -> None:
        self.stats["can_received"] += 1
        if frame.is_extended_id and n2k.pgn_of(frame.arbitration_id) == na.PGN_ALERT_RESPONSE:
            self.handle_alert_response(frame)
            return
        decoded = self.node.decode(frame)
        if decoded is None:
            return
        v = self._screen(decoded)
        if decoded.message in PLOTTER_MESSAGES and any(v.get(k) is not None for k in PLOTTER_MESSAGES[decoded.message]):
            leg = self.plotter.feed_n2k(decoded.message, v, self.last_tick_t or 0.0, (self.lat, self.lon))
            self._plotter_leg = leg or self._plotter_leg
            return
        nmea = self.opt.source == "nmea2000"
        if v.get("rudder_position") is not None:
            self.rudder, self._new_rudder = v["rudder_position"], True
        if v.get("rpm") is not None:
            self.rpm, self._new_rpm = v["rpm"], True
            self.can_rpm_seen = True
        if nmea:
            if "heading" in v or "yaw_rate" in v:
                self._tick_frames[decoded.message] = frame  # rehearsed before the next tick
            if v.get("lat") is not None and v.get("lon") is not None:
                self.lat, self.lon, self._new_fix = v["lat"], v["lon"], True
            if "cog" in v or "sog" in v:
                self.cog, self.sog = v.get("cog"), v.get("sog")
            if v.get("yaw_rate") is not None:
                self.yaw_rate = v["yaw_rate"]
        if "heading" in v and v["heading"] is not None:
            self.headings_seen += 1
            if nmea:
                self.heading = v["heading"]
                if not self.clock.lockstep:
                    self.tick(self._nmea_tick_usec(), realtime_to_wall(frame.timestamp) if frame.timestamp else None)

    def _screen(self, decoded) -> dict:
        """What the configured sources let through of one frame (`autopilot.sources`): the refused
        quantities counted (``refused_<quantity>_<source|reference>``), a second heading source's
        reading kept for the heading monitor."""
        policy = self.config.sources
        values = decoded.values
        if not policy.configured and not ("heading" in values or "cog" in values):
            return values
        # the reference fields come with the frame (`keep_fields` at open): `decode_fields`' values
        fields = decoded.fields if ("heading" in values or "cog" in values) else None
        names = {a: n.to_int() for a, n in self.node.peers.items()} if policy.uses_names else None
        screened = policy.screen(decoded.source, values, fields, names)
        for quantity, reason in screened.refused:
            self.stats[f"refused_{quantity}_{reason}"] += 1
        if screened.heading_secondary is not None:
            self.heading2, self._new_heading2 = screened.heading_secondary, True
        return screened.values

    def _nmea_tick_usec(self) -> int:
        """Realtime/accelerated on NMEA 2000: the time of the tick a heading frame starts, from this
        process's clock, or (``tick_time = "heading-count"``) the heading frames counted in control
        periods, the first at 0."""
        if self.opt.tick_time == "heading-count":
            return mav.time_to_usec((self.headings_seen - 1) * self.period)
        return mav.time_to_usec(self.clock.now())

    def _handle_mav(self, msg) -> None:
        self.stats["mav_received"] += 1
        value = mav.parse_plant_message(msg)
        if value is None:
            if msg.get_type() in GROUND_MESSAGES:
                self.handle_ground(msg, self.mav)
            return
        if isinstance(value, mav.ShaftSpeed):
            if not self.can_rpm_seen:
                self.rpm, self._new_rpm = value.rpm, True
            return
        use = self.opt.source == "mavlink"
        if isinstance(value, mav.GpsFix):
            if use:
                self.lat, self.lon, self._new_fix = value.lat_deg, value.lon_deg, True
                self.cog, self.sog = value.cog, value.sog
            return
        # Attitude: the heading reading, and the tick marker
        if use:
            self.heading, self.yaw_rate = value.heading_rad, value.yaw_rate_radps
            if not self.clock.lockstep:
                self._tick_packet = msg.get_msgbuf()  # rehearsed before the next tick
        if self.clock.lockstep:
            self.markers.append(int(msg.time_usec))
        elif use:
            self.tick(int(msg.time_usec),
                      kernel_receive_wall(self.mav.conn.port) if self.node.mav_buffer_was_empty else None)

    def drain(self, timeout: float | None) -> bool:
        """Handle everything waiting (`hil.wire.node.WireNode.drain`); in lockstep each round ends with
        the ticks it completed. True if anything came."""
        return self.node.drain(timeout)

    # ------------------------------------------------------------------ control
    def lockstep_ticks(self) -> None:
        """Compute every tick whose marker and CAN heading frame are both in (see module doc)."""
        while self.markers and self.headings_seen > self.ticks:
            self.tick(self.markers.popleft())

    def tick(self, t_usec: int, arrival: float | None = None) -> None:
        """One control tick at `t_usec`; realtime: `arrival` is when the reading that started it came
        in (the kernel's stamp on the perf_counter clock; None: unknown), for `next_reading_due`."""
        t = t_usec * 1e-6
        if self.last_tick_t is not None and not self.clock.lockstep and t - self.last_tick_t < 0.5 * self.period:
            self.stats["ticks_skipped_early"] += 1
            return
        if self._shadow is not None:  # the reading came before the rehearsal's moment (module doc)
            self.stats["rehearsals_missed"] += 1
            self._shadow = None
        self.poll_plotter(t)
        if self.lat is None or self.heading is None:
            self.stats["ticks_without_data"] += 1
            self.ticks += 1
            self.send_no_orders(t_usec)
            self.poll_ground()
            return
        if self.opt.fault_crash_at_s is not None and t >= self.opt.fault_crash_at_s:
            raise RuntimeError(f"fault injection: autopilot crashes at t={t:.2f} s (--fault-crash-at)")
        meas = self._measurements(t)
        self.costs.lap("other")
        w0 = time.perf_counter() if not self.clock.lockstep else 0.0
        self._output_at = self.node.rx_wall + self.output_phase_s if self.output_phase_s else None
        sp = self.autopilot.step(meas)
        self.costs.lap("control")
        if sp.alerts:
            self.report_alerts(sp.alerts)
        if sp.mode_events:
            self.report_modes(sp.mode_events)
            self.send_heartbeat()  # the new mode at once, not at the next second
        self.send_setpoints(sp, t_usec)
        self.send_ground(sp, t)
        self.reply_plotter(t)
        self.poll_ground()  # after the orders: a command takes effect at the next tick
        if not self.clock.lockstep:
            self.tick_s.append(time.perf_counter() - w0)
            self._last_tick_wall = w0
            period_wall = self.period / self.clock.speed
            if arrival is None or not w0 - period_wall <= arrival <= w0:
                arrival = w0  # no kernel stamp that fits: the tick's start
            self._next_due = next_reading_due(self._next_due, arrival, period_wall)
            self._last_meas = meas
        self.last_setpoints = sp
        self.last_tick_t = t
        self.ticks += 1

    def _measurements(self, t: float, heading_t: float | None = None) -> Measurements:
        """The latest sensor values as the core's input at time `t`; a fix that came in since the
        last call is stamped `t` (its age is what the position fall-back watches)."""
        if self._new_fix:
            self.fix_t, self._new_fix = t, False
        if self._new_heading2:
            self.heading2_t, self._new_heading2 = t, False
        if self._new_rudder:
            self.rudder_t, self._new_rudder = t, False
        if self._new_rpm:
            self.rpm_t, self._new_rpm = t, False
        return Measurements(t=t, lat_deg=self.lat, lon_deg=self.lon, heading_rad=self.heading,
                            yaw_rate_radps=self.yaw_rate, sog_mps=self.sog, cog_rad=self.cog,
                            rudder_rad=self.rudder, rpm=self.rpm, fix_t=self.fix_t, heading_t=heading_t,
                            heading_secondary_rad=self.heading2, heading_secondary_t=self.heading2_t,
                            rudder_t=self.rudder_t, rpm_t=self.rpm_t)

    # ------------------------------------------------------------------ rehearsal (realtime)
    def prepare_rehearsal(self) -> None:
        """In the idle time after an answer: the copy of the autopilot the next rehearsal steps (the
        configuration is shared, not copied: it is read-only and is what the real step reads too)."""
        if self.opt.rehearse_s is None or self._last_meas is None:
            return
        self._shadow = copy.deepcopy(self.autopilot, {id(self.config): self.config})

    def rehearse(self) -> None:
        """Run the next tick's code once on the last tick's data, with no effect (module doc): receive
        path (bus unpacking, DBC decoding or MAVLink parsing of the frames that started the last tick),
        the control step on the copy, the orders' encoding and packing. Failing here never stops the
        service: the rehearsal is switched off and the reason printed once."""
        shadow, self._shadow = self._shadow, None
        if shadow is None or self._last_meas is None:
            return
        node = self.node
        with node.rehearsal(self.opt):
            node.rehearse_receive(self._tick_frames.values(), self._tick_packet, mav.parse_plant_message)
            meas = dataclasses.replace(self._last_meas, t=self._last_meas.t + self.period)
            sp = shadow.step(meas)
            address = node.address
            node.rehearse_send(self.profile.encode({"rudder_order": sp.rudder_order_rad}, address,
                                                   limits=self._rudder_limit)
                               + self.profile.encode({"rpm_order": sp.rpm_order}, address,
                                                     destination=self.opt.engine_address),
                               [self._actuator_controls(meas.t, sp.rudder_order_rad, sp.rpm_order,
                                                        armed=True, lockstep=False)])

    def run(self) -> int:
        self.clock.start()
        print("READY", flush=True)
        self.costs.start()
        quiet_s = 0.0
        spin = self.opt.rt_spin_s if not self.clock.lockstep else 0.0
        period_wall = self.period / self.clock.speed if not self.clock.lockstep else 0.0
        collected_after = None  # the tick (wall start) after whose answer the garbage was last collected
        peers_heard = 0  # the devices on the bus when the last HEARTBEAT went out before the first heading
        try:
            if not self.clock.lockstep:
                self.gc.start()  # inside the try: a SIGTERM right after READY still sends the final order
            while True:
                if self.gc.enabled and collected_after != self._last_tick_wall:
                    self.gc.collect()  # the answer is out: idle time until the next heading
                    self.prepare_rehearsal()
                    collected_after = self._last_tick_wall
                if spin > 0 and self._last_tick_wall is not None:
                    # realtime: the next heading is due one period after the last; sleep until just
                    # before it (earlier by how late wake-ups have come lately), then poll without
                    # sleeping (an idle virtual CPU wakes slowly)
                    now = time.perf_counter()
                    due = self._next_due
                    lead = spin
                    if self._shadow is not None:
                        if now >= due - self.opt.rehearse_s:
                            self.rehearse()
                            continue
                        lead = max(spin, self.opt.rehearse_s)
                    wake_at = due - lead - self._wake_margin  # a late wake-up must not miss the moment
                    if now < wake_at:
                        self.drain(min(1.0, wake_at - now))
                        late = time.perf_counter() - wake_at
                        self._wake_margin = next_wake_margin(self._wake_margin, late if late >= 0 else None,
                                                             0.25 * period_wall)
                        continue
                    if now < due + spin:
                        self.drain(0.0)
                        continue
                # before the first heading, a HEARTBEAT every _ANNOUNCE_S: a plant (or a ground
                # station) started after us finds us at once, whichever program started first
                announcing = self.heading is None
                wait_s = _ANNOUNCE_S if announcing else 1.0
                timeout = self.config.heading_timeout_s
                if timeout and self._last_tick_wall is not None:
                    if self._supervised_after != self._last_tick_wall:  # a new silence
                        self._supervised_after, self._supervise_at_s = self._last_tick_wall, timeout
                    silent = (time.perf_counter() - self._last_tick_wall) * self.clock.speed
                    if silent >= self._supervise_at_s:
                        self.supervise(silent)
                        self._supervise_at_s = silent + SUPERVISE_EVERY_S
                        continue
                    wait_s = min(wait_s, (self._supervise_at_s - silent) / self.clock.speed)
                if self.drain(wait_s):
                    quiet_s = 0.0
                    if announcing and len(self.node.peers) > peers_heard:
                        # a device joined the bus (the plant starting): announce at once, so a plant
                        # that waits for our HEARTBEAT need not wait for the next one
                        peers_heard = len(self.node.peers)
                        self.send_heartbeat()
                else:
                    if announcing:
                        self.send_heartbeat()
                        self.poll_ground()
                    before, quiet_s = quiet_s, quiet_s + wait_s
                    if any(before < mark <= quiet_s for mark in (5.0, 60.0)):
                        print(f"autopilot: no sensor data for {quiet_s:.0f} s on {self.opt.bus} / {self.opt.mavlink_url}",
                              file=sys.stderr)
        except Stop as why:
            # the bench ends every finished run with SIGTERM: said as such, it does not read like a fault
            how = ("run finished (SIGTERM from the bench)" if self.opt.bench_run and str(why) == "SIGTERM"
                   else f"stopping ({why})")
            print(f"autopilot: {how}: final order rudder midships, rpm held", file=sys.stderr)
            self.send_final_order()
        finally:
            self.write_stats()
        return 0

    def write_stats(self) -> None:
        if self._log_file is not None:
            self._log_file.flush()
        if self.opt.stats_path:
            stats = {"ticks": self.ticks, "signing": self.opt.signing_key is not None, **dict(self.stats),
                     "can_stats": dict(self.profile.stats),
                     "plausibility": dict(self.autopilot.plausibility.stats), "alerts": self.alert_log,
                     "modes": self.mode_log}
            leg = self.plotter.leg
            if leg is not None:
                stats["plotter_leg"] = {"origin_id": leg.origin_id, "destination_id": leg.destination_id,
                                        "origin": list(leg.origin), "destination": list(leg.destination),
                                        "origin_from": leg.origin_from, "xte_m": self.plotter.xte_m}
            if self.costs.enabled:
                stats.update(self.costs.as_stats())
            if self.tick_s:
                from hil.wire.timing import timing_summary

                stats.update(timing_summary(self.tick_s).as_dict("tick"))
                stats.update(timing_summary(self.ready_s).as_dict("ready"))
                stats["output_phase_ms"] = self.output_phase_s * 1000.0 if self.output_phase_s else 0.0
            pathlib.Path(self.opt.stats_path).write_text(json.dumps(stats, indent=2) + "\n")
